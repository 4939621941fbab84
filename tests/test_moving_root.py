"""Root motion above the skeleton: a take whose SkelRoot, a group above it or the Skeleton
itself moves over time (as other tools and game-engine pipelines put root motion) is read
as UsdSkel plays it, the motion folded into the root joints, by every command."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom

from mocap2usd import convert, edit, export_bvh, retarget, retime
from mocap2usd.errors import ConversionError
from mocap2usd.usd.take import read_take
from mocap2usd.usd.validate import validate_file
from usdeval import joint_names, joint_world

FRAMES = np.arange(1.0, 241.0)                 # the bundled sample: 240 frames


def _world(path, times=FRAMES):
    """(T, J, 4, 4) joint world transforms through UsdSkel, row-vector."""
    return np.array(joint_world(Usd.Stage.Open(str(path)), list(times)))


def _moving_root(sample_take, folder, turn=True):
    """The sample with its SkelRoot travelling 1 unit a frame along +X and (``turn``)
    turning a quarter turn about the up axis over the take."""
    out = folder / "moving_root.usdc"
    shutil.copy(sample_take, out)
    stage = Usd.Stage.Open(str(out))
    xf = UsdGeom.Xformable(stage.GetDefaultPrim())
    move = xf.AddTranslateOp(opSuffix="travel")
    spin = xf.AddRotateYOp(opSuffix="travel") if turn else None
    for t in FRAMES:
        move.Set(Gf.Vec3d(t, 0.0, 0.0), t)
        if spin:
            spin.Set(90.0 * (t - 1) / 239, t)
    stage.GetRootLayer().Save()
    return out


def _moving_group(sample_take, folder):
    """A shot whose group /Shot rises 0.5 a frame, the take referenced under it, whose
    Skeleton itself slides along Z."""
    src = Usd.Stage.Open(str(sample_take))
    shutil.copy(sample_take, folder / sample_take.name)
    out = folder / "moving_group.usda"
    stage = Usd.Stage.CreateNew(str(out))
    for key in ("upAxis", "metersPerUnit", "timeCodesPerSecond", "framesPerSecond",
                "startTimeCode", "endTimeCode"):
        stage.SetMetadata(key, src.GetMetadata(key))
    group = UsdGeom.Xform.Define(stage, "/Shot")
    stage.SetDefaultPrim(group.GetPrim())
    rise = group.AddTranslateOp()
    take = stage.DefinePrim("/Shot/Take")
    take.GetReferences().AddReference(sample_take.name)
    skel = next(p for p in Usd.PrimRange(take) if p.GetTypeName() == "Skeleton")
    slide = UsdGeom.Xformable(skel).AddTranslateOp(opSuffix="slide")
    for t in FRAMES:
        rise.Set(Gf.Vec3d(0.0, 0.5 * t, 0.0), t)
        slide.Set(Gf.Vec3d(0.0, 0.0, -2.0 * t), t)
    stage.GetRootLayer().Save()
    return out


@pytest.fixture(scope="module")
def moving(sample_take, tmp_path_factory):
    folder = tmp_path_factory.mktemp("moving")
    return {"root": _moving_root(sample_take, folder),
            "group": _moving_group(sample_take, folder)}


@pytest.mark.parametrize("which", ["root", "group"])
def test_a_take_whose_root_moves_is_read_as_usdskel_plays_it(moving, sample_take, which):
    fig = read_take(Usd.Stage.Open(str(moving[which])))
    got = (fig.to_world @ fig.world())[..., :3, 3]
    want = _world(moving[which])[..., 3, :3]
    np.testing.assert_allclose(got, want, atol=1e-6 * np.abs(want).max())
    still = _world(sample_take)[..., 3, :3]
    assert np.abs(want - still).max() > 100              # it does move
    assert fig.moving == {"root": ("/walk",),
                          "group": ("/Shot/Take/walk_Skeleton", "/Shot")}[which]
    assert fig.animated[fig.parents < 0].all()


def test_a_take_root_that_scales_over_time_is_refused_naming_it(sample_take, tmp_path):
    out = tmp_path / "scaling.usdc"
    shutil.copy(sample_take, out)
    stage = Usd.Stage.Open(str(out))
    root = stage.GetDefaultPrim()
    grow = UsdGeom.Xformable(root).AddScaleOp()
    for t in FRAMES:
        grow.Set(Gf.Vec3f(1.0 + 0.01 * t), t)
    stage.GetRootLayer().Save()
    with pytest.raises(ConversionError) as e:
        read_take(Usd.Stage.Open(str(out)), what="export")
    assert str(e.value) == (f"{root.GetPath()}: its transform scales or shears over time; "
                            f"export reads takes whose transforms above the Skeleton only "
                            f"turn and move (joint scales stay 1)")


def test_exporting_a_moving_take_writes_the_motion_it_plays(moving, tmp_path):
    bvh, back = tmp_path / "m.bvh", tmp_path / "back.usdc"
    export_bvh(moving["root"], bvh)
    convert(bvh, None, back)
    want, got = _world(moving["root"]), _world(back)
    names, back_names = (joint_names(Usd.Stage.Open(str(p))) for p in (moving["root"], back))
    cols = [back_names.index(n) for n in names]
    assert np.abs(got[:, cols, 3, :3] - want[:, :, 3, :3]).max() < 1e-3     # cm, as text


def test_an_edit_folds_the_motion_into_the_skeleton_and_holds_the_moving_prims(moving,
                                                                              tmp_path):
    """Mirroring twice gives the motion the moving take plays; the layer holds each moving
    prim still at its transform at the default time (its own samples left out), and
    validates."""
    once, twice = tmp_path / "m1.usdc", tmp_path / "m2.usdc"
    edit(moving["group"], once, mirror=True)
    edit(once, twice, mirror=True)
    want = _world(moving["group"])[..., 3, :3]
    np.testing.assert_allclose(_world(twice)[..., 3, :3], want, atol=1e-3)
    mid = _world(once)[..., 3, :3]
    assert np.abs(mid - want).max() > 10                           # it did mirror
    stage = Usd.Stage.Open(str(once))
    for path in ("/Shot", "/Shot/Take/walk_Skeleton"):
        ops = UsdGeom.Xformable(stage.GetPrimAtPath(path)).GetOrderedXformOps()
        assert [op.GetName() for op in ops] == ["xformOp:transform:mocap2usd_held"]
        assert not UsdGeom.Xformable(stage.GetPrimAtPath(path)).TransformMightBeTimeVarying()
    # held at the default time: an op with time samples only counts as none there (the
    # skeleton's frame is the take's without its root motion)
    held = Sdf.Layer.FindOrOpen(str(once)).GetPrimAtPath("/Shot")
    assert held.attributes["xformOp:transform:mocap2usd_held"].default == Gf.Matrix4d(1.0)
    assert not [f for f in validate_file(once) if f.severity == "error"]
    record = Sdf.Layer.FindOrOpen(str(once)).customLayerData["mocap2usd"]["edit"]["held"]
    assert list(record["prims"]) == ["/Shot", "/Shot/Take/walk_Skeleton"]


def test_the_edit_summary_names_the_prims_it_held(moving, tmp_path, capsys):
    from mocap2usd.cli import main
    assert main(["edit", str(moving["root"]), "-o", str(tmp_path / "m.usdc"), "--mirror"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == (
        "held still: /walk (moved over time: that motion is in the root joints now)")


def test_in_place_of_a_moving_take_puts_all_its_travel_in_the_root_motion(moving, tmp_path):
    out = tmp_path / "inplace.usdc"
    result = edit(moving["root"], out, in_place="xz", root_motion=True)
    world = _world(out)
    hips = world[:, 0, 3, :3]
    assert np.ptp(hips[:, [0, 2]], axis=0).max() < 1e-3            # in place
    stage = Usd.Stage.Open(str(out))
    xf = UsdGeom.Xformable(stage.GetPrimAtPath(result.root_motion))
    g = np.stack([np.array(xf.ComputeLocalToWorldTransform(Usd.TimeCode(t))) for t in FRAMES])
    # the root motion prim is a child of the root, held at its first frame's transform:
    # the joints out of the root's frame, then into the root motion's (row-vector)
    held = np.array(UsdGeom.Xformable(stage.GetDefaultPrim()).ComputeLocalToWorldTransform(1.0))
    composed = np.einsum("fjab,bc,fcd->fjad", world, np.linalg.inv(held), g)
    want = _world(moving["root"])
    assert np.abs(composed[..., 3, :3] - want[..., 3, :3]).max() < 1e-3


@pytest.mark.parametrize("which, mode", [("root", "bake"), ("root", "clips"),
                                         ("root", "offset"), ("group", "bake"),
                                         ("group", "offset")])
def test_retiming_a_moving_take_retimes_the_motion_above_the_skeleton(moving, tmp_path,
                                                                     which, mode):
    """A moving take root, or a moving group above a referenced take (whose samples value
    clips cannot read: clips refuse it, as any referenced take), is retimed with the
    skeleton."""
    out = tmp_path / "slow.usdc"
    retime(moving[which], out, speed=0.5, mode=mode)
    got = _world(out, 2 * FRAMES - 1)
    np.testing.assert_allclose(got[..., 3, :3], _world(moving[which])[..., 3, :3],
                               atol=1e-3)


def test_a_moving_take_retargets_as_the_motion_it_plays(moving, tmp_path):
    """Onto Rigify, the take whose root carries the travel and the same motion baked into
    its root joint (exported and read back) give the same character motion."""
    bvh, baked = tmp_path / "m.bvh", tmp_path / "baked.usdc"
    export_bvh(moving["root"], bvh)
    convert(bvh, None, baked)
    a, b = tmp_path / "a.usdc", tmp_path / "b.usdc"
    retarget(moving["root"], a, to="rigify", map="cmu-rigify")
    retarget(baked, b, to="rigify", map="cmu-rigify")
    wa, wb = _world(a), _world(b)
    assert np.abs(wa[..., 3, :3] - wb[..., 3, :3]).max() < 1e-4          # metres
    assert np.ptp(wa[:, 0, 3, 0]) > 2.0          # the character travels the root's 2.4 m


# --- edit --in-place --root-motion root ------------------------------------------------------

def _root_joint_ground(path, up):
    """(F, 2) the root joint's local translation over the ground plane, as authored."""
    from pxr import UsdSkel
    stage = Usd.Stage.Open(str(path))
    anim = next(UsdSkel.Animation(p) for p in stage.Traverse() if p.IsA(UsdSkel.Animation))
    ground = [i for i in range(3) if i != up]
    return np.array([np.array(anim.GetTranslationsAttr().Get(t))[0, ground] for t in FRAMES])


