"""Chains of commands as Blender sees them: its own USD and BVH importers on the end of
convert -> retarget -> edit loop -> retime, and convert Z-up -> retime -> export BVH.

Blender runs in its own environment (``tests/blender/make_env.py``); these skip without it.
"""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Usd, UsdGeom, UsdSkel

from conftest import ROOT, SAMPLE_AMC, SAMPLE_ASF
from test_blender import BVH_IMPORT, run_blender
from usdeval import joint_world
from mocap2usd.cli import main

pytestmark = pytest.mark.blender

RIGIFY = ROOT / "mocap2usd" / "characters" / "rigify.usdc"


def _names(stage):
    prim = next(p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))
    return [str(j).rsplit("/", 1)[-1] for j in UsdSkel.Skeleton(prim).GetJointsAttr().Get()]


def test_retarget_loop_retime_plays_in_blender_as_the_composed_stage(tmp_path):
    take, hero = tmp_path / "walk.usdc", tmp_path / "hero.usdc"
    loop, slow = tmp_path / "hero.loop.usdc", tmp_path / "hero.loop.slow.usdc"
    assert main(["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", str(take)]) == 0
    assert main(["retarget", str(take), "-o", str(hero), "--to", str(RIGIFY), "--map",
                 "cmu-rigify"]) == 0
    assert main(["edit", str(hero), "-o", str(loop), "--loop", "40:160"]) == 0
    assert main(["retime", str(loop), "-o", str(slow), "--speed", "0.5"]) == 0
    stage = Usd.Stage.Open(str(slow))
    start, end = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    frames = [float(f) for f in np.linspace(start, end, 7).round()]
    got = run_blender([{"file": str(slow), "frames": frames}], tmp_path)[0]
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    assert UsdGeom.GetStageUpAxis(stage) == "Z"            # Blender's own: no turn
    want = joint_world(stage, frames)[:, :, 3, :3] * mpu
    names = _names(stage)
    idx = [names.index(b) for b in got["bones"]]
    assert len(idx) == len(names) == 159
    height = float(np.ptp(want[0, :, 2]))
    assert height > 1.0
    assert np.abs(np.array(got["heads"]) - want[:, idx]).max() <= 1e-5 * height


def test_a_z_up_takes_retime_exported_to_bvh_stands_upright_in_blender(tmp_path):
    take, slow, bvh = tmp_path / "z.usdc", tmp_path / "z.slow.usdc", tmp_path / "z.bvh"
    assert main(["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", str(take), "--up-axis",
                 "Z", "--rate", "24", "--start-frame", "1001"]) == 0
    assert main(["retime", str(take), "-o", str(slow), "--speed", "0.5"]) == 0
    assert main(["export", str(slow), "-o", str(bvh)]) == 0
    stage = Usd.Stage.Open(str(slow))
    frames = [1001.0, 1040.0, 1090.0]
    got = run_blender([{"file": str(bvh), "frames": [f - 1000 for f in frames],
                        "import": BVH_IMPORT}], tmp_path)[0]
    want = joint_world(stage, frames)[:, :, 3, :3]          # Z up, centimetres
    names = [str(n) for n in UsdSkel.Skeleton(next(
        p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))).GetJointNamesAttr().Get()]
    common = [b for b in got["bones"] if b in names]
    assert len(common) >= 25
    heads = np.array(got["heads"])[:, [got["bones"].index(b) for b in common]]
    want = want[:, [names.index(b) for b in common]]
    height = float(np.ptp(want[0, :, 2]))
    assert height > 100                                     # upright along Blender's +Z
    assert np.abs(heads - want).max() <= 1e-5 * height


def test_a_retargeted_loop_is_one_cycle_as_blender_plays_it(tmp_path):
    """The CMU walk on Rigify, looped, as Blender imports it: an action of exactly one
    cycle, whose last frame is not its first pose (the feet: the test below)."""
    from conftest import data_path
    asf = data_path("cmu-usc-csci520/07-walk.asf")
    amc = data_path("cmu-usc-csci520/07_05-walk.amc")
    take, hero = tmp_path / "walk.usdc", tmp_path / "hero.usdc"
    loop = tmp_path / "hero.loop.usdc"
    assert main(["convert", str(asf), str(amc), "-o", str(take)]) == 0
    assert main(["retarget", str(take), "-o", str(hero), "--to", str(RIGIFY), "--map",
                 "cmu-rigify"]) == 0
    assert main(["edit", str(hero), "-o", str(loop), "--loop", "73:264"]) == 0
    looped = run_blender([{"file": str(loop), "frames": [73.0, 264.0]}], tmp_path)[0]
    assert looped["action_range"] == [73.0, 264.0]
    first, last = np.array(looped["heads"])
    hips = looped["bones"].index("spine")
    # the seam pose is not shown twice: the pose itself (about the hips) differs
    assert np.abs((first - first[hips]) - (last - last[hips])).max() > 1e-3


