"""mocap2usd benchmarks: throughput and ratios against the targets in the issues.

    python benchmarks/bench.py              # every section but million
    python benchmarks/bench.py read fk      # some sections
    python benchmarks/bench.py process --amc2bvh /path/to/amc2bvh

Sections: read (AMC reader vs a plain line-by-line Python reader), fk, convert (end to end,
split by stage, against a plain per-frame Python reader + FK, and validation's share),
process (the whole ``mocap2usd convert`` command against the C converter amc2bvh, when
given), memory (wall time and peak RSS of every command, FBX export and FBX convert among
them, on a 100,000-frame take, each in its own child process), million (the same at 1,000,000 frames: minutes, and needs ~4 GB
of disk and several GB of memory), retime (bake resampling and writing, validation's
share), batch. Timings are best-of-N on one core; nothing here is an assertion, the
numbers are printed beside their targets.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "data"
LONG_ASF = DATA / "cmu-usc-csci520" / "135-martialArts.asf"
LONG_AMC = DATA / "cmu-usc-csci520" / "135_06-martialArts.amc"

try:        # the installed package (pip install -e .), not a path hack
    import mocap2usd
    from mocap2usd.read.amc import parse_amc
except ImportError:
    sys.exit("benchmarks run against the installed package: pip install -e . first")

#: Every target in one place: (what, unit, value, higher is better). Printed, never asserted.
TARGETS = {
    "read": ("AMC reading", "frames/s", 50_000, True),
    "fk": ("forward kinematics", "frames/s", 200_000, True),
    "convert": ("convert end to end, no validation", "frames/s", 40_000, True),
    "plain": ("convert with validation over a plain per-frame reader + FK", "x", 25, True),
    "share": ("validation's share of the command", "%", 15, False),
    "amc2bvh": ("whole-process convert over amc2bvh, same take", "x", 3.5, False),
    "memory": ("peak RSS, 100,000-frame convert", "MiB", 1024, False),
    "million": ("peak RSS, 1,000,000-frame convert", "MiB", 4096, False),
    "resample": ("retime bake resampling", "frames/s", 100_000, True),
    "resample+write": ("retime resampling + writing", "frames/s", 50_000, True),
    "scaling": ("batch scaling, 2 jobs over 1", "x", 1.8, True),
    "library": ("batch of the shared takes, --jobs 1, over a shell loop of amc2bvh", "x", 2.5,
                False),
    "wall/convert": ("a command's wall time over convert's, same take, per output frame",
                     "x", 1.0, False),
    "peak/convert": ("a command's peak RSS over convert's, per output frame", "x", 1.0, False),
    "overhead": ("batch per-take overhead", "ms", 50, False),
}


def best_of(fn, n=7):
    best = float("inf")
    for _ in range(n):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def line(label, value, unit, target=None):
    """One result; ``target`` names an entry of TARGETS to compare against. Returns
    whether it met it (None without a target)."""
    mark, ok = "", None
    if target is not None:
        _what, t_unit, goal, higher = TARGETS[target]
        ok = value >= goal if higher else value <= goal
        shown_goal = f"{goal:,.0f}" if goal >= 100 else f"{goal:g}"
        mark = f"   target {'>=' if higher else '<='} {shown_goal} {t_unit}: " + \
               ("met" if ok else "NOT MET")
    shown = f"{value:14,.0f}" if abs(value) >= 100 else f"{value:14.2f}"
    print(f"  {label:44s} {shown} {unit}{mark}")
    return ok


def why_not(text):
    """Say why the row above missed its target (the floors measured beside it)."""
    print(f"    why not met: {text}")


def naive_read(data: bytes, skeleton):
    """What a plain Python reader does: split each line, floats into per-frame dicts
    (:func:`naive_read_frames`), then one (F, C) array."""
    frames = naive_read_frames(data)
    names = [b.name for b in skeleton.bones if b.dofs]
    return np.array([[v for n in names for v in f[n]] for f in frames])


def _rotation(axis: str, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    m = np.eye(3)
    m[i, i] = m[j, j] = c
    m[i, j], m[j, i] = -s, s
    return m


def naive_fk(frames: list, skeleton) -> np.ndarray:
    """What a plain Python FK does (AMCParser's way): per frame, per bone, 3x3 matrices
    from the dof angles, ``G = G_parent · C · M · C⁻¹``, ``end = start + length · G · d``.
    ``frames`` are naive_read's per-frame dicts; returns (F, B, 3) bone ends."""
    from mocap2usd.motion.kinematics import axis_matrices
    c = axis_matrices(skeleton)
    c_inv = np.transpose(c, (0, 2, 1))
    root_dofs = skeleton.bones[0].dofs
    out = np.empty((len(frames), len(skeleton.bones), 3))
    for f, frame in enumerate(frames):
        world, ends = [], []
        for b, bone in enumerate(skeleton.bones):
            values = frame.get(bone.name, [])
            m = np.eye(3)
            start = np.zeros(3)
            for dof, v in zip(root_dofs if b == 0 else bone.dofs, values):
                if dof[0] == "r":              # dofs apply in the order listed
                    m = _rotation(dof[1], np.radians(v)) @ m
                elif b == 0:
                    start["xyz".index(dof[1])] = v
            g = c[b] @ m @ c_inv[b]
            if bone.parent >= 0:
                g = world[bone.parent] @ g
                start = ends[bone.parent]
            world.append(g)
            ends.append(start + bone.length * (g @ bone.direction))
        out[f] = ends
    return out


def naive_read_frames(data: bytes) -> list:
    """naive_read's per-frame dicts (bone name -> list of floats)."""
    frames = []
    cur = None
    for raw in data.decode("latin-1").splitlines():
        toks = raw.split()
        if not toks or toks[0].startswith((":", "#")):
            continue
        if len(toks) == 1 and toks[0].isdigit():
            cur = {}
            frames.append(cur)
        else:
            cur[toks[0]] = [float(x) for x in toks[1:]]
    return frames


def repeated_amc(path: Path, frames: int, out: Path):
    """Write an AMC of ``frames`` frames by repeating the frames of ``path``."""
    text = path.read_text(encoding="latin-1").split("\n")
    head_end = next(i for i, ln in enumerate(text) if ln.strip().isdigit())
    header = text[:head_end]
    blocks, cur = [], None
    for ln in text[head_end:]:
        if ln.strip().isdigit():
            cur = []
            blocks.append(cur)
        elif ln.strip():
            cur.append(ln)
    with open(out, "w", encoding="latin-1") as fh:
        fh.write("\n".join(header) + "\n")
        for f in range(frames):
            fh.write(f"{f + 1}\n")
            fh.write("\n".join(blocks[f % len(blocks)]) + "\n")


def section_read():
    print("read: AMC 135_06 (3261 frames), one core")
    skel = mocap2usd.read_asf(LONG_ASF)
    data = LONG_AMC.read_bytes()
    n = len(parse_amc(data, skel))
    ours = n / best_of(lambda: parse_amc(data, skel))
    plain = n / best_of(lambda: naive_read(data, skel), n=3)
    ok = line("mocap2usd reader", ours, "frames/s", "read")
    line("plain line-by-line Python reader", plain, "frames/s")
    print(f"  {'ratio':44s} {ours / plain:14.1f} x")
    if not ok:
        why_not(f"the reader is {ours / plain:.1f}x the plain reader measured beside it "
                f"(2.5x, 83,500 frames/s, on this machine on 2026-12-13): the rate follows "
                f"the machine's speed that day, the ratio stays")


def section_fk():
    print("fk: forward kinematics of 135_06 (3261 frames, 31 bones)")
    skel = mocap2usd.read_asf(LONG_ASF)
    motion = mocap2usd.read_amc(LONG_AMC, skel)
    line("forward_kinematics", len(motion) / best_of(lambda: mocap2usd.forward_kinematics(motion)),
         "frames/s", "fk")


def _author_floor(path: Path, frames: int, joints: int) -> None:
    """The least a take's writing can cost: precomputed rotations, translations and
    extents written through the Sdf API (one SetTimeSample per attribute and frame, in one
    ChangeBlock) and saved as .usdc, nothing else."""
    from pxr import Sdf, Vt
    rng = np.random.default_rng(0)
    rot = rng.normal(size=(frames, joints, 4)).astype(np.float32)
    trans = rng.normal(size=(frames, joints, 3)).astype(np.float32)
    ext = rng.normal(size=(frames, 2, 3)).astype(np.float32)
    if path.exists():
        path.unlink()
    layer = Sdf.Layer.CreateNew(str(path))
    prim = Sdf.CreatePrimInLayer(layer, "/t/a")
    T = Sdf.ValueTypeNames
    specs = [(Sdf.AttributeSpec(prim, "rotations", T.QuatfArray).path, Vt.QuatfArray, rot),
             (Sdf.AttributeSpec(prim, "translations", T.Float3Array).path, Vt.Vec3fArray,
              trans),
             (Sdf.AttributeSpec(prim, "extent", T.Float3Array).path, Vt.Vec3fArray, ext)]
    with Sdf.ChangeBlock():
        for spec, kind, values in specs:
            for f in range(frames):
                layer.SetTimeSample(spec, float(f), kind.FromNumpy(values[f]))
    layer.Save()


def section_convert():
    print("convert: 135_06 to .usdc in process (read + FK + author + save), one core")
    from mocap2usd.commands.convert import convert
    skel = mocap2usd.read_asf(LONG_ASF)
    data = LONG_AMC.read_bytes()
    with tempfile.TemporaryDirectory() as d:
        results = []
        for validate in (False, True):
            runs = []
            for i in range(5):
                out = Path(d) / f"t{validate}{i}.usdc"
                runs.append(convert(LONG_ASF, LONG_AMC, out, validate=validate))
            results.append(min(runs, key=lambda r: r.seconds))
        fast, checked = results
        fast_ok = line("end to end, without validation", fast.frames / fast.seconds,
                       "frames/s", "convert")
        line("end to end, with validation (the default)", checked.frames / checked.seconds,
             "frames/s")
        labels = {"kinematics": "kinematics (FK, joint arrays, extents, proxy)"}
        for stage, secs in checked.timings.items():
            line(f"  stage {labels.get(stage, stage)}", checked.frames / secs, "frames/s")
        if not line("validation's share of convert", 100 * checked.timings["validate"] /
                    checked.seconds, "%", "share"):
            why_not(f"validation reads every sample back through USD "
                    f"({checked.frames / checked.timings['validate']:,.0f} frames/s) to check "
                    f"what was written; its time is per sample, as the writing's is")
        floor = best_of(lambda: _author_floor(Path(d) / "floor.usdc", fast.frames,
                                              fast.joints), n=5)
        line("authoring floor: the same arrays through Sdf alone", fast.frames / floor,
             "frames/s")
        line("  convert (no validation) over that floor", fast.seconds / floor, "x")
        if not fast_ok:
            stages = {k: v for k, v in checked.timings.items() if k != "validate"}
            slowest = max(stages, key=stages.get)
            why_not(f"writing the arrays through Sdf alone runs at {fast.frames / floor:,.0f} "
                    f"frames/s (one SetTimeSample per sample); reading, FK and the rest come "
                    f"on top of it, the largest stage being {slowest} "
                    f"({fast.frames / stages[slowest]:,.0f} frames/s)")
    ours = mocap2usd.forward_kinematics(mocap2usd.read_amc(LONG_AMC, skel)).ends
    plain_ends = naive_fk(naive_read_frames(data)[:200], skel)
    agree = float(np.abs(plain_ends - ours[:200]).max())
    plain = best_of(lambda: naive_fk(naive_read_frames(data), skel), n=2)
    line("plain per-frame Python reader + FK", checked.frames / plain, "frames/s")
    print(f"  {'  (its bone ends agree with ours within':44s} {agree:14.1e} ASF units)")
    if not line("convert with validation over it", plain / checked.seconds, "x", "plain"):
        goal = TARGETS["plain"][2]
        why_not(f"{goal}x would need {goal * checked.frames / plain:,.0f} frames/s end to "
                f"end, validation included; writing the same arrays through Sdf alone (the "
                f"authoring floor, nothing read, no FK) takes "
                f"{100 * goal * floor / plain:.0f}% of that budget by itself, which leaves "
                f"{100 * (plain / goal - floor) / checked.seconds:.0f}% of convert's "
                f"present time for reading, FK and validation (they take "
                f"{100 * (checked.seconds - floor) / checked.seconds:.0f}% now)")


def _peak(args) -> tuple:
    """(seconds, peak RSS MiB) of ``args`` run in its own process."""
    code = ("import resource, subprocess, sys, time; t = time.perf_counter(); "
            "p = subprocess.run(sys.argv[1:], capture_output=True, text=True); "
            "s = time.perf_counter() - t; "
            "sys.stderr.write(p.stderr[-800:]); "
            "print(p.returncode, s, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")
    proc = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True,
                          text=True, check=True)
    rc, secs, kb = proc.stdout.split()
    if int(rc):
        raise RuntimeError(f"{' '.join(map(str, args))}: exit {rc}: {proc.stderr.strip()}")
    return float(secs), int(kb) / 1024


