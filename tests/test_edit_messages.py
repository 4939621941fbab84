"""edit: every refusal's message in full, and what an edit layer records, returns and
writes, checked field by field against values worked out independently. Runs on the bundled
sample (and on copies of it broken one way at a time)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt

from conftest import intrude_on_save
from mocap2usd import __version__
from mocap2usd.commands.edit import _check_options, edit, refresh
from mocap2usd.errors import ConversionError, ParseError, UsageError
from mocap2usd.files import sha256
from mocap2usd.usd.stage import take_state
from usdeval import joint_world

ROOT_PRIM, SKEL, ANIM = "/walk", "/walk/walk_Skeleton", "/walk/walk_Animation"


def _joint_names(path):
    """The take's jointNames, as the Skeleton at SKEL authors them."""
    stage = Usd.Stage.Open(str(path))
    return list(UsdSkel.Skeleton(stage.GetPrimAtPath(SKEL)).GetJointNamesAttr().Get())


def _copy(sample_take, tmp_path, name="take.usda", change=None):
    """The sample as one .usda layer, ``change(stage)`` applied and saved."""
    path = tmp_path / name
    assert Sdf.Layer.FindOrOpen(str(sample_take)).Export(str(path))
    if change is not None:
        stage = Usd.Stage.Open(str(path))
        change(stage)
        stage.GetRootLayer().Save()
    return path


def _refused(error, source, tmp_path, **kw):
    out = tmp_path / "e.usda"
    with pytest.raises(error) as e:
        edit(source, out, **kw)
    assert not out.exists()
    return str(e.value)


# --- options ---------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs,message", [
    (dict(in_place="xy"), "in_place must be one of xz, xz+yaw, not 'xy'"),
    (dict(mirror=True, root_motion=True),
     "root_motion writes the motion in_place removes; ask for both"),
    (dict(in_place="xz", yaw_smooth=1.0),
     "yaw_smooth smooths the heading in_place='xz+yaw' removes"),
    (dict(mirror=True, yaw_smooth=1.0),
     "yaw_smooth smooths the heading in_place='xz+yaw' removes"),
    (dict(in_place="xz+yaw", yaw_smooth=60.5), "yaw_smooth must be 0 to 60 seconds, not 60.5"),
    (dict(in_place="xz+yaw", yaw_smooth=-0.1), "yaw_smooth must be 0 to 60 seconds, not -0.1"),
    (dict(contacts=True, mirror_map="pairs.json"),
     "mirror_map and mirror_axis go with mirror"),
    (dict(contacts=True, mirror_axis="x"), "mirror_map and mirror_axis go with mirror"),
    (dict(mirror=True, mirror_axis="w"), "mirror_axis must be auto, x, y or z, not 'w'"),
    (dict(mirror=True, blend=3), "blend and cycles go with loop"),
    (dict(mirror=True, cycles=2), "blend and cycles go with loop"),
    (dict(loop=(1, 10), cycles=0), "cycles must be a whole number from 1 to 10000, not 0"),
    (dict(loop=(1, 10), cycles=10001),
     "cycles must be a whole number from 1 to 10000, not 10001"),
    (dict(loop=(1, 10), cycles=2.0), "cycles must be a whole number from 1 to 10000, not 2.0"),
    (dict(loop=(1, 10), blend=-1),
     "blend must be a whole number of frames, 0 or more, not -1"),
    (dict(loop=(1, 10), blend=2.0),
     "blend must be a whole number of frames, 0 or more, not 2.0"),
    (dict(mirror=True, feet=("lfoot", "rfoot")), "feet goes with contacts or plant"),
    (dict(contacts=True, feet=("lfoot",)),
     "feet names two joints: the left foot and the right foot"),
    (dict(), "nothing to do: ask for in_place, mirror, loop, contacts or plant"),
    (dict(cycles=1, blend=None, root_motion=False),
     "nothing to do: ask for in_place, mirror, loop, contacts or plant"),
])
def test_each_unusable_option_is_refused_by_name(sample_take, tmp_path, kwargs, message):
    assert _refused(UsageError, sample_take, tmp_path, **kwargs) == message


def _options(**kw):
    args = dict(in_place_mode=None, root_motion=False, yaw_smooth=None, mirror_flag=False,
                mirror_map=None, mirror_axis="auto", loop=None, blend=None, cycles=1,
                contacts=False, feet=None)
    args.update(kw)
    return _check_options(**args)


@pytest.mark.parametrize("kw", [
    dict(in_place_mode="xz+yaw", yaw_smooth=0), dict(in_place_mode="xz+yaw", yaw_smooth=60),
    dict(loop="auto", cycles=1), dict(loop="auto", cycles=10000), dict(loop="auto", blend=0),
    dict(in_place_mode="xz", root_motion=True), dict(mirror_flag=True, mirror_axis="z"),
    dict(mirror_flag=True, mirror_map="m.json"), dict(contacts=True, feet=("a", "b")),
    dict(mirror_flag=True, mirror_axis="y"), dict(mirror_flag=True, mirror_axis="x"),
])
def test_the_edges_of_each_option_are_accepted(kw):
    assert _options(**kw) is None


@pytest.mark.parametrize("loop,message", [
    ("sideways", "loop is 'auto' or two frames (A, B), not 'sideways'"),
    ((1,), "loop is 'auto' or two frames (A, B), not (1,)"),
    (5, "loop is 'auto' or two frames (A, B), not 5"),
    (("a", "b"), "loop is 'auto' or two frames (A, B), not ('a', 'b')"),
    ((1.5, 10), "loop 1.5:10: give whole frames"),
    ((1, 10.5), "loop 1:10.5: give whole frames"),
    ((5, 4), "loop 5:4 must be two frames A < B inside the take (1-240) of {source}"),
    ((5, 5), "loop 5:5 must be two frames A < B inside the take (1-240) of {source}"),
    ((0, 10), "loop 0:10 must be two frames A < B inside the take (1-240) of {source}"),
    ((1, 241), "loop 1:241 must be two frames A < B inside the take (1-240) of {source}"),
    ((7, 8), "loop 7:8 holds no motion to cycle (at least 3 frames)"),
    ((7, 9), "blend 8 is longer than the cycle (3 frames)"),
])
def test_each_unusable_loop_window_is_refused_saying_why(sample_take, tmp_path, loop, message):
    blend = 8 if loop == (7, 9) else None
    assert _refused(UsageError, sample_take, tmp_path, loop=loop, blend=blend) == \
        message.format(source=sample_take)


