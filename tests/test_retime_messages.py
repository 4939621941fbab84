"""retime: each refusal in full, refresh of every kind of record, clip times over backward
spans and the offset warning's numbers (expected texts and values written out by hand)."""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Sdf

from mocap2usd.errors import ConversionError, UsageError
from mocap2usd.commands.retime import clip_times, offset_warnings, refresh, retime
from mocap2usd.motion.timewarp import TimeMap

from conftest import SAMPLE_AMC, SAMPLE_ASF

RATE = ("rate changes only the frame rate (the same instants, R samples a second); make the "
        "rate change and the timing change as two retimes, one layered over the other")


def _message(exc_type, fn, *args, **kwargs) -> str:
    with pytest.raises(exc_type) as caught:
        fn(*args, **kwargs)
    return str(caught.value)


@pytest.mark.parametrize("kwargs,text", [
    (dict(speed=2, mode="fast"), "mode must be one of bake, clips, offset, not 'fast'"),
    (dict(speed=2, curve="cubic"), "curve must be one of linear, smooth, not 'cubic'"),
    (dict(keys=[(100, 110)], mode="clips", curve="smooth"),
     "mode='clips' expresses only piecewise-linear time maps (value clips interpolate "
     "linearly between their times); use mode='bake' for curve='smooth'"),
    (dict(rate=0), "rate must be a number of frames per second from 0.001 to 1e+06, not 0"),
    (dict(rate=30, holds=[(10, 2)]), RATE),
    (dict(rate=30, reverse=True), RATE),
    (dict(rate=30, range=(10, 100)), RATE),
    (dict(rate=30, offset=5), RATE),
], ids=["mode", "curve", "clips-smooth", "rate", "rate-holds", "rate-reverse", "rate-range",
        "rate-offset"])
def test_retime_refusals_say_exactly_why(sample_take, tmp_path, kwargs, text):
    assert _message(UsageError, retime, sample_take, tmp_path / "o.usda", **kwargs) == text


def test_a_retime_cannot_be_a_usdz_and_a_single_frame_map_needs_consent(sample_take, tmp_path):
    out = tmp_path / "o.usdz"
    assert _message(UsageError, retime, sample_take, out, speed=2) == (
        f"{out}: a retime layer refers to its source by a relative path, which a .usdz "
        f"package cannot carry; write .usda, .usdc or .usd")
    assert _message(UsageError, retime, sample_take, tmp_path / "o.usda", speed=1e6) == (
        "the retimed take would hold 1 frame (1-1.00024); a speed that high leaves no motion "
        "(use allow_single_frame=True if that is what you want)")
    made = retime(sample_take, tmp_path / "one.usda", speed=1e6, allow_single_frame=True)
    assert made.frames == 2                       # frames 1 and 2: the last pose is kept
    # refresh remakes it although it is a single-frame map
    assert refresh(tmp_path / "one.usda").frames == 2


def _sample_up_to(tmp_path, frames: int):
    """The sample take cut to its first ``frames`` frames, converted (.usdc)."""
    from mocap2usd import convert
    text = SAMPLE_AMC.read_text().split("\n")
    cut = next(i for i, ln in enumerate(text) if ln.strip() == str(frames + 1))
    amc = tmp_path / f"first{frames}.amc"
    amc.write_text("\n".join(text[:cut]) + "\n")
    out = tmp_path / f"first{frames}.usdc"
    convert(SAMPLE_ASF, amc, out)
    return out


@pytest.fixture
def one_frame_take(tmp_path):
    return _sample_up_to(tmp_path, 1)


def test_a_single_frame_take_cannot_be_retimed_or_resampled(one_frame_take, tmp_path):
    assert _message(UsageError, retime, one_frame_take, tmp_path / "a.usda", speed=2) == (
        f"{one_frame_take}: the take holds a single frame (1); there is no motion to retime")
    assert _message(UsageError, retime, one_frame_take, tmp_path / "b.usda", rate=30) == (
        f"{one_frame_take}: the take holds a single frame; there is nothing to resample")


