"""Vectorised rotation helpers (numpy, batch-first: leading axes are the batch).

Conventions (:mod:`mocap2usd.conventions`): column vectors (``v' = R @ v``); angles in
radians; quaternions **(x, y, z, w)**, scalar last, like ``scipy.spatial.transform`` and
the memory layout of ``Vt.QuatfArray.FromNumpy`` (``Gf.Quatf`` and usda text put w first).
"""

from __future__ import annotations

import numpy as np

__all__ = ["least_rotation", "axis_matrix", "euler_matrix", "axis_quat", "quat_multiply", "quat_conjugate",
           "quat_rotate", "quat_to_matrix", "matrix_to_quat", "normalize", "sign_continuous",
           "sign_continuous_block", "written_dots", "euler_from_matrices", "euler_angles",
           "to_axes", "quat_slerp", "quat_power"]

AXIS_INDEX = {"x": 0, "y": 1, "z": 2}


def axis_matrix(axis: str, angle) -> np.ndarray:
    """Rotation by ``angle`` (shape S) about ``axis`` ('x', 'y' or 'z'): shape S + (3, 3)."""
    angle = np.asarray(angle, dtype=np.float64)
    i = AXIS_INDEX[axis.lower()]
    j, k = (i + 1) % 3, (i + 2) % 3
    c, s = np.cos(angle), np.sin(angle)
    m = np.zeros(angle.shape + (3, 3))
    m[..., i, i] = 1.0
    m[..., j, j] = c
    m[..., k, k] = c
    m[..., k, j] = s
    m[..., j, k] = -s
    return m


def euler_matrix(angles, order: str) -> np.ndarray:
    """Fixed-axis rotations applied in the order of ``order`` (e.g. "XYZ": X first).

    ``angles`` (radians) has shape S + (len(order),); the result S + (3, 3) is
    ``R_last ... R_first``, made as the product of the turns' quaternions (elementwise over
    S, each factor about one axis: :func:`axis_compose_cf`; no matrix products).
    """
    angles = np.asarray(angles, dtype=np.float64)
    if not order:
        return np.broadcast_to(np.eye(3), angles.shape[:-1] + (3, 3)).copy()
    half = 0.5 * np.moveaxis(angles, -1, 0)
    q = axis_compose_cf(order.lower(), np.sin(half), np.cos(half))          # (4,) + S
    return quat_to_matrix(np.moveaxis(q, 0, -1))


def axis_compose_cf(axes: str, sin_half, cos_half) -> np.ndarray:
    """Component-first quaternion of rotations about ``axes`` applied in order (fixed axes):
    ``R_last ⋯ R_first``, from the sines and cosines of the half angles, shaped (n, F).

    Cheaper than general products: each factor has one imaginary component.
    """
    out = np.zeros((4,) + np.shape(sin_half[0]))
    i = AXIS_INDEX[axes[0]]
    out[i] = sin_half[0]
    out[3] = cos_half[0]
    for k in range(1, len(axes)):
        # (s e_a, c) * (v, w) = (c v + s w e_a + s e_a x v, c w - s v_a)
        a = AXIS_INDEX[axes[k]]
        s, c = sin_half[k], cos_half[k]
        b, d = (a + 1) % 3, (a + 2) % 3           # e_a x e_b = e_d, e_a x e_d = -e_b
        va, vb, vd, w = out[a].copy(), out[b].copy(), out[d].copy(), out[3].copy()
        out[a] = c * va + s * w
        out[b] = c * vb - s * vd
        out[d] = c * vd + s * vb
        out[3] = c * w - s * va
    return out




def axis_quat(axis: str, angle) -> np.ndarray:
    """Quaternion (x, y, z, w) of a rotation by ``angle`` (shape S) about an axis: S + (4,)."""
    angle = np.asarray(angle, dtype=np.float64)
    q = np.zeros(angle.shape + (4,))
    q[..., AXIS_INDEX[axis.lower()]] = np.sin(0.5 * angle)
    q[..., 3] = np.cos(0.5 * angle)
    return q


