"""convert: ASF + AMC -> one UsdSkel take (read -> kinematics -> author -> validate -> rename)."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Tf

from .._version import __version__
from ..read.amc import read_amc
from ..read.bvh import read_bvh
from ..read.fbx_take import read_fbx_take
from ..read.asf import read_asf
from ..usd.author import Take, write_take
from ..errors import ConversionError, UsageError, located_warning
from ..files import check_target, output_format, scratch_dir
from ..motion.joints import joint_layout, make_identifier
from ..motion.kinematics import joint_arrays
from ..motion.placement import place
from ..options import DEFAULT_FPS, HEIGHT_RANGE_M, MAX_FRAMES, ConvertOptions, check_long
from .. import progress
from ..usd.proxy import proxy_mesh
from ..usd.stage import usd_error_text
from ..motion.sampling import rate_positions, resample_joint_arrays
from ..usd.validate import validated_output

__all__ = ["convert", "ConvertResult", "take_name", "check_prim_name"]


@dataclass
class ConvertResult:
    """What ``convert`` did: counts, units, warnings and per-stage seconds."""

    output: str
    frames: int            # frames the take holds (at ``rate``)
    joints: int
    fps: float             # the capture rate
    rate: float            # the take's rate: timeCodesPerSecond = framesPerSecond
    start: float           # its first and last time codes
    end: float
    name: str              # the root prim (defaultPrim)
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


def _common_order(motion) -> str:
    """The BVH rotation channel order (listed, e.g. "ZXY") most of a take's joints use."""
    orders = ["".join(d[1].upper() for d in reversed(c)) for c in motion.compose if len(c) == 3]
    return max(set(orders), key=orders.count) if orders else "ZXY"


def is_bvh(path) -> bool:
    """True for a .bvh file name."""
    return Path(path).suffix.lower() == ".bvh"


def is_fbx(path) -> bool:
    """True for an FBX file: its name ends .fbx, or its first bytes say FBX."""
    from ..files import sniff
    return Path(path).suffix.lower() == ".fbx" or sniff(path) == "fbx"


def _check_kinds(asf, amc, out) -> None:
    """UsageError naming a file of another kind given where a skeleton or motion belongs,
    with the command that reads it (files are told by their content, not their name)."""
    from ..files import sniff
    first, second = sniff(asf), sniff(amc) if amc is not None else None
    o = Path(out).name
    if amc is not None and first == "bvh":
        raise UsageError(f"{asf}: is a BVH file, which holds its own skeleton: "
                         f"mocap2usd convert {asf} -o {o}")
    if first == "amc" and second == "asf":
        raise UsageError(f"{asf} is the motion and {amc} the skeleton: the skeleton (.asf) "
                         f"comes first: mocap2usd convert {amc} {asf} -o {o}")
    if amc is not None and second == "bvh":
        raise UsageError(f"{amc}: is a BVH file, not AMC motion; a BVH converts on its own: "
                         f"mocap2usd convert {amc} -o {o}")
    if amc is not None and "fbx" in (first, second):
        fbx = asf if first == "fbx" else amc
        raise UsageError(f"{fbx}: is an FBX file, which holds its own skeleton: "
                         f"mocap2usd convert {fbx} -o {o}")
    for path, kind in ((asf, first), (amc, second)):
        if kind in ("usda", "usdc", "usdz"):
            raise UsageError(f"{path}: is already USD (a take?); convert reads ASF + AMC or "
                             f"BVH. 'mocap2usd inspect {path}' shows what it holds")


def take_name(amc) -> str:
    """The SkelRoot (defaultPrim) name for a take: its AMC stem as a valid identifier."""
    return make_identifier(Path(amc).stem, prefix="take_")


def check_prim_name(name) -> str:
    """``name`` if it can be a root prim's name, else UsageError saying what can."""
    if not isinstance(name, str) or not Sdf.Path.IsValidIdentifier(name):
        raise UsageError(f"<<name>> {name!r} is not a valid USD prim name (letters, digits "
                         f"and _, not starting with a digit; e.g. "
                         f"{make_identifier(str(name), prefix='take_')!r})")
    return name