def test_a_take_without_animation_or_samples_is_named(sample_take, tmp_path):
    bare = tmp_path / "bare.usda"
    Sdf.Layer.FindOrOpen(str(sample_take)).Export(str(bare))
    layer = Sdf.Layer.FindOrOpen(str(bare))
    root = layer.defaultPrim
    skel = layer.GetPrimAtPath(f"/{root}/{root}_Skeleton")
    skel.RemoveProperty(skel.relationships["skel:animationSource"])
    layer.Save()
    assert _message(ConversionError, retime, bare, tmp_path / "o.usda", speed=2) == (
        f"/{root}/{root}_Skeleton: the Skeleton has no animation to retime")
    still = tmp_path / "still.usda"
    Sdf.Layer.FindOrOpen(str(sample_take)).Export(str(still))
    layer = Sdf.Layer.FindOrOpen(str(still))
    for prim in (f"/{root}", f"/{root}/{root}_Skeleton", f"/{root}/{root}_Animation"):
        spec = layer.GetPrimAtPath(prim)
        for attr in list(spec.attributes):
            for t in layer.ListTimeSamplesForPath(attr.path):
                layer.EraseTimeSample(attr.path, t)
    layer.Save()
    assert _message(ConversionError, retime, still, tmp_path / "p.usda", speed=2) == (
        f"/{root}: the take has no time samples")


@pytest.mark.parametrize("kwargs", [
    dict(offset=100, mode="offset"),
    dict(speed=0.5),
    dict(keys=[(100, 120), (150, 140)], range=(20, 200), holds=[(60, 3)], curve="smooth"),
    dict(reverse=True, mode="clips"),
], ids=["offset", "speed", "keys-range-holds", "reverse-clips"])
def test_refresh_remakes_every_kind_of_retime_byte_for_byte(sample_take, tmp_path, kwargs):
    out = tmp_path / "r.usda"
    retime(sample_take, out, **kwargs)
    before = out.read_bytes()
    result = refresh(out)
    assert out.read_bytes() == before
    assert result.mode == kwargs.get("mode", "bake")


def test_refresh_names_a_source_that_is_gone(sample_take, tmp_path):
    import shutil
    take = tmp_path / "take.usdc"
    shutil.copy(sample_take, take)
    out = tmp_path / "r.usda"
    retime(take, out, speed=2)
    take.unlink()
    assert _message(ConversionError, refresh, out) == (
        f"{out}: its source ./take.usdc cannot be found (resolved to {take.resolve()})")


def test_clip_times_run_forward_in_stage_time_over_a_backward_span():
    tmap = TimeMap(dst=[1, 11, 21], src=[1, 11, 6])         # forward, then 11 -> 6 backwards
    knots = clip_times(tmap, np.arange(1, 12))
    assert np.all(np.diff(knots[:, 0]) > 0)
    back = knots[knots[:, 0] > 11]
    np.testing.assert_array_equal(back[:, 1], [10, 9, 8, 7, 6])        # every source frame
    np.testing.assert_array_equal(back[:, 0], [13, 15, 17, 19, 21])


def test_the_offset_warning_names_the_first_frame_that_lands_between_frames():
    warned = offset_warnings("o.usda", [3, 6, 7, 9], shift=10.0, scale=1 / 3)
    assert len(warned) == 1
    assert "puts 1 of 4 source frames at fractional output times (source 7 plays at 12.3333)" \
        in warned[0]
    assert offset_warnings("o.usda", [2, 4], shift=10.0, scale=0.5) == []


def test_a_retime_result_is_a_plain_dict_for_json(sample_take, tmp_path):
    result = retime(sample_take, tmp_path / "r.usda", speed=2)
    d = result.to_dict()
    assert d["mode"] == "bake" and d["frames"] == result.frames and d["output"] == \
        str(tmp_path / "r.usda")
    import json
    json.dumps(d)


@pytest.fixture
def short_take(tmp_path):
    """The sample's first 121 frames: 120 frame steps, so rate 60 lands exactly on its end."""
    return _sample_up_to(tmp_path, 121)


def test_a_rate_that_lands_on_the_last_frame_adds_none_after_it(short_take, tmp_path):
    result = retime(short_take, tmp_path / "r.usda", rate=60)
    assert (result.start, result.end, result.frames) == (1.0, 61.0, 61)
    made = Sdf.Layer.FindOrOpen(str(tmp_path / "r.usda"))     # both rates are the new one
    assert (made.timeCodesPerSecond, made.framesPerSecond) == (60.0, 60.0)
    assert Sdf.Layer.FindOrOpen(str(short_take)).framesPerSecond != 60.0


def test_retime_reports_the_time_of_each_stage(sample_take, tmp_path):
    result = retime(sample_take, tmp_path / "r.usda", speed=2)
    assert set(result.timings) == {"analyse", "read", "resample", "write", "save", "validate"}
    assert all(0 <= v <= result.seconds for v in result.timings.values())
    assert sum(result.timings.values()) <= result.seconds


