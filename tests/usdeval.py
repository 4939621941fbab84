"""Test helpers: a written take evaluated through UsdSkel, as any consumer would, the
plain references the tests compare against, and a character asset to retarget onto."""

from __future__ import annotations

import numpy as np
from pxr import Usd, UsdGeom, UsdSkel, UsdUtils, Vt


def skeleton_query(stage):
    prim = next(p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))
    cache = UsdSkel.Cache()
    root = UsdSkel.Root(prim.GetParent())
    if root:
        cache.Populate(root, Usd.TraverseInstanceProxies())
    return cache.GetSkelQuery(UsdSkel.Skeleton(prim))


def joint_world(stage, times):
    """(T, J, 4, 4) joint world matrices (row-vector) at ``times``, warnings captured."""
    query = skeleton_query(stage)
    out = []
    delegate = UsdUtils.CoalescingDiagnosticDelegate()
    for t in times:
        mats = query.ComputeJointWorldTransforms(UsdGeom.XformCache(Usd.TimeCode(t)))
        out.append(np.array(mats))
    diags = delegate.TakeUncoalescedDiagnostics()
    assert not diags, [d.GetCommentary() for d in diags]
    arr = np.stack(out)
    assert arr.shape[1] == len(query.GetJointOrder())
    return arr


def joint_names(stage):
    prim = next(p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))
    return list(UsdSkel.Skeleton(prim).GetJointNamesAttr().Get())


def expected_joint_axes(axes, start, end, orient: str) -> np.ndarray:
    """The joint frame (columns x, y, z) a bone should have, from an independent FK's bone
    ``axes`` (columns: its ASF axis frame), ``start`` and ``end`` alone: with
    ``orient="asf"`` the axes; with ``"bone"`` +Y along start -> end and X the ASF X
    projected across the bone (for a bone along X: Z the ASF Z); no bone: the ASF axes."""
    axes = np.asarray(axes, dtype=np.float64)
    v = np.asarray(end, dtype=np.float64) - np.asarray(start, dtype=np.float64)
    if orient == "asf" or not np.linalg.norm(v) > 0:
        return axes
    y = v / np.linalg.norm(v)
    x = axes[:, 0] - (axes[:, 0] @ y) * y
    if np.linalg.norm(x) > 1e-6:
        x /= np.linalg.norm(x)
        z = np.cross(x, y)
    else:
        z = axes[:, 2] - (axes[:, 2] @ y) * y
        z /= np.linalg.norm(z)
        x = np.cross(y, z)
    return np.stack([x, y, z], axis=1)


def plain_rotation(axis: str, deg: float) -> np.ndarray:
    """The 3x3 rotation by ``deg`` degrees about ``axis`` (x, y or z), written out."""
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis.lower()]


def write_character(path, joints, rest, bind, up_axis, meters_per_unit):
    """A character asset at ``path``: SkelRoot ``/Hero`` (the default prim) holding the
    Skeleton ``/Hero/Rig`` (SkelBindingAPI applied) with ``joints`` (paths), ``rest`` and
    ``bind`` (Gf matrices), no animation."""
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, up_axis)
    UsdGeom.SetStageMetersPerUnit(stage, meters_per_unit)
    root = UsdSkel.Root.Define(stage, "/Hero")
    stage.SetDefaultPrim(root.GetPrim())
    rig = UsdSkel.Skeleton.Define(stage, "/Hero/Rig")
    UsdSkel.BindingAPI.Apply(rig.GetPrim())
    rig.CreateJointsAttr(Vt.TokenArray(list(joints)))
    rig.CreateRestTransformsAttr(Vt.Matrix4dArray(list(rest)))
    rig.CreateBindTransformsAttr(Vt.Matrix4dArray(list(bind)))
    stage.Save()
    return path
