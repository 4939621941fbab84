"""convert: the written take, evaluated by UsdSkel, matches the reference figures."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom

import mocap2usd
from mocap2usd.commands.convert import convert

from conftest import module_scope, PAIRS, SHARED_TAKES, SAMPLE_AMC, SAMPLE_ASF, SAMPLE_FRAMES, data_path, reference_for
from usdeval import expected_joint_axes, joint_names, joint_world

CM_PER_UNIT = 0.0254 / 0.45 * 100       # CMU units in centimetres


def _compare_with_reference(stage, ref, first_frame, scale, orient="bone"):
    names = joint_names(stage)
    idx = sorted(int(i) for i in ref["frames"])
    world = joint_world(stage, [first_frame + i for i in idx])
    pos = world[:, :, 3, :3]
    height = None
    worst_pos = worst_rot = 0.0
    for k, i in enumerate(idx):
        bones = ref["frames"][str(i)]
        pts = np.array([b["end"] for b in bones.values()] + [b["start"] for b in bones.values()])
        height = height or float(np.ptp(pts[:, 1])) * scale
        for name, b in bones.items():
            j = names.index(name)
            worst_pos = max(worst_pos, np.abs(pos[k, j] - np.array(b["start"]) * scale).max())
            # row-vector matrix: its upper 3x3 is the transpose of the column-vector rotation
            expected = expected_joint_axes(b["axes"], b["start"], b["end"], orient)
            worst_rot = max(worst_rot, np.abs(world[k, j, :3, :3].T - expected).max())
            tip = name + "_end"
            if tip in names:
                worst_pos = max(worst_pos, np.abs(pos[k, names.index(tip)] -
                                                  np.array(b["end"]) * scale).max())
                # a tip joint carries its bone's frame
                worst_rot = max(worst_rot, np.abs(world[k, names.index(tip), :3, :3].T -
                                                  expected).max())
    return worst_pos / height, worst_rot


@pytest.mark.parametrize("orient", ["bone", "asf"])
@pytest.mark.parametrize("asf,amc,frames", PAIRS, ids=[p[1].split("/")[1][:-4] for p in PAIRS])
def test_usdskel_evaluation_matches_reference(tmp_path, asf, amc, frames, orient):
    ref = reference_for(asf, amc)
    assert ref is not None, "every shared take has a reference"
    out = tmp_path / "take.usdc"
    result = convert(data_path(asf), data_path(amc), out, joint_orient=orient)
    assert result.frames == frames == ref["frame_count"]
    stage = Usd.Stage.Open(str(out))
    rel_pos, rot = _compare_with_reference(stage, ref, result.first_frame, CM_PER_UNIT, orient)
    assert rel_pos <= 1e-5, rel_pos
    assert rot <= 1e-5, rot


WALKS = {"walk-sample": (SAMPLE_ASF, SAMPLE_AMC, "walk", SAMPLE_FRAMES),
         "07_05-walk": (*SHARED_TAKES["07_05-walk"], "take_07_05_walk", 517)}


@pytest.fixture(scope=module_scope, params=list(WALKS))
def walk(request, tmp_path_factory):
    """(output, result, facts): a walk converted with the defaults, with the facts its
    tests check, known independently of the code under test."""
    asf, amc, name, frames = WALKS[request.param]
    if request.param != "walk-sample":
        asf, amc = data_path(asf), data_path(amc)
    out = tmp_path_factory.mktemp("walk") / "walk.usda"
    result = convert(asf, amc, out)
    return out, result, {"asf": asf, "amc": amc, "name": name, "frames": frames}


def test_stage_metadata_and_time(walk):
    out, result, facts = walk
    stage = Usd.Stage.Open(str(out))
    assert UsdGeom.GetStageUpAxis(stage) == "Y"
    assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(0.01)
    assert stage.GetTimeCodesPerSecond() == 120 and stage.GetFramesPerSecond() == 120
    assert stage.GetStartTimeCode() == 1 and stage.GetEndTimeCode() == facts["frames"]
    root = stage.GetDefaultPrim()
    assert root.GetTypeName() == "SkelRoot" and root.GetName() == facts["name"]
    assert Usd.ModelAPI(root).GetKind() == "component"


def test_animation_has_all_three_attributes_and_binding(walk):
    out, _, facts = walk
    stage = Usd.Stage.Open(str(out))
    from pxr import UsdSkel
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath(f"/{facts['name']}/{facts['name']}_Skeleton"))
    assert skel.GetPrim().HasAPI(UsdSkel.BindingAPI)
    anim_path = UsdSkel.BindingAPI(skel).GetAnimationSourceRel().GetTargets()[0]
    anim = UsdSkel.Animation(stage.GetPrimAtPath(anim_path))
    n = len(skel.GetJointsAttr().Get())
    assert n == 31 + 7            # 31 bones and 7 leaf tips
    assert len(anim.GetRotationsAttr().GetTimeSamples()) == facts["frames"]
    assert len(anim.GetTranslationsAttr().GetTimeSamples()) == facts["frames"]
    assert len(anim.GetScalesAttr().Get()) == n
    q = np.array(anim.GetRotationsAttr().Get(200))
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1, atol=1e-6)


def test_joint_rotation_is_the_bone_dofs_in_its_own_axes(walk, tmp_path):
    """A joint's local rotation is C_parent⁻¹ · C_b · M_b in the ASF frames: with a parent
    of the same axis frame (ltibia under lfemur, both axis 0 0 20) it is exactly the
    captured rx. Bone frames turn both bones (they point along -Y) 180° about X, so it
    stays the same rotation about +X."""
    out, _, facts = walk
    asf_frames = tmp_path / "asf.usda"
    convert(facts["asf"], facts["amc"], asf_frames, joint_orient="asf")
    from pxr import UsdSkel, Gf
    # frame 1's ltibia value, read from the AMC text itself (07_05: 43.9106)
    lines = Path(facts["amc"]).read_text(encoding="latin-1").split("\n")
    first = next(i for i, ln in enumerate(lines) if ln.strip() == "1")
    rx = float(next(ln for ln in lines[first:] if ln.split()[0] == "ltibia").split()[1])
    for path in (out, asf_frames):
        stage = Usd.Stage.Open(str(path))
        anim = UsdSkel.Animation(stage.GetPrimAtPath(
            f"/{facts['name']}/{facts['name']}_Animation"))
        joints = list(anim.GetJointsAttr().Get())
        j = [i for i, p in enumerate(joints) if p.endswith("/ltibia")][0]
        q = anim.GetRotationsAttr().Get(1)[j]
        angle = Gf.Rotation(Gf.Quatd(q.GetReal(), Gf.Vec3d(q.GetImaginary()))).Decompose(
            Gf.Vec3d.XAxis(), Gf.Vec3d.YAxis(), Gf.Vec3d.ZAxis())
        np.testing.assert_allclose(angle, [rx, 0, 0], atol=1e-4, err_msg=path.name)


def test_extent_bounds_every_joint_at_every_frame(walk):
    out, _, facts = walk
    stage = Usd.Stage.Open(str(out))
    times = list(range(1, facts["frames"] + 1, 37))
    pos = joint_world(stage, times)[:, :, 3, :3]
    root = stage.GetDefaultPrim()
    skel = stage.GetPrimAtPath(root.GetPath().AppendChild(root.GetName() + "_Skeleton"))
    for k, t in enumerate(times):
        for prim in (root, skel):
            lo, hi = np.array(prim.GetAttribute("extent").Get(t))
            assert (pos[k] >= lo - 1e-3).all() and (pos[k] <= hi + 1e-3).all()


def test_provenance_records_sources_and_units(walk):
    out, _, facts = walk
    data = Sdf.Layer.FindOrOpen(str(out)).customLayerData["mocap2usd"]
    src = Path(facts["amc"])
    assert data["amc"] == src.name
    assert data["amc_sha256"] == hashlib.sha256(src.read_bytes()).hexdigest()
    assert data["fps"] == 120 and data["units"] == "cm"
    assert data["source_meters_per_unit"] == pytest.approx(0.0254 / 0.45)
    assert data["amc_first_frame"] == 1 and data["missing_policy"] == "error"
    assert data["version"] == mocap2usd.__version__


@pytest.mark.parametrize("ext", [".usda", ".usdc", ".usd", ".usdz"])
def test_every_format_evaluates_the_same(tmp_path, ext):
    asf, amc = SAMPLE_ASF, SAMPLE_AMC
    base = tmp_path / "base.usdc"
    convert(asf, amc, base)
    other = tmp_path / f"run{ext}"
    convert(asf, amc, other)
    times = [1, 50, SAMPLE_FRAMES]
    a = joint_world(Usd.Stage.Open(str(base)), times)
    b = joint_world(Usd.Stage.Open(str(other)), times)
    np.testing.assert_allclose(a, b, atol=1e-9)
    if ext == ".usdz":
        assert other.read_bytes()[:2] == b"PK"
    if ext == ".usd":
        assert other.read_bytes()[:8] == b"PXR-USDC"


def test_units_and_meters_per_unit_override(tmp_path):
    asf, amc = SAMPLE_ASF, SAMPLE_AMC                  # :units length 0.45, like CMU
    cm = convert(asf, amc, tmp_path / "cm.usdc")
    m = convert(asf, amc, tmp_path / "m.usdc", units="m")
    mm = convert(asf, amc, tmp_path / "mm.usdc", units="mm")
    assert (cm.meters_per_unit, m.meters_per_unit, mm.meters_per_unit) == (0.01, 1.0, 0.001)
    assert UsdGeom.GetStageMetersPerUnit(Usd.Stage.Open(str(tmp_path / "mm.usdc"))) == 0.001
    pmm = joint_world(Usd.Stage.Open(str(tmp_path / "mm.usdc")), [20])[0, :, 3, :3]
    src = convert(asf, amc, tmp_path / "src.usdc", units="source")
    over = convert(asf, amc, tmp_path / "over.usdc", units="m", meters_per_unit=0.01)
    pa = joint_world(Usd.Stage.Open(str(tmp_path / "cm.usdc")), [20])[0, :, 3, :3]
    pm = joint_world(Usd.Stage.Open(str(tmp_path / "m.usdc")), [20])[0, :, 3, :3]
    ps = joint_world(Usd.Stage.Open(str(tmp_path / "src.usdc")), [20])[0, :, 3, :3]
    po = joint_world(Usd.Stage.Open(str(tmp_path / "over.usdc")), [20])[0, :, 3, :3]
    np.testing.assert_allclose(pa / 100, pm, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(pa * 10, pmm, rtol=1e-6, atol=1e-3)
    np.testing.assert_allclose(ps * CM_PER_UNIT, pa, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(po, ps * 0.01, rtol=1e-6, atol=1e-7)
    assert src.meters_per_unit == pytest.approx(0.0254 / 0.45)
    assert UsdGeom.GetStageMetersPerUnit(Usd.Stage.Open(str(tmp_path / "m.usdc"))) == 1.0
    assert any("tall" in w for w in over.warnings)     # 0.28 m figure: suspicious
    assert not cm.warnings and not m.warnings and not mm.warnings


def test_fps_sets_time_codes_per_second(tmp_path):
    out = tmp_path / "a.usda"
    convert(SAMPLE_ASF, SAMPLE_AMC, out, fps=30)
    stage = Usd.Stage.Open(str(out))
    assert stage.GetTimeCodesPerSecond() == 30 and stage.GetFramesPerSecond() == 30


def test_refuses_to_overwrite_without_force(tmp_path):
    from mocap2usd import ConversionError
    asf, amc = SAMPLE_ASF, SAMPLE_AMC
    out = tmp_path / "z.usda"
    out.write_text("keep me")
    with pytest.raises(ConversionError, match="force=True"):
        convert(asf, amc, out)
    assert out.read_text() == "keep me"
    convert(asf, amc, out, force=True)
    assert out.read_text().startswith("#usda")


def test_bad_input_leaves_no_output(tmp_path):
    src = SAMPLE_AMC.read_text().split("\n")
    at = [i for i, ln in enumerate(src) if ln.startswith("lfemur ")][20]
    src[at] = "lfemur 1 2"
    bad = tmp_path / "bad.amc"
    bad.write_text("\n".join(src))
    with pytest.raises(mocap2usd.ParseError) as e:
        convert(SAMPLE_ASF, bad, tmp_path / "x.usdc")
    assert e.value.line == at + 1
    assert list(tmp_path.iterdir()) == [bad]


def test_odd_names_become_valid_unique_joint_paths(tmp_path):
    from variants import TINY_AMC, TINY_ASF
    asf_text = TINY_ASF.replace("name head", "name 1head").replace(
        "spine head", "spine 1head").replace("name marker", "name l-hip.L")
    asf_text = asf_text.replace("root spine marker", "root spine l-hip.L")
    asf = tmp_path / "odd.asf"
    asf.write_text(asf_text)
    amc = tmp_path / "odd.amc"
    amc.write_text(TINY_AMC.replace("head", "1head"))
    out = tmp_path / "odd take ü.usda"
    convert(asf, amc, out, meters_per_unit=0.5)
    stage = Usd.Stage.Open(str(out))
    names = joint_names(stage)
    assert "1head" in names and "l-hip.L" in names and "1head_end" in names
    from mocap2usd.usd.validate import validate_file
    assert not [f for f in validate_file(out) if f.is_error]
    world = joint_world(stage, [1, 2])
    assert np.isfinite(world).all()


def test_proxy_mesh_is_skinned_rigidly_to_the_bones(walk):
    """Skinning the proxy's bind-pose points with UsdSkel's own skinning transforms puts
    each bone shape's first vertex on its joint at every frame."""
    from pxr import UsdSkel
    out, _, facts = walk
    stage = Usd.Stage.Open(str(out))
    mesh = stage.GetPrimAtPath(f"/{facts['name']}/{facts['name']}_Figure")
    assert mesh.IsA(UsdGeom.Mesh)
    assert UsdGeom.Imageable(mesh).GetPurposeAttr().Get() == "default"   # shown everywhere
    binding = UsdSkel.BindingAPI(mesh)
    assert binding.GetSkeletonRel().GetTargets() == [Sdf.Path(f"/{facts['name']}/{facts['name']}_Skeleton")]
    idx = np.array(binding.GetJointIndicesPrimvar().Get())
    pts = np.array(UsdGeom.Mesh(mesh).GetPointsAttr().Get())
    from usdeval import skeleton_query
    query = skeleton_query(stage)
    for t in (1, 200, facts["frames"]):
        skin = np.array(query.ComputeSkinningTransforms(Usd.TimeCode(t)))
        world = joint_world(stage, [t])[0]
        homo = np.c_[pts, np.ones(len(pts))]
        skinned = np.einsum("vi,vij->vj", homo, skin[idx])[:, :3]
        firsts = np.arange(0, len(pts), 6)         # each bone shape starts at its joint
        np.testing.assert_allclose(skinned[firsts], world[idx[firsts], 3, :3], atol=1e-3)


