"""export: what a composed take plays, written as BVH, read back by us and by Blender."""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Usd

from mocap2usd import convert, retime
from mocap2usd.cli import main
from mocap2usd.export import ROTATION_ORDERS, _matrices, euler_from_matrices, export_bvh

from conftest import SAMPLE_AMC, SAMPLE_ASF, data_path, shared
from usdeval import joint_names, joint_world


@pytest.mark.parametrize("order", ROTATION_ORDERS)
def test_euler_angles_rebuild_their_matrices_in_every_order(order):
    rng = np.random.default_rng(3)
    q = rng.normal(size=(500, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    from mocap2usd.rotations import quat_to_matrix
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


@pytest.mark.parametrize("source", ["walk-sample", "07_05-walk", "punch_kick", "hdm05",
                                    "mixamo-freebvh.bvh", "mocapbank.bvh"])
def test_round_trips_through_bvh_reproduce_the_joints(tmp_path, source):
    if source == "walk-sample":
        args = (SAMPLE_ASF, SAMPLE_AMC)
    elif source.endswith(".bvh"):
        args = (data_path(f"bvh/{source}"), None)
    else:
        args = shared(source)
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
    from test_blender import run_blender, to_blender
    take = tmp_path / "pk.usdc"
    convert(*shared("punch_kick"), take)
    late = tmp_path / "late.usda"
    retime(take, late, keys=[(150, 160)])
    bvh = tmp_path / "late.bvh"
    export_bvh(late, bvh)
    frames = list(range(1, 451))
    res = run_blender([{"file": str(bvh), "frames": frames,
                        "import": {"global_scale": 1.0, "rotate_mode": "NATIVE",
                                   "axis_forward": "-Z", "axis_up": "Y",
                                   "update_scene_fps": False}}], tmp_path)[0]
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
    assert main(["export", str(sample_take), "-o", str(tmp_path / "x.amc")]) == 2
    assert "writes .bvh" in capsys.readouterr().err
    out = tmp_path / "x.bvh"
    assert main(["export", str(sample_take), "-o", str(out)]) == 0
    assert main(["export", str(sample_take), "-o", str(out)]) == 2       # no --force
    assert "already exists" in capsys.readouterr().err
    head = out.read_text().split("\n")
    assert head[0] == "HIERARCHY" and "Frame Time: 0.0083333" in out.read_text()
