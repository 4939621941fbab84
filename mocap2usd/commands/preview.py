"""preview: draw a take's figure from the USD itself, as a PNG contact sheet or a GIF.

Joint world positions come from the take the composed stage plays
(:func:`~mocap2usd.usd.take.read_take`, which the tests hold to ``UsdSkel``'s own
evaluation), so the pictures show what any USD consumer sees, every layer included. A
second take (``compare``) is drawn with its own skeleton, frames paired by time in seconds
from each take's first frame. Needs matplotlib (``pip install 'mocap2usd[preview]'``); rendering is headless.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from pxr import Usd, UsdGeom, UsdSkel

from .. import progress
from ..errors import ConversionError, UsageError
from ..files import atomic_output, check_target
from ..options import VIEWS
from ..usd.stage import open_stage
from ..usd.take import check_fresh, read_take
from ..motion.sampling import resample

__all__ = ["preview", "preview_timemap", "PreviewResult", "evaluate", "VIEWS", "gif_delays"]

COLOURS = {"figure": "#1f5fbf", "compare": "#e8491d", "trail": "#2a9d3a", "grid": "#c8c8c8",
           "contact": "#d62728"}
PANEL = 320
GIF_SIZE = 480


@dataclass
class PreviewResult:
    output: str
    kind: str              # "png", "gif" or "timemap"
    frames: list
    width: int
    height: int
    view: str
    data: dict = field(default_factory=dict)    # timemap: what was drawn, read back
    warnings: list = field(default_factory=list)
    follow: bool = False   # the camera kept the figure centred, at one scale

    def to_dict(self):
        return asdict(self)


@dataclass
class _Take:
    positions: np.ndarray          # (T, J, 3) at the requested times
    parents: np.ndarray
    names: list
    paths: list
    start: float
    end: float
    fps: float
    mpu: float
    up: str
    contacts: list = None          # [(joint indices, (T,) bool)] per foot, if any


def evaluate(stage: Usd.Stage, times) -> _Take:
    """Joint world positions of the take the stage plays at ``times`` (time codes; between
    whole frames, linearly), and its feet's contacts where an edit wrote them."""
    fig = read_take(stage, what="preview", dtype=np.float32)
    _root, skel_prim, _anim = fig.prims
    times = np.asarray(times, dtype=np.float64)
    if len(times):
        # the frames either side of each time asked for, and only those
        at = np.clip(times, fig.times[0], fig.times[-1])
        i = np.clip(np.searchsorted(fig.times, at, side="right") - 1, 0, len(fig.times) - 1)
        near = np.unique(np.concatenate([i, np.minimum(i + 1, len(fig.times) - 1)]))
        world = (fig.to_world @ fig.world(near))[..., :3, 3]           # (N, J, 3)
        pos = resample(fig.times[near], world, at, "linear") if len(near) > 1 else \
            np.repeat(world[:1], len(at), axis=0)
    else:
        pos = np.zeros((0, len(fig.paths), 3))
    names = fig.names
    contacts = []
    from .edit import CONTACT_ATTRS
    for name in CONTACT_ATTRS.values():
        attr = skel_prim.GetAttribute(name)
        if attr and attr.GetNumTimeSamples():
            joints = [names.index(n) for n in (attr.GetCustomDataByKey("joints") or [])
                      if n in names]
            contacts.append((joints, np.array([bool(attr.Get(float(t))) for t in times])))
    return _Take(positions=pos, parents=fig.parents, names=names, paths=fig.paths,
                 start=stage.GetStartTimeCode(), end=stage.GetEndTimeCode(), fps=fig.fps,
                 mpu=fig.meters_per_unit, up="XYZ"[fig.up], contacts=contacts)


def paired_times(times, start: float, fps: float, other_start: float, other_fps: float):
    """The other take's time codes at the same instants as ``times``: seconds from each
    take's first frame, ``start + s · fps``."""
    return other_start + (np.asarray(times, dtype=np.float64) - start) / fps * other_fps


def _to_y_up(p: np.ndarray, up: str) -> np.ndarray:
    return p if up == "Y" else p[..., [0, 2, 1]] * np.array([1, 1, -1])


