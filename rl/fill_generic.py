"""The table fill for arms without rotational structure (e.g. the ``rrp`` family): every state
gets a verdict through numpy bounds and PyBullet where they leave it open, and every move between
free neighbours is proven free by clearance (:func:`armtwin.rl.motion.prove`: uniform samples,
bisected where a gap fails, each move's own displacement bound).
"""

from __future__ import annotations

import numpy as np

from armtwin.twin.clearance import Clearance
from armtwin.twin.geometry import ArmModel

from .bounded import BoundedClearance, grid_states
from .motion import (CAP, MIN_GAP_M, MoveDisplacements, free_moves, motion_plan, prove, prove_moves,
                     refine_unproven)

__all__ = ["MIN_GAP_M", "TIGHT_M", "fill_generic", "prove_moves"]

#: m: where the distance bounds agree this closely, a bisection midpoint reads the lower one
TIGHT_M = 1e-6


def fill_generic(twin, grid, Q, motions, motion_resolution, workers, bar):
    """(collides (S,), motion_up (S, 3), PyBullet queries, uniform interior samples per joint,
    the clearance (m) they need, touch (S, 3): refused moves where a sample touched).

    Verdicts and clearances come through numpy bounds (:mod:`armtwin.rl.bounded`): PyBullet
    answers only where they leave the value open, so the verdicts are the twin's and the
    clearances its values (the bisection's midpoints read the lower bound where the bounds agree
    to :data:`TIGHT_M`: never above the twin's, so the proof stays sound)."""
    model = ArmModel(twin)
    S = grid.n_states
    motion_up = np.zeros((S, 3), dtype=bool)
    touch = np.zeros((S, 3), dtype=bool)
    disp = MoveDisplacements(model, grid)       # a slab's are its whole grid's: the same samples
    n, need = motion_plan(disp.largest(), motion_resolution)
    collides, ends, checks = grid_states(twin, model, grid, max(need) * CAP if motions else 0.0, workers, bar)
    if not motions:
        return collides, motion_up, checks, n, need, touch
    clear = BoundedClearance(twin, model, tight=TIGHT_M)
    strides = grid.strides()
    upper = twin.params.upper
    for j in range(3):
        s = free_moves(grid, collides, j)
        p = prove(clear, Q[s], j, grid.step_size[j], upper[j], disp(j, s), n[j], need[j],
                  ends[s], ends[s + strides[j]], swept=_swept(clear, j))
        motion_up[s[~p.free], j] = True
        touch[s[p.touch], j] = True
    # the second pass: few moves, PyBullet's own values (the bounds' where a primitive thinner
    # than twice the margin makes PyBullet's jump)
    fine = Counted(Clearance(twin)) if not clear.pairs.thin.any() else clear
    refine_unproven(fine, grid, collides, motion_up, touch, disp, n, need, upper, swept=lambda j: _swept(clear, j))
    checks += clear.queries + (fine.queries if fine is not clear else 0)
    return collides, motion_up, checks, n, need, touch


class Counted:
    """A clearance (PyBullet's own values) that counts the states it was asked about."""

    def __init__(self, clear: Clearance):
        self.clear = clear
        self.queries = 0

    def __call__(self, Q, dmax) -> np.ndarray:
        self.queries += len(Q)
        return self.clear(Q, dmax)


def _swept(clear: BoundedClearance, j: int):
    """The swept test of joint ``j``'s moves against the pairs ``clear`` asks about."""
    return lambda Qa, Qb: clear.pairs.swept(Qa, Qb, j)
