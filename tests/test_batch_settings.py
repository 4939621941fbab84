"""Batch on libraries as they are: a takes.toml giving folders and takes their own options,
and reruns that would replace outputs refused until the user says so."""

from __future__ import annotations

import json

import pytest
from pxr import Sdf, Usd, UsdGeom

from conftest import SAMPLE_AMC, SAMPLE_ASF
from mocap2usd.cli import main
from mocap2usd.read.settings import read_settings

SETTINGS = """\
[defaults]
fps = 120

["vicon"]                          # every take below vicon/
fps = 60
up-axis = "z"
meters-per-unit = 0.0254

["vicon/Forrest.Jumping.AMC"]
start-frame = 1001
name = "forrest_jump"

["cmu"]
rate = 30
"""


def _library(tmp_path, settings=SETTINGS):
    """Vicon's layout (Subject.ASF beside Subject.Trial.AMC) and CMU's (07.asf beside
    07_05-walk.amc), the sample's files under those names, and a takes.toml."""
    lib = tmp_path / "lib"
    (lib / "vicon").mkdir(parents=True)
    (lib / "cmu").mkdir()
    (lib / "vicon" / "Forrest.ASF").write_bytes(SAMPLE_ASF.read_bytes())
    (lib / "vicon" / "Forrest.Jumping.AMC").write_bytes(SAMPLE_AMC.read_bytes())
    (lib / "vicon" / "Forrest.Walking.AMC").write_bytes(SAMPLE_AMC.read_bytes())
    (lib / "cmu" / "07.asf").write_bytes(SAMPLE_ASF.read_bytes())
    (lib / "cmu" / "07_05-walk.amc").write_bytes(SAMPLE_AMC.read_bytes())
    if settings is not None:
        (lib / "takes.toml").write_text(settings)
    return lib


def _stage(path):
    stage = Usd.Stage.Open(str(path))
    return (stage.GetTimeCodesPerSecond(), UsdGeom.GetStageUpAxis(stage),
            stage.GetStartTimeCode(), stage.GetDefaultPrim().GetName())


