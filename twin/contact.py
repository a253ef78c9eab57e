"""Contact points that are real: PyBullet's persistent manifolds checked afresh."""

from __future__ import annotations

from typing import Any, Sequence

from ._bullet import pb

__all__ = ["CONTACT_TOLERANCE", "confirmed"]

#: a contact deeper than this (m) is a collision; shapes that merely touch are not
CONTACT_TOLERANCE = 1e-6


def confirmed(pt: Sequence[Any], client: int) -> bool:
    """Whether a contact point from ``getContactPoints`` is a real penetration now.

    PyBullet keeps persistent contact manifolds: after a joint reset, a point found at an earlier
    state is carried over with its depth re-evaluated, and near a touching configuration it can
    still read as penetrating although the shapes are apart. A fresh closest-point query on that
    link pair decides, so a verdict never depends on which state was checked before.
    """
    if pt[8] >= -CONTACT_TOLERANCE:
        return False
    fresh = pb.getClosestPoints(pt[1], pt[2], 0.0, pt[3], pt[4], physicsClientId=client)
    return any(f[8] < -CONTACT_TOLERANCE for f in fresh)
