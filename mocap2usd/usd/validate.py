"""Validation: ``pxr.UsdValidation``'s validators plus ours (keyword ``mocap2usd``).

Ours catch the UsdSkel traps that USD itself reports silently or not at all: joint order
and path validity, array lengths at every sample, missing scales, non-unit or sign-flipping
quaternions, bind transforms that are not the rest pose composed, missing stage metadata.
"""

from __future__ import annotations

import contextlib
import threading
from pathlib import Path
from dataclasses import dataclass

import numpy as np
from pxr import Sdf, Usd, UsdSkel, UsdValidation

from ..errors import ConversionError
from ..files import atomic_output, trim_heap
from ..motion.rotations import written_dots
from ..shipped import recorded_input
from .stage import attribute_samples, open_stage, stack_samples

__all__ = ["Finding", "validate_file", "validate_stage", "validated_output", "register",
           "KEYWORD"]

KEYWORD = "mocap2usd"
_SEVERITY = {UsdValidation.ValidationErrorType.Error: "error",
             UsdValidation.ValidationErrorType.Warn: "warning",
             UsdValidation.ValidationErrorType.Info: "info"}
UNIT_TOLERANCE = 1e-4
BIND_TOLERANCE = 1e-5
STAGE_FIELDS = ("upAxis", "metersPerUnit", "timeCodesPerSecond", "framesPerSecond",
                "startTimeCode", "endTimeCode", "defaultPrim")


@dataclass
class Finding:
    severity: str          # "error", "warning" or "info"
    validator: str         # e.g. "mocap2usd:ArrayLengths.RotationsLength"
    site: str              # prim path, or "/" for the stage
    message: str

    @property
    def is_error(self) -> bool:
        return self.severity == "error"

    def __str__(self):
        return f"{self.severity}: {self.site}: {self.message} [{self.validator}]"


def _error(name, obj, message, kind=UsdValidation.ValidationErrorType.Error):
    if isinstance(obj, Usd.Stage):
        site = UsdValidation.ValidationErrorSite(obj, Sdf.Path.absoluteRootPath)
    else:
        site = UsdValidation.ValidationErrorSite(obj.GetStage(), obj.GetPath())
    return UsdValidation.ValidationError(name, kind, [site], message)


#: One validation's facts about each attribute it reads, so that the validators looking at
#: the same attribute read it once ({(stage layers, attribute path): _Facts}); None outside
#: validate_stage. UsdValidation calls the validators from its own worker threads: the lock
#: also keeps two long attributes from being read at once.
_cache = None
_cache_users = 0
_cache_lock = threading.RLock()
#: Samples checked per block: a long take's samples are never all copied at once.
BLOCK = 16384


@dataclass
class _Facts:
    """What the validators need of one attribute's samples (its time samples, else its
    default as one sample), computed a block of samples at a time."""

    times: list
    #: (S,) entries in each sample; -1 where a sample is missing or not an array
    lengths: np.ndarray
    #: index of the first sample holding a non-finite number, or None
    non_finite: int | None
    #: for (S, J, 4) floating-point samples: ((s, j) of the first non-unit rotation or None,
    #: its length, how many in all, (s, j) of the first sign flip from s to s + 1 or None,
    #: how many in all); None for anything else
    quats: tuple | None


def _facts_of(attr) -> _Facts:
    times, values = attribute_samples(attr)
    if not times:
        value = attr.Get()
        times, values = ([Usd.TimeCode.Default()], [value]) if value is not None else ([], [])
    n = len(values)
    lengths = np.full(n, -1, dtype=np.int64)
    non_finite, kind = None, None
    quats = [None, 0.0, 0, None, 0]
    last = None                            # the previous block's last rotation
    for i in range(0, n, BLOCK):
        block = stack_samples(values[i:i + BLOCK])
        if block is None or kind not in (None, (block.dtype, block.shape[1:])):
            return _facts_one_by_one(times, values)
        kind = (block.dtype, block.shape[1:])
        if block.ndim >= 2:
            lengths[i:i + len(block)] = block.shape[1]
        if block.dtype.kind == "f":
            if non_finite is None:
                finite = np.isfinite(block.reshape(len(block), -1)).all(axis=1)
                if not finite.all():
                    non_finite = i + int(np.argmin(finite))
            if block.ndim == 3 and block.shape[-1] == 4:
                _quaternion_facts(block, i, last, quats)
                last = block[-1]
    is_quats = kind is not None and kind[0].kind == "f" and len(kind[1]) == 2 and \
        kind[1][-1] == 4
    return _Facts(times, lengths, non_finite, tuple(quats) if is_quats else None)


