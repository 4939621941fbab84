"""FBX animation: the curves of a scene's first (or named) animation stack, evaluated at any
times.

The third layer of the FBX reader. ``AnimationStack`` ← ``AnimationLayer`` ←
``AnimationCurveNode`` (connected to a model's property: ``C: "OP", node, model, "Lcl
Rotation"``) ← ``AnimationCurve`` per channel (``"d|X"``, ``"d|Y"``, ``"d|Z"``). A curve holds
``KeyTime`` (KTime: 46,186,158,000 ticks per second), ``KeyValueFloat``, and per run of keys
(``KeyAttrRefCount``) its ``KeyAttrFlags`` and four ``KeyAttrDataFloat`` (right slope, next
key's left slope, the two tangent weights packed as 16-bit ten-thousandths, velocity; ASCII
files write these four as the integers of their 32-bit patterns). Interpolation per key:
constant (held, or the next key's value with the "next" flag), linear, or cubic: Hermite
with the slopes (per second) the FBX SDK uses (:func:`key_slopes`: user keys' as stored,
TCB and auto keys' solved from their neighbours), or with weighted tangents (flags
0x1000000 right, 0x2000000 next left) the Bezier whose handles reach that fraction of the
span; outside the keys, as the curve's extrapolation says.

Times are seconds from the file's time zero; the rate is the file's (``GlobalSettings``
``TimeMode``, or ``CustomFrameRate``). :func:`model_curves` reads a stack's base layer,
:func:`animation_layers` every layer with its blending properties.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ParseError
from .fbx_scene import FbxScene, _properties

__all__ = ["KTIME_PER_SECOND", "KTIME_PER_SECOND_8000", "ticks_per_second", "FbxCurve",
           "frame_rate", "stacks", "model_curves", "animation_layers",
           "INTERPOLATIONS",
           "evaluate", "TIME_MODES"]

KTIME_PER_SECOND = 46_186_158_000
#: The ticks a second of FBX 8000's time definition, which a file may opt into before it
#: (``FBXHeaderExtension/OtherFlags/TCDefinition`` other than 127, with FBXHeaderVersion
#: 1004 or later).
KTIME_PER_SECOND_8000 = 141_120_000
#: Two instants this close (seconds) are one: a key's tick and a frame's time in float64.
SAME_INSTANT = 1e-9
#: GlobalSettings TimeMode -> frames per second (14: CustomFrameRate).
TIME_MODES = {1: 120.0, 2: 100.0, 3: 60.0, 4: 50.0, 5: 48.0, 6: 30.0, 7: 30.0,
              8: 30000 / 1001, 9: 30000 / 1001, 10: 25.0, 11: 24.0, 12: 1000.0,
              13: 24000 / 1001, 15: 96.0, 16: 72.0, 17: 60000 / 1001, 18: 120000 / 1001}
_CONSTANT, _LINEAR, _CUBIC, _NEXT = 0x2, 0x4, 0x8, 0x100
_WEIGHTED_RIGHT, _WEIGHTED_NEXT_LEFT = 0x1000000, 0x2000000
#: a cubic key's tangent kind: TCB, user (its stored slopes; else auto), broken; clamped,
#: time independent, clamped progressively (auto keys)
_TCB, _USER, _BROKEN = 0x200, 0x400, 0x800
_CLAMP, _TIME_INDEPENDENT, _CLAMP_PROGRESSIVE = 0x1000, 0x2000, 0x4000
#: A key's interpolation to the next, by its code in :attr:`FbxCurve.mode`.
INTERPOLATIONS = ("constant", "next", "linear", "cubic")
CONSTANT, NEXT, LINEAR, CUBIC = range(4)
#: a tangent's weight when its key says none
DEFAULT_WEIGHT = 1.0 / 3.0


@dataclass
class FbxCurve:
    """One channel: ``times`` (K,) seconds, ``values`` (K,), ``mode`` (K,) int8 the
    interpolation from each key to the next, an index into :data:`INTERPOLATIONS`
    ("constant", "next", "linear", "cubic"; names are taken too), ``right``/``left``
    (K,) the slopes (value per second) leaving each key and arriving at the next, and
    ``right_weight``/``left_weight`` (K,) their handles' length as a fraction of the span
    (None: all 1/3, plain Hermite). A file's curve may hold ``tangents`` instead, what
    :func:`key_slopes` solves the four from (per run of keys: flags (R,), the four 32-bit
    ``KeyAttrDataFloat`` patterns (R, 4) uint32, key counts (R,)); they are solved when a
    time between keys is first evaluated (:meth:`solve`): a baked take sampled at its own
    keys never needs them."""

    times: np.ndarray
    values: np.ndarray
    mode: np.ndarray
    right: np.ndarray
    left: np.ndarray
    right_weight: np.ndarray | None = None
    left_weight: np.ndarray | None = None
    #: (mode, repetitions) before the first key and after the last: mode "C" constant,
    #: "R" repeat, "A" repeat relative (each cycle offset by the curve's change), "M"
    #: mirror, "K" slope (the end key's tangent); repetitions -1 for no end
    pre: tuple = ("C", -1)
    post: tuple = ("C", -1)
    tangents: tuple | None = None

    def __post_init__(self):
        mode = np.asarray(self.mode)
        if mode.dtype.kind in "US":
            mode = np.array([INTERPOLATIONS.index(str(m)) for m in mode.ravel()],
                            dtype=np.int8)
        self.mode = mode.astype(np.int8, copy=False)

    @property
    def mode_names(self) -> list:
        return [INTERPOLATIONS[m] for m in self.mode]

    def solve(self) -> "FbxCurve":
        """Solve :attr:`tangents` into the slopes and weights (once); the curve."""
        if self.tangents is None:
            return self
        flags, bits, counts = self.tangents
        k = len(self.times)
        which = np.repeat(np.arange(len(flags)), counts)[:k]
        per_key = flags[which]
        weighted = bool(np.any(flags & (_WEIGHTED_RIGHT | _WEIGHTED_NEXT_LEFT)))
        right_w = left_w = None
        if weighted:
            packed = bits[which, 2].astype(np.int64)
            right_w = np.where(per_key & _WEIGHTED_RIGHT, (packed & 0xFFFF) * 1e-4,
                               DEFAULT_WEIGHT)
            left_w = np.where(per_key & _WEIGHTED_NEXT_LEFT, (packed >> 16) * 1e-4,
                              DEFAULT_WEIGHT)
        self.right, self.left, self.right_weight, self.left_weight = key_slopes(
            self.times, self.values, per_key, bits.view(np.float32)[which], right_w, left_w)
        self.tangents = None
        return self


def ticks_per_second(scene: FbxScene) -> int:
    """KTime ticks per second of the file (see :data:`KTIME_PER_SECOND_8000`)."""
    doc = scene.document
    head = doc.node("FBXHeaderExtension")
    version, tc = 0, None
    for child in head.children if head is not None else []:
        if child.name == "FBXHeaderVersion" and child.props:
            version = int(child.props[0])
        if child.name == "OtherFlags":
            flag = child.child("TCDefinition")
            if flag is not None and flag.props:
                tc = int(flag.props[0])
    if version >= 1004 and tc is not None:
        return KTIME_PER_SECOND if tc == 127 else KTIME_PER_SECOND_8000
    return KTIME_PER_SECOND if doc.version < 8000 else KTIME_PER_SECOND_8000


def frame_rate(scene: FbxScene) -> float | None:
    """The file's frames per second, or None when it states none (TimeMode 0)."""
    mode = scene.settings.get("TimeMode")
    mode = int(mode[0]) if mode else 0
    if mode == 14:
        custom = scene.settings.get("CustomFrameRate")
        return float(custom[0]) if custom and float(custom[0]) > 0 else None
    return TIME_MODES.get(mode)