def convert(asf, amc, out, options: ConvertOptions | None = None, *, force: bool = False,
            validate: bool = True, name: str | None = None, allow_long: bool = False,
            take: str | None = None, **overrides) -> ConvertResult:
    """Convert one ASF/AMC pair, or one BVH or FBX file (``asf`` the file, ``amc`` None), to
    a UsdSkel take at ``out`` (.usda, .usdc, .usd, .usdz). ``take`` names the FBX animation
    stack to convert (default: the file's first).

    ``options`` (a :class:`~mocap2usd.options.ConvertOptions`) or its fields as keywords
    (``fps``, ``units``, ``meters_per_unit``, ``missing``, ``proxy``) shape the take; time
    code = AMC frame number. ``name`` is the root prim (defaultPrim), by default the AMC
    stem. The file appears only once complete and valid; an existing file is replaced only
    with ``force``; a source never is. A ``rate`` that grows the take past
    :data:`~mocap2usd.options.LONG_FRAMES` frames needs ``allow_long``. Raises :class:`ParseError` for bad input,
    :class:`UsageError` for unusable options and :class:`ConversionError` otherwise.
    """
    t0 = time.perf_counter()
    opts = ConvertOptions.make(options, **overrides)
    signature = opts.signature()           # as asked: what batch compares
    _check_kinds(asf, amc, out)
    fbx = amc is None and is_fbx(asf)
    bvh = is_bvh(asf) and amc is None and not fbx
    if amc is None and not (bvh or fbx):
        raise UsageError(f"{asf}: give the AMC motion too (or a .bvh or .fbx file on its "
                         f"own)")
    if take is not None and not fbx:
        raise UsageError(f"<<take>> names an FBX animation stack; {asf} is not an FBX file")
    if name is not None:
        check_prim_name(name)
    fmt = output_format(out)
    out = check_target(out, sources=(asf, amc), force=force)
    timings = {}

    t = time.perf_counter()
    progress.stage(f"reading {Path(amc if amc is not None else asf).name}")
    if bvh or fbx:
        skel, motion = read_fbx_take(asf, take) if fbx else read_bvh(asf)
        amc = asf                          # the motion's file, in messages and names
    else:
        skel = read_asf(asf)
        motion = read_amc(amc, skel, missing=opts.missing, gaps=opts.gaps)
    if opts.fps is None:                   # the capture rate: the file's, or CMU's
        opts = replace(opts, fps=float(motion.fps) if bvh or fbx else DEFAULT_FPS)
        stated = None if bvh or fbx else skel.documented_fps
        if stated is not None and stated[0] != opts.fps:
            skel.warnings.append(located_warning(
                asf, stated[1], f"its :documentation states {stated[0]:g} fps, but AMC files "
                                f"carry no rate, so the take is {opts.fps:g} fps (CMU's); "
                                f"set <<fps={stated[0]:g}>> if that is the capture rate"))
    timings["read"] = time.perf_counter() - t
    warnings = list(skel.warnings) + list(motion.warnings)

    src_mpu = float(opts.meters_per_unit) if opts.meters_per_unit is not None \
        else skel.meters_per_unit
    out_mpu = opts.output_meters_per_unit(src_mpu)

    t = time.perf_counter()
    layout = joint_layout(skel)
    # values too large for float32 become inf here; _check_finite reports them by name
    with np.errstate(over="ignore", invalid="ignore"):
        arrays, placed, mesh, more = _take_arrays(motion, layout, skel, opts, allow_long, src_mpu,
                                                  out_mpu, asf, amc)
    warnings += more
    rate = float(opts.take_rate)
    start = float(opts.start_frame) if opts.start_frame is not None \
        else float(motion.first_frame)
    times = start + np.arange(len(arrays.rotations), dtype=np.float64)
    pad = mesh.radius if mesh is not None else 0.0
    extents = (arrays.bounds + [[-pad], [pad]]).astype("float32")
    timings["kinematics"] = time.perf_counter() - t
    # the rest figure's height: its bind pose holds every joint, bone starts and tips alike
    height_m = arrays.rest_height * out_mpu
    if not HEIGHT_RANGE_M[0] <= height_m <= HEIGHT_RANGE_M[1]:
        warnings.append(located_warning(
            asf, None, f"the rest figure is {height_m:.3g} m tall, outside "
                       f"{HEIGHT_RANGE_M[0]}-{HEIGHT_RANGE_M[1]} m; is the source unit right? "
                       f"(now {src_mpu:.6g} m per unit; set <<meters_per_unit>>)"))

    take_root = name or take_name(amc)
    take = Take(name=take_root, layout=layout, times=times, joints=arrays,
                extents=extents, fps=rate, meters_per_unit=out_mpu, proxy=mesh,
                proxy_purpose=opts.proxy_purpose, up_axis=opts.up_axis)
    sources = ({"fbx": Path(asf).name, "fbx_sha256": motion.sha256,
                "fbx_stack": skel.header.get("stack") or "",
                "frame_time": float(motion.frame_time)} if fbx else
               {"bvh": Path(asf).name, "bvh_sha256": motion.sha256,
                "frame_time": float(motion.frame_time),
                # the rotation channel order most joints use, for export back to BVH
                "bvh_rotation_order": _common_order(motion)} if bvh else
               {"asf": Path(asf).name, "asf_sha256": skel.sha256,
                "amc": Path(amc).name, "amc_sha256": motion.sha256})
    take.custom_data = {"mocap2usd": {
        "version": __version__,
        **sources,
        "fps": float(opts.fps),
        "rate": rate,
        "source_meters_per_unit": src_mpu,
        "meters_per_unit": out_mpu,
        "units": opts.units,
        "amc_first_frame": int(motion.first_frame),
        # time code of AMC frame k: start_time_code + (k - amc_first_frame) * rate / fps
        "start_time_code": start,
        "time_codes_per_amc_frame": rate / float(opts.fps),
        "frames": len(times),
        "capture_frames": len(motion),
        "joints": len(layout),
        "missing_policy": opts.missing,
        "gap_policy": opts.gaps,
        "missing_counts": {k: int(v) for k, v in motion.missing.items()},
        "proxy": bool(opts.proxy),
        "proxy_purpose": opts.proxy_purpose,
        "joint_orient": opts.joint_orient,
        "up_axis": opts.up_axis,
        "ground": placed["ground"],
        "origin": placed["origin"],
        "placement_translation": Gf.Vec3d(*placed["translation"]),
        "force_3dof": bool(motion.force_3dof),
        "options": signature,
    }}
    stack = f" (animation stack {skel.header['stack']})" if fbx and skel.header.get("stack") \
        else ""
    made_from = Path(asf).name + stack if bvh or fbx else \
        f"{Path(asf).name} + {Path(amc).name}"
    take.documentation = (f"Converted by mocap2usd {__version__} from {made_from}"
                          f", captured at {opts.fps:g} fps"
                          + (f", resampled to {rate:g} fps" if rate != opts.fps else ""))

    with validated_output(out, validate=validate, force=force) as tmp:
        if fmt == "usdz":
            from pxr import UsdUtils       # only for packaging (a quarter of pxr's import)
            with scratch_dir(out) as scratch:
                inner = scratch / (out.stem + ".usdc")
                _write_layer(inner, "usdc", take, timings, out)
                if not UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(inner)), str(tmp)):
                    raise ConversionError(f"{out}: could not package the take as usdz")
        else:
            _write_layer(tmp, fmt, take, timings, out)
        del take, arrays            # the arrays are on disk now; validation reads them back
        t = time.perf_counter()
    if validate:
        timings["validate"] = time.perf_counter() - t
    return ConvertResult(output=str(out), frames=len(times), joints=len(layout),
                         fps=float(opts.fps), rate=rate, start=float(times[0]),
                         end=float(times[-1]), name=take_root, units=opts.units,
                         meters_per_unit=out_mpu,
                         source_meters_per_unit=src_mpu, first_frame=int(motion.first_frame),
                         height_m=height_m, warnings=warnings,
                         seconds=time.perf_counter() - t0, timings=timings)


