"""retarget: what a retarget layer records and returns, in full, and every refusal's message;
the rest-pose helpers against values worked out by hand. Runs on the bundled sample."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt

from conftest import ROOT, intrude_on_save
from mocap2usd.cli import main
from mocap2usd import __version__
from mocap2usd.errors import ConversionError, ParseError, UsageError
from mocap2usd.usd.layering import relative_asset
from mocap2usd.files import sha256
from mocap2usd.commands.retarget import (least_rotation, leg_length, read_character, refresh,
                                resolve_map, retarget, shipped_maps)
from usdeval import joint_world, write_character

RIGIFY = ROOT / "mocap2usd" / "characters" / "rigify.usdc"
SHIPPED = ROOT / "mocap2usd" / "maps" / "cmu-rigify.json"
SKELETON = "/root/metarig/metarig"
#: hip, knee and ankle of each leg, in the sample and in Rigify (written out from the map)
SRC_LEGS = [("lfemur", "ltibia", "lfoot"), ("rfemur", "rtibia", "rfoot")]
DST_LEGS = [("thigh_L", "shin_L", "foot_L"), ("thigh_R", "shin_R", "foot_R")]


def _leaf_names(stage, skeleton):
    """The last element of each joint path of the Skeleton at ``skeleton``."""
    return [str(j).rsplit("/", 1)[-1] for j in UsdSkel.Skeleton(
        stage.GetPrimAtPath(skeleton)).GetJointsAttr().Get()]


def _rest_positions(stage):
    """{joint name: (3,) world position at rest} of the stage's Skeleton, composing its
    restTransforms down the joint paths by hand, in stage units."""
    skel = next(UsdSkel.Skeleton(p) for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))
    paths = [str(j) for j in skel.GetJointsAttr().Get()]
    rest = {p: Gf.Matrix4d(m) for p, m in zip(paths, skel.GetRestTransformsAttr().Get())}
    to_world = UsdGeom.Xformable(skel.GetPrim()).ComputeLocalToWorldTransform(0)
    out = {}
    for p in paths:
        m, q = rest[p], p
        while "/" in q:                                  # row-vector: local * parent
            q = q.rsplit("/", 1)[0]
            m = m * rest[q]
        out[p.rsplit("/", 1)[-1]] = np.array((m * to_world).ExtractTranslation())
    return out


def _leg(positions, legs):
    return float(np.mean([np.linalg.norm(positions[h] - positions[k]) +
                          np.linalg.norm(positions[k] - positions[a]) for h, k, a in legs]))


def _source_leg_in_metres(take):
    stage = Usd.Stage.Open(str(take))
    return _leg(_rest_positions(stage), SRC_LEGS) * UsdGeom.GetStageMetersPerUnit(stage)


@pytest.fixture
def hero(tmp_path):
    """Rigify under a layer of its own with no default prim (so the output names the
    SkelRoot's top prim) and an authored rest extent reaching (0.1, 0.2, 0.3) below the
    rest joints and (0.05, 0.4, 0.15) above them: the pad is 0.4."""
    pos = np.array(list(_rest_positions(Usd.Stage.Open(str(RIGIFY))).values()))
    lo, hi = pos.min(axis=0) - [0.1, 0.2, 0.3], pos.max(axis=0) + [0.05, 0.4, 0.15]
    path = tmp_path / "hero.usda"
    layer = Sdf.Layer.CreateNew(str(path))
    layer.subLayerPaths.append(str(RIGIFY))
    layer.Save()
    stage = Usd.Stage.Open(str(path))
    UsdGeom.Boundable(stage.GetPrimAtPath("/root/metarig")).CreateExtentAttr(
        Vt.Vec3fArray([Gf.Vec3f(*lo), Gf.Vec3f(*hi)]))
    stage.Save()
    return path


def _joint_bounds(out):
    """(T, 2, 3) min and max of every joint's world position per frame, through UsdSkel."""
    stage = Usd.Stage.Open(str(out))
    times = np.arange(stage.GetStartTimeCode(), stage.GetEndTimeCode() + 0.5)
    p = joint_world(stage, times)[:, :, 3, :3]
    return np.stack([p.min(axis=1), p.max(axis=1)], axis=1), stage


def test_the_result_and_record_say_exactly_what_was_made(sample_take, tmp_path):
    out = tmp_path / "walk.rigify.usda"
    result = retarget(sample_take, out, to=RIGIFY, map="cmu-rigify")
    rigify = Usd.Stage.Open(str(RIGIFY))
    names = UsdSkel.Skeleton(rigify.GetPrimAtPath(SKELETON)).GetJointsAttr().Get()
    src_leg = _source_leg_in_metres(sample_take)
    dst_leg = _leg(_rest_positions(Usd.Stage.Open(str(RIGIFY))), DST_LEGS)
    mapped = len(json.loads(SHIPPED.read_text())["joints"])
    result = result.to_dict()
    assert result.pop("seconds") > 0
    assert Path(result.pop("map")).resolve() == SHIPPED.resolve()
    leg_ratio = result.pop("leg_ratio")
    assert leg_ratio == pytest.approx(dst_leg / src_leg, rel=1e-6)
    floor = result["floor"]                       # the record's (below)
    assert result == {
        "output": str(out), "take": str(sample_take), "character": str(RIGIFY),
        "skeleton": SKELETON, "animation": "/root/metarig/walk_Retarget",
        "mapped": mapped, "joints": len(names), "start": 1.0, "end": 240.0, "frames": 240,
        "warnings": [], "shipped_character": None, "wrote_character": False,
        "map_joints": json.loads(SHIPPED.read_text())["joints"], "map_conventions": None,
        "plant": {}, "floor": floor, "rest_hands": ["hand_L", "hand_R", "spine_006"]}

    layer = Sdf.Layer.FindOrOpen(str(out))
    record = dict(layer.customLayerData["mocap2usd"]["retarget"])
    assert record.pop("source_leg") == pytest.approx(src_leg, rel=1e-6)
    assert record.pop("character_leg") == pytest.approx(dst_leg, rel=1e-6)
    assert record.pop("leg_ratio") == leg_ratio
    assert isinstance(record.pop("lift"), float)
    assert record.pop("source_state")                    # take_state's own tests pin it
    assert record.pop("flat_feet") is True
    assert list(record.pop("rest_hands")) == ["hand_L", "hand_R", "spine_006"]
    # the sample's feet never lie flat (heel and toe down at once): nothing to plant
    assert dict(record.pop("plant")) == {}
    # each foot's sole (its joints and the mesh they move) kept above the floor: how many
    # frames rose, and by how much at most (stage units)
    assert {k: dict(v) for k, v in dict(record.pop("floor")).items()} == floor
    assert sorted(floor) == ["foot_L", "foot_R"]
    for v in floor.values():
        assert sorted(v) == ["frames_raised", "most_raised"]
        assert 0 <= v["frames_raised"] <= 240 and 0 <= v["most_raised"] < 0.1
    # the lift eased on and off over 0.03 s, a touching (not flat) foot floated 5 mm at most
    assert dict(record.pop("floor_ease")) == {"seconds": 0.03, "touch_float_m": 0.005}
    # the shipped character, given by its path, is known by its bytes
    assert dict(record.pop("character")) == {"shipped": "rigify", "package": "mocap2usd",
                                             "version": __version__}
    feet = {k: dict(v) for k, v in dict(record.pop("feet")).items()}
    assert sorted(feet) == ["foot_L", "foot_R", "toe_L", "toe_R"]
    assert {v["method"] for v in feet.values()} == {"stance"}
    inputs = record.pop("inputs")
    assert {k: dict(v) for k, v in inputs.items()} == {
        "take": {"path": relative_asset(sample_take, tmp_path), "sha256": sha256(sample_take)},
        # a shipped map by name and version, never by a path into the installed package
        "map": {"shipped": "cmu-rigify", "package": "mocap2usd", "version": __version__,
                "sha256": sha256(SHIPPED)}}
    assert record == {
        "source": relative_asset(RIGIFY, tmp_path), "source_sha256": sha256(RIGIFY),
        "mode": "bake", "skeleton": SKELETON, "map_name": "cmu-rigify", "mapped": mapped,
        "start": 1.0, "end": 240.0, "version": __version__, "operation": "retarget"}

    # the layer: the take's rates and range, the character's units, axis and top prim
    take = Usd.Stage.Open(str(sample_take))
    assert (layer.startTimeCode, layer.endTimeCode, layer.timeCodesPerSecond,
            layer.framesPerSecond, layer.defaultPrim) == (
        1.0, 240.0, take.GetTimeCodesPerSecond(), take.GetFramesPerSecond(), "root")
    assert (layer.pseudoRoot.GetInfo("metersPerUnit"), layer.pseudoRoot.GetInfo("upAxis")) == \
        (1.0, "Z")
    skel = layer.GetPrimAtPath(SKELETON)
    assert skel.specifier == Sdf.SpecifierOver
    assert list(skel.GetInfo("apiSchemas").prependedItems) == ["SkelBindingAPI"]
    rel = skel.relationships["skel:animationSource"]
    assert not rel.custom
    assert list(rel.targetPathList.explicitItems) == [Sdf.Path("/root/metarig/walk_Retarget")]
    anim = layer.GetPrimAtPath("/root/metarig/walk_Retarget")
    assert (anim.specifier, anim.typeName) == (Sdf.SpecifierDef, "SkelAnimation")
    joints = anim.attributes["joints"]
    assert joints.variability == Sdf.VariabilityUniform and len(joints.default) == mapped
    scales = anim.attributes["scales"].default
    assert isinstance(scales, Vt.Vec3hArray) and list(scales) == [Gf.Vec3h(1)] * mapped
    for name, kind in (("rotations", Vt.QuatfArray), ("translations", Vt.Vec3fArray)):
        value = layer.QueryTimeSample(anim.path.AppendProperty(name), 240.0)
        assert isinstance(value, kind) and len(value) == mapped
    assert layer.ListTimeSamplesForPath(anim.path.AppendProperty("rotations")) == \
        [float(t) for t in range(1, 241)]

    # no authored rest extent: the pad is a tenth of the rest joints' height
    bounds, stage = _joint_bounds(out)
    rest = np.array(list(_rest_positions(Usd.Stage.Open(str(RIGIFY))).values()))
    pad = 0.1 * np.ptp(rest[:, 2])
    extent = UsdGeom.Boundable(stage.GetPrimAtPath("/root/metarig")).GetExtentAttr()
    got = np.array([extent.Get(t) for t in range(1, 241)])
    assert np.abs(got - (bounds + [[-pad], [pad]])).max() < 2e-5


def test_the_extent_pads_as_far_as_the_assets_rest_extent_reaches(sample_take, tmp_path,
                                                                   hero):
    out = tmp_path / "walk.hero.usda"
    retarget(sample_take, out, to=hero, map="cmu-rigify")
    bounds, stage = _joint_bounds(out)
    extent = UsdGeom.Boundable(stage.GetPrimAtPath("/root/metarig")).GetExtentAttr()
    got = np.array([extent.Get(t) for t in range(1, 241)])
    assert np.abs(got - (bounds + [[-0.4], [0.4]])).max() < 2e-5
    # no default prim on the asset: the output's is the SkelRoot's top prim
    assert Sdf.Layer.FindOrOpen(str(out)).defaultPrim == "root"


def _map_file(tmp_path, joints, name="map.json"):
    path = tmp_path / name
    path.write_text(json.dumps({"joints": joints}, indent=1) + "\n")
    return path


def _raises(error, sample_take, out, **kw):
    kw.setdefault("to", RIGIFY)
    with pytest.raises(error) as e:
        retarget(sample_take, out, **kw)
    assert not out.exists()
    return str(e.value)


def test_each_unusable_map_is_refused_by_name_and_line(sample_take, tmp_path):
    out = tmp_path / "x.usda"
    shipped = json.loads(SHIPPED.read_text())["joints"]
    empty = _map_file(tmp_path, {})
    assert _raises(UsageError, sample_take, out, map=empty) == \
        f"{empty}: the map names no joints"
    notmap = tmp_path / "list.json"
    notmap.write_text("[1, 2]\n")
    assert _raises(ParseError, sample_take, out, map=notmap) == (
        f'{notmap}:1: a retarget map is a JSON object whose "joints" object maps joint names '
        f'to joint names')
    twice = _map_file(tmp_path, {"root": "spine", "lfemur": "thigh_L", "rfemur": "thigh_L"})
    assert _raises(ParseError, sample_take, out, map=twice) == (
        f"{twice}:5: joint 'thigh_L' of the character is mapped twice (from 'lfemur' and "
        f"'rfemur')")
    unknown = _map_file(tmp_path, {"root": "spine", "lfemr": "thigh_L"})
    assert _raises(ParseError, sample_take, out, map=unknown) == (
        f"{unknown}:4: joint 'lfemr' is not a joint of the take's skeleton ({sample_take}) "
        f"(did you mean 'lfemur' or 'rfemur'?)")
    elsewhere = _map_file(tmp_path, {"root": "spine", "lfemur": "thighL"})
    assert _raises(ParseError, sample_take, out, map=elsewhere) == (
        f"{elsewhere}:4: joint 'thighL' is not a joint of the character's skeleton "
        f"({SKELETON} in {RIGIFY}) (did you mean 'thigh_L' or 'thigh_R'?)")
    no_root = _map_file(tmp_path, {k: v for k, v in shipped.items() if k != "root"})
    assert _raises(UsageError, sample_take, out, map=no_root) == (
        f"{no_root}: the map must name the take's root joint 'root' (its path carries the "
        f"travel)")
    no_leg = _map_file(tmp_path, {k: v for k, v in shipped.items()
                                  if k not in ("lfoot", "rfoot")})
    assert _raises(UsageError, sample_take, out, map=no_leg) == (
        f"{no_leg}: the map names no leg (a hip, knee and ankle joint: the ankle's name has "
        f"'foot' or 'ankle' in it, in both skeletons); the root's path is scaled by the "
        f"legs' lengths")
    assert _raises(UsageError, sample_take, out, map="nonesuch") == (
        f"map nonesuch: no such file, nor a shipped map (shipped: "
        f"{', '.join(sorted(shipped_maps()))})")


def test_a_retarget_layer_cannot_be_a_usdz_nor_replace_a_file_unasked(sample_take, tmp_path):
    out = tmp_path / "x.usdz"
    assert _raises(UsageError, sample_take, out, map="cmu-rigify") == (
        f"{out}: a retarget layer refers to its source by a relative path, which a .usdz "
        f"package cannot carry; write .usda, .usdc or .usd")
    there = tmp_path / "there.usda"
    there.write_text("#usda 1.0\n")
    with pytest.raises(UsageError) as e:
        retarget(sample_take, there, to=RIGIFY, map="cmu-rigify")
    assert str(e.value) == f"{there}: already exists (use force=True to overwrite)"
    assert there.read_text() == "#usda 1.0\n"
    retarget(sample_take, there, to=RIGIFY, map="cmu-rigify", force=True)
    assert Sdf.Layer.FindOrOpen(str(there)).customLayerData["mocap2usd"]["retarget"]


def _legs_of_no_length(tmp_path, source, side):
    """A layer over ``source`` (the sample or Rigify) whose knee and ankle joints sit where
    their hips do (restTransforms' translations 0); returns its path."""
    knees = {"take": ("ltibia", "lfoot", "rtibia", "rfoot"),
             "character": ("shin_L", "foot_L", "shin_R", "foot_R")}[side]
    path = tmp_path / f"short_{side}.usda"
    Sdf.Layer.FindOrOpen(str(source)).Export(str(path))
    stage = Usd.Stage.Open(str(path))
    skel = next(UsdSkel.Skeleton(p) for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))
    names = [str(j).rsplit("/", 1)[-1] for j in skel.GetJointsAttr().Get()]
    for attr in (skel.GetRestTransformsAttr(), skel.GetBindTransformsAttr()):
        mats = list(attr.Get())
        for n in knees:
            m = Gf.Matrix4d(mats[names.index(n)])
            m.SetTranslateOnly(Gf.Vec3d(0))
            mats[names.index(n)] = m
        attr.Set(Vt.Matrix4dArray(mats))
    stage.Save()
    return path


