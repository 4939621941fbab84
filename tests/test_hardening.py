"""Hardening: every input ends in exit 0, 1 or 2 with a message, never a traceback, never a
take holding a non-finite number; temporary files are owned; signals clean up."""

from __future__ import annotations

import importlib
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf

from mocap2usd import ParseError, convert
from mocap2usd.read.amc import parse_amc
from mocap2usd.read.asf import parse_asf
from mocap2usd.cli import main
from mocap2usd.files import atomic_output, sweep_dead_temporaries
from mocap2usd.usd.validate import validate_file

from conftest import SAMPLE_AMC, SAMPLE_ASF

ASF = SAMPLE_ASF.read_text()
AMC = SAMPLE_AMC.read_text()
SKEL = parse_asf(ASF.encode(), "walk.asf")


def _amc_lines():
    return AMC.split("\n")


def _run(argv, capsys):
    """(exit code, stdout + stderr) of the command line, argparse's own exits included."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as e:
        code = e.code
    cap = capsys.readouterr()
    err = cap.err + cap.out
    assert code in (0, 1, 2), code
    assert "Traceback" not in err
    return code, err


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8"))
    return p


# --- tracebacks instead of messages ---------------------------------------------------------

@pytest.mark.parametrize("frame", ["9223372036854775808", "99999999999999999999999",
                                   "9007199254740993"])
def test_huge_frame_numbers_are_refused_at_their_line(frame):
    lines = _amc_lines()
    at = lines.index("2")
    lines[at] = frame
    with pytest.raises(ParseError) as e:
        parse_amc("\n".join(lines).encode(), SKEL, "w.amc")
    assert e.value.line == at + 1 and "too large" in str(e.value)


def test_negative_frame_numbers_read():
    lines = _amc_lines()
    markers = [i for i, ln in enumerate(lines) if ln.strip().isdigit()]
    for k, i in enumerate(markers):
        lines[i] = str(k - 5)
    motion = parse_amc("\n".join(lines).encode(), SKEL)
    assert motion.frames[0] == -5 and motion.frames[-1] == len(markers) - 6


@pytest.mark.parametrize("policy", ["hold", "interpolate"])
def test_gaps_are_refused_by_default_and_filled_on_request(policy):
    lines = _amc_lines()
    markers = [i for i, ln in enumerate(lines) if ln.strip().isdigit()]
    # drop frames 11 and 12
    cut = lines[:markers[10]] + lines[markers[12]:]
    data = "\n".join(cut).encode()
    with pytest.raises(ParseError, match="skips to 13.*gaps='hold'"):
        parse_amc(data, SKEL, "g.amc")
    whole = parse_amc(AMC.encode(), SKEL)
    filled = parse_amc(data, SKEL, "g.amc", gaps=policy)
    np.testing.assert_array_equal(filled.frames, whole.frames)
    assert "frames 11-12 are missing after frame 10" in filled.warnings[-1]
    c = filled.column("lfemur", "rx")
    want = [whole.values[9, c]] * 2 if policy == "hold" else \
        np.interp([11, 12], [10, 13], whole.values[[9, 12], c])
    np.testing.assert_allclose(filled.values[10:12, c], want)
    np.testing.assert_array_equal(filled.values[12:], whole.values[12:])


def test_a_repeated_or_backwards_frame_is_always_an_error():
    lines = _amc_lines()
    markers = [i for i, ln in enumerate(lines) if ln.strip().isdigit()]
    lines[markers[2]] = "1"                                  # 1, 2, 1
    with pytest.raises(ParseError, match="goes back to 1"):
        parse_amc("\n".join(lines).encode(), SKEL, gaps="interpolate")


@pytest.mark.parametrize("junk,shown", [(b"\x1f", "0x1f"), ("\u00a0".encode(), "\\xa0"),
                                        ("\u2028".encode(), "\\u2028")])
def test_stray_bytes_in_numbers_are_located(junk, shown):
    lines = AMC.encode().split(b"\n")
    at = next(i for i, ln in enumerate(lines) if ln.startswith(b"ltibia"))
    lines[at] = lines[at].replace(b" ", b" 1" + junk + b"2 ", 1)
    with pytest.raises(ParseError) as e:
        parse_amc(b"\n".join(lines), SKEL, "j.amc")
    assert e.value.line == at + 1 and shown in str(e.value), str(e.value)


@pytest.mark.parametrize("breaker", ["\x85", "\x0c", "\x0b", "\u2028", "\x1c"])
def test_odd_line_breaks_in_asf_comments_keep_the_line_numbers(breaker):
    text = ASF.replace(":version", f"# note{breaker}still the comment\n:version", 1)
    lines = text.split("\n")
    at = next(i for i, ln in enumerate(lines) if "length 7.2" in ln)
    lines[at] = lines[at].replace("7.2", "7.2x")
    with pytest.raises(ParseError) as e:
        parse_asf("\n".join(lines).encode("utf-8"), "odd.asf")
    assert e.value.line == at + 1


@pytest.mark.parametrize("edit,words", [
    (lambda t: t.replace("     length 7.2\n", "     length 7.2\n     length 9\n", 1), "twice"),
    (lambda t: t.replace("length 7.2", "length 7_2", 1), "'7_2' is not a number"),
    (lambda t: t.replace("length 7.2", "length 7.2\u00a0", 1), "is not a number"),
    (lambda t: t.replace("length 7.2", "length \u0667.\u0662", 1), "is not a number"),
    (lambda t: t.replace("     axis 0 0 20  XYZ", "     axis 0 0 20  XYZ\n     axis 0 0 0", 1),
     "twice"),
])
def test_asf_ambiguities_are_refused(edit, words):
    with pytest.raises(ParseError) as e:
        parse_asf(edit(ASF).encode("utf-8"), "a.asf")
    assert words in str(e.value) and e.value.line is not None


def test_hold_with_a_bone_absent_from_every_frame_is_refused():
    text = "\n".join(ln for ln in _amc_lines() if not ln.startswith("lfemur "))
    with pytest.raises(ParseError, match="has no line in any frame"):
        parse_amc(text.encode(), SKEL, missing="hold")
    rest = parse_amc(text.encode(), SKEL, missing="rest")
    assert not rest.bone_values("lfemur").any()


def test_a_skeleton_of_zero_length_bones_converts_without_a_figure(tmp_path, capsys):
    import re
    asf = _write(tmp_path, "z.asf", re.sub(r"(?m)^     length [0-9.]+$", "     length 0", ASF))
    assert "length 0.45" in asf.read_text()                # the units line is untouched
    out = tmp_path / "z.usda"
    code, err = _run(["convert", asf, SAMPLE_AMC, "-o", out], capsys)
    assert code == 0 and "no figure mesh" in err
    assert not [f for f in validate_file(out) if f.is_error]


@pytest.mark.parametrize("argv,code", [
    (["--meters-per-unit", "1e-320"], 2), (["--meters-per-unit", "1e308"], 2),
    (["--fps", "1e-300"], 2), (["--rate", "1e9"], 2), (["--start-frame", "1e300"], 2),
])
def test_extreme_convert_options_are_refused(tmp_path, capsys, argv, code):
    out = tmp_path / "x.usda"
    assert _run(["convert", SAMPLE_ASF, SAMPLE_AMC, "-o", out] + argv, capsys)[0] == code
    assert not out.exists()


@pytest.mark.parametrize("argv", [["--speed", "1e-320"], ["--speed", "1e-300"],
                                  ["--speed", "1e-6"], ["--speed", "1e300"],
                                  ["--offset", "1e300"], ["--rate", "1e-300"]])
def test_extreme_retime_options_are_refused(sample_take, tmp_path, capsys, argv):
    out = tmp_path / "x.usda"
    code, err = _run(["retime", sample_take, "-o", out] + argv, capsys)
    assert code == 2 and "error" in err
    assert not out.exists()


def test_huge_values_never_make_a_take_that_validates(tmp_path, capsys):
    lines = _amc_lines()
    at = next(i for i, ln in enumerate(lines) if ln.startswith("root "))
    parts = lines[at].split()
    parts[3] = "3.5e38"                                        # root tz
    lines[at] = " ".join(parts)
    amc = _write(tmp_path, "big.amc", "\n".join(lines))
    out = tmp_path / "big.usda"
    code, err = _run(["convert", SAMPLE_ASF, amc, "-o", out], capsys)
    assert code == 1 and "not a finite number" in err and not out.exists()
    asf = _write(tmp_path, "long.asf", ASF.replace("length 7.2", "length 1e308", 1))
    code, err = _run(["convert", asf, SAMPLE_AMC, "-o", out], capsys)
    assert code == 1 and "not a finite number" in err and not out.exists()


def test_validate_catches_a_non_finite_value(sample_take, tmp_path):
    import shutil
    from pxr import Vt
    bad = tmp_path / "nan.usda"
    layer = Sdf.Layer.FindOrOpen(str(sample_take))
    layer.Export(str(bad))
    layer = Sdf.Layer.FindOrOpen(str(bad))
    path = Sdf.Path("/walk/walk_Animation.translations")
    v = np.array(layer.QueryTimeSample(path, 5))
    v[3, 1] = np.nan
    layer.SetTimeSample(path, 5, Vt.Vec3fArray.FromNumpy(v.astype(np.float32)))
    layer.Save()
    errors = [f for f in validate_file(bad) if f.is_error]
    assert "mocap2usd:Finite.NonFinite" in [f.validator for f in errors]
    pytest.importorskip("matplotlib")
    from mocap2usd import ConversionError, preview
    with pytest.raises(ConversionError, match="not finite"):
        preview(bad, tmp_path / "p.png", frames=[5])
    assert not (tmp_path / "p.png").exists()
    del shutil


def test_usd_files_with_undecodable_errors_get_a_message(tmp_path, capsys):
    bad = _write(tmp_path, "bad.usda", b"#usda 1.0\n(\n  \xff\xfe\xfd bad \x80\x81\n)\n")
    for argv in (["validate", bad], ["inspect", bad],
                 ["retime", bad, "-o", tmp_path / "r.usda", "--speed", "2"]):
        code, err = _run(argv, capsys)
        assert code == 1 and "error" in err


@pytest.mark.parametrize("case", ["parent is a file", "symlink loop", "directory"])
def test_file_system_oddities_get_a_message(tmp_path, capsys, case):
    if case == "parent is a file":
        f = _write(tmp_path, "f", "x")
        code, err = _run(["convert", SAMPLE_ASF, SAMPLE_AMC, "-o", f / "out.usda"], capsys)
        assert code == 2 and "is a file, not a folder" in err
    elif case == "symlink loop":
        loop = tmp_path / "loop.amc"
        os.symlink(loop, loop)
        code, err = _run(["convert", SAMPLE_ASF, loop, "-o", tmp_path / "o.usda"], capsys)
        assert code == 1 and "cannot read" in err and "symbolic links" in err
    else:
        code, err = _run(["validate", tmp_path], capsys)
        assert code == 1 and "is a directory" in err


@pytest.mark.processes
def test_a_closed_pipe_ends_quietly(sample_take, tmp_path):
    cmd = (f"{sys.executable} -m mocap2usd inspect {sample_take} | head -1; "
           f"echo \"${{PIPESTATUS[0]}}\"")
    proc = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, timeout=60)
    assert proc.stdout.strip().splitlines()[-1] == "0"
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr


@pytest.mark.parametrize("address,code", [("not an address", 2), ("tcp://127.0.0.1:1", 1)])
def test_a_bad_dask_scheduler_is_a_message(tmp_path, capsys, monkeypatch, address, code):
    pytest.importorskip("dask.distributed")
    batch_mod = importlib.import_module("mocap2usd.commands.batch")   # the module, not the function
    monkeypatch.setattr(batch_mod, "DASK_TIMEOUT", 2)
    lib = tmp_path / "lib"
    lib.mkdir()
    for ext in (".asf", ".amc"):
        (lib / f"walk{ext}").write_bytes(SAMPLE_AMC.with_suffix(ext).read_bytes())
    got, err = _run(["batch", lib, "-o", tmp_path / "out", "--dask-scheduler", address,
                     "--quiet"], capsys)
    assert got == code and "scheduler" in err


@pytest.mark.processes
def test_batch_from_an_unguarded_script_just_works(tmp_path):
    lib = tmp_path / "lib"
    lib.mkdir()
    for ext in (".asf", ".amc"):
        (lib / f"walk{ext}").write_bytes(SAMPLE_AMC.with_suffix(ext).read_bytes())
        (lib / f"run{ext}").write_bytes(SAMPLE_AMC.with_suffix(ext).read_bytes())
    script = _write(tmp_path, "script.py", "import mocap2usd\n"
                    f"mocap2usd.batch({str(lib)!r}, {str(tmp_path / 'out')!r}, jobs=2, "
                    f"quiet=True)\n")
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    assert sorted(p.name for p in (tmp_path / "out").glob("*.usdc")) == ["run.usdc",
                                                                         "walk.usdc"]


def test_dangling_amc_symlinks_are_reported_in_a_batch(tmp_path, capsys):
    lib = tmp_path / "lib"
    lib.mkdir()
    for ext in (".asf", ".amc"):
        (lib / f"walk{ext}").write_bytes(SAMPLE_AMC.with_suffix(ext).read_bytes())
    os.symlink(lib / "gone.amc", lib / "dangling.amc")
    code, err = _run(["batch", lib, "-o", tmp_path / "out", "--asf", lib / "walk.asf",
                      "--quiet", "--jobs", "1"], capsys)
    assert code == 1 and "dangling.amc" in err and "symlink" in err


# --- temporary files, concurrency, signals ----------------------------------------------------

def test_a_dead_runs_temporary_files_are_removed_and_a_live_ones_kept(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        a = _write(tmp_path, f".walk.{dead.pid}.abc123.tmp.usda", "x")
        b = _write(tmp_path, f".walk.{live.pid}.def456.tmp.usda", "x")
        other = _write(tmp_path, ".hidden.usda", "x")
        assert sweep_dead_temporaries(tmp_path) == 1
        assert not a.exists() and b.exists() and other.exists()
        # every write sweeps first
        c = _write(tmp_path, f".walk.{dead.pid}.zzz.tmp.usdc", "x")
        convert(SAMPLE_ASF, SAMPLE_AMC, tmp_path / "walk.usdc")
        assert not c.exists() and b.exists()
    finally:
        live.kill()
        live.wait()


def test_a_file_that_appears_while_writing_is_never_replaced_without_force(tmp_path):
    from mocap2usd import UsageError
    out = tmp_path / "race.usda"
    with pytest.raises(UsageError, match="appeared while"):
        with atomic_output(out, force=False) as tmp:
            tmp.write_text("ours")
            out.write_text("theirs")                  # another run got there first
    assert out.read_text() == "theirs"
    assert [p.name for p in tmp_path.iterdir()] == ["race.usda"]
    with atomic_output(out, force=True) as tmp:
        tmp.write_text("ours")
    assert out.read_text() == "ours"


def _marked_processes(mark: str) -> list:
    """Pids of live processes whose environment carries ``mark``."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            if mark.encode() in (d / "environ").read_bytes():
                pids.append(int(d.name))
        except OSError:
            continue
    return pids


