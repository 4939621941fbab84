"""Spec-equivalent rewrites of a real ASF/AMC pair, and a small hand-written skeleton.

Each rewrite takes and returns ``(asf_text, amc_text)`` (str decoded as Latin-1, so bytes
round-trip) and must not change what the files mean.
"""

from __future__ import annotations

import math
import random
import re


def lines(text):
    return text.splitlines()


def crlf(asf, amc):
    return asf.replace("\n", "\r\n"), amc.replace("\n", "\r\n")


def tabs(asf, amc):
    return re.sub(r" +", "\t", asf), re.sub(r" +", "\t", amc)


def blank_lines(asf, amc):
    return asf.replace("\n", "\n\n  \n"), amc.replace("\n", "\n\n")


def trailing_spaces(asf, amc):
    return asf.replace("\n", "   \t \n"), amc.replace("\n", "  \n")


def comments_in_bonedata(asf, amc):
    out = []
    for ln in lines(asf):
        s = ln.strip()
        if s.startswith(("length", "direction", "id")):
            ln = ln + "  # a trailing comment"
        out.append(ln)
        if s == "begin":
            out.append("   # a comment line inside a bone")
    body = amc.split("\n")
    # a comment between frames and one at the end of a bone line
    body = [b + " # note" if b.startswith("lfemur") else b for b in body]
    return "\n".join(out) + "\n", "\n".join(body)


def limits_on_one_line(asf, amc):
    out = []
    for ln in lines(asf):
        if ln.strip().startswith("(") and out and "limits" in out[-1] or (
                ln.strip().startswith("(") and out and out[-1].rstrip().endswith(")")
                and "(" in out[-1]):
            out[-1] = out[-1].rstrip() + " " + ln.strip()
        else:
            out.append(ln)
    return "\n".join(out) + "\n", amc


def bodymass_lines(asf, amc):
    out = []
    for ln in lines(asf):
        out.append(ln)
        if ln.strip().startswith("length"):
            out.append("     bodymass 3.25")
            out.append("     cofmass 1.5")
    return "\n".join(out) + "\n", amc


def no_degrees_line(asf, amc):
    return asf, "\n".join(ln for ln in amc.split("\n") if ln.strip() != ":DEGREES")


def _fmt(v):
    return repr(float(v))


def radians(asf, amc):
    """angle rad in the ASF, :RADIANS in the AMC, every angle converted."""
    out = []
    in_limits = False
    dofs = {}
    cur = None
    for ln in lines(asf):
        toks = ln.split()
        key = toks[0].lower() if toks else ""
        if key == "angle":
            ln = "  angle rad"
        elif key in ("axis",) and len(toks) == 5:
            ln = "     axis " + " ".join(_fmt(math.radians(float(t))) for t in toks[1:4]) + \
                 " " + toks[4]
        elif key == "orientation":
            ln = "   orientation " + " ".join(_fmt(math.radians(float(t))) for t in toks[1:])
        elif key == "name":
            cur = toks[1]
        elif key == "dof":
            dofs[cur] = [t.lower() for t in toks[1:]]
        if key == "limits" or (in_limits and ln.strip().startswith("(")):
            in_limits = True

            def conv(m):
                return "(" + " ".join(_fmt(math.radians(float(x))) for x in
                                      m.group(1).split()) + ")"
            ln = re.sub(r"\(([^)]*)\)", conv, ln)
        else:
            in_limits = False
        out.append(ln)
    root_order = None
    for ln in lines(asf):
        if ln.strip().lower().startswith("order"):
            root_order = [t.lower() for t in ln.split()[1:]]
    dofs["root"] = root_order
    body = []
    for ln in amc.split("\n"):
        toks = ln.split()
        if ln.strip() == ":DEGREES":
            ln = ":RADIANS"
        elif len(toks) > 1 and toks[0] in dofs:
            vals = [(_fmt(math.radians(float(v))) if d.startswith("r") else v)
                    for d, v in zip(dofs[toks[0]], toks[1:])]
            ln = toks[0] + " " + " ".join(vals)
        body.append(ln)
    return "\n".join(out) + "\n", "\n".join(body)


