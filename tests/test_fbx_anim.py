"""FBX animation: curves evaluated by hand-worked cases of each interpolation, and a whole
animated armature against Blender's own pose through its FBX exporter."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mocap2usd.errors import ParseError
from mocap2usd.read.fbx_anim import (KTIME_PER_SECOND, FbxCurve, evaluate, frame_rate,
                                     model_curves, stacks)
from mocap2usd.read.fbx_take import world_transforms
from mocap2usd.read.fbx_scene import axis_matrix, read_fbx_scene


def _curve(modes, right=None, left=None):
    times = np.array([0.0, 1.0, 3.0])
    return FbxCurve(times, np.array([0.0, 10.0, 4.0]), np.array(modes),
                    np.array(right or [0.0] * 3), np.array(left or [0.0] * 3))


def test_each_interpolation_is_evaluated_as_fbx_defines_it():
    t = [-1.0, 0.0, 0.5, 1.0, 2.0, 3.0, 9.0]
    assert evaluate(_curve(["linear"] * 3), t).tolist() == [0, 0, 5, 10, 7, 4, 4]
    assert evaluate(_curve(["constant"] * 3), t).tolist() == [0, 0, 0, 10, 10, 4, 4]
    assert evaluate(_curve(["next"] * 3), t).tolist() == [0, 0, 10, 10, 4, 4, 4]
    # cubic Hermite: the slopes are per second, scaled by each span's length
    cubic = _curve(["cubic"] * 3, right=[20.0, 0.0, 0.0], left=[0.0, -6.0, 0.0])
    got = evaluate(cubic, [0.5, 2.0])
    u, m0, m1 = 0.5, 20.0, 0.0
    want0 = (2 * u**3 - 3 * u**2 + 1) * 0 + (u**3 - 2 * u**2 + u) * m0 + \
        (-2 * u**3 + 3 * u**2) * 10 + (u**3 - u**2) * m1
    m0, m1 = 0.0 * 2, -6.0 * 2
    want1 = (2 * u**3 - 3 * u**2 + 1) * 10 + (u**3 - 2 * u**2 + u) * m0 + \
        (-2 * u**3 + 3 * u**2) * 4 + (u**3 - u**2) * m1
    np.testing.assert_allclose(got, [want0, want1])


def test_each_extrapolation_continues_the_curve_as_its_mode_says():
    """Keys 0 → 10 over 1 s then 10 → 4 by 3 s (linear): before 0 and after 3 s."""
    from dataclasses import replace
    base = _curve(["linear"] * 3)
    after = [3.5, 4.0, 5.0, 6.5, 9.0]
    before = [-0.5, -1.0, -2.5, -3.0, -4.0]
    def post(mode, count=-1):
        return evaluate(replace(base, post=(mode, count)), after).tolist()
    def pre(mode, count=-1):
        return evaluate(replace(base, pre=(mode, count)), before).tolist()
    assert post("C") == [4, 4, 4, 4, 4] and pre("C") == [0, 0, 0, 0, 0]
    # repeat: the 3 s cycle again (3.5 s is 0.5 s into it; 9 s starts a cycle)
    assert post("R") == [5, 10, 7, 5, 0]
    assert pre("R") == [5.5, 7, 5, 4, 7]        # -0.5 s is 2.5 s into the cycle before
    # repeat relative: each cycle offset by the curve's change (+4 a cycle)
    assert post("A") == [9, 14, 11, 13, 12]
    assert pre("A") == [1.5, 3, 1, -4, -1]
    # mirror: the cycle backwards from the end it meets, then forwards again
    assert post("M") == [5.5, 7, 10, 5, 4]
    assert pre("M") == [5, 10, 5.5, 4, 7]
    # slope: the end key's tangent (the last and first spans' here)
    assert post("K") == [2.5, 1, -2, -6.5, -14]
    assert pre("K") == [-5, -10, -25, -30, -40]
    # a repetition count: past it, the end of the last repetition holds
    assert post("R", 1) == [5, 10, 7, 4, 4]
    assert post("R", 0) == [4, 4, 4, 4, 4]


SCENE = """; FBX 7.4.0 project file
GlobalSettings:  {
\tProperties70:  {
\t\tP: "TimeMode", "enum", "", "",14
\t\tP: "CustomFrameRate", "double", "Number", "",90
\t}
}
Objects:  {
\tModel: 1, "Model::Hips", "LimbNode" {
\t}
\tAnimationStack: 10, "AnimStack::Walk", "" {
\t}
\tAnimationStack: 11, "AnimStack::Run", "" {
\t}
\tAnimationLayer: 20, "AnimLayer::Base", "" {
\t}
\tAnimationCurveNode: 30, "AnimCurveNode::T", "" {
\t}
\tAnimationCurve: 40, "AnimCurve::", "" {
\t\tKeyTime: *2 {
\t\t\ta: 0,KT
\t\t}
\t\tKeyValueFloat: *2 {
\t\t\ta: 1,3
\t\t}
\t\tKeyAttrFlags: *1 {
\t\t\ta: 260
\t\t}
\t\tKeyAttrDataFloat: *4 {
\t\t\ta: 0,0,0,0
\t\t}
\t\tKeyAttrRefCount: *1 {
\t\t\ta: 2
\t\t}
\t}
}
Connections:  {
\tC: "OO",1,0
\tC: "OO",20,10
\tC: "OO",30,20
\tC: "OP",30,1, "Lcl Translation"
\tC: "OP",40,30, "d|Y"
}
""".replace("KT", str(KTIME_PER_SECOND))


def test_a_scenes_stacks_curves_and_rate_are_found(tmp_path):
    path = tmp_path / "a.fbx"
    path.write_text(SCENE)
    scene = read_fbx_scene(path)
    assert frame_rate(scene) == 90.0
    assert stacks(scene) == [(10, "Walk"), (11, "Run")]
    curves = model_curves(scene)
    x, y, z = curves[1]["Lcl Translation"]
    assert x is None and z is None and y.mode_names == ["linear", "linear"]   # 260: 0x104
    world = world_transforms(scene, curves, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(world[1][:, 1, 3], [1, 2, 3])
    assert model_curves(scene, "Run") == {}              # the second stack has no layer
    with pytest.raises(ParseError) as e:
        model_curves(scene, "Jump")
    assert str(e.value) == f"{path}: no animation stack 'Jump' (stacks: Walk, Run)"


def test_a_curve_whose_times_go_backwards_is_refused(tmp_path):
    path = tmp_path / "b.fbx"
    path.write_text(SCENE.replace(f"a: 0,{KTIME_PER_SECOND}", f"a: {KTIME_PER_SECOND},0"))
    with pytest.raises(ParseError) as e:
        model_curves(read_fbx_scene(path))
    assert "an AnimationCurve's key times go backwards" in str(e.value)


BLENDER = r"""
import sys, json, bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.object.armature_add(location=(0.1, 0.2, 0.3))
arm = bpy.context.active_object
arm.name = "rig"
bpy.ops.object.mode_set(mode="EDIT")
eb = arm.data.edit_bones
b = eb.new("shin"); b.head, b.tail, b.parent = (0, 0, 1), (0, 0.2, 0.1), eb["Bone"]
c = eb.new("foot"); c.head, c.tail, c.parent = (0, 0.2, 0.1), (0, 0.5, 0.0), b
bpy.ops.object.mode_set(mode="POSE")
for name, k in (("shin", 1.0), ("foot", -0.7), ("Bone", 0.3)):
    pb = arm.pose.bones[name]; pb.rotation_mode = "XYZ"
    for f, a in ((1, 0.0), (7, 0.6), (13, 0.1), (20, -0.4)):
        pb.rotation_euler = (a * k, a / 2, a * k / 3); pb.keyframe_insert("rotation_euler", frame=f)
    if name == "Bone":
        for f, z in ((1, 0.0), (10, 0.3), (20, 0.1)):
            pb.location = (0.05 * f / 20, 0, z); pb.keyframe_insert("location", frame=f)
