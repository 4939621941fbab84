"""retarget: a take on a studio character, as a layer over the character asset, checked
through UsdSkel's evaluation of the composed character stage (and Blender's importer)."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom, UsdSkel

from conftest import module_scope, ROOT, shared
from mocap2usd import convert
from mocap2usd.cli import main
from mocap2usd.options import ConvertOptions
from mocap2usd.commands.retarget import retarget
from mocap2usd.usd.validate import validate_file
from usdeval import joint_world, skeleton_query, write_character

RIGIFY = ROOT / "mocap2usd" / "characters" / "rigify.usdc"
SHIPPED = ROOT / "mocap2usd" / "maps" / "cmu-rigify.json"

#: The bones the test checks on Rigify (joint -> the joint its bone runs to), written out by
#: hand from the metarig's hierarchy, and the extremities (their own +Y).
CHAIN = [("spine", "spine_001"), ("spine_001", "spine_002"), ("spine_002", "spine_003"),
         ("spine_003", "spine_004"), ("spine_004", "spine_005"), ("spine_005", "spine_006")]
for _s in "LR":
    CHAIN += [(f"shoulder_{_s}", f"upper_arm_{_s}"), (f"upper_arm_{_s}", f"forearm_{_s}"),
              (f"forearm_{_s}", f"hand_{_s}"),
              (f"thigh_{_s}", f"shin_{_s}"), (f"shin_{_s}", f"foot_{_s}")]
TIPS = {}
for _s, _c in (("L", "l"), ("R", "r")):
    TIPS.update({f"f_middle_01_{_s}": (f"{_c}fingers", f"{_c}fingers_end"),
                 f"thumb_01_{_s}": (f"{_c}thumb", f"{_c}thumb_end")})
#: The hands and head (character joint, the mapped joint it hangs from; their sources): they
#: turn from the character's rest as the source's turn from theirs, relative to the parent.
HANDS_AND_HEAD = [("spine_006", "spine_005", "head", "upperneck")] + [
    (f"hand_{_s}", f"forearm_{_s}", f"{_c}wrist", f"{_c}radius")
    for _s, _c in (("L", "l"), ("R", "r"))]
#: The feet and toes (character joint -> source joint): they take the source's turn from
#: its stance, not its bones' directions (the two rests' feet differ by 20° and more).
FEET = {f"{j}_{_s}": f"{_c}{src}" for _s, _c in (("L", "l"), ("R", "r"))
        for j, src in (("foot", "foot"), ("toe", "toes"))}


def _names(stage):
    skel = next(UsdSkel.Skeleton(p) for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))
    return [str(j).rsplit("/", 1)[-1] for j in skel.GetJointsAttr().Get()]


#: +90° about X: a Y-up stage's vectors in a Z-up world (column vectors).
Y_UP_TO_Z_UP = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])


def _source_world(take, times):
    """(T, J, 4, 4) the take's joint transforms in a Z-up, metres world (as a column-vector
    rotation block and position), from UsdSkel, turned +90° about X by hand."""
    stage = Usd.Stage.Open(str(take))
    w = joint_world(stage, times).transpose(0, 1, 3, 2)        # column-vector
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    if UsdGeom.GetStageUpAxis(stage) == "Y":
        turn = Y_UP_TO_Z_UP
        w = w.copy()
        w[..., :3, :3] = turn @ w[..., :3, :3]
        w[..., :3, 3] = w[..., :3, 3] @ turn.T
    w[..., :3, 3] *= mpu
    return w, _names(stage)


def _target_world(out, times):
    stage = Usd.Stage.Open(str(out))
    w = joint_world(stage, times).transpose(0, 1, 3, 2)
    w[..., :3, 3] *= UsdGeom.GetStageMetersPerUnit(stage)
    return w, _names(stage)


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _degrees(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(_unit(a) * _unit(b), axis=-1), -1, 1)))


def _map(path=SHIPPED):
    return json.loads(path.read_text())["joints"]


@pytest.fixture(scope=module_scope)
def takes(tmp_path_factory):
    out = {}
    for name in ("07_05-walk", "punch_kick"):
        asf, amc = shared(name)
        path = tmp_path_factory.mktemp(name) / f"{name}.usdc"
        convert(asf, amc, path)
        out[name] = path
    return out


@pytest.fixture(scope=module_scope)
def on_rigify(takes, tmp_path_factory):
    folder = tmp_path_factory.mktemp("rigify")
    before = hashlib.sha256(RIGIFY.read_bytes()).hexdigest()
    outs = {}
    for name, take in takes.items():
        outs[name] = folder / f"{name}.rigify.usda"
        # the direction transfer alone: the plant below bends planted legs on purpose
        retarget(take, outs[name], to=RIGIFY, map="cmu-rigify", plant=False)
    return outs, before


def _bone_directions(take, out, inverse, chain=CHAIN, tips=TIPS):
    stage = Usd.Stage.Open(str(out))
    times = np.arange(stage.GetStartTimeCode(), stage.GetEndTimeCode() + 0.5)
    src, src_names = _source_world(take, times)
    dst, dst_names = _target_world(out, times)
    pairs = []
    for a, b in chain:
        d_t = dst[:, dst_names.index(b), :3, 3] - dst[:, dst_names.index(a), :3, 3]
        sa, sb = src_names.index(inverse[a]), src_names.index(inverse[b])
        d_s = src[:, sb, :3, 3] - src[:, sa, :3, 3]
        if np.linalg.norm(d_s, axis=-1).max() < 1e-9:
            continue           # CMU's root has no bone: lowerback starts where root is
        pairs.append((a, d_t, d_s))
    for a, (sa, sb) in tips.items():
        d_t = dst[:, dst_names.index(a), :3, 1]
        d_s = src[:, src_names.index(sb), :3, 3] - src[:, src_names.index(sa), :3, 3]
        pairs.append((a, d_t, d_s))
    return pairs, src, dst, src_names, dst_names


@pytest.mark.parametrize("name", ["07_05-walk", "punch_kick"])
def test_every_mapped_bone_points_where_the_source_bone_points(takes, on_rigify, name):
    outs, _ = on_rigify
    inverse = {v: k for k, v in _map().items()}
    pairs, *_ = _bone_directions(takes[name], outs[name], inverse)
    assert len(pairs) == 5 + 10 + 4         # every chain bone but the root's, the feet's
    #                                          and the hands', the finger and thumb tips
    for joint, d_t, d_s in pairs:
        worst = _degrees(d_t, d_s).max()
        assert worst < 1.0, (joint, worst)


def _rotations(world):
    """The rotation blocks of (T, J, 4, 4) column-vector transforms, scale divided out."""
    r = world[..., :3, :3]
    return r / np.linalg.norm(r, axis=-2, keepdims=True)


def _turn_in_parent(world, rest, j, p):
    """(T, 3, 3) joint j's rotation relative to joint p's, times its rest's inverse."""
    rel = np.swapaxes(world[:, p], -1, -2) @ world[:, j]
    rel0 = rest[p].T @ rest[j]
    return rel @ rel0.T


