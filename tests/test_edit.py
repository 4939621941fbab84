"""edit: in place and root motion, mirror, loops and foot contacts, each a layer over the
original, checked through UsdSkel's own evaluation of the written stage."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom

from conftest import data_path, module_scope, SAMPLE_AMC, SAMPLE_ASF, shared
from mocap2usd import convert
from mocap2usd.cli import main
from mocap2usd.commands.edit import (CONTACT_ATTRS, edit, mirror_pairs, refresh)
from mocap2usd.errors import ParseError, UsageError
from mocap2usd.options import ConvertOptions
from mocap2usd.usd.validate import validate_file
from usdeval import joint_names, joint_world


def _stage(path):
    return Usd.Stage.Open(str(path))


def _frames(stage):
    return np.arange(stage.GetStartTimeCode(), stage.GetEndTimeCode() + 0.5)


def _positions(path, times=None):
    """(T, J, 3) joint world positions through UsdSkel, stage units, and the times."""
    stage = _stage(path)
    times = _frames(stage) if times is None else times
    return joint_world(stage, times)[:, :, 3, :3], times


def _height(path):
    """The rest figure's height, stage units (from the bind pose, independently)."""
    from pxr import UsdSkel
    stage = _stage(path)
    skel = next(UsdSkel.Skeleton(p) for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))
    bind = np.array(skel.GetBindTransformsAttr().Get())
    up = "XYZ".index(UsdGeom.GetStageUpAxis(stage))
    return float(np.ptp(bind[:, 3, up]))


@pytest.fixture(scope=module_scope)
def walk(tmp_path_factory):
    """The CMU 07 walk (517 frames at 120 fps), converted with the defaults."""
    asf, amc = shared("07_05-walk")
    out = tmp_path_factory.mktemp("walk") / "walk.usdc"
    convert(asf, amc, out)
    return out


@pytest.fixture(scope=module_scope)
def walk_z(tmp_path_factory):
    asf, amc = shared("07_05-walk")
    out = tmp_path_factory.mktemp("walkz") / "walk_z.usdc"
    convert(asf, amc, out, ConvertOptions(up_axis="Z", units="m"))
    return out


# --- in place --------------------------------------------------------------------------------

@pytest.mark.parametrize("mode", ["xz", "xz+yaw"])
@pytest.mark.parametrize("which", ["walk", "walk_z"])
def test_in_place_keeps_the_root_over_the_origin(request, tmp_path, mode, which):
    src = request.getfixturevalue(which)
    out = tmp_path / "inplace.usda"
    edit(src, out, in_place=mode)
    pos, _ = _positions(out)
    stage = _stage(out)
    up = "XYZ".index(UsdGeom.GetStageUpAxis(stage))
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    ground = [i for i in range(3) if i != up]
    root = joint_names(stage).index("root")
    assert np.abs(pos[:, root][:, ground]).max() * mpu < 1e-6
    src_pos, _ = _positions(src, _frames(stage))
    # the root's height is the source's
    assert np.abs(pos[:, root, up] - src_pos[:, root, up]).max() < 1e-6 * _height(src)
    # the source moved: the test is not vacuous
    assert np.ptp(src_pos[:, root][:, ground], axis=0).max() * mpu > 1.0


def test_in_place_leaves_joints_relative_to_the_root_as_they_were(walk, tmp_path):
    out = tmp_path / "inplace.usda"
    edit(walk, out, in_place="xz")
    pos, times = _positions(out)
    src, _ = _positions(walk, times)
    root = joint_names(_stage(out)).index("root")
    rel, src_rel = pos - pos[:, root:root + 1], src - src[:, root:root + 1]
    assert np.abs(rel - src_rel).max() < 1e-6 * _height(walk)


def test_in_place_with_yaw_keeps_joints_in_the_roots_frame(walk, tmp_path):
    out = tmp_path / "inplace.usda"
    edit(walk, out, in_place="xz+yaw")
    stage = _stage(out)
    times = _frames(stage)
    world, src_world = joint_world(stage, times), joint_world(_stage(walk), times)
    root = joint_names(stage).index("root")

    def in_root(w):           # row-vector: p_local = (p - t_root) · R_rootᵀ
        return np.einsum("fjc,frc->fjr", w[:, :, 3, :3] - w[:, root:root + 1, 3, :3],
                         w[:, root, :3, :3])
    assert np.abs(in_root(world) - in_root(src_world)).max() < 1e-5 * _height(walk)
    # the heading is gone: the root's forward axis barely turns while the source's does
    fwd = world[:, root, 2, [0, 2]]
    src_fwd = src_world[:, root, 2, [0, 2]]
    ang = np.degrees(np.unwrap(np.arctan2(fwd[:, 0], fwd[:, 1])))
    src_ang = np.degrees(np.unwrap(np.arctan2(src_fwd[:, 0], src_fwd[:, 1])))
    assert np.ptp(ang) < np.ptp(src_ang)


