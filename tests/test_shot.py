"""Shot-ready takes: output rate, start frame, names, up axis, ground and origin."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom

from mocap2usd import UsageError, convert, retime
from mocap2usd.cli import main
from mocap2usd.commands.inspection import format_report, inspect_take
from mocap2usd.usd.validate import validate_file

from conftest import SAMPLE_AMC, SAMPLE_ASF, SAMPLE_FRAMES, shared
from usdeval import joint_world


def _positions(path, times):
    stage = Usd.Stage.Open(str(path))
    return joint_world(stage, [float(t) for t in times])[:, :, 3, :3], stage


def _height(pos):
    return float(np.ptp(pos[0, :, 1]))


@pytest.mark.parametrize("fps,rate", [(120, 30), (120, 25), (60, 24), (120, 24)])
def test_rate_resamples_to_the_same_instants(tmp_path, fps, rate):
    src, out = tmp_path / "src.usdc", tmp_path / "out.usdc"
    convert(SAMPLE_ASF, SAMPLE_AMC, src, fps=fps)
    r = convert(SAMPLE_ASF, SAMPLE_AMC, out, fps=fps, rate=rate)
    n = math.ceil((SAMPLE_FRAMES - 1) * rate / fps - 1e-9) + 1
    assert r.frames == n and (r.start, r.end) == (1, n)
    stage = Usd.Stage.Open(str(out))
    assert stage.GetTimeCodesPerSecond() == stage.GetFramesPerSecond() == rate
    frames = np.arange(1, n + 1)
    # output frame t is (t - 1) / rate seconds in: source time code 1 + (t - 1) * fps / rate,
    # clamped to the last captured frame (the rounded-up last frame holds the last pose)
    instants = np.minimum(1 + (frames - 1) * fps / rate, SAMPLE_FRAMES)
    got, _ = _positions(out, frames)
    want, _ = _positions(src, instants)
    h = _height(want)
    assert np.abs(got - want).max() <= 1e-5 * h
    whole = instants == np.round(instants)
    assert whole.any()
    np.testing.assert_allclose(got[whole], want[whole], rtol=0, atol=1e-6 * h)
    # the first and last captured poses are both there
    np.testing.assert_allclose(got[[0, -1]], _positions(src, [1, SAMPLE_FRAMES])[0],
                               atol=1e-6 * h)


@pytest.mark.parametrize("mode", ["bake", "clips", "offset"])
def test_retime_rate_composes_like_convert_rate(tmp_path, mode):
    src, direct, layer = tmp_path / "s.usdc", tmp_path / "d.usdc", tmp_path / "r.usda"
    convert(SAMPLE_ASF, SAMPLE_AMC, src)
    convert(SAMPLE_ASF, SAMPLE_AMC, direct, rate=24)
    r = retime(src, layer, rate=24, mode=mode)
    assert (r.start, r.end) == (1, 49)
    a, sa = _positions(direct, range(1, 50))
    b, sb = _positions(layer, range(1, 50))
    assert sb.GetTimeCodesPerSecond() == sb.GetFramesPerSecond() == 24
    assert (sb.GetStartTimeCode(), sb.GetEndTimeCode()) == (1, 49)
    # every frame but the rounded-up last one (which bake and convert hold, and USD's time
    # scaling of the other modes runs past the capture's end)
    assert np.abs(a[:-1] - b[:-1]).max() <= 1e-5 * _height(a)
    assert not [f for f in validate_file(layer) if f.is_error]
    assert bool(r.warnings) == (mode == "offset")     # 120 -> 24 puts keys off whole frames


def test_retime_rate_refuses_other_timing_options(sample_take, tmp_path):
    with pytest.raises(UsageError, match="two retimes"):
        retime(sample_take, tmp_path / "x.usda", rate=24, speed=2)
    assert main(["retime", str(sample_take), "-o", str(tmp_path / "x.usda"), "--rate", "24",
                 "--key", "10:20"]) == 2
    assert not (tmp_path / "x.usda").exists()


def test_start_frame_puts_the_first_frame_on_that_time_code(tmp_path):
    out = tmp_path / "t.usda"
    r = convert(SAMPLE_ASF, SAMPLE_AMC, out, start_frame=1001, rate=24)
    stage = Usd.Stage.Open(str(out))
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (1001, 1001 + r.frames - 1)
    prov = stage.GetRootLayer().customLayerData["mocap2usd"]
    # AMC frame k plays at start_time_code + (k - amc_first_frame) * time_codes_per_amc_frame
    assert prov["start_time_code"] == 1001 and prov["amc_first_frame"] == 1
    assert prov["time_codes_per_amc_frame"] == pytest.approx(24 / 120)
    other = tmp_path / "o.usda"
    convert(SAMPLE_ASF, SAMPLE_AMC, other)
    np.testing.assert_allclose(_positions(out, [1001, 1021])[0],
                               _positions(other, [1, 101])[0], atol=1e-4)
    with pytest.raises(UsageError, match="whole frame"):
        convert(SAMPLE_ASF, SAMPLE_AMC, tmp_path / "f.usda", start_frame=10.5)


SHOT = """#usda 1.0
(
    defaultPrim = "shot"
    timeCodesPerSecond = 24
    framesPerSecond = 24
    startTimeCode = 1001
    endTimeCode = 1100
    upAxis = "Y"
    metersPerUnit = 0.01
    {sublayers}
)

