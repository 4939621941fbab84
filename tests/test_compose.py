"""Every command takes every command's output: the composition matrix.

Sources: a plain take (the bundled CMU-layout sample), the same converted Z-up at 24 fps
from frame 1001, a BVH take, a retime bake, a clips retime, an edit (loop + in place) and a
retarget onto the Rigify test character. Operations: retime by key and by speed, edit
mirror and loop, retarget, export BVH and AMC, inspect, preview, validate.

Each cell either succeeds and its result is judged through ``UsdSkel`` against the same
operation on the source *flattened* (``Usd.Stage.Flatten``: the composed pose as one plain
layer, which every command is already exact on), plus a property of its own (a retime
shows the source at the warped time, a mirror reflects each joint's partner, a loop's
seam pose repeats its first, an export read back equals the source upright); or it
refuses with a message that says why and what to do instead.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom, UsdSkel

from conftest import DATA, ROOT
from usdeval import joint_world
from mocap2usd.cli import main
from mocap2usd.errors import ConversionError, UsageError

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

SAMPLE_ASF, SAMPLE_AMC = ROOT / "samples" / "walk.asf", ROOT / "samples" / "walk.amc"
RIGIFY = ROOT / "mocap2usd" / "characters" / "rigify.usdc"
TOL = 1e-5          # of the figure's height

SOURCES = ["plain", "zup24", "bvh", "bake", "clips", "edit", "onroot", "retarget", "mixamo"]
OPERATIONS = ["retime_key", "retime_speed", "mirror", "loop", "retarget", "export_bvh",
              "export_amc", "inspect", "preview", "validate"]

#: Cells that refuse, with a part of the reason they give (the README lists them).
REFUSED = {
    ("bvh", "export_amc"): "did not come from an Acclaim ASF/AMC pair",
    ("retarget", "export_amc"): "a retarget plays on the character's skeleton",
    ("mixamo", "export_amc"): "did not come from an Acclaim ASF/AMC pair",
    # the shipped map is for Acclaim skeletons: a Mixamo take needs a map of its own
    ("mixamo", "retarget"): "joint 'root' is not a joint of the take's skeleton",
}


def _run(*argv):
    rc = main([str(a) for a in argv])
    return rc


@pytest.fixture(scope="module")
def sources(tmp_path_factory):
    """{name: path} of every source the matrix starts from (made once)."""
    d = tmp_path_factory.mktemp("compose")
    plain = d / "plain.usdc"
    assert _run("convert", SAMPLE_ASF, SAMPLE_AMC, "-o", plain) == 0
    zup = d / "zup24.usdc"
    assert _run("convert", SAMPLE_ASF, SAMPLE_AMC, "-o", zup, "--up-axis", "Z", "--rate", 24,
                "--start-frame", 1001) == 0
    bvh_file = d / "walk.bvh"
    assert _run("export", plain, "-o", bvh_file) == 0
    bvh = d / "bvh.usdc"
    assert _run("convert", bvh_file, "-o", bvh) == 0
    bake = d / "bake.usdc"
    assert _run("retime", plain, "-o", bake, "--key", "100:110") == 0
    clips = d / "clips.usda"
    assert _run("retime", plain, "-o", clips, "--key", "100:90", "--mode", "clips") == 0
    edited = d / "edit.usdc"
    assert _run("edit", plain, "-o", edited, "--loop", "20:140", "--in-place", "xz") == 0
    # the root motion on the take root's own xformOps: a take whose SkelRoot moves
    onroot = d / "onroot.usdc"
    assert _run("edit", zup, "-o", onroot, "--in-place", "xz+yaw", "--root-motion",
                "root") == 0
    retarget = d / "retarget.usdc"
    assert _run("retarget", plain, "-o", retarget, "--to", RIGIFY, "--map", "cmu-rigify") == 0
    found = {"plain": plain, "zup24": zup, "bvh": bvh, "bake": bake, "clips": clips,
             "edit": edited, "onroot": onroot, "retarget": retarget}
    if DATA.is_dir():        # a BVH from another tool: Mixamo names, Z-Y-X channels
        mixamo = d / "mixamo.usdc"
        assert _run("convert", DATA / "bvh" / "mixamo-freebvh.bvh", "-o", mixamo) == 0
        found["mixamo"] = mixamo
    return found


def source_of(sources, name):
    if name not in sources:
        pytest.skip(f"shared test data not found at {DATA}")
    return sources[name]


def flatten(path: Path, out: Path) -> Path:
    """The composed stage of ``path`` as one plain layer at ``out``: what it plays, with
    no layer to be stale (the derived-layer records are dropped)."""
    stage = Usd.Stage.Open(str(path))
    flat = stage.Flatten()
    data = dict(flat.customLayerData)
    prov = {k: v for k, v in dict(data.get("mocap2usd", {})).items()
            if k not in ("retime", "edit", "retarget")}
    data["mocap2usd"] = prov
    flat.customLayerData = data
    flat.Export(str(out))
    return out


def played(path):
    """(times, world (T, J, 4, 4) row-vector, joint names, up axis index, metres per unit,
    height in stage units) of the take ``path`` plays, through UsdSkel."""
    stage = Usd.Stage.Open(str(path))
    start, end = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    times = np.arange(np.ceil(start), np.floor(end) + 1)
    skel = next(p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton) and
                UsdSkel.BindingAPI(p).GetInheritedAnimationSource())
    # joint_world takes the first Skeleton; every stage here holds one
    world = joint_world(stage, times)
    names = [str(n) for n in (UsdSkel.Skeleton(skel).GetJointNamesAttr().Get() or [])] or \
        [str(j).rsplit("/", 1)[-1] for j in UsdSkel.Skeleton(skel).GetJointsAttr().Get()]
    up = "XYZ".index(UsdGeom.GetStageUpAxis(stage))
    bind = np.array(UsdSkel.Skeleton(skel).GetBindTransformsAttr().Get())
    height = float(np.ptp(bind[:, 3, up]))
    return times, world, names, up, UsdGeom.GetStageMetersPerUnit(stage), height


def assert_same_play(a, b):
    """Two takes play the same motion (UsdSkel, every frame, within TOL of height)."""
    ta, wa, na, ua, ma, ha = played(a)
    tb, wb, nb, ub, mb, hb = played(b)
    assert (ua, ma) == (ub, mb) and na == nb
    np.testing.assert_array_equal(ta, tb)
    np.testing.assert_allclose(wa[..., 3, :3], wb[..., 3, :3], atol=TOL * ha)
    np.testing.assert_allclose(wa[..., :3, :3], wb[..., :3, :3], atol=1e-4)


def operation(op, src, out, tmp):
    """Run ``op`` on ``src`` writing ``out`` (or a file beside it); the CLI's exit code."""
    if op == "retime_key":
        t = played(src)[0]
        a = int(t[0]) + 40
        return _run("retime", src, "-o", out, "--key", f"{a}:{a + 6}")
    if op == "retime_speed":
        return _run("retime", src, "-o", out, "--speed", "0.5")
    if op == "mirror":
        return _run("edit", src, "-o", out, "--mirror")
    if op == "loop":
        t = played(src)[0]
        n = len(t)
        return _run("edit", src, "-o", out, "--loop", f"{int(t[n // 10])}:{int(t[n // 10 + n // 2])}")
    if op == "retarget":
        joint_map = _identity_map(tmp) if _is_rigify(src) else "cmu-rigify"
        return _run("retarget", src, "-o", out, "--to", RIGIFY, "--map", joint_map)
    raise AssertionError(op)


