"""Fuzzing: seeded mutations of real takes and the sample; every case must end in exit 0, 1
or 2 with a message, never a traceback, never a file left behind on failure, never a take
holding a non-finite number.

    MOCAP2USD_FUZZ_SEED=N      base seed (printed on failure; default fixed)
    MOCAP2USD_FUZZ_CASES=N     how many source cases (default 2400; USD cases are a tenth)
    MOCAP2USD_FUZZ_ONLY=K      replay case K alone

Cases it found are kept in ``fuzz_regressions.json`` (source, seed, case, what went wrong)
and replayed first, so a fixed bug stays fixed.
"""

from __future__ import annotations

import json
import os
import random
from pathlib import Path

import numpy as np
import pytest

from mocap2usd.cli import main

from conftest import DATA, SAMPLE_AMC, SAMPLE_ASF, SHARED_TAKES

HERE = Path(__file__).resolve().parent
SEED = int(os.environ.get("MOCAP2USD_FUZZ_SEED", "20261213"))
CASES = int(os.environ.get("MOCAP2USD_FUZZ_CASES", "2400"))
ONLY = os.environ.get("MOCAP2USD_FUZZ_ONLY")
FRAMES = 8                      # takes are cut to their first frames: fast cases

ODD = ["nan", "inf", "-inf", "1e39", "-3.5e38", "1e308", "1e-320", "0", "-0", "1_0", "0x10",
       "1e", ".", "+", "--1", "1.2.3", "9" * 30, "\u00a01", "1\u2028", "١٢"]
BYTES = [b"\x00", b"\x1f", b"\x7f", b"\x85", b"\x0b", b"\x0c", b"\r", b"\t", b"\xa0",
         "\u00a0".encode(), "\u2028".encode(), b"\xff", b"#", b":", b"(", b")"]
FRAME_EDITS = ["dup", "skip", "back", "huge", "negative", "zero", "text"]


def _cut(amc: bytes, frames: int = FRAMES) -> bytes:
    """The header and the first ``frames`` frames of an AMC file."""
    lines = amc.split(b"\n")
    marks = [i for i, ln in enumerate(lines) if ln.strip().isdigit()]
    end = marks[frames] if len(marks) > frames else len(lines)
    return b"\n".join(lines[:end]) + b"\n"


def _sources() -> dict:
    out = {"sample": (SAMPLE_ASF.read_bytes(), _cut(SAMPLE_AMC.read_bytes()))}
    if DATA.is_dir():
        for name in ("07_05-walk", "punch_kick", "hdm05", "zeros"):
            asf, amc = SHARED_TAKES[name]
            out[name] = ((DATA / asf).read_bytes(), _cut((DATA / amc).read_bytes()))
    return out


def mutate(data: bytes, rng: random.Random, amc: bool) -> tuple:
    """(mutated bytes, what was done)."""
    kind = rng.choice(["flip", "truncate", "delete", "duplicate", "swap", "number", "byte"] +
                      (["frame"] * 2 if amc else []))
    lines = data.split(b"\n")
    if kind == "flip":
        b = bytearray(data)
        for _ in range(rng.randint(1, 4)):
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
        return bytes(b), kind
    if kind == "truncate":
        return data[:rng.randrange(len(data))], kind
    i = rng.randrange(len(lines))
    if kind == "delete":
        del lines[i]
    elif kind == "duplicate":
        lines.insert(i, lines[i])
    elif kind in ("swap", "number"):
        toks = lines[i].split()
        if len(toks) >= 2:
            a, c = rng.randrange(len(toks)), rng.randrange(len(toks))
            if kind == "swap":
                toks[a], toks[c] = toks[c], toks[a]
            else:
                toks[max(a, 1) if len(toks) > 1 else a] = rng.choice(ODD).encode()
            lines[i] = b" ".join(toks)
    elif kind == "byte":
        ln = lines[i]
        at = rng.randrange(len(ln) + 1)
        lines[i] = ln[:at] + rng.choice(BYTES) + ln[at:]
    elif kind == "frame":
        marks = [k for k, ln in enumerate(lines) if ln.strip().isdigit()]
        if marks:
            k = rng.choice(marks)
            n = int(lines[k])
            edit = rng.choice(FRAME_EDITS)
            kind += f":{edit}"
            lines[k] = {"dup": str(n - 1), "skip": str(n + 2), "back": str(n - 2),
                        "huge": str(2 ** 63 + n), "negative": str(-n), "zero": "0",
                        "text": f"{n}a"}[edit].encode()
    return b"\n".join(lines), kind


def _check(code, out, err, what):
    assert code in (0, 1, 2), f"{what}: exit {code}\n{err}"
    assert "Traceback" not in err, f"{what}: a traceback\n{err}"
    if code == 0:
        assert out is None or out.exists(), f"{what}: exit 0 without its output"
    else:
        assert err.strip(), f"{what}: exit {code} without a message"
        assert out is None or not out.exists(), f"{what}: exit {code} left {out}"


def _run(argv, capsys, what=""):
    try:
        code = main([str(a) for a in argv])
    except SystemExit as e:              # argparse's own exits
        code = e.code
    except Exception as e:               # a traceback: say how to replay it
        raise AssertionError(f"{what}: {type(e).__name__}: {e}") from e
    cap = capsys.readouterr()
    return code, cap.err + cap.out      # validate and inspect report findings on stdout