@pytest.mark.parametrize("mode", ["xz", "xz+yaw"])
def test_root_motion_on_the_take_root_plays_the_source_with_the_skeleton_in_place(
        sample_take, tmp_path, mode, capsys):
    from mocap2usd.cli import main
    out = tmp_path / "root.usdc"
    argv = ["edit", str(sample_take), "-o", str(out), "--in-place", mode, "--root-motion",
            "root"]
    assert main(argv) == 0
    assert "root motion: /walk (the take root's own xformOps, after its own)" in \
        capsys.readouterr().out.splitlines()
    np.testing.assert_allclose(_world(out)[..., 3, :3], _world(sample_take)[..., 3, :3],
                               atol=1e-4)                     # cm: float32 as stored
    assert np.abs(_root_joint_ground(out, 1)).max() < 1e-4    # the skeleton in place
    assert np.ptp(_root_joint_ground(sample_take, 1), axis=0).max() > 100
    stage = Usd.Stage.Open(str(out))
    assert list(UsdGeom.Xformable(stage.GetDefaultPrim()).GetXformOpOrderAttr().Get()) == [
        "xformOp:translate:mocap2usd_root_motion", "xformOp:rotateY:mocap2usd_root_motion"]
    assert not [p for p in stage.Traverse() if p.GetName().endswith("_RootMotion")]
    record = Sdf.Layer.FindOrOpen(str(out)).customLayerData["mocap2usd"]["edit"]
    assert record["in_place"]["root_motion_on"] == "root"
    assert not [f for f in validate_file(out) if f.severity == "error"]


