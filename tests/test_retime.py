"""retime: warped takes as new layers over the original."""

from __future__ import annotations

import hashlib
import shutil

import numpy as np
import pytest
from pxr import Sdf, Usd, Vt

from mocap2usd import UsageError
from mocap2usd.cli import main
from mocap2usd.commands.convert import convert
from mocap2usd.commands.retime import retime
from mocap2usd.motion.timewarp import build_time_map
from mocap2usd.usd.validate import validate_file

from conftest import data_path, shared
from usdeval import joint_world



def sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _anim(stage):
    root = stage.GetDefaultPrim()
    return stage.GetPrimAtPath(root.GetPath().AppendChild(root.GetName() + "_Animation"))


def _same_quats(a, b, atol):
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    d = np.minimum(np.abs(a - b).max(axis=-1), np.abs(a + b).max(axis=-1))
    return float(d.max()) <= atol, float(d.max())


def _last(take) -> int:
    """The take's last frame (its first is 1)."""
    return int(Sdf.Layer.FindOrOpen(str(take)).endTimeCode)


def test_bake_matches_usd_interpolation_of_the_source_at_every_frame(take, tmp_path):
    before = sha(take)
    out = tmp_path / "late.usda"
    n = _last(take)
    result = retime(take, out, keys=[(150, 160)])
    assert (result.start, result.end, result.frames) == (1, n, n)
    src, warped = Usd.Stage.Open(str(take)), Usd.Stage.Open(str(out))
    tmap = build_time_map(1, n, [(150, 160)])
    s_rot = _anim(src).GetAttribute("rotations")
    s_tr = _anim(src).GetAttribute("translations")
    w_rot = _anim(warped).GetAttribute("rotations")
    w_tr = _anim(warped).GetAttribute("translations")
    assert len(w_rot.GetTimeSamples()) == n
    for t in range(1, n + 1):
        s = float(tmap(t))
        ok, err = _same_quats(w_rot.Get(t), s_rot.Get(s), 1e-6)
        assert ok, (t, s, err)
        np.testing.assert_allclose(np.array(w_tr.Get(t)), np.array(s_tr.Get(s)),
                                   rtol=1e-6, atol=1e-5)
        for prim in (warped.GetDefaultPrim(), warped.GetPrimAtPath(
                warped.GetDefaultPrim().GetPath().AppendChild(
                    warped.GetDefaultPrim().GetName() + "_Skeleton"))):
            src_prim = src.GetPrimAtPath(prim.GetPath())
            np.testing.assert_allclose(np.array(prim.GetAttribute("extent").Get(t)),
                                       np.array(src_prim.GetAttribute("extent").Get(s)),
                                       rtol=1e-6, atol=1e-5)
    # the key: the pose at output 160 is the source pose at 150, exactly
    assert np.array_equal(np.array(w_rot.Get(160)), np.array(s_rot.Get(150)))
    assert np.array_equal(np.array(w_tr.Get(160)), np.array(s_tr.Get(150)))
    assert sha(take) == before
    assert not [f for f in validate_file(out) if f.is_error]


def test_the_catch_moves_in_usdskel_world_positions(take, tmp_path):
    out = tmp_path / "early.usdc"
    retime(take, out, keys=[(150, 140)])
    src = joint_world(Usd.Stage.Open(str(take)), [150])
    warped = joint_world(Usd.Stage.Open(str(out)), [140, 150])
    np.testing.assert_array_equal(warped[0], src[0])
    assert np.abs(warped[1] - src[0]).max() > 1e-3


