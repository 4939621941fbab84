"""FBX takes: the transform model against the ufbx library's own evaluation, converted takes
through UsdSkel against it and against Blender's FBX importer, and what a user sees when a
file is wrong."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys

import numpy as np
import pytest
from pxr import Usd

from mocap2usd import convert
from mocap2usd.cli import main
from mocap2usd.errors import ParseError
from mocap2usd.read.fbx_anim import model_curves
from mocap2usd.read.fbx_scene import axis_matrix, read_fbx_scene
from mocap2usd.read.fbx_take import (euler_matrices, euler_xyz, read_fbx_take, stack_curves,
                                     world_transforms)

from conftest import ROOT, data_path
from usdeval import joint_names, joint_world

DATA = ROOT / "tests" / "data" / "fbx"
REFERENCE = ROOT / "tests" / "fbx" / "ufbx_reference.py"
VENDORED = sorted(p.name for p in DATA.glob("*.fbx"))
SKELETONS = ["max_transformed_skin_7500_ascii.fbx", "maya_advanced_skinned_pivot_7700_binary.fbx",
             "maya_game_sausage_7500_binary_deform.fbx", "maya_human_ik_7400_binary.fbx",
             "maya_mixed_inherit_mode_7700_ascii.fbx", "maya_scale_no_inherit_7700_ascii.fbx",
             "motionbuilder_sausage_rrss_7700_binary.fbx",
             # FBX 6: the animation in the Takes section
             "blender_279_sausage_6100_ascii.fbx", "maya_game_sausage_6100_binary_wiggle.fbx"]


def _ufbx(path, times, *flags) -> dict:
    """What tests/fbx/ufbx_reference.py prints of ``path`` at ``times``, run in a process
    of its own (skips when the bindings are not installed)."""
    if importlib.util.find_spec("ufbx") is None:
        pytest.skip("the ufbx bindings are not installed (pip install ufbx)")
    run = subprocess.run([sys.executable, str(REFERENCE), *flags, str(path),
                          *[repr(float(t)) for t in times]], capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    return json.loads(run.stdout)


def ufbx_world(path, times, y_up=False):
    """(names, (T, N, 4, 4) column-vector world matrices) as the ufbx bindings evaluate the
    file's nodes at ``times`` (seconds); ``y_up``: in the right-handed Y-up frame ufbx
    converts the file's axes to."""
    got = _ufbx(path, times, *(["--y-up"] if y_up else []))
    frames = np.array(got["frames"], dtype=np.float64).reshape(len(times), -1, 4, 3)
    out = np.zeros(frames.shape[:2] + (4, 4))
    out[..., :3, :] = np.swapaxes(frames, -1, -2)
    out[..., 3, 3] = 1.0
    return got["names"], out


def _key_times(curves, extra=5):
    from mocap2usd.read.fbx_take import _channels
    keys = [c.times for props in curves.values() for chans in props.values()
            for c in _channels(chans) if c is not None]
    every = np.unique(np.concatenate(keys)) if keys else np.zeros(1)
    between = np.linspace(every[0], every[-1], extra) if len(every) > 1 and extra else every
    # and the middle of every span between keys (at most 400 of them)
    spans = every[:-1] + 0.5 * np.diff(every)
    spans = spans[np.linspace(0, len(spans) - 1, min(len(spans), 400)).astype(int)] \
        if len(spans) else spans
    got = np.unique(np.concatenate([every, between, spans]))
    # an instant within an ulp-scale of a key but not on it is the key's for us, the next
    # span's for ufbx (a stepped key shows either): only exact key instants and clear gaps
    near = np.abs(got[:, None] - every[None, :]).min(axis=1)
    return got[(near == 0) | (near > 1e-9)]


def test_batched_euler_angles_turn_both_ways_exactly():
    rng = np.random.default_rng(7)
    angles = rng.uniform(-180, 180, (500, 3))
    angles[:50, 1] = 90.0                      # at the gimbal
    angles[50:100, 1] = -90.0 + 1e-10
    for order in ("XYZ", "XZY", "YZX", "YXZ", "ZXY", "ZYX"):
        m = euler_matrices(angles, order)
        np.testing.assert_allclose(np.swapaxes(m, 1, 2) @ m, np.broadcast_to(np.eye(3), m.shape),
                                   atol=1e-12)
    m = euler_matrices(angles, "XYZ")
    np.testing.assert_allclose(euler_matrices(euler_xyz(m), "XYZ"), m, atol=5e-8)
    np.testing.assert_allclose(euler_matrices(euler_xyz(m[100:]), "XYZ"), m[100:], atol=1e-12)