def _curve(doc, node, ticks: int = KTIME_PER_SECOND, shared: dict | None = None) -> FbxCurve:
    where = None if doc.binary else node.where

    def array(name, dtype):
        child = node.child(name)
        if child is None or not child.props:
            return np.zeros(0, dtype=dtype)
        raw = child.props[0]
        if not isinstance(raw, np.ndarray) or raw.dtype.kind not in "biuf":
            raise ParseError(doc.path, None if doc.binary else child.where,
                             f"an AnimationCurve's {name} is not an array of numbers")
        values = raw.astype(dtype, copy=False).ravel()
        if dtype != np.int64 and not np.isfinite(values).all():
            raise ParseError(doc.path, None if doc.binary else child.where,
                             f"an AnimationCurve's {name} holds a value that is not a "
                             f"finite number")
        return values
    times = _seconds(array("KeyTime", np.int64), ticks, shared)
    raw = node.child("KeyValueFloat")
    values = array("KeyValueFloat", np.float32 if raw is not None and raw.props and
                   getattr(raw.props[0], "dtype", None) == np.float32 else np.float64)
    if len(times) != len(values):
        raise ParseError(doc.path, where,
                         f"an AnimationCurve has {len(times)} key times and {len(values)} "
                         f"values")
    if len(times) > 1 and np.any(np.diff(times) < 0):
        raise ParseError(doc.path, where,
                         "an AnimationCurve's key times go backwards")
    flags = array("KeyAttrFlags", np.int64)
    bits = _data_bits(node.child("KeyAttrDataFloat"))
    counts = array("KeyAttrRefCount", np.int64)
    k = len(times)
    if len(flags) and len(counts) == len(flags) and counts.sum() >= k:
        # per run of keys first: a baked curve is one run, and nothing per key is made
        # but what evaluation needs
        run_mode = np.where(flags & _CUBIC, CUBIC, np.where(
            flags & _LINEAR, LINEAR, np.where(flags & _NEXT, NEXT, CONSTANT))).astype(np.int8)
        mode = np.repeat(run_mode, counts)[:k]
        if not (run_mode == CUBIC).any():
            return FbxCurve(times, values, mode, _no_slopes(k), _no_slopes(k), None, None,
                            _extrapolation(node, "Pre-Extrapolation"),
                            _extrapolation(node, "Post-Extrapolation"))
        # the SDK re-solves every cubic key's slopes but a user key's (the stored ones
        # differ): solved when first needed, from the runs' flags and data
        runs = np.zeros((len(flags), 4), dtype=np.uint32)
        if len(bits) >= 4 * len(flags):
            runs = bits[:4 * len(flags)].reshape(-1, 4).copy()
        else:                            # no data: flat slopes, plain handles
            flags = flags & ~(_WEIGHTED_RIGHT | _WEIGHTED_NEXT_LEFT)
        return FbxCurve(times, values, mode, None, None, None, None,
                        _extrapolation(node, "Pre-Extrapolation"),
                        _extrapolation(node, "Post-Extrapolation"),
                        (flags, runs, counts))
    # no key attributes: linear keys
    return FbxCurve(times, values, np.full(k, LINEAR, dtype=np.int8), _no_slopes(k),
                    _no_slopes(k), None, None,
                    _extrapolation(node, "Pre-Extrapolation"),
                    _extrapolation(node, "Post-Extrapolation"))


