"""``--correct`` through the command line: mirror with the simulated tracker and with a UDP
tracker sending bad lines (one clear error or a counted rejection, never a crash), pick-place and
execute whose plans follow the corrected twin, ``demo --online`` (convergence, glitches, drift)."""
from __future__ import annotations

import json
import socket
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from armtwin.cli import main
from armtwin.urdf import load_params, load_robot

ROBOTS = ["hebi-rrr", "makeblock-rrp"]
#: the true arm of the simulated runs: a length 1 cm off the twin's (ROBOT)
TRUE_SET = {"hebi-rrr": "l3=0.27", "makeblock-rrp": "l3=0.08"}
TASK = {"hebi-rrr": ("0.3 -0.1 0.1", "0.15 0.3 0.15"), "makeblock-rrp": ("0.17 0.05 -0.09", "0.08 0.12 -0.07")}


def _run(capsys, *argv, status: int = 0):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code == status, (out, err)
    return out, err


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


BAD_LINES = {
    "garbage": [b"hello tracker", b'{"t": 1, "x": "a"}', b"\xff\xfe{}"],
    "nonfinite": [b'{"t": %(now)s, "x": NaN, "y": 0, "z": 0.2}', b'{"t": %(now)s, "x": 1e999, "y": 0, "z": 0.2}'],
    "stale": [b'{"t": %(old)s, "x": 0.3, "y": 0, "z": 0.2}'],
    "future": [b'{"t": %(ahead)s, "x": 0.3, "y": 0, "z": 0.2}'],
    "frame": [b'{"t": %(now)s, "x": 0.3, "y": 0, "z": 0.2, "frame": "kuka_iiwa"}'],
    "sigma": [b'{"t": %(now)s, "x": 0.3, "y": 0, "z": 0.2, "sigma": -1}'],
    "implausible": [b'{"t": %(now)s, "x": 300, "y": 0, "z": 0.2}'],
    "oversize": [b'{"t": %(now)s, "x": 0.3, "y": 0, "z": 0.2, "pad": "' + b"x" * 2000 + b'"}'],
}


