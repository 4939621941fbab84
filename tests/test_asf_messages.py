"""The ASF reader's every message in full, and every field it reads.

The tiny skeleton (``variants.TINY_ASF``), line by line: 1 :version, 2 :name, 3 :units,
4 angle, 5 length, 6 mass, 7 :root, 8 axis, 9 order, 10 position, 11 orientation,
12 :bonedata, 13-22 spine (14 id, 15 name, 16 direction 0 2 0, 17 length 3, 18 axis,
19 dof rz rx, 20-21 limits), 23-29 marker (25 name, 26 direction, 27 length 0),
30-37 head (32 name, 33 direction, 34 length, 35 axis 10 20 30 ZYX, 36 dof rx ry rz),
38 :hierarchy, 39 begin, 40 spine head, 41 root spine marker, 42 end.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

from mocap2usd import ParseError
from mocap2usd.read.asf import parse_asf

from variants import TINY_ASF


def _parse(text):
    return parse_asf(text.encode(), "t.asf")


def _edit(*pairs):
    text = TINY_ASF
    for old, new in pairs:
        assert old in text, old
        text = text.replace(old, new, 1)
    return text


def _expect(text, line, message, token=None):
    with pytest.raises(ParseError) as e:
        _parse(text)
    where = "t.asf" if line is None else f"t.asf:{line}"
    assert (str(e.value), e.value.line, e.value.token) == (f"{where}: {message}", line, token)


# --- what a good file gives ------------------------------------------------------------------

def test_every_field_of_the_tiny_skeleton():
    data = TINY_ASF.encode()
    skel = parse_asf(data, "t.asf")
    assert (skel.path, skel.name, skel.version, skel.radians) == ("t.asf", "tiny", "1.10", False)
    assert skel.header == {"version": "1.10", "name": "tiny"}
    assert skel.units == {"angle": "deg", "length": "1.0", "mass": "1.0"}
    assert skel.sha256 == hashlib.sha256(data).hexdigest()
    assert skel.warnings == ["t.asf:16: warning: bone 'spine' direction has length 2, not 1; "
                             "directions are normalised (said once per file)"]
    assert skel.root_position.dtype == np.float64 and skel.root_position.tolist() == [0, 0, 0]
    root, spine, head, marker = skel.bones
    assert (root.name, root.parent, root.dofs, root.length, root.axis_order, root.line) == (
        "root", -1, ("tx", "ty", "tz", "rz", "ry", "rx"), 0.0, "XYZ", 7)
    assert root.limits == [(-math.inf, math.inf)] * 6
    assert root.direction.tolist() == [0, 0, 0]
    assert [(b.name, b.parent, b.id, b.line, b.length) for b in skel.bones[1:]] == [
        ("spine", 0, 1, 13, 3.0), ("head", 1, 3, 30, 1.0), ("marker", 0, 2, 23, 0.0)]
    assert spine.direction.tolist() == [0, 1, 0] and marker.direction.tolist() == [1, 0, 0]
    assert spine.limits == [(-math.inf, math.inf), (-math.pi / 2, math.pi / 2)]
    assert (head.dofs, head.axis_order, marker.dofs, marker.limits) == (
        ("rx", "ry", "rz"), "ZYX", (), [])
    np.testing.assert_allclose(head.axis, np.radians([10, 20, 30]))
    assert (spine.bodymass, spine.cofmass) == (None, None)


def test_root_keys_documentation_masses_ids_and_axis_letters_in_any_case():
    text = _edit((":root\n", ":documentation made by hand\n  second line\n:root\n"),
                 ("axis XYZ", "AXIS zyx"), ("position 0 0 0", "position 1 2 3"),
                 ("orientation 0 0 0", "orientation 90 0 0"), ("id 1", "id 1\n    bodymass 2.5"
                                                                      "\n    cofmass 1"),
                 ("id 2", "id x"), ("id 3", "id"), ("axis 10 20 30 ZYX", "axis 10 20 30 zyx"))
    skel = _parse(text)
    assert skel.documentation == "made by hand\nsecond line"
    root = skel.bones[0]
    assert root.axis_order == "ZYX" and skel.root_position.tolist() == [1, 2, 3]
    np.testing.assert_allclose(root.axis, [math.pi / 2, 0, 0])
    spine, head, marker = skel.bones[1:]
    assert (spine.bodymass, spine.cofmass, spine.id, marker.id, head.id) == (
        2.5, 1.0, 1, None, None)
    assert head.axis_order == "ZYX"


def test_radians_keep_axes_and_limits_and_only_rotation_limits_are_converted():
    text = _edit(("angle deg", "angle RADIANS"), ("dof rz rx", "dof rz l"),
                 ("(-90 90)", "(-2, 5)"), ("axis 10 20 30", "axis 0.5 0 0"))
    skel = _parse(text)
    assert skel.radians is True
    assert skel.bones[1].limits == [(-math.inf, math.inf), (-2.0, 5.0)]
    np.testing.assert_array_equal(skel.bones[2].axis, [0.5, 0, 0])
    degrees = _parse(_edit(("dof rz rx", "dof rz l"), ("(-90 90)", "(-2 5)")))
    assert degrees.bones[1].limits == [(-math.inf, math.inf), (-2.0, 5.0)]


@pytest.mark.parametrize("word,radians", [("deg", False), ("degree", False),
                                          ("Degrees", False), ("rad", True),
                                          ("radian", True), ("RADIANS", True)])
def test_angle_words(word, radians):
    assert _parse(_edit(("angle deg", f"angle {word}"))).radians is radians
    assert _parse(_edit(("  angle deg\n", ""))).radians is False


def test_limits_on_one_line_and_a_count_that_does_not_match_is_a_warning():
    skel = _parse(_edit(("limits (-inf inf)\n      (-90 90)", "limits (-inf inf) (-90, 90)")))
    assert skel.bones[1].limits == [(-math.inf, math.inf), (-math.pi / 2, math.pi / 2)]
    few = _parse(_edit(("limits (-inf inf)\n      (-90 90)", "limits (-45 45)")))
    assert few.warnings[0] == "t.asf:20: warning: bone 'spine' gives 1 limit ranges for 2 dofs"
    assert few.bones[1].limits == [(-math.pi / 4, math.pi / 4)]
    many = _parse(_edit(("(-90 90)", "(-90 90)\n      (1 2)")))
    assert many.bones[1].limits[2] == (1.0, 2.0)
    assert "t.asf:20: warning: bone 'spine' gives 3 limit ranges for 2 dofs" in many.warnings


def test_a_limits_line_after_another_key_is_not_a_limits_continuation():
    text = _edit(("limits (-inf inf)\n      (-90 90)", "limits (-inf inf) (-90 90)\n"
                                                        "    bodymass 3"))
    assert _parse(text).bones[1].bodymass == 3.0
    skel = _parse(_edit(("limits (-inf inf)\n      (-90 90)", "limits (-inf inf)\n"
                                                            "    bodymass 3\n    (-90 90)")))
    assert "t.asf:22: warning: unknown bone key '(-90' ignored" in skel.warnings
    assert skel.bones[1].limits == [(-math.inf, math.inf)]


def test_unknown_sections_root_keys_and_bone_keys_are_warnings():
    text = _edit((":root\n", ":extras\n  anything at all\n:root\n"),
                 ("position 0 0 0", "position 0 0 0\n  colour red"),
                 ("length 3", "length 3\n    colour blue"))
    assert _parse(text).warnings[:3] == ["t.asf:7: warning: unknown section :extras ignored",
                                         "t.asf:13: warning: unknown root key 'colour' ignored",
                                         "t.asf:21: warning: unknown bone key 'colour' ignored"]


def test_only_the_first_non_unit_direction_is_reported_and_huge_ones_normalise():
    skel = _parse(_edit(("direction 0 1 0", "direction 0 1e308 1e308")))
    assert skel.warnings == ["t.asf:16: warning: bone 'spine' direction has length 2, not 1; "
                             "directions are normalised (said once per file)"]
    np.testing.assert_allclose(skel.bones[2].direction, [0, 2 ** -0.5, 2 ** -0.5])
    alone = _parse(_edit(("direction 0 2 0", "direction 0 1 0"),
                         ("head\n    direction 0 1 0", "head\n    direction 0 1e308 1e308")))
    assert alone.warnings == ["t.asf:33: warning: bone 'head' direction has length "
                              "1.41421e+308, not 1; directions are normalised (said once per "
                              "file)"]
    near = _parse(_edit(("direction 0 2 0", "direction 0 1.0009 0")))
    assert near.warnings == []


def test_a_zero_direction_is_allowed_for_a_bone_of_zero_length_only():
    assert _parse(_edit(("direction 1 0 0", "direction 0 0 0"))).bones[3].direction.tolist() \
        == [0, 0, 0]
    _expect(_edit(("direction 0 2 0", "direction 0 0 0")), 13,
            "bone 'spine' has length 3 but a zero direction")


def test_children_follow_their_parent_in_hierarchy_order():
    skel = _parse(_edit(("spine head\n    root spine marker", "root marker spine\n"
                                                             "    spine head")))
    assert skel.names == ["root", "marker", "spine", "head"]
    assert skel.parents.tolist() == [-1, 0, 0, 2]


# --- errors ----------------------------------------------------------------------------------

@pytest.mark.parametrize("pairs,line,message,token", [
    ((("direction 0 2 0", "direction 0 x 0"),), 16, "direction: 'x' is not a number", "x"),
    ((("direction 0 2 0", "direction 0 nan 0"),), 16, "direction: 'nan' is not a finite number",
     "nan"),
    ((("length 3", "length inf"),), 17, "length: 'inf' is not a finite number", "inf"),
    ((("length 3", "length ٣"),), 17, "length: '٣' is not a number", "٣"),
    ((("direction 0 2 0", "direction 0 2"),), 16, "direction needs 3 numbers, got '0 2'", None),
    ((("direction 0 2 0", "direction 0 2 0 5"),), 16,
     "direction needs 3 numbers, got '0 2 0 5'", "5"),
    ((("direction 0 2 0", "direction"),), 16, "direction needs 3 numbers, got 'nothing'", None),
    ((("length 3", "length -3"),), 17, "negative bone length -3", "-3"),
    ((("axis 0 0 0 XYZ\n    dof rz", "axis 0 0 0 XYY\n    dof rz"),), 18,
     "axis: 'XYY' is not an axis order like XYZ", "XYY"),
    ((("axis 0 0 0 XYZ\n    dof rz", "axis 0 0\n    dof rz"),), 18,
     "axis needs three angles and an optional order like XYZ", None),
    ((("axis XYZ", "axis XY"),), 8, "root axis: 'XY' is not an axis order like XYZ", "XY"),
    ((("axis XYZ", "axis X Y Z"),), 8, "root axis needs one axis order like XYZ", None),
    ((("dof rz rx", "dof rz rq"),), 19,
     "unknown degree of freedom 'rq' (expected one of tx ty tz rx ry rz l)", "rq"),
    ((("dof rz rx", "dof rz RZ"),), 19, "dof line names a dof twice", "rz RZ"),
    ((("order TX TY TZ RZ RY RX", "order TX TY TZ RZ RY L"),), 9,
     "unknown degree of freedom 'L' (expected one of tx ty tz rx ry rz)", "L"),
    ((("order TX TY TZ RZ RY RX", "order TX TY TZ RZ RY TX"),), 9,
     "root order names a dof twice", "TX TY TZ RZ RY TX"),
    ((("position 0 0 0", "position 0 0"),), 10, "root position needs 3 numbers, got '0 0'",
     None),
    ((("orientation 0 0 0", "orientation 0 0 q"),), 11, "root orientation: 'q' is not a number",
     "q"),
    ((("(-90 90)", "(-90 x)"),), 21, "limits: 'x' is not a number", "x"),
    ((("(-90 90)", "(nan 90)"),), 21, "limits: 'nan' is not a finite number", "nan"),
    ((("(-90 90)", "(-90 90) junk"),), 21, "cannot read limits '(-90 90) junk'", "junk"),
    ((("id 1", "id 1\n    bodymass heavy"),), 15, "bodymass: 'heavy' is not a number",
     "heavy"),
    ((("id 1", "id 1\n    cofmass"),), 15, "cofmass needs 1 number, got 'nothing'", None),
    ((("mass 1.0", "mass"),), 6, "units entry 'mass' needs a key and a value", "mass"),
    ((("name spine", "name spine two"),), 15, "bone name must be one token", None),
])
def test_a_bad_value_is_named_with_its_line_and_token(pairs, line, message, token):
    _expect(_edit(*pairs), line, message, token)


@pytest.mark.parametrize("pairs,line,message,token", [
    (((":version 1.10", "junk 1\n:version 1.10"),), 1, "'junk' outside any section", "junk"),
    (((":hierarchy", ":units\n  time 1\n:hierarchy"),), 38, "section :units appears twice",
     ":units"),
    (((":hierarchy", ":ROOT\n:hierarchy"),), 38, "section :ROOT appears twice", ":ROOT"),
    ((("  end\n  begin\n    id 2", "  begin\n    id 2"),), 22,
     "'begin' inside the bone opened at line 13", "begin"),
    ((("    axis 10 20 30 ZYX\n    dof rx ry rz\n  end", "    axis 10 20 30 ZYX\n"
                                                         "    dof rx ry rz"),), 30,
     "bone block opened here has no 'end' before :hierarchy", None),
    ((("  begin\n    id 1", "  id 1"),), 13, "expected 'begin' to open a bone, got 'id'", "id"),
    ((("length 3", "length 3\n    length 4"),), 18,
     "bone 'spine' gives 'length' twice (lines 17 and 18); which one is meant?", "length"),
    ((("id 1", "id 1\n    ID 2"),), 15,
     "bone opened at line 13 gives 'ID' twice (lines 14 and 15); which one is meant?", "ID"),
    ((("    name spine\n", ""),), 13, "bone block has no 'name'", None),
    ((("    direction 0 2 0\n", ""),), 13, "bone 'spine' has no 'direction'", None),
    ((("    length 3\n", ""),), 13, "bone 'spine' has no 'length'", None),
    ((("name marker", "name head"),), 32,
     "duplicate bone name 'head' (already defined at line 25)", "head"),
    ((("name marker", "name root"), ("root spine marker", "root spine")), 25,
     "duplicate bone name 'root' (already defined at the :root section)", "root"),
    ((("spine head", "spine neck"),), 40,
     "hierarchy names bone 'neck', which :bonedata never defines", "neck"),
    ((("spine head", "neck head"),), 40,
     "hierarchy names bone 'neck', which :bonedata never defines", "neck"),
    ((("spine head", "head root"),), 40, "hierarchy gives the root a parent ('head')", "root"),
    ((("spine head", "head head"),), 40, "hierarchy makes 'head' its own parent (a cycle)",
     "head"),
    ((("root spine marker", "root spine marker head"),), 41,
     "bone 'head' has two parents: 'spine' (line 40) and 'root'", "head"),
    ((("spine head\n    root spine marker", "spine head\n    head spine\n    root marker"),),
     40, "hierarchy has a cycle through 'head'", "head"),
    ((("root spine marker", "root spine"),), 25,
     "bone 'marker' is not reachable from root in :hierarchy", "marker"),
    # a bad units value names the line that gives it
    ((("length 1.0", "length abc"),), 5,
     "':units length abc' is neither a positive number nor a unit word (m, cm, mm, in)", "abc"),
    ((("length 1.0", "length 0"),), 5,
     "':units length 0' is neither a positive number nor a unit word (m, cm, mm, in)", "0"),
    ((("length 1.0", "length -2"),), 5, "':units length -2' must be positive", "-2"),
    ((("length 1.0", "length 1e-320"),), 5, "':units length 1e-320' must be positive",
     "1e-320"),
    ((("angle deg", "angle grad"),), 4, "':units angle grad' is neither deg nor rad", "grad"),
])
def test_a_broken_structure_is_named_with_its_line(pairs, line, message, token):
    _expect(_edit(*pairs), line, message, token)


def test_a_file_that_ends_inside_a_bone_or_has_no_bones_says_so():
    cut = TINY_ASF[:TINY_ASF.index("    dof rx ry rz")]
    _expect(cut, 30, "bone block has no 'end' (file truncated?)")
    _expect(":version 1.10\n:name x\n", None, "no :bonedata found; is this an ASF file?")


# --- defaults, one-line sections and odd but legal structure -------------------------------

MINIMAL = """\
:root
:bonedata
  begin
    name a
    direction 0 0.5 0
    length 2
  end
