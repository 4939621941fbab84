"""The foot plant's pieces (motion.plant) on hand-made legs: the floor's lift, the
levelling of a foot, and an IK that may start anywhere without a pop."""

from __future__ import annotations

import numpy as np
import pytest

from mocap2usd.motion.plant import (PLANT_REACH, TOUCH_FLOAT_M, above_ground, ease_lift,
                                    float_cap, knee_reach, knee_way, level_foot, plant_goals,
                                    plant_spans, subtree, two_bone_ik)
from mocap2usd.motion.rotations import quat_to_matrix

#: hip 0 at height 1, knee 1, ankle 2, toe 3 (ahead of the ankle, at its height)
PARENTS = [-1, 0, 1, 2]


def _leg(frames=3, ankle_height=0.1, bend=0.2):
    """(B, 4, 4, 4) world transforms of a leg along -Z (Z up), the knee forward by
    ``bend``, the toe 0.15 ahead of the ankle."""
    world = np.broadcast_to(np.eye(4), (frames, 4, 4, 4)).copy()
    world[:, 0, :3, 3] = (0.0, 0.0, 1.0)
    world[:, 1, :3, 3] = (bend, 0.0, 0.5 + 0.5 * ankle_height)
    world[:, 2, :3, 3] = (0.0, 0.0, ankle_height)
    world[:, 3, :3, 3] = (0.15, 0.0, ankle_height)
    return world


def test_the_floor_lifts_a_sinking_foot_by_as_much_and_leaves_a_clear_one():
    world = _leg()
    world[1, 2:, 2, 3] -= 0.13              # frame 1: ankle and toe 3 cm under the floor
    goal, weight, rise, loose = above_ground(world, [0, 1, 2], [2, 3], None, None, 2)
    np.testing.assert_allclose(rise, [0.0, 0.03, 0.0], atol=1e-12)
    assert list(weight) == [0.0, 1.0, 0.0] and list(loose) == [False, True, False]
    np.testing.assert_allclose(goal[1], [0.0, 0.0, 0.0], atol=1e-12)   # ankle onto the floor
    # a mesh point of the toe 2 cm below it counts too, above its own floor
    points = [(3, np.array([[0.0, 0.0, -0.02]]), 0.0)]
    _, _, rise, _ = above_ground(_leg(), [0, 1, 2], [2, 3], None, None, 2, points=points)
    assert np.allclose(rise, 0.0)               # 0.1 - 0.02 is still clear
    points = [(3, np.array([[0.0, 0.0, -0.12]]), 0.0)]
    _, _, rise, _ = above_ground(_leg(), [0, 1, 2], [2, 3], None, None, 2, points=points)
    np.testing.assert_allclose(rise, 0.02, atol=1e-12)
    # within the slack nothing moves
    _, weight, rise, _ = above_ground(world, [0, 1, 2], [2, 3], None, None, 2, slack=0.05)
    assert not rise.any() and not weight.any()


def test_a_lift_from_the_ankles_own_place_moves_nothing_even_with_a_straight_leg():
    world = _leg(bend=1e-3, ankle_height=0.0)        # the leg all but at full length
    before = world.copy()
    subtrees = {j: subtree(PARENTS, j) for j in range(4)}
    ankle = world[:, 2, :3, 3].copy()
    two_bone_ik(world, [0, 1, 2], ankle, np.ones(3), subtrees, loose=np.ones(3, bool))
    np.testing.assert_allclose(world, before, atol=1e-12)
    two_bone_ik(world, [0, 1, 2], ankle, np.ones(3), subtrees)     # planted: a hair short
    assert np.abs(world[:, 2, 2, 3] - before[:, 2, 2, 3]).max() > 1e-6


