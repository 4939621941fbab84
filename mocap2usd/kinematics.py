"""Forward kinematics in the Acclaim convention (numpy, vectorised over frames, float64).

Column vectors. For bone ``b`` with parent ``p``:

* ``C_b``: rotation of the bone's ``axis`` angles (letters give the order, fixed axes);
* ``M_b``: rotation of the bone's AMC values, its rotation dofs applied in order;
* ``G_b = G_p · C_b · M_b · C_b⁻¹`` (root: ``G_r = C_r · M_r · C_r⁻¹``, ``C_r`` from the
  root ``orientation`` in the root ``axis`` order);
* ``start_b = end_p`` (root: the AMC root translation, or the ASF ``position`` when the root
  has no translation dofs), ``end_b = start_b + (length_b + l) · G_b · direction_b``;
* the bone's own axis frame in the world is ``W_b = G_b · C_b``.

The joint frames of the USD take are the ``W_b``, so the computation runs on them directly:
``W_b = W_p · L_b`` with the local rotation ``L_b = C_p⁻¹ · C_b · M_b`` (root:
``L_r = C_r · M_r``), and the bone vector is ``W_b · (C_b⁻¹ · direction_b)``. This is the
same composition UsdSkel performs, and it avoids 3×3 products per frame.

Non-root translation dofs (rare) move the bone's start by ``G_p · C_b · (tx, ty, tz)``.
Everything is in ASF units and the ASF world frame; quaternions are (x, y, z, w).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import Motion, Skeleton
from .rotations import (axis_compose_cf, euler_matrix, matrix_to_quat, quat_conjugate,
                        quat_multiply, quat_multiply_cf, quat_rotate_cf, quat_to_matrix)


def axis_matrices(skeleton: Skeleton) -> np.ndarray:
    """(B, 3, 3) ``C_b`` for every bone (the root's from its orientation); read-only.

    Memoised on the skeleton (keyed on the axis values, so an edited bone is recomputed).
    """
    key = tuple((tuple(np.asarray(b.axis).tolist()), b.axis_order) for b in skeleton.bones)
    cached = skeleton.__dict__.get("_axis_matrices")
    if cached is None or cached[0] != key:
        c = np.stack([euler_matrix(b.axis, b.axis_order) for b in skeleton.bones])
        c.flags.writeable = False
        cached = (key, c)
        skeleton.__dict__["_axis_matrices"] = cached
    return cached[1]


def _bone_dof(motion: Motion, b: int, dof: str):
    """(F,) values of a dof, or None when the bone does not carry it."""
    c = motion.column(b, dof)
    return None if c is None else motion.values[:, c]


def _motion_quats_cf(motion: Motion) -> np.ndarray:
    """(B, 4, F) ``M_b`` as component-first quaternions."""
    nf, nb = len(motion), len(motion.skeleton)
    half = 0.5 * motion.values.T                  # (C, F), one pass for every channel
    sin, cos = np.sin(half), np.cos(half)
    column = {ch: c for c, ch in enumerate(motion.channels)}
    q = np.zeros((nb, 4, nf))
    q[:, 3] = 1.0
    for b in range(nb):
        dofs = motion.compose[b]
        if dofs:
            cols = [column[(b, d)] for d in dofs]
            q[b] = axis_compose_cf("".join(d[1] for d in dofs), sin[cols], cos[cols])
    return q


def _local_quats_cf(motion: Motion) -> np.ndarray:
    """(B, 4, F) joint-local rotations, component-first."""
    pre = rest_local_quats(motion.skeleton)                       # (B, 4): C_p⁻¹ · C_b
    return quat_multiply_cf(pre.T[:, :, None], np.moveaxis(_motion_quats_cf(motion), 1, 0)
                 ).transpose(1, 0, 2)


def rest_local_quats(skeleton: Skeleton) -> np.ndarray:
    """(B, 4) local rotations of the zero pose (``M_b = I``)."""
    cq = matrix_to_quat(axis_matrices(skeleton))
    parents = skeleton.parents
    inv_parent = np.where(parents[:, None] >= 0, quat_conjugate(cq[np.maximum(parents, 0)]),
                          np.array([0.0, 0.0, 0.0, 1.0]))
    return quat_multiply(inv_parent, cq)


def local_directions(skeleton: Skeleton) -> np.ndarray:
    """(B, 3) bone directions in the bone's own axis frame: ``C_b⁻¹ · direction_b``."""
    c = axis_matrices(skeleton)
    return np.einsum("bji,bj->bi", c, skeleton.directions)


def root_translation(motion: Motion) -> np.ndarray:
    """(F, 3) root position: AMC tx/ty/tz where present, the ASF position otherwise."""
    pos = np.broadcast_to(motion.skeleton.root_position, (len(motion), 3)).copy()
    for i, dof in enumerate(("tx", "ty", "tz")):
        v = _bone_dof(motion, 0, dof)
        if v is not None:
            pos[:, i] = v
    return pos


def bone_lengths(motion: Motion) -> list:
    """Per bone, its length: a float, or (F,) when the bone has an ``l`` dof."""
    out = []
    for b, length in enumerate(motion.skeleton.lengths):
        stretch = _bone_dof(motion, b, "l")
        out.append(float(length) if stretch is None else length + stretch)
    return out


def bone_offsets(motion: Motion) -> list:
    """Per bone, (F, 3) tx/ty/tz dof values in the bone's axis frame, or None (root: None)."""
    out = [None]
    for b in range(1, len(motion.skeleton)):
        cols = [_bone_dof(motion, b, d) for d in ("tx", "ty", "tz")]
        if all(c is None for c in cols):
            out.append(None)
        else:
            out.append(np.stack([np.zeros(len(motion)) if c is None else c for c in cols], -1))
    return out


@dataclass
class Pose:
    """FK result for F frames and B bones (ASF units, ASF world frame).

    ``starts``/``ends``: (F, B, 3). ``joint_world``: (F, B, 4) quaternions (x, y, z, w) of
    the bone axis frames ``W_b = G_b · C_b``. ``axes`` gives them as (F, B, 3, 3) matrices
    (columns are the frame's x, y, z), ``world`` the ``G_b``. ``local`` is the (F, B, 4)
    joint-local rotations the frames were composed from. The arrays are views of
    component-first storage, so they are not C-contiguous.
    """

    starts: np.ndarray
    ends: np.ndarray
    joint_world: np.ndarray
    local: np.ndarray
    skeleton: Skeleton

    @property
    def axes(self) -> np.ndarray:
        return quat_to_matrix(self.joint_world)

    @property
    def world(self) -> np.ndarray:
        return self.axes @ np.swapaxes(axis_matrices(self.skeleton), -1, -2)[None]


def forward_kinematics(motion: Motion) -> Pose:
    """Run FK over every frame of ``motion`` (its skeleton is ``motion.skeleton``)."""
    skel = motion.skeleton
    nf, nb = len(motion), len(skel)
    local = _local_quats_cf(motion)                      # (B, 4, F)
    dirs = local_directions(skel)
    lengths = bone_lengths(motion)
    offsets = bone_offsets(motion)
    pre = rest_local_quats(skel)
    world = np.empty((nb, 4, nf))
    starts = np.empty((nb, 3, nf))
    ends = np.empty((nb, 3, nf))
    for b, bone in enumerate(skel.bones):
        p = bone.parent
        if p < 0:
            world[b] = local[b]
            starts[b] = root_translation(motion).T
        else:
            world[b] = quat_multiply_cf(world[p], local[b])
            starts[b] = ends[p]
            if offsets[b] is not None:
                # G_p · C_b = W_p · (C_p⁻¹ · C_b)
                frame = quat_multiply_cf(world[p], pre[b][:, None])
                starts[b] += quat_rotate_cf(frame, offsets[b].T)
        length = lengths[b]
        if np.ndim(length) == 0 and length == 0.0:
            ends[b] = starts[b]
        else:
            vec = quat_rotate_cf(world[b], np.broadcast_to(dirs[b][:, None], (3, nf)))
            ends[b] = starts[b] + np.reshape(length, (1, -1)) * vec
    return Pose(starts=starts.transpose(2, 0, 1), ends=ends.transpose(2, 0, 1),
                joint_world=world.transpose(2, 0, 1), local=local.transpose(2, 0, 1),
                skeleton=skel)
