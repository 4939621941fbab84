"""Foot contacts: which frames each foot touches the ground in, from joint positions alone.

Shared by ``edit --contacts`` (which writes them) and ``retarget`` (which calibrates the
character's feet on the source's stance). Positions are (F, J, 3) skeleton-space arrays of a
:class:`~mocap2usd.usd.take.Figure`, in its units; heights along its up axis.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..errors import UsageError

if TYPE_CHECKING:                      # the figure type only; no import of USD here
    from ..usd.take import Figure

__all__ = ["CONTACT_RULE", "foot_points", "detect_contacts", "flat_frames", "contact_intervals"]

#: Contact thresholds as fractions of the figure's height (height, and speed per second);
#: the half-baseline speeds are measured over, the factor both grow by while a contact
#: lasts, the half-width of the window a point's ground is found in and the shortest
#: contact kept (seconds).
CONTACT_RULE = {"height": 0.015, "speed": 0.15, "speed_seconds": 0.03, "hold": 1.25,
                "window_seconds": 1.0, "min_seconds": 0.05}


def foot_points(fig: Figure, side, feet=None) -> dict:
    """{"left": [joint indices], "right": [...]}: each foot's contact points, the foot
    joint and every joint below it (ankle, ball, toe tip). ``feet`` (left, right) names the
    two foot joints; by default the topmost joint on each side whose name has ``foot`` or
    ``ankle`` in it."""
    children = {j: [] for j in range(len(fig.parents))}
    for j, p in enumerate(fig.parents):
        if p >= 0:
            children[int(p)].append(j)

    def below(j):
        out = [j]
        for c in children[j]:
            out += below(c)
        return out

    found = {}
    for n, want in enumerate(("left", "right")):
        if feet is not None:
            name = feet[n]
            hits = [j for j, nm in enumerate(fig.names) if nm == name]
            if not hits:
                raise UsageError(f"<<feet>>: {name!r} is not a joint of the take")
        else:
            hits = [j for j, nm in enumerate(fig.names)
                    if side[j] == want and ("foot" in nm.lower() or "ankle" in nm.lower())]
            hits = [j for j in hits if not any(_is_below(fig.parents, j, h)
                                               for h in hits if h != j)]
            if len(hits) != 1:
                raise UsageError(f"cannot tell the {want} foot joint by name (found "
                                 f"{[fig.names[j] for j in hits] or 'none'}); name both with "
                                 f"<<feet>>")
        found[want] = below(hits[0])
    return found


def _is_below(parents, j, ancestor) -> bool:
    p = parents[j]
    while p >= 0:
        if p == ancestor:
            return True
        p = parents[p]
    return False


def flat_frames(fig: Figure, points: dict, positions=None) -> dict:
    """{foot: (F,) bool} the frames where *every* point of the foot is down (within the
    contact rule's height of its ground, and slower than its speed): the foot lies flat,
    heel and toe both on the floor, not rolling onto either."""
    lift, speed, rule = _lift_and_speed(fig, points, positions)
    every = sorted({j for js in points.values() for j in js})
    down = (lift < rule["height_m"]) & (speed < rule["speed_m_per_s"])
    return {foot: down[:, [every.index(j) for j in js]].all(axis=1)
            for foot, js in points.items()}


def _lift_and_speed(fig, points, pos):
    """(lift (F, P), speed (F, P), rule): each point's height over its ground (the lowest
    it gets within ``window_seconds`` either side) and its speed, in metres and metres per
    second, for the points of ``points`` in sorted order."""
    mpu = fig.meters_per_unit
    height_m = fig.height * mpu
    every = sorted({j for js in points.values() for j in js})
    # the feet's points alone (a long take's every joint is not needed)
    at = fig.positions(joints=every) if pos is None else pos[:, every]      # (F, P, 3)
    h = at[..., fig.up] * mpu                                    # (F, P) metres
    r = max(1, int(round(CONTACT_RULE["window_seconds"] * fig.fps)))
    padded = np.pad(h, ((r, r), (0, 0)), mode="edge")
    ground = np.lib.stride_tricks.sliding_window_view(padded, 2 * r + 1, axis=0).min(axis=-1)
    speed = _speeds(at, max(1, int(round(CONTACT_RULE["speed_seconds"] * fig.fps)))
                    ) * fig.fps * mpu
    rule = {"height_m": CONTACT_RULE["height"] * height_m,
            "speed_m_per_s": CONTACT_RULE["speed"] * height_m,
            "window_frames": r,
            "min_frames": max(1, int(round(CONTACT_RULE["min_seconds"] * fig.fps)))}
    return h - ground, speed, rule


def detect_contacts(fig: Figure, points: dict, positions=None) -> tuple:
    """({"left": (F,) bool, "right": ...}, rule): a foot's contact starts at a frame where
    one of its points is within ``CONTACT_RULE["height"]`` × figure height of that point's
    ground and moves slower than ``speed`` × height per second (over ±``speed_seconds``), and
    lasts while one is within ``hold`` times both; contacts shorter than ``min_seconds``
    are dropped.

    A point's ground is the lowest it gets within ``window_seconds`` either side: captured
    floors slope and drift by centimetres over a take, and markers put the two feet's
    toes at different heights, so one level for the whole take would not do; a window
    longer than a stride always holds the point's own last or next step."""
    every = sorted({j for js in points.values() for j in js})
    lift, speed, rule = _lift_and_speed(fig, points, positions)
    down = (lift < rule["height_m"]) & (speed < rule["speed_m_per_s"])
    k = CONTACT_RULE["hold"]
    held = (lift < k * rule["height_m"]) & (speed < k * rule["speed_m_per_s"])
    out = {}
    for foot, js in points.items():
        cols = [every.index(j) for j in js]
        on = _runs_touching(held[:, cols].any(axis=1), down[:, cols].any(axis=1))
        for s, e in contact_intervals(on):
            if e - s + 1 < rule["min_frames"]:
                on[s:e + 1] = False
        out[foot] = on
    return out, rule


def _speeds(p: np.ndarray, k: int) -> np.ndarray:
    """(F, P) speeds in units per frame of points (F, P, 3): |p(t+k) − p(t−k)| / 2k, the
    ends clamped (a wider baseline than neighbouring frames, which captured noise makes
    jitter)."""
    if len(p) < 2:
        return np.zeros(p.shape[:-1])
    i = np.arange(len(p))
    a, b = np.maximum(i - k, 0), np.minimum(i + k, len(p) - 1)
    return np.linalg.norm(p[b] - p[a], axis=-1) / (b - a)[:, None]


def _runs_touching(wide: np.ndarray, strict: np.ndarray) -> np.ndarray:
    """(F,) bool: the runs of ``wide`` that hold at least one ``strict`` frame (hysteresis:
    a contact starts on the strict rule and lasts while the wider one holds)."""
    starts = np.diff(np.concatenate([[False], wide]).astype(np.int8)) == 1
    run = np.cumsum(starts) * wide                     # 1-based run number, 0 outside
    hit = np.bincount(run, weights=strict & wide, minlength=run.max() + 1) > 0
    hit[0] = False
    return hit[run]


def contact_intervals(on: np.ndarray) -> list:
    """[(first, last)] index ranges where ``on`` (F,) bool is True."""
    on = np.asarray(on, dtype=bool)
    edges = np.diff(np.concatenate([[0], on.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1).tolist(),
                    (np.flatnonzero(edges == -1) - 1).tolist()))


