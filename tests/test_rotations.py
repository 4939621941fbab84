"""Rotation helpers: quaternion layouts, composition orders, conversions, sign continuity."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from mocap2usd.motion.kinematics import _axis_compose_cf
from mocap2usd.motion.rotations import (axis_matrix, axis_quat, euler_matrix, matrix_to_quat,
                                 quat_multiply, quat_rotate, quat_to_matrix, sign_continuous)

RNG = np.random.default_rng(5)


def test_axis_quat_is_xyzw_and_matches_the_matrix():
    q = axis_quat("z", np.pi / 2)
    np.testing.assert_allclose(q, [0, 0, np.sqrt(0.5), np.sqrt(0.5)])
    np.testing.assert_allclose(quat_to_matrix(q) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(axis_matrix("z", np.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-15)


ORDERS = ["x", "zx", "yxz"] + ["".join(p) for p in itertools.permutations("xyz")]


@pytest.mark.parametrize("order", ORDERS)
def test_axis_composition_applies_the_first_letter_first(order):
    angles = RNG.uniform(-3, 3, size=(len(order), 50))
    q = _axis_compose_cf(order, np.sin(angles / 2), np.cos(angles / 2)).T
    expected = euler_matrix(angles.T, order.upper())
    np.testing.assert_allclose(quat_to_matrix(q), expected, atol=1e-12)
    chain = axis_quat(order[0], angles[0])
    for ax, a in zip(order[1:], angles[1:]):
        chain = quat_multiply(axis_quat(ax, a), chain)
    np.testing.assert_allclose(q, chain, atol=1e-12)


def test_matrix_to_quat_round_trips_every_branch():
    q = RNG.normal(size=(2000, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    back = matrix_to_quat(quat_to_matrix(q))
    # equal up to sign, and every Shepperd branch was exercised
    d = np.minimum(np.abs(back - q).max(axis=1), np.abs(back + q).max(axis=1))
    assert d.max() < 1e-12
    m = quat_to_matrix(q)
    tr = np.trace(m, axis1=1, axis2=2)
    diag = np.stack([m[:, 0, 0], m[:, 1, 1], m[:, 2, 2], tr], axis=1)
    assert set(np.argmax(diag, axis=1)) == {0, 1, 2, 3}


def test_sign_continuity_never_leaves_a_negative_dot():
    q = RNG.normal(size=(300, 7, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    out = sign_continuous(q, axis=0)
    assert (np.sum(out[1:] * out[:-1], axis=-1) >= 0).all()
    np.testing.assert_allclose(np.abs(out), np.abs(q))
    np.testing.assert_array_equal(out[0], q[0])


def test_quat_rotate_matches_the_rotation_matrix():
    q = RNG.normal(size=(40, 3, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    v = RNG.normal(size=(40, 3, 3))
    expected = np.einsum("...ij,...j->...i", quat_to_matrix(q), v)
    np.testing.assert_allclose(quat_rotate(q, v), expected, atol=1e-12)
    # a quarter turn about z takes x to y (column vectors)
    np.testing.assert_allclose(quat_rotate(axis_quat("z", np.pi / 2), [1, 0, 0]), [0, 1, 0],
                               atol=1e-15)


def test_sign_continuity_on_one_two_and_many_samples_along_any_axis():
    q = RNG.normal(size=(3, 5, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    one = sign_continuous(q[:1], axis=0)
    np.testing.assert_array_equal(one, q[:1])
    assert one is not q and one.dtype == np.float64
    flip = np.stack([q[0], -q[0]])                 # two samples, the second flipped
    np.testing.assert_array_equal(sign_continuous(flip, axis=0), [q[0], q[0]])
    # time along axis 1: the same answer as along axis 0, transposed
    along1 = sign_continuous(np.swapaxes(q, 0, 1), axis=1)
    np.testing.assert_array_equal(np.swapaxes(along1, 0, 1), sign_continuous(q, axis=0))
    # a zero dot (orthogonal samples) is not a flip
    a = np.array([[0.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(sign_continuous(a, axis=0), a)
    # the inputs are taken as float64 whatever they come as
    assert sign_continuous(q.astype(np.float32), axis=0).dtype == np.float64


def test_axis_rotations_take_whole_numbers_of_radians():
    np.testing.assert_allclose(axis_matrix("x", 1), axis_matrix("x", 1.0), atol=0)
    np.testing.assert_allclose(axis_quat("y", 2), axis_quat("y", 2.0), atol=0)
    assert axis_matrix("z", np.array([1, 2])).shape == (2, 3, 3)


def test_rotations_compute_in_double_precision_whatever_they_are_given():
    rng = np.random.default_rng(11)
    q = rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    v = rng.normal(size=(20, 3))
    q32, v32 = q.astype(np.float32), v.astype(np.float32)
    got = quat_rotate(q32, v32)
    assert got.dtype == np.float64
    np.testing.assert_array_equal(got, quat_rotate(q32.astype(np.float64),
                                                   v32.astype(np.float64)))
    angle = np.float32(0.3)
    np.testing.assert_array_equal(axis_quat("x", angle), axis_quat("x", float(angle)))
    flipped = sign_continuous(q32)
    assert flipped.dtype == np.float64
    np.testing.assert_array_equal(flipped, sign_continuous(q32.astype(np.float64)))


def test_sign_continuity_runs_along_time_the_first_axis_by_default():
    q = np.array([[[0.0, 0, 0, 1]], [[0.0, 0, 0, -1]], [[0.0, 0, 0, 1]]])    # (T=3, J=1, 4)
    np.testing.assert_array_equal(sign_continuous(q)[:, 0, 3], [1, 1, 1])
    many = np.repeat(q, 3, axis=1)                                          # (3, 3, 4)
    np.testing.assert_array_equal(sign_continuous(many)[..., 3], np.ones((3, 3)))


def test_sign_continuity_in_blocks_works_for_any_shape_and_keeps_an_exact_right_angle():
    from mocap2usd.motion.rotations import sign_continuous_block
    rng = np.random.default_rng(12)
    q = rng.normal(size=(12, 2, 3, 4))
    whole = sign_continuous(q)
    a, carry = sign_continuous_block(q[:5])
    b, _ = sign_continuous_block(q[5:], carry)
    np.testing.assert_array_equal(np.concatenate([a, b]), whole)
    flat = rng.normal(size=(6, 4))                                  # one joint: (T, 4)
    a, carry = sign_continuous_block(flat[:2])
    b, _ = sign_continuous_block(flat[2:], carry)
    np.testing.assert_array_equal(np.concatenate([a, b]), sign_continuous(flat))
    # a dot of exactly 0 is not a flip, across a block boundary as within one
    square = np.array([[0.0, 0, 0, 1], [1.0, 0, 0, 0], [0.0, 0, 0, -1]])
    a, carry = sign_continuous_block(square[:1])
    b, _ = sign_continuous_block(square[1:], carry)
    np.testing.assert_array_equal(np.concatenate([a, b]), sign_continuous(square))
    np.testing.assert_array_equal(sign_continuous(square), square)


def test_every_rotation_function_returns_doubles_from_singles_and_leaves_its_input_alone():
    from mocap2usd.motion.rotations import normalize, quat_conjugate
    rng = np.random.default_rng(13)
    q = rng.normal(size=(10, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    q32 = q.astype(np.float32)
    angles32 = rng.normal(size=(10, 3)).astype(np.float32)
    for fn, args in ((quat_multiply, (q32, q32[::-1])), (quat_to_matrix, (q32,)),
                     (normalize, (q32 * 3,)), (quat_conjugate, (q32,)),
                     (matrix_to_quat, (quat_to_matrix(q).astype(np.float32),)),
                     (lambda a: euler_matrix(a, "ZXY"), (angles32,))):
        got = fn(*args)
        want = fn(*(a.astype(np.float64) for a in args))
        assert got.dtype == np.float64
        np.testing.assert_array_equal(got, want)
    before = q.copy()
    conj = quat_conjugate(q)
    np.testing.assert_array_equal(q, before)                  # a new array, not in place
    np.testing.assert_array_equal(conj, q * [-1, -1, -1, 1])
    np.testing.assert_array_equal(quat_conjugate([0, 0, 1, 0]), [0, 0, -1, 0])   # integers


def test_matrix_to_quat_keeps_double_precision_on_any_rotation():
    """Shepperd's method divides by the largest of four pivots; a worse pivot still gives
    the rotation, but loses digits (a wrong choice measured 3e-12 here, the right 2e-15)."""
    rng = np.random.default_rng(0)
    q = rng.normal(size=(200_000, 4))
    half_turns = rng.normal(size=(100_000, 4))
    half_turns[:, 3] = 0.0                                      # 180 degrees: w = 0
    half_turns[:50_000, 0] = 1e-9 * rng.normal(size=50_000)    # and a tiny component
    q = np.concatenate([q, half_turns])
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    m = quat_to_matrix(q)
    assert np.abs(quat_to_matrix(matrix_to_quat(m)) - m).max() < 2e-14


def test_sign_decisions_are_made_on_the_values_as_written():
    from mocap2usd.motion.rotations import axis_matrix, sign_continuous_block, written_dots
    # pairs whose dot is positive in doubles but negative once rounded to float32 (a turn
    # of about 180 degrees between two samples): the second must flip, or the take written
    # as quatf fails its own validator
    rng = np.random.default_rng(30)
    a = rng.normal(size=(200000, 4))
    b = rng.normal(size=(200000, 4))
    b -= (np.sum(a * b, axis=1) / np.sum(a * a, axis=1))[:, None] * a     # dot ~ 0
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    d64 = np.sum(a * b, axis=1)
    a32, b32 = a.astype(np.float32), b.astype(np.float32)
    d32 = (a32[:, 0] * b32[:, 0] + a32[:, 1] * b32[:, 1] + a32[:, 2] * b32[:, 2]
           + a32[:, 3] * b32[:, 3])
    k = int(np.flatnonzero((d64 > 0) & (d32 < 0))[0])
    q = np.stack([a[k], b[k]])
    np.testing.assert_array_equal(sign_continuous(q), q * [[1], [-1]])
    np.testing.assert_array_equal(sign_continuous_block(q)[0], q * [[1], [-1]])
    assert written_dots(sign_continuous(q)[1], q[0]) > 0
    # and a written dot of exactly 0 keeps the sign (the validator asks only for >= 0)
    z = int(np.flatnonzero((d32 == 0) & (d64 < 0))[0])
    q = np.stack([a[z], b[z]])
    np.testing.assert_array_equal(sign_continuous(q), q)
    angle = np.float32(0.3)
    np.testing.assert_array_equal(axis_matrix("y", angle), axis_matrix("y", float(angle)))


def test_quat_multiply_works_over_any_batch_shape():
    from mocap2usd.motion.rotations import quat_multiply
    rng = np.random.default_rng(5)
    a = rng.normal(size=(2, 3, 4))
    b = rng.normal(size=(2, 3, 4))
    got = quat_multiply(a, b)
    assert got.shape == (2, 3, 4)
    for i in range(2):
        for j in range(3):
            np.testing.assert_array_equal(got[i, j], quat_multiply(a[i, j], b[i, j]))
    np.testing.assert_array_equal(quat_multiply(a[:, :1], b)[:, 2], quat_multiply(a[:, 0],
                                                                                 b[:, 2]))
