"""Time maps for retiming: output time -> source time, through (src, dst) knots.

A :class:`TimeMap` holds knots ``(dst_i, src_i)``, both strictly increasing, and evaluates
``src = w(dst)`` between them, either piecewise linearly (``curve="linear"``: velocity jumps
at knots) or with a monotone C1 cubic (``curve="smooth"``: Fritsch–Carlson / PCHIP, so the
motion never reverses and has no speed jump). Both hit every knot exactly. Pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import UsageError
from .options import CURVES

__all__ = ["TimeMap", "build_time_map", "CURVES"]



def _pchip_slopes(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Knot derivatives of the Fritsch–Carlson monotone cubic through (x, y)."""
    h = np.diff(x)
    delta = np.diff(y) / h
    n = len(x)
    d = np.zeros(n)
    if n == 2:
        d[:] = delta[0]
        return d
    w1 = 2 * h[1:] + h[:-1]
    w2 = h[1:] + 2 * h[:-1]
    same = (np.sign(delta[:-1]) == np.sign(delta[1:])) & (delta[:-1] != 0) & (delta[1:] != 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        hm = (w1 + w2) / (w1 / delta[:-1] + w2 / delta[1:])
    d[1:-1] = np.where(same, hm, 0.0)

    def edge(h0, h1, d0, d1):
        e = ((2 * h0 + h1) * d0 - h0 * d1) / (h0 + h1)
        if np.sign(e) != np.sign(d0):
            return 0.0
        if np.sign(d0) != np.sign(d1) and abs(e) > abs(3 * d0):
            return 3 * d0
        return e

    d[0] = edge(h[0], h[1], delta[0], delta[1])
    d[-1] = edge(h[-1], h[-2], delta[-1], delta[-2])
    return d


@dataclass
class TimeMap:
    """``src = w(dst)`` through knots; ``dst``/``src`` are (K,) strictly increasing arrays."""

    dst: np.ndarray
    src: np.ndarray
    curve: str = "linear"

    def __post_init__(self):
        self.dst = np.asarray(self.dst, dtype=np.float64)
        self.src = np.asarray(self.src, dtype=np.float64)
        if self.curve not in CURVES:
            raise UsageError(f"<<curve>> must be one of {', '.join(CURVES)}, not {self.curve!r}")
        if len(self.dst) < 2:
            raise UsageError("a time map needs at least two knots")
        if np.any(np.diff(self.dst) <= 0) or np.any(np.diff(self.src) <= 0):
            raise UsageError("time map knots must increase strictly in both source and "
                             "output time")
        self._slopes = _pchip_slopes(self.dst, self.src) if self.curve == "smooth" else None

    @property
    def start(self) -> float:
        return float(self.dst[0])

    @property
    def end(self) -> float:
        return float(self.dst[-1])

    @property
    def is_uniform(self) -> bool:
        """True if every segment has the same slope (a pure speed/offset)."""
        slopes = np.diff(self.src) / np.diff(self.dst)
        return bool(np.allclose(slopes, slopes[0], rtol=1e-12, atol=0))

    def __call__(self, t) -> np.ndarray:
        """Source times for output times ``t`` (clamped to the knot range)."""
        t = np.clip(np.asarray(t, dtype=np.float64), self.dst[0], self.dst[-1])
        if self.curve == "linear":
            return np.interp(t, self.dst, self.src)
        k = np.clip(np.searchsorted(self.dst, t, side="right") - 1, 0, len(self.dst) - 2)
        x0, x1 = self.dst[k], self.dst[k + 1]
        y0, y1 = self.src[k], self.src[k + 1]
        h = x1 - x0
        s = (t - x0) / h
        d0, d1 = self._slopes[k] * h, self._slopes[k + 1] * h
        s2, s3 = s * s, s * s * s
        out = (2 * s3 - 3 * s2 + 1) * y0 + (s3 - 2 * s2 + s) * d0 + \
              (-2 * s3 + 3 * s2) * y1 + (s3 - s2) * d1
        # exact at the knots, whatever rounding the cubic does
        at = np.searchsorted(self.dst, t)
        at = np.minimum(at, len(self.dst) - 1)
        return np.where(self.dst[at] == t, self.src[at], out)


def build_time_map(first: float, last: float, keys=(), *, speed: float | None = None,
                   offset: float | None = None, trim=None, keep_ends: bool = True,
                   curve: str = "linear") -> TimeMap:
    """The time map for a take whose samples span [first, last] (source time codes).

    Applied in order: ``trim`` (A, B) restricts the source; ``keys`` [(src, dst), ...] are
    hard constraints (with ``keep_ends`` the trimmed first/last frames stay where they are,
    so the clip keeps its length; without, the map continues at speed 1 beyond the outer
    keys); ``speed`` F plays F times as fast from the first output frame; ``offset`` N
    shifts the output.
    """
    lo, hi = float(first), float(last)
    if trim is not None:
        a, b = (float(v) for v in trim)
        if not a < b:
            raise UsageError(f"<<range>> {a:g}:{b:g}: the start must be before the end")
        if a < lo or b > hi:
            raise UsageError(f"<<range>> {a:g}:{b:g} is outside the take ({lo:g}-{hi:g})")
        lo, hi = a, b
    keys = [(float(s), float(d)) for s, d in keys]
    for s, d in keys:
        if not lo <= s <= hi:
            raise UsageError(f"<<keys>> {s:g}:{d:g}: source frame {s:g} is outside the take "
                             f"({lo:g}-{hi:g})")
    for (s0, d0), (s1, d1) in zip(keys, keys[1:]):
        if not (s1 > s0 and d1 > d0):
            raise UsageError(f"<<keys>> {s1:g}:{d1:g} after {s0:g}:{d0:g}: keys must increase "
                             f"strictly in both source and output frame")
    if not keys:
        knots = [(lo, lo), (hi, hi)]
    elif keep_ends:
        knots = list(keys)
        if knots[0][0] > lo:
            knots.insert(0, (lo, lo))
        if knots[-1][0] < hi:
            knots.append((hi, hi))
        for (_, d0), (s1, d1) in zip(knots, knots[1:]):
            if not d1 > d0:
                raise UsageError(f"<<keys>> {s1:g}:{d1:g} with the ends kept: output frames "
                                 f"must increase (first frame {lo:g} and last frame {hi:g} "
                                 f"stay pinned; use <<keep_ends=False>> to let them move)")
    else:
        knots = list(keys)
        s0, d0 = knots[0]
        if s0 > lo:
            knots.insert(0, (lo, d0 - (s0 - lo)))
        s1, d1 = knots[-1]
        if s1 < hi:
            knots.append((hi, d1 + (hi - s1)))
    src = np.array([k[0] for k in knots])
    dst = np.array([k[1] for k in knots])
    if speed is not None:
        if not (np.isfinite(speed) and speed > 0):
            raise UsageError(f"<<speed>> must be a positive number, not {speed!r}")
        dst = dst[0] + (dst - dst[0]) / speed
    if offset is not None:
        if not np.isfinite(offset):
            raise UsageError(f"<<offset>> must be a finite number, not {offset!r}")
        dst = dst + offset
    return TimeMap(dst=dst, src=src, curve=curve)
