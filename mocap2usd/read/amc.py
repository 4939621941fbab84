"""Read Acclaim AMC motion files into arrays.

The body is tokenised with numpy over the raw bytes (whitespace is any byte <= 32), so a
3,000-frame take reads in tens of milliseconds; there is no per-frame Python loop. Bone
lines may come in any order inside a frame. Values end up in
:class:`~mocap2usd.read.model.Motion` with angles in radians.

Header keywords: ``:FULLY-SPECIFIED``, ``:DEGREES`` (the default), ``:RADIANS`` and
``:FORCE-ALL-JOINTS-BE-3DOF`` (every bone with dofs carries three rotations: its listed dofs
first, then the missing ones of rx, ry, rz in x, y, z order; they compose in x, y, z order).
"""

from __future__ import annotations

import hashlib
import os
import re
import warnings

import numpy as np
from numpy.lib.stride_tricks import as_strided

from ..errors import ParseError, UsageError, located_warning
from .model import ROTATION_DOFS, Motion, Skeleton
from ..options import GAP_POLICIES, MISSING_POLICIES
from .text import decode_text

__all__ = ["read_amc", "parse_amc"]

_FRAME_NUMBER = re.compile(rb"-?\d+")
#: Frame numbers beyond this are not exact as time codes (float64): refused.
MAX_FRAME_NUMBER = 2 ** 53
#: A number token as the fast path reads it (no underscores, no Unicode spaces).
_NUMBER = re.compile(rb"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?|[+-]?(inf|infinity|nan)",
                     re.IGNORECASE)
#: Bytes below 32 that may separate tokens; any other control byte is an error.
_SEPARATORS = (9, 10, 11, 12, 13)
_KNOWN_KEYWORDS = (":FULLY-SPECIFIED", ":DEGREES", ":RADIANS", ":FORCE-ALL-JOINTS-BE-3DOF")


def read_amc(path, skeleton: Skeleton, missing: str = "error", gaps: str = "error") -> Motion:
    """Read an AMC file against ``skeleton``.

    ``missing`` says what to do with a bone absent from a frame: ``"error"`` (default),
    ``"hold"`` (previous frame's value; leading gaps take the first value present) or
    ``"rest"`` (zeros). Filled counts are in ``Motion.missing``. ``gaps`` says what to do
    with frame numbers that skip: ``"error"`` (default), ``"hold"`` (repeat the frame before
    the gap) or ``"interpolate"`` (linearly, per dof value), with a warning naming the gap.
    """
    with open(path, "rb") as fh:
        data = fh.read()
    return parse_amc(data, skeleton, path, missing=missing, gaps=gaps)


def _channels_for(skeleton: Skeleton, force_3dof: bool):
    """Per bone: the dofs in AMC column order and the rotation dofs in composition order."""
    dofs, compose = [], []
    for i, b in enumerate(skeleton.bones):
        d = tuple(b.dofs)
        if force_3dof and i > 0 and d:
            d = d + tuple(r for r in ROTATION_DOFS if r not in d)
            compose.append(ROTATION_DOFS)
        else:
            compose.append(tuple(x for x in d if x in ROTATION_DOFS))
        dofs.append(d)
    return dofs, compose


