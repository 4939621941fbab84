"""Read BVH motion files into the same Skeleton and Motion the Acclaim readers produce.

BVH and Acclaim describe the same kind of figure differently; this reader maps one onto the
other exactly, so everything downstream (kinematics, joints, authoring, retime) is shared:

* every BVH ``ROOT``/``JOINT`` becomes a bone whose start is the joint and whose axis frame
  is the world frame of the rest pose (``axis 0 0 0``): a BVH joint's rotation channels are
  its dofs, composed like BVH does (``CHANNELS … Zrotation Xrotation Yrotation`` is the
  matrix ``Rz · Rx · Ry``: as fixed-axis rotations, Y first, so the compose order is the
  listed order reversed);
* a joint's ``OFFSET`` from its parent becomes three constant translation dofs (tx ty tz in
  the parent's frame, exactly BVH's ``position = parent + R_parent · offset``); a joint with
  position channels takes those instead (they are its whole local translation, as Blender's
  importer reads them), the root included (the root without any sits at its OFFSET);
* an ``End Site`` gives its joint a length and direction (its ``<joint>_end`` tip); other
  joints have length 0: their children start where they are.

``Frame Time`` gives the rate, snapped to the common rate it is a rounding of (0.0333333 ->
30); the exact value is kept. Lengths have no unit in BVH: centimetres unless told.
Errors are :class:`~mocap2usd.errors.ParseError` with file, line and token.
"""

from __future__ import annotations

import hashlib
import os
import re

import numpy as np

from ..errors import ParseError
from ..options import RATE_RANGE
from .model import Bone, Motion, Skeleton
from .text import decode_text

__all__ = ["read_bvh", "parse_bvh", "snap_rate", "COMMON_RATES", "BVH_METERS_PER_UNIT"]

#: Rates a BVH Frame Time is taken to be a rounding of.
COMMON_RATES = (8, 10, 12, 15, 20, 23.976, 24, 25, 29.97, 30, 48, 50, 59.94, 60, 72, 90, 96,
                100, 120, 144, 180, 200, 240, 250, 300, 360, 480, 500, 960, 1000)
#: BVH has no unit; most BVH libraries (Mixamo, CMU's BVH conversions) are in centimetres.
BVH_METERS_PER_UNIT = 0.01
_CHANNELS = {"xposition": "tx", "yposition": "ty", "zposition": "tz",
             "xrotation": "rx", "yrotation": "ry", "zrotation": "rz"}
# [0-9], not \d: \d would take Arabic-Indic and other Unicode digits, which float() reads
_NUMBER = re.compile(r"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?")
_LINE_END = re.compile(r"\r\n|\r|\n")


def snap_rate(frame_time: float) -> float:
    """Frames per second for a BVH ``Frame Time``: the common rate it is a rounding of (to
    the 6 or 7 digits BVH writers print), else exactly ``1 / frame_time``."""
    fps = 1.0 / frame_time
    for r in COMMON_RATES:
        if abs(fps - r) <= r * 2e-5:
            return float(r)
    return fps


def read_bvh(path):
    """Read a BVH file: (Skeleton, Motion), angles in radians, lengths in file units
    (``Skeleton.meters_per_unit`` is 0.01: BVH says nothing, centimetres are the norm);
    ``Motion.fps`` is the snapped rate and ``Motion.frame_time`` the file's own."""
    with open(path, "rb") as fh:
        data = fh.read()
    return parse_bvh(data, path)


class _Lines:
    """Tokens of the file's non-blank lines, with their line numbers."""

    def __init__(self, text, path):
        self.path = path
        self.items = [(n, line.split()) for n, line in
                      enumerate(_LINE_END.split(text), start=1) if line.strip()]
        self.i = 0

    def error(self, line, msg, token=None):
        return ParseError(self.path, line, msg, token)

    def next(self, what):
        if self.i >= len(self.items):
            last = self.items[-1][0] if self.items else None
            raise self.error(last, f"the file ends where {what} should be (truncated?)")
        item = self.items[self.i]
        self.i += 1
        return item

    def number(self, line, tok, what):
        if not _NUMBER.fullmatch(tok):
            raise self.error(line, f"{what}: '{tok}' is not a number", tok)
        v = float(tok)
        if not np.isfinite(v):
            raise self.error(line, f"{what}: '{tok}' is not a finite number", tok)
        return v


