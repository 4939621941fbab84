"""retarget: a take's motion on a studio character's skeleton, as a layer over the character.

The new layer sublayers the character asset by a relative path (the asset is never written)
and adds a SkelAnimation bound to the character's Skeleton (``skel:animationSource``) with the
character's joint names and order, holding only the joints the map names (UsdSkel gives the
others their rest transforms), baked at every frame of the composed take.

The transfer, in the character's world (the take turned to its up axis and scaled to its
units first), for each mapped character joint τ playing source joint s:

* the *rest directions*: τ's bone runs from τ to the nearest mapped joint below it (of
  several, the one closest to τ's own +Y axis; for an extremity without one, along +Y); s's from s to the source joint mapped there (for
  an extremity, to its first child). A_τ is the least rotation taking τ's rest direction onto
  s's rest direction.
* every frame, τ's world rotation is ΔR_s(t) · A_τ · R⁰_τ: ΔR_s(t) = R_s(t) · R⁰_sᵀ the source
  joint's world rotation from its rest, R⁰ rest world rotations. So τ's bone points where s's
  bone points whatever the two rest poses are (A-pose or T-pose), and its twist about the bone
  follows the source's.
* positions follow the character's own hierarchy and proportions. The joint mapped from the
  source's root (the hips) is placed so the character's hip joints' midpoint follows the
  source's scaled by k = the character's leg length over the source's (thigh plus shin, mean
  of both legs), about the stage origin: strides keep their length relative to the legs, so
  feet do not slide. One constant lift then puts the character's soles (ankle, the joints
  below it, the mesh they move) on the floor where the source's feet lie flat (else touch
  the ground), their median height there 0: the floor the source stands on, at whatever
  height, becomes the character's. (With neither contacts nor flat feet asked for, the
  character's lowest mapped foot joint follows k times the source's, median difference 0.)
* a source bone of no length (CMU's root, where lowerback starts) takes the direction of the
  next bone down the mapped chain; where unmapped source joints bend a run (CMU's lhand
  between lwrist and lfingers), τ swings the rest of the way onto it each frame.

* the hands and head (``rest_hands``, the default; found by either skeleton's naming
  convention) turn from the character's rest as the source's turn from theirs, relative to
  the mapped bone each hangs from (p, from source joint s_p): R_τ(t) = R_p(t) · W_p⁻¹ ·
  R_sp(t)ᵀ R_s(t) · R⁰_sᵀ · A_p · R⁰_τ, W_p = R⁰_spᵀ A_p R⁰_p the constant that put p on
  its source. Where the source's wrist (head) is as at its rest relative to its forearm
  (neck), the character's hand (head) is as at its own: a rest that holds the hand bent
  or the head tilted keeps it so, instead of pointing along the source's bone.

* the feet and toes (``flat_feet``, the default) take the source's world turn from its rest
  with its stance taken out: C takes the up axis onto g, the median of the world's up in
  the source foot's rest frame over the frames it lies flat, and τ turns by ΔR_s(t) · C.
  Where the source stands as it usually stands, the character's foot is its rest turned
  about the up axis (rigs are built standing on flat feet; a capture's rest is rarely its
  stance: CMU's feet stand 20° and more from theirs); elsewhere it turns as the source's.

* the feet are planted (``plant``): through each stretch the source foot lies flat, a
  two-bone IK on the character's leg holds its ankle at its median place there (at its rest
  height, the foot and toes levelled to their rest turned about the up axis, with
  ``flat_feet``), eased in and out over ``PLANT_BLEND_SECONDS``, the hips lowered
  (smoothly) where a leg cannot reach; and at every frame the same IK lifts a foot whose
  sole would go more than ``FLOOR_SLACK_M`` below the floor (:func:`~mocap2usd.motion.
  plant.above_ground`).

Limits: the plant holds a foot only while the source's lies flat; hands are not constrained
to what they held; joints the map leaves out keep their rest transforms.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from pxr import Sdf, Usd, UsdGeom, UsdSkel, Vt

from .._version import __version__
from ..usd.author import write_stage_metadata
from .. import progress
from ..errors import ConversionError, ParseError, UsageError
from ..files import atomic_output, sha256, trim_heap
from ..shipped import input_record, recorded_input, shipped_characters, shipped_maps
from ..read.jointmaps import MapEntry, check_joints, read_joint_map
from ..motion.naming import CONVENTIONS, LIMBS, auto_map, convention_of, parts_of
from ..motion.contacts import _is_below, contact_intervals, detect_contacts, flat_frames
from ..motion.plant import (FLOOR_SLACK_M, LIFT_EASE_SECONDS, PLANT_BLEND_SECONDS,
                            PLANT_MERGE_M, PLANT_REACH, TOUCH_FLOAT_M, above_ground,
                            clearance, float_cap, hip_drop, knee_reach, knee_way, level_foot,
                            lift_margin, plant_goals, subtree, two_bone_ik)
from ..motion.rotations import least_rotation
from ..motion.joints import with_ancestors
from ..motion.kinematics import affine_inverse, compose_transforms
from ..usd.layering import (add_joint_names, check_layer_target, create_layer,
                             derived_provenance, layer_record, relative_asset, source_record,
                             text_layer_warning, write_samples)
from ..motion.placement import turn_to_up_axis
from ..motion.rotations import matrix_to_quat, quat_to_matrix, sign_continuous_block
from ..usd.stage import open_stage
from ..usd.take import check_fresh, default_prim_name, prim_world as _prim_world, read_take
from ..usd.validate import validated_output

__all__ = ["retarget", "refresh", "RetargetResult", "Character", "read_character",
           "shipped_maps", "resolve_map", "least_rotation", "leg_length"]


@dataclass
class RetargetResult:
    output: str
    take: str
    character: str
    skeleton: str
    animation: str
    map: str
    mapped: int
    joints: int
    start: float
    end: float
    frames: int
    leg_ratio: float
    warnings: list = field(default_factory=list)
    seconds: float = 0.0
    #: the map used (source joint -> character joint); for ``map="auto"`` the two
    #: skeletons' conventions it was found in
    map_joints: dict = field(default_factory=dict)
    map_conventions: list | None = None
    #: {"contacts": {character ankle: contacts planted}, "blend_seconds", "reach",
    #: "hip_drop_max" (stage units)}, {} when the feet were not planted
    plant: dict = field(default_factory=dict)
    #: {character ankle: {"frames_raised", "most_raised" (stage units)}}: how often and how
    #: far the floor lifted each foot; {} with ``plant=False``
    floor: dict = field(default_factory=dict)
    #: the character's joints that turned from its rest (hands and head, ``rest_hands``)
    rest_hands: list = field(default_factory=list)
    #: the shipped character's name when ``to`` named one, and whether this run wrote its
    #: copy beside the output
    shipped_character: str | None = None
    wrote_character: bool = False

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Character:
    """The character's Skeleton: ``paths``/``names`` (J,) (a name is the last element of
    its path, as Blender and most DCCs name bones), ``parents`` (J,), ``rest`` (J, 4, 4)
    joint-local rest transforms, column-vector, stage units; ``to_world`` (4, 4) the
    Skeleton prim's transform to the world; ``up`` axis index; ``meters_per_unit``."""

    root: Usd.Prim
    skeleton: Usd.Prim
    paths: list
    names: list
    parents: np.ndarray
    rest: np.ndarray
    to_world: np.ndarray
    up: int
    meters_per_unit: float


