"""FBX documents out: a tree of :class:`~mocap2usd.read.fbx.FbxNode` records as binary FBX
(7400, or 7500 and later with 64-bit records) or ASCII FBX 7.x, the exact inverse of
:mod:`mocap2usd.read.fbx`.

A property's FBX type comes from its Python type: ``bool`` C, ``int`` I (L beyond 32 bits),
``float`` D, ``str`` S, ``bytes`` R, numpy scalars by their dtype (``int16`` Y, ``int32`` I,
``int64`` L, ``float32`` F, ``float64`` D), numpy arrays ``f d i l b``; :class:`Int64` marks
an int that must be L (object ids, KTime). An object's name is written ``name\\x00\\x01Class``
in binary and ``Class::name`` in ASCII (:func:`object_name`). Arrays are zlib-compressed in
binary files above :data:`COMPRESS_ABOVE` bytes.

The binary framing follows what the FBX SDK writes: the 13-byte (25 from 7500) null record
after a node's children, and after a node with no properties and no children unless it
is the last of its siblings, and always after ``AnimationStack`` and ``AnimationLayer``
records; the file ends with the footer the SDK checks. ``FileId`` and ``CreationTime`` are
the fixed pair the SDK accepts (it ties one to the other).
"""

from __future__ import annotations

import struct
import zlib

import numpy as np

from ..read.fbx import BINARY_MAGIC, FbxNode

__all__ = ["Int64", "object_name", "encode_binary", "encode_ascii", "FILE_ID", "CREATION_TIME",
           "COMPRESS_ABOVE"]

#: The FileId / CreationTime pair the FBX SDK accepts in a file it did not write.
FILE_ID = bytes.fromhex("28b32aebb624ccc2bfc8b02aa92bfcf1")
CREATION_TIME = "1970-01-01 10:00:00:000"
_FOOTER_ID = bytes.fromhex("fabcab09d0c8d466b176fb831cf7267e")
_FOOTER_MAGIC = bytes.fromhex("f85a8c6adef5d97eece90ce3758f290b")
_ALWAYS_CLOSED = {"AnimationStack", "AnimationLayer"}
#: Arrays larger than this (bytes) are stored zlib-compressed in binary files.
COMPRESS_ABOVE = 128
_ARRAY_CODES = {np.dtype("float32"): b"f", np.dtype("float64"): b"d",
                np.dtype("int32"): b"i", np.dtype("int64"): b"l", np.dtype("bool"): b"b"}


class Int64(int):
    """An int written as FBX type L (64-bit) whatever its size: ids and KTime values."""


def object_name(name: str, cls: str, binary: bool) -> str:
    """An object's name as the file stores it: ``name\\x00\\x01Class`` (binary) or
    ``Class::name`` (ASCII)."""
    return f"{name}\x00\x01{cls}" if binary else f"{cls}::{name}"


# --- binary -----------------------------------------------------------------------------------

def _property(value, memo: dict | None = None) -> bytes:
    if isinstance(value, np.ndarray):
        if memo is not None and id(value) in memo:   # one array written many times (the
            return memo[id(value)][1]                # key times of every curve): packed once
        out = _array(value)
        if memo is not None:
            memo[id(value)] = (value, out)           # the array kept: its id stays its own
        return out
        if data.dtype not in _ARRAY_CODES:
            data = data.astype(np.float64 if data.dtype.kind == "f" else np.int64)
    if isinstance(value, (bool, np.bool_)):
        return b"C" + struct.pack("<B", 1 if value else 0)
    if isinstance(value, Int64) or isinstance(value, np.int64):
        return b"L" + struct.pack("<q", int(value))
    if isinstance(value, np.int16):
        return b"Y" + struct.pack("<h", int(value))
    if isinstance(value, np.float32):
        return b"F" + struct.pack("<f", float(value))
    if isinstance(value, (int, np.integer)):
        v = int(value)
        return b"I" + struct.pack("<i", v) if -2**31 <= v < 2**31 else b"L" + struct.pack("<q", v)
    if isinstance(value, (float, np.floating)):
        return b"D" + struct.pack("<d", float(value))
    if isinstance(value, str):
        raw = value.encode("utf-8")
        return b"S" + struct.pack("<I", len(raw)) + raw
    if isinstance(value, (bytes, bytearray)):
        return b"R" + struct.pack("<I", len(value)) + bytes(value)
    raise TypeError(f"no FBX property type for {type(value).__name__}")


