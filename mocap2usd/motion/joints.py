"""Joints of a take: which UsdSkel joints an ASF skeleton becomes, and their names.

One joint per ASF bone, parent-first, plus a ``<bone>_end`` tip joint per leaf bone with a
length (see :mod:`mocap2usd.conventions`). Joint path tokens are valid USD identifiers
(invalid characters become ``_``, a leading digit gets ``j_``, siblings are made unique);
the original names are kept for ``jointNames``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from ..read.model import Skeleton

__all__ = ["JointLayout", "joint_layout", "make_identifier", "with_ancestors"]


def make_identifier(name: str, prefix: str = "j_") -> str:
    """A valid USD identifier for ``name`` (invalid characters become ``_``)."""
    ident = re.sub(r"[^A-Za-z0-9_]", "_", name)
    if not ident or ident[0].isdigit():
        ident = prefix + ident
    return ident


@dataclass
class JointLayout:
    """UsdSkel joints of a skeleton, parent-first.

    ``paths``: joint path tokens; ``names``: original ASF names (tips ``<bone>_end``);
    ``parents``: (J,) indices, -1 for the root; ``bone``: (J,) the ASF bone each joint
    belongs to; ``tip``: (J,) True for the tip joints; ``of_bone``: (B,) bone -> joint index.
    """

    paths: list
    names: list
    parents: np.ndarray
    bone: np.ndarray
    tip: np.ndarray
    of_bone: np.ndarray

    def __len__(self):
        return len(self.paths)


def joint_layout(skeleton: Skeleton) -> JointLayout:
    """The joints of ``skeleton`` (see the module docstring)."""
    leaves = set(skeleton.leaves)
    paths, names, parents, bone, tip = [], [], [], [], []
    of_bone = np.full(len(skeleton), -1, dtype=np.int64)
    used = {}                  # parent path -> identifiers taken under it

    def add(name, parent_joint, b, is_tip):
        parent_path = paths[parent_joint] if parent_joint >= 0 else ""
        taken = used.setdefault(parent_path, set())
        ident = make_identifier(name)
        base, n = ident, 1
        while ident in taken:
            n += 1
            ident = f"{base}_{n}"
        taken.add(ident)
        paths.append(f"{parent_path}/{ident}" if parent_path else ident)
        names.append(name)
        parents.append(parent_joint)
        bone.append(b)
        tip.append(is_tip)
        return len(paths) - 1

    for b, bn in enumerate(skeleton.bones):
        j = add(bn.name, -1 if bn.parent < 0 else int(of_bone[bn.parent]), b, False)
        of_bone[b] = j
        if b in leaves and bn.length > 0:
            add(bn.name + "_end", j, b, True)
    return JointLayout(paths=paths, names=names, parents=np.array(parents, dtype=np.int64),
                       bone=np.array(bone, dtype=np.int64), tip=np.array(tip, dtype=bool),
                       of_bone=of_bone)


def with_ancestors(parents, joints) -> list:
    """``joints`` (indices into ``parents``, -1 for none) and every joint above them,
    sorted: parents first where the skeleton lists parents before their children."""
    out = set()
    for j in joints:
        j = int(j)
        while j >= 0 and j not in out:
            out.add(j)
            j = int(parents[j])
    return sorted(out)
