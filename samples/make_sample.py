"""Write samples/walk.asf and samples/walk.amc: a synthetic two-second walk.

The skeleton has the 31-bone CMU/Vicon layout (bone names, dofs, ``:units length 0.45``)
with proportions and the gait made up here; nothing is copied from any mocap library.
The figure stands on y = 0: the root height of each frame is what puts the lower foot on
the ground (computed with mocap2usd's own forward kinematics). Run
``python samples/make_sample.py`` to regenerate (the output is deterministic).
"""

from __future__ import annotations

import math
from pathlib import Path

HERE = Path(__file__).resolve().parent
FPS = 120
FRAMES = 240

# name, parent, direction, length, axis (deg, XYZ), dofs
LEFT_LEG = [
    ("hipjoint", "root", (0.64, -0.71, 0.29), 2.4, (0, 0, 0), ""),
    ("femur", "hipjoint", (0.342020, -0.939693, 0.0), 7.0, (0, 0, 20), "rx ry rz"),
    ("tibia", "femur", (0.342020, -0.939693, 0.0), 7.2, (0, 0, 20), "rx"),
    ("foot", "tibia", (0.1, -0.25, 0.96), 2.2, (-90, 0, 20), "rx rz"),
    ("toes", "foot", (0.0, 0.0, 1.0), 1.1, (-90, 0, 20), "rx"),
]
SPINE = [
    ("lowerback", "root", (0.02, 1.0, -0.04), 2.1, (0, 0, 0), "rx ry rz"),
    ("upperback", "lowerback", (0.0, 1.0, 0.02), 2.1, (0, 0, 0), "rx ry rz"),
    ("thorax", "upperback", (0.0, 1.0, 0.0), 2.1, (0, 0, 0), "rx ry rz"),
    ("lowerneck", "thorax", (0.0, 0.95, 0.3), 1.6, (0, 0, 0), "rx ry rz"),
    ("upperneck", "lowerneck", (0.0, 0.98, -0.2), 1.6, (0, 0, 0), "rx ry rz"),
    ("head", "upperneck", (0.0, 1.0, 0.05), 1.7, (0, 0, 0), "rx ry rz"),
]
LEFT_ARM = [
    ("clavicle", "thorax", (0.92, 0.38, 0.0), 3.4, (0, 0, 0), "ry rz"),
    ("humerus", "clavicle", (1.0, 0.0, 0.0), 5.1, (0, 0, 90), "rx ry rz"),
    ("radius", "humerus", (1.0, 0.0, 0.0), 3.5, (0, 0, 90), "rx"),
    ("wrist", "radius", (1.0, 0.0, 0.0), 1.7, (0, 0, 90), "ry"),
    ("hand", "wrist", (1.0, 0.0, 0.0), 0.7, (0, 0, 90), "rx rz"),
    ("fingers", "hand", (1.0, 0.0, 0.0), 0.6, (0, 0, 90), "rx"),
    ("thumb", "wrist", (0.7, 0.0, 0.7), 0.8, (-90, 45, 90), "rx rz"),
]
LIMITS = {"rx": (-180, 180), "ry": (-180, 180), "rz": (-180, 180)}


def _side(chain, side):
    out = []
    sign = 1 if side == "l" else -1
    for name, parent, d, length, axis, dofs in chain:
        p = parent if parent in ("root", "thorax") else side + parent
        out.append((side + name, p, (sign * d[0], d[1], d[2]), length,
                    (axis[0], sign * axis[1], sign * axis[2]), dofs))
    return out


BONES = _side(LEFT_LEG, "l") + _side(LEFT_LEG, "r") + SPINE + _side(LEFT_ARM, "l") + \
    _side(LEFT_ARM, "r")


def asf_text() -> str:
    out = ["# synthetic CMU-layout skeleton written by mocap2usd/samples/make_sample.py",
           ":version 1.10", ":name mocap2usd-sample", ":units", "  mass 1.0",
           "  length 0.45", "  angle deg", ":documentation",
           "   Synthetic 31-bone skeleton for the mocap2usd sample take.",
           ":root", "   order TX TY TZ RX RY RZ", "   axis XYZ", "   position 0 0 0",
           "   orientation 0 0 0", ":bonedata"]
    for i, (name, _, d, length, axis, dofs) in enumerate(BONES, start=1):
        n = math.sqrt(sum(c * c for c in d))
        out += ["  begin", f"     id {i}", f"     name {name}",
                "     direction " + " ".join(f"{c / n:.6f}" for c in d),
                f"     length {length}", "     axis " + " ".join(str(a) for a in axis) + "  XYZ"]
        if dofs:
            out.append(f"    dof {dofs}")
            lims = [LIMITS[x] for x in dofs.split()]
            out.append(f"    limits ({lims[0][0]:.1f} {lims[0][1]:.1f})")
            out += [f"           ({lo:.1f} {hi:.1f})" for lo, hi in lims[1:]]
        out.append("  end")
    out += [":hierarchy", "  begin"]
    children = {}
    for name, parent, *_ in BONES:
        children.setdefault(parent, []).append(name)
    for parent in ["root"] + [b[0] for b in BONES]:
        if parent in children:
            out.append(f"    {parent} {' '.join(children[parent])}")
    out.append("  end")
    return "\n".join(out) + "\n"


