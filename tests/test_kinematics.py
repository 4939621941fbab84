"""FK on odd skeletons, against a plain per-frame implementation of the convention and
against UsdSkel's evaluation of the written take."""

from __future__ import annotations


import numpy as np
import pytest
from pxr import Usd

from mocap2usd import forward_kinematics
from mocap2usd.read.amc import parse_amc
from mocap2usd.read.asf import parse_asf
from mocap2usd.commands.convert import convert

from usdeval import expected_joint_axes, joint_names, joint_world, plain_rotation

ODD_ASF = """\
:units
  angle deg
  length 1
:root
  order RZ RX RY
  axis ZYX
  position 1 2 3
  orientation 10 -20 30
:bonedata
  begin
    name a
    direction 0 1 0
    length 2
    axis 15 25 -35 ZXY
    dof rz rx
  end
  begin
    name b
    direction 1 1 0
    length 1.5
    axis -40 10 5 YZX
    dof ry l
  end
  begin
    name c
    direction 0 0 1
    length 1
    axis 0 90 0 XYZ
    dof tx rx ty ry tz rz
  end
  begin
    name d
    direction 1 0 0
    length 0
    axis 0 0 0 XYZ
  end
:hierarchy
  begin
    b c
    root a d
    a b
  end
"""


def _euler(angles, order):
    m = np.eye(3)
    for a, ax in zip(angles, order.lower()):
        m = plain_rotation(ax, a) @ m
    return m


def plain_fk(bones, root, frame):
    """Per frame, per bone, with 3x3 matrices: the README's convention written out."""
    out = {}
    c_root = _euler(root["orientation"], root["axis"])
    vals = dict(zip(root["order"], frame["root"]))
    m = np.eye(3)
    for d in root["order"]:
        if d.startswith("r"):
            m = plain_rotation(d[1], vals[d]) @ m
    g = c_root @ m @ c_root.T
    # root tx/ty/tz replace the ASF position where the root carries them
    start = np.array([vals.get(t, p) for t, p in zip(("tx", "ty", "tz"), root["position"])],
                     dtype=float)
    out["root"] = (g, start, start, g @ c_root)
    for name, parent, direction, length, axis, order, dofs in bones:
        gp, _, end_p, _ = out[parent]
        c = _euler(axis, order)
        v = dict(zip(dofs, frame.get(name, [])))
        m = np.eye(3)
        for d in dofs:
            if d.startswith("r"):
                m = plain_rotation(d[1], v[d]) @ m
        g = gp @ c @ m @ c.T
        t = np.array([v.get("tx", 0), v.get("ty", 0), v.get("tz", 0)])
        start = end_p + gp @ c @ t
        dvec = np.array(direction, float) / (np.linalg.norm(direction) or 1)
        end = start + (length + v.get("l", 0)) * (g @ dvec)
        out[name] = (g, start, end, g @ c)
    return out


BONES = [("a", "root", (0, 1, 0), 2, (15, 25, -35), "ZXY", ["rz", "rx"]),
         ("b", "a", (1, 1, 0), 1.5, (-40, 10, 5), "YZX", ["ry", "l"]),
         ("c", "b", (0, 0, 1), 1, (0, 90, 0), "XYZ", ["tx", "rx", "ty", "ry", "tz", "rz"]),
         ("d", "root", (1, 0, 0), 0, (0, 0, 0), "XYZ", [])]
ROOT = {"order": ["rz", "rx", "ry"], "axis": "ZYX", "position": (1, 2, 3),
        "orientation": (10, -20, 30)}
FRAMES = [
    {"root": [5, -10, 20], "a": [30, -15], "b": [45, 0.5], "c": [0.1, 20, -0.2, 30, 0.3, -40]},
    {"root": [-50, 80, 10], "a": [-60, 5], "b": [-120, -0.25], "c": [0, 0, 0, 0, 0, 0]},
    {"root": [170, -95, 300], "a": [400, -987], "b": [0, 0], "c": [1, 2, 3, -45, 60, 90]},
]


def _amc(frames=FRAMES, order=("c", "root", "b", "a")):
    """AMC text of ``frames`` ({bone: degrees...} each), bone lines in ``order``."""
    lines = [":FULLY-SPECIFIED", ":DEGREES"]
    for i, f in enumerate(frames, start=1):
        lines.append(str(i))
        for name in order:                             # any order inside a frame
            lines.append(name + " " + " ".join(repr(float(v)) for v in f[name]))
    return "\n".join(lines) + "\n"