def _agreement(path, times=None) -> tuple:
    """(worst difference from ufbx of any uniquely named model's world transform at the
    file's key times and between them, its position over the scene's size and its linear
    part over its own; the model it is; models compared, names ufbx gives once)."""
    scene = read_fbx_scene(path)
    curves = stack_curves(scene)
    times = _key_times(curves, extra=5) if times is None else times
    names, want = ufbx_world(path, times)
    ours = world_transforms(scene, curves, times)
    by_name = {}
    for m in scene.models.values():
        by_name.setdefault(m.name, []).append(m.id)
    scale = max(1.0, float(np.abs(want[..., :3, 3]).max()))
    worst, where, checked = 0.0, None, 0
    for k, n in enumerate(names):
        if names.count(n) != 1 or len(by_name.get(n, [])) != 1:
            continue                      # a name two nodes share: no pairing by name
        got = ours[by_name[n][0]]
        # (linear parts to their size: ufbx blends layers in float32)
        size = max(1.0, float(np.abs(want[:, k, :3, :3]).max()))
        off = max(np.abs(got[:, :3, 3] - want[:, k, :3, 3]).max() / scale,
                  np.abs(got[:, :3, :3] - want[:, k, :3, :3]).max() / size)
        if off >= worst:
            worst, where = off, n
        checked += 1
    return worst, where, checked, sum(names.count(n) == 1 for n in names)


@pytest.mark.parametrize("name", VENDORED)
def test_every_model_is_where_ufbx_puts_it(name):
    """Every model's world transform (all kinds, not only joints), at every key time and
    between each pair: rotation orders, pre/post rotation, pivots and offsets, inherit
    types, axis systems, tick rates, interpolation and tangents (TCB, auto, clamped,
    biased, weighted), layers, as the ufbx library evaluates the same file."""
    worst, where, checked, unique = _agreement(DATA / name)
    # (2e-6: MotionBuilder's biases past 500 % make slopes of thousands, in float32)
    assert worst <= 2e-6, f"{name}: {where} off by {worst:.2e}"
    assert checked == unique >= 1


#: a hand-edited file whose rotation curves also drive RotationOrder (no exporter writes
#: an animated rotation order; mocap2usd reads the order as a constant)
ANIMATED_ORDER = {"synthetic_rotation_order_layers_7700_ascii.fbx"}


def test_every_animated_file_of_the_ufbx_corpus_moves_as_ufbx_evaluates_it(ufbx_files):
    """Every file of the corpus with animation (FBX 6 and 7; Maya, 3ds Max, MotionBuilder,
    Blender): every model at every key and between each pair of keys where ufbx puts it,
    to 2e-6 of the scene's size (tangents, layers, extrapolation, pivots, inheritance;
    MotionBuilder's biases past 500 % make slopes of thousands, evaluated in float32)."""
    files = 0
    for path in ufbx_files:
        if path.name.startswith("fuzz") or "_fail" in path.name or path.name in ANIMATED_ORDER:
            continue
        try:
            scene = read_fbx_scene(path)
            if not stack_curves(scene):
                continue
        except ParseError:
            continue                          # refused, and said where (test_fbx_read)
        worst, where, checked, _ = _agreement(path)
        assert worst <= 2e-6, f"{path.name}: {where} off by {worst:.2e}"
        files += checked > 0
    assert files >= 150, files


@pytest.mark.parametrize("name", [n for n in VENDORED if n.startswith(("axes_", "max_"))])
def test_a_files_axis_system_maps_to_y_up_as_ufbx_maps_it(name):
    """Negative, Z and X up axes (and 3ds Max's Z up): every model where ufbx puts it once
    it converts the file to right-handed Y up."""
    path = DATA / name
    scene = read_fbx_scene(path)
    names, want = ufbx_world(path, [0.0], y_up=True)
    axes = np.eye(4)
    axes[:3, :3] = axis_matrix(scene.settings)
    ours = world_transforms(scene, {}, [0.0], axes)
    ids = {m.name: m.id for m in scene.models.values()}
    scale = max(1.0, float(np.abs(want[..., :3, 3]).max()))
    for k, n in enumerate(names):
        np.testing.assert_allclose(ours[ids[n]][0, :3, 3], want[0, k, :3, 3],
                                   atol=1e-6 * scale, err_msg=n)
        np.testing.assert_allclose(ours[ids[n]][0, :3, :3], want[0, k, :3, :3], atol=1e-6,
                                   err_msg=n)