def test_legs_of_no_length_are_refused(sample_take, tmp_path):
    out = tmp_path / "x.usda"
    short_take = _legs_of_no_length(tmp_path, sample_take, "take")
    dst_leg = _leg(_rest_positions(Usd.Stage.Open(str(RIGIFY))), DST_LEGS)
    assert _raises(ConversionError, short_take, out, map="cmu-rigify") == \
        f"the leg lengths (0, {dst_leg:g}) are not positive"
    short_hero = _legs_of_no_length(tmp_path, RIGIFY, "character")
    src_leg = _source_leg_in_metres(sample_take)
    assert _raises(ConversionError, sample_take, out, to=short_hero, map="cmu-rigify") == \
        f"the leg lengths ({src_leg:g}, 0) are not positive"


def _character(tmp_path, name, build):
    """A character stage written by ``build(stage)``; returns its path."""
    path = tmp_path / name
    stage = Usd.Stage.CreateNew(str(path))
    build(stage)
    stage.Save()
    return path


def _skeleton(stage, path, joints=("hips", "hips/leg"), rest=2):
    skel = UsdSkel.Skeleton.Define(stage, path)
    skel.CreateJointsAttr(Vt.TokenArray(list(joints)))
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray([Gf.Matrix4d(1)] * rest))
    return skel