def test_a_levelled_foot_is_its_rest_turned_about_the_up_axis_by_the_weight():
    world = _leg(frames=2)
    c, s = np.cos(0.3), np.sin(0.3)
    pitch = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])                 # toes down
    yaw = np.array([[np.cos(0.5), -np.sin(0.5), 0], [np.sin(0.5), np.cos(0.5), 0],
                    [0, 0, 1]])
    for j in (2, 3):
        world[:, j, :3, :3] = yaw @ pitch
    world[:, 3, :3, 3] = world[:, 2, :3, 3] + (yaw @ pitch @ [0.15, 0, 0])
    level_foot(world, 2, [2, 3], np.eye(3), np.array([1.0, 0.5]), 2)
    np.testing.assert_allclose(world[0, 2, :3, :3], yaw, atol=1e-12)     # flat, heading kept
    np.testing.assert_allclose(world[0, 3, :3, 3], world[0, 2, :3, 3] + yaw @ [0.15, 0, 0],
                               atol=1e-12)
    half = quat_to_matrix(np.array([0.0, np.sin(-0.075), 0.0, np.cos(-0.075)]))  # -0.15 rad
    np.testing.assert_allclose(world[1, 2, :3, :3] @ np.linalg.inv(yaw @ pitch),
                               yaw @ half @ yaw.T, atol=1e-9)             # half way


def test_a_legs_reach_keeps_the_sources_least_knee_bend():
    # a knee bent 90°: thigh 3 and shin 4 reach 5; straight, PLANT_REACH of 7
    assert knee_reach(3.0, 4.0, np.pi / 2) == 5.0
    assert knee_reach(3.0, 4.0, 0.0) == PLANT_REACH * 7.0
    world = _leg(bend=0.05, ankle_height=0.0)
    subtrees = {j: subtree(PARENTS, j) for j in range(4)}
    hip, knee = world[0, 0, :3, 3], world[0, 1, :3, 3]
    l1 = l2 = float(np.linalg.norm(knee - hip))
    reach = knee_reach(l1, l2, np.radians(30.0))
    two_bone_ik(world, [0, 1, 2], np.tile([0.0, 0.0, -1.0], (3, 1)), np.ones(3), subtrees,
                reach=reach)                           # a goal out of reach: bent 30°
    a, b = world[0, 1, :3, 3] - world[0, 0, :3, 3], world[0, 2, :3, 3] - world[0, 1, :3, 3]
    bend = np.degrees(np.arccos(a @ b / np.linalg.norm(a) / np.linalg.norm(b)))
    assert bend == pytest.approx(30.0, abs=1e-6)


def test_an_eased_lift_is_never_less_than_the_lift_and_comes_on_over_twice_its_frames():
    rise = np.zeros(40)
    rise[20:25] = 0.1                            # a toe through the floor for 5 frames
    eased = ease_lift(rise, 3)
    assert (eased >= rise - 1e-15).all()
    assert np.abs(np.diff(eased)).max() == pytest.approx(0.1 / 7)     # a 7-frame ramp
    assert np.flatnonzero(eased).tolist() == list(range(14, 31))      # ±2×3 frames
    np.testing.assert_array_equal(ease_lift(rise, 0), rise)
    # capped: a frame may float no higher above its own lift than its cap
    cap = np.full(40, np.inf)
    cap[14:20] = 0.0                             # lying flat before it: never floated
    cap[25:31] = 0.01                            # touching after it: 1 cm at most
    capped = ease_lift(rise, 3, cap)
    np.testing.assert_array_equal(capped[14:20], 0.0)
    assert (capped[25:31] <= 0.01 + 1e-15).all() and capped[25] == pytest.approx(0.01)
    np.testing.assert_array_equal(capped[20:25], eased[20:25])


def test_the_float_cap_is_none_lying_flat_5_mm_touching_and_free_in_the_air():
    flat = np.array([True, False, False, True])
    touching = np.array([True, True, False, False])
    np.testing.assert_array_equal(float_cap(flat, touching, 0.01),
                                  [0.0, TOUCH_FLOAT_M / 0.01, np.inf, 0.0])


