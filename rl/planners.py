"""Planners over deterministic transition tables (numpy only, no PyBullet).

Inputs are two arrays of shape (S, A): ``next_state`` (int) and ``outcome`` (int8: SUCCESS,
FAILURE or NEUTRAL). Semantics are FrozenLake-style: the reward belongs to the transition,
``rewards = (success, failure, neutral)``, and the episode ends on a success or a failure
transition. So ``Q(s, a) = r(s, a) + gamma * V(next(s, a))`` for neutral transitions and
``Q(s, a) = r(s, a)`` for terminal ones.

Defaults: ``rewards=(1.0, -1.0, 0.0)``, ``gamma=0.95``. With those (neutral 0, success > 0,
failure <= 0) the optimal value of a state is ``gamma**(d - 1)`` with ``d`` the fewest
transitions to the goal, 0 if the goal cannot be reached but a collision can be avoided
forever, and ``failure * gamma**(k - 1)`` if a collision is forced after at most ``k`` steps.

The planners exploit that the table is sparse and local: a value-iteration sweep only revisits
the predecessors of the states whose value changed in the previous sweep (exactly the iterates
of full synchronous sweeps, without the updates that provably change nothing), and the
shortest-path planner visits each state and edge a bounded number of times. On grid tables
(every action stays or shifts the state index by a constant, as ``Grid.next_states`` does)
predecessors are found by arithmetic; any other table gets a reverse index per action. Up to 64
actions per state.

Ties go to the lowest action index: value and policy iteration's greedy step takes the first
maximum, the shortest-path planner the lowest optimal action, so with the default rewards all
three return the same policy (policy iteration warm-started) and value iteration run to
convergence returns the shortest-path values bit for bit.
"""

from __future__ import annotations

from typing import Sequence

import weakref
from dataclasses import dataclass

import numpy as np

from armtwin.errors import ArmtwinError

from .graph import Graph, cached, codes, popcount, remember

SUCCESS = 1
FAILURE = -1
NEUTRAL = 0

_CHUNK = 1 << 14   # rows per block of dense work: bounds the temporaries, stays in cache


@dataclass
class PlanResult:
    """A planner's answer: greedy ``policy`` (S,), optimal ``value`` (S,), the number of
    sweeps / iterations / breadth-first layers, and the planner's name."""

    policy: np.ndarray
    value: np.ndarray
    iterations: int
    planner: str


# -- validation and shared helpers ---------------------------------------------------------
def _check(next_state, outcome, rewards, gamma):
    next_state = np.asarray(next_state)
    outcome = np.asarray(outcome)
    if next_state.ndim != 2 or outcome.shape != next_state.shape:
        raise ArmtwinError(f"next_state and outcome must both be (S, A) arrays; got shapes "
                           f"{next_state.shape} and {outcome.shape}")
    if not np.issubdtype(next_state.dtype, np.integer):
        raise ArmtwinError(f"next_state must hold integer states; got dtype {next_state.dtype}")
    S = next_state.shape[0]
    if S == 0:
        raise ArmtwinError("the table has no states; expected at least one")
    if cached(next_state, "valid") is None:
        if next_state.min() < 0 or next_state.max() >= S:
            raise ArmtwinError(f"next_state refers to states outside 0..{S - 1}")
        remember(next_state, "valid", True)
    if cached(outcome, "derived") is None and (outcome.min() < FAILURE or outcome.max() > SUCCESS):
        raise ArmtwinError("outcome values must be SUCCESS (1), FAILURE (-1) or NEUTRAL (0)")
    rewards = tuple(float(r) for r in rewards)
    if len(rewards) != 3 or not all(np.isfinite(rewards)):
        raise ArmtwinError(f"rewards must be three finite numbers (success, failure, neutral); got {rewards}")
    gamma = float(gamma)
    if not 0.0 < gamma < 1.0:
        raise ArmtwinError(f"gamma must be in (0, 1); got {gamma}")
    if next_state.dtype != np.int32:
        next_state = next_state.astype(np.int32)
    if outcome.dtype != np.int8:
        outcome = outcome.astype(np.int8)
    return next_state, outcome, rewards, gamma


