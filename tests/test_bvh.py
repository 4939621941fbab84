"""BVH reading: the format's variants, exact kinematics against a plain BVH FK, the rate,
and malformed files named by line and token."""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Sdf, Usd

from mocap2usd import ParseError, convert
from mocap2usd.read.bvh import parse_bvh, snap_rate
from mocap2usd.cli import main
from mocap2usd.usd.validate import validate_file

from conftest import data_path
from usdeval import joint_names, joint_world, plain_rotation

# tabs, CRLF, blank lines, a tab after Frames:, names that are not identifiers, channels
# in odd orders, position channels on a joint, a channelled joint with only an End Site
TINY = (
    "HIERARCHY\r\n"
    "ROOT my:Hips\r\n{\r\n\tOFFSET 1 2 3\r\n"
    "\tCHANNELS 6 Zrotation Xposition Yposition Zposition Xrotation Yrotation\r\n"
    "\tJOINT left leg\r\n\t{\r\n\t\tOFFSET 5 -10 0\r\n\t\tCHANNELS 3 Xrotation Zrotation Yrotation\r\n"
    "\t\tEnd Site\r\n\t\t{\r\n\t\t\tOFFSET 0 -20 0\r\n\t\t}\r\n\t}\r\n"
    "\r\n"
    "\tJOINT spine\r\n\t{\r\n\t\tOFFSET 0 8 1\r\n"
    "\t\tCHANNELS 6 Xposition Yposition Zposition Yrotation Zrotation Xrotation\r\n"
    "\t\tJOINT head_End\r\n\t\t{\r\n\t\t\tOFFSET 0 12 0\r\n\t\t\tCHANNELS 3 Zrotation Yrotation Xrotation\r\n"
    "\t\t\tEnd Site\r\n\t\t\t{\r\n\t\t\t\tOFFSET 0 4 2\r\n\t\t\t}\r\n\t\t}\r\n\t}\r\n}\r\n"
    "MOTION\r\nFrames:\t3\r\nFrame Time: 0.0416667\r\n"
    "10 0 90 0 20 30 -40 15 5 0 8 1 10 20 30 1 2 3\r\n"
    "0 1 91 2 -20 30 -40 10 5 1 8 2 -10 20 30 4 5 6\r\n"
    "\r\n"
    "-5 2 92 4 0 0 0 0 0 0 9 1 0 0 0 -7 8 9\r\n"
)


def plain_bvh_positions(text):
    """Joint and End Site positions per frame, the plain BVH way: a joint's world transform
    is its parent's times a translation (its position channels, else its OFFSET) times its
    rotation channels multiplied in the order listed."""
    lines = [ln.split() for ln in text.replace("\r", "").split("\n") if ln.strip()]
    joints, depth, owner, end_next = [], 0, {}, False
    i = 0
    while lines[i][0] != "MOTION":
        t = lines[i]
        if t[0] in ("ROOT", "JOINT"):     # a joint's parent: the joint one brace level up
            joints.append({"name": " ".join(t[1:]), "parent": owner.get(depth - 1, -1),
                           "end": None})
            owner[depth] = len(joints) - 1
        elif t[0] == "End":
            end_next = True
        elif t[0] == "OFFSET":
            v = np.array([float(x) for x in t[1:]])
            if end_next:
                joints[-1]["end"], end_next = v, False
            else:
                joints[-1]["offset"] = v
        elif t[0] == "CHANNELS":
            joints[-1]["channels"] = t[2:]
        elif t[0] == "{":
            depth += 1
        elif t[0] == "}":
            depth -= 1
        i += 1
    frames = [list(map(float, t)) for t in lines[i + 3:]]
    out = []
    for row in frames:
        col, world, pos = 0, [], {}
        for k, j in enumerate(joints):
            vals = dict(zip(j["channels"], row[col:col + len(j["channels"])]))
            col += len(j["channels"])
            tr = np.array([vals[c] for c in ("Xposition", "Yposition", "Zposition")]) \
                if "Xposition" in vals else j["offset"]
            rot = np.eye(3)
            for c in j["channels"]:
                if c.endswith("rotation"):
                    rot = rot @ plain_rotation(c[0], vals[c])
            m = np.eye(4)
            m[:3, :3] = rot
            m[:3, 3] = tr
            w = m if j["parent"] < 0 else world[j["parent"]] @ m
            world.append(w)
            pos[j["name"]] = w[:3, 3]
            if j["end"] is not None:
                pos[j["name"] + "_end"] = w[:3, :3] @ j["end"] + w[:3, 3]
        out.append(pos)
    return out