def test_usdskel_skinning_query_deforms_the_proxy_with_the_bones(walk):
    """UsdSkel's own skinning (the path usdview takes): the proxy is recognised as skinned
    by the skeleton, one influence per point, and its skinned points follow the joints."""
    from pxr import UsdSkel, Vt
    out, _, _facts = walk
    stage = Usd.Stage.Open(str(out))
    root = UsdSkel.Root(stage.GetDefaultPrim())
    cache = UsdSkel.Cache()
    cache.Populate(root, Usd.TraverseInstanceProxies())
    bindings = cache.ComputeSkelBindings(root, Usd.TraverseInstanceProxies())
    assert len(bindings) == 1
    skinning = bindings[0].GetSkinningTargets()
    assert [q.GetPrim().GetName() for q in skinning] == [root.GetPrim().GetName() + "_Figure"]
    query = skinning[0]
    assert query.HasJointInfluences() and query.GetNumInfluencesPerComponent() == 1
    assert query.GetInterpolation() == "vertex"
    skel_query = bindings[0].GetSkeleton()
    skel_query = cache.GetSkelQuery(skel_query)
    pts0 = UsdGeom.Mesh(query.GetPrim()).GetPointsAttr().Get()
    idx = np.array(query.GetJointIndicesPrimvar().Get())
    for t in (1, 200):
        xforms = skel_query.ComputeSkinningTransforms(Usd.TimeCode(t))
        pts = Vt.Vec3fArray(pts0)
        assert query.ComputeSkinnedPoints(xforms, pts, Usd.TimeCode(t))
        world = joint_world(stage, [t])[0]
        firsts = np.arange(0, len(pts), 6)
        np.testing.assert_allclose(np.array(pts)[firsts], world[idx[firsts], 3, :3], atol=1e-3)


