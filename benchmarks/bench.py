"""mocap2usd benchmarks: throughput and ratios against the targets in the issues.

    python benchmarks/bench.py              # every section
    python benchmarks/bench.py read fk      # some sections

Sections: read (AMC reader vs a plain line-by-line Python reader), fk, convert (end to end,
split by stage), memory (peak RSS converting a 100,000-frame take in a child process),
retime (bake resampling and writing). Timings are best-of-N on one core; nothing here is
an assertion, the numbers are printed beside their targets.
"""

from __future__ import annotations

import argparse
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
    from mocap2usd.amc import parse_amc
except ImportError:
    sys.exit("benchmarks run against the installed package: pip install -e . first")

#: Every target in one place: (what, unit, value, higher is better). Printed, never asserted.
TARGETS = {
    "read": ("AMC reading", "frames/s", 50_000, True),
    "fk": ("forward kinematics", "frames/s", 200_000, True),
    "convert": ("convert end to end, no validation", "frames/s", 40_000, True),
    "memory": ("peak RSS, 100,000-frame convert", "MiB", 1024, False),
    "resample": ("retime bake resampling", "frames/s", 100_000, True),
    "resample+write": ("retime resampling + writing", "frames/s", 50_000, True),
    "scaling": ("batch scaling, 2 jobs over 1", "x", 1.8, True),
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
    """One result; ``target`` names an entry of TARGETS to compare against."""
    mark = ""
    if target is not None:
        _what, t_unit, goal, higher = TARGETS[target]
        ok = value >= goal if higher else value <= goal
        shown_goal = f"{goal:,.0f}" if goal >= 100 else f"{goal:g}"
        mark = f"   target {'>=' if higher else '<='} {shown_goal} {t_unit}: " + \
               ("met" if ok else "NOT MET")
    shown = f"{value:14,.0f}" if abs(value) >= 100 else f"{value:14.2f}"
    print(f"  {label:44s} {shown} {unit}{mark}")


def naive_read(data: bytes, skeleton):
    """What a plain Python reader does: split each line, floats into per-frame dicts."""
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
    names = [b.name for b in skeleton.bones if b.dofs]
    return np.array([[v for n in names for v in f[n]] for f in frames])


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
    line("mocap2usd reader", ours, "frames/s", "read")
    line("plain line-by-line Python reader", plain, "frames/s")
    print(f"  {'ratio':44s} {ours / plain:14.1f} x")


def section_fk():
    print("fk: forward kinematics of 135_06 (3261 frames, 31 bones)")
    skel = mocap2usd.read_asf(LONG_ASF)
    motion = mocap2usd.read_amc(LONG_AMC, skel)
    line("forward_kinematics", len(motion) / best_of(lambda: mocap2usd.forward_kinematics(motion)),
         "frames/s", "fk")


def section_convert():
    print("convert: 135_06 to .usdc in process (read + FK + author + save), one core")
    from mocap2usd.convert import convert
    with tempfile.TemporaryDirectory() as d:
        results = []
        for validate in (False, True):
            runs = []
            for i in range(5):
                out = Path(d) / f"t{validate}{i}.usdc"
                runs.append(convert(LONG_ASF, LONG_AMC, out, validate=validate))
            results.append(min(runs, key=lambda r: r.seconds))
        fast, checked = results
        line("end to end, without validation", fast.frames / fast.seconds, "frames/s",
             "convert")
        line("end to end, with validation (the default)", checked.frames / checked.seconds,
             "frames/s")
        labels = {"kinematics": "kinematics (FK, joint arrays, extents, proxy)"}
        for stage, secs in checked.timings.items():
            line(f"  stage {labels.get(stage, stage)}", checked.frames / secs, "frames/s")


def section_memory():
    print("memory: peak RSS converting a 100,000-frame take (135_06 repeated), child process")
    with tempfile.TemporaryDirectory() as d:
        amc = Path(d) / "long.amc"
        repeated_amc(LONG_AMC, 100_000, amc)
        code = ("import resource, time; import mocap2usd; "
                "t=time.perf_counter(); r = mocap2usd.convert(%r, %r, %r); "
                "print(r.frames, time.perf_counter()-t, "
                "resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)"
                % (str(LONG_ASF), str(amc), str(Path(d) / "long.usdc")))
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True).stdout.split()
        frames, secs, rss_kb = int(out[0]), float(out[1]), int(out[2])
        line("frames converted", frames, "frames")
        line("throughput", frames / secs, "frames/s")
        line("peak RSS", rss_kb / 1024, "MiB", "memory")


def section_retime():
    print("retime: bake a 10,000-frame take (135_06 repeated), key 2000:2300")
    from mocap2usd.convert import convert
    from mocap2usd.retime import retime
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
    from mocap2usd.batch import batch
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
        line("scaling, 2 jobs over 1", rates[2] / rates[1], "x", "scaling")
        tiny = Path(d) / "tiny"
        n = _library(tiny, 200, only="IK.amc")
        r = batch(tiny, Path(d) / "tiny-out", jobs=1, quiet=True)
        line(f"per-take overhead ({n} one-frame takes, --jobs 1)", r.seconds / n * 1000, "ms",
             "overhead")


SECTIONS = {"read": section_read, "fk": section_fk, "convert": section_convert,
            "memory": section_memory, "retime": section_retime,
            "batch": section_batch}


def main():
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sections", nargs="*", choices=[[]] + list(SECTIONS),
                        help="sections to run (default: all)")
    args = parser.parse_args()
    if not DATA.is_dir():
        sys.exit(f"benchmarks need the shared takes at {DATA}")
    for name in args.sections or SECTIONS:
        SECTIONS[name]()
        print()


if __name__ == "__main__":
    main()
