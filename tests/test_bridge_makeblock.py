"""The Makeblock host driver (real pyserial) against the firmware emulator on a pty pair."""
import time

import numpy as np
import pytest

from armtwin.bridge import BridgeFault, FirmwareEmulator, JointMapping, MakeblockBackend, SerialGripper
from armtwin.bridge.protocol import encode

MAP = JointMapping([1.0, -1.0, -1.0], [0.0, 0.0, 0.5])


@pytest.fixture
def emu():
    e = FirmwareEmulator(watchdog_ms=0).start()
    yield e
    e.stop()


def _connect(port, **kw):
    b = MakeblockBackend(None, port, mapping=MAP, timeout_s=0.05, reconnect_attempts=2,
                         reconnect_delay_s=0.05, ready_timeout_s=0.5, **kw)
    b.connect()
    return b


def _wait_valid(b, pred, timeout=3.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        s = b.read()
        if s.valid and pred(s):
            return s
        time.sleep(0.02)
    raise AssertionError("condition not reached")


def test_move_and_read_through_the_mapping(emu):
    with _connect(emu.port) as b:
        s = b.read()
        assert s.valid and np.allclose(s.q, [0.0, 0.0, 0.5])        # servo zero -> model offset
        target = np.array([0.3, -0.2, 0.1])
        b.write(target)
        s = _wait_valid(b, lambda s: np.allclose(s.q, target, atol=0.01))
        real_deg = np.degrees(MAP.to_real(target))
        assert np.allclose(emu.targets, np.round(real_deg), atol=1e-9)  # whole degrees on the servo
        assert b.clock() - s.t < 0.05
    assert emu.braked                                                   # leaving the context brakes


def test_no_device_at_start(tmp_path):
    with pytest.raises(BridgeFault) as exc:
        MakeblockBackend(None, str(tmp_path / "ttyNOPE")).connect()
    assert exc.value.kind == "no-device" and "ttyNOPE" in str(exc.value)


def test_silent_device_is_not_taken_for_the_firmware():
    e = FirmwareEmulator().start()
    e.silent = True
    try:
        with pytest.raises(BridgeFault) as exc:
            _connect(e.port)
        assert exc.value.kind == "no-device" and "no armtwin firmware" in str(exc.value)
    finally:
        e.stop()


def test_garbled_and_wrong_checksum_lines(emu):
    b = _connect(emu.port)
    try:
        emu.garble_replies = 1                 # the READ reply's checksum is wrong
        s = b.read()
        assert not s.valid and b.link.bad_lines == 1
        emu.noise_lines = 3                    # line noise before a good reply
        s = b.read()
        assert s.valid and b.link.bad_lines == 4
        # a garbled command from the host is answered with an error line, not a stale value
        ser = b.link.ser
        assert ser is not None                 # connected
        ser.write(b"1 READ*00\n")
        ser.write(encode(9, "READ").replace(b"READ", b"REED"))
        time.sleep(0.1)
        assert emu.bad_lines == 2
        assert b.read().valid and b.link.device_errors == 2
    finally:
        b.close()


def test_servo_timeout_is_an_error_not_a_stale_value(emu):
    b = _connect(emu.port)
    try:
        emu.servo_timeout = 2
        s = b.read()
        assert not s.valid and s.flags == ("device-error:TIMEOUT",)
        with pytest.raises(BridgeFault) as exc:
            b.write([0.1, 0.1, 0.1])
        assert exc.value.kind == "device" and "TIMEOUT" in str(exc.value)
    finally:
        b.close()


def test_unplug_mid_run_bounded_reconnect(emu):
    b = _connect(emu.port)
    assert b.read().valid
    emu.unplug()
    t0 = time.monotonic()
    with pytest.raises(BridgeFault) as exc:
        for _ in range(5):
            b.read()
    elapsed = time.monotonic() - t0
    assert exc.value.kind == "disconnected" and "2 attempts" in str(exc.value)
    assert elapsed < 2.0                                    # bounded: 2 attempts x 0.05 s + opens


def test_reconnect_to_a_board_that_came_back_under_another_name(emu):
    holder = {}

    def finder():
        holder["new"] = FirmwareEmulator(watchdog_ms=0).start()
        return holder["new"].port

    b = _connect(emu.port, port_finder=finder)
    try:
        emu.unplug()
        with pytest.raises(BridgeFault) as exc:
            b.read()
        assert exc.value.kind == "rehome"                   # reopened: the board reset
        assert b.link.port == holder["new"].port
        b.rehome()
        assert b.read().valid
    finally:
        b.close()
        if "new" in holder:
            holder["new"].stop()


def test_unexpected_ready_requires_rehome(emu):
    b = _connect(emu.port)
    try:
        assert b.read().valid
        emu.reboot()
        time.sleep(0.05)
        with pytest.raises(BridgeFault) as exc:
            b.read()
        assert exc.value.kind == "rehome" and "READY" in str(exc.value)
        with pytest.raises(BridgeFault):
            b.write([0, 0, 0.5])                            # still refused until re-homed
        b.rehome(zero=True)
        assert b.read().valid
        assert [m.verb for m in emu.received].count("ZERO") == 1
    finally:
        b.close()


def test_watchdog_brakes_without_commands():
    e = FirmwareEmulator(watchdog_ms=100).start()
    try:
        b = _connect(e.port, watchdog_ms=100)
        b.write([0.5, 0.0, 0.5])
        time.sleep(0.4)                                     # no command for > 100 ms
        assert e.braked and e.watchdog_trips == 1
        b.read()
        assert "WATCHDOG" in b.link.events
        b.close()
    finally:
        e.stop()


def test_serial_gripper():
    e = FirmwareEmulator(gripper=True, watchdog_ms=0).start()
    try:
        with SerialGripper(e.port, timeout_s=0.05) as g:
            assert g.close_grip() == "CLOSED" and e.grip_state == "CLOSED"
            assert g.state() == "CLOSED"
            assert g.open_grip() == "OPEN"
            e.reboot()
            time.sleep(0.05)
            with pytest.raises(BridgeFault) as exc:
                g.state()
            assert exc.value.kind == "rehome"
    finally:
        e.stop()


def test_opening_the_port_resets_the_board_like_dtr(emu):
    """A MegaPi restarts when the host opens its port and then says READY; so does the emulator,
    so the host need not wait out its READY timeout (the READY sent at start was flushed by
    pyserial's open)."""
    import serial

    from armtwin.bridge.protocol import parse

    emu.braked = True                                # state a reset clears
    for _ in range(2):                               # every open is a reset
        boots = emu.boots
        with serial.Serial(emu.port, 115200, timeout=2.0) as ser:
            msg = parse(ser.readline().decode().strip())
            assert (msg.seq, msg.verb, msg.args[0]) == (0, "READY", "armtwin-mb")
        assert emu.boots == boots + 1
        assert not emu.braked
