"""Conversion options: one frozen type, validated in one place, with the signature that
batch compares to decide whether a take is up to date. Choice lists live here too, so the
command line offers exactly what the library accepts."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields, replace

from .errors import UsageError

__all__ = ["ConvertOptions", "DEFAULT_FPS", "UNITS", "MISSING_POLICIES", "GAP_POLICIES", "FORMATS",
           "HEIGHT_RANGE_M", "CURVES", "MODES", "IN_PLACE_MODES", "VIEWS", "PURPOSES", "JOINT_ORIENTS",
           "UP_AXES", "ROTATION_ORDERS", "MAX_FRAMES", "LONG_FRAMES", "check_long", "RATE_RANGE", "METERS_PER_UNIT_RANGE",
           "check_rate"]

#: CMU's capture rate; no AMC file states its own.
DEFAULT_FPS = 120.0
#: Output units: metres per unit ("source" keeps the ASF unit).
UNITS = {"cm": 0.01, "m": 1.0, "mm": 0.001, "source": None}
#: What to do with a bone absent from a frame: stop, hold the previous value, or zero.
MISSING_POLICIES = ("error", "hold", "rest")
#: What to do with frame numbers that skip: stop, hold the frame before, or interpolate.
GAP_POLICIES = ("error", "hold", "interpolate")
#: Output formats by extension: the Sdf file format used to write the layer.
FORMATS = {".usda": "usda", ".usdc": "usdc", ".usd": "usdc", ".usdz": "usdz"}
#: The most frames a take (or a retimed or resampled take) may have: beyond it the numbers
#: are a mistake (``--speed 1e-6``), not a take, and would exhaust memory.
MAX_FRAMES = 10_000_000
#: A request that makes a take longer than its source and longer than this many frames
#: (``--rate 2400``, ``--speed 0.01``, ``--cycles 500``) takes minutes and gigabytes: it
#: is refused unless asked for (``allow_long``).
LONG_FRAMES = 200_000
#: Plausible ranges for rates (frames per second) and metres per unit; outside them a
#: value is refused rather than turned into infinities or denormals.
RATE_RANGE = (1e-3, 1e6)
METERS_PER_UNIT_RANGE = (1e-9, 1e9)
#: A rest figure outside this height (metres) gets a warning about the source unit.
HEIGHT_RANGE_M = (0.5, 2.5)
#: Retime: time-map curves between keys, and how the new layer expresses the warp.
CURVES = ("linear", "smooth")
MODES = ("bake", "clips", "offset")
#: edit --in-place: the ground plane's travel, or that and the heading.
IN_PLACE_MODES = ("xz", "xz+yaw")
#: Preview cameras.
VIEWS = ("front", "side", "top", "persp")
#: Purposes the figure mesh may have (see mocap2usd.usd.author), and joint-frame orientations
#: (see mocap2usd.motion.kinematics.joint_frames).
PURPOSES = ("default", "proxy", "render", "guide")
JOINT_ORIENTS = ("bone", "asf")
#: Stage up axes a take can be written for (see mocap2usd.motion.placement).
UP_AXES = ("Y", "Z")
#: BVH rotation channel orders (listed-matrix convention: ZXY is Rz · Rx · Ry).
ROTATION_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")


def _positive(value) -> bool:
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value) and value > 0)


def _within(value, bounds) -> bool:
    return _positive(value) and bounds[0] <= value <= bounds[1]


def check_rate(value, name: str):
    """UsageError unless ``value`` is a frame rate within RATE_RANGE (``name`` in the
    message, marked as a parameter)."""
    if not _within(value, RATE_RANGE):
        raise UsageError(f"<<{name}>> must be a number of frames per second from "
                         f"{RATE_RANGE[0]:g} to {RATE_RANGE[1]:g}, not {value!r}")


@dataclass(frozen=True)
class ConvertOptions:
    """What shapes a converted take (all recorded in its provenance).

    ``fps``: capture rate (None: from the source, 120 for AMC, which states none, and the
    Frame Time for BVH).
    ``units``: output length unit (a key of :data:`UNITS`). ``meters_per_unit``: metres per
    ASF unit, overriding ``:units length`` (None: from the file). ``missing``: the AMC
    reader's missing-bone policy (:data:`MISSING_POLICIES`); ``gaps`` its policy for frame
    numbers that skip (:data:`GAP_POLICIES`). ``proxy``: write the figure
    mesh; ``proxy_purpose``: its purpose (:data:`PURPOSES`; "default" shows in every
    consumer). ``joint_orient``: joint frames (:data:`JOINT_ORIENTS`): "bone" points each
    joint's +Y along its bone (how Blender draws bones), "asf" keeps the ASF axis frames.

    Placing the take in a shot: ``rate`` resamples it to that many frames per second (None:
    one sample per captured frame, at ``fps``); ``start_frame`` is the time code of its first
    frame (None: the AMC's first frame number); ``up_axis`` "Y" or "Z" turns the whole take
    (rest, bind, animation, extents) so the figure stands along that axis; ``ground`` lifts
    the lowest joint over the take to height 0; ``origin`` moves the first frame's root to
    the origin of the ground plane.
    """

    fps: float | None = None
    units: str = "cm"
    meters_per_unit: float | None = None
    missing: str = "error"
    gaps: str = "error"
    proxy: bool = True
    proxy_purpose: str = "default"
    joint_orient: str = "bone"
    rate: float | None = None
    start_frame: float | None = None
    up_axis: str = "Y"
    ground: bool = False
    origin: bool = False

    def __post_init__(self):
        if self.fps is not None:
            check_rate(self.fps, "fps")
        if self.rate is not None:
            check_rate(self.rate, "rate")
        if self.meters_per_unit is not None and not _within(self.meters_per_unit,
                                                            METERS_PER_UNIT_RANGE):
            raise UsageError(f"<<meters_per_unit>> must be a number from "
                             f"{METERS_PER_UNIT_RANGE[0]:g} to {METERS_PER_UNIT_RANGE[1]:g} "
                             f"(metres per ASF unit), not {self.meters_per_unit!r}")
        for field_name, allowed in (("units", UNITS), ("missing", MISSING_POLICIES),
                                    ("gaps", GAP_POLICIES), ("proxy_purpose", PURPOSES),
                                    ("joint_orient", JOINT_ORIENTS), ("up_axis", UP_AXES)):
            value = getattr(self, field_name)
            if value not in allowed:
                raise UsageError(f"<<{field_name}>> must be one of {', '.join(allowed)}, "
                                 f"not {value!r}")
        for flag in ("proxy", "ground", "origin"):
            if not isinstance(getattr(self, flag), bool):
                raise UsageError(f"<<{flag}>> must be True or False, not "
                                 f"{getattr(self, flag)!r}")
        if self.start_frame is not None and not (
                isinstance(self.start_frame, (int, float)) and not isinstance(
                    self.start_frame, bool) and math.isfinite(self.start_frame)
                and float(self.start_frame).is_integer() and abs(self.start_frame) < 2**52):
            raise UsageError(f"<<start_frame>> must be a whole frame number, not "
                             f"{self.start_frame!r}")

    @classmethod
    def make(cls, options: "ConvertOptions | None" = None, **overrides) -> "ConvertOptions":
        """``options`` (or the defaults) with ``overrides`` applied; unknown names refused."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise UsageError(f"unknown conversion option {unknown[0]!r} (options: "
                             f"{', '.join(sorted(known))})")
        base = options if options is not None else cls()
        if not isinstance(base, cls):
            raise UsageError(f"options must be a ConvertOptions, not {type(base).__name__}")
        return replace(base, **overrides) if overrides else base

    @property
    def take_rate(self) -> float | None:
        """The take's own rate: ``rate`` if given, else the capture rate ``fps``."""
        return self.fps if self.rate is None else self.rate

    def output_meters_per_unit(self, source_meters_per_unit: float) -> float:
        """Metres per output unit, given the source's."""
        mpu = UNITS[self.units]
        return source_meters_per_unit if mpu is None else mpu

    def signature(self) -> str:
        """The options as the stable string a take's provenance records (batch compares it):
        every field of the type, so a field added later cannot be left out; numbers as
        floats, so ``30`` and ``30.0`` sign alike."""
        values = {}
        for f in fields(self):
            v = getattr(self, f.name)
            values[f.name] = float(v) if isinstance(v, (int, float)) and \
                not isinstance(v, bool) else v
        return json.dumps(values, sort_keys=True)

    def to_dict(self) -> dict:
        return asdict(self)


def check_long(frames: float, source_frames: int, allow_long: bool, what: str) -> None:
    """UsageError when ``frames`` output frames grow a ``source_frames`` take past
    :data:`LONG_FRAMES`, unless ``allow_long``. ``what`` names the request."""
    from .errors import UsageError
    if frames > LONG_FRAMES and frames > source_frames and not allow_long:
        raise UsageError(f"{what} would make {frames:,.0f} frames of a {source_frames:,}-frame "
                         f"take: more than {LONG_FRAMES:,} takes minutes and gigabytes; use "
                         f"<<allow_long=True>> if that is what you want")
