"""FBX scenes: the models of an FBX document, their hierarchy, and their transforms at rest.

The second layer of the FBX reader (:mod:`mocap2usd.read.fbx` reads the node tree). A model
(``Objects/Model``: ``LimbNode``, ``Null``, ``Root``, ``Mesh``, ...) has its properties in
``Properties70`` and its parent through ``Connections`` (``C: "OO", child, parent``; parent 0
is the scene). Its local transform is the FBX SDK's, column vectors::

    L = T · Roff · Rp · Rpre · R · Rpost⁻¹ · Rp⁻¹ · Soff · Sp · S · Sp⁻¹

``T`` Lcl Translation, ``R`` Lcl Rotation in the model's ``RotationOrder`` (0 XYZ: X first,
then Y, then Z, so R = Rz·Ry·Rx; 1 XZY, 2 YZX, 3 YXZ, 4 ZXY, 5 ZYX), ``Rpre``/``Rpost``
PreRotation/PostRotation (always XYZ), ``Roff``/``Rp`` RotationOffset/RotationPivot,
``Soff``/``Sp`` ScalingOffset/ScalingPivot, ``S`` Lcl Scaling; angles in degrees. A world
transform is the parent's times the local one (``InheritType`` 1, RSrs, what exporters write;
the other inherit types differ only under non-uniform scale, and are not modelled yet).

``GlobalSettings`` give the file's axes (``UpAxis``/``FrontAxis``/``CoordAxis`` with signs) and
unit (``UnitScaleFactor`` centimetres per unit): :func:`axis_matrix` turns file coordinates into
a right-handed Y-up frame, :attr:`FbxScene.meters_per_unit` is the unit in metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ParseError
from ..motion.rotations import euler_matrix as rotation_matrix
from .fbx import FbxDocument, read_fbx_document

__all__ = ["FbxModel", "FbxScene", "read_fbx_scene", "local_matrix", "local_parts",
           "euler_matrix",
           "axis_matrix", "ROTATION_ORDERS"]

#: FBX's RotationOrder enum as the axis each rotation is applied about, first to last.
ROTATION_ORDERS = {0: "XYZ", 1: "XZY", 2: "YZX", 3: "YXZ", 4: "ZXY", 5: "ZYX", 6: "XYZ"}


def _is_number(x) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and np.isfinite(float(x))


@dataclass
class FbxModel:
    """One ``Objects/Model``: ``id``, ``name`` (without its ``Model::``), ``kind``
    (``LimbNode``, ``Null``, ``Mesh`` ...), ``props`` {name: values} from Properties70,
    ``parent`` the parent model's id (0: the scene), ``children`` ids, ``where`` its line or
    byte offset in the file."""

    id: int
    name: str
    kind: str
    props: dict = field(default_factory=dict)
    parent: int = 0
    children: list = field(default_factory=list)
    where: int = 0
    #: the properties the model states itself (the rest come from the file's template)
    stated: frozenset = frozenset()
    #: the file it is in, and its line there (None in a binary file)
    path: str = ""
    line: int | None = None

    def vector(self, name: str, default=(0.0, 0.0, 0.0)) -> np.ndarray:
        """(3,) the property's three numbers (``default`` when it has none); ParseError
        naming the model and property when they are not numbers."""
        v = self.props.get(name)
        if v is None or len(v) < 3:
            return np.array(default, dtype=np.float64)
        if not all(_is_number(x) for x in v[:3]):
            raise self.error(f"its {name!r} needs three numbers, not "
                             f"{', '.join(repr(x) for x in v[:3])}")
        return np.array(v[:3], dtype=np.float64)

    def number(self, name: str, default=0):
        """The property's number (``default`` when it has none); ParseError when it is not
        a number."""
        v = self.props.get(name)
        if not v:
            return default
        if not _is_number(v[0]):
            raise self.error(f"its {name!r} needs a number, not {v[0]!r}")
        return v[0]

    def error(self, message: str) -> ParseError:
        """A ParseError about this model, at its line (ASCII files) or in its file."""
        return ParseError(self.path, self.line, f"model {self.name!r}: {message}")


@dataclass
class FbxScene:
    """The models of a document by id (``roots``: the ids whose parent is the scene), the
    document, and the global settings {name: values}."""

    document: FbxDocument
    models: dict
    roots: list
    settings: dict

    @property
    def meters_per_unit(self) -> float:
        """Metres per file unit (``UnitScaleFactor`` is centimetres per unit; default 1)."""
        v = self.settings.get("UnitScaleFactor")
        return float(v[0]) / 100.0 if v else 0.01

    def world_matrices(self) -> dict:
        """{model id: (4, 4) world transform at rest (the Lcl values), file units and axes},
        parents before children, without recursion."""
        out, stack = {}, [(r, np.eye(4)) for r in self.roots]
        while stack:
            mid, parent = stack.pop()
            model = self.models[mid]
            out[mid] = parent @ local_matrix(model)
            stack.extend((c, out[mid]) for c in model.children)
        return out


def _properties(node) -> dict:
    props = {}
    table = node.child("Properties70") or node.child("Properties60")
    for p in table.children if table is not None else []:
        if p.name in ("P", "Property") and p.props:
            # 7.x: name, type, label, flags, values...; 6.x: name, type, flags, values...
            skip = 4 if p.name == "P" else 3
            props[str(p.props[0])] = list(p.props[skip:])
    return props


def _templates(doc: FbxDocument) -> dict:
    """{object type: {property: values}} the file's own defaults (``Definitions``'
    ``PropertyTemplate``s): a model's property not in its Properties70 has this value."""
    out = {}
    definitions = doc.node("Definitions")
    for kind in definitions.children_named("ObjectType") if definitions is not None else []:
        if kind.props:
            template = kind.child("PropertyTemplate")
            if template is not None:
                out.setdefault(str(kind.props[0]), {}).update(_properties(template))
    return out


