"""Author a UsdSkel take (SkelRoot, Skeleton, SkelAnimation, proxy mesh) through the Sdf API.

Layout of a take layer (``<Take>`` is the layer's defaultPrim)::

    /<Take>              SkelRoot, kind = component, extent per frame
    /<Take>/Skeleton     Skeleton + SkelBindingAPI, skel:animationSource -> Animation,
                         joints / jointNames / restTransforms / bindTransforms, extent per frame
    /<Take>/Animation    SkelAnimation: translations, rotations (time samples), scales
    /<Take>/Proxy        Mesh, purpose = proxy, rigidly skinned to the bone joints

Joints: one per ASF bone at the point it rotates about (the root at the root translation),
oriented like the bone's ASF axis frame, plus a ``<bone>_end`` tip joint per leaf bone.
Conventions: Gf matrices are row-vector (translation in row 3); quaternion arrays are
(x, y, z, w) in memory as ``Vt.QuatfArray.FromNumpy`` expects.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np
from pxr import Sdf, Usd, UsdSkel, Vt

from .kinematics import (bone_lengths, bone_offsets, forward_kinematics, local_directions,
                         rest_local_quats, root_translation)
from .errors import ConversionError
from .model import Motion, Skeleton
from .rotations import quat_rotate_cf, quat_to_matrix, sign_continuous_cf

SKELETON = "Skeleton"
ANIMATION = "Animation"
PROXY = "Proxy"


def make_identifier(name: str, prefix: str = "j_") -> str:
    """A valid USD identifier for ``name`` (invalid characters become ``_``)."""
    ident = re.sub(r"[^A-Za-z0-9_]", "_", name)
    if not ident or ident[0].isdigit():
        ident = prefix + ident
    return ident


@dataclass
class JointLayout:
    """UsdSkel joints of a skeleton, parent-first.

    ``paths``: joint path tokens; ``names``: original ASF names (tips ``<bone>_end``);
    ``parents``: (J,) indices, -1 for the root; ``bone``: (J,) the ASF bone each joint
    belongs to; ``tip``: (J,) True for the tip joints; ``of_bone``: bone index -> joint index.
    """

    paths: list
    names: list
    parents: np.ndarray
    bone: np.ndarray
    tip: np.ndarray
    of_bone: np.ndarray

    def __len__(self):
        return len(self.paths)


def joint_layout(skeleton: Skeleton) -> JointLayout:
    leaves = set(skeleton.leaves)
    paths, names, parents, bone, tip = [], [], [], [], []
    of_bone = np.full(len(skeleton), -1, dtype=np.int64)
    used = {}                  # parent path -> identifiers taken under it

    def add(name, parent_joint, b, is_tip):
        parent_path = paths[parent_joint] if parent_joint >= 0 else ""
        taken = used.setdefault(parent_path, set())
        ident = make_identifier(name)
        base, n = ident, 1
        while ident in taken:
            n += 1
            ident = f"{base}_{n}"
        taken.add(ident)
        paths.append(f"{parent_path}/{ident}" if parent_path else ident)
        names.append(name)
        parents.append(parent_joint)
        bone.append(b)
        tip.append(is_tip)
        return len(paths) - 1

    for b, bn in enumerate(skeleton.bones):
        j = add(bn.name, -1 if bn.parent < 0 else int(of_bone[bn.parent]), b, False)
        of_bone[b] = j
        if b in leaves and bn.length > 0:
            add(bn.name + "_end", j, b, True)
    return JointLayout(paths=paths, names=names, parents=np.array(parents, dtype=np.int64),
                       bone=np.array(bone, dtype=np.int64), tip=np.array(tip, dtype=bool),
                       of_bone=of_bone)


def _matrices(rot_xyzw, trans) -> np.ndarray:
    """(N, 4, 4) row-vector Gf-style matrices from rotations and translations."""
    m = np.zeros(rot_xyzw.shape[:-1] + (4, 4))
    m[..., :3, :3] = np.swapaxes(quat_to_matrix(rot_xyzw), -1, -2)
    m[..., 3, :3] = trans
    m[..., 3, 3] = 1.0
    return m


def compose_world(local: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """World matrices from joint-local row-vector matrices: ``world = local · world_parent``."""
    world = np.empty_like(local)
    for j, p in enumerate(parents):
        world[j] = local[j] if p < 0 else local[j] @ world[p]
    return world


@dataclass
class Take:
    """Everything a take layer holds, as arrays in output units.

    ``rotations``: (F, J, 4) float32 (x, y, z, w), unit and sign-continuous per joint;
    ``translations``: (F, J, 3) float32; ``extents``: (F, 2, 3) float32 (min, max);
    ``rest``/``bind``: (J, 4, 4) float64 row-vector matrices (local / skeleton space);
    ``times``: (F,) time codes (the AMC frame numbers).
    """

    name: str
    layout: JointLayout
    times: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray
    extents: np.ndarray
    rest: np.ndarray
    bind: np.ndarray
    fps: float
    meters_per_unit: float
    proxy: dict | None = None
    custom_data: dict = field(default_factory=dict)
    documentation: str = ""


def _joint_translations(motion: Motion, layout: JointLayout, skeleton: Skeleton):
    """(F, J, 3) joint-local translations in ASF units."""
    nf = len(motion)
    dirs = local_directions(skeleton)
    lengths = bone_lengths(motion)
    offsets = bone_offsets(motion)
    pre = rest_local_quats(skeleton)
    out = np.zeros((nf, len(layout), 3))
    for j in range(len(layout)):
        b = int(layout.bone[j])
        if layout.tip[j]:
            out[:, j] = np.reshape(lengths[b], (-1, 1)) * dirs[b]
            continue
        p = skeleton.bones[b].parent
        if p < 0:
            out[:, j] = root_translation(motion)
            continue
        out[:, j] = np.reshape(lengths[p], (-1, 1)) * dirs[p]
        if offsets[b] is not None:
            out[:, j] += quat_rotate_cf(np.broadcast_to(pre[b][:, None], (4, nf)), offsets[b].T).T
    return out


def build_take(motion: Motion, *, name: str, scale: float, fps: float,
               meters_per_unit: float, proxy: bool = True, chunk: int = 20000) -> Take:
    """Joint arrays of a whole take; FK runs in chunks of frames to bound memory.

    ``scale`` converts ASF units to output units (positions and translations).
    """
    skel = motion.skeleton
    layout = joint_layout(skel)
    nf, nj = len(motion), len(layout)
    bone_joint = ~layout.tip
    bones = layout.bone[bone_joint]
    rot_cf = np.zeros((nj, 4, nf))                 # component-first: contiguous over time
    rot_cf[:, 3] = 1.0
    translations = np.empty((nf, nj, 3), dtype=np.float32)
    lo = np.empty((3, nf))
    hi = np.empty((3, nf))
    for a in range(0, nf, chunk):
        b = min(a + chunk, nf)
        part = motion.slice(a, b)
        pose = forward_kinematics(part)
        # Pose arrays are (F, B, ...) views of (B, ..., F) storage: go back to it
        rot_cf[bone_joint, :, a:b] = pose.local.transpose(1, 2, 0)[bones]
        translations[a:b] = _joint_translations(part, layout, skel) * scale
        starts, ends = pose.starts.transpose(1, 2, 0), pose.ends.transpose(1, 2, 0)
        lo[:, a:b] = np.minimum(starts.min(axis=0), ends.min(axis=0)) * scale
        hi[:, a:b] = np.maximum(starts.max(axis=0), ends.max(axis=0)) * scale
    rotations = np.ascontiguousarray(
        sign_continuous_cf(rot_cf).transpose(2, 0, 1), dtype=np.float32)
    lo, hi = lo.T, hi.T

    # rest pose: M = I, the root at the ASF position
    rest_rot = np.zeros((nj, 4))
    rest_rot[..., 3] = 1.0
    rest_rot[bone_joint] = rest_local_quats(skel)[bones]
    zero = motion.zero_pose()
    rest_trans = _joint_translations(zero, layout, skel)[0] * scale
    rest = _matrices(rest_rot, rest_trans)
    bind = compose_world(rest, layout.parents)

    mesh = None
    pad = 0.0
    if proxy:
        mesh = proxy_mesh(skel, layout, bind)
        pad = mesh["radius"]
    extents = np.stack([lo - pad, hi + pad], axis=1).astype(np.float32)
    return Take(name=name, layout=layout, times=motion.frames.astype(np.float64),
                rotations=rotations, translations=translations, extents=extents, rest=rest,
                bind=bind, fps=fps, meters_per_unit=meters_per_unit, proxy=mesh)


def proxy_mesh(skel: Skeleton, layout: JointLayout, bind: np.ndarray) -> dict:
    """A bone-shaped bipyramid per bone with length, rigidly bound to the bone's joint.

    Points are in skeleton space at the bind pose. Returns points (V, 3), counts, indices,
    joint indices (V,) and the largest radius (for padding extents).
    """
    points, counts, indices, joints = [], [], [], []
    radius = 0.0
    first_child = {}
    for k in range(len(layout) - 1, -1, -1):
        first_child[int(layout.parents[k])] = k
    for j in range(len(layout)):
        if layout.tip[j]:
            continue
        b = int(layout.bone[j])
        start = bind[j, 3, :3]
        if skel.bones[b].length <= 0 or j not in first_child:
            continue
        # the bone's end: any child joint's bind position (all sit at the bone's end)
        end = bind[first_child[j], 3, :3]
        vec = end - start
        length = float(np.linalg.norm(vec))
        if length <= 0:
            continue
        d = vec / length
        helper = np.eye(3)[np.argmin(np.abs(d))]
        u = np.cross(d, helper)
        u /= np.linalg.norm(u)
        v = np.cross(d, u)
        r = 0.12 * length
        radius = max(radius, r)
        ring = [start + 0.2 * vec + r * (np.cos(a) * u + np.sin(a) * v)
                for a in np.arange(4) * (np.pi / 2)]
        base = len(points)
        points.extend([start, end] + ring)
        joints.extend([j] * 6)
        for i in range(4):
            a, c = base + 2 + i, base + 2 + (i + 1) % 4
            counts.extend([3, 3])
            indices.extend([base, c, a, base + 1, a, c])
    pts = np.array(points, dtype=np.float64).reshape(-1, 3)
    return {"points": pts, "counts": np.array(counts, dtype=np.int32),
            "indices": np.array(indices, dtype=np.int32),
            "joints": np.array(joints, dtype=np.int32), "radius": radius}


# --- reading a take back ---------------------------------------------------------------------

def find_take(stage: Usd.Stage):
    """(SkelRoot prim, Skeleton prim, SkelAnimation prim or None) of the stage's take."""
    root = stage.GetDefaultPrim()
    if not root or not root.IsA(UsdSkel.Root):
        root = next((p for p in stage.Traverse() if p.IsA(UsdSkel.Root)), None)
    if root is None:
        raise ConversionError(f"{stage.GetRootLayer().identifier}: no SkelRoot on the stage; "
                              f"is this a take?")
    skel = next((p for p in Usd.PrimRange(root) if p.IsA(UsdSkel.Skeleton)), None)
    if skel is None:
        raise ConversionError(f"{root.GetPath()}: the SkelRoot holds no Skeleton")
    anim = UsdSkel.BindingAPI(skel).GetInheritedAnimationSource()
    return root, skel, (anim.GetPrim() if anim else None)


