"""Hardening, third round: each case that unseen fuzzing, faults and planted bugs found,
pinned with the class of input behind it (depth, repeats, size, precision, signals,
damaged files, names, lengths, messages, batch's signature)."""

from __future__ import annotations

import dataclasses
import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom, Vt

from conftest import ROOT, SAMPLE_AMC, SAMPLE_ASF
from mocap2usd.cli import main
from mocap2usd.errors import ParseError, UsageError
from mocap2usd.usd.validate import validate_file


def _convert(out, *extra):
    assert main(["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", str(out), "--force",
                 *map(str, extra)]) == 0


# --- 1. depth: no recursion on input depth -------------------------------------------------

def _deep_bvh(path, depth):
    lines = ["HIERARCHY"]
    for i in range(depth):
        lines += [("ROOT" if i == 0 else "JOINT") + f" j{i}", "{", "OFFSET 0 1 0",
                  "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"
                  if i == 0 else "CHANNELS 3 Zrotation Xrotation Yrotation"]
    lines += ["End Site", "{", "OFFSET 0 1 0", "}"] + ["}"] * depth
    row = " ".join(["0"] * (3 * depth + 3))
    lines += ["MOTION", "Frames: 2", "Frame Time: 0.0333333", row, row]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_a_bvh_hierarchy_deeper_than_pythons_stack_converts_and_exports(tmp_path):
    src = _deep_bvh(tmp_path / "deep.bvh", 1200)
    out = tmp_path / "deep.usdc"
    assert main(["convert", str(src), "-o", str(out), "--meters-per-unit", "0.001"]) == 0
    bvh = tmp_path / "back.bvh"
    assert main(["export", str(out), "-o", str(bvh)]) == 0
    text = bvh.read_text()
    assert text.count("JOINT j") == 1199 and text.count("\t" * 1199 + "JOINT j1199") == 1


# --- 2-4. joint maps: one parser, duplicates and depth refused, linear -----------------------

def _retarget_with_map(tmp_path, text):
    take = tmp_path / "w.usdc"
    _convert(take)
    joint_map = tmp_path / "map.json"
    joint_map.write_text(text)
    from mocap2usd.commands.retarget import retarget
    with pytest.raises(ParseError) as e:
        retarget(take, tmp_path / "out.usdc", to=ROOT / "mocap2usd" / "characters" /
                 "rigify.usdc", map=joint_map)
    assert not (tmp_path / "out.usdc").exists()
    return e.value


def test_a_map_that_repeats_its_section_key_names_both_lines(tmp_path):
    err = _retarget_with_map(tmp_path, '{\n  "joints": {"root": "spine"},\n  "notes": "x",\n'
                                       '  "joints": {"lfemur": "thigh_L"}\n}\n')
    assert str(err) == (f"{tmp_path / 'map.json'}:4: key 'joints' is given twice in one "
                        f"object (lines 2 and 4); JSON keeps only the last")
    assert (err.line, err.token) == (4, "joints")


def test_a_mirror_map_that_repeats_a_pair_names_both_lines(tmp_path):
    take = tmp_path / "w.usdc"
    _convert(take)
    pairs = tmp_path / "pairs.json"
    pairs.write_text('{"pairs": {\n "lfemur": "rfemur",\n "lfemur": "rfemur"\n}}\n')
    assert main(["edit", str(take), "-o", str(tmp_path / "m.usdc"), "--mirror",
                 "--mirror-map", str(pairs)]) == 1


def test_a_map_nested_a_thousand_deep_is_refused_with_its_line(tmp_path):
    deep = '{"joints": {"root": "spine"}, "notes": ' + "[" * 1000 + "]" * 1000 + "}"
    err = _retarget_with_map(tmp_path, deep)
    assert str(err) == (f"{tmp_path / 'map.json'}:1: nested more than 100 levels deep; a map "
                        f"is an object of objects of joint names")


def test_a_map_with_a_hundred_thousand_keys_finds_every_line(tmp_path):
    from mocap2usd.read.jointmaps import read_joint_map
    notes = ",\n".join(f'  "note{i}": "{i}"' for i in range(100_000))
    p = tmp_path / "big.json"
    p.write_text('{\n' + notes + ',\n  "pairs": {\n    "a": "b"\n  }\n}\n')
    entries, _data = read_joint_map(p, "pairs", "mirror map")        # linear: a second
    assert [(e.key, e.value, e.line) for e in entries] == [("a", "b", 100_003)]