def _rest_rotations(path):
    """(J, 3, 3) the rest's world rotations (column-vector, Z up as ``_source_world``)."""
    stage = Usd.Stage.Open(str(path))
    query = skeleton_query(stage)
    skel = np.array(query.ComputeJointSkelTransforms(Usd.TimeCode.Default(), True))
    to_world = np.array(UsdGeom.Xformable(query.GetPrim()).ComputeLocalToWorldTransform(
        Usd.TimeCode.Default()))
    r = _rotations((skel @ to_world).transpose(0, 2, 1))
    if UsdGeom.GetStageUpAxis(stage) == "Y":
        r = Y_UP_TO_Z_UP @ r
    return r


def _angle(r):
    return np.degrees(np.arccos(np.clip((np.trace(r, axis1=-2, axis2=-1) - 1) / 2, -1, 1)))


@pytest.mark.parametrize("name", ["07_05-walk", "punch_kick"])
def test_hands_and_head_turn_from_the_characters_rest_as_the_sources_turn_from_theirs(
        takes, on_rigify, name):
    """Relative to the bone each hangs from, the character's hand (head) turns from its own
    rest by the source wrist's (head's) turn from its rest: the same angle at every frame
    and between any two frames, so a source standing as at its rest leaves the character's
    hands and head as they are in the character's rest."""
    outs, _ = on_rigify
    stage = Usd.Stage.Open(str(outs[name]))
    times = np.arange(stage.GetStartTimeCode(), stage.GetEndTimeCode() + 0.5)
    src, src_names = _source_world(takes[name], times)
    dst, dst_names = _target_world(outs[name], times)
    src_rest = _rest_rotations(takes[name])
    dst_rest = _rest_rotations(outs[name])
    src, dst = _rotations(src), _rotations(dst)
    for j, p, s, s_p in HANDS_AND_HEAD:
        d_dst = _turn_in_parent(dst, dst_rest, dst_names.index(j), dst_names.index(p))
        d_src = _turn_in_parent(src, src_rest, src_names.index(s), src_names.index(s_p))
        assert _angle(d_src).max() > 5.0, j                 # the source's wrist does turn
        np.testing.assert_allclose(_angle(d_dst), _angle(d_src), atol=0.05, err_msg=j)
        between = np.swapaxes(d_dst[:-1], -1, -2) @ d_dst[1:]
        np.testing.assert_allclose(_angle(between), _angle(
            np.swapaxes(d_src[:-1], -1, -2) @ d_src[1:]), atol=0.05, err_msg=j)


def _signed_twist(primary, a, b):
    """Angle (degrees) from ``a`` to ``b`` about ``primary``, both projected across it."""
    p = _unit(primary)
    a = _unit(a - np.sum(a * p, axis=-1, keepdims=True) * p)
    b = _unit(b - np.sum(b * p, axis=-1, keepdims=True) * p)
    return np.degrees(np.arctan2(np.sum(np.cross(a, b) * p, axis=-1), np.sum(a * b, axis=-1)))


