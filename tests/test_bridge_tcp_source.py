"""TCP sources (bridge/tcp_source.py) and time-stamp matching (bridge/matching.py): JSON lines on
loopback UDP and on a pseudo-terminal, every kind of bad line counted, never a crash."""
from __future__ import annotations

import json
import os
import socket
import tty

import numpy as np
import pytest

from armtwin.bridge import (LineTcpSource, TcpLineError, TcpMatcher, TcpSample, open_tcp_source,
                            parse_tcp_line)
from armtwin.errors import ArmtwinError
from armtwin.identify import OnlineEstimator, regressor_for
from armtwin.urdf import load_robot

ROBOTS = ["hebi-rrr", "makeblock-rrp"]


class Clock:
    """A clock the test moves by hand."""

    def __init__(self, t: float = 100.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


def _line(t, xyz, **extra) -> bytes:
    return (json.dumps({"t": t, "x": xyz[0], "y": xyz[1], "z": xyz[2], **extra}) + "\n").encode()


@pytest.mark.parametrize("line, reason", [
    (b"hello tracker", "garbage"),
    (b"[1, 2, 3]", "garbage"),
    (b'{"t": 1, "x": 0.1, "y": 0.2}', "garbage"),                           # z missing
    (b'{"t": 1, "x": "0.1", "y": 0.2, "z": 0.3}', "garbage"),               # a string
    (b'{"t": true, "x": 0.1, "y": 0.2, "z": 0.3}', "garbage"),              # a bool is no number
    (b"\xff\xfe{}", "garbage"),                                             # not UTF-8
    (b"[" * 5000 + b"]" * 5000, "oversize"),
    (b'{"t": 1, "x": NaN, "y": 0.2, "z": 0.3}', "nonfinite"),
    (b'{"t": 1, "x": 0.1, "y": Infinity, "z": 0.3}', "nonfinite"),
    (b'{"t": 1e999, "x": 0.1, "y": 0.2, "z": 0.3}', "nonfinite"),
    (b'{"t": 1, "x": 100.0, "y": 0.2, "z": 0.3}', "implausible"),            # cm typed as m
    (b'{"t": 1, "x": 0.1, "y": 0.2, "z": 0.3, "sigma": 0}', "sigma"),
    (b'{"t": 1, "x": 0.1, "y": 0.2, "z": 0.3, "sigma": [0.001, 0.001]}', "sigma"),
    (b'{"t": 1, "x": 0.1, "y": 0.2, "z": 0.3, "sigma": 5}', "sigma"),
    (b'{"t": 1, "x": 0.1, "y": 0.2, "z": 0.3, "frame": "other-arm"}', "frame"),
    (b'{"t": 1, "x": 0.1, "y": 0.2, "z": 0.3, "frame": 7}', "garbage"),
])
def test_bad_lines_name_their_reason(line, reason):
    with pytest.raises(TcpLineError) as exc:
        parse_tcp_line(line, frames=("hebi-rrr",))
    assert exc.value.reason == reason and "\n" not in str(exc.value)


def test_good_lines_parse():
    s = parse_tcp_line(b'{"t": 2.5, "x": 0.1, "y": -0.2, "z": 0.3, "sigma": [0.001, 0.002, 0.003], '
                       b'"frame": "hebi-rrr", "quality": 0.9}\r\n', frames=("hebi-rrr",))
    assert s.t == 2.5 and np.allclose(s.xyz, [0.1, -0.2, 0.3]) and s.sigma is not None
    assert np.allclose(s.sigma, [0.001, 0.002, 0.003]) and s.frame == "hebi-rrr"
    s = parse_tcp_line('\ufeff{"t": 1, "x": 0, "y": 0, "z": 0, "sigma": 0.002}')
    assert s.sigma is not None and np.allclose(s.sigma, 0.002) and s.frame is None


def _drain(src, want, tries=50):
    out = []
    for _ in range(tries):
        out += src.poll(timeout_s=0.05)
        if src.stats.lines >= want:
            break
    return out


@pytest.mark.parametrize("robot", ROBOTS)
def test_udp_lines_every_bad_kind_counted_never_a_crash(robot):
    clock = Clock(100.0)
    with LineTcpSource("udp://127.0.0.1:0", frames=(robot,), clock=clock, max_age_s=1.0, default_sigma=0.001) as src:
        addr = src.address
        assert addr is not None and addr[1] > 0
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            good = [(99.9, [0.3, 0.0, 0.2]), (100.0, [0.31, 0.01, 0.2]), (100.05, [0.32, 0.02, 0.2])]
            datagrams = [
                _line(*good[0], frame=robot),
                b"garbage\n",
                _line(99.95, [float("nan"), 0.0, 0.0]),
                _line(*good[1]) + _line(100.0, [0.3, 0.0, 0.2]),           # two lines; the 2nd repeats a stamp
                _line(90.0, [0.3, 0.0, 0.2]),                              # 10 s old
                _line(105.0, [0.3, 0.0, 0.2]),                             # 5 s ahead
                _line(100.01, [0.3, 0.0, 0.2], frame="someone-else"),
                b'{"t": 100.02, "x": 0.3, "y": 0.0, "z": 0.2, "pad": "' + b"x" * 2000 + b'"}\n',
                b"\n\n",                                                   # blank: not counted
                _line(*good[2], sigma=0.002),
            ]
            for d in datagrams:
                tx.sendto(d, addr)
            got = _drain(src, 10)
        finally:
            tx.close()
    assert [s.t for s in got] == [g[0] for g in good]
    assert np.allclose([s.xyz for s in got], [g[1] for g in good])
    assert [None if s.sigma is None else s.sigma.tolist() for s in got] == [[0.001] * 3, [0.001] * 3, [0.002] * 3]
    st = src.stats
    assert st.lines == 10 and st.accepted == 3
    assert st.rejected == {"garbage": 1, "nonfinite": 1, "stale": 2, "future": 1, "frame": 1, "oversize": 1}
    assert st.last_rejection is not None and "\n" not in st.last_rejection
    assert "TCP line 9" in st.last_rejection and "expected one JSON object per line" in st.last_rejection


def test_serial_lines_on_a_pseudo_terminal():
    """The real pyserial on a pty: lines split over writes, CRLF endings, an oversize line without
    a newline skipped to its end, garbage between; the far end closing is one clear error."""
    leader, follower = os.openpty()
    tty.setraw(follower)
    clock = Clock(10.0)
    src = LineTcpSource(f"serial:{os.ttyname(follower)}?baud=115200", clock=clock, max_line_bytes=200)
    try:
        os.write(leader, b'{"t": 9.9, "x": 0.1, ')
        assert src.poll(timeout_s=0.05) == []                               # half a line: nothing yet
        os.write(leader, b'"y": 0.2, "z": 0.3}\r\n' + b"#garbage\r\n")
        os.write(leader, b"y" * 150)
        os.write(leader, b"y" * 150)                                        # 300 bytes, no newline yet
        os.write(leader, b"y" * 50 + b"\n" + _line(9.95, [0.2, 0.2, 0.2]))
        got = _drain(src, 4)
        assert [s.t for s in got] == [9.9, 9.95] and np.allclose(got[0].xyz, [0.1, 0.2, 0.3])
        assert got[0].sigma is None                                         # no default_sigma given
        assert src.stats.rejected == {"garbage": 1, "oversize": 1} and src.stats.lines == 4
        os.close(leader)
        leader = -1
        with pytest.raises(ArmtwinError, match="went away"):
            for _ in range(20):
                src.poll(timeout_s=0.05)
    finally:
        src.close()
        for fd in (leader, follower):
            if fd >= 0:
                os.close(fd)


@pytest.mark.parametrize("spec, match", [
    ("udp://127.0.0.1:99999", "expected udp://HOST:PORT"),
    ("udp://127.0.0.1", "expected udp://HOST:PORT"),
    ("udp://no-such-host.invalid:5000", "cannot listen"),
    ("tcp://127.0.0.1:5000", "unknown scheme"),
    ("/dev/ttyNOPE-armtwin", "cannot open the TCP source serial port"),
    ("serial:/dev/ttyS0?baud=fast", "baud"),
    ("serial:", "names no serial port"),
    ("udp://127.0.0.1:0?", "expected udp://HOST:PORT"),
])
def test_sources_that_cannot_open_are_one_clear_error(spec, match):
    with pytest.raises(ArmtwinError, match=match) as exc:
        open_tcp_source(spec)
    assert "\n" not in str(exc.value)


def test_the_sim_source_needs_the_sim_backend():
    with pytest.raises(ArmtwinError, match="needs the sim backend"):
        open_tcp_source("sim", backend=None)


def test_matcher_interpolates_nearest_and_counts_the_unmatched():
    m = TcpMatcher(tolerance_s=0.02, buffer_s=1.0, max_pending=2)
    v = np.array([1.0, -0.5, 0.02])                          # joints move linearly at v
    out = []
    for k in range(11):
        out += m.add_joints(0.01 * k, v * 0.01 * k)
    xyz = np.zeros(3)
    out += m.add_tcp(TcpSample(0.0437, xyz))                 # between two joint samples
    out += m.add_tcp(TcpSample(0.01 * 5, xyz))               # exactly on one
    assert [o.how for o in out] == ["interpolated", "nearest"]
    assert np.allclose(out[0].q, v * 0.0437, atol=1e-15) and out[1].dt == 0.0
    assert m.add_tcp(TcpSample(0.115, xyz)) == []            # after the newest joints: held
    late = m.add_joints(0.2, v * 0.2)                        # a 90 ms gap: no interpolation across it
    assert [o.how for o in late] == ["nearest"] and np.allclose(late[0].q, v * 0.1)
    assert m.add_tcp(TcpSample(0.15, xyz)) == [] and m.stats.unmatched == {"gap": 1}
    for k in range(21, 200):
        m.add_joints(0.01 * k, v * 0.01 * k)
    assert m.add_tcp(TcpSample(0.3, xyz)) == [] and m.stats.unmatched["old"] == 1   # dropped from the buffer
    for t in (5.0, 5.1, 5.2):                                # joints never get there: at most 2 wait
        m.add_tcp(TcpSample(t, xyz))
    assert m.stats.unmatched["overflow"] == 1
    assert m.add_joints(2.0, v) == [] and m.add_joints(1.5, v) == [] and m.stats.joints_ignored == 1
    assert m.add_joints(1.01, [np.nan, 0, 0]) == [] and m.add_joints(1.02, v, valid=False) == []
    assert m.stats.joints_ignored == 3
    assert m.flush() == [] and m.stats.unmatched["gap"] == 3
    assert m.stats.matched == 3


@pytest.mark.parametrize("robot", ROBOTS)
def test_a_tracker_script_on_udp_feeds_the_estimator(robot):
    """A tracker sends JSON lines (20 Hz, stamped on the arm's clock) of the true TCP; joints
    arrive at 100 Hz; the matcher interpolates and the estimate converges within 3 standard
    errors of the truth, the glitched lines rejected by the gate."""
    ps = load_robot(robot)
    reg = regressor_for(ps.family)
    dev = ps.family.demo.deviation if ps.family.demo is not None else {}
    truth = ps.p + np.array([dev.get(k, 0.0) for k in ps.family.param_names])
    rng = np.random.default_rng(8)
    clock = Clock(0.0)
    waypoints = rng.uniform(ps.lower, ps.upper, size=(26, 3))

    def q_at(t):                                             # piecewise linear, 1 s per waypoint
        i = min(int(t), len(waypoints) - 2)
        w = t - i
        return (1 - w) * waypoints[i] + w * waypoints[i + 1]

    est = OnlineEstimator(reg)
    matcher = TcpMatcher(tolerance_s=0.015)
    glitches = 0
    with LineTcpSource("udp://127.0.0.1:0", frames=(robot,), clock=clock) as src:
        addr = src.address
        assert addr is not None
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for k in range(2400):                                # 24 s at 100 Hz
                clock.t = 0.01 * k
                matched = matcher.add_joints(clock.t, q_at(clock.t))
                if k % 5 == 2:                                   # the tracker at 20 Hz, 3 ms after a joint sample
                    ts = clock.t + 0.003
                    xyz = reg.tcp(q_at(ts), truth) + rng.normal(0, 0.0005, 3)
                    if k % 97 == 2:
                        xyz = xyz + [0.0, 0.0, 0.05]
                        glitches += 1
                    tx.sendto(_line(ts, xyz.tolist(), sigma=0.0005, frame=robot), addr)
                    for s in src.poll(timeout_s=0.2):
                        matched += matcher.add_tcp(s)
                for m in matched:
                    assert m.sigma is not None
                    est.add(m.q, m.tcp, m.sigma, m.t)
        finally:
            tx.close()
    assert src.stats.accepted == 480 and src.stats.n_rejected == 0
    assert matcher.stats.interpolated == 480 and matcher.stats.n_unmatched == 0
    assert est.rls.n_rejected == glitches
    u = est.snapshot()
    assert u.p is not None and u.std is not None
    assert np.all(np.abs(u.p - truth) < 3 * u.std), (u.p - truth) / u.std
