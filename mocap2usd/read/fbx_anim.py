"""FBX animation: the curves of a scene's first (or named) animation stack, evaluated at any
times.

The third layer of the FBX reader. ``AnimationStack`` ← ``AnimationLayer`` ←
``AnimationCurveNode`` (connected to a model's property: ``C: "OP", node, model, "Lcl
Rotation"``) ← ``AnimationCurve`` per channel (``"d|X"``, ``"d|Y"``, ``"d|Z"``). A curve holds
``KeyTime`` (KTime: 46,186,158,000 ticks per second), ``KeyValueFloat``, and per run of keys
(``KeyAttrRefCount``) its ``KeyAttrFlags`` and four ``KeyAttrDataFloat`` (right slope, next
key's left slope, weights, velocity). Interpolation per key: constant (held, or the next
key's value with the "next" flag), linear, or cubic Hermite with the stored slopes (per
second); before the first key the first value holds, after the last the last.

Times are seconds from the file's time zero; the rate is the file's (``GlobalSettings``
``TimeMode``, or ``CustomFrameRate``). Only the stack's first layer is read.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ParseError
from .fbx_scene import FbxScene

__all__ = ["KTIME_PER_SECOND", "FbxCurve", "frame_rate", "stacks", "model_curves",
           "evaluate", "TIME_MODES"]

KTIME_PER_SECOND = 46_186_158_000
#: GlobalSettings TimeMode -> frames per second (14: CustomFrameRate).
TIME_MODES = {1: 120.0, 2: 100.0, 3: 60.0, 4: 50.0, 5: 48.0, 6: 30.0, 7: 30.0,
              8: 30000 / 1001, 9: 30000 / 1001, 10: 25.0, 11: 24.0, 12: 1000.0,
              13: 24000 / 1001, 15: 96.0, 16: 72.0, 17: 60000 / 1001, 18: 120000 / 1001}
_CONSTANT, _LINEAR, _CUBIC, _NEXT = 0x2, 0x4, 0x8, 0x100


@dataclass
class FbxCurve:
    """One channel: ``times`` (K,) seconds, ``values`` (K,), ``mode`` (K,) interpolation
    from each key to the next ("constant", "next", "linear", "cubic"), ``right``/``left``
    (K,) the slopes (value per second) leaving each key and arriving at the next."""

    times: np.ndarray
    values: np.ndarray
    mode: np.ndarray
    right: np.ndarray
    left: np.ndarray


def frame_rate(scene: FbxScene) -> float | None:
    """The file's frames per second, or None when it states none (TimeMode 0)."""
    mode = scene.settings.get("TimeMode")
    mode = int(mode[0]) if mode else 0
    if mode == 14:
        custom = scene.settings.get("CustomFrameRate")
        return float(custom[0]) if custom and float(custom[0]) > 0 else None
    return TIME_MODES.get(mode)


def _curve(doc, node) -> FbxCurve:
    def array(name, dtype):
        child = node.child(name)
        if child is None or not child.props:
            return np.zeros(0, dtype=dtype)
        return np.asarray(child.props[0], dtype=dtype).ravel()
    times = array("KeyTime", np.int64).astype(np.float64) / KTIME_PER_SECOND
    values = array("KeyValueFloat", np.float64)
    if len(times) != len(values):
        raise ParseError(doc.path, None if doc.binary else node.where,
                         f"an AnimationCurve has {len(times)} key times and {len(values)} "
                         f"values")
    if len(times) > 1 and np.any(np.diff(times) < 0):
        raise ParseError(doc.path, None if doc.binary else node.where,
                         "an AnimationCurve's key times go backwards")
    flags = array("KeyAttrFlags", np.int64)
    data = array("KeyAttrDataFloat", np.float64)
    counts = array("KeyAttrRefCount", np.int64)
    k = len(times)
    per_key = np.full(k, _LINEAR, dtype=np.int64)
    right = np.zeros(k)
    left = np.zeros(k)
    if len(flags) and len(counts) == len(flags) and counts.sum() >= k:
        which = np.repeat(np.arange(len(flags)), counts)[:k]
        per_key = flags[which]
        if len(data) >= 4 * len(flags):
            right = data[4 * which]
            left = data[4 * which + 1]
    mode = np.where(per_key & _CUBIC, "cubic", np.where(
        per_key & _LINEAR, "linear", np.where(per_key & _NEXT, "next", "constant")))
    return FbxCurve(times, values, mode, right, left)


def stacks(scene: FbxScene) -> list:
    """[(stack id, name)] of the file's animation stacks, in file order."""
    objects = scene.document.node("Objects")
    out = []
    for node in objects.children_named("AnimationStack"):
        name = str(node.props[1]) if len(node.props) > 1 else str(node.props[0])
        out.append((node.props[0], name.split("::", 1)[-1]))
    return out