#: ``map="auto"``: the map is found from the two skeletons' joint names and topology.
AUTO = "auto"


def resolve_map(map_arg):
    """A map file: an existing path, or the name of a shipped map; :data:`AUTO` as it is."""
    if str(map_arg) == AUTO and not Path(map_arg).exists():
        return AUTO
    p = Path(map_arg)
    if p.is_file():
        return p
    if p.is_dir():
        raise UsageError(f"<<map>> {map_arg}: is a directory; give the map's JSON file")
    if p.exists():
        raise UsageError(f"<<map>> {map_arg}: is not a regular file; give the map's JSON file")
    maps = shipped_maps()
    if str(map_arg) in maps:
        return maps[str(map_arg)]
    raise UsageError(f"<<map>> {map_arg}: no such file, nor a shipped map (shipped: "
                     f"{', '.join(sorted(maps))})")


def resolve_character(to, out: Path) -> tuple:
    """The character asset for ``to``: an existing file, or the name of a shipped character
    (see :func:`~mocap2usd.shipped.shipped_characters`), which is written beside ``out`` as
    ``NAME.usdc`` so that the layer can sublayer it by a relative path (a file already there
    with the same bytes is used as it is). Returns (path, shipped name or None, whether this
    call wrote the file)."""
    p = Path(to)
    if p.exists() or str(to) not in shipped_characters():
        if not p.exists():
            raise UsageError(f"<<to>> {to}: no such file, nor a shipped character (shipped: "
                             f"{', '.join(sorted(shipped_characters()))})")
        return p, None, False
    name = str(to)
    shipped = shipped_characters()[name]
    here = Path(out).parent / shipped.name
    if here.exists():
        if not here.is_file() or sha256(here) != sha256(shipped):
            raise UsageError(f"<<to>> {name}: {here} is there and is not mocap2usd's shipped "
                             f"{name} character; give that file itself as the character, "
                             f"or move it away")
        return here, name, False
    with atomic_output(here, force=False) as tmp:
        Path(tmp).write_bytes(shipped.read_bytes())
    return here, name, True


def _no_auto_map(src_names, dst_names, take, character) -> str:
    parts = []
    for what, names, where in (("take's", src_names, take), ("character's", dst_names,
                                                            character)):
        conv, score = convention_of(names)
        parts.append(f"the {what} joints ({where}) are {conv} names" if conv else
                     f"the {what} joints ({where}: {', '.join(list(names)[:4])}, ...) match "
                     f"no convention mocap2usd knows ({score} parts)")
    return (f"<<map>> auto cannot pair the skeletons: {'; '.join(parts)}. Conventions: "
            f"{', '.join(CONVENTIONS)}; write a map (JSON {{\"joints\": {{\"source\": "
            f"\"character\"}}}})")


def _with_convention_hint(error: ParseError, entries, src_names, dst_names) -> ParseError:
    """``error`` (a map joint not in a skeleton) with, where the map's names are of another
    convention than the skeleton's, which each is and what to do."""
    hints = []
    for side, names, what in (("key", src_names, "take"), ("value", dst_names, "character")):
        mine, _ = convention_of([getattr(e, side) for e in entries])
        theirs, _ = convention_of(names)
        if mine and theirs and mine != theirs:
            hints.append(f"the map's {what} joints are {mine} names, the {what}'s are "
                         f"{theirs} names")
    if not hints:
        return error
    shipped = ", ".join(sorted(shipped_maps()))
    return ParseError(error.path, error.line,
                      f"{error.message}; {'; '.join(hints)}: use a map for them (shipped: "
                      f"{shipped}) or <<map=auto>>", token=error.token)


def _unmapped_limbs(entries, src_names, dst_names, map_path) -> list:
    """Warnings for each limb both skeletons have (by their conventions) that the map
    leaves partly or wholly unmapped: those joints keep their rest pose."""
    src_conv, _ = convention_of(src_names)
    dst_conv, _ = convention_of(dst_names)
    if src_conv is None or dst_conv is None:
        return []
    src_parts, dst_parts = parts_of(src_names, src_conv), parts_of(dst_names, dst_conv)
    mapped = {e.value for e in entries}
    out = []
    for limb, parts in LIMBS:
        if not all(p in src_parts and p in dst_parts for p in parts):
            continue
        left = [dst_names[dst_parts[p]] for p in parts if dst_names[dst_parts[p]] not in mapped]
        if left:
            out.append(f"{map_path}: warning: the map leaves the {limb} "
                       f"({', '.join(left)}) unmapped: "
                       f"{'they keep' if len(left) > 1 else 'it keeps'} its rest pose")
    return out


#: The parts that turn from the character's rest relative to the bone they hang from.
REST_RELATIVE_PARTS = ("head", "l_hand", "r_hand")


def _hands_and_head(src_names, dst_names, pairs) -> list:
    """The character's mapped hands and head: its joints of :data:`REST_RELATIVE_PARTS`
    by its own naming convention, and the character joints mapped from the source's by
    the source's (a skeleton of no known convention names none)."""
    found = set()
    to_char = {s: t for t, s in pairs.items()}
    for names, index in ((dst_names, None), (src_names, to_char)):
        conv, _ = convention_of(names)
        if conv is None:
            continue
        for part, i in parts_of(names, conv).items():
            j = i if index is None else index.get(i)
            if part in REST_RELATIVE_PARTS and j is not None and j in pairs:
                found.add(j)
    return sorted(found)


def _write_map(path: Path, joints: dict, found, map_path, force: bool) -> None:
    """Write the map used as a map file (``--write-map``), atomically."""
    import json
    data = found.to_json() if found is not None else {
        "description": f"the map mocap2usd used, from {map_path}", "joints": joints}
    with atomic_output(path, force=force) as tmp:
        Path(tmp).write_text(json.dumps(data, indent=2, ensure_ascii=False) + "\n",
                             encoding="utf-8")


def read_character(stage: Usd.Stage, skeleton: str | None = None) -> Character:
    """The character's Skeleton (``skeleton``: its prim path; default the only one under
    the default prim, else on the stage)."""
    if skeleton is not None:
        prim = stage.GetPrimAtPath(skeleton) if Sdf.Path.IsValidPathString(skeleton) else None
        if not prim or not prim.IsA(UsdSkel.Skeleton):
            raise UsageError(f"<<skeleton>> {skeleton}: no Skeleton prim there in "
                             f"{stage.GetRootLayer().identifier}")
    else:
        found = [p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)]
        if not found:
            raise ConversionError(f"{stage.GetRootLayer().identifier}: no Skeleton on the "
                                  f"stage; is this a character asset?")
        if len(found) > 1:
            raise UsageError(f"{stage.GetRootLayer().identifier} holds {len(found)} "
                             f"Skeletons ({', '.join(str(p.GetPath()) for p in found[:4])}); "
                             f"say which with <<skeleton>>")
        prim = found[0]
    root = prim.GetParent()
    while root and not root.IsA(UsdSkel.Root):
        root = root.GetParent()
    if not root:
        raise ConversionError(f"{prim.GetPath()}: the Skeleton is not under a SkelRoot, so "
                              f"no consumer would play an animation bound to it")
    skel = UsdSkel.Skeleton(prim)
    paths = [str(j) for j in skel.GetJointsAttr().Get() or []]
    topo = UsdSkel.Topology(Vt.TokenArray(paths))
    ok, why = topo.Validate()
    if not paths or not ok:
        raise ConversionError(f"{prim.GetPath()}: its joints are not a valid hierarchy: "
                              f"{why or 'none'}")
    rest = skel.GetRestTransformsAttr().Get()
    if rest is None or len(rest) != len(paths):
        raise ConversionError(f"{prim.GetPath()}: restTransforms do not hold one transform "
                              f"per joint")
    return Character(root=root, skeleton=prim, paths=paths,
                     names=[p.rsplit("/", 1)[-1] for p in paths],
                     parents=np.array(topo.GetParentIndices()),
                     rest=np.array(rest).transpose(0, 2, 1), to_world=_prim_world(prim),
                     up="XYZ".index(UsdGeom.GetStageUpAxis(stage)),
                     meters_per_unit=UsdGeom.GetStageMetersPerUnit(stage))


