"""FBX documents: the node tree of a binary or ASCII FBX file, read without recursion.

This is the first layer of the FBX reader: it turns the file into :class:`FbxNode` records
(name, properties, children) exactly as stored, whatever the exporter; the scene (models,
skeleton, animation curves, axis system) is built from the tree by the layers above it.

Binary FBX ("Kaydara FBX Binary  \\0", version 2000-7700 and later): node records with 32-bit
offsets before version 7500 and 64-bit from 7500; properties ``Y`` int16, ``C`` a byte (a
bool, or a letter such as an extrapolation's type: read as its number), ``I`` int32, ``F``
float32, ``D`` float64, ``L`` int64, ``S`` string, ``R`` raw bytes, and the
arrays ``f d l i b`` (plain or zlib-compressed) as numpy arrays. ASCII FBX (6.x, 7.x): ``Name:
value, value, ... { children }`` with ``;`` comments, quoted strings, and 7.x's arrays
``Name: *N { a: v, v, ... }`` read as one array property, as binary files hold them.

Errors are :class:`~mocap2usd.errors.ParseError` naming the file and the line (ASCII) or
the byte offset (binary) of the record that is wrong.
"""

from __future__ import annotations

import re
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ParseError

__all__ = ["FbxNode", "FbxDocument", "read_fbx_document", "BINARY_MAGIC"]

BINARY_MAGIC = b"Kaydara FBX Binary  \x00"
_SCALARS = {b"Y": "<h", b"C": "<B", b"B": "<B", b"Z": "<b", b"I": "<i", b"F": "<f",
            b"D": "<d", b"L": "<q"}
_ARRAYS = {b"f": np.dtype("<f4"), b"d": np.dtype("<f8"), b"l": np.dtype("<i8"),
           b"i": np.dtype("<i4"), b"b": np.dtype("?"), b"c": np.dtype("u1")}
#: The deepest node nesting accepted (files hold a handful of levels).
MAX_DEPTH = 64


@dataclass
class FbxNode:
    """One record: ``name``, ``props`` (int, float, bool, str, bytes or numpy arrays),
    ``children``; ``where`` its line (ASCII) or byte offset (binary)."""

    name: str
    props: list = field(default_factory=list)
    children: list = field(default_factory=list)
    where: int = 0

    def child(self, name: str):
        """The first child named ``name``, or None."""
        return next((c for c in self.children if c.name == name), None)

    def children_named(self, name: str) -> list:
        return [c for c in self.children if c.name == name]


@dataclass
class FbxDocument:
    """A whole file: ``nodes`` its top-level records, ``version`` (7400 for 7.4), whether
    it was ``binary``."""

    path: Path
    version: int
    binary: bool
    nodes: list

    def node(self, name: str):
        """The first top-level record named ``name``, or None."""
        return next((n for n in self.nodes if n.name == name), None)


def read_fbx_document(path) -> FbxDocument:
    """Read ``path`` (binary or ASCII FBX) into its node tree."""
    path = Path(path)
    data = path.read_bytes()
    if data.startswith(BINARY_MAGIC):
        return _read_binary(path, data)
    if data[:64].lstrip().startswith(b"Kaydara FBX Binary"):
        raise ParseError(path, None, "a binary FBX header with the wrong bytes after it")
    return _read_ascii(path, data)


# --- binary -----------------------------------------------------------------------------------