def _read_floor_code(take: Path) -> list:
    """A child's command: open ``take`` and read every joint sample of it in bulk (as
    every command that reads a take does first), nothing else."""
    return [sys.executable, "-c",
            "import sys, numpy as np; from mocap2usd.usd.stage import open_stage; "
            "from mocap2usd.usd.take import read_take; "
            "read_take(open_stage(sys.argv[1]), dtype=np.float32)", str(take)]


def _write_floor_code(path: Path, frames: int, joints: int) -> list:
    """A child's command: :func:`_author_floor` of ``frames`` x ``joints`` into ``path``."""
    return [sys.executable, "-c",
            f"import sys; sys.path.insert(0, {str(HERE)!r}); import bench; "
            f"from pathlib import Path; bench._author_floor(Path(sys.argv[1]), {frames}, "
            f"{joints})", str(path)]


#: Why a command's row is above convert's, for the rows that are: printed under the row
#: with the floors measured beside it (reading the take, writing its output through Sdf).
WHY = {
    "retime --speed 0.5 (bake, twice the frames)":
        "it writes twice convert's frames and USD's Sdf writing is per sample",
    "retime --key (bake, same length)":
        "it holds the source stage's samples (USD's own copy, as read) beside the baked "
        "ones it writes",
    "edit --contacts":
        "it reads the whole take (USD's copy of every sample while reading) to find the "
        "feet's contacts",
    "edit --loop 1000:1400":
        "the whole take is read for a window of it (the source's extent pad is measured "
        "over every frame)",
    "edit --mirror":
        "it reads the whole take and writes every joint anew (the reading and writing "
        "floors together), with every joint's positions for the extents",
    "edit --plant (the floor's lift eased)":
        "it composes the feet's joints twice (flat frames, then contacts), the whole "
        "figure three more times a block at a time (the floor's heights, the IK and the "
        "lift, the extents' positions), and holds the take's rotations and translations "
        "twice (as read, and the planted copy it writes); the lift's easing itself costs "
        "nothing measurable (10.1 s before it and with it at 100,000 frames); the peak "
        "was 779 MiB before the positions and the sign pass stopped being held in float64",
    "retarget onto Rigify":
        "it composes the source's joints twice (the lift's pass, then the placing) and "
        "its feet once more (contacts and stance), places the character's 159 joints a "
        "block at a time (the 27 animated and all they hang from as transforms, the "
        "fingers and face as points for the extent), turns the planted legs by IK and "
        "decomposes the 27 to local transforms: about as much numpy again as convert's "
        "whole run, above the floors",
    "export BVH":
        "two passes over the take (the figure's size and the joints whose offset moves, "
        "then the channels) and numbers formatted as text",
    "export AMC":
        "the take decomposed to the skeleton's degrees of freedom and formatted as text, "
        "one Python format per bone line",
    "convert FBX (the export above)":
        "an FBX take carries each joint's constant offset as channels (as BVH does), so "
        "its FK moves every joint (convert's AMC FK moves the root alone); the reader "
        "decompresses the file's arrays (zlib), about as long as the AMC reader's parse",
    "validate": "it reads every sample back through USD and checks it, a block at a time",
    "retime --mode clips --speed 0.5":
        "USD lists a clip's time samples in time proportional to knots x samples",
    "retime --mode offset --speed 0.5":
        "the source's samples are read through the layer offset, one USD read per sample",
    "export FBX": "the take decomposed to Euler curves per joint and packed as binary FBX",
    "inspect": "it reads the whole take to report its frames, joints and contacts",
    "preview (8 frames)": "it reads the take and draws with matplotlib, whose import is "
                          "part of its time",
}
#: Rows whose command reads no take (its floor is the writing alone).
READS_NO_TAKE = {"convert FBX (the export above)"}
#: Rows whose command writes no take (its floor is the reading alone).
WRITES_NO_TAKE = {"validate", "inspect", "preview (8 frames)", "export BVH", "export AMC",
                  "export FBX"}