def test_each_unusable_character_is_refused_naming_what_is_wrong(tmp_path):
    def refused(error, path, skeleton=None):
        with pytest.raises(error) as e:
            read_character(Usd.Stage.Open(str(path)), skeleton)
        return str(e.value)

    none = _character(tmp_path, "none.usda", lambda s: UsdGeom.Xform.Define(s, "/A"))
    assert refused(ConversionError, none) == \
        f"{none}: no Skeleton on the stage; is this a character asset?"

    def five(stage):
        UsdSkel.Root.Define(stage, "/R")
        for i in range(5):
            _skeleton(stage, f"/R/S{i}")
    many = _character(tmp_path, "many.usda", five)
    assert refused(UsageError, many) == (
        f"{many} holds 5 Skeletons (/R/S0, /R/S1, /R/S2, /R/S3); say which with skeleton")
    two = _character(tmp_path, "two.usda", lambda s: [_skeleton(s, p) for p in ("/A", "/B")])
    assert refused(UsageError, two) == \
        f"{two} holds 2 Skeletons (/A, /B); say which with skeleton"
    for bad in ("not a path!", "/R/Missing", "/R"):
        assert refused(UsageError, many, bad) == \
            f"skeleton {bad}: no Skeleton prim there in {many}"
    assert read_character(Usd.Stage.Open(str(many)), "/R/S3").skeleton.GetPath() == "/R/S3"

    loose = _character(tmp_path, "loose.usda",
                       lambda s: _skeleton(s, "/Group/Rig") and UsdGeom.Xform.Define(s, "/Group"))
    assert refused(ConversionError, loose) == (
        "/Group/Rig: the Skeleton is not under a SkelRoot, so no consumer would play an "
        "animation bound to it")

    def under_root(**kw):
        def build(stage):
            UsdSkel.Root.Define(stage, "/R")
            _skeleton(stage, "/R/Rig", **kw)
        return build
    orphan = _character(tmp_path, "orphan.usda", under_root(joints=("hips/leg", "hips")))
    assert refused(ConversionError, orphan) == (
        "/R/Rig: its joints are not a valid hierarchy: Joint 0 has mis-ordered parent 1. "
        "Joints are expected to be ordered with parent joints always coming before children.")
    empty = _character(tmp_path, "empty.usda", under_root(joints=(), rest=0))
    assert refused(ConversionError, empty) == \
        "/R/Rig: its joints are not a valid hierarchy: none"
    short = _character(tmp_path, "short.usda", under_root(rest=1))
    assert refused(ConversionError, short) == \
        "/R/Rig: restTransforms do not hold one transform per joint"
    ok = read_character(Usd.Stage.Open(str(_character(
        tmp_path, "ok.usda", under_root(joints=("hips", "hips/leg", "hips/leg/foot"), rest=3)))))
    assert (ok.names, list(ok.parents), ok.up) == (["hips", "leg", "foot"], [-1, 0, 1], 1)

    def nested(stage):                  # the SkelRoot two prims up
        UsdSkel.Root.Define(stage, "/R")
        UsdGeom.Xform.Define(stage, "/R/Group")
        _skeleton(stage, "/R/Group/Rig")
    deep = read_character(Usd.Stage.Open(str(_character(tmp_path, "deep.usda", nested))))
    assert (deep.root.GetPath(), deep.skeleton.GetPath()) == ("/R", "/R/Group/Rig")


