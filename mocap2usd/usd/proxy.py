"""The take's figure mesh: a bone-shaped bipyramid per bone, rigidly bound to the bone's
joint (:func:`proxy_mesh`), or the source's own skinned mesh where it has one (an FBX's,
:func:`figure_mesh`).

Points are in skeleton space at the bind pose, in output units. The mesh is what a viewer
shows of a take by default (the Skeleton's own bones are guides).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..motion.joints import JointLayout
from ..read.model import Skeleton

__all__ = ["ProxyMesh", "proxy_mesh", "figure_mesh"]

#: Bipyramid radius as a fraction of the bone length, and where along the bone it is widest.
RADIUS = 0.12
WIDEST = 0.2


@dataclass
class ProxyMesh:
    """``points`` (V, 3) float64, ``counts`` (P,) and ``indices`` (sum of counts,) int32
    polygons, ``joints`` (V,) int32 joint index per vertex (weight 1) or (V, K) with
    ``weights`` (V, K) (K influences a vertex), ``radius`` how far a point can be from the
    joints that move it (to pad extents)."""

    points: np.ndarray
    counts: np.ndarray
    indices: np.ndarray
    joints: np.ndarray
    radius: float
    weights: np.ndarray | None = None


def figure_mesh(points, counts, indices, joints, weights, bind: np.ndarray) -> ProxyMesh:
    """A skinned mesh as the take's figure: ``points`` (V, 3) in skeleton space at the bind
    pose, ``joints``/``weights`` (V, K) USD joint indices and weights, ``bind`` (J, 4, 4) the
    joints' bind transforms. Its radius is the farthest any point lies from a joint that
    moves it (a bound on how far it can be from the joints in any pose)."""
    points = np.asarray(points, dtype=np.float64)
    joints = np.asarray(joints, dtype=np.int32)
    weights = np.asarray(weights, dtype=np.float64)
    reach = np.linalg.norm(points[:, None, :] - bind[joints, :3, 3], axis=-1)
    radius = float(np.where(weights > 0, reach, 0.0).max(initial=0.0))
    return ProxyMesh(points=points, counts=np.asarray(counts, dtype=np.int32),
                     indices=np.asarray(indices, dtype=np.int32), joints=joints,
                     radius=radius, weights=weights)


def proxy_mesh(skel: Skeleton, layout: JointLayout, bind: np.ndarray) -> ProxyMesh:
    """The proxy mesh of a take whose column-vector bind transforms are ``bind`` (J, 4, 4)."""
    points, counts, indices, joints = [], [], [], []
    radius = 0.0
    first_child = {}
    for k in range(len(layout) - 1, -1, -1):
        first_child[int(layout.parents[k])] = k
    position = bind[:, :3, 3]
    for j in range(len(layout)):
        if layout.tip[j]:
            continue
        b = int(layout.bone[j])
        start = position[j]
        if skel.bones[b].length <= 0 or j not in first_child:
            continue
        # the bone's end: any child joint's bind position (all sit at the bone's end)
        end = position[first_child[j]]
        vec = end - start
        length = float(np.linalg.norm(vec))
        if length <= 0:
            continue
        d = vec / length
        helper = np.eye(3)[np.argmin(np.abs(d))]
        u = np.cross(d, helper)
        u /= np.linalg.norm(u)
        v = np.cross(d, u)
        r = RADIUS * length
        radius = max(radius, r)
        ring = [start + WIDEST * vec + r * (np.cos(a) * u + np.sin(a) * v)
                for a in np.arange(4) * (np.pi / 2)]
        base = len(points)
        points.extend([start, end] + ring)
        joints.extend([j] * 6)
        for i in range(4):
            a, c = base + 2 + i, base + 2 + (i + 1) % 4
            counts.extend([3, 3])
            indices.extend([base, c, a, base + 1, a, c])
    return ProxyMesh(points=np.array(points, dtype=np.float64).reshape(-1, 3),
                     counts=np.array(counts, dtype=np.int32),
                     indices=np.array(indices, dtype=np.int32),
                     joints=np.array(joints, dtype=np.int32), radius=radius)