@pytest.mark.parametrize("mode", ["xz", "xz+yaw"])
@pytest.mark.parametrize("which", ["walk", "walk_z"])
def test_root_motion_composed_with_the_in_place_take_gives_the_source(request, tmp_path, mode,
                                                                     which):
    src = request.getfixturevalue(which)
    out = tmp_path / "inplace.usda"
    result = edit(src, out, in_place=mode, root_motion=True)
    stage = _stage(out)
    times = _frames(stage)
    world = joint_world(stage, times)
    prim = stage.GetPrimAtPath(result.root_motion)
    assert prim.IsA(UsdGeom.Xform) and prim.GetName().endswith("_RootMotion")
    xf = UsdGeom.Xformable(prim)
    g = np.stack([np.array(xf.ComputeLocalToWorldTransform(Usd.TimeCode(t))) for t in times])
    composed = np.einsum("fjab,fbc->fjac", world, g)          # row-vector: joint · G
    src_world = joint_world(_stage(src), times)
    assert np.abs(composed[..., 3, :3] - src_world[..., 3, :3]).max() < 1e-5 * _height(src)
    assert np.abs(composed[..., :3, :3] - src_world[..., :3, :3]).max() < 1e-5


# --- mirror ----------------------------------------------------------------------------------

def test_side_names_pair_in_the_common_conventions():
    names = ["root", "lowerback", "lfemur", "rfemur", "LeftUpLeg", "RightUpLeg",
             "mixamorig:LeftHand", "mixamorig:RightHand", "thigh.L", "thigh.R",
             "f_index.01.L", "f_index.01.R", "hand_l", "hand_r", "L_Foot", "R_Foot", "head"]
    partner, side = mirror_pairs(names)
    pairs = {names[i]: names[p] for i, p in enumerate(partner) if side[i] == "left"}
    assert pairs == {"lfemur": "rfemur", "LeftUpLeg": "RightUpLeg",
                     "mixamorig:LeftHand": "mixamorig:RightHand", "thigh.L": "thigh.R",
                     "f_index.01.L": "f_index.01.R", "hand_l": "hand_r", "L_Foot": "R_Foot"}
    for central in ("root", "lowerback", "head"):
        assert partner[names.index(central)] == names.index(central)


def test_mirroring_twice_gives_the_source(walk, tmp_path):
    once, twice = tmp_path / "m1.usda", tmp_path / "m2.usda"
    edit(walk, once, mirror=True)
    edit(once, twice, mirror=True)
    pos, times = _positions(twice)
    src, _ = _positions(walk, times)
    assert np.abs(pos - src).max() < 1e-6 * _height(walk)
    mid, _ = _positions(once, times)
    assert np.abs(mid - src).max() > 0.05 * _height(walk)         # it did mirror


def test_the_mirrored_left_foot_walks_where_the_right_foot_was_reflected(walk, tmp_path):
    out = tmp_path / "mirror.usda"
    result = edit(walk, out, mirror=True)
    assert result.mirror["axis"] == "x"
    pos, times = _positions(out)
    src, _ = _positions(walk, times)
    names = joint_names(_stage(out))
    reflect = np.array([-1.0, 1.0, 1.0])
    for left, right in (("lfoot", "rfoot"), ("ltoes", "rtoes"), ("rhand", "lhand"),
                        ("lfemur", "rfemur")):
        got = pos[:, names.index(left)]
        want = src[:, names.index(right)] * reflect
        assert np.abs(got - want).max() < 1e-5 * _height(walk), left
    assert not [f for f in validate_file(out) if f.is_error]


def test_a_mirror_map_pairs_joints_the_names_do_not(tmp_path):
    src = tmp_path / "walk.usdc"
    convert(SAMPLE_ASF, SAMPLE_AMC, src)
    names = joint_names(_stage(src))
    pairs = {n: "r" + n[1:] for n in names if n.startswith("l") and "r" + n[1:] in names}
    (tmp_path / "pairs.json").write_text(json.dumps({"pairs": pairs, "notes": "sample"}))
    by_map, by_name = tmp_path / "a.usda", tmp_path / "b.usda"
    edit(src, by_map, mirror=True, mirror_map=tmp_path / "pairs.json")
    edit(src, by_name, mirror=True)
    a, times = _positions(by_map)
    b, _ = _positions(by_name, times)
    assert np.abs(a - b).max() < 1e-6 * _height(src)


def test_a_mirror_map_naming_an_unknown_joint_exits_1_naming_it_and_its_line(
        sample_take, tmp_path, capsys):
    bad = tmp_path / "pairs.json"
    bad.write_text('{\n  "pairs": {\n    "lfemur": "rfemur",\n    "lknee": "rknee"\n  }\n}\n')
    code = main(["edit", str(sample_take), "-o", str(tmp_path / "m.usda"), "--mirror",
                 "--mirror-map", str(bad)])
    err = capsys.readouterr().err
    assert code == 1
    assert f"{bad}:4:" in err and "'lknee'" in err
    assert not (tmp_path / "m.usda").exists()
    with pytest.raises(ParseError):
        edit(sample_take, tmp_path / "m.usda", mirror=True, mirror_map=bad)


# --- loop ------------------------------------------------------------------------------------

def _stride_frames(path) -> float:
    """The walk's stride (one full gait cycle) in frames: the period of the strongest
    component of the left ankle's height, found independently by FFT."""
    pos, _ = _positions(path)
    h = pos[:, joint_names(_stage(path)).index("lfoot"), 1]
    h = h - h.mean()
    spectrum = np.abs(np.fft.rfft(h * np.hanning(len(h)), n=8 * len(h)))
    freqs = np.fft.rfftfreq(8 * len(h))
    k = np.argmax(spectrum[1:]) + 1
    return 1.0 / freqs[k]


