"""edit: loops, mirror, foot contacts, in place and root motion, as a new layer over a take.

The source is never modified: like a retime bake, the new layer sublayers it by a relative
path and holds ``over`` time samples at every output frame for every time-varying attribute
under the take. The operations asked for apply in this order:

1. **loop** frames A..B (``auto``: the window found by :func:`find_loop`) into a seamless
   cycle and repeat it ``cycles`` times;
2. **mirror** across the skeleton's sagittal plane, left and right joints swapped;
3. **plant**: each foot held where it lies flat, its sole on the floor, no foot through
   it (:func:`plant_take`); **contacts**: foot contacts found on the world motion (before
   it is made in place);
4. **in place**: the root's travel over the ground plane (and with ``+yaw`` its heading)
   removed; **root motion** writes what was removed on a prim of its own.

Every function below works on a :class:`Figure`: batch-first numpy arrays, joint-local,
column-vector transforms, quaternions (x, y, z, w), stage units, time codes = frames.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt

from .._version import __version__
from ..usd.author import write_stage_metadata
from .. import progress
from ..errors import ConversionError, MarkedText, ParseError, UsageError
from ..read.jointmaps import check_joints, read_joint_map
from ..motion.contacts import (CONTACT_RULE, contact_intervals, detect_contacts,  # noqa: F401
                               foot_points)
from ..motion.kinematics import compose_transforms, homogeneous
from ..options import IN_PLACE_MODES, check_long
from ..usd.layering import (add_joint_names, create_layer, check_layer_target,
                             derived_provenance, layer_record, relative_asset, sample_kind,
                             source_record, text_layer_warning, write_samples)
from ..motion.rotations import (axis_quat, matrix_to_quat, quat_conjugate, quat_multiply,
                        quat_to_matrix, sign_continuous, sign_continuous_block)
from ..motion.sampling import resample, slerp
from ..usd.stage import animated_attributes, open_stage
from ..usd.take import (Figure, animation_columns, check_fresh, default_prim_name, prim_world,
                       read_take, samples_at as _samples_at)
from ..files import sha256
from ..usd.validate import validated_output

__all__ = ["edit", "refresh", "EditResult", "Figure", "mirror_pairs",
           "lateral_axis", "mirror_figure", "loop_distance", "find_loop", "make_loop",
           "foot_points", "detect_contacts", "contact_intervals", "heading",
           "remove_root_motion",
           "IN_PLACE_MODES", "CONTACT_ATTRS", "ROOT_MOTION_SUFFIX", "LOOP_SEARCH"]

#: Per-foot contact attributes on the Skeleton (bool, one sample per frame).
CONTACT_ATTRS = {"left": "mocap2usd:contact:left", "right": "mocap2usd:contact:right"}
#: The root-motion prim is ``/<Take>/<Take>`` + this: an Xform with ``xformOp:translate``
#: and ``xformOp:rotateY`` (``rotateZ`` on a Z-up stage), in the skeleton's space.
ROOT_MOTION_SUFFIX = "_RootMotion"
#: ``--loop auto`` search: cycle lengths (seconds), the velocity time constant (seconds),
#: the coarse search rate (frames per second) and the least motion a window must have
#: (its mean joint angular speed as a fraction of the take's median, and at least
#: ``min_speed`` rad/s).
LOOP_SEARCH = {"min_seconds": 0.5, "max_seconds": 4.0, "tau": 0.1, "coarse_fps": 30.0,
               "min_motion": 0.25, "min_speed": 1e-3}


@dataclass
class EditResult:
    output: str
    source: str
    operations: list
    start: float
    end: float
    frames: int
    loop: dict | None = None
    mirror: dict | None = None
    contacts: dict | None = None
    root_motion: str | None = None
    motion_written: bool = True     # False: the layer holds the contact series only
    #: {"contacts": {ankle: flat contacts held}, "blend_seconds", "reach", "hip_drop_max"}
    plant: dict | None = None
    warnings: list = field(default_factory=list)
    seconds: float = 0.0
    #: the prims above the skeleton that moved over time (root motion on the take root):
    #: their motion is in the root joints now, and the layer holds them still
    held: list = field(default_factory=list)
    #: where the root motion went: "prim" (``root_motion`` names it) or "root" (the take
    #: root's own xformOps)
    root_motion_on: str | None = None

    def to_dict(self) -> dict:
        return asdict(self)


def _local_parts(parents, world: np.ndarray) -> tuple:
    """(rotations (F, J, 4), translations (F, J, 3)) joint-local, of rigid skeleton-space
    transforms (F, J, 4, 4): every joint against its parent at once, the parent's inverse
    its rotation's transpose."""
    parents = np.asarray(parents)
    p = np.where(parents < 0, 0, parents)
    roots = parents < 0
    of_parent = world[:, p]
    r_p_t = np.swapaxes(of_parent[..., :3, :3], -1, -2)
    rot = r_p_t @ world[..., :3, :3]
    trans = (r_p_t @ (world[..., :3, 3] - of_parent[..., :3, 3])[..., None])[..., 0]
    rot[:, roots] = world[:, roots][..., :3, :3]
    trans[:, roots] = world[:, roots][..., :3, 3]
    return matrix_to_quat(rot), trans


# --- mirror ----------------------------------------------------------------------------------

#: Left/right name forms, tried in order: (pattern around the side token {s}, left token,
#: right token). The first form whose counterpart is a joint of the skeleton pairs the two.
_SIDE_FORMS = [
    (r"^{s}(?=[a-z])", "l", "r"), (r"^{s}(?=[A-Z])", "L", "R"),     # CMU/Acclaim: lfemur
    (r"{s}", "Left", "Right"), (r"{s}", "left", "right"),            # Mixamo: LeftUpLeg
    (r"{s}", "LEFT", "RIGHT"),
    (r"\.{s}(?=$|[._\-\d])", "L", "R"), (r"\.{s}(?=$|[._\-\d])", "l", "r"),  # thigh.L
    (r"_{s}(?=$|[._\-\d])", "L", "R"), (r"_{s}(?=$|[._\-\d])", "l", "r"),
    (r"^{s}_", "L", "R"), (r"^{s}_", "l", "r"), (r"^{s}\.", "L", "R"),
    (r"-{s}$", "L", "R"), (r" {s}$", "L", "R"),
]


def _counterparts(name: str):
    """(side, the name with the other side's token) for every form ``name`` matches."""
    for template, left, right in _SIDE_FORMS:
        for side, token, other in (("left", left, right), ("right", right, left)):
            pattern = template.format(s=re.escape(token))
            if re.search(pattern, name):
                yield side, re.sub(pattern, lambda m: m.group(0).replace(token, other), name,
                                   count=1)


def mirror_pairs(names, mirror_map=None) -> tuple:
    """((J,) index of each joint's mirror joint (itself for a central joint), (J,) side
    "left"/"right"/"" of each joint).

    Without a map, joints pair by name (:data:`_SIDE_FORMS`: ``l``/``r`` prefixes,
    ``Left``/``Right``, ``.L``/``.R``, ``_L``/``_R``, ...). ``mirror_map``: a JSON file whose
    ``"pairs"`` object maps left joints to right ones; joints it does not name are central.
    """
    names = list(names)
    index = {n: i for i, n in enumerate(names)}
    partner = np.arange(len(names))
    side = [""] * len(names)
    if mirror_map is not None:
        entries, _data = read_joint_map(mirror_map, "pairs", "mirror map")
        entries = check_joints(mirror_map, entries, names, "key", "the take's skeleton")
        entries = check_joints(mirror_map, entries, names, "value", "the take's skeleton")
        for e in entries:
            a, b = index[e.key], index[e.value]
            if a == b or partner[a] != a or partner[b] != b:
                raise ParseError(mirror_map, e.line, f"joint {e.key!r} pairs with "
                                 f"{e.value!r}, but "
                                 + ("a joint cannot pair with itself" if a == b else
                                    "one of them is already paired"), token=e.key)
            partner[a], partner[b] = b, a
            side[a], side[b] = "left", "right"
        return partner, side
    for i, n in enumerate(names):
        if partner[i] != i:
            continue
        for s, other in _counterparts(n):
            j = index.get(other)
            if j is not None and j != i and partner[j] == j:
                partner[i], partner[j] = j, i
                side[i], side[j] = s, "right" if s == "left" else "left"
                break
    return partner, side


