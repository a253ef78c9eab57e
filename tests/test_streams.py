"""The sample stream (issue 23, items 1 and 2): one Sample type on a bus that never blocks its
producer, sinks chosen by extension, and MCAP files that mcap-ros2-support and rosbags read back
equal, sample for sample, to the CSV of the same run."""

from __future__ import annotations

import csv
import io
import json
import signal
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from armtwin.bridge import SimBackend, mirror
from armtwin.bridge.log import sample_columns
from armtwin.bridge.rosmsg import FOXGLOVE_MSGS, quat_mul, quat_rotate
from armtwin.bridge.sinks import open_sinks, sink_format
from armtwin.bridge.stream import CallbackSubscriber, Observation, RunInfo, Sample, SampleBus
from armtwin.errors import ArmtwinError
from armtwin.twin import load_scene
from armtwin.urdf import load_params

ROBOTS = ["hebi-rrr", "makeblock-rrp"]


def _sample(i: int, names=("a", "b", "c")) -> Sample:
    n = len(names)
    return Sample(t=1.7e9 + 0.01 * i, seq=i, joint_names=tuple(names), q=np.full(n, 0.001 * i), tcp=np.zeros(3),
                  collision=False)


def _info(names=("a", "b", "c")) -> RunInfo:
    return RunInfo(robot="r", joint_names=tuple(names), joint_types=("revolute",) * len(names), parents={},
                   root="base_link", urdf="<robot name='r'/>", start_unix=1.7e9)


# --- the bus -------------------------------------------------------------------------------------
def test_a_slow_subscriber_drops_its_own_samples_never_the_loops_or_the_others(tmp_path):
    seen_fast, seen_slow = [], []

    def slow(s):
        time.sleep(0.01)
        seen_slow.append(s.seq)

    log = open_sinks([tmp_path / "s.jsonl"])[0]
    bus = SampleBus([log])
    bus.subscribe(seen_fast.append, inline=True, name="fast")
    lagging = bus.subscribe(slow, name="slow", maxsize=8)
    bus.open(_info())
    t0 = time.perf_counter()
    for i in range(300):
        bus.publish(_sample(i))
    publishing = time.perf_counter() - t0
    bus.close()
    assert [s.seq for s in seen_fast] == list(range(300))         # an inline subscriber sees every sample
    lines = (tmp_path / "s.jsonl").read_text().splitlines()
    assert [json.loads(x)["seq"] for x in lines] == list(range(300))     # and so does the log
    assert lagging.dropped > 200 and lagging.dropped + len(seen_slow) == 300     # the slow one lost its own
    assert bus.drops() == {"fast": 0, "slow": lagging.dropped, str(tmp_path / "s.jsonl"): 0}
    assert publishing < 1.0 < 0.01 * 300              # the slow one needs 3 s for all of them: never waited for


def test_a_failing_subscriber_stops_alone():
    def boom(s):
        raise RuntimeError("subscriber bug")

    got = []
    bus = SampleBus()
    bad = CallbackSubscriber(boom, "bad")
    bus.subscribe(bad)
    bus.subscribe(got.append, inline=True)
    bus.open(_info())
    for i in range(50):
        bus.publish(_sample(i))
    bus.close()
    assert len(got) == 50 and isinstance(bad.error, RuntimeError) and bad.dropped == 50 - bad.delivered


def test_latest_only_subscriber_supersedes_instead_of_dropping():
    got = []

    def show(s):
        time.sleep(0.005)
        got.append(s.seq)

    sub = CallbackSubscriber(show, latest=True)
    bus = SampleBus([sub])
    bus.open(_info())
    for i in range(100):
        bus.publish(_sample(i))
    bus.close()
    assert sub.dropped == 0 and sub.superseded + len(got) == 100 and got[-1] == 99


def test_sinks_are_chosen_by_extension_and_bad_names_are_one_error(tmp_path):
    assert [sink_format(p) for p in ("a.csv", "a.JSONL", "a.ndjson", "a.mcap")] == ["csv", "jsonl", "jsonl", "mcap"]
    with pytest.raises(ArmtwinError, match=r"expected a \.csv, \.jsonl or \.mcap"):
        open_sinks([tmp_path / "run.txt"])
    with pytest.raises(ArmtwinError, match="name the same log file"):
        open_sinks([tmp_path / "a.csv", tmp_path / "." / "a.csv"])
    with pytest.raises(ArmtwinError, match="joint name 'x'"):
        sample_columns(("j1", "x"))


