"""The foot plant's pieces (motion.plant) on hand-made legs: the floor's lift, the
levelling of a foot, and an IK that may start anywhere without a pop."""

from __future__ import annotations

import numpy as np
import pytest

from mocap2usd.motion.plant import (PLANT_REACH, above_ground, knee_reach, level_foot, subtree,
                                    two_bone_ik)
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