def section_process():
    print("process: the whole 'mocap2usd convert' command on 135_06 (best of 7)")
    cmd = [sys.executable, "-m", "mocap2usd", "convert", str(LONG_ASF), str(LONG_AMC)]
    with tempfile.TemporaryDirectory() as d:
        ours = min(_peak(cmd + ["-o", str(Path(d) / "t.usdc"), "--force"])[0]
                   for _ in range(7))
        floor_python = min(_peak([sys.executable, "-c", "pass"])[0] for _ in range(7))
        floor_imports = min(_peak([sys.executable, "-c", "import numpy; from pxr import Sdf, "
                                   "Usd, UsdGeom, UsdSkel, UsdValidation, Vt"])[0]
                            for _ in range(7))
        line("mocap2usd convert (with validation)", ours * 1000, "ms")
        line("  of which: python starting", floor_python * 1000, "ms")
        line("  of which: python + importing numpy and pxr", floor_imports * 1000, "ms")
        if AMC2BVH is None:
            print("  amc2bvh: skipped (no binary given: --amc2bvh PATH or MOCAP2USD_AMC2BVH; "
                  "build thcopeland/amc2bvh with its own Makefile)")
            return
        theirs = min(_peak([AMC2BVH, LONG_ASF, LONG_AMC, "-o", Path(d) / "t.bvh"])[0]
                     for _ in range(7))
        line("amc2bvh (C, writes BVH)", theirs * 1000, "ms")
        ok = line("mocap2usd convert over amc2bvh", ours / theirs, "x", "amc2bvh")
        line("  python + numpy + pxr alone over amc2bvh", floor_imports / theirs, "x")
        if not ok:
            why_not(f"starting Python and importing numpy and pxr is "
                    f"{floor_imports / theirs:.1f}x amc2bvh's whole run by itself; the "
                    f"{(ours - floor_imports) * 1000:.0f} ms above that floor is reading, "
                    f"FK, authoring and validating ({(ours - floor_imports) / theirs:.1f}x "
                    f"amc2bvh)")


