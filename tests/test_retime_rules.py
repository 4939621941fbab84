"""Retime that never surprises: refused combinations, honoured keys, holds and reverse,
stale layers caught and refreshed, the time map drawn."""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Sdf, Usd

from mocap2usd import UsageError, convert, retime
from mocap2usd.cli import main
from mocap2usd.commands.inspection import format_report, inspect_take
from mocap2usd.commands.retime import refresh
from mocap2usd.motion.timewarp import build_time_map
from mocap2usd.usd.validate import validate_file

from conftest import SAMPLE_AMC, SAMPLE_ASF, SAMPLE_FRAMES, shared
from usdeval import joint_world

N = SAMPLE_FRAMES


def _world(path, times):
    return joint_world(Usd.Stage.Open(str(path)), [float(t) for t in times])[:, :, 3, :3]


def _h(pos):
    return float(np.ptp(pos[0, :, 1]))


@pytest.mark.parametrize("argv,words", [
    (["--key", "150:160", "--speed", "2"], "--key fix the output frame of each pose and --speed"),
    (["--key", "150:160", "--offset", "5"], "--offset would move them"),
    (["--key", "150:160", "--reverse"], "--reverse would move them"),
    ([], "no timing change"),
    (["--speed", "1"], "no timing change"),
    (["--offset", "0"], "no timing change"),
    (["--no-keep-ends", "--speed", "2"], "there are no keys"),
    (["--speed", "1000"], "would hold 1 frame"),
    (["--rate", "24", "--key", "10:20"], "two retimes"),
    (["--reverse", "--mode", "offset"], "forwards"),
    (["--hold", "100:20", "--mode", "offset"], "--hold"),
    (["--hold", "100:0"], "at least 1"),
    (["--hold", "100:2.5"], "whole number"),
    (["--hold", "999:5"], "outside the take"),
    (["--key", "150:160", "--key", "100:160"], "increase strictly in output frame"),
])
def test_refused_combinations_exit_2_and_say_what_to_do(sample_take, tmp_path, capsys, argv,
                                                        words):
    out = tmp_path / "x.usda"
    assert main(["retime", str(sample_take), "-o", str(out)] + argv) == 2
    err = capsys.readouterr().err
    assert words in err, err
    assert not out.exists() and not list(tmp_path.iterdir())


def test_a_single_frame_take_gets_a_message_about_the_take(tmp_path, capsys):
    lines = SAMPLE_AMC.read_text().split("\n")
    second = lines.index("2")
    one = tmp_path / "one.amc"
    one.write_text("\n".join(lines[:second]) + "\n")
    take = tmp_path / "one.usdc"
    convert(SAMPLE_ASF, one, take)
    assert main(["retime", str(take), "-o", str(tmp_path / "x.usda"), "--speed", "2"]) == 2
    assert "holds a single frame" in capsys.readouterr().err


def test_speed_1000_is_accepted_only_when_asked(sample_take, tmp_path):
    r = retime(sample_take, tmp_path / "x.usda", speed=1000, allow_single_frame=True)
    assert r.frames == 2 or r.frames == 1


def test_keys_are_honoured_exactly_and_the_ends_are_there(sample_take, tmp_path):
    keys = [(60, 80), (150, 140), (200, 230)]
    out = tmp_path / "k.usda"
    retime(sample_take, out, keys=keys)
    got = _world(out, [d for _, d in keys] + [1, N])
    want = _world(sample_take, [s for s, _ in keys] + [1, N])
    assert np.abs(got - want).max() <= 1e-6 * _h(want)


def test_speed_keeps_the_last_pose(sample_take, tmp_path):
    out = tmp_path / "s.usda"
    r = retime(sample_take, out, speed=2)
    assert r.end == np.ceil(1 + (N - 1) / 2)
    np.testing.assert_allclose(_world(out, [r.end]), _world(sample_take, [N]), atol=1e-6)


