"""Reading a take's samples back fast (stage.attribute_samples, stack_samples), checking
them a block at a time (validation, resampling, FK's sign continuity) and the package's
lazy imports: each gives what the plain, one-at-a-time way gives."""

from __future__ import annotations

import importlib
import subprocess
import sys

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdSkel, Vt

from mocap2usd.commands.retime import retime
from mocap2usd.motion.rotations import sign_continuous, sign_continuous_block
from mocap2usd.usd.stage import attribute_samples, stack_samples
from mocap2usd.usd.validate import validate_file

from conftest import ROOT, SAMPLE_AMC, SAMPLE_ASF, SAMPLE_FRAMES
from usdeval import joint_world


def _rotations(stage):
    anim = next(p for p in stage.Traverse() if p.IsA(UsdSkel.Animation))
    return anim.GetAttribute("rotations")


def _one_by_one(attr):
    times = attr.GetTimeSamples()
    return times, [attr.Get(t) for t in times]


def test_stack_samples_joins_arrays_and_refuses_what_does_not_stack():
    quats = [Vt.QuatfArray([Gf.Quatf(1, 0, 0, 0), Gf.Quatf(0, 1, 0, 0)]) for _ in range(3)]
    got = stack_samples(quats)
    assert got.shape == (3, 2, 4) and got.dtype == np.float32
    np.testing.assert_array_equal(got[:, 1], [[1, 0, 0, 0]] * 3)       # (x, y, z, w)
    got[0, 0, 0] = 5.0                                                  # writable, a copy
    assert quats[0][0].GetImaginary()[0] == 0.0
    assert stack_samples([Vt.Vec3fArray(2), Vt.Vec3fArray(3)]) is None  # lengths differ
    assert stack_samples([Vt.Vec3fArray(2), None]) is None
    assert stack_samples([Vt.TokenArray(["a"])]) is None
    assert stack_samples([]) is None
    np.testing.assert_array_equal(stack_samples([1.5, 2.5]), [1.5, 2.5])
    half = stack_samples([Vt.Vec3hArray([Gf.Vec3h(1, 2, 3)])] * 2)
    assert half.dtype == np.float16 and half.shape == (2, 1, 3)
    np.testing.assert_array_equal(stack_samples([Gf.Vec3f(1, 2, 3)] * 2), [[1, 2, 3]] * 2)
    # a Gf quaternion has neither a buffer nor a sequence numpy can read: not stacked
    assert stack_samples([Gf.Quatf(1), Gf.Quatf(1)]) is None


def test_samples_read_from_the_layer_equal_usds_own_per_sample_get(sample_take):
    stage = Usd.Stage.Open(str(sample_take))
    attr = _rotations(stage)
    times, values = attribute_samples(attr)
    want_t, want_v = _one_by_one(attr)
    assert times == want_t and len(times) == SAMPLE_FRAMES
    np.testing.assert_array_equal(np.array(values), np.array(want_v))


def test_samples_under_a_layer_offset_are_mapped_by_usd(sample_take, tmp_path):
    shot = tmp_path / "shot.usda"
    layer = Sdf.Layer.CreateNew(str(shot))
    # the take's own rate: USD would scale by the ratio of the two rates as well
    layer.timeCodesPerSecond = Sdf.Layer.FindOrOpen(str(sample_take)).timeCodesPerSecond
    layer.subLayerPaths.append(str(sample_take))
    layer.subLayerOffsets[0] = Sdf.LayerOffset(1000.0, 2.0)
    layer.Save()
    stage = Usd.Stage.Open(str(shot))
    attr = _rotations(stage)
    times, values = attribute_samples(attr)
    assert times[0] == 1000.0 + 2.0 * 1 and times[-1] == 1000.0 + 2.0 * SAMPLE_FRAMES
    want_t, want_v = _one_by_one(attr)
    assert times == want_t
    np.testing.assert_array_equal(np.array(values), np.array(want_v))


def test_samples_through_value_clips_are_read_through_usd(sample_take, tmp_path):
    clips = tmp_path / "clips.usda"
    retime(sample_take, clips, keys=[(100, 130)], mode="clips")
    stage = Usd.Stage.Open(str(clips))
    attr = _rotations(stage)
    times, values = attribute_samples(attr)
    want_t, want_v = _one_by_one(attr)
    assert times == want_t
    np.testing.assert_array_equal(np.array(values), np.array(want_v))