def test_a_loop_window_may_span_the_whole_take_and_blend_the_whole_cycle(sample_take,
                                                                      tmp_path):
    whole = edit(sample_take, tmp_path / "whole.usda", loop=(1, 240))
    assert (whole.start, whole.end, whole.frames) == (1.0, 240.0, 240)
    full = edit(sample_take, tmp_path / "full.usda", loop=(7, 9), blend=2)
    assert full.loop["blend"] == 2 and full.frames == 3
    # the default blend: 0.2 s, at most half the cycle
    assert edit(sample_take, tmp_path / "d1.usda", loop=(1, 101)).loop["blend"] == 24
    assert edit(sample_take, tmp_path / "d2.usda", loop=(11, 41)).loop["blend"] == 15


def _range(start, end):
    def change(stage):
        stage.SetStartTimeCode(start)
        stage.SetEndTimeCode(end)
    return change


def test_a_take_too_short_to_loop_says_how_long_it_is(sample_take, tmp_path):
    for end, words in ((2, "2 frames"), (1, "1 frame")):
        short = _copy(sample_take, tmp_path, f"short{end}.usda", _range(1, end))
        assert _refused(UsageError, short, tmp_path, loop=(1, 2)) == \
            f"{short}: the take holds {words}; there is nothing to loop"
    fifty = _copy(sample_take, tmp_path, "fifty.usda", _range(1, 50))
    assert _refused(UsageError, fifty, tmp_path, loop="auto") == (
        "the take is 0.41 s long; loop='auto' looks for cycles of 0.5-4 s, so give the "
        "window (A:B)")
    # shortest auto cycle: 0.5 s is 60 frames, so 61 frames are enough to search
    enough = _copy(sample_take, tmp_path, "enough.usda", _range(1, 61))
    result = edit(enough, tmp_path / "e61.usda", loop="auto")
    # frames 1-60, a cycle of 60 frames: the 61st would be the first again
    assert (result.loop["start"], result.loop["end"], result.loop["frames"]) == (1.0, 60.0, 60)


def _frozen(stage):
    """Every frame holds frame 1's pose."""
    anim = UsdSkel.Animation(stage.GetPrimAtPath(ANIM))
    for attr in (anim.GetRotationsAttr(), anim.GetTranslationsAttr()):
        first = attr.Get(1)
        for t in attr.GetTimeSamples():
            attr.Set(first, t)


def test_an_auto_loop_on_a_take_that_does_not_move_asks_for_the_window(sample_take, tmp_path):
    still = _copy(sample_take, tmp_path, "still.usda", _frozen)
    assert _refused(UsageError, still, tmp_path, loop="auto") == \
        "loop='auto' found no window that moves; give the window (A:B)"


# --- mirror and contacts ---------------------------------------------------------------------

def _pairs(tmp_path, pairs):
    path = tmp_path / "pairs.json"
    path.write_text(json.dumps({"pairs": pairs}, indent=1) + "\n")
    return path


def test_a_mirror_that_cannot_be_made_says_why(sample_take, tmp_path):
    none = _pairs(tmp_path, {})
    assert _refused(ConversionError, sample_take, tmp_path, mirror=True, mirror_map=none) == (
        "no left and right joints pair by name (lfemur/rfemur, LeftArm/RightArm, "
        "thigh.L/thigh.R); give a mirror map (mirror_map) naming the pairs")
    skew = _pairs(tmp_path, {"lfemur": "rhipjoint"})       # 45° from x at rest
    assert _refused(ConversionError, sample_take, tmp_path, mirror=True, mirror_map=skew) == (
        "the left and right joints do not lie across one axis at rest; give the mirror axis "
        "(mirror_axis)")
    assert _refused(ConversionError, sample_take, tmp_path, mirror=True, mirror_map=skew,
                    mirror_axis="x") == (
        "cannot mirror: 'lfemur' pairs with 'rhipjoint', but their parents 'lhipjoint' and "
        "'root' are not a pair")
    rooted = _pairs(tmp_path, {"root": "lowerback"})
    assert _refused(ConversionError, sample_take, tmp_path, mirror=True, mirror_map=rooted,
                    mirror_axis="x") == (
        "cannot mirror: 'root' pairs with 'lowerback', but their parents '(none)' and 'root' "
        "are not a pair")
    self_pair = _pairs(tmp_path, {"lfemur": "lfemur"})
    assert _refused(ParseError, sample_take, tmp_path, mirror=True, mirror_map=self_pair) == (
        f"{self_pair}:3: joint 'lfemur' pairs with 'lfemur', but a joint cannot pair with "
        f"itself")
    again = _pairs(tmp_path, {"lfemur": "rfemur", "ltibia": "rfemur"})
    assert _refused(ParseError, sample_take, tmp_path, mirror=True, mirror_map=again) == (
        f"{again}:4: joint 'ltibia' pairs with 'rfemur', but one of them is already paired")


def test_a_mirror_map_is_recorded_with_its_hash(sample_take, tmp_path):
    names = _joint_names(sample_take)
    pairs = _pairs(tmp_path, {n: "r" + n[1:] for n in names
                              if n.startswith("l") and "r" + n[1:] in names})
    result = edit(sample_take, tmp_path / "m.usda", mirror=True, mirror_map=pairs)
    assert result.mirror == {"axis": "x", "pairs": _lr_pairs(names), "map": "./pairs.json",
                             "map_sha256": sha256(pairs), "given_axis": "auto"}


def _renamed(names):
    def change(stage):
        skel = UsdSkel.Skeleton(stage.GetPrimAtPath(SKEL))
        now = list(skel.GetJointNamesAttr().Get())
        skel.GetJointNamesAttr().Set(Vt.TokenArray([names.get(n, n) for n in now]))
    return change