def _read_binary(path: Path, data: bytes) -> FbxDocument:
    if len(data) < 27:
        raise ParseError(path, None, "the file ends inside the binary FBX header")
    # byte 22: 0 little-endian (every exporter but a few old big-endian machines), 1 big
    order = ">" if data[22] == 1 else "<"
    version = struct.unpack_from(order + "I", data, 23)[0]
    wide = version >= 7500
    head = struct.Struct(order + ("QQQB" if wide else "IIIB"))
    null = head.size
    size = len(data)

    def fail(offset, message):
        return ParseError(path, None, f"at byte {offset}: {message}")

    top: list = []
    # (end offset of the node whose children are being read, its children list)
    stack = [(size, top)]
    pos = 27
    while stack:
        end_of_parent, siblings = stack[-1]
        if len(stack) > 1 and pos >= end_of_parent:
            # the children end at their node's end (with or without a null record)
            if pos > end_of_parent:
                raise fail(pos, f"a node's children run past its stated end {end_of_parent}")
            stack.pop()
            continue
        if pos + null > size:
            if len(stack) == 1:
                break                 # some exporters end the file without the final null
            raise fail(pos, "the file ends inside a node's children (truncated?)")
        end, nprops, plen, nlen = head.unpack_from(data, pos)
        if end == 0 and nlen == 0:    # the null record: this list of children ends here
            pos += null
            stack.pop()
            if not stack:
                break
            continue
        start = pos
        if end == 0:                  # no stated end (some Maya files): children run to a null
            end = size
        if not (pos < end <= size):
            raise fail(start, f"a node record claims to end at byte {end}, outside the file "
                              f"({size} bytes)")
        pos += null
        name = data[pos:pos + nlen].decode("utf-8", "replace")
        pos += nlen
        props_end = pos + plen
        if props_end > end:
            raise fail(start, f"node {name!r}: its properties run past its end")
        props = []
        for _ in range(nprops):
            value, pos = _property(data, pos, props_end, fail, name, order)
            props.append(value)
        if pos > props_end:
            raise fail(start, f"node {name!r}: its properties run past their stated length")
        pos = props_end               # (bytes after the stated properties are skipped)
        node = FbxNode(name, props, [], start)
        siblings.append(node)
        if pos < end:                 # children follow, up to ``end`` or a null record
            if len(stack) > MAX_DEPTH:
                raise fail(start, f"nodes nested deeper than {MAX_DEPTH} levels")
            stack.append((end, node.children))
    return FbxDocument(path, int(version), True, top)


def _property(data: bytes, pos: int, limit: int, fail, name: str, order: str = "<"):
    kind = data[pos:pos + 1]
    pos += 1
    if kind in _SCALARS:
        fmt = order + _SCALARS[kind][1:]
        width = struct.calcsize(fmt)
        if pos + width > limit:
            raise fail(pos - 1, f"node {name!r}: a {kind.decode()} property runs past it")
        return struct.unpack_from(fmt, data, pos)[0], pos + width
    if kind in (b"S", b"R"):
        if pos + 4 > limit:
            raise fail(pos - 1, f"node {name!r}: a string property runs past it")
        (n,) = struct.unpack_from(order + "I", data, pos)
        pos += 4
        if pos + n > limit:
            raise fail(pos - 5, f"node {name!r}: a {n}-byte string runs past it")
        raw = data[pos:pos + n]
        if kind == b"R":
            return bytes(raw), pos + n
        text = raw.decode("utf-8", "replace")
        if "\x00\x01" in text:
            # binary files store "Model::Hips" as "Hips\0\1Model": as ASCII spells it
            name, _, cls = text.partition("\x00\x01")
            text = f"{cls}::{name}"
        return text, pos + n
    if kind in _ARRAYS:
        if pos + 12 > limit:
            raise fail(pos - 1, f"node {name!r}: an array property runs past it")
        count, encoding, stored = struct.unpack_from(order + "III", data, pos)
        pos += 12
        if pos + stored > limit:
            raise fail(pos - 13, f"node {name!r}: a {stored}-byte array runs past it")
        raw = data[pos:pos + stored]
        dtype = _ARRAYS[kind].newbyteorder(order)
        if encoding == 1:
            try:
                raw = zlib.decompress(raw)
            except zlib.error as e:
                raise fail(pos - 13, f"node {name!r}: its compressed array cannot be read "
                                     f"({e})") from None
        elif encoding != 0:
            raise fail(pos - 13, f"node {name!r}: unknown array encoding {encoding}")
        if len(raw) != count * dtype.itemsize:
            raise fail(pos - 13, f"node {name!r}: an array of {count} values holds "
                                 f"{len(raw)} bytes, not {count * dtype.itemsize}")
        return np.frombuffer(raw, dtype=dtype).astype(_ARRAYS[kind].newbyteorder("=")), \
            pos + stored
    raise fail(pos - 1, f"node {name!r}: unknown property type {kind!r}")


# --- ASCII ------------------------------------------------------------------------------------

_TOKEN = re.compile(r'''
    (?P<space>[ \t\r\f\v]+) | (?P<newline>\n) | (?P<comment>;[^\n]*)
  | (?P<string>"(?:[^"\n]|"")*")
  | (?P<name>[A-Za-z_][A-Za-z0-9_|.\-+]*\s*:)
  | (?P<number>[-+]?(?:\d+\.?\d*(?:[eE][-+]?\d+)?\#(?:INF|IND|NAN|QNAN|SNAN)\w*
                        |\#(?:INF|IND|NAN)\w*
                        |(?i:[sq]?nan(?:\([^,\n]*)?|inf(?:inity|ty)?|ind)(?![A-Za-z0-9_])
                        |\d+\.?\d*(?:[eE][-+]?\d+)?|\.\d+(?:[eE][-+]?\d+)?))
  | (?P<count>\*\d+)
  | (?P<word>[A-Za-z_][A-Za-z0-9_|.\-+]*)
  | (?P<punct>[{},])
''', re.VERBOSE)