def test_the_longest_retime_is_max_frames_and_no_more(sample_take, tmp_path, monkeypatch):
    import importlib
    retime_mod = importlib.import_module("mocap2usd.commands.retime")
    # speed 0.5 over 240 frames spans output frames 1-479: 479 frames
    monkeypatch.setattr(retime_mod, "MAX_FRAMES", 479)
    assert retime(sample_take, tmp_path / "a.usda", speed=0.5).frames == 479
    monkeypatch.setattr(retime_mod, "MAX_FRAMES", 478)
    assert _message(UsageError, retime, sample_take, tmp_path / "b.usda", speed=0.5) == (
        "the retimed take would span 479 frames (1-479); at most 478 (is speed or rate "
        "what you meant?)")


def test_two_frames_are_enough_without_consent(sample_take, tmp_path):
    result = retime(sample_take, tmp_path / "r.usda", speed=239)     # 240 frames -> 1-2
    assert (result.start, result.end, result.frames) == (1.0, 2.0, 2)


def test_offset_mode_refuses_what_a_layer_offset_cannot_do_in_full(sample_take, tmp_path):
    assert _message(UsageError, retime, sample_take, tmp_path / "o.usda", keys=[(100, 110)],
                    mode="offset") == (
        "mode='offset' writes a sublayer LayerOffset, which can only speed up, slow down or "
        "shift a whole take forwards; use mode='bake' or mode='clips' for keys, range, holds "
        "or reverse")


def test_clips_need_the_samples_in_the_source_itself_and_bakes_do_not(sample_take, tmp_path):
    first = tmp_path / "first.usda"
    retime(sample_take, first, offset=5, mode="offset")         # its samples: the sublayer's
    baked = retime(first, tmp_path / "again.usda", offset=10)
    assert baked.mode == "bake"
    text = _message(UsageError, retime, first, tmp_path / "c.usda", offset=10, mode="clips")
    assert text.endswith(": its samples do not live in first.usda itself (value clips read "
                         "only the clip file's own samples); use mode='bake'")


def test_the_record_keeps_the_frames_version_and_every_option(sample_take, tmp_path):
    from mocap2usd import __version__
    out = tmp_path / "r.usda"
    retime(sample_take, out, offset=100, mode="offset")
    record = Sdf.Layer.FindOrOpen(str(out)).customLayerData["mocap2usd"]["retime"]
    assert (record["start"], record["end"], record["version"]) == (101.0, 340.0, __version__)
    assert record["offset"] == 100.0 and "speed" not in record and record["mode"] == "offset"
    out2 = tmp_path / "s.usda"
    retime(sample_take, out2, speed=2, holds=[(50, 4)], reverse=True)
    record = Sdf.Layer.FindOrOpen(str(out2)).customLayerData["mocap2usd"]["retime"]
    assert record["speed"] == 2.0 and record["reverse"] is True
    assert [tuple(h) for h in record["holds"]] == [(50.0, 4.0)]


def test_each_stage_timing_adds_up_over_the_attributes(sample_take, tmp_path, monkeypatch):
    import importlib
    retime_mod = importlib.import_module("mocap2usd.commands.retime")
    ticks = iter(range(10**6))
    # a clock that advances one second per reading: each stage of each attribute takes 1 s
    monkeypatch.setattr(retime_mod.time, "perf_counter", lambda: float(next(ticks)))
    result = retime(sample_take, tmp_path / "r.usda", speed=2)
    n = result.attributes
    assert n >= 4
    assert (result.timings["read"], result.timings["resample"], result.timings["write"]) == \
        (n, n, n)
    assert result.timings["analyse"] == 1 and result.timings["save"] == 1


def test_a_retime_keeps_the_sources_frames_per_second(sample_take, tmp_path):
    src = tmp_path / "src.usda"
    Sdf.Layer.FindOrOpen(str(sample_take)).Export(str(src))
    layer = Sdf.Layer.FindOrOpen(str(src))
    layer.framesPerSecond = 30.0                    # time codes still at 120 a second
    layer.Save()
    out = tmp_path / "r.usda"
    retime(src, out, speed=2)
    made = Sdf.Layer.FindOrOpen(str(out))
    assert (made.timeCodesPerSecond, made.framesPerSecond) == (120.0, 30.0)