def _is_rigify(path) -> bool:
    return "thigh_L" in played(path)[2]


def _identity_map(tmp: Path) -> Path:
    """A Rigify -> Rigify map of the joints the shipped map drives."""
    shipped = json.loads((ROOT / "mocap2usd" / "maps" / "cmu-rigify.json").read_text())
    joints = {v: v for v in shipped["joints"].values()}
    path = tmp / "rigify-rigify.json"
    path.write_text(json.dumps({"joints": joints}))
    return path


LAYER_OPS = ["retime_key", "retime_speed", "mirror", "loop", "retarget"]


@pytest.mark.parametrize("op", LAYER_OPS)
@pytest.mark.parametrize("source", SOURCES)
def test_every_layer_command_takes_every_take(sources, tmp_path, source, op, capsys):
    """op(X) plays what op(flatten(X)) plays: the command saw X's composed motion."""
    src = source_of(sources, source)
    out = tmp_path / f"{source}.{op}.usdc"
    if (source, op) in REFUSED:
        assert operation(op, src, out, tmp_path) == 1
        assert REFUSED[(source, op)] in capsys.readouterr().err
        assert not out.exists()
        return
    assert operation(op, src, out, tmp_path) == 0
    assert _run("validate", out) == 0
    flat = flatten(src, tmp_path / f"{source}.flat.usdc")
    ref = tmp_path / f"{source}.flat.{op}.usdc"
    assert operation(op, flat, ref, tmp_path) == 0
    assert_same_play(out, ref)


