"""Class 5 (round two): certainty that is not there, and files that do not notice corruption.

``identify --write-params`` from one pose repeated six times wrote standard errors of 3e-17 m and
``train --samples`` then planned as if the lengths were exact; one flipped bit in a policy file's
``collides`` (a colliding state now free) was accepted. Repeated poses and exact fits now give no
standard errors and a warning; policy and task files carry a checksum over their arrays (what a
deliberate edit can still do is in docs/planning.md). Both robots."""

from __future__ import annotations

import numpy as np
import pytest

from armtwin.rl.envs.defaults import FAMILY_DEFAULTS
from armtwin.urdf import load_params, load_robot
from _npz import edited_npz

ROBOTS = {"hebi-rrr": "rrr", "makeblock-rrp": "rrp"}
#: a generic pose of each robot, and its TCP x at the all-zero pose
POSE = {"hebi-rrr": [0.3, 0.4, -0.6], "makeblock-rrp": [0.4, 0.3, -0.03]}


def _write(path, q, tcp, sigma=None):
    cols = "q1,q2,q3,x,y,z" + (",sx,sy,sz" if sigma is not None else "")
    rows = [[*a, *b] + ([] if sigma is None else list(sigma)) for a, b in zip(q, tcp)]
    path.write_text(cols + "\n" + "".join(",".join(map(repr, map(float, r))) + "\n" for r in rows))
    return path


def _zero_x(ps) -> str:
    return repr(float(ps.tcp(np.clip(np.zeros(3), ps.lower, ps.upper))[0]))


@pytest.mark.parametrize("robot", sorted(ROBOTS))
@pytest.mark.parametrize("method", ["lstsq", "nonlinear"])
@pytest.mark.parametrize("case", ["copies", "noisy repeats", "jitter below the distinct-pose tolerance",
                                  "two poses, exact"])
def test_repeated_poses_give_no_standard_errors(cli, tmp_path, robot, method, case):
    ps = load_robot(robot)
    rng = np.random.default_rng(7)
    q = np.tile(POSE[robot], (6, 1))
    if case == "jitter below the distinct-pose tolerance":
        q = q + rng.uniform(-2e-7, 2e-7, q.shape)
    if case == "two poses, exact":
        q = np.vstack([q[:3], np.tile(np.clip(np.array(POSE[robot]) * 0.5, ps.lower, ps.upper), (3, 1))])
    tcp = ps.tcp(q) + (rng.normal(0, 5e-4, q.shape) if case == "noisy repeats" else 0.0)
    meas = _write(tmp_path / "m.csv", q, tcp)
    out = tmp_path / "fit.toml"
    code_out, err = cli("identify", robot, meas, "--zero-x", _zero_x(ps), "--method", method, "--write-params", out,
                        status=None)
    if not out.exists():        # the nonlinear fit (more unknowns) cannot be made from one pose at all
        assert method == "nonlinear" and "cannot identify" in err
        return
    assert "armtwin: warning:" in err and "no standard errors" in err, err
    assert "Std.err." not in code_out
    fitted = load_robot(str(out))
    assert fitted.uncertainty is None                                 # nothing to plan with as if exact
    _, err = cli("train", out, "--goal", *map(str, ps.tcp(np.asarray(POSE[robot]))), "--samples", "2",
                 "-o", tmp_path / "p.npz")
    assert "has no [uncertainty]" in err


@pytest.mark.parametrize("robot", sorted(ROBOTS))
def test_distinct_noisy_poses_still_give_honest_standard_errors(tmp_path, robot):
    from armtwin.identify import identify

    ps = load_params(robot)
    rng = np.random.default_rng(3)
    q = rng.uniform(ps.lower, ps.upper, (30, 3))
    noise = 1e-3
    res = identify(ps.family, q, ps.tcp(q) + rng.normal(0, noise, q.shape), limits=(ps.lower, ps.upper))
    assert not res.warnings and res.covariance is not None
    assert all(noise / 100 < s < 100 * noise for s in res.std.values()), res.std
    with_sigma = identify(ps.family, np.tile(q[:1], (6, 1)).tolist() + q[1:].tolist(),
                          ps.tcp(np.vstack([np.tile(q[:1], (6, 1)), q[1:]])), sigma=noise, limits=(ps.lower, ps.upper))
    assert min(with_sigma.std.values()) > noise / 100          # given sigmas: errors from them, never tiny


