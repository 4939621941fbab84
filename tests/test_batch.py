"""batch: whole libraries, isolated failures, incremental reruns, Dask, interruption."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf, Usd

from mocap2usd.batch import batch, pair_asf
from mocap2usd.cli import main
from mocap2usd.convert import convert
from mocap2usd.validate import validate_file

from conftest import DATA
from usdeval import joint_world


@pytest.fixture
def library(tmp_path):
    if not DATA.is_dir():
        pytest.skip(f"shared test data not found at {DATA}")
    lib = tmp_path / "in"
    shutil.copytree(DATA, lib)
    for p in lib.rglob("*"):
        p.chmod(0o755 if p.is_dir() else 0o644)
    return lib


def _fallback(lib):
    return lib / "cmu-usc-csci520" / "07-walk.asf"


def test_pairing_rules(tmp_path):
    d = tmp_path / "s"
    d.mkdir()
    for name in ("walk.amc", "walk.asf", "07_05-walk.amc", "07-walk.asf", "08_01.amc",
                 "123_01.amc", "12.asf"):
        (d / name).write_text("")
    assert pair_asf(d / "walk.amc") == (d / "walk.asf", "same stem")
    assert pair_asf(d / "07_05-walk.amc") == (d / "07-walk.asf", "subject number")
    # 08 has no subject ASF, and the folder has several: not guessed
    assert pair_asf(d / "08_01.amc")[0] is None
    # 12.asf is not subject 123 (a digit follows)
    assert pair_asf(d / "123_01.amc")[0] is None
    assert pair_asf(d / "123_01.amc", d / "12.asf") == (d / "12.asf", "--asf")
    (d / "07.asf").write_text("")
    assert pair_asf(d / "07_05-walk.amc") == (d / "07.asf", "subject number")
    e = tmp_path / "one"
    e.mkdir()
    (e / "a.amc").write_text("")
    (e / "Skel.ASF").write_text("")
    assert pair_asf(e / "a.amc") == (e / "Skel.ASF", "only ASF in folder")


def test_batch_converts_every_pair_like_single_convert(library, tmp_path):
    out = tmp_path / "out"
    report = batch(library, out, asf=_fallback(library), jobs=2, quiet=True,
                   index=str(tmp_path / "library.usda"))
    assert report.ok and report.count("converted") == 12
    assert report.frames == 2751 + 597 + 517 + 141 + 1086 + 3261 + 343 + 450 + 148 + 1 + 7 + 202
    for t in report.takes:
        assert not [f for f in validate_file(t.output) if f.is_error]
    single = tmp_path / "single.usdc"
    convert(library / "nctu-case" / "Skeleton.asf", library / "nctu-case" / "punch_kick.amc",
            single)
    batched = out / "nctu-case" / "punch_kick.usdc"
    assert batched.read_bytes() == single.read_bytes()
    data = json.loads((out / "report.json").read_text())
    assert data["summary"]["converted"] == 12
    assert "punch_kick" in (out / "report.md").read_text()
    # the index flips through every take
    stage = Usd.Stage.Open(str(tmp_path / "library.usda"))
    vset = stage.GetPrimAtPath("/Library").GetVariantSets().GetVariantSet("take")
    names = vset.GetVariantNames()
    assert len(names) == 12
    vset.SetVariantSelection([n for n in names if "punch_kick" in n][0])
    np.testing.assert_allclose(joint_world(stage, [150]),
                               joint_world(Usd.Stage.Open(str(single)), [150]), atol=1e-9)


def test_a_bad_take_is_reported_and_the_others_convert(library, tmp_path, capsys):
    bad = library / "cmu-usc-csci520" / "09_06-run.amc"
    lines = bad.read_text().split("\n")
    lines[99] = "lfemur 1 2 oops"
    bad.write_text("\n".join(lines))
    out = tmp_path / "out"
    code = main(["batch", str(library), "-o", str(out), "--asf", str(_fallback(library)),
                 "--jobs", "2", "--quiet"])
    assert code == 1
    report = json.loads((out / "report.json").read_text())
    rows = {t["name"]: t for t in report["takes"]}
    failed = rows["cmu-usc-csci520/09_06-run.amc"]
    assert failed["status"] == "failed" and f"{bad}:100:" in failed["error"]
    assert sum(t["status"] == "converted" for t in report["takes"]) == 11
    assert not (out / "cmu-usc-csci520" / "09_06-run.usdc").exists()
    assert "failed: cmu-usc-csci520/09_06-run.amc" in capsys.readouterr().err


def test_unpaired_take_is_reported_not_guessed(library, tmp_path):
    report = batch(library, tmp_path / "out", jobs=1, quiet=True)
    rows = {t.name: t for t in report.takes}
    assert rows["dm-control/zeros.amc"].status == "unpaired"
    assert not report.ok


def test_rerun_skips_and_a_changed_source_reconverts_only_that_take(library, tmp_path):
    out = tmp_path / "out"
    batch(library, out, asf=_fallback(library), jobs=2, quiet=True)
    again = batch(library, out, asf=_fallback(library), jobs=2, quiet=True)
    assert again.count("skipped") == 12 and again.count("converted") == 0
    amc = library / "nctu-case" / "running.amc"
    amc.write_text(amc.read_text() + "# edited\n")
    third = batch(library, out, asf=_fallback(library), jobs=2, quiet=True)
    assert [t.name for t in third.takes if t.status == "converted"] == ["nctu-case/running.amc"]
    # other options: everything is redone
    fourth = batch(library, out, asf=_fallback(library), jobs=2, quiet=True, fps=60)
    assert fourth.count("converted") == 12
    assert batch(library, out, asf=_fallback(library), jobs=2, quiet=True, fps=60,
                 force=True).count("converted") == 12


def test_dry_run_lists_pairs_and_writes_nothing(library, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["batch", str(library), "-o", str(out), "--dry-run"]) == 1   # zeros unpaired
    text = capsys.readouterr().out
    assert "punch_kick.amc" in text and "unpaired" in text
    assert not out.exists()


def test_dask_local_cluster_gives_the_same_outputs(library, tmp_path):
    distributed = pytest.importorskip("dask.distributed",
                                      reason="the dask extra is not installed")
    local = batch(library, tmp_path / "local", asf=_fallback(library), jobs=1, quiet=True)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        remote = batch(library, tmp_path / "dask", asf=_fallback(library),
                       dask_scheduler=cluster.scheduler_address, quiet=True)
    assert remote.count("converted") == local.count("converted") == 12
    for t in local.takes:
        other = Path(t.output.replace(str(tmp_path / "local"), str(tmp_path / "dask")))
        assert other.read_bytes() == Path(t.output).read_bytes()


def test_interrupt_leaves_no_partial_outputs_and_rerun_continues(library, tmp_path):
    big = tmp_path / "big"
    src = library / "cmu-usc-csci520"
    for i in range(12):
        d = big / f"s{i:02d}"
        d.mkdir(parents=True)
        shutil.copy(src / "135-martialArts.asf", d / "135.asf")
        shutil.copy(src / "135_06-martialArts.amc", d / "135_06.amc")
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "mocap2usd", "batch", str(big), "-o",
                             str(out), "--jobs", "2"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while time.time() < deadline and len(list(out.rglob("*.usdc"))) < 2:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=120)
    assert proc.returncode != 0
    done = sorted(out.rglob("*.usd*"))
    assert 0 < len(done) < 12
    assert not [p for p in out.rglob(".*")], "temporary files left behind"
    for p in done:
        assert Sdf.Layer.OpenAsAnonymous(str(p)) is not None
    rerun = batch(big, out, jobs=2, quiet=True)
    assert rerun.count("skipped") == len(done)
    assert rerun.count("converted") == 12 - len(done)


def test_progress_is_a_bar_on_a_terminal_and_lines_otherwise(library, tmp_path):
    import io

    class Tty(io.StringIO):
        def isatty(self):
            return True

    tty, log = Tty(), io.StringIO()
    batch(library / "nctu-case", tmp_path / "a", jobs=1, progress=tty)
    batch(library / "nctu-case", tmp_path / "b", jobs=1, progress=log)
    bar = tty.getvalue()
    assert "\r[" in bar and "3/3 takes" in bar and "frames/s" in bar and "ETA" in bar
    lines = log.getvalue().splitlines()
    assert len(lines) == 3 and all(ln.startswith("[") and "converted" in ln for ln in lines)
    assert "\r" not in log.getvalue()