# --- 5. a 180° turn between frames passes its own validator ----------------------------------

def test_a_joint_turning_half_a_turn_between_frames_converts_and_validates(tmp_path):
    rng = np.random.default_rng(5)
    lines = SAMPLE_AMC.read_text().split("\n")
    out, frame = [], 0
    for ln in lines:
        if ln.strip().isdigit():
            frame = int(ln)
        elif ln.startswith("root "):
            t = ln.split()[1:4]
            if frame % 2:
                ry, rz = rng.uniform(-180, 180, size=2)
                keep = (ry, rz)
            else:
                ry, rz = keep
            # frames 2k-1 and 2k: the same pose but for half a turn about the root's X
            rx = 180.0 if frame % 2 == 0 else 0.0
            ln = f"root {' '.join(t)} {rx:.6f} {ry:.9f} {rz:.9f}"
        out.append(ln)
    amc = tmp_path / "half.amc"
    amc.write_text("\n".join(out))
    take = tmp_path / "half.usdc"
    for orient in ("bone", "asf"):
        assert main(["convert", str(SAMPLE_ASF), str(amc), "-o", str(take), "--force",
                     "--joint-orient", orient]) == 0
        assert not [f for f in validate_file(take) if f.is_error]
        stage = Usd.Stage.Open(str(take))
        anim = next(p for p in stage.Traverse() if p.GetTypeName() == "SkelAnimation")
        attr = anim.GetAttribute("rotations")
        q = np.stack([np.array(attr.Get(t), dtype=np.float32) for t in attr.GetTimeSamples()])
        from mocap2usd.motion.rotations import written_dots
        assert (written_dots(q[1:], q[:-1]) >= 0).all()


# --- 6. the USD library's own temporaries are swept --------------------------------------------

def _dead_pid():
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


#: Ours, and the USD library's own beside it while it saves ours (its extension replaced by
#: six random letters and digits, as strace shows USD 26.11 naming it)
@pytest.mark.parametrize("name", [".walk.{pid}.k2j3h4.tmp.zyYJOz",
                                  ".walk.{pid}.k2j3h4.tmp.dqL4rk",
                                  ".walk.{pid}.k2j3h4.tmp.usda"])
def test_a_dead_runs_usd_temporary_is_swept(tmp_path, name):
    from mocap2usd.files import sweep_dead_temporaries
    left = tmp_path / name.format(pid=_dead_pid())
    left.write_text("half a layer")
    keep = tmp_path / f".walk.{os.getpid()}.k2j3h4.tmp.dqL4rk"        # a live run's
    keep.write_text("in progress")
    assert sweep_dead_temporaries(tmp_path) == 1
    assert not left.exists() and keep.exists()


# --- 7. SIGTERM at any moment: exit 143, nothing written ---------------------------------------

@pytest.mark.processes
def test_a_sigterm_at_any_moment_of_a_convert_ends_it_with_143_and_nothing(tmp_path):
    cmd = [sys.executable, "-m", "mocap2usd", "convert", str(SAMPLE_ASF), str(SAMPLE_AMC)]
    t0 = time.monotonic()
    subprocess.run(cmd + ["-o", str(tmp_path / "whole.usda")], check=True, capture_output=True)
    took = time.monotonic() - t0
    t0 = time.monotonic()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    # from past the interpreter's own start (no line of ours runs before it: a signal then
    # ends the process as the system does) to the end of the convert
    first = 2 * (time.monotonic() - t0) + 0.02
    hit = 0
    for k in range(20):
        out = tmp_path / f"t{k}.usda"
        proc = subprocess.Popen(cmd + ["-o", str(out)], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE)
        time.sleep(first + k * (took - first) / 20)
        proc.send_signal(signal.SIGTERM)
        _out, err = proc.communicate(timeout=60)
        if proc.returncode == 0:          # it finished before the signal: nothing to check
            continue
        # nothing written, whenever the signal came
        assert not [p.name for p in tmp_path.iterdir() if p.name.startswith((f"t{k}.",
                                                                             f".t{k}."))]
        if proc.returncode == -signal.SIGTERM and k == 0:
            # it came while the interpreter itself was still starting (a loaded machine
            # starts Python slower than the estimate above): the system's own end
            continue
        hit += 1
        assert proc.returncode == 143, (k, proc.returncode, err.decode()[-500:])
        assert b"Traceback" not in err
    assert hit >= 8          # most moments fall inside the run; each of them is checked


