"""validate: what each finding says, in full, where it points, and the checks' slow paths
(samples that do not stack, values of the wrong type, a derived layer's lost input)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from pxr import Sdf, Vt

from mocap2usd.convert import convert
from mocap2usd.validate import validate_file

import test_validate as breaks
from conftest import ROOT, SAMPLE_AMC, SAMPLE_ASF, module_scope

SKEL, ANIM = "/walk/walk_Skeleton", "/walk/walk_Animation"


@pytest.fixture(scope=module_scope)
def good(tmp_path_factory):
    out = tmp_path_factory.mktemp("good") / "take.usda"
    convert(SAMPLE_ASF, SAMPLE_AMC, out)
    return out


def _ours(path):
    return sorted((f.validator, f.site, f.message) for f in validate_file(path)
                  if f.is_error and f.validator.startswith("mocap2usd:"))


@pytest.mark.parametrize("edit,expected", [
    (breaks._wrong_length, [("mocap2usd:ArrayLengths.Length_restTransforms", SKEL,
                             "restTransforms has 37 entries for 38 joints")]),
    (breaks._non_unit, [("mocap2usd:Quaternions.NonUnitQuaternion", ANIM,
                         "rotation of joint 3 at time 20 has length 1.5 (1 non-unit in all): "
                         "it would shear")]),
    (breaks._sign_flip, [("mocap2usd:Quaternions.SignFlip", ANIM,
                          "rotation of joint 5 flips sign between times 19 and 20 (2 flips in "
                          "all); consumers that do not slerp will spin the joint")]),
    (breaks._missing_scales, [("mocap2usd:ArrayLengths.Missing_scales", ANIM,
                               "scales is not authored: without translations, rotations and "
                               "scales the animation is silently ignored")]),
    (breaks._short_late_sample, [("mocap2usd:ArrayLengths.Length_translations", ANIM,
                                  "translations at time 239 has 37 entries for 38 joints")]),
    (breaks._bad_bind, [("mocap2usd:BindIsRestComposed.BindNotRestComposed", SKEL,
                         "bindTransforms differ from restTransforms composed down the "
                         "hierarchy (worst joint 4 'root/lhipjoint/lfemur/ltibia/lfoot', "
                         "0.0568 relative)")]),
    (breaks._misordered, [("mocap2usd:JointOrder.ParentNotBeforeChild", SKEL,
                           "joint 1 'root/lhipjoint/lfemur' comes before its parent "
                           "'root/lhipjoint' (or the parent is missing): the skeleton cannot "
                           "be evaluated")]),
], ids=lambda v: getattr(v, "__name__", "")[1:] if callable(v) else "")
def test_each_finding_says_what_and_where_in_full(good, tmp_path, edit, expected):
    assert _ours(breaks._broken(good, tmp_path, edit)) == expected


def test_stage_findings_point_at_the_stage_and_name_the_root_layer(good, tmp_path):
    path = breaks._broken(good, tmp_path, breaks._no_metadata)
    assert _ours(path) == [
        ("mocap2usd:StageMetadata.Missing_metersPerUnit", "/",
         f"root layer {path} does not author metersPerUnit (stage metadata comes only from "
         f"the root layer)"),
        ("mocap2usd:StageMetadata.Missing_timeCodesPerSecond", "/",
         f"root layer {path} does not author timeCodesPerSecond (stage metadata comes only "
         f"from the root layer)")]


def test_samples_that_do_not_stack_are_checked_one_by_one(good, tmp_path):
    def edit(layer):
        path = Sdf.Path(ANIM + ".translations")
        v = np.array(layer.QueryTimeSample(path, 100))
        layer.SetTimeSample(path, 30, Sdf.ValueBlock())               # no value at 30
        v[4, 1] = np.nan
        layer.SetTimeSample(path, 100, Vt.Vec3fArray.FromNumpy(v.astype(np.float32)))
        layer.SetTimeSample(path, 200, Vt.Vec3fArray.FromNumpy(v[:-2].astype(np.float32)))
    found = dict(((v, m) for v, _s, m in _ours(breaks._broken(good, tmp_path, edit))))
    assert found["mocap2usd:ArrayLengths.Length_translations"] == \
        "translations at time 30 has 0 entries for 38 joints"
    assert found["mocap2usd:Finite.NonFinite"] == \
        "translations holds a value that is not a finite number at time 100"


def test_values_of_the_wrong_type_are_a_finding_not_a_crash(good, tmp_path):
    def edit(layer):
        spec = layer.GetAttributeAtPath(SKEL + ".restTransforms")
        prim = spec.owner
        prim.RemoveProperty(spec)
        wrong = Sdf.AttributeSpec(prim, "restTransforms", Sdf.ValueTypeNames.FloatArray,
                                  Sdf.VariabilityUniform)
        wrong.default = Vt.FloatArray([1.0] * 38)
    findings = [f for f in validate_file(breaks._broken(good, tmp_path, edit)) if f.is_error]
    by_name = {f.validator: f for f in findings}
    assert by_name["mocap2usd:ArrayLengths.Type_restTransforms"].message == \
        "restTransforms has type float[]; UsdSkel needs matrix4d[]"
    unreadable = by_name["mocap2usd:BindIsRestComposed.Unreadable"]
    assert unreadable.site == SKEL
    assert unreadable.message.startswith("BindIsRestComposed could not check this: its values "
                                         "are not of the types a take has (")


def test_a_retarget_whose_map_is_gone_names_the_map(tmp_path):
    from mocap2usd.retarget import retarget
    take = tmp_path / "walk.usdc"
    convert(SAMPLE_ASF, SAMPLE_AMC, take)
    joint_map = tmp_path / "map.json"
    shutil.copy(ROOT / "mocap2usd" / "maps" / "cmu-rigify.json", joint_map)
    out = tmp_path / "rig.usda"
    retarget(take, out, to=ROOT / "tests" / "data" / "rigify_human_metarig.usdc",
             map=joint_map)
    joint_map.unlink()
    found = [f for f in validate_file(out) if f.validator.endswith("RetargetInputMissing")]
    assert [(f.site, f.message) for f in found] == [
        ("/", f"{out}: its map ./map.json cannot be read")]
    # the take changed too: both are named (a lost input does not hide the next)
    convert(SAMPLE_ASF, SAMPLE_AMC, take, force=True, name="other")
    names = sorted(f.validator.split(".")[-1] for f in validate_file(out)
                   if f.validator.startswith("mocap2usd:RetimeSource"))
    assert names == ["RetargetInputMissing", "StaleRetarget"]


def test_an_unexpected_exception_in_a_check_becomes_a_finding_on_its_prim():
    import importlib
    from pxr import Usd
    validate = importlib.import_module("mocap2usd.validate")
    stage = Usd.Stage.CreateInMemory()
    prim = stage.DefinePrim("/P")

    def broken(obj, _range=None):
        raise ValueError("bad value")

    [err] = validate._guarded("Probe", broken)(prim)
    assert err.GetName() == "Unreadable"
    assert err.GetMessage() == ("Probe could not check this: its values are not of the types "
                                "a take has (ValueError: bad value)")
    assert err.GetSites()[0].GetPrim().GetPath() == "/P"
    passed = validate._guarded("Probe", lambda obj, time_range=None: [obj, time_range])
    assert passed(prim, "range") == [prim, "range"]
    site = validate._error("Whole", stage, "m").GetSites()[0]
    assert site.GetStage() == stage and site.GetPrim().GetPath() == Sdf.Path("/")


def test_samples_read_through_usd_one_by_one_skip_blocked_ones(good, tmp_path):
    def edit(layer):
        path = Sdf.Path(ANIM + ".translations")
        v = np.array(layer.QueryTimeSample(path, 100))
        layer.SetTimeSample(path, 30, Sdf.ValueBlock())
        v[4, 1] = np.nan
        layer.SetTimeSample(path, 100, Vt.Vec3fArray.FromNumpy(v.astype(np.float32)))
    broken = breaks._broken(good, tmp_path, edit)
    shot = tmp_path / "shot.usda"              # an offset: the samples are read one by one
    layer = Sdf.Layer.CreateNew(str(shot))
    layer.timeCodesPerSecond = layer.framesPerSecond = 120
    layer.subLayerPaths.append(str(broken))
    layer.subLayerOffsets[0] = Sdf.LayerOffset(10.0, 1.0)
    layer.Save()
    found = dict((v, m) for v, _s, m in _ours(shot))
    assert found["mocap2usd:Finite.NonFinite"] == \
        "translations holds a value that is not a finite number at time 110"
    assert found["mocap2usd:ArrayLengths.Length_translations"] == \
        "translations at time 40 has 0 entries for 38 joints"


def test_a_retime_whose_recorded_source_is_gone_is_named(tmp_path):
    """Someone repointed the retime layer at a copy of its take and removed the original:
    the layer composes, but what it was made from can no longer be checked."""
    from mocap2usd.retime import retime
    take = tmp_path / "walk.usdc"
    convert(SAMPLE_ASF, SAMPLE_AMC, take)
    out = tmp_path / "r.usda"
    retime(take, out, speed=2)
    moved = tmp_path / "elsewhere" / "walk.usdc"
    moved.parent.mkdir()
    shutil.move(take, moved)
    layer = Sdf.Layer.FindOrOpen(str(out))
    layer.subLayerPaths[0] = "./elsewhere/walk.usdc"
    layer.Save()
    found = [(f.validator, f.site, f.message) for f in validate_file(out)
             if "SourceMissing" in f.validator]
    assert found == [("mocap2usd:RetimeSource.RetimeSourceMissing", "/",
                      f"{out}: its source ./walk.usdc cannot be read")]