def test_refresh_says_which_input_is_gone_and_finds_a_shipped_map_that_moved(sample_take,
                                                                              tmp_path):
    take = tmp_path / "walk.usdc"
    take.write_bytes(sample_take.read_bytes())
    hero = tmp_path / "hero.usdc"
    hero.write_bytes(RIGIFY.read_bytes())
    mapping = tmp_path / "cmu-rigify.json"           # the shipped map's name, moved here
    mapping.write_text(SHIPPED.read_text())
    out = tmp_path / "walk.hero.usda"
    retarget(take, out, to=hero, map=mapping)
    mapping.unlink()
    result = refresh(out)                               # found again by its name
    assert Path(result.map).resolve() == SHIPPED.resolve()
    record = Sdf.Layer.FindOrOpen(str(out)).customLayerData["mocap2usd"]["retarget"]
    assert (record["inputs"]["map"]["shipped"], "path" in record["inputs"]["map"]) == (
        "cmu-rigify", False)
    for what, path in (("take", take), ("character", hero)):
        saved = path.read_bytes()
        path.unlink()
        with pytest.raises(ConversionError) as e:
            refresh(out)
        assert str(e.value) == f"{out}: its {what} {path} cannot be found"
        path.write_bytes(saved)
    other = _map_file(tmp_path, json.loads(SHIPPED.read_text())["joints"], "mine.json")
    retarget(take, out, to=hero, map=other, force=True)
    other.unlink()
    with pytest.raises(ConversionError) as e:
        refresh(out)
    assert str(e.value) == f"{out}: its map {other} cannot be found"


def test_refresh_keeps_the_skeleton_it_was_told(sample_take, tmp_path):
    """A character with two Skeletons: refresh uses the one the layer names."""
    hero = tmp_path / "two.usda"
    Sdf.Layer.FindOrOpen(str(RIGIFY)).Export(str(hero))
    stage = Usd.Stage.Open(str(hero))
    spare = _skeleton(stage, "/root/metarig/spare")       # complete, so the output validates
    UsdSkel.BindingAPI.Apply(spare.GetPrim())
    spare.CreateBindTransformsAttr(Vt.Matrix4dArray([Gf.Matrix4d(1)] * 2))
    spare.CreateJointNamesAttr(Vt.TokenArray(["hips", "leg"]))
    stage.Save()
    out = tmp_path / "walk.two.usda"
    retarget(sample_take, out, to=hero, map="cmu-rigify", skeleton=SKELETON)
    assert refresh(out).skeleton == SKELETON
    with pytest.raises(UsageError, match="holds 2 Skeletons"):
        retarget(sample_take, out, to=hero, map="cmu-rigify", force=True)