def model_curves(scene: FbxScene, stack=None) -> dict:
    """{model id: {property ("Lcl Translation", ...): [curve or None for X, Y, Z]}} of the
    stack ``stack`` (its id or name; default the first), its first layer."""
    doc = scene.document
    objects = doc.node("Objects")
    found = stacks(scene)
    if not found:
        return {}
    if stack is None:
        stack_id = found[0][0]
    else:
        match = [s for s in found if stack in (s[0], s[1])]
        if not match:
            raise ParseError(doc.path, None, f"no animation stack {stack!r} (stacks: "
                                             f"{', '.join(n for _, n in found)})")
        stack_id = match[0][0]
    by_id = {n.props[0]: n for n in objects.children if n.props}
    parents, props_of = {}, {}
    for c in doc.node("Connections").children if doc.node("Connections") else []:
        if len(c.props) < 3:
            continue
        parents.setdefault(c.props[1], []).append(c.props[2])
        if c.props[0] == "OP" and len(c.props) >= 4:
            props_of[(c.props[1], c.props[2])] = str(c.props[3])
    layers = [i for i, n in by_id.items() if n.name == "AnimationLayer" and
              stack_id in parents.get(i, [])]
    if not layers:
        return {}
    layer = layers[0]
    out = {}
    for nid, node in by_id.items():
        if node.name != "AnimationCurveNode" or layer not in parents.get(nid, []):
            continue
        for target in parents.get(nid, []):
            prop = props_of.get((nid, target))
            if prop is None or target not in scene.models:
                continue
            channels = [None, None, None]
            for cid, cnode in by_id.items():
                if cnode.name != "AnimationCurve" or nid not in parents.get(cid, []):
                    continue
                axis = props_of.get((cid, nid), "")
                if axis in ("d|X", "d|Y", "d|Z"):
                    channels["XYZ".index(axis[-1])] = _curve(doc, cnode)
            out.setdefault(target, {})[prop] = channels
    return out


def evaluate(curve: FbxCurve, t) -> np.ndarray:
    """(T,) the curve's values at times ``t`` (seconds)."""
    t = np.asarray(t, dtype=np.float64)
    if not len(curve.times):
        return np.zeros(t.shape)
    if len(curve.times) == 1:
        return np.full(t.shape, curve.values[0])
    k = np.clip(np.searchsorted(curve.times, t, side="right") - 1, 0, len(curve.times) - 2)
    t0, t1 = curve.times[k], curve.times[k + 1]
    v0, v1 = curve.values[k], curve.values[k + 1]
    span = np.where(t1 > t0, t1 - t0, 1.0)
    u = np.clip((t - t0) / span, 0.0, 1.0)
    mode = curve.mode[k]
    linear = v0 + u * (v1 - v0)
    m0, m1 = curve.right[k] * span, curve.left[k] * span
    cubic = ((2 * u ** 3 - 3 * u ** 2 + 1) * v0 + (u ** 3 - 2 * u ** 2 + u) * m0 +
             (-2 * u ** 3 + 3 * u ** 2) * v1 + (u ** 3 - u ** 2) * m1)
    out = np.where(mode == "cubic", cubic, np.where(mode == "linear", linear, np.where(
        mode == "next", np.where(u > 0, v1, v0), v0)))
    out = np.where(t >= curve.times[-1], curve.values[-1], out)
    return np.where(t <= curve.times[0], curve.values[0], out)


def world_at(scene: FbxScene, curves: dict, times) -> dict:
    """{model id: (T, 4, 4)} world transforms at ``times`` (seconds), each animated
    property's channels from ``curves`` (:func:`model_curves`), the others as at rest. One
    transform at a time (a reference evaluation; the converter will batch it)."""
    from dataclasses import replace
    from .fbx_scene import local_matrix
    times = np.asarray(times, dtype=np.float64)
    values = {}
    for mid, props in curves.items():
        model = scene.models[mid]
        for prop, channels in props.items():
            base = model.vector(prop, (1.0, 1.0, 1.0) if prop == "Lcl Scaling" else
                                (0.0, 0.0, 0.0))
            cols = [evaluate(c, times) if c is not None else np.full(times.shape, base[i])
                    for i, c in enumerate(channels)]
            values[(mid, prop)] = np.stack(cols, axis=1)
    out = {mid: np.empty((len(times), 4, 4)) for mid in scene.models}
    for f in range(len(times)):
        stack = [(r, np.eye(4)) for r in scene.roots]
        while stack:
            mid, parent = stack.pop()
            model = scene.models[mid]
            props = dict(model.props)
            for prop in curves.get(mid, {}):
                props[prop] = list(values[(mid, prop)][f])
            out[mid][f] = parent @ local_matrix(replace(model, props=props))
            stack.extend((c, out[mid][f]) for c in model.children)
    return out