def apply_backups(V: np.ndarray, cand: np.ndarray, nv: np.ndarray) -> tuple[np.ndarray, float]:
    """Write the backed-up values ``nv`` of states ``cand`` into ``V`` (one synchronous sweep's
    update); returns the states whose value changed and the largest change."""
    diff = nv - V[cand]
    moved = diff != 0.0
    delta = float(np.abs(diff).max()) if diff.size else 0.0
    changed = cand[moved]
    V[changed] = nv[moved]
    return changed, delta


def _q_rows(rows, next_state, outcome, V, rewards, gamma):
    """Q values (len(rows), A) for the given rows (an index array or a slice)."""
    ns = next_state[rows]
    oc = outcome[rows]
    rs, rf, rn = rewards
    q = np.where(oc == SUCCESS, rs, np.where(oc == FAILURE, rf, rn))
    q += gamma * np.where(oc == NEUTRAL, V[ns], 0.0)
    return q


def _greedy(next_state, outcome, V, rewards, gamma, keep=None):
    """Greedy actions (int8, lowest index on ties); with ``keep`` keep those actions when
    they are optimal to 1e-12 (policy iteration's termination rule)."""
    S = next_state.shape[0]
    policy = np.empty(S, dtype=np.int8)
    for start in range(0, S, _CHUNK):
        sl = slice(start, min(S, start + _CHUNK))
        q = _q_rows(sl, next_state, outcome, V, rewards, gamma)
        best = np.argmax(q, axis=1)
        if keep is not None:
            cur = keep[sl].astype(np.int64)
            rows = np.arange(q.shape[0])
            stay = q[rows, cur] >= q[rows, best] - 1e-12
            best = np.where(stay, cur, best)
        policy[sl] = best
    return policy


# -- value iteration -------------------------------------------------------------------------
def value_iteration(next_state: np.ndarray, outcome: np.ndarray, *, rewards: Sequence[float] = (1.0, -1.0, 0.0), gamma: float = 0.95, tol: float = 1e-10,
                    max_iter: int = 100_000) -> PlanResult:
    """Synchronous value iteration from V = 0 until the largest change is <= ``tol``.

    ``iterations`` counts sweeps (the first one is a full sweep; later ones revisit only
    states with a successor whose value changed, which gives identical iterates).
    """
    next_state, outcome, rewards, gamma = _check(next_state, outcome, rewards, gamma)
    rs, rf, rn = rewards
    g = Graph(next_state)
    S, A, pad = g.S, g.A, g.pad
    # a backup is max(best terminal reward, rn + gamma * max V over the neutral successors):
    # t_code says which terminal rewards a state can take (1 success, 2 failure, 3 both),
    # n_move / n_stay which neutral moves and stays
    derived = _derived(outcome, next_state)
    if derived is not None:
        neutral, (rows, cols) = derived["neutral"], derived["success"]
    else:
        neutral = codes(outcome, NEUTRAL, g.ctype)
        rows, cols = np.divmod(np.flatnonzero(outcome == SUCCESS), A)
    success = np.zeros(S, dtype=g.ctype)
    np.bitwise_or.at(success, rows, np.asarray(g.bits, dtype=g.ctype)[cols])
    every = g.ctype.type((1 << A) - 1)
    t_code = (success != 0).view(np.uint8) | (((neutral | success) != every).view(np.uint8) << 1)
    del rows, cols, success, derived
    r_term = np.array([-np.inf, rs + 0.0, rf + 0.0, max(rs, rf) + 0.0])
    n_move_buf, n_move = g.padded(neutral & g.moves)
    views = g.views(n_move_buf)
    n_stay = (neutral & ~g.moves) != 0
    V_buf = np.zeros(S + 2 * pad, dtype=np.float64)   # padded: grid successors are read unmasked
    V = V_buf[pad:pad + S]
    q_neutral = rn + gamma * 0.0                      # sweep 1, from V = 0
    for start in range(0, S, _CHUNK):
        sl = slice(start, min(S, start + _CHUNK))
        V[sl] = np.maximum(r_term[t_code[sl]], np.where(neutral[sl] != 0, q_neutral, -np.inf))
    del neutral
    changed = np.flatnonzero(V)
    delta = float(np.abs(V).max())
    sweeps = 1
    mark = np.zeros(S, dtype=bool)
    offsets = None if g.delta is None else (np.asarray(g.delta, dtype=np.intp) + pad)[:, None]
    bits = np.asarray(g.bits, dtype=g.ctype)[:, None]
    while delta > tol and sweeps < max_iter and changed.size:
        # the states with a neutral move (or stay) into a changed state, each once
        parts = [changed[n_stay[changed]]]
        mark[parts[0]] = True
        for a in range(A):
            u = g.hits(changed, a, views)
            u = u[~mark[u]]
            mark[u] = True
            parts.append(u)
        cand = np.concatenate(parts)
        mark[cand] = False
        # their backups, all actions at once: (A, n) successor values, masked to neutral moves
        succ = V_buf[cand + offsets] if offsets is not None else V[next_state[cand].T]
        best = np.where((n_move[cand] & bits) != 0, succ, -np.inf).max(axis=0)
        sel = n_stay[cand]
        if sel.any():
            best[sel] = np.maximum(best[sel], V[cand[sel]])
        nv = np.maximum(r_term[t_code[cand]], rn + gamma * best)
        changed, delta = apply_backups(V, cand, nv)
        sweeps += 1
    V = V.copy() if pad else V
    del V_buf, n_move_buf, n_move, views, n_stay, t_code, mark
    policy = _greedy(next_state, outcome, V, rewards, gamma)
    return PlanResult(policy=policy, value=V, iterations=sweeps, planner="value")