@pytest.mark.parametrize("name", ["07_05-walk", "punch_kick"])
def test_the_twist_follows_the_source_at_the_hands(takes, on_rigify, name):
    """A second direction per hand: the thumb bone (the hand runs wrist -> fingers). The
    angle between the character's and the source's second direction, about the source's
    bone, stays what it was (within 5°) whatever the source's twist does. (The feet turn
    exactly as the source's feet turn: see the flat-foot test.)"""
    outs, _ = on_rigify
    stage = Usd.Stage.Open(str(outs[name]))
    times = np.arange(stage.GetStartTimeCode(), stage.GetEndTimeCode() + 0.5)
    src, sn = _source_world(takes[name], times)
    dst, dn = _target_world(outs[name], times)

    def d(w, names, a, b):
        return w[:, names.index(b), :3, 3] - w[:, names.index(a), :3, 3]
    for s, c in (("L", "l"), ("R", "r")):
        for (ta, tb), (sa, sb, sc) in (
                ((f"hand_{s}", f"thumb_01_{s}"), (f"{c}wrist", f"{c}fingers", f"{c}thumb")),):
            primary = d(src, sn, sa, sb)
            second_s = d(src, sn, sc, sc + "_end")
            second_t = dst[:, dn.index(tb), :3, 1]
            twist = _signed_twist(primary, second_s, second_t)
            spread = np.abs(np.angle(np.exp(1j * np.radians(twist - np.median(twist)))))
            assert np.degrees(spread).max() < 5.0, (ta, np.degrees(spread).max())
            # the source itself does twist, so the check can fail
            own = _signed_twist(primary, second_s, np.broadcast_to(
                np.array([0.0, 0.0, 1.0]), second_s.shape))
            assert np.ptp(np.unwrap(np.radians(own))) > np.radians(5) or name != "punch_kick"


def _turn_from_rest(world, rest, j):
    """(T, 3, 3) joint ``j``'s world rotation from its rest (ΔR = R·R⁰ᵀ)."""
    return world[:, j, :3, :3] @ rest[j, :3, :3].T


def _tilt(turn):
    """(T,) degrees between the up axis (Z) and the up axis turned by ``turn``."""
    return np.degrees(np.arccos(np.clip(turn[:, 2, 2], -1, 1)))


def _flat_frames(take):
    """{"l": (F,) bool, "r": ...}: the frames each source foot lies flat (the contact rule
    on every joint of the foot), from the take as it is read back."""
    from mocap2usd.commands.edit import mirror_pairs
    from mocap2usd.motion.contacts import flat_frames, foot_points
    from mocap2usd.usd.take import read_take
    fig = read_take(Usd.Stage.Open(str(take)))
    flat = flat_frames(fig, foot_points(fig, mirror_pairs(fig.names, None)[1]))
    return {"l": flat["left"], "r": flat["right"]}


@pytest.mark.parametrize("name", ["07_05-walk", "punch_kick"])
def test_a_foot_that_stands_flat_on_the_source_stands_flat_on_the_character(takes, on_rigify,
                                                                             name):
    """Where the source's foot lies flat, the character's foot is its rest turned about the
    up axis only (the tilt of its up axis under 4° at the median, where CMU's own feet are
    20°+ from their rest; at three quarters of those frames under 8°), and everywhere each
    foot and toe turns as the
    source's foot turns (the same rotation between any two frames, to 0.5°)."""
    outs, _ = on_rigify
    stage = Usd.Stage.Open(str(outs[name]))
    times = np.arange(stage.GetStartTimeCode(), stage.GetEndTimeCode() + 0.5)
    src, sn = _source_world(takes[name], times)
    dst, dn = _target_world(outs[name], times)
    src_rest, _ = _rest_world(takes[name])
    dst_rest, _ = _rest_world(outs[name])
    flat = _flat_frames(takes[name])
    for t_name, s_name in FEET.items():
        on = flat[s_name[0]]
        assert on.sum() > 15, (t_name, on.sum())
        d_t = _turn_from_rest(dst, dst_rest, dn.index(t_name))
        d_s = _turn_from_rest(src, src_rest, sn.index(s_name))
        if t_name.startswith("foot"):
            # (a toe bends on its own: only how it turns is the source's, below)
            tilt = _tilt(d_t[on])
            assert np.median(tilt) < 4.0 and np.percentile(tilt, 75) < 8.0, (t_name, tilt)
            assert np.median(_tilt(d_s[on])) > 15.0      # the source's own: the check bites
        # between any two frames, the character's foot turns as the source's does
        rel_t = d_t @ d_t[0].T
        rel_s = d_s @ d_s[0].T
        cos = (np.trace(rel_t @ np.swapaxes(rel_s, -1, -2), axis1=1, axis2=2) - 1) / 2
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.5, t_name


def test_the_layer_records_how_each_foot_was_calibrated(on_rigify):
    from pxr import Sdf
    outs, _ = on_rigify
    record = Sdf.Layer.FindOrOpen(str(outs["07_05-walk"])).customLayerData["mocap2usd"]
    feet = {k: dict(v) for k, v in dict(record["retarget"]["feet"]).items()}
    assert sorted(feet) == sorted(FEET)
    for joint, entry in feet.items():
        assert entry["method"] == "stance" and entry["stance_frames"] > 15
        assert 15.0 < entry["tilt_degrees"] < 35.0, (joint, entry)


def _leg(world, names, legs):
    """Thigh plus shin at rest (hip -> knee -> ankle), the mean over the legs, metres."""
    def length(a, b):
        return np.linalg.norm(world[names.index(a), :3, 3] - world[names.index(b), :3, 3])
    return float(np.mean([length(h, k) + length(k, a) for h, k, a in legs]))