def _quaternion_facts(q, offset, last, facts):
    """Fold one block of (S, J, 4) rotations (samples ``offset``... of the attribute) into
    ``facts`` (see :class:`_Facts`); ``last`` is the sample before the block, or None."""
    # float32 sums (quatf's own precision): the tolerance is 1e-4, far above their error;
    # written out per component, which is several times faster than einsum or sum(-1)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    norm = np.sqrt(x * x + y * y + z * z + w * w)
    bad = np.argwhere(np.abs(norm - 1.0) > UNIT_TOLERANCE)
    if len(bad):
        if facts[0] is None:
            s, j = (int(v) for v in bad[0])
            facts[0], facts[1] = (offset + s, j), float(norm[s, j])
        facts[2] += len(bad)
    if last is not None:               # the step into the block, then the steps inside it
        q = np.concatenate([last[None], q])
        offset -= 1
    if len(q) > 1:
        flips = np.argwhere(written_dots(q[1:], q[:-1]) < 0)
        if len(flips):
            if facts[3] is None:
                s, j = (int(v) for v in flips[0])
                facts[3] = (offset + s, j)
            facts[4] += len(flips)


def _facts_one_by_one(times, values) -> _Facts:
    """:class:`_Facts` of samples that do not stack (different lengths or types, missing
    values): checked one by one; no rotation facts (check_array_lengths reports them)."""
    lengths = np.array([len(v) if v is not None and hasattr(v, "__len__") else -1
                        for v in values], dtype=np.int64)
    non_finite = None
    for i, value in enumerate(values):
        if value is None:
            continue
        try:
            one = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            continue        # a value of another type: the type checks report it
        if one.size and not np.isfinite(one).all():
            non_finite = i
            break
    return _Facts(times, lengths, non_finite, None)


def _facts(attr) -> _Facts:
    """The :class:`_Facts` of ``attr``: read once per attribute per validation."""
    with _cache_lock:
        cache = _cache
        if cache is None:
            return _facts_of(attr)
        stage = attr.GetStage()
        key = (stage.GetRootLayer().identifier, stage.GetSessionLayer().identifier,
               str(attr.GetPath()))
        found = cache.get(key)
        if found is None:
            found = cache[key] = _facts_of(attr)
        return found


@contextlib.contextmanager
def _shared_samples():
    global _cache, _cache_users
    with _cache_lock:
        if _cache_users == 0:
            _cache = {}
        _cache_users += 1
    try:
        yield
    finally:
        with _cache_lock:
            _cache_users -= 1
            if _cache_users == 0:
                _cache = None


# --- the validators ------------------------------------------------------------------------

def check_joint_order(prim, _range=None):
    if not prim.IsA(UsdSkel.Skeleton):
        return []
    joints = UsdSkel.Skeleton(prim).GetJointsAttr().Get()
    if not joints:
        return [_error("NoJoints", prim, "Skeleton has no joints")]
    out, seen = [], set()
    for i, tok in enumerate(joints):
        parts = str(tok).split("/")
        bad = [p for p in parts if not Sdf.Path.IsValidIdentifier(p)]
        if bad:
            out.append(_error("InvalidJointPath", prim,
                              f"joint {i} '{tok}' is not a valid path ('{bad[0]}' is not an "
                              f"identifier); UsdSkel would silently make it a root"))
            continue
        if tok in seen:
            out.append(_error("DuplicateJoint", prim, f"joint {i} '{tok}' is listed twice"))
        parent = "/".join(parts[:-1])
        if parent and parent not in seen:
            out.append(_error("ParentNotBeforeChild", prim,
                              f"joint {i} '{tok}' comes before its parent '{parent}' "
                              f"(or the parent is missing): the skeleton cannot be evaluated"))
        seen.add(tok)
    return out


