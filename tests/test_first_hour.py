"""Mistakes a newcomer makes on the command line, and the messages that tell them what to
type: typos in options and choices, a value starting with '-', files of another kind."""

from __future__ import annotations

import pytest

from conftest import DATA, SAMPLE_AMC, SAMPLE_ASF
from mocap2usd.cli import main


def _err(argv, capsys):
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main([str(a) for a in argv])
    assert e.value.code == 2
    return capsys.readouterr().err


def test_a_mistyped_option_gets_the_commands_own_error_and_the_nearest_option(tmp_path,
                                                                              capsys):
    err = _err(["convert", SAMPLE_ASF, SAMPLE_AMC, "-o", tmp_path / "t.usdc", "--fsp", "30"],
               capsys)
    assert err == ("mocap2usd convert: error: unrecognized arguments: --fsp 30 (did you mean "
                   "--fps?)\n('mocap2usd convert --help' lists the options)\n")


def test_a_mistyped_choice_says_the_nearest_one_in_one_line(tmp_path, capsys):
    err = _err(["retime", tmp_path / "t.usdc", "-o", tmp_path / "r.usdc", "--mode", "bak"],
               capsys)
    assert err == ("mocap2usd retime: error: argument --mode: invalid choice: 'bak' (choose "
                   "from 'bake', 'clips', 'offset') (did you mean 'bake'?)\n"
                   "('mocap2usd retime --help' lists the options)\n")
    assert "usage:" not in err


def test_a_mistyped_command_says_the_nearest_command(capsys):
    err = _err(["convrt", "x"], capsys)
    assert err.startswith("mocap2usd: error: argument COMMAND: invalid choice: 'convrt'")
    assert "(did you mean 'convert'?)" in err


def test_a_value_starting_with_a_dash_is_shown_how_to_write(tmp_path, capsys):
    err = _err(["retime", tmp_path / "t.usdc", "-o", tmp_path / "r.usdc", "--key", "-5:0"],
               capsys)
    assert err == ("mocap2usd retime: error: argument --key: expected one argument (a value "
                   "that starts with '-' is written --key=VALUE, e.g. --key=-5:0)\n"
                   "('mocap2usd retime --help' lists the options)\n")


@pytest.mark.parametrize("given,want", [("z", "Z"), ("Z", "Z"), ("y", "Y")])
def test_choices_are_read_in_any_case(tmp_path, given, want):
    from pxr import Usd, UsdGeom
    out = tmp_path / "t.usdc"
    assert main(["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", str(out), "--up-axis",
                 given]) == 0
    assert UsdGeom.GetStageUpAxis(Usd.Stage.Open(str(out))) == want


def _bvh():
    if not DATA.is_dir():
        pytest.skip(f"shared test data not found at {DATA}")
    return DATA / "bvh" / "mocapbank.bvh"


def test_a_bvh_given_as_the_skeleton_is_named_with_the_command_that_reads_it(tmp_path,
                                                                             capsys):
    bvh = _bvh()
    assert main(["convert", str(bvh), str(SAMPLE_AMC), "-o", str(tmp_path / "t.usdc")]) == 2
    assert capsys.readouterr().err == (
        f"mocap2usd convert: error: {bvh}: is a BVH file, which holds its own skeleton: "
        f"mocap2usd convert {bvh} -o t.usdc\n")


def test_a_bvh_given_as_the_motion_is_named(tmp_path, capsys):
    bvh = _bvh()
    assert main(["convert", str(SAMPLE_ASF), str(bvh), "-o", str(tmp_path / "t.usdc")]) == 2
    assert capsys.readouterr().err == (
        f"mocap2usd convert: error: {bvh}: is a BVH file, not AMC motion; a BVH converts on "
        f"its own: mocap2usd convert {bvh} -o t.usdc\n")