bpy.ops.object.mode_set(mode="OBJECT")
scene = bpy.context.scene; scene.frame_start, scene.frame_end = 1, 20; scene.render.fps = 30
heads = {}
for f in range(1, 21):
    scene.frame_set(f)
    heads[f] = {pb.name: list(arm.matrix_world @ pb.head) for pb in arm.pose.bones}
bpy.ops.export_scene.fbx(filepath=sys.argv[-2], use_selection=False, add_leaf_bones=False,
                         bake_anim=True)
json.dump(heads, open(sys.argv[-1], "w"))
"""


@pytest.mark.blender
def test_an_animated_armature_through_blenders_fbx_exporter_poses_as_blender_did(tmp_path):
    """Three bones keyed in rotation and location, exported by Blender: every bone's world
    position at every frame, from the file's curves and transforms, is the pose head
    Blender computed (to a micrometre)."""
    from test_blender import run_blender_script
    fbx, heads = tmp_path / "anim.fbx", tmp_path / "heads.json"
    run_blender_script(BLENDER, [fbx, heads], tmp_path)
    want = json.loads(heads.read_text())
    scene = read_fbx_scene(fbx)
    fps = frame_rate(scene)
    assert fps == 30.0 and len(stacks(scene)) == 1
    frames = range(1, 21)
    world = world_transforms(scene, model_curves(scene), [(f - 1) / fps for f in frames])
    axes = axis_matrix(scene.settings)
    limbs = [m for m in scene.models.values() if m.kind == "LimbNode"]
    assert sorted(m.name for m in limbs) == ["Bone", "foot", "shin"]
    for m in limbs:
        got = world[m.id][:, :3, 3] @ axes.T * scene.meters_per_unit
        exp = np.array([[want[str(f)][m.name][0], want[str(f)][m.name][2],
                         -want[str(f)][m.name][1]] for f in frames])
        np.testing.assert_allclose(got, exp, atol=1e-6, err_msg=m.name)


def test_auto_keys_take_the_slope_between_their_neighbours_flat_at_peaks_and_ends():
    from mocap2usd.read.fbx_anim import auto_slopes
    t = np.array([0.0, 1.0, 2.0, 4.0, 5.0])
    v = np.array([0.0, 1.0, 3.0, 1.0, 2.0])
    auto = np.array([True, True, True, False, True])
    right, left = auto_slopes(t, v, auto, np.full(5, 9.0), np.full(5, 7.0))
    # key 1 rises between 0 and 3 over 2 s; key 2 is a peak; the ends are flat; key 3
    # keeps its own stored slopes
    np.testing.assert_array_equal(right, [0.0, 1.5, 0.0, 9.0, 0.0])
    np.testing.assert_array_equal(left, [1.5, 0.0, 7.0, 0.0, 7.0])
    assert right.dtype == left.dtype == np.float32