def test_fk_matches_a_plain_per_frame_implementation():
    skel = parse_asf(ODD_ASF.encode(), "odd.asf")
    motion = parse_amc(_amc().encode(), skel, "odd.amc")
    pose = forward_kinematics(motion)
    for k, frame in enumerate(FRAMES):
        ref = plain_fk(BONES, ROOT, frame)
        for name, (g, start, end, axes) in ref.items():
            b = skel.index(name)
            np.testing.assert_allclose(pose.starts[k, b], start, atol=1e-12, err_msg=name)
            np.testing.assert_allclose(pose.ends[k, b], end, atol=1e-12, err_msg=name)
            np.testing.assert_allclose(pose.axes[k, b], axes, atol=1e-12, err_msg=name)
            np.testing.assert_allclose(pose.world[k, b], g, atol=1e-12, err_msg=name)


@pytest.mark.parametrize("orient", ["bone", "asf"])
def test_usdskel_evaluates_the_odd_take_like_the_plain_fk(tmp_path, orient):
    asf, amc = tmp_path / "odd.asf", tmp_path / "odd.amc"
    asf.write_text(ODD_ASF)
    amc.write_text(_amc())
    out = tmp_path / "odd.usda"
    convert(asf, amc, out, units="source", meters_per_unit=0.5, joint_orient=orient)
    stage = Usd.Stage.Open(str(out))
    names = joint_names(stage)
    world = joint_world(stage, [1, 2, 3])
    for k, frame in enumerate(FRAMES):
        ref = plain_fk(BONES, ROOT, frame)
        for name, (_g, start, end, axes) in ref.items():
            j = names.index(name)
            np.testing.assert_allclose(world[k, j, 3, :3], start, atol=1e-5, err_msg=name)
            np.testing.assert_allclose(world[k, j, :3, :3].T,
                                       expected_joint_axes(axes, start, end, orient),
                                       atol=1e-5, err_msg=name)
            if name + "_end" in names:
                np.testing.assert_allclose(world[k, names.index(name + "_end"), 3, :3], end,
                                           atol=1e-5, err_msg=name)


def test_root_without_translation_dofs_sits_at_the_asf_position():
    skel = parse_asf(ODD_ASF.encode())
    motion = parse_amc(_amc().encode(), skel)
    np.testing.assert_allclose(forward_kinematics(motion).starts[:, 0], [[1, 2, 3]] * 3)


def test_frames_numbered_from_zero_set_the_time_codes(tmp_path):
    asf, amc = tmp_path / "odd.asf", tmp_path / "odd.amc"
    asf.write_text(ODD_ASF)
    text = _amc().replace("\n1\n", "\n0\n").replace("\n2\n", "\n1\n").replace("\n3\n", "\n2\n")
    amc.write_text(text)
    out = tmp_path / "z.usda"
    result = convert(asf, amc, out, meters_per_unit=0.5, units="source")
    stage = Usd.Stage.Open(str(out))
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0, 2)
    assert result.first_frame == 0


def test_no_dof_bone_lines_with_no_values_are_accepted():
    skel = parse_asf(ODD_ASF.encode())
    text = _amc().replace("a 30.0 -15.0\n", "a 30.0 -15.0\nd\n")
    motion = parse_amc(text.encode(), skel)
    assert len(motion) == 3


@pytest.mark.parametrize("length,words", [("0", "positive"), ("-2", "positive"),
                                          ("nan", "positive"), ("furlong", "positive")])
def test_bad_units_length_is_refused(length, words):
    from mocap2usd import ParseError
    with pytest.raises(ParseError) as e:
        parse_asf(ODD_ASF.replace("length 1\n", f"length {length}\n", 1).encode(), "u.asf")
    assert words in str(e.value)


def _frame_axes(q):
    from mocap2usd.motion.rotations import quat_to_matrix
    return quat_to_matrix(q)          # columns: the joint frame's x, y, z in ASF axes