def test_least_rotation_turns_a_onto_b_and_opposite_vectors_a_half_turn():
    a = np.array([[1.0, 0, 0], [0, 2.0, 0], [0, 0, 3.0], [0, -1.0, 0]])
    b = np.array([[-3.0, 0, 0], [0, 0, 1.0], [0, 0, 0.5], [0, 1.0, 0]])
    with np.errstate(all="raise"):                # no division warnings leak out
        r = least_rotation(a, b)
    assert np.allclose(r[0], np.diag([-1.0, -1.0, 1.0]), atol=0)   # about z: across x
    assert np.allclose(r[1], [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-15)  # +90° about x
    assert np.array_equal(r[2], np.eye(3))
    assert np.allclose(r[3], np.diag([-1.0, -1.0, 1.0]), atol=0)   # -y: argmin picks x
    # so nearly opposite that the cosine rounds to -1: still a half turn, finite
    with np.errstate(all="raise"):
        near = least_rotation(np.array([1.0, 0, 0]), np.array([-1.0, 1e-9, 0]))
    assert np.allclose(near, np.diag([-1.0, -1.0, 1.0]), atol=0)


def test_leg_length_is_thigh_plus_shin():
    world = np.tile(np.eye(4), (4, 1, 1))
    world[:, :3, 3] = [[0, 0, 9], [0, 0, 5], [3, 0, 1], [7, 7, 7]]
    assert leg_length(world, [0, 1, 2]) == 4.0 + 5.0


def test_a_map_is_a_file_or_a_shipped_name(tmp_path):
    assert resolve_map("cmu-rigify") == shipped_maps()["cmu-rigify"]
    mine = _map_file(tmp_path, {"root": "hips"}, "cmu-rigify")     # a file wins over a name
    assert resolve_map(mine) == mine


# --- the transfer, exactly -------------------------------------------------------------------

def _scaled_copy(sample_take, tmp_path, scale=1.2, renamed=None, longer=None):
    """The sample's own skeleton as a character asset, every rest translation times
    ``scale`` (those of the joints in ``longer`` {name: factor} by their own factor), the
    joints in ``renamed`` {name: new} renamed; Y up, centimetres like the sample. Returns
    its path and the identity-or-renamed map."""
    src = Usd.Stage.Open(str(sample_take))
    skel = next(UsdSkel.Skeleton(p) for p in src.Traverse() if p.IsA(UsdSkel.Skeleton))
    paths = [str(j) for j in skel.GetJointsAttr().Get()]
    renamed = renamed or {}
    longer = longer or {}

    def rename(p):
        return "/".join(renamed.get(e, e) for e in p.split("/"))
    rest = []
    for p, m in zip(paths, skel.GetRestTransformsAttr().Get()):
        m = Gf.Matrix4d(m)
        m.SetTranslateOnly(m.ExtractTranslation() * longer.get(p.rsplit("/", 1)[-1], scale))
        rest.append(m)
    world = {}
    for p, m in zip(paths, rest):
        world[p] = m * world[p.rsplit("/", 1)[0]] if "/" in p else m
    path = write_character(tmp_path / "copy.usda", [rename(p) for p in paths], rest,
                           [world[p] for p in paths], "Y", 0.01)
    names = [p.rsplit("/", 1)[-1] for p in paths]
    return path, _map_file(tmp_path, {n: renamed.get(n, n) for n in names}, "copy.json")


def test_a_scaled_copy_of_the_takes_skeleton_plays_the_take_scaled(sample_take, tmp_path):
    """Every joint of a character 1.2 times the take's skeleton turns as the take's does
    and sits 1.2 times as far from the origin: no lift, no bend, no slide (with the feet
    following their bones: flat feet would stand this rest's tipped feet flat)."""
    hero, mapping = _scaled_copy(sample_take, tmp_path)
    out = tmp_path / "copy.out.usda"
    result = retarget(sample_take, out, to=hero, map=mapping, flat_feet=False)
    assert result.mapped == result.joints == 38
    record = Sdf.Layer.FindOrOpen(str(out)).customLayerData["mocap2usd"]["retarget"]
    assert record["leg_ratio"] == pytest.approx(1.2, rel=1e-12)
    assert abs(record["lift"]) < 1e-4                                         # cm
    times = list(range(1, 241))
    src = joint_world(Usd.Stage.Open(str(sample_take)), times)
    got = joint_world(Usd.Stage.Open(str(out)), times)
    assert np.abs(got[..., :3, :3] - src[..., :3, :3]).max() < 2e-5
    assert np.abs(got[..., 3, :3] - 1.2 * src[..., 3, :3]).max() < 2e-3      # cm


def test_ankle_named_joints_and_deeper_toes_count_as_feet(sample_take, tmp_path):
    """Ankles named ``ankle``, a toe named ``foottip`` (no leg of its own) and toes three
    times as long: the leg ratio is still thigh plus shin (1.2), and the lowest of the
    ankle, toe and toe tip follows 1.2 times the take's, their median difference 0."""
    renamed = {"lfoot": "lankle", "rfoot": "rankle", "ltoes": "lfoottip",
               "rtoes": "rfoottip"}
    hero, mapping = _scaled_copy(sample_take, tmp_path, renamed=renamed,
                                 longer={"ltoes_end": 3.0, "rtoes_end": 3.0})
    out = tmp_path / "feet.usda"
    # (without contacts: the rule the lift falls back on)
    retarget(sample_take, out, to=hero, map=mapping, flat_feet=False, plant=False)
    record = Sdf.Layer.FindOrOpen(str(out)).customLayerData["mocap2usd"]["retarget"]
    assert record["leg_ratio"] == pytest.approx(1.2, rel=1e-12)
    times = list(range(1, 241))
    src = joint_world(Usd.Stage.Open(str(sample_take)), times)[..., 3, 1]
    got = joint_world(Usd.Stage.Open(str(out)), times)[..., 3, 1]
    names = json.loads(mapping.read_text())["joints"]
    order = list(names)
    feet = [order.index(n) for n in ("lfoot", "ltoes", "ltoes_end", "rfoot", "rtoes",
                                     "rtoes_end")]
    diff = 1.2 * src[:, feet].min(axis=1) - got[:, feet].min(axis=1)
    assert abs(np.median(diff)) < 1e-3 and np.abs(diff).max() > 0.1
    assert abs(record["lift"]) > 0.1


@pytest.mark.parametrize("flat_feet", [True, False])
def test_on_rigify_the_soles_stand_on_the_floor_where_the_source_touches_it(
        sample_take, tmp_path, flat_feet):
    """The lift puts the character's soles (its foot joints and the mesh boxes they move)
    on the floor where the source's feet touch the ground, their median height there 0,
    and the floor keeps them from going below it anywhere (5 mm)."""
    from mocap2usd.commands.edit import mirror_pairs
    from mocap2usd.commands.retarget import read_character, sole_points
    from mocap2usd.motion.contacts import detect_contacts, foot_points
    from mocap2usd.usd.take import read_take
    out = tmp_path / "walk.rigify.usda"
    retarget(sample_take, out, to=RIGIFY, map="cmu-rigify", flat_feet=flat_feet)
    record = Sdf.Layer.FindOrOpen(str(out)).customLayerData["mocap2usd"]["retarget"]
    times = list(range(1, 241))
    got = joint_world(Usd.Stage.Open(str(out)), times)                  # Z up, m
    asset = Usd.Stage.Open(str(RIGIFY))
    char = read_character(asset)
    fig = read_take(Usd.Stage.Open(str(sample_take)))
    on, _ = detect_contacts(fig, foot_points(fig, mirror_pairs(fig.names, None)[1]))
    rest = joint_world(Usd.Stage.Open(str(RIGIFY)), [0.0])[0]
    stood, lowest = [], []
    for side, s in (("L", "left"), ("R", "right")):
        joints = [char.names.index(n) for n in (f"foot_{side}", f"toe_{side}",
                                                 f"heel_02_{side}")]
        heights = [got[:, j, 3, 2] for j in joints]
        for j, local in sole_points(char, joints):
            floor = min(0.0, float((local @ rest[j, :3, 2] + rest[j, 3, 2]).min()))
            heights.append((got[:, j, :3, 2] @ local.T + got[:, j, 3:4, 2]).min(axis=1)
                           - floor)
        sole = np.min(heights, axis=0)
        stood.append(sole[on[s]])
        lowest.append(sole.min())
    assert abs(np.median(np.concatenate(stood))) < 5e-3
    assert min(lowest) > -5e-3
    assert abs(record["lift"]) > 1e-3          # the lift is doing something here


# --- the pieces ------------------------------------------------------------------------------

def test_legs_are_an_ankle_and_its_two_nearest_mapped_ancestors():
    from mocap2usd.commands.retarget import _legs
    # 0 root (unmapped), 1 hip, 2 knee, 3 ankle; 4 hip2, 5 knee2, 6 foot2
    parents = [-1, 0, 1, 2, 0, 4, 5]
    names = ["root", "hip", "knee", "ankle", "hip2", "knee2", "foot2"]
    index = {n: i for i, n in enumerate(names)}

    def legs(mapped):
        pairs = {index[n]: index[n] for n in mapped}
        return _legs(parents, pairs, index, index, {n: n for n in mapped})
    both = legs(["hip", "knee", "ankle", "hip2", "knee2", "foot2"])
    assert both == [[(1, 1), (2, 2), (3, 3)], [(4, 4), (5, 5), (6, 6)]]
    # a leg missing its hip ends at the unmapped root: no leg, the other still counts
    assert legs(["knee", "ankle", "hip2", "knee2", "foot2"]) == [[(4, 4), (5, 5), (6, 6)]]
    assert legs(["knee", "ankle"]) == []
    # a mapped root can be a leg's top joint
    assert legs(["root", "knee", "ankle"]) == [[(0, 0), (2, 2), (3, 3)]]
    # an ankle must be one by name on both sides
    assert _legs(parents, {3: 3, 2: 2, 1: 1}, index, {"toe": 3, "knee": 2, "hip": 1},
                 {"ankle": "toe", "knee": "knee", "hip": "hip"}) == []


def test_the_bone_of_a_joint_runs_to_the_mapped_joint_nearest_its_own_y_axis():
    from mocap2usd.commands.retarget import _mapped_below
    # joint 0 at (0, -10, 0), +Y up its axis; children at chosen offsets from it
    offsets = {1: (1, 0, 0), 2: (0, 0, 0), 3: (0, -1, 0), 4: (0, 2, 0),
               5: (0, 0.5, 0.1), 6: (3, 1, 0)}
    world = np.tile(np.eye(4), (7, 1, 1))
    world[0, :3, 3] = (0, -10, 0)
    for c, d in offsets.items():
        world[c, :3, 3] = np.add((0, -10, 0), d)
    parents = [-1, 0, 0, 0, 0, 0, 0]

    def below(mapped, w=world):
        return _mapped_below(parents, set(mapped), 0, w)
    assert below([1, 2, 3, 4]) == 4                  # straight up its axis
    assert below([1, 2, 3]) == 1                      # across beats down
    assert below([2, 3]) == 3                         # down beats a bone of no length
    assert below([3, 2]) == 3
    assert below([5, 6]) == 5                         # by angle, not by distance
    assert below([]) is None
    scaled = world.copy()
    scaled[0, :3, :3] *= 2.0                          # a scaled joint's axis: still +Y
    assert below([2, 3], scaled) == 3
    assert below([1, 2, 3, 4], scaled) == 4


def test_least_rotation_of_opposite_vectors_off_the_axes_is_a_proper_half_turn():
    a = np.array([0.8, 0.48, 0.36])
    r = least_rotation(a, -a)
    assert np.allclose(r @ a, -a, atol=1e-15)
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-15)