:hierarchy
  begin
    root a
  end
"""


def test_what_a_file_leaves_out_takes_the_defaults():
    skel = _parse(MINIMAL)
    root, a = skel.bones
    assert (root.dofs, root.axis_order, root.line, root.axis.tolist()) == (
        ("tx", "ty", "tz", "rx", "ry", "rz"), "XYZ", 1, [0, 0, 0])
    assert skel.root_position.tolist() == [0, 0, 0]
    assert (skel.name, skel.version, skel.units, skel.documentation) == ("", "", {}, "")
    assert (a.axis.tolist(), a.axis_order, a.dofs, a.limits, a.id) == ([0, 0, 0], "XYZ", (),
                                                                      [], None)
    assert skel.warnings == ["t.asf:5: warning: bone 'a' direction has length 0.5, not 1; "
                             "directions are normalised (said once per file)"]
    assert skel.radians is False and skel.meters_per_unit == pytest.approx(0.0254)
    nothing = _parse(MINIMAL.replace(":root\n", ""))
    assert nothing.bones[0].line is None


def test_bytes_without_a_path_are_named_asf(tmp_path):
    from mocap2usd.read.asf import read_asf
    with pytest.raises(ParseError) as e:
        parse_asf(b":version 1\n")
    assert str(e.value) == "<asf>: no :bonedata found; is this an ASF file?"
    p = tmp_path / "m.asf"
    p.write_text(MINIMAL)
    assert read_asf(p).path == str(p)


def test_sections_and_their_keys_may_share_a_line():
    text = _edit((":units\n  angle deg\n  length 1.0\n  mass 1.0",
                  ":units angle rad length 0.45 mass 2"), (":name tiny", ":name my tiny one"))
    skel = _parse(text)
    assert skel.units == {"angle": "rad", "length": "0.45", "mass": "2"}
    assert skel.radians is True and skel.name == "my tiny one"


def test_a_bone_called_end_can_have_children():
    text = (MINIMAL.replace("name a", "name End").replace("root a", "root End\n    End b")
            .replace("  end\n:hierarchy", "  end\n  begin\n    name b\n    direction 1 0 0\n"
                                          "    length 1\n  end\n:hierarchy"))
    skel = _parse(text)
    assert skel.names == ["root", "End", "b"] and skel.parents.tolist() == [-1, 0, 1]


def test_a_line_with_two_comments_is_cut_at_the_first():
    skel = _parse(MINIMAL.replace("length 2", "length 2 # two # units"))
    assert skel.bones[1].length == 2.0


def test_a_parenthesis_line_right_after_begin_is_not_a_limit():
    skel = _parse(MINIMAL.replace("  begin\n    name a", "  begin\n    (1 2)\n    name a"))
    assert skel.warnings[0] == "t.asf:4: warning: unknown bone key '(1' ignored"
    assert skel.bones[1].limits == []


def test_rotation_limits_of_a_skeleton_in_radians_stay_radians():
    text = _edit(("angle deg", "angle rad"), ("(-90 90)", "(-1 1.5)"))
    assert _parse(text).bones[1].limits == [(-math.inf, math.inf), (-1.0, 1.5)]


def test_a_short_zero_direction_bone_and_a_stray_number_are_refused():
    _expect(MINIMAL.replace("direction 0 0.5 0\n    length 2", "direction 0 0 0\n    length "
                                                                "0.5"), 3,
            "bone 'a' has length 0.5 but a zero direction")
    _expect(MINIMAL.replace("length 2", "length 2\n    bodymass 1 2"), 7,
            "bodymass needs 1 number, got '1 2'", "2")
    _expect(MINIMAL.replace("length 2", "length 2\n    axis 0 q 0"), 7, "axis: 'q' is not a number",
            "q")
    assert _parse(MINIMAL.replace("length 2", "length 2\n    axis 0 0 90")).bones[1].axis_order \
        == "XYZ"


@pytest.mark.parametrize("text,line,message,token", [
    (MINIMAL.replace(":hierarchy\n  begin\n    root a\n  end\n", ""), 4,
     "bone 'a' is not reachable from root in :hierarchy", "a"),
    (MINIMAL + ":bonedata\n", 12, "section :bonedata appears twice", ":bonedata"),
    (MINIMAL + ":hierarchy\n", 12, "section :hierarchy appears twice", ":hierarchy"),
    (MINIMAL.replace(":root", ":units\n  angle deg length"), 2,
     "units entry 'angle deg length' needs a key and a value", "length"),
    (MINIMAL.replace(":root", ":units\n  length inf\n:root"), 2,
     "':units length inf' must be positive", "inf"),
    (MINIMAL.replace(":root", ":units\n  length 1\n  mass 1 length 0.45\n:root"), 3,
     "':units length' is given twice (lines 2 and 3); which one is meant?", "length"),
    (MINIMAL.replace("root a", "a tail\n    a b\n    b a").replace(
        "  end\n:hierarchy", "  end\n  begin\n    name b\n    direction 1 0 0\n    length 1\n"
                             "  end\n  begin\n    name tail\n    direction 1 0 0\n    length 1\n"
                             "  end\n:hierarchy"), 22, "hierarchy has a cycle through 'a'", "a"),
])
def test_structure_errors_found_only_in_small_files(text, line, message, token):
    _expect(text, line, message, token)
