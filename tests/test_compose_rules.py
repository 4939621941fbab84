"""What composing takes needs besides each command working: stale layers refused by every
command, refreshes that keep the moment, relinking a moved source, inspect and preview of
any take, and validate judging each kind of stage for what it must hold."""

from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest
from pxr import Sdf, Usd

from conftest import ROOT, SAMPLE_AMC, SAMPLE_ASF
from usdeval import joint_world
from mocap2usd.cli import main
from mocap2usd.usd.validate import validate_file

RIGIFY = ROOT / "mocap2usd" / "characters" / "rigify.usdc"


def _convert(out, *extra):
    assert main(["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", str(out), "--force",
                 *map(str, extra)]) == 0


@pytest.fixture
def stale(tmp_path):
    """(take, bake layer over it) with the take reconverted since (another start frame)."""
    take, layer = tmp_path / "walk.usdc", tmp_path / "late.usdc"
    _convert(take)
    assert main(["retime", str(take), "-o", str(layer), "--key", "100:110"]) == 0
    _convert(take, "--start-frame", 1001)
    return take, layer


COMMANDS = {
    "export": lambda layer, out: ["export", layer, "-o", out.with_suffix(".bvh")],
    "export_amc": lambda layer, out: ["export", layer, "-o", out.with_suffix(".amc"), "--asf",
                                      SAMPLE_ASF],
    "preview": lambda layer, out: ["preview", layer, "-o", out.with_suffix(".png"),
                                   "--frames", "100"],
    "retime": lambda layer, out: ["retime", layer, "-o", out, "--speed", "2"],
    "edit": lambda layer, out: ["edit", layer, "-o", out, "--mirror"],
    "retarget": lambda layer, out: ["retarget", layer, "-o", out, "--to", RIGIFY, "--map",
                                    "cmu-rigify"],
}


@pytest.mark.parametrize("command", list(COMMANDS))
def test_every_command_refuses_a_stale_layer_with_validates_message(stale, tmp_path, capsys,
                                                                     command):
    _take, layer = stale
    finding = next(f for f in validate_file(layer) if f.validator.endswith("StaleRetime"))
    out = tmp_path / "out.usdc"
    argv = [str(a) for a in COMMANDS[command](layer, out)]
    capsys.readouterr()
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert finding.message in err
    assert f"'mocap2usd retime --refresh {layer}'" in err and "--allow-stale" in err
    assert not list(tmp_path.glob("out.*"))


@pytest.mark.parametrize("command", list(COMMANDS))
def test_allow_stale_goes_on_with_a_warning(stale, tmp_path, capsys, command):
    _take, layer = stale
    out = tmp_path / "out.usdc"
    argv = [str(a) for a in COMMANDS[command](layer, out)] + ["--allow-stale"]
    capsys.readouterr()
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert re.search(r": warning: .*made from \./walk\.usdc with sha256 .*going on: "
                     r"--allow-stale", err), err
    assert list(tmp_path.glob("out.*"))


def test_a_refresh_across_a_start_frame_keeps_the_pose_at_the_moment(tmp_path, capsys):
    take, layer = tmp_path / "walk.usdc", tmp_path / "late.usdc"
    _convert(take)
    before = joint_world(Usd.Stage.Open(str(take)), [150.0])
    assert main(["retime", str(take), "-o", str(layer), "--key", "150:160"]) == 0
    _convert(take, "--start-frame", 1001)
    capsys.readouterr()
    assert main(["retime", "--refresh", str(layer)]) == 0
    err = capsys.readouterr().err
    assert "the source now plays at 120 time codes/s from 1001 (the layer was made at 120 " \
           "from 1); the same instants are kept: key 150:160 -> 1150:1160" in err
    after = joint_world(Usd.Stage.Open(str(layer)), [1160.0])
    np.testing.assert_allclose(after[..., 3, :3], before[..., 3, :3], atol=1e-4)
    assert not [f for f in validate_file(layer) if f.is_error]