def test_skeleton_and_motion_swapped_say_which_comes_first(tmp_path, capsys):
    assert main(["convert", str(SAMPLE_AMC), str(SAMPLE_ASF), "-o",
                 str(tmp_path / "t.usdc")]) == 2
    assert capsys.readouterr().err == (
        f"mocap2usd convert: error: {SAMPLE_AMC} is the motion and {SAMPLE_ASF} the "
        f"skeleton: the skeleton (.asf) comes first: mocap2usd convert {SAMPLE_ASF} "
        f"{SAMPLE_AMC} -o t.usdc\n")


@pytest.mark.parametrize("command", ["inspect", "validate", "retime", "preview", "export"])
def test_a_capture_given_where_usd_belongs_says_convert_it_first(tmp_path, capsys, command):
    extra = {"retime": ["-o", tmp_path / "r.usdc", "--speed", "2"],
             "preview": ["-o", tmp_path / "p.png"], "export": ["-o", tmp_path / "x.bvh"]}
    capsys.readouterr()
    rc = main([command, str(SAMPLE_AMC), *map(str, extra.get(command, []))])
    assert rc == 1
    out = capsys.readouterr()
    assert (f"{SAMPLE_AMC}: is AMC motion, not USD: convert it first (mocap2usd convert "
            f"SKELETON.asf {SAMPLE_AMC} -o TAKE.usdc)") in out.err + out.out


def test_usd_given_to_convert_points_at_inspect(tmp_path, capsys):
    take = tmp_path / "t.usdc"
    assert main(["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", str(take)]) == 0
    capsys.readouterr()
    assert main(["convert", str(take), "-o", str(tmp_path / "again.usdc")]) == 2
    assert capsys.readouterr().err == (
        f"mocap2usd convert: error: {take}: is already USD (a take?); convert reads ASF + "
        f"AMC or BVH. 'mocap2usd inspect {take}' shows what it holds\n")


def test_refreshing_a_layer_with_the_wrong_command_names_the_right_one(tmp_path, capsys):
    take, edited = tmp_path / "t.usdc", tmp_path / "e.usdc"
    assert main(["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", str(take)]) == 0
    assert main(["edit", str(take), "-o", str(edited), "--mirror"]) == 0
    capsys.readouterr()
    assert main(["retime", "--refresh", str(edited)]) == 1
    assert capsys.readouterr().err == (
        f"mocap2usd retime: error: {edited}: is not a retime layer (it records no retime); "
        f"it is an edit layer: 'mocap2usd edit --refresh {edited}' remakes it\n")


def test_the_command_line_speaks_flags_and_the_library_parameters(tmp_path, capsys):
    from mocap2usd import convert
    out = tmp_path / "t.usdc"
    capsys.readouterr()
    assert main(["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", str(out),
                 "--meters-per-unit", "0.5"]) == 0
    err = capsys.readouterr().err
    assert err.rstrip().endswith("(now 0.5 m per unit; set --meters-per-unit)")
    assert "meters_per_unit" not in err
    result = convert(SAMPLE_ASF, SAMPLE_AMC, tmp_path / "u.usdc", meters_per_unit=0.5)
    assert result.warnings[-1].endswith("(now 0.5 m per unit; set meters_per_unit)")
    assert "--" not in result.warnings[-1]


def test_inspect_prints_plain_text_not_python_reprs(tmp_path, capsys):
    take, late, hero = tmp_path / "t.usdc", tmp_path / "l.usdc", tmp_path / "h.usdc"
    assert main(["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", str(take)]) == 0
    assert main(["retime", str(take), "-o", str(late), "--key", "100:110"]) == 0
    assert main(["retarget", str(late), "-o", str(hero), "--to",
                 str(SAMPLE_ASF.parents[1] / "mocap2usd" / "characters" / "rigify.usdc"),
                 "--map", "cmu-rigify"]) == 0
    for layer in (take, late, hero):
        capsys.readouterr()
        assert main(["inspect", str(layer)]) == 0
        text = capsys.readouterr().out
        for repr_mark in ("{'", "': ", "[(", "Vt.", "Gf.", "True", "False", "None"):
            assert repr_mark not in text, (layer.name, repr_mark)