def test_no_proxy_leaves_the_mesh_out(tmp_path):
    out = tmp_path / "np.usda"
    convert(SAMPLE_ASF, SAMPLE_AMC, out, proxy=False)
    stage = Usd.Stage.Open(str(out))
    assert not [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]


def test_extent_is_the_joints_bounds_padded_by_the_figures_radius(walk):
    """Two-sided: the extent is exactly the box of the evaluated joints, grown by the
    figure's widest bipyramid (0.12 of the longest bone, from the ASF itself)."""
    from mocap2usd import read_asf
    out, result, facts = walk
    stage = Usd.Stage.Open(str(out))
    skel = read_asf(facts["asf"])
    pad = 0.12 * max(b.length for b in skel.bones) * CM_PER_UNIT
    times = list(range(1, facts["frames"] + 1, 23))
    pos = joint_world(stage, times)[:, :, 3, :3]
    root = stage.GetDefaultPrim()
    for k, t in enumerate(times):
        lo, hi = np.array(root.GetAttribute("extent").Get(t))
        np.testing.assert_allclose(lo, pos[k].min(axis=0) - pad, atol=1e-3)
        np.testing.assert_allclose(hi, pos[k].max(axis=0) + pad, atol=1e-3)


def _schema_mismatches(stage):
    """(prim, attribute, what) for every authored attribute whose type or variability is
    not what its prim's schema defines (UsdGeom/UsdSkel read them by the definition)."""
    reg = Usd.SchemaRegistry()
    out = []
    for prim in stage.Traverse():
        definition = reg.FindConcretePrimDefinition(prim.GetTypeName())
        if definition is None:
            continue
        for attr in prim.GetAttributes():
            if not attr.HasAuthoredValue() and not attr.GetNumTimeSamples():
                continue
            want = definition.GetAttributeDefinition(attr.GetName())
            if not want:
                continue                       # a primvar or custom attribute
            # the authored spec's own (the composed attribute reports the definition's)
            spec = attr.GetPropertyStack(Usd.TimeCode.Default())[0]
            for what, got, expected in (("type", spec.typeName, want.GetTypeName()),
                                        ("variability", spec.variability,
                                         want.GetVariability()),
                                        ("custom", spec.custom, False)):
                if got != expected:
                    out.append((prim.GetName(), attr.GetName(), what, str(got)))
        for rel in prim.GetRelationships():
            if not rel.HasAuthoredTargets():
                continue
            spec = rel.GetPropertyStack(Usd.TimeCode.Default())[0]
            # a schema relationship authored as custom is another property to consumers
            if spec.custom:
                out.append((prim.GetName(), rel.GetName(), "custom", "True"))
    return out