def test_a_hold_freezes_the_pose_and_shifts_what_follows(tmp_path):
    take = tmp_path / "pk.usdc"
    convert(*shared("punch_kick"), take)
    out = tmp_path / "hold.usda"
    r = retime(take, out, holds=[(150, 20)])
    assert (r.start, r.end) == (1, 470)
    src = _world(take, range(1, 451))
    got = _world(out, range(1, 471))
    h = _h(src)
    # output 150..170 is the catch pose (source 150), exactly
    assert np.abs(got[149:170] - src[149]).max() <= 1e-6 * h
    # before it the take as it was, after it the take 20 frames later
    assert np.abs(got[:149] - src[:149]).max() <= 1e-6 * h
    assert np.abs(got[170:] - src[150:]).max() <= 1e-6 * h


def test_reverse_plays_the_take_backwards(sample_take, tmp_path):
    out = tmp_path / "rev.usda"
    retime(sample_take, out, reverse=True)
    frames = np.arange(1, N + 1)
    got = _world(out, frames)
    want = _world(sample_take, frames[::-1])
    assert np.abs(got - want).max() <= 1e-6 * _h(want)


def test_decreasing_keys_play_that_span_backwards_in_bake_and_clips(sample_take, tmp_path):
    keys = [(100, 100), (60, 140)]            # output 100..140 shows source 100 down to 60
    for mode in ("bake", "clips"):
        out = tmp_path / f"{mode}.usda"
        retime(sample_take, out, keys=keys, mode=mode)
        got = _world(out, range(100, 141, 4))
        want = _world(sample_take, range(100, 59, -4))
        assert np.abs(got - want).max() <= 1e-4 * _h(want), mode
        assert not [f for f in validate_file(out) if f.is_error]


def test_smooth_curve_through_a_hold_has_no_overshoot():
    tmap = build_time_map(1, 450, [(150, 160), (300, 260)], curve="smooth",
                          holds=[(150, 20)])
    t = np.linspace(1, tmap.end, 20001)
    s = tmap(t)
    for a, b, kind in tmap.spans():
        sel = (t >= a) & (t <= b)
        d = np.diff(s[sel])
        if kind == "forward":
            assert (d >= -1e-9).all()
        elif kind == "hold":
            assert np.abs(s[sel] - s[sel][0]).max() == 0
        else:
            assert (d <= 1e-9).all()
    # and it still passes every key, where the hold put it
    assert tmap(160) == 150 and tmap(180) == 150 and tmap(280) == 300
    assert list(tmap.key_times) == [160, 280]


@pytest.fixture
def layers(tmp_path):
    """A source take with bake, clips and offset layers over it, in one folder."""
    take = tmp_path / "take.usdc"
    convert(SAMPLE_ASF, SAMPLE_AMC, take)
    made = {}
    for mode, kw in (("bake", {"keys": [(150, 160)]}), ("clips", {"keys": [(150, 160)]}),
                     ("offset", {"speed": 0.5})):
        made[mode] = tmp_path / f"{mode}.usda"
        retime(take, made[mode], mode=mode, **kw)
    return take, made