def test_feet_that_cannot_be_told_by_name_are_asked_for(sample_take, tmp_path):
    assert _refused(UsageError, sample_take, tmp_path, contacts=True,
                    feet=("lfoot", "nope")) == "feet: 'nope' is not a joint of the take"
    none = _pairs(tmp_path, {})
    assert _refused(UsageError, sample_take, tmp_path, contacts=True, mirror=True,
                    mirror_map=none, mirror_axis="x") == (
        "cannot tell the left foot joint by name (found none); name both with feet")
    two = _copy(sample_take, tmp_path, "two.usda",
                _renamed({"lhand": "lhandfoot", "rhand": "rhandfoot"}))
    assert _refused(UsageError, two, tmp_path, contacts=True) == (
        "cannot tell the left foot joint by name (found ['lfoot', 'lhandfoot']); name both "
        "with feet")
    ankles = _copy(sample_take, tmp_path, "ankles.usda",
                   _renamed({"lfoot": "lankle", "rfoot": "rankle", "ltoes": "lfoottip",
                             "rtoes": "rfoottip"}))
    # an ankle counts as a foot; a foot-named joint below it is one of its points
    result = edit(ankles, tmp_path / "c.usda", contacts=True)
    layer = Sdf.Layer.FindOrOpen(str(tmp_path / "c.usda"))
    assert list(layer.customLayerData["mocap2usd"]["edit"]["contacts"]["feet"]) == \
        ["lankle", "rankle"]
    assert result.contacts["left"] and result.contacts["right"]


def test_in_place_on_joints_that_do_not_pair_takes_the_first_horizontal_axis_across(
        sample_take, tmp_path):
    """No left/right names: the lateral axis falls back to x (the first that is not up),
    so forward is z; the heading about y still comes off."""
    names = _joint_names(sample_take)
    plain = _copy(sample_take, tmp_path, "plain.usda",
                  _renamed({n: f"j{i}" for i, n in enumerate(names)}))
    out = tmp_path / "e.usda"
    edit(plain, out, in_place="xz+yaw")
    record = Sdf.Layer.FindOrOpen(str(out)).customLayerData["mocap2usd"]["edit"]
    assert record["in_place"]["forward_axis"] == "z"


# --- reading the take ------------------------------------------------------------------------

def _set(path, attr, value, time=None):
    def change(stage):
        a = stage.GetPrimAtPath(path).GetAttribute(attr)
        if time is None:
            a.Clear()
            a.Set(value)
        else:
            a.Set(value, time)
    return change


def _joints(value):
    def change(stage):
        for p in (SKEL, ANIM):
            stage.GetPrimAtPath(p).GetAttribute("joints").Set(Vt.TokenArray(value))
    return change


def _unbound(stage):
    UsdSkel.BindingAPI(stage.GetPrimAtPath(SKEL)).GetAnimationSourceRel().ClearTargets(True)


def _nan(stage):
    attr = stage.GetPrimAtPath(ANIM).GetAttribute("translations")
    values = np.array(attr.Get(7))
    values[3, 1] = np.nan
    attr.Set(Vt.Vec3fArray.FromNumpy(values.astype(np.float32)), 7)


def _short_rotations(stage):
    attr = stage.GetPrimAtPath(ANIM).GetAttribute("rotations")
    for t in attr.GetTimeSamples():
        attr.Set(Vt.QuatfArray(list(attr.Get(t))[:-1]), t)


def _sampled_scales(stage):
    attr = stage.GetPrimAtPath(ANIM).GetAttribute("scales")
    ones = attr.Get()
    attr.Set(ones, 1)
    attr.Set(ones, 2)


@pytest.mark.parametrize("change,message", [
    (_unbound, f"{SKEL}: the Skeleton has no animation to edit"),
    (lambda s: s.GetPrimAtPath(ANIM).GetAttribute("rotations").Clear(),
     f"{ANIM}.rotations: has no value"),
    (_joints([]), f"{SKEL}: the Skeleton has no joints"),
    (lambda s: s.GetPrimAtPath(ANIM).GetAttribute("joints").Set(Vt.TokenArray(["nosuch"])),
     f"{ANIM}: its joints are not joints of {SKEL} (first 'nosuch'); validate the take"),
    (_joints(["a/b", "a"]), f"{SKEL}: its joints are not a valid hierarchy: Joint 0 has "
                            f"mis-ordered parent 1. Joints are expected to be ordered with "
                            f"parent joints always coming before children."),
    (_range(1.25, 1.75), f"{ROOT_PRIM}: the stage's range holds no whole frame"),
    (_short_rotations, f"{ANIM}: rotations and translations do not hold one value per joint; "
                       f"validate the take"),
    (_set(ANIM, "scales", Vt.Vec3hArray([Gf.Vec3h(1.002, 1, 1)] * 38)),
     f"{ANIM}: edit handles takes whose joint scales are 1 (as every capture's are)"),
    (_sampled_scales,
     f"{ANIM}: edit handles takes whose joint scales are 1 (as every capture's are)"),
    (_set(SKEL, "restTransforms", Vt.Matrix4dArray([Gf.Matrix4d(1)] * 37)),
     f"{SKEL}: restTransforms do not hold one transform per joint"),
    (_nan, f"{ANIM}: holds values that are not finite numbers; 'mocap2usd validate' says "
           f"which"),
])
def test_a_take_edit_cannot_read_is_refused_naming_the_prim(sample_take, tmp_path, change,
                                                          message):
    broken = _copy(sample_take, tmp_path, "broken.usda", change)
    assert _refused(ConversionError, broken, tmp_path, mirror=True) == message


def test_scales_within_a_thousandth_of_one_are_read_as_one(sample_take, tmp_path):
    near = _copy(sample_take, tmp_path, "near.usda",
                 _set(ANIM, "scales", Vt.Vec3hArray([Gf.Vec3h(1.0009765625, 1, 1)] * 38)))
    assert edit(near, tmp_path / "m.usda", mirror=True).operations == ["mirror"]