#: The value type UsdSkel needs for each joint array.
_TYPES = {"joints": "token[]", "jointNames": "token[]", "restTransforms": "matrix4d[]",
          "bindTransforms": "matrix4d[]", "translations": "float3[]", "rotations": "quatf[]",
          "scales": "half3[]"}


def _wrong_types(prim) -> list:
    out = []
    for name, want in _TYPES.items():
        attr = prim.GetAttribute(name)
        if not (attr and attr.HasAuthoredValue()):
            continue
        # the authored spec's type: a schema attribute reports its definition's type
        stack = attr.GetPropertyStack(Usd.TimeCode.Default())
        got = str(stack[0].typeName) if stack else str(attr.GetTypeName())
        if got != want:
            out.append(_error(f"Type_{name}", prim, f"{name} has type {got}; UsdSkel needs "
                                                    f"{want}"))
    return out


def check_array_lengths(prim, _range=None):
    if prim.IsA(UsdSkel.Skeleton) or prim.IsA(UsdSkel.Animation):
        wrong = _wrong_types(prim)
        if wrong:
            return wrong
    out = []
    if prim.IsA(UsdSkel.Skeleton):
        skel = UsdSkel.Skeleton(prim)
        n = len(skel.GetJointsAttr().Get() or [])
        for label, attr in (("jointNames", skel.GetJointNamesAttr()),
                            ("restTransforms", skel.GetRestTransformsAttr()),
                            ("bindTransforms", skel.GetBindTransformsAttr())):
            value = attr.Get()
            if value is not None and not hasattr(value, "__len__"):
                value = [value]               # a single value where an array belongs
            if value is None and label == "jointNames" and _kind(prim.GetStage()) == "character":
                out.append(_error(f"Missing_{label}", prim,
                                  f"{label} is not authored: consumers name the {n} joints "
                                  f"after their paths' last elements",
                                  UsdValidation.ValidationErrorType.Info))
            elif value is None:
                out.append(_error(f"Missing_{label}", prim,
                                  f"{label} is not authored (UsdSkel needs it for all "
                                  f"{n} joints)"))
            elif len(value) != n:
                out.append(_error(f"Length_{label}", prim,
                                  f"{label} has {len(value)} entries for {n} joints"))
    elif prim.IsA(UsdSkel.Animation):
        anim = UsdSkel.Animation(prim)
        n = len(anim.GetJointsAttr().Get() or [])
        for label, attr in (("translations", anim.GetTranslationsAttr()),
                            ("rotations", anim.GetRotationsAttr()),
                            ("scales", anim.GetScalesAttr())):
            facts = _facts(attr)
            if not len(facts.times):
                out.append(_error(f"Missing_{label}", prim,
                                  f"{label} is not authored: without translations, rotations "
                                  f"and scales the animation is silently ignored"))
                continue
            wrong = np.flatnonzero(facts.lengths != n)
            if len(wrong):
                t = facts.times[int(wrong[0])]
                when = "default" if t == Usd.TimeCode.Default() else f"time {t:g}"
                out.append(_error(f"Length_{label}", prim,
                                  f"{label} at {when} has "
                                  f"{max(int(facts.lengths[wrong[0]]), 0)} entries for {n} "
                                  f"joints"))
    return out


def check_quaternions(prim, _range=None):
    if not prim.IsA(UsdSkel.Animation):
        return []
    facts = _facts(UsdSkel.Animation(prim).GetRotationsAttr())
    if facts.quats is None:
        return []          # missing, of other lengths or not quaternions: check_array_lengths
    times = facts.times
    bad, norm, bad_count, flip, flip_count = facts.quats
    out = []
    if bad is not None:
        s, j = bad
        out.append(_error("NonUnitQuaternion", prim,
                          f"rotation of joint {j} at time {times[s]:g} has length "
                          f"{norm:.6g} ({bad_count} non-unit in all): it would shear"))
    if flip is not None:
        s, j = flip
        out.append(_error("SignFlip", prim,
                          f"rotation of joint {j} flips sign between times {times[s]:g} "
                          f"and {times[s + 1]:g} ({flip_count} flips in all); consumers "
                          f"that do not slerp will spin the joint"))
    return out


