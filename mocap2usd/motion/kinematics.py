"""Forward kinematics in the Acclaim convention, and every joint array a take needs.

Column vectors, ASF units, ASF world frame, radians, quaternions (x, y, z, w)
(:mod:`mocap2usd.conventions`). For bone ``b`` with parent ``p``:

* ``C_b``: rotation of the bone's ``axis`` angles (letters give the order, fixed axes);
* ``M_b``: rotation of the bone's AMC values, its rotation dofs applied in order;
* ``G_b = G_p · C_b · M_b · C_b⁻¹`` (root: ``G_r = C_r · M_r · C_r⁻¹``, ``C_r`` from the
  root ``orientation`` in the root ``axis`` order);
* ``start_b = end_p`` (root: the AMC root translation, or the ASF ``position`` when the root
  has no translation dofs), ``end_b = start_b + (length_b + l) · G_b · direction_b``;
* the bone's own axis frame in the world is ``W_b = G_b · C_b``.

The joint frames of a take are the ``W_b``, so the computation runs on them directly:
``W_b = W_p · L_b`` with the local rotation ``L_b = C_p⁻¹ · C_b · M_b`` (root:
``L_r = C_r · M_r``), and the bone vector is ``W_b · (C_b⁻¹ · direction_b)``: the same
composition UsdSkel performs. Non-root translation dofs (rare) move the bone's start by
``G_p · C_b · (tx, ty, tz)``.

Public results are batch-first (:class:`Pose`, :class:`JointArrays`). The hot loop runs on
private component-first arrays, ``(4, F)`` per bone, so each component is contiguous over
frames; they never leave this module.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .joints import JointLayout
from ..read.model import Motion, Skeleton
from ..options import JOINT_ORIENTS
from .rotations import (AXIS_INDEX, axis_compose_cf as _axis_compose_cf, euler_matrix, matrix_to_quat, quat_conjugate,
                        quat_multiply, quat_rotate, quat_to_matrix, sign_continuous_block)

__all__ = ["Pose", "JointArrays", "forward_kinematics", "joint_arrays", "axis_matrices",
           "rest_local_quats", "local_directions", "root_translation", "joint_frames",
           "compose_transforms", "homogeneous", "affine_inverse", "world_transforms",
           "world_positions",
           "JOINT_ORIENTS"]

#: Below this, a vector is taken as parallel to an axis (the frame falls back to another).
_PARALLEL = 1e-6


# --- component-first quaternion arithmetic (private: the FK hot loop) -----------------------

def _multiply_cf(a, b):
    """Hamilton product of component-first quaternions: a, b shaped (4, ...)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    out = np.empty((4,) + np.broadcast_shapes(np.shape(ax), np.shape(bx)))
    out[0] = aw * bx + ax * bw + ay * bz - az * by
    out[1] = aw * by - ax * bz + ay * bw + az * bx
    out[2] = aw * bz + ax * by - ay * bx + az * bw
    out[3] = aw * bw - ax * bx - ay * by - az * bz
    return out


def _rotate_cf(q, v):
    """Rotate component-first vectors v (3, ...) by quaternions q (4, ...)."""
    x, y, z, w = q
    vx, vy, vz = v
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    out = np.empty((3,) + np.broadcast_shapes(np.shape(x), np.shape(vx)))
    out[0] = vx + w * tx + (y * tz - z * ty)
    out[1] = vy + w * ty + (z * tx - x * tz)
    out[2] = vz + w * tz + (x * ty - y * tx)
    return out


# --- per-skeleton quantities -------------------------------------------------------------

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


def rest_local_quats(skeleton: Skeleton) -> np.ndarray:
    """(B, 4) local rotations of the zero pose (``M_b = I``): ``C_p⁻¹ · C_b``."""
    cq = matrix_to_quat(axis_matrices(skeleton))
    parents = skeleton.parents
    inv_parent = np.where(parents[:, None] >= 0, quat_conjugate(cq[np.maximum(parents, 0)]),
                          np.array([0.0, 0.0, 0.0, 1.0]))
    return quat_multiply(inv_parent, cq)


def local_directions(skeleton: Skeleton) -> np.ndarray:
    """(B, 3) bone directions in the bone's own axis frame: ``C_b⁻¹ · direction_b``."""
    c = axis_matrices(skeleton)
    return np.einsum("bji,bj->bi", c, skeleton.directions)


