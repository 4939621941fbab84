"""Blender as a consumer: its own USD importer (the ``bpy`` wheel) on the takes we write.

Blender runs in its own virtual environment and process (it bundles its own USD; never
import it beside usd-core): ``python3 tests/blender/make_env.py`` makes it, and these tests
skip with the reason when it is not there. Run them alone with ``pytest -m blender``.

Blender's importer turns a Y-up stage +90° about X and scales it by metersPerUnit, so a
stage point (x, y, z) lands at metersPerUnit · (x, −z, y) in Blender's world. Bones get
their head at the joint's bind position and point along the joint's +Y.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from pxr import Usd, UsdGeom, UsdSkel, Vt

from mocap2usd import convert, retime

from conftest import module_scope, ROOT, SAMPLE_AMC, SAMPLE_ASF, SHARED_TAKES, data_path, reference_for
from usdeval import joint_names, joint_world

pytestmark = pytest.mark.blender

VENV = Path(os.environ.get("MOCAP2USD_BLENDER_VENV", ROOT / ".blender-venv"))
DUMP = ROOT / "tests" / "blender" / "blender_dump.py"
INTEROP_TAKES = ["07_05-walk", "punch_kick", "hdm05"]
FORMATS = [".usdc", ".usda", ".usdz"]
CM_PER_UNIT = 0.0254 / 0.45 * 100


def _blender_python() -> Path:
    py = VENV / "bin" / "python"
    if not py.exists():
        why = VENV / "blender-env-unavailable.txt"
        reason = why.read_text().strip() if why.exists() else \
            f"no Blender environment at {VENV} (run python3 tests/blender/make_env.py)"
        pytest.skip(f"Blender interop: {reason}")
    return py


def run_blender(jobs: list, tmp: Path) -> list:
    """Import each job's files with Blender's importer; what it built, as dicts."""
    py = _blender_python()
    job_file, out_file = tmp / "jobs.json", tmp / "blender.json"
    job_file.write_text(json.dumps(jobs))
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    proc = subprocess.run([str(py), str(DUMP), str(job_file), str(out_file)], env=env,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(out_file.read_text())


def run_blender_script(text: str, args, tmp: Path) -> None:
    """Run the Python ``text`` in Blender's own environment with ``args`` after it (as
    ``sys.argv``), failing the test with Blender's error when it fails."""
    script = tmp / "blender_script.py"
    script.write_text(text)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    run = subprocess.run([str(_blender_python()), str(script), *map(str, args)], env=env,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]


def to_blender(points, mpu) -> np.ndarray:
    """Stage points (Y up, stage units) in Blender's world (Z up, metres)."""
    p = np.asarray(points, dtype=np.float64) * mpu
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def _skinned_points(stage, times) -> np.ndarray:
    """(T, V, 3) the figure's points skinned by UsdSkel itself (its LBS), in the world of
    the stage (the skeleton's own transform applied), stage units; the first SkelRoot's."""
    root = UsdSkel.Root(next(p for p in stage.Traverse() if p.IsA(UsdSkel.Root)))
    cache = UsdSkel.Cache()
    cache.Populate(root, Usd.TraverseInstanceProxies())
    binding = cache.ComputeSkelBindings(root, Usd.TraverseInstanceProxies())[0]
    target = binding.GetSkinningTargets()[0]
    skel = cache.GetSkelQuery(binding.GetSkeleton())
    rest = UsdGeom.Mesh(target.GetPrim()).GetPointsAttr().Get()
    out = []
    for t in times:
        pts = Vt.Vec3fArray(rest)
        assert target.ComputeSkinnedPoints(skel.ComputeSkinningTransforms(Usd.TimeCode(t)),
                                           pts, Usd.TimeCode(t))
        # skinned points are in skeleton space: the skeleton prim's transform to the world
        world = np.array(UsdGeom.Xformable(skel.GetPrim()).ComputeLocalToWorldTransform(
            Usd.TimeCode(t)), dtype=np.float64)
        p = np.array(pts, dtype=np.float64)
        out.append(p @ world[:3, :3] + world[3, :3])
    return np.stack(out)


# --- the shared takes in every format ---------------------------------------------------------

