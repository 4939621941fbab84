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


# --- BVH and joint maps ------------------------------------------------------------------------

BVH_EDITS = ["nest", "channels", "frames", "frame_time", "name", "brace"]


def _bvh_sources() -> dict:
    out = {}
    if DATA.is_dir():
        for name in ("mixamo-freebvh.bvh", "mocapbank.bvh"):
            text = (DATA / "bvh" / name).read_bytes()
            head, _, motion = text.partition(b"MOTION")
            rows = motion.split(b"\n")
            # the first few frames, with the frame count that says so
            body = [r for r in rows[3:] if r.strip()][:FRAMES]
            out[name] = head + b"MOTION\nFrames: " + str(len(body)).encode() + b"\n" + \
                rows[2] + b"\n" + b"\n".join(body) + b"\n"
    return out


def mutate_bvh(data: bytes, rng: random.Random) -> tuple:
    """(mutated BVH bytes, what was done): the generic mutations, or one that knows BVH
    (a deeper hierarchy, odd channel lists, frame counts and times, clashing names)."""
    if rng.random() < 0.5:
        return mutate(data, rng, amc=False)
    edit = rng.choice(BVH_EDITS)
    lines = data.split(b"\n")
    joints = [i for i, ln in enumerate(lines) if ln.strip().startswith(b"JOINT")]
    if edit == "nest" and joints:
        # a chain of extra joints under one of them: depth past Python's recursion limit
        i = rng.choice(joints)
        depth = rng.choice([3, 50, 1100])
        chain = []
        for d in range(depth):
            chain += [b"JOINT deep%d" % d, b"{", b"OFFSET 0 1 0",
                      b"CHANNELS 3 Zrotation Xrotation Yrotation"]
        chain += [b"End Site", b"{", b"OFFSET 0 1 0", b"}"] + [b"}"] * depth
        lines[i + 2:i + 2] = chain
    elif edit == "channels":
        k = next((i for i, ln in enumerate(lines) if ln.strip().startswith(b"CHANNELS")), 0)
        lines[k] = rng.choice([b"CHANNELS 3 Xrotation Xrotation Yrotation", b"CHANNELS -1",
                               b"CHANNELS 2 Zrotation", b"CHANNELS 3 Wrotation a b",
                               b"CHANNELS 99999999999999999999 Zrotation"])
    elif edit == "frames":
        k = next((i for i, ln in enumerate(lines) if ln.startswith(b"Frames")), 0)
        lines[k] = b"Frames: " + rng.choice([b"0", b"-3", b"1e3", b"99999999", b"2"])
    elif edit == "frame_time":
        k = next((i for i, ln in enumerate(lines) if ln.startswith(b"Frame Time")), 0)
        lines[k] = b"Frame Time: " + rng.choice([b"1e9", b"5e-324", b"0", b"-0.03", b"nan",
                                                 b"inf", b"0.0333333 0.1"])
    elif edit == "name" and len(joints) >= 2:
        a, b = rng.sample(joints, 2)
        name = lines[a].split(None, 1)[1] if len(lines[a].split(None, 1)) > 1 else b"x"
        lines[b] = lines[b].split(b"JOINT")[0] + b"JOINT " + rng.choice(
            [name, name.replace(b"_", b" "), name + b" ", b"a b\tc"])
    elif edit == "brace":
        k = rng.randrange(len(lines))
        lines.insert(k, rng.choice([b"{", b"}", b"}}", b"{ }"]))
    return b"\n".join(lines), f"bvh:{edit}"


