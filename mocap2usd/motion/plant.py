"""Foot plant: a foot held in place through a contact by a two-bone IK on its leg.

Shared by ``retarget --plant`` (on the character: with the floor and levelled feet too) and
``edit --plant`` (a capture's own foot skate). Arrays are world or skeleton-space transforms
(B, J, 4, 4), column-vector (rotation block and translation column), positions (F, 3) in the
same space; a leg is (hip, knee, ankle) joint indices.
"""

from __future__ import annotations

import numpy as np

from .contacts import contact_intervals
from .rotations import least_rotation, matrix_to_quat, quat_power, quat_to_matrix

__all__ = ["PLANT_BLEND_SECONDS", "PLANT_MERGE_M", "PLANT_REACH", "FLOOR_SLACK_M",
           "LIFT_EASE_SECONDS", "TOUCH_FLOAT_M", "KNEE_PLANE_SHARE", "knee_reach",
           "plant_spans", "plant_goals", "hip_drop", "two_bone_ik", "above_ground",
           "ease_lift", "knee_way", "lift_margin", "float_cap", "clearance", "level_foot",
           "rotate_about", "subtree"]


#: Seconds a planted foot blends in before its contact and out after it.
PLANT_BLEND_SECONDS = 0.1


def subtree(parents, j) -> list:
    """``j`` and every joint below it."""
    kids = {i: [] for i in range(len(parents))}
    for i, p in enumerate(parents):
        if p >= 0:
            kids[int(p)].append(i)
    out, stack = [], [j]
    while stack:
        c = stack.pop()
        out.append(c)
        stack.extend(kids[c])
    return out


#: Two contacts of a foot closer in time than its blend out and in, and nearer each other
#: than this (metres), are held as one: the foot stays put across the gap instead of
#: easing out and back in within a few frames.
PLANT_MERGE_M = 0.05


def plant_spans(on: np.ndarray, ankle: np.ndarray, fps: float, near: float = 0.0) -> list:
    """[(first, last)] frames the foot is held through: the contacts of ``on``, those apart
    by fewer frames than twice ``PLANT_BLEND_SECONDS`` joined into one where their ankle
    places (``ankle`` (F, 3), median over each) lie within ``near`` (stage units) or either
    is shorter than the blend (a flicker of the contact rule, not a step)."""
    nb = max(1, int(round(PLANT_BLEND_SECONDS * fps)))
    spans = []
    for s, e in contact_intervals(on):
        if spans and s - spans[-1][1] - 1 < 2 * nb:
            a, b = spans[-1]
            if min(e - s, b - a) + 1 < nb or np.linalg.norm(
                    np.median(ankle[s:e + 1], axis=0) -
                    np.median(ankle[a:b + 1], axis=0)) <= near:
                spans[-1] = (a, e)
                continue
        spans.append((s, e))
    return spans


def plant_goals(on: np.ndarray, ankle: np.ndarray, fps: float, near: float = 0.0) -> tuple:
    """((F, 3) goal, (F,) weight) for one leg's ankle: through each contact of ``on`` the
    goal is the ankle's median place over the contact (the foot stays put, at the height it
    has there), weight 1; over ``PLANT_BLEND_SECONDS`` before and after, the weight eases
    from 0 to 1 and back (smoothstep), towards the nearer contact's goal; elsewhere 0.
    Contacts close in time and within ``near`` (stage units) of each other are held as one
    (:func:`plant_spans`)."""
    nf = len(on)
    goal = ankle.copy()
    weight = np.zeros(nf)
    nb = max(1, int(round(PLANT_BLEND_SECONDS * fps)))
    for s, e in plant_spans(on, ankle, fps, near):
        place = np.median(ankle[s:e + 1], axis=0)
        lo, hi = max(0, s - nb), min(nf, e + nb + 1)
        t = np.arange(lo, hi)
        u = np.where(t < s, (t - (s - nb)) / nb, np.where(t > e, (e + nb - t) / nb, 1.0))
        w = u * u * (3 - 2 * u)
        better = w > weight[lo:hi]
        weight[lo:hi] = np.where(better, w, weight[lo:hi])
        goal[lo:hi][better] = place
    return goal, weight


