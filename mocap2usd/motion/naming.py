"""Joint-name conventions of the skeletons people have, and joint maps found from names and
topology alone (``retarget --map auto``).

Each convention names the same body parts its own way. A name is compared normalised: its
namespace dropped (``mixamorig:Hips``, ``mixamorig_Hips``, ``Character1|Hips``), lower case,
``.`` and spaces as ``_`` (Blender's ``thigh.L`` is its USD exporter's ``thigh_L``). A
skeleton's convention is the one whose names it holds most of; two skeletons' joints that
name the same part are a pair, kept only where the topology agrees (each pair's nearest
paired ancestors are a pair too), so a name that happens to match never crosses a chain.

Parts (``PARTS``): the hips, up to three spine joints, one or two neck joints and the head;
and per side the clavicle, upper arm, forearm, hand, thigh, shin, foot and toe, and the first
three joints of each finger.
"""

from __future__ import annotations

import re

__all__ = ["CONVENTIONS", "PARTS", "LIMBS", "normalise", "parts_of", "convention_of",
           "auto_map", "AutoMap"]

_FINGERS = ("thumb", "index", "middle", "ring", "pinky")
#: Body parts a map can pair, in order down the body (sides as "l_" / "r_" prefixes).
PARTS = ["hips", "spine_a", "spine_b", "spine_c", "neck", "neck2", "head"] + [
    f"{s}_{p}" for s in "lr" for p in (
        "clavicle", "upperarm", "forearm", "hand", "thigh", "shin", "foot", "toe",
        *(f"{f}{k}" for f in _FINGERS for k in (1, 2, 3)))]
#: The chains a map should not leave half done: [(what, parts from the top down)].
LIMBS = [(f"{side} {what}", [f"{s}_{p}" for p in parts])
         for s, side in (("l", "left"), ("r", "right"))
         for what, parts in (("leg", ("thigh", "shin", "foot")),
                             ("arm", ("upperarm", "forearm", "hand")))]


def _sided(table: dict, left: str, right: str) -> dict:
    """{normalised name: part} from ``table`` {part: name with '{s}' for the side marker}."""
    out = {}
    for part, names in table.items():
        for name in (names if isinstance(names, tuple) else (names,)):
            if "{s}" in name:
                for s, mark in (("l", left), ("r", right)):
                    out[name.replace("{s}", mark)] = f"{s}_{part}"
            else:
                out[name] = part
    return out


def _fingers(form: str, thumb: str | None = None) -> dict:
    """{part: name} of the three joints of every finger: ``form`` with ``<f>`` the finger,
    ``<k>`` its joint (1-3), ``<kk>`` the joint as two digits, ``{s}`` the side; ``thumb``
    the thumb's own form, where it differs."""
    def name(f, k):
        text = thumb if f == "thumb" and thumb else form
        return text.replace("<f>", f).replace("<kk>", f"{k:02d}").replace("<k>", str(k))
    return {f"{f}{k}": name(f, k) for f in _FINGERS for k in (1, 2, 3)}


#: {convention: {normalised joint name: part}}.
CONVENTIONS = {
    "Acclaim (CMU, HDM05, Vicon)": _sided({
        "hips": "root", "spine_a": "lowerback", "spine_b": "upperback", "spine_c": "thorax",
        "neck": "lowerneck", "neck2": "upperneck", "head": "head",
        "clavicle": "{s}clavicle", "upperarm": "{s}humerus", "forearm": "{s}radius",
        "hand": "{s}wrist", "thigh": "{s}femur", "shin": "{s}tibia", "foot": "{s}foot",
        "toe": "{s}toes", "middle1": "{s}fingers", "thumb1": "{s}thumb"}, "l", "r"),
    "Mixamo / HumanIK": _sided({
        "hips": "hips", "spine_a": "spine", "spine_b": "spine1", "spine_c": "spine2",
        "neck": "neck", "neck2": "neck1", "head": "head",
        "clavicle": "{s}shoulder", "upperarm": "{s}arm", "forearm": "{s}forearm",
        "hand": "{s}hand", "thigh": "{s}upleg", "shin": "{s}leg", "foot": "{s}foot",
        "toe": "{s}toebase",
        **_fingers("{s}hand<f><k>")},
        "left", "right"),
    "Rigify (Blender)": _sided({
        "hips": "spine", "spine_a": "spine_001", "spine_b": "spine_002",
        "spine_c": "spine_003", "neck": "spine_004", "neck2": "spine_005", "head": "spine_006",
        "clavicle": "shoulder_{s}", "upperarm": "upper_arm_{s}", "forearm": "forearm_{s}",
        "hand": "hand_{s}", "thigh": "thigh_{s}", "shin": "shin_{s}", "foot": "foot_{s}",
        "toe": "toe_{s}",
        **_fingers("f_<f>_<kk>_{s}", thumb="thumb_<kk>_{s}")}, "l", "r"),
    "Unreal": _sided({
        "hips": "pelvis", "spine_a": "spine_01", "spine_b": "spine_02", "spine_c": "spine_03",
        "neck": "neck_01", "neck2": "neck_02", "head": "head",
        "clavicle": "clavicle_{s}", "upperarm": "upperarm_{s}", "forearm": "lowerarm_{s}",
        "hand": "hand_{s}", "thigh": "thigh_{s}", "shin": "calf_{s}", "foot": "foot_{s}",
        "toe": "ball_{s}",
        **_fingers("<f>_<kk>_{s}")}, "l", "r"),
    "SMPL": _sided({
        "hips": "pelvis", "spine_a": "spine1", "spine_b": "spine2", "spine_c": "spine3",
        "neck": "neck", "head": "head",
        "clavicle": "{s}_collar", "upperarm": "{s}_shoulder", "forearm": "{s}_elbow",
        "hand": "{s}_wrist", "thigh": "{s}_hip", "shin": "{s}_knee", "foot": "{s}_ankle",
        "toe": "{s}_foot"}, "l", "r"),
    "BVH (MotionBuilder, MocapBank)": _sided({
        "hips": "hips", "spine_a": ("chest", "spine"), "spine_b": ("chest2", "spine1"),
        "spine_c": ("chest3", "spine2"), "neck": "neck", "head": "head",
        "clavicle": "{s}collar", "upperarm": "{s}shoulder", "forearm": "{s}elbow",
        "hand": "{s}wrist", "thigh": "{s}hip", "shin": "{s}knee", "foot": "{s}ankle",
        "toe": "{s}toe"}, "left", "right"),
}