def test_an_animation_held_by_one_value_plays_it_at_every_frame(sample_take, tmp_path):
    def held(stage):
        attr = stage.GetPrimAtPath(ANIM).GetAttribute("rotations")
        pose = attr.Get(9)
        attr.Clear()
        attr.Set(pose)
    source = _copy(sample_take, tmp_path, change=held)
    out = tmp_path / "e.usda"
    edit(source, out, mirror=True, mirror_axis="x")
    twice = tmp_path / "twice.usda"
    edit(out, twice, mirror=True, mirror_axis="x")
    layer = Sdf.Layer.FindOrOpen(str(twice))
    path = Sdf.Path(ANIM).AppendProperty("rotations")
    assert layer.ListTimeSamplesForPath(path) == [float(t) for t in range(1, 241)]
    src = Usd.Stage.Open(str(source))
    pose = src.GetPrimAtPath(ANIM).GetAttribute("rotations").Get()
    for t in (1.0, 240.0):                  # mirrored twice: the held pose, every frame
        got = np.array(layer.QueryTimeSample(path, t))
        want = np.array(pose)
        assert np.abs(np.abs(np.sum(got * want, axis=1)) - 1).max() < 1e-5


def test_refresh_says_when_the_source_is_gone(sample_take, tmp_path):
    source = _copy(sample_take, tmp_path)
    out = tmp_path / "e.usda"
    edit(source, out, mirror=True)
    source.unlink()
    with pytest.raises(ConversionError) as e:
        refresh(out)
    assert str(e.value) == (f"{out}: its source ./take.usda cannot be found (resolved to "
                            f"{source})")


# --- what an edit writes ---------------------------------------------------------------------

def _rotation_vector(q: Gf.Quatd) -> np.ndarray:
    """Axis × angle of a small turn: atan2, since float32 quaternions are a hair off unit
    length and acos of their real part would lose the angle."""
    v, w = np.array(q.GetImaginary()), q.GetReal()
    s = np.linalg.norm(v)
    return v / s * 2 * np.arctan2(s, w) if s else v


def _loop_distance(stage, a, b, fps, height):
    """The documented loop distance between frames ``a`` and ``b``, written out with Gf:
    mean over joints of θ² + (0.1 s · |ω_a − ω_b|)², ω from forward differences, plus the
    squared difference of the root's heights over the figure's height."""
    anim = UsdSkel.Animation(stage.GetPrimAtPath(ANIM))

    def q(t):
        return [Gf.Quatd(x) for x in anim.GetRotationsAttr().Get(t)]

    def omega(t):
        return [_rotation_vector(n * c.GetConjugate()) * fps for n, c in zip(q(t + 1), q(t))]
    terms = []
    for qa, qb, wa, wb in zip(q(a), q(b), omega(a), omega(b)):
        dot = min(1.0, abs(Gf.Dot(qa, qb)))
        terms.append((2 * np.arccos(dot)) ** 2 + (0.1 * np.linalg.norm(wa - wb)) ** 2)
    lift = anim.GetTranslationsAttr()
    return float(np.mean(terms)) + ((lift.Get(a)[0][1] - lift.Get(b)[0][1]) / height) ** 2


def _rest_height(stage):
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath(SKEL))
    return float(np.ptp(np.array(skel.GetBindTransformsAttr().Get())[:, 3, 1]))


def _lr_pairs(names):
    return sum(1 for n in names if n.startswith("l") and "r" + n[1:] in names)