def _runs(cli: list, d: Path, amc: Path, take: Path, frames: int, target: str) -> list:
    """[(label, command, output frames, target or None)]: the commands of ``memory`` and
    ``million`` on the take ``take`` (converted from ``amc``), outputs in ``d``; the first is
    convert, the others are measured beside it."""
    half = frames // 2
    rigify = Path(__file__).resolve().parents[1] / "mocap2usd" / "characters" / "rigify.usdc"
    return [("convert", cli + ["convert", LONG_ASF, amc, "-o", take], frames, target),
            ("validate", cli + ["validate", take], frames, None),
            ("retime --key (bake, same length)",
             cli + ["retime", take, "-o", Path(d) / "k.usdc", "--key",
                    f"{half}:{half + 100}"], frames, None),
            ("retime --speed 0.5 (bake, twice the frames)",
             cli + ["retime", take, "-o", Path(d) / "s.usdc", "--speed", "0.5",
                    "--allow-long"], 2 * frames - 1, None),
            ("retime --mode clips --speed 0.5",
             cli + ["retime", take, "-o", Path(d) / "c.usdc", "--speed", "0.5",
                    "--mode", "clips", "--allow-long"], 2 * frames - 1, None),
            ("retime --mode offset --speed 0.5",
             cli + ["retime", take, "-o", Path(d) / "o.usdc", "--speed", "0.5",
                    "--mode", "offset", "--allow-long"], 2 * frames - 1, None),
            ("edit --contacts",
             cli + ["edit", take, "-o", Path(d) / "e.usdc", "--contacts"], frames, None),
            ("edit --loop 1000:1400",
             cli + ["edit", take, "-o", Path(d) / "l.usdc", "--loop", "1000:1400"], 401,
             None),
            ("edit --mirror",
             cli + ["edit", take, "-o", Path(d) / "m.usdc", "--mirror"], frames, None),
            ("edit --plant (the floor's lift eased)",
             cli + ["edit", take, "-o", Path(d) / "pl.usdc", "--plant"], frames, None),
            ("retarget onto Rigify",
             cli + ["retarget", take, "-o", Path(d) / "r.usdc", "--to", rigify, "--map",
                    "cmu-rigify"], frames, None),
            ("export BVH", cli + ["export", take, "-o", Path(d) / "x.bvh"], frames, None),
            ("export AMC", cli + ["export", take, "-o", Path(d) / "x.amc", "--asf",
                                  LONG_ASF], frames, None),
            ("export FBX", cli + ["export", take, "-o", Path(d) / "x.fbx"], frames, None),
            ("convert FBX (the export above)",
             cli + ["convert", Path(d) / "x.fbx", "-o", Path(d) / "f.usdc"], frames, None),
            ("inspect", cli + ["inspect", take], frames, None),
            ("preview (8 frames)", cli + ["preview", take, "-o", Path(d) / "p.png"],
             frames, None)]