def parse_amc(data: bytes, skeleton: Skeleton, path="<amc>", missing: str = "error",
              gaps: str = "error") -> Motion:
    """Parse AMC bytes against ``skeleton``; ``path`` is only used in messages.

    Steps: header (keywords up to the first frame number) -> scan (the body tokenised in
    chunks) -> checks (frame numbers, bone names, value counts, finiteness, duplicates) ->
    assemble the (F, C) array (filling missing bones by the policy).
    """
    path = os.fspath(path)
    digest = hashlib.sha256(data).hexdigest()       # of the bytes as read, for provenance
    if missing not in MISSING_POLICIES:
        raise UsageError(f"<<missing>> must be one of {', '.join(MISSING_POLICIES)}, not "
                         f"{missing!r}")
    if gaps not in GAP_POLICIES:
        raise UsageError(f"<<gaps>> must be one of {', '.join(GAP_POLICIES)}, not {gaps!r}")

    def error(line, msg, token=None):
        return ParseError(path, line, msg, token)

    data = _normalise_line_ends(data)
    head = _read_header(data, path, error)
    radians, force_3dof = _angle_mode(head, skeleton, path, error)
    dofs, compose = _channels_for(skeleton, force_3dof)
    width = np.array([len(d) for d in dofs], dtype=np.int64)
    tokens_of = _LineLookup(data)

    body = _scan_body(data, head, skeleton, error, tokens_of)
    gap_at = _check_frame_numbers(body, error, gaps)
    _resolve_bone_names(body, skeleton, error, tokens_of)
    _check_value_counts(body, width, dofs, skeleton, error, tokens_of)
    _check_finite(body, skeleton, error, tokens_of)
    out, missing_counts = _assemble(body, width, skeleton, missing, error)

    warn_list = head["warnings"]
    if gap_at is not None:
        body["frame_numbers"], out = _fill_gaps(body["frame_numbers"], out, gaps)
        warn_list.append(located_warning(path, gap_at[0], gap_at[1]))
    if missing_counts:
        total = sum(missing_counts.values())
        warn_list.append(located_warning(path, None, f"filled {total} missing bone line"
                                                     f"{'s' if total != 1 else ''} with "
                                                     f"policy '{missing}'"))
    nb = len(skeleton)
    channels = [(b, d) for b in range(nb) for d in dofs[b]]
    if not radians:
        rot = np.array([d in ROTATION_DOFS for _, d in channels], dtype=bool)
        out[:, rot] = np.radians(out[:, rot])
    offsets = np.concatenate([[0], np.cumsum(width)])
    columns = [slice(int(offsets[b]), int(offsets[b + 1])) for b in range(nb)]
    return Motion(path=path, skeleton=skeleton, frames=body["frame_numbers"], values=out,
                  channels=channels, columns=columns, compose=compose, header=head["lines"],
                  radians=radians, force_3dof=force_3dof, missing_policy=missing,
                  missing=missing_counts, warnings=warn_list, sha256=digest)


# --- step 1: header --------------------------------------------------------------------------

def _normalise_line_ends(data: bytes) -> bytes:
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    if b"\r" in data:
        data = data.replace(b"\r\n", b"\n")
        if b"\r" in data:      # old Mac line ends
            data = data.replace(b"\r", b"\n")
    return data


def _read_header(data: bytes, path, error) -> dict:
    """Header lines and keywords up to the first line that is only an integer:
    ``lines``, ``flags``, ``warnings``, ``body_start`` (byte) and ``body_line``."""
    header, flags, warn_list = [], set(), []
    pos, line_no = 0, 1
    body_start = None
    while pos < len(data):
        nl = data.find(b"\n", pos)
        end = len(data) if nl < 0 else nl
        raw = data[pos:end]
        content = raw.split(b"#", 1)[0].strip()
        if raw.strip():
            header.append(decode_text(raw.strip()))
        if content:
            if _FRAME_NUMBER.fullmatch(content):
                header.pop()
                body_start = pos
                break
            if content.startswith(b":"):
                kw = decode_text(content).split()[0].upper()
                if kw in _KNOWN_KEYWORDS:
                    flags.add(kw)
                else:
                    warn_list.append(located_warning(path, line_no, f"unknown header keyword "
                                                                    f"{kw} ignored"))
            else:
                tok = decode_text(content).split()[0]
                raise error(line_no, f"expected a frame number before any bone line, got "
                                     f"'{tok}'", tok)
        pos = end + 1
        line_no += 1
    if body_start is None:
        raise error(None, "no frames (no line holding a frame number)")
    return {"lines": header, "flags": flags, "warnings": warn_list, "body_start": body_start,
            "body_line": line_no}


def _angle_mode(head, skeleton, path, error):
    """(radians, force_3dof) from the header keywords and the skeleton's angle unit."""
    flags = head["flags"]
    if ":RADIANS" in flags and ":DEGREES" in flags:
        raise error(None, "header says both :DEGREES and :RADIANS")
    if ":RADIANS" in flags:
        radians = True
    elif ":DEGREES" in flags:
        radians = False
        if skeleton.radians:
            head["warnings"].append(located_warning(
                path, None, "the ASF says 'angle rad' but the AMC says :DEGREES; the AMC "
                            "values are read as degrees"))
    else:
        radians = skeleton.radians
    return radians, ":FORCE-ALL-JOINTS-BE-3DOF" in flags


# --- step 2: scan ----------------------------------------------------------------------------