def _usd_positions(path):
    """(jointNames, (T, J, 3) joint world positions, time codes, stage) of a take through
    UsdSkel."""
    stage = Usd.Stage.Open(str(path))
    times = np.arange(stage.GetStartTimeCode(), stage.GetEndTimeCode() + 1)
    return joint_names(stage), joint_world(stage, times)[:, :, 3, :3], times, stage


@pytest.mark.parametrize("name", SKELETONS)
def test_a_converted_take_poses_as_ufbx_evaluates_the_file(name, tmp_path):
    """convert, then UsdSkel's own evaluation of the take we wrote: every joint at every
    frame where ufbx puts that LimbNode, right way up, in the take's unit (1e-5 of the
    figure's height)."""
    path = DATA / name
    out = tmp_path / "take.usdc"
    result = convert(path, None, out)
    paths, got, codes, stage = _usd_positions(out)
    scene = read_fbx_scene(path)
    fps = result.fps
    names, want = ufbx_world(path, codes / fps)
    axes = axis_matrix(scene.settings)
    scale = scene.meters_per_unit / result.meters_per_unit
    height = np.ptp(got[0], axis=0).max()
    seen = 0
    for j, joint in enumerate(paths):               # jointNames: the FBX model names
        match = [k for k, n in enumerate(names) if n == joint]
        if len(match) != 1:
            continue                     # a tip joint (no model), or an ambiguous name
        expect = want[:, match[0], :3, 3] @ axes.T * scale
        np.testing.assert_allclose(got[:, j], expect, atol=1e-5 * height,
                                   err_msg=f"{name}: {joint}")
        seen += 1
    assert seen == len(read_fbx_take(path)[0].bones)


@pytest.mark.parametrize("name", ["maya_game_sausage_7500_binary_wiggle.fbx",
                                  "blender_279_sausage_7400_binary.fbx",
                                  "max_transformed_skin_7500_ascii.fbx"])
def test_a_skinned_mesh_becomes_the_figure_and_deforms_as_ufbx_skins_it(name, tmp_path):
    """The FBX's own skinned mesh is the take's figure (its polygons, its influences per
    vertex, bound at the clusters' bind pose): UsdSkel's skinning of it at every frame puts
    every vertex where ufbx's skinning of the file does (1e-5 of the mesh's size)."""
    from test_blender import _skinned_points
    from pxr import UsdGeom, UsdSkel
    path = DATA / name
    out = tmp_path / "skin.usdc"
    r = convert(path, None, out)
    stage = Usd.Stage.Open(str(out))
    meshes = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    assert len(meshes) == 1
    binding = UsdSkel.BindingAPI(meshes[0])
    scene = read_fbx_scene(path)
    codes = np.arange(stage.GetStartTimeCode(), stage.GetEndTimeCode() + 1)
    got = _skinned_points(stage, codes)
    want = np.array(next(iter(_ufbx(path, codes / r.fps, "--skinned")["meshes"].values())))
    want = want @ axis_matrix(scene.settings).T * (scene.meters_per_unit /
                                                   r.meters_per_unit)
    assert got.shape == want.shape and binding.GetJointIndicesPrimvar().GetElementSize() >= 1
    size = np.ptp(want[0], axis=0).max()
    np.testing.assert_allclose(got, want, atol=1e-5 * size)


def test_joints_that_scale_are_said_not_to_carry_their_scale(tmp_path):
    path = DATA / "maya_game_sausage_7500_binary_deform.fbx"
    r = convert(path, None, tmp_path / "d.usdc")
    assert f"{path}: warning: 3 joints (joint1, joint2, joint3) scale over the take: the " \
           f"take keeps every joint's position and turn, not its scale, so a mesh skinned " \
           f"to them deforms without it" in r.warnings