def test_new_layer_sublayers_the_source_relatively_and_reauthors_metadata(take, tmp_path):
    n, name = _last(take), Sdf.Layer.FindOrOpen(str(take)).defaultPrim
    shutil.copy(take, tmp_path / take.name)
    take = tmp_path / take.name
    other = tmp_path / "shots" / "sh010"
    other.mkdir(parents=True)
    out = other / "warped.usda"
    retime(take, out, speed=2, mode="bake")
    layer = Sdf.Layer.FindOrOpen(str(out))
    rel = layer.subLayerPaths[0]
    assert rel == "../../" + take.name
    assert layer.timeCodesPerSecond == 120 and layer.framesPerSecond == 120
    assert layer.pseudoRoot.GetInfo("upAxis") == "Y"
    assert layer.pseudoRoot.GetInfo("metersPerUnit") == pytest.approx(0.01)
    assert layer.defaultPrim == name
    # 1 + (n - 1) / 2 rounds up: the last frame holds the source's last pose
    assert (layer.startTimeCode, layer.endTimeCode) == (1, (n + 2) // 2)
    stage = Usd.Stage.Open(str(out))
    assert stage.GetTimeCodesPerSecond() == 120      # no silent 24 fps fallback
    # twice as fast: output 101 shows source 201
    np.testing.assert_allclose(joint_world(stage, [101, (n + 2) // 2]),
                               joint_world(Usd.Stage.Open(str(take)), [201, n]), atol=1e-9)
    # the folders move together: copy both, the relative path still resolves
    moved = tmp_path / "moved"
    (moved / "shots" / "sh010").mkdir(parents=True)
    shutil.copy(take, moved / take.name)
    shutil.copy(out, moved / "shots" / "sh010" / "warped.usda")
    assert not [f for f in validate_file(moved / "shots" / "sh010" / "warped.usda")
                if f.is_error]


def test_provenance_records_the_retime(take, tmp_path):
    out = tmp_path / "r.usda"
    retime(take, out, keys=[(150, 160)], curve="smooth")
    data = Sdf.Layer.FindOrOpen(str(out)).customLayerData["mocap2usd"]
    rec = data["retime"]
    assert rec["source_sha256"] == sha(take)
    assert rec["curve"] == "smooth" and rec["mode"] == "bake" and rec["keep_ends"]
    assert list(rec["keys"]) == [(150, 160)]
    original = Sdf.Layer.FindOrOpen(str(take)).customLayerData["mocap2usd"]
    assert data["amc"] == original["amc"]    # the provenance carries over
    assert data["amc_sha256"] == original["amc_sha256"] and data["amc"].endswith(".amc")


def test_clips_evaluate_like_bake_at_every_frame(take, tmp_path):
    n = _last(take)
    keys = [(100, 90), (150, 160), (n - 30, n - 20)]
    bake, clips = tmp_path / "bake.usda", tmp_path / "clips.usda"
    before = sha(take)
    retime(take, bake, keys=keys, mode="bake")
    retime(take, clips, keys=keys, mode="clips")
    assert clips.stat().st_size < min(20_000, bake.stat().st_size / 20)     # a few kB
    frames = list(range(1, n + 1))
    a = joint_world(Usd.Stage.Open(str(bake)), frames)
    b = joint_world(Usd.Stage.Open(str(clips)), frames)
    np.testing.assert_allclose(a[:, :, 3, :3], b[:, :, 3, :3], atol=1e-4)
    assert sha(take) == before
    assert not [f for f in validate_file(clips) if f.is_error]


def test_offset_mode_is_a_layer_offset(take, tmp_path):
    out = tmp_path / "off.usda"
    before = sha(take)
    retime(take, out, speed=0.5, offset=10, mode="offset")
    layer = Sdf.Layer.FindOrOpen(str(out))
    off = layer.subLayerOffsets[0]
    assert off.scale == pytest.approx(2.0)
    assert (layer.startTimeCode, layer.endTimeCode) == (11, 11 + 2 * (_last(take) - 1))
    stage = Usd.Stage.Open(str(out))
    # output 11 + 2k shows source 1 + k
    np.testing.assert_allclose(joint_world(stage, [11, 211]),
                               joint_world(Usd.Stage.Open(str(take)), [1, 101]), atol=1e-6)
    assert sha(take) == before
    assert not [f for f in validate_file(out) if f.is_error]


def test_retime_of_a_retime_stacks(take, tmp_path):
    first = tmp_path / "first.usda"
    second = tmp_path / "second.usda"
    retime(take, first, keys=[(150, 160)])
    retime(first, second, offset=100)
    stage = Usd.Stage.Open(str(second))
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (101, 100 + _last(take))
    np.testing.assert_allclose(joint_world(stage, [260]),
                               joint_world(Usd.Stage.Open(str(take)), [150]), atol=1e-9)
    rec = Sdf.Layer.FindOrOpen(str(second)).customLayerData["mocap2usd"]["retime"]
    assert rec["previous"]["keys"] == Vt.Vec2dArray([(150, 160)])


def test_sign_flipping_source_still_warps_smoothly(tmp_path):
    src = tmp_path / "flip.usda"
    convert(*shared("09_06-run"), src)
    layer = Sdf.Layer.FindOrOpen(str(src))
    path = Sdf.Path("/take_09_06_run/take_09_06_run_Animation.rotations")
    for t in layer.ListTimeSamplesForPath(path):
        if int(t) % 2:
            q = -np.array(layer.QueryTimeSample(path, t))
            layer.SetTimeSample(path, t, Vt.QuatfArray.FromNumpy(q.astype(np.float32)))
    layer.Save()
    assert any(f.validator.endswith("SignFlip") for f in validate_file(src))
    out = tmp_path / "slow.usda"
    retime(src, out, speed=0.37)
    stage = Usd.Stage.Open(str(out))
    rot = stage.GetPrimAtPath("/take_09_06_run/take_09_06_run_Animation").GetAttribute("rotations")
    q = np.stack([np.array(rot.Get(t)) for t in rot.GetTimeSamples()])
    assert (np.sum(q[1:] * q[:-1], axis=-1) >= 0).all()
    # and it is the same motion as a warp of the unflipped original
    clean = tmp_path / "clean.usda"
    convert(data_path("cmu-usc-csci520/09-run.asf"), data_path("cmu-usc-csci520/09_06-run.amc"),
            clean)
    ref = tmp_path / "ref.usda"
    retime(clean, ref, speed=0.37)
    times = list(range(1, 300, 7))
    np.testing.assert_allclose(joint_world(stage, times), joint_world(Usd.Stage.Open(str(ref)),
                                                                      times), atol=1e-4)


def test_smooth_curve_is_monotone_c1_and_hits_keys():
    keys = [(100, 90), (150, 160), (300, 320)]
    lin = build_time_map(1, 450, keys, curve="linear")
    smooth = build_time_map(1, 450, keys, curve="smooth")
    for s, d in keys:
        assert smooth(d) == s and lin(d) == s
    t = np.linspace(1, 450, 100_001)
    w = smooth(t)
    v = np.diff(w) / np.diff(t)
    assert (v > 0).all()                                 # never reverses
    # C1: the speed is continuous across every key (finite differences either side)
    for _, d in keys:
        h = 1e-4
        left = (smooth(d) - smooth(d - h)) / h
        right = (smooth(d + h) - smooth(d)) / h
        assert abs(left - right) < 1e-3, (d, left, right)
        lv = (lin(d) - lin(d - h)) / h
        rv = (lin(d + h) - lin(d)) / h
        assert abs(lv - rv) > 0.05                       # linear does jump there
    # uniform keys: smooth equals linear
    uni = [(1, 1), (101, 51), (201, 101), (401, 201)]
    a = build_time_map(1, 401, uni, curve="smooth")
    b = build_time_map(1, 401, uni, curve="linear")
    u = np.linspace(1, 201, 10_001)
    np.testing.assert_allclose(a(u), b(u), atol=1e-9)


@pytest.mark.parametrize("kwargs,words", [
    (dict(keys=[(150, 160), (140, 150)]), "keys 140:150 after 150:160"),
    (dict(keys=[(150, 160), (200, 150)]), "keys 200:150 after 150:160"),
    (dict(keys=[(500, 160)]), "source frame 500 is outside the take"),
    (dict(keys=[(150, 460)]), "ends kept"),
    (dict(keys=[(150, 160)], curve="smooth", mode="clips"), "use mode='bake'"),
    (dict(keys=[(150, 160)], mode="offset"), "LayerOffset"),
    (dict(range=(300, 100)), "range 300:100"),
    (dict(range=(0, 100)), "outside the take"),
])
def test_bad_timing_is_refused_with_a_message(take, tmp_path, kwargs, words):
    out = tmp_path / "x.usda"
    with pytest.raises(UsageError, match=None) as e:
        retime(take, out, **kwargs)
    assert words in str(e.value), str(e.value)
    assert "--" not in str(e.value), "library messages name parameters, not flags"
    assert not out.exists()


def test_refuses_to_write_over_the_source_or_its_stack(take, tmp_path):
    first = tmp_path / "first.usda"
    retime(take, first, speed=2)
    with pytest.raises(UsageError, match="source"):
        retime(first, first, speed=2, force=True)
    copy = tmp_path / "p.usdc"
    shutil.copy(take, copy)
    layered = tmp_path / "layered.usda"
    retime(copy, layered, speed=2)
    with pytest.raises(UsageError, match="stack"):
        retime(layered, copy, speed=2, force=True)
    with pytest.raises(UsageError, match="force=True"):
        retime(take, first, speed=3)


def test_range_trims_the_source(take, tmp_path):
    out = tmp_path / "trim.usda"
    r = retime(take, out, range=(100, 200), offset=-99)
    assert (r.start, r.end, r.frames) == (1, 101, 101)
    np.testing.assert_allclose(joint_world(Usd.Stage.Open(str(out)), [1, 101]),
                               joint_world(Usd.Stage.Open(str(take)), [100, 200]), atol=1e-9)


def test_cli_retime_ball_catch_from_the_readme(tmp_path, capsys):
    """The README's example, end to end: convert punch_kick, move the catch 150 -> 160."""
    take = tmp_path / "punch_kick.usdc"
    asf, amc = shared("punch_kick")
    assert main(["convert", str(asf), str(amc), "-o", str(take)]) == 0
    before = sha(take)
    late = tmp_path / "punch_kick.late.usda"
    assert main(["retime", str(take), "-o", str(late), "--key", "150:160"]) == 0
    assert main(["validate", str(late)]) == 0
    assert sha(take) == before
    np.testing.assert_array_equal(joint_world(Usd.Stage.Open(str(late)), [160]),
                                  joint_world(Usd.Stage.Open(str(take)), [150]))
    capsys.readouterr()
    assert main(["retime", str(take), "-o", str(late), "--key", "150:160"]) == 2
    assert "--force" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["retime", str(take), "-o", str(tmp_path / "b.usda"), "--key", "15O:160"])
    assert e.value.code == 2


def test_a_retime_layer_moved_without_its_source_is_named(take, tmp_path):
    layer = tmp_path / "a" / "late.usda"
    layer.parent.mkdir()
    retime(take, layer, speed=2)
    moved = tmp_path / "elsewhere.usda"
    shutil.move(layer, moved)
    from mocap2usd import ConversionError
    with pytest.raises(ConversionError, match="cannot be found"):
        retime(moved, tmp_path / "again.usda", speed=2)
    from mocap2usd.commands.inspection import inspect_take
    with pytest.raises(ConversionError, match=f"{take.name} cannot be found"):
        inspect_take(moved)


@pytest.mark.parametrize("speed,warned", [(0.5, False), (2, False), (0.7, True), (1.5, True),
                                          (3, True)])
def test_offset_mode_warns_where_held_readers_are_not_exact(take, tmp_path, speed, warned):
    result = retime(take, tmp_path / "o.usda", speed=speed, mode="offset")
    assert bool(result.warnings) == warned, result.warnings
    if warned:
        assert "mode='bake'" in result.warnings[0] and "Blender" in result.warnings[0]


def test_clip_times_put_a_knot_on_every_source_sample_on_the_same_map(take, tmp_path):
    from mocap2usd.commands.retime import clip_times
    keys = [(100, 90), (150, 160)]                  # (source, output)
    out = tmp_path / "c.usda"
    retime(take, out, keys=keys, mode="clips")
    n = _last(take)
    stage = Usd.Stage.Open(str(out))
    times = np.array(Usd.ClipsAPI(stage.GetDefaultPrim()).GetClipTimes())
    # one knot per source frame, each on the piecewise-linear map through the ends and keys
    np.testing.assert_array_equal(times[:, 1], np.arange(1, n + 1))
    np.testing.assert_allclose(times[:, 0], np.interp(times[:, 1], [1, 100, 150, n],
                                                      [1, 90, 160, n]), atol=1e-9)
    for src, dst in keys:                           # the keys themselves, exactly
        assert times[list(times[:, 1]).index(src), 0] == dst
    np.testing.assert_array_equal(clip_times(build_time_map(1, n, keys), np.arange(1, n + 1)),
                                  times)


def _plain_pchip(x, y, t):
    """Fritsch–Carlson monotone cubic, written out knot by knot from the 1984 paper's
    recipe (weighted harmonic mean of the secants inside, the three-point end formula with
    its two corrections), evaluated at each t: a reference the vectorised one must match."""
    n = len(x)
    h = [x[i + 1] - x[i] for i in range(n - 1)]
    d = [(y[i + 1] - y[i]) / h[i] for i in range(n - 1)]
    m = [0.0] * n
    for i in range(1, n - 1):
        if d[i - 1] * d[i] > 0:
            w1 = 2 * h[i] + h[i - 1]           # weights the secant on the left
            w2 = h[i] + 2 * h[i - 1]           # weights the secant on the right
            m[i] = (w1 + w2) / (w1 / d[i - 1] + w2 / d[i])

    def end(h0, h1, d0, d1):
        e = ((2 * h0 + h1) * d0 - h0 * d1) / (h0 + h1)
        if e * d0 <= 0:
            return 0.0
        if d0 * d1 <= 0 and abs(e) > abs(3 * d0):
            return 3 * d0
        return e
    if n == 2:                                   # one segment: the straight line
        m = [d[0], d[0]]
    else:
        m[0] = end(h[0], h[1], d[0], d[1])
        m[-1] = end(h[-1], h[-2], d[-1], d[-2])
    out = []
    for tv in t:
        k = max(i for i in range(n - 1) if x[i] <= tv) if tv < x[-1] else n - 2
        s = (tv - x[k]) / h[k]
        h00, h10 = 2 * s ** 3 - 3 * s ** 2 + 1, s ** 3 - 2 * s ** 2 + s
        h01, h11 = -2 * s ** 3 + 3 * s ** 2, s ** 3 - s ** 2
        out.append(h00 * y[k] + h10 * h[k] * m[k] + h01 * y[k + 1] + h11 * h[k] * m[k + 1])
    return np.array(out)


def test_smooth_curve_is_the_fritsch_carlson_cubic_on_uneven_knots():
    keys = [(40, 30), (150, 160), (170, 175), (400, 330)]      # uneven spacing: the
    tmap = build_time_map(1, 450, keys, curve="smooth")       # slope weights matter
    x, y = list(tmap.dst), list(tmap.src)
    assert x == [1, 30, 160, 175, 330, 450] and y == [1, 40, 150, 170, 400, 450]
    t = np.linspace(1, 450, 997)
    np.testing.assert_allclose(tmap(t), _plain_pchip(x, y, t), rtol=0, atol=1e-9)


def test_no_keep_ends_runs_on_at_speed_one_beyond_the_outer_keys():
    tmap = build_time_map(1, 450, [(100, 80), (300, 320)], keep_ends=False)
    # before the first key: frame 1 plays 99 frames earlier; after the last: 150 later
    np.testing.assert_array_equal(tmap.src, [1, 100, 300, 450])
    np.testing.assert_array_equal(tmap.dst, [-19, 80, 320, 470])


def test_a_smooth_bake_plays_the_smooth_curve_not_the_linear_one(take, tmp_path):
    keys = [(100, 60), (150, 160)]
    lin, smo = tmp_path / "lin.usda", tmp_path / "smooth.usda"
    retime(take, lin, keys=keys)
    retime(take, smo, keys=keys, curve="smooth")
    n = _last(take)
    x, y = [1, 60, 160, n], [1, 100, 150, n]
    frames = [30, 90, 200]
    want_src = _plain_pchip(x, y, frames)
    lin_src = np.interp(frames, x, y)
    assert np.abs(want_src - lin_src).min() > 0.5            # the two curves differ here
    got = joint_world(Usd.Stage.Open(str(smo)), frames)
    src_stage = Usd.Stage.Open(str(take))
    want = joint_world(src_stage, list(want_src))
    other = joint_world(src_stage, list(lin_src))
    h = float(np.ptp(want[0, :, 3, 1]))
    assert np.abs(got - want)[..., 3, :3].max() <= 1e-4 * h
    assert np.abs(got - other)[..., 3, :3].max() > 1e-3 * h


def test_bake_samples_are_at_hand_computed_source_times(take, tmp_path):
    out = tmp_path / "k.usda"
    retime(take, out, keys=[(150, 160)])
    n = _last(take)
    src_stage, warped = Usd.Stage.Open(str(take)), Usd.Stage.Open(str(out))
    rot_s, rot_w = _anim(src_stage).GetAttribute("rotations"), _anim(warped).GetAttribute(
        "rotations")
    for t in (2, 80, 159, 161, 300, n - 1):
        # piecewise linear through (1, 1), (160, 150), (n, n), written out
        s = 1 + (t - 1) * 149 / 159 if t <= 160 else 150 + (t - 160) * (n - 150) / (n - 160)
        ok, err = _same_quats(rot_w.Get(t), rot_s.Get(s), 1e-6)
        assert ok, (t, s, err)


@pytest.mark.parametrize("x,y", [
    ([1, 100], [1, 300]),                                        # two knots: a line
    ([1, 10, 20, 30, 40], [1, 50, 40, 60, 10]),                  # turns at every knot
    ([1, 5, 40, 45], [1, 30, 31, 0]),                            # steep ends that reverse
    ([1, 3, 50, 52, 90], [1, 1, 1, 20, 20]),                     # holds at both ends
    ([1, 2, 60, 61], [0, 10, 11, 30]),                           # end slopes clamped to 3d
])
def test_smooth_maps_match_the_plain_fritsch_carlson_in_every_branch(x, y):
    from mocap2usd.motion.timewarp import TimeMap
    tmap = TimeMap(dst=x, src=y, curve="smooth")
    t = np.linspace(x[0], x[-1], 1999)
    np.testing.assert_allclose(tmap(t), _plain_pchip(x, y, t), rtol=0, atol=1e-9)
    np.testing.assert_array_equal(tmap(np.array(x, dtype=float)), y)   # every knot exactly
    # outside the knots the map holds its ends
    np.testing.assert_array_equal(tmap([x[0] - 5, x[-1] + 5]), [y[0], y[-1]])


@pytest.mark.parametrize("dst,src,words", [
    ([1], [1], "at least two knots"), ([1, 2], [1], "at least two knots"),
    ([1, 1], [1, 2], "increase strictly in output time"),
    ([2, 1], [1, 2], "increase strictly in output time"),
])
def test_unusable_time_maps_say_why(dst, src, words):
    from mocap2usd import UsageError
    from mocap2usd.motion.timewarp import TimeMap
    with pytest.raises(UsageError) as e:
        TimeMap(dst=dst, src=src)
    assert str(e.value) == {"at least two knots": "a time map needs at least two knots"}.get(
        words, "time map knots must increase strictly in output time")
    with pytest.raises(UsageError, match="curve must be one of linear, smooth, not 'cubic'"):
        TimeMap(dst=[1, 2], src=[1, 2], curve="cubic")


def test_time_maps_take_whole_numbers_and_classify_their_spans():
    from mocap2usd.motion.timewarp import TimeMap
    tmap = TimeMap(dst=[1, 11, 21, 31], src=[1, 21, 21, 11])      # ints in, floats out
    assert tmap.dst.dtype == np.float64 and tmap.src.dtype == np.float64
    assert tmap(6) == 11.0 and tmap(16) == 21.0 and tmap(26) == 16.0
    assert [k for _, _, k in tmap.spans()] == ["forward", "hold", "reverse"]
    assert tmap._slopes is None                       # linear maps need no cubic slopes
    assert not tmap.is_uniform and not tmap.is_identity


def test_time_map_boundaries_are_where_the_docs_say():
    from mocap2usd import UsageError
    # a range may run to the take's own ends; an empty or reversed one is refused
    m = build_time_map(1, 450, trim=(1, 450), offset=5)
    assert (m.src[0], m.src[-1], m.dst[0]) == (1, 450, 6)
    for bad in ((100, 100), (0, 450), (1, 451)):
        with pytest.raises(UsageError):
            build_time_map(1, 450, trim=bad, offset=1)
    # keys on the first and last frames themselves need no extra pinned knot
    m = build_time_map(1, 450, [(1, 1), (150, 160), (450, 450)])
    np.testing.assert_array_equal(m.src, [1, 150, 450])
    m = build_time_map(1, 450, [(1, 10), (450, 460)], keep_ends=False)
    np.testing.assert_array_equal(m.src, [1, 450])
    np.testing.assert_array_equal(m.dst, [10, 460])
    # speeds at the bounds are accepted, beyond them refused; offsets below 2**52 only
    assert build_time_map(1, 450, speed=1e6).end == pytest.approx(1 + 449e-6)
    assert build_time_map(1, 450, speed=1e-6).end == pytest.approx(1 + 449e6)
    for speed in (0.99e-6, 1.01e6):
        with pytest.raises(UsageError, match="from 1e-06 to 1e\\+06"):
            build_time_map(1, 450, speed=speed)
    with pytest.raises(UsageError, match="offset must be a finite number"):
        build_time_map(1, 450, offset=2.0 ** 52)
    with pytest.raises(UsageError, match="single frame"):
        build_time_map(1, 1, speed=2)


def test_holds_apply_in_source_order_at_any_frame():
    a = build_time_map(1, 100, holds=[(60, 5), (20, 3)])
    b = build_time_map(1, 100, holds=[(20, 3), (60, 5)])
    np.testing.assert_array_equal(a.dst, b.dst)
    np.testing.assert_array_equal(a.src, b.src)
    # frame 20 holds on output 20..23, frame 60 on 63..68, the end on 108
    assert a(21.5) == 20 and a(65) == 60 and a.end == 108 and a(108) == 100
    # a hold of one frame on the first and on the last frame
    m = build_time_map(1, 100, holds=[(1, 1), (100, 1)])
    np.testing.assert_array_equal(m.dst, [1, 2, 101, 102])
    np.testing.assert_array_equal(m.src, [1, 1, 100, 100])
    # a hold on a key's own frame freezes the pose the key put there
    m = build_time_map(1, 100, [(50, 40)], holds=[(50, 10)])
    assert m(40) == 50 and m(50) == 50 and m(51) > 50 and list(m.key_times) == [40]


def test_recorded_maps_keep_their_curve_and_stack():
    from mocap2usd.motion.timewarp import composed_map, record_map
    smooth = {"knots": [(1, 1), (30, 40), (100, 100)], "curve": "smooth"}
    assert record_map(smooth).curve == "smooth"
    assert record_map({"knots": [(1, 1), (9, 5)]}).curve == "linear"
    a = {"knots": [(1, 1), (100, 100)], "curve": "linear"}
    b = {"knots": [(11, 1), (110, 100)], "previous": a}           # offset 10 over a
    c = {"knots": [(1, 11), (50.5, 110)], "previous": b}          # twice as fast over b
    t, s = composed_map(c)
    assert s[list(t).index(1.0)] == 1 and s[list(t).index(50.5)] == 100
    np.testing.assert_allclose(s[list(t).index(25.75)], 50.5)