_FLOAT_SCALARS = ("float", "double", "half", "point", "vector", "normal", "color", "quat",
                  "matrix", "texCoord")


def check_finite(prim, _range=None):
    """Every authored floating-point value of the take's prims, at every time sample, is a
    finite number (float32 overflows to inf; a NaN passes a unit-length test)."""
    if not (prim.IsA(UsdSkel.Skeleton) or prim.IsA(UsdSkel.Animation) or
            prim.IsA(UsdSkel.Root) or prim.GetTypeName() == "Mesh"):
        return []
    out = []
    for attr in prim.GetAttributes():
        if not attr.HasAuthoredValue():
            continue
        type_name = attr.GetTypeName()
        scalar = str(type_name.scalarType if type_name.isArray else type_name)
        if not scalar.startswith(_FLOAT_SCALARS):
            continue
        facts = _facts(attr)
        bad = facts.non_finite
        if bad is not None:
            t = facts.times[bad]
            when = "its default" if t == Usd.TimeCode.Default() else f"time {t:g}"
            out.append(_error("NonFinite", prim, f"{attr.GetName()} holds a value that is not "
                                                 f"a finite number at {when}"))
    return out


def check_bind_is_rest_composed(prim, _range=None):
    if not prim.IsA(UsdSkel.Skeleton):
        return []
    skel = UsdSkel.Skeleton(prim)
    joints = skel.GetJointsAttr().Get()
    rest, bind = skel.GetRestTransformsAttr().Get(), skel.GetBindTransformsAttr().Get()
    if not joints or rest is None or bind is None or not len(rest) == len(bind) == len(joints):
        return []
    topo = UsdSkel.Topology(joints)
    ok, _why = topo.Validate()
    if not ok:
        return []
    composed = np.array(UsdSkel.ConcatJointTransforms(topo, rest))
    bind = np.array(bind)
    scale = max(1.0, float(np.abs(bind[:, 3, :3]).max()))
    err = np.abs(composed - bind).max() / scale
    if err > BIND_TOLERANCE:
        j = int(np.argmax(np.abs(composed - bind).reshape(len(joints), -1).max(axis=1)))
        return [_error("BindNotRestComposed", prim,
                       f"bindTransforms differ from restTransforms composed down the "
                       f"hierarchy (worst joint {j} '{joints[j]}', {err:.3g} relative)")]
    return []


def check_readable(prim, _range=None):
    """Every authored default value on the prim can be read: a damaged file (a crate array
    that does not decompress) is an error here, not a figure that silently loses its mesh.
    Time samples are read by the validators that check them."""
    from pxr import Tf
    out = []
    for attr in prim.GetAttributes():
        if attr.GetResolveInfo(Usd.TimeCode.Default()).GetSource() != \
                Usd.ResolveInfoSourceDefault:
            continue
        try:
            ok = attr.Get() is not None
            why = "USD read no value"
        except Tf.ErrorException as e:
            ok, why = False, _usd_said(e)
        if not ok:
            out.append(_error("Unreadable", prim, f"{attr.GetName()} cannot be read ({why}): "
                                                  f"is the file damaged?"))
    return out


def _usd_said(exc) -> str:
    from .stage import usd_error_text
    text = usd_error_text(exc)
    return text if len(text) <= 200 else text[:197] + "..."