@pytest.mark.parametrize("source", SOURCES)
def test_a_key_retime_of_any_take_shows_it_at_the_warped_time(sources, tmp_path, source):
    from mocap2usd.motion.timewarp import record_map
    from mocap2usd.usd.layering import layer_record
    src = source_of(sources, source)
    out = tmp_path / "k.usdc"
    assert operation("retime_key", src, out, tmp_path) == 0
    tmap = record_map(layer_record(out, "retime"))
    times, world, _n, _u, _m, height = played(out)
    stage = Usd.Stage.Open(str(src))
    want = joint_world(stage, [float(s) for s in tmap(times)])
    np.testing.assert_allclose(world[..., 3, :3], want[..., 3, :3], atol=TOL * height)


def _partner(name: str, names) -> str:
    """The joint on the other side: CMU's l/r prefix, Rigify's _L/_R; else itself."""
    for a, b in (("Left", "Right"), ("Right", "Left")):
        if a in name:
            other = name.replace(a, b)
            return other if other in names else name
    for a, b in (("_L", "_R"), ("_R", "_L")):
        if name.endswith(a) or f"{a}." in name or f"{a}_" in name:
            other = name.replace(a, b)
            return other if other in names else name
    if re.match(r"^[lr][a-z]", name):
        other = {"l": "r", "r": "l"}[name[0]] + name[1:]
        return other if other in names else name
    return name


@pytest.mark.parametrize("source", SOURCES)
def test_a_mirror_of_any_take_reflects_each_joints_partner(sources, tmp_path, source):
    src = source_of(sources, source)
    out = tmp_path / "m.usdc"
    assert operation("mirror", src, out, tmp_path) == 0
    axis = "xyz".index(json.loads(_inspect_json(out))["edit"]["mirror"]["axis"])
    times, world, names, _u, _m, height = played(out)
    _t, before, names_before, _u2, _m2, _h = played(src)
    index = {n: i for i, n in enumerate(names_before)}
    have = [i for i, n in enumerate(names) if _partner(n, index) in index]
    assert len(have) == len(names)
    pos = before[:, [index[_partner(names[i], index)] for i in have], 3, :3].copy()
    pos[..., axis] *= -1
    np.testing.assert_allclose(world[:, have, 3, :3], pos, atol=TOL * height)


@pytest.mark.parametrize("source", SOURCES)
def test_a_loop_of_any_take_comes_back_to_its_first_pose(sources, tmp_path, source):
    """Played twice, the second cycle's first frame is the first cycle's first pose (and a
    cycle holds each pose once, so its own last frame is not)."""
    src = source_of(sources, source)
    out = tmp_path / "l.usdc"
    stage = Usd.Stage.Open(str(src))
    t = np.arange(stage.GetStartTimeCode(), stage.GetEndTimeCode() + 0.5)
    n = len(t)
    assert _run("edit", src, "-o", out, "--loop",
                f"{int(t[n // 10])}:{int(t[n // 10 + n // 2])}", "--cycles", "2") == 0
    stage = Usd.Stage.Open(str(out))
    from usdeval import skeleton_query
    query = skeleton_query(stage)
    t0, t1 = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    period = (t1 - t0 + 1) / 2
    assert period == n // 2 + 1
    a = np.array(query.ComputeJointLocalTransforms(Usd.TimeCode(t0)))
    b = np.array(query.ComputeJointLocalTransforms(Usd.TimeCode(t0 + period)))
    np.testing.assert_allclose(a[:, :3, :3], b[:, :3, :3], atol=1e-4)


def _inspect_json(path) -> str:
    import contextlib
    import io
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["inspect", str(path), "--json"])
    assert rc == 0, buf.getvalue()[-2000:]
    return buf.getvalue()


def _y_up(points: np.ndarray, up: int) -> np.ndarray:
    """(..., 3) points of a ``up``-up world in a Y-up one (Z-up: -90° about X)."""
    return points if up == 1 else np.stack([points[..., 0], points[..., 2], -points[..., 1]],
                                           axis=-1)


