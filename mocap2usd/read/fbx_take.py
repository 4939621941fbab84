"""FBX takes: an FBX file's animated skeleton as the Skeleton and Motion the other readers make.

The fourth layer of the FBX reader (document → scene → curves → take). The skeleton is the
file's ``LimbNode`` hierarchy (``Root`` and ``Limb`` models count too; several limb trees
under one ``Null``, as Blender writes an armature with several root bones, take that Null as
their root). Each frame of the chosen animation stack (``LocalStart``..``LocalStop`` at the
file's rate, else the span of its keys) is evaluated with the whole FBX transform model
(:func:`~mocap2usd.read.fbx_scene.local_matrix`, batched over frames; the stack's layers
blended, :func:`stack_curves`), ancestors above the skeleton included, then expressed as BVH expresses a figure (:mod:`mocap2usd.read.bvh`):

* the rest pose is the bind pose of a skinned mesh's clusters where the file has one (their
  ``TransformLink``), else the models' own ``Lcl`` values; every joint's axis frame is the
  world frame at rest, so a joint's rotation at a frame is its world rotation's change from rest,
  relative to its parent's change (``G_j = R_j(t) · R_j(rest)ᵀ``, local ``G_parentᵀ · G_j``),
  as XYZ Euler angles (matrix ``Rz · Ry · Rx``, recomposed in float64 to ~1e-15);
* a joint's offset is its position relative to its parent in the parent's rest-aligned
  frame (``G_parentᵀ · (p_j − p_parent)``): constant for a rigid limb, a translation
  channel where it changes (animated translation or scale);
* positions are the file's units in the right-handed Y-up frame its axis system maps to
  (:func:`~mocap2usd.read.fbx_scene.axis_matrix`); ``Skeleton.meters_per_unit`` is the
  file's unit.

So a joint's world position at every frame is the FBX SDK's, to float64 rounding, and a
joint's world rotation is its FBX one times its rest rotation's inverse. Time code of a frame
= FBX time × rate (FBX time 0 is frame 0, as Maya and MotionBuilder number it).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace

import numpy as np

from ..errors import ParseError, located_warning
from ..files import sha256, trim_heap
from ..motion.rotations import (euler_angles, euler_matrix, quat_power, quat_slerp,
                                quat_to_matrix, to_axes)
from . import fbx6_takes
from .bvh import _assemble
from .fbx_anim import animation_layers, evaluate, frame_rate, stacks, ticks_per_second
from .fbx_scene import (FbxScene, _properties, axis_matrix, local_matrix, local_parts,
                        read_fbx_scene)

__all__ = ["read_fbx_take", "skeleton_models", "world_transforms", "skinned_figure",
           "stack_curves", "Layered",
           "FbxFigure", "euler_matrices", "euler_xyz",
           "SKELETON_KINDS", "BLOCK_FRAMES", "DEFAULT_FBX_FPS"]

#: Model kinds that are joints of a skeleton.
SKELETON_KINDS = ("LimbNode", "Limb", "Root")
#: Frames evaluated at once (bounds memory: joints × BLOCK_FRAMES × 4 × 4 float64).
BLOCK_FRAMES = 16384
#: Below this turn (radians) at every frame a joint is taken not to turn (float32 curves
#: and matrices wobble by ~1e-7).
STILL_TURN = 5e-7
#: The rate of a file whose GlobalSettings state none (TimeMode 0, the FBX SDK's default).
DEFAULT_FBX_FPS = 30.0


def skeleton_models(scene: FbxScene) -> tuple:
    """(root id, [joint ids parent-first], warnings) of the file's skeleton. ParseError when
    it has no skeleton models."""
    models = scene.models
    limbs = {m.id for m in models.values() if m.kind in SKELETON_KINDS}
    if not limbs:
        kinds = {}
        for m in models.values():
            kinds[m.kind or "model"] = kinds.get(m.kind or "model", 0) + 1
        held = ", ".join(f"{n} {k}" for k, n in sorted(kinds.items())) or "no models"
        raise ParseError(scene.document.path, None,
                         f"no skeleton in this FBX file (no LimbNode models; it holds {held})")
    tops = [i for i in limbs if models[i].parent not in limbs]
    warnings = []

    def chain(mid):                       # the model and its ancestors, nearest first
        out = [mid]
        while models[out[-1]].parent:
            out.append(models[out[-1]].parent)
        return out

    def size(top):
        n, stack = 0, [top]
        while stack:
            m = stack.pop()
            n += m in limbs
            stack.extend(models[m].children)
        return n

    if len(tops) == 1:
        root = tops[0]
    else:
        # the nearest model every top hangs from; several separate skeletons: the largest
        common = set(chain(tops[0])[1:])
        for t in tops[1:]:
            common &= set(chain(t)[1:])
        near = [a for a in chain(tops[0])[1:] if a in common]
        if near:
            root = near[0]
        else:
            by_size = sorted(tops, key=lambda t: (-size(t), models[t].name))
            root = by_size[0]
            warnings.append(located_warning(
                scene.document.path, None,
                f"holds {len(tops)} separate skeletons "
                f"({', '.join(models[t].name for t in by_size)}); the take is "
                f"{models[root].name!r}'s, the largest"))
    # the root and every skeleton model below it (and the models between them), parents first
    order, stack = [], [root]
    below = {}
    while stack:
        m = stack.pop()
        order.append(m)
        stack.extend(reversed(models[m].children))
    for m in reversed(order):            # a model stays if it is a limb or holds one
        below[m] = m in limbs or any(below[c] for c in models[m].children)
    joints = [m for m in order if below[m] or m == root]
    return root, joints, warnings


def euler_matrices(degrees: np.ndarray, order: str = "XYZ") -> np.ndarray:
    """(F, 3, 3) rotations of (F, 3) Euler angles (degrees about X, Y, Z) applied about the
    axes of ``order`` first to last (column vectors: "XYZ" is Rz·Ry·Rx)."""
    d = np.radians(np.asarray(degrees, dtype=np.float64))
    return euler_matrix(d[..., ["XYZ".index(a) for a in order]], order)


def euler_xyz(m: np.ndarray) -> np.ndarray:
    """(F, 3) degrees (about X, Y, Z; applied X first: ``m = Rz · Ry · Rx``) of (F, 3, 3)
    rotation matrices, recomposing to them within ~2e-8 (the threshold below which Y is
    taken as ±90°: the Z angle is then 0 and X takes the whole turn about the shared axis)."""
    m = np.asarray(m, dtype=np.float64)
    cy = np.hypot(m[..., 0, 0], m[..., 1, 0])
    y = np.arctan2(-m[..., 2, 0], cy)
    regular = cy > 1e-8
    x = np.where(regular, np.arctan2(m[..., 2, 1], m[..., 2, 2]),
                 np.arctan2(-m[..., 1, 2], m[..., 1, 1]))
    z = np.where(regular, np.arctan2(m[..., 1, 0], m[..., 0, 0]), 0.0)
    return np.degrees(np.stack([x, y, z], axis=-1))


_ANIMATED = ("Lcl Translation", "Lcl Rotation", "Lcl Scaling")


class Layered(list):
    """A property's base-layer channels [X, Y, Z], with ``above`` the layers over it that
    animate it too: [(layer, channels)] (layers as :func:`~mocap2usd.read.fbx_anim.
    animation_layers` gives them)."""

    def __init__(self, base, above=()):
        super().__init__(base)
        self.above = list(above)


def _channels(entry) -> list:
    """Every channel of a property's entry, the layers above included."""
    out = list(entry)
    for _, chans in getattr(entry, "above", []):
        out += list(chans)
    return out


