"""Read Acclaim AMC motion files into arrays.

The body is tokenised with numpy over the raw bytes (whitespace is any byte <= 32), so a
3,000-frame take reads in tens of milliseconds; there is no per-frame Python loop. Bone
lines may come in any order inside a frame. Values end up in
:class:`~mocap2usd.model.Motion` with angles in radians.

Header keywords: ``:FULLY-SPECIFIED``, ``:DEGREES`` (the default), ``:RADIANS`` and
``:FORCE-ALL-JOINTS-BE-3DOF`` (every bone with dofs carries three rotations: its listed dofs
first, then the missing ones of rx, ry, rz in x, y, z order; they compose in x, y, z order).
"""

from __future__ import annotations

import os
import re
import warnings

import numpy as np

from .errors import ParseError, decode_text
from .model import ROTATION_DOFS, Motion, Skeleton

MISSING_POLICIES = ("error", "hold", "rest")
_FRAME_NUMBER = re.compile(rb"\d+")
_KNOWN_KEYWORDS = (":FULLY-SPECIFIED", ":DEGREES", ":RADIANS", ":FORCE-ALL-JOINTS-BE-3DOF")


def read_amc(path, skeleton: Skeleton, missing: str = "error") -> Motion:
    """Read an AMC file against ``skeleton``.

    ``missing`` says what to do with a bone absent from a frame: ``"error"`` (default),
    ``"hold"`` (previous frame's value; leading gaps take the first value present) or
    ``"rest"`` (zeros). Filled counts are in ``Motion.missing``.
    """
    with open(path, "rb") as fh:
        data = fh.read()
    return parse_amc(data, skeleton, path, missing=missing)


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