def _rest_world(path):
    """(J, 4, 4) bind transforms in a Z-up metres world, column-vector, and the names."""
    stage = Usd.Stage.Open(str(path))
    skel = next(UsdSkel.Skeleton(p) for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))
    bind = np.array(skel.GetBindTransformsAttr().Get()).transpose(0, 2, 1)
    xf = np.array(UsdGeom.Xformable(skel.GetPrim()).ComputeLocalToWorldTransform(0)).T
    w = xf @ bind
    if UsdGeom.GetStageUpAxis(stage) == "Y":
        turn = np.eye(4)
        turn[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]
        w = turn @ w
    w[..., :3, 3] *= UsdGeom.GetStageMetersPerUnit(stage)
    return w, _names(stage)


def _root_path_and_feet(take, out, src_root, dst_root, src_feet, dst_feet, src_legs,
                        dst_legs):
    src_rest, sn = _rest_world(take)
    dst_rest, dn = _rest_world(out)
    k = _leg(dst_rest, dn, dst_legs) / _leg(src_rest, sn, src_legs)
    stage = Usd.Stage.Open(str(out))
    times = np.arange(stage.GetStartTimeCode(), stage.GetEndTimeCode() + 0.5)
    src, sn = _source_world(take, times)
    dst, dn = _target_world(out, times)
    s_path = src[:, sn.index(src_root), :2, 3]
    t_path = dst[:, dn.index(dst_root), :2, 3]
    travelled = np.linalg.norm(np.diff(s_path, axis=0), axis=1).sum() * k
    err = np.linalg.norm((t_path - t_path[0]) - k * (s_path - s_path[0]), axis=1).max()
    s_low = np.min([src[:, sn.index(j), 2, 3] for j in src_feet], axis=0) * k
    t_low = np.min([dst[:, dn.index(j), 2, 3] for j in dst_feet], axis=0)
    # (up to a constant: the lift puts the character's soles on the floor where the
    # source's feet touch it, whatever height the capture's floor was at)
    off = t_low - s_low
    return k, err, travelled, np.abs(off - np.median(off)).max()


def test_the_hips_travel_the_source_path_times_the_leg_ratio_and_feet_stay_down(takes,
                                                                              on_rigify):
    outs, _ = on_rigify
    k, err, travelled, feet = _root_path_and_feet(
        takes["07_05-walk"], outs["07_05-walk"], "root", "spine",
        ["lfoot", "ltoes", "rfoot", "rtoes"], ["foot_L", "toe_L", "foot_R", "toe_R"],
        [("lfemur", "ltibia", "lfoot"), ("rfemur", "rtibia", "rfoot")],
        [("thigh_L", "shin_L", "foot_L"), ("thigh_R", "shin_R", "foot_R")])
    assert 1.0 < k < 1.3 and travelled > 3.0
    assert err < 0.01 * travelled
    # (2.0 cm with the feet along their bones; flat feet put the ball where the character's
    # rest foot has it, and the ball is the lowest mapped foot joint at toe-off)
    assert feet < 0.025, feet


@pytest.fixture(scope=module_scope)
def renamed_character(tmp_path_factory):
    """CMU subject 09 (other proportions) as a character asset: its rest skeleton with
    every joint renamed ``c_<name>``, Z up, metres, no animation; and the map to it."""
    asf, amc = shared("09_06-run")
    folder = tmp_path_factory.mktemp("hero")
    take = folder / "09.usdc"
    convert(asf, amc, take, ConvertOptions(units="m", up_axis="Z"))
    src = Usd.Stage.Open(str(take))
    skel = next(UsdSkel.Skeleton(p) for p in src.Traverse() if p.IsA(UsdSkel.Skeleton))
    paths = [str(j) for j in skel.GetJointsAttr().Get()]
    renamed = ["/".join("c_" + e for e in p.split("/")) for p in paths]
    hero = write_character(folder / "hero.usda", renamed, skel.GetRestTransformsAttr().Get(),
                           skel.GetBindTransformsAttr().Get(), "Z", 1.0)
    names = [p.rsplit("/", 1)[-1] for p in paths]
    joints = {n: "c_" + n for n in names if not n.endswith("_end") and n != "lhipjoint"
              and n != "rhipjoint"}
    mapping = folder / "to_hero.json"
    mapping.write_text(json.dumps({"joints": joints}, indent=1))
    return hero, mapping, joints