def _take_arrays(motion, layout, skel, opts, allow_long, src_mpu, out_mpu, asf, amc):
    """(joint arrays, placement record, figure mesh or None, warnings) of a take: FK in
    output units and joint frames, placed (up axis, ground, origin), resampled to the
    output rate, checked finite."""
    warnings = []
    arrays = joint_arrays(motion, layout, scale=src_mpu / out_mpu, orient=opts.joint_orient)
    arrays, placed = place(arrays, layout, up_axis=opts.up_axis, ground=opts.ground,
                           origin=opts.origin)
    rate = float(opts.take_rate)
    if rate != float(opts.fps):
        n_out = (len(motion) - 1) * rate / float(opts.fps) + 1
        if n_out > MAX_FRAMES:
            raise UsageError(f"<<rate>> {rate:g} would make {n_out:,.0f} frames of this "
                             f"{len(motion)}-frame take (at most {MAX_FRAMES:,})")
        check_long(n_out, len(motion), allow_long, f"<<rate>> {rate:g}")
        arrays = resample_joint_arrays(arrays, rate_positions(len(motion), opts.fps, rate))
    _check_finite(arrays, layout, amc, src_mpu, out_mpu)
    mesh = None
    if opts.proxy and skel.figure is not None:
        mesh = _source_figure(skel, layout, arrays.bind, opts, src_mpu / out_mpu)
    elif opts.proxy:
        mesh = proxy_mesh(skel, layout, arrays.bind)
    if mesh is not None and not len(mesh.points):
        mesh = None
        warnings.append(located_warning(asf, None, "no bone has a length, so the take has no "
                                                   "figure mesh (only its joints)"))
    return arrays, placed, mesh, warnings