def _name(text: str) -> str:
    return text.split("::", 1)[1] if "::" in text else text


def read_fbx_scene(path) -> FbxScene:
    """Read ``path`` (binary or ASCII FBX) into its models and settings. ParseError for a
    file with no Objects, or a model whose parent is itself or makes a cycle."""
    doc = read_fbx_document(path)
    if 0 < doc.version < 6100:
        raise ParseError(doc.path, None, f"FBX {doc.version}: files older than 6.1 (6100) lay "
                                         f"out their scene another way; export it again as "
                                         f"FBX 6.1 or later")
    objects = doc.node("Objects")
    if objects is None:
        raise ParseError(doc.path, None, "no Objects in this FBX file")
    defaults = _templates(doc).get("Model", {})
    models = {}
    for node in objects.children_named("Model"):
        if len(node.props) >= 3 and isinstance(node.props[0], int):       # 7.x: id, name, kind
            mid, name, kind = node.props[0], _name(str(node.props[1])), str(node.props[2])
        elif len(node.props) >= 2:                                         # 6.x: name, kind
            mid, name, kind = str(node.props[0]), _name(str(node.props[0])), str(node.props[1])
        else:
            raise ParseError(doc.path, node.where if not doc.binary else None,
                             "a Model record without its id and name")
        own = _properties(node)
        models[mid] = FbxModel(mid, name, kind, {**defaults, **own}, 0, [], node.where,
                               frozenset(own), str(doc.path),
                               None if doc.binary else node.where)
    connections = doc.node("Connections")
    for c in connections.children if connections is not None else []:
        if c.name not in ("C", "Connect") or len(c.props) < 3 or c.props[0] != "OO":
            continue
        child, parent = c.props[1], c.props[2]
        if child in models and parent in models:
            if child == parent:
                raise ParseError(doc.path, None, f"model {models[child].name!r} is its own "
                                                 f"parent")
            models[child].parent = parent
    for m in models.values():
        if m.parent:
            models[m.parent].children.append(m.id)
    # a cycle leaves models that no walk from a root reaches
    roots = [m.id for m in models.values() if not m.parent]
    seen, stack = set(), list(roots)
    while stack:
        mid = stack.pop()
        seen.add(mid)
        stack.extend(models[mid].children)
    if len(seen) != len(models):
        lost = next(m for m in models.values() if m.id not in seen)
        raise ParseError(doc.path, None, f"model {lost.name!r} is in a cycle of parents")
    # FBX 6 files keep their GlobalSettings among the Objects
    settings_node = doc.node("GlobalSettings") or objects.child("GlobalSettings")
    settings = _properties(settings_node) if settings_node is not None else {}
    return FbxScene(doc, models, roots, settings)