def joint_frames(skeleton: Skeleton, orient: str = "bone") -> np.ndarray:
    """(B, 4) quaternions ``R_b`` (x, y, z, w): a joint's frame is ``W_b · R_b``.

    ``"asf"``: identity, the ASF axis frame. ``"bone"``: +Y runs along the bone, towards its
    end (``R_b · e_y = C_b⁻¹ · direction_b``); the twist about it keeps the frame's X axis as
    close as possible to the ASF frame's X (X is the ASF X projected onto the plane across
    the bone), or, for a bone along X, Z as close as possible to the ASF Z. The root and
    bones of length 0 have no bone to point along and keep the ASF axis frame, unless the
    bone has an ``aim`` (a BVH joint with several children: their mean offset). A bone along
    −Y (most CMU limbs) thus turns 180° about X: rx dofs stay rotations about +X.
    """
    if orient not in JOINT_ORIENTS:
        raise ValueError(f"orient must be one of {', '.join(JOINT_ORIENTS)}, not {orient!r}")
    nb = len(skeleton)
    out = np.zeros((nb, 4))
    out[:, 3] = 1.0
    if orient == "asf":
        return out
    dirs = local_directions(skeleton)
    lengths = skeleton.lengths
    eye = np.eye(3)
    c_axes = axis_matrices(skeleton)
    for b in range(1, nb):
        d = dirs[b]
        aim = skeleton.bones[b].aim
        if not lengths[b] > 0 and aim is not None and np.linalg.norm(aim) > 0:
            d = c_axes[b].T @ np.asarray(aim, dtype=np.float64)   # in the bone's axes
        elif not lengths[b] > 0 or not np.linalg.norm(d) > 0:
            continue
        y = d / np.linalg.norm(d)
        x = eye[0] - (eye[0] @ y) * y
        if np.linalg.norm(x) > _PARALLEL:
            x /= np.linalg.norm(x)
            z = np.cross(x, y)
        else:                                   # the bone runs along ±X: keep Z closest
            z = eye[2] - (eye[2] @ y) * y
            z /= np.linalg.norm(z)
            x = np.cross(y, z)
        out[b] = matrix_to_quat(np.stack([x, y, z], axis=1))
    return out


# --- per-take quantities -----------------------------------------------------------------

def _bone_dof(motion: Motion, b: int, dof: str):
    """(F,) values of a dof, or None when the bone does not carry it."""
    c = motion.column(b, dof)
    return None if c is None else motion.values[:, c]


def root_translation(motion: Motion) -> np.ndarray:
    """(F, 3) root position: AMC tx/ty/tz where present, the ASF position otherwise."""
    pos = np.broadcast_to(motion.skeleton.root_position, (len(motion), 3)).copy()
    for i, dof in enumerate(("tx", "ty", "tz")):
        v = _bone_dof(motion, 0, dof)
        if v is not None:
            pos[:, i] = v
    return pos


def _bone_lengths(motion: Motion) -> list:
    """Per bone, its length: a float, or (F,) when the bone has an ``l`` dof."""
    out = []
    for b, length in enumerate(motion.skeleton.lengths):
        stretch = _bone_dof(motion, b, "l")
        out.append(float(length) if stretch is None else length + stretch)
    return out


def _bone_offsets_cf(motion: Motion) -> list:
    """Per bone, (3, F) tx/ty/tz dof values in the bone's axis frame, or None (root: None)."""
    out = [None]
    zeros = np.zeros(len(motion))
    for b in range(1, len(motion.skeleton)):
        cols = [_bone_dof(motion, b, d) for d in ("tx", "ty", "tz")]
        out.append(None if all(c is None for c in cols) else
                   np.stack([zeros if c is None else c for c in cols]))
    return out


def _motion_quats_cf(motion: Motion) -> np.ndarray:
    """(B, 4, F) ``M_b`` as component-first quaternions."""
    nf, nb = len(motion), len(motion.skeleton)
    column = {ch: c for c, ch in enumerate(motion.channels)}
    # the rotation channels alone (a BVH-style take's offsets are channels too), one pass
    turning = [column[(b, d)] for b in range(nb) for d in motion.compose[b]]
    at = {c: k for k, c in enumerate(turning)}
    half = 0.5 * motion.values[:, turning].T                  # (R, F)
    sin, cos = np.sin(half), np.cos(half)
    q = np.zeros((nb, 4, nf))
    q[:, 3] = 1.0
    for b in range(nb):
        dofs = motion.compose[b]
        if dofs:
            cols = [at[column[(b, d)]] for d in dofs]
            q[b] = _axis_compose_cf("".join(d[1] for d in dofs), sin[cols], cos[cols])
    return q


