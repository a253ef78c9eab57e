"""Target regions of the table environments, and their exact final step.

A target's region is, by default, the free grid states whose TCP lies within ``tolerance`` of
it (the paper's). Where the grid is too coarse for that region to hold a state, or none of its
states can be reached from a free start, the region also takes the *approach states* — the free
grid states that join a free IK branch of the target on a proven-free straight segment
(:mod:`armtwin.rl.approach`) — so a goal the arm reaches is accepted at any bins that can
represent a path to it. With ``exact=True`` the region is the approach states alone, and a
success step ends exactly at the target: ``info`` then holds ``exact_q`` (the IK branch the
entered state joins), ``exact_tcp`` and ``exact_error_m`` (the IK's TCP error, at most 0.5 mm).
"""

from __future__ import annotations

from typing import Iterator

import numpy as np

from armtwin.errors import ArmtwinError

from ..transitions import goal_states


def regions(twin, table, target, tolerance: float, exact: bool, what: str, *,
            held_radius: float | None = None) -> Iterator[tuple[np.ndarray, object]]:
    """The target regions to try, in order, as ``(mask (S,), approach or None)``: the tolerance
    region (unless ``exact``), then that with the approach states (or those alone with
    ``exact``). The twin holds ``held_radius`` while the approach is proven. The last error is
    raised when no candidate exists."""
    from ..approach import exact_region

    tol_mask, tol_error = None, None
    if not exact:
        try:
            tol_mask = goal_states(table, target, tolerance)
        except ArmtwinError as exc:
            tol_error = exc
        if tol_mask is not None:
            yield tol_mask, None
    twin.set_held(held_radius)
    try:
        approach = exact_region(twin, table.grid, table.collides, target, what=what)
    except ArmtwinError as exc:
        raise (tol_error or exc) if not exact else exc from None
    finally:
        twin.set_held(None)
    yield (approach.mask if tol_mask is None else tol_mask | approach.mask), approach


def first_region(candidates, install) -> tuple[np.ndarray, object]:
    """The first candidate of :func:`regions` for which ``install(mask)`` does not raise (the
    last error otherwise)."""
    last: ArmtwinError | None = None
    for mask, approach in candidates:
        try:
            install(mask)
        except ArmtwinError as exc:
            last = exc
            continue
        return mask, approach
    assert last is not None
    raise last


def exact_info(approach, grid_state: int, tcp_fn) -> dict:
    """The exact final step's ``info`` entries when ``grid_state`` joins the target ({} if not)."""
    if approach is None or not approach.mask[int(grid_state)]:
        return {}
    q = approach.q_exact(int(grid_state))
    tcp = np.asarray(tcp_fn(q), dtype=float)
    return {"exact_q": q.copy(), "exact_tcp": tcp, "exact_error_m": float(np.linalg.norm(tcp - approach.goal.target))}