def sole_points(char: Character, joints, most: int = 64) -> list:
    """[(joint, (P, 3) points in the joint's frame)]: of the character's skinned meshes'
    points, those each of ``joints`` moves most (weight 0.5 or more), in its frame at bind
    time (B_j⁻¹ · geomBindTransform · p), thinned to the extreme ones along ``most``
    directions (the lowest point of a rigid set in any turn is among them): what keeps a
    foot's mesh, not only its joints, out of the floor. [] for a character with no mesh."""
    root = UsdSkel.Root(char.root)
    cache = UsdSkel.Cache()
    cache.Populate(root, Usd.PrimDefaultPredicate)
    skel = UsdSkel.Skeleton(char.skeleton)
    bind = skel.GetBindTransformsAttr().Get()
    if bind is None or len(bind) != len(char.paths):
        return []
    bind_inv = np.linalg.inv(np.array(bind).transpose(0, 2, 1))
    index = {p: i for i, p in enumerate(char.paths)}
    wanted = {int(j) for j in joints}
    found = {j: [] for j in wanted}
    for binding in cache.ComputeSkelBindings(root, Usd.PrimDefaultPredicate):
        if binding.GetSkeleton().GetPrim() != char.skeleton:
            continue
        for query in binding.GetSkinningTargets():
            prim = query.GetPrim()
            pts = UsdGeom.PointBased(prim).GetPointsAttr().Get() if \
                prim.IsA(UsdGeom.PointBased) else None
            got = query.ComputeJointInfluences()
            if not pts or not got:
                continue
            indices, weights = (np.asarray(a) for a in got)
            n = max(1, query.GetNumInfluencesPerComponent())
            pts = np.asarray(pts, dtype=np.float64)
            if query.IsRigidlyDeformed():
                indices = np.tile(indices[:n], len(pts))
                weights = np.tile(weights[:n], len(pts))
            if len(indices) != n * len(pts):
                continue
            indices, weights = indices.reshape(-1, n), weights.reshape(-1, n)
            order = query.GetJointOrder()
            to_skel = np.array([index.get(str(p), -1) for p in order]) if order else \
                np.arange(len(char.paths))
            top = np.argmax(weights, axis=1)
            joint = to_skel[np.clip(indices[np.arange(len(pts)), top], 0, len(to_skel) - 1)]
            strong = weights[np.arange(len(pts)), top] >= 0.5
            geom = np.array(query.GetGeomBindTransform()).T
            at_bind = pts @ geom[:3, :3].T + geom[:3, 3]
            for j in wanted:
                mine = at_bind[strong & (joint == j)]
                if len(mine):
                    found[j].append(mine @ bind_inv[j, :3, :3].T + bind_inv[j, :3, 3])
    # directions spread over the sphere: each set's extreme point along each
    k = np.arange(most) + 0.5
    polar, turn = np.arccos(1 - 2 * k / most), np.pi * (1 + 5 ** 0.5) * k
    dirs = np.stack([np.cos(turn) * np.sin(polar), np.sin(turn) * np.sin(polar),
                     np.cos(polar)], axis=1)
    out = []
    for j in sorted(found):
        if found[j]:
            pts = np.concatenate(found[j])
            out.append((j, pts[np.unique(np.argmax(pts @ dirs.T, axis=0))]))
    return out


def _up_turn(src_up: int, dst_up: int) -> np.ndarray:
    """Rotation taking a ``src_up``-up world to a ``dst_up``-up one (Y→Z: +90° about X,
    as convert --up-axis Z turns a take)."""
    y_to = {u: quat_to_matrix(turn_to_up_axis("XYZ"[u])) for u in (src_up, dst_up)}
    return y_to[dst_up] @ y_to[src_up].T


def _all_mapped_below(parents, mapped: set, j: int, nearest: bool = False) -> list:
    """Every mapped joint below ``j`` (``nearest``: only the first down each branch)."""
    kids = _children(parents)
    out, stack = [], list(kids[j])
    while stack:
        c = stack.pop()
        if c in mapped:
            out.append(c)
            if nearest:
                continue
        stack.extend(kids[c])
    return out


def _length(world, run) -> float:
    return float(np.linalg.norm(world[run[1], :3, 3] - world[run[0], :3, 3]))


def leg_length(rest_world: np.ndarray, chain) -> float:
    """The length of a joint chain at rest (hip -> knee -> ankle: thigh plus shin)."""
    p = rest_world[list(chain), :3, 3]
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def _legs(dst_parents, pairs, src_index, dst_index, joint_map) -> list:
    """[[(hip, knee, ankle) as (source, target) index pairs]] for each leg the map names:
    an ankle (``foot`` or ``ankle`` in both names) whose two mapped ancestors are mapped
    to each other's, in both skeletons."""
    inverse = {t: s for t, s in pairs.items()}
    out = []
    for s_name, t_name in joint_map.items():
        if not (_is_ankle(s_name) and _is_ankle(t_name)):
            continue
        chain = [(src_index[s_name], dst_index[t_name])]
        t = dst_index[t_name]
        while len(chain) < 3:
            t = dst_parents[t]
            while t >= 0 and t not in inverse:
                t = dst_parents[t]
            if t < 0:
                break
            chain.append((inverse[t], t))
        if len(chain) == 3:
            out.append(chain[::-1])
    return out


def _is_ankle(name: str) -> bool:
    return "foot" in name.lower() or "ankle" in name.lower()


def _children(parents):
    kids = {j: [] for j in range(len(parents))}
    for j, p in enumerate(parents):
        if p >= 0:
            kids[int(p)].append(j)
    return kids


def _mapped_below(parents, mapped: set, j: int, rest_world: np.ndarray):
    """The nearest mapped joint below ``j`` (the first mapped one down each branch) that
    lies closest to ``j``'s own +Y axis at rest (bones point along +Y in Blender, Maya and
    most DCCs: the hips' next joint is up the spine, not a thigh), or None."""
    found = _all_mapped_below(parents, mapped, j, nearest=True)
    if not found:
        return None
    axis = rest_world[j, :3, 1]

    def cosine(c):
        d = rest_world[c, :3, 3] - rest_world[j, :3, 3]
        n = np.linalg.norm(d) * np.linalg.norm(axis)
        return float(d @ axis / n) if n > 0 else -2.0
    return max(sorted(found), key=cosine)