def _bend(hip, knee, ankle) -> np.ndarray:
    """(F,) degrees each knee bends from straight."""
    a, b = knee - hip, ankle - knee
    cos = np.sum(a * b, axis=-1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


#: each take's legs (hip, knee, ankle) by side
sources_legs = {
    "cmu-walk": {"L": ("lfemur", "ltibia", "lfoot"), "R": ("rfemur", "rtibia", "rfoot")},
    "cmu-dance": {"L": ("lfemur", "ltibia", "lfoot"), "R": ("rfemur", "rtibia", "rfoot")},
    "bvh-walk": {"L": ("LeftHip", "LeftKnee", "LeftAnkle"),
                 "R": ("RightHip", "RightKnee", "RightAnkle")},
    "mixamo": {s: tuple(f"mixamorig:{side}{j}" for j in ("UpLeg", "Leg", "Foot"))
               for s, side in (("L", "Left"), ("R", "Right"))},
}


#: (convert arguments, map) of the takes an animator's feet are checked on
FOOT_TAKES = {
    "cmu-walk": (["cmu-usc-csci520/07-walk.asf", "cmu-usc-csci520/07_05-walk.amc"],
                 "cmu-rigify"),
    "cmu-dance": (["cmu-usc-csci520/131-dance.asf", "cmu-usc-csci520/131_04-dance.amc"],
                  "cmu-rigify"),
    "bvh-walk": (["bvh/mocapbank.bvh"], "auto"),
    "mixamo": (["bvh/mixamo-freebvh.bvh"], "mixamo-rigify"),
}


@pytest.mark.parametrize("name", list(FOOT_TAKES))
def test_feet_stand_flat_stay_put_and_never_sink_as_blender_plays_them(tmp_path, name):
    """A CMU walk, a dance, a BVH walk from another tool and a Mixamo take on Rigify, as
    Blender's importer poses them: through each stretch the source foot lies flat, the
    foot bone stands within 3° of its rest pitch (flat on the ground, as rigs are built)
    and its head moves under 5 mm; at no frame does the heel (its bone's head and tail),
    the ball or the toe tip go more than 5 mm below the floor; the knees bend within the
    source's own range (0.5°)."""
    from conftest import data_path
    from mocap2usd.commands.edit import mirror_pairs
    from mocap2usd.motion.contacts import contact_intervals, flat_frames, foot_points
    from mocap2usd.usd.take import read_take
    sources, joint_map = FOOT_TAKES[name]
    take, hero = tmp_path / "take.usdc", tmp_path / "hero.usdc"
    assert main(["convert", *[str(data_path(f)) for f in sources], "-o", str(take)]) == 0
    assert main(["retarget", str(take), "-o", str(hero), "--to", str(RIGIFY), "--map",
                 joint_map]) == 0
    stage = Usd.Stage.Open(str(hero))
    every = np.arange(stage.GetStartTimeCode(), stage.GetEndTimeCode() + 0.5)
    # every frame up to 250, else every k-th (Blender 4.5 poses a frame in ~60 ms)
    step = int(np.ceil(len(every) / 250))
    frames = [float(f) for f in every[::step]]
    got = run_blender([{"file": str(hero), "frames": frames}], tmp_path)[0]
    fig = read_take(Usd.Stage.Open(str(take)), dtype=np.float32)
    flat = flat_frames(fig, foot_points(fig, mirror_pairs(fig.names, None)[1]))
    flat = {side: on[::step] for side, on in flat.items()}
    heads, tails = np.array(got["heads"]), np.array(got["tails"])        # Z up, metres
    bones = got["bones"]
    stretches = 0
    for side, s in (("L", "left"), ("R", "right")):
        foot, toe, heel = (bones.index(f"{b}_{side}") for b in ("foot", "toe", "heel_02"))
        rest = np.array(got["rest_tails"][foot]) - np.array(got["rest_heads"][foot])
        rest_pitch = np.degrees(np.arcsin(rest[2] / np.linalg.norm(rest)))
        for lo, hi in contact_intervals(flat[s]):
            if (hi - lo) * step < 6:
                continue
            ground = heads[lo:hi + 1, foot, :2]
            assert np.linalg.norm(ground - ground[0], axis=1).max() < 5e-3, (side, lo, hi)
            d = tails[lo:hi + 1, foot] - heads[lo:hi + 1, foot]
            pitch = np.degrees(np.arcsin(d[:, 2] / np.linalg.norm(d, axis=1)))
            assert np.abs(pitch - rest_pitch).max() < 3.0, (side, lo, hi)
            stretches += 1
        sole = np.stack([heads[:, heel, 2], tails[:, heel, 2], heads[:, toe, 2],
                         tails[:, toe, 2]], axis=1)
        assert sole.min() > -5e-3, (side, float(sole.min()))
        thigh, shin = (bones.index(f"{b}_{side}") for b in ("thigh", "shin"))
        bend = _bend(heads[:, thigh], heads[:, shin], heads[:, foot])
        source = _bend(*np.moveaxis(fig.positions(joints=[
            fig.names.index(sources_legs[name][side][j]) for j in range(3)])[::step], 1, 0))
        assert source.min() - 0.5 <= bend.min() and bend.max() <= source.max() + 0.5, \
            (side, bend.min(), bend.max(), source.min(), source.max())
    assert stretches >= 2


def test_a_mixamo_take_on_rigify_plays_in_blender_as_usdskel_composes_it(tmp_path):
    """The shared Mixamo BVH take through the shipped mixamo-rigify map (fingers included,
    feet flat and planted): Blender's importer poses every bone where UsdSkel puts it."""
    from conftest import data_path
    take, hero = tmp_path / "mixamo.usdc", tmp_path / "mixamo.rigify.usdc"
    assert main(["convert", str(data_path("bvh/mixamo-freebvh.bvh")), "-o", str(take)]) == 0
    assert main(["retarget", str(take), "-o", str(hero), "--to", str(RIGIFY), "--map",
                 "mixamo-rigify"]) == 0
    stage = Usd.Stage.Open(str(hero))
    start, end = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    frames = [float(f) for f in np.linspace(start, end, 6).round()]
    got = run_blender([{"file": str(hero), "frames": frames}], tmp_path)[0]
    want = joint_world(stage, frames)[:, :, 3, :3] * UsdGeom.GetStageMetersPerUnit(stage)
    names = _names(stage)
    idx = [names.index(b) for b in got["bones"]]
    height = float(np.ptp(want[0, :, 2]))
    assert np.abs(np.array(got["heads"]) - want[:, idx]).max() <= 1e-5 * height



@pytest.mark.parametrize("name", ["cmu-walk", "cmu-dance"])
def test_an_auto_loop_plays_cyclically_in_blender_without_a_hitch(tmp_path, name):
    """``edit --loop auto`` on the CMU walk and dance, as Blender imports the cycle and
    plays it round (the frame after the last is the first): no pose shows twice at the seam,
    and the pose's velocity and acceleration across the seam (every bone about the hips)
    are within the cycle's own 99th percentile."""
    from conftest import data_path
    sources, _ = FOOT_TAKES[name]
    take, loop = tmp_path / "take.usdc", tmp_path / "loop.usdc"
    assert main(["convert", *[str(data_path(f)) for f in sources], "-o", str(take)]) == 0
    assert main(["edit", str(take), "-o", str(loop), "--loop", "auto"]) == 0
    stage = Usd.Stage.Open(str(loop))
    frames = [float(f) for f in np.arange(stage.GetStartTimeCode(),
                                          stage.GetEndTimeCode() + 0.5)]
    got = run_blender([{"file": str(loop), "frames": frames}], tmp_path)[0]
    assert got["action_range"] == [frames[0], frames[-1]]
    heads = np.array(got["heads"])
    pose = heads - heads[:, got["bones"].index("root")][:, None]
    ring = np.concatenate([pose[-2:], pose, pose[:2]])       # played round: ..., n-1, 0, ...
    speed = np.linalg.norm(np.diff(ring, axis=0), axis=2).max(axis=1)    # step into f+1
    accel = np.linalg.norm(ring[2:] - 2 * ring[1:-1] + ring[:-2], axis=2).max(axis=1)
    n = len(pose)
    # the seam: the step from the last frame to the first, the accelerations either side
    seam_speed = speed[n + 1]
    seam_accel = accel[[n, n + 1]]
    inside_speed, inside_accel = speed[2:n + 1], accel[2:n]
    assert np.abs(pose[-1] - pose[0]).max() > 1e-4                  # no pose twice
    assert seam_speed <= np.percentile(inside_speed, 99), (seam_speed, inside_speed.max())
    assert seam_accel.max() <= np.percentile(inside_accel, 99), (seam_accel, inside_accel.max())