@pytest.mark.parametrize("rate", [60, 24])
def test_a_refresh_across_a_rate_keeps_the_catch_at_its_instant(tmp_path, capsys, rate):
    from mocap2usd.motion.timewarp import record_map
    from mocap2usd.usd.layering import layer_record
    take, layer = tmp_path / "walk.usdc", tmp_path / "late.usdc"
    _convert(take)
    assert main(["retime", str(take), "-o", str(layer), "--key", "150:160"]) == 0
    _convert(take, "--rate", rate, "--start-frame", 1001)
    assert main(["retime", "--refresh", str(layer)]) == 0
    tmap = record_map(layer_record(layer, "retime"))
    # the pose captured 149/120 s after the first frame plays 159/120 s after it
    dst = 1001 + 159 / 120 * rate
    assert float(tmap(np.array([dst]))[0]) == pytest.approx(1001 + 149 / 120 * rate, abs=1e-9)
    frames = np.arange(Usd.Stage.Open(str(layer)).GetStartTimeCode(), dst + 2)
    nearest = frames[np.argmin(np.abs(frames - dst))]
    assert abs(nearest - dst) <= 0.5                   # within half an output frame
    assert "key 150:160 -> " in capsys.readouterr().err


def test_a_refresh_whose_key_leaves_the_take_is_refused_naming_it(tmp_path, capsys):
    take, layer = tmp_path / "walk.usdc", tmp_path / "late.usdc"
    _convert(take)
    assert main(["retime", str(take), "-o", str(layer), "--key", "230:235"]) == 0
    amc = tmp_path / "short.amc"
    text = SAMPLE_AMC.read_text().split("\n")
    cut = next(i for i, ln in enumerate(text) if ln.strip() == "120")
    amc.write_text("\n".join(text[:cut]) + "\n")
    assert main(["convert", str(SAMPLE_ASF), str(amc), "-o", str(take), "--force"]) == 0
    capsys.readouterr()
    assert main(["retime", "--refresh", str(layer)]) == 2
    assert "230" in capsys.readouterr().err


