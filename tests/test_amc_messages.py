"""The AMC reader's every message in full, and the fast path's pieces on their own.

The tiny take (``variants.TINY_AMC``) against its skeleton (bones root, spine, head, marker;
widths 6, 2, 3, 0), line by line:

    1 :FULLY-SPECIFIED   2 :DEGREES   3 1   4 root ...   5 spine 15 -5   6 head 1 2 3
    7 2   8 head 4 5 6   9 root ...   10 spine 16 -6
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from mocap2usd import ParseError, UsageError
from mocap2usd.read import amc as amc_mod
from mocap2usd.read.amc import parse_amc
from mocap2usd.read.asf import parse_asf

from variants import TINY_AMC, TINY_ASF


def _skel(asf=TINY_ASF):
    return parse_asf(asf.encode(), "tiny.asf")


def _take(frames, drop=(), extra="", head="", asf=TINY_ASF):
    """An AMC body with the given frame numbers; frame k's values are k-based. ``drop``:
    (frame, bone) pairs left out; ``extra``: text after the last frame."""
    out = [":FULLY-SPECIFIED", ":DEGREES"] + ([head] if head else [])
    for f in frames:
        out.append(str(f))
        for bone, n in (("root", 6), ("spine", 2), ("head", 3)):
            if (f, bone) not in drop:
                out.append(bone + "".join(f" {f * 10 + i}" for i in range(n)))
    return "\n".join(out) + "\n" + extra


def _error(text, skel=None, **kw):
    with pytest.raises(ParseError) as e:
        parse_amc(text.encode() if isinstance(text, str) else text, skel or _skel(),
                  "bad.amc", **kw)
    return e.value


def _expect(err, line, message, token=None):
    where = "bad.amc" if line is None else f"bad.amc:{line}"
    assert (str(err), err.line, err.token) == (f"{where}: {message}", line, token)


# --- arguments and header --------------------------------------------------------------------

def test_unknown_policies_are_usage_errors_naming_the_choices():
    with pytest.raises(UsageError) as e:
        parse_amc(TINY_AMC.encode(), _skel(), missing="x")
    assert str(e.value) == "missing must be one of error, hold, rest, not 'x'"
    with pytest.raises(UsageError) as e:
        parse_amc(TINY_AMC.encode(), _skel(), gaps="y")
    assert str(e.value) == "gaps must be one of error, hold, interpolate, not 'y'"


def test_the_default_policies_refuse_missing_bones_and_gaps():
    dropped = TINY_AMC.replace("spine 15 -5\n", "")
    with pytest.raises(ParseError, match="has no line for bone 'spine'"):
        parse_amc(dropped.encode(), _skel())
    with pytest.raises(ParseError, match="skips to 3"):
        parse_amc(_take([1, 3]).encode(), _skel())


def test_read_amc_passes_its_policies_on(tmp_path):
    p = tmp_path / "t.amc"
    p.write_text(_take([1, 3], drop={(1, "spine")}))
    motion = amc_mod.read_amc(p, _skel(), missing="rest", gaps="hold")
    assert motion.frames.tolist() == [1, 2, 3]
    assert motion.missing == {"spine": 1} and motion.missing_policy == "rest"
    assert motion.path == str(p)


def test_a_bone_line_before_any_frame_number_is_named():
    text = ":FULLY-SPECIFIED\n# made by hand\nroot 1 2 3 4 5 6\n1\n"
    _expect(_error(text), 3, "expected a frame number before any bone line, got 'root'", "root")


@pytest.mark.parametrize("text", [":FULLY-SPECIFIED\n:DEGREES\n", "", "# only a comment"])
def test_a_file_without_frames_says_so(text):
    _expect(_error(text), None, "no frames (no line holding a frame number)")


def test_header_keywords_any_case_comments_and_unknown_ones():
    text = TINY_AMC.replace(":DEGREES", ":degrees # as usual # really\n:SAMPLES 120")
    text = "# exported by a tool\n" + text.replace("\n1\n", "\n1 # first # frame\n")
    motion = parse_amc(text.encode(), _skel(), "bad.amc")
    assert motion.header == ["# exported by a tool", ":FULLY-SPECIFIED",
                             ":degrees # as usual # really", ":SAMPLES 120"]
    assert motion.warnings == ["bad.amc:4: warning: unknown header keyword :SAMPLES ignored"]
    assert motion.radians is False and motion.force_3dof is False
    np.testing.assert_allclose(motion.bone_values("head")[0], np.radians([1, 2, 3]))


def test_a_blank_first_line_and_a_last_line_without_a_line_break_read():
    motion = parse_amc(b"\n1", _skel(), missing="rest")
    assert motion.frames.tolist() == [1] and not motion.values.any()
    assert motion.missing == {"root": 1, "spine": 1, "head": 1}
    # and the blank line counts: the lines below keep their numbers
    _expect(_error("\n1\nroot 1 2 3 4 5 x\n"), 3, "bone 'root': 'x' is not a finite number", "x")


def test_bytes_without_a_path_are_named_amc():
    with pytest.raises(ParseError) as e:
        parse_amc(b"", _skel())
    assert str(e.value) == "<amc>: no frames (no line holding a frame number)"


def test_degrees_and_radians_together_are_refused():
    _expect(_error(TINY_AMC.replace(":DEGREES", ":DEGREES\n:RADIANS")), None,
            "header says both :DEGREES and :RADIANS")


def test_radians_keyword_keeps_values_as_they_are():
    motion = parse_amc(TINY_AMC.replace(":DEGREES", ":RADIANS").encode(), _skel())
    assert motion.radians is True
    np.testing.assert_array_equal(motion.bone_values("head")[0], [1, 2, 3])


def test_an_asf_in_radians_sets_the_default_and_degrees_overrides_it_with_a_warning():
    skel = _skel(TINY_ASF.replace("angle deg", "angle rad"))
    said = parse_amc(TINY_AMC.encode(), skel, "bad.amc")
    assert said.warnings == ["bad.amc: warning: the ASF says 'angle rad' but the AMC says "
                             ":DEGREES; the AMC values are read as degrees"]
    np.testing.assert_allclose(said.bone_values("head")[0], np.radians([1, 2, 3]))
    unsaid = parse_amc(TINY_AMC.replace(":DEGREES\n", "").encode(), skel, "bad.amc")
    assert unsaid.warnings == [] and unsaid.radians is True
    np.testing.assert_array_equal(unsaid.bone_values("head")[0], [1, 2, 3])


def test_the_motion_records_its_reading():
    text = TINY_AMC.replace(":DEGREES", ":FORCE-ALL-JOINTS-BE-3DOF")
    data = ("\ufeff" + text.replace("15 -5", "15 -5 0").replace("16 -6", "16 -6 0")).encode()
    motion = parse_amc(data, _skel(), "t.amc")
    import hashlib
    assert motion.sha256 == hashlib.sha256(data).hexdigest()       # of the bytes as read
    assert (motion.path, motion.force_3dof, motion.missing_policy, motion.frames.dtype) == (
        "t.amc", True, "error", np.int64)
    assert [c for c in motion.channels if c[0] == 1] == [(1, "rz"), (1, "rx"), (1, "ry")]


@pytest.mark.parametrize("ends", [b"\r\n", b"\r"])
def test_windows_and_old_mac_line_ends_keep_values_and_line_numbers(ends):
    data = TINY_AMC.encode().replace(b"\n", ends)
    np.testing.assert_array_equal(parse_amc(data, _skel()).values,
                                  parse_amc(TINY_AMC.encode(), _skel()).values)
    bad = TINY_AMC.replace("head 4 5 6", "head 4 x 6").encode().replace(b"\n", ends)
    _expect(_error(bad), 8, "bone 'head': 'x' is not a finite number", "x")
    mixed = TINY_AMC.encode().replace(b"\n", b"\r\n", 3).replace(b"head 4 5 6", b"head 4 y 6")
    mixed = mixed.replace(b"\n2\n", b"\r2\r")
    _expect(_error(mixed), 8, "bone 'head': 'y' is not a finite number", "y")


def test_a_byte_order_mark_is_skipped():
    motion = parse_amc(b"\xef\xbb\xbf" + TINY_AMC.encode(), _skel())
    assert motion.header == [":FULLY-SPECIFIED", ":DEGREES"]


# --- frame numbers ---------------------------------------------------------------------------

@pytest.mark.parametrize("frame", [2 ** 53, -(2 ** 53), 2 ** 60])
def test_frame_numbers_from_two_to_the_53_are_refused(frame):
    _expect(_error(TINY_AMC.replace("\n2\n", f"\n{frame}\n")), 7,
            f"frame number {frame} is too large (time codes are exact only below 2^53)",
            str(frame))


def test_the_largest_exact_frame_number_reads_up_to_the_frame_check():
    big = 2 ** 53 - 1
    _expect(_error(TINY_AMC.replace("\n2\n", f"\n{big}\n")), 7,
            f"frame number {big} after frame 1: the take skips to {big} (frames must increase "
            f"by one) (use gaps='hold' or gaps='interpolate' to fill)", str(big))


@pytest.mark.parametrize("frames,line,message", [
    ([1, 2, 3, 3], 15, "frame number 3 after frame 3: the take repeats 3 (frames must increase "
                       "by one)"),
    ([5, 6, 4], 11, "frame number 4 after frame 6: the take goes back to 4 (frames must "
                    "increase by one)"),
    ([1, 2, 4], 11, "frame number 4 after frame 2: the take skips to 4 (frames must increase "
                    "by one) (use gaps='hold' or gaps='interpolate' to fill)"),
    ([2, 4], 7, "frame number 4 after frame 2: the take skips to 4 (frames must increase "
                   "by one) (use gaps='hold' or gaps='interpolate' to fill)"),
])
def test_frame_numbers_that_do_not_step_by_one_are_refused_at_their_line(frames, line,
                                                                          message):
    _expect(_error(_take(frames)), line, message, message.split()[2])


@pytest.mark.parametrize("policy", ["hold", "interpolate"])
def test_going_back_is_refused_even_when_gaps_are_filled(policy):
    # a skip earlier in the file is filled; going back cannot be
    _expect(_error(_take([1, 3, 2]), gaps=policy), 11,
            "frame number 2 after frame 3: the take goes back to 2 (frames must increase "
            "by one)", "2")


def test_the_first_problem_in_the_file_is_named_first():
    # a skip above a repeat (or a step back) is what the reader names, not the later one
    _expect(_error(_take([1, 3, 2])), 7,
            "frame number 3 after frame 1: the take skips to 3 (frames must increase by one) "
            "(use gaps='hold' or gaps='interpolate' to fill)", "3")
    _expect(_error(_take([1, 2, 4, 5, 5])), 11,
            "frame number 4 after frame 2: the take skips to 4 (frames must increase by one) "
            "(use gaps='hold' or gaps='interpolate' to fill)", "4")


def test_gaps_held_fill_with_the_frame_before_and_say_how_many():
    motion = parse_amc(_take([1, 2, 4, 5, 8]).encode(), _skel(), "t.amc", gaps="hold")
    assert motion.frames.tolist() == list(range(1, 9)) and motion.frames.dtype == np.int64
    assert motion.warnings == [
        "t.amc:11: warning: frames 3-3 are missing after frame 2 (3 missing frames in 2 "
        "gaps): filled by holding the frame before (gaps='hold')"]
    spine = np.degrees(motion.bone_values("spine")[:, 0])
    np.testing.assert_allclose(spine, [10, 20, 20, 40, 50, 50, 50, 80])


def test_one_gap_interpolated_is_linear_per_value_and_singular_in_words():
    motion = parse_amc(_take([1, 3]).encode(), _skel(), "t.amc", gaps="interpolate")
    assert motion.warnings == [
        "t.amc:7: warning: frames 2-2 are missing after frame 1 (1 missing frame in 1 gap): "
        "filled by interpolating linearly (gaps='interpolate')"]
    np.testing.assert_allclose(motion.bone_values("root")[:, :3], [[10, 11, 12], [20, 21, 22],
                                                                    [30, 31, 32]])


# --- bone names, counts, numbers -------------------------------------------------------------

def test_an_unknown_bone_is_named_with_its_skeleton():
    _expect(_error(TINY_AMC.replace("head 1 2 3", "neck 1 2 3")), 6,
            "unknown bone 'neck' (not in tiny.asf)", "neck")
    _expect(_error(TINY_AMC.replace("head 1 2 3", "head! 1 2 3")), 6,
            "unknown bone 'head!' (not in tiny.asf)", "head!")
    _expect(_error(TINY_AMC.replace("head 1 2 3", "!neck 1 2 3")), 6,
            "unknown bone '!neck' (not in tiny.asf)", "!neck")


def test_a_bone_in_another_case_is_matched_when_only_one_bone_fits():
    motion = parse_amc(TINY_AMC.replace("head 1 2 3", "HEAD 1 2 3").replace(
        "root 1.5", "Root 1.5").encode(), _skel())
    np.testing.assert_allclose(motion.bone_values("head")[0], np.radians([1, 2, 3]))
    np.testing.assert_allclose(motion.bone_values("root")[1, :3], [1.5, 2, 3])


def test_names_that_differ_only_in_case_need_the_exact_name():
    skel = _skel(TINY_ASF.replace("name marker", "name HEAD").replace("root spine marker",
                                                                       "root spine HEAD"))
    motion = parse_amc(TINY_AMC.replace("head 4 5 6", "head 4 5 6\nHEAD").encode(), skel)
    np.testing.assert_allclose(motion.bone_values("head")[1], np.radians([4, 5, 6]))
    _expect(_error(TINY_AMC.replace("head 1 2 3", "Head 1 2 3"), skel), 6,
            "unknown bone 'Head' (not in tiny.asf)", "Head")


@pytest.mark.parametrize("edit,line,message,token", [
    (("spine 15 -5", "spine 15 -5 3"), 5, "bone 'spine' has 3 values, its dofs need 2 (rz rx)",
     "3"),
    (("spine 15 -5", "spine 15"), 5, "bone 'spine' has 1 value, its dofs need 2 (rz rx)", None),
    (("spine 15 -5", "spine 15 -5 7 8"), 5,
     "bone 'spine' has 4 values, its dofs need 2 (rz rx)", "7"),
    (("spine 16 -6", "spine 16"), 10, "bone 'spine' has 1 value, its dofs need 2 (rz rx) (the "
                                      "last frame is truncated)", None),
    (("spine 16 -6", "spine 16 -6 1"), 10, "bone 'spine' has 3 values, its dofs need 2 (rz rx)",
     "1"),
    (("spine 16 -6", "spine 16 -6\nmarker 1"), 11,
     "bone 'marker' has 1 value, its dofs need 0 (no dofs)", "1"),
    (("head 4 5 6", "head 4 5"), 8, "bone 'head' has 2 values, its dofs need 3 (rx ry rz)",
     None),
])
def test_a_wrong_number_of_values_names_the_bone_its_dofs_and_the_extra_token(
        edit, line, message, token):
    _expect(_error(TINY_AMC.replace(*edit)), line, message, token)


@pytest.mark.parametrize("line_text,message,token", [
    ("head 1 nan 3", "bone 'head': 'nan' is not a finite number", "nan"),
    ("head 1 2 -inf", "bone 'head': '-inf' is not a finite number", "-inf"),
    ("head 1e999 2 3", "bone 'head': '1e999' is not a finite number", "1e999"),
    ("head 1 2.5x 3", "bone 'head': '2.5x' is not a finite number", "2.5x"),
    ("head 1 2 3!", "bone 'head': '3!' is not a finite number", "3!"),
    ("head 1 2-3 4", "bone 'head': '2-3' is not a finite number", "2-3"),
    ("neck 1 x 3", "bone 'neck': 'x' is not a finite number", "x"),
    ("head 1 \x01 3", "bone 'head': unexpected control byte 0x01 (not a number, not white "
                      "space)", "\\x01"),
    ("head 1 2 3y # a\x01 # b", "bone 'head': '3y' is not a finite number", "3y"),
])
def test_a_value_that_is_not_a_finite_number_is_named(line_text, message, token):
    _expect(_error(TINY_AMC.replace("head 1 2 3", line_text)), 6, message, token)


def test_a_bad_number_on_the_root_line_names_the_root():
    _expect(_error(TINY_AMC.replace("root 1.5 2 3", "root 1.5 2 3q")), 9,
            "bone 'root': '3q' is not a finite number", "3q")


def test_numbers_the_slow_path_cannot_place_get_a_located_message(monkeypatch):
    # every token numpy refuses is one the slow path names; should they ever disagree, the
    # message still locates the chunk
    monkeypatch.setattr(amc_mod, "_NUMBER", re.compile(rb".*"))
    _expect(_error(TINY_AMC.replace("head 1 2 3", "head 1 2 3x")), 3,
            "could not read the numbers of the frames from here on (unexpected token)")


# --- bones twice or missing ------------------------------------------------------------------

def test_a_bone_twice_in_a_frame_names_both_lines():
    _expect(_error(TINY_AMC.replace("spine 15 -5\n", "spine 15 -5\nhead 0 0 0\nspine 1 1\n")),
            7, "bone 'spine' appears twice in frame 1 (lines 5 and 7)", "spine")


@pytest.mark.parametrize("drop,line,message", [
    ({(1, "spine")}, 3, "frame 1 has no line for bone 'spine'"),
    ({(2, "spine")}, 7, "frame 2 has no line for bone 'spine'"),
    ({(3, "head")}, 11, "the last frame (3) is truncated: it has no line for bone 'head'"),
    ({(2, "spine"), (3, "head")}, 7, "frame 2 has no line for bone 'spine'"),
])
def test_a_missing_bone_line_is_refused_by_default(drop, line, message):
    bone = message.rsplit("'", 2)[1]
    _expect(_error(_take([1, 2, 3], drop=drop)), line,
            message + " (use missing='hold' or missing='rest' to fill)", bone)


def test_hold_fills_from_the_frame_before_and_leading_gaps_from_the_first_present():
    drop = {(1, "spine"), (2, "spine"), (4, "spine"), (2, "head")}
    motion = parse_amc(_take([1, 2, 3, 4, 5], drop=drop).encode(), _skel(), "t.amc",
                       missing="hold")
    np.testing.assert_allclose(np.degrees(motion.bone_values("spine")[:, 0]),
                               [30, 30, 30, 30, 50])
    np.testing.assert_allclose(np.degrees(motion.bone_values("head")[:, 0]),
                               [10, 10, 30, 40, 50])
    assert motion.missing == {"spine": 3, "head": 1}
    assert motion.warnings == ["t.amc: warning: filled 4 missing bone lines with policy 'hold'"]


def test_rest_fills_zeros_even_for_the_last_bone_absent_everywhere():
    drop = {(f, "head") for f in (1, 2)}
    motion = parse_amc(_take([1, 2], drop=drop).encode(), _skel(), "t.amc", missing="rest")
    np.testing.assert_array_equal(motion.bone_values("head"), np.zeros((2, 3)))
    np.testing.assert_allclose(np.degrees(motion.bone_values("spine")[:, 1]), [11, 21])
    assert motion.warnings == ["t.amc: warning: filled 2 missing bone lines with policy 'rest'"]
    one = parse_amc(_take([1, 2], drop={(2, "head")}).encode(), _skel(), "t.amc",
                    missing="rest")
    assert one.warnings == ["t.amc: warning: filled 1 missing bone line with policy 'rest'"]


def test_hold_with_a_bone_absent_from_every_frame_is_refused_in_full():
    _expect(_error(_take([1, 2], drop={(1, "spine"), (2, "spine")}), missing="hold"), None,
            "bone 'spine' has no line in any frame: missing='hold' has nothing to hold (use "
            "missing='rest' to keep it at rest)", "spine")


def test_a_bone_with_one_dof_is_read():
    asf = TINY_ASF.replace("dof rz rx\n    limits (-inf inf)\n      (-90 90)",
                           "dof rz\n    limits (-90 90)")
    motion = parse_amc(TINY_AMC.replace("spine 15 -5", "spine 15").replace(
        "spine 16 -6", "spine 16").encode(), _skel(asf))
    np.testing.assert_allclose(np.degrees(motion.bone_values("spine")[:, 0]), [15, 16])


# --- the fast path's pieces ------------------------------------------------------------------

def test_narrow_makes_int32_exactly_when_every_value_fits():
    n = amc_mod._narrow
    assert n(np.array([-2 ** 31, 2 ** 31 - 1])).dtype == np.int32
    assert n(np.array([0, 2 ** 31])).dtype == np.int64
    assert n(np.array([-2 ** 31 - 1, 0])).dtype == np.int64
    assert n(np.array([5, 7])).tolist() == [5, 7]
    empty = np.array([], dtype=np.int64)
    assert n(empty) is empty
    small = np.array([1, 2], dtype=np.int32)
    assert n(small) is small


def test_the_scanned_body_keeps_frame_numbers_int64_and_indices_int32():
    skel = _skel()
    data = TINY_AMC.encode()
    head = amc_mod._read_header(data, "t.amc", None)
    body = amc_mod._scan_body(data, head, skel, None, amc_mod._LineLookup(data))
    assert body["frame_numbers"].dtype == np.int64
    assert {k: body[k].dtype for k in ("line", "bone_of", "nvals", "vstart", "markers",
                                       "bone_lines")} == dict.fromkeys(
        ("line", "bone_of", "nvals", "vstart", "markers", "bone_lines"), np.int32)
    assert body["line"].tolist() == [3, 4, 5, 6, 7, 8, 9, 10]


def test_chunks_start_at_frame_lines_and_cover_the_body(monkeypatch):
    data = _take(range(1, 21)).encode()
    start = data.index(b"\n1\n") + 1
    monkeypatch.setattr(amc_mod, "CHUNK_BYTES", 200)
    chunks = list(amc_mod._chunks(data, start))
    assert chunks[0][0] == start and chunks[-1][1] == len(data)
    assert all(a[1] == b[0] for a, b in zip(chunks, chunks[1:]))
    for lo, hi in chunks:
        assert re.match(rb"\d+\n", data[lo:hi])
        assert hi - lo <= 200 + 120 or hi == len(data)      # a chunk ends at the next frame
    expected, lo = [], start                                 # the same cut by hand
    while lo < len(data):
        m = re.compile(rb"\n\d+\n").search(data, lo + 200) if len(data) - lo > 200 else None
        hi = m.start() + 1 if m else len(data)
        expected.append((lo, hi))
        lo = hi
    assert chunks == expected
    monkeypatch.setattr(amc_mod, "CHUNK_BYTES", len(data) - start)
    assert list(amc_mod._chunks(data, start)) == [(start, len(data))]


def _table_match(names, tokens):
    bones = "".join(f"  begin\n    name {n}\n    direction 0 1 0\n    length 1\n    axis 0 0 0 "
                    f"XYZ\n  end\n" for n in names[1:])
    asf = (":units\n  angle deg\n:root\n  order TX TY TZ RX RY RZ\n  axis XYZ\n:bonedata\n"
           + bones + ":hierarchy\n  begin\n    root " + " ".join(names[1:]) + "\n  end\n")
    skel = parse_asf(asf.encode(), "n.asf")
    blob = b" ".join(t.encode() for t in tokens)
    starts, pos = [], 0
    for t in tokens:
        starts.append(pos)
        pos += len(t.encode()) + 1
    starts = np.array(starts)
    ends = starts + np.array([len(t.encode()) for t in tokens])
    got = amc_mod._NameTable(skel).match(np.frombuffer(blob, dtype=np.uint8), starts, ends)
    return skel, got


@pytest.mark.parametrize("names", [
    ["root", "abcdefgh", "ABCDEFGH"],                       # the longest name fills 8 bytes
    ["root", "abcdefghijklmno", "ABCDEFGHIJKLMNO", "x"],    # ... one byte short of 16
])
def test_the_name_table_matches_names_of_every_length_up_to_its_width(names):
    skel, got = _table_match(names, names[::-1] + ["abcdefg", "a"])   # "a" ends the buffer
    assert got.tolist() == [skel.index(n) for n in names[::-1]] + [-1, -1]


def test_the_name_table_matches_exact_names_only():
    # with the words summed, or weighted 1 and 2, these pairs would share a key
    names = ["root", "a", "lhumerus", "ab", "abcdefg", "abcdefgh", "Lhumerus", "é",
             "abcdefghXY", "XYcdefghab", "abcdefghc", "cbcdefghb", "abcdefghijklmno",
             "left_hand_index_finger_tip_2"]
    tokens = names + ["ro", "roots", "abcdefghi", "LHUMERUS", "abcdefgH", "b", "", "e",
                      "abcdefghijklmnop"]
    skel, got = _table_match(names, tokens)
    assert got.dtype == np.int64
    assert got.tolist() == [skel.index(n) for n in names] + [-1] * 9