@pytest.fixture(scope=module_scope)
def imported(tmp_path_factory):
    """{(take, ext): (file, reference, first frame, blender result)} for the interop takes."""
    _blender_python()
    tmp = tmp_path_factory.mktemp("blender")
    files, jobs = {}, []
    for name in INTEROP_TAKES:
        asf, amc = SHARED_TAKES[name]
        ref = reference_for(asf, amc)
        for ext in FORMATS:
            out = tmp / f"{name}{ext}"
            result = convert(data_path(asf), data_path(amc), out)
            frames = sorted(result.first_frame + int(i) for i in ref["frames"])
            files[(name, ext)] = (out, ref, result.first_frame)
            jobs.append({"file": str(out), "frames": frames})
    results = run_blender(jobs, tmp)
    return {key: (*files[key], res) for key, res in zip(files, results)}


CASES = [(n, e) for n in INTEROP_TAKES for e in FORMATS]
IDS = [f"{n}{e}" for n, e in CASES]


def _reference_points(ref, first_frame, frames, key) -> tuple:
    """(positions (T, B, 3) in Blender's world, bone names, height in metres) of the
    reference's bone ``key`` ("start" or "end") at ``frames``."""
    names = list(ref["frames"][str(frames[0] - first_frame)])
    pts = np.array([[ref["frames"][str(f - first_frame)][n][key] for n in names]
                    for f in frames])
    allpts = np.array([b[k] for b in ref["frames"][str(frames[0] - first_frame)].values()
                       for k in ("start", "end")])
    height = float(np.ptp(allpts[:, 1])) * CM_PER_UNIT * 0.01
    return to_blender(pts * CM_PER_UNIT, 0.01), names, height


@pytest.mark.parametrize("key", CASES, ids=IDS)
def test_blender_bone_heads_match_the_reference(imported, key):
    path, ref, first, res = imported[key]
    frames = res["frames"]
    want, names, height = _reference_points(ref, first, frames, "start")
    got = np.array(res["heads"])
    idx = [res["bones"].index(n) for n in names]
    err = np.abs(got[:, idx] - want).max() / height
    assert err <= 1e-5, err


@pytest.mark.parametrize("key", CASES, ids=IDS)
def test_blender_bone_tails_land_on_the_asf_bone_ends(imported, key):
    """Each bone with a length points at its ASF end (Blender: along the joint's +Y, as
    long as the mean distance to its children, which all start at that end)."""
    path, ref, first, res = imported[key]
    frames = res["frames"]
    want, names, height = _reference_points(ref, first, frames, "end")
    starts, _, _ = _reference_points(ref, first, frames, "start")
    got = np.array(res["tails"])
    long = [k for k, n in enumerate(names)
            if np.linalg.norm(want[0, k] - starts[0, k]) > 1e-9]     # not the root
    assert len(long) >= len(names) - 1
    idx = [res["bones"].index(names[k]) for k in long]
    err = np.abs(got[:, idx] - want[:, long]).max() / height
    assert err <= 1e-5, err


@pytest.mark.parametrize("key", CASES, ids=IDS)
def test_blender_imports_the_figure_with_its_defaults_and_it_deforms_like_usdskel(imported,
                                                                               key):
    path, ref, first, res = imported[key]
    name = Path(path).stem
    stage = Usd.Stage.Open(str(path))
    take = stage.GetDefaultPrim().GetName()
    meshes = [n for n, o in res["objects"].items() if o["type"] == "MESH"]
    assert meshes == [f"{take}_Figure"], res["objects"]
    got = np.array(res["meshes"][meshes[0]])
    want = to_blender(_skinned_points(stage, res["frames"]),
                      UsdGeom.GetStageMetersPerUnit(stage))
    assert got.shape == want.shape, name
    height = _reference_points(ref, first, res["frames"], "start")[2]
    err = np.abs(got - want).max() / height
    assert err <= 1e-5, err


@pytest.mark.parametrize("key", CASES, ids=IDS)
def test_blender_action_spans_the_takes_time_codes(imported, key):
    path, _ref, _first, res = imported[key]
    layer = Usd.Stage.Open(str(path))
    start, end = layer.GetStartTimeCode(), layer.GetEndTimeCode()
    assert res["action_range"] == [start, end] or (start == end and res["action_range"][0]
                                                   == start)
    take = layer.GetDefaultPrim().GetName()
    arm = res["objects"][f"{take}_Skeleton"]
    assert arm["type"] == "ARMATURE" and arm["action"] == f"{take}_Animation"
    assert arm["parent"] == take


# --- the ball-catch retime ---------------------------------------------------------------------

