"""Read Acclaim ASF skeleton files.

Tolerant of what real files do (any line ending, tabs, blank lines, ``#`` comments anywhere,
keywords in any case, ``:units`` and ``:root`` keys in any order, limits on one line or many,
Latin-1 text) and strict about what would give a wrong figure (unknown dofs, bad numbers,
broken hierarchies), which raise :class:`~mocap2usd.errors.ParseError` with file and line.

``axis a b c ORDER`` angles are read in the order of the letters: ``axis 10 20 30 ZYX`` is
10° about Z, then 20° about Y, then 30° about X, about fixed (world) axes, i.e. the matrix
``C = Rx(30) · Ry(20) · Rz(10)`` for column vectors.
"""

from __future__ import annotations

import hashlib
import math
import os
import re

import numpy as np

from ..errors import ParseError, located_warning
from .model import DOF_NAMES, ROTATION_DOFS, Bone, Skeleton
from .text import decode_text

__all__ = ["read_asf", "parse_asf"]

#: ``(lo hi)`` or ``(lo, hi)``; the comma is not part of either number
_LIMIT_PAIR = re.compile(r"\(\s*([^\s(),]+)\s*,?\s*([^\s(),]+)\s*\)")
_ANGLE_WORDS = {"deg": False, "degree": False, "degrees": False,
                "rad": True, "radian": True, "radians": True}
_BONE_KEYS = {"id", "name", "direction", "length", "axis", "dof", "limits", "bodymass", "cofmass"}


_LINE_END = re.compile(r"\r\n|\r|\n")
_BLANK = re.compile(r"[ \t\x0b\x0c]+")
#: A number as the ASF reader takes it: no underscores, no Unicode spaces.
# [0-9], not \d: \d would take Arabic-Indic and other Unicode digits, which float() reads
_NUMBER = re.compile(r"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?|"
                     r"[+-]?(inf|infinity|nan)", re.IGNORECASE)


def _lines(text):
    """Yield (line_number, tokens) for every line that has tokens once comments are cut.

    Lines end only at CR, LF or CRLF (not at the other breaks Python's ``splitlines``
    knows: a form feed or byte 0x85 in a comment must not shift the line numbers), and
    tokens are separated by ASCII blanks only."""
    for n, raw in enumerate(_LINE_END.split(text), start=1):
        cut = raw.find("#")
        if cut >= 0:
            raw = raw[:cut]
        raw = raw.strip(" \t\x0b\x0c")
        if raw:
            yield n, _BLANK.split(raw)


class _Reader:
    def __init__(self, path):
        self.path = os.fspath(path)
        self.warnings = []

    def error(self, line, msg, token=None):
        return ParseError(self.path, line, msg, token)

    def warn(self, line, msg):
        self.warnings.append(located_warning(self.path, line, msg))

    def number(self, line, tok, what, allow_inf=False):
        if not _NUMBER.fullmatch(tok):
            raise self.error(line, f"{what}: '{tok}' is not a number", tok)
        v = float(tok)
        if math.isnan(v) or (math.isinf(v) and not allow_inf):
            raise self.error(line, f"{what}: '{tok}' is not a finite number", tok)
        return v

    def numbers(self, line, toks, count, what):
        if len(toks) != count:
            got = " ".join(toks) if toks else "nothing"
            raise self.error(line, f"{what} needs {count} number{'s' if count != 1 else ''}, "
                                   f"got '{got}'",
                             toks[count] if len(toks) > count else None)
        return [self.number(line, t, what) for t in toks]

    def axis_order(self, line, tok, what):
        order = tok.upper()
        if sorted(order) != ["X", "Y", "Z"]:
            raise self.error(line, f"{what}: '{tok}' is not an axis order like XYZ", tok)
        return order

    def dof(self, line, tok, allowed=DOF_NAMES):
        d = tok.lower()
        if d not in allowed:
            raise self.error(line, f"unknown degree of freedom '{tok}' "
                                   f"(expected one of {' '.join(allowed)})", tok)
        return d