def _mutated_takes(tmp_path, capsys, sources: dict, mutate, kind: str) -> None:
    """Seeded damage to each of ``sources`` ({name: bytes} of one kind, "bvh" or "fbx"),
    converted: a message, or a finite take that exports to the same kind and reads back.
    Both outcomes must be seen."""
    names = sorted(sources)
    seen = {}
    for k in range(max(CASES // 8, 40)):
        if ONLY is not None and str(k) != ONLY:
            continue
        rng = random.Random(f"{kind}:{SEED}:{k}")
        name = names[k % len(names)]
        data, edit = mutate(sources[name], rng)
        d = tmp_path / f"{kind[0]}{k}"
        d.mkdir()
        (d / f"m.{kind}").write_bytes(data)
        out = d / "t.usdc"
        what = (f"{kind.upper()} case {k} of seed {SEED} on {name} ({edit}); replay: "
                f"MOCAP2USD_FUZZ_SEED={SEED} MOCAP2USD_FUZZ_ONLY={k}")
        code, err = _run(["convert", d / f"m.{kind}", "-o", out, "--quiet"], capsys, what)
        _check(code, out, err, what)
        if code == 0:
            assert _finite_take(out), f"{what}: a non-finite take"
            back = d / f"back.{kind}"
            code2, err2 = _run(["export", out, "-o", back, "--quiet"], capsys,
                               what + " (export)")
            _check(code2, back, err2, what + " (export)")
            if code2 == 0:          # what we export, we read
                again = d / "again.usdc"
                code3, err3 = _run(["convert", back, "-o", again, "--quiet"], capsys,
                                   what + " (again)")
                assert code3 == 0, f"{what}: our own {kind.upper()} does not read back\n{err3}"
        seen[code] = seen.get(code, 0) + 1
    assert seen.get(0, 0) > 0 and seen.get(1, 0) > 0, seen


def test_mutated_bvh_ends_in_a_message_or_a_take_that_exports(tmp_path, capsys):
    sources = _bvh_sources()
    if not sources:
        pytest.skip(f"shared test data not found at {DATA}")
    _mutated_takes(tmp_path, capsys, sources, mutate_bvh, "bvh")


MAP_EDITS = ["dup_section", "dup_key", "deep", "truncate", "not_object", "value", "empty",
             "bytes", "list"]


def mutate_map(text: str, rng: random.Random) -> tuple:
    edit = rng.choice(MAP_EDITS)
    if edit == "dup_section":
        return text.rstrip().rstrip("}") + ', "notes": 1, "joints": {"root": "spine"}}', edit
    if edit == "dup_key":
        return text.replace('"lfemur":', '"lfemur": "thigh_L", "lfemur":', 1), edit
    if edit == "deep":
        n = rng.choice([150, 1200])
        return text.rstrip().rstrip("}") + ', "notes": ' + "[" * n + "]" * n + "}", edit
    if edit == "truncate":
        return text[:rng.randrange(len(text))], edit
    if edit == "not_object":
        return rng.choice(["[]", "3", '"joints"', "null"]), edit
    if edit == "value":
        return text.replace('"thigh_L"', rng.choice(["3", "null", '""', "[]", '{"a": 1}']),
                            1), edit
    if edit == "empty":
        return rng.choice(["", "   \n", "{}", '{"joints": {}}']), edit
    if edit == "bytes":
        i = rng.randrange(len(text))
        return text[:i] + rng.choice(["\x00", "\ufeff", "\\", '"', "\u2028"]) + text[i:], edit
    return text.replace('"joints": {', '"joints": [{', 1).rstrip().rstrip("}") + "]}", edit


def test_mutated_joint_maps_end_in_a_message(tmp_path, capsys):
    from mocap2usd import convert
    take = tmp_path / "walk.usdc"
    convert(SAMPLE_ASF, SAMPLE_AMC, take)
    shipped = (HERE.parent / "mocap2usd" / "maps" / "cmu-rigify.json").read_text()
    character = HERE.parent / "mocap2usd" / "characters" / "rigify.usdc"
    seen = {}
    for k in range(max(CASES // 40, 30)):
        if ONLY is not None and str(k) != ONLY:
            continue
        rng = random.Random(f"map:{SEED}:{k}")
        text, kind = mutate_map(shipped, rng)
        d = tmp_path / f"m{k}"
        d.mkdir()
        (d / "map.json").write_text(text, encoding="utf-8")
        out = d / "hero.usdc"
        what = (f"map case {k} of seed {SEED} ({kind}); replay: MOCAP2USD_FUZZ_SEED={SEED} "
                f"MOCAP2USD_FUZZ_ONLY={k}")
        if rng.random() < 0.5:
            argv = ["retarget", take, "-o", out, "--to", character, "--map", d / "map.json"]
        else:
            (d / "pairs.json").write_text(text.replace('"joints"', '"pairs"'),
                                          encoding="utf-8")
            argv = ["edit", take, "-o", out, "--mirror", "--mirror-map", d / "pairs.json"]
        code, err = _run(argv, capsys, what)
        _check(code, out, err, what)
        seen[code] = seen.get(code, 0) + 1
    assert seen.get(1, 0) > 0, seen


def test_no_usd_library_temporary_outlives_a_failed_run(tmp_path, capsys):
    """After every refused or failed command of a short fuzz run, the folder holds no
    temporary of ours nor of the USD library's (``.<stem>.<pid>.<rand>.tmp.XXXXXX``)."""
    from mocap2usd.files import TEMP_PATTERN
    sources = _sources()
    asf, amc = sources["sample"]
    for k in range(30):
        rng = random.Random(f"tmp:{SEED}:{k}")
        data, _kind = mutate(amc, rng, amc=True)
        d = tmp_path / f"t{k}"
        d.mkdir()
        (d / "s.asf").write_bytes(asf)
        (d / "m.amc").write_bytes(data)
        for ext in (".usda", ".usdc"):
            _run(["convert", d / "s.asf", d / "m.amc", "-o", d / f"t{ext}"], capsys)
        left = [p.name for p in d.iterdir() if TEMP_PATTERN.match(p.name)]
        assert not left, (k, left)


FBX_SOURCES = ["maya_human_ik_7400_binary.fbx", "max_transformed_skin_7500_ascii.fbx",
               "maya_scale_no_inherit_7700_ascii.fbx", "motionbuilder_sausage_rrss_7700_binary.fbx",
               # FBX 6: animation in the Takes section, binary and ASCII
               "maya_game_sausage_6100_binary_wiggle.fbx", "blender_279_sausage_6100_ascii.fbx"]


def mutate_fbx(data: bytes, rng: random.Random) -> tuple:
    """One damage to an FBX file: bytes changed, cut, dropped or repeated, a 32-bit field
    made huge (binary), or a token of an ASCII file made odd."""
    if not data.startswith(b"Kaydara") and rng.random() < 0.6:
        lines = data.split(b"\n")
        k = rng.randrange(len(lines))
        edit = rng.choice(["odd", "drop", "dup", "brace"])
        if edit == "odd":
            parts = lines[k].split(b",")
            j = rng.randrange(len(parts))
            parts[j] = rng.choice(ODD).encode()
            lines[k] = b",".join(parts)
        elif edit == "drop":
            del lines[k]
        elif edit == "dup":
            lines.insert(k, lines[k])
        else:
            lines.insert(k, rng.choice([b"{", b"}", b"a: 1,2", b"P: \"Lcl Rotation\""]))
        return b"\n".join(lines), f"fbx-ascii:{edit}"
    data = bytearray(data)
    edit = rng.choice(["flip", "cut", "drop", "repeat", "huge"])
    at = rng.randrange(27, len(data))
    if edit == "flip":
        for _ in range(rng.randint(1, 8)):
            data[rng.randrange(27, len(data))] = rng.randrange(256)
    elif edit == "cut":
        del data[at:]
    elif edit == "drop":
        del data[at:at + rng.randint(1, 64)]
    elif edit == "repeat":
        data[at:at] = data[at:at + rng.randint(1, 64)]
    else:
        data[at:at + 4] = rng.choice([b"\xff\xff\xff\x7f", b"\x00\x00\x00\x80",
                                      b"\xff\xff\xff\xff"])
    return bytes(data), f"fbx:{edit}"


def test_mutated_fbx_ends_in_a_message_or_a_take_that_exports(tmp_path, capsys):
    """Damaged FBX files (binary and ASCII, real exporters' and our own): a message with
    the file, or a finite take, which exports to FBX again and reads back."""
    src = HERE / "data" / "fbx"
    sources = {n: (src / n).read_bytes() for n in FBX_SOURCES}
    own = tmp_path / "own"
    own.mkdir()
    assert main(["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", str(own / "s.usdc"),
                 "--quiet"]) == 0
    for name, kw in (("own.fbx", []), ("own_ascii.fbx", ["--fbx-ascii"])):
        assert main(["export", str(own / "s.usdc"), "-o", str(own / name), "--quiet",
                     *kw]) == 0
        sources[name] = (own / name).read_bytes()
    _mutated_takes(tmp_path, capsys, sources, mutate_fbx, "fbx")
