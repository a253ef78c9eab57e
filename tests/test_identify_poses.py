"""D-optimal pose suggestion (pure math) and the suggest-poses command."""

import numpy as np
import pytest

from armtwin.cli import main
from armtwin.identify import identify, lattice, suggest_poses
from armtwin.identify.poses import information_logdet
from armtwin.errors import ArmtwinError
from armtwin.urdf import FAMILIES, load_params


@pytest.mark.parametrize("robot", ["hebi-rrr", "makeblock-rrp"])
def test_greedy_pick_beats_random_subsets(robot):
    ps = load_params(robot)
    cand = lattice(ps.lower, ps.upper, 7)
    idx = suggest_poses(ps.family, ps.p, cand, 4)
    assert len(set(idx.tolist())) == 4
    best = information_logdet(ps.family, ps.p, cand[idx])
    rng = np.random.default_rng(0)
    rand = [information_logdet(ps.family, ps.p, cand[rng.choice(len(cand), 4, replace=False)])
            for _ in range(200)]
    assert best > np.percentile(rand, 99)
    # the picked poses (with the zero-pose row) identify the robot
    res = identify(ps.family, cand[idx], ps.family.fk(cand[idx], ps.p),
                   zero_x=float(ps.family.fk(np.zeros(3), ps.p)[0]))
    assert np.allclose(res.p, ps.p, atol=1e-12)


@pytest.mark.parametrize("robot", ["hebi-rrr", "makeblock-rrp"])
def test_greedy_close_to_exhaustive_optimum(robot):
    import itertools
    ps = load_params(robot)
    cand = lattice(ps.lower, ps.upper, 4)
    idx = suggest_poses(ps.family, ps.p, cand, 2)
    got = information_logdet(ps.family, ps.p, cand[idx])
    from armtwin.identify import regressor_for
    reg = regressor_for(ps.family)
    Y = reg.Y(cand)
    Mi = np.einsum("mij,mik->mjk", Y, Y)
    z = reg.zero_x_row()[0]
    pairs = np.array(list(itertools.combinations(range(len(cand)), 2)))
    sign, logdet = np.linalg.slogdet(np.outer(z, z)[None] + Mi[pairs[:, 0]] + Mi[pairs[:, 1]])
    best = float(np.max(np.where(sign > 0, logdet, -np.inf)))
    assert got <= best + 1e-9
    assert np.exp(got - best) > 0.95       # det within 5 % of the best pair


def test_given_poses_change_the_choice_and_one_pose_suffices_with_zero_row():
    ps = load_params("hebi-rrr")
    cand = lattice(ps.lower, ps.upper, 6)
    first = suggest_poses(ps.family, ps.p, cand, 1)
    # one pose plus the zero-pose row already determines all four lengths
    assert np.isfinite(information_logdet(ps.family, ps.p, cand[first]))
    assert information_logdet(ps.family, ps.p, cand[first], zero_x=False) == -np.inf
    after = suggest_poses(ps.family, ps.p, cand, 1, given_q=cand[first])
    assert after[0] != first[0]
    # greedy: picking 2 at once starts with the same pose as picking 1
    assert suggest_poses(ps.family, ps.p, cand, 2)[0] == first[0]


def test_offsets_design_and_bad_k():
    fam = FAMILIES["rrr"]
    p = np.array([0.086, 0.175, 0.26, 0.0425])
    cand = lattice([-1, -1, -1], [1, 1, 1], 5)
    idx = suggest_poses(fam, p, cand, 3, offsets=True)
    assert np.isfinite(information_logdet(fam, p, cand[idx], offsets=True))
    with pytest.raises(ArmtwinError, match="cannot pick"):
        suggest_poses(fam, p, cand[:2], 3)
    with pytest.raises(ArmtwinError, match=">= 1"):
        suggest_poses(fam, p, cand, 0)
    with pytest.raises(ArmtwinError, match="bins must be >= 2"):
        lattice([-1, -1, -1], [1, 1, 1], 1)


def test_suggest_poses_cli_collision_free(tmp_path, capsys):
    out = tmp_path / "next.csv"
    assert main(["suggest-poses", "hebi-rrr", "--bins", "6", "-n", "4", "-o", str(out)]) == 0
    rows = out.read_text().splitlines()
    assert rows[0] == "joint1,joint2,joint3" and len(rows) == 5         # the robot's joint names
    Q = np.array([[float(v) for v in r.split(",")] for r in rows[1:]])
    ps = load_params("hebi-rrr")
    assert np.all(ps.within_limits(Q))
    from armtwin.twin import Twin, load_scene
    with Twin(ps, load_scene("default", family="rrr")) as twin:
        collides, _ = twin.check_batch(Q)
    assert not np.any(collides)
    # refuses to overwrite; a bad --given file is a one-line error
    assert main(["suggest-poses", "hebi-rrr", "--bins", "6", "-n", "4", "-o", str(out)]) == 2
    bad = tmp_path / "g.csv"
    bad.write_text("q1,q2,q3,x,y\n")
    capsys.readouterr()
    assert main(["suggest-poses", "hebi-rrr", "-n", "2", "--given", str(bad)]) == 2
    assert "column 'z'" in capsys.readouterr().err