def test_an_edit_returns_records_and_writes_exactly_what_it_did(sample_take, tmp_path):
    source = _copy(sample_take, tmp_path)
    out = tmp_path / "e.usda"
    # frames 20-149 a cycle (130 frames): frame 150 would be frame 20 again
    result = edit(source, out, loop=(20, 149), blend=8, cycles=2, mirror=True, contacts=True,
                  in_place="xz+yaw", yaw_smooth=0.25, root_motion=True).to_dict()
    src = Usd.Stage.Open(str(source))
    fps, height = 120.0, _rest_height(src)
    names = _joint_names(source)
    root_t = UsdSkel.Animation(src.GetPrimAtPath(ANIM)).GetTranslationsAttr()
    travel = [float(root_t.Get(150)[0][0] - root_t.Get(20)[0][0]), 0.0,
              float(root_t.Get(150)[0][2] - root_t.Get(20)[0][2])]
    distance = _loop_distance(src, 20, 150, fps, height)

    assert result.pop("seconds") > 0
    contacts = result.pop("contacts")
    loop = result.pop("loop")
    assert loop.pop("distance") == pytest.approx(distance, rel=1e-5)
    assert loop.pop("travel") == pytest.approx(travel, abs=1e-4)
    from mocap2usd.commands.edit import seam_ratio
    from mocap2usd.usd.take import read_take
    seam = seam_ratio(read_take(src, dtype=np.float32), 19, 149, 8)   # as edit reads it
    assert loop.pop("seam") == pytest.approx(seam, rel=1e-6)
    assert loop == {"request": "window", "start": 20.0, "end": 149.0, "frames": 130,
                    "seconds": 130 / 120, "blend": 8, "cycles": 2, "method": "pre-roll"}
    assert result == {
        "output": str(out), "source": str(source),
        "operations": ["loop", "mirror", "contacts", "in_place"],
        "start": 20.0, "end": 279.0, "frames": 260,
        "mirror": {"axis": "x", "pairs": _lr_pairs(names), "given_axis": "auto"},
        "root_motion": "/walk/walk_RootMotion", "motion_written": True, "plant": None,
        "warnings": [], "held": [],           # nothing above the skeleton moved
        "root_motion_on": "prim"}

    layer = Sdf.Layer.FindOrOpen(str(out))
    provenance = dict(layer.customLayerData["mocap2usd"])
    record = dict(provenance.pop("edit"))
    assert provenance == dict(Sdf.Layer.FindOrOpen(str(source)).customLayerData["mocap2usd"])
    loop_record = dict(record.pop("loop"))
    assert loop_record.pop("distance") == pytest.approx(distance, rel=1e-5)
    assert isinstance(loop_record["travel"], Gf.Vec3d)
    assert list(loop_record.pop("travel")) == pytest.approx(travel, abs=1e-4)
    assert loop_record.pop("seam") == pytest.approx(seam, rel=1e-6)
    assert loop_record == {**loop, "blend_given": True}
    rule = dict(record.pop("contacts"))
    height_m = height * 0.01
    assert rule.pop("height_m") == pytest.approx(0.015 * height_m, rel=1e-9)
    assert rule.pop("speed_m_per_s") == pytest.approx(0.15 * height_m, rel=1e-9)
    assert list(rule.pop("feet")) == ["lfoot", "rfoot"]
    assert rule == {"window_frames": 120, "min_frames": 6}
    assert list(record.pop("steps")) == ["loop", "mirror", "contacts", "in_place"]
    assert dict(record.pop("source_state")) == take_state(src)
    assert {k: dict(v) if isinstance(v, dict) else v for k, v in record.items()} == {
        "mirror": result["mirror"],
        "in_place": {"mode": "xz+yaw", "root_motion": True, "yaw_smooth": 0.25,
                     "forward_axis": "z"},
        "source": "./take.usda", "source_sha256": sha256(source), "mode": "bake",
        "start": 20.0, "end": 279.0, "version": __version__, "operation": "edit"}

    # the layer: the source's rates, units and axis; the edit's range; what it did
    assert (layer.startTimeCode, layer.endTimeCode, layer.timeCodesPerSecond,
            layer.framesPerSecond, layer.defaultPrim) == (20.0, 279.0, 120.0, 120.0, "walk")
    assert (layer.pseudoRoot.GetInfo("metersPerUnit"), layer.pseudoRoot.GetInfo("upAxis")) \
        == (0.01, "Y")
    assert layer.documentation == \
        f"Edited by mocap2usd {__version__} (loop, mirror, contacts, in_place) over ./take.usda"
    assert list(layer.subLayerPaths) == ["./take.usda"]

    # the contact attributes: custom bools at every frame, their runs what edit returned
    skel = layer.GetPrimAtPath(SKEL)
    frames = [float(t) for t in range(20, 280)]
    for side, joints in (("left", ["lfoot", "ltoes", "ltoes_end"]),
                         ("right", ["rfoot", "rtoes", "rtoes_end"])):
        spec = skel.attributes[f"mocap2usd:contact:{side}"]
        assert (spec.custom, spec.typeName, spec.variability) == (
            True, Sdf.ValueTypeNames.Bool, Sdf.VariabilityVarying)
        assert spec.documentation == \
            f"True where the {side} foot touches the ground (mocap2usd edit --contacts)"
        assert list(spec.GetInfo("customData")["joints"]) == joints
        assert layer.ListTimeSamplesForPath(spec.path) == frames
        on = [layer.QueryTimeSample(spec.path, t) for t in frames]
        assert all(type(v) is bool for v in on)
        runs, start = [], None
        for t, v in zip(frames + [None], on + [False]):
            if v and start is None:
                start = t
            if not v and start is not None:
                runs.append((start, t - 1))
                start = None
        assert contacts[side] == runs and runs

    # the root motion: an Xform translating and turning about the up axis, in degrees
    rm = layer.GetPrimAtPath("/walk/walk_RootMotion")
    assert (rm.specifier, rm.typeName) == (Sdf.SpecifierDef, "Xform")
    order = rm.attributes["xformOpOrder"]
    assert order.variability == Sdf.VariabilityUniform
    assert list(order.default) == ["xformOp:translate", "xformOp:rotateY"]
    assert rm.documentation == (
        "Root motion removed by mocap2usd edit --in-place: this transform composed with the "
        "in-place skeleton gives the source's world motion")
    translate = rm.attributes["xformOp:translate"]
    rotate = rm.attributes["xformOp:rotateY"]
    assert (translate.typeName, rotate.typeName) == (Sdf.ValueTypeNames.Double3,
                                                     Sdf.ValueTypeNames.Float)
    assert layer.ListTimeSamplesForPath(rotate.path) == frames
    assert isinstance(layer.QueryTimeSample(translate.path, 20.0), Gf.Vec3d)
    assert isinstance(layer.QueryTimeSample(rotate.path, 20.0), float)

    # the animation's samples, float32, at every frame
    anim = layer.GetPrimAtPath(ANIM)
    for name, kind in (("rotations", Vt.QuatfArray), ("translations", Vt.Vec3fArray)):
        path = anim.path.AppendProperty(name)
        assert layer.ListTimeSamplesForPath(path) == frames
        assert isinstance(layer.QueryTimeSample(path, 279.0), kind)


def test_extents_pad_the_joints_as_the_source_pads_them(sample_take, tmp_path):
    source = _copy(sample_take, tmp_path)
    out = tmp_path / "e.usda"
    edit(source, out, in_place="xz")
    src = Usd.Stage.Open(str(source))
    times = list(range(1, 241))
    pos = joint_world(src, times)[:, :, 3, :3]
    ext = np.array([UsdGeom.Boundable(src.GetPrimAtPath(ROOT_PRIM)).GetExtentAttr().Get(t)
                    for t in times])
    pad = max(0.0, (pos.min(axis=1) - ext[:, 0]).max(), (ext[:, 1] - pos.max(axis=1)).max())
    assert pad > 0
    stage = Usd.Stage.Open(str(out))
    now = joint_world(stage, times)[:, :, 3, :3]
    want = np.stack([now.min(axis=1) - pad, now.max(axis=1) + pad], axis=1)
    for prim in (ROOT_PRIM, SKEL):
        got = np.array([UsdGeom.Boundable(stage.GetPrimAtPath(prim)).GetExtentAttr().Get(t)
                        for t in times])
        assert np.abs(got - want).max() < 2e-3, prim


def test_an_edit_without_an_authored_extent_pads_nothing(sample_take, tmp_path):
    def unbounded(stage):
        for p in (ROOT_PRIM, SKEL):
            stage.GetPrimAtPath(p).GetAttribute("extent").Clear()
    source = _copy(sample_take, tmp_path, change=unbounded)
    out = tmp_path / "e.usda"
    edit(source, out, mirror=True)
    stage = Usd.Stage.Open(str(out))
    now = joint_world(stage, [1, 120, 240])[:, :, 3, :3]
    got = np.array([UsdGeom.Boundable(stage.GetPrimAtPath(ROOT_PRIM)).GetExtentAttr().Get(t)
                    for t in (1, 120, 240)])
    assert np.abs(got - np.stack([now.min(axis=1), now.max(axis=1)], axis=1)).max() < 2e-3


# --- more of what an edit writes -------------------------------------------------------------