def test_relink_points_a_layer_at_its_moved_and_renamed_source(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    take, layer = a / "walk.usdc", tmp_path / "late.usda"
    _convert(take)
    assert main(["retime", str(take), "-o", str(layer), "--key", "100:110", "--mode",
                 "clips"]) == 0
    before = joint_world(Usd.Stage.Open(str(layer)), [110.0])
    shutil.move(take, b / "renamed.usdc")
    capsys.readouterr()
    assert main(["validate", str(layer)]) == 1
    err = capsys.readouterr()
    assert "Warning: in" not in err.err and "USD: Could not load sublayer" in err.err
    assert main(["relink", str(layer), "--source", str(b / "renamed.usdc")]) == 0
    assert capsys.readouterr().out == \
        f"relinked {layer}: source ./a/walk.usdc -> ./b/renamed.usdc\n"
    assert main(["validate", str(layer)]) == 0
    layer_obj = Sdf.Layer.FindOrOpen(str(layer))
    assert list(layer_obj.subLayerPaths) == ["./b/renamed.usdc"]
    after = joint_world(Usd.Stage.Open(str(layer)), [110.0])
    np.testing.assert_array_equal(after, before)


def test_relink_refuses_another_take(tmp_path, capsys):
    take, other, layer = tmp_path / "walk.usdc", tmp_path / "other.usdc", tmp_path / "l.usdc"
    _convert(take)
    _convert(other, "--start-frame", 1001)
    assert main(["retime", str(take), "-o", str(layer), "--speed", "2"]) == 0
    data = layer.read_bytes()
    capsys.readouterr()
    assert main(["relink", str(layer), "--source", str(other)]) == 1
    err = capsys.readouterr().err
    assert f"{other}: is not the source {layer} was made from (./walk.usdc, sha256 " in err
    assert "relink with --force and remake the layer with 'mocap2usd retime --refresh" in err
    assert layer.read_bytes() == data
    assert main(["relink", str(layer), "--source", str(other), "--force"]) == 0
    assert [f.validator for f in validate_file(layer) if f.is_error] == \
        ["mocap2usd:RetimeSource.StaleRetime"]


def test_relink_of_a_plain_take_is_refused(tmp_path, capsys):
    take = tmp_path / "walk.usdc"
    _convert(take)
    assert main(["relink", str(take), "--source", str(take)]) == 1
    assert "is not a layer mocap2usd made over a take" in capsys.readouterr().err


def test_inspect_reports_the_height_along_the_up_axis(tmp_path, capsys):
    y, z = tmp_path / "y.usdc", tmp_path / "z.usdc"
    _convert(y)
    _convert(z, "--up-axis", "Z")
    heights = []
    for p in (y, z):
        capsys.readouterr()
        assert main(["inspect", str(p), "--json"]) == 0
        heights.append(json.loads(capsys.readouterr().out)["figure_height_m"])
    assert heights[1] == pytest.approx(heights[0], rel=1e-6) and heights[0] > 1.0


def _stacked_retime_rows(tmp_path, capsys):
    """(a speed-2 retime over a 100:120 key retime of the sample, inspect's time map rows)."""
    take, keyed, fast = tmp_path / "w.usdc", tmp_path / "k.usdc", tmp_path / "f.usdc"
    _convert(take)
    assert main(["retime", str(take), "-o", str(keyed), "--key", "100:120"]) == 0
    assert main(["retime", str(keyed), "-o", str(fast), "--speed", "2"]) == 0
    capsys.readouterr()
    assert main(["inspect", str(fast), "--json"]) == 0
    return fast, json.loads(capsys.readouterr().out)["time_map"]


def test_inspect_lists_the_knots_of_every_stacked_retime(tmp_path, capsys):
    _fast, rows = _stacked_retime_rows(tmp_path, capsys)
    # the lower key (source 100 at 120) plays at 60.5 after the speed-up
    assert [(d, s) for d, _k, s in rows] == [(1.0, 1.0), (60.5, 100.0), (120.5, 240.0)]
    assert rows[1][1] == "knot of the retime 1 below"


def test_preview_compares_a_retarget_and_its_source_both_ways(tmp_path, capsys):
    take, hero = tmp_path / "w.usdc", tmp_path / "hero.usdc"
    _convert(take)
    assert main(["retarget", str(take), "-o", str(hero), "--to", str(RIGIFY), "--map",
                 "cmu-rigify"]) == 0
    for a, b in ((hero, take), (take, hero)):
        out = tmp_path / f"{a.stem}-{b.stem}.png"
        assert main(["preview", str(a), "-o", str(out), "--compare", str(b), "--frames",
                     "1,100"]) == 0
        assert out.stat().st_size > 1000


def test_preview_pairs_takes_by_time_in_seconds():
    from mocap2usd.commands.preview import paired_times
    # frame 121 of a 120 fps take from 1 is one second in: frame 1025 of a 24 fps take
    np.testing.assert_allclose(paired_times([1, 121, 61], 1, 120, 1001, 24),
                               [1001, 1025, 1013])


def test_preview_warns_when_the_compared_ranges_do_not_overlap(tmp_path, capsys):
    from mocap2usd.commands.preview import preview
    take, short = tmp_path / "w.usdc", tmp_path / "s.usdc"
    _convert(take)
    assert main(["retime", str(take), "-o", str(short), "--range", "1:60", "--speed", "1.0001"]) == 0
    res = preview(take, tmp_path / "c.png", frames=[1, 200], compare=short)
    assert res.warnings == [f"{tmp_path / 'c.png'}: warning: 1 of 2 frames fall outside "
                            f"{short} (1-60, paired by time in seconds from each take's first "
                            f"frame); it holds its first or last pose there"]


def _readme_shot(tmp_path):
    """The guide's shot recipe, written as docs/guide.md gives it."""
    text = (ROOT / "docs" / "guide.md").read_text()
    block = re.search(r"```usda\n(#usda 1\.0.*?)```", text, flags=re.S).group(1)
    return block


def test_the_guides_shot_recipe_validates_as_a_shot(tmp_path, capsys):
    take, late = tmp_path / "punch_kick.usdc", tmp_path / "punch_kick.late.usdc"
    _convert(take, "--rate", 24, "--start-frame", 1001, "--up-axis", "Z")
    assert main(["retime", str(take), "-o", str(late), "--key", "1031:1033"]) == 0
    shot = tmp_path / "shot.usda"
    shot.write_text(_readme_shot(tmp_path))
    capsys.readouterr()
    assert main(["validate", str(shot)]) == 0
    assert capsys.readouterr().out.endswith(
        f"{shot} (a shot that references or sublayers takes): 0 errors, 0 other findings\n")


def test_a_character_asset_validates_as_one(capsys):
    assert main(["validate", str(RIGIFY)]) == 0
    out = capsys.readouterr().out
    assert out.endswith("(a character asset, no animation): 0 errors, 1 other finding\n")
    assert "info: /root/metarig/metarig: jointNames is not authored: consumers name the 159 " \
           "joints after their paths' last elements" in out


def test_a_shot_without_what_a_shot_needs_says_so(tmp_path, capsys):
    take = tmp_path / "t.usdc"
    _convert(take)
    shot = tmp_path / "shot.usda"
    shot.write_text('#usda 1.0\n(\n    timeCodesPerSecond = 120\n)\ndef Xform "shot"\n{\n'
                    '    def "actor" (prepend references = @./t.usdc@) {}\n}\n')
    assert main(["validate", str(shot)]) == 1
    out = capsys.readouterr().out
    assert f"a shot's root layer {shot} does not author upAxis" in out


def test_a_shot_that_references_a_take_is_every_commands_input(tmp_path, capsys):
    take = tmp_path / "t.usdc"
    _convert(take)
    shot = tmp_path / "shot.usda"
    shot.write_text(_readme_shot(tmp_path).replace("punch_kick.late.usdc", "t.usdc")
                    .replace('upAxis = "Z"', 'upAxis = "Y"')
                    .replace("timeCodesPerSecond = 24", "timeCodesPerSecond = 120")
                    .replace("framesPerSecond = 24", "framesPerSecond = 120")
                    .replace("startTimeCode = 1001", "startTimeCode = 1")
                    .replace("endTimeCode = 1100", "endTimeCode = 240"))
    slow = tmp_path / "slow.usdc"
    assert main(["retime", str(shot), "-o", str(slow), "--speed", "0.5"]) == 0
    assert main(["export", str(shot), "-o", str(tmp_path / "shot.bvh")]) == 0
    assert main(["edit", str(shot), "-o", str(tmp_path / "m.usdc"), "--mirror"]) == 0
    want = joint_world(Usd.Stage.Open(str(take)), [50.0])
    got = joint_world(Usd.Stage.Open(str(slow)), [99.0])
    np.testing.assert_allclose(got[..., 3, :3], want[..., 3, :3], atol=1e-3)


def test_the_time_map_plot_marks_the_knots_inspects_table_lists(tmp_path, capsys):
    from mocap2usd.commands.preview import preview_timemap
    fast, rows = _stacked_retime_rows(tmp_path, capsys)
    drawn = preview_timemap(fast, tmp_path / "map.png").data["knots"]
    assert drawn == [(d, s) for d, _k, s in rows]


def test_an_edit_of_a_retarget_stays_sparse_unless_it_moves_a_joint_left_out(tmp_path):
    from pxr import UsdSkel
    take, hero = tmp_path / "w.usdc", tmp_path / "hero.usdc"
    _convert(take)
    assert main(["retarget", str(take), "-o", str(hero), "--to", str(RIGIFY), "--map",
                 "cmu-rigify"]) == 0

    def held(path):
        stage = Usd.Stage.Open(str(path))
        anim = next(p for p in stage.Traverse() if p.IsA(UsdSkel.Animation))
        return len(UsdSkel.Animation(anim).GetJointsAttr().Get())
    loop = tmp_path / "loop.usdc"
    assert main(["edit", str(hero), "-o", str(loop), "--loop", "20:140"]) == 0
    assert held(hero) == held(loop) == 27            # the loop moves only the animated joints
    inplace = tmp_path / "inplace.usdc"
    assert main(["edit", str(hero), "-o", str(inplace), "--in-place", "xz"]) == 0
    assert held(inplace) == 27                        # the root is one of the animated
    # a mirror plays each joint its partner's rest-relative motion: joints the retarget left
    # at rest whose partners' rests are not exact reflections move, so the layer holds all
    mirrored = tmp_path / "mirror.usdc"
    assert main(["edit", str(hero), "-o", str(mirrored), "--mirror"]) == 0
    assert held(mirrored) == 159
