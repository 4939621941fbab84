"""Reading USD back: opening stages with one clear error, layer stacks, finding the take."""

from __future__ import annotations

import contextlib
import hashlib
import re
from pathlib import Path

import numpy as np
from pxr import Sdf, Tf, Usd, UsdGeom, UsdSkel

from ..errors import ConversionError

__all__ = ["usd_diagnostics", "stage_kind", "STAGE_KINDS", "open_stage", "layer_stack", "usd_error_text", "find_take", "animated_attributes",
           "take_state", "attribute_samples", "stack_samples", "read_samples"]


def usd_error_text(exc) -> str:
    """The useful part of a ``Tf.ErrorException``: USD's own messages, without C++ paths."""
    try:
        # each Tf.Error carries its own message; USD's text quotes names inside it
        found = [e.commentary for e in exc.args if getattr(e, "commentary", None)]
        if found:
            return "; ".join(found)
        text = str(exc)
    except UnicodeError:
        return "(USD's message is not text)"
    found = re.findall(r": '([^']*)'\s*$", text, flags=re.M)
    return "; ".join(found) if found else text.strip()


@contextlib.contextmanager
def usd_diagnostics():
    """Collect the USD library's own warnings and status messages while the block runs
    (yields a list that fills with their texts, each once, when the block ends) instead of
    letting USD print them raw on stderr."""
    from pxr import UsdUtils
    delegate = UsdUtils.CoalescingDiagnosticDelegate()
    said = []
    try:
        yield said
    finally:
        for d in delegate.TakeUncoalescedDiagnostics():
            text = re.sub(r"\s*\((?:instantiating stage|in \w+).*\)\s*$", "",
                          str(d.commentary)).strip()
            if text and text not in said:
                said.append(text)
        del delegate


def open_stage(path, complete: bool = True) -> Usd.Stage:
    """Open a USD file as a stage: FileNotFoundError if it is missing, ConversionError if
    USD cannot read it (USD raises Tf.ErrorException; callers get one clear message) or,
    with ``complete``, if a sublayer in its stack cannot be found."""
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(21, "Is a directory", str(path))
    if not path.is_file():
        raise FileNotFoundError(2, "No such file or directory", str(path))
    from ..files import sniff
    kind = sniff(path)
    if kind in ("bvh", "fbx", "amc", "asf"):
        what = {"bvh": "a BVH file", "fbx": "an FBX file", "amc": "AMC motion",
                "asf": "an ASF skeleton"}[kind]
        how = (f"mocap2usd convert {path} -o TAKE.usdc" if kind in ("bvh", "fbx") else
               f"mocap2usd convert SKELETON.asf {path} -o TAKE.usdc" if kind == "amc" else
               f"mocap2usd convert {path} MOTION.amc -o TAKE.usdc")
        raise ConversionError(f"{path}: is {what}, not USD: convert it first ({how})")
    try:
        with usd_diagnostics():           # what USD says is in our message, not printed
            stage = Usd.Stage.Open(str(path))
    except Tf.ErrorException as e:
        raise ConversionError(f"{path}: cannot be opened as USD: {usd_error_text(e)}") \
            from None
    except UnicodeError:
        raise ConversionError(f"{path}: cannot be opened as USD (a damaged file: USD's "
                              f"message about it is not even text)") from None
    if stage is None:
        raise ConversionError(f"{path}: cannot be opened as USD")
    if complete:
        lost = [e["layer"] for e in layer_stack(stage) if e.get("missing")]
        if lost:
            raise ConversionError(f"{path}: its sublayer {lost[0]} cannot be found (was it "
                                  f"moved without the layers it sits on?)")
    return stage


def layer_stack(stage: Usd.Stage) -> list:
    """Root layer first, each sublayer with its layer offset, strongest to weakest; a
    sublayer that cannot be found is listed with ``missing: True``."""
    out = []

    def walk(layer, depth, offset):
        out.append({"layer": layer.realPath or layer.identifier, "depth": depth,
                    "offset": None if offset is None or offset.IsIdentity()
                    else {"offset": offset.offset, "scale": offset.scale}})
        for i, sub in enumerate(layer.subLayerPaths):
            child = Sdf.Layer.FindOrOpenRelativeToLayer(layer, sub)
            if child is not None:
                walk(child, depth + 1, layer.subLayerOffsets[i])
            else:
                out.append({"layer": sub, "depth": depth + 1, "missing": True})
    walk(stage.GetRootLayer(), 0, None)
    return out