def _tagged(stage):
    """A custom float on the Skeleton, time-sampled: its value at each frame is the frame."""
    attr = stage.GetPrimAtPath(SKEL).CreateAttribute("custom:frame", Sdf.ValueTypeNames.Float)
    for t in range(1, 241):
        attr.Set(float(t), t)


def _samples(path, prim, name, frames):
    layer = Sdf.Layer.FindOrOpen(str(path))
    spec = Sdf.Path(prim).AppendProperty(name)
    return [layer.QueryTimeSample(spec, float(t)) for t in frames]


def test_everything_else_that_moves_shows_the_source_frame_each_output_frame_plays(
        sample_take, tmp_path):
    source = _copy(sample_take, tmp_path, change=_tagged)
    looped = tmp_path / "loop.usda"
    edit(source, looped, loop=(20, 149), cycles=2)
    # output frame 20 + u plays source frame 20 + u - 130 c, c = u // 130
    want = [20.0 + u - 130 * (u // 130) for u in range(260)]
    assert _samples(looped, SKEL, "custom:frame", range(20, 280)) == want
    mirrored = tmp_path / "mirror.usda"
    edit(source, mirrored, mirror=True)                 # no loop: every frame its own
    assert _samples(mirrored, SKEL, "custom:frame", range(1, 241)) == \
        [float(t) for t in range(1, 241)]


def _contacts(path, frames=range(1, 241)):
    return {side: _samples(path, SKEL, f"mocap2usd:contact:{side}", frames)
            for side in ("left", "right")}


def test_a_mirror_over_contacts_swaps_them_and_other_edits_keep_them(sample_take, tmp_path):
    first = tmp_path / "contacts.usda"
    edit(sample_take, first, contacts=True)
    before = _contacts(first)
    assert before["left"] != before["right"]
    mirrored = tmp_path / "mirrored.usda"
    edit(first, mirrored, mirror=True)
    assert _contacts(mirrored) == {"left": before["right"], "right": before["left"]}
    placed = tmp_path / "placed.usda"
    edit(first, placed, in_place="xz")
    assert _contacts(placed) == before
    # found again: the new contacts, not the old ones (hands never touch the ground)
    again = tmp_path / "again.usda"
    edit(first, again, contacts=True, feet=("lhumerus", "rhumerus"))
    assert _contacts(again) == {"left": [False] * 240, "right": [False] * 240}


@pytest.mark.parametrize("right", ["removed", "unsampled"])
def test_a_mirror_over_one_sides_contacts_keeps_them_where_they_are(sample_take, tmp_path,
                                                                   right):
    """The right foot's contacts gone, or left with a value but no samples: the left
    foot's are kept on the left (there is nothing to swap them with)."""
    first = tmp_path / "contacts.usda"
    edit(sample_take, first, contacts=True)
    layer = Sdf.Layer.FindOrOpen(str(first))
    skel = layer.GetPrimAtPath(SKEL)
    spec = skel.properties["mocap2usd:contact:right"]
    if right == "removed":
        skel.RemoveProperty(spec)
    else:
        for t in layer.ListTimeSamplesForPath(spec.path):
            layer.EraseTimeSample(spec.path, t)
        spec.default = False
    layer.Save()
    left = _contacts(first)["left"]
    mirrored = tmp_path / "mirrored.usda"
    edit(first, mirrored, mirror=True)
    assert _samples(mirrored, SKEL, "mocap2usd:contact:left", range(1, 241)) == left


def test_an_edit_without_root_motion_returns_none_for_it_and_its_own_time(sample_take,
                                                                         tmp_path):
    import time
    before = time.perf_counter()
    result = edit(sample_take, tmp_path / "e.usda", mirror=True, mirror_axis="z")
    assert 0 < result.seconds <= time.perf_counter() - before
    assert result.root_motion is None and result.loop is None and result.contacts is None
    assert result.mirror == {"axis": "z", "pairs": 15, "given_axis": "z"}
    looped = edit(sample_take, tmp_path / "l.usda", loop=(20, 150))
    assert type(looped.loop["travel"]) is list and len(looped.loop["travel"]) == 3


def test_a_mirror_pair_whose_parents_are_the_root_and_another_is_refused(sample_take,
                                                                        tmp_path):
    hip = _pairs(tmp_path, {"lhipjoint": "lfemur"})
    assert _refused(ConversionError, sample_take, tmp_path, mirror=True, mirror_map=hip,
                    mirror_axis="x") == (
        "cannot mirror: 'lhipjoint' pairs with 'lfemur', but their parents 'root' and "
        "'lhipjoint' are not a pair")
    # a pair across the up axis is mirrored across it, and then its parents must pair
    spine = _pairs(tmp_path, {"lowerback": "upperback"})
    assert _refused(ConversionError, sample_take, tmp_path, mirror=True,
                    mirror_map=spine) == (
        "cannot mirror: 'lowerback' pairs with 'upperback', but their parents 'root' and "
        "'lowerback' are not a pair")


def _root_heading(path, frames):
    """The in-place root's heading (degrees about y) from UsdSkel: where its rest forward
    (+z in skeleton space) points."""
    stage = Usd.Stage.Open(str(path))
    world = joint_world(stage, frames)
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath(SKEL))
    rest = np.array(skel.GetRestTransformsAttr().Get())[0, :3, :3]
    f = np.linalg.solve(rest.T, [0, 0, 1.0]) @ np.transpose(world[:, 0, :3, :3], (0, 1, 2))
    return np.degrees(np.arctan2(f[:, 0], f[:, 2]))


def test_yaw_smooth_0_takes_off_the_whole_heading_and_the_default_is_half_a_second(
        sample_take, tmp_path):
    frames = list(range(1, 241, 9))
    sharp = tmp_path / "sharp.usda"
    edit(sample_take, sharp, in_place="xz+yaw", yaw_smooth=0)
    assert np.abs(_root_heading(sharp, frames)).max() < 1e-3
    smooth = tmp_path / "smooth.usda"
    edit(sample_take, smooth, in_place="xz+yaw")
    assert np.abs(_root_heading(smooth, frames)).max() > 0.05
    half = tmp_path / "half.usda"
    edit(sample_take, half, in_place="xz+yaw", yaw_smooth=0.5)
    anim = Sdf.Path(ANIM).AppendProperty("rotations")
    a, b = Sdf.Layer.FindOrOpen(str(smooth)), Sdf.Layer.FindOrOpen(str(half))
    assert all(a.QueryTimeSample(anim, t) == b.QueryTimeSample(anim, t) for t in frames)
    assert a.customLayerData["mocap2usd"]["edit"]["in_place"]["yaw_smooth"] == 0.5


def test_an_edit_layer_cannot_be_a_usdz(sample_take, tmp_path):
    out = tmp_path / "e.usdz"
    with pytest.raises(UsageError) as e:
        edit(sample_take, out, mirror=True)
    assert str(e.value) == (f"{out}: an edit layer refers to its source by a relative path, "
                            f"which a .usdz package cannot carry; write .usda, .usdc or .usd")


def test_an_edit_that_does_not_validate_or_finds_its_output_taken_says_so(sample_take,
                                                                         tmp_path,
                                                                         monkeypatch):
    def spare(stage):                       # a second Skeleton, bound to nothing
        skel = UsdSkel.Skeleton.Define(stage, "/walk/Spare")
        skel.CreateJointsAttr(Vt.TokenArray(["a"]))
    source = _copy(sample_take, tmp_path, "spare.usda", spare)
    out = tmp_path / "e.usda"
    with pytest.raises(ConversionError) as e:
        edit(source, out, mirror=True)
    assert str(e.value).splitlines()[0] == f"{out}: the written edited take does not validate:"
    assert not out.exists()
    intrude_on_save(monkeypatch, out)
    with pytest.raises(UsageError) as e:
        edit(sample_take, out, mirror=True)
    assert str(e.value) == (f"{out}: appeared while this run was writing it; left as it is "
                            f"(use force=True to overwrite)")
    assert out.read_text() == "another run's\n"


def test_an_edit_keeps_the_takes_frame_rate(sample_take, tmp_path):
    source = _copy(sample_take, tmp_path, change=lambda s: s.SetFramesPerSecond(24))
    out = tmp_path / "e.usda"
    edit(source, out, mirror=True)
    layer = Sdf.Layer.FindOrOpen(str(out))
    assert (layer.timeCodesPerSecond, layer.framesPerSecond) == (120.0, 24.0)


def test_a_take_of_three_frames_loops(sample_take, tmp_path):
    three = _copy(sample_take, tmp_path, "three.usda", _range(1, 3))
    result = edit(three, tmp_path / "e.usda", loop=(1, 3), blend=0)
    assert (result.start, result.end, result.frames) == (1.0, 3.0, 3)


def test_joint_names_come_from_the_joint_paths_when_none_are_authored(sample_take, tmp_path):
    source = _copy(sample_take, tmp_path, change=lambda s: s.GetPrimAtPath(SKEL)
                   .GetAttribute("jointNames").Clear())
    result = edit(source, tmp_path / "e.usda", mirror=True, contacts=True)
    assert result.mirror["pairs"] == 15
    layer = Sdf.Layer.FindOrOpen(str(tmp_path / "e.usda"))
    record = layer.customLayerData["mocap2usd"]
    assert list(record["edit"]["contacts"]["feet"]) == ["lfoot", "rfoot"]
    # and the edit authors the names it read, as consumers show them
    names = layer.GetPrimAtPath(SKEL).attributes["jointNames"]
    assert names.variability == Sdf.VariabilityUniform
    assert list(names.default) == _joint_names(sample_take)


def _scales(samples):
    def change(stage):
        attr = stage.GetPrimAtPath(ANIM).GetAttribute("scales")
        ones = attr.Get()
        attr.Clear()
        for t in samples:
            attr.Set(ones, t)
    return change


@pytest.mark.parametrize("change", [_scales([7]), lambda s: s.GetPrimAtPath(ANIM)
                                    .GetAttribute("scales").Clear()],
                         ids=["one-sample", "none"])
def test_scales_of_one_in_one_sample_or_none_at_all_are_fine(sample_take, tmp_path, change):
    source = _copy(sample_take, tmp_path, change=change)
    out = tmp_path / "e.usda"
    assert edit(source, out, mirror=True).operations == ["mirror"]
    layer = Sdf.Layer.FindOrOpen(str(out))
    scales = layer.GetAttributeAtPath(Sdf.Path(ANIM).AppendProperty("scales"))
    ones = [Gf.Vec3h(1)] * 38
    if scales.HasDefaultValue():     # none at all: the edit adds unit scales, without
        assert list(scales.default) == ones   # which UsdSkel ignores the animation
    else:                            # one sample: baked at every frame like all that moves
        assert layer.ListTimeSamplesForPath(scales.path) == [float(t) for t in range(1, 241)]
    stage = Usd.Stage.Open(str(out))
    assert list(stage.GetPrimAtPath(ANIM).GetAttribute("scales").Get(5)) == ones


def test_a_mirror_map_that_is_not_one_says_so_in_full(sample_take, tmp_path):
    unknown = _pairs(tmp_path, {"lfemur": "rfemr"})
    with pytest.raises(ParseError) as e:
        edit(sample_take, tmp_path / "e.usda", mirror=True, mirror_map=unknown)
    assert str(e.value) == (f"{unknown}:3: joint 'rfemr' is not a joint of the take's "
                            f"skeleton (did you mean 'rfemur' or 'lfemur'?)")
    key = _pairs(tmp_path, {"lfemr": "rfemur"})
    with pytest.raises(ParseError) as e:
        edit(sample_take, tmp_path / "e.usda", mirror=True, mirror_map=key)
    assert str(e.value) == (f"{key}:3: joint 'lfemr' is not a joint of the take's skeleton "
                            f"(did you mean 'lfemur' or 'rfemur'?)")
    notmap = tmp_path / "list.json"
    notmap.write_text("[]\n")
    with pytest.raises(ParseError) as e:
        edit(sample_take, tmp_path / "e.usda", mirror=True, mirror_map=notmap)
    assert str(e.value) == (f'{notmap}:1: a mirror map is a JSON object whose "pairs" object '
                            f'maps joint names to joint names')
    again = _pairs(tmp_path, {"lfemur": "rfemur", "ltibia": "rfemur"})
    with pytest.raises(ParseError) as e:
        edit(sample_take, tmp_path / "e.usda", mirror=True, mirror_map=again)
    assert (e.value.line, e.value.token) == (4, "ltibia")


def _full_pairs(tmp_path, sample_take):
    names = _joint_names(sample_take)
    return _pairs(tmp_path, {n: "r" + n[1:] for n in names
                             if n.startswith("l") and "r" + n[1:] in names})


def test_a_mirror_map_gives_the_sides_contacts_need_and_refresh_finds_it(sample_take,
                                                                        tmp_path):
    pairs = _full_pairs(tmp_path, sample_take)
    out = tmp_path / "e.usda"
    result = edit(sample_take, out, mirror=True, mirror_map=pairs, contacts=True)
    assert result.contacts["left"] and result.contacts["right"]
    again = refresh(out)
    assert again.mirror == result.mirror and again.contacts == result.contacts


def test_a_take_whose_right_joints_come_first_mirrors_and_finds_both_feet(sample_take,
                                                                          tmp_path):
    names = _joint_names(sample_take)
    swap = {n: ("r" if n[0] == "l" else "l") + n[1:] for n in names
            if n[0] in "lr" and ("r" if n[0] == "l" else "l") + n[1:] in names}
    swapped = _copy(sample_take, tmp_path, "swapped.usda", _renamed(swap))
    result = edit(swapped, tmp_path / "e.usda", mirror=True, contacts=True)
    assert result.mirror == {"axis": "x", "pairs": 15, "given_axis": "auto"}
    record = Sdf.Layer.FindOrOpen(str(tmp_path / "e.usda")).customLayerData["mocap2usd"]
    assert list(record["edit"]["contacts"]["feet"]) == ["lfoot", "rfoot"]


def _with_extent(below, above):
    """Every frame's extent on the SkelRoot set to the joints' bounds reaching ``below``
    under them and ``above`` over them (per axis; negative: inside)."""
    def change(stage):
        times = list(range(1, 241))
        pos = joint_world(stage, times)[:, :, 3, :3]
        attr = UsdGeom.Boundable(stage.GetPrimAtPath(ROOT_PRIM)).GetExtentAttr()
        for t, p in zip(times, pos):
            attr.Set(Vt.Vec3fArray([Gf.Vec3f(*(p.min(axis=0) - below)),
                                    Gf.Vec3f(*(p.max(axis=0) + above))]), t)
    return change


@pytest.mark.parametrize("below,above,pad", [
    ((1, 30, 2), (4, 5, 6), 30), ((1, 2, 3), (4, 25, 6), 25), ((-1, -2, -3), (-4, -5, -6), 0),
], ids=["below", "above", "inside"])
def test_the_pad_is_the_farthest_the_extent_reaches_past_the_joints(sample_take, tmp_path,
                                                                   below, above, pad):
    source = _copy(sample_take, tmp_path, change=_with_extent(np.array(below),
                                                              np.array(above)))
    out = tmp_path / "e.usda"
    edit(source, out, mirror=True)
    stage = Usd.Stage.Open(str(out))
    times = [1, 100, 240]
    now = joint_world(stage, times)[:, :, 3, :3]
    got = np.array([UsdGeom.Boundable(stage.GetPrimAtPath(ROOT_PRIM)).GetExtentAttr().Get(t)
                    for t in times])
    want = np.stack([now.min(axis=1) - pad, now.max(axis=1) + pad], axis=1)
    assert np.abs(got - want).max() < 2e-3


def test_a_record_missing_optional_fields_remakes_the_documented_defaults(tmp_path):
    from mocap2usd.commands.edit import _recorded_call
    assert _recorded_call({}, tmp_path) == {}
    assert _recorded_call({"steps": ["loop"], "loop": {"start": 3.0, "end": 9.0}},
                          tmp_path) == {"loop": (3.0, 9.0), "cycles": 1}
    assert _recorded_call({"steps": ["mirror"], "mirror": {}}, tmp_path) == \
        {"mirror": True, "mirror_axis": "auto"}
    assert _recorded_call({"steps": ["in_place"], "in_place": {"mode": "xz+yaw"}},
                          tmp_path) == {"in_place": "xz+yaw", "root_motion": False,
                                        "yaw_smooth": 0.5}


def test_a_joint_paired_with_a_second_root_is_refused_naming_no_parent(sample_take,
                                                                     tmp_path):
    """UsdSkel allows several root joints: lowerback's subtree made a root of its own."""
    def two_roots(stage):
        paths = [str(j) for j in stage.GetPrimAtPath(SKEL).GetAttribute("joints").Get()]
        moved = [p[len("root/"):] if p.startswith("root/lowerback") else p for p in paths]
        _joints(moved)(stage)
    source = _copy(sample_take, tmp_path, "two.usda", two_roots)
    pairs = _pairs(tmp_path, {"lhipjoint": "lowerback"})
    assert _refused(ConversionError, source, tmp_path, mirror=True, mirror_map=pairs,
                    mirror_axis="x") == (
        "cannot mirror: 'lhipjoint' pairs with 'lowerback', but their parents 'root' and "
        "'(none)' are not a pair")


def test_contacts_alone_write_only_the_contact_series(tmp_path, capsys):
    from pxr import Sdf
    from mocap2usd.cli import main
    from conftest import SAMPLE_AMC, SAMPLE_ASF
    from mocap2usd import convert
    take = tmp_path / "walk.usdc"
    convert(SAMPLE_ASF, SAMPLE_AMC, take)
    out = tmp_path / "contacts.usda"
    capsys.readouterr()
    assert main(["edit", str(take), "-o", str(out), "--contacts"]) == 0
    assert "; the contact series only (the motion is the source's, unchanged)" in \
        capsys.readouterr().out
    layer = Sdf.Layer.FindOrOpen(str(out))
    sampled = []
    layer.Traverse(Sdf.Path.absoluteRootPath, lambda p: sampled.append(str(p))
                   if p.IsPropertyPath() and layer.GetNumTimeSamplesForPath(p) else None)
    assert sorted(s.rsplit(".", 1)[1] for s in sampled) == ["mocap2usd:contact:left",
                                                            "mocap2usd:contact:right"]
    assert main(["validate", str(out)]) == 0