def test_root_motion_on_a_placed_take_root_comes_after_its_placement(sample_take, tmp_path):
    """A take root placed in a shot (Z up, turned and moved) keeps its own ops; the root
    motion follows them, and the layer plays the placed source."""
    placed = tmp_path / "placed.usdc"
    shutil.copy(sample_take, placed)
    stage = Usd.Stage.Open(str(placed))
    xf = UsdGeom.Xformable(stage.GetDefaultPrim())
    xf.AddTranslateOp().Set(Gf.Vec3d(500.0, 0.0, -20.0))
    xf.AddRotateYOp().Set(30.0)
    stage.GetRootLayer().Save()
    out = tmp_path / "root.usdc"
    edit(placed, out, in_place="xz+yaw", root_motion="root")
    np.testing.assert_allclose(_world(out)[..., 3, :3], _world(placed)[..., 3, :3], atol=1e-4)
    stage = Usd.Stage.Open(str(out))
    order = UsdGeom.Xformable(stage.GetDefaultPrim()).GetXformOpOrderAttr()
    assert list(order.Get()) == ["xformOp:translate", "xformOp:rotateY",
                                 "xformOp:translate:mocap2usd_root_motion",
                                 "xformOp:rotateY:mocap2usd_root_motion"]


def test_a_root_motion_layer_goes_through_every_command(sample_take, tmp_path):
    """retime, mirror (twice), in place again, export and retarget of a layer whose take root
    carries the root motion give what they give of the source; it refreshes to itself."""
    from mocap2usd.commands.edit import refresh
    layer = tmp_path / "root.usdc"
    edit(sample_take, layer, in_place="xz+yaw", root_motion="root")
    want = _world(sample_take)[..., 3, :3]
    slow = tmp_path / "slow.usdc"
    retime(layer, slow, speed=0.5)
    np.testing.assert_allclose(_world(slow, 2 * FRAMES - 1)[..., 3, :3], want, atol=1e-3)
    m1, m2, src_m = tmp_path / "m1.usdc", tmp_path / "m2.usdc", tmp_path / "src_m.usdc"
    edit(layer, m1, mirror=True)
    edit(m1, m2, mirror=True)
    edit(sample_take, src_m, mirror=True)
    np.testing.assert_allclose(_world(m1)[..., 3, :3], _world(src_m)[..., 3, :3], atol=1e-3)
    np.testing.assert_allclose(_world(m2)[..., 3, :3], want, atol=1e-3)
    again = tmp_path / "again.usdc"
    edit(layer, again, in_place="xz", root_motion="root")
    np.testing.assert_allclose(_world(again)[..., 3, :3], want, atol=1e-3)
    stage = Usd.Stage.Open(str(again))
    order = UsdGeom.Xformable(stage.GetDefaultPrim()).GetXformOpOrderAttr()
    assert list(order.Get()) == ["xformOp:transform:mocap2usd_held",
                                 "xformOp:translate:mocap2usd_root_motion",
                                 "xformOp:rotateY:mocap2usd_root_motion"]
    bvh, back = tmp_path / "r.bvh", tmp_path / "back.usdc"
    export_bvh(layer, bvh)
    convert(bvh, None, back)
    names = joint_names(Usd.Stage.Open(str(sample_take)))
    back_names = joint_names(Usd.Stage.Open(str(back)))
    cols = [back_names.index(n) for n in names]
    assert np.abs(_world(back)[:, cols, 3, :3] - want).max() < 1e-3
    a, b = tmp_path / "a.usdc", tmp_path / "b.usdc"
    retarget(layer, a, to="rigify", map="cmu-rigify")
    retarget(sample_take, b, to="rigify", map="cmu-rigify")
    assert np.abs(_world(a)[..., 3, :3] - _world(b)[..., 3, :3]).max() < 1e-4
    before = layer.read_bytes()
    refresh(layer)
    assert layer.read_bytes() == before