def find_take(stage: Usd.Stage):
    """(SkelRoot prim, Skeleton prim, SkelAnimation prim or None) of the take the stage
    plays, found through composition and the UsdSkel binding wherever it sits: a plain take,
    a layer over one, a retarget layer over a character asset (whose SkelRoot need not be
    the default prim), a shot that references or sublayers a take.

    The Skeletons under a SkelRoot whose ``skel:animationSource`` resolves to a
    SkelAnimation come first, those under the default prim before the rest of the stage;
    with none animated, the first Skeleton (animation None: a character asset). Several
    animated Skeletons in one scope are a ConversionError naming them."""
    default = stage.GetDefaultPrim()
    scopes = ([default] if default else []) + [stage.GetPseudoRoot()]
    first = None
    for scope in scopes:
        found = []
        for prim in Usd.PrimRange(scope, Usd.TraverseInstanceProxies()):
            if not prim.IsA(UsdSkel.Skeleton):
                continue
            root = prim.GetParent()
            while root and not root.IsPseudoRoot() and not root.IsA(UsdSkel.Root):
                root = root.GetParent()
            if not root or root.IsPseudoRoot():
                continue
            anim = UsdSkel.BindingAPI(prim).GetInheritedAnimationSource()
            anim = anim if anim and anim.IsA(UsdSkel.Animation) else None
            if anim is None:
                first = first or (root, prim, None)
                continue
            found.append((root, prim, anim))
        if len(found) == 1:
            return found[0]
        if len(found) > 1:
            raise ConversionError(
                f"{stage.GetRootLayer().identifier}: {len(found)} animated Skeletons ("
                f"{', '.join(str(f[1].GetPath()) for f in found[:4])}); open the layer of one "
                f"take, or reference only one in the stage given")
    if first is not None:
        return first
    root = default if default and default.IsA(UsdSkel.Root) else next(
        (p for p in stage.Traverse() if p.IsA(UsdSkel.Root)), None)
    if root is None:
        raise ConversionError(f"{stage.GetRootLayer().identifier}: no SkelRoot on the stage; "
                              f"is this a take?")
    raise ConversionError(f"{root.GetPath()}: the SkelRoot holds no Skeleton")


#: What a stage can be, for validate and inspect (see :func:`stage_kind`).
STAGE_KINDS = {"take": "a take", "layer": "a layer mocap2usd made over a take or character",
               "shot": "a shot that references or sublayers takes",
               "character": "a character asset, no animation", "other": "no take"}


def stage_kind(stage: Usd.Stage) -> str:
    """What ``stage`` is: "layer" (its root layer is a retime, edit or retarget layer),
    "take" (a take mocap2usd or another tool wrote: a SkelRoot whose Skeleton is defined
    in the root layer, animated or with a SkelAnimation beside it), "shot" (its take comes
    from layers it references or sublayers), "character" (a Skeleton with no SkelAnimation
    anywhere on the stage), or "other" (no Skeleton under a SkelRoot)."""
    data = dict(stage.GetRootLayer().customLayerData).get("mocap2usd", {})
    if any(k in data for k in ("retime", "edit", "retarget")):
        return "layer"
    try:
        root, skel, anim = find_take(stage)
    except ConversionError:
        return "other"
    if data:
        return "take"
    if anim is None and not any(p.IsA(UsdSkel.Animation) for p in stage.Traverse()):
        return "character"
    spec = stage.GetRootLayer().GetPrimAtPath(skel.GetPath())
    return "take" if spec is not None and spec.specifier == Sdf.SpecifierDef else "shot"


def animated_attributes(root: Usd.Prim) -> list:
    """Every attribute under ``root`` that has time samples, and the time-sampled xformOps
    of the prims above it (a shot's moving group): the ones a bake must cover."""
    out = []
    above = root.GetParent()
    while above and not above.IsPseudoRoot():
        out.extend(a for a in above.GetAttributes()
                   if a.GetName().startswith("xformOp:") and a.GetNumTimeSamples() > 0)
        above = above.GetParent()
    for prim in Usd.PrimRange(root):
        for attr in prim.GetAttributes():
            if attr.GetNumTimeSamples() > 0:
                out.append(attr)
    return out