# -- policy iteration ------------------------------------------------------------------------
def evaluate_policy(policy: np.ndarray, next_state: np.ndarray, outcome: np.ndarray, *, rewards: Sequence[float] = (1.0, -1.0, 0.0), gamma: float = 0.95) -> np.ndarray:
    """Exact value of a deterministic policy (to ~1e-13), by pointer doubling.

    Following the policy from every state is a functional graph (terminal transitions go to
    an absorbing sink); after k doubling rounds each state holds the discounted reward of
    its next 2**k steps, so about log2(log(eps)/log(gamma)) rounds suffice, cycles or not.
    """
    next_state, outcome, rewards, gamma = _check(next_state, outcome, rewards, gamma)
    S = next_state.shape[0]
    policy = np.asarray(policy)
    if policy.shape != (S,) or policy.min() < 0 or policy.max() >= next_state.shape[1]:
        raise ArmtwinError(f"policy must be ({S},) actions in 0..{next_state.shape[1] - 1}")
    rs, rf, rn = rewards
    acc = np.zeros(S + 1)                       # entry S: the absorbing sink after a terminal move
    disc = np.zeros(S + 1)
    nxt = np.full(S + 1, S, dtype=np.int32)
    for start in range(0, S, _CHUNK):
        sl = slice(start, min(S, start + _CHUNK))
        rows = np.arange(sl.start, sl.stop)
        pol = policy[sl].astype(np.intp)
        oc = outcome[rows, pol]
        acc[sl] = np.where(oc == SUCCESS, rs, np.where(oc == FAILURE, rf, rn))
        disc[sl] = np.where(oc == NEUTRAL, gamma, 0.0)
        nxt[sl] = np.where(oc == NEUTRAL, next_state[rows, pol], S)
    bound = max(abs(rs), abs(rf), abs(rn)) / (1.0 - gamma)
    tmp = np.empty(S + 1)
    nxt2 = np.empty(S + 1, dtype=np.int32)
    while float(disc.max()) * bound > 1e-13:
        np.take(acc, nxt, out=tmp, mode="clip")   # in range; "clip" writes out unbuffered
        tmp *= disc
        acc += tmp
        np.take(disc, nxt, out=tmp, mode="clip")
        disc *= tmp
        np.take(nxt, nxt, out=nxt2, mode="clip")
        nxt, nxt2 = nxt2, nxt
    return acc[:S]


