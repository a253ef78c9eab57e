"""The fast table fill on arms other than the shipped ones: random valid parameter sets of both
families (their lengths drawn within +-30 % of the shipped ones, and the sets with a link thinner
than PyBullet's 2 mm that once could not be trained at all), at several bin counts. Every fill
equals the naive PyBullet loop state by state, and an independent dense check never finds a move
marked free touching anything."""

from __future__ import annotations

import numpy as np
import pytest

from armtwin.rl import Grid, build_table
from armtwin.rl.motion import MIN_GAP_M
from armtwin.twin.clearance import Clearance
from armtwin.twin.geometry import ArmModel
from armtwin.urdf import load_params

#: the sets issue 19 reported refused ("PyBullet rounds a cylinder's corners differently"): a
#: 1 mm turret between the base and the shoulder; the Makeblock arm's 1 mm slider rod
THIN = {"hebi-rrr": {"l3": 0.2323, "l1": 0.0575, "o1": 0.0695}, "makeblock-rrp": {"l4": -0.012}}


def _random_set(robot: str, seed: int):
    ps = load_params(robot)
    if seed < 0:
        return load_params(robot, THIN[robot])
    rng = np.random.default_rng(seed)
    return load_params(robot, {k: v * rng.uniform(0.7, 1.3) for k, v in ps.lengths.items()})


@pytest.mark.parametrize("robot,seed,bins", [
    ("hebi-rrr", -1, (9, 8, 7)), ("hebi-rrr", 0, (7, 9, 8)), ("hebi-rrr", 1, (11, 7, 6)), ("hebi-rrr", 2, (6, 6, 10)),
    ("makeblock-rrp", -1, (8, 9, 6)), ("makeblock-rrp", 0, (9, 7, 5)), ("makeblock-rrp", 1, (6, 10, 7)),
    ("makeblock-rrp", 2, (10, 6, 8)),
])
def test_a_random_arm_fills_as_the_naive_loop(make_twin, robot, seed, bins):
    ps = _random_set(robot, seed)
    twin = make_twin(ps, "default")
    if seed < 0:            # the thin link is modelled by a solid that contains PyBullet's shape
        assert not ArmModel(twin).solid_exact.all()
    grid = Grid.for_robot(ps, bins)
    table = build_table(twin, grid, cache_dir=False, workers=1)
    Q = grid.q(np.arange(grid.n_states))
    naive = twin.check_batch(Q)[0]      # reset, performCollisionDetection, getContactPoints, each confirmed
    np.testing.assert_array_equal(table.collides, naive)
    assert 0 < naive.sum() < grid.n_states
    # the motions, densely: K samples at most D / (K - 1) of travel apart
    K = 61
    D = 2.0 * max(m * (n + 1) for m, n in zip(table.meta["motion_margins"], table.meta["motion_samples"]))
    clear = Clearance(twin)
    t = np.linspace(0.0, 1.0, K)[:, None]
    strides = grid.strides()
    rng = np.random.default_rng(7)
    free_checked = 0
    assert table.motion_up is not None
    for j in range(3):
        up = table.motion_up[:, j]
        has = grid.decode(np.arange(grid.n_states))[:, j] < grid.bins[j] - 1
        moves = np.flatnonzero(has & ~naive & ~np.roll(naive, -int(strides[j])))
        for s in moves[up[moves]][:10]:        # refused: a sample touches, or comes within the minimum travel
            assert clear(Q[s] + t * (Q[s + strides[j]] - Q[s]), 0.01).min() < MIN_GAP_M + D / (K - 1)
        free = moves[~up[moves]]
        near = free[clear(Q[free], 0.02) < 0.02]
        for s in rng.permutation(near)[:12]:   # marked free, starting near something: never touches
            assert clear(Q[s] + t * (Q[s + strides[j]] - Q[s]), 0.01).min() > 0
            free_checked += 1
    assert free_checked >= 12


def test_train_takes_the_set_issue_19_reported(tmp_path, capsys):
    """``armtwin train hebi-rrr --set l3=0.2323 --set l1=0.0575 --set o1=0.0695`` trains."""
    from armtwin.cli import main

    out = tmp_path / "thin.npz"
    sets = [f"--set={k}={v}" for k, v in THIN["hebi-rrr"].items()]
    assert main(["train", "hebi-rrr", *sets, "--goal", "0.3", "0", "0.2", "-o", str(out), "--no-cache"]) == 0
    assert out.exists() and "wrote" in capsys.readouterr().out