def test_odd_but_valid_bvh_evaluates_like_a_plain_bvh_fk(tmp_path):
    src = tmp_path / "tiny.bvh"
    src.write_bytes(TINY.encode())
    out = tmp_path / "tiny.usda"
    r = convert(src, None, out, units="source")
    assert r.frames == 3 and r.fps == 24.0
    stage = Usd.Stage.Open(str(out))
    names = joint_names(stage)
    assert names[:2] == ["my:Hips", "left leg"]
    world = joint_world(stage, [1, 2, 3])[:, :, 3, :3]
    want = plain_bvh_positions(TINY)
    for k in range(3):
        for name, p in want[k].items():
            np.testing.assert_allclose(world[k, names.index(name)], p, atol=1e-4,
                                       err_msg=f"{name} frame {k + 1}")
    prov = stage.GetRootLayer().customLayerData["mocap2usd"]
    assert prov["bvh"] == "tiny.bvh" and prov["frame_time"] == 0.0416667 and prov["fps"] == 24
    assert stage.GetTimeCodesPerSecond() == 24                  # never 23.9998
    assert not [f for f in validate_file(out) if f.is_error]


@pytest.mark.parametrize("frame_time,fps", [(0.0333333, 30), (0.033333, 30),
                                            (0.0416667, 24), (0.00833333, 120), (0.01, 100),
                                            (0.0166667, 60), (0.04, 25), (0.037, 1 / 0.037)])
def test_frame_time_snaps_to_the_rate_it_rounds(frame_time, fps):
    assert snap_rate(frame_time) == pytest.approx(fps, rel=1e-12)


@pytest.mark.parametrize("name,joints,frames", [("mixamo-freebvh.bvh", 55, 69),
                                                ("mocapbank.bvh", 19, 455)])
def test_shared_bvh_files_read_and_convert(tmp_path, name, joints, frames):
    src = data_path(f"bvh/{name}")
    skel, motion = parse_bvh(src.read_bytes(), src)
    assert len(skel) == joints and len(motion) == frames and motion.fps == 30
    out = tmp_path / "t.usdc"
    r = convert(src, None, out)
    assert 1.4 < r.height_m < 2.0 and not r.warnings
    layer = Sdf.Layer.FindOrOpen(str(out))
    assert layer.timeCodesPerSecond == 30 and layer.endTimeCode == frames


def _edit(text, old, new):
    assert old in text
    return text.replace(old, new, 1)


def _line(text, piece):
    """1-based line number of the first line holding ``piece``."""
    return next(n for n, ln in enumerate(text.replace("\r\n", "\n").split("\n"), start=1)
                if piece in ln)


