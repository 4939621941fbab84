"""edit's rules against plain reference implementations written out here, frame by frame:
the foot-contact rule and the loop search, on the bundled sample's own motion."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pxr import Usd

from mocap2usd.commands.edit import find_loop, mirror_pairs
from mocap2usd.motion.contacts import (_runs_touching, _speeds, contact_intervals,
                                       detect_contacts, foot_points)
from mocap2usd.usd.take import read_take
from usdeval import joint_world


@pytest.fixture
def figure(sample_take):
    stage = Usd.Stage.Open(str(sample_take))
    fig = read_take(stage)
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


@pytest.mark.parametrize("fps,want", [(40.0, [(6, 7), (101, 102)]),
                                      (24.0, [(6, 7), (51, 51), (101, 102)])])
def test_contacts_start_on_the_strict_rule_and_short_ones_are_dropped(figure, fps, want):
    """The left foot races along x on a floor 5 m up (its own ground: the edges of the
    ground window hold the ends' heights), except where it stands still for 4 frames near
    the start, 3 frames (one slow frame inside: dropped where a contact needs 2 frames, at
    40 fps, kept at 24) and 4 frames, and where it creeps at 1.1 times the speed limit
    (inside the wider rule that lets a contact last, but never on the strict one)."""
    from dataclasses import replace
    fig, _ = figure
    fig = replace(fig, fps=fps)
    _, side = mirror_pairs(fig.names)
    points = foot_points(fig, side)
    step = np.full(len(fig.times), 100.0)
    for first, n in ((5, 4), (50, 3), (100, 4)):
        step[first + 1:first + n] = 0.0                 # n frames at one place
    creep = 1.1 * 0.15 * fig.height * fig.meters_per_unit / fps / fig.meters_per_unit
    step[150:160] = creep
    x = np.cumsum(step)
    pos = np.zeros((len(x), len(fig.names), 3))
    pos[:, :, 0] = 1e6                                   # every other joint far away
    pos[:, points["left"], 0] = x[:, None]
    pos[:, points["left"], fig.up] = 500.0
    got, rule = detect_contacts(fig, points, pos)
    assert rule["window_frames"] == round(fps)
    assert contact_intervals(got["left"]) == want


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
            if shortest <= b - a <= longest and speed[a:b].sum() / (b - a) >= floor:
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


@pytest.mark.parametrize("fps,frames", [(90.0, 240), (240.0, 240), (120.0, 180), (4.0, 40),
                                        (24.0, 120)])
def test_the_loop_search_agrees_at_other_rates_and_lengths(figure, fps, frames):
    fig, _ = figure
    from dataclasses import replace
    at = replace(fig, fps=fps, times=fig.times[:frames], rotations=fig.rotations[:frames],
                 translations=fig.translations[:frames])
    a, b, d = find_loop(at)
    lift = at.translations[:, at.root, at.up] / at.height
    ra, rb, rd = _reference_loop(at.rotations, lift, fps)
    assert (a, b) == (ra, rb)
    assert d == pytest.approx(rd, rel=1e-9)


@pytest.mark.parametrize("still", [slice(0, 150), slice(90, 240)], ids=["first", "last"])
def test_the_loop_search_skips_windows_that_do_not_move(figure, still):
    """150 frames hold one pose: windows there match perfectly but do not move, so the
    window found lies in the moving part (as the reference finds)."""
    fig, _ = figure
    from dataclasses import replace
    rot, trans = fig.rotations.copy(), fig.translations.copy()
    rot[still], trans[still] = rot[still.start], trans[still.start]
    a, b, d = find_loop(replace(fig, rotations=rot, translations=trans))
    lift = trans[:, fig.root, fig.up] / fig.height
    assert (a, b) == _reference_loop(rot, lift, fig.fps)[:2]
    # a window that moves: two still frames would match to rounding (about 1e-7)
    assert d > 1e-4


# --- small pieces, values worked out by hand ---------------------------------------------

def test_rotation_vectors_take_the_short_way_and_stay_exact_near_zero():
    import warnings
    from mocap2usd.commands.edit import _rotation_vectors
    q = np.array([[0, 0, -0.6, -0.8],            # the long way round: flipped first
                  [0, 0, 1.0, 0.0],              # a half turn with w = 0: kept as it is
                  [1e-13, 0, 0, 1.0],            # below 1e-12: twice the vector part
                  [0, 0, 0, 1.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")             # no 0/0 warnings for the identity
        v = _rotation_vectors(q)
    assert v[0] == pytest.approx([0, 0, 2 * math.atan2(0.6, 0.8)], abs=1e-15)
    assert v[1] == pytest.approx([0, 0, math.pi], abs=1e-15)
    assert v[2].tolist() == [2e-13, 0, 0]
    assert v[3].tolist() == [0, 0, 0]


def test_velocities_are_forward_differences_with_the_last_repeated():
    from mocap2usd.commands.edit import _velocities
    from mocap2usd.motion.rotations import axis_quat
    rot = np.stack([axis_quat("z", np.array([0.0, 0.1, 0.3]))], axis=1)      # (3, 1, 4)
    w = _velocities(rot, 10.0)
    assert w.shape == (3, 1, 3)
    assert w[:, 0, 2] == pytest.approx([1.0, 2.0, 2.0], abs=1e-12)
    two = _velocities(rot[:2], 10.0)
    assert two[:, 0, 2] == pytest.approx([1.0, 1.0], abs=1e-12)
    one = _velocities(rot[:1], 10.0)
    assert one.shape == (1, 1, 3) and not one.any()


def test_speeds_of_two_frames_are_their_difference():
    p = np.zeros((2, 1, 3))
    p[1, 0] = [3.0, 4.0, 0.0]
    assert _speeds(p, 1).tolist() == [[5.0], [5.0]]


def test_a_name_with_its_side_token_twice_swaps_the_first_one_only():
    partner, side = mirror_pairs(["a_L_x_L", "a_R_x_L", "a_R_x_R"])
    assert partner.tolist() == [1, 0, 2] and side == ["left", "right", ""]


def test_a_right_joint_listed_first_pairs_as_right():
    partner, side = mirror_pairs(["rfemur", "lfemur", "Right", "Left", "c"])
    assert partner.tolist() == [1, 0, 3, 2, 4]
    assert side == ["right", "left", "right", "left", ""]


def _tiny(names, parents):
    from mocap2usd.commands.edit import Figure
    n = len(names)
    return Figure(times=np.zeros(1), rotations=np.zeros((1, n, 4)),
                  translations=np.zeros((1, n, 3)), parents=np.array(parents), names=names,
                  paths=names, rest=np.tile(np.eye(4), (n, 1, 1)), up=1, fps=30.0,
                  meters_per_unit=1.0)


def test_a_foot_joint_is_it_and_every_joint_below_it_whatever_its_index():
    from mocap2usd.motion.contacts import _is_below
    fig = _tiny(["lfoot", "ltoe", "ltip", "rfoot", "rtoe"], [-1, 0, 1, -1, 3])
    points = foot_points(fig, [""] * 5, feet=("lfoot", "rfoot"))
    assert points == {"left": [0, 1, 2], "right": [3, 4]}
    assert _is_below(fig.parents, 2, 0) and not _is_below(fig.parents, 4, 0)
    # by name: a foot-named joint below another one is not the foot
    fig = _tiny(["lfoot", "lfoottip", "rfoot"], [-1, 0, -1])
    assert foot_points(fig, ["left", "left", "right"]) == {"left": [0, 1], "right": [2]}


def test_contacts_without_positions_are_read_from_the_figure(figure):
    fig, _ = figure
    _, side = mirror_pairs(fig.names)
    points = foot_points(fig, side)
    own, _ = detect_contacts(fig, points)
    given, _ = detect_contacts(fig, points, fig.world()[..., :3, 3])
    assert all(own[f].tolist() == given[f].tolist() for f in ("left", "right"))


def test_mirroring_a_block_of_frames_at_a_time_is_mirroring_all_at_once(figure):
    from mocap2usd.commands.edit import mirror_figure
    fig, _ = figure
    partner, _ = mirror_pairs(fig.names)
    whole = mirror_figure(fig, partner, 0, block=len(fig.times))
    for block in (1, 7, 64):
        blocks = mirror_figure(fig, partner, 0, block=block)
        assert np.array_equal(blocks.rotations, whole.rotations), block
        assert np.array_equal(blocks.translations, whole.translations), block


def test_mirroring_over_the_takes_own_arrays_is_mirroring_into_new_ones(figure):
    from dataclasses import replace
    from mocap2usd.commands.edit import mirror_figure
    fig, _ = figure
    partner, _ = mirror_pairs(fig.names)
    fresh = mirror_figure(fig, partner, 0, block=5)
    own = replace(fig, rotations=fig.rotations.copy(), translations=fig.translations.copy())
    over = mirror_figure(own, partner, 0, block=5, overwrite=True)
    assert over.rotations is own.rotations
    assert np.array_equal(over.rotations, fresh.rotations)
    assert np.array_equal(over.translations, fresh.translations)


def test_mirrored_world_transforms_are_the_partners_reflected(figure):
    """W'_j = S · W_m(j) · C_j, C_j = W0_m(j)ᵀ · S · W0_j: what the local formula must give."""
    from mocap2usd.commands.edit import mirror_figure
    fig, _ = figure
    partner, _ = mirror_pairs(fig.names)
    s = np.diag([-1.0, 1.0, 1.0])
    rest = fig.rest_world()[:, :3, :3]
    c = np.swapaxes(rest[partner], -1, -2) @ s @ rest
    world = fig.world()[:, partner]
    got = mirror_figure(fig, partner, 0).world()
    np.testing.assert_allclose(got[..., :3, :3], s @ world[..., :3, :3] @ c, rtol=0,
                               atol=1e-6)
    np.testing.assert_allclose(got[..., :3, 3], world[..., :3, 3] * np.diag(s), rtol=0,
                               atol=1e-6 * fig.height)


def test_velocities_at_some_frames_are_those_of_the_whole_take():
    from mocap2usd.commands.edit import _velocities, _velocities_at
    rng = np.random.default_rng(4)
    rot = rng.normal(size=(12, 3, 4))
    rot /= np.linalg.norm(rot, axis=-1, keepdims=True)
    frames = np.array([0, 5, 10, 11, 11, 3])
    np.testing.assert_array_equal(_velocities_at(rot, 30.0, frames),
                                  _velocities(rot, 30.0)[frames])
    assert _velocities_at(rot[:1], 30.0, np.array([0])).shape == (1, 3, 3)


def _heading_reference(fig, forward, smooth_seconds):
    """The root's heading per frame, unwrapped, then a Gaussian of σ = smooth × fps frames
    over ±ceil(3σ), the ends held: one frame at a time."""
    from mocap2usd.motion.rotations import quat_to_matrix
    up = fig.up
    side = np.cross(np.eye(3)[up], np.eye(3)[forward])
    rest_f = fig.rest[fig.root, :3, :3].T @ np.eye(3)[forward]
    raw = []
    for q in fig.rotations[:, fig.root]:
        f = quat_to_matrix(q) @ rest_f
        raw.append(math.atan2(f @ side, f @ np.eye(3)[forward]))
    h = np.unwrap(raw)
    sigma = smooth_seconds * fig.fps
    if sigma <= 0 or len(h) < 2:
        return h
    r = math.ceil(3 * sigma)
    weights = [math.exp(-0.5 * (i / sigma) ** 2) for i in range(-r, r + 1)]
    out = []
    for t in range(len(h)):
        acc = sum(w * h[min(max(t + i, 0), len(h) - 1)] for w, i in zip(weights, range(-r, r + 1)))
        out.append(acc / sum(weights))
    return np.array(out)


@pytest.mark.parametrize("smooth", [0.0, 0.005, 0.1, 0.5])
def test_the_heading_is_the_roots_forward_direction_smoothed(figure, smooth):
    from mocap2usd.commands.edit import heading
    fig, _ = figure
    assert heading(fig, 2, smooth) == pytest.approx(_heading_reference(fig, 2, smooth),
                                                    abs=1e-12)


def test_the_heading_of_two_frames_is_smoothed_too(figure):
    from dataclasses import replace
    from mocap2usd.commands.edit import heading
    fig, _ = figure
    two = replace(fig, times=fig.times[:2], rotations=fig.rotations[[0, 200]],
                  translations=fig.translations[:2])
    got = heading(two, 2, 0.05)
    assert got == pytest.approx(_heading_reference(two, 2, 0.05), abs=1e-12)
    assert got[0] != got[1] and abs(got[0] - got[1]) < abs(np.diff(heading(two, 2, 0))[0])


def _slerp(a, b, w):
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a @ b < 0:
        b = -b
    d = min(1.0, a @ b)
    theta = math.acos(d)
    if theta < 1e-12:
        return a
    return (math.sin((1 - w) * theta) * a + math.sin(w * theta) * b) / math.sin(theta)


def _loop_reference(fig, a, b, blend, cycles):
    """make_loop's documented cycle, one frame and one joint at a time."""
    period, r = b - a, fig.root
    rot = [fig.rotations[a + i].copy() for i in range(period + 1)]
    trans = [fig.translations[a + i].copy() for i in range(period + 1)]
    travel = fig.translations[b, r] - fig.translations[a, r]
    travel[fig.up] = 0
    pre = a - blend >= 0
    for k in range(blend + 1):
        u = k / blend
        w = u * u * (3 - 2 * u)
        t = period - blend + k
        for j in range(rot[t].shape[0]):
            if pre:
                target_q = fig.rotations[a - blend + k, j]
                target_p = fig.translations[a - blend + k, j] + (travel if j == r else 0)
            else:
                seam = _qmul(fig.rotations[a, j], fig.rotations[b, j] * [-1, -1, -1, 1])
                target_q = _qmul(seam, rot[t][j])
                shift = fig.translations[a, j] - fig.translations[b, j] + \
                    (travel if j == r else 0)
                target_p = trans[t][j] + shift
            rot[t][j] = _slerp(rot[t][j], target_q, w)
            trans[t][j] = trans[t][j] + w * (target_p - trans[t][j])
    rot[period] = fig.rotations[a].copy()
    trans[period] = fig.translations[a].copy()
    trans[period][r] = trans[period][r] + travel
    out_p, src = [], []
    for u in range(cycles * period):             # each pose once: frame b would be frame a
        c = u // period
        p = trans[u - c * period].copy()
        p[r] = p[r] + c * travel
        out_p.append(p)
        src.append(a + u - c * period)
    out_q = [rot[u - (u // period) * period] for u in range(len(src))]
    return np.array(out_q), np.array(out_p), src, "pre-roll" if pre else "seam difference"


@pytest.mark.parametrize("a,b,blend,cycles", [(19, 149, 8, 2), (8, 60, 8, 3), (0, 50, 6, 2),
                                              (3, 90, 10, 1), (30, 100, 0, 2)])
def test_a_loop_is_the_documented_cycle_frame_by_frame(figure, a, b, blend, cycles):
    from mocap2usd.commands.edit import make_loop
    fig, _ = figure
    looped, src, method = make_loop(fig, a, b, blend, cycles)
    if blend == 0:              # no blend: frames a..b-1 each cycle
        want_q = fig.rotations[[a + u % (b - a) for u in range(cycles * (b - a))]]
        assert method == "pre-roll"
    else:
        want_q, want_p, want_src, want_method = _loop_reference(fig, a, b, blend, cycles)
        assert method == want_method
        assert src.tolist() == want_src
        assert np.abs(looped.translations - want_p).max() < 1e-9
    # quaternions up to sign (the loop's are made sign-continuous), slerped in float32
    dots = np.abs(np.sum(looped.rotations * want_q, axis=-1))
    assert np.abs(dots - 1).max() < 1e-5
    assert looped.times.tolist() == [float(fig.times[a] + u)
                                     for u in range(cycles * (b - a))]


def _across(degrees, half=0.5):
    """Two root joints, lhand and rhand, ``half`` either side of the origin along a line
    ``degrees`` from x in the x-y plane."""
    fig = _tiny(["lhand", "rhand"], [-1, -1])
    a = math.radians(degrees)
    fig.rest[0, :3, 3] = half * np.array([math.cos(a), math.sin(a), 0])
    fig.rest[1, :3, 3] = -fig.rest[0, :3, 3]
    return fig


def test_the_lateral_axis_is_the_nearest_axis_within_30_degrees():
    from mocap2usd.commands.edit import lateral_axis
    from mocap2usd.errors import ConversionError
    for degrees, axis in ((0, 0), (29.5, 0), (90, 1), (-60.5, 1)):
        fig = _across(degrees)
        partner, side = mirror_pairs(fig.names)
        assert lateral_axis(fig, partner, side) == axis, degrees
    for degrees in (30.5, 45, 59.5):
        fig = _across(degrees)
        partner, side = mirror_pairs(fig.names)
        with pytest.raises(ConversionError, match="do not lie across one axis"):
            lateral_axis(fig, partner, side)
    # the offsets summed to exactly one unit: still just a direction
    fig = _across(0, half=0.5)
    assert np.linalg.norm(fig.rest[0, :3, 3] - fig.rest[1, :3, 3]) == 1.0
    assert lateral_axis(fig, *mirror_pairs(fig.names)) == 0
    fig = _across(0, half=0.0)                  # no offset at all
    with pytest.raises(ConversionError, match="do not lie across one axis"):
        lateral_axis(fig, *mirror_pairs(fig.names))


def test_at_one_frame_a_second_the_ground_window_is_one_frame_either_side(figure):
    """A foot rising 2 cm a frame at 1 fps: each frame is 2 cm above its ground one frame
    back (under the 2.26 cm limit) and slow (0.02 m/s), so it touches all along."""
    from dataclasses import replace
    fig, _ = figure
    fig = replace(fig, fps=1.0, times=fig.times[:10], rotations=fig.rotations[:10],
                  translations=fig.translations[:10])
    _, side = mirror_pairs(fig.names)
    points = foot_points(fig, side)
    pos = np.full((10, len(fig.names), 3), 1e6)
    pos[:, points["left"], 0] = 0.0
    pos[:, points["left"], fig.up] = 2.0 * np.arange(10)[:, None]
    got, rule = detect_contacts(fig, points, pos)
    assert (rule["window_frames"], rule["min_frames"]) == (1, 1)
    assert contact_intervals(got["left"]) == [(0, 9)]