@pytest.mark.parametrize("source", SOURCES)
def test_a_bvh_export_of_any_take_reads_back_upright(sources, tmp_path, source):
    src = source_of(sources, source)
    bvh = tmp_path / "x.bvh"
    assert _run("export", src, "-o", bvh) == 0
    back = tmp_path / "back.usdc"
    assert _run("convert", bvh, "-o", back) == 0
    times, world, names, up, mpu, height = played(src)
    t2, w2, n2, up2, mpu2, _h = played(back)
    assert up2 == 1 and len(t2) == len(times)
    index = {n.replace(" ", "_"): i for i, n in enumerate(n2)}
    common = [i for i, n in enumerate(names) if n.replace(" ", "_") in index]
    assert len(common) >= len(names) // 2
    want = _y_up(world[:, common, 3, :3], up) * mpu / mpu2
    got = w2[:, [index[names[i].replace(" ", "_")] for i in common], 3, :3]
    np.testing.assert_allclose(got, want, atol=TOL * height * mpu / mpu2)


@pytest.mark.parametrize("source", SOURCES)
def test_an_amc_export_of_any_acclaim_take_reads_back_or_is_refused(sources, tmp_path, source,
                                                                   capsys):
    src = source_of(sources, source)
    amc = tmp_path / "x.amc"
    rc = _run("export", src, "-o", amc, "--asf", SAMPLE_ASF)
    if (source, "export_amc") in REFUSED:
        assert rc == 2 and REFUSED[(source, "export_amc")] in capsys.readouterr().err
        assert not amc.exists()
        return
    assert rc == 0
    back = tmp_path / "back.usdc"
    fps = Usd.Stage.Open(str(src)).GetTimeCodesPerSecond()
    assert _run("convert", SAMPLE_ASF, amc, "-o", back, "--fps", fps) == 0
    times, world, names, up, mpu, height = played(src)
    t2, w2, n2, _up2, mpu2, _h = played(back)
    np.testing.assert_array_equal(t2, times)
    index = {n: i for i, n in enumerate(n2)}
    want = _y_up(world[..., 3, :3], up) * mpu / mpu2
    got = w2[:, [index[n] for n in names], 3, :3]
    np.testing.assert_allclose(got, want, atol=TOL * height * mpu / mpu2)


@pytest.mark.parametrize("source", SOURCES)
def test_inspect_preview_and_validate_take_every_take(sources, tmp_path, source):
    src = source_of(sources, source)
    info = json.loads(_inspect_json(src))
    times, _w, names, up, mpu, height = played(src)
    assert info["frames"] == len(times) and info["joints"] == len(names)
    assert info["figure_height_m"] == pytest.approx(height * mpu, rel=1e-6)
    assert info["up_axis"] == "XYZ"[up]
    assert _run("preview", src, "-o", tmp_path / "p.png", "--frames",
                f"{times[0]:g},{times[-1]:g}") == 0
    assert (tmp_path / "p.png").stat().st_size > 1000
    assert _run("validate", src) == 0


def test_a_chain_of_three_composes(sources, tmp_path):
    """convert -> retarget -> edit loop -> retime speed: each a layer over the last."""
    loop = tmp_path / "loop.usdc"
    assert operation("loop", sources["retarget"], loop, tmp_path) == 0
    slow = tmp_path / "slow.usdc"
    assert _run("retime", loop, "-o", slow, "--speed", "0.5") == 0
    assert _run("validate", slow) == 0
    assert _run("export", slow, "-o", tmp_path / "slow.bvh") == 0
    flat = flatten(loop, tmp_path / "loop.flat.usdc")
    ref = tmp_path / "ref.usdc"
    assert _run("retime", flat, "-o", ref, "--speed", "0.5") == 0
    assert_same_play(slow, ref)
    layers = [Sdf.Layer.FindOrOpen(str(p)) for p in (slow, loop)]
    assert [list(layer.subLayerPaths) for layer in layers] == [
        ["./loop.usdc"], ["../" + sources["retarget"].parent.name + "/retarget.usdc"]]


def test_export_of_a_z_up_take_is_upright_and_says_so(sources, tmp_path, capsys):
    out = tmp_path / "z.bvh"
    assert _run("export", sources["zup24"], "-o", out) == 0
    assert "Y-up" in capsys.readouterr().out
    assert _run("export", sources["zup24"], "-o", tmp_path / "zz.bvh", "--up-axis", "Z") == 0
    assert "Z-up" in capsys.readouterr().out