def _plant(layer, times, edits):
    """Apply {(attribute, sample index): fn(array) -> array} to an open take layer."""
    root = layer.defaultPrim
    for (name, s), fn in edits.items():
        path = Sdf.Path(f"/{root}/{root}_Animation.{name}")
        value = np.array(layer.QueryTimeSample(path, times[s]))
        kind = Vt.QuatfArray if name == "rotations" else Vt.Vec3fArray
        layer.SetTimeSample(path, times[s], kind.FromNumpy(fn(value).astype(np.float32)))


def _findings(path):
    return sorted((f.validator, f.message) for f in validate_file(path) if f.is_error)


def test_validation_in_small_blocks_finds_what_it_finds_at_once(sample_take, tmp_path, monkeypatch):
    validate = importlib.import_module("mocap2usd.usd.validate")
    bad = tmp_path / "bad.usda"
    Sdf.Layer.FindOrOpen(str(sample_take)).Export(str(bad))
    layer = Sdf.Layer.FindOrOpen(str(bad))
    times = np.arange(1, SAMPLE_FRAMES + 1, dtype=float)

    def flip(q):
        q[5] *= -1
        return q

    def stretch(q):
        q[3] *= 1.5
        return q

    def infinite(t):
        t[2, 1] = np.inf
        return t

    # with blocks of 7 samples, sample 21 opens the fourth block: its flip from sample 20
    # is seen only through the carry from the block before
    _plant(layer, times, {("rotations", 21): flip, ("rotations", 30): stretch,
                          ("translations", 40): infinite})
    layer.Save()
    whole = _findings(bad)
    monkeypatch.setattr(validate, "BLOCK", 7)
    assert _findings(bad) == whole
    text = dict(whole)
    # a flip at 21 is two sign changes in time (20 -> 21 and 21 -> 22)
    assert "joint 5 flips sign between times 21 and 22 (2 flips in all)" in \
        text["mocap2usd:Quaternions.SignFlip"]
    assert "joint 3 at time 31 has length 1.5" in text["mocap2usd:Quaternions.NonUnitQuaternion"]
    assert "(1 non-unit in all)" in text["mocap2usd:Quaternions.NonUnitQuaternion"]
    assert "at time 41" in text["mocap2usd:Finite.NonFinite"]


