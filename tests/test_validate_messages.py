"""validate: what each finding says, in full, where it points, and the checks' slow paths
(samples that do not stack, values of the wrong type, a derived layer's lost input)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from pxr import Sdf, Vt

from mocap2usd.commands.convert import convert
from mocap2usd.usd.validate import validate_file

import test_validate as breaks
from conftest import ROOT, SAMPLE_AMC, SAMPLE_ASF, module_scope

SKEL, ANIM = "/walk/walk_Skeleton", "/walk/walk_Animation"
RIGIFY = ROOT / "mocap2usd" / "characters" / "rigify.usdc"
CMU_RIGIFY = ROOT / "mocap2usd" / "maps" / "cmu-rigify.json"


def _own_take(tmp_path, name="walk.usdc"):
    """The sample converted into ``tmp_path``: for tests that change or remove the source."""
    take = tmp_path / name
    convert(SAMPLE_ASF, SAMPLE_AMC, take)
    return take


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
    from mocap2usd.commands.retarget import retarget
    take = _own_take(tmp_path, "walk.usdc")
    joint_map = tmp_path / "map.json"
    shutil.copy(CMU_RIGIFY, joint_map)
    out = tmp_path / "rig.usda"
    retarget(take, out, to=RIGIFY, map=joint_map)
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
    validate = importlib.import_module("mocap2usd.usd.validate")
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
    from mocap2usd.commands.retime import retime
    take = _own_take(tmp_path, "walk.usdc")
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


def _stale(path):
    return [(f.validator, f.severity, f.site, f.message) for f in validate_file(path)
            if f.validator.startswith("mocap2usd:RetimeSource")]


def test_a_changed_source_is_named_in_full_with_what_changed(tmp_path):
    from mocap2usd.files import sha256
    from mocap2usd.commands.retime import retime
    take = _own_take(tmp_path, "walk.usdc")
    was = sha256(take)
    bake, clips = tmp_path / "bake.usda", tmp_path / "clips.usda"
    retime(take, bake, speed=2)
    retime(take, clips, keys=[(100, 120)], mode="clips")
    assert _stale(bake) == [] and _stale(clips) == []
    short = tmp_path / "short.amc"          # the first 200 frames, renamed bones and all
    text = SAMPLE_AMC.read_text()
    short.write_text(text[:text.index("\n201\n") + 1])
    convert(SAMPLE_ASF, short, take, force=True, name="walk", fps=60)
    now = sha256(take)
    tail = (f"made from ./walk.usdc with sha256 {was}, which now has sha256 {now}; changed: "
            f"end 240.0 -> 200.0, time_codes_per_second 120.0 -> 60.0")
    assert _stale(bake) == [(
        "mocap2usd:RetimeSource.StaleRetime", "error", "/",
        f"{bake}: {tail}: its baked samples were computed from the old take and no longer "
        f"match it. Remake it over the current source with 'mocap2usd retime --refresh "
        f"{bake}'")]
    assert _stale(clips) == [(
        "mocap2usd:RetimeSource.StaleRetime", "warning", "/",
        f"{clips}: {tail}: it reads the source live, but its keys may no longer point at the "
        f"intended poses. Remake it over the current source with 'mocap2usd retime "
        f"--refresh {clips}'")]


def test_a_changed_joint_list_is_named_first(tmp_path):
    from mocap2usd.commands.retime import retime
    take = _own_take(tmp_path, "walk.usdc")
    bake = tmp_path / "bake.usda"
    retime(take, bake, speed=2)
    asf, amc = tmp_path / "w.asf", tmp_path / "w.amc"
    asf.write_text(SAMPLE_ASF.read_text().replace("lfemur", "lthigh"))
    amc.write_text(SAMPLE_AMC.read_text().replace("lfemur", "lthigh"))
    convert(asf, amc, take, force=True, name="walk", fps=60)
    [(_v, _s, _site, message)] = _stale(bake)
    assert "; changed: the joint list, time_codes_per_second 120.0 -> 60.0: its baked" in message


def test_a_retime_with_no_recorded_hash_or_state_is_not_second_guessed(tmp_path):
    from mocap2usd.commands.retime import retime
    take = _own_take(tmp_path, "walk.usdc")
    bake = tmp_path / "bake.usda"
    retime(take, bake, speed=2)
    layer = Sdf.Layer.FindOrOpen(str(bake))
    data = dict(layer.customLayerData)
    record = dict(data["mocap2usd"]["retime"])
    del record["source_state"]
    del record["mode"]                       # an older record: taken as a bake
    was = record["source_sha256"]
    data["mocap2usd"] = {**data["mocap2usd"], "retime": record}
    layer.customLayerData = data
    layer.Save()
    convert(SAMPLE_ASF, SAMPLE_AMC, take, force=True, name="walk", units="m")
    from mocap2usd.files import sha256
    assert _stale(bake) == [(
        "mocap2usd:RetimeSource.StaleRetime", "error", "/",
        f"{bake}: made from ./walk.usdc with sha256 {was}, which now has sha256 "
        f"{sha256(take)}: its baked samples were computed from the old take and no longer "
        f"match it. Remake it over the current source with 'mocap2usd retime --refresh "
        f"{bake}'")]
    del record["source_sha256"]
    data["mocap2usd"] = {**data["mocap2usd"], "retime": record}
    layer.customLayerData = data
    layer.Save()
    assert _stale(bake) == []


# --- every finding of ours, warnings too, in full --------------------------------------------

MESH = "/walk/walk_Figure"


def _all_ours(path):
    return [(f.validator, f.severity, f.site, f.message) for f in validate_file(path)
            if f.validator.startswith("mocap2usd:")]


def _drop_binding_api(layer):
    layer.GetPrimAtPath(SKEL).SetInfo("apiSchemas", Sdf.TokenListOp())


def _drop_animation_source(layer):
    prim = layer.GetPrimAtPath(SKEL)
    prim.RemoveProperty(prim.relationships["skel:animationSource"])


def _source_at(target):
    def edit(layer):
        rel = layer.GetPrimAtPath(SKEL).relationships["skel:animationSource"]
        rel.targetPathList.explicitItems = [Sdf.Path(target)]
    edit.__name__ = f"_source_at_{target.rsplit('/', 1)[-1]}"
    return edit


def _unknown_animation_joints(layer):
    spec = layer.GetAttributeAtPath(ANIM + ".joints")
    joints = list(spec.default)
    joints[5], joints[7] = "root/extra", "root/other"
    spec.default = Vt.TokenArray(joints)


def _clear(key):
    def edit(layer):
        if key == "defaultPrim":
            layer.defaultPrim = ""
        else:
            layer.pseudoRoot.ClearInfo(key)
    edit.__name__ = f"_clear_{key}"
    return edit


def _default_prim_gone(layer):
    layer.defaultPrim = "nothing"


def _frames_per_second_30(layer):
    layer.framesPerSecond = 30


def _no_joint_names(layer):
    prim = layer.GetPrimAtPath(SKEL)
    prim.RemoveProperty(prim.properties["jointNames"])


def _short_bind(layer):
    spec = layer.GetAttributeAtPath(SKEL + ".bindTransforms")
    spec.default = Vt.Matrix4dArray(list(spec.default)[:-2])


def _no_translations_and_short_rotations(layer):
    prim = layer.GetPrimAtPath(ANIM)
    prim.RemoveProperty(prim.properties["translations"])
    path = Sdf.Path(ANIM + ".rotations")
    q = np.array(layer.QueryTimeSample(path, 20))[:-1]
    layer.SetTimeSample(path, 20, Vt.QuatfArray.FromNumpy(q.astype(np.float32)))


def _rotations_as_a_short_default(layer):
    spec = layer.GetAttributeAtPath(ANIM + ".rotations")
    q = np.array(layer.QueryTimeSample(spec.path, 1))[:-3]
    spec.ClearInfo("timeSamples")
    spec.default = Vt.QuatfArray.FromNumpy(q.astype(np.float32))


def _no_joints(layer):
    layer.GetAttributeAtPath(SKEL + ".joints").default = Vt.TokenArray([])


def _bad_and_twice(layer):
    spec = layer.GetAttributeAtPath(SKEL + ".joints")
    joints = list(spec.default)
    joints[-3] = "root/r-fingers"           # leaves: no other joint hangs from them
    joints[-1] = joints[-2]
    spec.default = Vt.TokenArray(joints)


def _nan_in_the_mesh(layer):
    spec = layer.GetAttributeAtPath(MESH + ".points")
    p = np.array(spec.default)
    p[7, 2] = np.nan
    spec.default = Vt.Vec3fArray.FromNumpy(p)


def _nan_in_a_scalar(layer):
    spec = Sdf.AttributeSpec(layer.GetPrimAtPath(SKEL), "weight", Sdf.ValueTypeNames.Double)
    spec.default = float("inf")
    root = Sdf.AttributeSpec(layer.GetPrimAtPath("/walk"), "height", Sdf.ValueTypeNames.Float)
    layer.SetTimeSample(root.path, 3.0, 1.0)
    layer.SetTimeSample(root.path, 4.0, float("nan"))


BINDING = "mocap2usd:AnimationBinding."
META = "mocap2usd:StageMetadata."
LENGTHS = "mocap2usd:ArrayLengths."


def _missing_meta(key):
    return (META + f"Missing_{key}", "error", "/",
            f"root layer {{root}} does not author {key} (stage metadata comes only from the "
            f"root layer)")


@pytest.mark.parametrize("edit,expected", [
    (_drop_binding_api, [(BINDING + "NoBindingAPI", "error", SKEL,
                          "SkelBindingAPI is not applied, so skel:animationSource is ignored")]),
    (_drop_animation_source, [(BINDING + "NoAnimationSource", "warning", SKEL,
                               "no skel:animationSource: the skeleton only shows its rest pose")]),
    (_source_at("/walk"), [(BINDING + "BadAnimationSource", "error", SKEL,
                            "skel:animationSource /walk is not a SkelAnimation")]),
    (_source_at("/walk/nothing"), [(BINDING + "BadAnimationSource", "error", SKEL,
                                    "skel:animationSource /walk/nothing is not a "
                                    "SkelAnimation")]),
    (_unknown_animation_joints, [(BINDING + "AnimationJointsUnknown", "error", SKEL,
                                  "2 animation joints are not skeleton joints (first "
                                  "'root/extra')")]),
    (_clear("upAxis"), [_missing_meta("upAxis")]),
    (_clear("metersPerUnit"), [_missing_meta("metersPerUnit")]),
    (_clear("startTimeCode"), [_missing_meta("startTimeCode")]),
    (_clear("endTimeCode"), [_missing_meta("endTimeCode")]),
    (_clear("defaultPrim"), [_missing_meta("defaultPrim")]),
    (_default_prim_gone, [_missing_meta("defaultPrim")]),
    (_clear("framesPerSecond"), [_missing_meta("framesPerSecond")]),
    (_clear("timeCodesPerSecond"), [_missing_meta("timeCodesPerSecond")]),
    (_frames_per_second_30, [(META + "TimeCodesNotFrames", "warning", "/",
                              "timeCodesPerSecond 120 differs from framesPerSecond 30; a time "
                              "code is one captured frame")]),
    (_no_joint_names, [(LENGTHS + "Missing_jointNames", "error", SKEL,
                        "jointNames is not authored (UsdSkel needs it for all 38 joints)")]),
    (_short_bind, [(LENGTHS + "Length_bindTransforms", "error", SKEL,
                    "bindTransforms has 36 entries for 38 joints")]),
    (_no_translations_and_short_rotations, [
        (LENGTHS + "Missing_translations", "error", ANIM,
         "translations is not authored: without translations, rotations and scales the "
         "animation is silently ignored"),
        (LENGTHS + "Length_rotations", "error", ANIM,
         "rotations at time 20 has 37 entries for 38 joints")]),
    (_rotations_as_a_short_default, [(LENGTHS + "Length_rotations", "error", ANIM,
                                      "rotations at default has 35 entries for 38 joints")]),
    (_no_joints, [("mocap2usd:JointOrder.NoJoints", "error", SKEL, "Skeleton has no joints")]),
    (_bad_and_twice, [
        ("mocap2usd:JointOrder.InvalidJointPath", "error", SKEL,
         "joint 35 'root/r-fingers' is not a valid path ('r-fingers' is not an identifier); "
         "UsdSkel would silently make it a root"),
        ("mocap2usd:JointOrder.DuplicateJoint", "error", SKEL,
         "joint 37 'root/lowerback/upperback/thorax/rclavicle/rhumerus/rradius/rwrist/rthumb' "
         "is listed twice")]),
    (_nan_in_the_mesh, [("mocap2usd:Finite.NonFinite", "error", MESH,
                         "points holds a value that is not a finite number at its default")]),
    (_nan_in_a_scalar, [("mocap2usd:Finite.NonFinite", "error", "/walk",
                         "height holds a value that is not a finite number at time 4"),
                        ("mocap2usd:Finite.NonFinite", "error", SKEL,
                         "weight holds a value that is not a finite number at its default")]),
], ids=lambda v: getattr(v, "__name__", "")[1:] if callable(v) else "")
def test_each_finding_of_ours_warnings_too_is_exactly_this(good, tmp_path, edit, expected):
    path = breaks._broken(good, tmp_path, edit)
    root = Sdf.Layer.FindOrOpen(str(path)).identifier
    got = [f for f in _all_ours(path) if not (
        # a joint list that breaks the skeleton also breaks what UsdSkel can bind
        edit in (_no_joints, _bad_and_twice) and not f[0].startswith("mocap2usd:JointOrder"))]
    assert sorted(got) == sorted((v, s, site, m.format(root=root))
                                 for v, s, site, m in expected)


def test_a_good_take_has_no_findings_of_ours_at_all(good):
    assert _all_ours(good) == []


def test_findings_list_errors_first_then_by_site_and_validator(good, tmp_path):
    def edit(layer):
        _frames_per_second_30(layer)
        _drop_binding_api(layer)
        _nan_in_a_scalar(layer)
        layer.pseudoRoot.ClearInfo("upAxis")
    found = validate_file(breaks._broken(good, tmp_path, edit))
    keys = [(f.severity != "error", f.site, f.validator) for f in found]
    assert keys == sorted(keys)
    assert found[0].severity == "error" and found[-1].severity != "error"
    assert [f.site for f in found if f.validator.startswith("mocap2usd:StageMetadata")] == [
        "/", "/"]


def test_our_validators_are_registered_once_with_their_metadata():
    from pxr import UsdValidation
    from mocap2usd.usd import validate
    validate.register()
    validate.register()
    reg = UsdValidation.ValidationRegistry()
    metas = {m.name: m for m in reg.GetValidatorMetadataForKeyword("mocap2usd")}
    names = {**validate._PRIM_VALIDATORS, **validate._STAGE_VALIDATORS}
    assert sorted(metas) == sorted(f"mocap2usd:{n}" for n in names)
    for name, (_fn, doc) in names.items():
        m = metas[f"mocap2usd:{name}"]
        assert (m.doc, list(m.GetKeywords()), list(m.GetSchemaTypes()), m.isTimeDependent,
                m.isSuite) \
            == (doc, ["mocap2usd"], [], False, False)


def test_ours_only_leaves_usds_own_validators_out(good, tmp_path):
    from pxr import Usd
    from mocap2usd.usd.validate import validate_stage
    path = breaks._broken(good, tmp_path, _drop_binding_api)
    every = validate_file(path)
    assert validate_stage(Usd.Stage.Open(str(path))) == every       # all of them by default
    ours = validate_file(path, ours_only=True)
    assert ours and all(f.validator.startswith("mocap2usd:") for f in ours)
    assert [f for f in every if f.validator.startswith("mocap2usd:")] == ours
    assert len(every) > len(ours)               # USD's skel validators name it too


def test_a_file_that_does_not_open_is_one_finding_at_the_stage(tmp_path):
    from mocap2usd.errors import ConversionError
    from mocap2usd.usd.stage import open_stage
    bad = tmp_path / "bad.usda"
    bad.write_text("#usda 1.0\n(\n")
    with pytest.raises(ConversionError) as e:
        open_stage(bad)
    [f] = validate_file(bad)
    assert (f.severity, f.validator, f.site, f.message) == ("error", "mocap2usd:Open", "/",
                                                            str(e.value))
    assert f.is_error


def _no_bind_transforms(layer):
    prim = layer.GetPrimAtPath(SKEL)
    prim.RemoveProperty(prim.properties["bindTransforms"])


def _no_joints_attribute(layer):
    prim = layer.GetPrimAtPath(SKEL)
    prim.RemoveProperty(prim.properties["joints"])


def _rotations_of_another_type(layer):
    prim = layer.GetPrimAtPath(ANIM)
    prim.properties["rotations"].SetInfo("typeName", "float4[]")


@pytest.mark.parametrize("edit,validator,expected", [
    (_no_bind_transforms, "BindIsRestComposed", []),
    (_no_joints_attribute, "BindIsRestComposed", []),
    (_rotations_of_another_type, "ArrayLengths", [
        ("mocap2usd:ArrayLengths.Type_rotations", "error", ANIM,
         "rotations has type float4[]; UsdSkel needs quatf[]")]),
], ids=lambda v: getattr(v, "__name__", "")[1:] if callable(v) else "")
def test_one_check_says_this_and_no_more(good, tmp_path, edit, validator, expected):
    path = breaks._broken(good, tmp_path, edit)
    assert [f for f in _all_ours(path) if f[0].startswith(f"mocap2usd:{validator}.")] == \
        expected


def test_rotation_facts_count_over_blocks_and_flip_on_every_component(good, tmp_path,
                                                                       monkeypatch):
    import importlib
    validate = importlib.import_module("mocap2usd.usd.validate")
    monkeypatch.setattr(validate, "BLOCK", 7)

    def edit(layer):
        path = Sdf.Path(ANIM + ".rotations")
        for t, j, how in ((3, 2, 1.5), (10, 2, 1.5), (20, 4, 1.5), (30, 6, -1), (40, 6, -1)):
            q = np.array(layer.QueryTimeSample(path, t))
            q[j] *= how
            layer.SetTimeSample(path, t, Vt.QuatfArray.FromNumpy(q.astype(np.float32)))
    found = dict((v, m) for v, _s, _site, m in _all_ours(breaks._broken(good, tmp_path, edit)))
    assert found["mocap2usd:Quaternions.NonUnitQuaternion"] == (
        "rotation of joint 2 at time 3 has length 1.5 (3 non-unit in all): it would shear")
    assert found["mocap2usd:Quaternions.SignFlip"] == (
        "rotation of joint 6 flips sign between times 29 and 30 (4 flips in all); consumers "
        "that do not slerp will spin the joint")
    facts = [None, 0.0, 0, None, 0]
    for axis in range(4):                  # a flip that only one component shows
        a, b = np.zeros((1, 1, 4), np.float32), np.zeros((1, 1, 4), np.float32)
        a[..., axis], b[..., axis] = 1, -1
        facts = [None, 0.0, 0, None, 0]
        validate._quaternion_facts(b, 5, a[0], facts)
        assert facts[3:] == [(4, 0), 1], axis
        facts = [None, 0.0, 0, None, 0]
        validate._quaternion_facts(np.concatenate([a, b]), 0, None, facts)
        assert facts[3:] == [(0, 0), 1], axis
    right = np.array([[[1, 0, 0, 0]], [[0, 1, 0, 0]]], np.float32)    # a dot of exactly 0
    facts = [None, 0.0, 0, None, 0]
    validate._quaternion_facts(right, 0, None, facts)
    assert facts == [None, 0.0, 0, None, 0]


def test_checks_called_on_their_own_find_what_validation_finds(good, tmp_path):
    import importlib
    from pxr import Usd
    validate = importlib.import_module("mocap2usd.usd.validate")
    path = breaks._broken(good, tmp_path, breaks._short_late_sample)
    stage = Usd.Stage.Open(str(path))
    [err] = validate.check_array_lengths(stage.GetPrimAtPath(ANIM))
    assert err.GetMessage() == "translations at time 239 has 37 entries for 38 joints"


def test_bind_transforms_a_hair_off_are_measured_against_a_unit_scale(tmp_path):
    """Translations under one unit: the relative error is taken against 1, not against
    anything larger."""
    from pxr import Gf, Usd, UsdSkel
    import importlib
    validate = importlib.import_module("mocap2usd.usd.validate")
    stage = Usd.Stage.CreateInMemory()
    skel = UsdSkel.Skeleton.Define(stage, "/S")
    skel.GetJointsAttr().Set(["a", "a/b"])
    rest = [Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(0, 0.5, 0)),
            Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(0, 0.25, 0))]
    skel.GetRestTransformsAttr().Set(rest)
    bind = [rest[0], Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(0, 0.75 + 1.5e-5, 0))]
    skel.GetBindTransformsAttr().Set(bind)
    [err] = validate.check_bind_is_rest_composed(skel.GetPrim())
    assert err.GetMessage() == ("bindTransforms differ from restTransforms composed down the "
                                "hierarchy (worst joint 1 'a/b', 1.5e-05 relative)")
    skel.GetBindTransformsAttr().Set([rest[0], Gf.Matrix4d(1).SetTranslate(
        Gf.Vec3d(0, 0.75 + 0.5e-5, 0))])
    assert validate.check_bind_is_rest_composed(skel.GetPrim()) == []


def test_every_stale_layer_of_a_shot_is_named_and_foreign_layer_data_is_left_alone(tmp_path):
    from mocap2usd.commands.retime import retime
    take = _own_take(tmp_path, "walk.usdc")
    a, b = tmp_path / "a.usda", tmp_path / "b.usda"
    retime(take, a, speed=2)
    retime(take, b, speed=0.5)
    shot = tmp_path / "shot.usda"
    layer = Sdf.Layer.CreateNew(str(shot))
    layer.customLayerData = {"studio": {"shot": "010"}}
    layer.subLayerPaths.append("./a.usda")
    layer.subLayerPaths.append("./b.usda")
    layer.Save()
    assert _stale(shot) == []
    convert(SAMPLE_ASF, SAMPLE_AMC, take, force=True, name="walk", units="m")
    assert sorted(site_message[3].split(":")[0] for site_message in _stale(shot)) == sorted(
        [str(a), str(b)])


def test_a_changed_character_is_named_in_full(tmp_path):
    from mocap2usd.files import sha256
    from mocap2usd.commands.retarget import retarget
    take = _own_take(tmp_path, "walk.usdc")
    character = tmp_path / "rig.usdc"
    shutil.copy(RIGIFY, character)
    out = tmp_path / "on_rig.usda"
    retarget(take, out, to=character, map=CMU_RIGIFY)
    was = sha256(character)
    asset = Sdf.Layer.FindOrOpen(str(character))
    asset.customLayerData = {"note": "touched"}
    asset.Save()
    found = [f for f in _stale(out) if f[0].endswith("StaleRetarget")]
    assert found == [(
        "mocap2usd:RetimeSource.StaleRetarget", "error", "/",
        f"{out}: made from ./rig.usdc with sha256 {was}, which now has sha256 "
        f"{sha256(character)}: its baked samples were computed for the old character and no "
        f"longer fit it. Remake it over the current source with 'mocap2usd retarget "
        f"--refresh {out}'")]


def test_our_validators_register_in_a_fresh_process_with_their_metadata(sample_take):
    """Registration happens once per process: only a fresh one shows what register does."""
    import json as json_
    import subprocess
    import sys
    import importlib
    importlib.import_module("mocap2usd.usd.validate").register()    # the call mutmut records
    code = (
        "import json\n"
        "from pxr import UsdValidation\n"
        "from mocap2usd.usd import validate\n"
        "validate.register(); validate.register()\n"
        "reg = UsdValidation.ValidationRegistry()\n"
        "out = {}\n"
        "for m in reg.GetValidatorMetadataForKeyword('mocap2usd'):\n"
        "    out[m.name] = [m.doc, list(m.GetKeywords()), list(m.GetSchemaTypes()),\n"
        "                   m.isTimeDependent, m.isSuite]\n"
        "v = reg.GetOrLoadValidatorByName('mocap2usd:JointOrder')\n"
        "found = [f.message for f in validate.validate_file(%r, ours_only=True)]\n"
        "print(json.dumps([out, v is not None, found]))\n") % str(sample_take)
    probe = (
        "import json\n"
        "from mocap2usd.usd import validate\n"
        "def probe(prim, _range=None):\n"
        "    raise ValueError('no')\n"
        "validate._PRIM_VALIDATORS['Probe'] = (probe, 'a check that fails')\n"
        "found = {f.message for f in validate.validate_file(%r, ours_only=True)}\n"
        "print(json.dumps(sorted(found)))\n") % str(sample_take)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    metas, loaded, found = json_.loads(proc.stdout.strip().splitlines()[-1])
    assert found == []                         # a good take: our validators, each working
    import importlib
    validate = importlib.import_module("mocap2usd.usd.validate")
    names = {**validate._PRIM_VALIDATORS, **validate._STAGE_VALIDATORS}
    assert metas == {f"mocap2usd:{n}": [doc, ["mocap2usd"], [], False, False]
                     for n, (_fn, doc) in names.items()}
    assert loaded
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert json_.loads(proc.stdout.strip().splitlines()[-1]) == [
        "Probe could not check this: its values are not of the types a take has "
        "(ValueError: no)"]


def test_a_source_that_is_no_longer_a_take_is_named_without_details(tmp_path):
    from mocap2usd.files import sha256
    from mocap2usd.commands.retime import retime
    take = _own_take(tmp_path, "walk.usda")
    bake = tmp_path / "bake.usda"
    retime(take, bake, speed=2)
    was = sha256(take)
    take.write_text("#usda 1.0\n")             # a valid layer, but no take in it
    found = [f for f in _stale(bake) if f[0].endswith("StaleRetime")]
    assert found == [(
        "mocap2usd:RetimeSource.StaleRetime", "error", "/",
        f"{bake}: made from ./walk.usda with sha256 {was}, which now has sha256 "
        f"{sha256(take)}: its baked samples were computed from the old take and no longer "
        f"match it. Remake it over the current source with 'mocap2usd retime --refresh "
        f"{bake}'")]