def check_binding(prim, _range=None):
    if not prim.IsA(UsdSkel.Skeleton):
        return []
    out = []
    if not prim.HasAPI(UsdSkel.BindingAPI):
        out.append(_error("NoBindingAPI", prim, "SkelBindingAPI is not applied, so "
                                                "skel:animationSource is ignored"))
    source = UsdSkel.Tokens.skelAnimationSource
    targets = prim.GetRelationship(source).GetTargets() if prim.HasRelationship(source) else []
    if not targets:
        if _kind(prim.GetStage()) == "character":
            return out                # an asset waits for a take to be bound to it
        out.append(_error("NoAnimationSource", prim, "no skel:animationSource: the skeleton "
                                                     "only shows its rest pose",
                          UsdValidation.ValidationErrorType.Warn))
        return out
    anim = prim.GetStage().GetPrimAtPath(targets[0])
    if not anim or not anim.IsA(UsdSkel.Animation):
        out.append(_error("BadAnimationSource", prim,
                          f"skel:animationSource {targets[0]} is not a SkelAnimation"))
        return out
    skel_joints = set(UsdSkel.Skeleton(prim).GetJointsAttr().Get() or [])
    anim_joints = UsdSkel.Animation(anim).GetJointsAttr().Get() or []
    unknown = [j for j in anim_joints if j not in skel_joints]
    if unknown:
        out.append(_error("AnimationJointsUnknown", prim,
                          f"{len(unknown)} animation joints are not skeleton joints "
                          f"(first '{unknown[0]}')"))
    return out


#: Stage metadata a character asset needs (it plays no time of its own).
ASSET_FIELDS = ("upAxis", "metersPerUnit", "defaultPrim")


def _kind(stage) -> str:
    """The stage's kind (:func:`~mocap2usd.usd.stage.stage_kind`), once per validation."""
    from .stage import stage_kind
    key = ("kind", stage.GetRootLayer().identifier)
    with _cache_lock:
        if _cache is not None and key in _cache:
            return _cache[key]
    kind = stage_kind(stage)
    with _cache_lock:
        if _cache is not None:
            _cache[key] = kind
    return kind


def check_stage_metadata(stage, _range=None):
    root = stage.GetRootLayer()
    out = []
    fields = ASSET_FIELDS if _kind(stage) == "character" else STAGE_FIELDS
    what = {"character": "a character asset's", "shot": "a shot's"}.get(_kind(stage), "")
    for key in fields:
        if key == "defaultPrim":
            present = bool(root.defaultPrim) and bool(stage.GetDefaultPrim())
        else:
            present = root.pseudoRoot.HasInfo(key)
        if not present:
            out.append(_error(f"Missing_{key}", stage,
                              f"{what + ' ' if what else ''}root layer {root.identifier} "
                              f"does not author {key} (stage metadata comes only from the "
                              f"root layer)"))
    if root.pseudoRoot.HasInfo("timeCodesPerSecond") and root.pseudoRoot.HasInfo(
            "framesPerSecond") and root.timeCodesPerSecond != root.framesPerSecond:
        out.append(_error("TimeCodesNotFrames", stage,
                          f"timeCodesPerSecond {root.timeCodesPerSecond:g} differs from "
                          f"framesPerSecond {root.framesPerSecond:g}; a time code is one "
                          f"captured frame", UsdValidation.ValidationErrorType.Warn))
    return out


def check_retime_sources(stage, _range=None):
    """Each layer made over a take (retime, edit) that the stage uses, against its source
    as it resolves now: a source whose bytes changed since the layer was made is an error
    for baked samples (retime bake, every edit: they were computed from the old take) and a
    warning for retime clips and offsets (they read the source live, but their keys may no
    longer point at the intended poses)."""
    from ..files import sha256
    from .layering import LAYER_KINDS
    from .stage import take_state
    out = []
    for layer in stage.GetUsedLayers():
        data = layer.customLayerData.get("mocap2usd", {}) if layer.customLayerData else {}
        for kind in LAYER_KINDS:
            record = data.get(kind)
            if record and "source" in record:
                out += _stale_finding(stage, layer, kind, record, sha256, take_state)
                out += _stale_inputs(stage, layer, kind, record, sha256)
    return out