def _memory(frames: int, target: str):
    print(f"memory: wall time and peak RSS of each command on a {frames:,}-frame take "
          f"(135_06 repeated), each in its own process, beside convert's")
    cli = [sys.executable, "-m", "mocap2usd"]
    with tempfile.TemporaryDirectory() as d:
        amc = Path(d) / "long.amc"
        repeated_amc(LONG_AMC, frames, amc)
        take = Path(d) / "long.usdc"
        _s, idle = _peak([sys.executable, "-c", "import mocap2usd.commands.convert"])
        runs = _runs(cli, Path(d), amc, take, frames, target)
        line("python importing mocap2usd.commands.convert", idle, "MiB")
        base = None
        floors = {}

        def floor(out_frames):
            """(seconds, MiB) of reading the take and of writing ``out_frames`` frames
            of its joints through Sdf alone, each in its own process."""
            if "read" not in floors:
                floors["read"] = _peak(_read_floor_code(take))
            if out_frames not in floors:
                floors[out_frames] = _peak(_write_floor_code(Path(d) / "floor.usdc",
                                                             out_frames, joints))
            return floors["read"], floors[out_frames]

        joints = None
        for label, args, out_frames, goal in runs:
            try:
                secs, peak = _peak(args)
            except RuntimeError as e:
                print(f"  {label}: failed: {e}")
                continue
            line(f"{label}: peak", peak, "MiB", goal)
            per_frame = (peak - idle) * 1024 * 1024 / out_frames
            line(f"  per frame above the import (/{out_frames:,})", per_frame, "bytes")
            line("  time", secs, "s")
            if base is None:
                base = (secs, per_frame, peak)
                from pxr import Usd, UsdSkel
                stage = Usd.Stage.Open(str(take))
                joints = len(next(UsdSkel.Skeleton(p) for p in stage.Traverse()
                                  if p.IsA(UsdSkel.Skeleton)).GetJointsAttr().Get())
                del stage
                (r_s, r_m), (w_s, w_m) = floor(frames)
                line("  floor: reading the take alone (open, every sample in bulk)", r_s,
                     "s")
                line("    its peak", r_m, "MiB")
                line(f"  floor: writing {frames:,} frames x {joints} joints through Sdf "
                     f"alone", w_s, "s")
                line("    its peak", w_m, "MiB")
                continue
            met = True
            if target == "million":
                # the cap at a million frames, twice it for a result twice as long
                capped = peak * frames / max(out_frames, frames)
                line("  peak under the cap (scaled by output frames)", capped, "MiB",
                     "million")
                met = capped <= TARGETS["million"][2]
            # output frames counted: a result twice as long may take twice as long
            wall = secs / base[0] * frames / max(out_frames, frames)
            line("  wall time over convert's (per output frame when longer)", wall, "x",
                 "wall/convert")
            # a command that writes more frames may use as much per output frame
            mem = (per_frame / base[1]) if out_frames > frames else peak / base[2]
            line("  peak over convert's (per output frame when longer)", mem, "x",
                 "peak/convert")
            met = met and wall <= TARGETS["wall/convert"][2] and \
                mem <= TARGETS["peak/convert"][2]
            if not met:
                why = WHY.get(label) or "no reason recorded for this row"
                (r_s, r_m), (w_s, w_m) = floor(out_frames)
                parts = []
                if label in READS_NO_TAKE:
                    r_s, r_m = 0.0, 0.0
                else:
                    parts.append(f"reading the take {r_s:.1f} s / {r_m:,.0f} MiB")
                if label in WRITES_NO_TAKE:
                    w_s, w_m = 0.0, 0.0
                else:
                    parts.append(f"writing {out_frames:,} frames through Sdf {w_s:.1f} s / "
                                 f"{w_m:,.0f} MiB")
                why_not(why)
                print(f"    its floor, measured: {', '.join(parts)}: "
                      f"{(r_s + w_s) / base[0]:.2f}x convert's time, "
                      f"{max(r_m, w_m) / base[2]:.2f}x its peak; the command spends "
                      f"{max(0.0, secs - r_s - w_s):.1f} s above it")