def _read_ascii(path: Path, data: bytes) -> FbxDocument:
    text = data.decode("utf-8", "replace")
    if "\0" in text[:4096]:
        raise ParseError(path, None, "not an FBX file: binary bytes, and no binary FBX header")
    line = 1
    top: list = []
    stack = [FbxNode("", [], top, 0)]
    current = None                      # the node whose properties are being read
    pos, size = 0, len(text)
    version = None
    while pos < size:
        m = _TOKEN.match(text, pos)
        if m is None:
            bad = text[pos:pos + 20].split()[0] if text[pos:pos + 20].split() else text[pos]
            raise ParseError(path, line, f"unexpected {bad!r}", token=bad)
        pos = m.end()
        kind = m.lastgroup
        value = m.group(kind)
        if kind == "newline":
            line += 1
            continue
        if kind in ("space", "comment"):
            if kind == "comment" and version is None:
                found = re.search(r"FBX (\d+)\.(\d+)\.(\d+)", value)
                if found:
                    version = int(found.group(1)) * 1000 + int(found.group(2)) * 100
            continue
        if kind == "name":
            current = FbxNode(value[:-1].strip(), [], [], line)
            stack[-1].children.append(current)
            continue
        if kind == "punct":
            if value == "{":
                if current is None:
                    raise ParseError(path, line, "'{' with no node name before it", token="{")
                if len(stack) > MAX_DEPTH:
                    raise ParseError(path, line, f"nodes nested deeper than {MAX_DEPTH} levels")
                stack.append(current)
                current = None
            elif value == "}":
                if len(stack) == 1:
                    raise ParseError(path, line, "'}' closes no node", token="}")
                closed = stack.pop()
                _fold_array(path, closed)
                current = None
            elif current is None:
                raise ParseError(path, line, "',' outside a node's values", token=",")
            continue
        if current is None:
            raise ParseError(path, line, f"value {value!r} outside any node", token=value)
        if kind == "string":
            current.props.append(value[1:-1].replace('""', '"'))
        elif kind == "number":
            current.props.append(_number(value))
        elif kind == "count":
            current.props.append(("count", int(value[1:])))
        else:
            current.props.append(value)             # a bare word: T, Y, W, N ...
    if len(stack) > 1:
        raise ParseError(path, stack[-1].where, f"node {stack[-1].name!r} opened here is "
                                                f"never closed (file truncated?)")
    if version is None:
        header = next((n for n in top if n.name == "FBXHeaderExtension"), None)
        ver = header.child("FBXVersion") if header else None
        version = int(ver.props[0]) if ver and ver.props else 0
    return FbxDocument(path, int(version), False, top)


def _number(text: str):
    if re.fullmatch(r"[-+]?\d+", text):
        return int(text)
    low = text.lower()
    if "#" in low or low.lstrip("+-")[:1] in ("i", "n", "s", "q"):
        # what C libraries print: 1.#INF, -1.#IND, #NAN (MSVC); inf, infinity, nan(...)
        sign = -1.0 if low.startswith("-") else 1.0
        return sign * float("inf") if "inf" in low else float("nan")
    return float(text)


def _fold_array(path, node: FbxNode) -> None:
    """7.x ASCII arrays: ``Name: *N { a: v, ... }`` becomes one array property of N values
    (float64 if any is not whole, else int64), as a binary file stores it."""
    if len(node.props) == 1 and isinstance(node.props[0], tuple) and \
            node.props[0][0] == "count":
        n = node.props[0][1]
        a = node.child("a")
        values = a.props if a is not None else []
        if len(values) != n:
            raise ParseError(path, node.where, f"array {node.name!r} states {n} values and "
                                               f"holds {len(values)}")
        bad = next((v for v in values if isinstance(v, bool) or
                    not isinstance(v, (int, float))), None)
        if bad is not None:
            raise ParseError(path, a.where, f"array {node.name!r} holds {bad!r}, not a "
                                            f"number", str(bad))
        floats = any(isinstance(v, float) for v in values)
        if not floats and any(not -2 ** 63 <= v < 2 ** 63 for v in values):
            raise ParseError(path, a.where, f"array {node.name!r} holds a whole number "
                                            f"beyond 64 bits")
        node.props = [np.array(values, dtype=np.float64 if floats else np.int64)]
        node.children = [c for c in node.children if c.name != "a"]
