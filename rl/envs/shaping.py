"""Distances to go for the dense reward's potential (numpy and scipy only).

``reward="dense"`` shapes the sparse reward with ``Phi(s) = success - shaping * d(s)``. The
distance ``d`` is in metres, one of:

- ``"route"`` (default): the length of the shortest collision-free route of the TCP from ``s``
  to a success, over the grid's moves (each move counts the straight distance its TCP travels;
  failing moves are no route). Where obstacles force a detour this is the detour's length, so
  progress along it is rewarded and the shaping leads around obstacles instead of into the
  dead end behind them. States with no route get the largest route length of the table.
- ``"straight"``: the straight-line distance from the TCP to the target.
"""

from __future__ import annotations

import numpy as np

from ..planners import FAILURE, SUCCESS

DISTANCES = ("route", "straight")


def route_distance(next_state: np.ndarray, outcome: np.ndarray, tcp: np.ndarray) -> np.ndarray:
    """(n,) metres: shortest collision-free TCP route from every state through a success
    transition (Dijkstra on the reversed move graph from a sink behind the successes);
    states without a route get the largest finite length."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    ns = np.asarray(next_state, dtype=np.int64)
    oc = np.asarray(outcome)
    n, A = ns.shape
    src = np.repeat(np.arange(n, dtype=np.int64), A)
    dst, o = ns.ravel(), oc.ravel()
    keep = (o != FAILURE) & (dst != src)
    src, dst, o = src[keep], dst[keep], o[keep]
    w = np.linalg.norm(tcp[dst] - tcp[src], axis=1) + 1e-9     # no zero weights: sparse drops them
    dst = np.where(o == SUCCESS, n, dst)                        # every success enters the sink n
    key = dst * (n + 1) + src                                   # one edge per pair, the shortest
    order = np.argsort(key, kind="stable")
    key, w = key[order], w[order]
    first = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    w = np.minimum.reduceat(w, first)
    key = key[first]
    graph = csr_matrix((w, (key // (n + 1), key % (n + 1))), shape=(n + 1, n + 1))   # reversed edges
    d = dijkstra(graph, directed=True, indices=n)[:n]
    finite = np.isfinite(d)
    return np.where(finite, d, d[finite].max() if finite.any() else 0.0)