def project(p: np.ndarray, view: str, centre: np.ndarray, size: float) -> np.ndarray:
    """2D screen coordinates (x right, y up) of Y-up world points (..., 3)."""
    q = p - centre
    if view == "front":                       # looking along -Z
        return q[..., [0, 1]]
    if view == "side":                        # looking along -X from +X
        return np.stack([-q[..., 2], q[..., 1]], axis=-1)
    if view == "top":                         # looking down -Y, +X right, -Z up
        return np.stack([q[..., 0], -q[..., 2]], axis=-1)
    yaw, pitch = math.radians(35), math.radians(20)
    c, s = math.cos(yaw), math.sin(yaw)
    x = c * q[..., 0] - s * q[..., 2]
    z = s * q[..., 0] + c * q[..., 2]
    cp, sp = math.cos(pitch), math.sin(pitch)
    y = cp * q[..., 1] - sp * z
    depth = sp * q[..., 1] + cp * z
    dist = 3.0 * size
    f = dist / np.maximum(dist - depth, 1e-6 * dist)
    return np.stack([x * f, y * f], axis=-1)


def preview(take, out, *, frames=None, every=None, view: str = "front", compare=None,
            trail: str | None = None, fps: float | None = None, range=None, step: int = 1,
            size=None, follow: bool | None = None, allow_stale: bool = False,
            force: bool = False) -> PreviewResult:
    """Render ``take`` to ``out`` (.png contact sheet or .gif animation).

    PNG: ``frames`` (list of time codes) or ``every`` N frames over ``range`` (default: 8
    frames spread over the take). GIF: every ``step``-th frame of ``range`` (default the
    whole take) at ``fps`` (default the take's). ``compare`` draws a second take in another
    colour, with its own skeleton, each frame paired with the other take's at the same
    time in seconds from its first frame (a warning when the ranges do not overlap);
    ``trail`` draws a joint's path. ``size`` (width, height) in pixels. ``follow`` keeps the
    figure centred in each panel or GIF frame at one scale (the largest the figure needs
    in any of them); None follows a take that travels further than its own size in the
    front and side views, and frames the whole path otherwise. A legend names each take's
    colour, the trail and the contact marks. A take with a stale layer is refused unless
    ``allow_stale``.
    """
    try:
        import matplotlib
        matplotlib.use("Agg")
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import LineCollection
        from matplotlib.figure import Figure
    except ImportError:
        raise UsageError("preview needs matplotlib: pip install 'mocap2usd[preview]'") from None
    if view not in VIEWS:
        raise UsageError(f"<<view>> must be one of {', '.join(VIEWS)}, not {view!r}")
    out = Path(out)
    kind = out.suffix.lower().lstrip(".")
    if kind not in ("png", "gif"):
        raise UsageError(f"{out}: preview writes .png (contact sheet) or .gif (animation)")
    sources = [take] + ([compare] if compare else [])
    check_target(out, sources=sources, force=force)
    stage = open_stage(take)
    warnings = check_fresh(stage, take, allow_stale=allow_stale)
    start, end = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    if range is not None:
        a, b = (float(v) for v in range)
        if not (start <= a <= b <= end):
            raise UsageError(f"<<range>> {a:g}:{b:g} is outside the take ({start:g}-{end:g})")
        start, end = a, b
    if step < 1:
        raise UsageError(f"<<step>> must be at least 1, not {step}")
    if kind == "gif":
        if frames is not None or every is not None:
            raise UsageError("<<frames>> and <<every>> pick contact-sheet frames; a GIF plays "
                             "<<range>> (with <<step>>)")
        times = list(np.arange(start, end + 0.5, step))
    elif frames is not None:
        times = [float(f) for f in frames]
        bad = [t for t in times if not stage.GetStartTimeCode() <= t <= stage.GetEndTimeCode()]
        if bad:
            raise UsageError(f"<<frames>> {bad[0]:g} is outside the take "
                             f"({stage.GetStartTimeCode():g}-{stage.GetEndTimeCode():g})")
    elif every is not None:
        if every < 1:
            raise UsageError(f"<<every>> must be at least 1, not {every}")
        times = list(np.arange(start, end + 0.5, every))
    else:
        times = list(np.unique(np.round(np.linspace(start, end, 8))))
    if not times:
        raise UsageError("no frames to draw")

    main = evaluate(stage, times)
    if not np.isfinite(main.positions).all():
        t = times[int(np.argwhere(~np.isfinite(main.positions))[0][0])]
        raise ConversionError(f"{take}: the take holds joint positions that are not finite "
                              f"numbers (first at time {t:g}); 'mocap2usd validate' says "
                              f"which values")
    other = None
    if compare:
        other_stage = open_stage(compare)
        warnings += check_fresh(other_stage, compare, allow_stale=allow_stale)
        o_start, o_end = other_stage.GetStartTimeCode(), other_stage.GetEndTimeCode()
        o_times = paired_times(times, stage.GetStartTimeCode(), main.fps, o_start,
                               other_stage.GetTimeCodesPerSecond())
        outside = (o_times < o_start - 1e-9) | (o_times > o_end + 1e-9)
        if outside.any():
            warnings.append(f"{out}: warning: {int(outside.sum())} of {len(times)} frames "
                            f"fall outside {compare} ({o_start:g}-{o_end:g}, paired by time "
                            f"in seconds from each take's first frame); it holds its first "
                            f"or last pose there")
        other = evaluate(other_stage, o_times)
    trail_pts = None
    if trail:
        j = _joint_index(main, trail)
        tr = evaluate(stage, np.arange(start, end + 0.5, 1.0))
        trail_pts = _to_y_up(tr.positions[:, j], main.up)

    pos = _to_y_up(main.positions, main.up)
    opos = _to_y_up(other.positions, other.up) * (other.mpu / main.mpu) if other else None
    everything = [pos.reshape(-1, 3)] + ([opos.reshape(-1, 3)] if other is not None else []) + \
        ([trail_pts] if trail_pts is not None else [])
    allp = np.concatenate(everything)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    centre = (lo + hi) / 2
    extent = float(np.max(hi - lo)) or 1.0
    ground = float(lo[1])
    grid = _grid(lo, hi, ground, 0.5 / main.mpu)

    def bounds(view_pts):
        p2 = project(view_pts, view, centre, extent)
        a, b = p2.min(axis=0), p2.max(axis=0)
        half = max(float(np.max(b - a)) / 2, 1e-9) * 1.1
        mid = (a + b) / 2
        return mid, half

    mid, half = bounds(np.concatenate(everything + [grid.reshape(-1, 3)]))
    # the camera that follows: each frame's own middle of the figure(s), one scale for all
    drawn = project(pos, view, centre, extent)                          # (T, J, 2)
    if opos is not None:
        drawn = np.concatenate([drawn, project(opos, view, centre, extent)], axis=1)
    f_lo, f_hi = drawn.min(axis=1), drawn.max(axis=1)
    f_mid = (f_lo + f_hi) / 2                                           # (T, 2)
    f_half = max(float(np.max(f_hi - f_lo)) / 2, 1e-9) * 1.4
    if follow is None:
        follow = view in ("front", "side") and float(np.max(np.ptp(f_mid, axis=0))) > f_half
    follow = bool(follow)
    if kind == "png":
        cols = max(1, math.ceil(math.sqrt(len(times))))
        rows = math.ceil(len(times) / cols)
        width, height = size if size else (cols * PANEL, rows * PANEL)
    else:
        width, height = size if size else (GIF_SIZE, GIF_SIZE)
        cols = rows = 1
    dpi = 100
    fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi, facecolor="white")
    canvas = FigureCanvasAgg(fig)

    def segments(p, parents=main.parents):
        kids = np.flatnonzero(parents >= 0)
        return np.stack([p[kids], p[parents[kids]]], axis=1)

    def other_segments(k):
        return segments(opos[k], other.parents)

    marks = []

    def contact_marks(k):
        js = [j for joints, on in (main.contacts or []) if on[k] for j in joints]
        if not js:
            return np.zeros((0, 2))
        return project(pos[k][js], view, centre, extent)

    def frame_view(ax, k):
        m, h = (f_mid[k], f_half) if follow else (mid, half)
        ax.set_xlim(m[0] - h, m[0] + h)
        ax.set_ylim(m[1] - h, m[1] + h)

    def panel(ax, k, title=True):
        frame_view(ax, k)
        ax.set_aspect("equal")
        ax.set_axis_off()
        ax.add_collection(LineCollection(project(grid, view, centre, extent),
                                         colors=COLOURS["grid"], linewidths=0.6))
        keys = []
        if trail_pts is not None:
            t2 = project(trail_pts, view, centre, extent)
            keys += ax.plot(t2[:, 0], t2[:, 1], color=COLOURS["trail"], linewidth=1.2,
                            label=f"path of {trail}")
        figs = []
        if opos is not None:
            figs.append(LineCollection(project(other_segments(k), view, centre, extent),
                                       colors=COLOURS["compare"], linewidths=2.0,
                                       label=Path(compare).name))
        figs.append(LineCollection(project(segments(pos[k]), view, centre, extent),
                                   colors=COLOURS["figure"], linewidths=2.0,
                                   label=Path(take).name))
        for coll in figs:
            ax.add_collection(coll)
        # feet touching the ground (edit --contacts): a dot on each of the foot's joints
        marks.append(ax.scatter(*contact_marks(k).T, s=18, color=COLOURS["contact"],
                                zorder=5, label="foot on the ground"))
        if k == 0 or kind == "gif":
            # which colour is which take, what the trail and the dots are: on the sheet's
            # first panel, on every frame of a GIF
            ax.legend(handles=figs[::-1] + keys + ([marks[-1]] if main.contacts else []),
                      loc="upper right", fontsize=7, frameon=False)
        text = ax.text(0.03, 0.97, f"frame {times[k]:g}", transform=ax.transAxes, va="top",
                       fontsize=9, color="black") if title else None
        return figs, text

    with atomic_output(out, force=force) as tmp:
        if kind == "png":
            for k in np.arange(len(times)):
                r, c = divmod(int(k), cols)
                ax = fig.add_axes([c / cols, 1 - (r + 1) / rows, 1 / cols, 1 / rows])
                panel(ax, int(k))
            fig.savefig(tmp, dpi=dpi, format="png", facecolor="white")
        else:
            from PIL import Image
            ax = fig.add_axes([0, 0, 1, 1])
            figs, text = panel(ax, 0)
            images = []
            bar = progress.stage("drawing", total=len(times))
            for k in np.arange(len(times)):
                bar.update()
                if k:
                    frame_view(ax, k)
                    if opos is not None:
                        figs[0].set_segments(project(other_segments(k), view, centre, extent))
                    figs[-1].set_segments(project(segments(pos[k]), view, centre, extent))
                    marks[0].set_offsets(contact_marks(k))
                    text.set_text(f"frame {times[k]:g}")
                canvas.draw()
                rgb = np.asarray(canvas.buffer_rgba())[..., :3].copy()
                images.append(Image.fromarray(rgb).convert("P", palette=Image.ADAPTIVE,
                                                           colors=64))
            rate = fps or main.fps / step
            delays = gif_delays(len(images), rate)
            played = 1000 * len(images) / max(sum(delays), 1)
            # the delays keep the rate to within one hundredth of a second over the GIF
            if abs(sum(delays) - 1000 * len(images) / rate) > 10:
                warnings.append(f"{out}: warning: GIF delays are whole hundredths of a "
                                f"second of at least 20 ms in most viewers: it plays at "
                                f"{played:.3g} frames/s, not {rate:.3g} (use a larger step)")
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                           duration=delays, loop=0, disposal=1)
    return PreviewResult(output=str(out), kind=kind, frames=[float(t) for t in times],
                         width=int(width), height=int(height), view=view, warnings=warnings,
                         follow=follow)