def test_rate_and_range_are_recorded(sample_take, tmp_path):
    out = tmp_path / "r.usda"
    retime(sample_take, out, rate=30)
    assert Sdf.Layer.FindOrOpen(str(out)).customLayerData["mocap2usd"]["retime"]["rate"] == 30.0
    out = tmp_path / "t.usda"
    retime(sample_take, out, range=(20, 200), speed=2)
    record = Sdf.Layer.FindOrOpen(str(out)).customLayerData["mocap2usd"]["retime"]
    assert [tuple(r) for r in record["range"]] == [(20.0, 200.0)]


def test_clips_keep_a_knot_per_frame_up_to_the_limit(sample_take, tmp_path, monkeypatch):
    import importlib
    from pxr import Usd
    retime_mod = importlib.import_module("mocap2usd.commands.retime")
    tmap_knots = len(clip_times(TimeMap(dst=[1, 130, 240], src=[1, 100, 240]),
                                np.arange(1, 241)))
    monkeypatch.setattr(retime_mod, "CLIP_KNOTS_MAX", tmap_knots)
    out = tmp_path / "c.usda"
    result = retime(sample_take, out, keys=[(100, 130)], mode="clips")
    assert result.warnings == []
    stage = Usd.Stage.Open(str(out))
    assert len(Usd.ClipsAPI(stage.GetDefaultPrim()).GetClipTimes()) == tmap_knots


def test_a_retimed_take_that_fails_validation_is_named_and_not_left(sample_take, tmp_path,
                                                                    monkeypatch):
    import importlib
    validate_mod = importlib.import_module("mocap2usd.usd.validate")
    bad = validate_mod.Finding("error", "mocap2usd:Test.Planted", "/", "planted")
    monkeypatch.setattr(validate_mod, "validate_file", lambda path, ours_only=False, shown_as=None: [bad])
    out = tmp_path / "r.usda"
    text = _message(ConversionError, retime, sample_take, out, speed=2)
    assert text == f"{out}: the written retimed take does not validate:\n  {bad}"
    assert not out.exists() and not list(tmp_path.glob(".r.*"))


def test_the_result_says_what_was_made(sample_take, tmp_path):
    out = tmp_path / "r.usda"
    result = retime(sample_take, out, keys=[(100, 130)], curve="smooth")
    assert (result.output, result.source, result.mode, result.curve) == (
        str(out), str(sample_take), "bake", "smooth")
    assert result.knots == [(1.0, 1.0), (130.0, 100.0), (240.0, 240.0)]
    assert 0 < result.timings["read"] < result.seconds < 600


def test_an_offset_retime_of_a_take_starting_at_1001_maps_its_frames(tmp_path):
    from pxr import Usd
    from mocap2usd import convert
    from usdeval import joint_world
    take = tmp_path / "shot.usdc"
    convert(SAMPLE_ASF, SAMPLE_AMC, take, start_frame=1001)
    off, bake = tmp_path / "o.usda", tmp_path / "b.usda"
    result = retime(take, off, speed=2, mode="offset")
    retime(take, bake, speed=2)
    frames = [1001.0, 1050.0, 1120.0]             # source 1001, 1099, 1239
    a = joint_world(Usd.Stage.Open(str(off)), frames)
    b = joint_world(Usd.Stage.Open(str(bake)), frames)
    np.testing.assert_allclose(a, b, atol=1e-4)
    assert result.warnings == []
    warned = retime(take, tmp_path / "w.usda", speed=0.75, mode="offset").warnings
    assert len(warned) == 1 and warned[0].startswith(f"{tmp_path / 'w.usda'}: warning: ")


def test_a_retime_of_a_z_up_take_stays_z_up(tmp_path):
    from mocap2usd import convert
    take = tmp_path / "z.usdc"
    convert(SAMPLE_ASF, SAMPLE_AMC, take, up_axis="Z")
    out = tmp_path / "r.usda"
    retime(take, out, speed=2)
    assert Sdf.Layer.FindOrOpen(str(out)).pseudoRoot.GetInfo("upAxis") == "Z"


def test_a_layer_usd_cannot_save_is_an_error_naming_the_output_and_leaves_nothing(
        sample_take, tmp_path, monkeypatch):
    monkeypatch.setattr(Sdf.Layer, "Save", lambda self, force=False: False)
    out = tmp_path / "r.usda"
    assert _message(ConversionError, retime, sample_take, out, speed=2) == (
        f"{out}: could not save the layer")
    assert sorted(p.name for p in tmp_path.iterdir()) == []