def _big_library(tmp_path, copies=16):
    lib = tmp_path / "big"
    text = SAMPLE_AMC.read_text()
    lines = text.split("\n")
    head = lines[:3]
    body = "\n".join(lines[3:])
    for i in range(copies):
        d = lib / f"s{i:02d}"
        d.mkdir(parents=True)
        (d / "walk.asf").write_bytes(SAMPLE_ASF.read_bytes())
        # a long take: the sample repeated, renumbered
        frames = []
        for k in range(40):
            frames.append(body)
        joined = "\n".join(frames).split("\n")
        n = 0
        for j, ln in enumerate(joined):
            if ln.strip().isdigit():
                n += 1
                joined[j] = str(n)
        (d / "walk.amc").write_text("\n".join(head + joined))
    return lib


@pytest.mark.processes
@pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="needs /proc")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_killing_batch_leaves_no_workers_and_no_temporary_files(tmp_path, sig):
    lib = _big_library(tmp_path)
    out = tmp_path / "out"
    mark = f"MOCAP2USD_TEST_MARK={uuid.uuid4().hex}"
    env = dict(os.environ, MOCAP2USD_TEST_MARK=mark.split("=")[1])
    proc = subprocess.Popen([sys.executable, "-m", "mocap2usd", "batch", str(lib), "-o",
                             str(out), "--jobs", "2", "--quiet"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    while time.time() < deadline and len(_marked_processes(mark)) < 3:
        time.sleep(0.05)
    time.sleep(0.5)
    assert len(_marked_processes(mark)) >= 3, "workers never started"
    proc.send_signal(sig)
    proc.wait(timeout=60)
    deadline = time.time() + 20
    while time.time() < deadline and _marked_processes(mark):
        time.sleep(0.1)
    assert not _marked_processes(mark), "orphaned workers"
    if sig == signal.SIGTERM:
        assert proc.returncode == 128 + signal.SIGTERM
        assert not list(out.rglob(".*.tmp*")), "temporary files left behind"
    # the next run removes whatever a killed one left, and finishes the library
    from mocap2usd import batch
    report = batch(lib, out, jobs=2, quiet=True)
    assert report.ok and not list(out.rglob(".*.tmp*"))


@pytest.mark.processes
def test_two_batches_into_one_folder_both_finish(tmp_path):
    lib = _big_library(tmp_path, copies=6)
    out = tmp_path / "out"
    procs = [subprocess.Popen([sys.executable, "-m", "mocap2usd", "batch", str(lib), "-o",
                               str(out), "--jobs", "2", "--quiet", "--force"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    assert len(list(out.rglob("*.usdc"))) == 6 and not list(out.rglob(".*.tmp*"))
    for p in out.rglob("*.usdc"):
        assert not [f for f in validate_file(p) if f.is_error]


def test_a_failed_write_names_the_output_not_the_temporary_file(tmp_path, capsys,
                                                                monkeypatch):
    conv = importlib.import_module("mocap2usd.commands.convert")

    class NoLayers:
        @staticmethod
        def CreateNew(*args, **kwargs):
            return None
    monkeypatch.setattr(conv.Sdf, "Layer", NoLayers)
    out = tmp_path / "walk.usdc"
    code, err = _run(["convert", SAMPLE_ASF, SAMPLE_AMC, "-o", out], capsys)
    assert code == 1 and f"{out}: cannot write" in err and ".tmp" not in err
    assert not list(tmp_path.iterdir())