def policy_iteration(next_state: np.ndarray, outcome: np.ndarray, *, rewards: Sequence[float] = (1.0, -1.0, 0.0), gamma: float = 0.95, init_policy: np.ndarray | str | None = None,
                     max_iter: int = 10_000) -> PlanResult:
    """Howard's policy iteration with exact evaluation (:func:`evaluate_policy`).

    ``init_policy``: an (S,) action array, ``"zeros"`` for a cold start, or ``None`` (default)
    for a warm start from :func:`shortest_path`'s policy when the rewards allow it (neutral 0,
    success > 0, failure <= 0; otherwise a cold start). ``iterations`` counts evaluations.
    """
    next_state, outcome, rewards, gamma = _check(next_state, outcome, rewards, gamma)
    S = next_state.shape[0]
    if init_policy is None:
        if _bfs_rewards_ok(rewards):
            policy = shortest_path(next_state, outcome, rewards=rewards, gamma=gamma).policy
        else:
            policy = np.zeros(S, dtype=np.int8)
    elif isinstance(init_policy, str):
        if init_policy != "zeros":
            raise ArmtwinError(f"init_policy must be an array, 'zeros' or None; got {init_policy!r}")
        policy = np.zeros(S, dtype=np.int8)
    else:
        policy = np.asarray(init_policy).astype(np.int8)
    iterations = 0
    while True:
        V = evaluate_policy(policy, next_state, outcome, rewards=rewards, gamma=gamma)
        iterations += 1
        new_policy = _greedy(next_state, outcome, V, rewards, gamma, keep=policy)
        if np.array_equal(new_policy, policy) or iterations >= max_iter:
            break
        policy = new_policy
    return PlanResult(policy=policy, value=V, iterations=iterations, planner="policy")


# -- exact shortest path --------------------------------------------------------------------
def _bfs_rewards_ok(rewards):
    rs, rf, rn = rewards
    return rn == 0.0 and rs > 0.0 and rf <= 0.0


def _first_per_row(mask):
    """For a 2-D bool mask: (rows having a True, the first True column of each)."""
    idx = np.flatnonzero(mask.ravel())
    rows, cols = np.divmod(idx, mask.shape[1])
    keep = np.ones(rows.size, dtype=bool)
    keep[1:] = rows[1:] != rows[:-1]
    return rows[keep], cols[keep]