def test_root_motion_forms_are_named_and_checked(sample_take, tmp_path, capsys):
    from mocap2usd.cli import main
    from mocap2usd.errors import UsageError
    with pytest.raises(UsageError) as e:
        edit(sample_take, tmp_path / "x.usdc", in_place="xz", root_motion="sideways")
    assert str(e.value) == ("root_motion is prim, root (or True: prim), not 'sideways'")
    with pytest.raises(SystemExit) as e:
        main(["edit", str(sample_take), "-o", str(tmp_path / "x.usdc"), "--in-place",
              "--root-motion", "sideways"])
    assert e.value.code == 2
    assert "argument --root-motion: invalid choice: 'sideways' (choose from 'prim', " \
        "'root')" in capsys.readouterr().err
    # the flag alone is the prim, as before
    assert main(["edit", str(sample_take), "-o", str(tmp_path / "p.usdc"), "--in-place",
                 "--root-motion"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == "root motion: /walk/walk_RootMotion"


def test_root_motion_on_the_root_is_refused_where_the_skeleton_has_its_own_transform(
        sample_take, tmp_path):
    from mocap2usd.errors import UsageError
    shifted = tmp_path / "shifted.usdc"
    shutil.copy(sample_take, shifted)
    stage = Usd.Stage.Open(str(shifted))
    skel = next(p for p in stage.Traverse() if p.GetTypeName() == "Skeleton")
    UsdGeom.Xformable(skel).AddTranslateOp().Set(Gf.Vec3d(0.0, 10.0, 0.0))
    stage.GetRootLayer().Save()
    out = tmp_path / "x.usdc"
    with pytest.raises(UsageError) as e:
        edit(shifted, out, in_place="xz", root_motion="root")
    assert str(e.value) == (f"{shifted}: root_motion root: the Skeleton {skel.GetPath()} "
                            f"sits at a transform of its own under the take root, and the "
                            f"root motion is the skeleton's; write it on its own prim "
                            f"(root_motion prim)")
    assert not out.exists()