def parse_bvh(data: bytes, path="<bvh>"):
    """Parse BVH bytes (see the module docstring); ``path`` is only used in messages."""
    path = os.fspath(path)
    text = decode_text(data)
    r = _Lines(text, path)
    n, toks = r.next("HIERARCHY")
    if toks[0].upper() != "HIERARCHY":
        raise r.error(n, f"expected HIERARCHY, got '{toks[0]}' (is this a BVH file?)", toks[0])
    joints = []           # dicts: name, parent, offset, channels (file order), end, line
    _read_hierarchy(r, joints)
    n, toks = r.next("MOTION")
    if toks[0].upper() != "MOTION":
        raise r.error(n, f"expected MOTION after the hierarchy, got '{toks[0]}'", toks[0])
    n, toks = r.next("Frames:")
    if toks[0].lower() != "frames:" or len(toks) != 2 or not (toks[1].isascii() and
                                                              toks[1].isdigit()):
        raise r.error(n, "expected 'Frames: N'", toks[-1])
    frames = int(toks[1])
    n, toks = r.next("Frame Time:")
    if [t.lower() for t in toks[:2]] != ["frame", "time:"] or len(toks) != 3:
        raise r.error(n, "expected 'Frame Time: seconds'", toks[-1])
    frame_time = r.number(n, toks[2], "Frame Time")
    if not frame_time > 0:
        raise r.error(n, f"Frame Time must be positive, not {toks[2]}", toks[2])
    lo, hi = RATE_RANGE
    if not lo <= 1.0 / frame_time <= hi:
        # the file's own number, not a rate the user gave
        raise r.error(n, f"Frame Time {toks[2]} s is {1.0 / frame_time:.3g} frames per second; "
                         f"a take runs at {lo:g} to {hi:g} (is the Frame Time in seconds?)",
                      toks[2])
    width = sum(len(j["channels"]) for j in joints)
    rows = r.items[r.i:]
    if len(rows) != frames:
        line = rows[-1][0] if rows else n
        raise r.error(line, f"'Frames: {frames}' but the file holds {len(rows)} frame "
                            f"line{'s' if len(rows) != 1 else ''}", str(frames))
    if frames < 1:
        raise r.error(n, "the take has no frames")
    values = _frame_values(r, rows, width)
    return _assemble(path, hashlib.sha256(data).hexdigest(), joints, values, frame_time)


def _read_hierarchy(r, joints) -> None:
    """Read the ROOT and every joint below it into ``joints`` (parents first), with an
    explicit stack of the open joints: a hierarchy of any depth reads without recursion."""
    names = set()
    stack = [_open_joint(r, joints, names, parent=-1, root=True)]
    while stack:
        me = stack[-1]
        name = me["name"]
        n, toks = r.next("a joint's OFFSET, CHANNELS, JOINT, End Site or '}'")
        key = toks[0].upper()
        if key == "OFFSET":
            me["offset"] = _offset(r, n, toks)
        elif key == "CHANNELS":
            me["channels"] = _channels(r, n, toks, me["parent"] < 0)
        elif key == "JOINT":
            r.i -= 1
            stack.append(_open_joint(r, joints, names, parent=me["index"], root=False))
        elif key == "END":
            if len(toks) != 2 or toks[1].lower() != "site":
                raise r.error(n, f"expected 'End Site', got '{' '.join(toks)}'", toks[0])
            _expect(r, "{")
            n2, t2 = r.next("the End Site's OFFSET")
            if t2[0].upper() != "OFFSET":
                raise r.error(n2, f"expected the End Site's OFFSET, got '{t2[0]}'", t2[0])
            me["end"] = _offset(r, n2, t2)
            _expect(r, "}")
        elif key == "}":
            if me["offset"] is None:
                raise r.error(me["line"], f"joint '{name}' has no OFFSET")
            stack.pop()
        else:
            raise r.error(n, f"unexpected '{toks[0]}' in joint '{name}'", toks[0])
    for j in joints:
        del j["index"]