def shortest_path(next_state: np.ndarray, outcome: np.ndarray, *, rewards: Sequence[float] = (1.0, -1.0, 0.0), gamma: float = 0.95) -> PlanResult:
    """Exact optimal policy and values by breadth-first search (see the module docstring).

    Breadth-first from the goal set over the reversed graph gives the fewest transitions
    ``d`` to success (value ``success * gamma**(d-1)``); among the states that cannot reach
    the goal, a layered peeling finds those forced to collide within ``k`` steps (value
    ``failure * gamma**(k-1)``); the rest can avoid collisions forever (value 0).
    ``iterations`` counts breadth-first layers. Needs neutral reward 0, success > 0, failure <= 0.

    The policy takes the lowest optimal action: the lowest success, the lowest neutral move
    one step closer to the goal, the lowest move that delays a forced collision longest, the
    lowest neutral action that keeps clear of collisions for ever (with failure < 0 exactly
    the greedy policy of value iteration on these values). Values are multiplied out layer by
    layer (``gamma * (gamma * success)``...) as value iteration's backups do.

    For an outcome array from :func:`armtwin.rl.transitions.outcomes` the goal-independent part
    (which states are doomed or safe when the goal is out of reach, and their actions) comes
    from the table, computed once: the same answer, without the peeling.
    """
    next_state, outcome, rewards, gamma = _check(next_state, outcome, rewards, gamma)
    if not _bfs_rewards_ok(rewards):
        raise ArmtwinError(f"shortest_path needs rewards with success > 0, failure <= 0 and "
                           f"neutral 0; got {rewards} (use value or policy iteration)")
    rs, rf, _ = rewards
    g = Graph(next_state)
    S, A = g.S, g.A
    derived = _derived(outcome, next_state)
    if derived is not None:
        neutral, (succ_u, succ_a) = derived["neutral"], derived["success"]
        key = np.sort(succ_u * A + succ_a)
        rows, cols = np.divmod(key, A)
        keep = np.ones(rows.size, dtype=bool)
        keep[1:] = rows[1:] != rows[:-1]
        F, first = rows[keep], cols[keep]
    else:
        neutral = codes(outcome, NEUTRAL, g.ctype)
        parts = [_first_per_row(outcome[start:start + _CHUNK] == SUCCESS) for start in range(0, S, _CHUNK)]
        F = np.concatenate([r + start for (r, _), start in zip(parts, range(0, S, _CHUNK))])
        first = np.concatenate([c for _, c in parts])
        del parts
    # dist: d >= 1 for states d transitions from success, -1 while unknown, -(k + 1) for the
    # states forced to collide within k steps. open_: the neutral moves not yet followed back
    dist = np.full(S, -1, dtype=np.int32)
    policy = np.zeros(S, dtype=np.int8)
    value = np.zeros(S)
    open_buf, open_ = g.padded(neutral & g.moves)
    views = g.views(open_buf)
    v = rs        # value of the current layer: rs, gamma * rs, gamma * (gamma * rs), ... as VI has it
    dist[F] = 1
    value[F] = v
    policy[F] = first
    open_[F] = 0
    # breadth-first: a state enters layer d + 1 by its lowest action into layer d. The actions
    # are taken in increasing order and a state leaves open_ as soon as it is reached, so no
    # state is found twice and the first action that finds it is the lowest
    d = 1 if F.size else 0
    while F.size:
        parts = []
        for a in range(A):
            u = g.hits(F, a, views)
            if u.size:
                open_[u] = 0
                policy[u] = a
                parts.append(u)
        if not parts:
            break
        F = np.concatenate(parts) if len(parts) > 1 else parts[0]
        d += 1
        v = gamma * v
        dist[F] = d
        value[F] = v
    # unreachable states: their neutral successors are unreachable too, so whether they are
    # doomed (and how soon) or safe does not depend on the goal
    U = np.flatnonzero(dist < 0)
    if U.size:
        if derived is not None:
            base = derived["base"]
            mark, depth = base["mark"], base["depth"]
            policy[U] = base["policy"][U]
        else:
            mark = dist
            depth = _peel(g, U, neutral, views, mark, policy)
        lut = np.zeros(depth + 1)      # indexed by -1 - mark: safe 0, doomed at depth k
        if depth:
            lut[1:] = np.multiply.accumulate(np.r_[rf, np.full(depth - 1, gamma)])
        value[U] = lut[-1 - mark[U]]
    return PlanResult(policy=policy, value=value, iterations=d, planner="shortest")


def _peel(g, U, neutral, views, mark, policy):
    """Mark the doomed states among ``U`` (states that cannot reach the goal, or every state
    of a goal-free table) ``-(k + 1)`` in ``mark`` (-1 before) when a collision is forced
    within k steps, and set their and the safe states' actions in ``policy``; ``views``: the
    padded neutral moves of ``U``'s states. Returns the largest k.

    Peeled from the states with no neutral action (depth 1, action 0, every action fails): a
    state is doomed at depth k + 1 when the last of its neutral actions is followed back from
    depth k; taking the actions in decreasing order makes that the lowest action into depth k.
    """
    S, A = g.S, g.A
    left = np.zeros(S, dtype=np.int8)    # neutral actions not yet followed back
    left[U] = popcount(neutral[U], A)
    D = U[left[U] == 0]
    depth = 0
    while D.size:
        depth += 1
        mark[D] = -(depth + 1)
        parts = []
        for a in reversed(range(A)):
            u = g.hits(D, a, views)
            if u.size:
                left[u] -= 1
                u = u[left[u] == 0]
                if u.size:
                    policy[u] = a
                    parts.append(u)
        D = np.concatenate(parts) if len(parts) > 1 else parts[0] if parts else D[:0]
    del left
    safe = U[mark[U] == -1]
    if safe.size:   # the lowest neutral action that stays among the safe states
        nb = neutral[safe]
        moves = g.moves[safe]
        pick = np.full(safe.size, -1, dtype=np.int8)
        for a in range(A):
            ok = g.test(nb, a) & (pick < 0)
            mv = ok & g.test(moves, a)
            ok[mv] = mark[g.succ(safe[mv], a)] == -1
            pick[ok] = a
        policy[safe] = pick
    return depth


