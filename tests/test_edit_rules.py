"""edit's rules against plain reference implementations written out here, frame by frame:
the foot-contact rule and the loop search, on the bundled sample's own motion."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pxr import Usd

from conftest import SAMPLE_AMC, SAMPLE_ASF
from mocap2usd.edit import (contact_intervals, detect_contacts, find_loop, foot_points,
                            mirror_pairs, read_figure, _runs_touching, _speeds)
from usdeval import joint_world


@pytest.fixture
def figure(sample_take):
    stage = Usd.Stage.Open(str(sample_take))
    fig, _ = read_figure(stage)
    return fig, stage


def _reference_contacts(pos, points, height_m, mpu, fps, up):
    """The documented contact rule, one frame and one point at a time."""
    F = len(pos)
    r = max(1, round(1.0 * fps))
    k = max(1, round(0.03 * fps))
    min_frames = max(1, round(0.05 * fps))
    h_lim, s_lim = 0.015 * height_m, 0.15 * height_m
    out = {}
    for foot, joints in points.items():
        down, held = [False] * F, [False] * F
        for j in joints:
            h = [pos[t][j][up] * mpu for t in range(F)]
            for t in range(F):
                ground = min(h[max(0, t - r):t + r + 1])
                a, b = max(0, t - k), min(F - 1, t + k)
                speed = float(np.linalg.norm(pos[b][j] - pos[a][j])) / (b - a) * fps * mpu
                lift = h[t] - ground
                down[t] |= lift < h_lim and speed < s_lim
                held[t] |= lift < 1.25 * h_lim and speed < 1.25 * s_lim
        on = [False] * F
        t = 0
        while t < F:                      # each run of held frames, kept if one is down
            if not held[t]:
                t += 1
                continue
            e = t
            while e + 1 < F and held[e + 1]:
                e += 1
            if any(down[t:e + 1]) and e - t + 1 >= min_frames:
                on[t:e + 1] = [True] * (e - t + 1)
            t = e + 1
        out[foot] = on
    return out


def test_contacts_follow_the_documented_rule_frame_by_frame(figure):
    fig, stage = figure
    pos = joint_world(stage, fig.times)[:, :, 3, :3].astype(np.float64)
    partner, side = mirror_pairs(fig.names)
    points = foot_points(fig, side)
    assert [fig.names[j] for j in points["left"]] == ["lfoot", "ltoes", "ltoes_end"]
    got, rule = detect_contacts(fig, points, pos)
    height_m = fig.height * fig.meters_per_unit
    assert rule == {"height_m": 0.015 * height_m, "speed_m_per_s": 0.15 * height_m,
                    "window_frames": 120, "min_frames": 6}
    want = _reference_contacts(pos, points, height_m, fig.meters_per_unit, fig.fps, fig.up)
    for foot in ("left", "right"):
        assert got[foot].dtype == bool
        assert got[foot].tolist() == want[foot], foot
        assert 10 < sum(want[foot]) < 200


def test_short_contacts_are_dropped_and_long_ones_kept(figure):
    """At 40 fps a contact must last 2 frames and speeds are taken over ±1 frame. The left
    foot stays on the ground racing along x, except where it stands still for 3 frames
    (one slow frame inside: dropped) and for 4 (two: kept)."""
    from dataclasses import replace
    fig, _ = figure
    fig = replace(fig, fps=40.0)
    _, side = mirror_pairs(fig.names)
    points = foot_points(fig, side)
    x = 100.0 * np.arange(len(fig.times))
    for first, n in ((50, 3), (100, 4)):
        x[first:first + n] = x[first]
        x[first + n:] -= x[first + n] - x[first] - 100.0
    pos = np.zeros((len(x), len(fig.names), 3))
    pos[:, :, 0] = 1e6                                   # every other joint far away
    pos[:, points["left"], 0] = x[:, None]
    got, rule = detect_contacts(fig, points, pos)
    assert (rule["min_frames"], rule["window_frames"]) == (2, 40)
    assert contact_intervals(got["left"]) == [(101, 102)]


def test_runs_count_only_where_a_strict_frame_lies_inside_them():
    wide = np.array([1, 1, 0, 1, 1, 1, 0, 1, 1], dtype=bool)
    strict = np.array([0, 0, 1, 0, 1, 0, 0, 0, 0], dtype=bool)     # frame 2 lies outside
    assert _runs_touching(wide, strict).tolist() == [0, 0, 0, 1, 1, 1, 0, 0, 0]
    assert _runs_touching(wide, wide).tolist() == wide.tolist()
    assert not _runs_touching(np.zeros(4, bool), np.ones(4, bool)).any()


def test_intervals_are_first_and_last_frames_of_each_run():
    assert contact_intervals([True, True, False, True]) == [(0, 1), (3, 3)]
    assert contact_intervals([False, True, True, True]) == [(1, 3)]
    assert contact_intervals(np.zeros(3, bool)) == []
    assert contact_intervals(np.ones(3, bool)) == [(0, 2)]


def test_speeds_are_centred_differences_clamped_at_the_ends():
    p = np.zeros((5, 1, 3))
    p[:, 0, 0] = [0.0, 1.0, 4.0, 9.0, 16.0]
    assert _speeds(p, 1)[:, 0].tolist() == [1.0, 2.0, 4.0, 6.0, 7.0]
    assert _speeds(p, 2)[:, 0].tolist() == [2.0, 9 / 3, 4.0, 15 / 3, 6.0]
    assert _speeds(p[:1], 1).tolist() == [[0.0]]


# --- the loop search -------------------------------------------------------------------------

def _rotvec(q):
    q = -q if q[3] < 0 else q
    s = np.linalg.norm(q[:3])
    return q[:3] / s * 2 * math.atan2(s, q[3]) if s > 1e-12 else 2 * q[:3]


def _qmul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])


def _reference_loop(rot, lift, fps):
    """The documented search, window by window: coarse at about 30 fps over 0.5-4 s
    windows that move (mean speed at least a quarter of the median), then every frame
    pair within one coarse step of the best."""
    F, J = rot.shape[:2]
    conj = rot * [-1, -1, -1, 1]
    vel = np.zeros((F, J, 3))
    for t in range(F - 1):
        for j in range(J):
            vel[t, j] = _rotvec(_qmul(rot[t + 1, j], conj[t, j])) * fps
    vel[F - 1] = vel[F - 2]
    speed = np.linalg.norm(vel, axis=-1).mean(axis=1)
    floor = max(0.25 * float(np.median(speed)), 1e-3)

    def dist(a, b):
        theta = 2 * np.arccos(np.clip(np.abs(np.sum(rot[a] * rot[b], axis=-1)), 0, 1))
        dv = 0.1 * np.linalg.norm(vel[a] - vel[b], axis=-1)
        return float(np.mean(theta ** 2 + dv ** 2) + (lift[a] - lift[b]) ** 2)

    step = max(1, round(fps / 30))
    shortest, longest = max(2, math.ceil(0.5 * fps)), min(F - 1, int(4 * fps))
    best = (math.inf, 0, 0)
    for lag in range(math.ceil(shortest / step), longest // step + 1):
        for a in range(0, F, step):
            b = a + lag * step
            if b >= F:
                break
            if speed[a:b].sum() / (b - a) < floor:
                continue
            d = dist(a, b)
            if d < best[0]:
                best = (d, a, b)
    _, a0, b0 = best
    best = (math.inf, 0, 0)
    for db in range(-step + 1, step):
        for da in range(-step + 1, step):
            a, b = min(max(a0 + da, 0), F - 1), min(max(b0 + db, 0), F - 1)
            if shortest <= b - a <= longest:
                d = dist(a, b)
                if d < best[0]:
                    best = (d, a, b)
    return best[1], best[2], best[0]


@pytest.mark.parametrize("frames", [240, 200, 131])
def test_the_loop_search_finds_the_window_the_documented_search_finds(figure, frames):
    fig, _ = figure
    from dataclasses import replace
    fig = replace(fig, times=fig.times[:frames], rotations=fig.rotations[:frames],
                  translations=fig.translations[:frames])
    a, b, d = find_loop(fig)
    lift = fig.translations[:, fig.root, fig.up] / fig.height
    ra, rb, rd = _reference_loop(fig.rotations, lift, fig.fps)
    assert (a, b) == (ra, rb)
    assert d == pytest.approx(rd, rel=1e-9)


def test_a_loop_search_at_another_rate_steps_by_its_own_frames(figure):
    """At 30 fps the coarse step is one frame; at 60 it is two."""
    fig, _ = figure
    from dataclasses import replace
    for fps in (30.0, 60.0):
        at = replace(fig, fps=fps)
        a, b, d = find_loop(at)
        lift = at.translations[:, at.root, at.up] / at.height
        assert (a, b) == _reference_loop(at.rotations, lift, fps)[:2]
