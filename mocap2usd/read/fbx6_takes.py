"""FBX 6 animation: the ``Takes`` section of 6.x files, read into the curves the FBX 7
reader makes (:class:`~mocap2usd.read.fbx_anim.FbxCurve`), so a 6.x take converts as a
7.x stack does.

A 6.x file keeps its animation apart from its objects::

    Takes: { Current: "Take 001"
        Take: "Take 001" { LocalTime: start,stop   (KTime ticks)
            Model: "Model::Hips" { Channel: "Transform" {
                Channel: "T" { Channel: "X" { Default: 0  KeyVer: 4005  KeyCount: 2
                                               Key: t,v,L, t,v,U,s,r,l,n } ... } ... } } } }

``T``/``R``/``S`` are the model's ``Lcl Translation``/``Rotation``/``Scaling`` (degrees).
Each key is its time (ticks), value and interpolation letter, then what that letter takes
(binary files store the letters as their character codes among the numbers):

- ``L`` linear; ``C`` constant, then ``s`` (hold) or ``n`` (jump to the next key's value;
  KeyVer 4004 and later);
- ``U`` cubic, then its slope mode: ``s`` or ``b`` (user or broken tangents) with two
  slopes, the one leaving the key and the one arriving at the next (value per second),
  then its weights unless KeyVer is 4003; ``a`` (auto; the slopes are not stored) with
  weights from KeyVer 4005. Weights: ``n`` or ``c`` none (1/3 of the span), ``a`` the
  leaving and the next arriving handle's, ``r`` the leaving one's, ``l`` the next
  arriving one's.

An auto key's slope is not stored: it is solved as a 7.x auto key's that is time
independent and clamped progressively (:func:`~mocap2usd.read.fbx_anim.auto_slopes`).
The slope modes ``p``, ``q``, ``t`` and ``d`` are not documented by anyone, and a key
using one is refused with its place. A channel with no keys holds its ``Default``;
``Pre-``/``Post-Extrapolation`` are read as in 7.x files.
"""

from __future__ import annotations

import numpy as np

from ..errors import ParseError
from .fbx_anim import (CONSTANT, CUBIC, DEFAULT_WEIGHT, LINEAR, NEXT, FbxCurve, _constant,
                       _extrapolation, auto_slopes, ticks_per_second)

__all__ = ["takes", "take_layers", "take_span"]

#: A 6.x channel letter -> the model property it animates.
PROPERTIES = {"T": "Lcl Translation", "R": "Lcl Rotation", "S": "Lcl Scaling"}


def takes(scene) -> list:
    """[(name, name)] of the file's takes, in file order (the pairs of
    :func:`~mocap2usd.read.fbx_anim.stacks`, whose ids are names here)."""
    node = scene.document.node("Takes")
    out = []
    for take in node.children_named("Take") if node is not None else []:
        if take.props:
            out.append((str(take.props[0]), str(take.props[0])))
    return out


def _take(scene, name):
    node = scene.document.node("Takes")
    for take in node.children_named("Take") if node is not None else []:
        if take.props and str(take.props[0]) == name:
            return take
    raise ParseError(scene.document.path, None, f"no take {name!r} in the FBX 6 Takes")


def take_span(scene, name) -> tuple | None:
    """(start, stop) seconds of the take's ``LocalTime``, or None when it states none."""
    local = _take(scene, name).child("LocalTime")
    if local is None or len(local.props) < 2:
        return None
    ticks = ticks_per_second(scene)
    return int(local.props[0]) / ticks, int(local.props[1]) / ticks


def take_layers(scene, name) -> list:
    """The take ``name`` as the one layer of
    :func:`~mocap2usd.read.fbx_anim.animation_layers`: [{"id", "name", "props": {},
    "weight": None, "curves": {model id: {property: [curve or None for X, Y, Z]}}}]."""
    take = _take(scene, name)
    ticks = ticks_per_second(scene)
    doc = scene.document
    curves = {}
    for model in take.children_named("Model"):
        if not model.props or str(model.props[0]) not in scene.models:
            continue
        transform = next((c for c in model.children_named("Channel")
                          if c.props and c.props[0] == "Transform"), None)
        for channel in transform.children_named("Channel") if transform is not None else []:
            prop = PROPERTIES.get(str(channel.props[0]) if channel.props else "")
            if prop is None:
                continue
            axes = {str(c.props[0]): c for c in channel.children_named("Channel") if c.props}
            read = [_channel(doc, axes[a], ticks, f"{model.props[0]} {channel.props[0]}{a}")
                    if a in axes else None for a in "XYZ"]
            if not any(c is not None and c[1] for c in read):
                continue                  # only defaults: the model's own values stand
            curves.setdefault(str(model.props[0]), {})[prop] = [
                c[0] if c is not None else None for c in read]
    return [{"id": name, "name": name, "props": {}, "weight": None, "curves": curves}]


