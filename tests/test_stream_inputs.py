"""Recorded data as input (issue 23, item 4): ``--backend replay --log FILE`` replays armtwin's
logs and ROS 2 bags as if the arm were attached (a recorded collision reported at its stamp);
``identify ROBOT FILE --tcp-topic`` calibrates from a recording; bad recordings are one error."""

from __future__ import annotations

import csv
import io
import re
from pathlib import Path

import numpy as np
import pytest

from armtwin.cli import main
from armtwin.identify import identify, read_measurements
from armtwin.identify.recording import observations_measurements, read_joint_track, recording_measurements
from armtwin.twin import load_scene
from armtwin.urdf import load_robot

ROBOTS = ["hebi-rrr", "makeblock-rrp"]


def _run(capsys, *argv, status: int = 0):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code == status, (out, err)
    return out, err


def _csv(path):
    return list(csv.DictReader(io.StringIO(Path(path).read_text())))


def _write_bag(path, ps, t, q, *, names=None, tcp=None, tcp_type="geometry_msgs/msg/PoseStamped", log_t=None):
    """A ROS 2 bag written by rosbags (as another ROS stack would): /joint_states stamped ``t``
    (received at ``log_t``, default ``t``) with joints ``q``, and ``tcp`` = (stamps, positions) on
    /tracker/pose."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    T = store.types

    def header(s, frame=""):
        ns = int(round(s * 1e9))
        return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10 ** 9, nanosec=ns % 10 ** 9),
                                        frame_id=frame)

    names = list(names or ps.family.joint_names) + ["gripper"]         # an extra joint is ignored
    with Writer(path, version=8) as w:
        js = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=store)
        for s, lt, qq in zip(t, t if log_t is None else log_t, q):
            msg = T["sensor_msgs/msg/JointState"](header=header(s), name=names, position=np.append(qq, 0.01),
                                                  velocity=np.zeros(0), effort=np.zeros(0))
            w.write(js, int(lt * 1e9), store.serialize_cdr(msg, "sensor_msgs/msg/JointState"))
        if tcp is not None:
            conn = w.add_connection("/tracker/pose", tcp_type, typestore=store)
            for s, p in zip(*tcp):
                point = T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2])
                if tcp_type.endswith("PointStamped"):
                    msg = T[tcp_type](header=header(s, "base_link"), point=point)
                else:
                    msg = T[tcp_type](header=header(s, "base_link"), pose=T["geometry_msgs/msg/Pose"](
                        position=point, orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
                w.write(conn, int(s * 1e9), store.serialize_cdr(msg, tcp_type))
    return path


# --- replay --------------------------------------------------------------------------------------
@pytest.mark.parametrize("robot", ROBOTS)
def test_replay_of_every_log_format_reproduces_the_run(robot, tmp_path, capsys):
    rec = [tmp_path / f"rec.{ext}" for ext in ("csv", "jsonl", "mcap")]
    _run(capsys, "mirror", robot, "--backend", "sim", "--fast", "--duration", "0.5", "--quiet",
         *sum((["-o", p] for p in rec), []))
    names = load_robot(robot).family.joint_names
    want = _csv(rec[0])
    for src in rec:
        out = tmp_path / f"replayed-{src.suffix[1:]}.csv"
        text, _ = _run(capsys, "mirror", robot, "--backend", "replay", "--log", src, "--fast", "--quiet", "-o", out)
        got = _csv(out)
        assert f"mirrored {len(want)} samples" in text and "no collision" in text
        assert np.allclose([float(r["t"]) for r in got], [float(r["t"]) for r in want], rtol=0, atol=1e-6), src
        # (the recorded stamps; an MCAP file keeps them to the nanosecond)
        assert [[r[n] for n in names] for r in got] == [[r[n] for n in names] for r in want], src
        assert [r["x"] for r in got] == [r["x"] for r in want]                 # the twin agrees with itself


def _colliding_path(ps, twin):
    """A joint path from a free state through a colliding stretch and back, with the index of the
    first colliding state (the twin decides)."""
    rng = np.random.default_rng(3)
    Q = rng.uniform(ps.lower, ps.upper, size=(400, len(ps.lower)))
    hits, _ = twin.check_batch(Q)
    bad = Q[np.argmax(hits)]
    free = ps.home
    assert hits.any() and not twin.in_collision(free)
    path = np.vstack([np.linspace(free, bad, 30), np.linspace(bad, free, 30)])
    verdict = np.array([twin.in_collision(q) for q in path])
    return path, int(np.argmax(verdict)), verdict


@pytest.mark.parametrize("robot", ROBOTS)
def test_a_recorded_collision_in_a_ros2_bag_is_reported_at_its_stamp(robot, tmp_path, capsys, make_twin):
    ps = load_robot(robot)
    twin = make_twin(ps, load_scene("default", family=ps.family.name))
    path, first, verdict = _colliding_path(ps, twin)
    t = 1.75e9 + 0.02 * np.arange(len(path))
    bag = _write_bag(tmp_path / "bag", ps, t, path)
    out = tmp_path / "replayed.csv"
    text, _ = _run(capsys, "mirror", robot, "--backend", "replay", "--log", bag, "--fast", "--quiet", "-o", out)
    rows = _csv(out)
    assert [r["collision"] == "1" for r in rows] == verdict.tolist()
    stamps = re.findall(r"collision at \S+ \(t=([0-9.]+), seq (\d+)\)", text)
    assert stamps and float(stamps[0][0]) == pytest.approx(t[first], abs=1e-6) and int(stamps[0][1]) == first + 1
    assert f"{int(verdict.sum())} samples in collision" in text


@pytest.mark.parametrize("robot", ROBOTS)
def test_replay_in_real_time_reads_gaps_as_stale_feedback(robot, tmp_path, capsys):
    ps = load_robot(robot)
    t = 1.75e9 + np.concatenate([0.01 * np.arange(20), 0.6 + 0.01 * np.arange(20)])   # a 0.4 s dropout
    bag = _write_bag(tmp_path / "bag", ps, t, np.tile(ps.home, (len(t), 1)))
    out = tmp_path / "live.csv"
    _run(capsys, "mirror", robot, "--backend", "replay", "--log", bag, "--quiet", "-o", out, "--scene", "none")
    rows = _csv(out)
    stale = [("stale" in r["flags"]) for r in rows]
    ages = np.array([float(r["age"]) for r in rows])
    assert any(stale) and not stale[0] and ages.max() > 0.25                # the gap, as it happened
    assert float(rows[-1]["t"]) == pytest.approx(t[-1], abs=1e-6)           # the run ends with the recording


# --- bad recordings ------------------------------------------------------------------------------
def test_bad_recordings_are_one_clear_error_each(tmp_path, capsys):
    ps = load_robot("hebi-rrr")
    good = tmp_path / "good.mcap"
    _run(capsys, "mirror", "hebi-rrr", "--backend", "sim", "--fast", "--duration", "0.3", "--quiet", "-o", good)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size * 2 // 3])
    t = 1.75e9 + 0.01 * np.arange(10)
    q = np.tile(ps.home, (10, 1))
    other = _write_bag(tmp_path / "other", ps, t, q, names=["a", "b", "c"])
    back = _write_bag(tmp_path / "back", ps, t[[0, 1, 2, 5, 4, 6, 7, 8, 9, 3]], q, log_t=t)
    cases = {
        cut: "is not a complete MCAP file",
        other: "do not match the robot's",
        back: "the stamps go backwards at message 5",
        tmp_path / "missing.mcap": "no such recording",
    }
    for rec, message in cases.items():
        _, err = _run(capsys, "mirror", "hebi-rrr", "--backend", "replay", "--log", rec, "--fast", "--quiet",
                      status=2)
        assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    _, err = _run(capsys, "identify", "hebi-rrr", good, "--tcp-topic", "/tracker/pose", status=2)
    assert "has no topic /tracker/pose; its topics are /armtwin/scene" in err and len(err.strip().splitlines()) == 1
    _, err = _run(capsys, "mirror", "hebi-rrr", "--backend", "replay", "--quiet", status=2)
    assert "--backend replay needs one recording: --log FILE" in err
    _, err = _run(capsys, "execute", str(tmp_path / "p.npz"), "--backend", "replay", "--log", good, status=2)
    assert "policy file" in err or "cannot be commanded" in err


# --- identification from recordings ----------------------------------------------------------------
@pytest.mark.parametrize("robot", ROBOTS)
def test_identify_from_measures_mcap_equals_identify_from_its_csv(robot, tmp_path, capsys):
    (tmp_path / "poses.csv").write_text("")
    small = ["--plan-bins", "10", "--no-cache"]          # a coarse table: the arm's paths, cheaply
    _run(capsys, "suggest-poses", robot, "-n", "6", "--bins", "5", "-o", tmp_path / "poses.csv", "--force", *small)
    _run(capsys, "measure", robot, "--backend", "sim", "--fast", "--seed", "2", "--poses", tmp_path / "poses.csv",
         "-o", tmp_path / "m.csv", "-o", tmp_path / "m.mcap", *small)
    a, _ = _run(capsys, "identify", robot, tmp_path / "m.csv", "--json")
    b, err = _run(capsys, "identify", robot, tmp_path / "m.mcap", "--tcp-topic", "/armtwin/tcp_measured", "--json")
    assert "matched 6 of 6 TCP measurements" in err and "0 unmatched" in err
    import json

    ja, jb = json.loads(a), json.loads(b)
    assert ja["parameters"] == pytest.approx(jb["parameters"], rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("robot", ROBOTS)
def test_identify_from_a_ros2_bag_matches_by_time_and_counts_the_unmatched(robot, tmp_path, capsys):
    ps = load_robot(robot)
    true = ps.with_lengths({ps.family.param_names[-1]: ps.lengths[ps.family.param_names[-1]] + 0.01})
    rng = np.random.default_rng(5)
    poses = rng.uniform(ps.lower + 0.1 * (ps.upper - ps.lower), ps.upper - 0.1 * (ps.upper - ps.lower), size=(12, 3))
    # the arm rests 0.5 s at each pose, joint states at 100 Hz; the tracker reports once per rest, 3-7 ms
    # off the joint clock; three tracker readings come while the joint feed was down (unmatched)
    t, q, tt, tcp = [], [], [], []
    for i, p in enumerate(poses):
        ts = 1.76e9 + 0.5 * i + 0.01 * np.arange(50)
        if i in (3, 7, 9):
            ts = ts[:10]
        t.extend(ts)
        q.extend([p] * len(ts))
        tt.append(1.76e9 + 0.5 * i + 0.3 + rng.uniform(0.003, 0.007))
        tcp.append(true.tcp(p) + rng.normal(0, 1e-4, 3))
    bag = _write_bag(tmp_path / "bag", ps, np.array(t), np.array(q), tcp=(tt, tcp))
    match = recording_measurements(bag, ps, tcp_topic="/tracker/pose", tolerance_s=0.01)
    assert match.unmatched == 3 and len(match.measurements) == 9 and 0.003 <= match.max_dt_s <= 0.007
    keep = [i for i in range(12) if i not in (3, 7, 9)]
    assert np.array_equal(match.measurements.q, poses[keep])
    out, err = _run(capsys, "identify", robot, bag, "--tcp-topic", "/tracker/pose", "--time-tolerance", "0.01",
                    "--json")
    assert "matched 9 of 12 TCP measurements on /tracker/pose" in err and "within 10 ms" in err and "3 unmatched" in err
    import json

    got = json.loads(out)["parameters"]
    ref = identify(ps.family, poses[keep], np.array(tcp)[keep], method="lstsq", nominal=ps.lengths,
                   limits=(ps.lower, ps.upper)).parameters
    assert got == pytest.approx(ref, rel=1e-9)
    name = ps.family.param_names[-1]
    assert got[name] == pytest.approx(true.lengths[name], abs=1e-3)


def test_measure_hands_observations_to_identification_in_memory(tmp_path):
    from armtwin.bridge import SafeArm, SimBackend, measure, sim_tcp_source
    from armtwin.twin import Twin

    ps = load_robot("hebi-rrr")
    poses = np.array([[0.3, 0.2, 0.4], [-0.5, 0.4, 0.9], [1.0, -0.2, 0.6], [0.0, 0.6, -0.5], [-1.2, 0.1, 1.1]])
    b = SimBackend(ps, None, realtime=False, seed=4)
    b.connect()
    obs = []
    with Twin(ps, None) as twin:
        measure(SafeArm(b, twin), poses, tmp_path / "m.csv", tcp_source=sim_tcp_source(b), on_observation=obs.append)
    b.close()
    from_memory = observations_measurements(obs, limits=ps)
    from_file = read_measurements(tmp_path / "m.csv", ps.family, limits=ps)
    assert obs[0].joint_names == ps.family.joint_names and [o.index for o in obs] == list(range(5))
    assert np.array_equal(from_memory.q, from_file.q) and np.array_equal(from_memory.tcp, from_file.tcp)
    assert [o.t for o in obs] == [float(r["t"]) for r in _csv(tmp_path / "m.csv")]


def test_an_armtwin_log_of_older_code_still_reads(tmp_path):
    (tmp_path / "old.csv").write_text("q1,q2,q3,x,y,z,t,seq,valid,age,collision,flags\n"
                                      "0.1,0.2,0.3,0,0,0,12.5,1,1,0.0,0,\n0.2,0.2,0.3,0,0,0,12.51,2,0,0.3,0,stale\n")
    track = read_joint_track(tmp_path / "old.csv", ("joint1", "joint2", "joint3"))
    assert track.q.tolist() == [[0.1, 0.2, 0.3], [0.2, 0.2, 0.3]] and track.valid.tolist() == [True, False]
    assert track.flags == ((), ("stale",))