def retarget(take, out, *, to, map, skeleton: str | None = None, flat_feet: bool = True,
             plant: bool | None = None, rest_hands: bool = True, write_map=None,
             allow_stale: bool = False, force: bool = False) -> RetargetResult:
    """Write ``out``: a layer over the character asset ``to`` (a file, or a shipped
    character's name, see :func:`resolve_character`) whose Skeleton (``skeleton``,
    or the only one) plays the composed motion of ``take`` (a take, retime or edit layer),
    through the joint map ``map`` (a JSON file, a shipped map's name, see
    :func:`shipped_maps`, or "auto": found from the two skeletons' joint names and
    topology, see :mod:`mocap2usd.motion.naming`); ``write_map`` a file to write the map
    used to (JSON, to fix and reuse). See the module docstring for the method. Neither the take nor the
    character asset is written. ``flat_feet`` (the default) gives the feet and toes the
    source's turn from its stance, so they stand as the character's rest feet do where the
    source's stand (the character's rest is taken as standing on flat feet, as rigs are
    built); False transfers their bones' directions like every other joint's. ``plant``
    (None: wherever the source's feet touch the ground, if they ever do) keeps each
    character foot put through each of the source foot's contacts with a two-bone IK on
    its leg, blending in and out over ``PLANT_BLEND_SECONDS`` (flat there with
    ``flat_feet``), and keeps every foot above the floor; False neither. ``rest_hands``
    (the default) turns the hands and head from the character's rest as the source's turn
    from theirs, relative to the bones they hang from; False transfers their directions
    like every other joint's. A take or
    character with a stale layer is refused unless ``allow_stale``."""
    t0 = time.perf_counter()
    take, out = Path(take), Path(out)
    map_path = resolve_map(map)
    character_path, shipped, wrote = resolve_character(to, out)
    try:
        result = _retarget(take, out, character_path, shipped, map_path, skeleton,
                           allow_stale, force, t0, flat_feet, write_map, plant, rest_hands)
        result.shipped_character, result.wrote_character = shipped, wrote
        return result
    except BaseException:
        if wrote:              # nothing of a failed run stays, the copied character neither
            character_path.unlink(missing_ok=True)
        raise