def section_memory():
    _memory(100_000, "memory")


def section_million():
    _memory(1_000_000, "million")


def section_retime():
    print("retime: bake a 10,000-frame take (135_06 repeated), key 2000:2300")
    from mocap2usd.commands.convert import convert
    from mocap2usd.commands.retime import retime
    with tempfile.TemporaryDirectory() as d:
        amc = Path(d) / "long.amc"
        repeated_amc(LONG_AMC, 10_000, amc)
        take = Path(d) / "long.usdc"
        convert(LONG_ASF, amc, take)
        runs = [retime(take, Path(d) / f"r{i}.usdc", keys=[(2000, 2300)]) for i in range(3)]
        best = min(runs, key=lambda r: r.seconds)
        for stage, secs in best.timings.items():
            line(f"stage {stage}", best.frames / secs, "frames/s",
                 "resample" if stage == "resample" else None)
        line("resample + write", best.frames / (best.timings["resample"] +
                                                best.timings["write"]), "frames/s",
             "resample+write")
        line("end to end (open, analyse, bake, save, validate)", best.frames / best.seconds,
             "frames/s")
        if not line("validation's share of retime",
                    100 * best.timings["validate"] / best.seconds, "%", "share"):
            why_not(f"validation reads the written layer back through USD "
                    f"({best.frames / best.timings['validate']:,.0f} frames/s), while the "
                    f"bake itself is numpy ({best.frames / best.timings['resample']:,.0f} "
                    f"frames/s), so the same read is a larger share of a cheaper command "
                    f"than of convert")


