"""Time maps for retiming: output time -> source time, through (dst, src) knots.

A :class:`TimeMap` holds knots ``(dst_i, src_i)`` with ``dst`` strictly increasing and
``src`` free: where ``src`` increases the take plays forward, where two knots share a source
frame it holds that pose, where it decreases it plays backwards. It evaluates
``src = w(dst)`` either piecewise linearly (``curve="linear"``: velocity jumps at knots) or
with a C1 cubic that is monotone on each increasing, constant or decreasing span
(``curve="smooth"``: Fritsch–Carlson / PCHIP: no overshoot, no speed jump). Both hit every
knot exactly. Pure numpy.

How the options combine (:func:`build_time_map`): ``trim`` restricts the source first;
then either ``keys`` (with ``keep_ends``) or ``reverse``, or neither, give the knots;
``holds`` insert flat spans (later frames shift); ``speed`` scales output time from the
first output frame; ``offset`` shifts it. Keys fix the output frame of each pose, so they
are refused together with ``speed``, ``offset`` or ``reverse``, which would move them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import UsageError
from ..options import CURVES

__all__ = ["TimeMap", "build_time_map", "record_map", "composed_map", "CURVES"]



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
    """``src = w(dst)`` through knots; ``dst`` (K,) strictly increasing, ``src`` (K,) free."""

    dst: np.ndarray
    src: np.ndarray
    curve: str = "linear"
    #: output frames where the keys a map was built from landed (holds shift later keys)
    key_times: tuple = ()

    def __post_init__(self):
        self.dst = np.asarray(self.dst, dtype=np.float64)
        self.src = np.asarray(self.src, dtype=np.float64)
        if self.curve not in CURVES:
            raise UsageError(f"<<curve>> must be one of {', '.join(CURVES)}, not {self.curve!r}")
        if len(self.dst) < 2 or len(self.dst) != len(self.src):
            raise UsageError("a time map needs at least two knots")
        if np.any(np.diff(self.dst) <= 0):
            raise UsageError("time map knots must increase strictly in output time")
        self._slopes = _pchip_slopes(self.dst, self.src) if self.curve == "smooth" else None

    @property
    def start(self) -> float:
        return float(self.dst[0])

    @property
    def end(self) -> float:
        return float(self.dst[-1])

    @property
    def slopes(self) -> np.ndarray:
        """(K-1,) source frames per output frame on each segment."""
        return np.diff(self.src) / np.diff(self.dst)

    @property
    def is_uniform(self) -> bool:
        """True if every segment has the same slope (a pure speed/offset)."""
        slopes = self.slopes
        return bool(np.allclose(slopes, slopes[0], rtol=1e-12, atol=0))

    @property
    def is_identity(self) -> bool:
        """True if the map plays every source frame at its own time code."""
        return bool(np.allclose(self.src, self.dst, rtol=0, atol=1e-9))

    def spans(self) -> list:
        """[(dst0, dst1, kind), ...] per segment: "forward", "hold" or "reverse"."""
        out = []
        for k, s in enumerate(self.slopes):
            kind = "hold" if s == 0 else ("forward" if s > 0 else "reverse")
            out.append((float(self.dst[k]), float(self.dst[k + 1]), kind))
        return out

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
        # exact at the knots (and on holds), whatever rounding the cubic does
        at = np.searchsorted(self.dst, t)
        at = np.minimum(at, len(self.dst) - 1)
        out = np.where(self.dst[at] == t, self.src[at], out)
        return np.where(y0 == y1, y0, out)


def build_time_map(first: float, last: float, keys=(), *, speed: float | None = None,
                   offset: float | None = None, trim=None, keep_ends: bool = True,
                   curve: str = "linear", holds=(), reverse: bool = False) -> TimeMap:
    """The time map for a take whose samples span [first, last] (source time codes).

    ``trim`` (A, B) restricts the source. ``keys`` [(src, dst), ...] put the pose at source
    frame src on output frame dst: output frames strictly increasing, source frames free
    (equal: a hold, decreasing: that span backwards); with ``keep_ends`` the first and last
    frames stay where they are (the clip keeps its length), without, the map runs on at
    speed 1 beyond the outer keys. ``reverse`` plays the (trimmed) take backwards. ``holds``
    [(frame, count), ...] freeze the pose at source frame ``frame`` for ``count`` output
    frames, where the map first reaches it; later frames shift. ``speed`` F plays F times as
    fast from the first output frame; ``offset`` N shifts the output. Keys exclude speed,
    offset and reverse (see the module docstring).
    """
    lo, hi = float(first), float(last)
    if hi <= lo:
        raise UsageError(f"the take holds a single frame ({lo:g}); there is no motion to "
                         f"retime")
    if trim is not None:
        a, b = (float(v) for v in trim)
        if not a < b:
            raise UsageError(f"<<range>> {a:g}:{b:g}: the start must be before the end")
        if a < lo or b > hi:
            raise UsageError(f"<<range>> {a:g}:{b:g} is outside the take ({lo:g}-{hi:g})")
        lo, hi = a, b
    keys = [(float(s), float(d)) for s, d in keys]
    if keys:
        for other, given in (("speed", speed is not None), ("offset", offset is not None),
                             ("reverse", bool(reverse))):
            if given:
                raise UsageError(f"<<keys>> fix the output frame of each pose and <<{other}>> "
                                 f"would move them (a key would no longer be honoured): use "
                                 f"keys alone (a key per end if you need them), or "
                                 f"<<{other}>> alone, or two retimes, one over the other")
    elif not keep_ends:
        raise UsageError("<<keep_ends=False>> only changes how <<keys>> treat the ends; "
                         "there are no keys")
    for s, d in keys:
        if not lo <= s <= hi:
            raise UsageError(f"<<keys>> {s:g}:{d:g}: source frame {s:g} is outside the take "
                             f"({lo:g}-{hi:g})")
    for (s0, d0), (s1, d1) in zip(keys, keys[1:]):
        if not d1 > d0:
            raise UsageError(f"<<keys>> {s1:g}:{d1:g} after {s0:g}:{d0:g}: keys must increase "
                             f"strictly in output frame (equal source frames hold a pose, "
                             f"decreasing ones play backwards)")
    if not keys:
        knots = [(hi, lo), (lo, hi)] if reverse else [(lo, lo), (hi, hi)]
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
    key_dst = np.array([d for _, d in keys], dtype=np.float64)
    for frame, count in sorted(holds, key=lambda h: float(h[0])):
        src, dst, at = _insert_hold(src, dst, float(frame), float(count), lo, hi)
        key_dst[key_dst > at] += float(count)
    if speed is not None:
        if not (np.isfinite(speed) and 1e-6 <= speed <= 1e6):
            raise UsageError(f"<<speed>> must be a number from 1e-06 to 1e+06 (times as "
                             f"fast), not {speed!r}")
        dst = dst[0] + (dst - dst[0]) / speed
    if offset is not None:
        if not (np.isfinite(offset) and abs(offset) < 2 ** 52):
            raise UsageError(f"<<offset>> must be a finite number, not {offset!r}")
        dst = dst + offset
    tmap = TimeMap(dst=dst, src=src, curve=curve, key_times=tuple(key_dst.tolist()))
    if tmap.is_identity and not holds:
        raise UsageError("no timing change: give <<keys>>, <<speed>>, <<offset>>, <<range>>, "
                         "<<holds>>, <<reverse>> or <<rate>> (a retime that plays the take as "
                         "it is would only copy it)")
    return tmap


def _insert_hold(src, dst, frame, count, lo, hi):
    """Knots with a flat span of ``count`` output frames where the map first reaches source
    ``frame``; every later knot moves ``count`` frames later."""
    if not lo <= frame <= hi:
        raise UsageError(f"<<holds>> {frame:g}:{count:g}: source frame {frame:g} is outside "
                         f"the take ({lo:g}-{hi:g})")
    if not (np.isfinite(count) and count > 0 and float(count).is_integer()):
        raise UsageError(f"<<holds>> {frame:g}:{count:g}: the count must be a whole number "
                         f"of frames, at least 1")
    for k in range(len(src) - 1):
        a, b = src[k], src[k + 1]
        if min(a, b) <= frame <= max(a, b):
            at = dst[k] if a == b else dst[k] + (frame - a) / (b - a) * (dst[k + 1] - dst[k])
            break
    else:
        raise UsageError(f"<<holds>> {frame:g}:{count:g}: the retimed take never shows "
                         f"source frame {frame:g}")
    later = dst > at
    src = np.concatenate([src[~later], [frame, frame], src[later]])
    dst = np.concatenate([dst[~later], [at, at + count], dst[later] + count])
    # a knot already at ``at`` with the same source frame would repeat: keep one
    keep = np.ones(len(dst), dtype=bool)
    keep[1:] = (np.diff(dst) != 0)
    return src[keep], dst[keep], at


def record_map(record: dict) -> TimeMap:
    """The TimeMap a retime record describes (its knots and curve)."""
    knots = np.array([tuple(k) for k in record["knots"]], dtype=np.float64)
    return TimeMap(dst=knots[:, 0], src=knots[:, 1], curve=record.get("curve", "linear"))


def composed_map(record: dict, per_frame: int = 4):
    """(t, s): output time codes of the outermost retime and the source time codes they
    show in the original take, through every stacked retime (``record["previous"]``).
    ``t`` holds every knot of the outer map and ``per_frame`` points per frame between."""
    outer = record_map(record)
    t = np.unique(np.concatenate([
        outer.dst, np.linspace(outer.start, outer.end,
                               int((outer.end - outer.start) * per_frame) + 1)]))
    s = outer(t)
    inner = record.get("previous")
    while inner:
        s = _edit_map(inner, s) if inner.get("operation") == "edit" else record_map(inner)(s)
        inner = inner.get("previous")
    return t, s


def composed_knots(record: dict, per_frame: int = 4) -> list:
    """[(output time code, source time code in the original take, depth)] at every knot of
    every stacked retime: the outer layer's own knots (depth 0) and, for each retime below
    it (depth 1, 2, ...), the output times at which the composed map reaches one of that
    layer's knots (found on the curve of :func:`composed_map`), sorted by output time."""
    t, s = composed_map(record, per_frame)
    outer = record_map(record)
    rows = [(float(d), float(np.interp(d, t, s)), 0) for d in outer.dst]
    cur = outer(t)                                  # t in the next layer's output time
    inner, depth = record.get("previous"), 1
    while inner:
        if inner.get("operation") == "edit":
            cur = _edit_map(inner, cur)
        elif "knots" in inner:
            m = record_map(inner)
            for k in m.dst:
                d = cur - k
                hit = np.flatnonzero(d == 0)
                cross = np.flatnonzero((d[:-1] * d[1:] < 0))
                at = list(t[hit]) + [t[i] + (t[i + 1] - t[i]) * d[i] / (d[i] - d[i + 1])
                                     for i in cross]
                rows += [(float(x), float(np.interp(x, t, s)), depth) for x in at
                         if not any(abs(x - r[0]) < 1e-9 for r in rows)]
            cur = m(cur)
        inner, depth = inner.get("previous"), depth + 1
    rows.sort(key=lambda r: (r[0], r[2]))
    return rows


def _edit_map(record: dict, s: np.ndarray) -> np.ndarray:
    """Source frames of an edit layer's output frames ``s``: the same frames, except that a
    loop plays its window A..B over and over from A."""
    loop = record.get("loop")
    if not loop:
        return s
    a, period = float(loop["start"]), float(loop["frames"])
    u = np.asarray(s, dtype=np.float64) - a
    cycle = np.clip(np.floor(u / period), 0, int(loop.get("cycles", 1)) - 1)
    return a + u - cycle * period