def _stale_inputs(stage, layer, kind, record, sha256):
    """Findings for a record's other inputs (a retarget's take and map) whose bytes
    changed, or that cannot be read, since the layer was made."""
    where = layer.realPath or layer.identifier
    title = kind.capitalize()
    out = []
    for name, dep in sorted((record.get("inputs") or {}).items()):
        if isinstance(dep, dict) and dep.get("auto"):
            continue        # found from the take and the character, checked on their own
        shipped = isinstance(dep, dict) and dep.get("shipped")
        label = (f"shipped {dep['shipped']} of mocap2usd {dep.get('version')}" if shipped
                 else (dep.get("path") if isinstance(dep, dict) else dep))
        try:
            now = sha256(layer.ComputeAbsolutePath(dep["path"]) if not shipped
                         else recorded_input(dep, "."))
        except (OSError, KeyError, TypeError):
            out.append(_error(f"{title}InputMissing", stage,
                              f"{where}: its {name} {label} cannot be read"
                              + (" (this mocap2usd does not ship it)" if shipped else "")))
            continue
        if dep.get("sha256") and now != dep["sha256"]:
            out.append(_error(
                f"Stale{title}", stage,
                f"{where}: made from the {name} {label} with sha256 {dep['sha256']}, "
                f"which now has sha256 {now}: its baked samples no longer match it. Remake "
                f"it with 'mocap2usd {kind} --refresh {where}'"))
    return out


def _stale_finding(stage, layer, kind, record, sha256, take_state):
    where = layer.realPath or layer.identifier
    title = kind.capitalize()
    source = layer.ComputeAbsolutePath(record["source"])
    try:
        now = sha256(source)
    except OSError:
        return [_error(f"{title}SourceMissing", stage,
                       f"{where}: its source {record['source']} cannot be read")]
    was = record.get("source_sha256")
    if not was or now == was:
        return []
    bake = record.get("mode", "bake") == "bake"
    details = ""
    state = record.get("source_state")
    if state:
        try:
            current = take_state(Usd.Stage.Open(source))
        except Exception:          # unreadable now: the hashes say enough
            current = {}
        changed = [f"{k} {state[k]} -> {current[k]}" for k in sorted(state)
                   if k in current and current[k] != state[k] and k != "joints_sha256"]
        if current and current.get("joints_sha256") != state.get("joints_sha256"):
            changed.insert(0, "the joint list")
        if changed:
            details = f"; changed: {', '.join(changed)}"
    what = ("its baked samples were computed for the old character and no longer fit it"
            if kind == "retarget" else
            "its baked samples were computed from the old take and no longer match it"
            if bake else "it reads the source live, but its keys may no longer point at "
                         "the intended poses")
    return [_error(
        f"Stale{title}", stage,
        f"{where}: made from {record['source']} with sha256 {was}, which now has sha256 "
        f"{now}{details}: {what}. Remake it over the current source with "
        f"'mocap2usd {kind} --refresh {where}'",
        UsdValidation.ValidationErrorType.Error if bake
        else UsdValidation.ValidationErrorType.Warn)]


_PRIM_VALIDATORS = {
    "JointOrder": (check_joint_order, "Skeleton joints are valid paths, parents first."),
    "ArrayLengths": (check_array_lengths, "Joint arrays match the joint count at every "
                                          "sample; all three animation attributes exist."),
    "Quaternions": (check_quaternions, "Rotations are unit and sign-continuous in time."),
    "BindIsRestComposed": (check_bind_is_rest_composed, "bindTransforms equal "
                                                        "restTransforms composed."),
    "AnimationBinding": (check_binding, "SkelBindingAPI and skel:animationSource are set."),
    "Finite": (check_finite, "Every authored floating-point value is finite at every "
                             "sample."),
    "Readable": (check_readable, "Every authored value can be read (no damaged arrays)."),
}
_STAGE_VALIDATORS = {
    "StageMetadata": (check_stage_metadata, "Stage metadata a take needs is authored on the "
                                            "root layer."),
    "RetimeSource": (check_retime_sources, "Every retime or edit layer's source is the take "
                                           "it was made from."),
}
_registered = False


def _guarded(name, fn):
    """``fn``, turning anything it did not expect (a damaged file's values of another type)
    into an error finding instead of an exception out of the validation."""
    def check(obj, time_range=None):
        try:
            return fn(obj, time_range)
        except Exception as e:           # noqa: BLE001 (the finding names it)
            return [_error("Unreadable", obj, f"{name} could not check this: its values are "
                                              f"not of the types a take has "
                                              f"({type(e).__name__}: {e})")]
    return check