ROOT_PERMUTATION = [3, 0, 5, 1, 4, 2]     # new order, as indices into TX TY TZ RX RY RZ


def root_order_permuted(asf, amc):
    out = []
    for ln in lines(asf):
        if ln.strip().lower().startswith("order"):
            toks = ln.split()[1:]
            ln = "   order " + " ".join(toks[i] for i in ROOT_PERMUTATION)
        out.append(ln)
    body = []
    for ln in amc.split("\n"):
        toks = ln.split()
        if toks and toks[0] == "root":
            ln = "root " + " ".join(toks[1:][i] for i in ROOT_PERMUTATION)
        body.append(ln)
    return "\n".join(out) + "\n", "\n".join(body)


def shuffled_bone_lines(asf, amc):
    rng = random.Random(7)
    head, frames, cur = [], [], None
    for ln in amc.split("\n"):
        if ln.strip().isdigit():
            cur = [ln, []]
            frames.append(cur)
        elif cur is None:
            head.append(ln)
        elif ln.strip():
            cur[1].append(ln)
    out = list(head)
    for marker, bones in frames:
        rng.shuffle(bones)
        out.append(marker)
        out.extend(bones)
    return asf, "\n".join(out) + "\n"


def shuffled_hierarchy(asf, amc):
    rng = random.Random(3)
    text = asf
    m = re.search(r"(:hierarchy\s*\n\s*begin\s*\n)(.*?)(\n\s*end)", text, re.S)
    rows = m.group(2).split("\n")
    rng.shuffle(rows)
    return text[:m.start(2)] + "\n".join(rows) + text[m.end(2):], amc


def frames_from_zero(asf, amc):
    out = []
    for ln in amc.split("\n"):
        if ln.strip().isdigit():
            ln = str(int(ln) - 1)
        out.append(ln)
    return asf, "\n".join(out)


def latin1_header(asf, amc):
    return ("# Universit\xe4t Bonn, M\xfcller\n" + asf,
            "# aufgenommen in M\xfcnchen \xb0\n" + amc)


def lower_case_tokens(asf, amc):
    out = []
    for ln in lines(asf):
        s = ln.strip()
        if s.startswith(":") or s.lower().startswith(("order", "axis", "dof")):
            ln = ln.lower()
        out.append(ln)
    return "\n".join(out) + "\n", amc


def axis_before_order(asf, amc):
    text = asf
    m = re.search(r"(\n\s*order[^\n]*)(\n\s*axis[^\n]*)", text)
    return text[:m.start()] + m.group(2) + m.group(1) + text[m.end():], amc


VARIANTS = [crlf, tabs, blank_lines, trailing_spaces, comments_in_bonedata, limits_on_one_line,
            bodymass_lines, no_degrees_line, radians, root_order_permuted, shuffled_bone_lines,
            shuffled_hierarchy, frames_from_zero, latin1_header, lower_case_tokens,
            axis_before_order]


#: A small skeleton written from the format description: out-of-order hierarchy,
#: a zero-length no-dof bone, a non-unit direction, (-inf inf) limits, axis in ZYX order.
TINY_ASF = """\
:version 1.10
:name tiny
:units
  angle deg
  length 1.0
  mass 1.0
:root
  axis XYZ
  order TX TY TZ RZ RY RX
  position 0 0 0
  orientation 0 0 0
:bonedata
  begin
    id 1
    name spine
    direction 0 2 0
    length 3
    axis 0 0 0 XYZ
    dof rz rx
    limits (-inf inf)
      (-90 90)
  end
  begin
    id 2
    name marker
    direction 1 0 0
    length 0
    axis 0 0 0 XYZ
  end
  begin
    id 3
    name head
    direction 0 1 0
    length 1
    axis 10 20 30 ZYX
    dof rx ry rz
  end
:hierarchy
  begin
    spine head
    root spine marker
  end
"""

TINY_AMC = """\
:FULLY-SPECIFIED
:DEGREES
1
root 1 2 3 10 20 30
spine 15 -5
head 1 2 3
2
head 4 5 6
root 1.5 2 3 11 21 31
spine 16 -6
"""