def gif_delays(frames: int, rate: float) -> list:
    """Per-frame GIF delays (ms, whole hundredths of a second, at least 20: many viewers
    slow shorter ones) whose running sum keeps to ``rate`` frames per second: 40 fps
    alternates 20 and 30 ms, so the GIF plays in real time on average."""
    step = 1000.0 / rate
    ends = np.maximum(np.round(np.arange(1, frames + 1) * step / 10) * 10,
                      20 * np.arange(1, frames + 1))
    return [int(d) for d in np.diff(np.concatenate([[0.0], ends]))]


def _joint_index(take: _Take, name: str) -> int:
    for i, (n, p) in enumerate(zip(take.names, take.paths)):
        if name in (n, p, p.rsplit("/", 1)[-1]):
            return i
    raise UsageError(f"<<trail>> {name}: no such joint (joints: {', '.join(take.names[:8])}...)")


def _grid(lo, hi, ground, spacing) -> np.ndarray:
    """(N, 2, 3) segments of a ground grid on the plane y = ground, ``spacing`` apart."""
    x0, x1 = math.floor(lo[0] / spacing) * spacing, math.ceil(hi[0] / spacing) * spacing
    z0, z1 = math.floor(lo[2] / spacing) * spacing, math.ceil(hi[2] / spacing) * spacing
    segs = []
    for x in np.arange(x0, x1 + spacing / 2, spacing):
        segs.append([[x, ground, z0], [x, ground, z1]])
    for z in np.arange(z0, z1 + spacing / 2, spacing):
        segs.append([[x0, ground, z], [x1, ground, z]])
    return np.array(segs, dtype=np.float64)