def _scan_body(data, head, skeleton, error, tokens_of) -> dict:
    """The body tokenised in chunks cut at frame markers (bounded temporaries), as arrays
    over non-empty lines: ``line`` (file line numbers), ``is_marker``; over frames:
    ``frame_numbers``, ``markers`` (line index); over bone lines: ``bone_lines`` (line
    index), ``bone_of``, ``nvals``, ``vstart``; and every number in ``values``."""
    names = _NameTable(skeleton)
    parts = []
    value_offset = 0
    line_offset = head["body_line"]
    for lo, hi in _chunks(data, head["body_start"]):
        chunk = data[lo:hi]
        scan = _scan(chunk, names)
        scan["line"] = scan.pop("line_index") + line_offset
        scan["vstart"] += value_offset
        if scan["bad_marker"] is not None:
            line = int(scan["bad_marker"]) + line_offset
            tok = tokens_of(line)[0]
            raise error(line, f"frame number {tok} is too large (time codes are exact only "
                              f"below 2^53)", tok)
        if scan["values"] is None:
            _raise_bad_number(error, scan, tokens_of, skeleton)
        value_offset += len(scan["values"])
        line_offset += chunk.count(b"\n")
        parts.append(scan)
    # one key at a time, freeing the chunks' arrays as it goes: the body is never held twice
    body = {}
    for k in ("line", "is_marker", "frame_numbers", "bone_of", "nvals", "vstart", "values"):
        joined = np.concatenate([p.pop(k) for p in parts])
        body[k] = joined if k == "frame_numbers" else _narrow(joined)
    body["markers"] = _narrow(np.flatnonzero(body["is_marker"]))
    body["bone_lines"] = _narrow(np.flatnonzero(~body["is_marker"]))
    return body


def _narrow(a: np.ndarray) -> np.ndarray:
    """An int64 index array as int32 when its values fit (they do for any take below
    ~2^31 lines or values), to halve the reader's memory per frame; others unchanged."""
    if a.dtype != np.int64 or not len(a):
        return a
    if -2**31 <= int(a.min()) and int(a.max()) < 2**31:
        return a.astype(np.int32)
    return a


# --- step 3: checks --------------------------------------------------------------------------

def _check_frame_numbers(body, error, policy="error"):
    """None, or (line, warning) for frame numbers that skip under a filling policy."""
    frame_numbers, lines = body["frame_numbers"], body["line"]
    step = np.diff(frame_numbers)
    back = np.flatnonzero(step < 1)
    skips = np.flatnonzero(step > 1)
    # the first problem in the file first: a gap above a repeat is named before it
    bad = np.union1d(back, skips) if policy == "error" else back
    if len(bad):
        g = int(bad[0])
        a, b = int(frame_numbers[g]), int(frame_numbers[g + 1])
        what = "repeats" if b == a else ("goes back to" if b < a else "skips to")
        hint = "" if b <= a else " (use <<gaps=hold>> or <<gaps=interpolate>> to fill)"
        raise error(int(lines[body["markers"][g + 1]]), f"frame number {b} after frame "
                                                        f"{a}: the take {what} {b} (frames "
                                                        f"must increase by one){hint}",
                    str(b))
    if not len(skips):
        return None
    g = int(skips[0])
    a, b = int(frame_numbers[g]), int(frame_numbers[g + 1])
    total = int((step[skips] - 1).sum())
    how = "holding the frame before" if policy == "hold" else "interpolating linearly"
    return (int(lines[body["markers"][g + 1]]),
            f"frames {a + 1}-{b - 1} are missing after frame {a} ({total} missing frame"
            f"{'s' if total != 1 else ''} in {len(skips)} gap{'s' if len(skips) != 1 else ''}"
            f"): filled by {how} (gaps='{policy}')")


def _fill_gaps(frames: np.ndarray, values: np.ndarray, policy: str):
    """(every frame number from first to last, (F, C) values with the gaps filled)."""
    full = np.arange(int(frames[0]), int(frames[-1]) + 1, dtype=np.int64)
    if policy == "hold":
        return full, values[np.searchsorted(frames, full, side="right") - 1]
    out = np.empty((len(full), values.shape[1]))
    for c in range(values.shape[1]):
        out[:, c] = np.interp(full, frames, values[:, c])
    return full, out


def _resolve_bone_names(body, skeleton, error, tokens_of):
    """Names the exact match missed: a unique case-insensitive match, else an error."""
    bone_of, lines, bone_lines = body["bone_of"], body["line"], body["bone_lines"]
    unknown = np.flatnonzero(bone_of < 0)
    if not len(unknown):
        return
    lower = {}
    for i, name in enumerate(skeleton.names):
        lower.setdefault(name.lower(), []).append(i)
    for u in unknown.tolist():
        name = tokens_of(int(lines[bone_lines[u]]))[0]
        hit = lower.get(name.lower(), [])
        if len(hit) != 1:
            raise error(int(lines[bone_lines[u]]),
                        f"unknown bone '{name}' (not in {os.path.basename(skeleton.path)})",
                        name)
        bone_of[u] = hit[0]


