"""Which joint of one file is which of another file of the same character: by name, where
the writers' sanitising may have changed it (BVH turns spaces and ``:`` into ``_``; USD
joint names are prim-name identifiers and may be paths ``A/B/C``).

Exact names pair first; then a canonical form (:func:`canonical_joint_name`) pairs what is
left, only where it names one joint on each side.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

IntArray = NDArray[np.int64]

_UNSAFE = re.compile(r"[^A-Za-z0-9]")


def canonical_joint_name(name: str) -> str:
    """The form of a joint name that the BVH and USD writers' sanitising leaves alone:
    ``mixamorig:Hips``, ``mixamorig_Hips`` and ``Hips/Spine/mixamorig_Hips`` all give
    ``mixamorig_Hips``; ``Foot.L`` and ``Foot_L`` give ``Foot_L``; ``_1Bone`` gives ``1Bone``.
    """
    leaf = name.rsplit("/", 1)[-1]
    return _UNSAFE.sub("_", leaf).lstrip("_")


@dataclass(frozen=True)
class JointMatch:
    """Which joint of A is which of B.

    Attributes
    ----------
    a, b : (M,) int
        Matched joint indices into A's and B's skeletons, in A's joint order.
    only_a, only_b : tuple of str
        Joints with no partner (not counting added roots).
    added_a, added_b : tuple of str
        Roots one file adds over the other's several roots (see the module docstring).
    """

    a: IntArray
    b: IntArray
    only_a: tuple[str, ...]
    only_b: tuple[str, ...]
    added_a: tuple[str, ...] = ()
    added_b: tuple[str, ...] = ()


def match_joints(names_a: tuple[str, ...], names_b: tuple[str, ...]) -> JointMatch:
    """Pair joints by exact name, then by :func:`canonical_joint_name` where unambiguous."""
    partner: dict[int, int] = {}
    index_b = {name: j for j, name in enumerate(names_b)}
    for i, name in enumerate(names_a):
        if name in index_b:
            partner[i] = index_b[name]
    taken = set(partner.values())
    left_a = [i for i in range(len(names_a)) if i not in partner]
    left_b = [j for j in range(len(names_b)) if j not in taken]

    def unique_forms(indices: list[int], names: tuple[str, ...]) -> dict[str, int]:
        forms: dict[str, list[int]] = {}
        for k in indices:
            forms.setdefault(canonical_joint_name(names[k]), []).append(k)
        return {form: ks[0] for form, ks in forms.items() if len(ks) == 1}

    forms_b = unique_forms(left_b, names_b)
    for form, i in unique_forms(left_a, names_a).items():
        if form in forms_b:
            partner[i] = forms_b[form]
    order = sorted(partner)
    matched_b = set(partner.values())
    return JointMatch(
        a=np.array(order, dtype=np.int64),
        b=np.array([partner[i] for i in order], dtype=np.int64),
        only_a=tuple(names_a[i] for i in range(len(names_a)) if i not in partner),
        only_b=tuple(names_b[j] for j in range(len(names_b)) if j not in matched_b),
    )
