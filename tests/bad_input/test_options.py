"""Class 3 (numeric options): every numeric option goes through one set of argparse types, and a
bad value is one line naming the option (``--latency nan`` once crashed, ``--seed -1`` too)."""

from __future__ import annotations

import pytest

SIM = ["--backend", "sim", "--fast", "--scene", "none", "--duration", "0.05"]
MIRROR = ["mirror", "hebi-rrr", *SIM]
MEASURE = ["measure", "hebi-rrr", "--backend", "sim", "-o", "m.csv"]
EXECUTE = ["execute", "p.npz", "--backend", "sim"]
TRAIN = ["train", "hebi-rrr", "--goal", "0.3", "0.0", "0.2", "-o", "p.npz"]
PICK = ["pick-place", "hebi-rrr", "--pick", "0.3", "0", "0.1", "--place", "0", "0.3", "0.1"]

CASES = [
    # (argv, option named in the message, value)
    (MIRROR + ["--latency", "nan"], "--latency"),
    (MIRROR + ["--latency", "inf"], "--latency"),
    (MIRROR + ["--latency", "-0.1"], "--latency"),
    (MIRROR + ["--feedback-noise", "nan"], "--feedback-noise"),
    (MIRROR + ["--feedback-noise", "-1"], "--feedback-noise"),
    (MIRROR + ["--tcp-noise", "nan"], "--tcp-noise"),
    (MIRROR + ["--tcp-noise", "-1e-3"], "--tcp-noise"),
    (MIRROR + ["--seed", "-1"], "--seed"),
    (MIRROR + ["--seed", "1.5"], "--seed"),
    (MIRROR + ["--seed", "1e3"], "--seed"),
    (MIRROR + ["--rate", "0"], "--rate"),
    (MIRROR + ["--rate", "nan"], "--rate"),
    (MIRROR + ["--duration", "-1"], "--duration"),
    (MEASURE + ["--settle-tol", "0"], "--settle-tol"),
    (MEASURE + ["--settle-tol", "inf"], "--settle-tol"),
    (MEASURE + ["--latency", "nan"], "--latency"),
    (EXECUTE + ["--start", "0", "nan", "0"], "--start"),
    (EXECUTE + ["--settle-tol", "-1"], "--settle-tol"),
    (EXECUTE + ["--seed", "-5"], "--seed"),
    (TRAIN + ["--gamma", "1"], "--gamma"),
    (TRAIN + ["--gamma", "0"], "--gamma"),
    (TRAIN + ["--gamma", "nan"], "--gamma"),
    (TRAIN + ["--tolerance", "-0.01"], "--tolerance"),
    (TRAIN + ["--tolerance", "inf"], "--tolerance"),
    (TRAIN + ["--bins", "0"], "--bins"),
    (TRAIN + ["--bins", "many"], "--bins"),
    (["train", "hebi-rrr", "--goal", "0.3", "nan", "0.2", "-o", "p.npz"], "--goal"),
    (["train", "hebi-rrr", "--goal", "0.3", "inf", "0.2", "-o", "p.npz"], "--goal"),
    (PICK + ["--held-radius", "0"], "--held-radius"),
    (PICK + ["--held-radius", "nan"], "--held-radius"),
    (["pick-place", "hebi-rrr", "--pick", "nan", "0", "0.1", "--place", "0", "0.3", "0.1"], "--pick"),
    (["run", "p.npz", "--max-steps", "0"], "--max-steps"),
    (["run", "p.npz", "--start", "inf", "0", "0"], "--start"),
    (["fk", "hebi-rrr", "0", "nan", "0"], "Q"),
    (["check", "hebi-rrr", "--samples", "0"], "--samples"),
    (["check", "hebi-rrr", "--samples", "100000000"], "--samples"),
    (["render", "hebi-rrr", "-o", "x.png", "--q", "0", "0", "inf"], "--q"),
    (["identify", "hebi-rrr", "m.csv", "--zero-x", "nan"], "--zero-x"),
    (["suggest-poses", "hebi-rrr", "-n", "0"], "-n"),
    (["suggest-poses", "hebi-rrr", "-n", "3", "--bins", "-4"], "--bins"),
    (["explain", "p.npz", "--seed", "-1"], "--seed"),
    (["explain", "p.npz", "--samples", "0"], "--samples"),
    (["explain", "p.npz", "--zero-x", "inf"], "--zero-x"),
    (["view", "hebi-rrr", "--port", "70000"], "--port"),
    (["view", "hebi-rrr", "--port", "-1"], "--port"),
    (["view", "hebi-rrr", "--port", "http"], "--port"),
    (["view", "hebi-rrr", "--dt", "0"], "--dt"),
    (["view", "hebi-rrr", "--duration", "nan"], "--duration"),
    (["view", "hebi-rrr", "--start", "0", "0", "nan"], "--start"),
    (["demo", "--noise", "-0.001"], "--noise"),
    (["demo", "--noise", "nan"], "--noise"),
    (["demo", "--feedback-noise", "inf"], "--feedback-noise"),
    (["demo", "--seed", "-1"], "--seed"),
    (["demo", "--port", "65536"], "--port"),
    (["demo", "--view-hold", "-1"], "--view-hold"),
    (["demo", "--tolerance", "0"], "--tolerance"),
    (["demo", "--poses", "0"], "--poses"),
    (["demo", "--target", "0", "nan", "0"], "--target"),
    (["emulate", "makeblock", "--after", "-1"], "--after"),
    (["emulate", "makeblock", "--watchdog-ms", "1.5"], "--watchdog-ms"),
    (["emulate", "makeblock", "--watchdog-ms", "70000"], "--watchdog-ms"),
]