def _check_value_counts(body, width, dofs, skeleton, error, tokens_of):
    bone_of, nvals, lines, bone_lines = (body["bone_of"], body["nvals"], body["line"],
                                         body["bone_lines"])
    bad = np.flatnonzero(nvals != width[bone_of])
    if not len(bad):
        return
    i = int(bad[0])
    b = int(bone_of[i])
    line = int(lines[bone_lines[i]])
    got, want = int(nvals[i]), int(width[b])
    tail = ""
    if bone_lines[i] == len(lines) - 1 and got < want:
        tail = " (the last frame is truncated)"
    listed = " ".join(dofs[b]) if dofs[b] else "no dofs"
    extra = tokens_of(line)[1 + want] if got > want else None
    raise error(line, f"bone '{skeleton.bones[b].name}' has {got} value"
                      f"{'s' if got != 1 else ''}, its dofs need {want} ({listed}){tail}",
                extra)


def _check_finite(body, skeleton, error, tokens_of):
    values, vstart = body["values"], body["vstart"]
    finite = np.isfinite(values)
    if finite.all():
        return
    v = int(np.flatnonzero(~finite)[0])
    i = int(np.searchsorted(vstart, v, side="right")) - 1
    line = int(body["line"][body["bone_lines"][i]])
    tok = tokens_of(line)[1 + v - int(vstart[i])]
    raise error(line, f"bone '{skeleton.bones[int(body['bone_of'][i])].name}': '{tok}' is "
                      f"not a finite number", tok)


# --- step 4: assemble ------------------------------------------------------------------------

def _assemble(body, width, skeleton, missing, error):
    """The (F, C) value array and the missing-bone counts {bone name: frames filled}."""
    is_marker, bone_of, values, vstart = (body["is_marker"], body["bone_of"], body["values"],
                                          body["vstart"])
    lines, markers, bone_lines = body["line"], body["markers"], body["bone_lines"]
    frame_numbers = body["frame_numbers"]
    nframes = len(markers)
    # int32 where it fits (frames < MAX_FRAMES): these arrays are per bone line
    frame_of = _narrow(np.cumsum(is_marker, dtype=np.int64)[bone_lines] - 1)
    nb = len(skeleton)
    occupied = np.bincount(frame_of.astype(np.int64) * nb + bone_of,
                           minlength=nframes * nb).reshape(nframes, nb)
    dup = np.argwhere(occupied > 1)
    if len(dup):
        f, b = (int(x) for x in dup[0])
        where = lines[bone_lines[(frame_of == f) & (bone_of == b)]]
        raise error(int(where[1]), f"bone '{skeleton.bones[b].name}' appears twice in "
                                   f"frame {int(frame_numbers[f])} (lines {int(where[0])} and "
                                   f"{int(where[1])})", skeleton.bones[b].name)
    needs = width > 0
    absent = (occupied == 0) & needs[None, :]
    del occupied
    missing_counts = {}
    if absent.any():
        f, b = (int(x) for x in np.argwhere(absent)[0])
        if missing == "error":
            last_only = bool(absent[:-1].sum() == 0)
            msg = (f"the last frame ({int(frame_numbers[f])}) is truncated: it has no line for "
                   f"bone '{skeleton.bones[b].name}'" if last_only else
                   f"frame {int(frame_numbers[f])} has no line for bone "
                   f"'{skeleton.bones[b].name}'")
            raise error(int(lines[markers[f]]),
                        msg + " (use <<missing=hold>> or <<missing=rest>> to fill)",
                        skeleton.bones[b].name)
        for b in np.flatnonzero(absent.any(axis=0)).tolist():
            missing_counts[skeleton.bones[b].name] = int(absent[:, b].sum())

    offsets = np.concatenate([[0], np.cumsum(width)])
    out = np.zeros((nframes, int(offsets[-1])), dtype=np.float64)
    order = _narrow(np.argsort(bone_of, kind="stable"))
    bounds = np.concatenate([[0], np.cumsum(np.bincount(bone_of, minlength=nb))])
    for b in np.flatnonzero(needs).tolist():
        sel = order[bounds[b]:bounds[b + 1]]
        k = int(width[b])
        cols = slice(int(offsets[b]), int(offsets[b]) + k)
        out[frame_of[sel], cols] = values[vstart[sel][:, None] + np.arange(k)]
        if missing == "hold" and absent[:, b].all():
            raise error(None, f"bone '{skeleton.bones[b].name}' has no line in any frame: "
                              f"<<missing=hold>> has nothing to hold (use <<missing=rest>> to "
                              f"keep it at rest)", skeleton.bones[b].name)
        if missing == "hold" and absent[:, b].any():
            present = ~absent[:, b]
            idx = np.where(present, np.arange(nframes), -1)
            idx = np.maximum.accumulate(idx)
            idx[idx < 0] = np.flatnonzero(present)[0] if present.any() else 0
            if present.any():
                out[:, cols] = out[idx, cols]
    return out, missing_counts