def _send_lines(port: int, stop: threading.Event) -> None:
    """A tracker script on 127.0.0.1: every kind of bad line, and well-formed ones between them."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        while not stop.is_set():
            for lines in BAD_LINES.values():
                for line in lines:
                    now = time.time()
                    fields = {b"now": repr(now).encode(), b"old": repr(now - 30).encode(), b"ahead": repr(now + 30).encode()}
                    s.sendto(line % fields if b"%(" in line else line, ("127.0.0.1", port))
                    time.sleep(0.01)
                    good = f'{{"t": {time.time()!r}, "x": 0.3, "y": 0.0, "z": 0.2, "sigma": 0.001}}'.encode()
                    s.sendto(good + b"\r\n", ("127.0.0.1", port))
                    time.sleep(0.01)


@pytest.mark.parametrize("robot", ROBOTS)
def test_a_udp_tracker_s_bad_lines_are_counted_never_a_crash(robot, capsys, tmp_path):
    """A real-time mirror with --correct reading JSON lines on 127.0.0.1: garbage, NaN, stale and
    future stamps, another robot's frame, bad sigmas, implausible and oversize lines are each
    counted by reason; the loop runs to its end (exit 0) and says what the last rejection was."""
    port = _free_udp_port()
    stop = threading.Event()
    sender = threading.Thread(target=_send_lines, args=(port, stop), daemon=True)
    sender.start()
    try:
        out, err = _run(capsys, "mirror", robot, "--backend", "sim", "--duration", "3", "--quiet", "--json",
                        "--correct", "--tcp-source", f"udp://127.0.0.1:{port}", "--correct-dir", tmp_path)
    finally:
        stop.set()
        sender.join()
    rep = json.loads(out)
    assert rep["samples"] >= 250 and "Traceback" not in err
    src = rep["correction"]["tcp_source"]
    assert set(src["rejected"]) == set(BAD_LINES), src["rejected"]
    assert src["accepted"] >= 40 and src["lines"] == src["accepted"] + sum(src["rejected"].values())
    assert src["last_rejection"].startswith("TCP line ") and "expected one JSON object per line" in src["last_rejection"]
    assert f"tcp source: listening on udp://127.0.0.1:{port}" in err
    # the well-formed lines say the TCP stands still while the arm sweeps: the gate rejects them or
    # the estimate says how poorly they fit; the twin of the user's set is never replaced by them
    assert not list(tmp_path.iterdir()) or rep["correction"]["swaps"]


def test_bad_sources_and_options_are_one_clear_error(capsys, tmp_path):
    cases = [
        (["mirror", "hebi-rrr", "--backend", "sim", "--duration", "1", "--correct", "--tcp-source", "udp://999.1.1.1:5"],
         "cannot listen for TCP lines on udp://999.1.1.1:5"),
        (["mirror", "hebi-rrr", "--backend", "sim", "--correct", "--tcp-source", "udp://127.0.0.1:99999"],
         "expected udp://HOST:PORT"),
        (["mirror", "hebi-rrr", "--backend", "sim", "--duration", "1", "--correct", "--tcp-source",
          str(tmp_path / "no-such-tty")], "cannot open the TCP source serial port"),
        (["mirror", "hebi-rrr", "--backend", "sim", "--fast", "--correct", "--tcp-source", "udp://127.0.0.1:0"],
         "virtual clock"),
        (["mirror", "hebi-rrr", "--backend", "hebi", "--imitation", "--correct"], "needs a TCP source"),
        (["mirror", "hebi-rrr", "--backend", "hebi", "--imitation", "--correct", "--tcp-source", "sim"],
         "the simulated arm's tracker"),
        (["mirror", "hebi-rrr", "--backend", "sim", "--forget", "0.99"], "expected them with --correct"),
        (["mirror", "hebi-rrr", "--backend", "hebi", "--imitation", "--drift", "l3=+0.001/60"], "--backend sim"),
        (["mirror", "hebi-rrr", "--backend", "sim", "--fast", "--drift", "l9=0.1"], "expected NAME=METRES/SECONDS"),
        (["mirror", "hebi-rrr", "--backend", "sim", "--fast", "--correct", "--correct-dir", tmp_path / "nope"],
         "an existing folder"),
        (["mirror", "hebi-rrr", "--backend", "sim", "--correct", "--forget", "0.1"], "argument --forget"),
        (["pick-place", "hebi-rrr", "--pick", "0.3", "-0.1", "0.1", "--place", "0.15", "0.3", "0.15", "--correct"],
         "expected --backend"),
        (["demo", "--rounds", "2"], "expected them with --online"),
        (["demo", "--online", "--view"], "--view shows the batch demo"),
    ]
    for argv, message in cases:
        _, err = _run(capsys, *argv, status=2)
        assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err, (argv, err)


@pytest.mark.parametrize("robot", ROBOTS)
def test_mirror_correct_swaps_the_twin_and_records_the_estimate(robot, capsys, tmp_path):
    """The simulated arm's sweep, the tracker with 5 % glitches: on the Makeblock arm (every
    joint swings) the twin is corrected and swapped, the numbered files pass check_urdf, the
    estimate is within 3 standard errors of the true lengths and on /armtwin/estimate in the MCAP
    file; the HEBI arm's sweep leaves its elbow still, so two lengths cannot be told apart: the
    twin is kept and the most informative next pose is suggested."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    mcap = tmp_path / "run.mcap"
    out, err = _run(capsys, "mirror", robot, "--backend", "sim", "--fast", "--duration", "12", "--quiet", "--json",
                    "--true-set", TRUE_SET[robot], "--seed", "2", "--correct", "--glitch-rate", "0.05",
                    "--correct-dir", tmp_path, "-o", mcap)
    rep = json.loads(out)["correction"]
    true_ps = load_params(robot, overrides=[TRUE_SET[robot]])
    with open(mcap, "rb") as f:
        msgs = [(ch.topic, m) for _, ch, _, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()
                if ch.topic in ("/armtwin/estimate", "/diagnostics")]
    estimates = [m for topic, m in msgs if topic == "/armtwin/estimate"]
    assert len(estimates) >= 100 and list(estimates[-1].name) == list(true_ps.family.param_names)
    statuses = [m.status[0] for topic, m in msgs if topic == "/diagnostics" and m.status[0].name == "armtwin/estimator"]
    assert len(statuses) == len(estimates)
    if robot == "makeblock-rrp":
        assert rep["swaps"] and rep["identifiable"]
        est, std = rep["parameters"], rep["std"]
        assert all(abs(est[k] - true_ps.lengths[k]) < 3 * std[k] for k in est), (est, std)
        assert 3 <= rep["outliers"] <= rep["tcp_source"]["matched"] * 0.1      # 5 % glitches, gated
        last = rep["swaps"][-1]
        assert np.allclose(estimates[-1].effort, [last["parameters"][k] for k in true_ps.family.param_names])
        for s in rep["swaps"]:
            check = subprocess.run(["check_urdf", s["urdf"]], capture_output=True, text=True)
            assert check.returncode == 0, check.stdout + check.stderr
            assert load_robot(s["params"]).name == f"{robot}-corrected-{s['params'].split('-')[-1][:-5]}"
        assert "twin 1 in use at" in err
    else:
        assert not rep["swaps"] and not list(tmp_path.glob("*.toml"))
        assert rep["suggestion"] is not None and rep["suggestion"]["rank"] == 3
        assert "the most informative next pose is q=" in err