def stack_curves(scene: FbxScene, stack=None) -> dict:
    """The curves of the stack ``stack`` (default the first) with its layers: as
    :func:`~mocap2usd.read.fbx_anim.model_curves` gives the base layer's, a property the
    layers above animate as a :class:`Layered` entry (what :func:`world_transforms` blends).
    An FBX 6 file's takes stand for its stacks."""
    if _has_v6_takes(scene):
        found = fbx6_takes.takes(scene)
        return _layered(fbx6_takes.take_layers(scene, stack if stack is not None else
                                               found[0][0])) if found else {}
    return _layered(animation_layers(scene, stack))


def _layered(layers: list) -> dict:
    """The curves of a stack's layers as :func:`model_curves` gives one layer's, properties
    that layers above the base animate as :class:`Layered` entries (muted layers left
    out)."""
    curves = {m: dict(p) for m, p in layers[0]["curves"].items()} if layers else {}
    for layer in layers[1:]:
        if int(layer["props"].get("Mute", [0])[0] or 0):
            continue
        for mid, props in layer["curves"].items():
            for prop, chans in props.items():
                own = curves.setdefault(mid, {})
                entry = own.get(prop)
                if not isinstance(entry, Layered):
                    entry = own[prop] = Layered(entry or [None, None, None])
                entry.above.append((layer, chans))
    return curves


def _blend(prop, values, above, times, order) -> np.ndarray:
    """(T, 3) a property's values with the layers above the base blended in, in order, each
    by its weight (its Weight, 0-100, or its curve; clamped to 0..1): an additive layer
    (BlendMode 0) adds its values (scales: multiplies by them raised to the weight with
    ScaleAccumulationMode 0, adds them with 1); an override-passthrough layer (2) moves the
    values towards its own (scales geometrically with ScaleAccumulationMode 0); an override
    layer (1) replaces them whatever its weight (MotionBuilder's and Maya's opaque
    override). Rotations by channel (RotationAccumulationMode 1) or as turns (0)."""
    for layer, chans in above:
        props = layer["props"]
        w = (evaluate(layer["weight"], times) if layer["weight"] is not None else
             np.full(len(times), float(props.get("Weight", [100.0])[0]))) / 100.0
        w = np.where(w > 0.99999, 1.0, np.maximum(w, 0.0))
        mode = int(props.get("BlendMode", [0])[0])
        multiply = prop == "Lcl Scaling" and \
            int(props.get("ScaleAccumulationMode", [0])[0]) == 0
        # what a channel the layer leaves alone adds: nothing (1 where scales multiply)
        rest = 1.0 if multiply else 0.0
        given = np.stack([evaluate(ch, times) if ch is not None else
                          (np.full(len(times), rest) if mode == 0 else values[:, i])
                          for i, ch in enumerate(chans)], axis=1)
        by_turn = prop == "Lcl Rotation" and int(props.get("RotationAccumulationMode",
                                                            [0])[0]) == 0
        if mode not in (0, 2):                 # override: opaque
            values = given
        elif by_turn:
            a, b = _quats(values, order), _quats(given, order)
            q = _quat_mul(a, quat_power(b, w)) if mode == 0 else quat_slerp(a, b, w)
            values = to_axes(euler_angles(quat_to_matrix(q), order), order)
        elif multiply:
            values = values * _power(given, w[:, None]) if mode == 0 else \
                _power(values, 1.0 - w[:, None]) * _power(given, w[:, None])
        elif mode == 0:
            values = values + w[:, None] * given
        else:
            values = values + w[:, None] * (given - values)
    return values


