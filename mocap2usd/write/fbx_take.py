"""FBX takes out: a skeleton's joints and their baked animation as the nodes of an FBX 7.x
document (:mod:`mocap2usd.write.fbx` writes them to a file).

Each joint is a ``LimbNode`` model (with its ``LimbNode`` node attribute) parented by
``Connections`` as the joints are, named as the take names it; its ``Lcl`` properties are
its rest (bind) transform and its curves the animation: ``Lcl Rotation`` for every joint,
``Lcl Translation`` for the joints whose translation moves, ``Lcl Scaling`` for those whose
scale is not 1 throughout; one key a frame, linear, in one ``AnimationStack`` with one
``AnimationLayer``. Rotations are Euler angles in degrees in each joint's
``RotationOrder`` (XYZ, the matrix ``Rz · Ry · Rx``, unless another order keeps the joint's
middle angle clearly further from gimbal lock over the take), continuous over time so no
key jumps a turn or flips. Frame ``k`` at time
code ``c`` is at FBX time ``c / fps`` (KTime: 46,186,158,000 ticks a second), so a reader
that takes time × rate as the time code gets the take's own time codes back.

The skinned figure (``mesh``): a ``Mesh`` model with its ``Geometry`` (points in the bind
pose, polygons), a ``Skin`` deformer with one ``Cluster`` per joint that moves points
(``Indexes``/``Weights``; ``Transform`` the mesh's bind transform, ``TransformLink`` the
joint's), and a ``BindPose`` pose holding every joint's bind transform.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..read.fbx import FbxNode
from ..read.fbx_anim import KTIME_PER_SECOND, TIME_MODES
from ..motion.rotations import euler_angles, to_axes
from .fbx import CREATION_TIME, FILE_ID, Int64, object_name

__all__ = ["FbxTakeData", "FbxMesh", "take_document", "time_mode", "continuous_euler",
           "best_orders", "ORDER_CODES"]

#: FBX RotationOrder codes by order (the axes in the order they apply, first to last).
ORDER_CODES = {"XYZ": 0, "XZY": 1, "YZX": 2, "YXZ": 3, "ZXY": 4, "ZYX": 5}


def best_orders(m: np.ndarray) -> list:
    """The rotation order for each joint of (S, J, 3, 3) sampled rotations whose middle
    angle stays furthest from ±90° (gimbal lock, where float32 Euler keys lose precision
    and the path swings): the order "abc" has sin(middle) = ±m[c, a]."""
    worst = {o: np.abs(m[..., "XYZ".index(o[2]), "XYZ".index(o[0])]).max(axis=0)
             for o in ORDER_CODES}
    names = list(ORDER_CODES)
    table = np.stack([worst[o] for o in names])          # (6, J)
    # XYZ unless another order is clearly further from the lock
    best = np.where(table[0] <= table.min(axis=0) + 1e-3, 0, table.argmin(axis=0))
    return [names[i] for i in best]


def continuous_euler(angles: np.ndarray, before: np.ndarray | None = None) -> np.ndarray:
    """(F, ..., 3) XYZ Euler degrees made continuous over frames (axis 0): each frame takes
    whichever of its two equivalent triples, (x, y, z) or (x + 180, 180 - y, z + 180),
    continues the path (a turn through Y = ±90° flips X and Z by about 180° in the first
    form; the path keeps the other form until it turns back), then each channel is
    unwrapped so no step between frames exceeds 180°. ``before`` (..., 3): the last frame
    of the block before, already continuous, for a long take done a block at a time."""
    def wrap(v):
        return (v + 180.0) % 360.0 - 180.0

    def twin(v):
        return np.stack([v[..., 0] + 180.0, 180.0 - v[..., 1], v[..., 2] + 180.0], axis=-1)

    form = wrap(np.asarray(angles, dtype=np.float64))
    other = twin(form)
    step = np.abs(wrap(np.diff(form, axis=0)))
    flip = (step[..., 0] > 90.0) & (step[..., 2] > 90.0)
    parity = np.concatenate([np.zeros((1,) + flip.shape[1:], dtype=np.int64),
                             np.cumsum(flip, axis=0)])
    if before is None:
        start = 0
    else:                                # the form of the first frame nearer the last one
        near = np.abs(wrap(form[0] - before)).max(axis=-1)
        start = (np.abs(wrap(other[0] - before)).max(axis=-1) < near).astype(np.int64)
    chosen = np.where(((parity + start) % 2 == 1)[..., None], other, form)
    if before is not None:
        chosen = np.concatenate([np.asarray(before, dtype=np.float64)[None], chosen])
    out = np.unwrap(chosen, axis=0, period=360.0)
    # where a channel jumps anyway (a step over 90°: a cut in the capture), it starts again
    # within ±180°: unwrapping across cuts would pile up turns that float32 keys cannot
    # hold exactly, and a jump is a jump whichever way round it is written
    steps = np.abs(np.diff(out, axis=0)) > 90.0
    if steps.any():
        frames = np.arange(1, len(out)).reshape((-1,) + (1,) * (out.ndim - 1))
        cut = np.maximum.accumulate(np.where(steps, frames, 0), axis=0)
        at = np.take_along_axis(out[1:], cut - 1, axis=0)
        shift = np.where(cut > 0, 360.0 * np.round(at / 360.0), 0.0)
        out[1:] -= shift
    return out if before is None else out[1:]


@dataclass
class FbxMesh:
    """A figure mesh in the bind pose: ``points`` (V, 3), ``faces`` a list of point index
    sequences, ``joints``/``weights`` (V, K) the joints that move each point and by how
    much (weights summing to 1; a weight of 0 is no influence)."""

    name: str
    points: np.ndarray
    faces: list
    joints: np.ndarray
    weights: np.ndarray


@dataclass
class FbxTakeData:
    """What one FBX take holds, in the file's frame and unit.

    ``names`` (J,) and ``parents`` (J,) the joints, parents first (-1 for a root);
    ``rest`` (J, 4, 4) each joint's rest transform relative to its parent (column vectors;
    a root's is its world transform); ``bind_world`` (J, 4, 4) their world transforms at
    rest; ``codes`` (F,) the frames' time codes at ``fps``; ``translations`` (F, J, 3)
    local translations, ``rotations`` (F, J, 3) local XYZ Euler degrees, ``scales`` (F, J,
    3) local scales or None for all 1; ``up_axis`` "Y" or "Z"; ``meters_per_unit``.
    """

    names: list
    parents: np.ndarray
    rest: np.ndarray
    bind_world: np.ndarray
    codes: np.ndarray
    fps: float
    translations: np.ndarray
    rotations: np.ndarray
    scales: np.ndarray | None
    up_axis: str
    meters_per_unit: float
    stack: str
    creator: str
    mesh: FbxMesh | None = None
    #: (J,) each joint's rotation order ("XYZ" ...; ``rotations`` hold its angles in their
    #: X, Y, Z slots); None: XYZ for all
    orders: list | None = None


def time_mode(fps: float) -> int:
    """GlobalSettings TimeMode for a rate: the named mode that is exactly it, else 14
    (custom, with CustomFrameRate)."""
    for mode, rate in TIME_MODES.items():
        if mode not in (7, 9) and abs(rate - fps) < 1e-9 * fps:   # 7, 9: drop-frame twins
            return mode
    return 14


def _p(name, kind, label, flags, *values) -> FbxNode:
    return FbxNode("P", [name, kind, label, flags, *values])


def _props(*entries) -> FbxNode:
    return FbxNode("Properties70", [], list(entries))


def _vector(name, v, animatable=False) -> FbxNode:
    if name.startswith("Lcl "):
        return _p(name, name, "", "A", *map(float, v))
    return _p(name, "Vector3D", "Vector", "A" if animatable else "", *map(float, v))


def _ktime(seconds) -> np.ndarray:
    return np.rint(np.asarray(seconds, dtype=np.float64) * KTIME_PER_SECOND).astype(np.int64)


def take_document(data: FbxTakeData, *, binary: bool = True, version: int = 7400) -> list:
    """The top-level nodes of an FBX document holding ``data`` (see the module docstring)."""
    ids = iter(range(1_000_000, 10_000_000_000))

    def new_id():
        return Int64(next(ids))

    def name(n, cls):
        return object_name(n, cls, binary)

    nj = len(data.names)
    codes = np.asarray(data.codes, dtype=np.float64)
    ktimes = _ktime(codes / data.fps)
    start, stop = (int(ktimes[0]), int(ktimes[-1])) if len(ktimes) else (0, 0)
    up = 2 if data.up_axis == "Z" else 1
    objects, connections = [], []
    counts = {}

    def add(node, kind):
        objects.append(node)
        counts[kind] = counts.get(kind, 0) + 1

    def connect(child, parent, prop=None):
        connections.append(FbxNode("C", ["OO", child, parent] if prop is None else
                                   ["OP", child, parent, prop]))

    # --- skeleton ---------------------------------------------------------------------------
    model_ids = []
    rest_t = data.rest[:, :3, 3]
    rest_s = np.linalg.norm(data.rest[:, :3, :3], axis=1)
    rest_s = np.where(np.abs(rest_s - 1) < 1e-6, 1.0, rest_s)     # 1, not its rounding
    orders = data.orders or ["XYZ"] * nj
    unit_rest = data.rest[:, :3, :3] / np.where(rest_s == 0, 1, rest_s)[:, None, :]
    rest_r = np.stack([to_axes(euler_angles(unit_rest[j], orders[j]), orders[j])
                       for j in range(nj)]) if nj else np.zeros((0, 3))
    lengths = np.linalg.norm(rest_t, axis=1)
    size = float(np.median(lengths[lengths > 0])) if (lengths > 0).any() else 1.0
    for j, joint in enumerate(data.names):
        mid, aid = new_id(), new_id()
        model_ids.append(mid)
        add(FbxNode("NodeAttribute", [aid, name(joint, "NodeAttribute"), "LimbNode"], [
            _props(_p("Size", "double", "Number", "", float(size))),
            FbxNode("TypeFlags", ["Skeleton"])]), "NodeAttribute")
        add(FbxNode("Model", [mid, name(joint, "Model"), "LimbNode"], [
            FbxNode("Version", [232]),
            _props(_p("RotationActive", "bool", "", "", 1),
                   _p("RotationOrder", "enum", "", "", ORDER_CODES[orders[j]]),
                   _p("InheritType", "enum", "", "", 1),
                   _p("ScalingMax", "Vector3D", "Vector", "", 0.0, 0.0, 0.0),
                   _p("DefaultAttributeIndex", "int", "Integer", "", 0),
                   _vector("Lcl Translation", rest_t[j]),
                   _vector("Lcl Rotation", rest_r[j]),
                   _vector("Lcl Scaling", rest_s[j])),
            FbxNode("Shading", [True]), FbxNode("Culling", ["CullingOff"])]), "Model")
        connect(aid, mid)
    for j in range(nj):
        connect(model_ids[j], model_ids[data.parents[j]] if data.parents[j] >= 0 else Int64(0))

    # --- figure mesh ----------------------------------------------------------------------
    pose_nodes = []
    if data.mesh is not None:
        _mesh_objects(data, model_ids, new_id, name, add, connect, pose_nodes)

    # --- animation --------------------------------------------------------------------------
    stack_id, layer_id = new_id(), new_id()
    add(FbxNode("AnimationStack", [stack_id, name(data.stack, "AnimStack"), ""], [
        _props(_p("LocalStart", "KTime", "Time", "", Int64(start)),
               _p("LocalStop", "KTime", "Time", "", Int64(stop)),
               _p("ReferenceStart", "KTime", "Time", "", Int64(start)),
               _p("ReferenceStop", "KTime", "Time", "", Int64(stop)))]), "AnimationStack")
    add(FbxNode("AnimationLayer", [layer_id, name("BaseLayer", "AnimLayer"), ""]),
        "AnimationLayer")
    connect(layer_id, stack_id)
    flags = np.array([0x4], dtype=np.int32)                   # linear, every key
    attr = np.zeros(4, dtype=np.float32)
    refs = np.array([len(ktimes)], dtype=np.int32)
    for j in range(nj):
        channels = [("R", "Lcl Rotation", data.rotations[:, j])]
        moves = data.translations[:, j]
        # a translation that is its rest value at every frame needs no curve
        if np.any(moves != rest_t[j].astype(np.float32)):
            channels.insert(0, ("T", "Lcl Translation", moves))
        if data.scales is not None and np.any(data.scales[:, j] != 1.0):
            channels.append(("S", "Lcl Scaling", data.scales[:, j]))
        for short, prop, values in channels:
            node_id = new_id()
            values = np.asarray(values, dtype=np.float32)
            first = values[0] if len(values) else np.zeros(3, dtype=np.float32)
            add(FbxNode("AnimationCurveNode", [node_id, name(short, "AnimCurveNode"), ""], [
                _props(*[_p(f"d|{a}", "Number", "", "A", float(first[i]))
                         for i, a in enumerate("XYZ")])]), "AnimationCurveNode")
            connect(node_id, layer_id)
            connect(node_id, model_ids[j], prop)
            for i, axis in enumerate("XYZ"):
                curve_id = new_id()
                add(FbxNode("AnimationCurve", [curve_id, name("", "AnimCurve"), ""], [
                    FbxNode("Default", [float(first[i])]),
                    FbxNode("KeyVer", [4009]),
                    FbxNode("KeyTime", [ktimes]),
                    FbxNode("KeyValueFloat", [np.ascontiguousarray(values[:, i])]),
                    FbxNode("KeyAttrFlags", [flags]),
                    FbxNode("KeyAttrDataFloat", [attr]),
                    FbxNode("KeyAttrRefCount", [refs])]), "AnimationCurve")
                connect(curve_id, node_id, f"d|{axis}")

    # --- the document around them -------------------------------------------------------------
    mode = time_mode(data.fps)
    settings = [
        _p("UpAxis", "int", "Integer", "", up), _p("UpAxisSign", "int", "Integer", "", 1),
        # right-handed: Y up faces +Z; Z up faces -Y (as 3ds Max and Blender write Z up)
        _p("FrontAxis", "int", "Integer", "", 2 if up == 1 else 1),
        _p("FrontAxisSign", "int", "Integer", "", 1 if up == 1 else -1),
        _p("CoordAxis", "int", "Integer", "", 0), _p("CoordAxisSign", "int", "Integer", "", 1),
        _p("OriginalUpAxis", "int", "Integer", "", up),
        _p("OriginalUpAxisSign", "int", "Integer", "", 1),
        _p("UnitScaleFactor", "double", "Number", "", float(data.meters_per_unit * 100)),
        _p("OriginalUnitScaleFactor", "double", "Number", "",
           float(data.meters_per_unit * 100)),
        _p("TimeMode", "enum", "", "", mode),
        _p("TimeProtocol", "enum", "", "", 2),
        _p("SnapOnFrameMode", "enum", "", "", 0),
        _p("TimeSpanStart", "KTime", "Time", "", Int64(start)),
        _p("TimeSpanStop", "KTime", "Time", "", Int64(stop)),
        _p("CustomFrameRate", "double", "Number", "", float(data.fps) if mode == 14 else -1.0)]
    document_id = new_id()
    definitions = [FbxNode("Version", [100]), FbxNode("Count", [1 + sum(counts.values())]),
                   FbxNode("ObjectType", ["GlobalSettings"], [FbxNode("Count", [1])])]
    if pose_nodes:
        counts["Pose"] = len(pose_nodes)
    definitions += [FbxNode("ObjectType", [kind], [FbxNode("Count", [n])])
                    for kind, n in counts.items()]
    take_file = data.stack + ".tak"
    return [
        FbxNode("FBXHeaderExtension", [], [
            FbxNode("FBXHeaderVersion", [1003]), FbxNode("FBXVersion", [version]),
            FbxNode("EncryptionType", [0]),
            FbxNode("CreationTimeStamp", [], [FbxNode("Version", [1000])] + [
                FbxNode(k, [v]) for k, v in (("Year", 1970), ("Month", 1), ("Day", 1),
                                             ("Hour", 10), ("Minute", 0), ("Second", 0),
                                             ("Millisecond", 0))]),
            FbxNode("Creator", [data.creator]),
            FbxNode("OtherFlags", [], [FbxNode("TCDefinition", [127])])]),
        FbxNode("FileId", [FILE_ID]),
        FbxNode("CreationTime", [CREATION_TIME]),
        FbxNode("Creator", [data.creator]),
        FbxNode("GlobalSettings", [], [FbxNode("Version", [1000]), _props(*settings)]),
        FbxNode("Documents", [], [
            FbxNode("Count", [1]),
            FbxNode("Document", [document_id, "Scene", "Scene"], [
                _props(_p("SourceObject", "object", "", ""),
                       _p("ActiveAnimStackName", "KString", "", "", data.stack)),
                FbxNode("RootNode", [Int64(0)])])]),
        FbxNode("References", []),
        FbxNode("Definitions", [], definitions),
        FbxNode("Objects", [], objects + pose_nodes),
        FbxNode("Connections", [], connections),
        FbxNode("Takes", [], [
            FbxNode("Current", [data.stack]),
            FbxNode("Take", [data.stack], [
                FbxNode("FileName", [take_file]),
                FbxNode("LocalTime", [Int64(start), Int64(stop)]),
                FbxNode("ReferenceTime", [Int64(start), Int64(stop)])])]),
    ]


def _matrix(m: np.ndarray) -> np.ndarray:
    """A 4×4 column-vector transform as FBX stores a matrix (16 doubles, row-vector order:
    the translation last)."""
    return np.ascontiguousarray(np.asarray(m, dtype=np.float64).T.reshape(16))


def _mesh_objects(data, model_ids, new_id, name, add, connect, pose_nodes) -> None:
    """The mesh model, its geometry, skin, clusters and bind pose (see the module doc)."""
    mesh = data.mesh
    geometry_id, model_id, skin_id, pose_id = new_id(), new_id(), new_id(), new_id()
    index = []
    for face in mesh.faces:
        face = [int(i) for i in face]
        index += face[:-1] + [-face[-1] - 1]       # a polygon's last index is written -i-1
    add(FbxNode("Geometry", [geometry_id, name(mesh.name, "Geometry"), "Mesh"], [
        FbxNode("Vertices", [np.ascontiguousarray(mesh.points, dtype=np.float64).ravel()]),
        FbxNode("PolygonVertexIndex", [np.array(index, dtype=np.int32)]),
        FbxNode("GeometryVersion", [124])]), "Geometry")
    add(FbxNode("Model", [model_id, name(mesh.name, "Model"), "Mesh"], [
        FbxNode("Version", [232]),
        _props(_p("DefaultAttributeIndex", "int", "Integer", "", 0),
               _vector("Lcl Translation", (0, 0, 0)), _vector("Lcl Rotation", (0, 0, 0)),
               _vector("Lcl Scaling", (1, 1, 1))),
        FbxNode("Shading", [True]), FbxNode("Culling", ["CullingOff"])]), "Model")
    connect(geometry_id, model_id)
    connect(model_id, Int64(0))
    add(FbxNode("Deformer", [skin_id, name(mesh.name, "Deformer"), "Skin"], [
        FbxNode("Version", [101]), FbxNode("Link_DeformAcuracy", [50.0])]), "Deformer")
    connect(skin_id, geometry_id)
    eye = np.eye(4)
    for j, joint in enumerate(data.names):
        hit = mesh.joints == j
        weight = np.where(hit, mesh.weights, 0.0).sum(axis=1)
        points = np.flatnonzero(weight > 0)
        if not len(points):
            continue
        cluster_id = new_id()
        add(FbxNode("Deformer", [cluster_id, name(joint, "SubDeformer"), "Cluster"], [
            FbxNode("Version", [100]), FbxNode("UserData", ["", ""]),
            FbxNode("Indexes", [points.astype(np.int32)]),
            FbxNode("Weights", [weight[points].astype(np.float64)]),
            FbxNode("Transform", [_matrix(np.linalg.inv(data.bind_world[j]))]),
            FbxNode("TransformLink", [_matrix(data.bind_world[j])])]), "Deformer")
        connect(cluster_id, skin_id)
        connect(model_ids[j], cluster_id)
    entries = [FbxNode("PoseNode", [], [FbxNode("Node", [model_id]),
                                        FbxNode("Matrix", [_matrix(eye)])])]
    entries += [FbxNode("PoseNode", [], [FbxNode("Node", [model_ids[j]]),
                                         FbxNode("Matrix", [_matrix(data.bind_world[j])])])
                for j in range(len(data.names))]
    counts_pose = pose_nodes                   # the caller counts what lands here
    counts_pose.append(FbxNode("Pose", [pose_id, name("BindPose", "Pose"), "BindPose"], [
        FbxNode("Type", ["BindPose"]), FbxNode("Version", [100]),
        FbxNode("NbPoseNodes", [len(entries)])] + entries))