def _fk_cf(motion: Motion) -> dict:
    """FK over every frame, component-first: ``local``/``world`` (B, 4, F) joint-frame
    quaternions, ``starts``/``ends`` (B, 3, F)."""
    skel = motion.skeleton
    nf, nb = len(motion), len(skel)
    pre = rest_local_quats(skel)                                   # (B, 4): C_p⁻¹ · C_b
    local = _multiply_cf(pre.T[:, :, None], np.moveaxis(_motion_quats_cf(motion), 1, 0)
                         ).transpose(1, 0, 2)
    dirs = local_directions(skel)
    lengths = _bone_lengths(motion)
    offsets = _bone_offsets_cf(motion)
    world = np.empty((nb, 4, nf))
    starts = np.empty((nb, 3, nf))
    ends = np.empty((nb, 3, nf))
    for b, bone in enumerate(skel.bones):
        p = bone.parent
        if p < 0:
            world[b] = local[b]
            starts[b] = root_translation(motion).T
        else:
            world[b] = _multiply_cf(world[p], local[b])
            starts[b] = ends[p]
            if offsets[b] is not None:
                # G_p · C_b = W_p · (C_p⁻¹ · C_b)
                starts[b] += _rotate_cf(_multiply_cf(world[p], pre[b][:, None]), offsets[b])
        length = lengths[b]
        if np.ndim(length) == 0 and length == 0.0:
            ends[b] = starts[b]
        else:
            vec = _rotate_cf(world[b], np.broadcast_to(dirs[b][:, None], (3, nf)))
            ends[b] = starts[b] + np.reshape(length, (1, -1)) * vec
    return {"local": local, "world": world, "starts": starts, "ends": ends}