def animated_attributes(root: Usd.Prim) -> list:
    """Every attribute under ``root`` that has time samples (the ones a bake must cover)."""
    out = []
    for prim in Usd.PrimRange(root):
        for attr in prim.GetAttributes():
            if attr.GetNumTimeSamples() > 0:
                out.append(attr)
    return out


# --- writing -------------------------------------------------------------------------------

def _attr(prim, name, type_name, value=None, uniform=False):
    spec = Sdf.AttributeSpec(prim, name, type_name,
                             Sdf.VariabilityUniform if uniform else Sdf.VariabilityVarying)
    if value is not None:
        spec.default = value
    return spec


def _rel(prim, name, target):
    rel = Sdf.RelationshipSpec(prim, name)
    rel.targetPathList.explicitItems = [target]
    return rel


def _apply_binding_api(prim):
    prim.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=["SkelBindingAPI"]))


def write_take(layer: Sdf.Layer, take: Take) -> None:
    """Author ``take`` into an empty ``layer`` (the caller saves it)."""
    T = Sdf.ValueTypeNames
    root_path = Sdf.Path("/" + take.name)
    skel_path = root_path.AppendChild(SKELETON)
    anim_path = root_path.AppendChild(ANIMATION)
    layout = take.layout
    joints = Vt.TokenArray(layout.paths)

    layer.defaultPrim = take.name
    layer.timeCodesPerSecond = take.fps
    layer.framesPerSecond = take.fps
    layer.startTimeCode = float(take.times[0])
    layer.endTimeCode = float(take.times[-1])
    layer.pseudoRoot.SetInfo("upAxis", "Y")
    layer.pseudoRoot.SetInfo("metersPerUnit", float(take.meters_per_unit))
    if take.documentation:
        layer.documentation = take.documentation
    if take.custom_data:
        layer.customLayerData = take.custom_data

    root = Sdf.PrimSpec(layer, take.name, Sdf.SpecifierDef, "SkelRoot")
    root.SetInfo("kind", "component")
    root_extent = _attr(root, "extent", T.Float3Array)

    skel = Sdf.PrimSpec(root, SKELETON, Sdf.SpecifierDef, "Skeleton")
    _apply_binding_api(skel)
    _attr(skel, "joints", T.TokenArray, joints, uniform=True)
    _attr(skel, "jointNames", T.TokenArray, Vt.TokenArray(layout.names), uniform=True)
    _attr(skel, "restTransforms", T.Matrix4dArray,
          Vt.Matrix4dArray.FromNumpy(np.ascontiguousarray(take.rest)), uniform=True)
    _attr(skel, "bindTransforms", T.Matrix4dArray,
          Vt.Matrix4dArray.FromNumpy(np.ascontiguousarray(take.bind)), uniform=True)
    skel_extent = _attr(skel, "extent", T.Float3Array)
    _rel(skel, "skel:animationSource", anim_path)

    anim = Sdf.PrimSpec(root, ANIMATION, Sdf.SpecifierDef, "SkelAnimation")
    _attr(anim, "joints", T.TokenArray, joints, uniform=True)
    rot = _attr(anim, "rotations", T.QuatfArray)
    trans = _attr(anim, "translations", T.Float3Array)
    _attr(anim, "scales", T.Half3Array,
          Vt.Vec3hArray.FromNumpy(np.ones((len(layout), 3), dtype=np.float16)))

    if take.proxy is not None:
        _write_proxy(root, take.proxy, skel_path)

    times = take.times.tolist()
    rots, tr, ext = take.rotations, take.translations, take.extents
    q_from, v_from = Vt.QuatfArray.FromNumpy, Vt.Vec3fArray.FromNumpy
    set_sample = layer.SetTimeSample
    rp, tp, ep, sp = rot.path, trans.path, root_extent.path, skel_extent.path
    with Sdf.ChangeBlock():
        for f, t in enumerate(times):
            set_sample(rp, t, q_from(rots[f]))
            set_sample(tp, t, v_from(tr[f]))
            e = v_from(ext[f])
            set_sample(ep, t, e)
            set_sample(sp, t, e)