TIMEMAP_SIZE = (720, 480)
SPAN_COLOURS = {"forward": COLOURS["figure"], "hold": COLOURS["trail"],
                "reverse": COLOURS["compare"]}


def preview_timemap(layer, out, *, size=None, force: bool = False) -> PreviewResult:
    """Draw the time map of the retime layer ``layer`` to ``out`` (.png): output frame
    against the source frame it shows, from the layer's own record (stacked retimes: the
    composed map down to the original take), keys marked, holds and reversed spans in their
    own colours, the identity line for reference. ``data`` holds what was drawn, read back
    from the figure: ``keys`` [(output, source)], ``curve`` (t, s), ``spans`` and ``knots``
    [(output, source)] of every stacked retime (as ``inspect`` lists them)."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise UsageError("preview needs matplotlib: pip install 'mocap2usd[preview]'") from None
    from .retime import retime_record
    from ..motion.timewarp import composed_knots, composed_map, record_map
    out = Path(out)
    if out.suffix.lower() != ".png":
        raise UsageError(f"{out}: a time map is drawn as .png")
    check_target(out, sources=[layer], force=force)
    record = retime_record(layer)
    t, s = composed_map(record)
    outer = record_map(record)
    width, height = size or TIMEMAP_SIZE
    fig = Figure(figsize=(width / 100, height / 100), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    lo, hi = float(min(t.min(), s.min())), float(max(t.max(), s.max()))
    ax.plot([lo, hi], [lo, hi], color=COLOURS["grid"], linestyle="--", linewidth=1,
            label="identity", gid="identity")
    spans = outer.spans()
    for a, b, kind in spans:
        sel = (t >= a) & (t <= b)
        ax.plot(t[sel], s[sel], color=SPAN_COLOURS[kind], linewidth=2, gid=f"span-{kind}")
    landed = list(record.get("key_times", []))
    keys = [(float(landed[i]) if i < len(landed) else float(d), float(src))
            for i, (src, d) in enumerate(record.get("keys", []))]
    holds = [(float(f), float(c)) for f, c in record.get("holds", [])]
    keyline = ax.plot([k[0] for k in keys], [k[1] for k in keys], linestyle="none",
                      marker="o", color="black", gid="keys", label="keys")[0]
    # every knot of every stacked retime, as inspect's table lists them
    knots = composed_knots(record)
    knotline = ax.plot([k[0] for k in knots], [k[1] for k in knots], linestyle="none",
                       marker="|", markersize=9, color="dimgray", gid="knots",
                       label="knots (all layers)")[0]
    for kind, colour in SPAN_COLOURS.items():
        ax.plot([], [], color=colour, linewidth=2, label=kind)
    ax.set_xlabel("output frame (time code)")
    ax.set_ylabel("source frame shown" + (" (in the original take)"
                                          if record.get("previous") else ""))
    title = f"{Path(layer).name}: {record.get('mode', '?')}, {record.get('curve', 'linear')}"
    if holds:
        title += ", holds " + ", ".join(f"{f:g}x{c:g}" for f, c in holds)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8, loc="upper left")
    ax.grid(True, color=COLOURS["grid"], linewidth=0.5)
    data = {"keys": [tuple(map(float, p)) for p in keyline.get_xydata()] if keys else [],
            "curve": [t.tolist(), s.tolist()],
            "spans": [(a, b, k) for a, b, k in spans],
            "knots": [tuple(map(float, p)) for p in knotline.get_xydata()]}
    with atomic_output(out, force=force) as tmp:
        fig.savefig(str(tmp), format="png", dpi=100)
    return PreviewResult(output=str(out), kind="timemap", frames=[], width=width,
                         height=height, view="timemap", data=data)