def take_state(stage: Usd.Stage) -> dict:
    """What a layer made over this take depends on: a hash of its joint list, its joint
    count, and the stage metadata that shapes it (a retime records it; validation compares
    it with the source as it resolves now)."""
    _root, skel, _anim = find_take(stage)
    joints = [str(j) for j in UsdSkel.Skeleton(skel).GetJointsAttr().Get() or []]
    return {"joints_sha256": hashlib.sha256("\n".join(joints).encode()).hexdigest(),
            "joints": len(joints),
            "time_codes_per_second": float(stage.GetTimeCodesPerSecond()),
            "meters_per_unit": float(UsdGeom.GetStageMetersPerUnit(stage)),
            "up_axis": str(UsdGeom.GetStageUpAxis(stage)),
            "start": float(stage.GetStartTimeCode()), "end": float(stage.GetEndTimeCode())}


def attribute_samples(attr: Usd.Attribute):
    """(times, values) of an attribute's composed time samples, read fast where exact.

    When the samples resolve from one layer's spec with no time mapping (no value clips;
    a layer offset or scale would move its first or last sample), they are that spec's
    values, read in one ``GetInfo("timeSamples")`` call; otherwise one ``Get`` per sample."""
    earliest = Usd.TimeCode.EarliestTime()
    if attr.GetResolveInfo(earliest).GetSource() == Usd.ResolveInfoSourceTimeSamples:
        for spec in attr.GetPropertyStack(earliest):
            if not spec.layer.GetNumTimeSamplesForPath(spec.path):
                continue
            samples = spec.GetInfo("timeSamples")
            keys = list(samples)
            # the composed times are the spec's mapped by an affine layer offset: the same
            # first and last sample means the identity
            first = attr.GetBracketingTimeSamples(-_FAR)[0]
            last = attr.GetBracketingTimeSamples(_FAR)[1]
            if keys and min(keys) == first and max(keys) == last:
                if all(a < b for a, b in zip(keys, keys[1:])):    # Sdf's order: sorted
                    return keys, list(samples.values())
                keys.sort()
                return keys, [samples[t] for t in keys]
            break
    times = attr.GetTimeSamples()
    if not times:
        return [], []
    query = Usd.AttributeQuery(attr)
    return times, [query.Get(t) for t in times]


_FAR = 1e300       # beyond any time code: bracketing it gives the first or last sample


def stack_samples(values):
    """All of an attribute's sample values as one (S, ...) numeric array, or None when they
    do not stack (different lengths or types, a missing value, tokens or strings).

    Vt arrays and Gf vectors and matrices are joined through their buffers in one copy,
    which is about twice as fast as ``np.array`` over the list; the array is writable."""
    if not values or any(v is None for v in values):
        return None
    try:
        views = [memoryview(v) for v in values]
    except TypeError:                  # Python floats, Gf quaternions: no buffer
        views = None
    if views is not None:
        kinds = {(m.format, m.shape) for m in views}
        if len(kinds) != 1:
            return None
        fmt, shape = kinds.pop()
        try:
            dtype = np.dtype(fmt)
        except TypeError:
            return None
        out = np.empty((len(views),) + tuple(shape), dtype=dtype)
        flat = out.reshape(len(views), -1).view(np.uint8)
        step = 16384           # joined a block at a time: a long take's samples are not
        for i in range(0, len(views), step):            # held twice over while copied
            block = views[i:i + step]
            flat[i:i + len(block)] = np.frombuffer(b"".join(block), dtype=np.uint8
                                                   ).reshape(len(block), -1)
        return out
    try:
        stacked = np.array(values)
    except (TypeError, ValueError):
        return None
    return stacked if stacked.dtype.kind in "fiub" else None


def read_samples(attr: Usd.Attribute):
    """(times (S,) float64, values (S, ...) array) of a composed attribute's time samples
    (S may be 0); ConversionError when array samples differ in length."""
    times, values = attribute_samples(attr)
    times = np.array(times, dtype=np.float64)
    if not values:
        return times, np.zeros((0,))
    stacked = stack_samples(values)
    if stacked is not None:
        return times, stacked
    vals = [np.asarray(v) for v in values]
    shapes = {v.shape for v in vals}
    if len(shapes) > 1:
        raise ConversionError(f"{attr.GetPath()}: time samples have different array lengths "
                              f"({sorted(s[0] if s else 0 for s in shapes)}); cannot resample")
    return times, np.stack(vals)