def test_bone_joint_frames_point_y_along_the_bone_with_x_kept_closest():
    from mocap2usd.motion.kinematics import joint_frames, local_directions
    skel = parse_asf(ODD_ASF.encode())
    frames = joint_frames(skel, "bone")
    dirs = local_directions(skel)
    for b, bone in enumerate(skel.bones):
        m = _frame_axes(frames[b])
        if b == 0 or bone.length == 0:        # root and bone d (length 0): the ASF frame
            np.testing.assert_allclose(frames[b], [0, 0, 0, 1], err_msg=bone.name)
            continue
        np.testing.assert_allclose(m[:, 1], dirs[b], atol=1e-12, err_msg=bone.name)
        # X is the ASF X with its component along the bone removed; bone c runs along its
        # own X (direction z under axis 0 90 0), so there Z is kept instead
        x = np.array([1.0, 0, 0]) - dirs[b][0] * dirs[b]
        if np.linalg.norm(x) > 1e-6:
            np.testing.assert_allclose(m[:, 0], x / np.linalg.norm(x), atol=1e-12)
        else:
            assert bone.name == "c"
            z = np.array([0, 0, 1.0]) - dirs[b][2] * dirs[b]
            np.testing.assert_allclose(m[:, 2], z / np.linalg.norm(z), atol=1e-12)
        np.testing.assert_allclose(np.linalg.det(m), 1.0, atol=1e-12)
    np.testing.assert_allclose(joint_frames(skel, "asf"), [[0, 0, 0, 1]] * len(skel))


def test_a_bone_along_minus_y_turns_half_about_x_and_one_along_x_keeps_z():
    from mocap2usd.motion.kinematics import joint_frames
    down = parse_asf(_with_bone(ODD_ASF, "direction 0 -1 0", "axis 0 0 0 XYZ").encode())
    q = joint_frames(down)[down.index("e")]
    np.testing.assert_allclose(np.abs(q), [1, 0, 0, 0], atol=1e-12)      # Rx(180°)
    along_x = parse_asf(_with_bone(ODD_ASF, "direction 1 0 0", "axis 0 0 0 XYZ").encode())
    m = _frame_axes(joint_frames(along_x)[along_x.index("e")])
    np.testing.assert_allclose(m[:, 1], [1, 0, 0], atol=1e-12)           # Y along the bone
    np.testing.assert_allclose(m[:, 2], [0, 0, 1], atol=1e-12)           # Z kept
    np.testing.assert_allclose(m[:, 0], [0, -1, 0], atol=1e-12)          # right-handed


def _with_bone(text, direction, axis):
    """ODD_ASF with one more bone 'e' (under the root) of the given direction and axis."""
    bone = (f"  begin\n    id 9\n    name e\n    {direction}\n    length 1\n    {axis}\n"
            f"    dof rx\n  end\n")
    text = text.replace(":hierarchy", bone + ":hierarchy", 1)
    return text.replace("  root ", "  root e ", 1)


def test_tip_joints_carry_their_bones_frame(tmp_path):
    from pxr import UsdSkel
    asf, amc = tmp_path / "odd.asf", tmp_path / "odd.amc"
    asf.write_text(ODD_ASF)
    amc.write_text(_amc())
    out = tmp_path / "odd.usda"
    convert(asf, amc, out, units="source", meters_per_unit=0.5)
    stage = Usd.Stage.Open(str(out))
    anim = next(UsdSkel.Animation(p) for p in stage.Traverse() if p.IsA(UsdSkel.Animation))
    joints = [str(j) for j in anim.GetJointsAttr().Get()]
    rot = np.array(anim.GetRotationsAttr().Get(2))
    tips = [i for i, j in enumerate(joints) if j.endswith("_end")]
    assert tips
    np.testing.assert_allclose(np.abs(rot[tips]), [[0, 0, 0, 1]] * len(tips), atol=1e-7)


def test_joint_names_that_clash_as_identifiers_are_numbered_under_their_parent_only():
    from mocap2usd.motion.joints import joint_layout
    from mocap2usd.read.model import Bone, Skeleton
    up = np.array([0.0, 1.0, 0.0])
    bones = [Bone("root", -1),
             Bone("a-b", 0, ("rx",), up, 1.0), Bone("a_b", 0, ("rx",), up, 1.0),
             Bone("a.b", 0, ("rx",), up, 1.0),
             Bone("x-y", 1, ("rx",), up, 1.0), Bone("x_y", 2, ("rx",), up, 1.0)]
    layout = joint_layout(Skeleton(path="t.asf", bones=bones))
    assert [p for p, tip in zip(layout.paths, layout.tip) if not tip] == [
        "root", "root/a_b", "root/a_b_2", "root/a_b_3", "root/a_b/x_y", "root/a_b_2/x_y"]
    assert list(layout.of_bone) == [layout.paths.index(p) for p in (
        "root", "root/a_b", "root/a_b_2", "root/a_b_3", "root/a_b/x_y", "root/a_b_2/x_y")]