def test_a_long_take_baked_as_text_warns_with_its_size(tmp_path, capsys, monkeypatch):
    from mocap2usd.usd import layering
    monkeypatch.setattr(layering, "TEXT_LAYER_FRAMES", 100)
    take = tmp_path / "t.usdc"
    assert main(["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", str(take)]) == 0
    out = tmp_path / "slow.usda"
    capsys.readouterr()
    assert main(["retime", str(take), "-o", str(out), "--speed", "0.5"]) == 0
    err = capsys.readouterr().err
    size = out.stat().st_size / 2**20
    assert err == (f"{out}: warning: 479 frames of samples as text make a {size:,.0f} MiB "
                   f"layer, slow to open in every consumer; write .usdc for a long take "
                   f"(crate is several times smaller and opens ~15x faster)\n")
    assert main(["retime", str(take), "-o", str(tmp_path / "slow.usdc"), "--speed",
                 "0.5"]) == 0
    assert capsys.readouterr().err == ""


def test_many_contacts_are_summarised_and_json_lists_them_all(tmp_path, capsys):
    from mocap2usd.cli import _contact_summary
    spans = [(float(a), float(a + 5)) for a in range(0, 100, 10)] + [(200.0, 290.0)]
    assert _contact_summary(spans) == ("11 contacts, the longest 200-290; the first: 0-5, "
                                       "10-15, 20-25, 30-35, 40-45, 50-55, ... (--json lists "
                                       "them all)")
    assert _contact_summary(spans[:2]) == "0-5, 10-15"
    assert _contact_summary([]) == "none"


@pytest.mark.parametrize("rate,frames,total", [(40, 12, 300), (30, 6, 200), (24, 24, 1000)])
def test_gif_delays_keep_the_rate_on_average(rate, frames, total):
    from mocap2usd.commands.preview import gif_delays
    delays = gif_delays(frames, rate)
    assert len(delays) == frames and sum(delays) == total
    assert all(d >= 20 and d % 10 == 0 for d in delays)