@pytest.mark.parametrize("edit,at,words", [
    (lambda t: t[:t.index("MOTION")], "}", "ends where MOTION should be"),
    (lambda t: _edit(t, "Frames:\t3", "Frames:\t4"), "-5 2 92", "'Frames: 4' but the file holds 3"),
    (lambda t: _edit(t, "CHANNELS 3 Xrotation Zrotation Yrotation",
                     "CHANNELS 3 Xrotation Zrotation"), "CHANNELS 3 Xrotation Zrotation",
     "CHANNELS 3 lists 2 channels"),
    (lambda t: _edit(t, "CHANNELS 3 Xrotation Zrotation Yrotation",
                     "CHANNELS 3 Xrotation Zrotation Wrotation"), "Wrotation",
     "unknown channel 'Wrotation'"),
    (lambda t: _edit(t, "0 1 91 2 -20 30 -40 10 5 1 8 2 -10 20 30 4 5 6",
                     "0 1 91 2 -20 30 -40 10 5 1 8 2 -10 20 30 4 5"), "0 1 91 2",
     "a frame needs 18 values"),
    (lambda t: _edit(t, "-5 2 92", "-5 2 9x2"), "9x2", "'9x2' is not a number"),
    (lambda t: _edit(t, "-5 2 92", "-5 2 9_2"), "9_2", "'9_2' is not a number"),
    (lambda t: _edit(t, "-5 2 92", "-5 2 \u0669\u0662"), "\u0669\u0662", "is not a number"),
    (lambda t: _edit(t, "OFFSET 5 -10 0", "OFFSET 5 -10"), "OFFSET 5 -10",
     "OFFSET needs 3 numbers"),
    (lambda t: _edit(t, "JOINT spine", "JOINT left leg"), "JOINT left leg\r\n\t{\r\n\t\tOFFSET 0 8",
     "appears twice"),
    (lambda t: _edit(t, "Frame Time: 0.0416667", "Frame Time: 0"), "Frame Time", "must be positive"),
])
def test_malformed_bvh_names_the_line(tmp_path, capsys, edit, at, words):
    text = edit(TINY)
    if at == "}":                                  # the last line of the hierarchy
        line = len([ln for ln in text.replace("\r\n", "\n").split("\n")]) - 1
    elif "\r\n" in at:                            # the second joint of that name
        line = text.replace("\r\n", "\n").split("\n").index("\tJOINT left leg", 10) + 1
    else:
        line = _line(text, at)
    with pytest.raises(ParseError) as e:
        parse_bvh(text.encode(), "bad.bvh")
    assert words in str(e.value), str(e.value)
    assert e.value.line == line, str(e.value)
    src = tmp_path / "bad.bvh"
    src.write_bytes(text.encode())
    out = tmp_path / "bad.usdc"
    assert main(["convert", str(src), "-o", str(out)]) == 1
    assert f"{src}:{line}:" in capsys.readouterr().err
    assert not out.exists()


def test_an_asf_without_its_amc_is_refused(tmp_path, capsys):
    from conftest import SAMPLE_ASF
    assert main(["convert", str(SAMPLE_ASF), "-o", str(tmp_path / "x.usda")]) == 2
    assert "give the AMC" in capsys.readouterr().err


def test_a_root_without_position_channels_sits_at_its_offset(tmp_path):
    text = TINY.replace("CHANNELS 6 Zrotation Xposition Yposition Zposition Xrotation Yrotation",
                        "CHANNELS 3 Zrotation Xrotation Yrotation")
    rows = text.split("Frame Time: 0.0416667\r\n")
    frames = [ln.split() for ln in rows[1].split("\r\n") if ln.strip()]
    body = "\r\n".join(" ".join([f[0]] + f[4:]) for f in frames) + "\r\n"
    text = rows[0] + "Frame Time: 0.0416667\r\n" + body
    src = tmp_path / "fixed.bvh"
    src.write_bytes(text.encode())
    out = tmp_path / "fixed.usda"
    convert(src, None, out, units="source")
    stage = Usd.Stage.Open(str(out))
    world = joint_world(stage, [1, 2, 3])[:, :, 3, :3]
    np.testing.assert_allclose(world[:, joint_names(stage).index("my:Hips")], [[1, 2, 3]] * 3,
                               atol=1e-6)
    want = plain_bvh_positions(text)
    names = joint_names(stage)
    for k in range(3):
        for name, p in want[k].items():
            np.testing.assert_allclose(world[k, names.index(name)], p, atol=1e-4)