def test_an_fbx_take_keeps_its_names_rate_unit_and_frames(tmp_path):
    path = DATA / "maya_human_ik_7400_binary.fbx"
    out = tmp_path / "hik.usda"
    r = convert(path, None, out)
    # the stack spans frames 1-120 (its curve nodes hold constant values)
    assert (r.frames, r.joints, r.fps, r.start, r.end) == (120, 62, 24.0, 1.0, 120.0)
    assert r.source_meters_per_unit == 1.0            # UnitScaleFactor 100: metres
    stage = Usd.Stage.Open(str(out))
    data = stage.GetRootLayer().customLayerData["mocap2usd"]
    assert data["fbx"] == path.name and data["fbx_stack"] == "Take 001"
    assert data["fbx_sha256"] and "bvh" not in data and "asf" not in data
    assert joint_names(stage)[0] == "Character1_Hips"
    assert "(animation stack Take 001)" in stage.GetRootLayer().documentation


def test_the_take_option_chooses_a_stack_and_a_missing_one_is_named(tmp_path, capsys):
    path = DATA / "maya_human_ik_7400_binary.fbx"
    assert convert(path, None, tmp_path / "a.usdc", take="Take 001").frames == 120
    out = tmp_path / "b.usdc"
    assert main(["convert", str(path), "-o", str(out), "--take", "Jump"]) == 1
    assert capsys.readouterr().err == f"{path}: no animation stack 'Jump' (stacks: Take 001)\n"
    assert not out.exists() and not list(tmp_path.glob("*.tmp*"))
    assert main(["convert", str(data_path("bvh/mocapbank.bvh")), "-o", str(out), "--take",
                 "Jump"]) == 2
    assert "<take> names an FBX animation stack" in capsys.readouterr().err.replace(
        "--take", "<take>")


