"""export: write what a composed take plays (a take, or any retime layer over one) as BVH.

The stage is evaluated through UsdSkel at every whole frame of its range, so a retime,
resample or any other layer over a take exports its result. The BVH rest pose is the
Skeleton's bind pose with every joint's frame aligned to the world (BVH's convention): a
joint's OFFSET is its bind position relative to its parent's, and its rotation channels
carry its world rotation relative to its own bind orientation, relative to its parent's
(``Q_j = W_p⁻¹ · W_j`` with ``W = world · bind⁻¹``), as Euler angles in the chosen order
(``ZXY``: the matrix ``Rz · Rx · Ry``, BVH's listed-order convention), unwrapped over time.
The root carries position channels; any other joint whose translation moves carries them
too. A leaf joint that is its parent's only child becomes that parent's End Site. Lengths
are written in centimetres (``meters_per_unit`` changes that); ``Frame Time`` is
``1 / timeCodesPerSecond``. Names with white space get ``_`` (BVH readers split on it).
"""

from __future__ import annotations

import itertools
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from pxr import Usd, UsdGeom, UsdSkel

from .errors import UsageError
from .files import atomic_output, check_target
from .stage import find_take, open_stage

__all__ = ["export_bvh", "ExportResult", "ROTATION_ORDERS", "euler_from_matrices"]

ROTATION_ORDERS = tuple("".join(p) for p in itertools.permutations("XYZ"))


@dataclass
class ExportResult:
    output: str
    source: str
    frames: int
    joints: int
    fps: float
    order: str
    warnings: list = field(default_factory=list)
    seconds: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)


def euler_from_matrices(m: np.ndarray, order: str) -> np.ndarray:
    """(..., 3) angles in radians, in the letters' order, of rotation matrices (..., 3, 3)
    written ``R = R_a(θ0) · R_b(θ1) · R_c(θ2)`` for ``order = "abc"`` (BVH's convention).

    The middle angle is in [-90°, 90°]; at ±90° (gimbal lock) the first takes it all."""
    i, j, k = ("XYZ".index(c) for c in order)
    # R = Ra Rb Rc with (i, j, k) an even or odd permutation of (0, 1, 2)
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    sb = np.clip(sign * m[..., i, k], -1.0, 1.0)
    b = np.arcsin(sb)
    a = np.arctan2(-sign * m[..., j, k], m[..., k, k])
    c = np.arctan2(-sign * m[..., i, j], m[..., i, i])
    lock = np.abs(sb) > 1 - 1e-12
    if lock.any():          # θ0 and θ2 turn about the same axis: give all of it to θ0
        a = np.where(lock, np.arctan2(sign * m[..., k, j], m[..., j, j]), a)
        c = np.where(lock, 0.0, c)
    return np.stack([a, b, c], axis=-1)


def _matrices(order: str, angles: np.ndarray) -> np.ndarray:
    from .rotations import axis_matrix
    out = None
    for n, axis in enumerate(order):
        r = axis_matrix(axis.lower(), angles[..., n])
        out = r if out is None else out @ r
    return out