@pytest.mark.parametrize("argv,option", CASES, ids=[" ".join(c[0][:1] + c[0][-2:]) for c in CASES])
def test_a_bad_number_names_its_option(cli, tmp_path, monkeypatch, argv, option):
    monkeypatch.chdir(tmp_path)
    _, err = cli(*argv)
    assert f"argument {option}" in err or option in err.split(":")[2], err
    assert "expected" in err
    assert not any(tmp_path.iterdir())           # nothing was written


@pytest.mark.parametrize("argv,needle", [
    (TRAIN + ["--bins", "1000", "--planner", "shortest"], "1,000,000,000 grid states"),  # the table asked for
    (["suggest-poses", "hebi-rrr", "-n", "3", "--bins", "2000"], "8,000,000,000 grid states"),
    (["demo", "--bins", "1000", "--no-cache"], "1,000,000,000 grid states"),
    (TRAIN + ["--bins", "100", "--set", "uncertainty.std.l3=0.002", "--samples", "8", "--workers", "4096"],
     "4097 tables at once"),          # every local worker holds a fill of its own
    (["render", "hebi-rrr", "-o", "x.png", "--size", "100000x10"], "--size must be 1..4096"),
    (["render", "hebi-rrr", "-o", "x.png", "--size", "0x0"], "--size must be 1..4096"),
])
def test_costs_are_estimated_before_the_work(cli, tmp_path, monkeypatch, argv, needle):
    """A table that cannot fit is refused at once with its size and the limit (``--bins 1000`` once
    ran 25 s into a MemoryError)."""
    monkeypatch.chdir(tmp_path)
    _, err = cli(*argv)
    assert needle in err
    if "grid states" in needle:
        assert "the limit is" in err and "GiB" in err
    assert not any(tmp_path.iterdir())


def test_the_types_accept_what_they_should():
    from armtwin.cli.common import nonnegative_float, open_unit_float, port_int, positive_int, seed_int

    assert nonnegative_float("0") == 0.0 and nonnegative_float(" 2.5 ") == 2.5
    assert open_unit_float("0.95") == 0.95 and positive_int("3") == 3
    assert seed_int("0") == 0 and port_int("0") == 0 and port_int("65535") == 65535