# -- outcome arrays derived from a table's goal-independent part ---------------------------------
def _derived(outcome, next_state):
    """The facts :func:`_derive` remembered for ``outcome`` over this very ``next_state``, or None."""
    facts = cached(outcome, "derived")
    if facts is None or facts["next_state"]() is not next_state:
        return None
    return facts


def _derive(out, next_state, base, succ_u, succ_a):
    """Remember what the planners need about ``out`` = ``base`` (FAILURE / NEUTRAL, the same for
    every goal) with SUCCESS at (succ_u, succ_a): its neutral codes, read off ``base``'s in
    O(goal edges), and the doomed / safe states and actions of the goal-free table (computed
    once per ``base``). ``out`` becomes read-only, so the facts cannot go stale."""
    g = Graph(next_state)
    facts = cached(base, "base")
    if facts is None or facts["next_state"]() is not next_state:
        S = g.S
        neutral = codes(base, NEUTRAL, g.ctype)
        open_buf, _ = g.padded(neutral & g.moves)
        mark = np.full(S, -1, dtype=np.int32)
        policy = np.zeros(S, dtype=np.int8)
        depth = _peel(g, np.arange(S), neutral, g.views(open_buf), mark, policy)
        mark = mark.astype(np.min_scalar_type(-(depth + 1)))
        facts = {"next_state": weakref.ref(next_state), "neutral": neutral, "mark": mark,
                 "policy": policy, "depth": depth}
        remember(base, "base", facts)
    succ_u = np.asarray(succ_u, dtype=np.intp)
    succ_a = np.asarray(succ_a, dtype=np.intp)
    neutral = facts["neutral"].copy()
    np.bitwise_and.at(neutral, succ_u, ~np.asarray(g.bits, dtype=g.ctype)[succ_a])
    out.flags.writeable = False
    remember(out, "derived", {"next_state": weakref.ref(next_state), "neutral": neutral,
                               "success": (succ_u, succ_a), "base": facts})


PLANNERS = {"value": value_iteration, "policy": policy_iteration, "shortest": shortest_path}


def plan(name: str, next_state: np.ndarray, outcome: np.ndarray, **kw) -> PlanResult:
    """Run the planner called ``name`` ("value", "policy" or "shortest")."""
    try:
        fn = PLANNERS[name]
    except KeyError:
        raise ArmtwinError(f"unknown planner {name!r}; expected one of {', '.join(PLANNERS)}") from None
    return fn(next_state, outcome, **kw)


def rollout(policy: np.ndarray, next_state: np.ndarray, outcome: np.ndarray, start_s: "int | np.integer | np.ndarray",
            max_steps: int) -> np.ndarray:
    """States visited following ``policy`` from ``start_s`` (start included); stops after a
    success or failure transition, when a state repeats (a deterministic loop), or after
    ``max_steps`` steps."""
    s = int(start_s)
    S = len(policy)
    if not 0 <= s < S:
        raise ArmtwinError(f"start state {s} outside the table; expected 0..{S - 1}")
    path = [s]
    seen = {s}
    for _ in range(int(max_steps)):
        a = int(policy[s])
        o = int(outcome[s, a])
        s = int(next_state[s, a])
        path.append(s)
        if o != NEUTRAL or s in seen:
            break
        seen.add(s)
    return np.asarray(path, dtype=np.int64)
