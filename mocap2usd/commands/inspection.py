"""inspect: what a take (or a retime or edit layer over one) holds, as a dict and as text."""

from __future__ import annotations

import os
import shlex
from pathlib import Path

import numpy as np
from pxr import Usd, UsdGeom, UsdSkel

from ..usd.stage import animated_attributes, attribute_samples, find_take, layer_stack, open_stage

__all__ = ["inspect_take", "format_report", "sample_source", "joint_tree"]


def _plain(value):
    """customLayerData values as JSON-friendly Python."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (str, bool, int, float)) or value is None:
        return value
    try:
        return [_plain(v) for v in value]
    except TypeError:
        return str(value)


def _display(path: str, anchor: Path) -> str:
    try:
        return os.path.relpath(path, anchor)
    except ValueError:
        return path


def sample_source(attr: Usd.Attribute, time: float) -> dict:
    """Where ``attr``'s value at ``time`` comes from: layer, kind and any clip asset."""
    info = attr.GetResolveInfo(Usd.TimeCode(time))
    kind = {Usd.ResolveInfoSourceTimeSamples: "time samples",
            Usd.ResolveInfoSourceValueClips: "value clips",
            Usd.ResolveInfoSourceDefault: "default",
            Usd.ResolveInfoSourceFallback: "fallback"}.get(info.GetSource(), "none")
    out = {"kind": kind, "layer": None}
    for spec in attr.GetPropertyStack(Usd.TimeCode(time)):
        layer = spec.layer
        if kind == "time samples" and layer.GetNumTimeSamplesForPath(spec.path):
            out["layer"] = layer.realPath or layer.identifier
            break
    if kind == "value clips":
        prim = attr.GetPrim()
        while prim and not prim.HasAuthoredMetadata("clips"):
            prim = prim.GetParent()
        if prim:
            clips = Usd.ClipsAPI(prim)
            assets = clips.GetClipAssetPaths() or []
            out["clip_assets"] = [a.resolvedPath or a.path for a in assets]
            out["clip_prim"] = str(prim.GetPath())
            for spec in prim.GetPrimStack():
                if spec.HasInfo("clips"):
                    out["layer"] = spec.layer.realPath or spec.layer.identifier
                    break
    offset = None
    node = info.GetNode()
    if node:
        for layer, off in zip(node.layerStack.layers, node.layerStack.layerOffsets
                              if hasattr(node.layerStack, "layerOffsets") else []):
            if (layer.realPath or layer.identifier) == out["layer"] and not off.IsIdentity():
                offset = {"offset": off.offset, "scale": off.scale}
    if offset:
        out["layer_offset"] = offset
    return out


def joint_tree(joints) -> list:
    """Indented lines of the joint hierarchy from joint path tokens."""
    return ["  " * (str(j).count("/")) + str(j).rsplit("/", 1)[-1] for j in joints]