@dataclass
class Pose:
    """FK result for F frames and B bones (ASF units, ASF world frame), batch-first.

    ``starts``/``ends``: (F, B, 3). ``joint_world``: (F, B, 4) quaternions (x, y, z, w) of
    the bone axis frames ``W_b = G_b · C_b``. ``axes`` gives them as (F, B, 3, 3) matrices
    (columns are the frame's x, y, z), ``world`` the ``G_b``. ``local`` is the (F, B, 4)
    joint-local rotations the frames were composed from. The arrays are batch-first views
    of the component-first storage FK ran on (not C-contiguous).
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
    cf = _fk_cf(motion)
    batch = {k: np.moveaxis(v, -1, 0) for k, v in cf.items()}     # views, no copies
    return Pose(starts=batch["starts"], ends=batch["ends"], joint_world=batch["world"],
                local=batch["local"], skeleton=motion.skeleton)


@dataclass
class JointArrays:
    """Every per-joint array of a take, in output units (``scale`` × ASF units).

    ``rotations``: (F, J, 4) float32 (x, y, z, w) joint-local, unit and sign-continuous per
    joint; ``translations``: (F, J, 3) float32 joint-local; ``bounds``: (F, 2, 3) float64
    min/max over every bone start and end (no padding); ``rest``: (J, 4, 4) joint-local and
    ``bind``: (J, 4, 4) skeleton-space transforms of the zero pose, **column-vector**
    (translation in column 3; transpose for Gf); ``up_axis`` the world's up axis.
    """

    rotations: np.ndarray
    translations: np.ndarray
    bounds: np.ndarray
    rest: np.ndarray
    bind: np.ndarray
    up_axis: str = "Y"

    @property
    def rest_height(self) -> float:
        """Extent of the bind pose along the up axis, in output units."""
        return float(np.ptp(self.bind[:, "XYZ".index(self.up_axis), 3]))


def _joint_translations(motion: Motion, layout: JointLayout) -> np.ndarray:
    """(F, J, 3) joint-local translations in ASF units."""
    skeleton = motion.skeleton
    nf = len(motion)
    dirs = local_directions(skeleton)
    lengths = _bone_lengths(motion)
    offsets = _bone_offsets_cf(motion)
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
            out[:, j] += _rotate_cf(np.broadcast_to(pre[b][:, None], (4, nf)), offsets[b]).T
    return out


def homogeneous(rot_xyzw, trans) -> np.ndarray:
    """(..., 4, 4) column-vector transforms from rotations (..., 4) (x, y, z, w) and
    translations (..., 3)."""
    m = np.zeros(rot_xyzw.shape[:-1] + (4, 4))
    m[..., :3, :3] = quat_to_matrix(rot_xyzw)
    m[..., :3, 3] = trans
    m[..., 3, 3] = 1.0
    return m


def _compose_cf(rot_xyzw, trans, parents, to=None):
    """Skeleton-space rotations (J, 3, 3, F) and translations (J, 3, F) of joint-local
    rotations (F, J, 4) (x, y, z, w) and translations (F, J, 3), parents first: the
    matrices of :func:`homogeneous` multiplied as :func:`compose_transforms` does, but
    component-first, each joint's products elementwise over the frames. ``to``: a (4, 4)
    affine transform applied to every result (to the roots, so their children inherit it)."""
    q = np.ascontiguousarray(np.transpose(rot_xyzw, (1, 2, 0)), dtype=np.float64)  # (J, 4, F)
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    r = np.empty((len(q), 3, 3, q.shape[-1]))
    # quat_to_matrix's entries, component-first
    r[:, 0, 0] = 1 - 2 * (y * y + z * z)
    r[:, 0, 1] = 2 * (x * y - z * w)
    r[:, 0, 2] = 2 * (x * z + y * w)
    r[:, 1, 0] = 2 * (x * y + z * w)
    r[:, 1, 1] = 1 - 2 * (x * x + z * z)
    r[:, 1, 2] = 2 * (y * z - x * w)
    r[:, 2, 0] = 2 * (x * z - y * w)
    r[:, 2, 1] = 2 * (y * z + x * w)
    r[:, 2, 2] = 1 - 2 * (x * x + y * y)
    del q, x, y, z, w
    t = np.ascontiguousarray(np.transpose(trans, (1, 2, 0)), dtype=np.float64)      # (J, 3, F)
    for j, p in enumerate(parents):
        if p >= 0:
            rp = r[p]
            t[j] = np.sum(rp * t[j][None], axis=1) + t[p]
            r[j] = np.sum(rp[:, :, None] * r[j][None], axis=1)
        elif to is not None:
            m = np.asarray(to, dtype=np.float64)
            t[j] = np.sum(m[:3, :3, None] * t[j][None], axis=1) + m[:3, 3, None]
            r[j] = np.sum(m[:3, :3, None, None] * r[j][None], axis=1)
    return r, t


def world_transforms(rot_xyzw, trans, parents, to=None) -> np.ndarray:
    """(F, J, 4, 4) column-vector skeleton-space transforms of joint-local rotations
    (F, J, 4) (x, y, z, w) and translations (F, J, 3), parents first: the numbers of
    ``compose_transforms(homogeneous(rot_xyzw, trans), parents)`` (the quaternions made
    matrices as they are, unnormalised, as UsdSkel does; to 1e-14), about twice as fast;
    with ``to`` (4, 4), ``to @`` each of them."""
    r, t = _compose_cf(rot_xyzw, trans, parents, to)
    out = np.empty(np.shape(trans)[:2] + (4, 4))
    out[..., :3, :3] = np.transpose(r, (3, 0, 1, 2))
    out[..., :3, 3] = np.transpose(t, (2, 0, 1))
    out[..., 3, :] = (0.0, 0.0, 0.0, 1.0)
    return out


def world_positions(rot_xyzw, trans, parents) -> np.ndarray:
    """(F, J, 3) skeleton-space joint positions of joint-local rotations (F, J, 4)
    (x, y, z, w) and translations (F, J, 3), parents first: the translations of
    ``compose_transforms(homogeneous(rot_xyzw, trans), parents)`` (the same products, the
    quaternions made matrices as they are, unnormalised, as UsdSkel does), without
    forming the (F, J, 4, 4) transforms."""
    return np.ascontiguousarray(np.moveaxis(_compose_cf(rot_xyzw, trans, parents)[1], -1, 0))


def affine_inverse(m: np.ndarray) -> np.ndarray:
    """(..., 4, 4) inverses of column-vector affine transforms (..., 4, 4) (last row
    0, 0, 0, 1): the 3 x 3 part's by its adjugate, elementwise (no LAPACK call per matrix)."""
    a = m[..., :3, :3]
    c0, c1, c2 = a[..., 0], a[..., 1], a[..., 2]          # columns
    rows = np.stack([np.cross(c1, c2), np.cross(c2, c0), np.cross(c0, c1)], axis=-2)
    det = np.sum(c0 * rows[..., 0, :], axis=-1)
    out = np.empty(np.shape(m))
    out[..., :3, :3] = rows / det[..., None, None]
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", out[..., :3, :3], m[..., :3, 3])
    out[..., 3, :] = (0.0, 0.0, 0.0, 1.0)
    return out