def _power(v, e) -> np.ndarray:
    """|v|^e with v's sign (1 at e <= 0, v at e >= 1): a scale raised to a layer's weight."""
    e = np.broadcast_to(e, np.shape(v))
    return np.where(e <= 0, 1.0, np.where(e >= 1, v, np.sign(v) * np.abs(v) ** np.clip(e, 0,
                                                                                        1)))


def _quats(degrees, order) -> np.ndarray:
    from ..motion.rotations import matrix_to_quat
    return matrix_to_quat(euler_matrices(degrees, order))


def _quat_mul(a, b) -> np.ndarray:
    """(T, 4) a · b, quaternions (x, y, z, w)."""
    from ..motion.rotations import quat_multiply
    return quat_multiply(a, b)


def _local_block(model, curves, times) -> tuple:
    """The model's local transform at ``times``: ((T, 4, 4), (T, 3) its Lcl Scaling)."""
    own = curves.get(model.id, {})
    n = len(times)
    if not any(p in own for p in _ANIMATED):
        scale = model.vector("Lcl Scaling", (1.0, 1.0, 1.0))
        return (np.broadcast_to(local_matrix(model), (n, 4, 4)),
                np.broadcast_to(scale, (n, 3)))
    a, b, c, order = local_parts(model)
    plain = all(np.array_equal(m, np.eye(4)) for m in (a, b, c))
    values = {}
    for prop in _ANIMATED:
        base = model.vector(prop, (1.0, 1.0, 1.0) if prop == "Lcl Scaling" else (0.0,) * 3)
        channels = own.get(prop, [None, None, None])
        values[prop] = np.stack([evaluate(ch, times) if ch is not None else
                                 np.full(n, base[i])
                                 for i, ch in enumerate(channels)], axis=1)
        if isinstance(channels, Layered):
            values[prop] = _blend(prop, values[prop], channels.above, times, order)
    r = euler_matrices(values["Lcl Rotation"], order)
    if plain:                            # no pivots, offsets, pre- or post-rotation: T·R·S
        out = np.zeros((n, 4, 4))
        out[:, :3, :3] = r * values["Lcl Scaling"][:, None, :]
        out[:, :3, 3] = values["Lcl Translation"]
        out[:, 3, 3] = 1.0
        return out, values["Lcl Scaling"]
    if "Lcl Scaling" not in own:
        # T·A·R·B·S·C with S constant: A·R·(B·S·C), T only adding to the translation
        tail = b @ np.diag([*values["Lcl Scaling"][0], 1.0]) @ c
        out = np.empty((n, 4, 4))
        out[:, :3, :3] = a[:3, :3] @ (r @ tail[:3, :3])
        out[:, :3, 3] = (a[:3, :3] @ (r @ tail[:3, 3])[..., None])[..., 0] + a[:3, 3] + \
            values["Lcl Translation"]
        out[:, 3] = a[3]
        return out, values["Lcl Scaling"]
    t = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    t[:, :3, 3] = values["Lcl Translation"]
    turn = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    turn[:, :3, :3] = r
    s = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    s[:, [0, 1, 2], [0, 1, 2]] = values["Lcl Scaling"]
    return t @ a @ turn @ b @ s @ c, values["Lcl Scaling"]