def quat_multiply(a, b) -> np.ndarray:
    """Hamilton product ``a * b`` (apply b, then a), broadcasting over leading axes."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ], axis=-1)


def quat_rotate(q, v) -> np.ndarray:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4), broadcasting."""
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    u, w = q[..., :3], q[..., 3:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_conjugate(q) -> np.ndarray:
    q = np.array(q, dtype=np.float64, copy=True)
    q[..., :3] *= -1.0
    return q


def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrices S + (3, 3) of (unit) quaternions S + (4,)."""
    q = np.asarray(q, dtype=np.float64)
    x, y, z, w = np.moveaxis(q, -1, 0)
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - z * w)
    m[..., 0, 2] = 2 * (x * z + y * w)
    m[..., 1, 0] = 2 * (x * y + z * w)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - x * w)
    m[..., 2, 0] = 2 * (x * z - y * w)
    m[..., 2, 1] = 2 * (y * z + x * w)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def matrix_to_quat(m) -> np.ndarray:
    """Unit quaternions S + (4,) of rotation matrices S + (3, 3) (Shepperd's method)."""
    m = np.asarray(m, dtype=np.float64)
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    diag = np.stack([m[..., 0, 0], m[..., 1, 1], m[..., 2, 2], tr], axis=-1)
    best = np.argmax(diag, axis=-1)
    q = np.empty(m.shape[:-2] + (4,))
    # case w largest
    cases = [
        (m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1],
         1 + tr),
        (1 + 2 * m[..., 0, 0] - tr, m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0],
         m[..., 2, 1] - m[..., 1, 2]),
        (m[..., 0, 1] + m[..., 1, 0], 1 + 2 * m[..., 1, 1] - tr, m[..., 1, 2] + m[..., 2, 1],
         m[..., 0, 2] - m[..., 2, 0]),
        (m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1], 1 + 2 * m[..., 2, 2] - tr,
         m[..., 1, 0] - m[..., 0, 1]),
    ]
    for case, which in ((cases[0], 3), (cases[1], 0), (cases[2], 1), (cases[3], 2)):
        sel = best == which
        if np.any(sel):
            q[sel] = np.stack([c[sel] for c in case], axis=-1)
    return normalize(q)


