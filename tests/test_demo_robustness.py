"""``armtwin demo`` corrects twins it was not tuned on: seeded random errors of 1-4 cm on every
length (:func:`armtwin.workflows.correction.random_twin_set`), both robots, a small grid. The
wide sweep is ``benchmarks/bench_demo_robustness.py``.

The cases include what used to stop the loop: targets out of reach of the wrong twin (makeblock
seeds 0 and 2: the first run goes to the nearest point that twin reaches, then the corrected twin
reaches the target), a wrong twin that puts the arm in contact where it stands (makeblock seed 2:
its gripper inside link 2 at home; hebi seed 5: a shoulder so low that link 2 sinks into the base
and every default target is "reachable only in collision"), and arms left in a pocket of the grid.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from armtwin.cli import main

NOISE = 0.0005
BINS = {"hebi-rrr": ["25", "19", "25"], "makeblock-rrp": ["25", "25", "11"]}


def _demo(robot, seed, tmp_path, capsys):
    from armtwin.urdf import load_robot
    from armtwin.workflows.correction import random_twin_set

    twin_set = random_twin_set(load_robot(robot), np.random.default_rng(seed), 0.01, 0.04)
    out = tmp_path / "demo"
    argv = ["demo", "--robot", robot, "--noise", str(NOISE), "--seed", str(seed), "--bins", *BINS[robot],
            "--no-cache", "--out", str(out), "--json"]
    for s in twin_set:
        argv += ["--twin-set", s]
    code = main(argv)
    captured = capsys.readouterr()
    assert code == 0, captured.err
    return json.loads((out / "report.json").read_text())


@pytest.mark.slow
@pytest.mark.parametrize("robot, seed", [("hebi-rrr", 0), ("hebi-rrr", 2), ("hebi-rrr", 5),
                                         ("makeblock-rrp", 0), ("makeblock-rrp", 2), ("makeblock-rrp", 4)])
def test_the_loop_corrects_random_twin_errors(robot, seed, tmp_path, capsys):
    r = _demo(robot, seed, tmp_path, capsys)
    before, after = np.array(r["tcp_error_before_m"]), np.array(r["tcp_error_after_m"])
    assert len(after) == len(r["targets"]) == 4
    assert after.max() <= 0.003 + NOISE, after
    assert before.max() > 0.02 and after.max() * 5 < before.max()
    for k, true in r["true"].items():
        assert abs(r["twin_initial"][k] - true) >= 0.01 - 1e-4          # every length was 1-4 cm off
        assert abs(r["identified"][k] - true) < 0.002, k
    # every target the wrong twin could not reach went to the nearest point it could, and says so
    for sub in r["substitutes_before"]:
        assert sub["aim_distance_m"] > 0 and f"target {sub['target']}" in sub["why"]
    if robot == "makeblock-rrp" and seed in (0, 2):
        assert r["substitutes_before"] and all("out of reach of makeblock-rrp-twin" in s["why"]
                                               for s in r["substitutes_before"])
        from armtwin.workflows.correction import text_report

        assert "its first run went to the nearest point that twin reaches" in text_report(r)
    if robot == "makeblock-rrp" and seed == 2:
        assert r["unchecked_before"] == ["link2-tcp"]
    if robot == "hebi-rrr" and seed == 5:
        assert r["unchecked_before"] == ["base_link-link2"]


def test_after_identification_a_target_out_of_reach_is_the_error(make_twin):
    """The first run treats the wrong twin's "out of reach" as provisional; the corrected twin's
    is an error naming the target."""
    from armtwin.errors import ArmtwinError
    from armtwin.urdf import load_robot
    from armtwin.workflows.correction import CorrectionLoop
    from armtwin.workflows.progress import Stages

    true_ps = load_robot("makeblock-rrp")
    short = true_ps.with_lengths({"l4": -0.08}, name="short")        # reaches down only to z = -0.08
    target = (0.17, 0.05, -0.075)
    loop = CorrectionLoop(true_ps, short, "default", bins=[11], targets=[target], tolerance=None, poses=6,
                          noise=0.0, feedback_noise=0.0, planner="shortest", seed=0, out=None, cache_dir=False,
                          stages=Stages(total=6))
    true_twin, wrong = make_twin(true_ps, loop.scene), make_twin(short, loop.scene)
    provisional = loop._check_targets(true_twin, wrong)                 # noqa: SLF001 - the loop's own check
    assert list(provisional) == [0] and "out of reach of short" in provisional[0]
    with pytest.raises(ArmtwinError, match="target 1 .* is out of reach of short"):
        loop._check_targets(None, wrong)                                # noqa: SLF001


@pytest.mark.parametrize("robot, overrides, pair", [
    ("hebi-rrr", [], ("ground", "tcp")),                        # the rotational fill (the ground turns with the arm)
    ("makeblock-rrp", ["l4=-0.0268"], ("link2", "tcp")),        # the generic fill: the gripper inside link 2 at home
])
def test_a_twin_with_unchecked_pairs_fills_its_own_verdicts(robot, overrides, pair, make_twin):
    """Pairs a twin does not check (the loop's contradicted pairs) leave its table equal to the
    naive loop state by state, under a cache key of their own; workers build the same twin."""
    from armtwin.rl import Grid, build_table
    from armtwin.rl.cache import table_key
    from armtwin.twin import Twin, load_scene
    from armtwin.urdf import load_robot

    ps = load_robot(robot, overrides)
    grid = Grid.for_robot(ps, 9)
    with Twin(ps, "default", unchecked=[pair]) as relaxed:
        plain = make_twin(ps, load_scene("default", family=ps.family.name))
        assert pair in relaxed.unchecked_pairs and pair not in relaxed.checked_pairs
        assert table_key(relaxed, grid) != table_key(plain, grid)
        table = build_table(relaxed, grid, cache_dir=False, progress=False)
        Q = grid.q(np.arange(grid.n_states))
        np.testing.assert_array_equal(table.collides, relaxed.check_batch(Q)[0])
        assert plain.check_batch(Q)[0].sum() > table.collides.sum()
        rebuilt = relaxed.spec().build()
        try:
            assert rebuilt.unchecked_pairs == relaxed.unchecked_pairs
        finally:
            rebuilt.close()
    from armtwin.errors import ArmtwinError

    with pytest.raises(ArmtwinError, match="unchecked pair"):
        Twin(ps, "default", unchecked=[("link2", "nothing")])