@pytest.fixture(scope=module_scope)
def catch(tmp_path_factory):
    _blender_python()
    tmp = tmp_path_factory.mktemp("catch")
    asf, amc = SHARED_TAKES["punch_kick"]
    take = tmp / "punch_kick.usdc"
    convert(data_path(asf), data_path(amc), take)
    layers = {}
    for mode in ("bake", "clips"):
        layers[mode] = tmp / f"late.{mode}.usda"
        retime(take, layers[mode], keys=[(150, 160)], mode=mode)
    jobs = [{"file": str(layers[m]), "frames": "keys"} for m in layers]
    jobs.append({"file": str(take), "frames": [150]})
    res = run_blender(jobs, tmp)
    return take, layers, dict(zip(list(layers) + ["original"], res))


@pytest.mark.parametrize("mode", ["bake", "clips"])
def test_blender_keys_of_a_retime_are_usds_composed_pose(catch, mode):
    take, layers, res = catch
    r = res[mode]
    stage = Usd.Stage.Open(str(layers[mode]))
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    assert len(r["key_times"]) == 450
    want = to_blender(joint_world(stage, r["key_times"])[:, :, 3, :3], mpu)
    names = joint_names(stage)
    idx = [names.index(b) for b in r["bones"]]
    height = float(np.ptp(want[0, :, 2]))
    err = np.abs(np.array(r["heads"]) - want[:, idx]).max(axis=(1, 2)) / height
    assert (err <= 1e-5).all(), (int((err > 1e-5).sum()), float(err.max()))
    # the catch: output frame 160 shows the original's frame 150
    at = r["key_times"].index(160.0)
    orig = np.array(res["original"]["heads"][0])
    np.testing.assert_allclose(np.array(r["heads"][at]), orig, atol=1e-5 * height)


# --- names and the sample --------------------------------------------------------------------

def test_two_takes_in_one_scene_are_told_apart(tmp_path):
    a, b = tmp_path / "walk_a.usda", tmp_path / "walk_b.usda"
    convert(SAMPLE_ASF, SAMPLE_AMC, a, name="walk_a")
    convert(SAMPLE_ASF, SAMPLE_AMC, b, name="walk_b")
    res = run_blender([{"file": [str(a), str(b)], "frames": []}], tmp_path)[0]
    names = set(res["objects"])
    assert {"walk_a", "walk_a_Skeleton", "walk_a_Figure", "walk_b", "walk_b_Skeleton",
            "walk_b_Figure"} <= names, names
    assert not [n for n in names if "." in n], "no Blender .001 suffixes"


def test_the_sample_imports_into_blender_as_usdskel_poses_it(tmp_path):
    out = tmp_path / "walk.usdc"
    convert(SAMPLE_ASF, SAMPLE_AMC, out)
    res = run_blender([{"file": str(out), "frames": [1, 60, 120, 240]}], tmp_path)[0]
    stage = Usd.Stage.Open(str(out))
    want = to_blender(joint_world(stage, res["frames"])[:, :, 3, :3],
                      UsdGeom.GetStageMetersPerUnit(stage))
    names = joint_names(stage)
    idx = [names.index(b) for b in res["bones"]]
    height = float(np.ptp(want[0, :, 2]))
    assert np.abs(np.array(res["heads"]) - want[:, idx]).max() <= 1e-5 * height
    # every bone with children points at them (they all start at its end)
    tails = np.array(res["tails"])
    prim = next(p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))
    paths = [str(j) for j in UsdSkel.Skeleton(prim).GetJointsAttr().Get()]
    checked = 0
    for k, bone in enumerate(res["bones"]):
        j = names.index(bone)
        kids = [c for c, p in enumerate(paths) if p.rsplit("/", 1)[0] == paths[j] and "/" in p]
        ends = want[:, kids]
        if kids and np.abs(ends - ends[:, :1]).max() < 1e-9 and \
                np.abs(ends[:, 0] - want[:, j]).max() > 1e-6:
            assert np.abs(tails[:, k] - ends[:, 0]).max() <= 1e-5 * height, bone
            checked += 1
    assert checked >= 30
    assert res["action_range"] == [1.0, 240.0]


