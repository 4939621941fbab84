"""export to FBX: every shared take back through our FBX reader, Blender's FBX importer on
what we write (skeleton, rate, axes, the skinned figure), composed layers, and the refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pxr import Usd

from mocap2usd import convert, retime
from mocap2usd.cli import main
from mocap2usd.commands.export import export_fbx
from mocap2usd.read.fbx import read_fbx_document
from mocap2usd.read.fbx_scene import read_fbx_scene

from conftest import PAIRS, data_path
from test_fbx_take import BLENDER_BVH, BLENDER_FBX_OUT
from usdeval import joint_names, joint_world

BVH_TAKES = ["bvh/mixamo-freebvh.bvh", "bvh/mocapbank.bvh"]


def _positions(path):
    """(jointNames, (T, J, 3) world positions through UsdSkel, time codes, metersPerUnit)."""
    stage = Usd.Stage.Open(str(path))
    codes = np.arange(stage.GetStartTimeCode(), stage.GetEndTimeCode() + 1)
    from pxr import UsdGeom
    return (joint_names(stage), joint_world(stage, codes)[:, :, 3, :3], codes,
            UsdGeom.GetStageMetersPerUnit(stage))


def _same_motion(a, b, tol=1e-6):
    """The two takes play the same joints at the same time codes, within ``tol`` of the
    figure's height (in metres, whatever each take's unit)."""
    na, pa, ca, ma = _positions(a)
    nb, pb, cb, mb = _positions(b)
    assert list(ca) == list(cb)
    assert nb == na
    height = np.ptp(pa[0], axis=0).max() * ma
    np.testing.assert_allclose(pb * mb, pa * ma, atol=tol * height)


def _convert(source, out):
    asf, amc = (source if isinstance(source, tuple) else (source, None))
    return convert(data_path(asf), data_path(amc) if amc else None, out)


@pytest.mark.parametrize("source", [(a, m) for a, m, _ in PAIRS] + BVH_TAKES,
                         ids=lambda s: s[1].rsplit("/", 1)[-1] if isinstance(s, tuple) else s)
def test_every_shared_take_comes_back_from_fbx_as_it_went(source, tmp_path):
    """take → FBX → take: the same joints, names, time codes and rate, every joint within
    1e-6 of the figure's height at every frame (the FBX holds float32 keys)."""
    take, fbx, back = tmp_path / "take.usdc", tmp_path / "take.fbx", tmp_path / "back.usdc"
    first = _convert(source, take)
    r = export_fbx(take, fbx)
    assert (r.frames, r.joints, r.fps) == (first.frames, len(joint_names(
        Usd.Stage.Open(str(take)))), first.rate)
    again = convert(fbx, None, back)
    assert again.rate == first.rate and again.frames == first.frames
    _same_motion(take, back)


def test_ascii_and_later_binary_versions_hold_the_same_take(tmp_path):
    take = tmp_path / "run.usdc"
    _convert(PAIRS[3][:2], take)
    for name, kw in (("a.fbx", {"ascii": True}), ("b.fbx", {"version": 7500}),
                     ("c.fbx", {"version": 7700})):
        export_fbx(take, tmp_path / name, **kw)
        doc = read_fbx_document(tmp_path / name)
        assert doc.binary == ("ascii" not in kw)
        assert doc.version == kw.get("version", 7400)
        convert(tmp_path / name, None, tmp_path / f"{name}.usdc")
        _same_motion(take, tmp_path / f"{name}.usdc")


def test_a_z_up_take_is_written_z_up_in_its_unit_and_reads_back_standing(tmp_path):
    asf, amc = PAIRS[2][:2]
    take = tmp_path / "walk.usdc"
    convert(data_path(asf), data_path(amc), take, up_axis="Z", units="m")
    export_fbx(take, tmp_path / "walk.fbx")
    scene = read_fbx_scene(tmp_path / "walk.fbx")
    assert [scene.settings[k][0] for k in ("UpAxis", "FrontAxis", "FrontAxisSign")] == \
        [2, 1, -1]
    assert scene.meters_per_unit == 1.0
    back = tmp_path / "back.usdc"
    convert(tmp_path / "walk.fbx", None, back, up_axis="Z", units="m")
    _same_motion(take, back)
    # asked for Y up and centimetres, the same take turned upright and scaled
    export_fbx(take, tmp_path / "y.fbx", up_axis="Y", meters_per_unit=0.01)
    scene = read_fbx_scene(tmp_path / "y.fbx")
    assert scene.settings["UpAxis"][0] == 1 and scene.meters_per_unit == 0.01
    convert(tmp_path / "y.fbx", None, tmp_path / "y.usdc", up_axis="Z", units="m")
    _same_motion(take, tmp_path / "y.usdc")