def test_mirror_correct_on_a_urdf_arm(capsys, tmp_path):
    """``mirror ARM4 --tip tool --true-urdf REAL.urdf --correct``: the 4-joint test arm whose true
    origins are off by up to 4 mm, the tracker with 5 % glitches: the chain's identifiable origin
    translations end within 3 standard errors of the true ones (the held ones folded in), the twin
    is swapped for numbered robot TOMLs and URDFs in --correct-dir that pass check_urdf, and the
    last one is within 2 mm of the true arm over the whole workspace (a tenth of the twin's error;
    the sweep covers part of it)."""
    from _arms import arm4_urdf

    from armtwin.identify import analyse_identifiability, rewrite_chain_urdf

    src = arm4_urdf(tmp_path / "arm", finger=True)
    model = load_robot(src, tip="tool").model()
    rng = np.random.default_rng(7)
    real = {k: model.parameter(k) + float(rng.uniform(-4.0, 4.0)) * 1e-3 for k in model.parameter_names(offsets=False)}
    real_urdf = src.parent / "real.urdf"
    rewrite_chain_urdf(src, real, real_urdf)
    out_dir = tmp_path / "corrected"
    out_dir.mkdir()
    out, err = _run(capsys, "mirror", src, "--tip", "tool", "--backend", "sim", "--fast", "--duration", "12", "--quiet",
                    "--json", "--true-urdf", real_urdf, "--seed", "2", "--correct", "--glitch-rate", "0.05",
                    "--correct-dir", out_dir)
    rep = json.loads(out)["correction"]
    report = analyse_identifiability(model, model.parameter_names(offsets=False))
    truth = {k: real[k] for k in report.identifiable}
    for h in report.held:
        for k, c in report.relations[h].items():
            truth[k] += c * (real[h] - model.parameter(h))
    est, std = rep["parameters"], rep["std"]
    assert rep["identifiable"] and set(est) == set(truth) and rep["held"] == list(report.held)
    assert all(abs(est[k] - truth[k]) < 3 * std[k] for k in est), (est, std, truth)
    assert 3 <= rep["outliers"] <= rep["tcp_source"]["matched"] * 0.1
    assert rep["swaps"] and "twin 1 in use at" in err
    for k, s in enumerate(rep["swaps"], start=1):
        assert s["params"] == str(out_dir / f"arm4-corrected-{k}.toml")
        check = subprocess.run(["check_urdf", s["urdf"]], capture_output=True, text=True)
        assert check.returncode == 0, check.stdout + check.stderr
    last = load_robot(rep["swaps"][-1]["params"])
    true_model = load_robot(real_urdf, tip="tool").model()
    Q = np.random.default_rng(9).uniform(model.lower, model.upper, size=(2000, model.nq))
    worst = lambda m: float(np.linalg.norm(m.tcp(Q) - true_model.tcp(Q), axis=1).max())    # noqa: E731
    before, after = worst(model), worst(last.model())
    assert before > 3e-3 and after < min(0.1 * before, 2e-3), (before, after)      # the sweep's 12 s, extrapolated
    assert sorted(p.name for p in (tmp_path / "arm").rglob("*.urdf")) == ["arm4.urdf", "real.urdf"]