def register() -> None:
    """Register our validators with the UsdValidation registry (idempotent)."""
    global _registered
    if _registered:
        return
    reg = UsdValidation.ValidationRegistry()
    for table, add in ((_PRIM_VALIDATORS, reg.RegisterPrimValidator),
                       (_STAGE_VALIDATORS, reg.RegisterStageValidator)):
        for name, (fn, doc) in table.items():
            full = f"{KEYWORD}:{name}"
            if not reg.HasValidator(full):
                add(UsdValidation.ValidatorMetadata(
                    name=full, doc=doc, keywords=[KEYWORD], schemaTypes=[],
                    isTimeDependent=False, isSuite=False), _guarded(name, fn))
    _registered = True


def stale_layer_findings(stage: Usd.Stage) -> list:
    """The findings of the stale-layer check alone (what every command that reads a take
    refuses or warns about), as :class:`Finding` s."""
    return [Finding(severity=_SEVERITY.get(e.GetType(), "info"),
                    validator=f"{KEYWORD}:RetimeSource.{e.GetName()}", site="/",
                    message=e.GetMessage()) for e in check_retime_sources(stage)]


def validate_stage(stage: Usd.Stage, ours_only: bool = False) -> list:
    """All findings for ``stage``: USD's own validators and ours (``ours_only``: just ours)."""
    register()
    reg = UsdValidation.ValidationRegistry()
    if ours_only:
        names = [m.name for m in reg.GetValidatorMetadataForKeyword(KEYWORD)]
        validators = reg.GetOrLoadValidatorsByName(names)
    else:
        validators = reg.GetOrLoadAllValidators()
    from .stage import usd_diagnostics
    with _shared_samples(), usd_diagnostics() as said:
        errors = UsdValidation.ValidationContext(validators).Validate(stage)
    # what the USD library said meanwhile (our validators name the same problems): kept
    # as findings, never printed raw
    out = [Finding("info", "usd:Diagnostic", "/", text) for text in said]
    for e in errors:
        sites = [str(s.GetPrim().GetPath()) if s.IsPrim() else "/" for s in e.GetSites()]
        out.append(Finding(severity=_SEVERITY.get(e.GetType(), "info"),
                           validator=e.GetIdentifier(), site=sites[0] if sites else "/",
                           message=e.GetMessage()))
    out.sort(key=lambda f: (f.severity != "error", f.site, f.validator))
    return out


def validate_file(path, ours_only: bool = False, with_kind: bool = False,
                  shown_as: str | None = None):
    """Open ``path`` as a stage and validate it (see :func:`validate_stage`); with
    ``with_kind`` return (findings, what the stage is: a key of
    :data:`~mocap2usd.usd.stage.STAGE_KINDS`, or None when it cannot be opened)."""
    from .. import progress
    progress.stage(f"validating {shown_as or Path(str(path)).name}")
    try:
        stage = open_stage(path)
    except ConversionError as e:
        found = [Finding("error", f"{KEYWORD}:Open", "/", str(e))]
        return (found, None) if with_kind else found
    found = validate_stage(stage, ours_only=ours_only)
    if not with_kind:
        return found
    from .stage import stage_kind
    return found, stage_kind(stage)


@contextlib.contextmanager
def validated_output(out, *, validate: bool = True, what: str = "take", force: bool = True,
                     allow_stale: bool = False):
    """Yield a temporary path beside ``out``; once the block has written it, validate it
    (unless ``validate`` is False) and only then rename it onto ``out``.

    A failed validation raises ConversionError naming every error, and like any other
    failure inside the block leaves nothing behind. Without ``force`` a file that appeared
    at ``out`` meanwhile is left as it is (see :func:`~mocap2usd.files.atomic_output`).
    With ``allow_stale`` a stale layer below the new one (which the caller was told of) is
    not held against it.
    """
    with atomic_output(out, force=force) as tmp:
        yield tmp
        if validate:
            trim_heap()
            errors = [f for f in validate_file(tmp, shown_as=Path(out).name)
                      if f.is_error and not (
                allow_stale and f.validator.startswith(f"{KEYWORD}:RetimeSource."))]
            if errors:
                raise ConversionError(f"{out}: the written {what} does not validate:\n" +
                                      "\n".join(f"  {f}" for f in errors))