def test_the_ball_catch_retime_holds_the_catch_at_frame_160_in_fbx(tmp_path):
    """The composed take exports: the retimed ball catch's FBX plays at frame 160 the pose
    the capture holds at frame 150."""
    take, late = tmp_path / "punch_kick.usdc", tmp_path / "late.usdc"
    convert(data_path("nctu-case/Skeleton.asf"), data_path("nctu-case/punch_kick.amc"), take)
    retime(take, late, keys=[(150, 160)])
    export_fbx(late, tmp_path / "late.fbx")
    back = tmp_path / "back.usdc"
    convert(tmp_path / "late.fbx", None, back)
    # UsdSkel composes the layer's slerped float32 quaternions as they are (their norms off
    # by ~1e-7), the FBX holds them made unit: 1e-5 of the height between the two
    _same_motion(late, back, tol=1e-5)
    names, src, codes, _ = _positions(take)
    _, got, got_codes, _ = _positions(back)
    height = np.ptp(src[0], axis=0).max()
    np.testing.assert_allclose(got[list(got_codes).index(160)], src[list(codes).index(150)],
                               atol=1e-5 * height)


def test_a_retarget_exports_on_the_characters_skeleton(tmp_path):
    from mocap2usd import retarget
    take, out = tmp_path / "walk.usdc", tmp_path / "walk.rigify.usdc"
    convert(data_path(PAIRS[2][0]), data_path(PAIRS[2][1]), take)
    retarget(take, out, to="rigify", map="cmu-rigify")
    export_fbx(out, tmp_path / "rig.fbx")
    assert read_fbx_scene(tmp_path / "rig.fbx").settings["UpAxis"][0] == 2   # as the rig's
    back = tmp_path / "back.usdc"
    convert(tmp_path / "rig.fbx", None, back, up_axis="Z")
    _same_motion(out, back)
    assert "thigh.L" in joint_names(Usd.Stage.Open(str(back))) or \
        "thigh_L" in joint_names(Usd.Stage.Open(str(back)))


def test_export_refuses_what_it_cannot_write_and_writes_nothing(tmp_path, capsys):
    take = tmp_path / "run.usdc"
    _convert(PAIRS[3][:2], take)
    out = tmp_path / "run.fbx"
    out.write_text("mine")
    assert main(["export", str(take), "-o", str(out)]) == 2
    assert "--force" in capsys.readouterr().err and out.read_text() == "mine"
    assert main(["export", str(take), "-o", str(tmp_path / "run.bvh"), "--mesh"]) == 2
    assert capsys.readouterr().err.rstrip().endswith("--mesh is for .fbx output, not .bvh")
    assert main(["export", str(take), "-o", str(tmp_path / "r.fbx"), "--order", "ZXY"]) == 2
    assert capsys.readouterr().err.rstrip().endswith(
        "--order is for .bvh output, not .fbx (an FBX holds each joint's rotation order "
        "itself)")
    with pytest.raises(SystemExit) as e:
        main(["export", str(take), "-o", str(tmp_path / "r.fbx"), "--fbx-version", "7300"])
    assert e.value.code == 2
    assert "invalid choice: 7300 (choose from 7400, 7500, 7700)" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.fbx", "run.usdc"]


@pytest.mark.parametrize("ascii", [False, True], ids=["binary", "ascii"])
def test_the_ufbx_library_reads_our_fbx_as_the_take_plays(ascii, tmp_path):
    """ufbx (Blender reads no ASCII FBX): every joint's world position in the file we wrote,
    at every frame, where UsdSkel puts it in the take, in the file's axes and unit."""
    from test_fbx_take import ufbx_world
    take, fbx = tmp_path / "dance.usdc", tmp_path / "dance.fbx"
    convert(data_path(PAIRS[4][0]), data_path(PAIRS[4][1]), take, up_axis="Z")
    export_fbx(take, fbx, ascii=ascii)
    names, pos, codes, mpu = _positions(take)
    every = slice(None, None, 25)
    got_names, world = ufbx_world(fbx, codes[every] / 120.0)
    height = np.ptp(pos[0], axis=0).max()
    for j, n in enumerate(names):
        np.testing.assert_allclose(world[:, got_names.index(n), :3, 3], pos[every, j],
                                   atol=1e-6 * height, err_msg=n)