def test_joint_layout_lists_every_joint_with_its_path_name_parent_bone_and_tip():
    from mocap2usd.motion.joints import joint_layout
    from mocap2usd.read.model import Bone, Skeleton
    up = np.array([0.0, 1.0, 0.0])
    bones = [Bone("root", -1),
             Bone("1st", 0, ("rx",), up, 2.0),          # leaf with a length: gets a tip
             Bone("a b", 0, ("rx",), up, 1.0),
             Bone("a-b", 0, ("rx",), up, 1.0),
             Bone("flat", 2, ("rx",), up, 0.0),         # leaf of length 0: no tip
             Bone("", 3, (), up, 1.0)]                  # empty name, leaf with a tip
    layout = joint_layout(Skeleton(path="t.asf", bones=bones))
    assert layout.paths == ["root", "root/j_1st", "root/j_1st/j_1st_end", "root/a_b",
                            "root/a_b_2", "root/a_b/flat", "root/a_b_2/j_",
                            "root/a_b_2/j_/_end"]
    assert layout.names == ["root", "1st", "1st_end", "a b", "a-b", "flat", "", "_end"]
    assert layout.parents.tolist() == [-1, 0, 1, 0, 0, 3, 4, 6]
    assert layout.bone.tolist() == [0, 1, 1, 2, 3, 4, 5, 5]
    assert layout.tip.tolist() == [False, False, True, False, False, False, False, True]
    assert layout.of_bone.tolist() == [0, 1, 3, 4, 5, 6]
    assert len(layout) == 8
    assert (layout.parents.dtype, layout.bone.dtype, layout.tip.dtype,
            layout.of_bone.dtype) == (np.int64, np.int64, np.bool_, np.int64)


def test_make_identifier_keeps_valid_names_and_prefixes_a_leading_digit():
    from mocap2usd.motion.joints import make_identifier
    assert make_identifier("lhumerus") == "lhumerus"
    assert make_identifier("L_Hand2") == "L_Hand2"
    assert make_identifier("9x") == "j_9x"
    assert make_identifier("9x", prefix="b") == "b9x"
    assert make_identifier("") == "j_"
    assert make_identifier("é:1") == "__1"
    assert make_identifier("_1") == "_1"


# A second odd skeleton: the root carries tx and tz only (ty from its position), a leaf
# that stretches (l) and so has a tip of varying length, a zero-length bone in the middle
# of a chain, a leaf with some translation dofs, and a joint after a tip.
WIDE_ASF = """\
:units
  angle deg
  length 1
:root
  order TX RZ TZ RX RY
  axis XYZ
  position 1 2 3
  orientation 0 0 0
:bonedata
  begin
    name a
    direction 0 1 0
    length 2
    axis 0 0 0 XYZ
    dof rx rz
  end
  begin
    name b
    direction 1 0 0
    length 0.5
    axis 10 0 0 XYZ
    dof ry l
  end
  begin
    name m
    direction 0 0 1
    length 0
    axis 0 0 0 XYZ
    dof rx
  end
  begin
    name c
    direction 0 -1 0
    length 1
    axis 0 0 30 XYZ
    dof tx rx tz
  end
:hierarchy
  begin
    root a
    a b m
    m c
  end
"""
WIDE_BONES = [("a", "root", (0, 1, 0), 2, (0, 0, 0), "XYZ", ["rx", "rz"]),
              ("b", "a", (1, 0, 0), 0.5, (10, 0, 0), "XYZ", ["ry", "l"]),
              ("m", "a", (0, 0, 1), 0, (0, 0, 0), "XYZ", ["rx"]),
              ("c", "m", (0, -1, 0), 1, (0, 0, 30), "XYZ", ["tx", "rx", "tz"])]
WIDE_ROOT = {"order": ["tx", "rz", "tz", "rx", "ry"], "axis": "XYZ", "position": (1, 2, 3),
             "orientation": (0, 0, 0)}


def _wide_frames(n=60):
    """Frames that turn far enough (rx of a through 700 degrees) to flip quaternion signs."""
    t = np.linspace(0, 1, n)

    def wrap(deg):          # as capture files give angles: in [-180, 180), jumping at the wrap
        return (deg + 180.0) % 360.0 - 180.0
    return [{"root": [5 * s, 40 * s, -2 * s, 100 * s, -30 * s],
             "a": [wrap(700 * s), 20 * np.sin(6 * s)], "b": [300 * s, 0.25 * np.cos(5 * s)],
             "m": [wrap(-400 * s)], "c": [0.3 * s, wrap(500 * s), -0.2]} for s in t]