def test_csv_rows_name_every_joint_and_carry_the_command(tmp_path):
    names = ("shoulder", "elbow", "wrist", "slide")
    sinks = open_sinks([tmp_path / "a.csv", tmp_path / "a.jsonl"])
    bus = SampleBus(sinks)
    bus.open(_info(names))
    s = _sample(3, names)
    with_cmd = Sample(**{**s.__dict__, "q_cmd": np.arange(4.0), "contacts": (("link2", "post"),), "collision": True})
    bus.publish(s)
    bus.publish(with_cmd)
    bus.publish(Observation(t=1.7e9, joint_names=names, q=np.zeros(4), tcp=np.ones(3)))   # not a log row
    bus.close()
    rows = list(csv.DictReader(io.StringIO((tmp_path / "a.csv").read_text())))
    assert list(rows[0]) == list(sample_columns(names)) and len(rows) == 2
    assert [rows[1][f"{n}_cmd"] for n in names] == ["0.0", "1.0", "2.0", "3.0"] and rows[0]["slide_cmd"] == ""
    assert rows[1]["contacts"] == "link2-post" and rows[1]["collision"] == "1"
    jl = [json.loads(x) for x in (tmp_path / "a.jsonl").read_text().splitlines()]
    assert jl[1]["slide_cmd"] == 3.0 and jl[0]["slide_cmd"] is None and float(rows[1]["t"]) == jl[1]["t"] == s.t