def _rotations(path):
    from pxr import UsdSkel
    stage = _stage(path)
    anim = next(UsdSkel.Animation(p) for p in stage.Traverse() if p.IsA(UsdSkel.Animation))
    times = _frames(stage)
    rot = np.stack([np.array([[q.GetReal(), *q.GetImaginary()] for q in
                              anim.GetRotationsAttr().Get(t)]) for t in times])
    return rot, times


def _angles(q0, q1):
    """Angles (rad) between rotations, well-conditioned near 0 (arccos of the dot is not)."""
    q0 = q0 / np.linalg.norm(q0, axis=-1, keepdims=True)
    q1 = q1 / np.linalg.norm(q1, axis=-1, keepdims=True)
    q1 = np.where(np.sum(q0 * q1, axis=-1, keepdims=True) < 0, -q1, q1)
    return 4 * np.arctan2(np.linalg.norm(q0 - q1, axis=-1), np.linalg.norm(q0 + q1, axis=-1))


@pytest.fixture(scope=module_scope)
def looped(walk, tmp_path_factory):
    out = tmp_path_factory.mktemp("loop") / "loop.usda"
    return out, edit(walk, out, loop="auto")


def test_loop_auto_finds_one_or_two_strides(walk, looped):
    _, result = looped
    stride = _stride_frames(walk)
    assert 90 < stride < 260                      # the independent measure is sane
    cycles = result.loop["frames"] / stride
    assert min(abs(cycles - 1), abs(cycles - 2)) < 0.15, (result.loop, stride)


def test_a_loop_holds_each_pose_once_and_its_next_frame_would_be_its_first(looped, walk,
                                                                          tmp_path):
    """Played cyclically (as Blender sets up an action), the seam pose shows once: the
    cycle's last frame is not its first pose, and the frame after it, where a second cycle
    starts, is."""
    out, result = looped
    rot, times = _rotations(out)
    assert times[0] == result.loop["start"] and times[-1] == result.loop["end"]
    assert len(times) == result.loop["frames"] == result.loop["end"] - result.loop["start"] + 1
    assert _angles(rot[0], rot[-1]).max() > 1e-3
    twice = tmp_path / "twice.usda"
    edit(walk, twice, loop=(result.loop["start"], result.loop["end"]), cycles=2)
    rot2, times2 = _rotations(twice)
    p = result.loop["frames"]
    assert _angles(rot2[0], rot2[p]).max() < 1e-4
    pos, _ = _positions(twice, [times2[0], times2[p]])
    names = joint_names(_stage(twice))
    rel = pos - pos[:, names.index("root"):names.index("root") + 1]
    assert np.abs(rel[0] - rel[1]).max() < 1e-5 * 200


def _omega(rot):
    """(F-1, J, 3) rotation vectors of q[t+1]·q[t]⁻¹ (rad per frame), from (w, x, y, z)."""
    w0, v0 = rot[:-1, ..., :1], rot[:-1, ..., 1:]
    w1, v1 = rot[1:, ..., :1], rot[1:, ..., 1:]
    # q1 · conj(q0) in (w, x, y, z)
    w = w1 * w0 + np.sum(v1 * v0, axis=-1, keepdims=True)
    v = -w1 * v0 + w0 * v1 - np.cross(v1, v0)
    v = np.where(w < 0, -v, v)
    w = np.abs(w)
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(s > 1e-12, v / np.maximum(s, 1e-300) * 2 * np.arctan2(s, w), 2 * v)


def test_velocities_across_the_seam_vary_no_more_than_inside_the_cycle(looped, tmp_path, walk):
    """The measure: per joint, the change of angular velocity (rad/frame) from the frame
    into the seam to the frame out of it (the cycle played twice) is at most the largest
    frame-to-frame change of angular velocity inside the cycle."""
    out, result = looped
    twice = tmp_path / "twice.usda"
    edit(walk, twice, loop=(result.loop["start"], result.loop["end"]), cycles=2)
    rot, _ = _rotations(twice)
    p = result.loop["frames"]
    omega = _omega(rot)                                  # omega[t]: t -> t+1
    accel = np.linalg.norm(np.diff(omega, axis=0), axis=-1)   # accel[t]: omega[t+1]-omega[t]
    seam = accel[p - 1]                                  # (p-1 -> p) then (p -> p+1)
    inside = accel[:p - 1].max(axis=0)
    assert (seam <= inside + 1e-6).all(), np.flatnonzero(seam > inside + 1e-6)


def test_cycles_walk_on_by_the_same_travel_each_time(walk, looped, tmp_path):
    _, result = looped
    out = tmp_path / "three.usda"
    edit(walk, out, loop=(result.loop["start"], result.loop["end"]), cycles=3)
    stage = _stage(out)
    a, p = result.loop["start"], result.loop["frames"]
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (a, a + 3 * p - 1)
    starts = [a + k * p for k in range(3)]
    pos, _ = _positions(out, starts)
    root = joint_names(stage).index("root")
    steps = np.diff(pos[:, root], axis=0)
    travel = np.array(result.loop["travel"])
    assert np.linalg.norm(travel) > 100                  # a metre and more, in cm
    assert np.abs(steps - travel).max() < 1e-5 * _height(walk)
    rot, _ = _rotations(out)
    for k in range(1, 3):
        assert _angles(rot[0], rot[k * p]).max() < 1e-4