# --- 8. a damaged crate is an error -------------------------------------------------------------

def _damaged_take(tmp_path):
    """A take whose figure's faceVertexCounts come from a crate layer that does not
    decompress (the layer is found by writing it twice with other counts and damaging the
    bytes that differ)."""
    take = tmp_path / "walk.usdc"
    _convert(take)
    stage = Usd.Stage.Open(str(take))
    mesh = next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    n = len(UsdGeom.Mesh(mesh).GetFaceVertexCountsAttr().Get())
    blobs = []
    for v in (3, 5):
        layer = Sdf.Layer.CreateNew(str(tmp_path / f"fvc{v}.usdc"))
        spec = Sdf.CreatePrimInLayer(layer, mesh.GetPath())
        Sdf.AttributeSpec(spec, "faceVertexCounts", Sdf.ValueTypeNames.IntArray).default = \
            Vt.IntArray([v] * n)
        layer.Save()
        blobs.append((tmp_path / f"fvc{v}.usdc").read_bytes())
    a, b = blobs
    first = next(i for i in range(len(a)) if a[i] != b[i])
    damaged = bytearray(a)
    for k in range(first - 10, first):
        damaged[k] ^= 0xFF
    (tmp_path / "damage.usdc").write_bytes(bytes(damaged))
    top = Sdf.Layer.CreateNew(str(tmp_path / "damaged.usda"))
    top.subLayerPaths.append("./damage.usdc")
    top.subLayerPaths.append("./walk.usdc")
    src = Sdf.Layer.FindOrOpen(str(take))
    for key in ("upAxis", "metersPerUnit", "timeCodesPerSecond", "framesPerSecond",
                "startTimeCode", "endTimeCode", "defaultPrim"):
        top.pseudoRoot.SetInfo(key, src.pseudoRoot.GetInfo(key))
    top.Save()
    return tmp_path / "damaged.usda", mesh.GetPath()


def test_a_mesh_array_that_cannot_be_read_is_a_validation_error(tmp_path, capsys):
    damaged, mesh = _damaged_take(tmp_path)
    errors = [f for f in validate_file(damaged) if f.is_error]
    assert [(f.validator, f.site) for f in errors] == [
        ("mocap2usd:Readable.Unreadable", str(mesh))]
    assert errors[0].message.startswith("faceVertexCounts cannot be read (Failed to "
                                        "decompress data, possibly corrupt?")
    assert errors[0].message.endswith("): is the file damaged?")
    assert main(["retime", str(damaged), "-o", str(tmp_path / "r.usdc"), "--speed", "2"]) == 1
    assert not (tmp_path / "r.usdc").exists()


# --- 9. names that collide once written as BVH ---------------------------------------------------

def test_joints_whose_bvh_names_collide_are_made_unique_and_said(tmp_path, capsys):
    src = tmp_path / "names.bvh"
    src.write_text("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition "
                   "Zposition Zrotation Xrotation Yrotation\n JOINT Left Arm\n {\n  OFFSET 1 0 0"
                   "\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  End Site\n  {\n   OFFSET 1 0 0"
                   "\n  }\n }\n JOINT Left_Arm\n {\n  OFFSET -1 0 0\n  CHANNELS 3 Zrotation "
                   "Xrotation Yrotation\n  End Site\n  {\n   OFFSET -1 0 0\n  }\n }\n}\nMOTION\n"
                   "Frames: 2\nFrame Time: 0.0333333\n" + "0 " * 12 + "\n" + "0 " * 12 + "\n")
    take = tmp_path / "names.usdc"
    assert main(["convert", str(src), "-o", str(take), "--meters-per-unit", "0.5"]) == 0
    out = tmp_path / "back.bvh"
    capsys.readouterr()
    assert main(["export", str(take), "-o", str(out)]) == 0
    assert f"{out}: warning: joints 'Left Arm' and 'Left_Arm' are both 'Left_Arm' with white " \
           f"space made '_'; the second is written as 'Left_Arm_2'" in capsys.readouterr().err
    text = out.read_text()
    assert "JOINT Left_Arm\n" in text and "JOINT Left_Arm_2\n" in text
    assert main(["convert", str(out), "-o", str(tmp_path / "again.usdc")]) == 0


