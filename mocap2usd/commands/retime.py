"""retime: write a new layer over a take that plays it with new timing.

The source is never modified: the new layer sublayers it by a relative path and adds, by mode,

* ``bake``: ``over`` time samples at every output frame for every time-varying attribute
  under the take (rotations slerped the short way, everything else linear), since for one
  attribute the strongest layer with any samples supplies all of them;
* ``clips``: value clips on the SkelRoot pointing back at the source (piecewise-linear maps
  only; exact, tiny);
* ``offset``: a sublayer ``LayerOffset`` (uniform speed/shift only).

Stage metadata is re-authored (it is read only from the root layer). Time codes are frames.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from pxr import Sdf, Usd, UsdGeom, Vt

from .._version import __version__
from ..usd.author import write_stage_metadata
from ..errors import ConversionError, MarkedText, UsageError
from ..usd.layering import (check_layer_target, create_layer, derived_provenance, layer_record,
                             sample_kind, source_record, text_layer_warning, write_samples)
from ..motion.sampling import resample
from ..usd.stage import animated_attributes, find_take, open_stage, read_samples
from ..usd.take import check_fresh, default_prim_name
from ..options import CURVES, MAX_FRAMES, MODES, check_long, check_rate
from ..motion.timewarp import TimeMap, build_time_map
from ..usd.validate import validated_output

__all__ = ["retime", "refresh", "retime_record", "RetimeResult", "MODES", "read_samples",
           "clip_times", "offset_warnings"]



@dataclass
class RetimeResult:
    output: str
    source: str
    mode: str
    curve: str
    start: float
    end: float
    frames: int
    knots: list = field(default_factory=list)      # [(output time, source time), ...]
    attributes: int = 0
    warnings: list = field(default_factory=list)
    seconds: float = 0.0
    timings: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


# --- the new layer ---------------------------------------------------------------------------

def retime(source, out, keys=(), *, speed: float | None = None, offset: float | None = None,
           range=None, keep_ends: bool = True, curve: str = "linear", mode: str = "bake",
           rate: float | None = None, holds=(), reverse: bool = False,
           allow_single_frame: bool = False, allow_stale: bool = False,
           allow_long: bool = False, force: bool = False) -> RetimeResult:
    """Write ``out``: a layer over ``source`` that plays its take with new timing.

    ``keys`` [(src, dst), ...]: the pose at source frame src plays at output frame dst;
    ``keep_ends`` pins the first and last frames; ``speed`` F plays F times as fast;
    ``offset`` N shifts; ``range`` (A, B) trims the source first. ``curve``: "linear" or
    "smooth" (C1 cubic, monotone on each span). ``holds`` [(frame, count)] freeze a pose
    for ``count`` output frames; ``reverse`` plays the take backwards (keys whose source
    frames decrease play that span backwards). ``mode``: "bake", "clips" or "offset". A map
    that leaves fewer than 2 output frames is refused unless ``allow_single_frame``.
    ``rate`` R
    resamples the take to R frames per second (the same instants; timeCodesPerSecond =
    framesPerSecond = R; the first frame keeps its time code); it combines with no other
    timing option. A source with a stale layer is refused unless ``allow_stale``; a map
    that grows the take past :data:`~mocap2usd.options.LONG_FRAMES` frames needs
    ``allow_long``. The
    source and every layer in its stack are never written; ``out`` is replaced only with
    ``force``.
    """
    t0 = time.perf_counter()
    timings = {}
    if mode not in MODES:
        raise UsageError(f"<<mode>> must be one of {', '.join(MODES)}, not {mode!r}")
    if curve not in CURVES:
        raise UsageError(f"<<curve>> must be one of {', '.join(CURVES)}, not {curve!r}")
    if mode == "clips" and curve == "smooth":
        raise UsageError("<<mode=clips>> expresses only piecewise-linear time maps (value "
                         "clips interpolate linearly between their times); use <<mode=bake>> "
                         "for <<curve=smooth>>")
    if rate is not None:
        check_rate(rate, "rate")
        if (keys or speed is not None or offset is not None or range is not None or holds
                or reverse):
            raise UsageError("<<rate>> changes only the frame rate (the same instants, R "
                             "samples a second); make the rate change and the timing change "
                             "as two retimes, one layered over the other")
    source = Path(source)
    out = Path(out)
    src = open_stage(source)
    check_layer_target(source, out, src, "retime", force)
    warnings = check_fresh(src, source, allow_stale=allow_stale)

    t = time.perf_counter()
    root, skel, anim = find_take(src)
    if anim is None:
        raise ConversionError(f"{skel.GetPath()}: the Skeleton has no animation to retime")
    sampled = animated_attributes(root)
    all_times = sorted({t for a in sampled for t in a.GetTimeSamples()})
    if not all_times:
        raise ConversionError(f"{root.GetPath()}: the take has no time samples")
    first, last = all_times[0], all_times[-1]
    src_rate = src.GetTimeCodesPerSecond()
    out_rate = src_rate if rate is None else float(rate)
    if rate is not None:
        if last == first:
            raise UsageError(f"{source}: the take holds a single frame; there is nothing to "
                             f"resample")
        # the same instants: output time code first + (s - first) · R / source rate
        span = (last - first) * out_rate / src_rate
        tmap = TimeMap(dst=[first, first + span], src=[first, last])
        start, end = math.ceil(first - 1e-9), first + math.ceil(span - 1e-9)
    else:
        if last == first:
            raise UsageError(f"{source}: the take holds a single frame ({first:g}); there is "
                             f"no motion to retime")
        tmap = build_time_map(first, last, keys, speed=speed, offset=offset, trim=range,
                              keep_ends=keep_ends, curve=curve, holds=holds, reverse=reverse)
        # whole output frames covering the map: the first and last poses always appear
        start = math.floor(tmap.start + 1e-9)
        end = math.ceil(tmap.end - 1e-9)
    timings["analyse"] = time.perf_counter() - t
    if not (math.isfinite(tmap.start) and math.isfinite(tmap.end)) or \
            tmap.end - tmap.start + 1 > MAX_FRAMES:
        raise UsageError(f"the retimed take would span {tmap.end - tmap.start + 1:,.6g} "
                         f"frames ({tmap.start:g}-{tmap.end:g}); at most {MAX_FRAMES:,} "
                         f"(is <<speed>> or <<rate>> what you meant?)")
    check_long(end - start + 1, len(all_times), allow_long, "the retime")
    inside = math.floor(tmap.end + 1e-9) - math.ceil(tmap.start - 1e-9) + 1
    if inside < 2 and not allow_single_frame:
        raise UsageError(f"the retimed take would hold {inside} frame "
                         f"({tmap.start:g}-{tmap.end:g}); a speed that high leaves no motion "
                         f"(use <<allow_single_frame=True>> if that is what you want)")

    if mode == "offset":
        if range is not None or not tmap.is_uniform or tmap.slopes[0] <= 0:
            raise UsageError("<<mode=offset>> writes a sublayer LayerOffset, which can only "
                             "speed up, slow down or shift a whole take forwards; use "
                             "<<mode=bake>> or <<mode=clips>> for <<keys>>, <<range>>, "
                             "<<holds>> or <<reverse>>")
    if mode == "clips":
        root_layer = src.GetRootLayer()
        for a in sampled:
            specs = [s for s in a.GetPropertyStack(Usd.TimeCode.Default())
                     if s.layer.GetNumTimeSamplesForPath(s.path)]
            if not specs or specs[0].layer != root_layer:
                raise UsageError(f"{a.GetPath()}: its samples do not live in {source.name} "
                                 f"itself (value clips read only the clip file's own "
                                 f"samples); use <<mode=bake>>")

    record = {**source_record(source, out, src),
              "keys": Vt.Vec2dArray([tuple(map(float, k)) for k in keys]),
              "knots": Vt.Vec2dArray(list(zip(tmap.dst.tolist(), tmap.src.tolist()))),
              "curve": curve, "mode": mode, "keep_ends": bool(keep_ends),
              "start": float(start), "end": float(end), "version": __version__,
              # where the frames above are counted from, so that a refresh over a source
              # reconverted at another rate or start frame keeps the moments, not the numbers
              "time_origin": float(first), "time_rate": float(src_rate)}
    if speed is not None:
        record["speed"] = float(speed)
    if offset is not None:
        record["offset"] = float(offset)
    if rate is not None:
        record["rate"] = float(rate)
    if holds:
        record["holds"] = Vt.Vec2dArray([tuple(map(float, h)) for h in holds])
    if keys:
        # where each key's pose plays (holds before a key shift it later)
        record["key_times"] = Vt.DoubleArray(list(tmap.key_times))
    if reverse:
        record["reverse"] = True
    if range is not None:
        record["range"] = Vt.Vec2dArray([tuple(map(float, range))])
    provenance = derived_provenance(src, "retime", record)

    rel = record["source"]
    out_frames = np.arange(start, end + 1, dtype=np.float64)
    with validated_output(out, what="retimed take", force=force,
                          allow_stale=allow_stale) as tmp:
        layer = create_layer(tmp, out, rel)
        write_stage_metadata(layer, default_prim=default_prim_name(src, root), fps=out_rate,
                             frames_per_second=src.GetFramesPerSecond() if rate is None
                             else out_rate, start=start, end=end,
                             meters_per_unit=UsdGeom.GetStageMetersPerUnit(src),
                             up_axis=UsdGeom.GetStageUpAxis(src))
        layer.customLayerData = {"mocap2usd": provenance}
        layer.documentation = f"Retimed by mocap2usd {__version__} ({mode}, {curve}) over {rel}"
        if mode == "bake":
            s_times = tmap(out_frames)
            timings.update(read=0.0, resample=0.0, write=0.0)
            # one attribute at a time: only its source and baked arrays are held at once
            for a in sampled:
                t = time.perf_counter()
                times, values = read_samples(a)
                timings["read"] += time.perf_counter() - t
                t = time.perf_counter()
                baked = resample(times, values, s_times, sample_kind(a.GetTypeName()))
                del values
                timings["resample"] += time.perf_counter() - t
                t = time.perf_counter()
                _write_bake(layer, [(a, baked)], out_frames)
                del baked
                timings["write"] += time.perf_counter() - t
        elif mode == "clips":
            knots = clip_times(tmap, all_times)
            if len(knots) > CLIP_KNOTS_MAX:
                # USD lists a clip's time samples in time proportional to knots × samples:
                # past this, one knot per source frame would make every reader of the
                # stage (validation, usdview, Blender) take minutes
                knots = clip_times(tmap, [])
                warnings.append(MarkedText(
                    f"{out}: warning: the take has {len(all_times):,} frames, so the clip "
                    f"times hold only the map's own {len(knots)} knots, not one per source "
                    f"frame (at most {CLIP_KNOTS_MAX:,}): USD evaluates them exactly, but "
                    f"consumers that read held samples (Blender's USD importer) may show the "
                    f"source frame before at some frames. <<mode=bake>> is exact in every "
                    f"consumer"))
            _write_clips(layer, root, rel, knots)
        else:
            scale = float((tmap.dst[-1] - tmap.dst[0]) / (tmap.src[-1] - tmap.src[0]))
            shift = float(tmap.dst[0] - scale * tmap.src[0])
            # USD scales a sublayer's time codes by the ratio of timeCodesPerSecond itself;
            # the offset's scale is what remains of the map
            layer.subLayerOffsets[0] = Sdf.LayerOffset(shift, scale * src_rate / out_rate)
            warnings += offset_warnings(out, all_times, shift, scale)
        t = time.perf_counter()
        if not layer.Save():
            raise ConversionError(f"{out}: could not save the layer")
        del layer
        timings["save"] = time.perf_counter() - t
        n_attributes = len(sampled)
        # the source stage keeps what it read of its layer: let it go before validation
        # reads the output back (it opens the source again, lazily)
        src = root = skel = anim = sampled = a = specs = None     # noqa: F841
        t = time.perf_counter()
    timings["validate"] = time.perf_counter() - t
    if mode == "bake":
        warnings += text_layer_warning(out, len(out_frames))
    return RetimeResult(output=str(out), source=str(source), mode=mode, curve=curve,
                        start=float(start), end=float(end), frames=len(out_frames),
                        knots=list(zip(tmap.dst.tolist(), tmap.src.tolist())),
                        attributes=n_attributes, warnings=warnings,
                        seconds=time.perf_counter() - t0, timings=timings)


#: Most clip-time knots a clips layer gets (one per source frame below it); see retime.
CLIP_KNOTS_MAX = 10_000


def _write_bake(layer: Sdf.Layer, baked, frames: np.ndarray):
    """``over`` specs with the resampled time samples, written inside one ChangeBlock."""
    write_samples(layer, [(a.GetPrim().GetPath(), a.GetName(), a.GetTypeName(),
                           a.GetVariability(), values) for a, values in baked], frames)


def clip_times(tmap: TimeMap, sample_times) -> np.ndarray:
    """(K, 2) value-clip ``times`` (stage time, clip time) for a piecewise-linear map: every
    knot, plus one knot per source sample inside each segment (forwards or backwards; a
    hold has none), at the output time that shows it.

    The map is the same either way (the extra knots lie on its segments); with them every
    time sample the clip reports is a whole source sample, so a consumer that reads the
    stage with held interpolation (Blender's importer) keys exact poses and interpolates
    between them itself, instead of taking the earlier sample at a fractional clip time.
    """
    s = np.unique(np.asarray(sample_times, dtype=np.float64))
    parts = []
    for k in range(len(tmap.dst) - 1):
        d0, d1, s0, s1 = tmap.dst[k], tmap.dst[k + 1], tmap.src[k], tmap.src[k + 1]
        parts.append([[d0, s0]])
        if s0 != s1:
            inner = s[(s > min(s0, s1)) & (s < max(s0, s1))]
            if s1 < s0:
                inner = inner[::-1]
            parts.append(np.stack([d0 + (inner - s0) / (s1 - s0) * (d1 - d0), inner], 1))
    parts.append([[tmap.dst[-1], tmap.src[-1]]])
    return np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in parts])


def offset_warnings(out, sample_times, shift: float, scale: float) -> list:
    """A warning when a layer offset puts source samples at output times that are not
    binary fractions of a frame (1.5 is one, 1.3333… is not).

    USD itself interpolates exactly, but a consumer that keys the stage at its sample times
    and reads them back held (Blender's USD importer) maps such a time back to just under
    the source sample and takes the one before it.
    """
    s = np.asarray(sample_times, dtype=np.float64)
    t = shift + scale * s
    off = np.abs(t * 1024 - np.round(t * 1024)) > 1e-6
    if not off.any():
        return []
    i = int(np.argmax(off))
    return [MarkedText(f"{out}: warning: the layer offset puts {int(off.sum())} of {len(s)} "
                       f"source frames at fractional output times (source {s[i]:g} plays at "
                       f"{t[i]:.6g}); USD interpolates them exactly, but consumers that read "
                       f"held samples (Blender's USD importer) show the source frame before "
                       f"it there. <<mode=bake>> is exact in every consumer")]


def _write_clips(layer: Sdf.Layer, root: Usd.Prim, rel: str, times: np.ndarray):
    stage = Usd.Stage.Open(layer)
    prim = stage.OverridePrim(root.GetPath())
    clips = Usd.ClipsAPI(prim)
    clips.SetClipAssetPaths(Sdf.AssetPathArray([Sdf.AssetPath(rel)]))
    clips.SetClipPrimPath(str(root.GetPath()))
    clips.SetClipActive(Vt.Vec2dArray([(float(times[0, 0]), 0.0)]))
    clips.SetClipTimes(Vt.Vec2dArray.FromNumpy(np.ascontiguousarray(times)))


#: What a retime record keeps of the call that made it (record key -> retime parameter).
_RECORDED = {"keys": "keys", "speed": "speed", "offset": "offset", "range": "range",
             "keep_ends": "keep_ends", "curve": "curve", "mode": "mode", "rate": "rate",
             "holds": "holds", "reverse": "reverse"}


def retime_record(layer_path) -> dict:
    """The retime record a layer holds (``customLayerData["mocap2usd"]["retime"]``), or
    ConversionError if it holds none."""
    return layer_record(layer_path, "retime")


def refresh(layer_path) -> RetimeResult:
    """Remake the retime layer ``layer_path`` from its own record against its source as it
    resolves now: same keys, curve, mode and options, written in place atomically. Where the
    source's rate or first frame changed since, every frame of the record (keys, holds,
    range, offset) is re-expressed at the same instant (seconds from the take's first
    frame), and the result's warnings say so, old -> new."""
    path = Path(layer_path)
    record = retime_record(path)
    source = (path.parent / record["source"]).resolve()
    if not source.is_file():
        raise ConversionError(f"{path}: its source {record['source']} cannot be found "
                              f"(resolved to {source})")
    kwargs = {}
    for key, param in _RECORDED.items():
        if key not in record:
            continue
        value = record[key]
        if key in ("keys", "holds"):
            value = [tuple(float(x) for x in v) for v in value]
        elif key == "range":
            value = tuple(float(x) for x in list(value)[0])
        kwargs[param] = value
    notes = _re_express(path, record, source, kwargs)
    result = retime(source, path, force=True, allow_single_frame=True, allow_long=True,
                    **kwargs)
    result.warnings[:0] = notes
    return result


def _source_timing(source: Path) -> tuple:
    """(first time sample, time codes per second) of the take ``source`` plays."""
    stage = open_stage(source)
    root, _skel, _anim = find_take(stage)
    firsts = [a.GetTimeSamples()[0] for a in animated_attributes(root)]
    return (min(firsts) if firsts else stage.GetStartTimeCode()), stage.GetTimeCodesPerSecond()


def _re_express(path: Path, record: dict, source: Path, kwargs: dict) -> list:
    """Move the frames of a retime's arguments ``kwargs`` (in place) from the timing the
    record was made against to the source's timing now, at the same instants; [] when the
    timing did not change, else one warning naming every change."""
    state = record.get("source_state") or {}
    was_first = record.get("time_origin", state.get("start"))
    was_rate = record.get("time_rate", state.get("time_codes_per_second"))
    if was_first is None or was_rate is None or "rate" in kwargs:
        return []
    first, rate = _source_timing(source)
    if abs(first - was_first) < 1e-9 and abs(rate - was_rate) < 1e-9:
        return []

    def frame(f):
        return first + (float(f) - was_first) * rate / was_rate
    changes = []
    if kwargs.get("keys"):
        new = [(frame(a), frame(b)) for a, b in kwargs["keys"]]
        changes += [f"key {a:g}:{b:g} -> {c:.6g}:{d:.6g}"
                    for (a, b), (c, d) in zip(kwargs["keys"], new)]
        kwargs["keys"] = new
    if kwargs.get("holds"):
        new = [(frame(f), c * rate / was_rate) for f, c in kwargs["holds"]]
        changes += [f"hold {f:g}:{c:g} -> {g:.6g}:{d:.6g}"
                    for (f, c), (g, d) in zip(kwargs["holds"], new)]
        kwargs["holds"] = new
    if kwargs.get("range") is not None:
        a, b = kwargs["range"]
        kwargs["range"] = (frame(a), frame(b))
        changes.append(f"range {a:g}:{b:g} -> {kwargs['range'][0]:.6g}:{kwargs['range'][1]:.6g}")
    if kwargs.get("offset") is not None:
        o = kwargs["offset"]
        kwargs["offset"] = o * rate / was_rate
        changes.append(f"offset {o:g} -> {kwargs['offset']:.6g}")
    return [f"{path}: warning: the source now plays at {rate:g} time codes/s from {first:g} "
            f"(the layer was made at {was_rate:g} from {was_first:g}); the same instants are "
            f"kept" + (": " + ", ".join(changes) if changes else "")]