def _wide_motion(frames):
    skel = parse_asf(WIDE_ASF.encode(), "wide.asf")
    return parse_amc(_amc(frames, ("c", "m", "b", "a", "root")).encode(), skel, "wide.amc")


def test_fk_of_a_root_with_some_translation_dofs_and_stretching_bones_matches_the_plain_fk():
    frames = _wide_frames(5)
    pose = forward_kinematics(_wide_motion(frames))
    skel = pose.skeleton
    for k, frame in enumerate(frames):
        for name, (g, start, end, axes) in plain_fk(WIDE_BONES, WIDE_ROOT, frame).items():
            b = skel.index(name)
            np.testing.assert_allclose(pose.starts[k, b], start, atol=1e-12, err_msg=name)
            np.testing.assert_allclose(pose.ends[k, b], end, atol=1e-12, err_msg=name)
            np.testing.assert_allclose(pose.world[k, b], g, atol=1e-12, err_msg=name)
    assert pose.starts[0, 0].tolist() == [0.0, 2.0, -0.0]      # ty from the ASF position


def test_pose_local_rotations_compose_into_the_world_frames():
    from mocap2usd.motion.rotations import quat_to_matrix
    pose = forward_kinematics(_wide_motion(_wide_frames(4)))
    parents = pose.skeleton.parents
    local = quat_to_matrix(pose.local)
    for b, p in enumerate(parents):
        want = pose.axes[:, b] if p < 0 else pose.axes[:, p] @ local[:, b]
        np.testing.assert_allclose(want, pose.axes[:, b], atol=1e-12)
    np.testing.assert_allclose(local[:, 0], pose.axes[:, 0], atol=1e-12)


@pytest.mark.parametrize("orient", ["bone", "asf"])
def test_joint_arrays_compose_to_the_plain_fk_in_output_units(orient):
    from mocap2usd.motion.joints import joint_layout
    from mocap2usd.motion.kinematics import compose_transforms, homogeneous, joint_arrays
    frames = _wide_frames()
    motion = _wide_motion(frames)
    layout = joint_layout(motion.skeleton)
    assert layout.paths[3:5] == ["root/a/b/b_end", "root/a/m"]     # a joint after a tip
    ja = joint_arrays(motion, layout, scale=2.5, orient=orient)
    assert (ja.rotations.dtype, ja.translations.dtype, ja.bounds.dtype) == (
        np.float32, np.float32, np.float64)
    world = compose_transforms(homogeneous(ja.rotations.astype(np.float64),
                                           ja.translations.astype(np.float64)), layout.parents)
    for k, frame in enumerate(frames):
        ref = plain_fk(WIDE_BONES, WIDE_ROOT, frame)
        pts = []
        for j, name in enumerate(layout.names):
            bone = motion.skeleton.bones[int(layout.bone[j])].name
            _g, start, end, _axes = ref[bone]
            want = end if layout.tip[j] else start
            np.testing.assert_allclose(world[k, j, :3, 3], 2.5 * want, atol=2e-4, err_msg=name)
            pts += [start, end]
        np.testing.assert_allclose(ja.bounds[k], 2.5 * np.array([np.min(pts, axis=0),
                                                                 np.max(pts, axis=0)]),
                                   atol=1e-12)
    # the zero pose: rest transforms compose into the bind pose, at the ASF position
    zero = plain_fk(WIDE_BONES, {**WIDE_ROOT, "order": []},
                    {"root": [], "a": [0, 0], "b": [0, 0], "m": [0], "c": [0, 0, 0]})
    for j in range(len(layout)):
        bone = motion.skeleton.bones[int(layout.bone[j])].name
        want = zero[bone][2] if layout.tip[j] else zero[bone][1]
        np.testing.assert_allclose(ja.bind[j, :3, 3], 2.5 * want, atol=1e-12)
    np.testing.assert_allclose(compose_transforms(ja.rest, layout.parents), ja.bind, atol=0)