def clearance(world, sole, points, up, floor=0.0) -> np.ndarray:
    """(B,) how far a foot is above the floor in each frame of ``world`` (B, J, 4, 4): the
    lowest of its ``sole`` joints over ``floor`` on the ``up`` axis, and of its mesh
    ``points`` [(joint, (P, 3) points in its frame, their own floor)] over theirs."""
    clear = world[:, sole, up, 3].min(axis=1) - floor
    for j, local, own in points:
        height = world[:, j, up, :3] @ local.T + world[:, j, up, 3:4]         # (B, P)
        clear = np.minimum(clear, height.min(axis=1) - own)
    return clear


#: How far (metres) a sole may dip below the floor before a leg bends to lift it: a
#: capture's own millimetre of noise at a nearly straight knee would bend it visibly.
FLOOR_SLACK_M = 0.001


#: Seconds either side over which the floor's lift of a foot comes on and goes off (see
#: :func:`ease_lift`): a toe sweeping through the floor, or a rolling sole's millimetres of
#: capture noise at a nearly straight knee, would otherwise snap the knee (13° a frame
#: beyond the source's on the CMU dance, 8° on the walk).
LIFT_EASE_SECONDS = 0.03

#: How far (metres) easing the lift may float a foot that touches the ground without lying
#: flat (rolling onto heel or toe); a planted (flat) foot is never floated.
TOUCH_FLOAT_M = 0.005


def ease_lift(rise, frames, cap=None) -> np.ndarray:
    """(B,) the lift ``rise`` (B,) (how far the floor lifts a foot each frame, ≥ 0) eased
    on and off over ``frames`` either side: the largest lift within ``frames`` either side,
    averaged over as many, so it is never less than the lift at any frame and a lift that
    starts or stops within a frame takes ``2 × frames`` to. ``cap`` (B,): how much more
    than its own lift a frame may get (0: none; ``inf``: no limit). Edge frames are held,
    so give ``frames`` × 2 frames of margin either side (:func:`lift_margin`)."""
    m = int(frames)
    if m <= 0 or not rise.any():
        return rise
    window = np.lib.stride_tricks.sliding_window_view(np.pad(rise, m, mode="edge"),
                                                      2 * m + 1)
    most = np.pad(window.max(axis=-1), m, mode="edge")
    eased = np.convolve(most, np.ones(2 * m + 1) / (2 * m + 1), mode="valid")
    return eased if cap is None else np.minimum(eased, rise + cap)


def lift_margin(fps) -> tuple:
    """(frames, margin): :data:`LIFT_EASE_SECONDS` at ``fps`` in frames, and the frames
    of margin either side a block of frames needs for :func:`ease_lift` to give it what
    it gives the whole take."""
    frames = int(round(LIFT_EASE_SECONDS * fps))
    return frames, 2 * frames


def float_cap(flat, touching, meters_per_unit) -> np.ndarray:
    """(F,) the ``cap`` for :func:`ease_lift`: 0 where the foot lies ``flat`` (planted),
    :data:`TOUCH_FLOAT_M` (in stage units) where it is ``touching`` the ground, no limit
    elsewhere (bool arrays, (F,))."""
    return np.where(flat, 0.0, np.where(touching, TOUCH_FLOAT_M / meters_per_unit, np.inf))


