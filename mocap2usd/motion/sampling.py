"""Resampling time samples: quaternions slerped the way USD interpolates them, the rest
linearly, exactly equal to the samples at coincident times. Pure numpy, batch-first.

Quaternions are (x, y, z, w) (:mod:`mocap2usd.conventions`).
"""

from __future__ import annotations

import numpy as np

from .rotations import sign_continuous_block

__all__ = ["slerp", "resample", "rate_positions", "resample_joint_arrays", "LINEAR_BLEND"]


def _bracket(times: np.ndarray, s: np.ndarray):
    """Indices i and weights u so that s lies between times[i] and times[i+1]."""
    if len(times) == 1:
        return np.zeros(len(s), dtype=np.int64), np.zeros(len(s))
    i = np.clip(np.searchsorted(times, s, side="right") - 1, 0, len(times) - 2)
    u = np.clip((s - times[i]) / (times[i + 1] - times[i]), 0.0, 1.0)
    return i, u


#: Below this 1 - cos(angle), USD blends two quaternion samples linearly (GfSlerp).
LINEAR_BLEND = 1e-5


def slerp(q0: np.ndarray, q1: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Spherical interpolation of (N, ..., 4) quaternions the short way; ``u`` is (N,).

    It reproduces USD's own interpolation of quaternion samples (GfSlerp on GfQuatf): the
    cosine, angle and weights in single precision, a linear blend when the samples are
    within ``LINEAR_BLEND``, no renormalisation; a bake then equals ``attr.Get(t)`` on the
    source to float precision. Returns float32.
    """
    single = np.float32
    q0 = q0.astype(single, copy=False)
    q1 = q1.astype(single, copy=False)
    # float32, summed as GfQuatf does: the imaginary dot (x, y, z), then the real product
    p = q0 * q1
    cos = ((p[..., 0] + p[..., 1]) + p[..., 2]) + p[..., 3]
    sign = np.where(cos < 0, single(-1), single(1))
    cos = np.abs(cos)
    theta = np.arccos(np.minimum(cos, single(1)))
    sin = np.sin(theta)
    u = u.reshape((-1,) + (1,) * (cos.ndim - 1))
    theta64 = theta.astype(np.float64)
    curved = (1.0 - cos.astype(np.float64)) > LINEAR_BLEND
    with np.errstate(invalid="ignore", divide="ignore"):
        w0 = np.where(curved, np.sin((1.0 - u) * theta64) / sin, 1.0 - u).astype(single)
        w1 = (np.where(curved, np.sin(u * theta64) / sin, u) * sign).astype(single)
    return w0[..., None] * q0 + w1[..., None] * q1


#: How :func:`resample` interpolates.
KINDS = ("quat", "linear", "held")

#: Output samples resampled per block: the temporaries of a long take stay bounded.
BLOCK = 8192


def resample(times: np.ndarray, values: np.ndarray, s: np.ndarray, kind: str) -> np.ndarray:
    """Values at source times ``s``: ``kind`` is "quat" (slerp), "linear" or "held".

    Computed a block of output samples at a time (the result is the same as all at once)."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {', '.join(KINDS)}, not {kind!r}")
    i, u = _bracket(times, s)
    if len(times) == 1:
        return np.repeat(values[:1], len(s), axis=0)
    if kind == "held":
        return np.where((u < 1.0).reshape((-1,) + (1,) * (values.ndim - 1)), values[i],
                        values[i + 1])
    out, carry = None, None
    for lo in range(0, len(s), BLOCK):
        hi = min(lo + BLOCK, len(s))
        part, carry = _resample_block(values, i[lo:hi], u[lo:hi], kind, carry)
        if out is None:
            out = np.empty((len(s),) + part.shape[1:], dtype=part.dtype)
        out[lo:hi] = part
    return out if out is not None else values[:0].copy()


def _resample_block(values, i, u, kind, carry):
    a, b = values[i], values[i + 1]
    out = slerp(a, b, u) if kind == "quat" else a + (b - a) * u.reshape(
        (-1,) + (1,) * (values.ndim - 1))
    # on a source sample (u is 1 at the last one): the sample itself, bit for bit
    on_a, on_b = u == 0.0, u == 1.0
    out[on_a] = a[on_a]
    out[on_b] = b[on_b]
    if kind != "quat":
        return out, None
    # a source whose samples flip sign would flip the output too; a sign-continuous
    # source is left exactly as it is (sign flips are exact in any precision)
    flipped, carry = sign_continuous_block(out, carry)
    return flipped.astype(out.dtype), carry


def rate_positions(frames: int, fps: float, rate: float) -> np.ndarray:
    """(N,) capture-frame positions (0-based, fractional) of the output frames of a take of
    ``frames`` frames at ``fps`` resampled to ``rate`` frames per second.

    Output frame i is the instant i / rate seconds after the first capture frame, so
    position i · fps / rate. N = ceil((frames − 1) · rate / fps) + 1: the first instant is
    kept exactly, and when the last capture instant falls between two output frames the
    take runs on to the next one, which holds the last capture pose (the duration rounds up
    by less than one output frame, and the last pose is always there).
    """
    span = (frames - 1) * rate / fps
    n = int(np.ceil(span - 1e-9)) + 1
    pos = np.arange(n, dtype=np.float64) * (fps / rate)
    return np.minimum(pos, frames - 1)


def resample_joint_arrays(arrays, positions: np.ndarray):
    """A :class:`~mocap2usd.motion.kinematics.JointArrays` at fractional frame ``positions`` (N,)
    (0-based): rotations slerped the short way, translations and bounds linearly; exactly
    the frame's values where a position is whole. Rest and bind are unchanged."""
    from dataclasses import replace
    frames = np.arange(len(arrays.rotations), dtype=np.float64)
    rotations = resample(frames, arrays.rotations, positions, "quat").astype(np.float32)
    translations = resample(frames, arrays.translations, positions, "linear")
    bounds = resample(frames, arrays.bounds, positions, "linear")
    return replace(arrays, rotations=np.ascontiguousarray(rotations),
                   translations=np.ascontiguousarray(translations, dtype=np.float32),
                   bounds=bounds)