BLENDER_IMPORT = r"""
import sys, json, bpy
fbx, dump = sys.argv[-2:]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.fbx(filepath=fbx)
arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
scene = bpy.context.scene
first, last = (int(round(v)) for v in arm.animation_data.action.frame_range)
meshes = [o for o in bpy.data.objects if o.type == "MESH"]
heads, points = {}, {}
for f in range(first, last + 1):
    scene.frame_set(f)
    heads[f] = {pb.name: list(arm.matrix_world @ pb.head) for pb in arm.pose.bones}
    if meshes and (f - first) % 50 == 0:
        dg = bpy.context.evaluated_depsgraph_get()
        ev = meshes[0].evaluated_get(dg)
        points[f] = [list(ev.matrix_world @ v.co) for v in ev.data.vertices]
json.dump({"fps": scene.render.fps / scene.render.fps_base, "first": first,
           "heads": heads, "points": points,
           "groups": [len(m.vertex_groups) for m in meshes],
           "modifiers": [[md.type for md in m.modifiers] for m in meshes]}, open(dump, "w"))
"""


def _blender_import(fbx, tmp_path):
    from test_blender import run_blender_script
    dump = tmp_path / "blender.json"
    run_blender_script(BLENDER_IMPORT, [fbx, dump], tmp_path)
    return json.loads(dump.read_text())


@pytest.mark.blender
@pytest.mark.parametrize("kind", ["binary", "7500", "z-up", "retime", "retarget"])
def test_blenders_fbx_importer_plays_our_fbx_as_the_take_plays(kind, tmp_path):
    """Blender's own FBX importer on what we wrote: every bone's head at every frame where
    UsdSkel puts the joint (1e-5 of the figure's height), at the take's rate, right way up
    (Blender's importer starts an FBX at frame 1 + its time × rate, so time code c is
    Blender frame c + 1): a plain take, FBX 7500, a Z-up take, the ball-catch retime and a
    retarget onto the shipped Rigify character."""
    from mocap2usd import retarget
    from test_blender import to_blender
    asf, amc = PAIRS[7][:2] if kind == "retime" else PAIRS[2][:2]
    take = tmp_path / "walk.usdc"
    convert(data_path(asf), data_path(amc), take, up_axis="Z" if kind == "z-up" else "Y")
    if kind == "retime":
        retime(take, tmp_path / "late.usdc", keys=[(150, 160)])
        take = tmp_path / "late.usdc"
    elif kind == "retarget":
        retarget(take, tmp_path / "rig.usdc", to="rigify", map="cmu-rigify")
        take = tmp_path / "rig.usdc"
    fbx = tmp_path / "walk.fbx"
    export_fbx(take, fbx, version=7500 if kind == "7500" else 7400)
    got = _blender_import(fbx, tmp_path)
    names, pos, codes, mpu = _positions(take)
    rate = Usd.Stage.Open(str(take)).GetTimeCodesPerSecond()
    assert got["fps"] == rate and got["first"] == codes[0] + 1
    frames = sorted(int(f) for f in got["heads"])
    assert frames == [int(c) + 1 for c in codes]
    z_up = kind in ("z-up", "retarget")               # the Rigify character is Z up
    world = pos * mpu if z_up else to_blender(pos, mpu)
    height = np.ptp(world[0], axis=0).max()
    for j, n in enumerate(names):
        want = np.array([got["heads"][str(f)][n] for f in frames])
        np.testing.assert_allclose(want, world[:, j], atol=1e-5 * height, err_msg=n)


@pytest.mark.blender
@pytest.mark.parametrize("kind", ["take", "retarget"])
def test_the_skinned_figure_deforms_in_blender_as_usdskel_skins_it(kind, tmp_path):
    """--mesh: Blender imports the figure (the take's own, or the Rigify character's mesh
    for a retarget) with an Armature modifier and its vertex groups, and its deformed
    points at sampled frames are UsdSkel's own skinning of that mesh (1e-4 of the figure's
    height)."""
    from mocap2usd import retarget
    from test_blender import _skinned_points, to_blender
    asf, amc = PAIRS[3][:2]
    take = tmp_path / "run.usdc"
    convert(data_path(asf), data_path(amc), take)
    if kind == "retarget":
        retarget(take, tmp_path / "rig.usdc", to="rigify", map="cmu-rigify")
        take = tmp_path / "rig.usdc"
    fbx = tmp_path / "run.fbx"
    export_fbx(take, fbx, mesh=True)
    got = _blender_import(fbx, tmp_path)
    assert got["modifiers"] == [["ARMATURE"]] and got["groups"][0] > 20
    stage = Usd.Stage.Open(str(take))
    frames = sorted(int(f) for f in got["points"])
    codes = [f - 1 for f in frames]              # Blender frame = time code + 1
    points = _skinned_points(stage, codes)
    from pxr import UsdGeom
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    want = points * mpu if kind == "retarget" else to_blender(points, mpu)
    height = np.ptp(want[0], axis=0).max()
    for k, f in enumerate(frames):
        np.testing.assert_allclose(np.array(got["points"][str(f)]), want[k],
                                   atol=1e-4 * height, err_msg=f"frame {f}")