def above_ground(world, leg, sole, goal, weight, up, floor=0.0, points=(),
                 slack=0.0, ease=0, cap=None) -> tuple:
    """((B, 3) goal, (B,) weight, (B,) rise, (B,) loose) for :func:`two_bone_ik` on ``leg``
    (hip, knee, ankle) that also keep the foot out of the ground: where the lowest of the
    ``sole`` joints (the ankle and those below it) would be below ``floor`` on the ``up``
    axis (by more than ``slack``, stage units) once the ankle reaches its (plant) target,
    the target rises by as much, weight 1.
    ``points`` [(joint, (P, 3) points in its frame, their floor)]: the foot's mesh, kept
    above its own floor (where it reaches at rest, if lower). The foot keeps its world turn
    through the IK, so its heights above the ankle are known before it runs; the rise is
    continuous (0 wherever the foot is clear), eased on and off over ``ease`` frames with
    ``cap`` (see :func:`ease_lift`), and frames only the ground moves are ``loose`` (the
    leg may stay as straight as it is), so there is no pop.
    ``goal``/``weight`` None: no plant, only the ground."""
    ankle = world[:, leg[2], :3, 3]
    if goal is None:
        goal, weight = ankle, np.zeros(len(ankle))
    target = ankle + weight[:, None] * (goal - ankle)
    clear = clearance(world, sole, points, up, floor)
    rise = ease_lift(np.maximum(0.0, -(clear + target[:, up] - ankle[:, up]) - slack), ease,
                     cap)
    under = rise > 0
    loose = under & (weight <= 0)
    if not under.any():
        return goal, weight, rise, loose
    raised = target.copy()
    raised[:, up] += rise
    return np.where(under[:, None], raised, goal), np.where(under, 1.0, weight), rise, loose


#: A planted leg is never straighter than this share of its full length.
PLANT_REACH = 0.9995


def knee_reach(l1, l2, least_bend) -> float:
    """The farthest a leg of thigh ``l1`` and shin ``l2`` reaches with its knee bent by
    ``least_bend`` (radians from straight), and never past ``PLANT_REACH`` of its length:
    an IK held to it bends the knee at least as much as the source's ever is."""
    at_bend = np.sqrt(l1 * l1 + l2 * l2 + 2 * l1 * l2 * np.cos(least_bend))
    return float(min(PLANT_REACH * (l1 + l2), at_bend))


def hip_drop(plants, ankles, hips, legs, rest_world, up, fps, reaches=None) -> np.ndarray:
    """(F,) how far (stage units, along the up axis ``up``) the hips must come down each frame so
    every planted leg reaches its goal at no more than ``PLANT_REACH`` of its length: the
    least drop per leg and frame, the largest over the legs, then spread over the plant's
    blend time either side and smoothed the same, so it eases in and out. ``plants`` is
    [(goal, weight)] per leg (:func:`plant_goals`), ``ankles`` and ``hips`` (L, F, 3) the
    legs' joints before any plant, ``legs`` [(hip, knee, ankle)] joint indices,
    ``rest_world`` (J, 4, 4) the rest pose (the legs' lengths); ``reaches`` each leg's
    farthest reach (default ``PLANT_REACH`` of its length, see :func:`knee_reach`)."""
    nf = ankles.shape[1]
    need = np.zeros(nf)
    e = np.eye(3)[up]
    for n, (hip, knee, ankle) in enumerate(legs):
        goal, weight = plants[n]
        length = float(np.linalg.norm(rest_world[knee, :3, 3] - rest_world[hip, :3, 3]) +
                       np.linalg.norm(rest_world[ankle, :3, 3] - rest_world[knee, :3, 3]))
        reach = PLANT_REACH * length if reaches is None else reaches[n]
        target = ankles[n] + weight[:, None] * (goal - ankles[n])
        d = target - hips[n]
        de = d @ e
        far = np.linalg.norm(d, axis=-1) > reach
        disc = de ** 2 - (np.sum(d * d, axis=-1) - reach ** 2)
        drop = np.where(disc >= 0, -de - np.sqrt(np.maximum(disc, 0)), -de)
        need = np.maximum(need, np.where(far & (weight > 0), np.maximum(drop, 0), 0.0))
    nb = max(1, int(round(PLANT_BLEND_SECONDS * fps)))
    padded = np.pad(need, nb, mode="edge")
    held = np.lib.stride_tricks.sliding_window_view(padded, 2 * nb + 1).max(axis=-1)
    kernel = np.ones(2 * nb + 1) / (2 * nb + 1)
    return np.convolve(np.pad(held, nb, mode="edge"), kernel, mode="valid")