def test_the_rest_pad_is_nothing_when_the_extent_lies_inside_the_joints(sample_take,
                                                                       tmp_path):
    pos = np.array(list(_rest_positions(Usd.Stage.Open(str(RIGIFY))).values()))
    for name, lo, hi, pad in (("inside", pos.min(axis=0) + 0.05, pos.max(axis=0) - 0.05, 0),
                              ("below", pos.min(axis=0) - [0.1, 0.5, 0.3],
                               pos.max(axis=0) + [0.05, 0.4, 0.15], 0.5)):
        path = tmp_path / f"{name}.usda"
        layer = Sdf.Layer.CreateNew(str(path))
        layer.subLayerPaths.append(str(RIGIFY))
        layer.Save()
        stage = Usd.Stage.Open(str(path))
        stage.SetDefaultPrim(stage.GetPrimAtPath("/root"))
        UsdGeom.Boundable(stage.GetPrimAtPath("/root/metarig")).CreateExtentAttr(
            Vt.Vec3fArray([Gf.Vec3f(*lo), Gf.Vec3f(*hi)]))
        stage.Save()
        out = tmp_path / f"{name}.out.usda"
        retarget(sample_take, out, to=path, map="cmu-rigify")
        bounds, result = _joint_bounds(out)
        extent = UsdGeom.Boundable(result.GetPrimAtPath("/root/metarig")).GetExtentAttr()
        got = np.array([extent.Get(t) for t in range(1, 241)])
        assert np.abs(got - (bounds + [[-pad], [pad]])).max() < 2e-5, name


def test_an_unknown_map_lists_every_shipped_map(monkeypatch):
    import sys
    monkeypatch.setattr(sys.modules["mocap2usd.commands.retarget"], "shipped_maps", lambda: {"b-map": Path("b"), "a-map": Path("a")})
    with pytest.raises(UsageError) as e:
        resolve_map("nonesuch")
    assert str(e.value) == "map nonesuch: no such file, nor a shipped map (shipped: a-map, b-map)"


#: Rigify bones and the source joints each one's direction follows (the map's joints, and
#: past CMU's root, which has no length, the next bone down), written out by hand.
RIGIFY_RUNS = {("spine", "spine_001"): ("lowerback", "upperback"),     # root: no length
               ("spine_001", "spine_002"): ("lowerback", "upperback"),
               ("spine_003", "spine_004"): ("thorax", "lowerneck"),
               ("upper_arm_L", "forearm_L"): ("lhumerus", "lradius"),
               ("forearm_R", "hand_R"): ("rradius", "rwrist"),
               ("hand_L", "f_middle_01_L"): ("lwrist", "lfingers"),   # lhand bends the run
               ("thigh_R", "shin_R"): ("rfemur", "rtibia"),
               ("shin_L", "foot_L"): ("ltibia", "lfoot"),
               ("foot_R", "toe_R"): ("rfoot", "rtoes")}


