"""What every layer made over a take shares (retime, edit): the relative reference to its
source, the refusal to write over any layer of the source's stack, the provenance chain, and
baked time samples written through the Sdf API.

A derived layer's record sits in ``customLayerData["mocap2usd"][kind]`` (kind ``retime`` or
``edit``) with ``source`` (relative to the layer), ``source_sha256`` and ``source_state``;
the source's own record, if it is a derived layer too, moves to ``record["previous"]`` so
each layer in a stack holds exactly one record, resolved against its own folder.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from pxr import Sdf, Tf, Usd, UsdSkel, Vt

from ..errors import ConversionError, UsageError
from ..files import check_target, output_format, sha256
from .stage import take_state, usd_error_text

__all__ = ["LAYER_KINDS", "relative_asset", "check_layer_target", "source_record",
           "derived_provenance", "create_layer", "converter", "write_samples", "layer_record",
           "sample_kind", "add_joint_names", "relink", "text_layer_warning"]

#: The kinds of derived layer, each with the command that remakes one (``--refresh``).
LAYER_KINDS = ("retime", "edit", "retarget")


def relative_asset(target: Path, anchor_dir: Path) -> str:
    """``target`` as an asset path relative to ``anchor_dir`` (``./x.usda`` or ``../x``)."""
    rel = os.path.relpath(Path(target).resolve(), Path(anchor_dir).resolve()).replace(
        os.sep, "/")
    return rel if rel.startswith("../") else "./" + rel


def _stack_paths(stage: Usd.Stage) -> set:
    """Real paths of every layer the source's stage uses (its stack and clip assets)."""
    return {Path(layer.realPath).resolve() for layer in stage.GetUsedLayers()
            if layer.realPath}


def check_layer_target(source: Path, out: Path, stage: Usd.Stage, what: str,
                       force: bool, inputs=()) -> None:
    """Refuse an output that cannot be a layer over ``source``: a .usdz (it cannot carry
    a relative sublayer), the source itself or any layer of its stack, or of the stack of
    any other input ``inputs`` [(path, stage)] (even with force), or an existing file
    without ``force``."""
    if output_format(out) == "usdz":
        raise UsageError(f"{out}: a{'n' if what[0] in 'aeiou' else ''} {what} layer refers to "
                         f"its source by a relative path, which a .usdz package cannot "
                         f"carry; write .usda, .usdc or .usd")
    for path, used in [(source, stage), *inputs]:
        if Path(out).resolve() == Path(path).resolve() or \
                Path(out).resolve() in _stack_paths(used):
            raise UsageError(f"{out}: refusing to write over the source {path} or a layer "
                             f"of its stack (even with <<force=True>>)")
    check_target(out, force=force)    # the loop above refused every source


def source_record(source: Path, out: Path, stage: Usd.Stage) -> dict:
    """The part of a record that ties a layer to its source: the relative path, the
    source's sha256 and the state of the take it resolves to (see ``take_state``)."""
    return {"source": relative_asset(source, Path(out).parent), "source_sha256": sha256(source),
            "source_state": take_state(stage)}


def derived_provenance(stage: Usd.Stage, kind: str, record: dict) -> dict:
    """The provenance of a new ``kind`` layer over ``stage``'s root layer: the source's
    own (conversion facts), its derived-layer record moved into ``record["previous"]``."""
    provenance = dict(stage.GetRootLayer().customLayerData.get("mocap2usd", {}))
    for k in LAYER_KINDS:
        if k in provenance:
            previous = dict(provenance.pop(k))
            previous.setdefault("operation", k)
            record["previous"] = previous
    record["operation"] = kind
    provenance[kind] = record
    return provenance


def layer_record(layer_path, kind: str) -> dict:
    """The ``kind`` record a layer holds, or ConversionError if it holds none."""
    path = Path(layer_path)
    if not path.is_file():
        raise FileNotFoundError(2, "No such file or directory", str(path))
    try:
        layer = Sdf.Layer.OpenAsAnonymous(str(path))
    except Exception:              # Tf.ErrorException, or a message that is not even text
        layer = None
    if layer is None:
        raise ConversionError(f"{path}: cannot be opened as USD")
    data = layer.customLayerData.get("mocap2usd", {})
    record = dict(data.get(kind) or {})
    if not record:
        other = next((k for k in LAYER_KINDS if k != kind and data.get(k)), None)
        hint = f"; it is a{'n' if other[0] in 'aeiou' else ''} {other} layer: " \
               f"'mocap2usd {other} --refresh {path}' remakes it" if other else ""
        raise ConversionError(f"{path}: is not a{'n' if kind[0] in 'aeiou' else ''} {kind} "
                              f"layer (it records no {kind}){hint}")
    return record