def pose(t: float) -> dict:
    """Dof values (degrees, root translation in units) at time t seconds."""
    w = 2 * math.pi * 1.0                       # one stride a second
    s, c = math.sin(w * t), math.cos(w * t)
    v = {"root": [0.5 * s, 16.4 + 0.25 * math.cos(2 * w * t), 22.0 * t - 20.0,
                  2.0, 4.0 * s, 1.5 * s]}
    for side, ph in (("l", 0.0), ("r", math.pi)):
        a = w * t + ph
        # rz brings the thigh from the ASF rest (20° out from vertical) under the hip
        v[side + "femur"] = [-25.0 * math.sin(a) - 8.0, 0.0, -18.0 if side == "l" else 18.0]
        v[side + "tibia"] = [30.0 + 28.0 * math.sin(a - 1.2)]
        v[side + "foot"] = [-8.0 + 12.0 * math.sin(a + 0.6), 0.0]
        v[side + "toes"] = [10.0 * max(0.0, math.sin(a + 1.5))]
        v[side + "clavicle"] = [0.0, 0.0]
        # rz lowers the arm from the ASF T-pose to hang 15° out from the body
        v[side + "humerus"] = [25.0 * math.sin(a + math.pi), 0.0,
                               -75.0 if side == "l" else 75.0]
        v[side + "radius"] = [20.0 + 10.0 * math.sin(a)]
        v[side + "wrist"] = [0.0]
        v[side + "hand"] = [-10.0, 0.0]
        v[side + "fingers"] = [7.0]
        v[side + "thumb"] = [0.0, 0.0]
    for i, name in enumerate(("lowerback", "upperback", "thorax")):
        v[name] = [3.0 + 1.5 * c, -3.0 * s / (i + 1), 1.0 * s]
    v["lowerneck"] = [-12.0, 2.0 * s, 0.0]
    v["upperneck"] = [10.0, 1.0 * s, 0.0]
    v["head"] = [4.0, 0.0, 0.0]
    return v


def amc_text(heights=None) -> str:
    """The AMC text; ``heights`` (one per frame, units) replaces the root's ty."""
    out = ["#!OML:ASF walk.asf", ":FULLY-SPECIFIED", ":DEGREES"]
    for f in range(FRAMES):
        out.append(str(f + 1))
        v = pose(f / FPS)
        if heights is not None:
            v["root"][1] = heights[f]
        for name in ["root"] + [b[0] for b in BONES if b[5]]:
            out.append(name + " " + " ".join(f"{x:.6g}" for x in v[name]))
    return "\n".join(out) + "\n"


def grounded_heights(asf: str, amc: str) -> list:
    """Root heights that put the lower foot (ankle or toe tip) on y = 0 in every frame:
    forward kinematics of the take with the root at y = 0, then lift by the lowest point."""
    from mocap2usd import forward_kinematics
    from mocap2usd.read.amc import parse_amc
    from mocap2usd.read.asf import parse_asf
    skel = parse_asf(asf.encode())
    motion = parse_amc(amc.encode(), skel)
    motion.values[:, motion.column("root", "ty")] = 0.0
    pose_ = forward_kinematics(motion)
    feet = [skel.index(side + part) for side in "lr" for part in ("foot", "toes")]
    lowest = pose_.ends[:, feet, 1].min(axis=1)
    return [round(-float(y), 4) for y in lowest]


def main():
    asf = asf_text()
    (HERE / "walk.asf").write_text(asf)
    (HERE / "walk.amc").write_text(amc_text(grounded_heights(asf, amc_text())))
    print(f"wrote {HERE / 'walk.asf'} and {HERE / 'walk.amc'} ({FRAMES} frames at {FPS} fps)")


if __name__ == "__main__":
    main()
