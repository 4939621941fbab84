"""Author a UsdSkel take (SkelRoot, Skeleton, SkelAnimation, figure mesh) through the Sdf API.

Layout of a take layer (``<Take>`` is the layer's defaultPrim)::

    /<Take>                     SkelRoot, kind = component, extent per frame
    /<Take>/<Take>_Skeleton     Skeleton + SkelBindingAPI, skel:animationSource -> animation,
                                joints / jointNames / restTransforms / bindTransforms,
                                extent per frame
    /<Take>/<Take>_Animation    SkelAnimation: translations, rotations (time samples), scales
    /<Take>/<Take>_Figure       Mesh (purpose default, or as asked), rigidly skinned to the
                                bone joints

The take's name is in every prim name because consumers name what they import after the prim
(Blender: the armature, its action and the mesh), so two takes in one scene stay apart.

Gf matrices are written row-vector (the transpose of the column-vector arrays kinematics
computes); quaternion arrays are (x, y, z, w) in memory, as ``Vt.QuatfArray.FromNumpy``
expects (:mod:`mocap2usd.conventions`). Samples are written with ``layer.SetTimeSample``
inside one ``Sdf.ChangeBlock``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pxr import Kind, Sdf, UsdGeom, UsdSkel, Vt

from ..conventions import UP_AXIS
from ..motion.joints import JointLayout
from ..motion.kinematics import JointArrays
from .proxy import ProxyMesh

__all__ = ["Take", "write_take", "write_stage_metadata", "prim_names"]

# Figure purposes (options.PURPOSES): "default" shows everywhere (Blender imports it with its
# default settings); "proxy" shows in viewers but not renders, and Blender's importer skips
# it unless asked (import_proxy); "render" only in renders; "guide" only when asked.
_T = Sdf.ValueTypeNames


def prim_names(take: str) -> dict:
    """Names of the Skeleton, SkelAnimation and figure Mesh prims under ``/<take>``."""
    return {"skeleton": f"{take}_Skeleton", "animation": f"{take}_Animation",
            "figure": f"{take}_Figure"}


@dataclass
class Take:
    """Everything a take layer holds, in output units.

    ``times``: (F,) time codes (one per frame); ``joints``: the kinematics arrays;
    ``extents``: (F, 2, 3) float32 (min, max), the bounds padded for the proxy.
    """

    name: str
    layout: JointLayout
    times: np.ndarray
    joints: JointArrays
    extents: np.ndarray
    fps: float
    meters_per_unit: float
    proxy: ProxyMesh | None = None
    proxy_purpose: str = "default"
    up_axis: str = UP_AXIS
    custom_data: dict = field(default_factory=dict)
    documentation: str = ""


def write_stage_metadata(layer: Sdf.Layer, *, default_prim: str, fps: float, start: float,
                         end: float, meters_per_unit: float, up_axis: str = UP_AXIS,
                         frames_per_second: float | None = None) -> None:
    """The stage metadata every layer we write carries on its root (it is read only from
    the root layer): defaultPrim, timeCodesPerSecond and framesPerSecond (``fps`` unless
    ``frames_per_second`` differs), start/end time codes, upAxis, metersPerUnit."""
    layer.defaultPrim = default_prim
    layer.timeCodesPerSecond = float(fps)
    layer.framesPerSecond = float(fps if frames_per_second is None else frames_per_second)
    layer.startTimeCode = float(start)
    layer.endTimeCode = float(end)
    layer.pseudoRoot.SetInfo(UsdGeom.Tokens.upAxis, up_axis)
    layer.pseudoRoot.SetInfo(UsdGeom.Tokens.metersPerUnit, float(meters_per_unit))


def _attr(prim, name, type_name, value=None, uniform=False):
    spec = Sdf.AttributeSpec(prim, name, type_name,
                             Sdf.VariabilityUniform if uniform else Sdf.VariabilityVarying)
    if value is not None:
        spec.default = value
    return spec


def _rel(prim, name, target):
    # a schema relationship, not a custom one
    rel = Sdf.RelationshipSpec(prim, name, custom=False)
    rel.targetPathList.explicitItems = [target]
    return rel


def _apply_binding_api(prim):
    prim.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=["SkelBindingAPI"]))


def _gf(matrices: np.ndarray) -> Vt.Matrix4dArray:
    """Column-vector (N, 4, 4) transforms as a row-vector Gf array."""
    return Vt.Matrix4dArray.FromNumpy(np.ascontiguousarray(np.swapaxes(matrices, -1, -2)))


def write_take(layer: Sdf.Layer, take: Take) -> None:
    """Author ``take`` into an empty ``layer`` (the caller saves it)."""
    names = prim_names(take.name)
    root_path = Sdf.Path("/" + take.name)
    skel_path = root_path.AppendChild(names["skeleton"])
    anim_path = root_path.AppendChild(names["animation"])
    layout = take.layout
    arrays = take.joints
    joints = Vt.TokenArray(layout.paths)

    write_stage_metadata(layer, default_prim=take.name, fps=take.fps,
                         start=float(take.times[0]), end=float(take.times[-1]),
                         meters_per_unit=take.meters_per_unit, up_axis=take.up_axis)
    if take.documentation:
        layer.documentation = take.documentation
    if take.custom_data:
        layer.customLayerData = take.custom_data

    root = Sdf.PrimSpec(layer, take.name, Sdf.SpecifierDef, "SkelRoot")
    root.SetInfo("kind", Kind.Tokens.component)
    root_extent = _attr(root, UsdGeom.Tokens.extent, _T.Float3Array)

    skel = Sdf.PrimSpec(root, names["skeleton"], Sdf.SpecifierDef, "Skeleton")
    _apply_binding_api(skel)
    _attr(skel, UsdSkel.Tokens.joints, _T.TokenArray, joints, uniform=True)
    _attr(skel, UsdSkel.Tokens.jointNames, _T.TokenArray, Vt.TokenArray(layout.names),
          uniform=True)
    _attr(skel, UsdSkel.Tokens.restTransforms, _T.Matrix4dArray, _gf(arrays.rest),
          uniform=True)
    _attr(skel, UsdSkel.Tokens.bindTransforms, _T.Matrix4dArray, _gf(arrays.bind),
          uniform=True)
    skel_extent = _attr(skel, UsdGeom.Tokens.extent, _T.Float3Array)
    _rel(skel, UsdSkel.Tokens.skelAnimationSource, anim_path)

    anim = Sdf.PrimSpec(root, names["animation"], Sdf.SpecifierDef, "SkelAnimation")
    _attr(anim, UsdSkel.Tokens.joints, _T.TokenArray, joints, uniform=True)
    rot = _attr(anim, UsdSkel.Tokens.rotations, _T.QuatfArray)
    trans = _attr(anim, UsdSkel.Tokens.translations, _T.Float3Array)
    _attr(anim, UsdSkel.Tokens.scales, _T.Half3Array,
          Vt.Vec3hArray.FromNumpy(np.ones((len(layout), 3), dtype=np.float16)))

    if take.proxy is not None:
        _write_proxy(root, names["figure"], take.proxy, take.proxy_purpose, skel_path)

    times = take.times.tolist()
    rots, tr, ext = arrays.rotations, arrays.translations, take.extents
    q_from, v_from = Vt.QuatfArray.FromNumpy, Vt.Vec3fArray.FromNumpy
    set_sample = layer.SetTimeSample
    rp, tp, ep, sp = rot.path, trans.path, root_extent.path, skel_extent.path
    from .. import progress
    bar = progress.stage("writing", total=len(times))
    with Sdf.ChangeBlock():
        for a in range(0, len(times), 4096):       # a block between progress updates
            for f, t in enumerate(times[a:a + 4096], a):
                set_sample(rp, t, q_from(rots[f]))
                set_sample(tp, t, v_from(tr[f]))
                e = v_from(ext[f])
                set_sample(ep, t, e)
                set_sample(sp, t, e)
            bar.update(min(4096, len(times) - a))


def _write_proxy(root, name: str, mesh: ProxyMesh, purpose: str, skel_path):
    prim = Sdf.PrimSpec(root, name, Sdf.SpecifierDef, "Mesh")
    _apply_binding_api(prim)
    pts = mesh.points.astype(np.float32)
    _attr(prim, UsdGeom.Tokens.points, _T.Point3fArray, Vt.Vec3fArray.FromNumpy(pts))
    _attr(prim, UsdGeom.Tokens.faceVertexCounts, _T.IntArray,
          Vt.IntArray.FromNumpy(mesh.counts))
    _attr(prim, UsdGeom.Tokens.faceVertexIndices, _T.IntArray,
          Vt.IntArray.FromNumpy(mesh.indices))
    _attr(prim, UsdGeom.Tokens.extent, _T.Float3Array, Vt.Vec3fArray.FromNumpy(
        np.stack([pts.min(axis=0), pts.max(axis=0)]).astype(np.float32)))
    _attr(prim, UsdGeom.Tokens.purpose, _T.Token, purpose, uniform=True)
    _attr(prim, UsdGeom.Tokens.doubleSided, _T.Bool, True, uniform=True)
    _attr(prim, UsdGeom.Tokens.subdivisionScheme, _T.Token, UsdGeom.Tokens.none,
          uniform=True)
    color = _attr(prim, "primvars:displayColor", _T.Color3fArray,
                  Vt.Vec3fArray([(0.85, 0.55, 0.25)]))
    color.SetInfo(UsdGeom.Tokens.interpolation, UsdGeom.Tokens.constant)
    joints = np.asarray(mesh.joints, dtype=np.int32).reshape(len(pts), -1)
    weights = np.ones(joints.shape, dtype=np.float32) if mesh.weights is None else \
        np.asarray(mesh.weights, dtype=np.float32).reshape(joints.shape)
    idx = _attr(prim, UsdSkel.Tokens.primvarsSkelJointIndices, _T.IntArray,
                Vt.IntArray.FromNumpy(np.ascontiguousarray(joints.ravel())))
    wts = _attr(prim, UsdSkel.Tokens.primvarsSkelJointWeights, _T.FloatArray,
                Vt.FloatArray.FromNumpy(np.ascontiguousarray(weights.ravel())))
    for spec in (idx, wts):
        spec.SetInfo(UsdGeom.Tokens.interpolation, UsdGeom.Tokens.vertex)
        spec.SetInfo(UsdGeom.Tokens.elementSize, int(joints.shape[1]))
    geom = _attr(prim, UsdSkel.Tokens.primvarsSkelGeomBindTransform, _T.Matrix4d)
    geom.default = Vt.Matrix4dArray.FromNumpy(np.eye(4)[None])[0]
    _rel(prim, UsdSkel.Tokens.skelSkeleton, skel_path)