def lateral_axis(fig: Figure, partner: np.ndarray, side) -> int:
    """The skeleton-space axis (0, 1, 2) from right to left at rest: the mean direction
    from each right joint to its left partner, snapped to the nearest axis. ConversionError
    when there are no pairs or the direction is more than 30° from every axis."""
    pos = fig.rest_world()[:, :3, 3]
    lefts = [j for j in range(len(partner)) if side[j] == "left"]
    if not lefts:
        raise ConversionError("no left and right joints pair by name (lfemur/rfemur, "
                              "LeftArm/RightArm, thigh.L/thigh.R); give a mirror map "
                              "(<<mirror_map>>) naming the pairs")
    d = sum(pos[j] - pos[partner[j]] for j in lefts)
    n = float(np.linalg.norm(d))
    axis = int(np.argmax(np.abs(d)))
    if n == 0 or abs(d[axis]) / n < math.cos(math.radians(30)):
        raise ConversionError("the left and right joints do not lie across one axis at rest; "
                              "give the mirror axis (<<mirror_axis>>)")
    return axis


def mirror_figure(fig: Figure, partner: np.ndarray, axis: int, block: int = 8192,
                  overwrite: bool = False) -> Figure:
    """The take reflected across the skeleton-space plane through the origin normal to
    ``axis``, each joint playing its partner's motion: world W'_j = S · W_m(j) · C_j with S
    the reflection and C_j = W⁰_m(j)ᵀ · S · W⁰_j (W⁰: rest), so the rest pose maps onto
    itself, mirroring twice is the identity and each joint's position is the reflection of
    its partner's. ``partner`` must pair parents as it pairs their children (m(p(j)) is
    p(m(j))): then each joint's local part is its partner's between constants,
    R'_j = C_pᵀ · L_m(j) · C_j and t'_j = C_pᵀ · t_m(j) (S · L · C_j and S · t for a root),
    no world transform needed. Computed ``block`` frames at a time; quaternions
    sign-continuous in time across blocks. ``overwrite``: into ``fig``'s own arrays (each
    block is read before it is written; a long take is not held twice)."""
    s = np.eye(3)
    s[axis, axis] = -1.0
    rest = fig.rest_world()[:, :3, :3]
    c = np.swapaxes(rest[partner], -1, -2) @ s @ rest              # (J, 3, 3), improper
    parents = np.asarray(fig.parents)
    left = np.where((parents < 0)[:, None, None], s,
                    np.swapaxes(c[np.maximum(parents, 0)], -1, -2))   # C_pᵀ, or S
    # at the take's own precision (float32 as read: half the memory of a long take)
    rotations = fig.rotations if overwrite else np.empty_like(fig.rotations)
    translations = fig.translations if overwrite else np.empty_like(fig.translations)
    carry = None
    for a in range(0, len(fig.times), block):
        b = min(len(fig.times), a + block)
        rot = left @ quat_to_matrix(fig.rotations[a:b][:, partner]) @ c
        translations[a:b] = (left @ fig.translations[a:b][:, partner][..., None].astype(
            np.float64))[..., 0]
        rotations[a:b], carry = sign_continuous_block(matrix_to_quat(rot), carry)
    return replace(fig, rotations=rotations, translations=translations)


# --- loop ------------------------------------------------------------------------------------

def _rotation_vectors(q: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) (axis × angle, radians) of quaternions (..., 4), the
    short way."""
    q = np.where(q[..., 3:] < 0, -q, q)
    v = q[..., :3]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2 * np.arctan2(s, q[..., 3:])
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(s > 1e-12, v / s * angle, 2 * v)


def _velocities(rot: np.ndarray, fps: float) -> np.ndarray:
    """(F, J, 3) joint angular velocities (rad/s, joint-local), forward differences; the
    last frame repeats the one before."""
    if len(rot) < 2:
        return np.zeros(rot.shape[:-1] + (3,))
    w = _rotation_vectors(quat_multiply(rot[1:], quat_conjugate(rot[:-1]))) * fps
    return np.concatenate([w, w[-1:]], axis=0)


def loop_distance(fig: Figure, a, b) -> np.ndarray:
    """The pose-and-velocity distance between frames ``a`` and ``b`` (index arrays):
    mean over joints of θ² + (τ·|ω_a − ω_b|)², θ the angle between the two local
    rotations, ω the angular velocity (rad/s), τ = ``LOOP_SEARCH["tau"]`` s, plus the
    squared difference of root heights as a fraction of the figure's height."""
    a, b = np.atleast_1d(a), np.atleast_1d(b)
    # the frames asked for alone (and each one's next, for its velocity): a long take's
    # whole (F, J, 3) velocities are not needed for a few distances
    both = np.concatenate([a, b])
    lift = fig.translations[both, fig.root, fig.up] / fig.height
    return _distance(np.asarray(fig.rotations[both], dtype=np.float64),
                     _velocities_at(fig.rotations, fig.fps, both), lift,
                     np.arange(len(a)), len(a) + np.arange(len(b)))


def _velocities_at(rot: np.ndarray, fps: float, frames: np.ndarray) -> np.ndarray:
    """(N, J, 3) :func:`_velocities` of ``rot`` at ``frames`` (indices) only."""
    if len(rot) < 2:
        return np.zeros((len(frames),) + rot.shape[1:-1] + (3,))
    i = np.minimum(frames, len(rot) - 2)             # the last frame repeats the one before
    return _rotation_vectors(quat_multiply(rot[i + 1], quat_conjugate(rot[i]))) * fps


def _distance(rot, vel, lift, a, b):
    dot = np.abs(np.sum(rot[a] * rot[b], axis=-1)).clip(0, 1)
    theta = 2 * np.arccos(dot)
    dv = LOOP_SEARCH["tau"] * np.linalg.norm(vel[a] - vel[b], axis=-1)
    return np.mean(theta ** 2 + dv ** 2, axis=-1) + (lift[a] - lift[b]) ** 2


def find_loop(fig: Figure) -> tuple:
    """(a, b, distance): frame indices of the window whose ends are closest in pose and
    velocity (:func:`loop_distance`), over windows of ``LOOP_SEARCH`` min..max seconds that
    move (mean angular speed at least ``min_motion`` of the take's median, and
    ``min_speed``). Searched at about ``coarse_fps`` frames per second, then refined frame
    by frame among windows that move too."""
    return loop_candidates(fig, 1)[0]