def euler_matrix(degrees, order: str = "XYZ") -> np.ndarray:
    """(3, 3) the rotation of Euler angles (degrees about X, Y, Z) applied about the axes
    of ``order`` first to last (column vectors: "XYZ" is Rz·Ry·Rx)."""
    d = np.asarray(degrees, dtype=np.float64)
    return rotation_matrix(np.radians([d["XYZ".index(a)] for a in order]), order)


def _translate(v) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = v
    return m


def _rotate(r) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = r
    return m


def local_parts(model: FbxModel) -> tuple:
    """The static factors around a model's animated ones, ``L = T · A · R · B · S · C``
    (4×4 each: ``A = Roff·Rp·Rpre``, ``B = Rpost⁻¹·Rp⁻¹·Soff·Sp``, ``C = Sp⁻¹``), and the
    order its Lcl Rotation applies in."""
    # RotationActive off: the rotation order, pre- and post-rotation are not applied; only
    # a model's own value counts (templates say 0 while their models' pre-rotations apply,
    # as the FBX SDK's output in ufbx's generated cases shows)
    active = int(model.number("RotationActive", 1)) != 0 or \
        "RotationActive" not in model.stated
    order = ROTATION_ORDERS.get(int(model.number("RotationOrder", 0)), "XYZ") if active \
        else "XYZ"
    rp, sp = _translate(model.vector("RotationPivot")), _translate(model.vector("ScalingPivot"))
    rpre = _rotate(euler_matrix(model.vector("PreRotation"))) if active else np.eye(4)
    rpost = _rotate(euler_matrix(model.vector("PostRotation"))) if active else np.eye(4)
    a = _translate(model.vector("RotationOffset")) @ rp @ rpre
    b = (np.linalg.inv(rpost) @ np.linalg.inv(rp) @ _translate(model.vector("ScalingOffset"))
         @ sp)
    return a, b, np.linalg.inv(sp), order


def local_matrix(model: FbxModel) -> np.ndarray:
    """(4, 4) the model's local transform at rest (see the module docstring)."""
    a, b, c, order = local_parts(model)
    r = _rotate(euler_matrix(model.vector("Lcl Rotation"), order))
    s = np.diag(np.append(model.vector("Lcl Scaling", (1.0, 1.0, 1.0)), 1.0))
    return _translate(model.vector("Lcl Translation")) @ a @ r @ b @ s @ c


def axis_matrix(settings: dict) -> np.ndarray:
    """(3, 3) taking the file's coordinates to a right-handed Y-up frame (X right, Y up, Z
    towards the viewer): from ``UpAxis``, ``FrontAxis``, ``CoordAxis`` and their signs
    (default: Y up, Z front, X right, as Maya and MotionBuilder write)."""
    def get(name, default):
        v = settings.get(name)
        return int(v[0]) if v else default
    up, up_sign = get("UpAxis", 1), get("UpAxisSign", 1)
    front, front_sign = get("FrontAxis", 2), get("FrontAxisSign", 1)
    coord, coord_sign = get("CoordAxis", 0), get("CoordAxisSign", 1)
    m = np.zeros((3, 3))
    # the row of each target axis picks the file axis (with its sign) that plays it
    m[0, coord] = coord_sign
    m[1, up] = up_sign
    m[2, front] = front_sign
    return m
