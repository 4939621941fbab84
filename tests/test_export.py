"""export: what a composed take plays, written as BVH, read back by us and by Blender."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pxr import Usd

from mocap2usd import convert, retime
from mocap2usd.cli import main
from mocap2usd.commands.export import ROTATION_ORDERS, _matrices, euler_from_matrices, export_bvh

from conftest import PAIRS, SAMPLE_AMC, SAMPLE_ASF, data_path, shared
from usdeval import joint_names, joint_world


@pytest.mark.parametrize("order", ROTATION_ORDERS)
def test_euler_angles_rebuild_their_matrices_in_every_order(order):
    rng = np.random.default_rng(3)
    q = rng.normal(size=(500, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    from mocap2usd.motion.rotations import quat_to_matrix
    m = quat_to_matrix(q)
    np.testing.assert_allclose(_matrices(order, euler_from_matrices(m, order)), m, atol=1e-9)
    # and at gimbal lock (the middle angle at 90 degrees)
    lock = _matrices(order, np.radians([[30.0, 90.0, 20.0], [-10.0, -90.0, 45.0]]))
    np.testing.assert_allclose(_matrices(order, euler_from_matrices(lock, order)), lock,
                               atol=1e-9)


def _same_joints(a, b, frames):
    sa, sb = Usd.Stage.Open(str(a)), Usd.Stage.Open(str(b))
    na, nb = joint_names(sa), joint_names(sb)
    nb = [n.replace(" ", "_") for n in nb]
    common = [n for n in na if n.replace(" ", "_") in nb]
    assert len(common) == len(na)
    wa = joint_world(sa, frames)[:, :, 3, :3]
    wb = joint_world(sb, frames)[:, :, 3, :3]
    ia = [na.index(n) for n in common]
    ib = [nb.index(n.replace(" ", "_")) for n in common]
    height = float(np.ptp(wa[0, :, 1]))
    return float(np.abs(wa[:, ia] - wb[:, ib]).max()) / height


BVH_ROUND_TRIPS = (["walk-sample", "mixamo-freebvh.bvh", "mocapbank.bvh"] +
                   [f"{asf}|{amc}" for asf, amc, _n in PAIRS])


@pytest.mark.parametrize("source", BVH_ROUND_TRIPS,
                         ids=[s.split("|")[-1].rsplit("/", 1)[-1] for s in BVH_ROUND_TRIPS])
def test_round_trips_through_bvh_reproduce_the_joints(tmp_path, source):
    if source == "walk-sample":
        args = (SAMPLE_ASF, SAMPLE_AMC)
    elif source.endswith(".bvh"):
        args = (data_path(f"bvh/{source}"), None)
    else:
        args = tuple(data_path(p) for p in source.split("|"))
    first = tmp_path / "a.usdc"
    r = convert(*args, first)
    bvh = tmp_path / "a.bvh"
    e = export_bvh(first, bvh)
    assert e.frames == r.frames
    again = tmp_path / "b.usdc"
    convert(bvh, None, again)
    frames = [float(f) for f in np.linspace(r.start, r.end, 7).round()]
    assert _same_joints(first, again, frames) <= 1e-6


def test_export_writes_what_a_retime_plays_and_blender_reads_it(tmp_path):
    from test_blender import BVH_IMPORT, run_blender, to_blender
    take = tmp_path / "pk.usdc"
    convert(*shared("punch_kick"), take)
    late = tmp_path / "late.usda"
    retime(take, late, keys=[(150, 160)])
    bvh = tmp_path / "late.bvh"
    export_bvh(late, bvh)
    frames = list(range(1, 451))
    res = run_blender([{"file": str(bvh), "frames": frames,
                        "import": BVH_IMPORT}], tmp_path)[0]
    stage = Usd.Stage.Open(str(late))
    want = to_blender(joint_world(stage, [float(f) for f in frames])[:, :, 3, :3], 1.0)
    names = [n.replace(" ", "_") for n in joint_names(stage)]
    got = np.array(res["heads"])
    idx = [names.index(b) for b in res["bones"]]
    height = float(np.ptp(want[0, :, 2]))
    assert np.abs(got - want[:, idx]).max() <= 1e-5 * height
    # the catch: frame 160 of the export is frame 150 of the original
    orig = to_blender(joint_world(Usd.Stage.Open(str(take)), [150.0])[0, :, 3, :3], 1.0)
    np.testing.assert_allclose(got[159], orig[idx], atol=1e-5 * height)


def test_export_refuses_what_it_cannot_do(sample_take, tmp_path, capsys):
    assert main(["export", str(sample_take), "-o", str(tmp_path / "x.txt")]) == 2
    assert "writes .bvh" in capsys.readouterr().err
    assert main(["export", str(sample_take), "-o", str(tmp_path / "x.amc")]) == 2
    assert "needs --asf" in capsys.readouterr().err
    out = tmp_path / "x.bvh"
    assert main(["export", str(sample_take), "-o", str(out)]) == 0
    assert main(["export", str(sample_take), "-o", str(out)]) == 2       # no --force
    assert "already exists" in capsys.readouterr().err
    head = out.read_text().split("\n")
    assert head[0] == "HIERARCHY" and "Frame Time: 0.0083333" in out.read_text()


def test_a_take_from_bvh_exports_in_its_own_rotation_order(tmp_path):
    src = data_path("bvh/mixamo-freebvh.bvh")              # Zrotation Yrotation Xrotation
    take = tmp_path / "m.usdc"
    convert(src, None, take)
    out = tmp_path / "m.bvh"
    assert export_bvh(take, out).order == "ZYX"
    assert "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation" in \
        out.read_text()
    walk = tmp_path / "w.usdc"
    convert(SAMPLE_ASF, SAMPLE_AMC, walk)
    assert export_bvh(walk, tmp_path / "w.bvh").order == "ZXY"
    assert export_bvh(walk, tmp_path / "w2.bvh", order="xyz").order == "XYZ"


def _plain_amc(path):
    """A plain per-frame AMC reader: {frame number: {bone: [values]}}."""
    frames, cur = {}, None
    for raw in open(path, encoding="latin-1"):
        toks = raw.split()
        if not toks or toks[0].startswith((":", "#")):
            continue
        if len(toks) == 1 and toks[0].lstrip("-").isdigit():
            cur = frames.setdefault(int(toks[0]), {})
        else:
            cur[toks[0]] = [float(x) for x in toks[1:]]
    return frames


AMC_TAKES = [("walk-sample", None, None)] + [(Path(amc).stem, asf, amc)
                                              for asf, amc, _n in PAIRS]
PLACED = {"joint_orient": "asf", "up_axis": "Z", "ground": True, "origin": True, "units": "m"}


ROUND_TRIPS = [(t, {}) for t in AMC_TAKES] + [(t, PLACED) for t in AMC_TAKES
                                               if t[0] in ("walk-sample", "07_05-walk",
                                                           "HDM_dg_06-03_03_120")]


@pytest.mark.parametrize("take,opts", ROUND_TRIPS,
                         ids=[f"{t[0]}-{'placed' if o else 'defaults'}" for t, o in ROUND_TRIPS])
def test_amc_round_trips_reproduce_the_joints(tmp_path, take, opts):
    from mocap2usd import read_amc, read_asf
    from mocap2usd.commands.export import export_amc
    source, asf, amc = take
    asf, amc = (SAMPLE_ASF, SAMPLE_AMC) if asf is None else (data_path(asf), data_path(amc))
    first = tmp_path / "a.usdc"
    r = convert(asf, amc, first, **opts)
    out = tmp_path / "a.amc"
    export_amc(first, out, asf=asf)
    again = tmp_path / "b.usdc"
    convert(asf, out, again, **opts)
    frames = [float(f) for f in np.unique(np.linspace(r.start, r.end, 7).round())]
    assert _same_joints(first, again, frames) <= 1e-6
    # our reader and a plain one read the same numbers
    ours = read_amc(out, read_asf(asf))
    plain = _plain_amc(out)
    assert sorted(plain) == list(ours.frames)
    k = list(ours.frames).index(int(frames[len(frames) // 2]))
    for bone, vals in plain[int(ours.frames[k])].items():
        got = ours.bone_values(bone)[k]
        want = np.radians(vals) if bone != "root" else np.r_[vals[:3], np.radians(vals[3:])]
        np.testing.assert_allclose(got, want, atol=1e-9)


def test_a_pose_the_dofs_cannot_express_is_refused_or_dropped(tmp_path, capsys):
    from pxr import Sdf, Vt
    take = tmp_path / "w.usda"
    convert(SAMPLE_ASF, SAMPLE_AMC, take, joint_orient="asf")
    layer = Sdf.Layer.FindOrOpen(str(take))
    path = Sdf.Path("/walk/walk_Animation.rotations")
    joints = list(layer.GetAttributeAtPath("/walk/walk_Animation.joints").default)
    j = [i for i, p in enumerate(joints) if p.endswith("/ltibia")][0]
    q = np.array(layer.QueryTimeSample(path, 10))
    q[j] = [0.0, 0.0, np.sin(0.3), np.cos(0.3)]            # the knee (rx only) turns about z
    layer.SetTimeSample(path, 10, Vt.QuatfArray.FromNumpy(q.astype(np.float32)))
    layer.Save()
    out = tmp_path / "w.amc"
    assert main(["export", str(take), "-o", str(out), "--asf", str(SAMPLE_ASF)]) == 2
    err = capsys.readouterr().err
    assert "joint 'ltibia' at frame 10" in err and "--drop" in err and not out.exists()
    assert main(["export", str(take), "-o", str(out), "--asf", str(SAMPLE_ASF),
                 "--drop"]) == 0
    assert out.exists()


def test_a_bvh_take_is_not_exported_as_amc(tmp_path, capsys):
    take = tmp_path / "m.usdc"
    convert(data_path("bvh/mocapbank.bvh"), None, take)
    assert main(["export", str(take), "-o", str(tmp_path / "m.amc"), "--asf",
                 str(SAMPLE_ASF)]) == 2
    assert "export it as BVH" in capsys.readouterr().err


def test_a_bvh_take_retimes_validates_inspects_and_previews_like_any_take(tmp_path):
    from mocap2usd import inspect_take, validate_file
    take = tmp_path / "m.usdc"
    convert(data_path("bvh/mocapbank.bvh"), None, take)
    late = tmp_path / "late.usda"
    retime(take, late, keys=[(100, 120)])
    assert not [f for f in validate_file(late) if f.is_error]
    info = inspect_take(late)
    assert info["provenance"]["bvh"] == "mocapbank.bvh" and info["time_codes_per_second"] == 30
    np.testing.assert_allclose(joint_world(Usd.Stage.Open(str(late)), [120.0]),
                               joint_world(Usd.Stage.Open(str(take)), [100.0]), atol=1e-6)
    pytest.importorskip("matplotlib")
    from mocap2usd import preview
    r = preview(late, tmp_path / "p.png", frames=[1, 120])
    assert r.frames == [1.0, 120.0]