def _source_figure(skel, layout, bind, opts, scale):
    """The source's own skinned mesh (``skel.figure``: points at its bind pose in the
    reader's frame and source units) in the take's frame: scaled to the output unit,
    turned to its up axis and moved as its root joint was, influences on USD joints."""
    from ..motion.placement import turn_to_up_axis
    from ..motion.rotations import quat_to_matrix
    from ..usd.proxy import figure_mesh
    fig = skel.figure
    turn = quat_to_matrix(turn_to_up_axis(opts.up_axis))
    root = int(layout.of_bone[0])
    points = (fig.points - skel.root_position) @ (turn * scale).T + bind[root, :3, 3]
    return figure_mesh(points, fig.counts, fig.indices, layout.of_bone[fig.joints],
                       fig.weights, bind)


def _check_finite(arrays, layout, amc, src_mpu, out_mpu):
    """ConversionError naming the first joint and frame whose values are not finite in the
    float32 USD stores (huge AMC values, a huge ``length`` or ``meters_per_unit``)."""
    for what, values in (("rotation", arrays.rotations), ("translation", arrays.translations),
                         ("position", arrays.bounds.astype(np.float32)),
                         ("rest transform", arrays.rest), ("bind transform", arrays.bind)):
        bad = ~np.isfinite(values)
        if bad.any():
            where = np.argwhere(bad)[0]
            if what in ("rotation", "translation"):
                at = f"joint '{layout.names[int(where[1])]}' at frame {int(where[0]) + 1}"
            elif what == "position":
                at = f"frame {int(where[0]) + 1}"
            else:
                at = f"joint '{layout.names[int(where[0])]}'"
            raise ConversionError(
                f"{amc}: the take's {what} of {at} is not a finite number once in output "
                f"units (float32 holds at most ~3.4e38): a value in the files is too large "
                f"for the unit ({src_mpu:.6g} m per source unit, {out_mpu:g} m per output "
                f"unit); check the AMC values, the ASF lengths and <<meters_per_unit>>")


def _write_layer(path, fmt, take, timings, out):
    """Author and save ``take`` at ``path`` (a temporary file; messages name ``out``)."""
    t = time.perf_counter()
    try:
        layer = Sdf.Layer.CreateNew(str(path), {"format": fmt} if fmt == "usdc" else {})
        if layer is None:
            raise ConversionError(f"{out}: cannot write a USD layer there")
        write_take(layer, take)
        timings["author"] = time.perf_counter() - t
        t = time.perf_counter()
        if not layer.Save():
            raise ConversionError(f"{out}: cannot write: saving the layer failed")
    except Tf.ErrorException as e:
        raise ConversionError(f"{out}: cannot write: {usd_error_text(e)}") from None
    timings["save"] = time.perf_counter() - t
