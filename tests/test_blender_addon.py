"""mocap2usd's Blender add-on, installed into Blender the way a user installs it, on edit
layers Blender's own importer leaves unkeyed: contacts and root motion become keys equal to
the USD samples, and the scene plays at the take's rate, in any up axis, rate or start frame.

Blender runs in its own environment (``tests/blender/make_env.py``); these skip without it.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from pxr import Usd, UsdGeom, UsdSkel

from conftest import SAMPLE_AMC, SAMPLE_ASF
from test_blender import DUMP, run_blender_script
from mocap2usd.cli import main
from mocap2usd.shipped import BLENDER_ADDON, blender_addon

pytestmark = pytest.mark.blender

# Imports each file twice: without the add-on (Blender's importer alone), then with it
# installed from the file and enabled; at every frame of each file's range, what a user
# would read off: the root-motion Empty's transform, the armature's contact properties.
ADDON_SCRIPT = r"""
import json, os, sys
import bpy

addon, dump, out_path, files = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4:]
sys.path.insert(0, os.path.dirname(dump))
from blender_dump import _fcurves      # layered (Blender 4.4+) or legacy actions


def fcurves(idb):
    # (data path, index, keys, the keys' interpolations) of each F-curve of idb
    ad = idb.animation_data
    if ad is None or ad.action is None:
        return []
    return [(fc.data_path, fc.array_index, len(fc.keyframe_points),
             sorted({k.interpolation for k in fc.keyframe_points}))
            for fc in _fcurves(ad.action, getattr(ad, "action_slot", None))]


def matrix(m):
    return [list(row) for row in m]


def read(path):
    before = set(bpy.data.objects)
    bpy.ops.wm.usd_import(filepath=path)
    new = [ob for ob in bpy.data.objects if ob not in before]
    scene = bpy.context.scene
    got = {"fps": [scene.render.fps, scene.render.fps_base],
           "range": [scene.frame_start, scene.frame_end], "objects": {}}
    arm = next(ob for ob in new if ob.type == "ARMATURE")
    motion = [ob for ob in new if ob.name.split(".")[0].endswith("_RootMotion")]
    root = arm.parent                       # the take root's Empty
    for ob in motion + [arm] + ([root] if root else []):
        got["objects"][ob.name] = {
            "type": ob.type, "constraints": [c.type for c in ob.constraints],
            "fcurves": fcurves(ob), "data_fcurves": fcurves(ob.data) if ob.data else []}
    got["armature"], got["root_motion"] = arm.name, [ob.name for ob in motion]
    got["take_root"] = root.name if root else None
    names = sorted(k for k in arm.data.keys() if k.startswith("mocap2usd:contact:"))
    got["contacts"] = {n: [] for n in names}
    got["basis"], got["world"], got["root_world"] = [], [], []
    for f in range(scene.frame_start, scene.frame_end + 1):
        scene.frame_set(f)
        for n in names:
            got["contacts"][n].append(float(arm.data[n]))
        got["basis"].append([matrix(ob.matrix_basis) for ob in motion])
        got["world"].append([matrix(ob.matrix_world) for ob in motion])
        got["root_world"].append(matrix(root.matrix_world) if root else None)
    return got


result = {"without": [], "with": []}
for f in files:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    result["without"].append(read(f))
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.preferences.addon_install(filepath=addon)
bpy.ops.preferences.addon_enable(module=os.path.splitext(os.path.basename(addon))[0])
for f in files:
    result["with"].append(read(f))