def test_a_loop_at_the_first_frame_closes_by_the_seam_difference(walk, tmp_path):
    out = tmp_path / "first.usda"
    result = edit(walk, out, loop=(1, 150), cycles=2)
    assert result.loop["method"] == "seam difference"
    rot, _ = _rotations(out)
    assert _angles(rot[0], rot[150]).max() < 1e-4      # frame 151, the second cycle's first


# --- contacts --------------------------------------------------------------------------------

@pytest.fixture(scope=module_scope)
def contacts(walk, tmp_path_factory):
    out = tmp_path_factory.mktemp("contacts") / "contacts.usda"
    return out, edit(walk, out, contacts=True)


def _contact_samples(path):
    stage = _stage(path)
    skel = next(p for p in stage.Traverse() if p.GetTypeName() == "Skeleton")
    times = _frames(stage)
    return {side: np.array([skel.GetAttribute(name).Get(t) for t in times], dtype=bool)
            for side, name in CONTACT_ATTRS.items()}


def _runs(on):
    edges = np.diff(np.concatenate([[0], on.astype(int), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1))


def test_left_and_right_contacts_alternate_through_the_walk(contacts):
    out, _ = contacts
    on = _contact_samples(out)
    spans = sorted([(s, side) for side in on for s, _e in _runs(on[side])])
    sides = [side for _s, side in spans]
    assert len(sides) >= 4
    assert all(a != b for a, b in zip(sides, sides[1:])), spans


def test_each_foot_touches_for_30_to_80_percent_of_a_stride(walk, contacts):
    out, _ = contacts
    on = _contact_samples(out)
    stride = _stride_frames(walk)
    for side, v in on.items():
        runs = _runs(v)
        inner = [(s, e) for s, e in runs if s > 0 and e < len(v) - 1]   # whole contacts
        assert inner, side
        for s, e in inner:
            assert 0.3 <= (e - s + 1) / stride <= 0.8, (side, s, e, stride)


def test_every_contact_frame_is_low_and_slow(walk, contacts):
    """Checked from UsdSkel's positions with the documented rule's quantities: a touching
    foot has a joint (ankle, ball or toe tip) within 3 cm of its ground (the lowest that
    joint gets within a second either side) moving slower than 0.3 m/s (over ±0.03 s)."""
    out, _ = contacts
    on = _contact_samples(out)
    pos, _ = _positions(out)
    mpu = 0.01
    names = joint_names(_stage(out))
    fps, k = 120, 4
    for side, prefix in (("left", "l"), ("right", "r")):
        js = [names.index(prefix + n) for n in ("foot", "toes", "toes_end")]
        p = pos[:, js] * mpu
        h = p[..., 1]
        ground = np.array([h[max(0, t - fps):t + fps + 1].min(axis=0) for t in range(len(h))])
        idx = np.arange(len(p))
        a, b = np.maximum(idx - k, 0), np.minimum(idx + k, len(p) - 1)
        speed = np.linalg.norm(p[b] - p[a], axis=-1) / ((b - a) / fps)[:, None]
        ok = ((h - ground < 0.03) & (speed < 0.3)).any(axis=1)
        assert ok[on[side]].all(), (side, np.flatnonzero(on[side] & ~ok)[:10])
        assert on[side].sum() > 0.3 * len(h)


def test_contacts_are_listed_by_inspect_and_marked_by_preview(contacts, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    out, result = contacts
    assert main(["inspect", str(out)]) == 0
    text = capsys.readouterr().out
    first = result.contacts["left"][0]
    assert "foot contacts" in text and f"{first[0]:g}-{first[1]:g}" in text
    from PIL import Image
    from mocap2usd.commands.preview import preview
    touching = first[0] + 10
    on = _contact_samples(out)
    start = _stage(out).GetStartTimeCode()
    neither = next(t for t in _frames(_stage(out))
                   if not on["left"][int(t - start)] and not on["right"][int(t - start)])

    def red(frame):
        png = tmp_path / f"f{frame:g}.png"
        preview(out, png, frames=[frame])
        rgb = np.asarray(Image.open(png).convert("RGB")).astype(int)
        rgb = rgb[rgb.shape[0] // 5:]           # below the legend, which shows the dot too
        return int(((rgb[..., 0] > 180) & (rgb[..., 1] < 80) & (rgb[..., 2] < 80)).sum())
    assert red(touching) > 10
    assert red(neither) == 0


# --- layers, provenance, refusals ------------------------------------------------------------

def test_the_source_is_untouched_and_the_layer_says_what_it_did(walk, tmp_path):
    before = walk.read_bytes()
    out = tmp_path / "all.usda"
    edit(walk, out, loop="auto", cycles=2, mirror=True, contacts=True, in_place="xz+yaw",
         root_motion=True)
    assert walk.read_bytes() == before
    stage = _stage(out)
    layer = stage.GetRootLayer()
    assert len(layer.subLayerPaths) == 1
    assert (out.parent / layer.subLayerPaths[0]).resolve() == walk.resolve()
    record = layer.customLayerData["mocap2usd"]["edit"]
    assert list(record["steps"]) == ["loop", "mirror", "contacts", "in_place"]
    assert record["loop"]["cycles"] == 2 and record["in_place"]["mode"] == "xz+yaw"
    import hashlib
    assert record["source_sha256"] == hashlib.sha256(before).hexdigest()
    assert not [f for f in validate_file(out) if f.is_error]


def test_an_edit_over_a_retime_edits_the_composed_motion(walk, tmp_path):
    from mocap2usd.commands.retime import retime
    fast = tmp_path / "fast.usda"
    retime(walk, fast, speed=2.0)
    out = tmp_path / "fast.inplace.usda"
    edit(fast, out, in_place="xz")
    pos, times = _positions(out)
    src, _ = _positions(fast, times)
    assert np.abs((pos - pos[:, :1]) - (src - src[:, :1])).max() < 1e-6 * _height(walk)
    stage = _stage(out)
    record = stage.GetRootLayer().customLayerData["mocap2usd"]
    assert "retime" not in record and record["edit"]["previous"]["operation"] == "retime"


def test_a_changed_source_is_caught_and_refresh_remakes_the_edit(tmp_path, capsys):
    src = tmp_path / "walk.usdc"
    convert(SAMPLE_ASF, SAMPLE_AMC, src)
    out = tmp_path / "mirror.usda"
    edit(src, out, mirror=True, contacts=True)
    assert not [f for f in validate_file(out) if f.is_error]
    convert(SAMPLE_ASF, SAMPLE_AMC, src, ConvertOptions(units="m"), force=True)
    errors = [f for f in validate_file(out) if f.is_error]
    assert any("StaleEdit" in f.validator and "edit --refresh" in f.message for f in errors)
    assert main(["edit", "--refresh", str(out)]) == 0
    capsys.readouterr()
    assert not [f for f in validate_file(out) if f.is_error]
    pos, times = _positions(out)
    again = tmp_path / "again.usda"
    edit(src, again, mirror=True, contacts=True)
    want, _ = _positions(again, times)
    assert np.abs(pos - want).max() == 0


@pytest.mark.parametrize("argv,words", [
    ([], "nothing to do"),
    (["--blend", "3"], "--blend"),
    (["--cycles", "2"], "--loop"),
    (["--root-motion"], "--in-place"),
    (["--yaw-smooth", "1", "--in-place"], "xz+yaw"),
    (["--mirror-map", "x.json"], "--mirror"),
    (["--feet", "lfoot,rfoot"], "--contacts"),
    (["--loop", "5:4"], "inside the take"),
    (["--loop", "1:2"], "at least 3"),
])
def test_unusable_options_exit_2_and_say_why(sample_take, tmp_path, capsys, argv, words):
    code = main(["edit", str(sample_take), "-o", str(tmp_path / "e.usda"), *argv])
    assert code == 2
    assert words in capsys.readouterr().err
    assert not (tmp_path / "e.usda").exists()


def test_edit_refuses_the_source_and_existing_files(sample_take, tmp_path):
    with pytest.raises(UsageError, match="source"):
        edit(sample_take, sample_take, mirror=True, force=True)
    out = tmp_path / "e.usda"
    out.write_text("keep")
    with pytest.raises(UsageError):
        edit(sample_take, out, mirror=True)
    assert out.read_text() == "keep"


def test_refresh_refuses_other_options(sample_take, tmp_path, capsys):
    out = tmp_path / "e.usda"
    edit(sample_take, out, mirror=True)
    assert main(["edit", "--refresh", str(out), "--mirror"]) == 2
    assert "--mirror" in capsys.readouterr().err
    with pytest.raises(Exception, match="not an edit layer"):
        refresh(sample_take)


def test_the_root_motion_prim_moves_with_the_source_on_the_sample(sample_take, tmp_path):
    out = tmp_path / "rm.usda"
    result = edit(sample_take, out, in_place="xz", root_motion=True)
    stage = _stage(out)
    xf = UsdGeom.Xformable(stage.GetPrimAtPath(result.root_motion))
    ops = [op.GetOpName() for op in xf.GetOrderedXformOps()]
    assert ops == ["xformOp:translate", "xformOp:rotateY"]
    t0, t1 = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    src, _ = _positions(sample_take, [t0, t1])
    moved = np.array(xf.GetOrderedXformOps()[0].Get(t1)) - np.array(
        xf.GetOrderedXformOps()[0].Get(t0))
    want = src[1, 0] - src[0, 0]
    want[1] = 0
    assert np.allclose(moved, want, atol=1e-4)
    assert isinstance(xf.GetOrderedXformOps()[0].Get(t1), Gf.Vec3d)


def test_a_layer_usd_cannot_save_is_an_error_naming_the_output_and_leaves_nothing(
        sample_take, tmp_path, monkeypatch):
    from pxr import Sdf
    from mocap2usd.errors import ConversionError
    monkeypatch.setattr(Sdf.Layer, "Save", lambda self, force=False: False)
    out = tmp_path / "e.usda"
    with pytest.raises(ConversionError) as e:
        edit(sample_take, out, mirror=True)
    assert str(e.value) == f"{out}: could not save the layer"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("kwargs", [
    dict(mirror=True, mirror_axis="x", contacts=True, feet=("lfoot", "rfoot"),
         in_place="xz+yaw", root_motion=True, yaw_smooth=0.25),
    dict(loop=(20, 150), blend=8, cycles=2, in_place="xz"),
    dict(loop="auto", mirror=True, contacts=True),
    dict(mirror=True, mirror_map="pairs.json"),
], ids=["mirror-contacts-yaw", "loop-blend-cycles", "auto-loop", "mirror-map"])
def test_an_edit_records_exactly_the_call_that_remakes_it(sample_take, tmp_path, kwargs):
    from mocap2usd.commands.edit import _recorded_call
    from mocap2usd.usd.layering import layer_record
    if "mirror_map" in kwargs:
        names = joint_names(_stage(sample_take))
        pairs = {n: "r" + n[1:] for n in names if n.startswith("l") and "r" + n[1:] in names}
        (tmp_path / "pairs.json").write_text(json.dumps({"pairs": pairs}))
        kwargs = {**kwargs, "mirror_map": (tmp_path / "pairs.json").resolve()}
    out = tmp_path / "e.usda"
    edit(sample_take, out, **kwargs)
    want = {"mirror_axis": "auto", **kwargs} if kwargs.get("mirror") else dict(kwargs)
    if "loop" in kwargs:
        want.setdefault("cycles", 1)
    if kwargs.get("in_place"):
        want.setdefault("root_motion", False)
        if kwargs["in_place"] == "xz+yaw":
            want.setdefault("yaw_smooth", 0.5)
    assert _recorded_call(layer_record(out, "edit"), out.parent) == want


def _seam_figure(path, cycle):
    """The loop played twice, from UsdSkel: the largest mean joint angular acceleration
    (|Δω| per frame step, mean over joints) across the seam over the 99th percentile
    inside the cycle; written here from the quaternions (w, x, y, z) UsdSkel returns."""
    rot, _ = _rotations(path)
    omega = _omega(rot)
    acc = np.linalg.norm(np.diff(omega, axis=0), axis=-1).mean(axis=-1)
    return acc[cycle - 2:cycle + 1].max() / np.percentile(acc[1:cycle - 3], 99)


def test_auto_loop_prefers_a_seam_no_harder_than_its_cycle(tmp_path):
    """On a dance the closest-ending window (0.5 s) hitches at its seam, 5× its cycle's
    own acceleration; auto takes the best window whose seam is within its cycle's range."""
    from mocap2usd.commands.edit import default_blend, find_loop, seam_ratio
    from mocap2usd.usd.take import read_take
    asf = data_path("cmu-usc-csci520/131-dance.asf")
    amc = sorted(asf.parent.glob("131_*.amc"))[0]
    take = tmp_path / "dance.usdc"
    convert(asf, amc, take)
    fig = read_take(_stage(take))
    a, b, _ = find_loop(fig)
    assert seam_ratio(fig, a, b, default_blend(fig, a, b)) > 2       # the check bites
    out = tmp_path / "d.usdc"
    result = edit(take, out, loop="auto")
    assert result.loop["seam"] <= 1.0 and not result.warnings
    twice = tmp_path / "twice.usdc"
    edit(take, twice, loop=(result.loop["start"], result.loop["end"]), cycles=2)
    assert _seam_figure(twice, result.loop["frames"]) <= 1.0 + 1e-6


def test_auto_loop_says_when_no_seam_is_smooth(walk, tmp_path, monkeypatch, capsys):
    from mocap2usd.commands import edit as edit_mod
    monkeypatch.setattr(edit_mod, "seam_ratio", lambda fig, a, b, blend: 2.0 + a / 1e7)
    capsys.readouterr()
    assert main(["edit", str(walk), "-o", str(tmp_path / "l.usdc"), "--loop", "auto"]) == 0
    err = capsys.readouterr().err
    assert f"{walk}: warning: --loop auto: no cycle of the " in err
    assert "turns at its seam within its own range; the smoothest, frames " in err
    assert "accelerates 2x its cycle's 99th percentile there (give the window with --loop " \
           "A:B, or a longer --blend)" in err


# --- plant -----------------------------------------------------------------------------------

def test_plant_holds_each_flat_foot_still_and_bends_only_the_legs(walk, tmp_path, capsys):
    from mocap2usd.motion.contacts import contact_intervals, flat_frames, foot_points
    from mocap2usd.usd.take import read_take
    out = tmp_path / "planted.usdc"
    assert main(["edit", str(walk), "-o", str(out), "--plant"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].startswith("plant: feet held through 3 flat contacts (lfoot), 2 flat "
                               "contacts (rfoot); root down by up to ")
    fig = read_take(_stage(walk), dtype=np.float32)
    points = foot_points(fig, mirror_pairs(fig.names, None)[1])
    flat = flat_frames(fig, points)
    times = list(np.arange(1.0, 518.0))
    got = np.array(joint_world(_stage(out), times))
    was = np.array(joint_world(_stage(walk), times))
    slid = 0.0
    for side in ("left", "right"):
        a = points[side][0]
        for lo, hi in contact_intervals(flat[side]):
            if hi - lo < 6:
                continue
            ground = got[lo:hi + 1, a, 3, [0, 2]]             # Y up: X and Z
            assert np.linalg.norm(ground - ground[0], axis=1).max() < 0.05    # cm
            before = was[lo:hi + 1, a, 3, [0, 2]]
            slid = max(slid, float(np.linalg.norm(before - before[0], axis=1).max()))
    assert slid > 0.5                                   # the capture's own skate: over 5 mm
    # the arms, spine and head turn exactly as captured
    names = joint_names(_stage(out))
    rot_got, _ = _rotations(out)
    rot_was, _ = _rotations(walk)
    for joint in ("lhumerus", "rradius", "thorax", "head"):
        j = names.index(joint)
        assert _angles(rot_got[:, j], rot_was[:, j]).max() < 1e-4, joint
    record = Sdf.Layer.FindOrOpen(str(out)).customLayerData["mocap2usd"]["edit"]
    assert list(record["steps"]) == ["plant"]
    assert dict(record["plant"]["contacts"]) == {"lfoot": 3, "rfoot": 2}
    assert not [f for f in validate_file(out) if f.severity == "error"]


def test_plant_of_feet_that_never_lie_flat_says_so(tmp_path, capsys):
    from conftest import SAMPLE_AMC, SAMPLE_ASF
    take = tmp_path / "t.usdc"
    convert(SAMPLE_ASF, SAMPLE_AMC, take)
    capsys.readouterr()
    assert main(["edit", str(take), "-o", str(tmp_path / "p.usdc"), "--plant"]) == 2
    assert capsys.readouterr().err == (
        f"mocap2usd edit: error: {take}: the feet never lie flat (heel and toe down at once): "
        f"there is nothing to --plant\n")
    assert main(["edit", str(take), "-o", str(tmp_path / "p.usdc"), "--plant",
                 "--mirror"]) == 0
    assert (f"{take}: warning: --plant: the feet never lie flat (heel and toe down at once), "
            f"so nothing was planted") in capsys.readouterr().err


def test_a_plant_layer_refreshes_to_itself(walk, tmp_path):
    out = tmp_path / "p.usdc"
    edit(walk, out, plant=True, feet=("lfoot", "rfoot"))
    before = out.read_bytes()
    refresh(out)
    assert out.read_bytes() == before


def _soles(take, source_take):
    """({side: (F,) the foot's lowest joint's height through UsdSkel}, {side: [(lo, hi)]}
    the source's flat contacts of 6 frames and more), for the CMU walk (Y up, cm)."""
    from mocap2usd.motion.contacts import contact_intervals, flat_frames, foot_points
    from mocap2usd.usd.take import read_take
    fig = read_take(_stage(source_take), dtype=np.float32)
    points = foot_points(fig, mirror_pairs(fig.names, None)[1])
    flat = flat_frames(fig, points)
    stage = _stage(take)
    times = list(np.arange(stage.GetStartTimeCode(), stage.GetEndTimeCode() + 0.5))
    world = np.array(joint_world(stage, times))
    lowest = {s: world[:, js, 3, 1].min(axis=1) for s, js in points.items()}
    spans = {s: [(lo, hi) for lo, hi in contact_intervals(flat[s]) if hi - lo >= 5]
             for s in points}
    return lowest, spans, flat


def _contact_heights(lowest, spans):
    return np.array([np.median(lowest[s][lo:hi + 1]) for s in spans for lo, hi in spans[s]])


def test_plant_stands_each_held_foot_on_one_floor_and_never_below_it(walk, tmp_path,
                                                                     capsys):
    """The CMU walk's captured floor drifts: its flat contacts stand 5 cm apart in height.
    Planted, every contact's sole (the foot's lowest joint, median over it) stands on one
    floor, the median height of the soles over the source's flat frames, and no frame's
    sole is more than the 1 mm slack below it."""
    out = tmp_path / "planted.usdc"
    assert main(["edit", str(walk), "-o", str(out), "--plant"]) == 0
    lines = capsys.readouterr().out.splitlines()
    record = Sdf.Layer.FindOrOpen(str(out)).customLayerData["mocap2usd"]["edit"]
    floor = record["plant"]["floor"]
    assert floor["request"] == "auto"
    assert lines[2].startswith(f"floor: soles held at height {floor['height']:.4g} (found "
                               f"from the flat frames); lifted off it: lfoot ")
    before, spans, flat = _soles(walk, walk)
    level = np.median(np.concatenate([before[s][flat[s]] for s in flat]))
    assert floor["height"] == pytest.approx(level, abs=1e-4)
    assert np.ptp(_contact_heights(before, spans)) > 5.0           # cm: the drift
    after, _, _ = _soles(out, walk)
    np.testing.assert_allclose(_contact_heights(after, spans), level, atol=0.15)
    assert min(v.min() for v in after.values()) >= level - 0.1 - 1e-3
    assert min(v.min() for v in before.values()) < level - 5.0     # it went 9 cm below
    assert floor["drift_max"] > 3.0           # the figure followed the floor down and up
    raised = {k: dict(v) for k, v in dict(floor["raised"]).items()}
    assert sorted(raised) == ["lfoot", "rfoot"] and all(v["frames"] > 0 for v in raised.values())


def _knee_bends(stage_path, legs):
    """{knee: (F,) degrees each knee bends from straight} through UsdSkel."""
    stage = _stage(stage_path)
    times = list(np.arange(stage.GetStartTimeCode(), stage.GetEndTimeCode() + 0.5))
    world = np.array(joint_world(stage, times))
    names = joint_names(stage)
    out = {}
    for hip, knee, ankle in legs:
        h, k, a = (world[:, names.index(j), 3, :3] for j in (hip, knee, ankle))
        thigh, shin = k - h, a - k
        cos = np.sum(thigh * shin, axis=1) / (np.linalg.norm(thigh, axis=1) *
                                              np.linalg.norm(shin, axis=1))
        out[knee] = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    return out


@pytest.mark.parametrize("name", ["07_05-walk", "131_04-dance"])
def test_the_floors_lift_comes_on_and_off_without_snapping_the_knee(name, tmp_path):
    """Where the floor lifts a foot (a toe sweeping 11 cm through it on the dance, a
    rolling sole's noise at a straight knee on the walk), the knee's bend changes by no
    more in a frame than the capture's does, +6° (it snapped by 13° and 8°)."""
    asf, amc = shared(name)
    take, out = tmp_path / "take.usdc", tmp_path / "planted.usdc"
    convert(asf, amc, take)
    edit(take, out, plant=True)
    legs = [("lfemur", "ltibia", "lfoot"), ("rfemur", "rtibia", "rfoot")]
    got, was = _knee_bends(out, legs), _knee_bends(take, legs)
    for knee in got:
        extra = np.abs(np.diff(got[knee])) - np.abs(np.diff(was[knee]))
        assert extra.max() < 6.0, (knee, extra.max(), extra.argmax())
    floor = Sdf.Layer.FindOrOpen(str(out)).customLayerData["mocap2usd"]["edit"]["plant"][
        "floor"]
    assert floor["ease_seconds"] == 0.03 and floor["touch_float_m"] == 0.005


def test_plant_gives_the_same_motion_block_by_block(walk):
    """The lift's easing looks at frames either side; worked on 100 frames at a time (a
    contact and a lift across each block's edge) the take is planted as in one piece."""
    from mocap2usd.commands.edit import plant_take
    from mocap2usd.motion.contacts import foot_points
    from mocap2usd.usd.take import read_take
    fig = read_take(_stage(walk), dtype=np.float64)
    points = foot_points(fig, mirror_pairs(fig.names, None)[1])
    whole, record = plant_take(fig, points)
    blocks, by_block = plant_take(fig, points, block=100)
    assert sum(v["frames"] for v in record["floor"]["raised"].values()) > 50
    np.testing.assert_allclose(blocks.rotations, whole.rotations, atol=1e-12)
    np.testing.assert_array_equal(blocks.translations, whole.translations)
    assert by_block == record


def test_plant_on_a_floor_of_a_given_height_or_on_none(walk, tmp_path):
    at5, none = tmp_path / "at5.usdc", tmp_path / "none.usdc"
    edit(walk, at5, plant=True, floor=5)
    before, spans, _ = _soles(walk, walk)
    after, _, _ = _soles(at5, walk)
    np.testing.assert_allclose(_contact_heights(after, spans), 5.0, atol=0.15)
    assert min(v.min() for v in after.values()) >= 5.0 - 0.1 - 1e-3
    record = Sdf.Layer.FindOrOpen(str(at5)).customLayerData["mocap2usd"]["edit"]["plant"]
    assert record["floor"]["request"] == 5.0 and record["floor"]["height"] == 5.0
    # none: the ankles are held where they stand, the contacts at the capture's heights
    result = edit(walk, none, plant=True, floor=None)
    assert "floor" not in result.plant
    held, _, _ = _soles(none, walk)
    np.testing.assert_allclose(_contact_heights(held, spans), _contact_heights(before, spans),
                               atol=0.5)
    made = none.read_bytes()
    refresh(none)                                 # and it refreshes as it was made
    assert none.read_bytes() == made


@pytest.mark.parametrize("argv, message", [
    (["--floor", "3"], "--floor goes with --plant"),
    (["--plant", "--floor", "low"], "--floor is a height, auto or none, not 'low'"),
    (["--plant", "--floor", "nan"], "--floor is a finite height, not nan"),
])
def test_floor_errors_name_the_flag(walk, tmp_path, capsys, argv, message):
    out = tmp_path / "x.usdc"
    assert main(["edit", str(walk), "-o", str(out), *argv]) == 2
    assert capsys.readouterr().err == f"mocap2usd edit: error: {message}\n"
    assert not out.exists()


def test_a_travelling_loops_root_motion_runs_on_across_cycles(walk, tmp_path):
    """Three cycles in place with --root-motion: the root-motion transform never jumps back
    at a seam (its step there is within the steps inside a cycle) and it travels three
    cycles' travel in all."""
    out = tmp_path / "rm.usdc"
    result = edit(walk, out, loop="auto", cycles=3, in_place="xz", root_motion=True)
    stage = _stage(out)
    attr = stage.GetPrimAtPath(result.root_motion).GetAttribute("xformOp:translate")
    times = attr.GetTimeSamples()
    path = np.array([attr.Get(t) for t in times])
    step = np.linalg.norm(np.diff(path, axis=0), axis=1)
    p = result.loop["frames"]
    inside = step[:p - 1]
    for k in (1, 2):
        assert step[k * p - 1] <= inside.max() * 1.05, (k, step[k * p - 1], inside.max())
    travel = np.array(result.loop["travel"])
    np.testing.assert_allclose(path[-1] - path[0] + (path[1] - path[0]), 3 * travel,
                               atol=0.02 * np.linalg.norm(travel))