def _retarget(take, out, character_path, shipped, map_path, skeleton, allow_stale, force,
              t0, flat_feet, write_map, plant, rest_hands) -> RetargetResult:
    if shipped is None:
        # a copy of a shipped character (a refresh, or the user's own copy) is recorded so
        digest = sha256(character_path)
        shipped = next((n for n, p in shipped_characters().items() if sha256(p) == digest),
                       None)
    char_stage = open_stage(character_path)
    take_stage = open_stage(take)
    check_layer_target(character_path, out, char_stage, "retarget", force,
                       inputs=[(take, take_stage)])
    stale = check_fresh(take_stage, take, allow_stale=allow_stale) + \
        check_fresh(char_stage, character_path, allow_stale=allow_stale)
    char = read_character(char_stage, skeleton)
    fig = read_take(take_stage, what="retarget", dtype=np.float32)     # as stored: half the memory
    take_root, take_skel, _anim = fig.prims

    found = None
    if map_path == AUTO:
        found = auto_map(fig.names, fig.parents, char.names, char.parents)
        if found is None or not found.joints:
            raise UsageError(_no_auto_map(fig.names, char.names, take, character_path))
        entries = [MapEntry(k, v, None) for k, v in found.joints.items()]
    else:
        entries, _data = read_joint_map(map_path, "joints", "retarget map")
        if not entries:
            raise UsageError(f"{map_path}: the map names no joints")
        try:
            entries = check_joints(map_path, entries, fig.names, "key",
                                   f"the take's skeleton ({take})")
            entries = check_joints(map_path, entries, char.names, "value",
                                   f"the character's skeleton ({char.skeleton.GetPath()} in "
                                   f"{character_path})")
        except ParseError as e:
            raise _with_convention_hint(e, entries, fig.names, char.names) from None
    map_warnings = _unmapped_limbs(entries, fig.names, char.names, map_path)
    seen = {}
    for e in entries:
        if e.value in seen:
            raise ParseError(map_path, e.line, f"joint {e.value!r} of the character is "
                                               f"mapped twice (from {seen[e.value]!r} and "
                                               f"{e.key!r})", token=e.value)
        seen[e.value] = e.key
    src_index = {n: i for i, n in enumerate(fig.names)}
    dst_index = {n: i for i, n in enumerate(char.names)}
    pairs = {dst_index[e.value]: src_index[e.key] for e in entries}      # target -> source
    root_s = fig.root
    if root_s not in pairs.values():
        raise UsageError(f"{map_path}: the map must name the take's root joint "
                         f"{fig.names[root_s]!r} (its path carries the travel)")
    hips = next(t for t, s in pairs.items() if s == root_s)

    # the take in the character's world: turned to its up axis, in its units
    scale = fig.meters_per_unit / char.meters_per_unit
    turn = np.eye(4)
    turn[:3, :3] = _up_turn(fig.up, char.up) * scale
    src_to_world = turn @ fig.to_world          # (with any root motion above it folded in)
    src_rest = src_to_world @ compose_transforms(fig.rest, fig.parents)
    rot_rest = src_rest[..., :3, :3] / scale
    dst_rest = char.to_world @ compose_transforms(char.rest, char.parents)

    # the leg ratio: thigh plus shin, from the hip, knee and ankle joints the map names
    legs = _legs(char.parents, pairs, src_index, dst_index,
                 {e.key: e.value for e in entries})
    if not legs:
        raise UsageError(f"{map_path}: the map names no leg (a hip, knee and ankle joint: "
                         f"the ankle's name has 'foot' or 'ankle' in it, in both skeletons); "
                         f"the root's path is scaled by the legs' lengths")
    src_leg = np.mean([leg_length(src_rest, [s for s, _ in leg]) for leg in legs])
    dst_leg = np.mean([leg_length(dst_rest, [t for _, t in leg]) for leg in legs])
    if not (src_leg > 0 and dst_leg > 0):
        raise ConversionError(f"the leg lengths ({src_leg:g}, {dst_leg:g}) are not positive")
    k = float(dst_leg / src_leg)

    # A_τ: rest direction alignment; the source joints each bone's direction runs between
    mapped = set(pairs)
    align, runs, dst_dir = {}, {}, {}
    src_kids = _children(fig.parents)
    height = float(np.ptp(src_rest[:, char.up, 3])) or 1.0
    for t, s in pairs.items():
        below = _mapped_below(char.parents, mapped, t, dst_rest)
        run = d_t = None
        if below is not None:
            d_t = dst_rest[below, :3, 3] - dst_rest[t, :3, 3]
            run = (s, pairs[below])
            # a source bone of no length (CMU's root: lowerback starts where it is) takes
            # the direction of the next source bone down the mapped chain
            step = below
            while _length(src_rest, run) < 1e-9 * height:
                nxt = _mapped_below(char.parents, mapped, step, dst_rest)
                if nxt is None:
                    break
                run, step = (pairs[step], pairs[nxt]), nxt
        elif src_kids[s]:
            d_t = dst_rest[t, :3, 1]
            run = (s, src_kids[s][0])
        if run is None or _length(src_rest, run) < 1e-9 * height or \
                np.linalg.norm(d_t) < 1e-12:
            align[t] = np.eye(3)
            continue
        runs[t] = run
        align[t] = least_rotation(d_t, src_rest[run[1], :3, 3] - src_rest[run[0], :3, 3])
        dst_dir[t] = d_t

    nf, nj = len(fig.times), len(char.names)
    up = char.up
    src_hips = [s for s, _ in (leg[0] for leg in legs)]
    dst_hips = [t for _, t in (leg[0] for leg in legs)]
    hip_offset = dst_rest[dst_hips, :3, 3].mean(axis=0) - dst_rest[hips, :3, 3]
    feet = sorted({f for _, t in (leg[-1] for leg in legs)
                   for f in [t] + _all_mapped_below(char.parents, mapped, t)})
    src_feet = [pairs[f] for f in feet]

    # the feet: standing flat where the source stands (see the module docstring)
    contacts, flat = _leg_contacts(fig, legs) if (flat_feet or plant is not False) else \
        ({}, {})
    foot_turns, stance = _stance_calibration(fig, legs, pairs, feet, char.parents,
                                             char.names, src_to_world, scale, rot_rest,
                                             up, contacts, flat) if flat_feet else ({}, {})

    # the joints the feet hang from: all the lift's pass needs of the character
    on_legs = set(with_ancestors(char.parents, feet))

    # Each joint of the character hangs from its nearest mapped ancestor (its anchor; nj:
    # the skeleton's own transform) by a constant, the rests between them with its own:
    # an unmapped joint is placed by one product, a mapped one's position is one point
    anchor = np.empty(nj, dtype=np.intp)
    hang = np.empty((nj, 4, 4))
    for j, p in enumerate(char.parents):      # parents come before their children
        anchor[j] = nj if p < 0 else (p if p in pairs else anchor[p])
        hang[j] = char.rest[j] if p < 0 or p in pairs else hang[p] @ char.rest[j]
    mapped_order = sorted(pairs)
    subtrees = {j: np.array(subtree(char.parents, j)) for leg in legs for _, j in leg}
    # and the first pass's: the joints the feet hang from and all below the ankles
    on_soles = on_legs | {int(j) for leg in legs for j in subtrees[leg[-1][1]]}
    anim_joints = np.array(sorted(pairs))
    # the joints placed whole: the animated ones and their parents, what the foot plant
    # turns (each leg's subtree), the lift's, and all above them; the others (fingers,
    # face) only bound the extent, so only where they are is found
    whole_joints = set(with_ancestors(char.parents, [
        *anim_joints, *char.parents[anim_joints], *on_legs,
        *(j for js in subtrees.values() for j in js)]))
    placed_whole = np.array(sorted(whole_joints))
    # the unmapped joints by anchor, their constants side by side: W_A @ [H_1 | H_2 | ...]
    # places them all in one product per anchor (4 x 4D, one gemm over the block's frames)
    hung, bounding = {}, {}
    for j in range(nj):
        if j not in pairs:
            (hung if j in whole_joints else bounding).setdefault(int(anchor[j]), []).append(j)
    hung = {a: (np.array(js), np.concatenate(hang[js], axis=1)) for a, js in hung.items()}
    bounding = {a: hang[js][:, :, 3].T for a, js in bounding.items()}      # (4, D) points
    buffer = []      # the block's transforms, reused: a fresh one per block is page faults
    # each mapped joint's world rotation is the source joint's times a constant: from the
    # source's rest (aligned, or with a foot's stance tilt taken out, so the character's
    # foot lies as its rest does where the source's stands) onto the character's rest
    fixed = {j: rot_rest[s].T @ (foot_turns[j] if j in foot_turns else align[j])
             for j, s in pairs.items()}
    dst_rot = dst_rest[:, :3, :3]
    # joints whose turn itself is needed (a run's swing, the hips' offset); the others
    # take the whole product as one constant
    whole = {j: fixed[j] @ dst_rot[j] for j in pairs
             if j != hips and (j in foot_turns or j not in runs)}
    # the hands and head turn from the character's rest as the source's turn from theirs,
    # relative to the bone each hangs from (its anchor p): R_j = R_p · W_p⁻¹ · ΔR(t) · K,
    # ΔR = R_sp(t)ᵀ R_s(t) the source joint's turn in its parent's, W_p the constant that
    # put p on its source, K = R⁰_sᵀ · A_p · R⁰_j: the source standing as at its rest,
    # the character's hand hangs from its forearm as at its own rest
    rest_relative = {}
    for j in _hands_and_head(fig.names, char.names, pairs) if rest_hands else []:
        p = int(anchor[j])
        if p == nj or j in foot_turns:
            continue
        s_j, s_p = pairs[j], pairs[p]
        rest_relative[j] = (p, s_p, np.linalg.inv(fixed[p] @ dst_rot[p]),
                            rot_rest[s_j].T @ rot_rest[s_p] @ fixed[p] @ dst_rot[j])
        whole.pop(j, None)

    def solve(a, b, lift, only=None, bounds=None):
        """(the source's world transforms (B, J_src, 4, 4), the character's (B, J, 4, 4))
        at frames a..b, the hips lifted by ``lift``; ``only``: the character's joints to
        place (a set closed under parents; the others are left unset); else the joints
        of ``placed_whole``, and with ``bounds`` (a (4, 4) transform) also (lo, hi), each
        (B, 3), the bounds of the other joints' positions under it."""
        src_world = fig.world(slice(a, b), to=src_to_world)              # (B, J, 4, 4)
        rot_world = src_world[..., :3, :3] / scale
        n = len(src_world)
        # the hips follow the source's hip joints (their midpoint) scaled by k: the
        # character's hip joints sit where k times the source's do, whatever lies between
        hip_mid = k * src_world[:, src_hips][..., :3, 3].mean(axis=1)           # (B, 3)
        if not buffer or buffer[0].shape[1] < n:
            # joint-major, so the pages of joints never placed (those that only bound the
            # extent) are never touched; what no block changes is set once: the
            # skeleton's transform (the last joint) and the placed matrices' last row
            buffer[:] = [np.empty((nj + 1, n, 4, 4))]
            buffer[0][nj] = char.to_world
            buffer[0][placed_whole, :, 3] = (0.0, 0.0, 0.0, 1.0)
        placed = buffer[0][:, :n].transpose(1, 0, 2, 3)
        for j in mapped_order:
            if only is not None and j not in only:
                continue
            s = pairs[j]
            at = placed[:, anchor[j]]
            if j in rest_relative:
                p, s_p, unfix, K = rest_relative[j]
                turn = rot_world[:, s_p].transpose(0, 2, 1) @ rot_world[:, s]
                placed[:, j, :3, :3] = placed[:, p, :3, :3] @ unfix @ turn @ K
            elif j in whole:
                placed[:, j, :3, :3] = rot_world[:, s] @ whole[j]
            else:
                turn = rot_world[:, s] @ fixed[j]
                if j in runs and j not in foot_turns:
                    # unmapped source joints inside the run (CMU's lhand between lwrist
                    # and lfingers) bend it: swing the rest of the way onto it
                    r0, r1 = runs[j]
                    now = src_world[:, r1, :3, 3] - src_world[:, r0, :3, 3]
                    turn = least_rotation(turn @ dst_dir[j], now) @ turn
                placed[:, j, :3, :3] = turn @ dst_rot[j]
            if j == hips:
                placed[:, j, :3, 3] = hip_mid - turn @ hip_offset
                placed[:, j, up, 3] += lift
            else:
                placed[:, j, :3, 3] = at[:, :3, :3] @ hang[j, :3, 3] + at[:, :3, 3]
        for at, (js, side_by_side) in hung.items():
            if only is not None:
                keep = np.array([j in only for j in js], dtype=bool)
                if not keep.any():
                    continue
            product = placed[:, at].reshape(4 * n, 4) @ side_by_side        # (4B, 4D)
            product = product.reshape(n, 4, len(js), 4).transpose(0, 2, 1, 3)
            if only is None:
                placed[:, js] = product
            else:
                placed[:, js[keep]] = product[:, keep]
        if bounds is None or only is not None:
            return src_world, placed[:, :nj]
        lo, hi = np.full((n, 3), np.inf), np.full((n, 3), -np.inf)
        for at, points in bounding.items():
            where = (bounds @ placed[:, at])[:, :3] @ points                # (B, 3, D)
            np.minimum(lo, where.min(axis=2), out=lo)
            np.maximum(hi, where.max(axis=2), out=hi)
        return src_world, placed[:, :nj], (lo, hi)

    # each foot's sole: its ankle and the joints below it, and the character's mesh they
    # move (the rest stands on the floor: a mesh reaching below it at rest, as a box round
    # a heel bone does, may reach as low in the take)
    sole_joints = [subtrees[leg[-1][1]] for leg in legs]
    # the level the character's rest stands at: its lowest sole joint (0 for a rig built
    # on the floor; a skeleton whose root sits at the origin stands below it)
    standing = float(min(dst_rest[js, up, 3].min() for js in sole_joints))
    mesh = [(j, p, min(0.0, float((p @ dst_rest[j, up, :3] + dst_rest[j, up, 3]).min())
                       - standing))
            for j, p in sole_points(char, [j for js in sole_joints for j in js])]
    soles = [[m for m in mesh if m[0] in set(js)] for js in sole_joints]
    clear = np.empty((len(legs), nf))            # each foot's height over the floor
    bend = [np.pi] * len(legs)                   # each source leg's least knee bend
    # one constant lift. Where the source's feet lie flat somewhere (else, where they touch
    # the ground): the character's soles on the floor there (their median height over it
    # 0), so the floor the source stands on, at whatever height it was captured, is the
    # character's. Without contacts (--no-plant --no-flat-feet) the character's
    # lowest foot joint (mapped ankle or toe) each frame follows k times the source's,
    # their median difference over the take 0: the take's height 0 is the floor. Two
    # passes a block of frames at a time: a long take's transforms are never all held
    gap = np.empty(nf)
    ankles = np.empty((len(legs), nf, 3))          # each leg's ankle, before any plant
    poles = np.zeros((len(legs), 3))               # the way each knee bends (thigh frame)
    thighs = np.empty((len(legs), nf, 3))          # and its hip joint
    bar = progress.stage("placing the feet", total=nf)
    for a in range(0, nf, BLOCK):
        bar.update(min(nf, a + BLOCK) - a)
        src_world, world = solve(a, min(nf, a + BLOCK), 0.0, only=on_soles)
        gap[a:a + BLOCK] = k * src_world[:, src_feet, up, 3].min(axis=1) - \
            world[:, feet, up, 3].min(axis=1)
        for n, leg in enumerate(legs):
            ankles[n, a:a + BLOCK] = world[:, leg[-1][1], :3, 3]
            thighs[n, a:a + BLOCK] = world[:, leg[0][1], :3, 3]
            clear[n, a:a + BLOCK] = clearance(world, sole_joints[n], soles[n], up)
            poles[n] += knee_way(world, [t for _, t in leg])
            bend[n] = min(bend[n], _least_bend(src_world[:, [j for j, _ in leg]][..., :3, 3]))
    down = flat if any(f.any() for f in flat.values()) else contacts
    stood = np.concatenate([clear[n][down[n]] for n in range(len(legs))]) if down else []
    lift = -float(np.median(stood)) if len(stood) else float(np.median(gap))
    del clear
    ankles[..., up] += lift
    thighs[..., up] += lift
    # planted where the source foot lies flat (heel and toe down): before and after, as it
    # strikes with the heel and rolls off the toes, it turns about them as the source's does
    planted = plant is not False and any(c.any() for c in flat.values())
    # a planted leg is never straighter than the source's leg ever is (its least knee
    # bend over the take), nor than PLANT_REACH of its length
    reaches = [knee_reach(*(np.linalg.norm(dst_rest[b, :3, 3] - dst_rest[a, :3, 3])
                            for a, b in ((leg[0][1], leg[1][1]), (leg[1][1], leg[2][1]))),
                          bend[n]) for n, leg in enumerate(legs)] if planted else None
    plants = [plant_goals(flat[n], ankles[n], fig.fps, PLANT_MERGE_M / char.meters_per_unit)
              for n in range(len(legs))] \
        if planted else []
    if flat_feet:
        # a levelled foot (below) stands as at rest: its ankle at its rest height over the
        # rest's standing level puts its sole on the floor, however high the source's ankle
        # was over its own
        for n, leg in enumerate(legs if planted else ()):
            plants[n][0][:, up] = dst_rest[leg[-1][1], up, 3] - standing
    # where a planted leg could not reach its foot, the hips come down as far as it needs
    # (smoothly), as a person's do at the end of a long step
    drop = hip_drop(plants, ankles, thighs, [[t for _, t in leg] for leg in legs], dst_rest, up,
                    fig.fps, reaches) if planted else \
        np.zeros(nf)
    del ankles, thighs
    # with the plant (not --no-plant) no foot goes through the floor either
    grounded = plant is not False
    raised, highest = [0] * len(legs), [0.0] * len(legs)      # frames each foot rose, most
    slack = FLOOR_SLACK_M / char.meters_per_unit
    ease, margin = lift_margin(fig.fps)
    caps = [float_cap(flat[n], contacts[n], char.meters_per_unit) for n in range(len(legs))] \
        if grounded else []
    # the mapped joints from each ankle down (parents first), levelled through contacts
    level = [[f for f in feet if f in set(js)] for js in sole_joints]
    foot_trees = {f: np.array(subtree(char.parents, f)) for js in level for f in js}
    anim_parents = np.maximum(char.parents[anim_joints], 0)
    anim_roots = np.flatnonzero(char.parents[anim_joints] < 0)
    # float32 as written: the samples' own precision, half the memory
    rotations = np.empty((nf, len(anim_joints), 4), np.float32)
    translations = np.empty((nf, len(anim_joints), 3), np.float32)
    extents = np.empty((nf, 2, 3), np.float32)
    # the SkelRoot's extent per frame: joints' bounds, padded as the asset pads its rest
    pad = _rest_pad(char, dst_rest)
    to_root = np.linalg.inv(_prim_world(char.root))
    to_skel = np.linalg.inv(char.to_world)
    carry = None
    bar = progress.stage("retargeting", total=nf)
    for a in range(0, nf, BLOCK):
        b = min(nf, a + BLOCK)
        bar.update(b - a)
        # with the frames either side the lift's easing looks at (cut off after the IK)
        s0, s1 = (max(0, a - margin), min(nf, b + margin)) if grounded else (a, b)
        _src, world, (lo, hi) = solve(s0, s1, lift - drop[s0:s1], bounds=to_root)
        for n, leg in enumerate(legs if grounded else ()):
            chain = [t for _, t in leg]
            goal, weight = (plants[n][0][s0:s1], plants[n][1][s0:s1]) if planted else \
                (None, None)
            if planted and flat_feet:
                # through each contact the foot and its toes stand flat (their rest, turned
                # only about the up axis), eased in and out with the plant
                for f in level[n]:
                    level_foot(world, f, foot_trees[f], dst_rest[f, :3, :3], weight, up)
            # the character's sole (its ankle and every joint below) never below the floor,
            # the lift eased on and off (a planted foot never floated, a touching one little)
            goal, weight, rise, loose = above_ground(world, chain, sole_joints[n], goal,
                                                     weight, up, points=soles[n],
                                                     slack=slack, ease=ease,
                                                     cap=caps[n][s0:s1])
            raised[n] += int(np.count_nonzero(rise[a - s0:b - s0]))
            highest[n] = max(highest[n], float(rise[a - s0:b - s0].max(initial=0.0)))
            two_bone_ik(world, chain, goal, weight, subtrees, loose,
                        reaches[n] if planted else None, pole=poles[n])
        world, lo, hi = world[a - s0:b - s0], lo[a - s0:b - s0], hi[a - s0:b - s0]
        # each joint under its parent (the skeleton's transform cancels), a root under it
        local = affine_inverse(world[:, anim_parents]) @ world[:, anim_joints]
        local[:, anim_roots] = to_skel @ world[:, anim_joints[anim_roots]]
        rotations[a:b], carry = sign_continuous_block(matrix_to_quat(local[..., :3, :3]),
                                                      carry)
        translations[a:b] = local[..., :3, 3]
        pos_root = world[:, placed_whole][..., :3, 3] @ to_root[:3, :3].T + to_root[:3, 3]
        extents[a:b, 0] = np.minimum(pos_root.min(axis=1), lo) - pad
        extents[a:b, 1] = np.maximum(pos_root.max(axis=1), hi) + pad
    if not (np.isfinite(rotations).all() and np.isfinite(translations).all()):
        raise ConversionError("the retargeted motion is not finite; validate the take")
    # the last block's transforms are not held while USD copies the samples
    buffer.clear()
    del world, local, _src
    trim_heap()

    take_name = take_root.GetName()
    anim_path = char.root.GetPath().AppendChild(f"{take_name}_Retarget")
    record = {**source_record(character_path, out, char_stage),
              "mode": "bake", "skeleton": str(char.skeleton.GetPath()),
              "inputs": {"take": {"path": relative_asset(take, out.parent),
                                  "sha256": sha256(take)},
                         "map": {"auto": True} if found is not None else input_record(
                             map_path, out.parent, sha256(map_path), shipped_maps())},
              "map_name": AUTO if found is not None else map_path.stem, "mapped": len(pairs),
              "leg_ratio": float(k),
              "flat_feet": bool(flat_feet), "feet": stance,
              "rest_hands": Vt.StringArray(sorted(char.names[j] for j in rest_relative)),
              "plant": {"contacts": {char.names[leg[-1][1]]: len(contact_intervals(flat[n]))
                                     for n, leg in enumerate(legs)},
                        "blend_seconds": PLANT_BLEND_SECONDS, "reach": PLANT_REACH,
                        "hip_drop_max": float(drop.max())} if planted else {},
              "floor": {char.names[leg[-1][1]]: {"frames_raised": raised[n],
                                                 "most_raised": highest[n]}
                        for n, leg in enumerate(legs)} if grounded else {},
              "floor_ease": {"seconds": LIFT_EASE_SECONDS, "touch_float_m": TOUCH_FLOAT_M}
              if grounded else {},
              "source_leg": float(src_leg), "character_leg": float(dst_leg),
              "lift": float(lift),
              "start": float(fig.times[0]), "end": float(fig.times[-1]),
              "version": __version__}
    if shipped:
        record["character"] = {"shipped": shipped, "package": "mocap2usd",
                               "version": __version__}
    if found is not None:
        # what was paired, and in which conventions (the skeletons, recorded above, are
        # what it was found from)
        record["inputs"]["map"] = {"auto": True, "source_convention": found.source,
                                   "target_convention": found.target,
                                   "joints": dict(found.joints)}
    provenance = derived_provenance(char_stage, "retarget", record)
    rel = record["source"]
    times = fig.times
    with validated_output(out, what="retargeted character", force=force,
                          allow_stale=allow_stale) as tmp:
        layer = create_layer(tmp, out, rel)
        write_stage_metadata(layer, default_prim=default_prim_name(char_stage, char.root),
                             fps=take_stage.GetTimeCodesPerSecond(),
                             frames_per_second=take_stage.GetFramesPerSecond(),
                             start=float(times[0]), end=float(times[-1]),
                             meters_per_unit=char.meters_per_unit,
                             up_axis="XYZ"[char.up])
        layer.customLayerData = {"mocap2usd": provenance}
        layer.documentation = (f"Retargeted by mocap2usd {__version__}: {take.name} onto "
                               f"{character_path.name} through "
                               f"{'an auto map' if found is not None else map_path.name}")
        T = Sdf.ValueTypeNames
        anim = Sdf.CreatePrimInLayer(layer, anim_path)
        anim.specifier = Sdf.SpecifierDef
        anim.typeName = "SkelAnimation"
        joints = Sdf.AttributeSpec(anim, UsdSkel.Tokens.joints, T.TokenArray,
                                   Sdf.VariabilityUniform)
        joints.default = Vt.TokenArray([char.paths[j] for j in anim_joints])
        scales = Sdf.AttributeSpec(anim, UsdSkel.Tokens.scales, T.Half3Array)
        scales.default = Vt.Vec3hArray.FromNumpy(np.ones((len(anim_joints), 3), np.float16))
        skel_spec = Sdf.CreatePrimInLayer(layer, char.skeleton.GetPath())
        skel_spec.SetInfo("apiSchemas", Sdf.TokenListOp.Create(
            prependedItems=["SkelBindingAPI"]))
        # the names Blender gives the bones: the last element of each path
        add_joint_names(layer, char.skeleton, char.names)
        source_rel = Sdf.RelationshipSpec(skel_spec, UsdSkel.Tokens.skelAnimationSource,
                                          custom=False)
        source_rel.targetPathList.explicitItems = [anim_path]
        write_samples(layer, [
            (anim_path, UsdSkel.Tokens.rotations, T.QuatfArray, Sdf.VariabilityVarying,
             rotations),
            (anim_path, UsdSkel.Tokens.translations, T.Float3Array, Sdf.VariabilityVarying,
             translations),
            (char.root.GetPath(), UsdGeom.Tokens.extent, T.Float3Array,
             Sdf.VariabilityVarying, extents)], times)
        if not layer.Save():
            raise ConversionError(f"{out}: could not save the layer")
        # the layer is read back to be validated: what it was made from need not be held
        del layer, rotations, translations, extents, fig, plants, drop, contacts, flat
        trim_heap()
    stale += text_layer_warning(out, len(times)) + map_warnings
    used = {e.key: e.value for e in entries}
    if write_map is not None:
        _write_map(Path(write_map), used, found, map_path, force)
    return RetargetResult(output=str(out), take=str(take), character=str(character_path),
                          skeleton=str(char.skeleton.GetPath()), animation=str(anim_path),
                          map=str(map_path), mapped=len(pairs), joints=nj,
                          map_joints=used, plant=record["plant"], floor=record["floor"],
                          rest_hands=list(record["rest_hands"]),
                          map_conventions=(
                              [found.source, found.target] if found is not None else None),
                          start=float(times[0]), end=float(times[-1]), frames=len(times),
                          leg_ratio=float(k), warnings=stale,
                          seconds=time.perf_counter() - t0)