def loop_candidates(fig: Figure, count: int) -> list:
    """[(a, b, distance)] the best window of each of the ``count`` best cycle lengths, best
    first (see :func:`find_loop`, whose window is the first)."""
    nf = len(fig.times)
    step = max(1, int(round(fig.fps / LOOP_SEARCH["coarse_fps"])))
    shortest = max(2, int(math.ceil(LOOP_SEARCH["min_seconds"] * fig.fps)))
    longest = min(nf - 1, int(LOOP_SEARCH["max_seconds"] * fig.fps))
    if longest < shortest:
        raise UsageError(f"the take is {(nf - 1) / fig.fps:.2f} s long; <<loop=auto>> looks "
                         f"for cycles of {LOOP_SEARCH['min_seconds']:g}-"
                         f"{LOOP_SEARCH['max_seconds']:g} s, so give the window (A:B)")
    rot = fig.rotations
    vel = _velocities(rot, fig.fps)
    lift = fig.translations[:, fig.root, fig.up] / fig.height
    speed = np.linalg.norm(vel, axis=-1).mean(axis=-1)           # (F,) mean over joints
    cum = np.concatenate([[0.0], np.cumsum(speed)])
    # a still take's speeds are rounding noise: the absolute floor keeps it from "moving"
    floor = max(LOOP_SEARCH["min_motion"] * float(np.median(speed)),
                LOOP_SEARCH["min_speed"])
    coarse = []
    grid = np.arange(0, nf, step)
    for lag in range(int(math.ceil(shortest / step)), longest // step + 1):
        a = grid[grid + lag * step < nf]        # never empty: lag * step <= longest < nf
        b = a + lag * step
        d = _distance(rot, vel, lift, a, b)
        d[(cum[b] - cum[a]) / (b - a) < floor] = np.inf
        k = int(np.argmin(d))
        coarse.append((float(d[k]), int(a[k]), int(b[k])))
    # stable: of equally good windows, the shortest cycle first
    coarse = sorted((c for c in coarse if np.isfinite(c[0])), key=lambda c: c[0])[:count]
    if not coarse:
        raise UsageError("<<loop=auto>> found no window that moves; give the window (A:B)")
    out = []
    for _, a0, b0 in coarse:
        found = _refined(rot, vel, lift, cum, floor, a0, b0, step, shortest, longest, nf)
        if found not in out:
            out.append(found)
    return sorted(out, key=lambda w: w[2])          # stable too


def _refined(rot, vel, lift, cum, floor, a0, b0, step, shortest, longest, nf) -> tuple:
    """The best window frame by frame within a coarse step of (a0, b0)."""
    da, db = np.meshgrid(np.arange(-step + 1, step), np.arange(-step + 1, step))
    a = np.clip(a0 + da.ravel(), 0, nf - 1)
    b = np.clip(b0 + db.ravel(), 0, nf - 1)
    # the refined window must move too: next to a still stretch the best coarse window's
    # neighbours can lie inside it
    span = np.maximum(b - a, 1)
    ok = (b - a >= shortest) & (b - a <= longest) & ((cum[b] - cum[a]) / span >= floor)
    d = np.where(ok, _distance(rot, vel, lift, a, b), np.inf)
    k = int(np.argmin(d))
    return int(a[k]), int(b[k]), float(d[k])


def _smoothstep(u):
    return u * u * (3 - 2 * u)


def make_loop(fig: Figure, a: int, b: int, blend: int, cycles: int) -> tuple:
    """(Figure of ``cycles`` cycles, (F,) index of the source frame each output frame
    shows, method): frames a..b−1 (indices) made a seamless cycle of b − a frames, repeated:
    frame b, which is not written, would be frame a again (moved by the cycle's travel),
    so a consumer that plays the output cyclically shows each pose once. ``b`` may be one
    past the take's last frame.

    Over the last ``blend`` frames of the cycle each joint's rotation is slerped (the
    short way, smoothstep weights 0 → 1) towards the pose the take had one cycle earlier
    (frames a−blend..a, the *pre-roll*), so the cycle ends on frame a's pose arriving with
    the take's own velocity; the root's translation blends towards the pre-roll's plus the
    cycle's travel D (the root's displacement a → b over the ground plane). Without
    ``blend`` frames of pre-roll, each joint instead turns by the share w of the seam's
    difference (q_a · q_b⁻¹). Cycle k (0-based) plays the cycle moved by k·D.
    """
    period = b - a
    # frames a..b; frame b (the seam, set to frame a's pose below) may lie past the take
    rot = np.concatenate([fig.rotations[a:b], fig.rotations[a:a + 1]]).astype(np.float64)
    trans = np.concatenate([fig.translations[a:b], fig.translations[a:a + 1]]).astype(
        np.float64)
    r = fig.root
    travel = cycle_travel(fig, a, b)
    method = "pre-roll" if a - blend >= 0 else "seam difference"
    if blend:
        k = np.arange(blend + 1)
        w = _smoothstep(k / blend)
        t = period - blend + k                     # cycle-relative frames being blended
        if method == "pre-roll":
            target_rot = fig.rotations[a - blend + k]
            target_trans = fig.translations[a - blend + k].copy()
            target_trans[:, r] += travel
        else:
            # the frame after the cycle (past the take's end: its last frame, held)
            after = min(b, len(fig.times) - 1)
            seam = quat_multiply(fig.rotations[a], quat_conjugate(fig.rotations[after]))
            target_rot = quat_multiply(seam[None], rot[t])
            shift = fig.translations[a] - fig.translations[after]
            shift[r] += travel
            target_trans = trans[t] + shift[None]
        rot[t] = slerp(rot[t], target_rot, w).astype(np.float64)
        trans[t] = trans[t] + w[:, None, None] * (target_trans - trans[t])
    # the end pose is the start pose exactly (slerp's float32 aside)
    rot[period] = fig.rotations[a]
    trans[period] = fig.translations[a]
    trans[period, r] += travel
    u = np.arange(cycles * period)
    c = u // period
    local = u - c * period
    out_rot = sign_continuous(rot[local], axis=0)
    out_trans = trans[local]
    out_trans[:, r] += c[:, None] * travel[None]
    times = fig.times[a] + u.astype(np.float64)
    return (replace(fig, times=times, rotations=out_rot, translations=out_trans),
            a + local, method)


# --- in place --------------------------------------------------------------------------------

def heading(fig: Figure, forward: int, smooth_seconds: float) -> np.ndarray:
    """(F,) the root's heading about the up axis, radians, unwrapped and smoothed with a
    Gaussian of σ = ``smooth_seconds``: the angle, over the ground plane, from the
    ``forward`` axis to where the root's rest-forward direction points now."""
    rot = quat_to_matrix(fig.rotations[:, fig.root])               # root: local = skeleton
    rest = fig.rest[fig.root, :3, :3]
    e1 = np.eye(3)[forward]
    e2 = np.cross(np.eye(3)[fig.up], e1)
    f = rot @ (rest.T @ e1)
    h = np.unwrap(np.arctan2(f @ e2, f @ e1))
    return gaussian_smooth(h, smooth_seconds * fig.fps)


def gaussian_smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    """(F,) ``x`` smoothed with a Gaussian of σ = ``sigma`` frames, its ends held (σ 0:
    ``x`` as it is)."""
    if not sigma > 0 or len(x) < 2:
        return x
    r = int(math.ceil(3 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    padded = np.concatenate([np.full(r, x[0]), x, np.full(r, x[-1])])
    return np.convolve(padded, k / k.sum(), mode="valid")


def remove_root_motion(fig: Figure, yaw: bool, forward: int, smooth_seconds: float) -> tuple:
    """(in-place Figure, (F, 3) root-motion translation, (F,) root-motion yaw in radians).

    Root motion G = T(p_h) · Yaw(h): p_h the root's position over the ground plane, h its
    smoothed heading (0 without ``yaw``). The in-place root is G⁻¹ · root, so its ground
    position is 0 at every frame, every other joint is untouched relative to the root, and
    G composed with the in-place take gives the source back."""
    r = fig.root
    travel = fig.translations[:, r].copy()
    travel[:, fig.up] = 0.0
    h = heading(fig, forward, smooth_seconds) if yaw else np.zeros(len(fig.times))
    axis = "xyz"[fig.up]
    rot = fig.rotations.copy()
    trans = fig.translations.copy()
    rot[:, r] = sign_continuous(quat_multiply(axis_quat(axis, -h), rot[:, r]), axis=0)
    trans[:, r] -= travel               # what is left lies along the up axis: Yaw keeps it
    return replace(fig, rotations=rot, translations=trans), travel, h


# --- the edit --------------------------------------------------------------------------------

def _check_options(in_place_mode, root_motion, yaw_smooth, mirror_flag, mirror_map,
                   mirror_axis, loop, blend, cycles, contacts, feet, plant=False):
    if in_place_mode is not None and in_place_mode not in IN_PLACE_MODES:
        raise UsageError(f"<<in_place>> must be one of {', '.join(IN_PLACE_MODES)}, not "
                         f"{in_place_mode!r}")
    if root_motion not in (False, True, None) + ROOT_MOTION_FORMS:
        raise UsageError(f"<<root_motion>> is {', '.join(ROOT_MOTION_FORMS)} (or True: "
                         f"prim), not {root_motion!r}")
    if root_motion and not in_place_mode:
        raise UsageError("<<root_motion>> writes the motion <<in_place>> removes; ask for "
                         "both")
    if yaw_smooth is not None and in_place_mode != "xz+yaw":
        raise UsageError("<<yaw_smooth>> smooths the heading <<in_place=xz+yaw>> removes")
    if yaw_smooth is not None and not (0 <= yaw_smooth <= 60):
        raise UsageError(f"<<yaw_smooth>> must be 0 to 60 seconds, not {yaw_smooth!r}")
    if (mirror_map is not None or mirror_axis != "auto") and not mirror_flag:
        raise UsageError("<<mirror_map>> and <<mirror_axis>> go with <<mirror>>")
    if mirror_axis not in ("auto", "x", "y", "z"):
        raise UsageError(f"<<mirror_axis>> must be auto, x, y or z, not {mirror_axis!r}")
    if loop is None and (blend is not None or cycles != 1):
        raise UsageError("<<blend>> and <<cycles>> go with <<loop>>")
    if not (isinstance(cycles, int) and 1 <= cycles <= 10000):
        raise UsageError(f"<<cycles>> must be a whole number from 1 to 10000, not {cycles!r}")
    if blend is not None and not (isinstance(blend, int) and blend >= 0):
        raise UsageError(f"<<blend>> must be a whole number of frames, 0 or more, not "
                         f"{blend!r}")
    if feet is not None and not (contacts or plant):
        raise UsageError("<<feet>> goes with <<contacts>> or <<plant>>")
    if feet is not None and len(feet) != 2:
        raise UsageError("<<feet>> names two joints: the left foot and the right foot")
    if not (in_place_mode or mirror_flag or loop is not None or contacts or plant):
        raise UsageError("nothing to do: ask for <<in_place>>, <<mirror>>, <<loop>>, "
                         "<<contacts>> or <<plant>>")


#: σ (seconds) of the Gaussian over which the figure follows a capture's drifting floor.
FLOOR_DRIFT_SECONDS = 1.0


def plant_take(fig: Figure, points: dict, floor="auto", block: int = 8192) -> tuple:
    """(Figure, record): ``fig`` with each foot held where it lies flat (see
    :mod:`mocap2usd.motion.plant`): ``points`` {side: [ankle, joints below]}, the leg the
    ankle's two nearest ancestors that sit apart from it (knee, hip). The root comes down
    where a leg could not reach; only the hip's, knee's and ankle's rotations change.
    ``floor``: the floor's height on the up axis (stage units), or "auto": the median
    height of the feet's lowest joints over the frames they lie flat. The whole figure
    follows the ground the contacts give (their heights, interpolated and smoothed over
    ``FLOOR_DRIFT_SECONDS``) down or up onto it; each contact's sole (its lowest joint,
    median over the contact) is held on it, and at every frame a foot more than
    ``FLOOR_SLACK_M`` below it is lifted by its leg, the lift eased on and off over
    ``LIFT_EASE_SECONDS`` (floating a foot that touches the ground by ``TOUCH_FLOAT_M`` at
    most, a flat one not at all). None: the ankles are held where they are, at no floor."""
    from ..motion.contacts import detect_contacts, flat_frames
    from ..motion.plant import (FLOOR_SLACK_M, LIFT_EASE_SECONDS, PLANT_BLEND_SECONDS,
                                PLANT_MERGE_M, PLANT_REACH, TOUCH_FLOAT_M, above_ground,
                                float_cap, hip_drop, knee_way, lift_margin, plant_goals,
                                subtree, two_bone_ik)
    rest = fig.rest_world()
    parents = fig.parents

    def apart(j):
        """The nearest ancestor of ``j`` at another place in the rest pose."""
        p = parents[j]
        while p >= 0 and np.linalg.norm(rest[p, :3, 3] - rest[j, :3, 3]) < 1e-9 * fig.height:
            p = parents[p]
        return int(p)
    sides = sorted(points)
    legs = []
    for side in sides:
        ankle = points[side][0]
        knee = apart(ankle)
        hip = apart(knee) if knee >= 0 else -1
        if hip < 0:
            raise UsageError(f"<<plant>>: the {side} foot {fig.names[ankle]!r} has no knee and "
                             f"hip above it to bend")
        legs.append((hip, knee, ankle))
    nf = len(fig.times)
    up = fig.up
    soles = [np.asarray(points[side]) for side in sides]
    ankles = np.empty((len(legs), nf, 3))
    hips = np.empty((len(legs), nf, 3))
    lowest = np.empty((len(legs), nf))           # each foot's lowest joint's height
    poles = np.zeros((len(legs), 3))             # the way each knee bends (hip's frame)
    for a in range(0, nf, block):
        w = fig.world(slice(a, a + block))
        for n, (h, _k, an) in enumerate(legs):
            poles[n] += knee_way(w, legs[n])
            ankles[n, a:a + block] = w[:, an, :3, 3]
            hips[n, a:a + block] = w[:, h, :3, 3]
            lowest[n, a:a + block] = w[:, soles[n], up, 3].min(axis=1)
    flat = flat_frames(fig, points)
    level = None
    held = ankles
    drift = np.zeros(nf)
    if floor is not None and any(flat[s].any() for s in sides):
        on = np.concatenate([lowest[n][flat[s]] for n, s in enumerate(sides)])
        level = float(np.median(on)) if floor == "auto" else float(floor)
        # a captured floor drifts and slopes by centimetres over a take (CMU 07_05's
        # contacts lie 13 cm apart): the whole figure follows the contacts' own ground,
        # smoothed over FLOOR_DRIFT_SECONDS, onto the level, so the legs need not make up
        # for it; what is left of each contact's height the leg's IK takes up
        centres, heights = [], []
        for n, s in enumerate(sides):
            for lo, hi in contact_intervals(flat[s]):
                centres.append((lo + hi) / 2)
                heights.append(float(np.median(lowest[n, lo:hi + 1])))
        order = np.argsort(centres)
        ground = np.interp(np.arange(nf), np.asarray(centres)[order],
                           np.asarray(heights)[order])
        drift = gaussian_smooth(ground, FLOOR_DRIFT_SECONDS * fig.fps) - level
        ankles[..., up] -= drift
        hips[..., up] -= drift
        lowest -= drift
        # each contact held with its sole on the floor: its ankle's goal moved up or down
        # by as much as the contact's lowest joint lies off it (their median)
        held = ankles.copy()
        for n, s in enumerate(sides):
            for lo, hi in contact_intervals(flat[s]):
                held[n, lo:hi + 1, up] += level - np.median(lowest[n, lo:hi + 1])
    near = PLANT_MERGE_M / fig.meters_per_unit
    plants = [plant_goals(flat[s], held[n], fig.fps, near) for n, s in enumerate(sides)]
    drop = hip_drop(plants, ankles, hips, legs, rest, fig.up, fig.fps)
    rotations = fig.rotations.copy()
    translations = fig.translations.copy()
    translations[:, fig.root, fig.up] -= (drop + drift).astype(translations.dtype)
    moved = replace(fig, translations=translations)
    subtrees = {j: np.array(subtree(parents, j)) for leg in legs for j in leg}
    slack = FLOOR_SLACK_M / fig.meters_per_unit
    raised, highest = [0] * len(legs), [0.0] * len(legs)
    ease, margin = lift_margin(fig.fps) if level is not None else (0, 0)
    if level is not None:
        # the lift eased on and off, floating a foot that touches the ground a little at
        # most and a planted one not at all
        touching, _ = detect_contacts(fig, points)
        caps = [float_cap(flat[s], touching[s], fig.meters_per_unit) for s in sides]
    for a in range(0, nf, block):
        b = min(nf, a + block)
        # with the frames either side the lift's easing looks at (cut off after the IK)
        lo, hi = max(0, a - margin), min(nf, b + margin)
        w = moved.world(slice(lo, hi))
        for n, leg in enumerate(legs):
            goal, weight = plants[n][0][lo:hi], plants[n][1][lo:hi]
            loose = None
            if level is not None:
                # and at no frame a sole through the floor (lifted as retarget lifts it)
                goal, weight, rise, loose = above_ground(w, list(leg), soles[n], goal,
                                                         weight, up, level, slack=slack,
                                                         ease=ease, cap=caps[n][lo:hi])
                raised[n] += int(np.count_nonzero(rise[a - lo:b - lo]))
                highest[n] = max(highest[n], float(rise[a - lo:b - lo].max(initial=0.0)))
            two_bone_ik(w, list(leg), goal, weight, subtrees, loose, pole=poles[n])
        w = w[a - lo:b - lo]
        for j in {j for leg in legs for j in leg}:
            p = parents[j]
            local = w[:, j, :3, :3] if p < 0 else \
                np.swapaxes(w[:, p, :3, :3], -1, -2) @ w[:, j, :3, :3]
            rotations[a:b, j] = matrix_to_quat(local)
    # only the legs' joints turned: they alone are made sign-continuous again (a long
    # take's every joint in float64 would be twice the take)
    for j in {j for leg in legs for j in leg}:
        rotations[:, j] = sign_continuous(rotations[:, j], axis=0)
    record = {"contacts": {fig.names[legs[n][2]]: len(contact_intervals(flat[s]))
                           for n, s in enumerate(sides) if flat[s].any()},
              "blend_seconds": PLANT_BLEND_SECONDS, "reach": PLANT_REACH,
              "hip_drop_max": float(drop.max())}
    if level is not None:
        record["floor"] = {"request": floor if floor == "auto" else float(floor),
                           "height": level, "drift_max": float(np.abs(drift).max()),
                           "ease_seconds": LIFT_EASE_SECONDS, "touch_float_m": TOUCH_FLOAT_M,
                           "raised": {fig.names[legs[n][2]]: {"frames": raised[n],
                                                              "most": highest[n]}
                                      for n in range(len(legs))}}
    return replace(moved, rotations=rotations.astype(fig.rotations.dtype, copy=False)), record


def cycle_travel(fig: Figure, a: int, b: int) -> np.ndarray:
    """(3,) the root's travel over the ground plane in one cycle a..b−1: from frame a to
    frame b (where b is one past the take's end, its last step carried on)."""
    t = fig.translations[:, fig.root].astype(np.float64)
    end = t[b] if b < len(t) else t[-1] + (t[-1] - t[-2] if len(t) > 1 else 0.0)
    travel = end - t[a]
    travel[fig.up] = 0.0
    return travel


#: ``--loop auto``: cycle lengths tried for a smooth seam, best distance first.
SEAM_CANDIDATES = 12


def default_blend(fig: Figure, a: int, b: int) -> int:
    """The blend a loop a..b−1 gets unless told: 0.2 s, at most half the cycle."""
    return min(int(round(0.2 * fig.fps)), (b - a) // 2)


def seam_ratio(fig: Figure, a: int, b: int, blend: int) -> float:
    """How hard the loop a..b−1 (with ``blend``) turns at its seam: the largest mean joint
    angular acceleration (|Δω| between frames, mean over joints) of the two frame steps
    across the seam, over the 99th percentile of the same inside the cycle (the cycle
    played twice; ≤ 1: no harder than the cycle itself turns)."""
    looped, _, _ = make_loop(fig, a, b, blend, 2)
    vel = _velocities(looped.rotations, fig.fps)                   # (F, J, 3)
    acc = np.linalg.norm(np.diff(vel, axis=0), axis=-1).mean(axis=-1)   # (F-1,)
    p = b - a
    seam = acc[max(p - 2, 0):p + 1].max()
    inside = acc[1:max(p - 3, 2)]
    return float(seam / max(np.percentile(inside, 99), 1e-12))


def _auto_loop(fig: Figure) -> tuple:
    """(a, b, distance, seam ratio, warning or None): the best window by distance among
    those whose seam turns no harder than their cycle (:func:`seam_ratio` ≤ 1); none such,
    the one whose seam is smoothest, with a warning saying so."""
    tried = []
    for a, b, d in loop_candidates(fig, SEAM_CANDIDATES):
        ratio = seam_ratio(fig, a, b, default_blend(fig, a, b))
        if ratio <= 1.0:
            return a, b, d, ratio, None
        tried.append((ratio, a, b, d))
    ratio, a, b, d = min(tried)
    first = fig.times[0]
    warning = (
        f"warning: <<loop=auto>>: no cycle of the {len(tried)} best found turns at its seam "
        f"within its own range; the smoothest, frames {first + a:g}-{first + b - 1:g}, "
        f"accelerates {ratio:.3g}x its cycle's 99th percentile there (give the window with "
        f"<<loop>> A:B, or a longer <<blend>>)")
    return a, b, d, ratio, warning


def _loop_window(fig: Figure, loop, source) -> tuple:
    """(a, b, distance or None): the cycle's first frame index and the index one past its
    last (the frame that would be its first again)."""
    if loop == "auto":
        return find_loop(fig)
    try:
        a_t, b_t = (float(v) for v in loop)
    except (TypeError, ValueError):
        raise UsageError(f"<<loop>> is 'auto' or two frames (A, B), not {loop!r}") from None
    first, last = fig.times[0], fig.times[-1]
    if not (a_t.is_integer() and b_t.is_integer()):
        raise UsageError(f"<<loop>> {a_t:g}:{b_t:g}: give whole frames")
    if not first <= a_t < b_t <= last:
        raise UsageError(f"<<loop>> {a_t:g}:{b_t:g} must be two frames A < B inside the take "
                         f"({first:g}-{last:g}) of {source}")
    a, b = int(a_t - first), int(b_t - first) + 1          # frame B + 1 is frame A again
    if b - a < 3:
        raise UsageError(f"<<loop>> {a_t:g}:{b_t:g} holds no motion to cycle (at least 3 "
                         f"frames)")
    return a, b, float(loop_distance(fig, [a], [min(b, len(fig.times) - 1)])[0])


#: Where ``root_motion`` writes the motion ``in_place`` removes: on a prim of its own under
#: the take root, or on the take root's own xformOps.
ROOT_MOTION_FORMS = ("prim", "root")


def edit(source, out, *, in_place: str | None = None, root_motion: bool | str = False,
         yaw_smooth: float | None = None, mirror: bool = False, mirror_map=None,
         mirror_axis: str = "auto", loop=None, blend: int | None = None, cycles: int = 1,
         contacts: bool = False, feet=None, plant: bool = False, floor="auto",
         allow_stale: bool = False, allow_long: bool = False,
         force: bool = False) -> EditResult:
    """Write ``out``: a layer over ``source`` holding the edited take (see the module
    docstring for the order). ``in_place`` "xz" (travel over the ground plane, whatever
    the up axis) or "xz+yaw" (and the heading, smoothed over ``yaw_smooth`` seconds,
    default 0.5); ``root_motion`` also writes the removed motion: "prim" (or True) on
    ``/<Take>/<Take>_RootMotion``, "root" as the take root's own time-sampled xformOps
    (appended to its own), so every consumer plays the source's motion again with the
    skeleton's animation in place. ``mirror`` with ``mirror_map`` (JSON pairs) and
    ``mirror_axis`` ("auto": the rest skeleton's left-right axis). ``loop`` (A, B) frames
    or "auto", ``blend`` frames (default 0.2 s, at most half the cycle), ``cycles``
    repeats. ``contacts`` writes per-foot booleans (:data:`CONTACT_ATTRS`); ``feet``
    (left, right) names the foot joints. ``plant`` holds each foot where it lies flat, its
    sole on ``floor`` (a height in stage units; "auto": found from the flat frames; None: at
    the height it has there, and no floor kept), see :func:`plant_take`. A source with a
    stale layer is refused unless
    ``allow_stale``; cycles that grow the take past
    :data:`~mocap2usd.options.LONG_FRAMES` frames need ``allow_long``. The source is
    never written."""
    t0 = time.perf_counter()
    _check_options(in_place, root_motion, yaw_smooth, mirror, mirror_map, mirror_axis, loop,
                   blend, cycles, contacts, feet, plant)
    if floor is not None and floor != "auto":
        try:
            floor = float(floor)
        except (TypeError, ValueError):
            raise UsageError(f"<<floor>> is a height, auto or none, not {floor!r}") from None
        if not np.isfinite(floor):
            raise UsageError(f"<<floor>> is a finite height, not {floor!r}")
    source, out = Path(source), Path(out)
    src = open_stage(source)
    check_layer_target(source, out, src, "edit", force)
    stale = check_fresh(src, source, allow_stale=allow_stale)
    # the take at its samples' own precision (float32: half the memory of a long take);
    # every step computes in float64 from it
    fig = read_take(src, what="edit", dtype=np.float32)
    root, skel_prim, anim_prim = fig.prims
    # prims above the skeleton that move (root motion on the take root): read_take folded
    # their motion into the root joints; an edit that writes the motion holds them still
    moving = fig.moving
    if root_motion == "root" and not _same_frame(root, skel_prim):
        raise UsageError(f"{source}: <<root_motion>> root: the Skeleton {skel_prim.GetPath()} "
                         f"sits at a transform of its own under the take root, and the root "
                         f"motion is the skeleton's; write it on its own prim "
                         f"(<<root_motion>> prim)")
    source_fig = fig
    # every joint's positions, and the source's extent beyond them (the figure mesh's
    # radius, kept on the edit), only for an edit that moves the take (contacts alone
    # look at the feet only)
    moves = loop is not None or mirror or plant or bool(in_place)
    pos = fig.positions() if moves else None
    pad = _source_pad(root, fig.times, pos) if moves else 0.0
    # left/right pairs (names do not change): for the mirror, the feet and the heading
    partner, side = mirror_pairs(fig.names, mirror_map)
    steps, record = [], {}
    result = {}
    src_index = np.arange(len(fig.times))          # the source frame each output frame shows

    if loop is not None:
        if len(fig.times) < 3:
            raise UsageError(f"{source}: the take holds {len(fig.times)} frame"
                             f"{'s' if len(fig.times) != 1 else ''}; there is nothing to loop")
        progress.stage("finding the loop" if loop == "auto" else "looping")
        seam_warning = seam = None
        if loop == "auto" and blend is None:
            a, b, dist, seam, seam_warning = _auto_loop(fig)
        else:
            a, b, dist = _loop_window(fig, loop, source)
        n = default_blend(fig, a, b) if blend is None else blend
        if n > b - a:
            raise UsageError(f"<<blend>> {n} is longer than the cycle ({b - a} frames)")
        check_long(cycles * (b - a), len(fig.times), allow_long,
                   f"<<cycles>> {cycles}")
        fig, src_index, method = make_loop(fig, a, b, n, cycles)
        pos = fig.positions()
        travel = cycle_travel(source_fig, a, b)
        info = {"request": "auto" if loop == "auto" else "window",
                "start": float(source_fig.times[a]),
                "end": float(source_fig.times[a] + (b - a - 1)),
                "frames": b - a, "seconds": (b - a) / fig.fps, "distance": dist, "blend": n,
                "cycles": int(cycles), "method": method, "travel": Gf.Vec3d(*travel.tolist()),
                "seam": seam if seam is not None else seam_ratio(source_fig, a, b, n)}
        if seam_warning is not None:
            stale.append(MarkedText(f"{source}: {seam_warning}"))
        steps.append("loop")
        record["loop"] = info
        result["loop"] = {k: (list(v) if k == "travel" else v) for k, v in info.items()}
        if blend is not None:
            record["loop"]["blend_given"] = True

    swapped = False
    if mirror:
        axis = "xyz".index(mirror_axis) if mirror_axis != "auto" else \
            lateral_axis(fig, partner, side)
        for j, p in enumerate(fig.parents):
            q = fig.parents[partner[j]]
            if (p < 0) != (q < 0) or (p >= 0 and partner[p] != q):
                raise ConversionError(f"cannot mirror: {fig.names[j]!r} pairs with "
                                      f"{fig.names[partner[j]]!r}, but their parents "
                                      f"{fig.names[p] if p >= 0 else '(none)'!r} and "
                                      f"{fig.names[q] if q >= 0 else '(none)'!r} are not a "
                                      f"pair")
        progress.stage("mirroring")
        # the take before the mirror is needed no more (the loop's figures are made):
        # mirrored in its own arrays
        source_fig = replace(source_fig, rotations=None, translations=None) \
            if source_fig is fig else source_fig
        fig = mirror_figure(fig, partner, axis, overwrite=True)
        # each joint where its partner was, reflected (mirror_figure's construction), in
        # place a block at a time (a long take's positions are not held twice)
        flip = np.where(np.arange(3) == axis, -1.0, 1.0)
        for a in range(0, len(pos), 8192):
            pos[a:a + 8192] = pos[a:a + 8192][:, partner] * flip
        swapped = True
        info = {"axis": "xyz"[axis], "pairs": int(sum(1 for s in side if s == "left"))}
        if mirror_map is not None:
            info["map"] = relative_asset(mirror_map, out.parent)
            info["map_sha256"] = sha256(mirror_map)
        info["given_axis"] = mirror_axis
        steps.append("mirror")
        record["mirror"] = info
        result["mirror"] = dict(info)

    if plant:
        progress.stage("planting the feet")
        # the positions are made again from the planted take: not held through the plant
        pos = None
        fig, info = plant_take(fig, foot_points(fig, side, feet), floor)
        pos = fig.positions()
        if feet is not None:
            info["feet"], info["feet_given"] = Vt.StringArray(list(feet)), True
        if info["contacts"]:
            steps.append("plant")
            record["plant"] = info
            result["plant"] = {k: (dict(v) if isinstance(v, dict) else
                                   list(v) if k == "feet" else v) for k, v in info.items()}
        elif not (loop is not None or mirror or contacts or in_place):
            raise UsageError(f"{source}: the feet never lie flat (heel and toe down at once): "
                             f"there is nothing to <<plant>>")
        else:
            stale.append(MarkedText(f"{source}: warning: <<plant>>: the feet never lie flat "
                                    f"(heel and toe down at once), so nothing was planted"))

    contact_values = None
    if contacts:
        points = foot_points(fig, side, feet)
        progress.stage("finding contacts")
        contact_values, rule = detect_contacts(fig, points, pos)
        info = {**rule, "feet": Vt.StringArray([fig.names[points[s][0]]
                                                for s in ("left", "right")])}
        if feet is not None:
            info["feet_given"] = True
        steps.append("contacts")
        record["contacts"] = info
        result["contacts"] = {s: [(float(fig.times[i]), float(fig.times[e]))
                                  for i, e in contact_intervals(v)]
                              for s, v in contact_values.items()}

    root_travel = root_yaw = None
    if in_place:
        forward = next(i for i in range(3)
                       if i != fig.up and i != _lateral_or(fig, partner, side))
        fig, root_travel, root_yaw = remove_root_motion(
            fig, in_place == "xz+yaw", forward, 0.5 if yaw_smooth is None else yaw_smooth)
        pos = fig.positions()
        record["in_place"] = {"mode": in_place, "root_motion": bool(root_motion),
                              **({"root_motion_on": "root"} if root_motion == "root"
                                 else {}),
                              "yaw_smooth": 0.5 if yaw_smooth is None else float(yaw_smooth),
                              "forward_axis": "xyz"[forward]}
        steps.append("in_place")

    # an edit that finds contacts alone leaves the motion as it is: the layer holds the
    # contact series only, and the rest comes through from the source
    motion_changed = bool(set(steps) - {"contacts"})
    # extents: the joints' bounds, padded as the source pads its own
    extents = np.stack([pos.min(axis=1) - pad, pos.max(axis=1) + pad], axis=1) \
        if motion_changed else None
    # what writing needs of the source is its times: a long take's positions and source
    # arrays (the edited ones beside them) are not held while USD copies the samples
    del pos
    source_times = source_fig.times
    del source_fig

    times = fig.times
    start, end = float(times[0]), float(times[-1])
    held = sorted(moving) if motion_changed else []
    if held:
        record["held"] = {"prims": Vt.StringArray(held)}
    record.update({**source_record(source, out, src), "mode": "bake", "steps":
                   Vt.StringArray(steps), "start": start, "end": end,
                   "version": __version__})
    provenance = derived_provenance(src, "edit", record)
    rel = record["source"]
    take = root.GetName()
    on_root = root_motion == "root"
    rm_path = root.GetPath() if on_root else \
        root.GetPath().AppendChild(take + ROOT_MOTION_SUFFIX) if root_motion else None
    # a sparse animation (a retarget's) stays sparse unless the edit moved a joint it leaves
    # out; then the layer holds every joint
    anim_joints, cols = animation_columns(fig, fig.rotations, fig.translations, anim_prim)

    with validated_output(out, what="edited take", force=force,
                          allow_stale=allow_stale) as tmp:
        layer = create_layer(tmp, out, rel)
        write_stage_metadata(layer, default_prim=default_prim_name(src, root),
                             fps=src.GetTimeCodesPerSecond(),
                             frames_per_second=src.GetFramesPerSecond(), start=start, end=end,
                             meters_per_unit=UsdGeom.GetStageMetersPerUnit(src),
                             up_axis=UsdGeom.GetStageUpAxis(src))
        layer.customLayerData = {"mocap2usd": provenance}
        layer.documentation = (f"Edited by mocap2usd {__version__} ({', '.join(steps)}) "
                               f"over {rel}")
        T = Sdf.ValueTypeNames
        series, covered = [], set()
        if motion_changed:
            series = [
                (anim_prim.GetPath(), UsdSkel.Tokens.rotations, T.QuatfArray,
                 Sdf.VariabilityVarying, _columns(fig.rotations, cols)),
                (anim_prim.GetPath(), UsdSkel.Tokens.translations, T.Float3Array,
                 Sdf.VariabilityVarying, _columns(fig.translations, cols))]
            covered = {(anim_prim.GetPath(), UsdSkel.Tokens.rotations),
                       (anim_prim.GetPath(), UsdSkel.Tokens.translations)}
            for prim in (root, skel_prim):
                series.append((prim.GetPath(), UsdGeom.Tokens.extent, T.Float3Array,
                               Sdf.VariabilityVarying, extents.astype(np.float32)))
                covered.add((prim.GetPath(), UsdGeom.Tokens.extent))
        if contact_values is not None:
            prim_spec = Sdf.CreatePrimInLayer(layer, skel_prim.GetPath())
            for s, name in CONTACT_ATTRS.items():
                spec = Sdf.AttributeSpec(prim_spec, name, T.Bool, Sdf.VariabilityVarying,
                                         declaresCustom=True)
                spec.documentation = (f"True where the {s} foot touches the ground "
                                      f"(mocap2usd edit --contacts)")
                spec.SetInfo("customData", {"joints": Vt.StringArray(
                    [fig.names[j] for j in points[s]])})
                series.append((skel_prim.GetPath(), name, T.Bool, Sdf.VariabilityVarying,
                               contact_values[s]))
                covered.add((skel_prim.GetPath(), name))
        # everything else that moves under the take shows the source frame each output
        # frame plays (mirrored contacts swap sides)
        src_times = source_times[src_index]
        for attr in animated_attributes(root) if motion_changed else []:
            key = (attr.GetPrim().GetPath(), attr.GetName())
            if key in covered or (str(key[0]) in held and
                                  attr.GetName().startswith("xformOp:")):
                continue
            name = attr.GetName()
            attr_values = attr
            if swapped and name in CONTACT_ATTRS.values():
                other = attr.GetPrim().GetAttribute(
                    next(n for n in CONTACT_ATTRS.values() if n != name))
                if other and other.GetNumTimeSamples():
                    attr_values = other
            series.append((key[0], name, attr.GetTypeName(), attr.GetVariability(),
                           _samples_at(attr_values, src_times,
                                       sample_kind(attr.GetTypeName()))))
        rm_ops = _root_motion_ops(fig.up) if on_root else []
        for path in held:
            _hold_transform(layer, src.GetPrimAtPath(path),
                            rm_ops if path == str(root.GetPath()) else [])
        if on_root:
            if str(root.GetPath()) not in held:
                # after the take root's own transform (a shot's placement stays)
                order = list(UsdGeom.Xformable(root).GetXformOpOrderAttr().Get() or [])
                _set_op_order(layer, root.GetPath(), order + rm_ops)
            _write_root_motion_samples(layer, rm_path, rm_ops, times, root_travel, root_yaw)
        elif rm_path is not None:
            _write_root_motion(layer, rm_path, fig.up, times, root_travel, root_yaw)
        _complete_take(layer, skel_prim, anim_prim, fig.names, anim_joints)
        write_samples(layer, series, times)
        if not layer.Save():
            raise ConversionError(f"{out}: could not save the layer")
        del layer
    stale += text_layer_warning(out, len(times))
    return EditResult(output=str(out), source=str(source), operations=steps, start=start,
                      end=end, frames=len(times), loop=result.get("loop"),
                      mirror=result.get("mirror"), contacts=result.get("contacts"),
                      root_motion=str(rm_path) if rm_path is not None else None,
                      motion_written=motion_changed, plant=result.get("plant"),
                      warnings=stale, seconds=time.perf_counter() - t0, held=held,
                      root_motion_on=("root" if on_root else "prim") if root_motion
                      else None)


def _complete_take(layer, skel_prim, anim_prim, names, anim_joints=None):
    """What a take from elsewhere may leave out and the edit layer adds: ``jointNames``
    (optional in UsdSkel, but consumers show them; the names edit read) and unit
    ``scales`` (without them UsdSkel ignores the whole animation). ``anim_joints``: the
    joints the edited animation now holds, when they are more than the source's."""
    add_joint_names(layer, skel_prim, names)
    if anim_joints is not None:
        spec = Sdf.CreatePrimInLayer(layer, anim_prim.GetPath())
        joints = Sdf.AttributeSpec(spec, UsdSkel.Tokens.joints, Sdf.ValueTypeNames.TokenArray,
                                   Sdf.VariabilityUniform)
        joints.default = Vt.TokenArray(anim_joints)
        scales = Sdf.AttributeSpec(spec, UsdSkel.Tokens.scales, Sdf.ValueTypeNames.Half3Array)
        scales.default = Vt.Vec3hArray.FromNumpy(np.ones((len(anim_joints), 3), np.float16))
        return
    if not UsdSkel.Animation(anim_prim).GetScalesAttr().HasValue():
        spec = Sdf.AttributeSpec(Sdf.CreatePrimInLayer(layer, anim_prim.GetPath()),
                                 UsdSkel.Tokens.scales, Sdf.ValueTypeNames.Half3Array)
        spec.default = Vt.Vec3hArray.FromNumpy(np.ones((len(names), 3), np.float16))


def _lateral_or(fig: Figure, partner, side) -> int:
    """The rest skeleton's left-right axis, or the first horizontal axis when its joints
    do not pair."""
    try:
        return lateral_axis(fig, partner, side)
    except ConversionError:
        return next(i for i in range(3) if i != fig.up)


def _columns(values: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """``values[:, cols]`` as float32, written: the array itself when it already is that
    (every column in order, float32), else one copy."""
    if values.dtype == np.float32 and np.array_equal(cols, np.arange(values.shape[1])):
        return values
    return np.asarray(values[:, cols], dtype=np.float32)


def _source_pad(root, times, pos) -> float:
    """How far the source's extent reaches beyond its joints ``pos`` (F, J, 3) at
    ``times`` (the figure mesh's radius), the most at any frame; 0 without an authored
    extent."""
    attr = UsdGeom.Boundable(root).GetExtentAttr()
    if not attr or not attr.GetNumTimeSamples():
        return 0.0
    ext = _samples_at(attr, times, "linear").astype(np.float64)
    lo = pos.min(axis=1) - ext[:, 0]
    hi = ext[:, 1] - pos.max(axis=1)
    return float(max(0.0, np.max(lo), np.max(hi)))


#: The xformOp an edit holds a moving prim above the skeleton with (its motion folded in).
HELD_OP = "xformOp:transform:mocap2usd_held"


def _hold_transform(layer, prim, then=()) -> None:
    """Author in ``layer`` ``prim``'s local transform at the default time as its only
    xformOp (its own time-sampled ones left out of the order), ``then`` (op names) after it:
    held still where the edit's take, with that motion folded into its root joints (see
    :func:`~mocap2usd.usd.take.fold_moving`), plays from."""
    T = Sdf.ValueTypeNames
    xf = UsdGeom.Xformable(prim)
    local, resets = xf.GetLocalTransformation(Usd.TimeCode.Default()), xf.GetResetXformStack()
    spec = Sdf.CreatePrimInLayer(layer, prim.GetPath())
    op = Sdf.AttributeSpec(spec, HELD_OP, T.Matrix4d, Sdf.VariabilityVarying)
    op.default = Gf.Matrix4d(local)
    _set_op_order(layer, prim.GetPath(), ([UsdGeom.XformOpTypes.resetXformStack]
                                          if resets else []) + [HELD_OP] + list(then))
    spec.SetInfo("documentation", "Held by mocap2usd edit at its transform at the default "
                 "time: its motion over time is folded into the skeleton's root joints")


def _set_op_order(layer, path, ops) -> None:
    spec = Sdf.CreatePrimInLayer(layer, path)
    order = spec.attributes.get(UsdGeom.Tokens.xformOpOrder) or Sdf.AttributeSpec(
        spec, UsdGeom.Tokens.xformOpOrder, Sdf.ValueTypeNames.TokenArray,
        Sdf.VariabilityUniform)
    order.default = Vt.TokenArray(ops)


def _same_frame(root, skel_prim) -> bool:
    """Whether ``skel_prim`` sits at the identity under ``root`` (no transform of its own,
    nor of any prim between, at the default time)."""
    rel = np.linalg.inv(prim_world(root)) @ prim_world(skel_prim)
    return bool(np.abs(rel - np.eye(4)).max() < 1e-9 * max(1.0, np.abs(rel).max()))


#: The take root's own xformOps ``root_motion="root"`` appends (translate, then a turn about
#: the up axis, as the root motion prim's).
ROOT_MOTION_OP = "mocap2usd_root_motion"


def _root_motion_ops(up: int) -> list:
    return [f"xformOp:translate:{ROOT_MOTION_OP}", f"xformOp:rotate{'XYZ'[up]}:{ROOT_MOTION_OP}"]


def _write_root_motion_samples(layer, path, ops, times, travel, yaw) -> None:
    """The root motion's samples on ``path``: ``ops`` (a translate, then a turn about the
    up axis) at ``times``, ``travel`` (F, 3) stage units, ``yaw`` (F,) radians."""
    T = Sdf.ValueTypeNames
    write_samples(layer, [(path, ops[0], T.Double3, Sdf.VariabilityVarying,
                           np.asarray(travel, dtype=np.float64)),
                          (path, ops[1], T.Float, Sdf.VariabilityVarying,
                           np.degrees(np.asarray(yaw, dtype=np.float64)))], times)


def _write_root_motion(layer, path, up: int, times, travel, yaw):
    T = Sdf.ValueTypeNames
    prim = Sdf.CreatePrimInLayer(layer, path)
    prim.specifier = Sdf.SpecifierDef
    prim.typeName = "Xform"
    rotate = f"xformOp:rotate{'XYZ'[up]}"
    order = Sdf.AttributeSpec(prim, UsdGeom.Tokens.xformOpOrder, T.TokenArray,
                              Sdf.VariabilityUniform)
    order.default = Vt.TokenArray(["xformOp:translate", rotate])
    prim.SetInfo("documentation", "Root motion removed by mocap2usd edit --in-place: this "
                 "transform composed with the in-place skeleton gives the source's world "
                 "motion")
    _write_root_motion_samples(layer, path, ["xformOp:translate", rotate], times, travel, yaw)


def _recorded_call(record: dict, layer_dir: Path) -> dict:
    """The ``edit`` arguments an edit record says made it (for ``refresh``)."""
    kwargs = {}
    steps = list(record.get("steps", []))
    if "loop" in steps:
        lp = record["loop"]
        kwargs["loop"] = "auto" if lp.get("request") == "auto" else (lp["start"], lp["end"])
        if lp.get("blend_given"):
            kwargs["blend"] = int(lp["blend"])
        kwargs["cycles"] = int(lp.get("cycles", 1))
    if "mirror" in steps:
        m = record["mirror"]
        kwargs["mirror"] = True
        kwargs["mirror_axis"] = m.get("given_axis", "auto")
        if m.get("map"):
            kwargs["mirror_map"] = (layer_dir / m["map"]).resolve()
    if "plant" in steps:
        kwargs["plant"] = True
        # a plant layer made before the floor, or with none, records no floor
        kwargs["floor"] = record["plant"].get("floor", {}).get("request")
        if record["plant"].get("feet_given"):
            kwargs["feet"] = tuple(record["plant"]["feet"])
    if "contacts" in steps:
        kwargs["contacts"] = True
        if record["contacts"].get("feet_given"):
            kwargs["feet"] = tuple(record["contacts"]["feet"])
    if "in_place" in steps:
        ip = record["in_place"]
        kwargs["in_place"] = ip["mode"]
        kwargs["root_motion"] = "root" if ip.get("root_motion_on") == "root" else \
            bool(ip.get("root_motion"))
        if ip["mode"] == "xz+yaw":
            kwargs["yaw_smooth"] = float(ip.get("yaw_smooth", 0.5))
    return kwargs


def refresh(layer_path) -> EditResult:
    """Remake the edit layer ``layer_path`` from its own record against its source as it
    resolves now (same operations and parameters; ``auto`` loops search again), in place
    and atomically."""
    path = Path(layer_path)
    record = layer_record(path, "edit")
    source = (path.parent / record["source"]).resolve()
    if not source.is_file():
        raise ConversionError(f"{path}: its source {record['source']} cannot be found "
                              f"(resolved to {source})")
    return edit(source, path, force=True, allow_long=True,
                **_recorded_call(record, path.parent))