def normalize(q) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_slerp(a, b, w) -> np.ndarray:
    """(T, 4) float64 spherical interpolation of (T, 4) quaternions (x, y, z, w) from ``a``
    to ``b`` the short way, by ``w`` (T,), renormalised (a linear blend below 1e-9 of sine).
    :func:`mocap2usd.motion.sampling.slerp` is USD's own float32 one, for baking samples."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    dot = np.sum(a * b, axis=-1)
    b = np.where(dot[:, None] < 0, -b, b)
    theta = np.arccos(np.clip(np.abs(dot), -1.0, 1.0))
    sin = np.sin(theta)
    near = sin < 1e-9
    safe = np.where(near, 1.0, sin)
    k0 = np.where(near, 1 - w, np.sin((1 - w) * theta) / safe)
    k1 = np.where(near, w, np.sin(w * theta) / safe)
    q = k0[:, None] * a + k1[:, None] * b
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_power(q, w) -> np.ndarray:
    """(T, 4) the turn of ``q`` (T, 4) scaled by ``w`` (T,): the slerp from no turn."""
    return quat_slerp(np.broadcast_to([0.0, 0.0, 0.0, 1.0], np.shape(q)), q, w)


def sign_continuous(q, axis: int = 0) -> np.ndarray:
    """Flip signs along ``axis`` (time) so consecutive quaternions never have a negative dot.

    ``q`` has shape (..., 4); the first sample keeps its sign (made w >= 0 is *not* forced,
    so a single frame is left as given).
    """
    q = np.moveaxis(np.asarray(q, dtype=np.float64), axis, 0)
    if q.shape[0] < 2:
        return np.moveaxis(q.copy(), 0, axis)
    return np.moveaxis(sign_continuous_block(q)[0], 0, axis)


def written_dots(a, b) -> np.ndarray:
    """Dot products over the last axis of quaternions ``a`` and ``b`` as they are written
    (``quatf``) and checked: both rounded to float32, summed x, y, z, w in float32, the
    very sums the validator makes. A flip decided on these leaves no written dot < 0."""
    a = np.asarray(a, dtype=np.float32)
    b = np.asarray(b, dtype=np.float32)
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2] + \
        a[..., 3] * b[..., 3]


def sign_continuous_block(q, carry=None) -> tuple:
    """:func:`sign_continuous` along axis 0 of one block (T, ..., 4) of a longer series, as
    float64, and the carry for the next block. ``carry`` is (the previous block's last
    sample as given, its sign), or None for the first block; block by block gives the
    same signs as the whole series at once. Each flip is decided on the values as written
    (:func:`written_dots`), so a turn of 180° between samples, whose dot rounds to the
    other side of 0 in float32, still passes the validator."""
    q = np.asarray(q, dtype=np.float64)
    sign = np.empty(q.shape[:-1])
    if carry is None:
        sign[0] = 1.0
    else:
        last, last_sign = carry
        sign[0] = last_sign * np.where(written_dots(q[0], last) < 0, -1.0, 1.0)
    if len(q) > 1:
        step = np.where(written_dots(q[1:], q[:-1]) < 0, -1.0, 1.0)
        sign[1:] = sign[:1] * np.cumprod(step, axis=0)
    return q * sign[..., None], (q[-1].copy(), sign[-1].copy())


def least_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., 3, 3) the least rotation taking unit vectors ``a`` onto ``b`` (..., 3); for
    opposite vectors, a half turn about an axis across ``a``; a zero vector gives NaN
    (callers check the motion is finite), without numpy's warnings."""
    with np.errstate(divide="ignore", invalid="ignore"):
        a = a / np.linalg.norm(a, axis=-1, keepdims=True)
        b = b / np.linalg.norm(b, axis=-1, keepdims=True)
        v = np.cross(a, b)
        c = np.sum(a * b, axis=-1)
        k = np.zeros(a.shape[:-1] + (3, 3))
        k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
        k = k - np.swapaxes(k, -1, -2)
        r = np.eye(3) + k + (k @ k) / (1 + c)[..., None, None]
    opposite = c < -1 + 1e-9
    if np.any(opposite):
        across = np.cross(a[opposite], np.eye(3)[np.argmin(np.abs(a[opposite]), axis=-1)])
        across /= np.linalg.norm(across, axis=-1, keepdims=True)
        r[opposite] = 2 * across[..., :, None] * across[..., None, :] - np.eye(3)
    return r


def euler_from_matrices(m: np.ndarray, order: str) -> np.ndarray:
    """(..., 3) angles in radians, in the letters' order, of rotation matrices (..., 3, 3)
    written ``R = R_a(θ0) · R_b(θ1) · R_c(θ2)`` for ``order = "abc"`` (BVH's convention).

    The middle angle is in [-90°, 90°]; at ±90° (gimbal lock) the first takes it all."""
    i, j, k = ("XYZ".index(c) for c in order)
    # R = Ra Rb Rc with (i, j, k) an even or odd permutation of (0, 1, 2)
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    sb = np.clip(sign * m[..., i, k], -1.0, 1.0)
    b = np.arcsin(sb)
    a = np.arctan2(-sign * m[..., j, k], m[..., k, k])
    c = np.arctan2(-sign * m[..., i, j], m[..., i, i])
    lock = np.abs(sb) > 1 - 1e-12
    if lock.any():          # θ0 and θ2 turn about the same axis: give all of it to θ0
        a = np.where(lock, np.arctan2(sign * m[..., k, j], m[..., j, j]), a)
        c = np.where(lock, 0.0, c)
    return np.stack([a, b, c], axis=-1)


def euler_angles(m: np.ndarray, order: str) -> np.ndarray:
    """(..., 3) degrees about the axes of ``order`` as they apply, first to last, of
    rotation matrices (..., 3, 3) (column vectors: "XYZ" is Rz·Ry·Rx, what
    :func:`euler_matrix` composes); the middle angle in [-90°, 90°]."""
    return np.degrees(euler_from_matrices(m, order[::-1]))[..., ::-1]


def to_axes(angles: np.ndarray, order: str) -> np.ndarray:
    """(..., 3) angles in ``order``'s application order put in their X, Y, Z slots (as
    FBX's Lcl Rotation holds them)."""
    out = np.empty_like(angles)
    for i, axis in enumerate(order):
        out[..., "XYZ".index(axis)] = angles[..., i]
    return out