def test_a_straight_knee_bends_the_way_the_leg_bends_never_backwards():
    """At full length the knee's offset from the line to a goal is the goal's way, not the
    knee's: a goal ahead of and above the ankle bent a straight leg backwards. With the leg's
    own way of bending (the knee forward, +X) it bends forwards, and a bent knee keeps its
    plane as before."""
    subtrees = {j: subtree(PARENTS, j) for j in range(4)}
    pole = knee_way(_leg(bend=0.2), [0, 1, 2])
    assert pole[0] > 0 and abs(pole[1]) < 1e-12
    straight = _leg(bend=0.0, ankle_height=0.0)                     # at full length
    goal = straight[:, 2, :3, 3] + (0.2, 0.0, 0.2)                  # ahead of it, higher

    def forward(w):
        """How far the knee sits forward (the pole's way) of the line from hip to goal."""
        line = (goal - w[:, 0, :3, 3]) / np.linalg.norm(goal - w[:, 0, :3, 3], axis=1,
                                                          keepdims=True)
        off = w[:, 1, :3, 3] - w[:, 0, :3, 3]
        off = off - np.sum(off * line, axis=1, keepdims=True) * line
        way = pole - np.sum(pole * line, axis=1, keepdims=True) * line
        return np.sum(off * way, axis=1) / np.linalg.norm(way, axis=1)
    old = straight.copy()
    two_bone_ik(old, [0, 1, 2], goal, np.ones(3), subtrees)
    assert (forward(old) < -0.05).all()          # without the pole: bent backwards
    two_bone_ik(straight, [0, 1, 2], goal, np.ones(3), subtrees, pole=pole)
    assert (forward(straight) > 0.05).all()      # the knee forward
    np.testing.assert_allclose(straight[:, 2, :3, 3], goal, atol=1e-9)
    bent, bent_old = _leg(bend=0.2), _leg(bend=0.2)
    goal = bent[:, 2, :3, 3] + (0.05, 0.03, 0.1)
    two_bone_ik(bent, [0, 1, 2], goal, np.ones(3), subtrees, pole=pole)
    two_bone_ik(bent_old, [0, 1, 2], goal, np.ones(3), subtrees)
    np.testing.assert_allclose(bent, bent_old, atol=1e-12)


def test_easing_a_plant_out_a_leg_stretches_from_its_own_length_by_the_weight():
    """A goal out of reach while the plant eases out: the leg reaches no farther than its
    own length plus the weight's share of the way to its limit, so it straightens no faster
    than the weight goes and meets the source's leg as the weight reaches 0 (held back, a
    knee snapped from 16° to 4° in a frame, then popped straight)."""
    weights = np.array([1e-4, 0.5, 1.0])
    world = _leg(frames=3, bend=0.2)
    subtrees = {j: subtree(PARENTS, j) for j in range(4)}
    own = np.linalg.norm(world[0, 2, :3, 3] - world[0, 0, :3, 3])
    limit = PLANT_REACH * 2 * np.hypot(0.2, 0.45)             # the leg's full length, held
    goal = world[:, 2, :3, 3] + (0.0, 0.0, -0.5)               # far below the floor
    two_bone_ik(world, [0, 1, 2], goal, weights, subtrees)
    reach = np.linalg.norm(world[:, 2, :3, 3] - world[:, 0, :3, 3], axis=1)
    np.testing.assert_allclose(reach, own + weights * (limit - own), rtol=1e-9)


def test_contacts_a_few_frames_apart_are_held_as_one_where_the_foot_did_not_step():
    """At 30 fps (a blend of 3 frames): contacts 4 frames apart, the ankle 2 cm from where it
    was, are one hold (the foot eased out and back in within 4 frames bounced 11 cm on a
    BVH take); 4 cm apart they stay two (a step), unless one is a flicker shorter than the
    blend; 6 frames apart they stay two."""
    on = np.zeros(40, bool)
    on[5:15] = on[19:30] = True
    ankle = np.zeros((40, 3))
    ankle[19:] = (0.02, 0.0, 0.0)
    assert plant_spans(on, ankle, 30, near=0.03) == [(5, 29)]
    assert plant_spans(on, ankle * 2, 30, near=0.03) == [(5, 14), (19, 29)]
    flicker = on.copy()
    flicker[5:15] = False
    flicker[14] = True                            # one frame flat, then the contact
    assert plant_spans(flicker, ankle * 2, 30, near=0.03) == [(14, 29)]
    apart = np.zeros(40, bool)
    apart[5:15] = apart[21:30] = True             # 6 frames apart: the blend out and in
    assert plant_spans(apart, ankle, 30, near=0.03) == [(5, 14), (21, 29)]
    goal, weight = plant_goals(on, ankle, 30, near=0.03)
    np.testing.assert_array_equal(weight[5:30], 1.0)                # held across the gap
    np.testing.assert_allclose(goal[5:30], np.broadcast_to(np.median(ankle[5:30], axis=0),
                                                          (25, 3)))