def test_a_gif_faster_than_viewers_play_says_its_real_speed(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    take, gif = tmp_path / "t.usdc", tmp_path / "t.gif"
    assert main(["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", str(take)]) == 0
    capsys.readouterr()
    assert main(["preview", str(take), "-o", str(gif), "--range", "1:20", "--size",
                 "120x120"]) == 0
    assert capsys.readouterr().err == (
        f"{gif}: warning: GIF delays are whole hundredths of a second of at least 20 ms in "
        f"most viewers: it plays at 50 frames/s, not 120 (use a larger step)\n")
    assert main(["preview", str(take), "-o", str(gif), "--range", "1:20", "--step", "3",
                 "--size", "120x120", "--force"]) == 0
    assert capsys.readouterr().err == ""


def _sample_take(tmp_path, capsys):
    take = tmp_path / "walk.usdc"
    assert main(["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", str(take)]) == 0
    capsys.readouterr()
    return take


def test_the_shipped_character_is_written_beside_the_layer_and_recorded_by_name(tmp_path,
                                                                                capsys):
    from pxr import Sdf, Usd

    from mocap2usd._version import __version__
    from mocap2usd.files import sha256
    from mocap2usd.shipped import shipped_characters
    from mocap2usd.usd.validate import validate_file
    take = _sample_take(tmp_path, capsys)
    out = tmp_path / "walk.rigify.usdc"
    assert main(["retarget", str(take), "-o", str(out), "--to", "rigify", "--map",
                 "cmu-rigify"]) == 0
    copy = tmp_path / "rigify.usdc"
    assert capsys.readouterr().out.rstrip().endswith(
        f"; wrote the shipped rigify character as {copy}")
    assert copy.read_bytes() == shipped_characters()["rigify"].read_bytes()
    layer = Sdf.Layer.FindOrOpen(str(out))
    assert list(layer.subLayerPaths) == ["./rigify.usdc"]
    record = layer.customLayerData["mocap2usd"]["retarget"]
    assert dict(record["character"]) == {"shipped": "rigify", "package": "mocap2usd",
                                         "version": __version__}
    assert dict(record["inputs"]["map"])["shipped"] == "cmu-rigify"
    assert "site-packages" not in str(dict(layer.customLayerData))
    assert not [f for f in validate_file(out) if f.severity != "info"]
    assert Usd.Stage.Open(str(out)).GetPrimAtPath("/root/metarig/walk_Retarget")

    # a second take onto the same folder reuses the copy; the copy is never replaced
    again = tmp_path / "again.rigify.usdc"
    assert main(["retarget", str(take), "-o", str(again), "--to", "rigify", "--map",
                 "cmu-rigify"]) == 0
    assert "wrote the shipped" not in capsys.readouterr().out
    before = sha256(copy)
    copy.write_bytes(b"#usda 1.0\n")
    err = _err_rc(["retarget", str(take), "-o", str(tmp_path / "third.usdc"), "--to",
                   "rigify", "--map", "cmu-rigify"], capsys)
    assert err == (f"mocap2usd retarget: error: --to rigify: {copy} is there and is not "
                   f"mocap2usd's shipped rigify character; give that file itself as the "
                   f"character, or move it away\n")
    assert not (tmp_path / "third.usdc").exists() and before != sha256(copy)


def _err_rc(argv, capsys, code=2):
    capsys.readouterr()
    assert main([str(a) for a in argv]) == code
    return capsys.readouterr().err


def test_a_failed_retarget_onto_the_shipped_character_leaves_no_copy(tmp_path, capsys):
    take = _sample_take(tmp_path, capsys)
    bad = tmp_path / "bad.json"
    bad.write_text('{"joints": {"nosuchjoint": "thigh_L"}}')
    err = _err_rc(["retarget", str(take), "-o", str(tmp_path / "o.usdc"), "--to", "rigify",
                   "--map", str(bad)], capsys, code=1)
    assert "nosuchjoint" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.json", "walk.usdc"]


def test_an_unknown_character_name_lists_the_shipped_ones(tmp_path, capsys):
    take = _sample_take(tmp_path, capsys)
    err = _err_rc(["retarget", str(take), "-o", str(tmp_path / "o.usdc"), "--to", "rigfy",
                   "--map", "cmu-rigify"], capsys)
    assert err == ("mocap2usd retarget: error: --to rigfy: no such file, nor a shipped "
                   "character (shipped: rigify)\n")


def test_a_layer_made_with_another_shipped_map_is_stale_by_name(tmp_path, capsys):
    from pxr import Sdf

    from mocap2usd._version import __version__
    from mocap2usd.usd.validate import validate_file
    take = _sample_take(tmp_path, capsys)
    out = tmp_path / "walk.rigify.usda"
    assert main(["retarget", str(take), "-o", str(out), "--to", "rigify", "--map",
                 "cmu-rigify"]) == 0
    layer = Sdf.Layer.FindOrOpen(str(out))
    data = dict(layer.customLayerData)
    record = dict(data["mocap2usd"]["retarget"])
    record["inputs"] = {**record["inputs"],
                        "map": {**record["inputs"]["map"], "sha256": "0" * 64}}
    data["mocap2usd"] = {**data["mocap2usd"], "retarget": record}
    layer.customLayerData = data
    layer.Save()
    errors = [f.message for f in validate_file(out) if f.severity == "error"]
    assert len(errors) == 1 and errors[0].startswith(
        f"{out}: made from the map shipped cmu-rigify of mocap2usd {__version__} with sha256 "
        f"{'0' * 64}, which now has sha256 ")


@pytest.mark.parametrize("text,want", [
    ("captured at fps:30 by a Vicon system", 30.0), ("fps = 60", 60.0),
    ("recorded at 120 Hz", 120.0), ("60 frames per second", 60.0), ("100fps", 100.0),
    ("Synthetic skeleton, 31 bones", None), ("see fps notes", None)])
def test_a_frame_rate_stated_in_the_asf_documentation_is_found(text, want):
    from mocap2usd.read.asf import documented_rate
    found = documented_rate(["first line", text], [5, 6])
    assert (found[0] if found else None) == want
    if found:
        assert found[1] == 6


def test_a_documented_rate_other_than_the_default_is_noted_with_its_line(tmp_path, capsys):
    from mocap2usd.commands.convert import convert
    asf = tmp_path / "doc.asf"
    asf.write_text(SAMPLE_ASF.read_text().replace(
        ":documentation", ":documentation\n  captured at fps:30 by a Vicon system", 1))
    line = asf.read_text().splitlines().index("  captured at fps:30 by a Vicon system") + 1
    capsys.readouterr()
    assert main(["convert", str(asf), str(SAMPLE_AMC), "-o", str(tmp_path / "a.usdc")]) == 0
    assert capsys.readouterr().err == (
        f"{asf}:{line}: warning: its :documentation states 30 fps, but AMC files carry no "
        f"rate, so the take is 120 fps (CMU's); set --fps 30 if that is the capture rate\n")
    result = convert(asf, SAMPLE_AMC, tmp_path / "b.usdc")
    assert result.warnings[-1].endswith("set fps=30 if that is the capture rate")
    # said once the rate is given, or when the file states none
    assert not convert(asf, SAMPLE_AMC, tmp_path / "c.usdc", fps=30).warnings
    assert not convert(SAMPLE_ASF, SAMPLE_AMC, tmp_path / "d.usdc").warnings


def test_an_fbx_file_given_where_a_take_belongs_is_named_with_how_to_convert_it(tmp_path,
                                                                                capsys):
    fbx = tmp_path / "take.fbx"
    fbx.write_text("; FBX 7.4.0 project file\nFBXHeaderExtension:  {\n}\n")
    capsys.readouterr()
    code = main(["retime", str(fbx), "-o", str(tmp_path / "r.usdc"), "--speed", "2"])
    assert code == 1
    assert capsys.readouterr().err == (f"mocap2usd retime: error: {fbx}: is an FBX file, "
                                       f"not USD: convert it first (mocap2usd convert {fbx} "
                                       f"-o TAKE.usdc)\n")


def test_inspect_of_an_fbx_file_says_what_it_holds(tmp_path, capsys):
    fbx = tmp_path / "take.fbx"
    fbx.write_text("; FBX 7.4.0 project file\n"
                   "GlobalSettings:  {\n\tProperties70:  {\n"
                   "\t\tP: \"UpAxis\", \"int\", \"Integer\", \"\",2\n"
                   "\t\tP: \"FrontAxis\", \"int\", \"Integer\", \"\",1\n"
                   "\t\tP: \"FrontAxisSign\", \"int\", \"Integer\", \"\",-1\n"
                   "\t\tP: \"TimeMode\", \"enum\", \"\", \"\",11\n\t}\n}\n"
                   "Objects:  {\n\tModel: 1, \"Model::Hips\", \"LimbNode\" {\n\t}\n"
                   "\tModel: 2, \"Model::Knee\", \"LimbNode\" {\n\t}\n"
                   "\tAnimationStack: 5, \"AnimStack::Take 001\", \"\" {\n"
                   "\t\tProperties70:  {\n"
                   "\t\t\tP: \"LocalStop\", \"KTime\", \"Time\", \"\",46186158000\n"
                   "\t\t}\n\t}\n}\n"
                   "Connections:  {\n\tC: \"OO\",1,0\n\tC: \"OO\",2,1\n}\n")
    capsys.readouterr()
    assert main(["inspect", str(fbx)]) == 0
    assert capsys.readouterr().out == (
        f"{fbx}\n\nFBX 7400 ASCII, Z up, metersPerUnit 0.01, 24 fps\n\n"
        f"animation stacks (1):\n  Take 001: 0 s to 1 s\n\nmodels: 2 LimbNode\n\n"
        f"skeleton (2 joints):\n  Hips\n    Knee\n\n"
        f"convert it: mocap2usd convert {fbx} -o TAKE.usdc\n")
    assert main(["inspect", str(fbx), "--json"]) == 0
    import json
    info = json.loads(capsys.readouterr().out)
    assert info["stacks"] == [{"name": "Take 001", "start": 0.0, "end": 1.0}]