def _library(root: Path, copies: int, only=None):
    """A synthetic library: every shared take (or only ``only``) copied ``copies`` times."""
    import shutil
    n = 0
    for i in range(copies):
        for folder in sorted(p for p in DATA.iterdir() if p.is_dir()):
            amcs = [a for a in folder.glob("*.amc") if only is None or a.name == only]
            if not amcs:
                continue
            dest = root / f"{folder.name}-{i:03d}"
            dest.mkdir(parents=True)
            for f in folder.iterdir():
                if f.suffix.lower() in (".asf",) or f in amcs:
                    shutil.copy(f, dest / f.name)
            if not list(folder.glob("*.asf")):
                shutil.copy(DATA / "cmu-usc-csci520" / "07-walk.asf", dest / "07.asf")
            n += len(amcs)
    return n


def section_batch():
    print("batch: a synthetic library (every shared take copied 17 times), --jobs 1 and 2")
    from mocap2usd.commands.batch import batch
    with tempfile.TemporaryDirectory() as d:
        lib = Path(d) / "lib"
        takes = _library(lib, 17)
        rates = {}
        for jobs in (1, 2):
            r = batch(lib, Path(d) / f"out{jobs}", jobs=jobs, quiet=True)
            assert r.ok, [t.error for t in r.takes if t.error]
            rates[jobs] = r.frames / r.seconds
            line(f"--jobs {jobs}: {takes} takes, {r.frames:,} frames", r.frames / r.seconds,
                 "frames/s")
            line(f"--jobs {jobs}: takes", r.count("converted") / r.seconds, "takes/s")
        if not line("scaling, 2 jobs over 1", rates[2] / rates[1], "x", "scaling"):
            why_not(f"{os.cpu_count()} cores here; two workers scale only as far as a "
                    f"second core is free (another job on it shows as this ratio)")
        tiny = Path(d) / "tiny"
        n = _library(tiny, 200, only="IK.amc")
        r = batch(tiny, Path(d) / "tiny-out", jobs=1, quiet=True)
        line(f"per-take overhead ({n} one-frame takes, --jobs 1)", r.seconds / n * 1000, "ms",
             "overhead")


#: The shared Acclaim takes (ASF, AMC), as their README lists them.
SHARED_PAIRS = [
    ("cmu-fairmotion/01.asf", "cmu-fairmotion/01_01.amc"),
    ("cmu-fairmotion/11.asf", "cmu-fairmotion/11_01.amc"),
    ("cmu-usc-csci520/07-walk.asf", "cmu-usc-csci520/07_05-walk.amc"),
    ("cmu-usc-csci520/09-run.asf", "cmu-usc-csci520/09_06-run.amc"),
    ("cmu-usc-csci520/131-dance.asf", "cmu-usc-csci520/131_04-dance.amc"),
    ("cmu-usc-csci520/135-martialArts.asf", "cmu-usc-csci520/135_06-martialArts.amc"),
    ("cmu-roboschool/12.asf", "cmu-roboschool/02_01.amc"),
    ("nctu-case/Skeleton.asf", "nctu-case/punch_kick.amc"),
    ("nctu-case/Skeleton.asf", "nctu-case/running.amc"),
    ("nctu-case/Skeleton.asf", "nctu-case/IK.amc"),
    ("cmu-usc-csci520/07-walk.asf", "dm-control/zeros.amc"),
    ("hdm05/HDM_dg.asf", "hdm05/HDM_dg_06-03_03_120.amc"),
]