def inspect_take(path) -> dict:
    """Everything ``mocap2usd inspect`` reports, as a JSON-friendly dict."""
    path = Path(path)
    from .. import progress
    progress.stage(f"reading {path.name}")
    stage = open_stage(path)
    root, skel_prim, anim_prim = find_take(stage)
    skel = UsdSkel.Skeleton(skel_prim)
    joints = list(skel.GetJointsAttr().Get() or [])
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    bind = skel.GetBindTransformsAttr().Get()
    height = None
    if bind:
        # along the stage's up axis: a Z-up take stands along Z
        ups = np.array(bind)[:, 3, "XYZ".index(UsdGeom.GetStageUpAxis(stage))]
        height = float(ups.max() - ups.min()) * mpu
    attrs = []
    source = None
    mid = (stage.GetStartTimeCode() + stage.GetEndTimeCode()) / 2
    for a in animated_attributes(root):
        times = a.GetTimeSamples()
        attrs.append({"attribute": str(a.GetPath()), "samples": len(times),
                      "first": times[0] if times else None,
                      "last": times[-1] if times else None,
                      "source": sample_source(a, times[len(times) // 2] if times else mid)})
    if anim_prim is not None:
        rot = UsdSkel.Animation(anim_prim).GetRotationsAttr()
        times = rot.GetTimeSamples()
        source = sample_source(rot, times[len(times) // 2] if times else mid)
    data = _plain(dict(stage.GetRootLayer().customLayerData))
    from ..usd.validate import validate_stage
    progress.stage(f"validating {path.name}")
    findings = validate_stage(stage)
    return {
        "file": str(path),
        "layer_stack": layer_stack(stage),
        "animation_source": source,
        "take": str(root.GetPath()),
        "skeleton": str(skel_prim.GetPath()),
        "animation": str(anim_prim.GetPath()) if anim_prim else None,
        "joints": len(joints),
        "joint_tree": joint_tree(joints),
        "start": stage.GetStartTimeCode(),
        "end": stage.GetEndTimeCode(),
        "frames": int(round(stage.GetEndTimeCode() - stage.GetStartTimeCode())) + 1,
        "time_codes_per_second": stage.GetTimeCodesPerSecond(),
        "frames_per_second": stage.GetFramesPerSecond(),
        "up_axis": UsdGeom.GetStageUpAxis(stage),
        "meters_per_unit": mpu,
        "figure_height_m": height,
        "attributes": attrs,
        "provenance": data.get("mocap2usd", {}),
        "retime": data.get("mocap2usd", {}).get("retime"),
        "edit": data.get("mocap2usd", {}).get("edit"),
        "retarget": data.get("mocap2usd", {}).get("retarget"),
        "contacts": _contacts(skel_prim),
        "time_map": _time_map_rows(stage.GetRootLayer().customLayerData),
        "validation": {"errors": sum(f.is_error for f in findings),
                       "warnings": sum(f.severity == "warning" for f in findings),
                       "findings": [str(f) for f in findings]},
    }


def _contacts(skel_prim) -> dict:
    """{"left": [(first, last) time codes], ...} of the contact attributes ``edit
    --contacts`` writes on the Skeleton, or {} when there are none."""
    from .edit import CONTACT_ATTRS, contact_intervals
    out = {}
    for side, name in CONTACT_ATTRS.items():
        attr = skel_prim.GetAttribute(name)
        if not attr or not attr.GetNumTimeSamples():
            continue
        times, values = attribute_samples(attr)
        t = np.asarray(times, dtype=np.float64)
        out[side] = [(float(t[a]), float(t[b]))
                     for a, b in contact_intervals(np.asarray(values, dtype=bool))]
    return out


def _time_map_rows(custom: dict) -> list:
    """[(output frame, what, source frame in the original take)] at every knot of the
    layer's retime map and of every retime stacked below it (composed), or [] for a layer
    that is no retime. ``what`` is the span of the outer map that starts there, or
    ``key of layer N below`` for a knot of a lower layer."""
    from ..motion.timewarp import composed_knots, record_map
    record = (custom or {}).get("mocap2usd", {}).get("retime")
    if not record or "knots" not in record:
        return []
    outer = record_map(record)
    kinds = [k for _, _, k in outer.spans()]
    rows, n = [], 0
    for d, src, depth in composed_knots(record):
        if depth == 0:
            rows.append((d, kinds[n] if n < len(kinds) else "end", src))
            n += 1
        else:
            rows.append((d, f"knot of the retime {depth} below", src))
    return rows


def _text(value) -> str:
    """A record's value as plain text, not a Python repr: mappings as ``key value`` pairs
    separated by semicolons, sequences by commas, numbers in their shortest form."""
    if isinstance(value, dict):
        return "; ".join(f"{k} ({_text(v)})" if isinstance(v, dict) else f"{k} {_text(v)}"
                         for k, v in sorted(value.items())) or "none"
    if isinstance(value, (list, tuple)):
        return ", ".join(_text(v) for v in value) if value else "none"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:g}"
    return "none" if value is None else str(value)


def format_report(info: dict) -> str:
    """The human-readable text of ``mocap2usd inspect``."""
    anchor = Path(info["file"]).resolve().parent
    lines = [f"{info['file']}", "", "layer stack (strongest first):"]
    for entry in info["layer_stack"]:
        extra = " (missing!)" if entry.get("missing") else ""
        if entry.get("offset"):
            extra += f" offset {entry['offset']['offset']:g} scale {entry['offset']['scale']:g}"
        lines.append(f"  {'  ' * entry['depth']}{_display(entry['layer'], anchor)}{extra}")
    src = info["animation_source"]
    if src:
        where = _display(src["layer"], anchor) if src.get("layer") else "?"
        text = f"animation samples: {src['kind']} in {where}"
        if src.get("clip_assets"):
            text += " -> " + ", ".join(_display(a, anchor) for a in src["clip_assets"])
        if src.get("layer_offset"):
            o = src["layer_offset"]
            text += f" (layer offset {o['offset']:g}, scale {o['scale']:g})"
        lines.append(text)
    lines += ["", f"take {info['take']}: skeleton {info['skeleton']}, animation "
                  f"{info['animation']}",
              f"frames {info['start']:g}-{info['end']:g} ({info['frames']}), "
              f"{info['time_codes_per_second']:g} time codes/s, "
              f"{info['frames_per_second']:g} fps",
              f"units: metersPerUnit {info['meters_per_unit']:g}, upAxis {info['up_axis']}, "
              f"figure {info['figure_height_m']:.2f} m tall" if info["figure_height_m"]
              else f"units: metersPerUnit {info['meters_per_unit']:g}",
              "", "time samples:"]
    for a in info["attributes"]:
        lines.append(f"  {a['attribute']}: {a['samples']} ({a['first']:g}-{a['last']:g})"
                     if a["samples"] else f"  {a['attribute']}: none")
    lines += ["", f"joints ({info['joints']}):"] + ["  " + j for j in info["joint_tree"]]
    prov = {k: v for k, v in info["provenance"].items()
            if k not in ("retime", "edit", "retarget")}
    if prov:
        lines += ["", "provenance:"] + [f"  {k}: {_text(v)}" for k, v in sorted(prov.items())]
    rec = info.get("retarget") or info.get("edit") or info["retime"]
    depth = 0
    while rec:
        kind = rec.get("operation", "retime" if "knots" in rec else "edit")
        lines += ["", f"{kind}:" if depth == 0 else f"earlier {kind} ({depth}):"]
        lines += [f"  {k}: {_text(v)}" for k, v in sorted(rec.items())
                  if k not in ("previous", "operation")]
        rec = rec.get("previous")
        depth += 1
    if info.get("contacts"):
        lines += ["", "foot contacts (time codes):"]
        for side, spans in info["contacts"].items():
            lines.append(f"  {side}: " + (", ".join(f"{a:g}-{b:g}" for a, b in spans)
                                          or "none"))
    if info.get("time_map"):
        lines += ["", "time map (output frame -> source frame of the original take; the span "
                      "that starts there):"]
        for d, kind, s in info["time_map"][:40]:
            lines.append(f"  {d:10.6g} -> {s:10.6g}   {kind}")
        if len(info["time_map"]) > 40:
            lines.append(f"  ... {len(info['time_map']) - 40} more knots")
    v = info["validation"]
    lines += ["", f"validation: {v['errors']} errors, {v['warnings']} warnings"]
    lines += ["  " + f for f in v["findings"]]
    return "\n".join(lines)


# --- FBX --------------------------------------------------------------------------------------

def inspect_fbx(path) -> dict:
    """What ``mocap2usd inspect`` reports of an FBX file, as a JSON-friendly dict: its
    format, axes, unit and rate, its animation stacks with their time spans (seconds), the
    models by kind and the skeleton's hierarchy (LimbNode, Null and Root models)."""
    from ..read.fbx_anim import frame_rate, stacks, ticks_per_second
    from ..read.fbx_scene import axis_matrix, read_fbx_scene
    scene = read_fbx_scene(path)
    doc = scene.document
    objects = doc.node("Objects")
    spans = {}
    ticks = ticks_per_second(scene)
    for node in objects.children_named("AnimationStack"):
        table = node.child("Properties70")
        values = {str(p.props[0]): p.props[4:] for p in (table.children if table else [])
                  if p.props}
        start, stop = values.get("LocalStart"), values.get("LocalStop")
        # an unstated start is FBX's default, 0
        spans[node.props[0]] = (float(start[0]) / ticks if start else 0.0,
                                float(stop[0]) / ticks if stop else None)
    found = stacks(scene)
    if not found and doc.version < 7000:        # FBX 6: its takes, with their LocalTime
        from ..read import fbx6_takes
        found = fbx6_takes.takes(scene)
        for sid, _name in found:
            span = fbx6_takes.take_span(scene, sid)
            spans[sid] = span if span is not None else (0.0, None)
    kinds = {}
    for m in scene.models.values():
        kinds[m.kind] = kinds.get(m.kind, 0) + 1
    up = axis_matrix(scene.settings)[1]
    up_axis = ("-" if up.min() < 0 else "") + "XYZ"[int(np.argmax(np.abs(up)))]
    skeleton = {"LimbNode", "Null", "Root"}
    tree = []
    stack = [(r, 0) for r in reversed(scene.roots)]
    while stack:
        mid, depth = stack.pop()
        m = scene.models[mid]
        if m.kind in skeleton:
            tree.append({"name": m.name, "kind": m.kind, "depth": depth})
        stack.extend((c, depth + 1) for c in reversed(m.children))
    return {"file": str(path), "format": f"FBX {doc.version} "
                                         f"{'binary' if doc.binary else 'ASCII'}",
            "up_axis": up_axis, "meters_per_unit": scene.meters_per_unit,
            "fps": frame_rate(scene),
            "stacks": [{"name": name, "start": spans.get(sid, (None, None))[0],
                        "end": spans.get(sid, (None, None))[1]} for sid, name in found],
            "models": kinds, "skeleton": tree}


def format_fbx_report(info: dict) -> str:
    """The human-readable text of ``mocap2usd inspect`` for an FBX file."""
    def seconds(v):
        return "?" if v is None else f"{v:g} s"
    lines = [info["file"], "", f"{info['format']}, {info['up_axis']} up, metersPerUnit "
             f"{info['meters_per_unit']:g}, "
             f"{'%g fps' % info['fps'] if info['fps'] else 'no frame rate stated'}", "",
             f"animation stacks ({len(info['stacks'])}):"]
    lines += [f"  {s['name']}: {seconds(s['start'])} to {seconds(s['end'])}"
              for s in info["stacks"]] or ["  none"]
    lines += ["", "models: " + ", ".join(f"{n} {k}" for k, n in sorted(info["models"].items()))
              if info["models"] else "models: none"]
    if info["skeleton"]:
        lines += ["", f"skeleton ({len(info['skeleton'])} joints):"]
        lines += [f"  {'  ' * j['depth']}{j['name']}" for j in info["skeleton"]]
    take = f" --take {shlex.quote(info['stacks'][0]['name'])}" if len(info["stacks"]) > 1 \
        else ""
    lines += ["", f"convert it: mocap2usd convert {shlex.quote(info['file'])} -o TAKE.usdc"
                  f"{take}"]
    return "\n".join(lines)
