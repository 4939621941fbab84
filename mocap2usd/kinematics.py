"""Forward kinematics in the Acclaim convention (numpy, vectorised over frames, float64).

Column vectors. For bone ``b`` with parent ``p``:

* ``C_b``: rotation of the bone's ``axis`` angles (letters give the order, fixed axes);
* ``M_b``: rotation of the bone's AMC values, its rotation dofs applied in order;
* ``G_b = G_p · C_b · M_b · C_b⁻¹`` (root: ``G_r = C_r · M_r · C_r⁻¹``, ``C_r`` from the
  root ``orientation`` in the root ``axis`` order);
* ``start_b = end_p`` (root: the AMC root translation, or the ASF ``position`` when the root
  has no translation dofs), ``end_b = start_b + (length_b + l) · G_b · direction_b``;
* the bone's own axis frame in the world is ``G_b · C_b``.

Non-root translation dofs (rare) move the bone's start by ``G_p · C_b · (tx, ty, tz)``.
Everything is in ASF units and the ASF world frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import Motion, Skeleton
from .rotations import axis_matrix, axis_quat, euler_matrix, matrix_to_quat, quat_multiply


@dataclass
class Pose:
    """FK result for F frames and B bones (ASF units, world frame).

    ``starts``/``ends``: (F, B, 3); ``world``: (F, B, 3, 3) the ``G_b``;
    ``axes``: (F, B, 3, 3) the bone axis frames ``G_b · C_b`` (columns x, y, z).
    """

    starts: np.ndarray
    ends: np.ndarray
    world: np.ndarray
    axes: np.ndarray


def axis_matrices(skeleton: Skeleton) -> np.ndarray:
    """(B, 3, 3) ``C_b`` for every bone (the root's from its orientation)."""
    return np.stack([euler_matrix(b.axis, b.axis_order) for b in skeleton.bones])


def axis_quats(skeleton: Skeleton) -> np.ndarray:
    """(B, 4) ``C_b`` as quaternions (x, y, z, w)."""
    return matrix_to_quat(axis_matrices(skeleton))


def _bone_dof(motion: Motion, b: int, dof: str):
    sl = motion.columns[b]
    for c in range(sl.start, sl.stop):
        if motion.channels[c][1] == dof:
            return motion.values[:, c]
    return None


def motion_matrices(motion: Motion) -> list:
    """Per bone, ``M_b`` as an (F, 3, 3) array, or None for a bone that never rotates."""
    out = []
    for b in range(len(motion.skeleton)):
        m = None
        for dof in motion.compose[b]:
            r = axis_matrix(dof[1], _bone_dof(motion, b, dof))
            m = r if m is None else r @ m
        out.append(m)
    return out


def motion_quats(motion: Motion) -> np.ndarray:
    """(F, B, 4) ``M_b`` as quaternions (x, y, z, w); identity for bones without rotation."""
    q = np.zeros((len(motion), len(motion.skeleton), 4))
    q[..., 3] = 1.0
    for b in range(len(motion.skeleton)):
        acc = None
        for dof in motion.compose[b]:
            r = axis_quat(dof[1], _bone_dof(motion, b, dof))
            acc = r if acc is None else quat_multiply(r, acc)
        if acc is not None:
            q[:, b] = acc
    return q


def root_translation(motion: Motion) -> np.ndarray:
    """(F, 3) root position: AMC tx/ty/tz where present, the ASF position otherwise."""
    pos = np.broadcast_to(motion.skeleton.root_position, (len(motion), 3)).copy()
    for i, dof in enumerate(("tx", "ty", "tz")):
        v = _bone_dof(motion, 0, dof)
        if v is not None:
            pos[:, i] = v
    return pos


def bone_offsets(motion: Motion) -> list:
    """Per bone, (F, 3) translation-dof values (tx, ty, tz) or None; the root is excluded."""
    out = [None]
    for b in range(1, len(motion.skeleton)):
        cols = [_bone_dof(motion, b, d) for d in ("tx", "ty", "tz")]
        if all(c is None for c in cols):
            out.append(None)
        else:
            out.append(np.stack([np.zeros(len(motion)) if c is None else c for c in cols], -1))
    return out


def forward_kinematics(motion: Motion) -> Pose:
    """Run FK over every frame of ``motion`` (its skeleton is ``motion.skeleton``)."""
    skel = motion.skeleton
    nf, nb = len(motion), len(skel)
    C = axis_matrices(skel)
    M = motion_matrices(motion)
    offsets = bone_offsets(motion)
    dirs = skel.directions
    lengths = skel.lengths
    world = np.empty((nf, nb, 3, 3))
    starts = np.empty((nf, nb, 3))
    ends = np.empty((nf, nb, 3))
    eye = np.broadcast_to(np.eye(3), (nf, 3, 3))
    for b, bone in enumerate(skel.bones):
        p = bone.parent
        g_parent = eye if p < 0 else world[:, p]
        if M[b] is None:
            world[:, b] = g_parent
        else:
            world[:, b] = g_parent @ (C[b] @ M[b] @ C[b].T)
        if p < 0:
            starts[:, b] = root_translation(motion)
        else:
            starts[:, b] = ends[:, p]
            if offsets[b] is not None:
                starts[:, b] += np.einsum("fij,fj->fi", g_parent @ C[b], offsets[b])
        length = lengths[b]
        stretch = _bone_dof(motion, b, "l")
        bone_vec = world[:, b] @ dirs[b]
        if stretch is None:
            ends[:, b] = starts[:, b] + length * bone_vec
        else:
            ends[:, b] = starts[:, b] + (length + stretch)[:, None] * bone_vec
    axes = world @ C[None]
    return Pose(starts=starts, ends=ends, world=world, axes=axes)