def test_an_exact_fit_of_distinct_poses_has_no_standard_errors():
    """Noise-free synthetic data: the residual is rounding (1e-17 m), no evidence of precision."""
    from armtwin.identify import identify

    ps = load_robot("hebi-rrr")
    q = np.random.default_rng(0).uniform(ps.lower, ps.upper, (20, 3))
    res = identify(ps.family, q, ps.tcp(q))
    assert res.covariance is None and res.std == {} and "exact to rounding" in res.warnings[0]


def test_rank_deficient_poses_write_nothing(cli, tmp_path):
    ps = load_robot("hebi-rrr")
    q = np.tile([0.3, 0.4, -0.6], (6, 1))
    meas = _write(tmp_path / "m.csv", q, ps.tcp(q))
    _, err = cli("identify", "hebi-rrr", meas, "--write-params", tmp_path / "fit.toml")      # no --zero-x: rank 3 of 4
    assert "cannot identify" in err and "rank 3 of 4" in err and not (tmp_path / "fit.toml").exists()


# --- checksums -------------------------------------------------------------------------------------
@pytest.fixture(scope="module", params=sorted(ROBOTS))
def files(request, tmp_path_factory):
    from armtwin.cli import main

    robot = request.param
    d = tmp_path_factory.mktemp("files")
    task = FAMILY_DEFAULTS[ROBOTS[robot]]
    assert main(["train", robot, "--goal", *map(str, task["pick"]), "--bins", "8", "--tolerance", "0.1", "--no-cache",
                 "-o", str(d / "p.npz")]) == 0
    assert main(["pick-place", robot, "--pick", *map(str, task["pick"]), "--place", *map(str, task["place"]),
                 "--bins", "12", "--no-cache", "-o", str(d / "t.npz")]) == 0
    return robot, d


def test_a_flipped_bit_in_collides_is_caught_by_the_checksum(files, cli, tmp_path):
    """The edit the CRC cannot see (the file saved again after the bit flipped): a colliding state
    now free. The checksum over the arrays catches it; with it recomputed (a deliberate edit) the
    file loads — docs/planning.md says so."""
    from armtwin.rl import load_policy
    from armtwin.rl.derive import pack, unpack

    robot, d = files
    pf = load_policy(d / "p.npz")
    collides = pf.collides.copy()
    s = int(np.flatnonzero(collides)[0])
    collides[s] = False
    bad = edited_npz(d / "p.npz", tmp_path / "flipped.npz", reseal=False, collides=pack(collides))
    for argv in (["run", bad], ["execute", bad, "--backend", "sim", "--fast"], ["explain", bad]):
        _, err = cli(*argv)
        assert "its checksum does not match its arrays" in err, err
    resealed = edited_npz(d / "p.npz", tmp_path / "resealed.npz", collides=pack(collides))
    assert not unpack(np.load(resealed)["collides"], (pf.grid.n_states,), "c")[s]
    assert not load_policy(resealed).collides[s]                       # a deliberate edit is not caught here


def test_a_task_file_edited_after_it_was_written_is_refused(files, cli, tmp_path):
    robot, d = files
    with np.load(d / "t.npz") as z:
        path_q = z["path_q"].copy()
    path_q[3] += 0.05
    for argv_file in (edited_npz(d / "t.npz", tmp_path / "moved.npz", reseal=False, path_q=path_q),
                      edited_npz(d / "t.npz", tmp_path / "nosum.npz", reseal=False, checksum=None)):
        _, err = cli("execute", argv_file, "--backend", "sim", "--fast")
        assert "checksum" in err, err


def test_the_checksum_covers_every_array(tmp_path):
    from armtwin.io import arrays_checksum

    base = {"a": np.arange(6, dtype=np.int32), "b": np.array("text"), "c": np.zeros((2, 3))}
    want = arrays_checksum(base)
    variants = {"a value": dict(base, a=np.array([0, 1, 2, 3, 4, 6], np.int32)),
                "a dtype": dict(base, a=np.arange(6, dtype=np.int64)),
                "a shape": dict(base, c=np.zeros((3, 2))),
                "a name": {"a": base["a"], "b": base["b"], "d": base["c"]},
                "text": dict(base, b=np.array("texT")),
                "an entry dropped": {"a": base["a"], "b": base["b"]},
                "an entry added": dict(base, e=np.zeros(1))}
    for name, arrays in variants.items():
        assert arrays_checksum(arrays) != want, name
    assert arrays_checksum(dict(base, checksum=np.array("x"))) == want      # the checksum entry itself is not covered