def read_asf(path) -> Skeleton:
    """Read an ASF file into a :class:`~mocap2usd.read.model.Skeleton` (angles in radians)."""
    with open(path, "rb") as fh:
        data = fh.read()
    return parse_asf(data, path)


def parse_asf(data: bytes, path="<asf>") -> Skeleton:
    """Parse ASF bytes; ``path`` is only used in messages.

    Steps: sections (every line into header, units, root, bone blocks and hierarchy edges)
    -> tree order (parents from :hierarchy, checked, root first) -> bones (normalised, in
    radians) -> units check.
    """
    r = _Reader(path)
    sec = _read_sections(r, decode_text(data))
    radians = _angle_unit(r, sec.units, sec.unit_lines)
    by_name = _bones_by_name(r, sec.bones)
    parent_of, order = _tree_order(r, sec.bones, sec.edges, by_name)
    bones = _make_bones(r, sec.root, order, by_name, parent_of, radians)
    skel = Skeleton(path=r.path, bones=bones, name=sec.header.get("name", ""),
                    version=sec.header.get("version", ""), units=sec.units,
                    documentation="\n".join(sec.doc), root_position=np.asarray(
                        sec.root["position"], dtype=np.float64), radians=radians,
                    header=sec.header, warnings=r.warnings,
                    sha256=hashlib.sha256(data).hexdigest(),
                    documented_fps=documented_rate(sec.doc, sec.doc_lines))
    _check_units(r, skel, sec.unit_lines)
    return skel


# --- step 1: sections ------------------------------------------------------------------------

class _Sections:
    """What the line pass collects: ``header``, ``units``, ``doc`` lines, the ``root``
    entries, ``bones`` (dicts in declaration order) and hierarchy ``edges``
    (line, parent, child)."""

    def __init__(self):
        self.header, self.units, self.doc, self.doc_lines = {}, {}, [], []
        self.unit_lines = {}               # units key -> the line that gives it
        self.root = {"order": ("tx", "ty", "tz", "rx", "ry", "rz"), "axis": "XYZ",
                     "position": [0.0, 0.0, 0.0], "orientation": [0.0, 0.0, 0.0],
                     "line": None}
        self.bones, self.edges = [], []
        self.bone = None            # the bone block being read
        self.in_limits = False


_SECTION_KEYS = {":units": "units", ":root": "root", ":bonedata": "bonedata",
                 ":hierarchy": "hierarchy"}


def _read_sections(r, text) -> _Sections:
    sec = _Sections()
    section = None
    seen_sections = set()
    for n, toks in _lines(text):
        head = toks[0]
        if head.startswith(":"):
            key = head.lower()
            rest = toks[1:]
            if sec.bone is not None:
                raise r.error(sec.bone["line"],
                              f"bone block opened here has no 'end' before {head}")
            sec.in_limits = False
            if key in seen_sections and key in (":root", ":bonedata", ":hierarchy", ":units"):
                raise r.error(n, f"section {head} appears twice", head)
            seen_sections.add(key)
            if key in (":version", ":name"):
                sec.header[key[1:]] = " ".join(rest)
                section = None
                continue
            if key == ":documentation":
                section = "documentation"
                if rest:
                    sec.doc.append(" ".join(rest))
                    sec.doc_lines.append(n)
                continue
            if key not in _SECTION_KEYS:
                r.warn(n, f"unknown section {head} ignored")
                section = "unknown"
                continue
            section = _SECTION_KEYS[key]
            if key == ":root":
                sec.root["line"] = n
            toks = rest
            if not toks:
                continue
        if section in _LINE_READERS:
            _LINE_READERS[section](r, sec, n, toks)
        elif section == "documentation":
            sec.doc.append(" ".join(toks))
            sec.doc_lines.append(n)
        elif section != "unknown":
            raise r.error(n, f"'{toks[0]}' outside any section", toks[0])
    if sec.bone is not None:
        raise r.error(sec.bone["line"], "bone block has no 'end' (file truncated?)")
    if not sec.bones and not sec.edges:
        raise r.error(None, "no :bonedata found; is this an ASF file?")
    return sec


