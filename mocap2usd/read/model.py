"""The data model the readers produce and the later stages consume.

Conventions: :mod:`mocap2usd.conventions` (ASF units, radians, column vectors, the ASF
world frame). Bones are in parent-first order, bone 0 is always the root, ``parent == -1``
only for it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

__all__ = ["Bone", "Skeleton", "Motion", "DOF_NAMES", "ROTATION_DOFS", "LENGTH_WORDS"]

#: Degrees of freedom an ASF ``dof`` line (or the root ``order``) may name.
DOF_NAMES = ("tx", "ty", "tz", "rx", "ry", "rz", "l")
ROTATION_DOFS = ("rx", "ry", "rz")

#: Metres per unit for a ``:units length`` given as a word rather than a number.
LENGTH_WORDS = {
    "m": 1.0, "meter": 1.0, "meters": 1.0, "metre": 1.0, "metres": 1.0,
    "cm": 0.01, "centimeter": 0.01, "centimeters": 0.01,
    "mm": 0.001, "millimeter": 0.001, "millimeters": 0.001,
    "in": 0.0254, "inch": 0.0254, "inches": 0.0254,
    "ft": 0.3048, "foot": 0.3048, "feet": 0.3048,
}


@dataclass
class Bone:
    """One ASF bone (or the root, as bone 0).

    ``direction`` is a unit (3,) vector in the world frame of the zero pose, ``length`` is in
    ASF units, ``axis`` holds the three ``axis`` angles (radians) in the order of the letters
    of ``axis_order`` (``"XYZ"`` means: rotate about X first, then Y, then Z, fixed axes).
    ``dofs`` lists the bone's degrees of freedom in ASF order (``rx``, ``ty``, ``l``...).
    ``limits`` pairs one (low, high) per dof, angles in radians, ``±inf`` allowed.
    """

    name: str
    parent: int
    dofs: tuple = ()
    direction: np.ndarray = field(default_factory=lambda: np.zeros(3))
    length: float = 0.0
    axis: np.ndarray = field(default_factory=lambda: np.zeros(3))
    axis_order: str = "XYZ"
    limits: list = field(default_factory=list)
    id: int | None = None
    bodymass: float | None = None
    cofmass: float | None = None
    line: int | None = None
    #: for a bone of length 0: where its children lie on average (BVH joints with several
    #: children), so its joint frame can still point along something; None otherwise
    aim: np.ndarray | None = None


@dataclass
class Skeleton:
    """A parsed ASF file. ``bones[0]`` is the root; ``bones`` are parent-first."""

    path: str
    bones: list
    name: str = ""
    version: str = ""
    units: dict = field(default_factory=dict)
    documentation: str = ""
    root_position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    radians: bool = False
    header: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    sha256: str = ""
    #: (rate, line) a frame rate the ASF's :documentation states ("fps:30"), or None
    documented_fps: tuple | None = None
    #: metres per unit where the source states it outright (an FBX's UnitScaleFactor);
    #: None: from ``units``
    unit_meters: float | None = None
    #: a skinned mesh the source binds to the skeleton (an FBX's), in the skeleton's rest
    #: pose and frame, or None (the take then gets its proxy figure)
    figure: object | None = None

    def __post_init__(self):
        self._index = {b.name: i for i, b in enumerate(self.bones)}

    def __len__(self):
        return len(self.bones)

    @property
    def names(self) -> list:
        return [b.name for b in self.bones]

    def index(self, name: str) -> int:
        """Index of the bone called ``name`` (KeyError if there is none)."""
        return self._index[name]

    @property
    def parents(self) -> np.ndarray:
        """(B,) int array of parent indices, -1 for the root."""
        return np.array([b.parent for b in self.bones], dtype=np.int64)

    @property
    def lengths(self) -> np.ndarray:
        """(B,) bone lengths in ASF units (the root's is 0)."""
        return np.array([b.length for b in self.bones], dtype=np.float64)

    @property
    def directions(self) -> np.ndarray:
        """(B, 3) unit bone directions in the zero-pose world frame."""
        return np.array([b.direction for b in self.bones], dtype=np.float64).reshape(-1, 3)

    @property
    def leaves(self) -> list:
        has_child = {b.parent for b in self.bones}
        return [i for i in range(len(self.bones)) if i not in has_child]

    @property
    def meters_per_unit(self) -> float:
        """Metres per ASF length unit.

        A numeric ``:units length L`` follows the CMU/Vicon meaning: one unit is ``1/L``
        inch, so ``0.0254 / L`` metres (0.45 gives 0.0564444 m). A word (``m``, ``cm``,
        ``mm``, ``in``...) is taken literally. No ``length`` entry means 1 inch per unit.
        ``unit_meters``, where set, is the answer.
        """
        if self.unit_meters is not None:
            return float(self.unit_meters)
        raw = str(self.units.get("length", "1")).strip().lower()
        if raw in LENGTH_WORDS:
            return LENGTH_WORDS[raw]
        return 0.0254 / float(raw)


@dataclass
class Motion:
    """A parsed AMC file, as arrays (nothing per frame in Python objects).

    ``values`` has shape (F, C): one row per frame, one column per channel; ``channels[c]``
    is ``(bone_index, dof)``. Angles are radians, translations ASF units. A bone's channels
    are contiguous, in the order the AMC line gives them; ``columns[b]`` is that slice
    (empty for bones without values). ``compose[b]`` names the bone's rotation dofs in the
    order they are applied (normally the ASF ``dof`` order; ``rx ry rz`` under
    ``:FORCE-ALL-JOINTS-BE-3DOF``).
    """

    path: str
    skeleton: Skeleton
    frames: np.ndarray
    values: np.ndarray
    channels: list
    columns: list
    compose: list
    header: list = field(default_factory=list)
    radians: bool = False
    force_3dof: bool = False
    missing_policy: str = "error"
    missing: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    sha256: str = ""
    #: (C,) values of the rest pose, when the source defines one (BVH: the offsets)
    rest_values: np.ndarray | None = None
    #: the source's own rate (BVH: from Frame Time) and exact frame time, where it has one
    fps: float | None = None
    frame_time: float | None = None

    def __len__(self):
        return int(self.frames.shape[0])

    @property
    def first_frame(self) -> int:
        return int(self.frames[0]) if len(self.frames) else 0

    def slice(self, start: int, stop: int) -> "Motion":
        """The frames ``start:stop`` (by position) as a Motion sharing this one's arrays."""
        return replace(self, frames=self.frames[start:stop], values=self.values[start:stop])

    def zero_pose(self) -> "Motion":
        """One frame of the rest pose: the source's own (``rest_values``, a BVH's offsets),
        else the ASF zero pose: no rotation, the root at the ASF position."""
        if self.rest_values is not None:
            return replace(self, frames=self.frames[:1].copy(),
                           values=np.asarray(self.rest_values, dtype=np.float64)[None])
        values = np.zeros((1, self.values.shape[1]))
        for c, (b, dof) in enumerate(self.channels):
            if b == 0 and dof in ("tx", "ty", "tz"):
                values[0, c] = self.skeleton.root_position["xyz".index(dof[1])]
        return replace(self, frames=self.frames[:1].copy(), values=values)

    def bone_values(self, bone) -> np.ndarray:
        """(F, k) values of one bone (by name or index), in its AMC column order."""
        b = self.skeleton.index(bone) if isinstance(bone, str) else int(bone)
        return self.values[:, self.columns[b]]

    def column(self, bone, dof: str) -> int | None:
        """Column of one dof of one bone (by name or index) in ``values``, or None."""
        b = self.skeleton.index(bone) if isinstance(bone, str) else int(bone)
        sl = self.columns[b]
        for c in range(sl.start, sl.stop):
            if self.channels[c][1] == dof:
                return c
        return None

    def channel(self, bone, dof: str) -> np.ndarray:
        """(F,) values of one dof of one bone; zeros if the bone does not carry that dof."""
        c = self.column(bone, dof)
        return np.zeros(len(self)) if c is None else self.values[:, c]
