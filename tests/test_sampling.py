"""Resampling time samples: exact at samples, clamped outside, slerp the short way, held
values, and the output-rate frame positions."""

from __future__ import annotations

import numpy as np
import pytest

from mocap2usd.motion.kinematics import JointArrays
from mocap2usd.motion.sampling import rate_positions, resample, resample_joint_arrays, slerp

RNG = np.random.default_rng(11)


def _unit(q):
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _plain_slerp(a, b, u):
    """Double-precision slerp, the short way, written out per pair."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = float(a @ b)
    if d < 0:
        b, d = -b, -d
    th = np.arccos(min(d, 1.0))
    if th < 1e-8:
        return (1 - u) * a + u * b
    return (np.sin((1 - u) * th) * a + np.sin(u * th) * b) / np.sin(th)


def test_a_single_sample_source_gives_that_value_everywhere():
    v = RNG.normal(size=(1, 3, 2))
    for kind in ("quat", "linear", "held"):
        out = resample(np.array([5.0]), v, np.array([-3.0, 5.0, 9.5]), kind)
        assert out.shape == (3, 3, 2)
        np.testing.assert_array_equal(out, np.repeat(v, 3, axis=0).astype(out.dtype))


def test_linear_and_held_are_exact_at_samples_and_clamped_outside():
    t = np.array([1.0, 2.0, 4.0])
    v = np.array([[0.0, 10.0], [1.0, 20.0], [5.0, 0.0]])
    s = np.array([-1.0, 1.0, 1.5, 2.0, 3.0, 4.0, 7.0])
    lin = resample(t, v, s, "linear")
    np.testing.assert_array_equal(lin, [[0, 10], [0, 10], [0.5, 15], [1, 20], [3, 10],
                                        [5, 0], [5, 0]])
    held = resample(t, v, s, "held")
    np.testing.assert_array_equal(held, [[0, 10], [0, 10], [0, 10], [1, 20], [1, 20],
                                         [5, 0], [5, 0]])


def test_slerp_goes_the_short_way_and_matches_a_plain_one():
    a = _unit(RNG.normal(size=(200, 4)))
    b = _unit(a + 0.4 * RNG.normal(size=(200, 4)))
    b[::2] *= -1                                  # half of them on the other hemisphere
    u = RNG.uniform(0, 1, size=200)
    raw = slerp(a[:, None], b[:, None], u)
    assert raw.dtype == np.float32                  # single precision, as USD's GfQuatf
    got = raw[:, 0].astype(float)
    want = np.array([_plain_slerp(x, y, w) for x, y, w in zip(a, b, u)])
    # the same rotation (up to sign), to float32 precision
    err = np.minimum(np.abs(got - want).max(axis=1), np.abs(got + want).max(axis=1))
    assert err.max() < 2e-6


def test_quaternion_resampling_is_exact_at_samples_and_stays_sign_continuous():
    t = np.arange(5.0)
    q = _unit(np.cumsum(0.2 * RNG.normal(size=(5, 2, 4)), axis=0) + [0, 0, 0, 1])
    q[3] *= -1                                   # a sign flip in the source
    s = np.array([0.0, 0.5, 1.0, 2.25, 3.0, 3.5, 4.0, 6.0])
    out = resample(t, q.astype(np.float32), s, "quat")
    assert out.dtype == np.float32
    dots = np.sum(out[1:].astype(float) * out[:-1].astype(float), axis=-1)
    assert (dots >= 0).all()
    for k, sv in enumerate(s):
        ref = q[int(min(sv, 4))] if sv == int(sv) or sv > 4 else None
        if ref is not None:
            d = np.minimum(np.abs(out[k] - ref).max(), np.abs(out[k] + ref).max())
            assert d < 1e-7, (sv, d)


@pytest.mark.parametrize("frames,fps,rate,want", [
    (5, 120, 30, [0, 4]),                   # the last instant meets an output frame
    (6, 120, 30, [0, 4, 5]),                # it does not: one more frame, holding the last
    (1, 120, 24, [0]),                      # a single frame stays one
    (3, 60, 24, [0, 2.5]),                  # 2 * 24 / 60 = 0.8 of a frame: rounds up once
    (121, 120, 120, np.arange(121)),        # same rate: every frame
])
def test_rate_positions_keep_both_ends(frames, fps, rate, want):
    pos = rate_positions(frames, fps, rate)
    np.testing.assert_allclose(pos, np.minimum(want, frames - 1))
    assert pos[0] == 0 and pos[-1] == frames - 1 or frames == 1
    assert pos.dtype == np.float64


def test_resampled_joint_arrays_keep_their_layout_and_values():
    f, j = 6, 3
    rot = _unit(np.cumsum(0.1 * RNG.normal(size=(f, j, 4)), axis=0) + [0, 0, 0, 1])
    arrays = JointArrays(rotations=rot.astype(np.float32),
                         translations=RNG.normal(size=(f, j, 3)).astype(np.float32),
                         bounds=np.sort(RNG.normal(size=(f, 2, 3)), axis=1),
                         rest=np.eye(4)[None].repeat(j, 0), bind=np.eye(4)[None].repeat(j, 0))
    out = resample_joint_arrays(arrays, np.array([0.0, 2.5, 5.0]))
    assert out.rotations.dtype == np.float32 and out.translations.dtype == np.float32
    assert out.rotations.flags.c_contiguous and out.translations.flags.c_contiguous
    np.testing.assert_array_equal(out.rotations[[0, 2]], arrays.rotations[[0, 5]])
    np.testing.assert_allclose(out.translations[1], arrays.translations[2:4].mean(axis=0),
                               rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(out.bounds[1], arrays.bounds[2:4].mean(axis=0), atol=1e-12)
    assert out.rest is arrays.rest and out.bind is arrays.bind


def test_two_samples_interpolate_and_no_samples_asked_give_an_empty_result():
    t = np.array([0.0, 2.0])
    v = np.array([[0.0, 4.0], [2.0, 8.0]])
    np.testing.assert_array_equal(resample(t, v, np.array([0.5, 1.0]), "linear"),
                                  [[0.5, 5.0], [1.0, 6.0]])
    for kind in ("linear", "held"):
        empty = resample(t, v, np.array([]), kind)
        assert empty.shape == (0, 2)
    q = np.array([[0.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0]])
    assert resample(t, q, np.array([]), "quat").shape == (0, 4)


def test_an_unknown_kind_is_refused():
    with pytest.raises(ValueError) as e:
        resample(np.array([0.0, 1.0]), np.zeros((2, 3)), np.array([0.5]), "cubic")
    assert str(e.value) == "kind must be one of quat, linear, held, not 'cubic'"


def test_slerp_at_an_exact_right_angle_takes_the_sign_usd_takes():
    from pxr import Gf
    a = np.array([[0.0, 0.0, 0.0, 1.0]])
    b = np.array([[1.0, 0.0, 0.0, 0.0]])             # cos = 0: both ways are as short
    for u in (0.25, 0.5):
        got = slerp(a, b, np.array([u]))[0]
        want = Gf.Slerp(u, Gf.Quatf(1, 0, 0, 0), Gf.Quatf(0, 1, 0, 0))
        np.testing.assert_allclose(got, list(want.GetImaginary()) + [want.GetReal()],
                                   atol=1e-7)


def test_slerp_of_equal_or_opposite_quaternions_warns_nothing():
    import warnings
    q = _unit(RNG.normal(size=(5, 4)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        same = slerp(q, q, np.full(5, 0.5))
        opposite = slerp(q, -q, np.full(5, 0.5))
    np.testing.assert_allclose(same, q, atol=1e-7)
    np.testing.assert_allclose(opposite, q, atol=1e-7)


@pytest.mark.parametrize("seed", range(20))
def test_every_source_sample_comes_back_bit_for_bit_the_last_one_too(seed):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.5, 2.0, size=7))
    from mocap2usd.motion.rotations import sign_continuous
    q = _unit(np.cumsum(0.3 * rng.normal(size=(7, 5, 4)), axis=0) + [0, 0, 0, 1])
    q = sign_continuous(q, axis=0).astype(np.float32)     # as takes are: left as they are
    v = rng.normal(size=(7, 5, 3)).astype(np.float32)
    for kind, values in (("quat", q), ("linear", v), ("held", v)):
        np.testing.assert_array_equal(resample(t, values, t, kind), values, err_msg=kind)
        beyond = resample(t, values, t[-1:] + 3.0, kind)          # clamped to the last one
        np.testing.assert_array_equal(beyond[0], values[-1], err_msg=kind)