def _open_joint(r, joints, names, parent, root) -> dict:
    """Read a ``ROOT name`` or ``JOINT name`` line and its ``{``; the new joint's dict."""
    n, toks = r.next("ROOT" if root else "JOINT")
    head = toks[0].upper()
    want = "ROOT" if root else "JOINT"
    if head != want or len(toks) < 2:
        raise r.error(n, f"expected '{want} name', got '{' '.join(toks)}'", toks[0])
    name = " ".join(toks[1:])                       # names may hold spaces
    if name in names:
        raise r.error(n, f"joint name '{name}' appears twice", name)
    names.add(name)
    me = {"name": name, "parent": parent, "line": n, "offset": None, "channels": [],
          "end": None, "index": len(joints)}
    joints.append(me)
    _expect(r, "{")
    return me


def _expect(r, token):
    n, toks = r.next(f"'{token}'")
    if toks != [token]:
        raise r.error(n, f"expected '{token}', got '{' '.join(toks)}'", toks[0])


def _offset(r, n, toks):
    if len(toks) != 4:
        raise r.error(n, f"OFFSET needs 3 numbers, got {len(toks) - 1}",
                      toks[4] if len(toks) > 4 else None)
    return [r.number(n, t, "OFFSET") for t in toks[1:]]


def _channels(r, n, toks, root):
    if len(toks) < 2 or not (toks[1].isascii() and toks[1].isdigit()):
        raise r.error(n, "CHANNELS needs a count and the channel names", toks[-1])
    count = int(toks[1])
    names = toks[2:]
    if len(names) != count:
        raise r.error(n, f"CHANNELS {count} lists {len(names)} channel"
                         f"{'s' if len(names) != 1 else ''}", toks[1])
    out = []
    for t in names:
        dof = _CHANNELS.get(t.lower())
        if dof is None:
            raise r.error(n, f"unknown channel '{t}' (expected Xposition, Yposition, "
                             f"Zposition, Xrotation, Yrotation or Zrotation)", t)
        if dof in out:
            raise r.error(n, f"channel '{t}' is listed twice", t)
        out.append(dof)
    return out


def _frame_values(r, rows, width) -> np.ndarray:
    """(F, width) float64 of the frame lines; a line with another count or a bad number
    is named with its line and token."""
    counts = np.fromiter((len(t) for _, t in rows), dtype=np.int64, count=len(rows))
    bad = np.flatnonzero(counts != width)
    if len(bad):
        n, toks = rows[int(bad[0])]
        raise r.error(n, f"a frame needs {width} values (one per channel), this one has "
                         f"{len(toks)}", toks[width] if len(toks) > width else None)
    tokens = [tok for _, t in rows for tok in t]
    # numpy parses the numbers in C; it also takes '1_0' and non-ASCII digits, which the
    # strict grammar refuses, so only plain ASCII without '_' skips the token-by-token check
    joined = " ".join(tokens)
    plain = joined.isascii() and "_" not in joined
    try:
        values = np.array(tokens, dtype=np.float64)
    except ValueError:
        plain = False
    if not plain:
        for n, toks in rows:
            for tok in toks:
                r.number(n, tok, "frame value")
    values = values.reshape(len(rows), width)
    if not np.isfinite(values).all():
        k = int(np.argwhere(~np.isfinite(values))[0][0])
        n, toks = rows[k]
        raise r.error(n, "a frame value is not a finite number")
    return values