URDF_ARM = "hebi-rrr-as-urdf"


@pytest.mark.parametrize("robot", [*ROBOTS, URDF_ARM])
def test_pick_place_correct_hits_the_points_the_wrong_twin_misses(robot, capsys, tmp_path):
    """The true arm's l3 is 1 cm longer than the twin's: the task runs while the twin corrects
    itself; the plans follow it (the first leg is planned again, every straight line ends on the
    twin in use when it ends) and the grasp and release land within 2 mm of the points (the
    uncorrected twin misses them by about a centimetre). The noise is seeded; the spread over
    seeds is ``benchmarks/bench_pick_place_correct.py``'s. A URDF arm (the HEBI arm's URDF read
    as any chain, its true URDF 1 cm longer) identifies its joint origins instead."""
    if robot == URDF_ARM:
        _run(capsys, "urdf", "hebi-rrr", "-o", tmp_path / "arm.urdf")
        _run(capsys, "urdf", "hebi-rrr", "--set", TRUE_SET["hebi-rrr"], "-o", tmp_path / "real.urdf")
        arm, truth, pick, place = tmp_path / "arm.urdf", ["--true-urdf", tmp_path / "real.urdf"], *TASK["hebi-rrr"]
    else:
        arm, truth, (pick, place) = robot, ["--true-set", TRUE_SET[robot]], TASK[robot]
    folder = tmp_path / "corrected"
    folder.mkdir()
    out, err = _run(capsys, "pick-place", arm, "--pick", *pick.split(), "--place", *place.split(), "--bins", "16",
                    "--backend", "sim", "--fast", *truth, "--seed", "5", "--correct", "--correct-dir", folder,
                    "--json")
    rep = json.loads(out)
    swaps = rep["correction"]["swaps"]
    assert rep["ok"] and swaps, err
    assert rep["pick_error_m"] < 0.002 and rep["place_error_m"] < 0.002, (rep["pick_error_m"], rep["place_error_m"])
    assert sum(g["replans"] for g in rep["goals"]) >= 1
    for g in rep["goals"]:
        if g["kind"] == "line":                        # re-aimed on every twin swapped in while it ran
            in_use = max((s["version"] for s in swaps if s["t"] <= g["t_end"]), default=0)
            assert g["twin_version"] == in_use, (g["name"], g["twin_version"], in_use, [s["t"] for s in swaps])
    assert rep["goals"][-1]["name"] == "home" and rep["goals"][-1]["twin_version"] >= 1
    assert [g["action"] for g in rep["gripper"]] == ["close", "open"]
    assert all(Path(sw["urdf"]).parent == folder and Path(sw["urdf"]).is_file() for sw in swaps)


def test_execute_correct_follows_a_joint_path_and_a_policy(capsys, tmp_path):
    """A joint path (a task file's) and a policy run with --correct: the path is re-joined on the
    corrected twin; the policy's goal is planned again on the corrected twin's table, the arm rests
    there while the twin corrects itself, is aimed again at the goal on the twin swapped in
    meanwhile and ends within 2 mm of it (the wrong twin's plan misses it by more than 1 cm; with
    seed 5 the goal is reached before the second twin, 2.5 mm off without the rest)."""
    policy = tmp_path / "pol.npz"
    _run(capsys, "train", "hebi-rrr", "--goal", "0.3", "0", "0.2", "-o", policy)
    out, _ = _run(capsys, "execute", policy, "--backend", "sim", "--fast", "--true-set", "l3=0.275", "--seed", "5",
                  "--json")
    uncorrected = json.loads(out)["goal_distance_m"]
    out, _ = _run(capsys, "execute", policy, "--backend", "sim", "--fast", "--true-set", "l3=0.275", "--seed", "5",
                  "--correct", "--correct-dir", tmp_path, "--json")
    rep = json.loads(out)
    assert uncorrected > 0.01 and rep["goal_distance_m"] < 0.002, (uncorrected, rep["goal_distance_m"])
    swaps, goal = rep["correction"]["swaps"], rep["goals"][0]
    assert swaps and goal["replans"] >= 1 and goal["aimed_again"] >= 1
    assert goal["twin_version"] == swaps[-1]["version"]
    out, _ = _run(capsys, "execute", policy, "--backend", "sim", "--fast", "--true-set", "l3=0.275", "--seed", "5",
                  "--correct", "--dwell", "0", "--correct-dir", tmp_path, "--json")
    no_rest = json.loads(out)
    assert no_rest["goals"][0]["aimed_again"] == 0 and no_rest["goal_distance_m"] > rep["goal_distance_m"]
    _run(capsys, "execute", policy, "--backend", "sim", "--fast", "--dwell", "0.5", status=2)   # without --correct
    path = tmp_path / "path.npz"
    q = np.linspace([0.0, 0.3, 0.5], [0.8, 0.6, 1.2], 25)
    np.savez(path, path_q=q, robot=np.array("hebi-rrr"))
    out, _ = _run(capsys, "execute", path, "--backend", "sim", "--fast", "--true-set", "l3=0.27", "--correct",
                  "--plan-bins", "12", "--correct-dir", tmp_path, "--json")
    rep = json.loads(out)
    assert rep["ok"] and np.allclose(rep["final_q"], q[-1], atol=0.01)
    assert rep["goals"][0]["kind"] == "path"


