"""The bundled sample looks like a person walking, as any UsdSkel consumer evaluates it."""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Usd, UsdGeom

from conftest import module_scope, SAMPLE_FRAMES
from usdeval import joint_names, joint_world


@pytest.fixture(scope=module_scope)
def walk(sample_take):
    """(positions (F, J, 3) in metres, name -> joint index) for every frame of the sample."""
    stage = Usd.Stage.Open(str(sample_take))
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    assert UsdGeom.GetStageUpAxis(stage) == "Y"
    pos = joint_world(stage, list(range(1, SAMPLE_FRAMES + 1)))[:, :, 3, :3] * mpu
    return pos, {n: i for i, n in enumerate(joint_names(stage))}


def test_sample_arms_hang_below_the_shoulders(walk):
    pos, j = walk
    for side in "lr":
        shoulder, hand = pos[:, j[side + "humerus"], 1], pos[:, j[side + "hand"], 1]
        assert (hand < shoulder - 0.3).all()              # at least 30 cm below, every frame


def test_sample_knees_are_under_the_hips_and_above_the_feet(walk):
    pos, j = walk
    for side in "lr":
        hip, knee = pos[:, j[side + "femur"]], pos[:, j[side + "tibia"]]
        ankle = pos[:, j[side + "foot"]]
        assert (knee[:, 1] < hip[:, 1] - 0.25).all() and (ankle[:, 1] < knee[:, 1]).all()
        # legs under the body, not splayed: the knee within 15 cm of the hip sideways
        assert (np.abs(knee[:, 0] - hip[:, 0]) < 0.15).all()


def _feet(pos, j):
    """(F, 2) lowest height of each foot (ankle, toe joint, toe tip): left, right."""
    return np.stack([pos[:, [j[s + "foot"], j[s + "toes"], j[s + "toes_end"]], 1].min(axis=1)
                     for s in "lr"], axis=1)


def test_sample_lowest_foot_is_on_the_ground_in_every_frame(walk):
    feet = _feet(*walk)
    assert np.abs(feet.min(axis=1)).max() < 0.02        # within 2 cm of y = 0
    assert feet.max() > 0.03                            # and the swing foot clears it


def test_sample_feet_take_turns(walk):
    feet = _feet(*walk)
    lower = np.argmin(feet, axis=1)                     # which foot carries the body
    share = np.bincount(lower, minlength=2) / len(lower)
    assert (share > 0.3).all(), share
    switches = int(np.count_nonzero(np.diff(lower)))
    assert 3 <= switches <= 6, switches                 # two strides: four foot changes


def test_sample_walks_forward_along_one_axis(walk):
    pos, j = walk
    travel = pos[-1, j["root"]] - pos[0, j["root"]]
    assert travel[2] > 1.0 and abs(travel[0]) < 0.05 * travel[2]
    # it faces where it goes: toes point +Z on average
    toes = pos[:, [j["ltoes_end"], j["rtoes_end"]]] - pos[:, [j["lfoot"], j["rfoot"]]]
    assert toes[..., 2].mean() > 0.5 * np.linalg.norm(toes, axis=-1).mean()