def test_joint_arrays_default_to_asf_units_and_are_the_same_in_any_chunk_size():
    from mocap2usd.motion.joints import joint_layout
    from mocap2usd.motion.kinematics import joint_arrays
    motion = _wide_motion(_wide_frames())
    layout = joint_layout(motion.skeleton)
    whole = joint_arrays(motion, layout)
    scaled = joint_arrays(motion, layout, scale=4.0)
    np.testing.assert_allclose(scaled.translations, 4 * whole.translations, rtol=1e-6)
    np.testing.assert_allclose(scaled.rest[:, :3, 3], 4 * whole.rest[:, :3, 3], rtol=1e-12)
    assert whole.translations[0, 0].tolist() == [0.0, 2.0, 0.0]
    q = whole.rotations.astype(np.float64)
    assert (np.einsum("fjc,fjc->fj", q[1:], q[:-1]) >= 0).all()     # sign-continuous
    # a's angle wraps at 180 degrees: its quaternion's sign would flip there, also across
    # the chunks FK runs in, unless continuity is carried from one chunk to the next
    for chunk in (1, 7, 59):
        part = joint_arrays(motion, layout, chunk=chunk)
        for k in ("rotations", "translations", "bounds", "rest", "bind"):
            np.testing.assert_array_equal(getattr(part, k), getattr(whole, k), err_msg=k)


