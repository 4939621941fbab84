"""Evaluate a written take through UsdSkel, as any consumer would."""

from __future__ import annotations

import numpy as np
from pxr import Usd, UsdGeom, UsdSkel, UsdUtils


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