def section_library():
    print(f"library: the {len(SHARED_PAIRS)} shared Acclaim takes as one batch (whole "
          f"'mocap2usd batch' process, best of 3) beside a shell loop of amc2bvh")
    with tempfile.TemporaryDirectory() as d:
        lib = Path(d) / "lib"
        for i, (asf, amc) in enumerate(SHARED_PAIRS):
            folder = lib / f"t{i:02d}"
            folder.mkdir(parents=True)
            (folder / Path(amc).name).write_bytes((DATA / amc).read_bytes())
            (folder / Path(asf).name).write_bytes((DATA / asf).read_bytes())
        cli = [sys.executable, "-m", "mocap2usd", "batch", lib, "--quiet", "--force"]
        ours = {}
        for jobs in (1, 2):
            ours[jobs] = min(_peak(cli + ["-o", Path(d) / f"out{jobs}", "--jobs", str(jobs)])[0]
                             for _ in range(3))
            line(f"batch --jobs {jobs}", ours[jobs], "s")
        line("scaling, 2 jobs over 1 (a small library: process start counts)",
             ours[1] / ours[2], "x")
        floor = min(_peak([sys.executable, "-c", "import numpy; from pxr import Sdf, Usd, "
                           "UsdGeom, UsdSkel, UsdValidation, Vt"])[0] for _ in range(3))
        line("  of which: python + importing numpy and pxr (once)", floor, "s")
        if AMC2BVH is None:
            print("  amc2bvh: skipped (no binary given: --amc2bvh PATH or MOCAP2USD_AMC2BVH)")
            return
        script = "; ".join(f"{AMC2BVH} {DATA / asf} {lib / f't{i:02d}' / Path(amc).name} -o "
                           f"{Path(d) / f'a{i}.bvh'}" for i, (asf, amc) in enumerate(SHARED_PAIRS))
        theirs = min(_peak(["sh", "-c", script])[0] for _ in range(3))
        line("a shell loop of amc2bvh over the same takes", theirs, "s")
        ok = line("batch --jobs 1 over the amc2bvh loop", ours[1] / theirs, "x", "library")
        line("  the import floor alone over the amc2bvh loop", floor / theirs, "x")
        if not ok:
            why_not(f"the one process's start and imports are {floor / theirs:.2f}x the "
                    f"whole amc2bvh loop; the {ours[1] - floor:.2f} s above it is "
                    f"{(ours[1] - floor) / len(SHARED_PAIRS) * 1000:.0f} ms per take of "
                    f"reading, FK, authoring and validating "
                    f"({(ours[1] - floor) / theirs:.1f}x the loop)")


SECTIONS = {"read": section_read, "fk": section_fk, "convert": section_convert,
            "process": section_process, "memory": section_memory, "retime": section_retime,
            "batch": section_batch, "library": section_library, "million": section_million}
DEFAULT = [k for k in SECTIONS if k != "million"]
AMC2BVH = None


def main():
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sections", nargs="*", choices=[[]] + list(SECTIONS),
                        help="sections to run (default: all but million)")
    parser.add_argument("--amc2bvh", metavar="PATH",
                        default=os.environ.get("MOCAP2USD_AMC2BVH"),
                        help="an amc2bvh binary (thcopeland/amc2bvh, built with its own "
                             "Makefile) to time beside the whole convert command "
                             "(default: $MOCAP2USD_AMC2BVH; skipped when neither is given)")
    args = parser.parse_args()
    if not DATA.is_dir():
        sys.exit(f"benchmarks need the shared takes at {DATA}")
    global AMC2BVH
    if args.amc2bvh:
        if not os.access(args.amc2bvh, os.X_OK):
            sys.exit(f"--amc2bvh {args.amc2bvh}: not an executable file")
        AMC2BVH = args.amc2bvh
    for name in args.sections or DEFAULT:
        SECTIONS[name]()
        print()


if __name__ == "__main__":
    main()