_NAMESPACE = re.compile(r"^(?:.*[:|])|^mixamorig\d*_", re.IGNORECASE)


def normalise(name: str) -> str:
    """``name`` as conventions are compared: namespace dropped, lower case, '.' and spaces
    as '_' (``mixamorig:LeftUpLeg`` -> ``leftupleg``, ``thigh.L`` -> ``thigh_l``)."""
    return re.sub(r"[.\s]+", "_", _NAMESPACE.sub("", name.strip())).lower()


def parts_of(names, convention: str) -> dict:
    """{part: index into ``names``} of the joints ``convention`` names (the first of a
    repeated name)."""
    table = CONVENTIONS[convention]
    out = {}
    for i, n in enumerate(names):
        part = table.get(normalise(n))
        if part is not None and part not in out:
            out[part] = i
    return out


def convention_of(names) -> tuple:
    """(convention, how many of its parts ``names`` holds), the convention whose parts it
    holds most of (ties: the first in :data:`CONVENTIONS`), or (None, 0) for fewer than 6
    (hips and two legs of three joints make 7)."""
    best, score = None, 0
    for conv in CONVENTIONS:
        n = len(parts_of(names, conv))
        if n > score:
            best, score = conv, n
    return (best, score) if score >= 6 else (None, score)


class AutoMap:
    """A map found by :func:`auto_map`: ``joints`` {source name: target name} in the
    source's order; ``source``/``target`` the two conventions; ``dropped`` [(source name,
    target name, why)] of name matches the topology refused."""

    def __init__(self, joints, source, target, dropped):
        self.joints, self.source, self.target, self.dropped = joints, source, target, dropped

    def to_json(self) -> dict:
        """The map as a map file holds it (``--write-map``)."""
        return {"description": f"found by mocap2usd from joint names and topology: "
                               f"{self.source} -> {self.target}",
                "joints": dict(self.joints),
                "notes": {"dropped": {s: f"{t}: {why}" for s, t, why in self.dropped}}
                if self.dropped else {}}


def _nearest_paired(parents, j, paired: set):
    p = parents[j]
    while p >= 0 and p not in paired:
        p = parents[p]
    return p


def auto_map(src_names, src_parents, dst_names, dst_parents) -> AutoMap:
    """Pair the joints of two skeletons that name the same part, each in its own
    convention (see the module docstring); None when either skeleton's convention cannot
    be told. Topology: a pair whose source's nearest paired ancestor is not paired with
    its target's nearest paired ancestor is dropped (and the check repeats), so the map
    keeps parent-to-child order in both skeletons."""
    src_conv, _ = convention_of(src_names)
    dst_conv, _ = convention_of(dst_names)
    if src_conv is None or dst_conv is None:
        return None
    src_parts, dst_parts = parts_of(src_names, src_conv), parts_of(dst_names, dst_conv)
    pairs = {src_parts[p]: dst_parts[p] for p in PARTS if p in src_parts and p in dst_parts}
    dropped = []
    changed = True
    while changed:
        changed = False
        for s in sorted(pairs):
            t = pairs[s]
            ps = _nearest_paired(src_parents, s, set(pairs))
            pt = _nearest_paired(dst_parents, t, set(pairs.values()))
            if (ps < 0) != (pt < 0) or (ps >= 0 and pairs[ps] != pt):
                dropped.append((src_names[s], dst_names[t],
                                "its parent chain does not match the other skeleton's"))
                del pairs[s]
                changed = True
                break
    joints = {src_names[s]: dst_names[pairs[s]] for s in sorted(pairs)}
    return AutoMap(joints, src_conv, dst_conv, dropped)