#: A frame rate stated in prose: "fps:30", "fps = 60", "30 fps", "120 Hz", "60 frames per
#: second" (Vicon and course exporters write these in :documentation).
_RATE = re.compile(r"(?i)\bfps\s*[:=]?\s*(\d+(?:\.\d+)?)\b|"
                   r"\b(\d+(?:\.\d+)?)\s*(?:fps|hz|frames?\s*(?:per|/)\s*s(?:ec(?:ond)?)?)\b")


def documented_rate(doc: list, lines: list):
    """(rate, line) of the first frame rate the :documentation lines state, or None."""
    for text, n in zip(doc, lines):
        m = _RATE.search(text)
        if m:
            value = float(m.group(1) or m.group(2))
            if value > 0:
                return value, n
    return None


def _units_line(r, sec, n, toks):
    if len(toks) % 2:
        raise r.error(n, f"units entry '{' '.join(toks)}' needs a key and a value", toks[-1])
    for k, v in zip(toks[0::2], toks[1::2]):
        key = k.lower()
        if key in sec.unit_lines:
            raise r.error(n, f"':units {key}' is given twice (lines {sec.unit_lines[key]} and "
                             f"{n}); which one is meant?", k)
        sec.units[key] = v
        sec.unit_lines[key] = n


def _root_line(r, sec, n, toks):
    root = sec.root
    key = toks[0].lower()
    if key == "order":
        order = tuple(r.dof(n, t, allowed=DOF_NAMES[:6]) for t in toks[1:])
        if len(set(order)) != len(order):
            raise r.error(n, "root order names a dof twice", " ".join(toks[1:]))
        root["order"] = order
    elif key == "axis":
        if len(toks) != 2:
            raise r.error(n, "root axis needs one axis order like XYZ")
        root["axis"] = r.axis_order(n, toks[1], "root axis")
    elif key == "position":
        root["position"] = r.numbers(n, toks[1:], 3, "root position")
    elif key == "orientation":
        root["orientation"] = r.numbers(n, toks[1:], 3, "root orientation")
    else:
        r.warn(n, f"unknown root key '{toks[0]}' ignored")


def _bone_line(r, sec, n, toks):
    key = toks[0].lower()
    bone = sec.bone
    if bone is None:
        if key != "begin":
            raise r.error(n, f"expected 'begin' to open a bone, got '{toks[0]}'", toks[0])
        sec.bone = {"line": n, "dofs": (), "limits_text": [], "axis": [0.0, 0.0, 0.0],
                    "axis_order": "XYZ", "direction": None, "length": None}
        sec.in_limits = False
        return
    if sec.in_limits and toks[0].startswith("("):
        bone["limits_text"].append((n, " ".join(toks)))
        return
    sec.in_limits = False
    if key in _ONCE and key in bone.get("seen", {}):
        label = f"'{bone['name']}'" if "name" in bone else f"opened at line {bone['line']}"
        raise r.error(n, f"bone {label} gives '{toks[0]}' twice (lines {bone['seen'][key]} "
                         f"and {n}); which one is meant?", toks[0])
    if key in _ONCE:
        bone.setdefault("seen", {})[key] = n
    if key == "end":
        sec.bones.append(_finish_bone(r, bone))
        sec.bone = None
    elif key == "begin":
        raise r.error(n, f"'begin' inside the bone opened at line {bone['line']}", "begin")
    elif key == "id":
        bone["id"] = toks[1] if len(toks) > 1 else None
    elif key == "name":
        if len(toks) != 2:
            raise r.error(n, "bone name must be one token")
        bone["name"] = toks[1]
        bone["name_line"] = n
    elif key == "direction":
        bone["direction"] = r.numbers(n, toks[1:], 3, "direction")
        bone["dir_line"] = n
    elif key == "length":
        bone["length"] = r.numbers(n, toks[1:], 1, "length")[0]
        if bone["length"] < 0:
            raise r.error(n, f"negative bone length {toks[1]}", toks[1])
    elif key == "axis":
        if len(toks) not in (4, 5):
            raise r.error(n, "axis needs three angles and an optional order like XYZ")
        bone["axis"] = r.numbers(n, toks[1:4], 3, "axis")
        if len(toks) == 5:
            bone["axis_order"] = r.axis_order(n, toks[4], "axis")
    elif key == "dof":
        dofs = tuple(r.dof(n, t) for t in toks[1:])
        if len(set(dofs)) != len(dofs):
            raise r.error(n, "dof line names a dof twice", " ".join(toks[1:]))
        bone["dofs"] = dofs
    elif key == "limits":
        rest = " ".join(toks[1:])
        bone["limits_text"] = [(n, rest)] if rest else []
        sec.in_limits = True
    elif key in ("bodymass", "cofmass"):
        bone[key] = r.numbers(n, toks[1:], 1, key)[0]
    else:
        r.warn(n, f"unknown bone key '{toks[0]}' ignored")