def export_bvh(take, out, *, order: str = "ZXY", meters_per_unit: float = 0.01,
               force: bool = False) -> ExportResult:
    """Write the composed take ``take`` (a USD file) to ``out`` (.bvh); see the module
    docstring. ``order`` is the rotation channel order (one of :data:`ROTATION_ORDERS`),
    ``meters_per_unit`` the BVH's length unit (0.01: centimetres)."""
    t0 = time.perf_counter()
    order = str(order).upper()
    if order not in ROTATION_ORDERS:
        raise UsageError(f"<<order>> must be one of {', '.join(ROTATION_ORDERS)}, not "
                         f"{order!r}")
    if not (np.isfinite(meters_per_unit) and 1e-9 <= meters_per_unit <= 1e9):
        raise UsageError(f"<<meters_per_unit>> must be a number from 1e-09 to 1e+09, not "
                         f"{meters_per_unit!r}")
    out = Path(out)
    if out.suffix.lower() != ".bvh":
        raise UsageError(f"{out}: export writes .bvh")
    check_target(out, sources=[take], force=force)
    stage = open_stage(take)
    _root, skel_prim, _anim = find_take(stage)
    skel = UsdSkel.Skeleton(skel_prim)
    cache = UsdSkel.Cache()
    root = UsdSkel.Root(skel_prim.GetParent()) if skel_prim.GetParent().IsA(UsdSkel.Root) \
        else None
    if root:
        cache.Populate(root, Usd.TraverseInstanceProxies())
    query = cache.GetSkelQuery(skel)
    paths = [str(j) for j in query.GetJointOrder()]
    names = list(skel.GetJointNamesAttr().Get() or [p.rsplit("/", 1)[-1] for p in paths])
    parents = np.array(query.GetTopology().GetParentIndices())
    start, end = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    times = np.arange(np.floor(start + 1e-9), np.ceil(end - 1e-9) + 1)
    scale = UsdGeom.GetStageMetersPerUnit(stage) / meters_per_unit
    bind = np.array(skel.GetBindTransformsAttr().Get()).transpose(0, 2, 1)   # column-vector
    world = np.stack([np.array(query.ComputeJointWorldTransforms(
        UsdGeom.XformCache(Usd.TimeCode(float(t))))) for t in times]).transpose(0, 1, 3, 2)
    if not np.isfinite(world).all():
        raise UsageError(f"{take}: the take holds non-finite joint transforms; validate it")

    # world rotation of each joint relative to its bind orientation: BVH frames
    rel = world[:, :, :3, :3] @ np.swapaxes(bind[None, :, :3, :3], -1, -2)
    pos = world[:, :, :3, 3] * scale
    bind_pos = bind[:, :3, 3] * scale
    nj = len(paths)
    children = [[c for c in range(nj) if parents[c] == j] for j in range(nj)]
    end_site = {j: children[j][0] for j in range(nj)
                if len(children[j]) == 1 and not children[children[j][0]]}
    local = np.empty_like(rel)
    for j in range(nj):
        p = parents[j]
        local[:, j] = rel[:, j] if p < 0 else np.swapaxes(rel[:, p], -1, -2) @ rel[:, j]
    # each joint's offset from its parent in the parent's BVH frame, per frame
    offset = np.empty_like(pos)
    for j in range(nj):
        p = parents[j]
        if p < 0:
            offset[:, j] = pos[:, j]
        else:
            offset[:, j] = np.einsum("fji,fj->fi", rel[:, p], pos[:, j] - pos[:, p])
    rest_offset = np.array([bind_pos[j] - (bind_pos[parents[j]] if parents[j] >= 0 else 0)
                            for j in range(nj)])
    size = max(float(np.ptp(pos)), 1e-12)
    moves = [parents[j] < 0 or np.abs(offset[:, j] - rest_offset[j]).max() > 1e-6 * size
             for j in range(nj)]
    angles = np.degrees(np.unwrap(euler_from_matrices(local, order), axis=0))

    lines, columns = ["HIERARCHY"], []
    bvh_names = [str(n).replace(" ", "_").replace("\t", "_") or f"joint{j}"
                 for j, n in enumerate(names)]

    def write(j, depth):
        pad = "\t" * depth
        kind = "ROOT" if parents[j] < 0 else "JOINT"
        lines.append(f"{pad}{kind} {bvh_names[j]}")
        lines.append(f"{pad}{{")
        o = rest_offset[j] if parents[j] >= 0 else np.zeros(3)
        lines.append(f"{pad}\tOFFSET {o[0]:.6f} {o[1]:.6f} {o[2]:.6f}")
        chans = ([f"{a}position" for a in "XYZ"] if moves[j] else []) + \
            [f"{a}rotation" for a in order]
        lines.append(f"{pad}\tCHANNELS {len(chans)} {' '.join(chans)}")
        if moves[j]:
            columns.append(offset[:, j])
        columns.append(angles[:, j])
        if j in end_site or not children[j]:
            # a leaf joint that is its parent's only child is the parent's End Site; any
            # other leaf gets an End Site where it is (BVH joints end in one)
            e = rest_offset[end_site[j]] if j in end_site else np.zeros(3)
            lines.extend([f"{pad}\tEnd Site", f"{pad}\t{{",
                          f"{pad}\t\tOFFSET {e[0]:.6f} {e[1]:.6f} {e[2]:.6f}", f"{pad}\t}}"])
        else:
            for c in children[j]:
                write(c, depth + 1)
        lines.append(f"{pad}}}")

    roots = [j for j in range(nj) if parents[j] < 0]
    if len(roots) != 1:
        raise UsageError(f"{take}: the skeleton has {len(roots)} roots; BVH holds one")
    write(roots[0], 0)
    fps = stage.GetTimeCodesPerSecond()
    data = np.concatenate(columns, axis=1)
    lines += ["MOTION", f"Frames: {len(times)}", f"Frame Time: {1.0 / fps:.7f}"]
    body = "\n".join(" ".join(f"{v:.6f}" for v in row) for row in data)
    with atomic_output(out, force=force) as tmp:
        tmp.write_text("\n".join(lines) + "\n" + body + "\n")
    return ExportResult(output=str(out), source=str(take), frames=len(times), joints=nj,
                        fps=float(fps), order=order, seconds=time.perf_counter() - t0)