def _array(value: np.ndarray) -> bytes:
    data = np.ascontiguousarray(value)
    if data.dtype not in _ARRAY_CODES:
        data = data.astype(np.float64 if data.dtype.kind == "f" else np.int64)
    raw = data.astype(data.dtype.newbyteorder("<"), copy=False).tobytes()
    code = _ARRAY_CODES[data.dtype]
    if len(raw) > COMPRESS_ABOVE:
        packed = zlib.compress(raw, 1)
        return code + struct.pack("<III", data.size, 1, len(packed)) + packed
    return code + struct.pack("<III", data.size, 0, len(raw)) + raw


def _record(node: FbxNode, start: int, last: bool, wide: bool, memo: dict,
            out: list) -> int:
    """Append one node record beginning at byte ``start`` of the file to ``out`` (a list
    of byte strings); return where it ends."""
    props = b"".join(_property(p, memo) for p in node.props)
    name = node.name.encode("ascii")
    head = 24 if wide else 12
    null = b"\0" * (head + 1)
    slot = len(out)
    out.append(b"")                      # the record's head, once its end is known
    at = start + head + 1 + len(name) + len(props)
    for i, child in enumerate(node.children):
        at = _record(child, at, i == len(node.children) - 1, wide, memo, out)
    if node.children or (not node.props and not last) or node.name in _ALWAYS_CLOSED:
        out.append(null)
        at += len(null)
    meta = struct.pack("<QQQ" if wide else "<III", at, len(node.props), len(props))
    out[slot] = meta + bytes([len(name)]) + name + props
    return at


def encode_binary(nodes: list, version: int = 7400) -> list:
    """The top-level ``nodes`` as a binary FBX file of ``version``: its bytes as a list of
    pieces (write them in order; never joined, so a long take's file is not held twice)."""
    wide = version >= 7500
    out = [BINARY_MAGIC, b"\x1a\x00", struct.pack("<I", version)]
    at = sum(len(p) for p in out)
    memo = {}
    for i, node in enumerate(nodes):
        at = _record(node, at, i == len(nodes) - 1, wide, memo, out)
    out.append(b"\0" * (25 if wide else 13))
    at += 25 if wide else 13
    out += [_FOOTER_ID, b"\0" * 4]
    at += 20
    pad = ((at + 15) & ~15) - at
    out += [b"\0" * (pad or 16), struct.pack("<I", version), b"\0" * 120, _FOOTER_MAGIC]
    return out


# --- ASCII ------------------------------------------------------------------------------------

def _text(value) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "T" if value else "F"   # FBX ASCII writes a bool property (C) as T or F
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, str):
        return '"' + value.replace('"', "&quot;") + '"'
    if isinstance(value, (bytes, bytearray)):
        return '"' + bytes(value).hex() + '"'
    raise TypeError(f"no FBX ASCII form for {type(value).__name__}")


def _array_text(value: np.ndarray) -> str:
    data = np.asarray(value).ravel()
    if data.dtype.kind == "f":
        # shortest round-trip text of each value in its own precision
        items = [repr(float(v)) if data.dtype == np.float64 else
                 np.format_float_positional(v, unique=True, trim="-") for v in data]
    else:
        items = [str(int(v)) for v in data.astype(np.int64)]
    return ",".join(items)


def encode_ascii(nodes: list, version: int = 7400) -> list:
    """The top-level ``nodes`` as an ASCII FBX file of ``version`` (7.x layout): its bytes
    as a list of pieces, as :func:`encode_binary`."""
    major, minor = divmod(version // 100, 10)
    lines = [f"; FBX {major}.{minor}.0 project file", "; written by mocap2usd", ""]
    stack = [(n, 0, False) for n in reversed(nodes)]
    while stack:
        node, depth, closing = stack.pop()
        pad = "\t" * depth
        if closing:
            lines.append(pad + "}")
            continue
        arrays = [p for p in node.props if isinstance(p, np.ndarray)]
        if arrays:                       # 7.x: Name: *N { a: v,v,... }
            data = arrays[0]
            lines += [f"{pad}{node.name}: *{np.asarray(data).size} {{",
                      f"{pad}\ta: {_array_text(data)}", f"{pad}}}"]
            continue
        values = ", ".join(_text(p) for p in node.props)
        head = f"{pad}{node.name}: {values}".rstrip()
        if node.children or not node.props:
            lines.append(head + " {")
            stack.append((node, depth, True))
            stack.extend((c, depth + 1, False) for c in reversed(node.children))
        else:
            lines.append(head)
    return [("\n".join(lines) + "\n").encode("utf-8")]
