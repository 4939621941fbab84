"""JSON joint maps (mirror pairs, retarget maps): read with every entry's line, so an error
names the file, the line and the joint like a compiler.

A map file is one JSON object; the section a command reads (``"pairs"`` for a mirror map,
``"joints"`` for a retarget map) maps joint names to joint names. Other keys are free for
notes (``"notes"``, ``"description"``) and are ignored.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

from ..errors import ParseError
from ..motion.joints import make_identifier
from .text import decode_text

__all__ = ["MapEntry", "read_joint_map", "check_joints"]


@dataclass(frozen=True)
class MapEntry:
    key: str
    value: str
    line: int          # 1-based line of the key in the file


#: A JSON text as tokens: a string, a structural character, a run of anything else
#: (numbers, literals), or blanks; found left to right, a token never starts inside a string.
_TOKENS = re.compile(r'"(?:[^"\\]|\\.)*"|[{}\[\]:,]|[^"{}\[\]:,\s]+|\s+')
#: How deep a map's objects and lists may nest (a map needs three levels).
MAX_DEPTH = 100


def _keys_with_lines(path, text: str) -> list:
    """[(container names from the top, key, line)] of every object key in ``text``, in
    order, in one pass (linear in the text, no recursion however deep it nests).
    ParseError for a key given twice in one object (both lines named) and for nesting
    deeper than :data:`MAX_DEPTH`."""
    out = []
    stack = []                        # open containers: [kind, name in parent, {key: line}]
    line, pending, last_key = 1, None, None
    for m in _TOKENS.finditer(text):
        tok = m.group()
        c = tok[0]
        if c == '"':
            pending = (tok, line)
        elif c == ":" and pending is not None and stack and stack[-1][0] == "{":
            key = json.loads(pending[0])
            seen = stack[-1][2]
            if key in seen:
                raise ParseError(path, pending[1], f"key {key!r} is given twice in one object "
                                                   f"(lines {seen[key]} and {pending[1]}); "
                                                   f"JSON keeps only the last", token=key)
            seen[key] = pending[1]
            out.append((tuple(f[1] for f in stack[1:]), key, pending[1]))
            last_key = key
        elif c in "{[":
            if len(stack) >= MAX_DEPTH:
                raise ParseError(path, line, f"nested more than {MAX_DEPTH} levels deep; a map "
                                             f"is an object of objects of joint names")
            name = last_key if stack and stack[-1][0] == "{" else None
            stack.append([c, name, {}])
        elif c in "}]":
            if stack:
                stack.pop()
            last_key = None
        if c != '"':
            pending = None if not c.isspace() else pending
        line += tok.count("\n")
    return out


def read_joint_map(path, section: str, what: str) -> tuple:
    """(entries [MapEntry], the whole JSON object) of ``section`` in the map file ``path``;
    ParseError (file:line) for anything that is not such a map, a key given twice in one
    object included. The text is read once, whatever its size or depth."""
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(21, "Is a directory", str(path))
    if not path.exists():
        raise FileNotFoundError(2, "No such file or directory", str(path))
    if not path.is_file():
        raise ParseError(path, None, f"is not a regular file (a {what} is a JSON file)")
    raw = path.read_bytes()
    text = decode_text(raw)
    if not text.strip():
        raise ParseError(path, 1, f"is empty; a {what} is a JSON object whose \"{section}\" "
                                  f"object maps joint names to joint names")
    keys = _keys_with_lines(path, text)       # depth and duplicates first: json recurses
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise ParseError(path, e.lineno, f"not valid JSON: {e.msg} (column {e.colno})") \
            from None
    if not isinstance(data, dict) or not isinstance(data.get(section), dict):
        raise ParseError(path, 1, f"a {what} is a JSON object whose \"{section}\" object maps "
                                  f"joint names to joint names")
    entries = []
    for where, key, line in keys:
        if where != (section,):
            continue
        value = data[section][key]
        if not isinstance(value, str) or not value:
            raise ParseError(path, line, f"joint {key!r} maps to {json.dumps(value)}; a "
                                         f"{what} maps a joint name to a joint name", token=key)
        entries.append(MapEntry(key, value, line))
    return entries, data


def check_joints(path, entries, names, side: str, which: str) -> list:
    """``entries`` with their ``side`` ("key" or "value") joint resolved among ``names``
    (the joints of ``which`` skeleton): the name itself, else its Blender spelling the other
    way (``thigh.L`` for ``thigh_L`` and back: Blender's USD exporter makes '.' '_'), else
    its spelling as a USD identifier (``mixamorig:Hips`` is the joint ``mixamorig_Hips``).
    ParseError naming every entry that resolves to none, each with its line and nearest
    names (the same name in another case first), the first one's line in front."""
    import difflib
    known = set(names)
    lower = {}
    for n in names:
        lower.setdefault(n.lower(), []).append(n)
    names = list(names)
    out, bad = [], []
    for e in entries:
        joint = getattr(e, side)
        found = joint if joint in known else next(
            (c for c in (joint.replace(".", "_"), joint.replace("_", "."),
                         make_identifier(joint)) if c in known), None)
        if found is None:
            # the same name in another case first, then the nearest spellings
            near = sorted(lower.get(joint.lower(), [])) or \
                difflib.get_close_matches(joint, names, n=2, cutoff=0.6)
            bad.append((e, joint, near))
            continue
        out.append(MapEntry(found, e.value, e.line) if side == "key"
                   else MapEntry(e.key, found, e.line))
    if bad:
        def hint(near):
            return f" (did you mean {' or '.join(map(repr, near))}?)" if near else ""
        (first, joint, near), rest = bad[0], bad[1:]
        more = "" if not rest else (
            f"; {len(rest)} more not in it: " +
            ", ".join(f"{j!r} on line {e.line}{hint(n)}" for e, j, n in rest))
        raise ParseError(path, first.line, f"joint {joint!r} is not a joint of "
                                           f"{which}{hint(near)}{more}", token=joint)
    return out
