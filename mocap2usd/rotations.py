"""Vectorised rotation helpers (numpy, batch-first).

The ``_cf`` functions take component-first arrays, shaped (4, ...) or (3, ...), so that each
component is contiguous over frames: several times faster on long takes.

Conventions: column vectors (``v' = R @ v``); angles in radians; quaternions stored
**(x, y, z, w)**, scalar last, like ``scipy.spatial.transform`` and the memory layout of
``Vt.QuatfArray.FromNumpy`` (``Gf.Quatf`` and usda text put w first).
"""

from __future__ import annotations

import numpy as np

_AXIS = {"x": 0, "y": 1, "z": 2}


def axis_matrix(axis: str, angle) -> np.ndarray:
    """Rotation by ``angle`` (shape S) about ``axis`` ('x', 'y' or 'z'): shape S + (3, 3)."""
    angle = np.asarray(angle, dtype=np.float64)
    i = _AXIS[axis.lower()]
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

    ``angles`` has shape S + (len(order),); the result S + (3, 3) is ``R_last ... R_first``.
    """
    angles = np.asarray(angles, dtype=np.float64)
    m = np.broadcast_to(np.eye(3), angles.shape[:-1] + (3, 3)).copy()
    for n, ax in enumerate(order):
        m = axis_matrix(ax, angles[..., n]) @ m
    return m


def axis_quat(axis: str, angle) -> np.ndarray:
    """Quaternion (x, y, z, w) of a rotation by ``angle`` (shape S) about an axis: S + (4,)."""
    angle = np.asarray(angle, dtype=np.float64)
    q = np.zeros(angle.shape + (4,))
    q[..., _AXIS[axis.lower()]] = np.sin(0.5 * angle)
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


def quat_multiply_cf(a, b):
    """Hamilton product of component-first quaternions: a, b shaped (4, ...)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    out = np.empty((4,) + np.broadcast_shapes(np.shape(ax), np.shape(bx)))
    out[0] = aw * bx + ax * bw + ay * bz - az * by
    out[1] = aw * by - ax * bz + ay * bw + az * bx
    out[2] = aw * bz + ax * by - ay * bx + az * bw
    out[3] = aw * bw - ax * bx - ay * by - az * bz
    return out


def axis_compose_cf(axes: str, sin_half, cos_half) -> np.ndarray:
    """Component-first quaternion of rotations about ``axes`` applied in order (fixed axes):
    ``R_last ⋯ R_first``, from the sines and cosines of the half angles, shaped (n, F).

    Cheaper than general products: each factor has one imaginary component.
    """
    out = np.zeros((4,) + np.shape(sin_half[0]))
    i = _AXIS[axes[0]]
    out[i] = sin_half[0]
    out[3] = cos_half[0]
    for k in range(1, len(axes)):
        # (s e_a, c) * (v, w) = (c v + s w e_a + s e_a x v, c w - s v_a)
        a = _AXIS[axes[k]]
        s, c = sin_half[k], cos_half[k]
        b, d = (a + 1) % 3, (a + 2) % 3           # e_a x e_b = e_d, e_a x e_d = -e_b
        va, vb, vd, w = out[a].copy(), out[b].copy(), out[d].copy(), out[3].copy()
        out[a] = c * va + s * w
        out[b] = c * vb - s * vd
        out[d] = c * vd + s * vb
        out[3] = c * w - s * va
    return out


def quat_rotate_cf(q, v):
    """Rotate component-first vectors v (3, ...) by quaternions q (4, ...)."""
    x, y, z, w = q
    vx, vy, vz = v
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    out = np.empty((3,) + np.broadcast_shapes(np.shape(x), np.shape(vx)))
    out[0] = vx + w * tx + (y * tz - z * ty)
    out[1] = vy + w * ty + (z * tx - x * tz)
    out[2] = vz + w * tz + (x * ty - y * tx)
    return out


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


def sign_continuous_cf(q) -> np.ndarray:
    """:func:`sign_continuous` for component-first quaternions (..., 4, F), time last."""
    q = np.asarray(q)
    if q.shape[-1] < 2:
        return q.copy()
    dots = np.einsum("...ct,...ct->...t", q[..., 1:], q[..., :-1])
    sign = np.ones(q.shape[:-2] + (q.shape[-1],), dtype=q.dtype)
    sign[..., 1:] = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=-1)
    return q * sign[..., None, :]


def sign_continuous(q, axis: int = 0) -> np.ndarray:
    """Flip signs along ``axis`` (time) so consecutive quaternions never have a negative dot.

    ``q`` has shape (..., 4); the first sample keeps its sign (made w >= 0 is *not* forced,
    so a single frame is left as given).
    """
    q = np.moveaxis(np.asarray(q, dtype=np.float64), axis, 0)
    if q.shape[0] < 2:
        return np.moveaxis(q.copy(), 0, axis)
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    step = np.where(dots < 0, -1.0, 1.0)
    sign = np.concatenate([np.ones((1,) + step.shape[1:]), np.cumprod(step, axis=0)], axis=0)
    return np.moveaxis(q * sign[..., None], 0, axis)