#: Frames retargeted at a time: a long take's transforms are never all held at once.
BLOCK = 4096


#: Stance frames averaged for a foot's calibration (spread over the take), at most.
STANCE_SAMPLES = 20_000


def _least_bend(points) -> float:
    """The least knee bend (radians from straight) of a leg's (B, 3, 3) hip, knee and ankle
    places over its frames."""
    thigh, shin = points[:, 1] - points[:, 0], points[:, 2] - points[:, 1]
    cos = np.sum(thigh * shin, axis=1) / np.maximum(
        np.linalg.norm(thigh, axis=1) * np.linalg.norm(shin, axis=1), 1e-300)
    return float(np.arccos(np.clip(cos, -1.0, 1.0)).min()) if len(cos) else np.pi


def _leg_contacts(fig, legs) -> tuple:
    """({leg: (F,) bool} the frames each leg's source foot touches the ground, {leg: (F,)
    bool} the frames it lies flat): the rule of ``edit --contacts`` on the source ankle and
    every joint below it."""
    points = {n: subtree(fig.parents, leg[-1][0]) for n, leg in enumerate(legs)}
    every = sorted({j for js in points.values() for j in js})
    nf = len(fig.times)
    pos = np.empty((nf, len(every), 3))
    for a in range(0, nf, BLOCK):
        pos[a:a + BLOCK] = fig.world_of(slice(a, a + BLOCK), every)[..., :3, 3]
    remap = {j: i for i, j in enumerate(every)}
    local = {n: [remap[j] for j in js] for n, js in points.items()}
    on, _rule = detect_contacts(fig, local, positions=pos)
    return on, flat_frames(fig, local, positions=pos)