# --- link frames, the Foxglove scene schema ----------------------------------------------------------
@pytest.mark.parametrize("robot", ROBOTS)
def test_link_poses_equal_the_urdf_kinematics_of_yourdfpy(robot, make_twin, rng):
    import yourdfpy

    ps = load_params(robot)
    twin = make_twin(ps)
    model = yourdfpy.URDF.load(io.StringIO(ps.urdf()), load_meshes=False, build_collision_scene_graph=False)
    for _ in range(5):
        q = rng.uniform(ps.lower, ps.upper)
        poses = twin.link_poses(q)
        model.update_cfg(dict(zip(ps.family.joint_names, q)))
        assert set(poses) == set(model.link_map)
        for link, (xyz, quat) in poses.items():
            T = model.get_transform(link, twin.link_name[-1])
            assert np.allclose(xyz, T[:3, 3], atol=1e-6), link
            x, y, z, w = quat
            R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                          [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                          [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
            assert np.allclose(R, T[:3, :3], atol=1e-6), link
        assert np.allclose(poses["tcp"][0], twin.tcp(q), atol=1e-9)


def _protobuf_fields(data: bytes):
    """Field lists of every message of a protobuf FileDescriptorSet: (name, is an array) in order
    (a wire-format reader of the few fields needed: message_type.name, field.name, label, type;
    ``bytes`` is ROS 2's ``uint8[]``)."""
    def varint(b, i):
        r = s = 0
        while True:
            c = b[i]
            i += 1
            r |= (c & 0x7F) << s
            s += 7
            if c < 0x80:
                return r, i

    def records(b):
        i, out = 0, []
        while i < len(b):
            key, i = varint(b, i)
            num, wt = key >> 3, key & 7
            if wt == 0:
                v, i = varint(b, i)
            elif wt == 2:
                n, i = varint(b, i)
                v, i = b[i:i + n], i + n
            elif wt == 1:
                v, i = b[i:i + 8], i + 8
            else:
                v, i = b[i:i + 4], i + 4
            out.append((num, v))
        return out

    messages = {}
    for num, f in records(data):
        for n, msg in records(f):
            if n != 4:                       # FileDescriptorProto.message_type
                continue
            rec = records(msg)
            name = next(v for k, v in rec if k == 1).decode()
            fields = []
            for k, fl in rec:
                if k == 2:                   # DescriptorProto.field
                    d = dict(records(fl))
                    fields.append((d[1].decode(), d.get(4) == 3 or d.get(5) == 12))   # repeated, or bytes
            messages[name] = fields
    return messages


def test_the_ros2_scene_types_have_foxglove_sdks_fields_in_its_order():
    import foxglove.messages as fm

    proto = _protobuf_fields(fm.SceneUpdate.get_schema().data)
    for ros_name, text in FOXGLOVE_MSGS.items():
        name = ros_name.rsplit("/", 1)[1]
        ours = [(ln.split()[1], ln.split()[0].endswith("[]")) for ln in text.splitlines()
                if ln.strip() and "=" not in ln]
        assert ours == proto[name], name


# --- MCAP files ----------------------------------------------------------------------------------
def read_mcap(path):
    """topic -> [(log time ns, decoded message)], the metadata, the header profile (mcap-ros2-support)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = defaultdict(list)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            out[channel.topic].append((message.log_time, decoded))
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        profile = reader.get_header().profile
    return out, meta, profile


def _compose(a, b):
    return a[0] + quat_rotate(a[1], b[0]), quat_mul(a[1], b[1])


@pytest.mark.parametrize("robot", ROBOTS)
def test_mcap_round_trip_equals_the_csv_sample_for_sample(robot, tmp_path, make_twin):
    from rosbags.highlevel import AnyReader

    ps = load_params(robot)
    scene = load_scene("default", family=ps.family.name)
    twin = make_twin(ps, scene)
    sim = SimBackend(ps, scene, realtime=False, seed=1, motion="sweep")
    sim.connect()
    outs = [tmp_path / "run.csv", tmp_path / "run.mcap", tmp_path / "run.jsonl"]
    stats = mirror(sim, twin, rate_hz=100, duration_s=0.6, bus=SampleBus(open_sinks(outs)))
    sim.close()
    rows = list(csv.DictReader(io.StringIO(outs[0].read_text())))
    names = list(ps.family.joint_names)
    assert len(rows) == stats.samples > 50 and stats.dropped == 0
    topics, meta, profile = read_mcap(outs[1])
    assert profile == "ros2" and meta["armtwin"]["joint_names"] == ",".join(names)
    assert float(meta["armtwin"]["start_unix"]) == pytest.approx(float(rows[0]["t"]), abs=0.05)
    js = topics["/joint_states"]
    assert len(js) == len(rows)
    for (ns, m), r in zip(js, rows):
        assert list(m.name) == names
        assert np.array_equal(np.asarray(m.position), [float(r[n]) for n in names])
        stamp = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
        assert abs(stamp - float(r["t"])) < 1e-6 and abs(ns * 1e-9 - float(r["t"])) < 1e-6
    # /tf: every link of the URDF tree; chained from the root it lands on the logged TCP
    for (_, tf), r in zip(topics["/tf"], rows):
        edges = {t.child_frame_id: t for t in tf.transforms}
        assert {c: t.header.frame_id for c, t in edges.items()} == twin.parent_of
        pose, frame = (np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])), "tcp"
        chain = []
        while frame in edges:
            chain.append(edges[frame])
            frame = edges[frame].header.frame_id
        for t in reversed(chain):
            tr, rot = t.transform.translation, t.transform.rotation
            pose = _compose(pose, (np.array([tr.x, tr.y, tr.z]), np.array([rot.x, rot.y, rot.z, rot.w])))
        assert np.allclose(pose[0], [float(r["x"]), float(r["y"]), float(r["z"])], atol=1e-6)
    tcp = [m.pose.position for _, m in topics["/armtwin/tcp"]]
    assert np.allclose([[p.x, p.y, p.z] for p in tcp], [[float(r[c]) for c in "xyz"] for r in rows])
    assert [m.status[0].level for _, m in topics["/diagnostics"]] == [2 if r["collision"] == "1" else
                                                                        (0 if not r["flags"] else 1) for r in rows]
    assert topics["/robot_description"][0][1].data == twin.urdf_text
    entities = topics["/armtwin/scene"][0][1].entities
    assert {e.id for e in entities} == {ob.name for ob in scene.obstacles} | ({"table"} if scene.ground_z is not None
                                                                              else set())
    # rosbags reads the file as a ROS 2 bag, with the same joint states
    with AnyReader([outs[1]]) as bag:
        conns = [c for c in bag.connections if c.topic == "/joint_states"]
        assert conns[0].msgtype == "sensor_msgs/msg/JointState"
        decoded: list[Any] = [bag.deserialize(raw, c.msgtype) for c, _, raw in bag.messages(connections=conns)]
        pos = [m.position for m in decoded]
        scene_conn = [c for c in bag.connections if c.topic == "/armtwin/scene"]
        scenes: list[Any] = [bag.deserialize(raw, c.msgtype) for c, _, raw in bag.messages(connections=scene_conn)]
        scene_msg = scenes[0]
    assert np.array_equal(np.vstack(pos), [[float(r[n]) for n in names] for r in rows])
    assert len(scene_msg.entities) == len(entities)
    jsonl = [json.loads(x) for x in outs[2].read_text().splitlines()]
    assert [j["t"] for j in jsonl] == [float(r["t"]) for r in rows]


def test_an_existing_mcap_is_not_appended_to(tmp_path, make_twin):
    from armtwin.bridge.mcap_sink import McapSink

    (tmp_path / "a.mcap").write_bytes(b"old")
    with pytest.raises(ArmtwinError, match="cannot be appended"):
        McapSink(tmp_path / "a.mcap").open(RunInfo.from_twin(make_twin(load_params("hebi-rrr"))))
    assert (tmp_path / "a.mcap").read_bytes() == b"old"


# --- Ctrl-C and SIGTERM --------------------------------------------------------------------------
def child_env():
    """``python -m armtwin`` in a subprocess runs this checkout."""
    import os

    root = str(Path(__file__).resolve().parents[1])
    return dict(os.environ, PYTHONUNBUFFERED="1",
                PYTHONPATH=os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH", "")) if p))


def test_sigterm_and_ctrl_c_lose_no_sample_in_any_sink(tmp_path):
    runs = {}
    for robot, sig in zip(ROBOTS, (signal.SIGTERM, signal.SIGINT)):
        d = tmp_path / robot
        d.mkdir()
        argv = [sys.executable, "-m", "armtwin", "mirror", robot, "--backend", "sim", "--quiet", "--duration", "60",
                "-o", "run.csv", "-o", "run.jsonl", "-o", "run.mcap"]
        runs[robot] = (sig, d, subprocess.Popen(argv, cwd=d, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                                 text=True, env=child_env()))
    try:
        deadline = time.monotonic() + 60
        pending = dict(runs)
        while pending and time.monotonic() < deadline:
            for robot, (sig, d, p) in list(pending.items()):
                f = d / "run.csv"
                if f.exists() and f.stat().st_size > 6000:
                    p.send_signal(sig)
                    del pending[robot]
            time.sleep(0.05)
        results = {r: p.communicate(timeout=30) for r, (_, _, p) in runs.items()}
    finally:
        for _, _, p in runs.values():
            p.kill()
    for robot, (sig, d, p) in runs.items():
        assert p.returncode == 128 + sig, results[robot][1]
        rows = list(csv.DictReader(io.StringIO((d / "run.csv").read_text())))
        jl = [json.loads(x) for x in (d / "run.jsonl").read_text().splitlines()]
        topics, _, _ = read_mcap(d / "run.mcap")           # complete: the summary and footer were written
        seqs = [int(r["seq"]) for r in rows]
        assert len(rows) > 20 and seqs == [j["seq"] for j in jl]
        assert [int(m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec) for _, m in topics["/joint_states"]] == \
            [ns for ns, _ in topics["/joint_states"]] and len(topics["/joint_states"]) == len(rows)


def test_a_missing_ros_extra_names_it(monkeypatch, tmp_path, make_twin):
    import builtins

    real = builtins.__import__

    def no_mcap(name, *a, **k):
        if name.split(".")[0] in ("mcap", "rosbags"):
            raise ImportError(name)
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_mcap)
    from armtwin.bridge.mcap_sink import McapSink

    with pytest.raises(ArmtwinError, match=r"pip install 'armtwin\[ros\]'"):
        McapSink(tmp_path / "a.mcap").open(RunInfo.from_twin(make_twin(load_params("hebi-rrr"))))
    assert not Path(tmp_path / "a.mcap").exists()


@pytest.mark.parametrize("robot", ROBOTS)
def test_execute_records_commands_and_the_final_measurement(robot, tmp_path, capsys):
    from armtwin.cli import main

    ps = load_params(robot)
    path = tmp_path / "path.npz"
    np.savez(path, path_q=np.linspace(ps.home, ps.home + 0.1 * (ps.upper - ps.home), 15), robot=robot)
    out = [tmp_path / "exec.csv", tmp_path / "exec.mcap"]
    assert main(["execute", str(path), "--backend", "sim", "--fast", "--scene", "none", "-o", str(out[0]),
                 "-o", str(out[1])]) == 0
    capsys.readouterr()
    rows = list(csv.DictReader(io.StringIO(out[0].read_text())))
    names = list(ps.family.joint_names)
    topics, meta, _ = read_mcap(out[1])
    assert meta["armtwin"]["command"] == "execute" and len(rows) == len(topics["/joint_states"]) - 1 > 10
    cmds = [np.asarray(m.position) for _, m in topics["/joint_commands"]]
    assert np.array_equal(np.vstack(cmds), [[float(r[f"{n}_cmd"]) for n in names] for r in rows])
    (_, measured), = topics["/armtwin/tcp_measured"]            # the sim arm's TCP measurement at the end
    p = measured.pose.pose.position
    assert np.linalg.norm(np.array([p.x, p.y, p.z]) - [float(rows[-1][c]) for c in "xyz"]) < 0.01
    assert abs(measured.header.stamp.sec + measured.header.stamp.nanosec * 1e-9 - float(rows[-1]["t"])) < 1.0


def test_a_busy_foxglove_port_is_one_error():
    from armtwin.bridge.foxglove_live import LiveSink

    first = LiveSink(0)
    first.open(_info())
    try:
        with pytest.raises(ArmtwinError, match="cannot start the Foxglove server on 127.0.0.1"):
            LiveSink(first.port or 0).open(_info())
    finally:
        first.close()