def test_a_second_cmu_skeleton_renamed_through_a_map_keeps_directions_and_scales_the_path(
        takes, renamed_character, tmp_path):
    hero, mapping, joints = renamed_character
    before = hero.read_bytes()
    out = tmp_path / "walk.hero.usda"
    retarget(takes["07_05-walk"], out, to=hero, map=mapping, plant=False)
    assert hero.read_bytes() == before
    inverse = {v: k for k, v in joints.items()}
    chain = [("c_lfemur", "c_ltibia"), ("c_ltibia", "c_lfoot"), ("c_rfemur", "c_rtibia"),
             ("c_lhumerus", "c_lradius"), ("c_rradius", "c_rwrist"), ("c_lowerback",
                                                                      "c_upperback")]
    pairs, *_ = _bone_directions(takes["07_05-walk"], out, inverse, chain=chain, tips={})
    for joint, d_t, d_s in pairs:
        assert _degrees(d_t, d_s).max() < 1.0, joint
    k, err, travelled, feet = _root_path_and_feet(
        takes["07_05-walk"], out, "root", "c_root", ["lfoot", "ltoes", "rfoot", "rtoes"],
        ["c_lfoot", "c_ltoes", "c_rfoot", "c_rtoes"],
        [("lfemur", "ltibia", "lfoot"), ("rfemur", "rtibia", "rfoot")],
        [("c_lfemur", "c_ltibia", "c_lfoot"), ("c_rfemur", "c_rtibia", "c_rfoot")])
    assert abs(k - 1) > 0.02                            # the proportions do differ
    assert err < 0.01 * travelled and feet < 0.02, (k, err, feet)
    assert not [f for f in validate_file(out) if f.is_error]


def test_the_asset_is_untouched_and_the_layer_binds_a_new_animation(on_rigify):
    outs, before = on_rigify
    assert hashlib.sha256(RIGIFY.read_bytes()).hexdigest() == before
    out = outs["07_05-walk"]
    stage = Usd.Stage.Open(str(out))
    layer = stage.GetRootLayer()
    assert (out.parent / layer.subLayerPaths[0]).resolve() == RIGIFY.resolve()
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/root/metarig/metarig"))
    anim = UsdSkel.BindingAPI(skel).GetAnimationSourceRel().GetTargets()
    assert len(anim) == 1
    animation = UsdSkel.Animation(stage.GetPrimAtPath(anim[0]))
    joints = [str(j) for j in animation.GetJointsAttr().Get()]
    all_joints = [str(j) for j in skel.GetJointsAttr().Get()]
    assert len(joints) == 27 and set(joints) < set(all_joints)
    assert joints == [j for j in all_joints if j in joints]          # the character's order
    assert UsdGeom.GetStageUpAxis(stage) == "Z" and UsdGeom.GetStageMetersPerUnit(stage) == 1
    assert stage.GetTimeCodesPerSecond() == 120
    record = layer.customLayerData["mocap2usd"]["retarget"]
    assert record["source_sha256"] == before
    assert record["inputs"]["map"]["sha256"] == hashlib.sha256(SHIPPED.read_bytes()).hexdigest()
    assert not [f for f in validate_file(out) if f.is_error]
    # an unmapped joint keeps its rest transform
    rest = np.array(skel.GetRestTransformsAttr().Get())
    times = [stage.GetStartTimeCode(), stage.GetEndTimeCode()]
    w = joint_world(stage, times)
    i = [j.rsplit("/", 1)[-1] for j in all_joints].index("heel_02_L")
    p = all_joints.index(all_joints[i].rsplit("/", 1)[0])
    local = w[:, i] @ np.linalg.inv(w[:, p])
    assert np.abs(local - rest[i]).max() < 1e-5