def test_asf_frames_point_blender_bones_away_and_proxy_purpose_hides_the_figure(tmp_path):
    """The two choices that are not the default do what their help says in Blender: ASF
    axis frames make bones point off their bones (limbs run along -Y there), and a proxy
    figure is skipped unless the importer is told to bring proxies in."""
    asf_frames, proxy = tmp_path / "asf.usdc", tmp_path / "proxy.usdc"
    convert(SAMPLE_ASF, SAMPLE_AMC, asf_frames, joint_orient="asf")
    convert(SAMPLE_ASF, SAMPLE_AMC, proxy, proxy_purpose="proxy")
    res = run_blender([{"file": str(asf_frames), "frames": [1]},
                       {"file": str(proxy), "frames": []},
                       {"file": str(proxy), "frames": [], "import": {"import_proxy": True}}],
                      tmp_path)
    stage = Usd.Stage.Open(str(asf_frames))
    pos = to_blender(joint_world(stage, [1])[0, :, 3, :3], UsdGeom.GetStageMetersPerUnit(stage))
    names = joint_names(stage)
    k = res[0]["bones"].index("ltibia")
    ankle = pos[names.index("lfoot")]
    assert np.linalg.norm(np.array(res[0]["tails"][0][k]) - ankle) > 0.5     # metres off
    kinds = [[o["type"] for o in r["objects"].values()] for r in res[1:]]
    assert "MESH" not in kinds[0] and "MESH" in kinds[1]


def test_a_z_up_take_needs_no_axis_conversion_in_blender(tmp_path):
    out = tmp_path / "z.usdc"
    convert(SAMPLE_ASF, SAMPLE_AMC, out, up_axis="Z", ground=True)
    res = run_blender([{"file": str(out), "frames": [1, 120]}], tmp_path)[0]
    stage = Usd.Stage.Open(str(out))
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    want = joint_world(stage, res["frames"])[:, :, 3, :3] * mpu     # Z up already: no turn
    names = joint_names(stage)
    got = np.array(res["heads"])[:, [res["bones"].index(n) for n in names
                                      if n in res["bones"]]]
    want = want[:, [names.index(n) for n in names if n in res["bones"]]]
    height = float(np.ptp(want[0, :, 2]))
    assert height > 1.3                                   # standing along +Z, in metres
    assert np.abs(got - want).max() <= 1e-5 * height
    assert abs(got[..., 2].min()) < 0.02                  # and on Blender's ground


# --- BVH: our reading of it against Blender's own BVH importer ---------------------------------

BVH_FILES = ["mixamo-freebvh.bvh", "mocapbank.bvh"]
#: Blender's BVH importer as set for comparisons: no scale, Y up turned to Z up as for USD
BVH_IMPORT = {"global_scale": 1.0, "rotate_mode": "NATIVE", "axis_forward": "-Z",
              "axis_up": "Y", "update_scene_fps": False}


@pytest.mark.parametrize("name", BVH_FILES)
def test_a_bvh_take_evaluates_like_blenders_bvh_import(tmp_path, name):
    src = data_path(f"bvh/{name}")
    out = tmp_path / "take.usdc"
    r = convert(src, None, out)
    frames = list(range(1, r.frames + 1, 10))
    res = run_blender([{"file": str(src), "frames": frames,
                        "import": BVH_IMPORT}], tmp_path)[0]
    stage = Usd.Stage.Open(str(out))
    ours = to_blender(joint_world(stage, [float(f) for f in frames])[:, :, 3, :3], 1.0)
    names = joint_names(stage)
    shared_bones = [b for b in res["bones"] if b in names]
    assert len(shared_bones) == len(res["bones"]), set(res["bones"]) - set(names)
    got = np.array(res["heads"])[:, [res["bones"].index(b) for b in shared_bones]]
    want = ours[:, [names.index(b) for b in shared_bones]]
    height = float(np.ptp(want[0, :, 2]))
    assert height > 100                                    # centimetres: a person
    assert np.abs(got - want).max() <= 1e-5 * height, np.abs(got - want).max() / height


@pytest.mark.parametrize("name", BVH_FILES)
def test_blender_bones_of_a_bvh_take_point_at_their_child(tmp_path, name):
    """Converted from BVH, a joint with one child is the bone to that child, so Blender's
    bone (along the joint's +Y) ends on the child's head, at rest and in motion."""
    out = tmp_path / "take.usdc"
    convert(data_path(f"bvh/{name}"), None, out)
    res = run_blender([{"file": str(out), "frames": [1, 30]}], tmp_path)[0]
    stage = Usd.Stage.Open(str(out))
    prim = next(p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))
    paths = [str(j) for j in UsdSkel.Skeleton(prim).GetJointsAttr().Get()]
    names = [p.rsplit("/", 1)[-1] for p in paths]       # Blender names bones by the path
    heads, tails = np.array(res["heads"]), np.array(res["tails"])
    height = float(np.ptp(heads[0, :, 2]))
    checked = 0
    for k, bone in enumerate(res["bones"]):
        j = names.index(bone)
        kids = [c for c, p in enumerate(paths) if p.rsplit("/", 1)[0] == paths[j] and "/" in p]
        if len(kids) == 1 and names[kids[0]] in res["bones"]:
            child = res["bones"].index(names[kids[0]])
            assert np.abs(tails[:, k] - heads[:, child]).max() <= 1e-5 * height, bone
            checked += 1
    assert checked >= 10


