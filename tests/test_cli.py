"""The command line: exit codes, messages, --json, overwrite rules, odd paths."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from mocap2usd.cli import build_parser, main

from conftest import ROOT, SAMPLE_AMC, SAMPLE_ASF, shared





@pytest.mark.processes
def test_python_dash_m_runs_the_sample(tmp_path):
    out = tmp_path / "walk.usdc"
    proc = subprocess.run([sys.executable, "-m", "mocap2usd", "convert", str(SAMPLE_ASF),
                           str(SAMPLE_AMC), "-o", str(out), "--json"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["frames"] == 240 and summary["joints"] == 38
    assert summary["fps"] == 120 and summary["units"] == "cm"
    assert summary["output"] == str(out) and out.is_file()
    assert set(summary) >= {"warnings", "seconds", "meters_per_unit"}


def _option_strings(parser):
    return [s for a in parser._actions for s in a.option_strings if s not in ("-h", "--help")]


def test_every_option_is_documented_in_help():
    parser = build_parser()
    subs = parser._subparsers._group_actions[0].choices
    for name, sub in subs.items():
        text = sub.format_help()
        for action in sub._actions:
            if action.option_strings and action.help in (None, ""):
                pytest.fail(f"{name} {action.option_strings} has no help")
        for opt in _option_strings(sub):
            assert opt in text, (name, opt)
    assert "120" in subs["convert"].format_help()      # the default fps is stated


def test_overwrite_needs_force(tmp_path, capsys):
    out = tmp_path / "a.usda"
    assert main(["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", str(out)]) == 0
    before = out.read_bytes()
    assert main(["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
    assert out.read_bytes() == before
    assert main(["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", str(out), "--force",
                 "--fps", "60"]) == 0
    assert out.read_bytes() != before


def test_never_writes_over_a_source(tmp_path, capsys):
    asf = tmp_path / "s.usda"
    asf.write_bytes(SAMPLE_ASF.read_bytes())
    assert main(["convert", str(asf), str(SAMPLE_AMC), "-o", str(asf), "--force"]) == 2
    assert "source" in capsys.readouterr().err
    assert asf.read_bytes() == SAMPLE_ASF.read_bytes()


def test_bad_input_exits_1_with_file_line_token(tmp_path, capsys):
    bad = tmp_path / "bad.amc"
    text = SAMPLE_AMC.read_text().split("\n")
    text[10] = text[10].split()[0] + " oops" + " 0" * (len(text[10].split()) - 2)
    bad.write_text("\n".join(text))
    out = tmp_path / "x.usdc"
    assert main(["convert", str(SAMPLE_ASF), str(bad), "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert f"{bad}:11:" in err and "'oops'" in err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["bad.amc"]


@pytest.mark.parametrize("argv,code,words", [
    (["convert", "nope.asf", "nope.amc", "-o", "x.usda"], 1, "cannot read nope.asf"),
    (["convert", "a.asf", "b.amc", "-o", "x.fbx"], 2, "unknown output extension"),
    (["convert", "a.asf", "b.amc", "-o", "x.usda", "--fps", "0"], 2, "--fps"),
    (["convert", "a.asf", "b.amc", "-o", "x.usda", "--units", "ft"], 2, "--units"),
    (["convert", "a.asf", "b.amc"], 2, "-o"),
    (["validate", "missing.usda"], 1, "cannot read missing.usda"),
])
def test_unusable_arguments_and_inputs(tmp_path, monkeypatch, capsys, argv, code, words):
    monkeypatch.chdir(tmp_path)
    try:
        got = main(argv)
    except SystemExit as e:        # argparse's own errors
        got = e.code
    assert got == code
    assert words in capsys.readouterr().err


def test_paths_with_spaces_and_non_ascii(tmp_path):
    folder = tmp_path / "Aufnahmen März" / "take one"
    folder.mkdir(parents=True)
    out = folder / "Gang über.usda"
    assert main(["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", str(out)]) == 0
    assert main(["validate", str(out)]) == 0


def test_missing_policy_from_the_command_line(tmp_path, capsys):
    text = SAMPLE_AMC.read_text().split("\n")
    amc = tmp_path / "gap.amc"
    amc.write_text("\n".join(ln for i, ln in enumerate(text) if i != 40))
    assert main(["convert", str(SAMPLE_ASF), str(amc), "-o", str(tmp_path / "a.usdc")]) == 1
    assert "has no line for bone" in capsys.readouterr().err
    assert main(["convert", str(SAMPLE_ASF), str(amc), "-o", str(tmp_path / "a.usdc"),
                 "--missing", "hold", "--json"]) == 0
    captured = capsys.readouterr()
    assert "filled 1 missing bone line" in captured.err


def test_shared_take_converts_from_the_command_line(tmp_path):
    out = tmp_path / "hdm.usdz"
    asf, amc = shared("hdm05")
    assert main(["convert", str(asf), str(amc), "-o", str(out)]) == 0
    assert out.stat().st_size > 0


@pytest.mark.parametrize("command", ["validate", "inspect", "retime", "preview"])
@pytest.mark.parametrize("content,name", [(b"hello\n", "notusd.usda"),
                                          (b"garbage", "bad.usdc")])
def test_files_usd_cannot_read_get_a_message_not_a_traceback(tmp_path, capsys, command,
                                                             content, name):
    bad = tmp_path / name
    bad.write_bytes(content)
    argv = [command, str(bad)]
    if command == "retime":
        argv += ["-o", str(tmp_path / "out.usda"), "--speed", "2"]
    if command == "preview":
        argv += ["-o", str(tmp_path / "out.png")]
    assert main(argv) == 1
    err = capsys.readouterr()
    text = err.out + err.err
    assert "cannot be opened as USD" in text and "Traceback" not in text
    assert not (tmp_path / "out.usda").exists() and not (tmp_path / "out.png").exists()


def test_cli_messages_name_flags_where_the_library_names_parameters(tmp_path, capsys):
    take = tmp_path / "walk.usdc"
    assert main(["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", str(take)]) == 0
    capsys.readouterr()
    out = tmp_path / "x.usda"
    assert main(["retime", str(take), "-o", str(out), "--key", "150:160", "--key",
                 "140:150"]) == 2
    assert "--key 140:150 after 150:160" in capsys.readouterr().err
    assert main(["retime", str(take), "-o", str(out), "--key", "150:160", "--curve",
                 "smooth", "--mode", "clips"]) == 2
    err = capsys.readouterr().err
    assert "use --mode bake for --curve smooth" in err and "mode='bake'" not in err
    assert not out.exists()


def test_parse_errors_suggest_the_missing_flag_on_the_command_line(tmp_path, capsys):
    lines = SAMPLE_AMC.read_text().split("\n")
    cut = next(i for i, ln in enumerate(lines) if ln.startswith("lfemur"))
    bad = tmp_path / "gap.amc"
    bad.write_text("\n".join(lines[:cut] + lines[cut + 1:]))
    assert main(["convert", str(SAMPLE_ASF), str(bad), "-o", str(tmp_path / "g.usdc")]) == 1
    err = capsys.readouterr().err
    assert "use --missing hold or --missing rest to fill" in err, err
    from mocap2usd import ParseError, read_amc, read_asf
    with pytest.raises(ParseError) as e:
        read_amc(bad, read_asf(SAMPLE_ASF))
    assert "use missing='hold' or missing='rest' to fill" in str(e.value)


def test_marked_names_render_as_parameters_or_flags():
    from mocap2usd.cli import FLAGS
    from mocap2usd.errors import render
    text = "<<keys>> 1:2; use <<mode=bake>>, <<keep_ends=False>>, <<force=True>>, <<fps>>"
    assert render(text) == "keys 1:2; use mode='bake', keep_ends=False, force=True, fps"
    assert render(text, FLAGS) == "--key 1:2; use --mode bake, --no-keep-ends, --force, --fps"


def test_no_module_of_the_package_imports_its_init():
    import ast
    pkg = ROOT / "mocap2usd"
    for path in pkg.glob("*.py"):
        if path.name == "__init__.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                assert not (node.level == 1 and node.module is None), \
                    f"{path.name}: 'from . import ...' runs the package __init__"
                assert node.module != "mocap2usd" or node.level, path.name
            elif isinstance(node, ast.Import):
                assert "mocap2usd" not in [a.name for a in node.names], path.name


def test_every_public_module_declares_all_and_the_package_exports_what_it_names():
    import importlib
    import mocap2usd
    for path in sorted((ROOT / "mocap2usd").rglob("*.py")):
        if path.stem.startswith("_"):
            continue
        if path.parent.name == "blender":     # the Blender add-on: it runs inside Blender
            continue
        dotted = ".".join(path.relative_to(ROOT).with_suffix("").parts)
        mod = importlib.import_module(dotted)
        assert hasattr(mod, "__all__"), dotted
        for name in mod.__all__:
            assert hasattr(mod, name), (dotted, name)
    for name in mocap2usd.__all__:
        assert hasattr(mocap2usd, name), name
    assert isinstance(mocap2usd.forward_kinematics(
        mocap2usd.read_amc(SAMPLE_AMC, mocap2usd.read_asf(SAMPLE_ASF))), mocap2usd.Pose)


def test_blender_addon_writes_the_shipped_add_on_into_a_folder_and_refuses_to_overwrite(
        tmp_path, capsys):
    from mocap2usd.shipped import BLENDER_ADDON, blender_addon
    assert main(["blender-addon", "-o", str(tmp_path)]) == 0
    written = tmp_path / BLENDER_ADDON
    assert written.read_bytes() == blender_addon().read_bytes()
    assert "bl_info" in written.read_text() and "USDHook" in written.read_text()
    assert f"wrote {written}" in capsys.readouterr().out
    assert main(["blender-addon", "-o", str(tmp_path)]) == 2
    assert "already exists (use --force to overwrite)" in capsys.readouterr().err
    written.write_text("old")
    assert main(["blender-addon", "-o", str(written), "--force"]) == 0
    assert written.read_bytes() == blender_addon().read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == [BLENDER_ADDON]   # no temporaries


@pytest.mark.parametrize("name", ["addon.txt", "my-addon.py", "1st.py"])
def test_blender_addon_refuses_a_file_name_blender_cannot_load_as_a_module(tmp_path, capsys,
                                                                             name):
    assert main(["blender-addon", "-o", str(tmp_path / name)]) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path / name}: the add-on is a .py file named as a Python module" in err
    assert list(tmp_path.iterdir()) == []