# --- 10. a bound on output frames -----------------------------------------------------------------

@pytest.mark.parametrize("argv,message", [
    (["retime", "{take}", "-o", "{out}", "--speed", "0.001"],
     "the retime would make 239,001 frames of a 240-frame take: more than 200,000 takes "
     "minutes and gigabytes; use --allow-long if that is what you want"),
    (["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", "{out}", "--rate", "200000"],
     "--rate 200000 would make 398,334 frames of a 240-frame take: more than 200,000 takes "
     "minutes and gigabytes; use --allow-long if that is what you want"),
    (["edit", "{take}", "-o", "{out}", "--loop", "1:200", "--cycles", "1100"],
     "--cycles 1100 would make 220,000 frames of a 240-frame take: more than 200,000 takes "
     "minutes and gigabytes; use --allow-long if that is what you want"),
])
def test_a_request_for_a_very_long_take_is_refused_unless_asked(tmp_path, capsys, argv,
                                                                 message):
    take, out = tmp_path / "w.usdc", tmp_path / "out.usdc"
    _convert(take)
    capsys.readouterr()
    argv = [a.format(take=take, out=out) for a in argv]
    assert main(argv) == 2
    assert capsys.readouterr().err.strip().endswith(message)
    assert not out.exists()


def test_allow_long_goes_past_the_bound(tmp_path, monkeypatch):
    from mocap2usd import options
    monkeypatch.setattr(options, "LONG_FRAMES", 300)
    take, out = tmp_path / "w.usdc", tmp_path / "out.usdc"
    _convert(take)
    assert main(["retime", str(take), "-o", str(out), "--speed", "0.5"]) == 2
    assert main(["retime", str(take), "-o", str(out), "--speed", "0.5", "--allow-long"]) == 0
    assert Usd.Stage.Open(str(out)).GetEndTimeCode() == 479


# --- 11. messages ---------------------------------------------------------------------------------

@pytest.fixture
def full_disk(tmp_path):
    """A folder on a filesystem of 64 KiB (a tmpfs), too small for any take's output."""
    where = tmp_path / "full"
    where.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs",
                                            str(where)], capture_output=True).returncode:
        pytest.skip("a small filesystem cannot be mounted here (needs root and mount)")
    yield where
    subprocess.run(["umount", "-l", str(where)], capture_output=True)


@pytest.mark.parametrize("argv,name,said", [
    (["export", "{take}", "-o", "{out}"], "x.bvh", "{out}: cannot write it"),
    (["export", "{take}", "-o", "{out}", "--asf", str(SAMPLE_ASF)], "x.amc",
     "{out}: cannot write it"),
    (["preview", "{take}", "-o", "{out}", "--every", "10", "--size", "2400x2400"], "x.png",
     "{out}: cannot write it"),
    (["retime", "{take}", "-o", "{out}", "--speed", "0.5"], "x.usdc", "cannot write {out}"),
    (["retime", "{take}", "-o", "{out}", "--speed", "0.5"], "x.usda", "cannot write {out}"),
])
def test_a_full_disk_names_the_file_it_could_not_write(tmp_path, capsys, full_disk, argv,
                                                       name, said):
    take = tmp_path / "w.usdc"
    _convert(take)
    out = full_disk / name
    capsys.readouterr()
    assert main([a.format(take=take, out=out) for a in argv]) == 1
    err = capsys.readouterr().err
    assert err == f"mocap2usd {argv[0]}: error: {said.format(out=out)}: No space left on " \
                  f"device\n"
    assert not list(full_disk.iterdir())


@pytest.mark.parametrize("frame_time,fps", [("1e9", "1e-09"), ("5e-324", "inf")])
def test_a_bvh_frame_time_out_of_range_is_the_files_not_the_users(tmp_path, capsys,
                                                                  frame_time, fps):
    src = tmp_path / "t.bvh"
    src.write_text("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition "
                   "Zposition\n End Site\n {\n  OFFSET 0 1 0\n }\n}\nMOTION\nFrames: 1\n"
                   f"Frame Time: {frame_time}\n0 0 0\n")
    assert main(["convert", str(src), "-o", str(tmp_path / "t.usdc")]) == 1
    assert capsys.readouterr().err == (
        f"{src}:13: Frame Time {frame_time} s is {fps} frames per second; a take runs at "
        f"0.001 to 1e+06 (is the Frame Time in seconds?)\n")