def _stance_calibration(fig, legs, pairs, feet, dst_parents, dst_names, src_to_world, scale,
                        rot_rest, up, on, flat) -> tuple:
    """({character foot or toe joint: C (3, 3)}, record): for each leg whose source foot
    touches the ground somewhere in the take (the contact rule of ``edit --contacts`` on its
    ankle and the joints below it), each mapped joint from the ankle down gets the rotation
    C taking the up axis onto g, the mean direction, in the source joint's rest frame, of
    the world's up while the foot is in contact (g = ΔR_sᵀ·up averaged over those frames,
    ΔR_s its world turn from rest). Its world turn on the character is then ΔR_s·C: where
    the source foot stands as it usually stands, the character's foot is its rest turned
    about the up axis only, flat as it is at rest; elsewhere it turns as the source's turns.
    A leg with no contact keeps the direction transfer of the other joints. ``on`` and
    ``flat`` are :func:`_leg_contacts`'; the calibration uses the frames the foot lies flat
    (heel and toe down), or for a foot that never does (a dancer on her toes) its
    contacts."""
    e_up = np.eye(3)[up]
    out, record = {}, {}
    t_of = {t: s for t, s in pairs.items()}
    for n, leg in enumerate(legs):
        frames = np.flatnonzero(flat[n]) if flat[n].any() else np.flatnonzero(on[n])
        ankle_t = leg[-1][1]
        joints = [t for t in feet if t == ankle_t or _is_below(dst_parents, t, ankle_t)]
        if not len(frames):
            for t in joints:                      # never stands: nothing to calibrate on
                record[dst_names[t]] = {"method": "direction", "stance_frames": 0}
            continue
        stood = int(len(frames))
        if len(frames) > STANCE_SAMPLES:
            frames = frames[np.linspace(0, len(frames) - 1, STANCE_SAMPLES).astype(int)]
        src_joints = [t_of[t] for t in joints]
        ups = np.empty((len(joints), len(frames), 3))
        for a in range(0, len(frames), BLOCK):           # one pass for the leg's joints
            world = fig.world_of(frames[a:a + BLOCK], src_joints)[..., :3, :3]
            for i, sj in enumerate(src_joints):
                turn = (src_to_world[:3, :3] @ world[:, i]) / scale @ rot_rest[sj].T   # ΔR_s
                ups[i, a:a + BLOCK] = np.einsum("bji,j->bi", turn, e_up)          # ΔR_sᵀ·up
        for i, t in enumerate(joints):
            # the median direction: a few frames of heel strike or toe-off that pass the
            # flat rule do not tip it
            g = np.median(ups[i], axis=0)
            out[t] = least_rotation(e_up, g)
            record[dst_names[t]] = {"method": "stance", "stance_frames": stood,
                                    "tilt_degrees": float(np.degrees(np.arccos(np.clip(
                                        g @ e_up / max(np.linalg.norm(g), 1e-300), -1, 1))))}
    return out, record