def test_every_take_of_a_mixed_library_converts_with_its_own_settings(tmp_path, capsys):
    lib, out = _library(tmp_path), tmp_path / "out"
    assert main(["batch", str(lib), "-o", str(out), "--jobs", "1"]) == 0
    capsys.readouterr()
    assert _stage(out / "vicon" / "Forrest.Jumping.usdc") == (60.0, "Z", 1001.0,
                                                              "forrest_jump")
    assert _stage(out / "vicon" / "Forrest.Walking.usdc") == (60.0, "Z", 1.0,
                                                              "Forrest_Walking")
    assert _stage(out / "cmu" / "07_05-walk.usdc") == (30.0, "Y", 1.0, "take_07_05_walk")
    data = Sdf.Layer.FindOrOpen(str(out / "vicon" / "Forrest.Walking.usdc")).customLayerData
    assert data["mocap2usd"]["source_meters_per_unit"] == 0.0254
    # a rerun with nothing changed skips every take
    assert main(["batch", str(lib), "-o", str(out), "--jobs", "1", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert [t["status"] for t in report["takes"]] == ["skipped"] * 3


def test_a_rerun_that_would_replace_outputs_is_refused_naming_the_layers_it_would_stale(
        tmp_path, capsys):
    lib, out = _library(tmp_path), tmp_path / "out"
    assert main(["batch", str(lib), "-o", str(out), "--jobs", "1"]) == 0
    take = out / "cmu" / "07_05-walk.usdc"
    late = out / "cmu" / "07_05-walk.late.usdc"
    assert main(["retime", str(take), "-o", str(late), "--key", "20:25"]) == 0
    (lib / "takes.toml").write_text(SETTINGS.replace("rate = 30", "rate = 24"))
    before = take.read_bytes()
    capsys.readouterr()
    assert main(["batch", str(lib), "-o", str(out), "--jobs", "1"]) == 2
    assert capsys.readouterr().err == (
        f"mocap2usd batch: error: 1 output would be replaced although its sources did not "
        f"change:\n  {take}: its options changed: rate 30.0 -> 24.0\n"
        f"layers over them would go stale:\n  {late} (over 07_05-walk.usdc)\n"
        f"use --update to replace them (or --force to reconvert every take)\n")
    assert take.read_bytes() == before
    assert main(["batch", str(lib), "-o", str(out), "--jobs", "1", "--update"]) == 0
    err = capsys.readouterr().err
    assert f"{take}: its options changed: rate 30.0 -> 24.0 (replaced by --update)" in err
    assert (f"{late} (over 07_05-walk.usdc): now stale; remake it with 'mocap2usd retime "
            f"--refresh {late}'") in err
    assert _stage(take)[0] == 24.0


def test_a_file_batch_did_not_write_is_never_replaced_without_force(tmp_path, capsys):
    lib, out = _library(tmp_path, settings=None), tmp_path / "out"
    (out / "cmu").mkdir(parents=True)
    mine = out / "cmu" / "07_05-walk.usdc"
    mine.write_text("#usda 1.0\n")
    assert main(["batch", str(lib), "-o", str(out), "--jobs", "1"]) == 2
    assert f"{mine}: it is not a take mocap2usd wrote" in capsys.readouterr().err
    assert mine.read_text() == "#usda 1.0\n"
    assert not (out / "vicon").exists()


@pytest.mark.parametrize("text,line,message", [
    ('["cmu"]\nfsp = 30\n', 2, "unknown setting 'fsp' in [cmu] (did you mean fps?); settings: "),
    ('["cmu"]\nrate = "fast"\n', 2, "rate must be a number of frames per second from 0.001 "
                                    "to 1e+06, not 'fast' (for cmu/07_05-walk.amc)"),
    ('[defaults]\nname = "x"\n', 2, "a name belongs to one take's table, not to [defaults]"),
    ('["vicon"]\nname = "x"\n', 2, "[vicon] is a folder: a name belongs to one take's table "
                                   "(it would name every take below it 'x')"),
    ('["cmu"\nfps = 30\n', 1, "not valid TOML: "),
    ('fps = 30\n', 1, "'fps' is a value outside any table; put it under [defaults] or a "
                      "folder's or take's table"),
])
def test_a_bad_settings_file_is_named_with_its_line_before_any_take_converts(
        tmp_path, capsys, text, line, message):
    lib, out = _library(tmp_path, settings=text), tmp_path / "out"
    assert main(["batch", str(lib), "-o", str(out), "--jobs", "1"]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"{lib / 'takes.toml'}:{line}: {message}"), err
    assert not list(out.rglob("*.usdc")) if out.exists() else True


def test_a_table_that_names_nothing_is_a_warning_and_no_settings_ignores_the_file(
        tmp_path, capsys):
    lib, out = _library(tmp_path, settings='["cmu/07_05-wlak.amc"]\nrate = 30\n'), \
        tmp_path / "out"
    assert main(["batch", str(lib), "-o", str(out), "--jobs", "1", "--dry-run"]) == 0
    assert (f"{lib / 'takes.toml'}:1: warning: [cmu/07_05-wlak.amc] names no take or folder "
            f"below {lib}") in capsys.readouterr().err
    (lib / "takes.toml").write_text("not toml [")
    assert main(["batch", str(lib), "-o", str(out), "--jobs", "1", "--no-settings"]) == 0
    assert _stage(out / "cmu" / "07_05-walk.usdc")[0] == 120.0


def test_settings_read_most_specific_last(tmp_path):
    from mocap2usd.options import ConvertOptions
    path = tmp_path / "takes.toml"
    path.write_text(SETTINGS)
    settings = read_settings(path)
    opts, name = settings.for_take("vicon/Forrest.Jumping.amc", ConvertOptions(units="m"))
    assert (opts.fps, opts.up_axis, opts.start_frame, opts.units, name) == (
        60, "Z", 1001, "m", "forrest_jump")
    opts, name = settings.for_take("elsewhere/x.amc", ConvertOptions(fps=30))
    assert (opts.fps, name) == (120, None)        # the file's defaults win over the batch's
    assert settings.unused() == [("cmu", 13)]