def _hierarchy_line(r, sec, n, toks):
    if toks[0].lower() in ("begin", "end") and len(toks) == 1:
        return
    for child in toks[1:]:
        sec.edges.append((n, toks[0], child))


#: Bone keys that may appear once per bone block.
_ONCE = {"id", "name", "direction", "length", "axis", "dof", "limits", "bodymass", "cofmass"}

_LINE_READERS = {"units": _units_line, "root": _root_line, "bonedata": _bone_line,
                 "hierarchy": _hierarchy_line}


# --- step 2: tree order ----------------------------------------------------------------------

def _bones_by_name(r, bones) -> dict:
    by_name = {"root": None}
    for b in bones:
        if b["name"] in by_name:
            first = "the :root section" if b["name"] == "root" else \
                f"line {by_name[b['name']]['name_line']}"
            raise r.error(b["name_line"], f"duplicate bone name '{b['name']}' "
                                         f"(already defined at {first})", b["name"])
        by_name[b["name"]] = b
    return by_name


def _tree_order(r, bones, edges, by_name):
    """(parent_of {child: (parent, line)}, bone names root first, parents before children)."""
    parent_of = {}
    children = {}
    for n, p, c in edges:
        for name in (p, c):
            if name not in by_name:
                raise r.error(n, f"hierarchy names bone '{name}', which :bonedata never defines",
                              name)
        if c == "root":
            raise r.error(n, f"hierarchy gives the root a parent ('{p}')", c)
        if c == p:
            raise r.error(n, f"hierarchy makes '{c}' its own parent (a cycle)", c)
        if c in parent_of:
            raise r.error(n, f"bone '{c}' has two parents: '{parent_of[c][0]}' "
                             f"(line {parent_of[c][1]}) and '{p}'", c)
        parent_of[c] = (p, n)
        children.setdefault(p, []).append(c)

    # a cycle never reaches the root: walk up from each bone
    for start in parent_of:
        seen = {start}
        cur = start
        while cur in parent_of:
            cur = parent_of[cur][0]
            if cur in seen:
                raise r.error(parent_of[cur][1],
                              f"hierarchy has a cycle through '{cur}'", cur)
            seen.add(cur)

    order = []
    stack = ["root"]
    while stack:
        name = stack.pop()
        order.append(name)
        stack.extend(reversed(children.get(name, [])))
    reached = set(order)
    for b in bones:
        if b["name"] not in reached:
            raise r.error(b["name_line"], f"bone '{b['name']}' is not reachable from root "
                                         f"in :hierarchy", b["name"])
    return parent_of, order


# --- step 3: bones -----------------------------------------------------------------------