def create_layer(tmp: Path, out: Path, source_rel: str) -> Sdf.Layer:
    """A new empty layer at ``tmp`` (in ``out``'s format) that sublayers ``source_rel``."""
    # the format named: a .usd is crate even where USD_DEFAULT_FILE_FORMAT says usda
    try:
        layer = Sdf.Layer.CreateNew(str(tmp), {"format": "usdc"}
                                    if output_format(out) == "usdc" else {})
    except Tf.ErrorException as e:
        raise ConversionError(f"{out}: could not create a layer there: "
                              f"{usd_error_text(e)}") from None
    layer.subLayerPaths.append(source_rel)
    return layer


#: Frames past which a layer of baked samples written as text (.usda) gets a warning.
TEXT_LAYER_FRAMES = 10_000


def text_layer_warning(out: Path, frames: int) -> list:
    """[a warning] when ``out`` is a .usda holding more than :data:`TEXT_LAYER_FRAMES`
    frames of samples: text is many times the size of crate and slow to open."""
    out = Path(out)
    if output_format(out) != "usda" or frames <= TEXT_LAYER_FRAMES or not out.is_file():
        return []
    size = out.stat().st_size / 2**20
    return [f"{out}: warning: {frames:,} frames of samples as text make a {size:,.0f} MiB "
            f"layer, slow to open in every consumer; write .usdc for a long take (crate is "
            f"several times smaller and opens ~15x faster)"]


def sample_kind(type_name: Sdf.ValueTypeName) -> str:
    """How samples of this type resample: "quat" (slerp), "linear", or "held" (bool,
    token, string: the earlier sample)."""
    t = str(type_name.scalarType if type_name.isArray else type_name)
    if t.startswith("quat"):
        return "quat"
    if t.startswith(("float", "double", "half", "point", "vector", "normal", "color",
                     "texCoord", "matrix", "int")):
        return "linear"
    return "held"


def converter(type_name: Sdf.ValueTypeName):
    """A function turning one numpy sample into the Vt/Gf value of ``type_name``."""
    py = type_name.type.pythonClass
    if py is None:                   # scalars: bool, int, float, double, half, token, asset
        return lambda v: np.asarray(v).item()
    if hasattr(py, "FromNumpy"):
        # numeric arrays: FromNumpy converts any numeric dtype to the array's own, faster
        # than a numpy cast first, and without narrowing int64 or uint64
        return lambda v: py.FromNumpy(np.ascontiguousarray(v))
    return lambda v: py(v.tolist())  # Gf values, and token, string and asset arrays


def write_samples(layer: Sdf.Layer, series, times) -> None:
    """Author time samples: ``series`` is [(prim path, attribute name, Sdf type name,
    variability, values (T, ...))], each written at ``times`` (T,) as ``over`` specs (a
    ``def`` already in the layer is kept), inside one ChangeBlock."""
    specs = []
    for prim_path, name, type_name, variability, values in series:
        prim_spec = Sdf.CreatePrimInLayer(layer, prim_path)
        spec = prim_spec.attributes.get(name) or Sdf.AttributeSpec(
            prim_spec, name, type_name, variability)
        specs.append((spec.path, converter(type_name), values))
    times = [float(t) for t in times]
    from .. import progress
    bar = progress.stage("writing", total=len(specs) * len(times), unit="samples")
    with Sdf.ChangeBlock():
        for path, convert, values in specs:
            for a in range(0, len(times), SAMPLE_BLOCK):
                for f, t in enumerate(times[a:a + SAMPLE_BLOCK], a):
                    layer.SetTimeSample(path, t, convert(values[f]))
                bar.update(min(SAMPLE_BLOCK, len(times) - a))


#: Samples written between two progress updates.
SAMPLE_BLOCK = 4096


def add_joint_names(layer: Sdf.Layer, skel_prim: Usd.Prim, names) -> None:
    """Author ``jointNames`` (``names``, one per joint) on ``skel_prim``'s spec in ``layer``
    unless the composed Skeleton has them: optional in UsdSkel, but consumers that read
    them show these names (Blender names the bones so)."""
    if UsdSkel.Skeleton(skel_prim).GetJointNamesAttr().HasAuthoredValue():
        return
    spec = Sdf.AttributeSpec(Sdf.CreatePrimInLayer(layer, skel_prim.GetPath()),
                             UsdSkel.Tokens.jointNames, Sdf.ValueTypeNames.TokenArray,
                             Sdf.VariabilityUniform)
    spec.default = Vt.TokenArray(list(names))


def _layer_kind(layer: Sdf.Layer, path: Path) -> tuple:
    """(kind, record) of the derived layer ``layer`` (retime, edit or retarget)."""
    data = dict(layer.customLayerData.get("mocap2usd", {}))
    for kind in LAYER_KINDS:
        if data.get(kind):
            return kind, dict(data[kind])
    raise ConversionError(f"{path}: is not a layer mocap2usd made over a take (it records "
                          f"no retime, edit or retarget)")