def test_an_unknown_joint_in_a_map_exits_1_naming_the_joint_and_its_line(takes, tmp_path,
                                                                       capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('{\n  "joints": {\n    "root": "spine",\n    "lfemur": "thigh.L"\n  }\n}\n')
    out = tmp_path / "x.usda"
    code = main(["retarget", str(takes["07_05-walk"]), "-o", str(out), "--to", str(RIGIFY),
                 "--map", str(bad)])
    err = capsys.readouterr().err
    # Blender's own spelling of a bone (thigh.L) is the USD joint thigh_L: the map gets past
    # its names, to what it lacks
    assert code == 2 and "the map names no leg" in err and "thigh.L" not in err
    assert not out.exists()
    bad.write_text('{\n  "joints": {\n    "root": "spine",\n    "lfemur": "thighL"\n  }\n}\n')
    code = main(["retarget", str(takes["07_05-walk"]), "-o", str(out), "--to", str(RIGIFY),
                 "--map", str(bad)])
    err = capsys.readouterr().err
    assert code == 1 and f"{bad}:4:" in err and "'thighL'" in err and "thigh_L" in err
    assert not out.exists()
    bad.write_text('{"joints": {"root": "spine", "lfemr": "thigh_L"}}')
    assert main(["retarget", str(takes["07_05-walk"]), "-o", str(out), "--to", str(RIGIFY),
                 "--map", str(bad)]) == 1
    assert "'lfemr'" in capsys.readouterr().err


def test_a_changed_take_or_map_is_flagged_and_refresh_remakes_it(tmp_path, capsys):
    asf, amc = shared("07_05-walk")
    take = tmp_path / "walk.usdc"
    convert(asf, amc, take)
    mapping = tmp_path / "map.json"
    mapping.write_text(SHIPPED.read_text())
    out = tmp_path / "walk.rigify.usda"
    retarget(take, out, to=RIGIFY, map=mapping)
    assert not [f for f in validate_file(out) if f.is_error]
    convert(asf, amc, take, ConvertOptions(rate=30), force=True)
    errors = [str(f) for f in validate_file(out) if f.is_error]
    assert any("StaleRetarget" in f and "take" in f and "--refresh" in f for f in errors)
    assert main(["retarget", "--refresh", str(out)]) == 0
    capsys.readouterr()
    assert not [f for f in validate_file(out) if f.is_error]
    assert Usd.Stage.Open(str(out)).GetTimeCodesPerSecond() == 30
    mapping.write_text(mapping.read_text().replace('"notes"', '"remarks"'))
    assert any("map" in str(f) for f in validate_file(out) if f.is_error)


def test_a_retime_layer_is_retargeted_as_it_plays(takes, tmp_path):
    from mocap2usd.commands.retime import retime
    slow = tmp_path / "slow.usda"
    retime(takes["07_05-walk"], slow, speed=0.5)
    out = tmp_path / "slow.rigify.usda"
    retarget(slow, out, to=RIGIFY, map="cmu-rigify", plant=False)
    inverse = {v: k for k, v in _map().items()}
    pairs, *_ = _bone_directions(slow, out, inverse)
    assert max(_degrees(d_t, d_s).max() for _, d_t, d_s in pairs) < 1.0
    stage = Usd.Stage.Open(str(out))
    assert stage.GetEndTimeCode() - stage.GetStartTimeCode() > 1000


@pytest.mark.parametrize("argv,words", [
    ([], "--to CHARACTER"),
    (["--to", str(RIGIFY)], "--map MAP"),
    (["--to", str(RIGIFY), "--map", "nonesuch"], "shipped"),
    (["--to", str(RIGIFY), "--map", "cmu-rigify", "--skeleton", "/nope"], "no Skeleton"),
])
def test_unusable_arguments_exit_2(takes, tmp_path, capsys, argv, words):
    code = main(["retarget", str(takes["07_05-walk"]), "-o", str(tmp_path / "x.usda"), *argv])
    assert code == 2 and words in capsys.readouterr().err



def test_a_changed_character_is_flagged(takes, tmp_path):
    hero = tmp_path / "hero.usdc"
    hero.write_bytes(RIGIFY.read_bytes())
    out = tmp_path / "walk.hero.usda"
    retarget(takes["07_05-walk"], out, to=hero, map="cmu-rigify")
    assert not [f for f in validate_file(out) if f.is_error]
    stage = Usd.Stage.Open(str(hero))
    stage.GetRootLayer().documentation = "the character, edited by a modeller"
    stage.GetRootLayer().Save()
    errors = [str(f) for f in validate_file(out) if f.is_error]
    assert any("StaleRetarget" in f and "character" in f for f in errors), errors


def test_a_layer_usd_cannot_save_is_an_error_naming_the_output_and_leaves_nothing(
        sample_take, tmp_path, monkeypatch):
    from pxr import Sdf
    from mocap2usd.errors import ConversionError
    monkeypatch.setattr(Sdf.Layer, "Save", lambda self, force=False: False)
    out = tmp_path / "rig.usda"
    with pytest.raises(ConversionError) as e:
        retarget(sample_take, out, to=RIGIFY, map=SHIPPED)
    assert str(e.value) == f"{out}: could not save the layer"
    assert list(tmp_path.iterdir()) == []


# --- foot plant -------------------------------------------------------------------------------

@pytest.fixture(scope=module_scope)
def planted(takes, on_rigify, tmp_path_factory):
    folder = tmp_path_factory.mktemp("planted")
    outs = {}
    for name, take in takes.items():
        outs[name] = folder / f"{name}.planted.usdc"
        retarget(take, outs[name], to=RIGIFY, map="cmu-rigify")       # planted by default
    return outs


def _step_angles(unit):
    """(F-1,) degrees each (F, 3) unit vector turns from one frame to the next."""
    return np.degrees(np.arccos(np.clip(np.sum(unit[1:] * unit[:-1], axis=1), -1, 1)))


def _bend_angles(thigh, shin):
    """(F,) degrees a knee bends from straight, from its (F, 3) thigh and shin vectors."""
    cos = np.sum(thigh * shin, axis=1) / (np.linalg.norm(thigh, axis=1) *
                                          np.linalg.norm(shin, axis=1))
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


def _legs_world(out, times):
    world, names = _target_world(out, times)
    return world, names


@pytest.mark.parametrize("name", ["07_05-walk", "punch_kick"])
def test_a_planted_foot_stays_put_while_the_source_foot_lies_flat(takes, on_rigify, planted,
                                                                  name):
    """Through each stretch the source foot lies flat (heel and toe down), the character's
    ankle does not move over the ground (under 0.5 mm; unplanted it slides up to 13 mm on
    the walk) and stands at its rest height, the foot its rest turned about the up axis
    only (flat as at rest); away from the contacts and their blends the foot turns as
    unplanted; nothing above the hips' drop changes."""
    from mocap2usd.motion.contacts import contact_intervals
    from mocap2usd.motion.plant import PLANT_BLEND_SECONDS
    outs, _ = on_rigify
    stage = Usd.Stage.Open(str(planted[name]))
    times = np.arange(stage.GetStartTimeCode(), stage.GetEndTimeCode() + 0.5)
    got, names = _target_world(planted[name], times)
    loose, _ = _target_world(outs[name], times)
    rest, _ = _target_world(RIGIFY, [0.0])
    flat = _flat_frames(takes[name])
    blend = int(round(PLANT_BLEND_SECONDS * stage.GetTimeCodesPerSecond())) + 1
    slid = 0.0
    for side, s in (("L", "l"), ("R", "r")):
        a = names.index(f"foot_{side}")
        free = np.ones(len(times), dtype=bool)
        for lo, hi in contact_intervals(flat[s]):
            free[max(0, lo - blend):hi + blend + 1] = False
            if hi - lo < 6:
                continue
            ground = got[lo:hi + 1, a, :2, 3]
            assert np.linalg.norm(ground - ground[0], axis=1).max() < 5e-4, (side, lo, hi)
            np.testing.assert_allclose(got[lo:hi + 1, a, 2, 3], rest[0, a, 2, 3], atol=1e-5)
            turn = got[lo:hi + 1, a, :3, :3] @ rest[0, a, :3, :3].T
            np.testing.assert_allclose(turn[:, 2], np.broadcast_to([0, 0, 1], turn[:, 2].shape),
                                       atol=1e-5)                   # about the up axis only
            was = loose[lo:hi + 1, a, :2, 3]
            slid = max(slid, float(np.linalg.norm(was - was[0], axis=1).max()))
        # away from the contacts the foot's turn is the unplanted foot's
        np.testing.assert_allclose(got[free, a, :3, :3], loose[free, a, :3, :3], atol=1e-5)
    assert slid > 2e-3 or name != "07_05-walk"        # unplanted, the walk's feet do slide
    # the arms and head turn exactly as unplanted
    for joint in ("upper_arm_L", "forearm_R", "spine_006"):
        j = names.index(joint)
        np.testing.assert_allclose(got[:, j, :3, :3], loose[:, j, :3, :3], atol=1e-5)


@pytest.mark.parametrize("name", ["07_05-walk", "punch_kick"])
def test_planted_legs_never_straighten_fully_stay_in_their_plane_and_do_not_pop(
        takes, on_rigify, planted, name):
    from mocap2usd.motion.plant import KNEE_PLANE_SHARE
    outs, _ = on_rigify
    stage = Usd.Stage.Open(str(planted[name]))
    times = np.arange(stage.GetStartTimeCode(), stage.GetEndTimeCode() + 0.5)
    got, names = _target_world(planted[name], times)
    loose, _ = _target_world(outs[name], times)
    for side in "LR":
        h, k, a = (names.index(f"{j}_{side}") for j in ("thigh", "shin", "foot"))
        # the frames the IK bent the leg (the hips' drop alone moves it rigidly)
        shift = got[:, h, :3, 3] - loose[:, h, :3, 3]
        before_knee = loose[:, k, :3, 3] + shift
        moved = np.linalg.norm(got[:, k, :3, 3] - before_knee, axis=1) > 1e-6
        assert moved.any()
        thigh = got[:, k, :3, 3] - got[:, h, :3, 3]
        shin = got[:, a, :3, 3] - got[:, k, :3, 3]
        reach = np.linalg.norm(got[:, a, :3, 3] - got[:, h, :3, 3], axis=1)
        length = np.linalg.norm(thigh, axis=1) + np.linalg.norm(shin, axis=1)
        # (where only the floor lifts a foot, a leg may stay as straight as it was)
        was = np.linalg.norm(loose[:, a, :3, 3] - loose[:, h, :3, 3], axis=1)
        most = np.maximum(0.9995 * length, np.minimum(was, length))
        assert (reach[moved] <= most[moved] * (1 + 1e-5)).all()   # float32 as stored
        # the knee in the plane of hip, ankle and the unplanted knee, where that knee bends
        # (a straight one gives no plane)
        normal = np.cross(before_knee - got[:, h, :3, 3], got[:, a, :3, 3] - got[:, h, :3, 3])
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
        off = np.abs(np.sum(thigh * normal, axis=1))
        line = loose[:, a, :3, 3] - loose[:, h, :3, 3]
        line /= np.linalg.norm(line, axis=1, keepdims=True)
        was_thigh = loose[:, k, :3, 3] - loose[:, h, :3, 3]
        bend = np.linalg.norm(was_thigh - np.sum(was_thigh * line, axis=1, keepdims=True) * line,
                              axis=1)
        bent = bend >= KNEE_PLANE_SHARE * np.linalg.norm(was_thigh, axis=1)
        assert off[moved & bent].max() < 1e-4, off[moved & bent].max()
        assert (moved & ~bent).any() or name != "07_05-walk"     # straight ones: below
        # no swing: the shin turns in a frame, and the knee bends, no more than unplanted
        # (+3°, +6°): about a straight knee it swung 27° in a frame, by 19° on the walk
        shin_dir = shin / np.linalg.norm(shin, axis=1, keepdims=True)
        was_shin = loose[:, a, :3, 3] - loose[:, k, :3, 3]
        was_shin /= np.linalg.norm(was_shin, axis=1, keepdims=True)
        assert (_step_angles(shin_dir) <= _step_angles(was_shin) + 3.0).all()
        knee = _bend_angles(thigh, shin)
        was_knee = _bend_angles(was_thigh, was_shin)
        assert (np.abs(np.diff(knee)) <= np.abs(np.diff(was_knee)) + 6.0).all()
        # no pop: the ankle never steps further in a frame than it does unplanted (+5 mm)
        step = np.linalg.norm(np.diff(got[:, a, :3, 3], axis=0), axis=1)
        was = np.linalg.norm(np.diff(loose[:, a, :3, 3], axis=0), axis=1)
        assert step.max() < was.max() + 5e-3


def test_the_plant_and_floor_are_the_same_worked_on_in_blocks(takes, planted, tmp_path,
                                                             monkeypatch):
    """The floor's lift eases over frames either side of each: worked on 64 frames at a
    time (lifts and contacts across the blocks' edges) the motion is as in whole blocks."""
    from mocap2usd.commands import retarget as module
    monkeypatch.setattr(module, "BLOCK", 64)
    out = tmp_path / "blocks.usdc"
    retarget(takes["07_05-walk"], out, to=RIGIFY, map="cmu-rigify")
    stage = Usd.Stage.Open(str(out))
    times = np.arange(stage.GetStartTimeCode(), stage.GetEndTimeCode() + 0.5)
    got, _ = _target_world(out, times)
    whole, _ = _target_world(planted["07_05-walk"], times)
    np.testing.assert_allclose(got, whole, atol=2e-6)      # float32 as stored
    record = Sdf.Layer.FindOrOpen(str(out)).customLayerData["mocap2usd"]["retarget"]
    assert sum(v["frames_raised"] for v in dict(record["floor"]).values()) > 20


def test_no_plant_and_refresh_keep_their_choice(takes, tmp_path, capsys):
    from pxr import Sdf
    out = tmp_path / "w.usdc"
    assert main(["retarget", str(takes["07_05-walk"]), "-o", str(out), "--to", str(RIGIFY),
                 "--map", "cmu-rigify"]) == 0
    line = capsys.readouterr().out
    assert "; feet planted through 3 contacts (foot_L), 2 contacts (foot_R), hips down by " \
           "up to " in line
    record = Sdf.Layer.FindOrOpen(str(out)).customLayerData["mocap2usd"]["retarget"]
    assert dict(record["plant"]["contacts"]) == {"foot_L": 3, "foot_R": 2}
    before = out.read_bytes()
    assert main(["retarget", "--refresh", str(out)]) == 0
    assert out.read_bytes() == before
    capsys.readouterr()
    assert main(["retarget", str(takes["07_05-walk"]), "-o", str(out), "--to", str(RIGIFY),
                 "--map", "cmu-rigify", "--no-plant", "--force"]) == 0
    assert "planted" not in capsys.readouterr().out
    assert dict(Sdf.Layer.FindOrOpen(str(out)).customLayerData["mocap2usd"]["retarget"]
                )["plant"] == {}


def test_onto_a_mixamo_named_skeleton_standing_below_its_origin_feet_stand_on_the_floor(
        takes, tmp_path):
    """The CMU walk onto the shared Mixamo take's skeleton as a character (cmu-mixamo): its
    rest stands a metre below its origin (the hips there). Through each flat stretch the
    foot is its rest turned about the up axis only and its ankle as high over the floor
    (height 0) as its rest ankle is over its rest's lowest sole joint; no sole joint ever
    goes more than the 1 mm slack below the floor (the walk's right toes dip 6 cm through
    the source's)."""
    from conftest import data_path
    from mocap2usd.motion.contacts import contact_intervals
    from mocap2usd.motion.kinematics import compose_transforms
    from mocap2usd.commands.retarget import read_character
    hero = tmp_path / "mixamo.usdc"
    convert(data_path("bvh/mixamo-freebvh.bvh"), None, hero)
    out = tmp_path / "walk.mixamo.usdc"
    result = retarget(takes["07_05-walk"], out, to=hero, map="cmu-mixamo")
    assert result.floor["mixamorig_RightFoot"]["most_raised"] > 3.0         # cm
    asset = Usd.Stage.Open(str(hero))
    char = read_character(asset)
    rest = char.to_world @ compose_transforms(char.rest, char.parents)   # Y up, cm
    stage = Usd.Stage.Open(str(out))
    times = np.arange(stage.GetStartTimeCode(), stage.GetEndTimeCode() + 0.5)
    got = np.swapaxes(joint_world(stage, times), -1, -2)                 # column-vector
    flat = _flat_frames(takes["07_05-walk"])
    checked = 0
    for side, s in (("Left", "l"), ("Right", "r")):
        sole = [char.names.index(f"mixamorig_{side}{j}") for j in ("Foot", "ToeBase",
                                                                   "ToeBase_end")]
        standing = rest[sole, 1, 3].min()
        assert standing < -90.0
        assert got[:, sole, 1, 3].min() > -0.1 - 1e-4                        # 1 mm slack
        foot = sole[0]
        for lo, hi in contact_intervals(flat[s]):
            if hi - lo < 6:
                continue
            turn = got[lo:hi + 1, foot, :3, :3] @ rest[foot, :3, :3].T
            np.testing.assert_allclose(turn[:, 1], np.broadcast_to([0, 1, 0], turn[:, 1].shape),
                                       atol=1e-5)
            np.testing.assert_allclose(got[lo:hi + 1, foot, 1, 3], rest[foot, 1, 3] - standing,
                                       atol=1e-3)
            checked += 1
    assert checked >= 4