@pytest.mark.parametrize("how", ["units", "another take"])
def test_a_changed_source_is_caught_and_refresh_remakes_the_layer(layers, tmp_path, capsys,
                                                                 how):
    take, made = layers
    old = Sdf.Layer.FindOrOpen(str(made["bake"])).customLayerData["mocap2usd"]["retime"][
        "source_sha256"]
    if how == "units":
        convert(SAMPLE_ASF, SAMPLE_AMC, take, units="m", force=True)
    else:
        other = tmp_path / "other.amc"
        lines = SAMPLE_AMC.read_text().split("\n")
        other.write_text("\n".join(ln if not ln.startswith("lfemur ") else
                                   "lfemur 10 0 -18" for ln in lines))
        convert(SAMPLE_ASF, other, take, force=True, name="walk")
    from mocap2usd.files import sha256
    new = sha256(take)
    capsys.readouterr()
    assert main(["validate", str(made["bake"])]) == 1
    out = capsys.readouterr().out
    assert old in out and new in out and "--refresh" in out
    for mode in ("clips", "offset"):
        assert main(["validate", str(made[mode])]) == 0
        text = capsys.readouterr().out
        assert "warning" in text and "StaleRetime" in text and new in text
    info = inspect_take(made["bake"])
    assert info["validation"]["errors"] >= 1
    # refresh: the same warp over the new source, validating again
    for mode in made:
        assert main(["retime", "--refresh", str(made[mode])]) == 0
        assert not [f for f in validate_file(made[mode]) if f.severity in ("error", "warning")
                    and "Stale" in f.validator]
    got = _world(made["bake"], [160])
    want = _world(take, [150])
    assert np.abs(got - want).max() <= 1e-6 * _h(want)
    np.testing.assert_allclose(_world(made["clips"], [160]), want, atol=1e-4 * _h(want))
    np.testing.assert_allclose(_world(made["offset"], [201]), _world(take, [101]),
                               atol=1e-6 * _h(want))


def test_refresh_refuses_other_options_and_non_retime_layers(layers, capsys):
    take, made = layers
    assert main(["retime", "--refresh", str(made["bake"]), "--speed", "2"]) == 2
    assert "takes no --speed" in capsys.readouterr().err
    assert main(["retime", "--refresh", str(take)]) == 1
    assert "is not a retime layer" in capsys.readouterr().err


def test_an_unchanged_source_raises_nothing(layers):
    take, made = layers
    for layer in made.values():
        assert not [f for f in validate_file(layer) if "Stale" in f.validator]


def test_the_time_map_is_drawn_from_the_layers_record(sample_take, tmp_path):
    pytest.importorskip("matplotlib", reason="the preview extra is not installed")
    from mocap2usd.commands.preview import preview_timemap
    layer = tmp_path / "w.usda"
    retime(sample_take, layer, keys=[(60, 70), (150, 160), (100, 200)], holds=[(60, 10)])
    png = tmp_path / "map.png"
    r = preview_timemap(layer, png, size=(640, 400))
    import PIL.Image
    assert PIL.Image.open(png).size == (640, 400)
    # keys where they play: a hold of 10 at source 60 moves every later key 10 frames on
    assert r.data["keys"] == [(70.0, 60.0), (170.0, 150.0), (210.0, 100.0)]
    kinds = [k for _, _, k in r.data["spans"]]
    assert "hold" in kinds and "reverse" in kinds and "forward" in kinds
    with pytest.raises(Exception, match="not a retime layer"):
        preview_timemap(sample_take, tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


def test_inspect_prints_the_composed_map_of_stacked_retimes(sample_take, tmp_path):
    from mocap2usd.motion.timewarp import composed_map
    first, second = tmp_path / "a.usda", tmp_path / "b.usda"
    retime(sample_take, first, keys=[(150, 160)])
    retime(first, second, offset=100)
    record = Sdf.Layer.FindOrOpen(str(second)).customLayerData["mocap2usd"]["retime"]
    t, s = composed_map(record)
    # output 260 of the second shows source 150 of the original, through both retimes
    assert s[list(t).index(260.0)] == pytest.approx(150.0, abs=1e-9)
    rows = inspect_take(second)["time_map"]
    assert rows[0] == (101.0, "forward", 1.0) and rows[-1] == (100.0 + N, "end", float(N))
    text = format_report(inspect_take(second))
    assert "time map" in text and "original take" in text


def test_the_library_names_parameters_in_its_refusals_and_refresh_is_callable(layers):
    take, made = layers
    with pytest.raises(UsageError, match="keys fix the output frame of each pose and speed"):
        retime(take, made["bake"].with_name("x.usda"), keys=[(150, 160)], speed=2)
    before = made["bake"].read_bytes()
    result = refresh(made["bake"])
    assert result.output == str(made["bake"]) and result.mode == "bake"
    assert made["bake"].read_bytes() == before       # same source, same record: same layer