def test_a_retargeted_rigify_character_poses_in_blender_as_usdskel_says(tmp_path):
    """The Rigify metarig exported by Blender, with a CMU walk retargeted onto it: Blender's
    importer poses every mapped bone along the direction UsdSkel gives that joint's +Y
    (Blender's bone axis), within 1°, at frames through the walk."""
    from mocap2usd.commands.retarget import retarget
    asf, amc = (data_path(p) for p in SHARED_TAKES["07_05-walk"])
    take = tmp_path / "walk.usdc"
    convert(asf, amc, take)
    out = tmp_path / "walk.rigify.usda"
    retarget(take, out, to=ROOT / "mocap2usd" / "characters" / "rigify.usdc",
             map="cmu-rigify")
    frames = [1.0, 120.0, 260.0, 400.0, 517.0]
    got = run_blender([{"file": str(out), "frames": frames}], tmp_path)[0]
    stage = Usd.Stage.Open(str(out))
    world = joint_world(stage, frames)                       # row-vector, Z up, metres
    names = [str(j).rsplit("/", 1)[-1] for j in UsdSkel.Skeleton(
        stage.GetPrimAtPath("/root/metarig/metarig")).GetJointsAttr().Get()]
    mapped = json.loads((ROOT / "mocap2usd" / "maps" / "cmu-rigify.json").read_text())
    checked = 0
    for bone in mapped["joints"].values():
        b = got["bones"].index(bone)
        heads, tails = np.array(got["heads"])[:, b], np.array(got["tails"])[:, b]
        d_blender = tails - heads
        d_usd = world[:, names.index(bone), 1, :3]
        cos = np.sum(d_blender * d_usd, axis=1) / (np.linalg.norm(d_blender, axis=1) *
                                                   np.linalg.norm(d_usd, axis=1))
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 1.0, bone
        assert np.abs(heads - world[:, names.index(bone), 3, :3]).max() < 1e-3, bone
        checked += 1
    assert checked == 27


BLENDER_CUSTOM_PROPS = r"""
import bpy, json, sys
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.wm.usd_import(filepath=sys.argv[1])
arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
names = [k for k in list(arm.data.keys()) if "contact" in k]
seen = {}
for frame in json.loads(sys.argv[3]):
    bpy.context.scene.frame_set(frame)
    seen[frame] = {k: float(arm.data[k]) for k in names}
curves = []
for thing in (arm, arm.data):
    ad = thing.animation_data
    act = ad.action if ad else None
    if act is None:
        continue
    fcurves = getattr(act, "fcurves", None)
    if fcurves is None:         # Blender 5's layered actions
        fcurves = [fc for layer in act.layers for strip in layer.strips
                   for bag in strip.channelbags for fc in bag.fcurves]
    curves += [fc.data_path for fc in fcurves if "contact" in fc.data_path]
json.dump({"seen": seen, "curves": curves, "names": names}, open(sys.argv[2], "w"))
"""


def test_blender_imports_the_contacts_as_one_static_custom_property_each(tmp_path):
    """What the guide says of contacts in Blender: its importer (5.0 and 4.5 LTS) makes a
    custom property of the armature for each contact attribute, holding the first frame's
    value, and keys none of them. When a Blender keys them, this fails and the guide is to
    be changed."""
    from mocap2usd import edit
    take = tmp_path / "walk.usdc"
    convert(SAMPLE_ASF, SAMPLE_AMC, take)
    out = tmp_path / "contacts.usda"
    edit(take, out, contacts=True)
    stage = Usd.Stage.Open(str(out))
    skel = next(p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))
    left = skel.GetAttribute("mocap2usd:contact:left")
    first = int(stage.GetStartTimeCode())
    values = {f: bool(left.Get(f)) for f in range(first, int(stage.GetEndTimeCode()) + 1)}
    changed = next(f for f, v in values.items() if v != values[first])   # the take's feet move
    dump = tmp_path / "props.json"
    run_blender_script(BLENDER_CUSTOM_PROPS, [out, dump, json.dumps([first, changed])],
                       tmp_path)
    got = json.loads(dump.read_text())
    name = next(n for n in got["names"] if n.endswith("contact:left"))
    seen = {int(f): v[name] for f, v in got["seen"].items()}
    assert seen[first] == float(values[first])
    assert seen[changed] == float(values[first]) != float(values[changed])
    assert got["curves"] == []
