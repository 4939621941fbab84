"""JSON joint maps: each entry's line, and located errors for maps that are not maps."""

from __future__ import annotations

import pytest

from mocap2usd.errors import ParseError
from mocap2usd.read.jointmaps import MapEntry, check_joints, read_joint_map


def _write(tmp_path, text, name="map.json"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_every_entry_keeps_its_own_line_even_when_a_value_names_a_later_key(tmp_path):
    p = _write(tmp_path, '{\n "notes": {"a": "b"},\n "pairs": {\n  "lfemur": "rfemur",\n'
                         '  "rfemur": "lfemur",\n\n  "lhand": "rhand"\n }\n}\n')
    entries, data = read_joint_map(p, "pairs", "mirror map")
    assert entries == [MapEntry("lfemur", "rfemur", 4), MapEntry("rfemur", "lfemur", 5),
                       MapEntry("lhand", "rhand", 7)]
    assert data["notes"] == {"a": "b"}


def test_entries_in_a_list_of_notes_do_not_count(tmp_path):
    p = _write(tmp_path, '{"history": [{"pairs": "x"}, "y"],\n"pairs": {"a": "b"}}')
    entries, _ = read_joint_map(p, "pairs", "mirror map")
    assert entries == [MapEntry("a", "b", 2)]


def test_invalid_json_is_located(tmp_path):
    p = _write(tmp_path, '{\n  "pairs": {\n    "a": "b",\n  }\n}\n')
    with pytest.raises(ParseError) as e:
        read_joint_map(p, "pairs", "mirror map")
    assert e.value.line == 4 and str(e.value).startswith(f"{p}:4: not valid JSON")


@pytest.mark.parametrize("text", ['[1, 2]', '{"joints": {}}', '{"pairs": ["a", "b"]}'])
def test_a_file_without_the_section_says_what_a_map_is(tmp_path, text):
    p = _write(tmp_path, text)
    with pytest.raises(ParseError) as e:
        read_joint_map(p, "pairs", "mirror map")
    assert e.value.line == 1
    assert 'a mirror map is a JSON object whose "pairs" object maps joint names' in str(e.value)


@pytest.mark.parametrize("value", ['3', '""', '["rfemur"]', 'null'])
def test_a_value_that_is_not_a_joint_name_is_located(tmp_path, value):
    p = _write(tmp_path, '{"pairs": {\n"lfemur": ' + value + '}}')
    with pytest.raises(ParseError) as e:
        read_joint_map(p, "pairs", "mirror map")
    assert e.value.line == 2 and e.value.token == "lfemur"
    assert "joint 'lfemur' maps to" in str(e.value) and "a mirror map maps" in str(e.value)


def test_an_unknown_joint_names_the_line_and_suggests_the_right_case(tmp_path):
    p = _write(tmp_path, '{"joints": {\n"root": "spine",\n"lfemur": "Thigh_L"\n}}')
    entries, _ = read_joint_map(p, "joints", "retarget map")
    check_joints(p, entries, ["root", "lfemur"], "key", "the take")
    with pytest.raises(ParseError) as e:
        check_joints(p, entries, ["spine", "thigh_L"], "value", "the character")
    assert e.value.line == 3 and e.value.token == "Thigh_L"
    assert str(e.value) == (f"{p}:3: joint 'Thigh_L' is not a joint of the character "
                            f"(did you mean 'thigh_L'?)")
    with pytest.raises(ParseError) as e:
        check_joints(p, entries, ["spine"], "value", "the character")
    assert str(e.value).endswith("joint 'Thigh_L' is not a joint of the character")


def test_a_latin1_map_is_read(tmp_path):
    p = tmp_path / "m.json"
    p.write_bytes('{"pairs": {"l\xe9g": "r\xe9g"}}'.encode("latin-1"))
    entries, _ = read_joint_map(p, "pairs", "mirror map")
    assert entries == [MapEntry("l\xe9g", "r\xe9g", 1)]


def test_a_key_is_looked_for_after_the_value_before_it_not_after_its_first_use(tmp_path):
    # "a" is first a key (line 2); line 3's value "a" must not send the search for "b" back
    # to line 2, where "b" is a value
    p = _write(tmp_path, '{"pairs": {\n"a": "b",\n"c": "a",\n"b": "z"\n}}')
    entries, _ = read_joint_map(p, "pairs", "mirror map")
    assert entries == [MapEntry("a", "b", 2), MapEntry("c", "a", 3), MapEntry("b", "z", 4)]


def test_map_messages_in_full(tmp_path):
    p = _write(tmp_path, '{"joints": {}}')
    with pytest.raises(ParseError) as e:
        read_joint_map(p, "pairs", "mirror map")
    assert str(e.value) == (f'{p}:1: a mirror map is a JSON object whose "pairs" object maps '
                            f'joint names to joint names')
    p = _write(tmp_path, '{"pairs": {\n"lfemur": ["rfemur"]}}')
    with pytest.raises(ParseError) as e:
        read_joint_map(p, "pairs", "mirror map")
    assert str(e.value) == (f"{p}:2: joint 'lfemur' maps to [\"rfemur\"]; a mirror map maps a "
                            f"joint name to a joint name")


def test_a_map_that_starts_with_a_blank_line_counts_it(tmp_path):
    p = _write(tmp_path, '\n{"pairs": {\n"a": "b"}}')
    entries, _ = read_joint_map(p, "pairs", "mirror map")
    assert entries == [MapEntry("a", "b", 3)]


def test_a_key_written_with_escapes_keeps_its_own_line(tmp_path):
    """JSON may spell a key with escapes; the decoder reads "\\u006cfemur" as lfemur, and
    the map's lines follow the keys as written, not an earlier plain spelling."""
    p = _write(tmp_path, '{\n "notes": {"lfemur": 1},\n "more": {"lfemur": 2},\n'
                         ' "pairs": {\n  "\\u006cfemur": "rfemur",\n  "a\\"b": "c",\n'
                         '  "x": "y"\n }\n}\n')
    entries, _ = read_joint_map(p, "pairs", "mirror map")
    assert entries == [MapEntry("lfemur", "rfemur", 5), MapEntry('a"b', "c", 6),
                       MapEntry("x", "y", 7)]


def test_a_string_inside_a_value_that_looks_like_a_key_is_no_key(tmp_path):
    p = _write(tmp_path, '{"notes": "say \\"pairs\\": here",\n "pairs": {\n "a": "b"}}')
    entries, _ = read_joint_map(p, "pairs", "mirror map")
    assert entries == [MapEntry("a", "b", 3)]


def test_every_bad_name_is_listed_at_once_with_its_nearest_names(tmp_path):
    p = _write(tmp_path, '{"joints": {\n"root": "spine",\n"lfemr": "thigh_L",\n'
                         '"rtibai": "shin_R",\n"zzz": "foot_L"\n}}')
    entries, _ = read_joint_map(p, "joints", "retarget map")
    with pytest.raises(ParseError) as e:
        check_joints(p, entries, ["root", "lfemur", "rfemur", "rtibia", "ltibia"], "key",
                     "the take")
    assert (e.value.line, e.value.token) == (3, "lfemr")
    assert str(e.value) == (f"{p}:3: joint 'lfemr' is not a joint of the take (did you "
                            f"mean 'lfemur' or 'rfemur'?); 2 more not in it: 'rtibai' on "
                            f"line 4 (did you mean 'rtibia' or 'ltibia'?), 'zzz' on line 5")


def test_blenders_spelling_of_a_bone_resolves_to_its_usd_joint_and_back(tmp_path):
    p = _write(tmp_path, '{"joints": {\n"root": "spine",\n"lfemur": "thigh.L",\n'
                         '"rfemur": "thigh_R"\n}}')
    entries, _ = read_joint_map(p, "joints", "retarget map")
    as_usd = check_joints(p, entries, ["spine", "thigh_L", "thigh_R"], "value", "the rig")
    assert [e.value for e in as_usd] == ["spine", "thigh_L", "thigh_R"]
    as_blender = check_joints(p, entries, ["spine", "thigh.L", "thigh.R"], "value", "the rig")
    assert [e.value for e in as_blender] == ["spine", "thigh.L", "thigh.R"]
    assert [e.line for e in as_usd] == [2, 3, 4]
