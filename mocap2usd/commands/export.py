"""export: write what a composed take plays (a take, or any retime, edit or retarget layer
over one) as BVH, AMC or FBX (:func:`export_fbx`; the FBX layout is
:mod:`mocap2usd.write.fbx_take`'s).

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
The BVH is Y-up whatever the stage's up axis (``up_axis="Z"`` writes Z-up): every BVH
reader takes +Y as up, so a Z-up stage is turned -90° about X on the way out.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from pxr import Usd, UsdGeom, UsdSkel

from ..errors import UsageError
from .. import progress
from ..options import ROTATION_ORDERS
from ..files import atomic_output, check_target, trim_heap
from ..motion.rotations import axis_matrix, euler_from_matrices, euler_matrix
from ..motion.kinematics import world_positions
from ..usd.stage import open_stage
from ..usd.take import check_fresh, open_take, read_take

__all__ = ["export_bvh", "export_amc", "export_fbx", "ExportResult", "ROTATION_ORDERS",
           "euler_from_matrices"]



@dataclass
class ExportResult:
    output: str
    source: str
    frames: int
    joints: int
    fps: float
    order: str
    up_axis: str = "Y"
    warnings: list = field(default_factory=list)
    seconds: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)


def _matrices(order: str, angles: np.ndarray) -> np.ndarray:
    """``R_a(θ0) · R_b(θ1) · R_c(θ2)`` for ``order = "abc"`` (BVH's listed-matrix order):
    the fixed-axis rotations of ``euler_matrix`` applied in the reverse order."""
    return euler_matrix(np.asarray(angles)[..., ::-1], order[::-1])


def export_bvh(take, out, *, order: str | None = None, meters_per_unit: float = 0.01,
               up_axis: str = "Y", allow_stale: bool = False,
               force: bool = False) -> ExportResult:
    """Write the composed take ``take`` (a USD file) to ``out`` (.bvh); see the module
    docstring. ``order`` is the rotation channel order (one of :data:`ROTATION_ORDERS`;
    None: the source BVH's own when the take came from one, else ZXY),
    ``meters_per_unit`` the BVH's length unit (0.01: centimetres), ``up_axis`` the BVH's
    ("Y", every BVH reader's, or "Z"). A take with a stale layer is refused unless
    ``allow_stale``."""
    t0 = time.perf_counter()
    if order is not None and str(order).upper() not in ROTATION_ORDERS:
        raise UsageError(f"<<order>> must be one of {', '.join(ROTATION_ORDERS)}, not "
                         f"{order!r}")
    up_axis = _check_up_axis(up_axis)
    if not (np.isfinite(meters_per_unit) and 1e-9 <= meters_per_unit <= 1e9):
        raise UsageError(f"<<meters_per_unit>> must be a number from 1e-09 to 1e+09, not "
                         f"{meters_per_unit!r}")
    out = Path(out)
    if out.suffix.lower() != ".bvh":
        raise UsageError(f"{out}: export_bvh writes .bvh")
    check_target(out, sources=[take], force=force)
    # float32: the samples' own precision, half the memory (every block is computed in
    # float64)
    stage, fig, warnings = open_take(take, what="export", allow_stale=allow_stale,
                                     dtype=np.float32)
    if order is None:         # the source BVH's own order, where the take came from one
        order = dict(stage.GetRootLayer().customLayerData).get("mocap2usd", {}).get(
            "bvh_rotation_order") or "ZXY"
    order = str(order).upper()
    _root, skel_prim, _anim = fig.prims
    skel = UsdSkel.Skeleton(skel_prim)
    paths, names, parents, times = fig.paths, fig.names, fig.parents, fig.times
    scale = fig.meters_per_unit / meters_per_unit
    bind = np.array(skel.GetBindTransformsAttr().Get() or [], dtype=np.float64)
    bind = bind.transpose(0, 2, 1) if bind.shape == (len(paths), 4, 4) else fig.rest_world()
    # the stage's own copy of every sample is no longer needed
    fig.prims = (None, None, None)
    del stage, skel, skel_prim, _root, _anim
    trim_heap()
    turn = np.eye(4)
    turn[:3, :3] = _axis_turn(fig.up, "XYZ".index(up_axis))
    to_bvh = turn @ fig.to_world
    bind = turn @ bind
    bind_r_t = np.swapaxes(bind[:, :3, :3], -1, -2)
    bind_pos = bind[:, :3, 3] * scale
    nj = len(paths)
    children = [[c for c in range(nj) if parents[c] == j] for j in range(nj)]
    end_site = {j: children[j][0] for j in range(nj)
                if len(children[j]) == 1 and not children[children[j][0]]}
    nf = len(times)
    rest_offset = np.array([bind_pos[j] - (bind_pos[parents[j]] if parents[j] >= 0 else 0)
                            for j in range(nj)])

    parent_or_0 = np.where(parents < 0, 0, parents)
    roots_ = np.flatnonzero(parents < 0)

    def block(a, b, with_angles):
        """(positions (B, J, 3), each joint's offset from its parent in the parent's BVH
        frame (B, J, 3), rotation channels (B, J, 3) radians or None) of frames a..b."""
        world = to_bvh @ fig.world(slice(a, b))                  # (B, J, 4, 4)
        if not np.isfinite(world).all():
            raise UsageError(f"{take}: the take holds non-finite joint transforms; "
                             f"validate it")
        # world rotation of each joint relative to its bind orientation: BVH frames
        rel = world[:, :, :3, :3] @ bind_r_t[None]
        pos = world[:, :, :3, 3] * scale
        del world
        # every joint at once against its parent's frame (a root against the world's)
        rel_p_t = np.swapaxes(rel[:, parent_or_0], -1, -2)
        offset = (rel_p_t @ (pos - pos[:, parent_or_0])[..., None])[..., 0]
        offset[:, roots_] = pos[:, roots_]
        if not with_angles:
            return pos, offset, None
        local = rel_p_t @ rel
        local[:, roots_] = rel[:, roots_]
        return pos, offset, euler_from_matrices(local, order)

    # two passes a block of frames at a time, so a long take's matrices, channels and text
    # are never all held at once: the first finds the figure's size and the joints whose
    # offset moves (they get position channels), the second writes the channels
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    drift = np.zeros(nj)
    # Where the stage-to-BVH turn is a rotation (it is one unless the skeleton's own
    # transform shears or scales), a joint's offset in its parent's BVH frame is its local
    # translation turned by the parent's bind orientation: no world transform is needed
    # for this pass, the positions alone
    rigid = np.allclose(to_bvh[:3, :3] @ to_bvh[:3, :3].T, np.eye(3), atol=1e-9)
    bind_p = np.swapaxes(bind_r_t[parent_or_0], -1, -2)                   # (J, 3, 3)
    bar = progress.stage("measuring the figure", total=nf)
    for a in range(0, nf, BLOCK):
        b = min(nf, a + BLOCK)
        bar.update(b - a)
        if rigid:
            pos = (world_positions(fig.rotations[a:b], fig.translations[a:b], parents)
                   @ to_bvh[:3, :3].T + to_bvh[:3, 3]) * scale
            offset = (bind_p @ fig.translations[a:b][..., None].astype(np.float64))[..., 0] \
                * scale
            offset[:, roots_] = pos[:, roots_]
        else:
            pos, offset, _ = block(a, b, False)
        lo, hi = np.minimum(lo, pos.min(axis=(0, 1))), np.maximum(hi, pos.max(axis=(0, 1)))
        drift = np.maximum(drift, np.abs(offset - rest_offset[None]).max(axis=(0, 2)))
    size = max(float(np.max(hi - lo)) if nf else 0.0, 1e-12)
    moves = [parents[j] < 0 or drift[j] > 1e-6 * size for j in range(nj)]

    def channels():
        """The MOTION lines, a block of frames at a time, angles unwrapped across blocks."""
        last = None
        bar = progress.stage("writing", total=nf)
        for a in range(0, nf, BLOCK):
            bar.update(min(nf, a + BLOCK) - a)
            _pos, offset, raw = block(a, min(nf, a + BLOCK), True)
            raw = np.unwrap(raw if last is None else np.concatenate([last[None], raw]),
                            axis=0)[0 if last is None else 1:]
            last = raw[-1]
            angles = np.degrees(raw)
            yield format_rows(np.stack([offset[:, j] if kind == "offset" else angles[:, j]
                                        for kind, j in columns], axis=1).reshape(len(raw), -1))

    lines, columns = ["HIERARCHY"], []
    bvh_names, renamed = _bvh_names(names)
    warnings += [f"{out}: warning: joints {a!r} and {b!r} are both {c!r} with white space "
                 f"made '_'; the second is written as {d!r}" for a, b, c, d in renamed]

    def open_joint(j, depth):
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
            columns.append(("offset", j))
        columns.append(("angles", j))
        if j in end_site or not children[j]:
            # a leaf joint that is its parent's only child is the parent's End Site; any
            # other leaf gets an End Site where it is (BVH joints end in one)
            e = rest_offset[end_site[j]] if j in end_site else np.zeros(3)
            lines.extend([f"{pad}\tEnd Site", f"{pad}\t{{",
                          f"{pad}\t\tOFFSET {e[0]:.6f} {e[1]:.6f} {e[2]:.6f}", f"{pad}\t}}"])
            return []
        return list(children[j])

    roots = [j for j in range(nj) if parents[j] < 0]
    if len(roots) != 1:
        raise UsageError(f"{take}: the skeleton has {len(roots)} roots; BVH holds one")
    # depth first, children in order, with an explicit stack: any depth, no recursion
    stack = [(roots[0], 0, None)]
    while stack:
        j, depth, kids = stack.pop()
        if kids is None:
            kids = open_joint(j, depth)
        if kids:
            stack.append((j, depth, kids[1:]))
            stack.append((kids[0], depth + 1, None))
        else:
            lines.append("\t" * depth + "}")
    fps = fig.fps
    lines += ["MOTION", f"Frames: {len(times)}", f"Frame Time: {1.0 / fps:.7f}"]
    with atomic_output(out, force=force) as tmp:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write("\n".join(lines) + "\n")
            for text in channels():
                fh.write(text)
    return ExportResult(output=str(out), source=str(take), frames=len(times), joints=nj,
                        fps=float(fps), order=order, up_axis=up_axis, warnings=warnings,
                        seconds=time.perf_counter() - t0)


def export_fbx(take, out, *, up_axis: str | None = None,
               meters_per_unit: float | None = None, ascii: bool = False, mesh: bool = False,
               version: int = 7400, allow_stale: bool = False,
               force: bool = False) -> ExportResult:
    """Write the composed take ``take`` (a USD file) to ``out`` (.fbx): binary FBX
    ``version`` (7400; 7500 and later with 64-bit records), or ASCII FBX with ``ascii``. The
    joints keep their names and hierarchy, every whole frame of the stage's range is a key
    at FBX time = time code / timeCodesPerSecond, lengths are in the stage's unit
    (``UnitScaleFactor`` = metersPerUnit × 100; ``meters_per_unit`` another) and the axes
    the stage's up axis (or ``up_axis``, "Y" or "Z": the take turned to stand along it).
    Rotations are XYZ Euler degrees from the joints' quaternions. ``mesh`` adds the skinned
    figure (the take's own, or the character's for a retarget) in its bind pose. A take
    with a stale layer is refused unless ``allow_stale``."""
    from .._version import __version__
    from ..motion.rotations import quat_to_matrix
    from ..write.fbx import encode_ascii, encode_binary
    from ..motion.rotations import euler_angles, to_axes
    from ..write.fbx_take import FbxTakeData, best_orders, continuous_euler, take_document
    t0 = time.perf_counter()
    out = Path(out)
    if out.suffix.lower() != ".fbx":
        raise UsageError(f"{out}: export_fbx writes .fbx")
    if version not in (7400, 7500, 7700):
        raise UsageError(f"<<version>> must be 7400, 7500 or 7700, not {version!r}")
    if meters_per_unit is not None and not (np.isfinite(meters_per_unit) and
                                            1e-9 <= meters_per_unit <= 1e9):
        raise UsageError(f"<<meters_per_unit>> must be a number from 1e-09 to 1e+09, not "
                         f"{meters_per_unit!r}")
    check_target(out, sources=[take], force=force)
    stage, fig, warnings = open_take(take, what="export", allow_stale=allow_stale,
                                     dtype=np.float32)
    up_axis = _check_up_axis(up_axis or "XYZ"[fig.up])
    unit = float(meters_per_unit or fig.meters_per_unit)
    scale = fig.meters_per_unit / unit           # stage units to the file's
    place = np.eye(4)
    place[:3, :3] = _axis_turn(fig.up, "XYZ".index(up_axis))
    place = place @ fig.to_world                 # the skeleton into the file's frame
    _root, skel_prim, _anim = fig.prims
    skel = UsdSkel.Skeleton(skel_prim)
    nj, nf = len(fig.names), len(fig.times)
    bind = np.array(skel.GetBindTransformsAttr().Get() or [], dtype=np.float64)
    bind = bind.transpose(0, 2, 1) if bind.shape == (nj, 4, 4) else fig.rest_world()
    figure = _skinned_figure(stage, skel_prim, fig, place, scale) if mesh else None
    if mesh and figure is None:
        raise UsageError(f"{take}: holds no mesh bound to its skeleton, so there is no "
                         f"figure to export (leave out <<mesh>>)")
    fig.prims = (None, None, None)
    del stage, skel, skel_prim, _root, _anim
    roots = fig.parents < 0
    rest = np.array(fig.rest, dtype=np.float64)
    rest[roots] = place @ rest[roots]
    rest[:, :3, 3] *= scale
    bind_world = place @ bind
    bind_world[:, :3, 3] *= scale
    translations = np.empty((nf, nj, 3), dtype=np.float32)
    rotations = np.empty((nf, nj, 3), dtype=np.float32)

    def local(frames):
        """(B, J, 4, 4) the joints' local transforms of ``frames`` (a slice or indices) in
        the file's frame."""
        q = np.asarray(fig.rotations[frames], dtype=np.float64)
        m = np.zeros(q.shape[:2] + (4, 4))
        # unit in float64 first: a float32 quaternion's norm is off by ~1e-7, which the
        # Euler angles of a turn near gimbal lock would magnify
        m[..., :3, :3] = quat_to_matrix(q / np.linalg.norm(q, axis=-1, keepdims=True))
        m[..., :3, 3] = fig.translations[frames]
        m[..., 3, 3] = 1.0
        m[:, roots] = place @ m[:, roots]
        m[..., :3, 3] *= scale
        return m

    # each joint's rotation order: the one whose middle angle stays furthest from gimbal
    # lock over (up to 4,096 evenly spread frames of) the take
    sample = np.unique(np.linspace(0, max(nf - 1, 0), min(nf, 4096)).astype(np.int64))
    orders = best_orders(np.concatenate([local(sample), rest[None]])[..., :3, :3]) if nf \
        else ["XYZ"] * nj
    groups = {o: np.array([j for j in range(nj) if orders[j] == o]) for o in set(orders)}
    last = None
    bar = progress.stage("writing", total=nf)
    for a in range(0, nf, BLOCK):
        b = min(nf, a + BLOCK)
        bar.update(b - a)
        m = local(slice(a, b))
        angles = np.empty((b - a, nj, 3))
        for o, js in groups.items():
            angles[:, js] = euler_angles(m[:, js, :3, :3], o)
        # no key jumps a turn or flips through gimbal lock: each joint's path continues
        angles = continuous_euler(angles, last)
        last = angles[-1]
        for o, js in groups.items():
            rotations[a:b, js] = to_axes(angles[:, js], o)
        translations[a:b] = m[..., :3, 3]
    data = FbxTakeData(names=list(fig.names), parents=np.asarray(fig.parents), rest=rest,
                       bind_world=bind_world, codes=np.asarray(fig.times, dtype=np.float64),
                       fps=float(fig.fps), translations=translations, rotations=rotations,
                       scales=None, up_axis=up_axis, meters_per_unit=unit,
                       stack=Path(take).stem, creator=f"mocap2usd {__version__}",
                       mesh=figure, orders=orders)
    nodes = take_document(data, binary=not ascii, version=version)
    del data, translations, rotations
    pieces = encode_ascii(nodes, version) if ascii else encode_binary(nodes, version)
    del nodes
    with atomic_output(out, force=force) as tmp:
        with open(tmp, "wb") as fh:
            fh.writelines(pieces)
    return ExportResult(output=str(out), source=str(take), frames=nf, joints=nj,
                        fps=float(fig.fps), order="XYZ", up_axis=up_axis, warnings=warnings,
                        seconds=time.perf_counter() - t0)


def _skinned_figure(stage, skel_prim, fig, place, scale):
    """The mesh bound to the take's skeleton as an :class:`~mocap2usd.write.fbx_take.FbxMesh`
    in the file's frame (``place``) and unit (``scale``) at its bind pose (points through
    its geomBindTransform), joint influences in the skeleton's joint order; None when no
    mesh is bound."""
    from ..write.fbx_take import FbxMesh
    root = UsdSkel.Root.Find(skel_prim) if skel_prim else None
    if not root:
        return None
    cache = UsdSkel.Cache()
    cache.Populate(root, Usd.TraverseInstanceProxies())
    for binding in cache.ComputeSkelBindings(root, Usd.TraverseInstanceProxies()):
        if binding.GetSkeleton().GetPrim() != skel_prim:
            continue
        for target in binding.GetSkinningTargets():
            mesh = UsdGeom.Mesh(target.GetPrim())
            if not mesh:
                continue
            points = np.array(mesh.GetPointsAttr().Get() or [], dtype=np.float64)
            counts = np.array(mesh.GetFaceVertexCountsAttr().Get() or [], dtype=np.int64)
            indices = np.array(mesh.GetFaceVertexIndicesAttr().Get() or [], dtype=np.int64)
            if not len(points) or not len(counts):
                continue
            geom = np.array(target.GetGeomBindTransform(), dtype=np.float64).T
            world = (place @ geom @ np.c_[points, np.ones(len(points))].T).T[:, :3] * scale
            joints, weights = target.GetJointIndicesPrimvar(), target.GetJointWeightsPrimvar()
            k = target.GetNumInfluencesPerComponent()
            ji = np.array(joints.Get(), dtype=np.int64).reshape(-1, k)
            jw = np.array(weights.Get(), dtype=np.float64).reshape(-1, k)
            if target.IsRigidlyDeformed():
                ji, jw = np.repeat(ji, len(points), 0), np.repeat(jw, len(points), 0)
            mapper = target.GetJointMapper()
            if mapper and not mapper.IsIdentity():
                order = list(target.GetJointOrder())
                index = {str(n): i for i, n in enumerate(fig.paths)}
                remap = np.array([index.get(str(n), -1) for n in order], dtype=np.int64)
                ji = remap[ji]
                jw = np.where(ji < 0, 0.0, jw)
                ji = np.where(ji < 0, 0, ji)
            faces = np.split(indices, np.cumsum(counts)[:-1])
            return FbxMesh(name=target.GetPrim().GetName(), points=world, faces=faces,
                           joints=ji, weights=jw)
    return None


#: Frames computed and written at a time: a long take's matrices and text are never all
#: held at once.
BLOCK = 8192
#: Digits of the integer part :func:`format_rows` writes itself; larger values go through
#: Python's own formatting.
_INT_DIGITS = 12


_SIX = []
_POWERS = 10 ** np.arange(1, 13, dtype=np.int64)      # 10, 100, ..., 10**12


def _six_digits() -> np.ndarray:
    """(1000000, 6) uint8: the ASCII digits of 000000 ... 999999 (made once)."""
    if not _SIX:
        n = np.arange(1_000_000)
        _SIX.append(np.stack([ord("0") + (n // 10 ** (5 - k)) % 10 for k in range(6)],
                             axis=1).astype(np.uint8))
    return _SIX[0]


def format_rows(data: np.ndarray) -> str:
    """The rows of ``data`` (N, C) as text, one line each, values ``%.6f`` separated by one
    space: the same text as Python's formatting, made with numpy digit arithmetic (a
    value's 6-decimal rounding, then its ASCII digits, leading zeros dropped), many times
    faster than formatting 10 million numbers one by one."""
    data = np.asarray(data, dtype=np.float64)
    n, c = data.shape
    if not n:
        return ""
    scaled = np.abs(data) * 1e6
    if not np.isfinite(data).all() or scaled.max() >= 10 ** (_INT_DIGITS + 6) or c == 0:
        return "".join(" ".join(f"{v:.6f}" for v in row) + "\n" for row in data)
    q = np.rint(scaled).astype(np.int64)
    # where the scaled value sits within a hair of a half, numpy's product may round the
    # other way from the exact decimal: let Python decide those few
    near = np.abs(scaled - np.floor(scaled) - 0.5) < 1e-6
    if near.any():
        idx = np.argwhere(near)
        for i, j in idx:
            q[i, j] = int(round(abs(float(f"{data[i, j]:.6f}")) * 1e6))
    neg = np.signbit(data)
    whole, frac = np.divmod(q, 1_000_000)
    table = _six_digits()
    # six integer digits, or twelve where a value needs them
    wide = bool(whole.max() >= 1_000_000)
    nd = 12 if wide else 6
    width = 1 + nd + 1 + 6 + 1                  # sign, digits, point, 6 decimals, separator
    out = np.empty((n, c, width), dtype=np.uint8)
    out[..., 0] = ord("-")
    if wide:
        high, low = np.divmod(whole, 1_000_000)
        out[..., 1:7] = table[high]
        out[..., 7:13] = table[low]
    else:
        out[..., 1:7] = table[whole]
    out[..., 1 + nd] = ord(".")
    out[..., 2 + nd:8 + nd] = table[frac]
    out[..., -1] = ord(" ")
    out[:, -1, -1] = ord("\n")
    # the integer part's own digits (at least the units digit), and the sign where negative
    digits = 1 + np.searchsorted(_POWERS[:nd - 1], whole, side="right")
    keep = np.empty(out.shape, dtype=bool)
    keep[..., 0] = neg
    keep[..., 1:1 + nd] = np.arange(nd, 0, -1) <= digits[..., None]
    keep[..., 1 + nd:] = True
    return out[keep].tobytes().decode("ascii")


def _bvh_names(names) -> tuple:
    """(names BVH readers can split on white space, [(first, second, shared, new)]): white
    space made ``_``, and a name that then repeats an earlier one made unique with a
    number, so no two JOINT lines name the same joint."""
    out, taken, renamed = [], {}, []
    for j, n in enumerate(names):
        name = "".join("_" if c.isspace() else c for c in str(n)) or f"joint{j}"
        if name in taken:
            k = 2
            while f"{name}_{k}" in taken:
                k += 1
            renamed.append((names[taken[name]], str(n), name, f"{name}_{k}"))
            name = f"{name}_{k}"
        taken[name] = j
        out.append(name)
    return out, renamed


def _check_up_axis(up_axis) -> str:
    axis = str(up_axis).upper()
    if axis not in ("Y", "Z"):
        raise UsageError(f"<<up_axis>> must be Y or Z, not {up_axis!r}")
    return axis


def _axis_turn(src_up: int, dst_up: int) -> np.ndarray:
    """(3, 3) the rotation taking a ``src_up`` world (1: Y, 2: Z) to a ``dst_up`` one:
    ±90° about X (Y-up to Z-up takes +Y to +Z and +Z to -Y), or the identity."""
    if src_up == dst_up:
        return np.eye(3)
    m = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])      # +90° about X: Y-up -> Z-up
    return m if (src_up, dst_up) == (1, 2) else m.T


def _fit_dofs(m: np.ndarray, axes: list):
    """((F, k) angles, (F,) residual) of rotations (F, 3, 3) written with one or two fixed
    axes applied in order (``axes`` like ["x", "z"]: M = Rz(θ1) · Rx(θ0)), solved axis by
    axis (well conditioned at any angle); the residual is the largest matrix element the
    dofs cannot reach."""
    eye = np.eye(3)
    e = [eye["xyz".index(a)] for a in axes]

    def angle_about(rot, axis):
        v = eye[(int(np.argmax(axis)) + 1) % 3]            # a vector across the axis
        w = np.cross(axis, v)
        rv = rot @ v
        return np.arctan2(rv @ w, rv @ v)
    if len(axes) == 1:
        th = [angle_about(m, e[0])]
    else:
        # the second rotation takes the first axis where M takes it
        u = m @ e[0]
        th2 = np.arctan2(u @ np.cross(e[1], e[0]), u @ e[0])
        first = np.swapaxes(axis_matrix(axes[1], th2), -1, -2) @ m
        th = [angle_about(first, e[0]), th2]
    ang = np.stack(th, axis=1)
    rebuilt = euler_matrix(ang, "".join(axes).upper())
    return ang, np.abs(rebuilt - m).max(axis=(1, 2))


def export_amc(take, out, *, asf, drop: bool = False, allow_stale: bool = False,
               force: bool = False) -> ExportResult:
    """Write the composed take ``take`` as an AMC file for the Acclaim skeleton ``asf`` (the
    ASF it was converted from): each bone's own rotation dofs, in its dof order, the root's
    translation, angles as the ASF says (degrees unless ``angle rad``), frame numbers = the
    stage's time codes. A pose a bone's dofs cannot express (a 1-dof knee turned about
    another axis, after a retarget or an edit) is refused naming the joint and frame, unless
    ``drop``: then the rotation the dofs can express is written and the rest dropped. A
    take with a stale layer is refused unless ``allow_stale``."""
    from ..read.asf import read_asf
    from ..motion.kinematics import axis_matrices, joint_frames
    from ..motion.placement import turn_to_up_axis
    from ..motion.rotations import quat_to_matrix
    t0 = time.perf_counter()
    out = Path(out)
    if out.suffix.lower() != ".amc":
        raise UsageError(f"{out}: export_amc writes .amc")
    check_target(out, sources=[take, asf], force=force)
    stage = open_stage(take)
    warnings = check_fresh(stage, take, allow_stale=allow_stale)
    prov = dict(stage.GetRootLayer().customLayerData).get("mocap2usd", {})
    if "retarget" in prov:
        raise UsageError(f"{take}: a retarget plays on the character's skeleton, which no "
                         f"ASF describes; export it as BVH, or export the take before the "
                         f"retarget as AMC")
    if "asf" not in prov:
        raise UsageError(f"{take}: the take did not come from an Acclaim ASF/AMC pair (its "
                         f"provenance names no ASF); export it as BVH instead")
    skel = read_asf(asf)
    fig = read_take(stage, what="export", dtype=np.float32)      # the samples' precision
    stage_mpu = UsdGeom.GetStageMetersPerUnit(stage)
    # the stage's own copy of every sample is no longer needed
    fig.prims = (None, None, None)
    del stage
    trim_heap()
    names = list(fig.names)
    missing = [b.name for b in skel.bones if b.name not in names]
    if missing:
        raise UsageError(f"{asf}: bone '{missing[0]}' is not a joint of {take} (is this the "
                         f"take's skeleton?)")
    for b in skel.bones[1:]:
        if any(d in ("tx", "ty", "tz", "l") for d in b.dofs):
            raise UsageError(f"{asf}: bone '{b.name}' has translation or length dofs, which "
                             f"AMC export does not write back yet")
    times = fig.times
    j_of = [names.index(b.name) for b in skel.bones]
    c = axis_matrices(skel)
    r = quat_to_matrix(joint_frames(skel, prov.get("joint_orient", "asf")))
    src_mpu = float(prov.get("source_meters_per_unit", skel.meters_per_unit))
    scale = src_mpu / stage_mpu
    q = quat_to_matrix(turn_to_up_axis(prov.get("up_axis", "Y")))    # placement's turn
    shift = np.array(list(prov.get("placement_translation", (0.0, 0.0, 0.0))), dtype=float)
    degrees = not skel.radians
    lines = ["#!OML:ASF " + Path(asf).name, f"# written by mocap2usd from {Path(take).name}",
             ":FULLY-SPECIFIED", ":DEGREES" if degrees else ":RADIANS"]
    values = {}
    for bi, bone in enumerate(skel.bones):
        rot_dofs = [d for d in bone.dofs if d.startswith("r")]
        lb = quat_to_matrix(fig.rotations[:, j_of[bi]])           # (F, 3, 3), one joint
        if bi == 0:
            m = c[0].T @ q.T @ lb @ r[0].T
        else:
            p = bone.parent
            m = c[bi].T @ c[p] @ r[p] @ lb @ r[bi].T
        cols = {}
        if rot_dofs:
            if len(rot_dofs) == 3:
                listed = "".join(d[1].upper() for d in reversed(rot_dofs))
                ang = euler_from_matrices(m, listed)[:, ::-1]      # back in dof order
                rest = np.zeros(len(times))
            else:
                ang, rest = _fit_dofs(m, [d[1] for d in rot_dofs])
            off = np.flatnonzero(rest > 1e-5)
            if len(off) and not drop:
                f = int(off[0])
                raise UsageError(f"{take}: joint '{bone.name}' at frame {times[f]:g} turns "
                                 f"about {np.degrees(np.arcsin(min(rest[f], 1.0))):.3g} "
                                 f"degrees about an axis its dofs ({' '.join(bone.dofs)}) "
                                 f"cannot express; use <<drop=True>> to write what they can")
            ang = np.unwrap(ang, axis=0)
            for n, d in enumerate(rot_dofs):
                cols[d] = np.degrees(ang[:, n]) if degrees else ang[:, n]
        elif bi:
            if np.abs(m - np.eye(3)).max() > 1e-5 and not drop:
                raise UsageError(f"{take}: joint '{bone.name}' turns, but has no dofs in "
                                 f"{Path(asf).name}; use <<drop=True>> to leave it at rest")
        if bi == 0:
            tr = fig.translations[:, j_of[0]].astype(np.float64)
            pos = (tr - shift) @ q / scale          # undo placement and units: ASF units
            for n, d in enumerate(("tx", "ty", "tz")):
                cols[d] = pos[:, n]
        values[bone.name] = [cols[d] for d in bone.dofs] if bone.dofs else []
    # one "%" per bone line ("%.6g" per value), a block of frames at a time
    moving = [b for b in skel.bones if b.dofs]
    forms = [b.name + " " + " ".join(["%.6g"] * len(b.dofs)) for b in moving]
    table = [np.stack(values.pop(b.name), axis=1) for b in moving]       # (F, dofs) each
    fps = float(fig.fps)
    del fig, values                  # the take and its columns are in the table now

    def frames_text():
        bar = progress.stage("writing", total=len(times))
        for a in range(0, len(times), BLOCK):
            bar.update(min(len(times), a + BLOCK) - a)
            rows = [t[a:a + BLOCK].tolist() for t in table]
            out_lines = []
            for k, t in enumerate(times[a:a + BLOCK].tolist()):
                out_lines.append(str(int(t)))
                out_lines += [form % tuple(r[k]) for form, r in zip(forms, rows)]
            yield "\n".join(out_lines) + "\n"
    with atomic_output(out, force=force) as tmp:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write("\n".join(lines) + "\n")
            for text in frames_text():
                fh.write(text)
    return ExportResult(output=str(out), source=str(take), frames=len(times),
                        joints=len(skel), fps=fps, order="asf",
                        up_axis="Y", warnings=warnings,
                        seconds=time.perf_counter() - t0)
