"""Placing a take in a shot's world: up axis, ground and origin, as one rigid transform.

``world' = T + Q · world`` for every joint at every frame, applied where it is exact for
UsdSkel: to the root joint's local transform (animation and rest), so the bind pose, the
figure, extents and every evaluated joint move together, and no transform is left for a
consumer to ignore (a SkelAnimation cannot be transformed). ``Q`` is the identity for a Y-up
stage and +90° about X for a Z-up one (the figure stands along +Z: (x, y, z) -> (x, −z, y)).
``T`` lifts the lowest joint over the whole take to height 0 (``ground``) and moves the
first frame's root to the origin of the ground plane (``origin``). Output units; column
vectors; quaternions (x, y, z, w).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .joints import JointLayout
from .kinematics import JointArrays, compose_transforms
from ..options import UP_AXES  # noqa: F401  (re-exported)
from .rotations import axis_quat, quat_multiply, quat_rotate, quat_to_matrix

__all__ = ["place", "up_index", "turn_to_up_axis", "UP_AXES"]


def up_index(up_axis: str) -> int:
    """Index of the up axis in (x, y, z)."""
    return "XYZ".index(up_axis)


def turn_to_up_axis(up_axis: str) -> np.ndarray:
    """Quaternion from the ASF Y-up world to a world with ``up_axis`` up."""
    return axis_quat("x", np.pi / 2) if up_axis == "Z" else np.array([0.0, 0.0, 0.0, 1.0])


def place(arrays: JointArrays, layout: JointLayout, *, up_axis: str = "Y",
          ground: bool = False, origin: bool = False) -> tuple:
    """(moved JointArrays, record): the take turned to ``up_axis`` and, optionally, moved
    onto the ground and to the origin. The record says what was done (``translation`` is
    ``T`` in output units), for the provenance."""
    q = turn_to_up_axis(up_axis)
    m = quat_to_matrix(q)
    root = int(np.flatnonzero(layout.parents < 0)[0])
    # bounds: Q is a signed permutation, so a turned box is a box
    corners = np.einsum("ij,fkj->fki", m, arrays.bounds)
    bounds = np.stack([corners.min(axis=1), corners.max(axis=1)], axis=1)
    root_path = quat_rotate(q, arrays.translations[:, root].astype(np.float64))
    t = np.zeros(3)
    u = up_index(up_axis)
    if ground:
        t[u] = -float(bounds[:, 0, u].min())
    if origin:
        for h in (i for i in range(3) if i != u):
            t[h] = -float(root_path[0, h])
    record = {"up_axis": up_axis, "ground": bool(ground), "origin": bool(origin),
              "translation": [float(v) for v in t]}
    if up_axis == "Y" and not t.any():
        return arrays, record
    rotations = arrays.rotations.copy()
    rotations[:, root] = quat_multiply(q, rotations[:, root].astype(np.float64))
    translations = arrays.translations.copy()
    translations[:, root] = root_path + t
    rest = arrays.rest.copy()
    lift = np.eye(4)
    lift[:3, :3] = m
    lift[:3, 3] = t
    rest[root] = lift @ rest[root]
    return replace(arrays, rotations=rotations, translations=translations,
                   bounds=bounds + t, rest=rest, bind=compose_transforms(rest, layout.parents),
                   up_axis=up_axis), record