def test_a_file_with_no_skeleton_says_what_it_holds(tmp_path, capsys):
    path = DATA / "maya_pivot_offset_7700_binary.fbx"
    out = tmp_path / "x.usdc"
    assert main(["convert", str(path), "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"{path}: no skeleton in this FBX file (no LimbNode models; it "
                          f"holds ")
    assert not out.exists()


def test_an_fbx_given_with_motion_is_told_it_holds_its_own_skeleton(tmp_path, capsys):
    path = DATA / "maya_human_ik_7400_binary.fbx"
    amc = tmp_path / "m.amc"
    amc.write_text(":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 0 0 0 0 0\n")
    out = tmp_path / "x.usdc"
    assert main(["convert", str(path), str(amc), "-o", str(out)]) == 2
    assert capsys.readouterr().err == (f"mocap2usd convert: error: {path}: is an FBX file, "
                                       f"which holds its own skeleton: mocap2usd convert "
                                       f"{path} -o x.usdc\n")


def test_a_truncated_fbx_names_the_byte_and_writes_nothing(tmp_path, capsys):
    src = (DATA / "maya_human_ik_7400_binary.fbx").read_bytes()
    path = tmp_path / "cut.fbx"
    path.write_bytes(src[:len(src) // 2])
    out = tmp_path / "x.usdc"
    assert main(["convert", str(path), "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"{path}: at byte ")
    assert "Traceback" not in err and not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.fbx"]


def test_a_file_without_animation_is_one_frame_of_its_rest_pose(tmp_path):
    path = DATA / "maya_advanced_skinned_pivot_7700_binary.fbx"
    r = convert(path, None, tmp_path / "rest.usdc")
    assert r.frames == 1
    assert [str(w) for w in r.warnings][:1] == [f"{path}: warning: no animation of the skeleton in "
                                            f"stack 'Take 001'; the take is one frame of "
                                            f"the rest pose"]


STILL = """; FBX 7.4.0 project file
GlobalSettings:  {
\tProperties70:  {
\t\tP: "TimeMode", "enum", "", "",6
\t}
}
Objects:  {
\tModel: 1, "Model::Hips", "LimbNode" {
\t}
\tModel: 2, "Model::Knee", "LimbNode" {
\t\tProperties70:  {
\t\t\tP: "Lcl Translation", "Lcl Translation", "", "A",0,-40,0
\t\t}
\t}
\tAnimationStack: 5, "AnimStack::Idle", "" {
\t\tProperties70:  {
\t\t\tP: "LocalStart", "KTime", "Time", "",0
\t\t\tP: "LocalStop", "KTime", "Time", "",46186158000
\t\t}
\t}
\tAnimationLayer: 6, "AnimLayer::Base", "" {
\t}
}
Connections:  {
\tC: "OO",1,0
\tC: "OO",2,1
\tC: "OO",6,5
}
"""


def test_a_stack_that_moves_nothing_keeps_its_span_and_says_so(tmp_path):
    path = tmp_path / "idle.fbx"
    path.write_text(STILL)
    r = convert(path, None, tmp_path / "idle.usdc")
    assert (r.frames, r.fps, r.start, r.end) == (31, 30.0, 0.0, 30.0)
    assert f"{path}: warning: nothing moves the skeleton in stack 'Idle': its 31 frames " \
           f"hold the rest pose" in r.warnings


def test_batch_converts_fbx_takes_beside_the_others(tmp_path):
    from mocap2usd import batch
    lib = tmp_path / "lib"
    (lib / "maya").mkdir(parents=True)
    for name in ("maya_human_ik_7400_binary.fbx", "maya_scale_no_inherit_7700_ascii.fbx"):
        (lib / "maya" / name.replace(".fbx", ".FBX")).write_bytes((DATA / name).read_bytes())
    report = batch(lib, tmp_path / "out", jobs=1, quiet=True)
    assert sorted((t.name, t.status) for t in report.takes) == [
        ("maya/maya_human_ik_7400_binary.FBX", "converted"),
        ("maya/maya_scale_no_inherit_7700_ascii.FBX", "converted")]
    again = batch(lib, tmp_path / "out", jobs=1, quiet=True)
    assert {t.status for t in again.takes} == {"skipped"}


def test_an_fbx_take_reads_as_a_parse_error_with_the_file(tmp_path):
    path = tmp_path / "a.fbx"
    path.write_text("; FBX 7.4.0 project file\nObjects:  {\n}\n")
    with pytest.raises(ParseError) as e:
        read_fbx_take(path)
    assert str(e.value) == f"{path}: no skeleton in this FBX file (no LimbNode models; it " \
                           f"holds no models)"


#: The start of a Blender script (argv: BVH, FBX, JSON out) that imports a BVH take: one BVH
#: frame a scene frame at exactly 30 fps (Blender would take 0.033333 s as 30.0003), in
#: centimetres as the takes are; ``arm`` its armature.
BLENDER_BVH = r"""
import sys, json, bpy
bvh, fbx, dump = sys.argv[-3:]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = 30, 1.0
bpy.ops.import_anim.bvh(filepath=bvh, update_scene_fps=False, update_scene_duration=True,
                        global_scale=0.01)
arm = bpy.context.active_object
"""
#: Its end: Blender's FBX exporter, then a fresh scene.
BLENDER_FBX_OUT = r"""
bpy.ops.export_scene.fbx(filepath=fbx, use_selection=False, add_leaf_bones=False,
                         bake_anim=True, bake_anim_use_nla_strips=False,
                         bake_anim_use_all_actions=False)
bpy.ops.wm.read_factory_settings(use_empty=True)
"""

BLENDER_ROUND = BLENDER_BVH + BLENDER_FBX_OUT + r"""
bpy.ops.import_scene.fbx(filepath=fbx)
arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
scene = bpy.context.scene
action = arm.animation_data.action
first, last = (int(round(v)) for v in action.frame_range)
heads = {}
for f in range(first, last + 1):
    scene.frame_set(f)
    heads[f] = {pb.name: list(arm.matrix_world @ pb.head) for pb in arm.pose.bones}
json.dump({"fps": scene.render.fps / scene.render.fps_base, "heads": heads},
          open(dump, "w"))
"""


@pytest.mark.blender
@pytest.mark.parametrize("bvh", ["bvh/mixamo-freebvh.bvh", "bvh/mocapbank.bvh"])
def test_a_blender_fbx_export_converts_to_what_blenders_fbx_importer_shows(bvh, tmp_path):
    """A shared BVH take through Blender's BVH importer and FBX exporter (a Mixamo-named
    skeleton among them): our take of that FBX, evaluated by UsdSkel, puts every bone at
    every frame where Blender's own FBX importer poses it (1e-5 of the figure's height),
    at Blender's rate, right way up."""
    from test_blender import run_blender_script, to_blender
    fbx, dump = tmp_path / "take.fbx", tmp_path / "heads.json"
    run_blender_script(BLENDER_ROUND, [data_path(bvh), fbx, dump], tmp_path)
    blender = json.loads(dump.read_text())
    out = tmp_path / "take.usdc"
    r = convert(fbx, None, out)
    assert r.fps == pytest.approx(blender["fps"])
    paths, got, codes, stage = _usd_positions(out)
    frames = sorted(int(f) for f in blender["heads"])
    assert len(frames) == len(codes)
    world = to_blender(got, r.meters_per_unit)
    height = np.ptp(world[0], axis=0).max()
    names = set(blender["heads"][str(frames[0])])
    checked = 0
    for j, name in enumerate(paths):                # jointNames: the FBX model names
        if name not in names:
            continue
        want = np.array([blender["heads"][str(f)][name] for f in frames])
        np.testing.assert_allclose(world[:, j], want, atol=1e-5 * height, err_msg=name)
        checked += 1
    assert checked == len(names)
    assert "mixamorig:Hips" in paths or "mixamo" not in bvh


V6 = """; FBX 6.1.0 project file
FBXHeaderExtension:  {
\tFBXVersion: 6100
}
Objects:  {
\tModel: "Model::Hips", "Limb" {
\t}
}
Connections:  {
\tConnect: "OO", "Model::Hips", "Model::Scene"
}
Takes:  {
\tTake: "Take 001" {
\t\tModel: "Model::Hips" {
\t\t\tChannel: "Transform" {
\t\t\t\tChannel: "T" {
\t\t\t\t\tChannel: "X" {
\t\t\t\t\t\tKeyCount: 2
\t\t\t\t\t\tKey: 0,0,L,46186158000,1,L
\t\t\t\t\t}
\t\t\t\t}
\t\t\t}
\t\t}
\t}
}
"""


def test_an_fbx_6_take_converts_from_its_takes_section(tmp_path):
    """The FBX 6 Takes section's keys move the skeleton as a 7.x stack's do: the root
    goes from 0 to 1 (linear) over its second, at the FBX default of 30 fps (the file
    states none); without keys the skeleton converts as its rest pose."""
    path = tmp_path / "old.fbx"
    path.write_text(V6)
    out = tmp_path / "old.usdc"
    r = convert(path, None, out)
    assert (r.frames, r.start, r.end, r.fps) == (31, 0.0, 30.0, 30.0)
    skel, motion = read_fbx_take(path)
    assert skel.header["stack"] == "Take 001" and skel.header["stacks"] == ["Take 001"]
    names, got, codes, stage = _usd_positions(out)
    unit = 0.01 / r.meters_per_unit                 # the file's centimetres, in the take's
    np.testing.assert_allclose(got[[0, 15, 30], names.index("Hips"), 0],
                               np.array([0.0, 0.5, 1.0]) * unit, atol=1e-9)
    path.write_text(V6.replace("KeyCount: 2", "KeyCount: 0").replace(
        "Key: 0,0,L,46186158000,1,L", ""))
    assert convert(path, None, tmp_path / "rest.usdc").frames == 1


@pytest.mark.parametrize("keys, says", [
    ("0,0,X,46186158000,1,L", "Hips TX: key 1 of 2: interpolation 'X' is not L, C or U"),
    ("0,0,U,p,1,2,n,46186158000,1,L", "Hips TX: key 1 of 2: cubic slope mode 'p' is not "
                                      "one mocap2usd reads (it reads 's', 'b' and 'a')"),
    ("0,0,U,s,0,0,z,46186158000,1,L", "Hips TX: key 1 of 2: weight mode 'z' is not one of "
                                      "n, c, a, r, l"),
    ("0,0,L", "Hips TX: key 2 of 2: the key list ends early (3 values for 2 keys)"),
    ("0,0,L,46186158000,1,L,7", "Hips TX: 1 values after its 2 keys (KeyCount says 2)"),
    ("46186158000,0,L,0,1,L", "Hips TX: the key times go backwards"),
    ("0,zero,L,46186158000,1,L", "Hips TX: key 1 of 2: expected a number, found 'zero'"),
])
def test_a_wrong_fbx_6_key_list_is_refused_at_its_line(keys, says, tmp_path, capsys):
    path = tmp_path / "bad.fbx"
    path.write_text(V6.replace("Key: 0,0,L,46186158000,1,L", f"Key: {keys}"))
    line = V6.splitlines().index("\t\t\t\t\t\tKey: 0,0,L,46186158000,1,L") + 1
    out = tmp_path / "bad.usdc"
    assert main(["convert", str(path), "-o", str(out)]) == 1
    assert capsys.readouterr().err == f"{path}:{line}: Model::{says}\n"
    assert not out.exists()


SKIN = """; FBX 7.4.0 project file
Objects:  {
\tModel: 1, "Model::Hips", "LimbNode" {
\t}
\tModel: 2, "Model::Knee", "LimbNode" {
\t\tProperties70:  {
\t\t\tP: "Lcl Translation", "Lcl Translation", "", "A",0,-40,0
\t\t}
\t}
\tModel: 3, "Model::Body", "Mesh" {
\t}
\tGeometry: 4, "Geometry::", "Mesh" {
\t\tVertices: *VN {
\t\t\ta: VERTS
\t\t}
\t\tPolygonVertexIndex: *3 {
\t\t\ta: 0,1,-3
\t\t}
\t}
\tDeformer: 5, "Deformer::", "Skin" {
\t}
\tDeformer: 6, "SubDeformer::", "Cluster" {
\t\tIndexes: *3 {
\t\t\ta: 0,1,2
\t\t}
\t\tWeights: *3 {
\t\t\ta: 1,1,1
\t\t}
\t\tTransform: *16 {
\t\t\ta: 1,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1
\t\t}
\t\tTransformLink: *16 {
\t\t\ta: LINK
\t\t}
\t}
}
Connections:  {
\tC: "OO",1,0
\tC: "OO",2,1
\tC: "OO",3,0
\tC: "OO",4,3
\tC: "OO",5,4
\tC: "OO",6,5
\tC: "OO",1,6
}
"""


def _skin(verts="0,0,0,1,0,0,0,1,0", link="1,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1"):
    n = len(verts.split(","))
    return SKIN.replace("VN", str(n)).replace("VERTS", verts).replace("LINK", link)


def test_a_small_skinned_file_converts_with_its_mesh_and_bad_skins_are_named(tmp_path):
    path = tmp_path / "skin.fbx"
    path.write_text(_skin())
    skel, _ = read_fbx_take(path)
    assert skel.figure.points.shape == (3, 3) and skel.figure.names == ["Body"]
    assert skel.figure.joints[:, 0].tolist() == [0, 0, 0]
    # a bind matrix that is no transform: the cluster is left out, with a warning
    path.write_text(_skin(link="0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,1"))
    skel, _ = read_fbx_take(path)
    assert skel.figure is None
    assert any("its bind matrices are not a transform; left out" in w for w in skel.warnings)
    # vertices that are not whole triples: a located error
    path.write_text(_skin(verts="0,0,0,1"))
    with pytest.raises(ParseError) as e:
        read_fbx_take(path)
    assert "its Vertices are not whole x, y, z triples of numbers" in str(e.value)


def test_inspect_lists_an_fbx_6_files_takes_with_their_span(capsys):
    """An FBX 6 file's takes are its stacks: inspect lists them with their LocalTime."""
    path = DATA / "maya_game_sausage_6100_binary_wiggle.fbx"
    assert main(["inspect", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["format"] == "FBX 6100 binary" and info["fps"] == 24.0
    assert [s["name"] for s in info["stacks"]] == ["wiggle"]
    assert abs(info["stacks"][0]["start"] - 1 / 24) < 1e-9
    assert abs(info["stacks"][0]["end"] - 20 / 24) < 1e-9


def test_an_override_layer_replaces_and_a_passthrough_one_blends_by_its_weight():
    from mocap2usd.read.fbx_anim import _constant
    from mocap2usd.read.fbx_take import _blend
    base = np.array([[2.0, 2.0, 2.0]])

    def blended(prop, mode, weight, value, **more):
        layer = {"props": {"BlendMode": [mode], "Weight": [weight], **more}, "weight": None}
        return _blend(prop, base, [(layer, [_constant(value)] * 3)], [0.0], "XYZ")[0, 0]
    # MotionBuilder's and Maya's override is opaque: its weight does not let the base through
    assert blended("Lcl Translation", 1, 50.0, 8.0) == 8.0
    assert blended("Lcl Translation", 2, 50.0, 8.0) == 5.0          # passthrough: half way
    assert blended("Lcl Translation", 0, 50.0, 8.0) == 6.0          # additive: half of it
    assert blended("Lcl Translation", 2, 150.0, 8.0) == 8.0         # weights clamp to 100
    # scales blend geometrically (ScaleAccumulationMode 0) or as numbers (1)
    assert blended("Lcl Scaling", 2, 50.0, 8.0) == pytest.approx(4.0)
    assert blended("Lcl Scaling", 2, 50.0, 8.0, ScaleAccumulationMode=[1]) == 5.0
    assert blended("Lcl Scaling", 0, 50.0, 4.0) == pytest.approx(4.0)   # 2 · 4^0.5
