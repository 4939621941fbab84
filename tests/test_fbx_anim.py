"""FBX animation: curves evaluated by hand-worked cases of each interpolation and tangent
kind, every transform curve of the ufbx corpus against the ufbx library's evaluation, and a
whole animated armature against Blender's own pose through its FBX exporter."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys

import numpy as np
import pytest

from mocap2usd.errors import ParseError
from mocap2usd.read.fbx_anim import (KTIME_PER_SECOND, FbxCurve, evaluate, frame_rate,
                                     model_curves, stacks)
from mocap2usd.read.fbx_take import _channels, stack_curves, world_transforms
from mocap2usd.read.fbx_scene import axis_matrix, read_fbx_scene
from mocap2usd.read import fbx6_takes

from conftest import ROOT

CURVES = ROOT / "tests" / "fbx" / "ufbx_curves.py"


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



def _slopes(flags, stored=None, times=(0.0, 1.0, 3.0), values=(0.0, 10.0, 4.0)):
    """(right, left) key_slopes gives three keys all of ``flags`` with stored data
    ``stored`` (K, 4)."""
    from mocap2usd.read.fbx_anim import key_slopes
    k = len(times)
    data = np.zeros((k, 4), np.float32) if stored is None else np.array(stored, np.float32)
    right, left, _, _ = key_slopes(np.array(times), np.array(values), np.full(k, flags), data)
    return right, left


def test_tcb_keys_take_tension_continuity_and_bias_over_their_neighbours_slopes():
    # slopes to the neighbours: 10 in, -3 out; a middle key halves their sum (Catmull-Rom),
    # an end key takes its one side whole; tension 0.5 halves the middle key's
    right, left = _slopes(0x208)
    np.testing.assert_allclose(right, [10.0, 3.5, -3.0])
    np.testing.assert_allclose(left, [3.5, -3.0, 0.0])
    right, left = _slopes(0x208, [[0, 0, 0, 0], [0.5, 0, 0, 0], [0, 0, 0, 0]])
    np.testing.assert_allclose([right[1], left[0]], [1.75, 1.75])
    # bias 1 leans wholly on the incoming side, continuity 1 breaks the two sides apart
    right, left = _slopes(0x208, [[0, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 0]])
    np.testing.assert_allclose([right[1], left[0]], [10.0, 10.0])
    right, left = _slopes(0x208, [[0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0]])
    np.testing.assert_allclose([left[0], right[1]], [-3.0, 10.0])


def test_auto_keys_blend_their_one_sided_slopes_and_lean_by_their_bias():
    # not time independent: half the slope across (4/3), half the one-sided slopes
    # weighted by where the key falls (10·2/3 - 3·1/3): 3.5
    right, left = _slopes(0x108)
    assert right[1] == left[0] == np.float32(3.5)
    # a bias of 50 % (stored as the key's right slope) leans half way to the outgoing side
    right, left = _slopes(0x108, [[0, 0, 0, 0], [50, 0, 0, 0], [0, 0, 0, 0]])
    assert right[1] == np.float32(0.25)
    # time independent: the slope across; clamped progressively: no steeper than reaches
    # the nearer neighbour within its 1/3 handle (1 over 1/3 s)
    right, left = _slopes(0x2108, times=(0.0, 1.0, 2.0), values=(0.0, 1.0, 10.0))
    assert right[1] == np.float32(5.0)
    right, left = _slopes(0x6108, times=(0.0, 1.0, 2.0), values=(0.0, 1.0, 10.0))
    assert right[1] == left[0] == np.float32(3.0)
    # clamped: flat beside a neighbour of the same value
    right, left = _slopes(0x1108, values=(10.0, 10.0, 4.0))
    assert right[1] == left[0] == 0.0
    # ends take the slope to their one neighbour (flat when clamped progressively)
    right, left = _slopes(0x2108)
    np.testing.assert_allclose([right[0], left[1]], [10.0, -3.0])
    right, left = _slopes(0x6108)
    assert right[0] == left[1] == 0.0


def test_user_keys_keep_their_stored_slopes_and_plain_keys_their_line():
    stored = [[7, 8, 0, 0], [1, 2, 0, 0], [5, 6, 0, 0]]
    right, left = _slopes(0x408, stored)
    np.testing.assert_array_equal(right, [7, 1, 5])
    np.testing.assert_array_equal(left, [8, 2, 6])
    right, left = _slopes(0x4, stored)
    np.testing.assert_allclose(right, [10.0, -3.0, 0.0])
    right, left = _slopes(0x2, stored)
    np.testing.assert_array_equal(right, [0, 0, 0])

# --- the ufbx corpus ---------------------------------------------------------------------------

def _our_transform_curves(scene) -> list:
    """Every channel curve of every stack (or FBX 6 take) that animates a model's
    ``Lcl Translation/Rotation/Scaling``, its layers' included."""
    if scene.document.node("Takes") is not None and fbx6_takes.takes(scene):
        names = [name for name, *_ in fbx6_takes.takes(scene)]
    else:
        names = [sid for sid, _ in stacks(scene)]
    out = []
    for name in names:
        for props in stack_curves(scene, name).values():
            for prop, entry in props.items():
                if prop.startswith("Lcl "):
                    out += [c for c in _channels(entry) if c is not None and len(c.times) > 1]
    return out


def test_every_transform_curve_of_the_ufbx_corpus_is_where_ufbx_evaluates_it(ufbx_files):
    """Maya, 3ds Max, MotionBuilder and Blender curves, FBX 6 and 7: constant, linear and
    cubic keys with user, broken, auto (clamped, time independent, clamped progressively,
    biased, weighted, with velocity) and TCB tangents, between every pair of keys, to 1e-5
    of the curve's range (and float32 resolution of its values)."""
    if importlib.util.find_spec("ufbx") is None:
        pytest.skip("the ufbx bindings are not installed (pip install ufbx)")
    real = [f for f in ufbx_files if not f.name.startswith("fuzz") and "_fail" not in f.name]
    run = subprocess.run([sys.executable, str(CURVES), *map(str, real)], capture_output=True,
                         text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    judged = json.loads(run.stdout)
    files = curves = 0
    kinds = set()
    for path in real:
        theirs = judged[str(path)]
        if not theirs:
            continue
        try:
            scene = read_fbx_scene(path)
        except ParseError:
            continue                      # refused, and said where (test_fbx_read)
        ours = _our_transform_curves(scene)
        if not ours:
            continue
        files += 1
        for want in theirs:
            times, values = np.array(want["times"]), np.array(want["values"])
            match = [c for c in ours if len(c.times) == len(times) and
                     np.allclose(c.times, times, atol=1e-9) and
                     np.allclose(c.values, values, rtol=1e-6, atol=1e-6)]
            if not match:
                continue                  # a curve of another property
            expect = np.array(want["want"])
            # curves with the same keys (a baked take's still channels): the closest
            best = min(match, key=lambda c: np.abs(evaluate(c, want["at"]) - expect).max())
            size = max(np.ptp(np.concatenate([values, expect])), 1e-3)
            np.testing.assert_allclose(evaluate(best, want["at"]), expect, rtol=1e-6,
                                       atol=1e-5 * size,
                                       err_msg=f"{path.name}: a curve of {len(times)} keys")
            kinds.update(int(m) for m in best.mode)
            curves += 1
    assert files >= 150 and curves >= 1500 and kinds == {0, 1, 2, 3}, (files, curves, kinds)