def _channel(doc, node, ticks, label) -> tuple | None:
    """(curve, keyed) of one X/Y/Z channel: its keys, or its Default held (keyed False);
    None when it has neither."""
    count = node.child("KeyCount")
    keys = node.child("Key")
    if count is not None and count.props and int(count.props[0]) > 0 and keys is not None:
        ver = node.child("KeyVer")
        version = int(ver.props[0]) if ver is not None and ver.props else \
            (4004 if doc.version < 6000 else 4005)
        curve = _keys(doc, keys, int(count.props[0]), version, ticks, label)
        # before the first key and after the last, as 7.x curves say it
        curve.pre = _extrapolation(node, "Pre-Extrapolation")
        curve.post = _extrapolation(node, "Post-Extrapolation")
        return curve, True
    default = node.child("Default")
    if default is not None and default.props and isinstance(default.props[0], (int, float)):
        return _constant(default.props[0]), False
    return None


def _tokens(node) -> list:
    """The Key node's values as one flat list (an array in a binary file)."""
    out = []
    for p in node.props:
        if isinstance(p, np.ndarray):
            out.extend(p.ravel().tolist())
        else:
            out.append(p)
    return out


def _keys(doc, node, count, version, ticks, label) -> FbxCurve:
    """The curve of a ``Key`` list of ``count`` keys (see the module docstring)."""
    where = None if doc.binary else node.where
    tok = _tokens(node)
    at = 0

    def fail(what, token=None):
        raise ParseError(doc.path, where, f"{label}: key {k + 1} of {count}: {what}",
                         token=token)

    def number():
        nonlocal at
        if at >= len(tok):
            fail(f"the key list ends early ({len(tok)} values for {count} keys)")
        v = tok[at]
        if isinstance(v, str) or not np.isfinite(float(v)):
            fail(f"expected a number, found {v!r}", token=str(v))
        at += 1
        return float(v)

    def letter():
        nonlocal at
        if at >= len(tok):
            fail(f"the key list ends early ({len(tok)} values for {count} keys)")
        v = tok[at]
        at += 1
        if isinstance(v, str):
            return v
        if float(v).is_integer() and 32 < int(v) < 127:    # binary: the character's code
            return chr(int(v))
        fail(f"expected a letter, found {v!r}", token=str(v))

    times = np.empty(count)
    values = np.empty(count)
    mode = np.empty(count, dtype=np.int8)
    right = np.zeros(count)
    left = np.zeros(count)
    right_w = np.full(count, DEFAULT_WEIGHT)
    left_w = np.full(count, DEFAULT_WEIGHT)
    auto = np.zeros(count, dtype=bool)
    for k in range(count):
        times[k] = number() / ticks
        values[k] = number()
        kind = letter()
        if kind == "L":
            mode[k] = LINEAR
        elif kind == "C":
            mode[k] = NEXT if version >= 4004 and letter() == "n" else CONSTANT
        elif kind == "U":
            mode[k] = CUBIC
            slope = letter()
            if slope in ("s", "b"):
                right[k], left[k] = number(), number()
                weights = 0 if version == 4003 else 1
            elif slope == "a":
                auto[k] = True
                weights = 0 if version <= 4004 else 1
            else:
                fail(f"cubic slope mode {slope!r} is not one mocap2usd reads (it reads "
                     f"'s', 'b' and 'a')", token=slope)
            for _ in range(weights):
                w = letter()
                if w == "a":
                    right_w[k], left_w[k] = number(), number()
                elif w == "r":
                    right_w[k] = number()
                elif w == "l":
                    left_w[k] = number()
                elif w not in ("n", "c"):
                    fail(f"weight mode {w!r} is not one of n, c, a, r, l", token=w)
        else:
            fail(f"interpolation {kind!r} is not L, C or U", token=kind)
    if at != len(tok):
        raise ParseError(doc.path, where, f"{label}: {len(tok) - at} values after its "
                                          f"{count} keys (KeyCount says {count})")
    if count > 1 and np.any(np.diff(times) < 0):
        raise ParseError(doc.path, where, f"{label}: the key times go backwards")
    right, left = auto_slopes(times, values, auto, right, left, right_w, left_w)
    weighted = bool(np.any(right_w != DEFAULT_WEIGHT) or np.any(left_w != DEFAULT_WEIGHT))
    return FbxCurve(times, values, mode, right, left,
                    right_w if weighted else None, left_w if weighted else None)