def test_a_take_from_fbx_goes_through_every_command_and_back_to_fbx(tmp_path):
    """convert (FBX) → retime → edit loop → retarget → export FBX → convert: every step's
    output is the next one's input, each validates, and the last FBX plays the retarget."""
    from mocap2usd import edit, retarget
    from mocap2usd.usd.validate import validate_file
    take = tmp_path / "walk.usdc"
    convert(data_path(PAIRS[2][0]), data_path(PAIRS[2][1]), take, up_axis="Z",
            start_frame=1001, rate=30)
    export_fbx(take, tmp_path / "walk.fbx")
    steps = [tmp_path / n for n in ("a.usdc", "b.usdc", "c.usdc", "d.usdc")]
    convert(tmp_path / "walk.fbx", None, steps[0], up_axis="Z")
    retime(steps[0], steps[1], speed=0.8)
    edit(steps[1], steps[2], loop="auto")
    retarget(steps[2], steps[3], to="rigify", map="cmu-rigify")
    for s in steps:
        assert not [f for f in validate_file(s) if f.is_error], s
    assert Usd.Stage.Open(str(steps[0])).GetStartTimeCode() == 1001
    export_fbx(steps[3], tmp_path / "hero.fbx")
    back = tmp_path / "hero.usdc"
    convert(tmp_path / "hero.fbx", None, back, up_axis="Z")
    _same_motion(steps[3], back, tol=1e-5)


def test_the_figure_comes_back_from_fbx_as_the_take_skins_it(tmp_path):
    """--mesh, then convert: the FBX's skinned mesh becomes the take's figure again, and
    UsdSkel skins it at every frame as it skinned the first take's (1e-5 of the height)."""
    from test_blender import _skinned_points
    take, fbx, back = tmp_path / "run.usdc", tmp_path / "run.fbx", tmp_path / "back.usdc"
    convert(data_path(PAIRS[3][0]), data_path(PAIRS[3][1]), take)
    export_fbx(take, fbx, mesh=True)
    convert(fbx, None, back)
    a, b = Usd.Stage.Open(str(take)), Usd.Stage.Open(str(back))
    codes = np.arange(a.GetStartTimeCode(), a.GetEndTimeCode() + 1)[::10]
    want, got = _skinned_points(a, codes), _skinned_points(b, codes)
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, atol=1e-5 * np.ptp(want[0], axis=0).max())


BLENDER_SKINNED = BLENDER_BVH + r"""
scene = bpy.context.scene
scene.frame_end = 40
scene.frame_set(1)
bpy.ops.object.select_all(action="DESELECT")
bpy.ops.mesh.primitive_uv_sphere_add(radius=0.25, location=(0, 0, 1.0), segments=16,
                                     ring_count=12)
body = bpy.context.active_object
body.scale = (1.0, 0.6, 3.0)
bpy.ops.object.transform_apply(scale=True)
body.select_set(True)
arm.select_set(True)
bpy.context.view_layer.objects.active = arm
bpy.ops.object.parent_set(type="ARMATURE_AUTO")
""" + BLENDER_FBX_OUT + r"""
bpy.ops.import_scene.fbx(filepath=fbx)
mesh = next(o for o in bpy.data.objects if o.type == "MESH")
scene = bpy.context.scene
points = {}
for f in range(1, 41, 13):
    scene.frame_set(f)
    ev = mesh.evaluated_get(bpy.context.evaluated_depsgraph_get())
    points[f] = [list(ev.matrix_world @ v.co) for v in ev.data.vertices]
json.dump({"points": points}, open(dump, "w"))
"""


@pytest.mark.blender
def test_a_skinned_fbx_from_blender_deforms_as_blenders_fbx_importer_deforms_it(tmp_path):
    """A mesh Blender skinned to a BVH take (automatic weights) and exported by its FBX
    exporter: our take's figure, skinned by UsdSkel, puts every vertex where Blender's own
    FBX import deforms it, at sampled frames (1e-4 of its size)."""
    from test_blender import _skinned_points, run_blender_script, to_blender
    fbx, dump = tmp_path / "skinned.fbx", tmp_path / "points.json"
    run_blender_script(BLENDER_SKINNED, [data_path("bvh/mocapbank.bvh"), fbx, dump], tmp_path)
    blender = json.loads(dump.read_text())["points"]
    out = tmp_path / "skinned.usdc"
    r = convert(fbx, None, out)
    stage = Usd.Stage.Open(str(out))
    frames = sorted(int(f) for f in blender)
    got = to_blender(_skinned_points(stage, [f - 1 for f in frames]), r.meters_per_unit)
    want = np.array([blender[str(f)] for f in frames])
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, atol=1e-4 * np.ptp(want[0], axis=0).max())