def Xform "shot"
{{
    def "actor" ( {references} )
    {{
    }}
}}
"""


@pytest.mark.parametrize("how", ["references", "sublayers"])
def test_a_24fps_shot_at_1001_plays_the_take_and_its_retime(tmp_path, how):
    """The README's recipe: convert at the shot's rate and start frame, retime, then put the
    retime layer into the shot with no offset at all."""
    asf, amc = shared("punch_kick")
    take = tmp_path / "punch_kick.usdc"
    convert(asf, amc, take, rate=24, start_frame=1001)
    # the catch, at source frame 150 of the 120 fps capture, is (150 - 1) / 5 = 29.8 frames
    # in: whole frame 1031 at 24 fps
    catch = 1031
    late = tmp_path / "punch_kick.late.usda"
    retime(take, late, keys=[(catch, catch + 2)])
    shot = tmp_path / "shot.usda"
    if how == "references":
        shot.write_text(SHOT.format(sublayers="", references="prepend references = "
                                    "@./punch_kick.late.usda@"))
    else:
        shot.write_text(SHOT.format(sublayers='subLayers = [@./punch_kick.late.usda@]',
                                    references=""))
    stage = Usd.Stage.Open(str(shot))
    assert stage.GetTimeCodesPerSecond() == 24
    shot_pos = joint_world(stage, [1001, catch + 2])[:, :, 3, :3]
    take_pos = joint_world(Usd.Stage.Open(str(take)), [1001, catch])[:, :, 3, :3]
    h = _height(take_pos)
    assert np.abs(shot_pos - take_pos).max() <= 1e-5 * h


def test_z_up_turns_the_whole_take_and_validates(tmp_path):
    y, z = tmp_path / "y.usdc", tmp_path / "z.usdc"
    convert(SAMPLE_ASF, SAMPLE_AMC, y)
    convert(SAMPLE_ASF, SAMPLE_AMC, z, up_axis="Z")
    frames = [1, 77, 240]
    py, _ = _positions(y, frames)
    pz, stage = _positions(z, frames)
    assert UsdGeom.GetStageUpAxis(stage) == "Z"
    turned = np.stack([py[..., 0], -py[..., 2], py[..., 1]], axis=-1)     # +90 deg about X
    assert np.abs(pz - turned).max() <= 1e-6 * _height(py)
    assert pz[0, :, 2].max() - pz[0, :, 2].min() > 100          # stands along +Z (cm)
    assert not [f for f in validate_file(z) if f.is_error]
    # extents follow
    root = stage.GetDefaultPrim()
    for t, p in zip(frames, pz):
        lo, hi = np.array(root.GetAttribute("extent").Get(t))
        assert (p >= lo - 1e-3).all() and (p <= hi + 1e-3).all()


@pytest.mark.parametrize("up", ["Y", "Z"])
def test_ground_and_origin_place_the_take(tmp_path, up):
    out = tmp_path / "g.usdc"
    convert(SAMPLE_ASF, SAMPLE_AMC, out, up_axis=up, ground=True, origin=True, units="m")
    pos, stage = _positions(out, range(1, SAMPLE_FRAMES + 1))
    u = "XYZ".index(up)
    assert abs(pos[..., u].min()) <= 1e-6
    horizontal = [i for i in range(3) if i != u]
    np.testing.assert_allclose(pos[0, 0, horizontal], [0, 0], atol=1e-6)
    prov = stage.GetRootLayer().customLayerData["mocap2usd"]
    assert prov["ground"] and prov["origin"] and prov["up_axis"] == up
    assert not [f for f in validate_file(out) if f.is_error]
    # off by default: the sample's own floor is already y = 0, its root starts off-origin
    plain = tmp_path / "p.usdc"
    convert(SAMPLE_ASF, SAMPLE_AMC, plain, units="m")
    p0, _ = _positions(plain, [1])
    assert np.abs(p0[0, 0, [0, 2]]).max() > 0.05


@pytest.mark.parametrize("bad", ["1abc", "a b", "a/b", ""])
def test_name_must_be_a_prim_name(tmp_path, capsys, bad):
    out = tmp_path / "n.usda"
    assert main(["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", str(out),
                 "--name", bad]) == 2
    err = capsys.readouterr().err
    assert "--name" in err and "not a valid USD prim name" in err
    assert not out.exists()


def test_name_is_the_default_prim_and_names_its_prims(tmp_path):
    out = tmp_path / "n.usda"
    assert main(["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", str(out),
                 "--name", "hero_walk"]) == 0
    layer = Sdf.Layer.FindOrOpen(str(out))
    assert layer.defaultPrim == "hero_walk"
    assert layer.GetPrimAtPath("/hero_walk/hero_walk_Skeleton")


def test_shot_options_are_in_the_batch_signature_and_inspect(tmp_path, capsys):
    lib, out = tmp_path / "lib", tmp_path / "out"
    lib.mkdir()
    for ext in (".asf", ".amc"):
        (lib / f"walk{ext}").write_bytes((SAMPLE_AMC.with_suffix(ext)).read_bytes())
    args = ["batch", str(lib), "-o", str(out), "--quiet"]
    assert main(args + ["--rate", "24", "--start-frame", "1001", "--up-axis", "Z"]) == 0
    capsys.readouterr()
    take = out / "walk.usdc"
    stage = Usd.Stage.Open(str(take))
    assert (stage.GetTimeCodesPerSecond(), stage.GetStartTimeCode()) == (24, 1001)
    assert UsdGeom.GetStageUpAxis(stage) == "Z"
    del stage                   # let the layer go: the reruns below rewrite the file
    assert main(args + ["--rate", "24", "--start-frame", "1001", "--up-axis", "Z",
                        "--json"]) == 0
    assert '"skipped": 1' in capsys.readouterr().out
    # other options: refused (they would replace the take), then redone with --update
    assert main(args + ["--rate", "30", "--json"]) == 2
    assert "its options changed: rate 24.0 -> 30.0" in capsys.readouterr().err
    assert main(args + ["--rate", "30", "--json", "--update"]) == 0
    assert '"converted": 1' in capsys.readouterr().out
    text = format_report(inspect_take(take))
    assert "rate: 30\n" in text and "up_axis: Y" in text and "start_time_code: 1\n" in text


def test_place_by_default_leaves_the_take_where_the_capture_put_it():
    from mocap2usd import read_amc, read_asf
    from mocap2usd.motion.joints import joint_layout
    from mocap2usd.motion.kinematics import joint_arrays
    from mocap2usd.motion.placement import place
    skel = read_asf(SAMPLE_ASF)
    layout = joint_layout(skel)
    arrays = joint_arrays(read_amc(SAMPLE_AMC, skel), layout)
    placed, record = place(arrays, layout)
    assert record == {"up_axis": "Y", "ground": False, "origin": False,
                      "translation": [0.0, 0.0, 0.0]}
    for name in ("rotations", "translations", "bounds", "rest", "bind"):
        np.testing.assert_array_equal(getattr(placed, name), getattr(arrays, name), name)


@pytest.mark.parametrize("up", ["Y", "Z"])
def test_place_moves_the_bounds_with_the_figure_and_records_the_up_axis(up):
    from mocap2usd import read_amc, read_asf
    from mocap2usd.motion.joints import joint_layout
    from mocap2usd.motion.kinematics import joint_arrays
    from mocap2usd.motion.placement import place
    skel = read_asf(SAMPLE_ASF)
    layout = joint_layout(skel)
    arrays = joint_arrays(read_amc(SAMPLE_AMC, skel), layout)
    placed, record = place(arrays, layout, up_axis=up, ground=True, origin=True)
    u = "XYZ".index(up)
    assert placed.up_axis == up
    # the lowest point over the take is on the ground, and the box is the turned box moved
    assert placed.bounds[:, 0, u].min() == pytest.approx(0.0, abs=1e-9)
    turned = arrays.bounds if up == "Y" else np.stack(
        [arrays.bounds[..., 0], -arrays.bounds[..., 2], arrays.bounds[..., 1]], axis=-1)
    turned = np.sort(turned, axis=1)                  # min, max per axis after the turn
    np.testing.assert_allclose(placed.bounds, turned + record["translation"], atol=1e-9)
    # the figure is as tall along its up axis as it was along Y
    assert placed.rest_height == pytest.approx(arrays.rest_height, rel=1e-9)