def level_foot(world, ankle, joints, rest, weight, up) -> None:
    """Turn the foot at ``ankle`` (with ``joints``, the ankle and all below it) in
    ``world`` (B, J, 4, 4), in place, by ``weight`` (B,) of the way onto its ``rest`` world
    turn (3, 3) turned about the ``up`` axis only, as the foot now heads: a foot that
    stands flat at rest stands flat. The heading is the turn's twist about the up axis
    (its swing-twist split); the way is a slerp, so a smoothstep weight eases it in and
    out. Frames of weight 0 are left as they are."""
    idx = np.flatnonzero(weight > 0)
    if not len(idx):
        return
    turn = world[idx, ankle, :3, :3] @ rest.T                  # the world turn from rest
    q = matrix_to_quat(turn)                                   # (x, y, z, w)
    twist = np.zeros_like(q)
    twist[:, up], twist[:, 3] = q[:, up], q[:, 3]
    norm = np.linalg.norm(twist, axis=1, keepdims=True)
    twist = np.where(norm > 1e-12, twist / np.maximum(norm, 1e-300), [0.0, 0.0, 0.0, 1.0])
    # the way from the turn to its twist (twist · turn⁻¹), by the weight
    part = quat_power(matrix_to_quat(quat_to_matrix(twist) @ np.swapaxes(turn, -1, -2)),
                      weight[idx])
    # only the foot's own joints, at those frames: a block's whole skeleton is 40× more
    cols = np.asarray(joints)
    sub = world[np.ix_(idx, cols)]
    rotate_about(sub, slice(None), quat_to_matrix(part), world[idx, ankle, :3, 3])
    world[np.ix_(idx, cols)] = sub


def rotate_about(world, joints, rot, centre) -> None:
    """Turn the joints ``joints`` of ``world`` (B, J, 4, 4) rigidly by ``rot`` (B, 3, 3)
    about ``centre`` (B, 3), in place."""
    w = world[:, joints]
    w[..., :3, :3] = rot[:, None] @ w[..., :3, :3]
    w[..., :3, 3] = centre[:, None] + np.einsum("bij,bkj->bki", rot,
                                               w[..., :3, 3] - centre[:, None])
    world[:, joints] = w


#: Below this share of the thigh's length, a knee's offset from the hip-to-goal line gives
#: way to the leg's own way of bending (:func:`knee_way`) as the plane the knee bends in.
KNEE_PLANE_SHARE = 0.02


def _unit(x):
    """(B, 3) ``x`` (B, 3) made unit length (zero left zero)."""
    return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-300)


def _across(x, u):
    """(B, 3) the part of ``x`` (B, 3) square to the unit vectors ``u`` (B, 3)."""
    return x - np.sum(x * u, axis=-1, keepdims=True) * u


def knee_way(world, leg) -> np.ndarray:
    """(3,) the way the knee of ``leg`` (hip, knee, ankle) bends, in the hip joint's frame,
    summed over the frames of ``world`` (B, J, 4, 4): each frame's knee offset from the
    hip-to-ankle line, turned into the hip joint's frame (for a hinged knee one direction,
    longer the more it bends). Sum a take's blocks and give it to :func:`two_bone_ik`."""
    h, k, a = (world[:, j, :3, 3] for j in leg)
    return np.einsum("bji,bj->i", world[:, leg[0], :3, :3], _across(k - h, _unit(a - h)))