def relink(layer_path, *, source=None, take=None, joint_map=None, force: bool = False) -> dict:
    """Point the derived layer ``layer_path`` at inputs that moved or were renamed:
    ``source`` (the layer it sits on: the take of a retime or edit, the character of a
    retarget), ``take`` and ``joint_map`` (a retarget's other inputs). Each new file must be
    the one the layer was made from (the recorded sha256); one whose bytes differ is
    refused unless ``force`` (the layer then reads as stale until ``--refresh``). The layer
    is rewritten in place, atomically; returns {what: (old path, new path)}."""
    from ..files import atomic_output
    path = Path(layer_path)
    if not path.is_file():
        raise FileNotFoundError(2, "No such file or directory", str(path))
    if source is None and take is None and joint_map is None:
        raise UsageError("say what moved: <<source>>, <<take>> or <<joint_map>>")
    from .stage import usd_diagnostics
    with usd_diagnostics():
        layer = Sdf.Layer.FindOrOpen(str(path))
    if layer is None:
        raise ConversionError(f"{path}: cannot be opened as USD")
    kind, record = _layer_kind(layer, path)
    changes = {}

    def check(new, recorded_sha, what, old):
        new = Path(new)
        if not new.is_file():
            raise FileNotFoundError(2, "No such file or directory", str(new))
        if new.resolve() == path.resolve():
            raise UsageError(f"{path}: a layer cannot be its own {what}")
        now = sha256(new)
        if recorded_sha and now != recorded_sha and not force:
            raise ConversionError(
                f"{new}: is not the {what} {path} was made from ({old}, sha256 "
                f"{recorded_sha}; this file has sha256 {now}); if it is the same take "
                f"re-made, relink with <<force=True>> and remake the layer with "
                f"'mocap2usd {kind} --refresh {path}'")
        return relative_asset(new, path.parent)

    if source is not None:
        old = record["source"]
        rel = check(source, record.get("source_sha256"), "character" if kind == "retarget"
                    else "source", old)
        subs = list(layer.subLayerPaths)
        hit = [i for i, sub in enumerate(subs)
               if sub == old or layer.ComputeAbsolutePath(sub) == layer.ComputeAbsolutePath(old)]
        if not hit:
            raise ConversionError(f"{path}: sublayers no {old} (its record's source); it was "
                                  f"edited by hand")
        offsets = list(layer.subLayerOffsets)
        subs[hit[0]] = rel
        layer.subLayerPaths = subs
        for i, off in enumerate(offsets):
            layer.subLayerOffsets[i] = off
        _relink_clips(layer, old, rel)
        record["source"] = rel
        changes["source"] = (old, rel)
    for what, new in (("take", take), ("map", joint_map)):
        if new is None:
            continue
        inputs = dict(record.get("inputs") or {})
        if what not in inputs:
            raise UsageError(f"{path}: a{'n' if kind[0] in 'aeiou' else ''} {kind} layer "
                             f"records no {what}")
        dep = dict(inputs[what])
        was = dep.get("path") or f"shipped {dep.get('shipped')}"
        rel = check(new, dep.get("sha256"), what, was)
        changes[what] = (was, rel)
        for key in ("shipped", "package", "version"):
            dep.pop(key, None)
        dep["path"] = rel
        inputs[what] = dep
        record["inputs"] = inputs
    data = dict(layer.customLayerData)
    provenance = dict(data.get("mocap2usd", {}))
    provenance[kind] = record
    data["mocap2usd"] = provenance
    layer.customLayerData = data
    with atomic_output(path, force=True) as tmp:
        if not layer.Export(str(tmp)):
            raise ConversionError(f"{path}: could not write the relinked layer")
    layer.Reload(force=True)
    return changes


def _relink_clips(layer: Sdf.Layer, old: str, new: str) -> None:
    """Clip asset paths in ``layer`` that name ``old`` name ``new`` instead."""
    def visit(spec_path):
        spec = layer.GetPrimAtPath(spec_path)
        if spec is None or not spec.HasInfo("clips"):
            return
        clips = dict(spec.GetInfo("clips"))
        changed = False
        for name, clip in list(clips.items()):
            clip = dict(clip)
            assets = list(clip.get("assetPaths", []))
            paths = [a.path if hasattr(a, "path") else str(a) for a in assets]
            if old in paths:
                clip["assetPaths"] = Sdf.AssetPathArray(
                    [Sdf.AssetPath(new if p == old else p) for p in paths])
                clips[name] = clip
                changed = True
        if changed:
            spec.SetInfo("clips", clips)
    layer.Traverse(Sdf.Path.absoluteRootPath, visit)