def test_every_authored_attribute_has_its_schemas_type_and_variability(walk):
    out, _, _facts = walk
    assert _schema_mismatches(Usd.Stage.Open(str(out))) == []


def test_the_figure_mesh_is_a_closed_solid_of_triangles_around_the_bones(walk):
    from pxr import UsdSkel
    out, _, facts = walk
    stage = Usd.Stage.Open(str(out))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath(f"/{facts['name']}/{facts['name']}_Figure"))
    pts = np.array(mesh.GetPointsAttr().Get())
    counts = np.array(mesh.GetFaceVertexCountsAttr().Get())
    idx = np.array(mesh.GetFaceVertexIndicesAttr().Get())
    bones = len(pts) // 6
    assert len(pts) == 6 * bones and bones >= 20
    assert (counts == 3).all() and len(counts) == 8 * bones and len(idx) == 3 * len(counts)
    assert idx.min() == 0 and idx.max() == len(pts) - 1
    # closed: every edge is shared by exactly two triangles, walked in opposite directions
    tri = idx.reshape(-1, 3)
    edges = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    assert len({tuple(e) for e in edges.tolist()}) == len(edges)
    assert {tuple(e) for e in edges.tolist()} == {tuple(e[::-1]) for e in edges.tolist()}
    np.testing.assert_array_equal(np.array(mesh.GetExtentAttr().Get()),
                                  [pts.min(axis=0), pts.max(axis=0)])
    assert mesh.GetDoubleSidedAttr().Get() is True
    assert mesh.GetSubdivisionSchemeAttr().Get() == "none"       # facets, not a smooth blob
    color = mesh.GetDisplayColorPrimvar()
    assert color.GetInterpolation() == "constant"
    np.testing.assert_allclose(np.array(color.Get()), [[0.85, 0.55, 0.25]], rtol=1e-6)
    binding = UsdSkel.BindingAPI(mesh)
    weights = binding.GetJointWeightsPrimvar()
    assert weights.GetInterpolation() == "vertex" and weights.GetElementSize() == 1
    assert (np.array(weights.Get()) == 1).all() and len(weights.Get()) == len(pts)
    assert binding.GetJointIndicesPrimvar().GetElementSize() == 1
    assert np.array_equal(np.array(binding.GetGeomBindTransformAttr().Get()), np.eye(4))


