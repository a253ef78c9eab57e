"""Live (issue 23, item 3): ``mirror --foxglove`` serves the stream on a Foxglove WebSocket
server on loopback. A plain ``websockets`` client speaks the Foxglove WebSocket protocol to it:
the channels are advertised, it subscribes, and the joint states it receives equal the log."""

from __future__ import annotations

import asyncio
import csv
import io
import json
import os
import re
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from armtwin.bridge.rosmsg import ESTIMATE_TOPICS, TOPICS
from armtwin.urdf import load_params

#: foxglove-sdk >= 0.17 names the protocol foxglove.sdk.v1; older servers foxglove.websocket.v1
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


def _env():
    root = str(Path(__file__).resolve().parents[1])
    return dict(os.environ, PYTHONUNBUFFERED="1",
                PYTHONPATH=os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH", "")) if p))


def _decoder(channel):
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    schema = Schema(id=1, name=channel["schemaName"], encoding=channel["schemaEncoding"],
                    data=channel["schema"].encode())
    decode = DecoderFactory().decoder_for(channel["encoding"], schema)
    assert decode is not None
    return decode


async def _listen(url: str, topics, seconds: float):
    import websockets
    from websockets.typing import Subprotocol

    async with websockets.connect(url, subprotocols=[Subprotocol(p) for p in SUBPROTOCOLS], max_size=None) as ws:
        assert ws.subprotocol in SUBPROTOCOLS
        channels, got, info = {}, [], None
        subs: dict[int, dict] = {}
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            try:
                m = await asyncio.wait_for(ws.recv(), 1.0)
            except asyncio.TimeoutError:
                continue
            if isinstance(m, str):
                d = json.loads(m)
                if d["op"] == "serverInfo":
                    info = d
                elif d["op"] == "advertise":
                    new = [c for c in d["channels"] if c["topic"] in topics]
                    for c in d["channels"]:
                        channels[c["topic"]] = c
                    req = [{"id": len(subs) + i + 1, "channelId": c["id"]} for i, c in enumerate(new)]
                    for r, c in zip(req, new):
                        subs[r["id"]] = c
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": req}))
            elif m[0] == 1:                            # message data: op, subscription id, log time, payload
                sid, ns = struct.unpack_from("<IQ", m, 1)
                got.append((subs[sid]["topic"], ns, _decoder(subs[sid])(m[13:])))
        return info, channels, got


@pytest.mark.parametrize("robot", ["hebi-rrr", "makeblock-rrp"])
def test_mirror_serves_foxglove_joint_states_equal_to_the_log(robot, tmp_path):
    log = tmp_path / "run.csv"
    proc = subprocess.Popen([sys.executable, "-m", "armtwin", "mirror", robot, "--backend", "sim", "--quiet",
                             "--duration", "4", "--foxglove", "0", "-o", str(log)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env())
    try:
        assert proc.stderr is not None
        line = proc.stderr.readline()
        url = re.search(r"ws://127\.0\.0\.1:\d+", line)
        assert url, line
        info, channels, got = asyncio.run(_listen(url.group(0), ("/joint_states", "/robot_description"), 2.0))
        out, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    assert info is not None and info["op"] == "serverInfo"
    assert set(channels) == set(TOPICS) - set(ESTIMATE_TOPICS)       # every channel of the MCAP file
    assert all(c["encoding"] == "cdr" and c["schemaEncoding"] == "ros2msg" and c["schemaName"] == TOPICS[t]
               for t, c in channels.items())
    ps = load_params(robot)
    names = list(ps.family.joint_names)
    rows = {round(float(r["t"]) * 1e9): r for r in csv.DictReader(io.StringIO(log.read_text()))}
    joints = [(ns, m) for topic, ns, m in got if topic == "/joint_states"]
    assert len(joints) > 50
    for ns, m in joints:
        key = m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec
        row = rows.get(key) or rows.get(key + 1) or rows.get(key - 1)
        assert row is not None and abs(ns - key) <= 1
        assert list(m.name) == names
        assert np.array_equal(np.asarray(m.position), [float(row[n]) for n in names])
    urdf = [m.data for topic, _, m in got if topic == "/robot_description"]
    assert urdf and urdf[0] == ps.urdf()            # latched: resent to a client that came later


def test_view_serves_the_twin_at_the_sliders_state(tmp_path):
    ps = load_params("makeblock-rrp")
    start = ps.home + 0.2 * (ps.upper - ps.home)
    proc = subprocess.Popen([sys.executable, "-m", "armtwin", "view", "makeblock-rrp", "--duration", "4",
                             "--foxglove", "0", "--start", *map(str, start)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env())
    try:
        assert proc.stderr is not None
        url = None
        for _ in range(5):
            url = re.search(r"ws://127\.0\.0\.1:\d+", proc.stderr.readline())
            if url:
                break
        assert url
        _, channels, got = asyncio.run(_listen(url.group(0), ("/joint_states", "/armtwin/scene"), 2.0))
        proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 0 and set(channels) == set(TOPICS) - set(ESTIMATE_TOPICS)
    joints = [m for topic, _, m in got if topic == "/joint_states"]
    assert joints and all(np.allclose(m.position, start) for m in joints)
    scene = [m for topic, _, m in got if topic == "/armtwin/scene"]
    assert scene and scene[0].entities