json.dump(result, open(out_path, "w"))
sys.stdout.flush()
os._exit(0)      # Blender's USD Python module can hang its exit
"""


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    """Three edit layers (a travelling three-cycle auto loop of the sample, Y up, cm, 120 fps;
    the sample at 24 fps from frame 1001, Z up, in place; the sample retargeted onto Rigify,
    looped in place, Z up, m) and what Blender made of them without the add-on and with
    it."""
    tmp = tmp_path_factory.mktemp("addon")
    take, loop = tmp / "walk.usdc", tmp / "walk.loop.usda"
    shot, shot_ip = tmp / "shot.usdc", tmp / "shot.inplace.usda"
    assert main(["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", str(take)]) == 0
    assert main(["edit", str(take), "-o", str(loop), "--loop", "auto", "--cycles", "3",
                 "--in-place", "xz+yaw", "--root-motion", "--contacts"]) == 0
    assert main(["convert", str(SAMPLE_ASF), str(SAMPLE_AMC), "-o", str(shot), "--name",
                 "shot", "--up-axis", "Z", "--rate", "24", "--start-frame", "1001"]) == 0
    assert main(["edit", str(shot), "-o", str(shot_ip), "--in-place", "xz", "--root-motion",
                 "--contacts"]) == 0
    # and the chain an animator runs: the take on the Rigify character, looped in place
    hero, hero_loop = tmp / "hero.usdc", tmp / "hero.loop.usdc"
    assert main(["retarget", str(take), "-o", str(hero), "--to", "rigify", "--map",
                 "cmu-rigify"]) == 0
    assert main(["edit", str(hero), "-o", str(hero_loop), "--loop", "auto", "--cycles", "2",
                 "--in-place", "xz+yaw", "--root-motion", "--contacts"]) == 0
    # and the root motion on the take root itself (as game engines take it), Y up, cm
    on_root = tmp / "walk.onroot.usda"
    assert main(["edit", str(take), "-o", str(on_root), "--in-place", "xz+yaw",
                 "--root-motion", "root", "--contacts"]) == 0
    addon = tmp / BLENDER_ADDON
    assert main(["blender-addon", "-o", str(tmp)]) == 0
    assert addon.read_bytes() == blender_addon().read_bytes()
    dump = tmp / "addon.json"
    mp = pytest.MonkeyPatch()
    # the add-on installs into a user folder of the test's own, not the machine's
    mp.setenv("BLENDER_USER_SCRIPTS", str(tmp / "blender-user-scripts"))
    mp.setenv("BLENDER_USER_CONFIG", str(tmp / "blender-user-config"))
    try:
        run_blender_script(ADDON_SCRIPT, [addon, DUMP, dump, loop, shot_ip, hero_loop,
                                          on_root], tmp)
    finally:
        mp.undo()
    got = json.loads(dump.read_text())
    # the root-motion-prim layers first (their tests below), the take-root one apart
    return [loop, shot_ip, hero_loop], {k: v[:3] for k, v in got.items()}, \
        (on_root, got["without"][3], got["with"][3])


def _usd(path):
    """(frames, {contact attribute: (F,) 0/1}, (F, 4, 4) the root motion's local transform
    as Blender's column-vector matrices) at every frame of the stage's range."""
    stage = Usd.Stage.Open(str(path))
    frames = np.arange(stage.GetStartTimeCode(), stage.GetEndTimeCode() + 1)
    skel = next(p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))
    contacts = {a.GetName(): np.array([float(a.Get(f)) for f in frames])
                for a in skel.GetAttributes() if a.GetName().startswith("mocap2usd:contact:")}
    prim = next(p for p in stage.Traverse() if p.GetName().endswith("_RootMotion"))
    xf = UsdGeom.Xformable(prim)
    local = np.array([np.array(xf.GetLocalTransformation(f)).T for f in frames])
    return stage, frames, contacts, local


def test_the_addon_keys_the_contacts_as_the_usd_samples_at_every_frame(imported):
    paths, got, _ = imported
    for path, without, with_ in zip(paths, got["without"], got["with"]):
        _, frames, contacts, _ = _usd(path)
        assert sorted(contacts) == ["mocap2usd:contact:left", "mocap2usd:contact:right"]
        arm = with_["objects"][with_["armature"]]
        keyed = {c[0]: c[3] for c in arm["data_fcurves"]}
        for name, want in contacts.items():
            assert 0 < want.sum() < len(want), name             # the feet touch and lift
            assert keyed[f'["{name}"]'] == ["CONSTANT"]         # held between changes
            np.testing.assert_array_equal(with_["contacts"][name], want)
            # Blender's importer alone holds the first frame's value throughout
            assert set(without["contacts"][name]) == {want[0]}


def test_the_addon_keys_the_root_motion_where_the_transform_cache_played_it(imported):
    paths, got, _ = imported
    for path, without, with_ in zip(paths, got["without"], got["with"]):
        _, frames, _, local = _usd(path)
        (name,) = with_["root_motion"]
        ob = with_["objects"][name]
        assert without["objects"][name]["constraints"] == ["TRANSFORM_CACHE"]
        assert ob["constraints"] == []
        curves = {(p, i): (n, modes) for p, i, n, modes in ob["fcurves"]}
        for p in ("location", "rotation_euler", "scale"):
            for i in range(3):
                assert curves[(p, i)] == (len(frames), ["LINEAR"]), (p, i)
        basis = np.array(with_["basis"])[:, 0]
        scale = np.abs(local[:, :3, 3]).max()
        assert scale > 0.0
        np.testing.assert_allclose(basis, local, rtol=0, atol=2e-6 * max(scale, 1.0))
        # the world transform the constraint gave, now from keys (float32 in Blender)
        np.testing.assert_allclose(np.array(with_["world"]), np.array(without["world"]),
                                   rtol=0, atol=1e-5)


def test_the_addon_plays_the_scene_at_the_takes_rate_from_its_first_frame(imported):
    paths, got, _ = imported
    for path, without, with_ in zip(paths, got["without"], got["with"]):
        stage = Usd.Stage.Open(str(path))
        tcps = stage.GetTimeCodesPerSecond()
        assert with_["fps"][0] / with_["fps"][1] == pytest.approx(tcps)
        assert with_["range"] == [stage.GetStartTimeCode(), stage.GetEndTimeCode()]
    assert [g["fps"][0] for g in got["with"]] == [120, 24, 120]
    assert got["with"][1]["range"][0] == 1001
    assert got["without"][0]["fps"][0] != 120       # Blender alone keeps its own rate


def test_a_travelling_loops_keyed_root_is_continuous_across_its_three_cycles(imported):
    """The loop's root-motion Empty, keyed by the add-on, advances each cycle from where the
    last ended: its step over each seam is within the steps inside the cycles."""
    paths, got, _ = imported
    with_ = got["with"][0]
    stage = Usd.Stage.Open(str(paths[0]))
    rec = stage.GetRootLayer().customLayerData["mocap2usd"]["edit"]["loop"]
    length = int(rec["end"]) - int(rec["start"]) + 1
    world = np.array(with_["world"])[:, 0, :3, 3]
    assert len(world) == 3 * length
    step = np.linalg.norm(np.diff(world, axis=0), axis=1)
    seams = [length - 1, 2 * length - 1]                 # step from frame B to frame A'
    inside = np.delete(step, seams)
    assert np.linalg.norm(world[-1] - world[0]) > 0.5 * 3 * length * np.median(inside)
    for s in seams:
        assert step[s] <= np.percentile(inside, 99) * 1.05, (s, step[s])


def test_root_motion_on_the_take_root_plays_in_blender_and_the_addon_keys_it(imported):
    """``--root-motion root``: Blender's importer plays the take root's own xformOps through
    a Transform Cache constraint on its Empty (the figure travels as the source's does); the
    add-on keys that Empty (linear, one key a frame) to the same world transform at every
    frame, the importer's Y-up-to-Z-up and centimetre conversion kept in front of it, and
    keys its contacts. The layers with a root-motion prim leave their take roots alone."""
    path, without, with_ = imported[2]
    stage = Usd.Stage.Open(str(path))
    frames = np.arange(stage.GetStartTimeCode(), stage.GetEndTimeCode() + 1)
    before, after = without["objects"][without["take_root"]], with_["objects"][with_["take_root"]]
    assert before["constraints"] == ["TRANSFORM_CACHE"] and after["constraints"] == []
    curves = {(p, i): (n, modes) for p, i, n, modes in after["fcurves"]}
    for p in ("location", "rotation_euler", "scale"):
        for i in range(3):
            assert curves[(p, i)] == (len(frames), ["LINEAR"]), (p, i)
    want, got = np.array(without["root_world"]), np.array(with_["root_world"])
    assert np.ptp(want[:, :3, 3], axis=0).max() > 1.0             # metres: it travels
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)
    # what the constraint played is the USD root's motion, behind Blender's conversion
    xf = UsdGeom.Xformable(stage.GetDefaultPrim())
    usd = np.array([np.array(xf.ComputeLocalToWorldTransform(f)).T for f in frames])
    convert = np.array([[0.01, 0, 0, 0], [0, 0, -0.01, 0], [0, 0.01, 0, 0], [0, 0, 0, 1]])
    np.testing.assert_allclose(want, convert @ usd, rtol=0, atol=1e-5)
    assert with_["root_motion"] == [] and sorted(with_["contacts"]) == [
        "mocap2usd:contact:left", "mocap2usd:contact:right"]
    paths, got_all, _ = imported
    for with_prim in got_all["with"]:
        taken = with_prim["objects"].get(with_prim["take_root"])
        assert taken is None or (taken["constraints"] == [] and taken["fcurves"] == [])
