"""The take a stage plays: one reader for every command.

:func:`read_take` finds the animated Skeleton and its animation through the composed stage
and the UsdSkel binding, wherever they sit (a plain take, a retime or edit layer over one, a
retarget layer over a character asset, a shot that references or sublayers takes), and
returns them as one :class:`Figure`: joint names and topology, rest pose, and the local
transforms sampled at every whole frame of the stage's range, batch-first.

A SkelAnimation may hold a subset of its Skeleton's joints in any order (a retarget
animates 27 of a Rigify character's 159): the joints it does not hold play their rest
transforms, as UsdSkel plays them. :func:`open_take` also refuses a stage whose derived
layers are stale (the findings ``validate`` gives, unless ``allow_stale``).

Conventions (:mod:`mocap2usd.conventions`): quaternions (x, y, z, w); matrices
column-vector; lengths in stage units; times in the stage's time codes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pxr import Usd, UsdGeom, UsdSkel, Vt

from ..errors import ConversionError, MarkedText
from ..motion.kinematics import compose_transforms
from ..motion.rotations import matrix_to_quat
from ..motion.sampling import resample
from .stage import find_take, open_stage, read_samples

__all__ = ["Figure", "read_take", "open_take", "take_frames", "stale_findings",
           "check_fresh", "animation_columns", "prim_world", "default_prim_name",
           "moving_prims", "fold_moving"]


@dataclass
class Figure:
    """A take's joint motion in skeleton space.

    ``times`` (F,) time codes; ``rotations`` (F, J, 4) float64 (x, y, z, w) and
    ``translations`` (F, J, 3) float64 joint-local, stage units; ``parents`` (J,) (-1: a
    root); ``names``/``paths`` (J,); ``rest`` (J, 4, 4) joint-local rest transforms,
    column-vector; ``up`` the up axis index (1: Y, 2: Z); ``fps`` time codes per second;
    ``meters_per_unit`` the stage's. Read from a stage, it also carries ``animated`` (J,)
    bool (the joints the SkelAnimation holds; the others play their rest), ``to_world``
    (4, 4) the Skeleton prim's transform to the world, ``frames_per_second``, ``start`` and
    ``end`` (the stage's range) and ``prims`` (SkelRoot, Skeleton, SkelAnimation).
    ``moving``: the paths of the prims from the Skeleton up whose own transforms move over
    time (a take root carrying root motion, a moving group in a shot), whose motion
    :func:`read_take` folds into the root joints (``to_world`` is then the transform at the
    default time, see :func:`fold_moving`).
    """

    times: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray
    parents: np.ndarray
    names: list
    paths: list
    rest: np.ndarray
    up: int
    fps: float
    meters_per_unit: float
    animated: np.ndarray | None = None
    to_world: np.ndarray = field(default_factory=lambda: np.eye(4))
    frames_per_second: float | None = None
    start: float | None = None
    end: float | None = None
    prims: tuple = (None, None, None)
    moving: tuple = ()

    def world(self, frames: slice = slice(None), to=None) -> np.ndarray:
        """(F, J, 4, 4) skeleton-space joint transforms (of ``frames`` only: a block of a
        long take at a time); ``to`` (4, 4): ``to @`` each (into another space)."""
        from ..motion.kinematics import world_transforms
        return world_transforms(self.rotations[frames], self.translations[frames],
                                self.parents, to)

    def world_of(self, frames, joints) -> np.ndarray:
        """(F, len(joints), 4, 4) skeleton-space transforms of ``joints`` (indices, in that
        order) at ``frames``: only they and the joints above them are composed."""
        from ..motion.kinematics import world_transforms
        idx, parents, pick = self._chain(joints)
        return world_transforms(self.rotations[frames][:, idx],
                                self.translations[frames][:, idx], parents)[:, pick]

    def positions(self, block: int = 8192, joints=None) -> np.ndarray:
        """(F, J, 3) skeleton-space joint positions, computed a block of frames at a time
        (a long take's (F, J, 4, 4) transforms are never all held at once); with
        ``joints`` (indices), (F, len(joints), 3) of those alone, in that order (only
        they and the joints above them are composed)."""
        from ..motion.kinematics import world_positions
        if joints is None:
            idx, parents, pick = slice(None), self.parents, slice(None)
        else:
            idx, parents, pick = self._chain(joints)
        out = np.empty((len(self.times), len(self.parents) if joints is None else
                        len(joints), 3))
        for a in range(0, len(out), block):
            out[a:a + block] = world_positions(self.rotations[a:a + block][:, idx],
                                               self.translations[a:a + block][:, idx],
                                               parents)[:, pick]
        return out

    def _chain(self, joints) -> tuple:
        """(indices, their parents renumbered, where ``joints`` are among them): the
        joints and every joint above them, parents first."""
        from ..motion.joints import with_ancestors
        idx = np.array(with_ancestors(self.parents, joints))
        at = {j: i for i, j in enumerate(idx.tolist())}
        parents = np.array([at.get(int(self.parents[j]), -1) for j in idx])
        return idx, parents, [at[int(j)] for j in joints]

    def rest_world(self) -> np.ndarray:
        """(J, 4, 4) skeleton-space rest transforms."""
        return compose_transforms(self.rest, self.parents)

    @property
    def height(self) -> float:
        """The rest figure's extent along the up axis, stage units."""
        return float(np.ptp(self.rest_world()[:, self.up, 3])) or 1.0

    @property
    def root(self) -> int:
        return int(np.flatnonzero(self.parents < 0)[0])

    @property
    def is_sparse(self) -> bool:
        """True when the animation holds only some of the Skeleton's joints."""
        return self.animated is not None and not bool(np.all(self.animated))


def take_frames(stage: Usd.Stage) -> np.ndarray:
    """(F,) the whole time codes of the stage's range, float64."""
    start, end = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    return np.arange(math.ceil(start - 1e-9), math.floor(end + 1e-9) + 1, dtype=np.float64)


def samples_at(attr: Usd.Attribute, frames: np.ndarray, kind: str) -> np.ndarray:
    """(F, ...) an attribute's composed values at ``frames``: its samples resampled
    (``kind`` as :func:`~mocap2usd.motion.sampling.resample`: USD's own interpolation), or
    its one value repeated."""
    times, values = read_samples(attr)
    if not len(times):
        value = attr.Get()
        if value is None:
            raise ConversionError(f"{attr.GetPath()}: has no value")
        return np.repeat(np.asarray(value)[None], len(frames), axis=0)
    if len(times) == len(frames) and np.array_equal(times, frames):
        return values                   # a sample on every frame: the samples themselves
    return resample(times, values, frames, kind)


def moving_prims(prim: Usd.Prim) -> list:
    """The prims from ``prim`` up whose own transforms move over time (an xformOp with more
    than one time sample), nearest first."""
    out = []
    while prim and not prim.IsPseudoRoot():
        if prim.IsA(UsdGeom.Xformable) and \
                UsdGeom.Xformable(prim).TransformMightBeTimeVarying():
            out.append(prim)
        prim = prim.GetParent()
    return out


def fold_moving(skel_prim: Usd.Prim, frames, rotations, translations, parents,
                what="read") -> np.ndarray:
    """Fold the motion of the transforms above ``skel_prim`` (theirs and its own) into
    the root joints, in place: each root joint's local transform at frame t is turned by
    W₀⁻¹·W(t), W(t) the Skeleton's local-to-world transform at t and W₀ at the default time
    (an op with time samples only counts as none: the skeleton's frame is the take's
    without its root motion), so under W₀ held still the joints land where UsdSkel plays
    them. ``rotations`` (F, J, 4) (x, y, z, w), ``translations`` (F, J, 3); returns W₀
    (4, 4), column-vector. ConversionError where that motion scales or shears (a joint's
    scale stays 1)."""
    from ..motion.rotations import quat_to_matrix, sign_continuous
    xf = UsdGeom.Xformable(skel_prim)
    # one evaluation a frame: USD composes each xformOp's own samples, so only it knows
    # the matrix between them
    world = np.stack([np.array(xf.ComputeLocalToWorldTransform(Usd.TimeCode(float(t))))
                      for t in frames]).transpose(0, 2, 1)
    still = prim_world(skel_prim)
    steps = np.linalg.inv(still) @ world                          # (F, 4, 4)
    turn = steps[:, :3, :3]
    off = np.abs(np.swapaxes(turn, -1, -2) @ turn - np.eye(3)).max()
    if off > 1e-5 or (np.linalg.det(turn) <= 0).any():
        moving = ", ".join(str(p.GetPath()) for p in moving_prims(skel_prim))
        raise ConversionError(f"{moving}: its transform scales or shears over time; {what} "
                              f"reads takes whose transforms above the Skeleton only turn "
                              f"and move (joint scales stay 1)")
    roots = np.flatnonzero(np.asarray(parents) < 0)
    local = quat_to_matrix(rotations[:, roots].astype(np.float64))  # (F, R, 3, 3)
    q = sign_continuous(matrix_to_quat(turn[:, None] @ local), axis=0)
    rotations[:, roots] = q.astype(rotations.dtype)
    moved = np.einsum("fij,frj->fri", turn, translations[:, roots].astype(np.float64)) + \
        steps[:, None, :3, 3]
    translations[:, roots] = moved.astype(translations.dtype)
    return still


def prim_world(prim: Usd.Prim, time=None) -> np.ndarray:
    """(4, 4) column-vector local-to-world transform of ``prim`` at ``time`` (a time code;
    None: the default time)."""
    at = Usd.TimeCode.Default() if time is None else Usd.TimeCode(float(time))
    return np.array(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(at)).T \
        if prim.IsA(UsdGeom.Xformable) else np.eye(4)


def default_prim_name(stage: Usd.Stage, root: Usd.Prim) -> str:
    """The name a layer over ``stage`` gives as its defaultPrim: the stage's own, else the
    top-level prim that holds ``root`` (a SkelRoot need not be top level: a character
    asset's sits under its own root prim)."""
    default = stage.GetDefaultPrim()
    if default:
        return default.GetName()
    prim = root
    while prim.GetParent() and not prim.GetParent().IsPseudoRoot():
        prim = prim.GetParent()
    return prim.GetName()


def read_take(stage: Usd.Stage, *, what: str = "read", need_animation: bool = True,
              dtype=np.float64) -> Figure:
    """The take ``stage`` plays as a :class:`Figure`, sampled at every whole frame of the
    stage's range (rotations slerped as USD interpolates them, the short way; translations
    linearly), joints the animation leaves out at their rest transforms, as ``dtype``
    (float32 keeps a long take's arrays at the precision they are stored in, half the
    memory). ``what`` names the command in refusals ("retime", "edit", ...).
    ConversionError when the stage holds no take that can be read."""
    root, skel_prim, anim_prim = find_take(stage)
    if anim_prim is None and need_animation:
        raise ConversionError(f"{skel_prim.GetPath()}: the Skeleton has no animation to "
                              f"{what}")
    skel = UsdSkel.Skeleton(skel_prim)
    paths = [str(j) for j in skel.GetJointsAttr().Get() or []]
    if not paths:
        raise ConversionError(f"{skel_prim.GetPath()}: the Skeleton has no joints")
    names = [str(n) for n in skel.GetJointNamesAttr().Get() or []]
    if len(names) != len(paths):
        names = [p.rsplit("/", 1)[-1] for p in paths]
    topo = UsdSkel.Topology(Vt.TokenArray(paths))
    ok, why = topo.Validate()
    if not ok:
        raise ConversionError(f"{skel_prim.GetPath()}: its joints are not a valid "
                              f"hierarchy: {why}")
    rest = np.array(skel.GetRestTransformsAttr().Get() or [], dtype=np.float64)
    if rest.shape != (len(paths), 4, 4):
        raise ConversionError(f"{skel_prim.GetPath()}: restTransforms do not hold one "
                              f"transform per joint")
    rest = rest.transpose(0, 2, 1)
    frames = take_frames(stage)
    if len(frames) < 1:
        raise ConversionError(f"{root.GetPath()}: the stage's range holds no whole frame")
    nj = len(paths)
    rot = trans = None
    animated = np.zeros(nj, dtype=bool)
    if anim_prim is not None:
        anim = UsdSkel.Animation(anim_prim)
        anim_paths = [str(j) for j in anim.GetJointsAttr().Get() or []]
        index = {p: i for i, p in enumerate(paths)}
        unknown = [p for p in anim_paths if p not in index]
        if unknown or len(set(anim_paths)) != len(anim_paths):
            raise ConversionError(f"{anim_prim.GetPath()}: its joints are not joints of "
                                  f"{skel_prim.GetPath()} (first {(unknown or anim_paths)[0]!r}); "
                                  f"validate the take")
        cols = np.array([index[p] for p in anim_paths], dtype=np.int64)
        if len(cols):
            from .. import progress
            progress.stage(f"reading the take ({len(frames):,} frames)")
            a_rot = samples_at(anim.GetRotationsAttr(), frames, "quat").astype(dtype)
            a_trans = samples_at(anim.GetTranslationsAttr(), frames, "linear").astype(dtype)
            if a_rot.shape[1:] != (len(cols), 4) or a_trans.shape[1:] != (len(cols), 3):
                raise ConversionError(f"{anim_prim.GetPath()}: rotations and translations "
                                      f"do not hold one value per joint; validate the take")
            scales = samples_at(anim.GetScalesAttr(), frames[:1], "linear") \
                if anim.GetScalesAttr().HasValue() else np.ones((1, len(cols), 3))
            if anim.GetScalesAttr().GetNumTimeSamples() > 1 or \
                    np.abs(np.asarray(scales, dtype=np.float64) - 1).max() > 1e-3:
                raise ConversionError(f"{anim_prim.GetPath()}: {what} handles takes whose "
                                      f"joint scales are 1 (as every capture's are)")
            norm = np.linalg.norm(a_rot, axis=-1, keepdims=True)
            if a_rot.dtype == np.float64:
                a_rot /= np.where(norm > 0, norm, 1.0)
            else:
                # as stored, where already unit to float32 precision: dividing by a norm of
                # 1 ± 1 ulp would only move them off the values written
                off = np.abs(norm - 1.0) > 1e-6
                a_rot /= np.where(off & (norm > 0), norm, 1.0)
            del norm
            if np.array_equal(cols, np.arange(nj)):        # every joint, in order
                rot, trans = a_rot, a_trans
            else:
                rot, trans = _rest_motion(rest, len(frames), dtype)
                rot[:, cols] = a_rot
                trans[:, cols] = a_trans
            animated[cols] = True
    if rot is None:
        rot, trans = _rest_motion(rest, len(frames), dtype)
    if not (np.isfinite(rot).all() and np.isfinite(trans).all()):
        raise ConversionError(f"{(anim_prim or skel_prim).GetPath()}: holds values that are "
                              f"not finite numbers; 'mocap2usd validate' says which")
    parents = np.array(topo.GetParentIndices())
    # at the first frame: an xformOp with a single time sample plays that sample, not its
    # default
    to_world = prim_world(skel_prim, frames[0])
    moving = tuple(str(p.GetPath()) for p in moving_prims(skel_prim))
    if moving:
        # root motion carried by the take root (or a group above it): every command sees
        # the motion UsdSkel plays, in the root joints, under the default time's transform
        rot, trans = np.array(rot), np.array(trans)      # writable, not a rest broadcast
        to_world = fold_moving(skel_prim, frames, rot, trans, parents, what)
        animated[parents < 0] = True
    return Figure(times=frames, rotations=rot, translations=trans,
                  parents=parents, names=names, paths=paths,
                  rest=rest, up="XYZ".index(UsdGeom.GetStageUpAxis(stage)),
                  fps=stage.GetTimeCodesPerSecond(),
                  meters_per_unit=UsdGeom.GetStageMetersPerUnit(stage), animated=animated,
                  to_world=to_world,
                  frames_per_second=stage.GetFramesPerSecond(),
                  start=stage.GetStartTimeCode(), end=stage.GetEndTimeCode(),
                  prims=(root, skel_prim, anim_prim), moving=moving)


def _rest_motion(rest: np.ndarray, frames: int, dtype=np.float64) -> tuple:
    """(rotations (F, J, 4), translations (F, J, 3)) of the rest pose at every frame."""
    rest_rot = matrix_to_quat(_unscaled(rest[:, :3, :3]))
    return (np.repeat(rest_rot[None].astype(dtype), frames, axis=0),
            np.repeat(rest[None, :, :3, 3].astype(dtype), frames, axis=0))


def _unscaled(m: np.ndarray) -> np.ndarray:
    """Rotation parts (..., 3, 3) with any per-axis scale divided out."""
    n = np.linalg.norm(m, axis=-2, keepdims=True)
    return m / np.where(n > 0, n, 1.0)


def animation_columns(fig: Figure, rotations: np.ndarray, translations: np.ndarray,
                      anim_prim: Usd.Prim, tolerance: float = 1e-6):
    """Which joints a layer over ``fig``'s animation must author for the edited
    ``rotations`` (F, J, 4) and ``translations`` (F, J, 3): (joint paths to author as the
    animation's ``joints``, or None to keep the animation's own; column indices into J).

    A sparse animation stays sparse while every joint it leaves out still plays its rest;
    otherwise the layer holds every joint of the Skeleton, in its order."""
    held = [str(j) for j in UsdSkel.Animation(anim_prim).GetJointsAttr().Get() or []]
    index = {p: i for i, p in enumerate(fig.paths)}
    cols = np.array([index[p] for p in held], dtype=np.int64)
    if fig.animated is None or bool(np.all(fig.animated)) and len(cols) == len(fig.paths):
        return None, cols
    rest = fig.rest[~fig.animated]
    scale = max(fig.height, 1e-12)
    if not len(rest):
        return None, cols
    left_out = np.flatnonzero(~fig.animated)
    rest_q = matrix_to_quat(_unscaled(rest[:, :3, :3]))
    moved = 0.0
    for a in range(0, len(rotations), 8192):     # a block of frames at a time
        q = rotations[a:a + 8192, left_out]
        # q and -q are one rotation
        turn = np.minimum(np.abs(q - rest_q).max(axis=-1), np.abs(q + rest_q).max(axis=-1))
        shift = np.abs(translations[a:a + 8192, left_out] - rest[None, :, :3, 3]).max() / scale
        moved = max(moved, float(turn.max()), float(shift))
        if moved > tolerance:
            break
    if moved <= tolerance:
        return None, cols
    return list(fig.paths), np.arange(len(fig.paths))


# --- stale layers ------------------------------------------------------------------------------

def stale_findings(stage: Usd.Stage) -> list:
    """The stale-layer findings ``validate`` gives for ``stage`` (errors and warnings)."""
    from .validate import stale_layer_findings
    return stale_layer_findings(stage)


def check_fresh(stage: Usd.Stage, path, *, allow_stale: bool = False) -> list:
    """Refuse a stage that holds a stale layer (ConversionError with validate's message
    and its ``--refresh`` fix); with ``allow_stale`` return the messages as warnings
    instead. Warnings for layers that read their source live are returned either way."""
    findings = stale_findings(stage)
    errors = [f.message for f in findings if f.is_error]
    warnings = [f"{path}: warning: {f.message}" for f in findings if not f.is_error]
    if errors and not allow_stale:
        raise ConversionError("\n".join(errors) + "\n(<<allow_stale=True>> goes on anyway)")
    return [MarkedText(f"{path}: warning: {m} (going on: <<allow_stale=True>>)")
            for m in errors] + warnings


def open_take(path, *, what: str = "read", allow_stale: bool = False,
              need_animation: bool = True, dtype=np.float64):
    """(stage, Figure, warnings) of the take the USD file ``path`` plays, refusing a stage
    with a stale layer unless ``allow_stale`` (see :func:`check_fresh`)."""
    stage = open_stage(path)
    warnings = check_fresh(stage, path, allow_stale=allow_stale)
    return stage, read_take(stage, what=what, need_animation=need_animation,
                            dtype=dtype), warnings
