"""Class 6 (round two): inputs that cost far more memory or time than their size.

A 3 MB policy file inflated to 3.2 GB before any check (through unknown extra entries too); a
measurement CSV cost about 33 bytes of memory per byte; ``--bins 2 2 5000`` passed the size
estimate at 400 B per state and took 60 KB per state, a scene of 13,333 obstacles never finished
``train``; ``mirror --fast --rate 1e308`` never ended (class 1's file tests the rate and the
duration). Archives are now checked from their directory first, the CSV reader streams, and a
fill's memory and time are estimated from its motion samples and obstacles before any work."""

from __future__ import annotations

import tracemalloc
import zipfile

import numpy as np
import pytest

from armtwin.urdf import load_robot
from _npz import edited_npz

BOMB_BYTES = 96 << 20          # inflates to 96 MiB from about 100 KB


def _bomb(path, base: dict, name: str, dtype=np.uint8):
    """``path``: the arrays of ``base`` and one more entry ``name`` of BOMB_BYTES zeros, deflated,
    written without ever holding them (the zip directory states their true size)."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for k, v in base.items():
            if k == name:
                continue
            with z.open(k + ".npy", "w") as fh:
                np.lib.format.write_array(fh, np.asarray(v), allow_pickle=False)
        with z.open(name + ".npy", "w", force_zip64=True) as fh:
            count = BOMB_BYTES // np.dtype(dtype).itemsize
            np.lib.format.write_array_header_1_0(fh, {"descr": np.dtype(dtype).str, "fortran_order": False,
                                                      "shape": (count,)})
            chunk = bytes(1 << 20)
            for _ in range(BOMB_BYTES >> 20):
                fh.write(chunk)
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    from armtwin.cli import main
    from armtwin.rl.envs.defaults import FAMILY_DEFAULTS

    d = tmp_path_factory.mktemp("bombs")
    t = FAMILY_DEFAULTS["rrr"]
    assert main(["train", "hebi-rrr", "--goal", *map(str, t["pick"]), "--bins", "8", "--tolerance", "0.1", "--no-cache",
                 "-o", str(d / "p.npz")]) == 0
    assert main(["pick-place", "hebi-rrr", "--pick", *map(str, t["pick"]), "--place", *map(str, t["place"]),
                 "--bins", "12", "--no-cache", "-o", str(d / "t.npz")]) == 0
    np.savez(d / "path.npz", path_q=np.linspace([0, 0, 0], [0.3, 0.2, 0.1], 5), robot="hebi-rrr")
    return d


def _arrays(path):
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("source,entry,needle", [
    ("p.npz", "value_code", "a policy file holds at most 128 B per state of its 512-state grid of 3 joints"),
    ("p.npz", "extra", "unknown entries extra"),
    ("p.npz", "collides", "a policy file holds at most"),
    ("no-bins", "policy", "a policy file holds at most 16 MiB without a grid"),
    ("t.npz", "path_q", "a path file holds at most"),
    ("t.npz", "notes", "unknown entries notes"),
    ("path.npz", "path_q", "a path file holds at most"),
])
def test_a_zip_bomb_is_refused_before_it_inflates(files, cli, tmp_path, source, entry, needle):
    base = _arrays(files / ("p.npz" if source == "no-bins" else source))
    if source == "no-bins":
        base.pop("bins")
    bomb = _bomb(tmp_path / f"bomb-{source}.npz", base, entry)
    assert bomb.stat().st_size < 2 << 20
    argv = ["run", bomb] if source in ("p.npz", "no-bins") else ["execute", bomb, "--backend", "sim", "--fast"]
    tracemalloc.start()
    try:
        _, err = cli(*argv)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert needle in err, err
    assert peak < 32 << 20, f"{peak / 2**20:.0f} MiB"          # nothing was inflated


def test_a_path_files_unknown_entries_are_never_inflated(files, cli, tmp_path):
    """A plain path file (not armtwin's) may carry entries of its own; they are not read."""
    bomb = _bomb(tmp_path / "own.npz", _arrays(files / "path.npz"), "my_notes")
    tracemalloc.start()
    try:
        cli("execute", bomb, "--backend", "sim", "--fast", "--scene", "none", status=0)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 64 << 20, f"{peak / 2**20:.0f} MiB"


@pytest.mark.parametrize("shape", [(10**12,), (2**40, 8), (10**6, 10**6)])
def test_an_array_header_that_claims_more_than_its_entry_holds(files, cli, tmp_path, shape):
    """An entry's header claims a shape its bytes cannot hold (numpy would allocate it first)."""
    base = _arrays(files / "path.npz")
    out = tmp_path / "liar.npz"
    with zipfile.ZipFile(out, "w") as z:
        with z.open("robot.npy", "w") as fh:
            np.lib.format.write_array(fh, base["robot"])
        with z.open("path_q.npy", "w") as fh:
            np.lib.format.write_array_header_1_0(fh, {"descr": "<f8", "fortran_order": False, "shape": shape})
            fh.write(bytes(240))
    _, err = cli("execute", out, "--backend", "sim", "--fast")
    assert "claims" in err and "but inflates to" in err, err


def test_too_many_entries(files, cli, tmp_path):
    extra = {f"e{i}": np.zeros(1) for i in range(80)}
    bad = edited_npz(files / "path.npz", tmp_path / "many.npz", extra)
    _, err = cli("execute", bad, "--backend", "sim", "--fast")
    assert "81 entries" not in err and "entries; a path file holds at most 64" in err


# --- measurement files ------------------------------------------------------------------------------
@pytest.mark.parametrize("sigmas", [False, True])
def test_measurement_memory_is_about_the_size_of_the_file(tmp_path, sigmas):
    """20000 rows (about 3 MB): the reader's peak is within three times the file's size (it was 33
    B per byte: Python lists of floats and the whole text; a 30 MB file now takes 1.3); the values
    are the file's."""
    from armtwin.identify import read_measurements

    ps = load_robot("hebi-rrr")
    rng = np.random.default_rng(0)
    n = 20_000
    q = rng.uniform(ps.lower, ps.upper, (n, 3))
    tcp = ps.tcp(q) + rng.normal(0, 1e-4, (n, 3))
    cols = [q, tcp, np.full((n, 1), 1.0)] + ([np.full((n, 3), 1e-3)] if sigmas else [])
    path = tmp_path / "big.csv"
    with open(path, "w") as f:
        f.write("# family: rrr\nq1,q2,q3,x,y,z,t" + (",sx,sy,sz" if sigmas else "") + "\n")
        np.savetxt(f, np.hstack(cols), delimiter=",", fmt="%.17g")
        f.write("# a comment\n\n")
    size = path.stat().st_size
    tracemalloc.start()
    try:
        m = read_measurements(path, ps.family, limits=ps)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 3 * size, f"{peak / size:.2f} B per byte"
    assert np.array_equal(m.q, q) and np.array_equal(m.tcp, tcp) and len(m.rows) == n
    assert m.rows[0] == 3 and m.rows[-1] == n + 2
    assert (m.sigma is not None) == sigmas


@pytest.mark.parametrize("bad_row", [1, 49_999, 50_001, 60_000])
def test_a_bad_cell_deep_in_a_big_file_is_named_exactly(tmp_path, cli, bad_row):
    """The chunked reader names the row and column as the row-by-row one did."""
    ps = load_robot("hebi-rrr")
    q = np.random.default_rng(1).uniform(ps.lower, ps.upper, (60_000, 3))
    data = np.hstack([q, ps.tcp(q)])
    lines = ["q1,q2,q3,x,y,z"] + [",".join(f"{v:.6f}" for v in r) for r in data]
    lines[bad_row] = lines[bad_row].rsplit(",", 1)[0] + ",oops"
    (tmp_path / "m.csv").write_text("\n".join(lines) + "\n")
    _, err = cli("identify", "hebi-rrr", tmp_path / "m.csv")
    assert f"row {bad_row + 1}, column 'z': 'oops' is not a number" in err


# --- what a fill costs -----------------------------------------------------------------------------
@pytest.mark.parametrize("robot,bins", [("makeblock-rrp", (2, 120, 2)), ("hebi-rrr", (6, 6, 60))])
def test_the_fill_estimate_bounds_the_real_fill(make_twin, robot, bins):
    """Coarse joints (long moves, many motion samples) cost tens of KB per state: the estimate
    holds the measured peak (it once said 400 B per state)."""
    from armtwin.rl import Grid, build_table
    from armtwin.rl.grid import fill_cost

    ps = load_robot(robot)
    twin = make_twin(ps, "default")
    grid = Grid.for_robot(ps, bins)
    est = fill_cost(ps, grid, len(twin.scene.obstacles))
    tracemalloc.start()
    try:
        build_table(twin, grid, cache_dir=False, progress=False, workers=1)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak <= est["bytes"], (peak, est)
    assert est["bytes_per_state"] > 10 * 400 and peak / grid.n_states > 400     # far more than the old figure


@pytest.mark.parametrize("robot", ["hebi-rrr", "makeblock-rrp"])
def test_grids_of_long_moves_are_refused_by_their_real_cost(cli, tmp_path, robot):
    """800,000 states fit at 400 B each (the old estimate) but not at the 100 KB each a fill of two
    coarse joints takes; the message gives the bytes per state."""
    _, err = cli("train", robot, "--goal", "0.1", "0.0", "0.1", "--bins", "2", "2", "200000", "-o", tmp_path / "p.npz")
    assert "800,000 grid states need about" in err and "B per state" in err and "400 B per state" not in err
    from armtwin.rl import Grid
    from armtwin.rl.grid import fill_cost

    ps = load_robot(robot)
    assert fill_cost(ps, Grid.for_robot(ps, (2, 2, 200_000)))["bytes_per_state"] > 10_000
    assert fill_cost(ps, Grid.for_robot(ps, 64))["bytes_per_state"] < 1_000       # a fine grid stays cheap


@pytest.mark.parametrize("robot", ["hebi-rrr", "makeblock-rrp"])
@pytest.mark.parametrize("command", ["train", "pick-place"])
def test_a_crowded_scene_is_refused_with_its_time(cli, tmp_path, robot, command):
    lines = ['name = "crowd"']
    for i in range(13_333):                 # small spheres far from the arm
        lines.append(f'[[obstacle]]\nshape = "sphere"\nradius = 0.01\nposition = [{1 + i * 1e-4:.4f}, 1, 1]')
    scene = tmp_path / "crowd.toml"
    scene.write_text("\n".join(lines) + "\n")
    argv = {"train": ["train", robot, "--goal", "0.1", "0", "0.1", "-o", tmp_path / "p.npz"],
            "pick-place": ["pick-place", robot, "--pick", "0.1", "0", "0.1", "--place", "0.1", "0.1", "0.1"]}[command]
    _, err = cli(*argv, "--scene", scene)
    assert "among 13,333 obstacles takes about" in err and "h on one core" in err and "the limit is" in err
    assert not (tmp_path / "p.npz").exists()