def parse_amc(data: bytes, skeleton: Skeleton, path="<amc>", missing: str = "error") -> Motion:
    """Parse AMC bytes against ``skeleton``; ``path`` is only used in messages."""
    path = os.fspath(path)
    if missing not in MISSING_POLICIES:
        raise ValueError(f"missing must be one of {', '.join(MISSING_POLICIES)}, not {missing!r}")
    warn_list = []

    def error(line, msg, token=None):
        return ParseError(path, line, msg, token)

    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    if b"\r" in data:
        data = data.replace(b"\r\n", b"\n")
        if b"\r" in data:      # old Mac line ends
            data = data.replace(b"\r", b"\n")

    # --- header: up to the first line that is only an integer --------------------------
    header, flags = [], set()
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
                    warn_list.append(f"{path}:{line_no}: warning: unknown header keyword "
                                     f"{kw} ignored")
            else:
                tok = decode_text(content).split()[0]
                raise error(line_no, f"expected a frame number before any bone line, got "
                                     f"'{tok}'", tok)
        pos = end + 1
        line_no += 1
    if body_start is None:
        raise error(None, "no frames (no line holding a frame number)")
    first_body_line = line_no
    if ":RADIANS" in flags and ":DEGREES" in flags:
        raise error(None, "header says both :DEGREES and :RADIANS")
    if ":RADIANS" in flags:
        radians = True
    elif ":DEGREES" in flags:
        radians = False
        if skeleton.radians:
            warn_list.append(f"{path}: warning: the ASF says 'angle rad' but the AMC says "
                             f":DEGREES; the AMC values are read as degrees")
    else:
        radians = skeleton.radians
    force_3dof = ":FORCE-ALL-JOINTS-BE-3DOF" in flags

    body = data[body_start:]
    if b"#" in body:
        body = re.sub(rb"#[^\n]*", b"", body)
    bb = np.frombuffer(body, dtype=np.uint8)

    # --- tokens: start/end byte offsets and the line each one is on ----------------------
    ws = np.empty(len(bb) + 2, dtype=bool)
    ws[0] = ws[-1] = True
    np.less_equal(bb, 32, out=ws[1:-1])
    edges = np.flatnonzero(ws[1:] != ws[:-1])
    tok_start, tok_end = edges[0::2], edges[1::2]
    newlines = np.flatnonzero(bb == 10)
    tok_line = np.searchsorted(newlines, tok_start)
    counts = np.bincount(tok_line, minlength=len(newlines) + 1)
    lines = np.flatnonzero(counts)                 # body-relative indices of non-empty lines
    ntok = counts[lines]
    first = np.cumsum(ntok) - ntok                 # index of each line's first token

    def line_of(i):
        """File line number of non-empty body line i."""
        return int(lines[i]) + first_body_line

    def token(t):
        return decode_text(body[tok_start[t]:tok_end[t]])

    single = np.flatnonzero(ntok == 1)
    is_marker = np.zeros(len(lines), dtype=bool)
    marker_tok = [body[tok_start[first[i]]:tok_end[first[i]]] for i in single.tolist()]
    is_marker[single] = [bool(_FRAME_NUMBER.fullmatch(t)) for t in marker_tok]
    markers = np.flatnonzero(is_marker)
    frame_numbers = np.array([int(t) for t, m in zip(marker_tok, is_marker[single]) if m],
                             dtype=np.int64)
    gaps = np.flatnonzero(np.diff(frame_numbers) != 1)
    if len(gaps):
        g = int(gaps[0])
        a, b = int(frame_numbers[g]), int(frame_numbers[g + 1])
        what = "repeats" if b == a else ("goes back to" if b < a else "skips to")
        raise error(line_of(markers[g + 1]), f"frame number {b} after frame {a}: the take "
                                             f"{what} {b} (frames must increase by one)", str(b))
    nframes = len(markers)

    # --- bone lines: which bone, which frame --------------------------------------------
    bone_lines = np.flatnonzero(~is_marker)
    frame_of = np.cumsum(is_marker)[bone_lines] - 1
    bone_of = _match_names(body, bb, tok_start[first[bone_lines]], tok_end[first[bone_lines]],
                           skeleton)
    unknown = np.flatnonzero(bone_of < 0)
    if len(unknown):
        lower = {}
        for i, name in enumerate(skeleton.names):
            lower.setdefault(name.lower(), []).append(i)
        for u in unknown.tolist():
            name = token(first[bone_lines[u]])
            hit = lower.get(name.lower(), [])
            if len(hit) != 1:
                raise error(line_of(bone_lines[u]), f"unknown bone '{name}' (not in "
                                                    f"{os.path.basename(skeleton.path)})", name)
            bone_of[u] = hit[0]

    dofs, compose = _channels_for(skeleton, force_3dof)
    width = np.array([len(d) for d in dofs], dtype=np.int64)
    nvals = ntok[bone_lines] - 1
    bad = np.flatnonzero(nvals != width[bone_of])
    if len(bad):
        i = int(bad[0])
        b = int(bone_of[i])
        li = bone_lines[i]
        got, want = int(nvals[i]), int(width[b])
        tail = ""
        if li == len(lines) - 1 and got < want:
            tail = " (the last frame is truncated)"
        listed = " ".join(dofs[b]) if dofs[b] else "no dofs"
        extra = token(first[li] + 1 + want) if got > want else None
        raise error(line_of(li), f"bone '{skeleton.bones[b].name}' has {got} value"
                                 f"{'s' if got != 1 else ''}, its dofs need {want} "
                                 f"({listed}){tail}", extra)

    # --- numbers: blank the names out and let numpy parse the rest in C ----------------
    values = _parse_numbers(body, bb, tok_start, tok_end, first[bone_lines],
                            len(tok_start) - len(bone_lines))
    if values is None or not np.isfinite(values).all():
        _raise_bad_number(error, values, body, tok_start, tok_end, first, lines, bone_lines,
                          bone_of, skeleton, line_of, decode_text)
    # value index of each bone line's first value
    names_before = np.cumsum(~is_marker)[bone_lines]           # inclusive
    vstart = first[bone_lines] + 1 - names_before

    # --- assemble (F, C) ------------------------------------------------------------------
    nb = len(skeleton)
    occupied = np.bincount(frame_of * nb + bone_of, minlength=nframes * nb).reshape(nframes, nb)
    dup = np.argwhere(occupied > 1)
    if len(dup):
        f, b = (int(x) for x in dup[0])
        where = bone_lines[(frame_of == f) & (bone_of == b)]
        raise error(line_of(where[1]), f"bone '{skeleton.bones[b].name}' appears twice in "
                                       f"frame {int(frame_numbers[f])} (lines "
                                       f"{line_of(where[0])} and {line_of(where[1])})",
                    skeleton.bones[b].name)
    needs = width > 0
    absent = (occupied == 0) & needs[None, :]
    missing_counts = {}
    if absent.any():
        f, b = (int(x) for x in np.argwhere(absent)[0])
        if missing == "error":
            last_only = bool(absent[:-1].sum() == 0)
            msg = (f"the last frame ({int(frame_numbers[f])}) is truncated: it has no line for "
                   f"bone '{skeleton.bones[b].name}'" if last_only else
                   f"frame {int(frame_numbers[f])} has no line for bone "
                   f"'{skeleton.bones[b].name}'")
            raise error(line_of(markers[f]), msg + " (use missing='hold' or 'rest' to fill)",
                        skeleton.bones[b].name)
        for b in np.flatnonzero(absent.any(axis=0)).tolist():
            missing_counts[skeleton.bones[b].name] = int(absent[:, b].sum())

    offsets = np.concatenate([[0], np.cumsum(width)])
    out = np.zeros((nframes, int(offsets[-1])), dtype=np.float64)
    order = np.argsort(bone_of, kind="stable")
    bounds = np.concatenate([[0], np.cumsum(np.bincount(bone_of, minlength=nb))])
    for b in np.flatnonzero(needs).tolist():
        sel = order[bounds[b]:bounds[b + 1]]
        k = int(width[b])
        cols = slice(int(offsets[b]), int(offsets[b]) + k)
        out[frame_of[sel], cols] = values[vstart[sel][:, None] + np.arange(k)]
        if missing == "hold" and absent[:, b].any():
            present = ~absent[:, b]
            idx = np.where(present, np.arange(nframes), -1)
            idx = np.maximum.accumulate(idx)
            idx[idx < 0] = np.flatnonzero(present)[0] if present.any() else 0
            if present.any():
                out[:, cols] = out[idx, cols]
    if missing_counts:
        total = sum(missing_counts.values())
        warn_list.append(f"{path}: warning: filled {total} missing bone line"
                         f"{'s' if total != 1 else ''} with policy '{missing}'")

    channels = [(b, d) for b in range(nb) for d in dofs[b]]
    if not radians:
        rot = np.array([d in ROTATION_DOFS for _, d in channels], dtype=bool)
        out[:, rot] = np.radians(out[:, rot])
    columns = [slice(int(offsets[b]), int(offsets[b + 1])) for b in range(nb)]
    return Motion(path=path, skeleton=skeleton, frames=frame_numbers, values=out,
                  channels=channels, columns=columns, compose=compose, header=header,
                  radians=radians, force_3dof=force_3dof, missing_policy=missing,
                  missing=missing_counts, warnings=warn_list)