def two_bone_ik(world, leg, goal, weight, subtrees, loose=None, reach=None,
                pole=None) -> None:
    """Move the ankle of ``leg`` (hip, knee, ankle joint indices) towards ``goal`` (B, 3)
    by ``weight`` (B,), in place in ``world`` (B, J, 4, 4): the thigh swings about the hip
    and the shin about the knee (rigidly, with everything below them), the knee staying in
    the plane of the hip, the goal and its own place before (where the knee is nearly
    straight, in the plane the leg bends in, ``pole`` (3,), the hip joint's frame, see
    :func:`knee_way` and :data:`KNEE_PLANE_SHARE`), and never straighter than just short
    of full length (``reach``: no farther than that length, see :func:`knee_reach`; at a
    weight under 1, no farther than its own length plus the weight's share of the way
    there; in frames ``loose`` (B,) bool, no straighter than it was:
    a goal at the ankle's own place then moves nothing, so the IK can start anywhere
    without a pop); the foot keeps its world orientation. Frames of weight 0 are left as
    they are."""
    idx = np.flatnonzero(weight > 0)
    if not len(idx):
        return
    # only the hip's subtree moves: work on it alone, its joints renumbered
    moving = np.asarray(subtrees[leg[0]])
    at = {int(j): i for i, j in enumerate(moving)}
    below = {at[int(j)]: [at[int(k)] for k in subtrees[j]] for j in leg}
    leg = hip, knee, ankle = [at[int(j)] for j in leg]
    w = world[np.ix_(idx, moving)]
    h, k0, a0 = (w[:, j, :3, 3] for j in leg)
    l1 = np.linalg.norm(k0 - h, axis=-1)
    l2 = np.linalg.norm(a0 - k0, axis=-1)
    target = a0 + weight[idx, None] * (goal[idx] - a0)
    d_vec = target - h
    longest = (l1 + l2) * PLANT_REACH if reach is None else np.minimum(
        (l1 + l2) * PLANT_REACH, reach)
    own = np.minimum(np.linalg.norm(a0 - h, axis=-1), l1 + l2)
    # easing in or out, a leg stretches towards the limit from its own length by the
    # weight: held back at a straightening knee, it snapped from 16° to 4° in a frame,
    # and popped straight as the weight reached 0
    longest = own + weight[idx] * (longest - own)
    if loose is not None:
        longest = np.where(loose[idx], np.maximum(longest, own), longest)
    d = np.clip(np.linalg.norm(d_vec, axis=-1), np.abs(l1 - l2) + 1e-9 * (l1 + l2), longest)
    u = d_vec / np.maximum(np.linalg.norm(d_vec, axis=-1), 1e-300)[:, None]
    target = h + u * d[:, None]                      # as near the goal as the leg reaches
    v = _unit(_across(k0 - h, u))
    if pole is not None:
        # a (nearly) straight knee gives no plane to bend in (the knee's place off the line
        # to the goal is then the goal's way, not the knee's: it bent backwards for a
        # frame, and swung 27° more than the source's in one): as the knee's own bend (its
        # offset from the line to the ankle) falls below KNEE_PLANE_SHARE of the thigh,
        # the leg's own way of bending (``pole``, in the hip joint's frame) takes over,
        # continuously
        way = _across(w[:, hip, :3, :3] @ np.asarray(pole, dtype=w.dtype), u)
        bent = np.linalg.norm(_across(k0 - h, _unit(a0 - h)), axis=-1)
        share = np.clip(bent / (KNEE_PLANE_SHARE * l1), 0.0, 1.0)[:, None]
        v = _unit(np.where(np.linalg.norm(way, axis=-1, keepdims=True) > 1e-9,
                           share * v + (1 - share) * _unit(way), v))
    along = (l1 ** 2 - l2 ** 2 + d ** 2) / (2 * d)
    across = np.sqrt(np.maximum(l1 ** 2 - along ** 2, 0.0))
    new_knee = h + along[:, None] * u + across[:, None] * v
    orient = w[:, ankle, :3, :3].copy()
    swing1 = least_rotation(k0 - h, new_knee - h)
    rotate_about(w, below[hip], swing1, h)
    a1 = w[:, ankle, :3, 3]
    swing2 = least_rotation(a1 - new_knee, target - new_knee)
    rotate_about(w, below[knee], swing2, new_knee)
    # the foot as it was in the world (flat where it stood flat), at its new place
    back = orient @ np.swapaxes(w[:, ankle, :3, :3], -1, -2)
    rotate_about(w, below[ankle], back, w[:, ankle, :3, 3].copy())
    world[np.ix_(idx, moving)] = w