def compose_transforms(local: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """(..., J, 4, 4) skeleton-space transforms from joint-local ones (column-vector,
    parents first; any leading axes, e.g. frames, are a batch)."""
    world = np.empty_like(local)
    for j, p in enumerate(parents):
        world[..., j, :, :] = local[..., j, :, :] if p < 0 else \
            world[..., p, :, :] @ local[..., j, :, :]
    return world


def _reorient(layout: JointLayout, skeleton: Skeleton, frames: np.ndarray):
    """Per joint: (J, 4) conj of the frame its translation is expressed in (the parent
    bone's, the own bone's for a tip, identity for the root) and (J, 4) its own ``R``."""
    parent_bone = np.array([-1 if skeleton.bones[b].parent < 0 else skeleton.bones[b].parent
                            for b in layout.bone.tolist()])
    frame_of = np.where(layout.tip, layout.bone, parent_bone)
    inv = quat_conjugate(np.where(frame_of[:, None] >= 0, frames[np.maximum(frame_of, 0)],
                                  np.array([0.0, 0.0, 0.0, 1.0])))
    return inv, frames[layout.bone]


def joint_arrays(motion: Motion, layout: JointLayout, scale: float = 1.0,
                 orient: str = "bone", chunk: int = 20000) -> JointArrays:
    """Joint arrays of a whole take (see :class:`JointArrays`); FK runs in chunks of
    ``chunk`` frames to bound memory. ``scale`` converts ASF units to output units;
    ``orient`` picks the joint frames (:func:`joint_frames`): every joint's world position
    is the same either way, only the frames (and so the local rotations) differ."""
    skel = motion.skeleton
    nf, nj = len(motion), len(layout)
    bone_joint = ~layout.tip
    bones = layout.bone[bone_joint]
    frames = joint_frames(skel, orient)
    # a tip carries its bone's frame (identity local rotation), whatever the orientation
    inv_frame, own = _reorient(layout, skel, frames)
    reoriented = orient != "asf"
    inv_matrix = quat_to_matrix(inv_frame)          # (J, 3, 3): one product per frame
    # float32 output written chunk by chunk (a tip keeps the identity); the sign of each
    # chunk's rotations continues from the last sample of the chunk before
    rotations = np.zeros((nf, nj, 4), dtype=np.float32)
    rotations[:, ~bone_joint, 3] = 1.0
    carry = None                                   # (last source sample, its sign)
    translations = np.empty((nf, nj, 3), dtype=np.float32)
    bounds = np.empty((nf, 2, 3))
    from .. import progress
    bar = progress.stage("forward kinematics", total=nf)
    for a in range(0, nf, chunk):
        b = min(a + chunk, nf)
        bar.update(b - a)
        part = motion.slice(a, b)
        fk = _fk_cf(part)
        local = fk["local"][bones]                                # (J_bones, 4, F)
        trans = _joint_translations(part, layout) * scale         # (F, J, 3)
        if reoriented:            # L' = R_parent⁻¹ · L · R, t' = R_parent⁻¹ · t
            local = _multiply_cf(_multiply_cf(inv_frame[bone_joint].T[:, :, None],
                                              local.transpose(1, 0, 2)),
                                 own[bone_joint].T[:, :, None]).transpose(1, 0, 2)
            trans = np.einsum("jab,fjb->fja", inv_matrix, trans)
        # (F, J_bones, 4) views, flipped block by block along time
        local, carry = sign_continuous_block(local.transpose(2, 0, 1), carry)
        rotations[a:b, bone_joint] = local
        translations[a:b] = trans
        starts, ends = fk["starts"], fk["ends"]
        bounds[a:b, 0] = (np.minimum(starts.min(axis=0), ends.min(axis=0)) * scale).T
        bounds[a:b, 1] = (np.maximum(starts.max(axis=0), ends.max(axis=0)) * scale).T

    # the rest pose: M = I, the root at the ASF position
    rest_rot = np.zeros((nj, 4))
    rest_rot[..., 3] = 1.0
    rest_rot[bone_joint] = rest_local_quats(skel)[bones]
    rest_trans = _joint_translations(motion.zero_pose(), layout)[0] * scale
    if reoriented:
        rest_rot[bone_joint] = quat_multiply(quat_multiply(inv_frame[bone_joint],
                                                           rest_rot[bone_joint]),
                                             own[bone_joint])
        rest_trans = quat_rotate(inv_frame, rest_trans)
    rest = homogeneous(rest_rot, rest_trans)
    return JointArrays(rotations=rotations, translations=translations, bounds=bounds,
                       rest=rest, bind=compose_transforms(rest, layout.parents))