def test_homogeneous_builds_column_vector_transforms_over_any_batch():
    from mocap2usd.motion.kinematics import homogeneous
    from mocap2usd.motion.rotations import quat_to_matrix
    rng = np.random.default_rng(3)
    q = rng.normal(size=(2, 3, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    t = rng.normal(size=(2, 3, 3))
    m = homogeneous(q, t)
    assert m.shape == (2, 3, 4, 4)
    np.testing.assert_array_equal(m[..., :3, :3], quat_to_matrix(q))
    np.testing.assert_array_equal(m[..., :3, 3], t)
    np.testing.assert_array_equal(m[..., 3, :], np.broadcast_to([0, 0, 0, 1.0], (2, 3, 4)))


def test_axis_matrices_are_read_only_memoised_and_follow_an_edited_axis():
    from mocap2usd.motion.kinematics import axis_matrices
    from mocap2usd.motion.rotations import euler_matrix
    skel = parse_asf(ODD_ASF.encode(), "odd.asf")
    first = axis_matrices(skel)
    assert not first.flags.writeable
    assert axis_matrices(skel) is first
    skel.bones[1].axis = np.radians([1.0, 2.0, 3.0])
    again = axis_matrices(skel)
    np.testing.assert_array_equal(again[1], euler_matrix(skel.bones[1].axis,
                                                         skel.bones[1].axis_order))
    skel.bones[2].axis_order = "XYZ"
    np.testing.assert_array_equal(axis_matrices(skel)[2], euler_matrix(skel.bones[2].axis,
                                                                       "XYZ"))


def test_joint_frames_refuse_an_unknown_orientation_by_name():
    from mocap2usd.motion.kinematics import joint_frames
    with pytest.raises(ValueError) as e:
        joint_frames(parse_asf(ODD_ASF.encode()), "up")
    assert str(e.value) == "orient must be one of bone, asf, not 'up'"


def test_a_zero_length_joint_with_an_aim_points_along_it_and_later_bones_still_turn():
    from mocap2usd.motion.kinematics import joint_frames
    from mocap2usd.read.model import Bone, Skeleton
    from mocap2usd.motion.rotations import euler_matrix, quat_rotate
    axis = np.radians([0.0, 0.0, 90.0])
    bones = [Bone("root", -1),
             Bone("hub", 0, ("rx",), np.zeros(3), 0.0, axis=axis),
             Bone("none", 1, ("rx",), np.zeros(3), 0.0),
             Bone("zero_aim", 1, ("rx",), np.zeros(3), 0.0),
             Bone("short", 1, ("rx",), np.array([0.0, 0.0, 1.0]), 0.5),
             Bone("lost", 1, ("rx",), np.zeros(3), 1.0),
             Bone("aimed", 1, ("rx",), np.array([0.0, 0.0, 1.0]), 0.5)]
    bones[1].aim = np.array([0.0, 0.0, 0.5])          # world frame, not of unit length
    bones[3].aim = np.zeros(3)
    bones[6].aim = np.array([1.0, 0.0, 0.0])          # a bone with a length points along it
    frames = joint_frames(Skeleton(path="t.asf", bones=bones), "bone")
    c = euler_matrix(axis, "XYZ")
    np.testing.assert_allclose(quat_rotate(frames[1], [0.0, 1.0, 0.0]), c.T @ [0, 0, 1.0],
                               atol=1e-12)
    for b in (4, 6):
        np.testing.assert_allclose(quat_rotate(frames[b], [0.0, 1.0, 0.0]), [0, 0, 1.0],
                                   atol=1e-12)
    assert np.allclose(np.linalg.norm(frames, axis=1), 1.0)
    for b in (0, 2, 3, 5):           # nothing to point along: the ASF frame
        assert frames[b].tolist() == [0.0, 0.0, 0.0, 1.0], b


def test_a_root_with_every_translation_dof_starts_where_the_take_puts_it():
    from variants import TINY_AMC, TINY_ASF
    skel = parse_asf(TINY_ASF.encode(), "tiny.asf")
    pose = forward_kinematics(parse_amc(TINY_AMC.encode(), skel, "tiny.amc"))
    np.testing.assert_array_equal(pose.starts[:, 0], [[1, 2, 3], [1.5, 2, 3]])


def test_a_bone_within_a_hair_of_x_still_gets_an_orthonormal_frame_along_it():
    from mocap2usd.motion.kinematics import joint_frames
    from mocap2usd.read.model import Bone, Skeleton
    from mocap2usd.motion.rotations import quat_rotate
    d = np.array([1.0, 0.0, 2e-7])
    d /= np.linalg.norm(d)
    skel = Skeleton(path="t.asf", bones=[Bone("root", -1), Bone("x", 0, ("rx",), d, 1.0)])
    q = joint_frames(skel, "bone")[1]
    np.testing.assert_allclose(quat_rotate(q, [0.0, 1.0, 0.0]), d, atol=1e-12)
    z = quat_rotate(q, [0.0, 0.0, 1.0])
    assert abs(z @ d) < 1e-12 and z[2] > 0.999          # Z kept as close to the ASF Z


def _random_chain(seed, frames=40, joints=9, unit=True):
    """Random local rotations (F, J, 4) (unit, or off unit as float32 quaternions are),
    translations (F, J, 3) and parents (two roots, branches) for the composition tests."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(frames, joints, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    if not unit:
        q *= 1 + rng.normal(scale=1e-7, size=q.shape[:-1] + (1,))
    t = rng.normal(size=(frames, joints, 3))
    parents = np.array([-1, 0, 1, 1, 3, -1, 5, 0, 7][:joints])
    return q, t, parents


@pytest.mark.parametrize("unit", [True, False])
def test_world_transforms_are_the_composed_homogeneous_transforms(unit):
    """The component-first composition gives compose_transforms(homogeneous(...))'s
    numbers, quaternions off unit included (made matrices as they are, as UsdSkel does),
    and ``to`` applies a transform to every joint."""
    from mocap2usd.motion.kinematics import (compose_transforms, homogeneous,
                                             world_positions, world_transforms)
    q, t, parents = _random_chain(5, unit=unit)
    want = compose_transforms(homogeneous(q, t), parents)
    got = world_transforms(q.astype(np.float32), t.astype(np.float32), parents)
    want32 = compose_transforms(homogeneous(q.astype(np.float32), t.astype(np.float32)),
                                parents)
    np.testing.assert_allclose(got, want32, rtol=0, atol=1e-13)
    np.testing.assert_allclose(world_transforms(q, t, parents), want, rtol=0, atol=1e-13)
    np.testing.assert_allclose(world_positions(q, t, parents), want[..., :3, 3], rtol=0,
                               atol=1e-13)
    to = np.eye(4)
    to[:3, :3] = np.diag([2.0, 0.5, 1.0]) @ homogeneous(q[0, 0], t[0, 0])[:3, :3]
    to[:3, 3] = (1.0, -2.0, 3.0)
    np.testing.assert_allclose(world_transforms(q, t, parents, to), to @ want, rtol=0,
                               atol=1e-12)


def test_affine_inverse_undoes_a_rotation_scale_and_shift():
    from mocap2usd.motion.kinematics import affine_inverse, homogeneous
    q, t, _ = _random_chain(6)
    m = homogeneous(q, t)
    m[..., :3, :3] *= np.array([1.5, 0.25, 3.0])            # scaled along each axis
    np.testing.assert_allclose(affine_inverse(m) @ m, np.broadcast_to(np.eye(4), m.shape),
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(affine_inverse(m), np.linalg.inv(m), rtol=0, atol=1e-12)
