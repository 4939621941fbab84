"""convert: ASF + AMC -> one UsdSkel take (read -> FK -> author -> validate -> rename)."""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from pxr import Sdf, UsdUtils

from . import __version__
from .amc import MISSING_POLICIES, read_amc
from .asf import read_asf
from .errors import ConversionError, UsageError
from .files import atomic_output, check_target, output_format, scratch_dir
from .usdskel import build_take, make_identifier, write_take

#: CMU's capture rate; no AMC file states its own.
DEFAULT_FPS = 120.0
#: Output units: metres per unit ("source" keeps the ASF unit).
UNITS = {"cm": 0.01, "m": 1.0, "mm": 0.001, "source": None}
HEIGHT_RANGE_M = (0.5, 2.5)


@dataclass
class ConvertResult:
    """What ``convert`` did: counts, units, warnings and per-stage seconds."""

    output: str
    frames: int
    joints: int
    fps: float
    units: str
    meters_per_unit: float
    source_meters_per_unit: float
    first_frame: int
    height_m: float
    warnings: list = field(default_factory=list)
    seconds: float = 0.0
    timings: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


def check_options(fps, units, meters_per_unit, missing):
    """UsageError for an unusable conversion option."""
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise UsageError(f"fps must be a positive number, not {fps!r}")
    if units not in UNITS:
        raise UsageError(f"units must be one of {', '.join(UNITS)}, not {units!r}")
    if meters_per_unit is not None and not (math.isfinite(meters_per_unit)
                                            and meters_per_unit > 0):
        raise UsageError(f"meters_per_unit must be a positive number, not "
                              f"{meters_per_unit!r}")
    if missing not in MISSING_POLICIES:
        raise UsageError(f"missing must be one of {', '.join(MISSING_POLICIES)}, "
                              f"not {missing!r}")


def options_signature(fps=DEFAULT_FPS, units="cm", meters_per_unit=None, proxy=True,
                      missing="error") -> str:
    """The options that shape a take, as the stable string its provenance records."""
    return json.dumps({"fps": float(fps), "units": units,
                       "meters_per_unit": None if meters_per_unit is None
                       else float(meters_per_unit), "proxy": bool(proxy),
                       "missing": missing}, sort_keys=True)


def take_name(amc) -> str:
    """The SkelRoot (defaultPrim) name for a take: its AMC stem as a valid identifier."""
    return make_identifier(Path(amc).stem, prefix="take_")


def convert(asf, amc, out, *, fps: float = DEFAULT_FPS, units: str = "cm",
            meters_per_unit: float | None = None, proxy: bool = True,
            missing: str = "error", force: bool = False, validate: bool = True,
            name: str | None = None) -> ConvertResult:
    """Convert one ASF/AMC pair to a UsdSkel take at ``out`` (.usda, .usdc, .usd, .usdz).

    ``fps`` sets timeCodesPerSecond and framesPerSecond (time code = AMC frame number).
    ``meters_per_unit`` overrides the source unit (default from ``:units length``: CMU's
    ``0.0254 / length``); ``units`` picks the output unit (cm, m, mm or source).
    ``missing`` is the reader's missing-bone policy. The file appears only once complete
    and valid; an existing file is replaced only with ``force``; a source never is.
    Raises :class:`ParseError` for bad input and :class:`ConversionError` otherwise.
    """
    t0 = time.perf_counter()
    check_options(fps, units, meters_per_unit, missing)
    fmt = output_format(out)
    out = check_target(out, sources=(asf, amc), force=force)
    timings = {}

    t = time.perf_counter()
    skel = read_asf(asf)
    motion = read_amc(amc, skel, missing=missing)
    timings["read"] = time.perf_counter() - t
    warnings = list(skel.warnings) + list(motion.warnings)

    src_mpu = float(meters_per_unit) if meters_per_unit is not None else skel.meters_per_unit
    out_mpu = UNITS[units] if UNITS[units] is not None else src_mpu
    scale = src_mpu / out_mpu

    t = time.perf_counter()
    take = build_take(motion, name=name or take_name(amc), scale=scale, fps=float(fps),
                      meters_per_unit=out_mpu, proxy=proxy)
    timings["kinematics"] = time.perf_counter() - t
    # the rest figure's height: its bind pose holds every joint, bone starts and tips alike
    height_m = float(np.ptp(take.bind[:, 3, 1])) * out_mpu
    if not HEIGHT_RANGE_M[0] <= height_m <= HEIGHT_RANGE_M[1]:
        warnings.append(f"{asf}: warning: the rest figure is {height_m:.3g} m tall, outside "
                        f"{HEIGHT_RANGE_M[0]}-{HEIGHT_RANGE_M[1]} m; is the source unit right? "
                        f"(now {src_mpu:.6g} m per unit; set --meters-per-unit)")

    take.custom_data = {"mocap2usd": {
        "version": __version__,
        "asf": Path(asf).name, "asf_sha256": skel.sha256,
        "amc": Path(amc).name, "amc_sha256": motion.sha256,
        "fps": float(fps),
        "source_meters_per_unit": src_mpu,
        "meters_per_unit": out_mpu,
        "units": units,
        "amc_first_frame": int(motion.first_frame),
        "frames": len(motion),
        "joints": len(take.layout),
        "missing_policy": missing,
        "missing_counts": {k: int(v) for k, v in motion.missing.items()},
        "proxy": bool(proxy),
        "force_3dof": bool(motion.force_3dof),
        "options": options_signature(fps, units, meters_per_unit, proxy, missing),
    }}
    take.documentation = (f"Converted by mocap2usd {__version__} from {Path(asf).name} + "
                          f"{Path(amc).name} at {fps:g} fps")

    joints = len(take.layout)
    with atomic_output(out) as tmp:
        t = time.perf_counter()
        if fmt == "usdz":
            with scratch_dir(out) as scratch:
                inner = scratch / (out.stem + ".usdc")
                _write_layer(inner, "usdc", take, timings)
                if not UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(inner)), str(tmp)):
                    raise ConversionError(f"{out}: could not package the take as usdz")
        else:
            _write_layer(tmp, fmt, take, timings)
        del take            # the arrays are on disk now; validation reads them back
        if validate:
            t = time.perf_counter()
            from .validate import validate_file
            findings = [f for f in validate_file(tmp) if f.is_error]
            timings["validate"] = time.perf_counter() - t
            if findings:
                raise ConversionError(f"{out}: the written take does not validate:\n" +
                                      "\n".join(f"  {f}" for f in findings))
    return ConvertResult(output=str(out), frames=len(motion), joints=joints,
                         fps=float(fps), units=units, meters_per_unit=out_mpu,
                         source_meters_per_unit=src_mpu, first_frame=int(motion.first_frame),
                         height_m=height_m, warnings=warnings,
                         seconds=time.perf_counter() - t0, timings=timings)


def _write_layer(path, fmt, take, timings):
    t = time.perf_counter()
    layer = Sdf.Layer.CreateNew(str(path), {"format": fmt} if fmt == "usdc" else {})
    if layer is None:
        raise ConversionError(f"{path}: could not create a USD layer there")
    write_take(layer, take)
    timings["author"] = time.perf_counter() - t
    t = time.perf_counter()
    if not layer.Save():
        raise ConversionError(f"{path}: could not save the layer")
    timings["save"] = time.perf_counter() - t