def auto_slopes(times, values, auto, right, left, right_w=None, left_w=None) -> tuple:
    """(right, left) float32 slopes with those of the ``auto`` keys (K,) bool solved as an
    FBX 6 file's parameterless auto keys are: time independent and clamped progressively
    (the slope between a key's two neighbours, no steeper than reaches either neighbour
    within its handle, flat at peaks and valleys and at the first and last key);
    ``left[k - 1]``, the slope arriving at key k, is key k's too. See :func:`key_slopes`."""
    k = len(times)
    flags = np.where(auto, _CUBIC | _TIME_INDEPENDENT | _CLAMP_PROGRESSIVE, _CUBIC | _USER)
    data = np.zeros((k, 4), dtype=np.float32)
    data[:, 0] = right
    data[:, 1] = left
    got = key_slopes(times, values, flags, data, right_w, left_w)
    return got[0], got[1]


def key_slopes(times, values, flags, data, right_w=None, left_w=None) -> tuple:
    """(right, left, right_w, left_w) of a curve's keys as the FBX SDK evaluates them.

    ``times`` (K,) seconds, ``values`` (K,), ``flags`` (K,) each key's ``KeyAttrFlags``,
    ``data`` (K, 4) float32 its four ``KeyAttrDataFloat``, ``right_w``/``left_w`` (K,) the
    handle weights read (None: all 1/3). Out: float32 ``right[k]`` the slope (per second)
    leaving key k and ``left[k]`` the slope arriving at key k + 1, and the weights (None if
    all 1/3). Only a *user* cubic key (0x400) keeps its stored slopes. Constant and linear
    keys leave flat or along the line with 1/3 handles. A TCB key (0x200) takes its
    tension, continuity and bias (``data[:, :3]``) over the slopes to its neighbours (full
    at an end, half between). Every other cubic key is *auto*: the slope between its
    neighbours; unless time independent (0x2000), blended half-and-half with the two
    one-sided slopes weighted by where the key falls, then leaned towards one side by the
    stored slope read as a bias in percent (past 500 % adding ``((b - 500)/100)² · 40``);
    clamped (0x1000): flat where a neighbour has the same value; clamped progressively
    (0x4000): no steeper than reaches either neighbour within its handle. An auto key with
    one neighbour takes the slope to it (flat if clamped progressively). A stored pair of
    biases that do not cancel solves the two sides apart. This is the SDK's behaviour as
    the ufbx library models it; the tests hold the corpus's curves to ufbx's."""
    t = np.asarray(times, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    flags = np.asarray(flags, dtype=np.int64)
    data = np.asarray(data, dtype=np.float32)
    k = len(t)
    right = data[:, 0].copy()
    left = data[:, 1].copy()
    weighted = right_w is not None
    rw = np.array(right_w, dtype=np.float64) if weighted else np.full(k, DEFAULT_WEIGHT)
    lw = np.array(left_w, dtype=np.float64) if weighted else np.full(k, DEFAULT_WEIGHT)
    cubic = (flags & _CUBIC) != 0
    plain = ~cubic                           # constant and linear keys
    linear = plain & ((flags & _LINEAR) != 0)
    dt = np.diff(t)
    seg = np.zeros(k)                        # the straight slope from each key to the next
    seg[:-1] = np.where(dt > 0, np.diff(v) / np.where(dt > 0, dt, 1.0), 0.0)
    right[plain] = left[plain] = 0.0
    right[linear] = left[linear] = seg[linear]
    rw[plain] = lw[plain] = DEFAULT_WEIGHT
    before = np.zeros(k, dtype=bool)         # a neighbour strictly earlier / later
    after = np.zeros(k, dtype=bool)
    before[1:] = dt > 0
    after[:-1] = dt > 0
    arrive = np.zeros(k, dtype=np.float32)   # the slope (and weight) carried into each key
    arrive[1:] = left[:-1]
    arrive_w = np.full(k, DEFAULT_WEIGHT)
    arrive_w[1:] = lw[:-1]
    solved_left = np.full(k, np.nan)
    tcb = cubic & ((flags & _TCB) != 0)
    if tcb.any():
        i = np.flatnonzero(tcb)
        s_in = np.where(before[i], seg[np.maximum(i - 1, 0)], 0.0)
        s_out = np.where(after[i], seg[i], 0.0)
        tension, continuity, bias = (data[i, j].astype(np.float64) for j in range(3))
        half = np.where(before[i] & after[i], 0.5, 1.0) * (1 - tension)
        solved_left[i] = half * ((1 + bias) * (1 - continuity) * s_in +
                                 (1 - bias) * (1 + continuity) * s_out)
        right[i] = half * ((1 + bias) * (1 + continuity) * s_in +
                           (1 - bias) * (1 - continuity) * s_out)
        left[i] = 0.0
        lw[i] = DEFAULT_WEIGHT
    auto = cubic & ((flags & (_TCB | _USER)) == 0)
    if auto.any():
        i = np.flatnonzero(auto)
        out_l = np.zeros(len(i))
        out_r = np.zeros(len(i))
        both = before[i] & after[i]
        if both.any():
            j = i[both]
            if len(j) == k - 2:          # every inner key (a baked take's): slices, no copies
                j = slice(1, k - 1)
                prev, this, then = slice(0, k - 2), j, slice(2, k)
            else:
                prev, this, then = j - 1, j, j + 1
            args = (t[prev], t[this], t[then], v[prev], v[this], v[then], arrive_w[this],
                    rw[this], flags[this])
            r = _auto_slope(*args, data[this, 0].astype(np.float64))
            out_r[both] = r
            one = np.abs(arrive[this] + data[this, 0]) <= np.float32(1e-4)
            if one.all():
                out_l[both] = r
            else:
                out_l[both] = np.where(one, r, _auto_slope(*args, -arrive[this].astype(
                    np.float64)))
        only_in = before[i] & ~after[i]
        if only_in.any():
            j = i[only_in]
            s = _one_sided((v[j] - v[j - 1]) / (t[j] - t[j - 1]), v[j] - v[j - 1],
                           -arrive[j].astype(np.float64), flags[j])
            out_l[only_in] = out_r[only_in] = s
        only_out = ~before[i] & after[i]
        if only_out.any():
            j = i[only_out]
            s = _one_sided(seg[j], v[j + 1] - v[j], data[j, 0].astype(np.float64), flags[j])
            out_l[only_out] = out_r[only_out] = s
        right[i] = out_r
        solved_left[i] = out_l
    into = np.flatnonzero(~np.isnan(solved_left[1:])) + 1
    left[into - 1] = solved_left[into]
    if not weighted:
        return right, left, None, None
    return right, left, rw, lw


#: |a neighbour's value - a clamped key's| at or below which the key is flat (ufbx's
#: default)
CLAMP_THRESHOLD = 0.0


def _auto_slope(pt, t, nt, pv, v, nv, wl, wr, flags, bias) -> np.ndarray:
    """The auto slope of keys with both neighbours (arrays; see :func:`key_slopes`)."""
    slope = (nv - pv) / (nt - pt)
    free = (flags & _TIME_INDEPENDENT) == 0
    if free.any():                       # not time independent: blended, biased
        one_in = (v - pv) / (t - pt)
        one_out = (nv - v) / (nt - t)
        at = (t - pt) / (nt - pt)
        blend = 0.5 * slope + 0.5 * (one_in * (1 - at) + one_out * at)
        lean = np.abs(bias) / 100.0
        if np.any(lean > 1e-4):
            target = np.where(bias > 0, one_out, one_in)
            leant = blend * (1 - lean) + target * lean
            toward = target - blend
            sign = np.where(np.where(np.abs(toward) > 1e-5, toward, bias) > 0, 1.0, -1.0)
            leant += np.where(lean > 5.0, (lean - 5.0) ** 2 * sign * 40.0, 0.0)
            blend = np.where(lean > 1e-4, leant, blend)
        slope = np.where(free, blend, slope)
    progressive = (flags & _CLAMP_PROGRESSIVE) != 0
    if progressive.any():                # no steeper than reaches a neighbour in its handle
        sign = np.where(slope >= 0, 1.0, -1.0)
        reach_in, reach_out = wl * (t - pt), wr * (nt - t)
        with np.errstate(divide="ignore", invalid="ignore"):
            most_in = np.where(reach_in > 0, sign * (v - pv) / reach_in, 0.0)
            most_out = np.where(reach_out > 0, sign * (nv - v) / reach_out, 0.0)
        most = np.minimum(np.where(most_in > 0, most_in, 0.0),
                          np.where(most_out > 0, most_out, 0.0))
        slope = np.where(progressive, sign * np.minimum(sign * slope, most), slope)
    clamp = (flags & _CLAMP) != 0
    if clamp.any():
        near = np.minimum(np.abs(pv - v), np.abs(nv - v)) <= CLAMP_THRESHOLD
        slope = np.where(clamp & near, 0.0, slope)
    return slope.astype(np.float32)


def _one_sided(slope, change, bias, flags) -> np.ndarray:
    """The auto slope of end keys, ``slope`` to their one neighbour, ``change`` the value
    change to it (see :func:`key_slopes`)."""
    lean = np.abs(bias) / 100.0 - 5.0
    push = np.where(lean > 0, lean ** 2 * np.where(bias > 0, 1.0, -1.0) * 40.0, 0.0)
    slope = np.where((flags & _TIME_INDEPENDENT) != 0, slope, slope + push)
    flat = (((flags & _CLAMP) != 0) & (np.abs(change) <= CLAMP_THRESHOLD)) | \
        ((flags & _CLAMP_PROGRESSIVE) != 0)
    return np.where(flat, 0.0, slope).astype(np.float32)


def _no_slopes(k: int) -> np.ndarray:
    """(k,) float32 zeros that take no memory (a read-only view of one zero): the slopes of
    a curve with no cubic key, which nothing reads but the cubic evaluation."""
    return np.broadcast_to(np.float32(0.0), (k,))


def _extrapolation(node, name) -> tuple:
    """(mode letter, repetitions) of a curve's ``Pre-``/``Post-Extrapolation`` child:
    ``Type`` is the letter's character code, ``Repetition`` -1 for no end."""
    child = node.child(name)
    kind = child.child("Type") if child is not None else None
    if kind is None or not kind.props:
        return ("C", -1)
    letter = kind.props[0]
    letter = chr(letter) if isinstance(letter, int) else str(letter)[:1]
    count = child.child("Repetition")
    count = int(count.props[0]) if count is not None and count.props else -1
    return (letter if letter in "CRAMK" else "C", count if count >= 0 else -1)


def _seconds(ticks_array: np.ndarray, ticks: int, shared: dict | None) -> np.ndarray:
    """Key times in seconds; curves keyed at the same ticks (a baked take's are) share one
    array (``shared`` remembers them by length and ends)."""
    if shared is None or not len(ticks_array):
        return ticks_array.astype(np.float64) / ticks
    key = (len(ticks_array), int(ticks_array[0]), int(ticks_array[-1]))
    for raw, seconds in shared.get(key, []):
        if np.array_equal(raw, ticks_array):
            return seconds
    seconds = ticks_array.astype(np.float64) / ticks
    shared.setdefault(key, []).append((ticks_array, seconds))
    return seconds


def _constant(value) -> FbxCurve:
    """A channel that holds ``value`` at every time (one key)."""
    return FbxCurve(np.zeros(1), np.array([float(value)]), np.array([CONSTANT], np.int8),
                    np.zeros(1), np.zeros(1))


def _data_bits(child) -> np.ndarray:
    """The 32-bit patterns of a KeyAttrDataFloat array (uint32): a binary file's float32
    array as stored; an ASCII file writes each pattern as its integer (floats, where an
    exporter wrote those, are taken as the numbers they say)."""
    if child is None or not child.props:
        return np.zeros(0, dtype=np.uint32)
    raw = np.asarray(child.props[0]).ravel()
    if raw.dtype.kind in "iu":
        return (raw.astype(np.int64) & 0xFFFFFFFF).astype(np.uint32)
    return raw.astype(np.float32).view(np.uint32)


def stacks(scene: FbxScene) -> list:
    """[(stack id, name)] of the file's animation stacks, in file order."""
    objects = scene.document.node("Objects")
    out = []
    for node in objects.children_named("AnimationStack"):
        name = str(node.props[1]) if len(node.props) > 1 else str(node.props[0])
        out.append((node.props[0], name.split("::", 1)[-1]))
    return out


def _stack_id(scene: FbxScene, stack):
    """The id of the stack ``stack`` (its id or name; None: the first), or None when the
    file has no stacks; ParseError for a stack it does not have."""
    found = stacks(scene)
    if not found:
        return None
    if stack is None:
        return found[0][0]
    match = [s for s in found if stack in (s[0], s[1])]
    if not match:
        raise ParseError(scene.document.path, None, f"no animation stack {stack!r} (stacks: "
                                                    f"{', '.join(n for _, n in found)})")
    return match[0][0]


def _graph(scene: FbxScene):
    """(objects by id, {child: [parents]}, {(child, parent): property}, {parent:
    [children]}) of the document's Connections."""
    doc = scene.document
    by_id = {n.props[0]: n for n in doc.node("Objects").children if n.props}
    parents, props_of, children = {}, {}, {}
    for c in doc.node("Connections").children if doc.node("Connections") else []:
        if len(c.props) < 3:
            continue
        parents.setdefault(c.props[1], []).append(c.props[2])
        children.setdefault(c.props[2], []).append(c.props[1])
        if c.props[0] == "OP" and len(c.props) >= 4:
            props_of[(c.props[1], c.props[2])] = str(c.props[3])
    return by_id, parents, props_of, children


def _layer_curves(scene, layer, graph, ticks, shared) -> dict:
    """{target id: {property: [curve or None for X, Y, Z]}} of one animation layer (a
    target is a model, or another object such as a layer for its Weight)."""
    doc = scene.document
    by_id, parents, props_of, children = graph
    out = {}
    for nid in children.get(layer, []):
        node = by_id.get(nid)
        if node is None or node.name != "AnimationCurveNode":
            continue
        for target in parents.get(nid, []):
            prop = props_of.get((nid, target))
            if prop is None or target not in by_id:
                continue
            # a channel without a curve holds the curve node's own value (d|X ...); a
            # property of one number (a layer's d|Weight) is its first channel
            held = _properties(node)
            names = ["d|X", "d|Y", "d|Z"]
            single = [k for k in held if k.startswith("d|") and k not in names]
            if single and not any(k in held for k in names):
                names = [single[0], None, None]
            channels = [_constant(held[a][0]) if a and held.get(a) and
                        isinstance(held[a][0], (int, float)) else None for a in names]
            for cid in children.get(nid, []):
                cnode = by_id.get(cid)
                if cnode is None or cnode.name != "AnimationCurve":
                    continue
                axis = props_of.get((cid, nid), "")
                if axis in names:
                    channels[names.index(axis)] = _curve(doc, cnode, ticks, shared)
            out.setdefault(target, {})[prop] = channels
    return out


def model_curves(scene: FbxScene, stack=None) -> dict:
    """{model id: {property ("Lcl Translation", ...): [curve or None for X, Y, Z]}} of the
    stack ``stack`` (its id or name; default the first), its first layer."""
    layers = animation_layers(scene, stack)
    return layers[0]["curves"] if layers else {}


def animation_layers(scene: FbxScene, stack=None) -> list:
    """The layers of the stack ``stack`` (default the first) in file order, the base layer
    first: dicts with ``name``, ``props`` (Properties70: Weight 0-100, Mute, BlendMode 0
    additive / 1 override / 2 override passthrough, RotationAccumulationMode 0 by layer /
    1 by channel, ScaleAccumulationMode 0 multiply / 1 additive), ``weight`` the layer's
    animated Weight curve or None, ``curves`` as :func:`model_curves` gives them."""
    stack_id = _stack_id(scene, stack)
    if stack_id is None:
        return []
    graph = _graph(scene)
    by_id, parents, _, _ = graph
    ticks = ticks_per_second(scene)
    shared = {}
    out, raw = [], {}
    for i, node in by_id.items():
        if node.name != "AnimationLayer" or stack_id not in parents.get(i, []):
            continue
        raw[i] = _layer_curves(scene, i, graph, ticks, shared)
        name = str(node.props[1]).split("::", 1)[-1] if len(node.props) > 1 else str(i)
        out.append({"id": i, "name": name, "props": _properties(node), "weight": None,
                    "curves": {t: p for t, p in raw[i].items() if t in scene.models}})
    for layer in out:                    # a layer's Weight is animated in any layer
        for curves in raw.values():
            chans = curves.get(layer["id"], {}).get("Weight")
            if chans and chans[0] is not None:
                layer["weight"] = chans[0]
    return out


def evaluate(curve: FbxCurve, t) -> np.ndarray:
    """(T,) the curve's values at times ``t`` (seconds), extrapolated before the first key
    and after the last as the curve says (:attr:`FbxCurve.pre`, :attr:`FbxCurve.post`)."""
    t = np.asarray(t, dtype=np.float64)
    if not len(curve.times):
        return np.zeros(t.shape)
    if len(curve.times) == 1:
        return np.full(t.shape, curve.values[0])
    first, last = curve.times[0], curve.times[-1]
    # a baked curve sampled at its own keys: the values themselves (no search)
    at = int(np.searchsorted(curve.times, t[0] - SAME_INSTANT)) if t.ndim == 1 and len(t) \
        else -1
    if 0 <= at and at + len(t) <= len(curve.times):
        keys = curve.times[at:at + len(t)]
        if np.abs(keys - t).max() < SAME_INSTANT:
            return curve.values[at:at + len(t)].astype(np.float64)
    out = _inside(curve, np.clip(t, first, last))
    for side, outside in (("pre", t < first - SAME_INSTANT), ("post", t > last + SAME_INSTANT)):
        if outside.any():
            out[outside] = _extrapolate(curve, t[outside], side)
    return out


def _extrapolate(curve: FbxCurve, t: np.ndarray, side: str) -> np.ndarray:
    """Values at times ``t`` all before the first key (``side`` "pre") or after the last."""
    mode, count = curve.pre if side == "pre" else curve.post
    curve.solve()
    first, last = curve.times[0], curve.times[-1]
    end = curve.values[0] if side == "pre" else curve.values[-1]
    if mode == "K":
        k = 0 if side == "pre" else len(curve.times) - 2
        span = curve.times[k + 1] - curve.times[k]
        slope = {CUBIC: curve.right[k] if side == "pre" else curve.left[k],
                 LINEAR: (curve.values[k + 1] - curve.values[k]) / span if span > 0 else 0.0
                 }.get(int(curve.mode[k]), 0.0)
        return end + slope * (t - (first if side == "pre" else last))
    span = last - first
    if mode == "C" or count == 0 or not span > 0:
        return np.full(t.shape, end)
    beyond = first - t if side == "pre" else t - last
    n = np.floor(beyond / span)
    r = beyond - n * span
    if count > 0:                        # past the last repetition: its end holds
        done = n >= count
        n, r = np.where(done, count - 1, n), np.where(done, span, r)
    if mode == "M":                      # even cycles run backwards from the end they meet
        back = (n % 2) == 0
        at = np.where(back, r, span - r) if side == "pre" else np.where(back, span - r, r)
    else:
        at = span - r if side == "pre" else r
    value = _inside(curve, first + at)
    if mode == "A":
        change = curve.values[-1] - curve.values[0]
        value = value + (n + 1) * (change if side == "post" else -change)
    return value


def _inside(curve: FbxCurve, t: np.ndarray) -> np.ndarray:
    """The curve's values at times ``t`` within its keys."""
    # an instant within SAME_INSTANT of a key is that key's (its value, whatever follows)
    k = np.clip(np.searchsorted(curve.times, t + SAME_INSTANT, side="right") - 1, 0,
                len(curve.times) - 2)
    t0, t1 = curve.times[k], curve.times[k + 1]
    v0 = curve.values[k].astype(np.float64)
    v1 = curve.values[k + 1].astype(np.float64)
    span = np.where(t1 > t0, t1 - t0, 1.0)
    u = np.where(t - t0 < SAME_INSTANT, 0.0, np.clip((t - t0) / span, 0.0, 1.0))
    mode = curve.mode[k]
    out = np.where(mode == NEXT, np.where(u > 0, v1, v0), v0)       # constant, next
    line = mode == LINEAR
    if line.any():
        out = np.where(line, v0 + u * (v1 - v0), out)
    bend = mode == CUBIC
    if bend.any():                       # cubic keys only where there are some
        curve.solve()
        m0 = curve.right[k].astype(np.float64) * span
        m1 = curve.left[k].astype(np.float64) * span
        if curve.right_weight is not None:
            w0, w1 = curve.right_weight[k], curve.left_weight[k]
            b = _bezier_parameter(u, w0, w1)
            s = 1 - b
            cubic = (s ** 3 * v0 + 3 * s ** 2 * b * (v0 + w0 * m0) +
                     3 * s * b ** 2 * (v1 - w1 * m1) + b ** 3 * v1)
        else:
            cubic = ((2 * u ** 3 - 3 * u ** 2 + 1) * v0 + (u ** 3 - 2 * u ** 2 + u) * m0 +
                     (-2 * u ** 3 + 3 * u ** 2) * v1 + (u ** 3 - u ** 2) * m1)
        out = np.where(bend, cubic, out)
    return np.where(t >= curve.times[-1] - SAME_INSTANT, float(curve.values[-1]), out)


def _bezier_parameter(x, w0, w1) -> np.ndarray:
    """The Bezier parameter at which a weighted span reaches the fraction ``x`` of its time:
    time runs ``3·w0·(1-u)²·u + 3·(1-w1)·(1-u)·u² + u³`` (monotone for weights in 0..1),
    solved by bisection to float64 resolution."""
    w0 = np.clip(w0, 0.0, 1.0)
    w1 = np.clip(w1, 0.0, 1.0)
    lo, hi = np.zeros(np.shape(x)), np.ones(np.shape(x))
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        s = 1 - mid
        at = 3 * w0 * s * s * mid + 3 * (1 - w1) * s * mid * mid + mid ** 3
        below = at < x
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return np.where(x <= 0, 0.0, np.where(x >= 1, 1.0, 0.5 * (lo + hi)))
