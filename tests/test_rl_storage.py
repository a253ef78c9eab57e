"""What tables derive instead of storing, and the files they live in: the table cache (packed
bits, a checksum, stale temporary files) and policy files (format 2, validated entry by entry)."""

from __future__ import annotations

import io
import json
import os
import time
import zipfile

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from armtwin.errors import ArmtwinError
from armtwin.rl import Grid, Table, goal_states, outcomes, shortest_path
from armtwin.rl.cache import cache_path, load_cached, save_cached, sweep_stale
from armtwin.rl.derive import chain_tcp, grid_tcp, motion_verdicts, next_states, pack, unpack
from armtwin.rl.policy_io import FORMAT, load_policy, save_policy
from armtwin.twin import parse_scene
from armtwin.urdf import load_robot
from _npz import edited_npz

GOAL = (0.3, 0.0, 0.2)


# --------------------------------------------------------------------------- derived arrays
@settings(max_examples=40, deadline=None)
@given(bins=st.tuples(st.integers(2, 7), st.integers(2, 7), st.integers(2, 7)))
def test_next_states_are_the_grids(bins):
    grid = Grid(np.zeros(3), np.ones(3), bins)
    assert np.array_equal(next_states(grid), grid.next_states())


@settings(max_examples=40, deadline=None)
@given(bins=st.tuples(st.integers(2, 6), st.integers(2, 6), st.integers(2, 6)), seed=st.integers(0, 2**16))
def test_motion_verdicts_join_end_states_and_the_proof(bins, seed):
    """A move collides exactly when an end state collides or its proof failed; the move back
    shares the verdict; a stay never collides."""
    rng = np.random.default_rng(seed)
    grid = Grid(np.zeros(3), np.ones(3), bins)
    S = grid.n_states
    collides, up = rng.random(S) < 0.3, rng.random((S, 3)) < 0.2
    got = motion_verdicts(grid, collides, up)
    ns = grid.next_states()
    for s in range(S):
        for a in range(6):
            s2 = ns[s, a]
            if s2 == s:
                assert not got[s, a]
                continue
            lo = min(s, s2)
            assert got[s, a] == (collides[s] or collides[s2] or up[lo, a // 2])


@pytest.mark.parametrize("robot", ["hebi-rrr", "makeblock-rrp"])
def test_grid_tcp_is_the_symbolic_model(robot):
    """The chain's TCPs equal the parameter set's sympy model, in float32 exactly."""
    ps = load_robot(robot)
    grid = Grid.for_robot(ps, (9, 7, 8))
    Q = grid.q(np.arange(grid.n_states))
    want = ps.tcp(Q)
    assert np.array_equal(grid_tcp(ps, grid), want.astype(np.float32))
    np.testing.assert_allclose(chain_tcp(ps, Q), want, atol=1e-12)


def test_pack_round_trip_and_wrong_lengths():
    bits = np.random.default_rng(0).random((37, 3)) < 0.5
    data = pack(bits)
    assert data.dtype == np.uint8 and data.shape == ((37 * 3 + 7) // 8,)
    assert np.array_equal(unpack(data, (37, 3), "x"), bits)
    with pytest.raises(ArmtwinError, match="packed bytes"):
        unpack(data[:-1], (37, 3), "x")
    with pytest.raises(ArmtwinError, match="packed bytes"):
        unpack(data.astype(np.int16), (37, 3), "x")


def _derived_table(seed=0, bins=(6, 5, 7), ps=None):
    ps = ps or load_robot("hebi-rrr")
    grid = Grid.for_robot(ps, bins)
    rng = np.random.default_rng(seed)
    collides, up = rng.random(grid.n_states) < 0.2, rng.random((grid.n_states, 3)) < 0.1
    return ps, Table(grid, collides=collides, motion_up=up, tcp_fn=lambda: grid_tcp(ps, grid), key="k" * 64,
                     meta={"robot": ps.name})


def test_a_derived_table_plans_as_its_explicit_arrays_do():
    ps, t = _derived_table()
    explicit = Table(t.grid, t.grid.next_states(), t.collides, t.motion_collides, t.tcp)
    assert t.grid_moves and t.tcp_derived and not explicit.grid_moves and not explicit.tcp_derived
    assert np.array_equal(t.failure_mask(), explicit.failure_mask())
    mask = goal_states(t, GOAL, 0.1)
    assert np.array_equal(mask, goal_states(explicit, GOAL, 0.1))
    assert np.array_equal(outcomes(t, mask), outcomes(explicit, mask))
    with pytest.raises(ArmtwinError, match="either motion_collides"):
        Table(t.grid, collides=t.collides, tcp=t.tcp)


# --------------------------------------------------------------------------- the cache
def test_cache_entry_round_trip_checksum_and_formats(tmp_path):
    ps, t = _derived_table()
    path = cache_path(tmp_path, t.key)
    save_cached(path, t)
    fn = lambda: grid_tcp(ps, t.grid)   # noqa: E731
    got = load_cached(path, t.key, t.grid, fn)
    assert got is not None and got.meta == t.meta
    assert np.array_equal(got.collides, t.collides) and np.array_equal(got.motion_collides, t.motion_collides)
    assert load_cached(path, "x" * 64, t.grid, fn) is None            # another key
    # an altered but well-formed entry: one verdict flipped, the archive rewritten, the old checksum kept
    with np.load(path) as z:
        data = {k: z[k] for k in z.files}
    data["collides"] = data["collides"].copy()
    data["collides"][0] ^= 1
    buf = io.BytesIO()
    np.savez(buf, **data)
    path.write_bytes(buf.getvalue())
    assert load_cached(path, t.key, t.grid, fn) is None
    # an entry of the older format is not trusted either
    buf = io.BytesIO()
    np.savez(buf, key=np.array(t.key), meta=np.array("{}"), collides=t.collides, motion_collides=t.motion_collides,
             tcp=t.tcp)
    path.write_bytes(buf.getvalue())
    assert load_cached(path, t.key, t.grid, fn) is None
    path.write_bytes(b"PK\x03\x04 truncated")
    assert load_cached(path, t.key, t.grid, fn) is None


def test_cache_entry_is_small_at_a_million_states(tmp_path):
    ps = load_robot("hebi-rrr")
    grid = Grid.for_robot(ps, 100)
    rng = np.random.default_rng(1)
    t = Table(grid, collides=rng.random(grid.n_states) < 0.3, motion_up=rng.random((grid.n_states, 3)) < 0.05,
              tcp_fn=lambda: grid_tcp(ps, grid), key="a" * 64)
    path = cache_path(tmp_path, t.key)
    save_cached(path, t)
    assert path.stat().st_size <= 2_000_000


def test_stale_temporary_files_are_swept_from_the_cache(tmp_path):
    old, fresh, other = (tmp_path / ".table-abc.npz.x1.tmp", tmp_path / ".table-abc.npz.x2.tmp",
                         tmp_path / ".notes.txt.x3.tmp")
    for p in (old, fresh, other):
        p.write_bytes(b"half written")
    long_ago = time.time() - 3600
    os.utime(old, (long_ago, long_ago))
    os.utime(other, (long_ago, long_ago))
    assert sweep_stale(tmp_path) == 1
    assert not old.exists() and fresh.exists() and other.exists()
    # saving an entry sweeps too
    os.utime(fresh, (long_ago, long_ago))
    ps, t = _derived_table()
    save_cached(cache_path(tmp_path, t.key), t)
    assert not fresh.exists()


# --------------------------------------------------------------------------- policy files
def _policy(tmp_path, scene_text='name = "empty"\n', name="p.npz"):
    ps, t = _derived_table(seed=3, bins=(9, 8, 9))
    scene = parse_scene(scene_text, str(tmp_path / "scene.toml"))
    mask = goal_states(t, GOAL, 0.1)
    out = outcomes(t, mask)
    res = shortest_path(t.next_state, out)
    path = tmp_path / name
    save_policy(path, ps=ps, scene=scene, table=t, goal=GOAL, tolerance=0.1, outcome=out, result=res, gamma=0.95,
                rewards=(1.0, -1.0, 0.0), goal_mask=mask)
    return path, t, mask, out, res


def test_policy_round_trip_derives_the_table(tmp_path):
    path, t, mask, out, res = _policy(tmp_path)
    pf = load_policy(path)
    assert pf.grid == t.grid and np.array_equal(pf.goal_mask, mask)
    for name in ("collides", "next_state", "motion_collides", "tcp"):
        assert np.array_equal(getattr(pf, name), getattr(t, name)), name
    assert np.array_equal(pf.outcome, out) and np.array_equal(pf.policy, res.policy)
    assert np.array_equal(pf.value, res.value)
    with zipfile.ZipFile(path) as z:
        assert "next_state.npy" not in z.namelist() and "tcp.npy" not in z.namelist()


def _rewrite(path, **changes):
    edited_npz(path, path, **changes)


def test_damaged_policy_files_are_one_line_errors(tmp_path):
    """Each damage of issue 11 is refused with one ArmtwinError line, before anything is used."""
    path, t, mask, out, res = _policy(tmp_path)
    good = path.read_bytes()
    with np.load(path) as z:
        meta = json.loads(str(z["meta"]))
        S = t.n_states
    cases = {
        "truncated zip": lambda: path.write_bytes(good[: len(good) // 2]),
        "not a zip": lambda: path.write_bytes(b"hello"),
        "policy as floats": lambda: _rewrite(path, policy=res.policy.astype(float)),
        "actions out of range": lambda: _rewrite(path, policy=np.full(S, 9, np.int8)),
        "NaN goal": lambda: _rewrite(path, goal=np.array([np.nan, 0.0, 0.0])),
        "float next-state table": lambda: _rewrite(path, next_state=t.next_state.astype(float)),
        "next states off the grid": lambda: _rewrite(path, next_state=np.full((S, 6), S, np.int32)),
        "out-of-range outcomes": lambda: _rewrite(path, outcome=np.full((S, 6), 7, np.int8)),
        "a list where metadata belongs": lambda: _rewrite(path, meta=np.array(json.dumps([meta]))),
        "NaN tolerance": lambda: _rewrite(path, meta=np.array(json.dumps(dict(meta, tolerance=float("nan"))))),
        "missing policy": lambda: _rewrite(path, policy=None),
        "unknown entry": lambda: _rewrite(path, extra=np.zeros(3)),
        "short bit field": lambda: _rewrite(path, collides=np.zeros(3, np.uint8)),
        "goal state off the grid": lambda: _rewrite(path, goal_states=np.array([S + 5], np.int32)),
        "value code past its levels": lambda: _rewrite(path, value_code=np.full(S, 250, np.uint8)),
        "scene as a list": lambda: _rewrite(path, scene=np.array("[]")),
        "scene of another hash": lambda: _rewrite(path, scene=np.array(json.dumps(
            {"name": "other", "ground_z": None, "obstacles": []}))),
        "pickled object": lambda: _rewrite(path, goal_states=np.array([object()], dtype=object)),
    }
    for name, damage in cases.items():
        path.write_bytes(good)
        damage()
        with pytest.raises(ArmtwinError) as info:
            load_policy(path)
        msg = str(info.value)
        assert "\n" not in msg and str(path) in msg, (name, msg)
    path.write_bytes(good)
    assert load_policy(path).grid == t.grid


def test_older_policy_format_asks_to_retrain(tmp_path):
    path = tmp_path / "old.npz"
    buf = io.BytesIO()
    np.savez_compressed(buf, meta=np.array(json.dumps({"format": "armtwin-policy-1"})), policy=np.zeros(8, np.int8))
    path.write_bytes(buf.getvalue())
    with pytest.raises(ArmtwinError, match="older format armtwin-policy-1.*retrain"):
        load_policy(path)
    assert FORMAT == "armtwin-policy-3"


def test_policy_scene_without_a_name_rebuilds(tmp_path):
    """A valid scene without the optional name: the stored scene rebuilds and matches its hash."""
    text = '[ground]\nz = 0.0\n[[obstacle]]\nshape = "box"\nsize = [0.05, 0.05, 0.2]\nposition = [0.3, 0.1, 0.1]\n'
    path, *_ = _policy(tmp_path, text)
    pf = load_policy(path)
    scene = pf.scene()
    assert scene.hash() == pf.scene_hash and scene.obstacles[0].size == (0.05, 0.05, 0.2)


def _mesh_folder(tmp_path, name, scene_text):
    """A folder holding a cube mesh and a scene file naming it (relative)."""
    trimesh = pytest.importorskip("trimesh")
    here = tmp_path / name
    here.mkdir()
    trimesh.creation.box(extents=(0.04, 0.04, 0.04)).export(here / "cube.stl")
    (here / "scene.toml").write_text(scene_text)
    return here


def test_policy_mesh_scene_loads_from_another_folder(tmp_path, monkeypatch):
    from armtwin.twin import load_scene

    here = _mesh_folder(tmp_path, "scenes", '[[obstacle]]\nname = "cube"\nshape = "mesh"\nfile = "cube.stl"\n'
                                            'position = [0.3, 0.0, 0.1]\n')
    monkeypatch.chdir(here)
    scene = load_scene("scene.toml")
    ps, t = _derived_table(seed=3, bins=(9, 8, 9))
    mask = goal_states(t, GOAL, 0.1)
    out = outcomes(t, mask)
    res = shortest_path(t.next_state, out)
    path = tmp_path / "mesh.npz"
    save_policy(path, ps=ps, scene=scene, table=t, goal=GOAL, tolerance=0.1, outcome=out, result=res, gamma=0.95,
                rewards=(1.0, -1.0, 0.0), goal_mask=mask)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    pf = load_policy(path)
    assert pf.scene().hash() == scene.hash()
    (here / "cube.stl").rename(here / "moved.stl")
    with pytest.raises(ArmtwinError, match="needs mesh file .*cube.stl"):
        pf.scene()


def test_cli_policy_from_a_nameless_mesh_scene_runs_from_another_folder(tmp_path, monkeypatch, capsys):
    """train in one folder with a scene that has no name and a mesh beside it; run and explain
    from another folder; a damaged copy of the file is one error line and exit 2."""
    from armtwin.cli import main

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    here = _mesh_folder(tmp_path, "work", '[ground]\nz = 0.0\n[[obstacle]]\nshape = "mesh"\nfile = "cube.stl"\n'
                                          'position = [0.25, -0.25, 0.1]\n')
    monkeypatch.chdir(here)
    assert main(["train", "hebi-rrr", "--scene", "scene.toml", "--goal", *map(str, GOAL), "--bins", "9",
                 "--tolerance", "0.08", "-o", "p.npz"]) == 0
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    capsys.readouterr()
    assert main(["run", str(here / "p.npz"), "--start", "0", "0.4", "0"]) in (0, 1)
    assert "steps" in capsys.readouterr().out
    damaged = elsewhere / "d.npz"
    damaged.write_bytes((here / "p.npz").read_bytes()[:2000])
    for argv in (["run", str(damaged)], ["explain", str(damaged)]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("armtwin: error:") and err.count("\n") == 1 and "d.npz" in err
