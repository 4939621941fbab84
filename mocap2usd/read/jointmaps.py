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
from .text import decode_text

__all__ = ["MapEntry", "read_joint_map", "check_joints"]


@dataclass(frozen=True)
class MapEntry:
    key: str
    value: str
    line: int          # 1-based line of the key in the file


#: A JSON text as tokens: a string (``key`` set when a colon follows it) or a run of
#: anything else, so a search from a token's end never starts inside a string.
_TOKENS = re.compile(r'(?P<string>"(?:[^"\\]|\\.)*")(?P<key>\s*:)?|[^"]+')


def _pairs_with_lines(text: str):
    """A function giving each key's line, called in the order the keys appear: the JSON
    decoder does not say where a key is, so each is found in the text after the last, the
    first string followed by a colon that decodes (escapes and all) to the key; a value
    naming a later key is no key."""
    state = {"pos": 0}

    def line_of(key):
        found = next(m for m in _TOKENS.finditer(text, state["pos"])
                     if m["key"] and json.loads(m["string"]) == key)
        state["pos"] = found.end()
        return text.count("\n", 0, found.start()) + 1
    return line_of


def read_joint_map(path, section: str, what: str) -> tuple:
    """(entries [MapEntry], the whole JSON object) of ``section`` in the map file ``path``;
    ParseError (file:line) for anything that is not such a map."""
    path = Path(path)
    raw = path.read_bytes()
    text = decode_text(raw)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise ParseError(path, e.lineno, f"not valid JSON: {e.msg} (column {e.colno})") \
            from None
    if not isinstance(data, dict) or not isinstance(data.get(section), dict):
        raise ParseError(path, 1, f"a {what} is a JSON object whose \"{section}\" object maps "
                                  f"joint names to joint names")
    line_of = _pairs_with_lines(text)
    # every key in order of appearance, so each finds its own line
    entries = []

    def walk(obj, inside):
        for k, v in obj.items():
            line = line_of(k)
            if inside:
                if not isinstance(v, str) or not v:
                    raise ParseError(path, line, f"joint {k!r} maps to {json.dumps(v)}; a "
                                                 f"{what} maps a joint name to a joint name",
                                     token=k)
                entries.append(MapEntry(k, v, line))
            elif isinstance(v, dict):
                walk(v, k == section)
            elif isinstance(v, list):
                for item in v:
                    if isinstance(item, dict):
                        walk(item, False)
    walk(data, False)
    return entries, data


def check_joints(path, entries, names, side: str, which: str) -> None:
    """ParseError naming the first entry whose ``side`` ("key" or "value") joint is not in
    ``names`` (the joints of ``which`` skeleton)."""
    known = set(names)
    for e in entries:
        joint = getattr(e, side)
        if joint not in known:
            close = sorted(n for n in known if n.lower() == joint.lower())
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ParseError(path, e.line, f"joint {joint!r} is not a joint of {which}{hint}",
                             token=joint)