def _match_names(body, bb, starts, ends, skeleton):
    """Bone index of each name token (-1 if unknown), compared as fixed-width byte keys."""
    names = [n.encode("utf-8") for n in skeleton.names]
    # Each name is its bytes zero-padded to a multiple of 8, read as uint64 words: exact,
    # since tokens never hold a zero byte. A token longer than every name is unknown.
    width = -(-(max(len(n) for n in names) + 1) // 8) * 8
    lengths = ends - starts
    padded = np.concatenate([bb, np.zeros(width, dtype=np.uint8)])
    window = padded[starts[:, None] + np.arange(width)]
    window[np.arange(width)[None, :] >= lengths[:, None]] = 0
    words = window.view(np.uint64)                       # (N, width // 8)
    table = np.zeros((len(names), width), dtype=np.uint8)
    for i, n in enumerate(names):
        table[i, :len(n)] = np.frombuffer(n, dtype=np.uint8)
    twords = table.view(np.uint64)
    mix = np.array([0x9E3779B97F4A7C15 ** k % 2**64 for k in range(1, twords.shape[1] + 1)],
                   dtype=np.uint64)
    keys = (words * mix).sum(axis=1, dtype=np.uint64)    # wrapping hash, verified below
    tkeys = (twords * mix).sum(axis=1, dtype=np.uint64)
    order = np.argsort(tkeys)
    pos = np.minimum(np.searchsorted(tkeys[order], keys), len(names) - 1)
    cand = order[pos]
    ok = (twords[cand] == words).all(axis=1) & (lengths < width)
    return np.where(ok, cand, -1).astype(np.int64)


def _parse_numbers(body, bb, tok_start, tok_end, name_tokens, expected):
    """All tokens but the names, as float64; None if any token is not a number."""
    starts, ends = tok_start[name_tokens], tok_end[name_tokens]
    mark = np.zeros(len(bb) + 1, dtype=np.int8)
    mark[starts] = 1
    mark[ends] = -1
    buf = bb.copy()
    buf[np.cumsum(mark[:-1], dtype=np.int8).view(bool)] = 32
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            values = np.fromstring(buf.tobytes(), dtype=np.float64, sep=" ")
        except (DeprecationWarning, ValueError):
            return None
    return values if len(values) == expected else None


def _raise_bad_number(error, values, body, tok_start, tok_end, first, lines, bone_lines,
                      bone_of, skeleton, line_of, decode):
    """Slow path, only on bad input: find the first token that is not a finite number."""
    for i, li in enumerate(bone_lines.tolist()):
        f0 = int(first[li])
        n = int(tok_start.shape[0] if li + 1 >= len(first) else first[li + 1]) - f0
        for t in range(f0 + 1, f0 + n):
            tok = decode(body[tok_start[t]:tok_end[t]])
            try:
                v = float(tok)
            except ValueError:
                v = None
            if v is None or v != v or v in (float("inf"), float("-inf")):
                name = skeleton.bones[int(bone_of[i])].name
                raise error(line_of(li), f"bone '{name}': '{tok}' is not a finite number", tok)
    raise error(None, "could not read the numbers (unexpected token)")