@pytest.mark.parametrize("robot", ROBOTS)
def test_demo_online_corrects_the_twin_during_operation(robot, capsys, tmp_path):
    """``demo --online``: no campaign; the estimate ends within 3 standard errors of the true
    lengths, every glitch is rejected, every command the safety layer sent was checked by one
    loaded twin, the targets are hit far better than the wrong twin's plans would, and the
    folder holds the numbered corrected sets, the picture and report.json."""
    out, err = _run(capsys, "demo", "--online", "--robot", robot, "--bins", "12", "--rounds", "2", "--targets", "2",
                    "-o", tmp_path / "out", "--json")
    r = json.loads(out)
    assert r["online"] and r["swaps"] and "Traceback" not in err
    for k in r["true"]:
        assert abs(r["estimate"][k] - r["true"][k]) < 3 * r["std"][k], (k, r["estimate"][k], r["true"][k], r["std"][k])
        assert abs(r["batch"]["parameters"][k] - r["true"][k]) < 3 * r["batch"]["std"][k] + 1e-4
    g = r["glitches"]
    assert g["injected"] >= 1 and g["rejected_glitches"] == g["injected"] and r["outliers"] == g["injected"]
    assert r["safety"]["commands"] == r["safety"]["verdicts"] > 500 and not r["safety"]["faults"]
    wrong = [e for e in r["tcp_error_wrong_twin_m"] if e is not None]
    assert min(wrong) > 0.01 and max(e for e in r["tcp_error_last_round_m"] if e is not None) < 0.0025
    assert r["history"][0]["twin_tcp_error_m"] > 0.01 > 0.002 > r["history"][-1]["twin_tcp_error_m"]
    folder = tmp_path / "out"
    assert (folder / "online.png").stat().st_size > 10_000 and json.loads((folder / "report.json").read_text())
    assert (folder / f"{robot}-corrected-1.toml").exists() and (folder / f"{robot}-corrected-1.urdf").exists()


@pytest.mark.slow
@pytest.mark.parametrize("robot", ROBOTS)
def test_demo_online_follows_a_drift_with_forgetting(robot, capsys, tmp_path):
    """``demo --online --drift``: l3 grows by 1 mm per 10 s on the true arm; with --forget 0.98 the
    twin is swapped again and again as it follows, ends within 1.5 mm of the drifted length, and
    the report states the lag (tests/test_self_correct.py checks the lag against its theory)."""
    out, _ = _run(capsys, "demo", "--online", "--robot", robot, "--bins", "12", "--rounds", "5", "--targets", "2",
                  "--drift", "l3=+0.001/10", "--forget", "0.98", "-o", tmp_path / "out", "--json")
    r = json.loads(out)
    assert 0.0 < r["drift_lag_s"]["l3"] < 4 * 2.45
    assert len(r["swaps"]) >= 3
    assert abs(r["twin_final"]["l3"] - r["true_end"]["l3"]) < 0.0015
    assert r["true_end"]["l3"] - r["true"]["l3"] > 0.002
