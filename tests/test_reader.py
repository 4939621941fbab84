"""The ASF/AMC reader: real files, spec-equivalent variants, malformed input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mocap2usd import ParseError, read_amc, read_asf
from mocap2usd.read.amc import parse_amc
from mocap2usd.read.asf import parse_asf

from mocap2usd.motion.rotations import axis_matrix, euler_matrix

from conftest import module_scope, SAMPLE_AMC, SAMPLE_ASF, shared
from variants import TINY_AMC, TINY_ASF, VARIANTS


def test_every_shared_pair_reads_with_the_right_counts(pair):
    asf, amc, frames = pair
    skel = read_asf(asf)
    motion = read_amc(amc, skel)
    assert len(skel) == 31
    assert len(motion) == frames
    assert motion.values.shape == (frames, 62)
    assert motion.frames[0] == 1 and np.all(np.diff(motion.frames) == 1)
    assert np.isfinite(motion.values).all()
    assert not motion.warnings


def test_zeros_take_pairs_with_a_cmu_skeleton():
    asf, amc = shared("zeros")
    skel = read_asf(asf)
    motion = read_amc(amc, skel)
    assert len(motion) == 7
    assert not motion.values.any()


def test_values_are_radians_and_in_dof_order():
    asf, amc = shared("07_05-walk")
    skel = read_asf(asf)
    motion = read_amc(amc, skel)
    # first frame of the file: root 7.46593 15.9937 -36.7321 7.11356 1.31487 -3.66776
    np.testing.assert_allclose(motion.bone_values("root")[0],
                               [7.46593, 15.9937, -36.7321] +
                               [math.radians(v) for v in (7.11356, 1.31487, -3.66776)])
    np.testing.assert_allclose(motion.channel("rhumerus", "rz")[0], math.radians(-84.1031))
    assert motion.channel("rradius", "ry").tolist() == [0.0] * len(motion)


def test_latin1_header_reads():
    asf, amc = shared("hdm05")
    skel = read_asf(asf)
    motion = read_amc(amc, skel)
    assert "Bonn" in motion.header[0]
    assert len(motion) == 202


def _read_text(asf_text, amc_text):
    skel = parse_asf(asf_text.encode("latin-1"), "v.asf")
    return skel, parse_amc(amc_text.encode("latin-1"), skel, "v.amc")


def _arrays(skel, motion):
    return {
        "names": skel.names,
        "parents": skel.parents.tolist(),
        "lengths": skel.lengths,
        "directions": skel.directions,
        "axes": np.array([b.axis for b in skel.bones]),
        "values": motion.values,
        "frames": motion.frames - motion.frames[0],
        "channels": [(skel.bones[b].name, d) for b, d in motion.channels],
    }


def _sources(name):
    """(asf, amc) paths: the bundled sample, or the shared 09_06 run."""
    return (SAMPLE_ASF, SAMPLE_AMC) if name == "walk-sample" else shared("09_06-run")


@pytest.fixture(scope=module_scope, params=["walk-sample", "09_06-run"])
def original(request):
    asf, amc = _sources(request.param)
    return asf.read_bytes().decode("latin-1"), amc.read_bytes().decode("latin-1")


@pytest.mark.parametrize("variant", VARIANTS, ids=[v.__name__ for v in VARIANTS])
def test_spec_equivalent_variants_give_identical_arrays(original, variant):
    base = _arrays(*_read_text(*original))
    asf2, amc2 = variant(*original)
    assert (asf2, amc2) != original, "the variant must change the text"
    skel, motion = _read_text(asf2, amc2)
    got = _arrays(skel, motion)
    if variant.__name__ == "root_order_permuted":
        # same values, root channels listed in the new order
        perm = [("root", d) for d in ("rx", "tx", "rz", "ty", "ry", "tz")]
        assert got["channels"][:6] == perm
        for (b, d), col in zip(perm, range(6)):
            # the value under each dof is the one the original file gave that dof
            np.testing.assert_array_equal(got["values"][:, col],
                                          base["values"][:, base["channels"].index((b, d))])
        np.testing.assert_array_equal(got["values"][:, 6:], base["values"][:, 6:])
        return
    for key in base:
        if key in ("names", "parents", "channels"):
            assert got[key] == base[key], key
        else:
            np.testing.assert_allclose(got[key], base[key], rtol=0, atol=1e-12, err_msg=key)
    if variant.__name__ == "frames_from_zero":
        assert motion.frames[0] == 0


def test_root_order_is_honoured_in_forward_kinematics(original):
    from mocap2usd import forward_kinematics
    a = forward_kinematics(_read_text(*original)[1])
    from variants import root_order_permuted
    b = forward_kinematics(_read_text(*root_order_permuted(*original))[1])
    # rotations now compose in the order RX, RZ, RY: the root's G is Ry · Rz · Rx (first
    # letter first, fixed axes), computed here from the file's own values
    motion = _read_text(*root_order_permuted(*original))[1]
    skel = motion.skeleton
    c = euler_matrix(skel.bones[0].axis, skel.bones[0].axis_order)
    rx, ry, rz = (motion.channel("root", d) for d in ("rx", "ry", "rz"))
    m = axis_matrix("y", ry) @ axis_matrix("z", rz) @ axis_matrix("x", rx)
    np.testing.assert_allclose(b.world[:, 0], c @ m @ c.T, atol=1e-12)
    m_xyz = axis_matrix("z", rz) @ axis_matrix("y", ry) @ axis_matrix("x", rx)
    np.testing.assert_allclose(a.world[:, 0], c @ m_xyz @ c.T, atol=1e-12)
    assert not np.allclose(a.ends, b.ends, atol=1e-3)
    np.testing.assert_allclose(a.starts[:, 0], b.starts[:, 0])


def test_tiny_skeleton_from_the_format_description():
    skel = parse_asf(TINY_ASF.encode(), "tiny.asf")
    assert skel.names == ["root", "spine", "head", "marker"]
    assert skel.parents.tolist() == [-1, 0, 1, 0]
    spine = skel.bones[1]
    np.testing.assert_allclose(spine.direction, [0, 1, 0])
    assert any("direction has length 2" in w for w in skel.warnings)
    assert spine.limits[0] == (-math.inf, math.inf)
    np.testing.assert_allclose(spine.limits[1], (-math.pi / 2, math.pi / 2))
    assert skel.bones[3].length == 0 and skel.bones[3].dofs == ()
    assert skel.bones[2].axis_order == "ZYX"
    np.testing.assert_allclose(skel.bones[2].axis, np.radians([10, 20, 30]))
    assert skel.bones[0].dofs == ("tx", "ty", "tz", "rz", "ry", "rx")
    assert skel.meters_per_unit == pytest.approx(0.0254)

    motion = parse_amc(TINY_AMC.encode(), skel, "tiny.amc")
    assert motion.frames.tolist() == [1, 2]
    np.testing.assert_allclose(motion.bone_values("head")[1], np.radians([4, 5, 6]))
    np.testing.assert_allclose(motion.bone_values("root")[1, :3], [1.5, 2, 3])
    assert motion.compose[skel.index("spine")] == ("rz", "rx")


def test_axis_letters_give_the_order_of_the_angles():
    from mocap2usd.motion.kinematics import axis_matrices
    from mocap2usd.motion.rotations import axis_matrix
    skel = parse_asf(TINY_ASF.encode(), "tiny.asf")
    c = axis_matrices(skel)[skel.index("head")]
    a, b, g = np.radians([10, 20, 30])
    # 10 deg about Z first, then 20 about Y, then 30 about X (fixed axes)
    np.testing.assert_allclose(c, axis_matrix("x", g) @ axis_matrix("y", b) @ axis_matrix("z", a))


def test_units_words_and_numbers():
    base = TINY_ASF.replace("length 1.0", "length 0.45")
    assert parse_asf(base.encode()).meters_per_unit == pytest.approx(0.0254 / 0.45)
    assert parse_asf(TINY_ASF.replace("length 1.0", "length mm").encode()).meters_per_unit \
        == pytest.approx(0.001)
    reordered = TINY_ASF.replace("  angle deg\n  length 1.0\n  mass 1.0",
                                 "  mass kg\n  length m\n  angle deg")
    assert parse_asf(reordered.encode()).meters_per_unit == 1.0


def test_unknown_bone_key_is_a_warning():
    text = TINY_ASF.replace("    id 3\n", "    id 3\n    colour red\n")
    skel = parse_asf(text.encode(), "t.asf")
    assert any("t.asf:" in w and "colour" in w for w in skel.warnings)


def test_radians_switch_converts_axes_limits_and_values():
    deg = parse_asf(TINY_ASF.encode())
    rad_text = TINY_ASF.replace("angle deg", "angle rad").replace(
        "axis 10 20 30 ZYX", "axis %r %r %r ZYX" % tuple(np.radians([10, 20, 30]).tolist()))
    rad = parse_asf(rad_text.encode())
    np.testing.assert_allclose(rad.bones[2].axis, deg.bones[2].axis)
    amc_rad = TINY_AMC.replace(":DEGREES", ":RADIANS").replace("head 4 5 6", "head %r %r %r" % tuple(
        np.radians([4, 5, 6]).tolist()))
    m = parse_amc(amc_rad.encode(), rad)
    np.testing.assert_allclose(m.bone_values("head")[1], np.radians([4, 5, 6]))
    # without a header keyword, the ASF's 'angle rad' decides
    m2 = parse_amc(amc_rad.replace(":RADIANS\n", "").encode(), rad)
    np.testing.assert_allclose(m2.bone_values("head")[1], np.radians([4, 5, 6]))


def test_force_all_joints_3dof_appends_missing_rotations_in_xyz_order():
    amc = (":FORCE-ALL-JOINTS-BE-3DOF\n:DEGREES\n1\nroot 0 0 0 0 0 0\n"
           "spine 15 -5 7\nhead 1 2 3\n")
    skel = parse_asf(TINY_ASF.encode())
    m = parse_amc(amc.encode(), skel)
    sp = skel.index("spine")
    # the line holds rz rx (listed) then ry (the missing one)
    assert [d for b, d in m.channels if b == sp] == ["rz", "rx", "ry"]
    np.testing.assert_allclose(m.channel("spine", "rz"), np.radians([15]))
    np.testing.assert_allclose(m.channel("spine", "ry"), np.radians([7]))
    assert m.compose[sp] == ("rx", "ry", "rz")
    assert m.compose[0] == ("rz", "ry", "rx")      # the root keeps its ASF order


def _asf_error(text):
    with pytest.raises(ParseError) as e:
        parse_asf(text.encode(), "bad.asf")
    return e.value


def _line_of(text, needle):
    """The last line holding ``needle`` (the second definition, for duplicates)."""
    return [i for i, ln in enumerate(text.splitlines(), 1) if needle in ln][-1]


@pytest.mark.parametrize("case,edit,needle,words", [
    ("parent_loop", ("    spine head\n", "    spine head\n    head spine\n"), "root spine marker",
     "two parents"),
    ("two_parents", ("    spine head\n", "    spine head\n    marker head\n"), "marker head",
     "two parents"),
    ("undefined", ("    spine head\n", "    spine head ghost\n"), "spine head ghost",
     "never defines"),
    ("duplicate", ("name marker", "name head"), "name head", "duplicate bone name"),
    ("unreachable", ("    root spine marker\n", "    root spine\n"), "name marker",
     "not reachable"),
    ("unknown_dof", ("dof rx ry rz", "dof rx ry rq"), "dof rx ry rq", "rq"),
    ("bad_number", ("length 3", "length 3x"), "length 3x", "3x"),
])
def test_malformed_asf_names_the_line(case, edit, needle, words):
    text = TINY_ASF.replace(*edit)
    assert text != TINY_ASF
    err = _asf_error(text)
    assert err.path == "bad.asf"
    assert err.line == _line_of(text, needle), str(err)
    assert words in str(err)


def test_a_real_cycle_is_reported():
    text = TINY_ASF.replace("    spine head\n    root spine marker\n",
                            "    root spine\n    marker head\n    head marker\n")
    err = _asf_error(text)
    assert "cycle" in str(err) or "not reachable" in str(err)
    assert err.line is not None


def _amc_error(text, missing="error"):
    skel = parse_asf(TINY_ASF.encode(), "tiny.asf")
    with pytest.raises(ParseError) as e:
        parse_amc(text.encode(), skel, "bad.amc", missing=missing)
    return e.value


@pytest.mark.parametrize("edit,line,words", [
    (("spine 15 -5\n", "spine 15 -5 3\n"), 5, "has 3 values"),
    (("head 1 2 3", "head 1 2.5x 3"), 6, "'2.5x' is not a finite number"),
    (("head 1 2 3", "head 1 nan 3"), 6, "'nan' is not a finite number"),
    (("head 1 2 3", "neck 1 2 3"), 6, "unknown bone 'neck'"),
    (("2\n", "3\n"), 7, "frame number 3 after frame 1"),
    (("2\n", "1\n"), 7, "repeats"),
    (("spine 15 -5\n", ""), 3, "frame 1 has no line for bone 'spine'"),
    (("spine 16 -6\n", ""), 7, "last frame (2) is truncated"),
    (("spine 16 -6\n", "spine 16\n"), 10, "the last frame is truncated"),
    (("root 1 2 3 10 20 30\n", "root 1 2 3 10 20 30\nspine 1 1\n"), 6, "appears twice"),
])
def test_malformed_amc_names_the_line(edit, line, words):
    text = TINY_AMC.replace(*edit)
    assert text != TINY_AMC
    err = _amc_error(text)
    assert err.line == line, str(err)
    assert words in str(err), str(err)
    assert str(err).startswith(f"bad.amc:{line}: ")


def test_missing_bones_can_be_held_or_rested():
    text = TINY_AMC.replace("spine 16 -6\n", "")
    skel = parse_asf(TINY_ASF.encode())
    held = parse_amc(text.encode(), skel, missing="hold")
    np.testing.assert_allclose(held.bone_values("spine")[1], np.radians([15, -5]))
    assert held.missing == {"spine": 1}
    rest = parse_amc(text.encode(), skel, missing="rest")
    np.testing.assert_allclose(rest.bone_values("spine")[1], [0, 0])
    assert rest.missing == {"spine": 1}
    lead = TINY_AMC.replace("spine 15 -5\n", "")
    held = parse_amc(lead.encode(), skel, missing="hold")
    np.testing.assert_allclose(held.bone_values("spine")[0], np.radians([16, -6]))


@pytest.mark.parametrize("name", ["walk-sample", "09_06-run"])
def test_real_file_with_a_bad_token_names_file_line_and_token(tmp_path, name):
    asf, amc = _sources(name)
    src = amc.read_text()
    lines = src.split("\n")
    lines[500] = lines[500].split()[0] + " 12.5x" + " 1" * (len(lines[500].split()) - 2)
    p = tmp_path / "broken.amc"
    p.write_text("\n".join(lines))
    skel = read_asf(asf)
    with pytest.raises(ParseError) as e:
        read_amc(p, skel)
    assert e.value.line == 501 and e.value.token == "12.5x"
    assert str(e.value).startswith(f"{p}:501:")


@pytest.mark.parametrize("name", ["walk-sample", "09_06-run"])
def test_chunked_scanning_gives_the_same_arrays_and_error_lines(monkeypatch, name):
    import mocap2usd.read.amc as amc_mod
    asf, amc = _sources(name)
    skel = read_asf(asf)
    data = amc.read_bytes()
    whole = parse_amc(data, skel)
    monkeypatch.setattr(amc_mod, "CHUNK_BYTES", 5000)      # dozens of chunks
    assert len(list(amc_mod._chunks(data, 0))) > 20
    chunked = parse_amc(data, skel)
    np.testing.assert_array_equal(chunked.values, whole.values)
    np.testing.assert_array_equal(chunked.frames, whole.frames)
    lines = data.decode().split("\n")
    for n, bad in ((3001, "lfemur 1 2 x"), (2500, "lfemur 1 2"), (3500, "rfoot nan 1")):
        edited = list(lines)
        edited[n - 1] = bad
        with pytest.raises(ParseError) as e:
            parse_amc("\n".join(edited).encode(), skel, "c.amc")
        assert e.value.line == n, str(e.value)