@pytest.mark.parametrize("purpose", ["proxy", "render", "guide"])
def test_the_figure_purpose_is_the_one_asked_for(tmp_path, purpose):
    out = tmp_path / "p.usda"
    convert(SAMPLE_ASF, SAMPLE_AMC, out, proxy_purpose=purpose)
    stage = Usd.Stage.Open(str(out))
    mesh = next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    assert UsdGeom.Imageable(mesh).GetPurposeAttr().Get() == purpose
    assert _schema_mismatches(stage) == []


def test_stage_metadata_keeps_a_frame_rate_other_than_the_time_code_rate():
    from pxr import Sdf
    from mocap2usd.usd.author import write_stage_metadata
    layer = Sdf.Layer.CreateAnonymous(".usda")
    write_stage_metadata(layer, default_prim="T", fps=120, frames_per_second=24, start=1,
                         end=9, meters_per_unit=0.01, up_axis="Z")
    assert (layer.timeCodesPerSecond, layer.framesPerSecond) == (120, 24)
    assert (layer.startTimeCode, layer.endTimeCode, layer.defaultPrim) == (1, 9, "T")
    assert layer.pseudoRoot.GetInfo("upAxis") == "Z"
    assert layer.pseudoRoot.GetInfo("metersPerUnit") == 0.01
    write_stage_metadata(layer, default_prim="T", fps=30, start=1, end=9,
                         meters_per_unit=1.0)
    assert (layer.timeCodesPerSecond, layer.framesPerSecond) == (30, 30)
    assert layer.pseudoRoot.GetInfo("upAxis") == "Y"