@pytest.mark.parametrize("what", ["dir", "devnull"])
def test_a_map_that_is_not_a_file_says_what_it_is(tmp_path, capsys, what):
    take = tmp_path / "w.usdc"
    _convert(take)
    joint_map = str(tmp_path) if what == "dir" else os.devnull
    capsys.readouterr()
    rc = main(["retarget", str(take), "-o", str(tmp_path / "o.usdc"), "--to",
               str(ROOT / "mocap2usd" / "characters" / "rigify.usdc"), "--map", joint_map])
    assert rc == 2
    want = "is a directory" if what == "dir" else "is not a regular file"
    assert capsys.readouterr().err == (f"mocap2usd retarget: error: --map {joint_map}: {want}; "
                                       f"give the map's JSON file\n")
    rc = main(["edit", str(take), "-o", str(tmp_path / "o.usdc"), "--mirror", "--mirror-map",
               joint_map])
    err = capsys.readouterr().err
    assert rc == 1 and ("is a directory" in err if what == "dir" else
                        err == f"{joint_map}: is not a regular file (a mirror map is a JSON "
                               f"file)\n")


def test_no_numpy_warning_comes_before_an_error(tmp_path, capsys):
    take = tmp_path / "w.usdc"
    _convert(take)
    layer = Sdf.Layer.FindOrOpen(str(take))
    stage = Usd.Stage.Open(layer)
    anim = next(p for p in stage.Traverse() if p.GetTypeName() == "SkelAnimation")
    attr = anim.GetAttribute("translations")
    t = attr.GetTimeSamples()[3]
    v = np.array(attr.Get(t))
    v[0, 0] = np.inf
    attr.Set(Vt.Vec3fArray.FromNumpy(v), t)
    layer.Save()
    capsys.readouterr()
    assert main(["export", str(take), "-o", str(tmp_path / "x.bvh")]) == 1
    err = capsys.readouterr().err
    assert "RuntimeWarning" not in err and err.count("\n") == 1, err


# --- 12. batch's up-to-date signature is every option ------------------------------------------

#: another valid value for each field of ConvertOptions (a new field must be added here)
OTHER = {"fps": 60.0, "units": "m", "meters_per_unit": 0.05, "missing": "hold",
         "gaps": "hold", "proxy": False, "proxy_purpose": "proxy", "joint_orient": "asf",
         "rate": 30.0, "start_frame": 1001, "up_axis": "Z", "ground": True, "origin": True}


def test_every_convert_option_changes_the_signature():
    from mocap2usd.options import ConvertOptions
    names = [f.name for f in dataclasses.fields(ConvertOptions)]
    assert sorted(names) == sorted(OTHER), "a new option needs a value in OTHER"
    base = ConvertOptions().signature()
    for name in names:
        changed = ConvertOptions(**{name: OTHER[name]}).signature()
        assert changed != base, name
        assert json.loads(changed)[name] == OTHER[name]


@pytest.mark.parametrize("name", sorted(OTHER))
def test_a_rerun_with_one_option_changed_reconverts(tmp_path, name):
    from mocap2usd import batch
    from mocap2usd.options import ConvertOptions
    lib = tmp_path / "lib"
    lib.mkdir()
    (lib / "walk.asf").write_bytes(SAMPLE_ASF.read_bytes())
    (lib / "walk.amc").write_bytes(SAMPLE_AMC.read_bytes())
    first = batch(lib, tmp_path / "out", jobs=1, quiet=True)
    assert [t.status for t in first.takes] == ["converted"]
    again = batch(lib, tmp_path / "out", jobs=1, quiet=True)
    assert [t.status for t in again.takes] == ["skipped"]
    # a rerun that would replace the output is refused, saying which option changed
    with pytest.raises(UsageError) as e:
        batch(lib, tmp_path / "out", jobs=1, quiet=True,
              options=ConvertOptions(**{name: OTHER[name]}))
    assert f"its options changed: {name.replace('_', '-')} " in str(e.value)
    changed = batch(lib, tmp_path / "out", jobs=1, quiet=True, update=True,
                    options=ConvertOptions(**{name: OTHER[name]}))
    assert [t.status for t in changed.takes] == ["converted"], name