def test_sign_continuity_block_by_block_equals_the_whole_series():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(50, 6, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    whole = sign_continuous(q, axis=0)
    parts, carry = [], None
    for lo, hi in ((0, 1), (1, 8), (8, 9), (9, 31), (31, 50)):
        part, carry = sign_continuous_block(q[lo:hi], carry)
        parts.append(part)
    np.testing.assert_array_equal(np.concatenate(parts), whole)
    dots = np.sum(whole[1:] * whole[:-1], axis=-1)
    assert (dots >= 0).all() and np.array_equal(whole[0], q[0])


def test_joint_arrays_in_any_chunk_size_are_the_same():
    from mocap2usd import read_amc, read_asf
    from mocap2usd.motion.joints import joint_layout
    from mocap2usd.motion.kinematics import joint_arrays
    skel = read_asf(SAMPLE_ASF)
    motion = read_amc(SAMPLE_AMC, skel)
    layout = joint_layout(skel)
    whole = joint_arrays(motion, layout)
    small = joint_arrays(motion, layout, chunk=7)
    for name in ("rotations", "translations", "bounds", "rest", "bind"):
        np.testing.assert_array_equal(getattr(small, name), getattr(whole, name), name)


@pytest.mark.parametrize("kind", ["quat", "linear", "held"])
def test_resampling_in_blocks_equals_all_at_once(kind, monkeypatch):
    sampling = importlib.import_module("mocap2usd.motion.sampling")
    rng = np.random.default_rng(5)
    values = rng.normal(size=(40, 3, 4)).astype(np.float32)
    if kind == "quat":
        values /= np.linalg.norm(values, axis=-1, keepdims=True)
    times = np.arange(40, dtype=float)
    s = np.linspace(0, 39, 157)
    whole = sampling.resample(times, values, s, kind)
    monkeypatch.setattr(sampling, "BLOCK", 5)
    np.testing.assert_array_equal(sampling.resample(times, values, s, kind), whole)


def test_clips_over_a_long_take_keep_only_the_maps_own_knots(sample_take, tmp_path, monkeypatch):
    retime_mod = importlib.import_module("mocap2usd.commands.retime")
    monkeypatch.setattr(retime_mod, "CLIP_KNOTS_MAX", 50)        # the sample has 240 frames
    clips, bake = tmp_path / "clips.usda", tmp_path / "bake.usda"
    result = retime(sample_take, clips, keys=[(100, 130)], mode="clips")
    retime(sample_take, bake, keys=[(100, 130)])
    stage = Usd.Stage.Open(str(clips))
    root = stage.GetDefaultPrim()
    knots = np.array(Usd.ClipsAPI(root).GetClipTimes())
    np.testing.assert_array_equal(knots, [[1, 1], [130, 100], [SAMPLE_FRAMES, SAMPLE_FRAMES]])
    assert any("only the map's own 3 knots" in w for w in result.warnings)
    frames = list(range(1, SAMPLE_FRAMES + 1))
    a, b = joint_world(stage, frames), joint_world(Usd.Stage.Open(str(bake)), frames)
    height = np.ptp(b[..., 1])
    np.testing.assert_allclose(a, b, atol=1e-5 * height)
    assert not [f for f in validate_file(clips) if f.is_error]


def _imported(code):
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys\nprint(sorted(m for m in "
                          "('pxr', 'numpy', 'mocap2usd.commands.convert', 'mocap2usd.commands.batch') "
                          "if m in sys.modules))"],
                         capture_output=True, text=True, cwd=ROOT, check=True)
    return proc_lines(out)[-1]


def proc_lines(proc):
    return proc.stdout.strip().splitlines()


def test_the_package_and_its_command_line_import_nothing_heavy_up_front():
    assert _imported("import mocap2usd") == "[]"
    assert _imported("import mocap2usd.cli") == "[]"
    assert _imported("import mocap2usd; mocap2usd.read_asf") == "['numpy']"


def test_a_function_named_like_its_module_stays_the_function():
    code = ("import mocap2usd.commands.convert, mocap2usd.commands.batch\nimport mocap2usd\n"
            "from mocap2usd.commands.retime import RetimeResult\n"
            "print(callable(mocap2usd.convert), callable(mocap2usd.batch), "
            "callable(mocap2usd.retime), mocap2usd.retime.__module__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, check=True)
    assert proc_lines(out)[-1] == "True True True mocap2usd.commands.retime"
    import mocap2usd
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        mocap2usd.nothing
    assert set(mocap2usd.__all__) <= set(dir(mocap2usd))


def test_a_takes_chosen_joints_compose_as_in_its_whole_world(sample_take):
    """Figure.world_of and positions(joints=...) give those joints of world() (the
    joints above them composed, no others), in the order asked; world(to=M) is M @ it."""
    from mocap2usd.usd.stage import open_stage
    from mocap2usd.usd.take import read_take
    fig = read_take(open_stage(sample_take), dtype=np.float32)
    whole = fig.world()
    feet = [j for j, n in enumerate(fig.names) if "foot" in n or "toes" in n][::-1]
    assert len(feet) >= 2
    np.testing.assert_array_equal(fig.world_of(slice(None), feet), whole[:, feet])
    np.testing.assert_array_equal(fig.world_of(slice(3, 9), feet), whole[3:9, feet])
    np.testing.assert_allclose(fig.positions(block=7, joints=feet), whole[:, feet][..., :3, 3],
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(fig.positions(block=7), whole[..., :3, 3], rtol=0, atol=1e-12)
    m = np.diag([2.0, 2.0, 2.0, 1.0])
    m[:3, 3] = (0.5, 0.0, -1.0)
    np.testing.assert_allclose(fig.world(slice(None), to=m), m @ whole, rtol=0, atol=1e-12)


def test_with_ancestors_gives_the_joints_and_all_above_them_in_order():
    from mocap2usd.motion.joints import with_ancestors
    parents = [-1, 0, 1, 0, 3, 4, -1, 6]
    assert with_ancestors(parents, [5, 2]) == [0, 1, 2, 3, 4, 5]
    assert with_ancestors(parents, [7, 0, -1]) == [0, 6, 7]
    assert with_ancestors(parents, []) == []
