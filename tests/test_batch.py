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

from mocap2usd.commands.batch import batch, pair_asf
from mocap2usd.cli import main
from mocap2usd.errors import UsageError
from mocap2usd.commands.convert import convert
from mocap2usd.usd.validate import validate_file

from conftest import DATA, SAMPLE_AMC, SAMPLE_ASF, SAMPLE_FRAMES
from usdeval import joint_world


class Library:
    """A library folder to batch and the facts its tests check (``takes`` and ``frames``
    count every AMC, the unpaired one too, as paired through ``--asf``)."""

    def __init__(self, root, takes, frames, single, bad, unpaired, edit, fallback, folder):
        self.root, self.takes, self.frames = root, takes, frames
        self.single = single          # (asf, amc) relative paths of one take to compare
        self.bad = bad                # an AMC to break
        self.unpaired = unpaired      # the AMC no rule pairs without --asf
        self.edit = edit              # an AMC to touch for the rerun test
        self.fallback = root / fallback
        self.folder = folder          # a sub-folder holding exactly 3 takes


def _sample_library(lib: Path) -> Library:
    """Seven takes made from the bundled sample, one per pairing rule (and one unpaired)."""
    asf, amc = SAMPLE_AMC.with_suffix(".asf"), SAMPLE_AMC
    layout = {"same/walk.asf": asf, "same/walk.amc": amc, "same/walk_b.asf": asf,
              "same/walk_b.amc": amc,
              "cmu/07.asf": asf, "cmu/07_01.amc": amc, "cmu/07_02.amc": amc,
              "cmu/08_01.asf": asf, "cmu/08_01.amc": amc,
              "only/skel.asf": asf, "only/take.amc": amc,
              "none/lonely.amc": amc}
    for rel, src in layout.items():
        (lib / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(src, lib / rel)
    return Library(lib, takes=7, frames=7 * SAMPLE_FRAMES, single=("same/walk.asf",
                   "same/walk.amc"), bad="cmu/07_02.amc", unpaired="none/lonely.amc",
                   edit="only/take.amc", fallback="same/walk.asf", folder="cmu")


def _shared_library(lib: Path) -> Library:
    shutil.copytree(DATA, lib)
    for p in lib.rglob("*"):
        p.chmod(0o755 if p.is_dir() else 0o644)
    # twelve Acclaim takes and the two BVH files, which need no pairing
    return Library(lib, takes=14, frames=2751 + 597 + 517 + 141 + 1086 + 3261 + 343 + 450 +
                   148 + 1 + 7 + 202 + 69 + 455, single=("nctu-case/Skeleton.asf",
                                              "nctu-case/punch_kick.amc"),
                   bad="cmu-usc-csci520/09_06-run.amc", unpaired="dm-control/zeros.amc",
                   edit="nctu-case/running.amc", fallback="cmu-usc-csci520/07-walk.asf",
                   folder="nctu-case")


@pytest.fixture(params=["sample", "shared"])
def library(request, tmp_path):
    if request.param == "shared" and not DATA.is_dir():
        pytest.skip(f"shared test data not found at {DATA}")
    make = _sample_library if request.param == "sample" else _shared_library
    return make(tmp_path / "in")


def _fallback(lib):
    return lib.fallback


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
    lib = library
    out = tmp_path / "out"
    report = batch(lib.root, out, asf=_fallback(lib), jobs=2, quiet=True,
                   index=str(tmp_path / "library.usda"))
    n = lib.takes                     # the unpaired one too, through --asf
    assert report.ok and report.count("converted") == n
    assert report.frames == lib.frames
    for t in report.takes:
        assert not [f for f in validate_file(t.output) if f.is_error]
    single = tmp_path / "single.usdc"
    convert(lib.root / lib.single[0], lib.root / lib.single[1], single)
    batched = (out / lib.single[1]).with_suffix(".usdc")
    assert batched.read_bytes() == single.read_bytes()
    data = json.loads((out / "report.json").read_text())
    assert data["summary"]["converted"] == n
    stem = Path(lib.single[1]).stem
    assert stem in (out / "report.md").read_text()
    # the index flips through every take
    stage = Usd.Stage.Open(str(tmp_path / "library.usda"))
    vset = stage.GetPrimAtPath("/Library").GetVariantSets().GetVariantSet("take")
    names = vset.GetVariantNames()
    assert len(names) == n
    vset.SetVariantSelection([x for x in names if x.endswith(stem)][0])
    np.testing.assert_allclose(joint_world(stage, [150]),
                               joint_world(Usd.Stage.Open(str(single)), [150]), atol=1e-9)


def test_a_bad_take_is_reported_and_the_others_convert(library, tmp_path, capsys):
    bad = library.root / library.bad
    lines = bad.read_text().split("\n")
    at = [i for i, ln in enumerate(lines) if ln.startswith("lfemur ")][3]
    lines[at] = "lfemur 1 2 oops"
    bad.write_text("\n".join(lines))
    out = tmp_path / "out"
    code = main(["batch", str(library.root), "-o", str(out), "--asf", str(_fallback(library)),
                 "--jobs", "2", "--quiet"])
    assert code == 1
    report = json.loads((out / "report.json").read_text())
    rows = {t["name"]: t for t in report["takes"]}
    failed = rows[library.bad]
    assert failed["status"] == "failed" and f"{bad}:{at + 1}:" in failed["error"]
    assert sum(t["status"] == "converted" for t in report["takes"]) == library.takes - 1
    assert not (out / library.bad).with_suffix(".usdc").exists()
    assert f"failed: {library.bad}" in capsys.readouterr().err


def test_unpaired_take_is_reported_not_guessed(library, tmp_path):
    report = batch(library.root, tmp_path / "out", jobs=1, quiet=True)
    rows = {t.name: t for t in report.takes}
    assert rows[library.unpaired].status == "unpaired"
    assert [t.name for t in report.takes if t.status == "unpaired"] == [library.unpaired]
    assert not report.ok


def test_rerun_skips_and_a_changed_source_reconverts_only_that_take(library, tmp_path):
    out = tmp_path / "out"
    lib, n = library, library.takes
    batch(lib.root, out, asf=_fallback(lib), jobs=2, quiet=True)
    again = batch(lib.root, out, asf=_fallback(lib), jobs=2, quiet=True)
    assert again.count("skipped") == n and again.count("converted") == 0
    amc = lib.root / lib.edit
    amc.write_text(amc.read_text() + "# edited\n")
    third = batch(lib.root, out, asf=_fallback(lib), jobs=2, quiet=True)
    assert [t.name for t in third.takes if t.status == "converted"] == [lib.edit]
    # other options: refused, as they would replace every output; with update, all redone
    with pytest.raises(UsageError) as e:
        batch(lib.root, out, asf=_fallback(lib), jobs=2, quiet=True, fps=60)
    assert f"{n} outputs would be replaced although their sources did not change" in str(e.value)
    assert "its options changed: fps default -> 60.0" in str(e.value)
    fourth = batch(lib.root, out, asf=_fallback(lib), jobs=2, quiet=True, fps=60, update=True)
    assert fourth.count("converted") == n
    assert batch(lib.root, out, asf=_fallback(lib), jobs=2, quiet=True, fps=60,
                 force=True).count("converted") == n


def test_dry_run_lists_pairs_and_writes_nothing(library, tmp_path, capsys):
    out = tmp_path / "out"
    # a plan with an unpaired take still succeeds: it fails only when nothing is convertible
    assert main(["batch", str(library.root), "-o", str(out), "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert library.single[1] in text and f"{library.unpaired}\t-\tunpaired" in text
    assert not out.exists()


def test_dry_run_of_a_library_with_nothing_convertible_fails(tmp_path, capsys):
    lib = tmp_path / "lib"
    lib.mkdir()
    (lib / "a.amc").write_bytes(SAMPLE_AMC.read_bytes())
    assert main(["batch", str(lib), "-o", str(tmp_path / "out"), "--dry-run"]) == 1
    assert "a.amc\t-\tunpaired: no ASF in the folder (give one with --asf)" in \
        capsys.readouterr().out


def test_vicon_subject_trial_names_pair_with_the_subjects_asf(tmp_path):
    from mocap2usd.commands.batch import pair_asf
    lib = tmp_path / "Forrest"
    lib.mkdir()
    for name in ("Forrest.ASF", "Other.asf"):
        (lib / name).write_bytes(SAMPLE_ASF.read_bytes())
    amc = lib / "Forrest.Jumping.AMC"
    amc.write_bytes(SAMPLE_AMC.read_bytes())
    assert pair_asf(amc) == (lib / "Forrest.ASF", "Vicon subject")
    report = batch(tmp_path, tmp_path / "out", jobs=1, quiet=True)
    assert [(t.name, t.status) for t in report.takes] == [("Forrest/Forrest.Jumping.AMC",
                                                           "converted")]


def test_dask_local_cluster_gives_the_same_outputs(library, tmp_path):
    distributed = pytest.importorskip("dask.distributed",
                                      reason="the dask extra is not installed")
    local = batch(library.root, tmp_path / "local", asf=_fallback(library), jobs=1, quiet=True)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        remote = batch(library.root, tmp_path / "dask", asf=_fallback(library),
                       dask_scheduler=cluster.scheduler_address, quiet=True)
    assert remote.count("converted") == local.count("converted") == library.takes
    for t in local.takes:
        other = Path(t.output.replace(str(tmp_path / "local"), str(tmp_path / "dask")))
        assert other.read_bytes() == Path(t.output).read_bytes()


@pytest.mark.processes
def test_interrupt_leaves_no_partial_outputs_and_rerun_continues(tmp_path):
    if not DATA.is_dir():
        pytest.skip(f"shared test data not found at {DATA}")
    big = tmp_path / "big"
    src = DATA / "cmu-usc-csci520"
    takes = 40      # enough that a loaded machine cannot finish them all before the signal
    for i in range(takes):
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
    assert 0 < len(done) < takes
    assert not [p for p in out.rglob(".*")], "temporary files left behind"
    for p in done:
        assert Sdf.Layer.OpenAsAnonymous(str(p)) is not None
    rerun = batch(big, out, jobs=2, quiet=True)
    assert rerun.count("skipped") == len(done)
    assert rerun.count("converted") == takes - len(done)


def test_progress_is_a_bar_on_a_terminal_and_lines_otherwise(library, tmp_path):
    import io

    class Tty(io.StringIO):
        def isatty(self):
            return True

    tty, log = Tty(), io.StringIO()
    batch(library.root / library.folder, tmp_path / "a", jobs=1, progress=tty)
    batch(library.root / library.folder, tmp_path / "b", jobs=1, progress=log)
    bar = tty.getvalue()
    assert "\rmocap2usd batch: 100%" in bar and "3/3 [" in bar and "takes/s" in bar \
        and "frames/s" in bar
    lines = log.getvalue().splitlines()
    assert len(lines) == 3 and all(ln.startswith("[") and "converted" in ln for ln in lines)
    assert "\r" not in log.getvalue()


def test_an_index_that_cannot_be_written_fails_before_any_take_converts(tmp_path, capsys):
    lib = _one_take_library(tmp_path)
    out = tmp_path / "out"
    index = tmp_path / "nowhere" / "library.usda"
    assert main(["batch", str(lib), "-o", str(out), "--index", str(index)]) == 1
    assert capsys.readouterr().err == (f"mocap2usd batch: error: {index}: cannot write the "
                                       f"index there: no such folder\n")
    assert not list(out.rglob("*.usdc"))


def test_an_output_folder_that_is_a_file_fails_before_any_take(tmp_path, capsys):
    lib = _one_take_library(tmp_path)
    out = tmp_path / "out"
    out.write_text("a file")
    assert main(["batch", str(lib), "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"mocap2usd batch: error: {out}: cannot write there: ")


def test_a_takes_warnings_show_on_the_terminal_and_are_counted(tmp_path, capsys):
    lib = tmp_path / "lib"
    lib.mkdir()
    (lib / "walk.amc").write_bytes(SAMPLE_AMC.read_bytes())
    # a unit 100 times too large: the take converts, 67.8 m tall
    (lib / "walk.asf").write_text(SAMPLE_ASF.read_text().replace("length 0.45",
                                                                  "length 0.01", 1))
    capsys.readouterr()
    assert main(["batch", str(lib), "-o", str(tmp_path / "out"), "--jobs", "1"]) == 0
    out = capsys.readouterr()
    assert f"walk.amc: {lib / 'walk.asf'}: warning: the rest figure is 67.8 m tall" in out.err
    assert "(now 2.54 m per unit; set --meters-per-unit)" in out.err
    assert out.out.rstrip().endswith("; 1 warning (above, and in report.md)")


def _one_take_library(tmp_path):
    """A library of one take: the sample's walk.asf and walk.amc in ``tmp_path/lib``."""
    lib = tmp_path / "lib"
    lib.mkdir()
    (lib / "walk.asf").write_bytes(SAMPLE_ASF.read_bytes())
    (lib / "walk.amc").write_bytes(SAMPLE_AMC.read_bytes())
    return lib