def _make_bones(r, root, order, by_name, parent_of, radians) -> list:
    """Bones in tree order, the root as bone 0, directions normalised, angles in radians."""
    to_rad = (lambda a: np.asarray(a, dtype=np.float64)) if radians else np.radians
    index = {name: i for i, name in enumerate(order)}
    out = [Bone(name="root", parent=-1, dofs=tuple(root["order"]),
                direction=np.zeros(3), length=0.0, axis=to_rad(root["orientation"]),
                axis_order=root["axis"], limits=[(-math.inf, math.inf)] * len(root["order"]),
                line=root["line"])]
    bad_norm = None
    for name in order[1:]:
        b = by_name[name]
        d = np.asarray(b["direction"], dtype=np.float64)
        big = float(np.abs(d).max())
        if big > 0:                  # scale first: the norm of 1e308 would overflow
            d = d / big
        norm = float(np.linalg.norm(d)) * big
        if norm == 0.0:
            if b["length"] > 0:
                raise r.error(b["line"], f"bone '{name}' has length {b['length']:g} "
                                         f"but a zero direction")
        else:
            if abs(norm - 1.0) > 1e-3 and bad_norm is None:
                bad_norm = (b["dir_line"], name, norm)
            d = d / np.linalg.norm(d)
        limits = _limits(r, b, radians)
        out.append(Bone(name=name, parent=index[parent_of[name][0]], dofs=b["dofs"],
                        direction=d, length=float(b["length"]), axis=to_rad(b["axis"]),
                        axis_order=b["axis_order"], limits=limits,
                        id=_int_or_none(b.get("id")), bodymass=b.get("bodymass"),
                        cofmass=b.get("cofmass"), line=b["line"]))
    if bad_norm is not None:
        r.warn(bad_norm[0], f"bone '{bad_norm[1]}' direction has length {bad_norm[2]:.6g}, "
                            f"not 1; directions are normalised (said once per file)")
    return out


# --- step 4: units check ---------------------------------------------------------------------

def _check_units(r, skel, lines):
    units = skel.units
    line = lines.get("length")
    try:
        mpu = skel.meters_per_unit
    except (ValueError, ZeroDivisionError):
        raise r.error(line, f"':units length {units.get('length')}' is neither a positive "
                            f"number nor a unit word (m, cm, mm, in)",
                      units.get("length")) from None
    if not mpu > 0 or mpu == float("inf"):
        raise r.error(line, f"':units length {units.get('length')}' must be positive",
                      units.get("length"))


def _finish_bone(r, b):
    line = b["line"]
    if "name" not in b:
        raise r.error(line, "bone block has no 'name'")
    if b["direction"] is None:
        raise r.error(line, f"bone '{b['name']}' has no 'direction'")
    if b["length"] is None:
        raise r.error(line, f"bone '{b['name']}' has no 'length'")
    return b


def _limits(r, b, radians):
    pairs = []
    for n, text in b["limits_text"]:
        found = _LIMIT_PAIR.findall(text)
        leftover = _LIMIT_PAIR.sub("", text).strip()
        if leftover:
            raise r.error(n, f"cannot read limits '{text}'", leftover.split()[0])
        for lo, hi in found:
            pairs.append((n, lo, hi))
    if pairs and len(pairs) != len(b["dofs"]):
        r.warn(pairs[0][0], f"bone '{b['name']}' gives {len(pairs)} limit ranges for "
                            f"{len(b['dofs'])} dofs")
    out = []
    for i, (n, lo, hi) in enumerate(pairs):
        lo_v = r.number(n, lo, "limits", allow_inf=True)
        hi_v = r.number(n, hi, "limits", allow_inf=True)
        dof = b["dofs"][i] if i < len(b["dofs"]) else None
        if dof in ROTATION_DOFS and not radians:
            lo_v, hi_v = math.radians(lo_v), math.radians(hi_v)
        out.append((lo_v, hi_v))
    return out


def _angle_unit(r, units, lines):
    raw = units.get("angle", "deg")
    try:
        return _ANGLE_WORDS[raw.lower()]
    except KeyError:
        raise r.error(lines.get("angle"), f"':units angle {raw}' is neither deg nor rad",
                      raw) from None


def _int_or_none(tok):
    try:
        return int(tok)
    except (TypeError, ValueError):
        return None