def _write_proxy(root, mesh, skel_path):
    T = Sdf.ValueTypeNames
    prim = Sdf.PrimSpec(root, PROXY, Sdf.SpecifierDef, "Mesh")
    _apply_binding_api(prim)
    pts = mesh["points"].astype(np.float32)
    _attr(prim, "points", T.Point3fArray, Vt.Vec3fArray.FromNumpy(pts))
    _attr(prim, "faceVertexCounts", T.IntArray, Vt.IntArray.FromNumpy(mesh["counts"]))
    _attr(prim, "faceVertexIndices", T.IntArray, Vt.IntArray.FromNumpy(mesh["indices"]))
    _attr(prim, "extent", T.Float3Array, Vt.Vec3fArray.FromNumpy(
        np.stack([pts.min(axis=0), pts.max(axis=0)]).astype(np.float32)))
    _attr(prim, "purpose", T.Token, "proxy", uniform=True)
    _attr(prim, "doubleSided", T.Bool, True, uniform=True)
    _attr(prim, "subdivisionScheme", T.Token, "none", uniform=True)
    color = _attr(prim, "primvars:displayColor", T.Color3fArray,
                  Vt.Vec3fArray([(0.85, 0.55, 0.25)]))
    color.SetInfo("interpolation", "constant")
    idx = _attr(prim, "primvars:skel:jointIndices", T.IntArray,
                Vt.IntArray.FromNumpy(mesh["joints"]))
    wts = _attr(prim, "primvars:skel:jointWeights", T.FloatArray,
                Vt.FloatArray.FromNumpy(np.ones(len(mesh["joints"]), dtype=np.float32)))
    for spec in (idx, wts):
        spec.SetInfo("interpolation", "vertex")
        spec.SetInfo("elementSize", 1)
    _attr(prim, "primvars:skel:geomBindTransform", T.Matrix4d, None)
    prim.attributes["primvars:skel:geomBindTransform"].default = \
        Vt.Matrix4dArray.FromNumpy(np.eye(4)[None])[0]
    _rel(prim, "skel:skeleton", skel_path)