def _without_scale(local: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """(T, 4, 4) local transforms with their Lcl Scaling (T, 3) taken out of the linear
    part (a zero scale left as it is)."""
    out = np.array(local)
    out[:, :3, :3] = local[:, :3, :3] / np.where(scale == 0, 1.0, scale)[:, None, :]
    return out


def _rotation_part(m: np.ndarray, sheared: bool = True) -> np.ndarray:
    """(…, 3, 3) the rotation of (…, 3, 3) linear parts with a scale along their own axes:
    each column divided by its length (exact for any such scale; a sheared frame, from
    non-uniform scale above a rotated child, gets its nearest rotation; ``sheared`` False
    says none can be)."""
    q = m / np.sqrt(np.einsum("...ij,...ij->...j", m, m))[..., None, :]
    if not sheared:
        return q
    skew = np.abs(np.swapaxes(q, -1, -2) @ q - np.eye(3)).max() if q.size else 0.0
    if skew > 1e-6:
        u, _, vt = np.linalg.svd(q)
        d = np.sign(np.linalg.det(u @ vt))
        u[..., :, 2] *= d[..., None]
        q = u @ vt
    return q


def _stack_span(scene, stack_id, curves, fps, span=None) -> tuple:
    """(first, last, stated) frame numbers to sample: the stack's LocalStart..LocalStop
    (an FBX 6 take's LocalTime, ``span`` in seconds; stated True), else the keys' span;
    (0, 0, False) without either."""
    if span is not None:
        stated = span[1] > span[0]
        t0, t1 = span
    else:
        node = next((n for n in scene.document.node("Objects").children_named(
            "AnimationStack") if n.props and n.props[0] == stack_id), None)
        props = _properties(node) if node is not None else {}
        start, stop = props.get("LocalStart"), props.get("LocalStop")
        stated = bool(start and stop and int(stop[0]) > int(start[0]))
        if stated:
            ticks = ticks_per_second(scene)
            t0, t1 = int(start[0]) / ticks, int(stop[0]) / ticks
    if not stated:
        keys = [c.times for props in curves.values() for chans in props.values()
                for c in _channels(chans) if c is not None and len(c.times)]
        if not keys:
            return 0, 0, False
        t0 = min(float(k[0]) for k in keys)
        t1 = max(float(k[-1]) for k in keys)
    # frame times are rounded by exporters to their ticks: within a thousandth of a frame
    first = int(np.ceil(t0 * fps - 1e-3))
    last = int(np.floor(t1 * fps + 1e-3))
    return first, max(first, last), stated


@dataclass
class FbxFigure:
    """The skinned meshes bound to a take's skeleton, as one mesh in the bind pose:
    ``points`` (V, 3) world positions (the reader's Y-up frame, file units), ``counts`` (P,)
    and ``indices`` (sum of counts,) its polygons, ``joints``/``weights`` (V, K) the bones
    (skeleton indices) that move each point and their weights (summing to 1; 0 for none),
    ``names`` the meshes it was made from."""

    points: np.ndarray
    counts: np.ndarray
    indices: np.ndarray
    joints: np.ndarray
    weights: np.ndarray
    names: list


def _fbx_matrix(values) -> np.ndarray:
    """A stored FBX matrix (16 numbers, the translation last) as a 4×4 column-vector
    transform."""
    return np.asarray(values, dtype=np.float64).reshape(4, 4).T


def skinned_figure(scene: FbxScene, joints: list, axes: np.ndarray) -> tuple:
    """({joint index: (4, 4) bind world transform} of the joints a cluster binds, the
    :class:`FbxFigure` of the meshes skinned to them or None, warnings). A cluster's
    ``TransformLink`` is its joint's world at bind and ``Transform`` (as files store it)
    the mesh's world at bind in that joint's space, so a point's world at bind is
    ``TransformLink · Transform · Geometric · point`` (the same through every cluster of a
    mesh; ``Geometric`` the mesh model's geometric transform)."""
    doc = scene.document
    objects = doc.node("Objects")
    nodes = {n.props[0]: n for n in objects.children if n.props} if objects else {}
    up = {}                                   # child -> its parents by OO connections
    for c in doc.node("Connections").children if doc.node("Connections") else []:
        if len(c.props) >= 3 and c.props[0] == "OO":
            up.setdefault(c.props[1], []).append(c.props[2])
    index = {mid: k for k, mid in enumerate(joints)}
    clusters = [n for n in nodes.values() if n.name == "Deformer" and len(n.props) > 2 and
                n.props[2] == "Cluster"]
    links, by_geometry, warnings = {}, {}, []
    for cl in clusters:
        limb = next((c for c, ps in up.items() if cl.props[0] in ps and c in index), None)
        link, form = cl.child("TransformLink"), cl.child("Transform")
        if limb is None or link is None or form is None or not link.props or \
                np.asarray(link.props[0]).size != 16 or np.asarray(form.props[0]).size != 16:
            continue
        k = index[limb]
        tl = axes @ _fbx_matrix(link.props[0])
        form_m = _fbx_matrix(form.props[0])
        if not (np.isfinite(tl).all() and np.isfinite(form_m).all()) or \
                abs(np.linalg.det(tl[:3, :3])) < 1e-12:
            warnings.append(located_warning(
                doc.path, None if doc.binary else cl.where,
                f"cluster {_label(cl)!r}: its bind matrices are not a transform; left out"))
            continue
        links.setdefault(k, tl)                # the first mesh's bind is the skeleton's
        skins = up.get(cl.props[0], [])
        geometry = next((g for sk in skins for g in up.get(sk, []) if g in nodes and
                         nodes[g].name == "Geometry"), None)
        if geometry is not None:
            by_geometry.setdefault(geometry, []).append((k, cl, tl, tl @ form_m))
            skin = next((nodes[sk] for sk in skins if sk in nodes), None)
            kind = skin.child("SkinningType") if skin is not None else None
            if kind is not None and kind.props and str(kind.props[0]) in (
                    "DualQuaternion", "Blend") and not any(
                    "dual-quaternion" in w for w in warnings):
                warnings.append(located_warning(
                    doc.path, None, f"a mesh is skinned by {str(kind.props[0])!r} "
                                    f"(dual-quaternion) blending, which USD does not have: "
                                    f"the take's figure blends its joints linearly"))
    parts = []
    for geometry, bound in by_geometry.items():
        node = nodes[geometry]
        where = None if doc.binary else node.where
        verts, polys = node.child("Vertices"), node.child("PolygonVertexIndex")
        if verts is None or polys is None or not verts.props or not polys.props:
            continue
        points = np.asarray(verts.props[0], dtype=np.float64).ravel()
        if points.size % 3 or not np.isfinite(points).all():
            raise ParseError(doc.path, where, f"geometry {_label(node)!r}: its Vertices are "
                                              f"not whole x, y, z triples of numbers")
        points = points.reshape(-1, 3)
        flat = np.asarray(polys.props[0], dtype=np.int64).ravel()
        ends = np.flatnonzero(flat < 0)
        if not len(ends) or ends[-1] != len(flat) - 1:
            raise ParseError(doc.path, where, f"geometry {_label(node)!r}: its "
                                              f"PolygonVertexIndex does not end a polygon")
        indices = np.where(flat < 0, -flat - 1, flat)
        if len(indices) and (indices.min() < 0 or indices.max() >= len(points)):
            raise ParseError(doc.path, where, f"geometry {_label(node)!r}: a polygon names "
                                              f"a vertex it does not have")
        counts = np.diff(np.concatenate([[-1], ends]))
        # the mesh model's geometric transform moves its points within it, before anything
        model = next((m for m in up.get(geometry, []) if m in scene.models), None)
        name = scene.models[model].name if model is not None else _label(node)
        geometric = _geometric(scene.models[model]) if model is not None else np.eye(4)
        to_world = bound[0][3] @ geometric
        if any(np.abs(m @ geometric - to_world).max() > 1e-4 * max(1.0, np.abs(to_world).max())
               for _, _, _, m in bound):
            warnings.append(located_warning(doc.path, None, f"mesh {name!r}: its clusters "
                                            f"disagree on where it was bound; the first "
                                            f"one's is used"))
        world = points @ to_world[:3, :3].T + to_world[:3, 3]
        vtx, jnt, wgt, moves = [], [], [], []
        for k, cl, tl, _ in bound:
            ix, wt = cl.child("Indexes"), cl.child("Weights")
            if ix is None or wt is None or not ix.props or not wt.props:
                continue
            ix = np.asarray(ix.props[0], dtype=np.int64).ravel()
            wt = np.asarray(wt.props[0], dtype=np.float64).ravel()
            if len(ix) != len(wt) or (len(ix) and (ix.min() < 0 or ix.max() >= len(points))):
                raise ParseError(doc.path, None if doc.binary else cl.where,
                                 f"cluster {_label(cl)!r}: its Indexes and Weights do not "
                                 f"fit its geometry's {len(points)} vertices")
            keep = wt > 0
            vtx.append(ix[keep])
            jnt.append(np.full(int(keep.sum()), k))
            wgt.append(wt[keep])
            # a mesh bound at another pose than the skeleton's is carried into its bind
            moves.append(np.broadcast_to(links[k] @ np.linalg.inv(tl), (int(keep.sum()), 4, 4)))
        vtx = np.concatenate(vtx) if vtx else np.zeros(0, dtype=np.int64)
        jnt = np.concatenate(jnt) if jnt else np.zeros(0, dtype=np.int64)
        wgt = np.concatenate(wgt) if wgt else np.zeros(0)
        moves = np.concatenate(moves) if moves else np.zeros((0, 4, 4))
        if len(moves) and np.abs(moves - np.eye(4)).max() > 1e-9:
            total = np.bincount(vtx, wgt, minlength=len(points))
            moved = np.zeros((len(points), 3))
            np.add.at(moved, vtx, wgt[:, None] * (np.einsum("nij,nj->ni", moves[:, :3, :3],
                                                            world[vtx]) + moves[:, :3, 3]))
            world = np.where(total[:, None] > 0, moved / np.where(total > 0, total, 1)[:, None],
                             world)
        # a point no cluster moves goes with the joint the mesh hangs from (else the root)
        loose = np.setdiff1d(np.arange(len(points)), vtx)
        if len(loose):
            holder = model
            while holder and holder not in index:
                holder = scene.models[holder].parent if holder in scene.models else 0
            k = index.get(holder, 0)
            warnings.append(located_warning(
                doc.path, None, f"mesh {name!r}: {len(loose)} of its {len(points)} points "
                                f"have no skin weights; they move with "
                                f"{scene.models[joints[k]].name!r}"))
            vtx = np.concatenate([vtx, loose])
            jnt = np.concatenate([jnt, np.full(len(loose), k)])
            wgt = np.concatenate([wgt, np.ones(len(loose))])
        parts.append((name, world, counts, indices, vtx, jnt, wgt))
    if not parts:
        return links, None, warnings
    most = max(int(np.bincount(v).max()) if len(v) else 1 for *_, v, _, _ in parts)
    base, names, pts, cnt, idx, jnt_all, wgt_all = 0, [], [], [], [], [], []
    for name, world, counts, indices, vtx, jnt, wgt in parts:
        order = np.lexsort((-wgt, vtx))        # by vertex, heaviest first
        vtx, jnt, wgt = vtx[order], jnt[order], wgt[order]
        first = np.searchsorted(vtx, vtx)      # each entry's slot within its vertex
        slot = np.arange(len(vtx)) - first
        j = np.zeros((len(world), most), dtype=np.int64)
        w = np.zeros((len(world), most))
        j[vtx, slot], w[vtx, slot] = jnt, wgt
        total = w.sum(axis=1, keepdims=True)
        w = np.where(total > 0, w / np.where(total > 0, total, 1), 0.0)
        names.append(name)
        pts.append(world)
        cnt.append(counts)
        idx.append(indices + base)
        jnt_all.append(j)
        wgt_all.append(w)
        base += len(world)
    figure = FbxFigure(np.concatenate(pts), np.concatenate(cnt).astype(np.int32),
                       np.concatenate(idx).astype(np.int32), np.concatenate(jnt_all),
                       np.concatenate(wgt_all), names)
    return links, figure, warnings


def _geometric(model) -> np.ndarray:
    """(4, 4) a model's geometric transform (GeometricTranslation · GeometricRotation (XYZ)
    · GeometricScaling): it places the model's geometry, not its children."""
    m = np.eye(4)
    m[:3, :3] = euler_matrices(model.vector("GeometricRotation")[None])[0] * \
        model.vector("GeometricScaling", (1.0, 1.0, 1.0))[None, :]
    m[:3, 3] = model.vector("GeometricTranslation")
    return m


def _label(node) -> str:
    return str(node.props[1]).split("::", 1)[-1].split("\x00", 1)[0] if len(node.props) > 1 \
        else str(node.props[0])


def _has_v6_takes(scene) -> bool:
    """True when an FBX 6 file (no animation stacks) keeps its animation in its Takes
    section (a take holds keys)."""
    if scene.document.version >= 7000 or stacks(scene):
        return False
    takes = scene.document.node("Takes")
    stack = [c for c in takes.children if c.name == "Take"] if takes is not None else []
    while stack:
        node = stack.pop()
        if node.name == "Key" or node.name == "KeyCount" and node.props and node.props[0]:
            return True
        stack.extend(node.children)
    return False


def read_fbx_take(path, take: str | None = None):
    """Read the skeleton and its animation from an FBX file: (Skeleton, Motion) as
    :func:`~mocap2usd.read.bvh.read_bvh` returns them (module docstring), with
    ``Motion.fps`` the file's rate, ``Motion.frames`` FBX frame numbers, and
    ``Skeleton.header`` {"stack": the stack read, "stacks": all of them}. ``take`` names
    the animation stack (default: the first)."""
    path = os.fspath(path)
    scene = read_fbx_scene(path)
    root, joints, warnings = skeleton_models(scene)
    fps = frame_rate(scene)
    if fps is None:
        fps = DEFAULT_FBX_FPS
        warnings.append(located_warning(
            path, None, f"states no frame rate (GlobalSettings TimeMode 0); read at "
                        f"{DEFAULT_FBX_FPS:g} fps, the FBX default (set <<fps>> if the "
                        f"capture ran at another)"))
    found = stacks(scene)
    # an FBX 6 file keeps its animation in its Takes section, a take for a stack
    v6 = _has_v6_takes(scene)
    if v6:
        found = fbx6_takes.takes(scene)
    if take is not None and not found:
        raise ParseError(path, None, f"no animation stack {take!r}: the file has none")
    stack_id = None
    if found:
        match = [s for s in found if take in (None, s[1]) or take == str(s[0])]
        if not match:
            raise ParseError(path, None, f"no animation stack {take!r} (stacks: "
                                         f"{', '.join(n for _, n in found)})")
        stack_id, stack_name = match[0]
        curves = _layered(fbx6_takes.take_layers(scene, stack_id) if v6 else
                          animation_layers(scene, stack_id))
        # the curves hold their times in seconds now: the file's tick arrays can go
        for node in scene.document.node("Objects").children_named("AnimationCurve"):
            node.children = [c for c in node.children if c.name != "KeyTime"]

    else:
        stack_name, curves = None, {}
    ancestors = []
    m = scene.models[root].parent
    while m:
        ancestors.append(m)
        m = scene.models[m].parent
    chain = list(reversed(ancestors)) + joints
    # only the transforms of the skeleton and the models it hangs from move it
    curves = {mid: {p: c for p, c in curves.get(mid, {}).items() if p in _ANIMATED and
                    any(ch is not None and len(ch.times) for ch in _channels(c))}
              for mid in chain}
    curves = {mid: props for mid, props in curves.items() if props}
    scaled = [scene.models[mid].name for mid in chain if any(
        c is not None and len(c.values) > 1 and np.ptp(c.values) > 1e-6
        for c in _channels(curves.get(mid, {}).get("Lcl Scaling", [])))]
    if scaled:
        warnings.append(located_warning(
            path, None, f"{len(scaled)} joint{'s' if len(scaled) != 1 else ''} "
                        f"({', '.join(scaled[:3])}{', ...' if len(scaled) > 3 else ''}) "
                        f"scale over the take: the take keeps every joint's position and "
                        f"turn, not its scale, so a mesh skinned to them deforms without it"))
    first, last, stated = _stack_span(scene, stack_id, curves, fps,
                                      fbx6_takes.take_span(scene, stack_id) if v6 else None) \
        if found else (0, 0, False)
    if not curves:
        if stated:
            warnings.append(located_warning(
                path, None, f"nothing moves the skeleton in stack {stack_name!r}: its "
                            f"{last - first + 1} frames hold the rest pose"))
        else:
            warnings.append(located_warning(
                path, None, "no animation of the skeleton " +
                (f"in stack {stack_name!r}" if stack_name else "(no animation stack)") +
                "; the take is one frame of the rest pose"))
            first = last = 0
    frames = np.arange(first, last + 1)
    index = {mid: k for k, mid in enumerate(joints)}
    parent = [index.get(scene.models[mid].parent, -1) for mid in joints]
    axes = np.eye(4)
    axes[:3, :3] = axis_matrix(scene.settings)
    rest_world = world_transforms(scene, {}, np.zeros(1), axes, chain)
    # a skinned mesh's clusters hold the bind pose: where they do, it is the rest pose
    links, figure, more = skinned_figure(scene, joints, axes)
    warnings += more
    rest, rebound = {mid: rest_world[mid][0] for mid in joints}, set()
    for k, mid in enumerate(joints):
        if k in links:
            rest[mid] = links[k]
            rebound.add(k)
        elif parent[k] in rebound:            # unbound below a bound joint: its Lcl offset
            up = joints[parent[k]]
            rest[mid] = rest[up] @ np.linalg.inv(rest_world[up][0]) @ rest_world[mid][0]
            rebound.add(k)
    rest_pos = np.stack([rest[mid][:3, 3] for mid in joints])
    rest_rot = np.stack([_rotation_part(rest[mid][:3, :3]) for mid in joints])
    # shear needs a non-uniform scale somewhere in the chain: without one, no check; and
    # with no scale at all the linear parts are rotations already
    sheared = any("Lcl Scaling" in curves.get(mid, {}) or
                  np.ptp(scene.models[mid].vector("Lcl Scaling", (1.0, 1.0, 1.0))) > 0
                  for mid in chain)
    # (a scale within 1e-6 of 1, a float32 file's rounding of it, is taken as 1: its
    # rotations are then off by no more than the file's own precision)
    unscaled = not sheared and all(
        np.abs(scene.models[mid].vector("Lcl Scaling", (1.0, 1.0, 1.0)) - 1).max() < 1e-6
        for mid in chain)
    offsets = rest_pos.copy()
    offsets[1:] -= rest_pos[parent[1:]] if len(joints) > 1 else 0.0
    # which offsets may move: the root's; with no scale, only a joint with translation
    # curves or a pivot its rotation swings (the rest are rigid by construction); with
    # scale, any. The columns are laid out once (BVH's: tx ty tz where it may move, then
    # rz ry rx) and filled a block at a time; those that turn out rigid are dropped after.
    def may_move(k):
        if k == 0 or not unscaled:
            return True
        model, own = scene.models[joints[k]], curves.get(joints[k], {})
        pivots = any(np.any(model.vector(p) != 0) for p in ("RotationPivot", "ScalingPivot",
                                                          "RotationOffset", "ScalingOffset"))
        return "Lcl Translation" in own or (pivots and "Lcl Rotation" in own)
    moving = [may_move(k) for k in range(len(joints))]
    column, width = [], 0
    for k in range(len(joints)):
        column.append(width)
        width += 6 if moving[k] else 3
    raw = np.empty((len(frames), width), order="F")    # read column by column after
    top = chain[:len(ancestors) + 1]                    # the models above the skeleton
    unit = scene.meters_per_unit
    binary = scene.document.binary
    for lo in range(0, len(frames), BLOCK_FRAMES):
        times = frames[lo:lo + BLOCK_FRAMES] / fps
        rows = slice(lo, lo + len(times))
        if unscaled:
            # no scale anywhere: a joint's rest-relative rotation and offset follow from its
            # own local transform (R_p(rest) · L_j · R_j(rest)ᵀ, R_p(rest) · t_j), whatever
            # its inherit type; only the root needs the world above it
            w = world_transforms(scene, curves, times, axes, top)[root]
            blocks = [(w[:, :3, :3] @ rest_rot[0].T, w[:, :3, 3])]
            for k in range(1, len(joints)):
                local, _ = _local_block(scene.models[joints[k]], curves, times)
                up = rest_rot[parent[k]]
                blocks.append((up @ local[:, :3, :3] @ rest_rot[k].T,
                               local[:, :3, 3] @ up.T if moving[k] else None))
        else:
            world = world_transforms(scene, curves, times, axes, chain)
            change, blocks = [], []                     # G_j: world change from rest
            for k, mid in enumerate(joints):
                w = world[mid]
                g = _rotation_part(w[:, :3, :3], sheared) @ rest_rot[k].T
                change.append(g)
                if parent[k] < 0:
                    blocks.append((g, w[:, :3, 3]))
                    continue
                gp = change[parent[k]]
                blocks.append((np.swapaxes(gp, -1, -2) @ g,
                               np.einsum("fji,fj->fi", gp, w[:, :3, 3] -
                                         world[joints[parent[k]]][:, :3, 3])))
            del world, change
        for k, (local, offset) in enumerate(blocks):
            at = column[k]
            if moving[k]:
                raw[rows, at:at + 3] = offset
                at += 3
            raw[rows, at:at + 3] = euler_xyz(local)[:, ::-1]   # listed Z Y X: Rz·Ry·Rx
        del blocks
    extent = float(np.ptp(rest_pos, axis=0).max()) if len(joints) > 1 else 0.0
    # an offset that changes by less than this is rigid (float32 curves and matrices wobble
    # by ~1e-7 of the figure): dropping the wobble moves no joint by more than 1e-6 of it
    still = 1e-6 * extent if extent > 0 else 1e-9
    specs = []
    for k, mid in enumerate(joints):
        model = scene.models[mid]
        cols = list(range(column[k], column[k] + (6 if moving[k] else 3)))
        varies = k == 0 or (moving[k] and float(np.abs(
            raw[:, cols[:3]] - offsets[k]).max(initial=0.0)) > still)
        # a joint that never turns from its rest (an end joint, an Acclaim joint with no
        # dofs) within the file's float32 wobble needs no rotation channels: dropping
        # STILL_TURN moves nothing below it by more than that fraction of its distance
        turns = k == 0 or float(np.abs(raw[:, cols[-3:]]).max(initial=0.0)) > \
            np.degrees(STILL_TURN)
        channels = (["tx", "ty", "tz"] if varies else []) + (["rz", "ry", "rx"] if turns
                                                             else [])
        picked = (cols[:3] if varies else []) + (cols[-3:] if turns else [])
        specs.append({"name": model.name, "parent": parent[k], "line": None
                      if binary else model.where,
                      "offset": [float(v) for v in offsets[k]], "channels": channels,
                      "end": None, "columns": picked})
    curves.clear()                      # the file's arrays are not needed any more
    scene.document.nodes.clear()
    trim_heap()
    skel, motion = _assemble(path, sha256(path), specs, raw, 1.0 / fps)
    del raw
    trim_heap()
    skel = replace(skel, units={"length": f"{unit!r} m"}, unit_meters=unit,
                   header={"stack": stack_name, "stacks": [n for _, n in found]},
                   warnings=warnings, figure=figure)
    motion = replace(motion, skeleton=skel, frames=frames, fps=float(fps),
                     frame_time=1.0 / fps, header=[f"stack {stack_name}"] if stack_name
                     else [])
    return skel, motion


def world_transforms(scene, curves, times, axes=None, chain=None) -> dict:
    """{model id: (T, 4, 4)} world transforms of ``chain`` (model ids, parents first; by
    default every model of the scene) at ``times`` (seconds),
    (4×4, column vectors) in the frame ``axes`` (4×4, default identity: the file's own
    axes) maps the file's axes to, file units. ``curves`` as
    :func:`~mocap2usd.read.fbx_anim.model_curves` gives them ({} for the rest pose).

    ``InheritType`` as Maya and the FBX SDK mean it (and ufbx evaluates it): 1 (RSrs) the
    parent's whole transform; 2 (Rrs, Maya's segment scale compensate) not the parent's own
    scale: the child hangs from the parent's unscaled world, its translation scaled by the
    parent's scale, its scale times the scale the parent itself inherited that way; 0 (RrSs)
    the same with the parent's scale taken as a componentwise factor of the child's."""
    if chain is None:
        chain, stack = [], list(reversed(scene.roots))
        while stack:
            chain.append(stack.pop())
            stack.extend(reversed(scene.models[chain[-1]].children))
    times = np.atleast_1d(np.asarray(times, dtype=np.float64))
    n = len(times)
    ones = np.ones((n, 3))
    world, unscaled, inherited, scale_from = {}, {}, {}, {}
    top = np.broadcast_to(np.eye(4) if axes is None else axes, (n, 4, 4))
    modes = {mid: int(scene.models[mid].number("InheritType", 1)) for mid in chain}
    # the unscaled world is needed only where a child does not inherit its parent's scale
    wanted = {scene.models[mid].parent for mid in chain if modes[mid] in (0, 2)}
    for mid in chain:
        model = scene.models[mid]
        local, scale = _local_block(model, curves, times)
        mode = modes[mid]
        parent = model.parent if model.parent in world else None
        if parent is None or mode not in (0, 2):
            above = world[parent] if parent is not None else top
            world[mid] = above @ local
            if mid in wanted:
                unscaled[mid] = above @ _without_scale(local, scale)
            inherited[mid] = scale
            scale_from[mid] = None
            continue
        turn = _without_scale(local, scale)
        scale_from[mid] = parent if mode == 0 else scale_from[parent]
        by = inherited[scale_from[mid]] if scale_from[mid] is not None else ones
        mine = scale * by
        turn[:, :3, 3] *= inherited[parent]
        scaled = turn.copy()
        scaled[:, :3, :3] *= mine[:, None, :]
        world[mid] = unscaled[parent] @ scaled
        unscaled[mid] = unscaled[parent] @ turn
        inherited[mid] = mine
    return world