def test_every_rigify_bone_points_exactly_along_its_source_run(sample_take, tmp_path):
    """The direction transfer itself, feet and hands included (flat feet and rest hands turn
    them otherwise; the plant and the floor bend the legs where they must)."""
    out = tmp_path / "walk.rigify.usda"
    retarget(sample_take, out, to=RIGIFY, map="cmu-rigify", flat_feet=False, plant=False,
             rest_hands=False)
    times = list(range(1, 241, 7))
    take = Usd.Stage.Open(str(sample_take))
    src = joint_world(take, times)[..., 3, :3]
    src = np.stack([src[..., 0], -src[..., 2], src[..., 1]], axis=-1)      # Y up -> Z up
    got = joint_world(Usd.Stage.Open(str(out)), times)[..., 3, :3]
    s_names = _leaf_names(take, "/walk/walk_Skeleton")
    d_names = _leaf_names(Usd.Stage.Open(str(RIGIFY)), SKELETON)
    for (t0, t1), (s0, s1) in RIGIFY_RUNS.items():
        d = got[:, d_names.index(t1)] - got[:, d_names.index(t0)]
        s = src[:, s_names.index(s1)] - src[:, s_names.index(s0)]
        cos = np.sum(d * s, axis=1) / np.linalg.norm(d, axis=1) / np.linalg.norm(s, axis=1)
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.01, (t0, t1)


def test_a_translated_character_pads_its_extent_in_the_skelroots_own_space(sample_take,
                                                                         tmp_path, hero):
    """The asset's /root moved 5 m along x: extents stay in the SkelRoot's space, 0.4 past
    the joints there, as the asset's own rest extent is."""
    stage = Usd.Stage.Open(str(hero))
    UsdGeom.Xformable(stage.GetPrimAtPath("/root")).AddTranslateOp().Set(Gf.Vec3d(5, 0, 0))
    stage.Save()
    out = tmp_path / "moved.usda"
    retarget(sample_take, out, to=hero, map="cmu-rigify")
    bounds, result = _joint_bounds(out)
    extent = UsdGeom.Boundable(result.GetPrimAtPath("/root/metarig")).GetExtentAttr()
    got = np.array([extent.Get(t) for t in range(1, 241)])
    assert np.abs(got - (bounds - [5, 0, 0] + [[-0.4], [0.4]])).max() < 2e-5


def test_the_layer_takes_the_takes_frame_rate_and_the_assets_default_prim(sample_take,
                                                                         tmp_path):
    def shot_rate(stage):
        stage.SetFramesPerSecond(24)
    take = tmp_path / "take.usda"
    Sdf.Layer.FindOrOpen(str(sample_take)).Export(str(take))
    stage = Usd.Stage.Open(str(take))
    shot_rate(stage)
    stage.GetRootLayer().Save()
    hero = tmp_path / "other.usda"
    layer = Sdf.Layer.CreateNew(str(hero))
    layer.subLayerPaths.append(str(RIGIFY))
    layer.Save()
    stage = Usd.Stage.Open(str(hero))
    stage.SetDefaultPrim(UsdGeom.Xform.Define(stage, "/Other").GetPrim())
    stage.Save()
    out = tmp_path / "rated.usda"
    retarget(take, out, to=hero, map="cmu-rigify")
    written = Sdf.Layer.FindOrOpen(str(out))
    assert (written.timeCodesPerSecond, written.framesPerSecond, written.defaultPrim) == (
        120.0, 24.0, "Other")
    names = written.GetPrimAtPath(SKELETON).attributes["jointNames"]
    assert names.variability == Sdf.VariabilityUniform
    rigify = Usd.Stage.Open(str(RIGIFY))
    assert list(names.default) == _leaf_names(rigify, SKELETON)


def test_a_retarget_never_writes_over_the_take_even_with_force(sample_take, tmp_path):
    take = tmp_path / "take.usda"
    Sdf.Layer.FindOrOpen(str(sample_take)).Export(str(take))
    before = take.read_bytes()
    with pytest.raises(UsageError) as e:
        retarget(take, take, to=RIGIFY, map="cmu-rigify", force=True)
    assert str(e.value) == (f"{take}: refusing to write over the source {take} or a layer "
                            f"of its stack (even with force=True)")
    assert take.read_bytes() == before


def test_a_map_naming_a_character_joint_twice_points_at_the_token(sample_take, tmp_path):
    twice = _map_file(tmp_path, {"root": "spine", "lfemur": "thigh_L", "rfemur": "thigh_L"})
    with pytest.raises(ParseError) as e:
        retarget(sample_take, tmp_path / "x.usda", to=RIGIFY, map=twice)
    assert (e.value.line, e.value.token) == (5, "thigh_L")


def test_the_time_it_took_is_the_time_it_took(sample_take, tmp_path):
    import time
    before = time.perf_counter()
    result = retarget(sample_take, tmp_path / "x.usda", to=RIGIFY, map="cmu-rigify")
    assert 0 < result.seconds <= time.perf_counter() - before


def test_a_file_that_appears_while_retargeting_is_left_as_it_is(sample_take, tmp_path,
                                                               monkeypatch):
    out = tmp_path / "x.usda"
    intrude_on_save(monkeypatch, out)
    with pytest.raises(UsageError) as e:
        retarget(sample_take, out, to=RIGIFY, map="cmu-rigify")
    assert str(e.value) == (f"{out}: appeared while this run was writing it; left as it is "
                            f"(use force=True to overwrite)")
    assert out.read_text() == "another run's\n"


def test_a_layer_that_does_not_validate_names_what_it_is(sample_take, tmp_path):
    """A second, incomplete Skeleton in the asset fails validation of the output."""
    hero = tmp_path / "two.usda"
    Sdf.Layer.FindOrOpen(str(RIGIFY)).Export(str(hero))
    stage = Usd.Stage.Open(str(hero))
    _skeleton(stage, "/root/metarig/spare")
    stage.Save()
    out = tmp_path / "x.usda"
    with pytest.raises(ConversionError) as e:
        retarget(sample_take, out, to=hero, map="cmu-rigify", skeleton=SKELETON)
    assert str(e.value).splitlines()[0] == \
        f"{out}: the written retargeted character does not validate:"
    assert not out.exists()