def _rest_pad(char: Character, rest_world: np.ndarray) -> float:
    """How far the asset's rest extent reaches beyond its rest joints, or a tenth of the
    figure's height when it authors none. The extent is in the SkelRoot's own space, so
    the joints are taken there too."""
    ext = UsdGeom.Boundable(char.root).GetExtentAttr().Get()
    if ext is None or len(ext) != 2:
        return 0.1 * float(np.ptp(rest_world[:, char.up, 3]))
    pos = (np.linalg.inv(_prim_world(char.root)) @ rest_world)[:, :3, 3]
    ext = np.array(ext)
    return float(max(0.0, *(pos.min(axis=0) - ext[0]), *(ext[1] - pos.max(axis=0))))


def refresh(layer_path) -> RetargetResult:
    """Remake the retarget layer ``layer_path`` from its record (take, character, map and
    skeleton as they are now), in place and atomically."""
    path = Path(layer_path)
    record = layer_record(path, "retarget")
    base = path.parent
    take = (base / record["inputs"]["take"]["path"]).resolve()
    character = (base / record["source"]).resolve()
    if record["inputs"]["map"].get("auto"):
        joint_map = AUTO
    else:
        joint_map = None
    try:
        joint_map = joint_map or recorded_input(record["inputs"]["map"], base)
    except KeyError:
        raise ConversionError(f"{path}: its map {record['inputs']['map'].get('shipped')} "
                              f"does not ship with this mocap2usd") from None
    if joint_map != AUTO and not joint_map.is_file() and \
            record.get("map_name") in shipped_maps():
        joint_map = shipped_maps()[record["map_name"]]       # mocap2usd moved since
    for what, p in (("take", take), ("character", character), ("map", joint_map)):
        if p != AUTO and not p.is_file():
            raise ConversionError(f"{path}: its {what} {p} cannot be found")
    return retarget(take, path, to=character, map=joint_map, skeleton=record.get("skeleton"),
                    flat_feet=bool(record.get("flat_feet", False)),
                    # a layer made before the hands and head turned rest-relative, or
                    # with --no-rest-hands, records none
                    rest_hands=bool(record.get("rest_hands")),
                    plant=None if record.get("plant") or record.get("floor") else False,
                    force=True)

