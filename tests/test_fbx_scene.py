"""FBX scenes: models, their hierarchy and their transforms at rest, checked by hand-worked
cases of the FBX transform model and against Blender's own armature through its FBX
exporter."""

from __future__ import annotations

import json
import os
import subprocess

import numpy as np
import pytest

from mocap2usd.errors import ParseError
from mocap2usd.read.fbx_scene import (FbxModel, axis_matrix, euler_matrix, local_matrix,
                                      read_fbx_scene)


def _rz(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def _rx(deg):
    a = np.radians(deg)
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def _ry(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def test_euler_order_xyz_turns_about_x_first():
    angles = (10.0, 20.0, 30.0)
    np.testing.assert_allclose(euler_matrix(angles, "XYZ"), _rz(30) @ _ry(20) @ _rx(10),
                               atol=1e-12)
    np.testing.assert_allclose(euler_matrix(angles, "ZXY"), _ry(20) @ _rx(10) @ _rz(30),
                               atol=1e-12)


def _model(**props):
    props = {k.replace("_", " "): list(v) if isinstance(v, tuple) else [v]
             for k, v in props.items()}
    return FbxModel(1, "m", "LimbNode", props, stated=frozenset(props))


def test_a_rotation_pivot_turns_the_model_about_itself():
    m = _model(Lcl_Rotation=(0.0, 0.0, 90.0), RotationPivot=(1.0, 0.0, 0.0))
    np.testing.assert_allclose(local_matrix(m) @ [0, 0, 0, 1], [1, -1, 0, 1], atol=1e-12)


def test_pre_and_post_rotation_wrap_the_rotation_unless_the_model_turns_rotation_off():
    m = _model(Lcl_Rotation=(0.0, 0.0, 30.0), PreRotation=(90.0, 0.0, 0.0),
               PostRotation=(0.0, 45.0, 0.0), RotationOrder=4, Lcl_Translation=(1.0, 2.0, 3.0))
    want = _rx(90) @ euler_matrix((0, 0, 30), "ZXY") @ _ry(45).T
    np.testing.assert_allclose(local_matrix(m)[:3, :3], want, atol=1e-12)
    np.testing.assert_allclose(local_matrix(m)[:3, 3], [1, 2, 3])
    m.props["RotationActive"] = [0]           # a template's 0 does not turn it off
    np.testing.assert_allclose(local_matrix(m)[:3, :3], want, atol=1e-12)
    m.stated |= {"RotationActive"}            # the model's own 0: no pre/post, XYZ order
    np.testing.assert_allclose(local_matrix(m)[:3, :3], _rz(30), atol=1e-12)


def test_scaling_pivot_and_offset_move_the_scaled_model():
    m = _model(Lcl_Scaling=(2.0, 2.0, 2.0), ScalingPivot=(1.0, 0.0, 0.0),
               ScalingOffset=(0.0, 5.0, 0.0))
    np.testing.assert_allclose(local_matrix(m) @ [0, 0, 0, 1], [-1, 5, 0, 1])


def test_a_z_up_files_axes_become_y_up():
    z_up = {"UpAxis": [2], "UpAxisSign": [1], "FrontAxis": [1], "FrontAxisSign": [-1],
            "CoordAxis": [0], "CoordAxisSign": [1]}
    a = axis_matrix(z_up)
    np.testing.assert_allclose(a @ [0, 0, 1], [0, 1, 0])
    np.testing.assert_allclose(a @ [0, -1, 0], [0, 0, 1])
    assert np.isclose(np.linalg.det(a), 1.0)
    np.testing.assert_allclose(axis_matrix({}), np.eye(3))


SCENE = """; FBX 7.4.0 project file
Definitions:  {
\tObjectType: "Model" {
\t\tPropertyTemplate: "FbxNode" {
\t\t\tProperties70:  {
\t\t\t\tP: "RotationActive", "bool", "", "",0
\t\t\t}
\t\t}
\t}
}
GlobalSettings:  {
\tProperties70:  {
\t\tP: "UnitScaleFactor", "double", "Number", "",2.54
\t}
}
Objects:  {
\tModel: 1, "Model::Hips", "LimbNode" {
\t\tProperties70:  {
\t\t\tP: "Lcl Translation", "Lcl Translation", "", "A",0,100,0
\t\t\tP: "PreRotation", "Vector3D", "Vector", "",0,0,90
\t\t}
\t}
\tModel: 2, "Model::Knee", "LimbNode" {
\t\tProperties70:  {
\t\t\tP: "RotationActive", "bool", "", "",1
\t\t\tP: "Lcl Translation", "Lcl Translation", "", "A",10,0,0
\t\t}
\t}
}
Connections:  {
\tC: "OO",1,0
\tC: "OO",2,1
}
"""


def test_a_scene_reads_its_hierarchy_templates_and_unit(tmp_path):
    path = tmp_path / "s.fbx"
    path.write_text(SCENE)
    scene = read_fbx_scene(path)
    assert scene.roots == [1] and scene.models[1].children == [2]
    assert scene.models[2].parent == 1 and scene.models[2].name == "Knee"
    assert scene.meters_per_unit == pytest.approx(0.0254)
    # the template's RotationActive 0 does not turn Hips' PreRotation off (only a model's
    # own value does: the FBX SDK's reading, as ufbx's generated cases hold it; Blender's
    # importer takes the template's)
    world = scene.world_matrices()
    np.testing.assert_allclose(world[2][:3, 3], [0, 110, 0], atol=1e-12)


def test_parents_in_a_cycle_are_refused(tmp_path):
    path = tmp_path / "s.fbx"
    path.write_text(SCENE.replace('\tC: "OO",1,0\n', '\tC: "OO",1,2\n'))
    with pytest.raises(ParseError) as e:
        read_fbx_scene(path)
    assert "is in a cycle of parents" in str(e.value)


def test_files_older_than_6100_are_refused_saying_so(tmp_path):
    path = tmp_path / "old.fbx"
    path.write_text("; FBX 5.8.0 project file\nFBXHeaderExtension:  {\n}\n")
    with pytest.raises(ParseError) as e:
        read_fbx_scene(path)
    assert str(e.value) == (f"{path}: FBX 5800: files older than 6.1 (6100) lay out their "
                            f"scene another way; export it again as FBX 6.1 or later")


BLENDER = r"""
import sys, json, bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.object.armature_add(location=(0.3, -0.2, 0.5))
arm = bpy.context.active_object
arm.name = "rig"
arm.rotation_euler = (0.2, 0.1, 0.7)
bpy.ops.object.mode_set(mode="EDIT")
eb = arm.data.edit_bones
b = eb.new("shin"); b.head, b.tail, b.parent = (0, 0.1, 1), (0.2, 0.3, 0.1), eb["Bone"]
c = eb.new("foot"); c.head, c.tail, c.parent = (0.2, 0.3, 0.1), (0.2, 0.6, 0.0), b
c.roll = 0.4
bpy.ops.object.mode_set(mode="OBJECT")
heads = {bn.name: list(arm.matrix_world @ bn.head_local) for bn in arm.data.bones}
bpy.ops.export_scene.fbx(filepath=sys.argv[-2], use_selection=False, add_leaf_bones=False,
                         bake_anim=False)
json.dump(heads, open(sys.argv[-1], "w"))
"""


@pytest.mark.blender
def test_blenders_armature_through_its_fbx_exporter_has_its_bone_heads(tmp_path):
    """An armature turned and moved as an object, bones with parents and a roll: each
    LimbNode's world position at rest, in metres and Y up, is the bone's head in Blender."""
    from test_blender import run_blender_script
    fbx, heads = tmp_path / "rig.fbx", tmp_path / "heads.json"
    run_blender_script(BLENDER, [fbx, heads], tmp_path)
    want = json.loads(heads.read_text())
    scene = read_fbx_scene(fbx)
    world, axes = scene.world_matrices(), axis_matrix(scene.settings)
    limbs = {m.name: m.id for m in scene.models.values() if m.kind == "LimbNode"}
    assert sorted(limbs) == sorted(want)
    for name, mid in limbs.items():
        got = axes @ world[mid][:3, 3] * scene.meters_per_unit
        x, y, z = want[name]                                   # Blender: Z up
        np.testing.assert_allclose(got, [x, z, -y], atol=1e-5, err_msg=name)


def test_every_scene_of_the_ufbx_corpus_reads(tmp_path):
    from conftest import _ufbx_data
    found = _ufbx_data()
    if found is None:
        pytest.skip("the ufbx test corpus is not here (fetch github:ufbx/ufbx, or set "
                    "MOCAP2USD_UFBX_DATA to its data/ folder)")
    names = subprocess.run(["git", "-C", str(found), "ls-tree", "-r", "--name-only", "HEAD",
                            "data/"], capture_output=True, text=True).stdout.split() \
        if (found / "HEAD").exists() or (found / ".git").exists() or found.name == "repo" \
        else []
    if not names:
        pytest.skip("the ufbx corpus is a folder, not a git mirror; covered by test_fbx_read")
    checked = 0
    for name in names:
        if not name.endswith(".fbx") or "fuzz" in name or "_fail" in name:
            continue
        blob = subprocess.run(["git", "-C", str(found), "show", f"HEAD:{name}"],
                              capture_output=True, check=True).stdout
        path = tmp_path / os.path.basename(name)
        path.write_bytes(blob)
        try:
            scene = read_fbx_scene(path)
        except ParseError as e:
            assert "older than 6.1" in str(e), (name, str(e))
            continue
        world = scene.world_matrices()
        assert all(np.isfinite(m).all() for m in world.values()) or "nan" in name or \
            "inf" in name, name
        checked += 1
        path.unlink()
    assert checked > 600