def _finite_take(path) -> bool:
    from pxr import Usd
    stage = Usd.Stage.Open(str(path))
    for prim in stage.Traverse():
        for attr in prim.GetAttributes():
            if not attr.HasAuthoredValue():
                continue
            for t in attr.GetTimeSamples() or [None]:
                v = attr.Get(t) if t is not None else attr.Get()
                if v is None or isinstance(v, (str, bool)):
                    continue
                try:
                    arr = np.asarray(v, dtype=np.float64)
                except (TypeError, ValueError):
                    continue
                if arr.size and not np.isfinite(arr).all():
                    return False
    return True


def _cases(sources):
    regressions = json.loads((HERE / "fuzz_regressions.json").read_text())
    picked = [(r["source"], r["seed"], r["case"]) for r in regressions
              if r.get("kind", "source") == "source" and r["source"] in sources]
    names = sorted(sources)
    for k in range(CASES):
        if ONLY is not None and str(k) != ONLY:
            continue
        picked.append((names[k % len(names)], SEED, k))
    return list(dict.fromkeys(picked))


def test_mutated_takes_end_in_a_message_or_a_finite_take(tmp_path, capsys):
    sources = _sources()
    seen = {}
    for n, (name, seed, k) in enumerate(_cases(sources)):
        rng = random.Random(f"{seed}:{k}")
        asf, amc = sources[name]
        on_asf = rng.random() < 0.25
        data, kind = mutate(asf if on_asf else amc, rng, amc=not on_asf)
        asf_b, amc_b = (data, amc) if on_asf else (asf, data)
        d = tmp_path / f"c{n}"
        d.mkdir()
        (d / "s.asf").write_bytes(asf_b)
        (d / "m.amc").write_bytes(amc_b)
        out = d / "t.usdc"
        argv = ["convert", d / "s.asf", d / "m.amc", "-o", out]
        if rng.random() < 0.2:
            argv += rng.choice([["--missing", "hold"], ["--missing", "rest"],
                                ["--gaps", "interpolate"], ["--rate", "24"],
                                ["--up-axis", "Z", "--ground"]])
        what = (f"case {k} of seed {seed} on {name} ({'asf' if on_asf else 'amc'} {kind}); "
                f"replay: MOCAP2USD_FUZZ_SEED={seed} MOCAP2USD_FUZZ_ONLY={k}")
        code, err = _run(argv, capsys, what)
        _check(code, out, err, what)
        if code == 0 and n % 10 == 0:
            assert _finite_take(out), f"{what}: a take with a non-finite number"
        seen[code] = seen.get(code, 0) + 1
    # the mutations reach both sides: some takes still convert, most inputs are refused
    assert seen.get(0, 0) > 0 and seen.get(1, 0) > 0, seen


def _usd_mutate(data: bytes, rng: random.Random) -> bytes:
    b = bytearray(data)
    kind = rng.choice(["flip", "truncate", "zero"])
    if kind == "truncate":
        return bytes(b[:rng.randrange(len(b))])
    for _ in range(rng.randint(1, 8)):
        i = rng.randrange(len(b))
        b[i] = 0 if kind == "zero" else b[i] ^ (1 << rng.randrange(8))
    return bytes(b)


@pytest.mark.parametrize("ext", [".usda", ".usdc"])
def test_damaged_usd_files_end_in_a_message(tmp_path, capsys, ext):
    from mocap2usd import convert, retime
    take = tmp_path / f"take{ext}"
    convert(SAMPLE_ASF, SAMPLE_AMC, take)
    late = tmp_path / f"late{ext}"
    retime(take, late, keys=[(100, 110)])
    originals = {"take": take.read_bytes(), "late": late.read_bytes()}
    regressions = json.loads((HERE / "fuzz_regressions.json").read_text())
    cases = [(r["seed"], r["case"]) for r in regressions
             if r.get("kind") == "usd" and r.get("ext") == ext]
    cases += [(SEED, k) for k in range(max(CASES // 10, 20))
              if ONLY is None or str(k) == ONLY]
    for seed, k in dict.fromkeys(cases):
        rng = random.Random(f"usd:{seed}:{ext}:{k}")
        which = rng.choice(sorted(originals))
        d = tmp_path / f"u{seed}-{k}"
        d.mkdir()
        broken_take = d / f"take{ext}"
        broken_take.write_bytes(originals["take"])
        target = d / f"{which}{ext}"
        if which == "late":
            target.write_bytes(originals["late"])
        target.write_bytes(_usd_mutate(target.read_bytes(), rng))
        what = (f"USD case {k} of seed {seed} ({which}{ext}); replay: "
                f"MOCAP2USD_FUZZ_SEED={seed} MOCAP2USD_FUZZ_ONLY={k}")
        command = rng.choice(["validate", "inspect", "retime", "preview"])
        out = None
        argv = [command, target]
        if command == "retime":
            out = d / "again.usda"
            argv += ["-o", out, "--speed", "2"]
        elif command == "preview":
            pytest.importorskip("matplotlib")
            out = d / "p.png"
            argv += ["-o", out, "--frames", "1,50"]
        code, err = _run(argv, capsys, what)
        _check(code, out, err if code else "", what)