CHUNK_BYTES = 8 << 20
_MARKER_LINE = re.compile(rb"\n[ \t]*-?\d+[ \t\r]*(?=\n|$)")


def _chunks(data: bytes, start: int):
    """(lo, hi) byte ranges of the body, each starting at a frame-number line."""
    lo = start
    while lo < len(data):
        hi = len(data)
        if hi - lo > CHUNK_BYTES:
            m = _MARKER_LINE.search(data, lo + CHUNK_BYTES)
            if m:
                hi = m.start() + 1
        yield lo, hi
        lo = hi


class _LineLookup:
    """Tokens of one file line, for error messages only (splits the file on first use)."""

    def __init__(self, data):
        self.data = data
        self.lines = None

    def raw(self, line) -> bytes:
        """The bytes of one file line, comment cut."""
        if self.lines is None:
            self.lines = self.data.split(b"\n")
        return self.lines[line - 1].split(b"#", 1)[0]

    def tokens(self, line):
        """The tokens of one line as the fast path sees them (any byte <= 32 separates)."""
        raw = self.raw(line).strip(bytes(range(33)))
        return [decode_text(t) for t in re.split(rb"[\x00-\x20]+", raw)] if raw else []

    __call__ = tokens


class _NameTable:
    """Bone names as zero-padded uint64 words, for exact vectorised matching."""

    def __init__(self, skeleton):
        names = [n.encode("utf-8") for n in skeleton.names]
        self.width = -(-(max(len(n) for n in names) + 1) // 8) * 8
        table = np.zeros((len(names), self.width), dtype=np.uint8)
        for i, n in enumerate(names):
            table[i, :len(n)] = np.frombuffer(n, dtype=np.uint8)
        self.words = table.view(np.uint64)
        self.mix = np.array([0x9E3779B97F4A7C15 ** k % 2**64
                             for k in range(1, self.words.shape[1] + 1)], dtype=np.uint64)
        keys = (self.words * self.mix).sum(axis=1, dtype=np.uint64)
        self.order = np.argsort(keys)
        self.sorted_keys = keys[self.order]
        masks = np.zeros((self.width + 1, self.width), dtype=np.uint8)
        for k in range(self.width + 1):
            masks[k, :k] = 0xFF
        self.masks = masks.view(np.uint64)

    def match(self, bb, starts, ends):
        """Bone index of each token [start, end) of ``bb`` (-1 if it names no bone)."""
        width = self.width
        lengths = ends - starts
        padded = np.concatenate([bb, np.zeros(width, dtype=np.uint8)])
        # every byte offset as the start of a width-byte row: gathering rows copies each
        # name's window in one go; a per-length mask then zeroes the bytes past the name
        rows = as_strided(padded, shape=(len(padded) - width + 1, width), strides=(1, 1))
        words = rows[starts].view(np.uint64) & self.masks[np.minimum(lengths, width)]
        keys = (words * self.mix).sum(axis=1, dtype=np.uint64)      # wrapping hash
        pos = np.minimum(np.searchsorted(self.sorted_keys, keys), len(self.order) - 1)
        cand = self.order[pos]
        ok = (self.words[cand] == words).all(axis=1) & (lengths < width)
        return np.where(ok, cand, -1).astype(np.int64)


def _scan(chunk: bytes, names: _NameTable) -> dict:
    """Tokenise one chunk of AMC body (starting at a frame-number line) with numpy.

    Whitespace is any byte <= 32. Returns, per non-empty line: ``line_index`` (0-based in
    the chunk), ``is_marker``; per marker: ``frame_numbers``; per bone line: ``bone_of``
    (-1 unknown), ``nvals`` and ``vstart`` (its first value in ``values``); ``values``: every
    non-name token as float64, or None if some token is not a number.
    """
    if b"#" in chunk:
        chunk = re.sub(rb"#[^\n]*", b"", chunk)
    bb = np.frombuffer(chunk, dtype=np.uint8)
    ws = np.empty(len(bb) + 2, dtype=bool)
    ws[0] = ws[-1] = True
    np.less_equal(bb, 32, out=ws[1:-1])
    edges = np.flatnonzero(ws[1:] != ws[:-1])
    del ws
    tok_start, tok_end = edges[0::2], edges[1::2]
    newlines = np.flatnonzero(bb == 10)
    # tokens before each newline -> tokens per line (fewer searches than token -> line)
    before = np.searchsorted(tok_start, newlines)
    counts = np.diff(np.concatenate([[0], before, [len(tok_start)]]))
    line_index = np.flatnonzero(counts)
    ntok = counts[line_index]
    first = np.cumsum(ntok) - ntok

    single = np.flatnonzero(ntok == 1)
    single_tok = [chunk[tok_start[t]:tok_end[t]] for t in first[single].tolist()]
    is_marker = np.zeros(len(line_index), dtype=bool)
    marks = [bool(_FRAME_NUMBER.fullmatch(t)) for t in single_tok]
    is_marker[single] = marks
    numbers = [int(t) for t, m in zip(single_tok, marks) if m]
    huge = [k for k, n in enumerate(numbers) if abs(n) >= MAX_FRAME_NUMBER]
    bad_marker = int(line_index[single[np.flatnonzero(marks)[huge[0]]]]) if huge else None
    frame_numbers = np.array([0 if abs(n) >= MAX_FRAME_NUMBER else n for n in numbers],
                             dtype=np.int64)
    bone_lines = np.flatnonzero(~is_marker)
    name_tok = first[bone_lines]
    bone_of = names.match(bb, tok_start[name_tok], tok_end[name_tok])
    names_before = np.cumsum(~is_marker)[bone_lines]                  # inclusive
    values = _numbers(bb, tok_start[name_tok], tok_end[name_tok],
                      len(tok_start) - len(bone_lines))
    return {"line_index": line_index, "is_marker": is_marker, "frame_numbers": frame_numbers,
            "bone_of": bone_of, "nvals": ntok[bone_lines] - 1,
            "vstart": name_tok + 1 - names_before, "values": values,
            "bad_marker": bad_marker}


def _numbers(bb, starts, ends, expected):
    """Every token but the names, as float64 (numpy parses them in C); None on a bad one."""
    lengths = ends - starts
    # byte offsets of every name character, without a pass over the whole buffer
    offsets = np.repeat(starts - (np.cumsum(lengths) - lengths), lengths) + \
        np.arange(int(lengths.sum()))
    control = bb < 32
    if control.any() and not np.isin(bb[control], _SEPARATORS).all():
        return None                     # a stray control byte: the slow path names it
    buf = bb.copy()
    buf[offsets] = 32
    del offsets
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            values = np.fromstring(buf.tobytes(), dtype=np.float64, sep=" ")
        except (DeprecationWarning, ValueError):
            return None
    return values if len(values) == expected else None


def _raise_bad_number(error, scan, tokens_of, skeleton):
    """Slow path, only on bad input: find the first byte or token that is not a number,
    tokenising exactly as the fast path does (any byte <= 32 separates)."""
    bone_lines = np.flatnonzero(~scan["is_marker"])
    for i, li in enumerate(bone_lines.tolist()):
        line = int(scan["line"][li])
        raw = tokens_of.raw(line)
        bad = [c for c in raw if c < 32 and c not in _SEPARATORS]
        b = int(scan["bone_of"][i])
        toks = re.split(rb"[\x00-\x20]+", raw.strip(bytes(range(33))))
        name = skeleton.bones[b].name if b >= 0 else decode_text(toks[0])
        if bad:
            raise error(line, f"bone '{name}': unexpected control byte 0x{bad[0]:02x} "
                              f"(not a number, not white space)", f"\\x{bad[0]:02x}")
        for tok in toks[1:]:
            if not _NUMBER.fullmatch(tok):
                text = decode_text(tok)
                raise error(line, f"bone '{name}': {text!r} is not a finite number", text)
    first = int(scan["line"][0]) if len(scan["line"]) else None
    raise error(first, "could not read the numbers of the frames from here on (unexpected "
                       "token)")
