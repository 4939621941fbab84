"""Maps for the rigs people have: the shipped ones, ``--map auto`` from joint names and
topology, and the messages a map of another convention gets."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pxr import Sdf, Usd

from conftest import ROOT, data_path, module_scope, shared
from mocap2usd import convert
from mocap2usd.cli import main
from mocap2usd.commands.retarget import read_character, retarget
from mocap2usd.errors import ParseError
from mocap2usd.motion.naming import auto_map, convention_of, normalise
from mocap2usd.usd.take import read_take
from mocap2usd.usd.validate import validate_file
from usdeval import joint_world

RIGIFY = ROOT / "mocap2usd" / "characters" / "rigify.usdc"
MAPS = ROOT / "mocap2usd" / "maps"


def _map(name):
    return json.loads((MAPS / f"{name}.json").read_text())["joints"]


@pytest.fixture(scope=module_scope)
def skeletons(tmp_path_factory):
    """The takes and characters the maps are for: the CMU walk, the shared Mixamo BVH take
    (also as a Mixamo-named character), and the shipped Rigify character."""
    folder = tmp_path_factory.mktemp("maps")
    walk, mixamo = folder / "walk.usdc", folder / "mixamo.usdc"
    convert(*shared("07_05-walk"), walk)
    convert(data_path("bvh/mixamo-freebvh.bvh"), None, mixamo)
    return {"walk": walk, "mixamo": mixamo, "folder": folder}


def _pairs(take, character):
    fig = read_take(Usd.Stage.Open(str(take)))
    char = read_character(Usd.Stage.Open(str(character)))
    return auto_map(fig.names, fig.parents, char.names, char.parents)


@pytest.mark.parametrize("name,want", [
    ("mixamorig:LeftUpLeg", "leftupleg"), ("mixamorig_Hips", "hips"), ("thigh.L", "thigh_l"),
    ("Character1|Spine1", "spine1"), ("  Left Arm ", "left_arm")])
def test_names_are_compared_without_namespace_case_or_blenders_dots(name, want):
    assert normalise(name) == want


def test_auto_finds_every_pair_of_the_shipped_cmu_rigify_map(skeletons):
    found = _pairs(skeletons["walk"], RIGIFY)
    assert (found.source, found.target) == ("Acclaim (CMU, HDM05, Vicon)", "Rigify (Blender)")
    assert found.joints == _map("cmu-rigify") and not found.dropped


def test_auto_finds_the_shipped_mixamo_maps_from_names_and_topology_alone(skeletons):
    assert _pairs(skeletons["mixamo"], RIGIFY).joints == _map("mixamo-rigify")
    # onto a Mixamo-named character (its USD joints spell mixamorig:Hips mixamorig_Hips)
    onto = _pairs(skeletons["walk"], skeletons["mixamo"]).joints
    assert {k: v.replace("mixamorig_", "mixamorig:", 1) for k, v in onto.items()} == \
        _map("cmu-mixamo")


def test_a_name_match_that_crosses_a_chain_is_dropped():
    # a "hand" under the leg: the names say hand, the hierarchy says no
    src = ["root", "lfemur", "ltibia", "lfoot", "rfemur", "rtibia", "rfoot", "lwrist"]
    src_parents = np.array([-1, 0, 1, 2, 0, 4, 5, 3])
    dst = ["spine", "thigh_L", "shin_L", "foot_L", "thigh_R", "shin_R", "foot_R",
           "upper_arm_L", "forearm_L", "hand_L"]
    dst_parents = np.array([-1, 0, 1, 2, 0, 4, 5, 0, 7, 8])
    found = auto_map(src, src_parents, dst, dst_parents)
    assert "lwrist" not in found.joints and found.joints["lfoot"] == "foot_L"
    assert found.dropped == [("lwrist", "hand_L",
                              "its parent chain does not match the other skeleton's")]


def test_conventions_are_told_apart():
    assert convention_of(["Hips", "Chest", "LeftHip", "LeftKnee", "LeftAnkle", "RightHip",
                          "RightKnee", "RightAnkle"])[0] == "BVH (MotionBuilder, MocapBank)"
    assert convention_of(["pelvis", "thigh_l", "calf_l", "foot_l", "thigh_r", "calf_r",
                          "foot_r", "spine_01"])[0] == "Unreal"
    assert convention_of(["Pelvis", "L_Hip", "L_Knee", "L_Ankle", "R_Hip", "R_Knee",
                          "R_Ankle", "Spine1"])[0] == "SMPL"
    assert convention_of(["a", "b", "c"]) == (None, 0)


def test_map_auto_prints_and_writes_the_map_it_chose_and_refresh_finds_it_again(
        skeletons, tmp_path, capsys):
    out, kept = tmp_path / "m.rigify.usdc", tmp_path / "mine.json"
    assert main(["retarget", str(skeletons["mixamo"]), "-o", str(out), "--to", "rigify",
                 "--map", "auto", "--write-map", str(kept)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "map auto: Mixamo / HumanIK -> Rigify (Blender), 52 joints:"
    assert "  mixamorig:LeftUpLeg -> thigh_L" in lines
    assert json.loads(kept.read_text())["joints"] == _map("mixamo-rigify")
    record = Sdf.Layer.FindOrOpen(str(out)).customLayerData["mocap2usd"]["retarget"]
    assert dict(record["inputs"]["map"])["auto"] is True and record["map_name"] == "auto"
    assert not [f for f in validate_file(out) if f.severity != "info"]
    before = out.read_bytes()
    assert main(["retarget", "--refresh", str(out)]) == 0
    assert out.read_bytes() == before
    # the written map, given back, makes the same layer's motion
    again = tmp_path / "again.usdc"
    assert main(["retarget", str(skeletons["mixamo"]), "-o", str(again), "--to", "rigify",
                 "--map", str(kept)]) == 0
    times = [1.0, 30.0, 60.0]
    np.testing.assert_allclose(joint_world(Usd.Stage.Open(str(again)), times),
                               joint_world(Usd.Stage.Open(str(out)), times), atol=1e-6)


def test_a_mixamo_take_on_rigify_points_every_mapped_bone_where_the_source_does(skeletons,
                                                                               tmp_path):
    out = tmp_path / "m.usdc"
    retarget(skeletons["mixamo"], out, to=RIGIFY, map="mixamo-rigify", flat_feet=False,
             plant=False)
    take, char = Usd.Stage.Open(str(skeletons["mixamo"])), Usd.Stage.Open(str(out))
    times = np.arange(take.GetStartTimeCode(), take.GetEndTimeCode() + 0.5)
    fig = read_take(take)
    src = joint_world(take, times)[..., 3, :3]
    src = np.stack([src[..., 0], -src[..., 2], src[..., 1]], axis=-1)       # Y up -> Z up
    dst = joint_world(char, times)[..., 3, :3]
    names = read_character(char).names
    m = _map("mixamo-rigify")
    checked = 0
    kids = {}
    for s_b in m:
        kids.setdefault(int(fig.parents[fig.names.index(s_b)]), []).append(s_b)
    for s_a, t_a in m.items():           # each mapped bone to its only mapped child
        for s_b, t_b in m.items():
            sa, sb = fig.names.index(s_a), fig.names.index(s_b)
            # (where several mapped children branch, hips to thighs and chest to
            # shoulders, the character's own proportions place them)
            if fig.parents[sb] != sa or len(kids.get(sa, [])) != 1:
                continue
            d_s = src[:, sb] - src[:, sa]
            d_t = dst[:, names.index(t_b)] - dst[:, names.index(t_a)]
            cos = np.sum(d_s * d_t, axis=-1) / (np.linalg.norm(d_s, axis=-1) *
                                                np.linalg.norm(d_t, axis=-1))
            assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 1.0, (s_a, s_b)
            checked += 1
    assert checked >= 30


def test_a_map_of_another_convention_names_both_and_the_maps_that_fit(skeletons, tmp_path):
    with pytest.raises(ParseError) as e:
        retarget(skeletons["mixamo"], tmp_path / "x.usdc", to=RIGIFY, map="cmu-rigify")
    text = str(e.value)
    assert text.startswith(f"{MAPS / 'cmu-rigify.json'}:6: joint 'root' is not a joint of "
                           f"the take's skeleton ({skeletons['mixamo']}); 26 more not in it")
    assert text.endswith("; the map's take joints are Acclaim (CMU, HDM05, Vicon) names, the "
                         "take's are Mixamo / HumanIK names: use a map for them (shipped: "
                         "cmu-mixamo, cmu-rigify, mixamo-rigify) or map='auto'")
    assert not (tmp_path / "x.usdc").exists()


def test_a_map_that_leaves_a_limb_unmapped_warns_naming_it(skeletons, tmp_path):
    joints = {k: v for k, v in _map("cmu-rigify").items() if k not in ("lhumerus", "lradius")}
    partial = tmp_path / "partial.json"
    partial.write_text(json.dumps({"joints": joints}))
    result = retarget(skeletons["walk"], tmp_path / "p.usdc", to=RIGIFY, map=partial)
    assert result.warnings == [f"{partial}: warning: the map leaves the left arm "
                               f"(upper_arm_L, forearm_L) unmapped: they keep its rest pose"]


def test_auto_refuses_skeletons_of_no_known_convention(tmp_path):
    from mocap2usd.errors import UsageError
    bvh = tmp_path / "odd.bvh"
    bvh.write_text("HIERARCHY\nROOT a\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition "
                   "Zposition Zrotation Xrotation Yrotation\n  JOINT b\n  {\n    OFFSET 0 -40 0"
                   "\n    CHANNELS 3 Zrotation Xrotation Yrotation\n    End Site\n    {\n"
                   "      OFFSET 0 -40 0\n    }\n  }\n}\nMOTION\nFrames: 2\n"
                   "Frame Time: 0.0333333\n0 90 0 0 0 0 0 0 0\n0 90 0 0 0 0 0 0 0\n")
    take = tmp_path / "odd.usdc"
    convert(bvh, None, take)
    with pytest.raises(UsageError) as e:
        retarget(take, tmp_path / "o.usdc", to=RIGIFY, map="auto")
    assert str(e.value).startswith(
        f"map auto cannot pair the skeletons: the take's joints ({take}: a, b, b_end, ...) "
        f"match no convention mocap2usd knows (0 parts); the character's joints ({RIGIFY}) "
        f"are Rigify (Blender) names. Conventions: Acclaim")
    assert not (tmp_path / "o.usdc").exists()