def _assemble(path, digest, joints, raw, frame_time):
    bones, channels, columns, compose, cols = [], [], [], [], []
    kids = [[c for c, k in enumerate(joints) if k["parent"] == j] for j in range(len(joints))]
    # a joint with one child (which has no position channels) is the Acclaim bone from it to
    # that child: its length and direction are the child's OFFSET, which the child then no
    # longer needs as a translation
    absorbed = set()
    for j, k in enumerate(joints):
        if len(kids[j]) == 1 and k["end"] is None:
            c = kids[j][0]
            if not any(d.startswith("t") for d in joints[c]["channels"]) and \
                    np.linalg.norm(joints[c]["offset"]) > 0:
                absorbed.add(c)
    for b, j in enumerate(joints):
        rot = [d for d in j["channels"] if d.startswith("r")]
        has_pos = any(d.startswith("t") for d in j["channels"])
        dofs = tuple(j["channels"]) if b == 0 or has_pos or b in absorbed else \
            ("tx", "ty", "tz") + tuple(rot)
        end = j["end"]
        if end is None and len(kids[b]) == 1 and kids[b][0] in absorbed:
            end = joints[kids[b][0]]["offset"]
        length = float(np.linalg.norm(end)) if end is not None else 0.0
        direction = np.asarray(end, dtype=np.float64) / length if length > 0 else np.zeros(3)
        # several children: no bone to lie along; aim the joint frame at their mean
        aim = np.mean([joints[c]["offset"] for c in kids[b]], axis=0) \
            if len(kids[b]) > 1 else None
        bones.append(Bone(name=j["name"], parent=j["parent"], dofs=dofs, direction=direction,
                          length=length, axis=np.zeros(3), axis_order="XYZ",
                          limits=[], line=j["line"], aim=aim))
    skel = Skeleton(path=path, bones=bones, name=os.path.basename(path),
                    units={"length": "cm"}, root_position=np.asarray(joints[0]["offset"]),
                    radians=False, sha256=digest)
    # the (F, C) values: file columns for real channels, constants for offsets
    # filled in place, column by column: a long take's values are never held twice
    values = np.empty((len(raw), sum(len(bone.dofs) for bone in bones)))
    file_col = 0
    for b, (bone, j) in enumerate(zip(bones, joints)):
        start = sum(len(c) for c in cols)
        width = len(bone.dofs)
        # a joint's channels are the next file columns, or those its "columns" names
        given = dict(zip(j["channels"], j.get("columns") or
                         range(file_col, file_col + len(j["channels"]))))
        file_col += len(j["channels"])
        for k, d in enumerate(bone.dofs):
            if d in given:
                if d.startswith("r"):
                    np.radians(raw[:, given[d]], out=values[:, start + k])
                else:
                    values[:, start + k] = raw[:, given[d]]
            else:                                    # the joint's OFFSET, constant
                values[:, start + k] = j["offset"]["xyz".index(d[1])]
        cols.append(bone.dofs)
        channels += [(b, d) for d in bone.dofs]
        columns.append(slice(start, start + width))
        # BVH lists rotations in matrix order (Rz · Rx · Ry): applied as fixed-axis
        # rotations, the last listed comes first
        compose.append(tuple(d for d in reversed(bone.dofs) if d.startswith("r")))
    # the rest pose: no rotation, every joint at its OFFSET (the root at its own)
    rest = np.zeros(values.shape[1])
    for c, (b, d) in enumerate(channels):
        if d.startswith("t"):
            rest[c] = joints[b]["offset"]["xyz".index(d[1])]
    motion = Motion(path=path, skeleton=skel, frames=np.arange(1, len(raw) + 1),
                    values=values, channels=channels, columns=columns, compose=compose,
                    header=[f"Frame Time: {frame_time!r}"], radians=True,
                    sha256=skel.sha256, rest_values=rest, fps=snap_rate(frame_time),
                    frame_time=frame_time)
    return skel, motion