def _take_with(sample_take, tmp_path, name, rest=None, moving=None):
    """The sample with joint ``rest`` {name: translation} in its restTransforms, and
    ``moving`` {name: translation} at every frame of its animation."""
    path = tmp_path / name
    Sdf.Layer.FindOrOpen(str(sample_take)).Export(str(path))
    stage = Usd.Stage.Open(str(path))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/walk/walk_Skeleton"))
    names = [str(j).rsplit("/", 1)[-1] for j in skel.GetJointsAttr().Get()]
    for attr in (skel.GetRestTransformsAttr(), skel.GetBindTransformsAttr()):
        mats = list(attr.Get())
        for n, v in (rest or {}).items():
            m = Gf.Matrix4d(mats[names.index(n)])
            m.SetTranslateOnly(Gf.Vec3d(*v))
            mats[names.index(n)] = m
        attr.Set(Vt.Matrix4dArray(mats))
    translations = UsdSkel.Animation(stage.GetPrimAtPath("/walk/walk_Animation")) \
        .GetTranslationsAttr()
    for t in translations.GetTimeSamples():
        values = np.array(translations.Get(t))
        for n, v in (moving or {}).items():
            values[names.index(n)] = v
        translations.Set(Vt.Vec3fArray.FromNumpy(values.astype(np.float32)), t)
    stage.GetRootLayer().Save()
    return path


def _spine_direction_error(take, out):
    """Degrees between Rigify's spine bone and the take's lowerback -> upperback."""
    times = list(range(1, 241, 11))
    stage = Usd.Stage.Open(str(take))
    src = joint_world(stage, times)[..., 3, :3]
    src = np.stack([src[..., 0], -src[..., 2], src[..., 1]], axis=-1)
    got = joint_world(Usd.Stage.Open(str(out)), times)[..., 3, :3]
    d = got[:, 1] - got[:, 0]                                  # spine -> spine_001
    s = src[:, 14] - src[:, 13]                                # lowerback -> upperback
    cos = np.sum(d * s, axis=1) / np.linalg.norm(d, axis=1) / np.linalg.norm(s, axis=1)
    return float(np.degrees(np.arccos(np.clip(cos, -1, 1))).max())


@pytest.mark.parametrize("rest,moving", [
    ({"root": (0, 90, 0)}, None),                          # a root at rest off the origin
    # 1.3e-7 cm = 1.3e-9 m: under 1e-9 times the figure's height (1.7 m), so no length
    ({"lowerback": (0, 1.3e-7, 0)}, {"lowerback": (0, 1.3e-7, 0)}),
], ids=["root-off-origin", "hair"])
def test_a_bone_of_no_length_is_skipped_wherever_it_lies(sample_take, tmp_path, rest, moving):
    take = _take_with(sample_take, tmp_path, "take.usda", rest, moving)
    out = tmp_path / "x.usda"
    retarget(take, out, to=RIGIFY, map="cmu-rigify")
    assert _spine_direction_error(take, out) < 0.01


@pytest.mark.parametrize("rest,moving", [
    ({"lowerback": (0, 1, 0)}, None),          # the spine's run: rotations and positions
    (None, {"ltoes_end": (0, 0, 0)}),          # a leaf's (toe_L): its rotation alone
], ids=["spine", "toe"])
def test_a_source_bone_that_collapses_in_motion_is_not_finite_motion(sample_take, tmp_path,
                                                                   rest, moving):
    """A source bone with length at rest but none at any frame: the run has no direction
    to follow."""
    import warnings
    take = _take_with(sample_take, tmp_path, "take.usda", rest=rest, moving=moving)
    out = tmp_path / "x.usda"
    with pytest.raises(ConversionError) as e, warnings.catch_warnings():
        warnings.simplefilter("error")          # the message alone, no numpy warnings
        retarget(take, out, to=RIGIFY, map="cmu-rigify", flat_feet=False)
    assert str(e.value) == "the retargeted motion is not finite; validate the take"
    assert not out.exists()
    if moving:          # flat feet turn the toe as the source's toe turns: no direction needed
        retarget(take, out, to=RIGIFY, map="cmu-rigify")
        assert out.is_file()


def test_no_flat_feet_is_recorded_and_kept_by_refresh(sample_take, tmp_path, capsys):
    out = tmp_path / "walk.rigify.usdc"
    assert main(["retarget", str(sample_take), "-o", str(out), "--to", str(RIGIFY), "--map",
                 "cmu-rigify", "--no-flat-feet"]) == 0
    record = Sdf.Layer.FindOrOpen(str(out)).customLayerData["mocap2usd"]["retarget"]
    assert (record["flat_feet"], dict(record["feet"])) == (False, {})
    before = out.read_bytes()
    assert main(["retarget", "--refresh", str(out)]) == 0
    assert out.read_bytes() == before                 # the same layer, feet and all
    capsys.readouterr()
    assert main(["retarget", "--refresh", str(out), "--no-flat-feet"]) == 2
    assert capsys.readouterr().err == ("mocap2usd retarget: error: --refresh remakes a layer "
                                       "from its own record; it takes no --no-flat-feet\n")


@pytest.mark.parametrize("rest_hands", [True, False])
def test_refresh_keeps_whether_the_hands_and_head_turned_from_the_rest(sample_take, tmp_path,
                                                                       rest_hands):
    from mocap2usd.commands.retarget import refresh
    out = tmp_path / "walk.rigify.usda"
    made = retarget(sample_take, out, to=RIGIFY, map="cmu-rigify", rest_hands=rest_hands)
    assert made.rest_hands == (["hand_L", "hand_R", "spine_006"] if rest_hands else [])
    before = joint_world(Usd.Stage.Open(str(out)), [1.0, 120.0])
    again = refresh(out)
    assert again.rest_hands == made.rest_hands
    np.testing.assert_allclose(joint_world(Usd.Stage.Open(str(out)), [1.0, 120.0]), before,
                               atol=1e-6)


def test_no_rest_hands_on_the_command_line_points_the_hands_along_the_source(sample_take,
                                                                             tmp_path):
    a, b = tmp_path / "rest.usda", tmp_path / "direction.usda"
    assert main(["retarget", str(sample_take), "-o", str(a), "--to", str(RIGIFY), "--map",
                 "cmu-rigify", "--quiet"]) == 0
    assert main(["retarget", str(sample_take), "-o", str(b), "--to", str(RIGIFY), "--map",
                 "cmu-rigify", "--no-rest-hands", "--quiet"]) == 0
    names = _leaf_names(Usd.Stage.Open(str(RIGIFY)), SKELETON)
    wa = joint_world(Usd.Stage.Open(str(a)), [60.0])[0]
    wb = joint_world(Usd.Stage.Open(str(b)), [60.0])[0]
    hand, arm = names.index("hand_L"), names.index("forearm_L")
    assert np.abs(wa[arm] - wb[arm]).max() < 1e-9                  # the arm is the same
    assert np.abs(wa[hand, :3, :3] - wb[hand, :3, :3]).max() > 1e-2   # the hand is not
    assert main(["retarget", "--refresh", str(b), "--no-rest-hands"]) == 2
