"""Pure tests of the bridge's line protocol, joint mapping, command checks and M-stop decision."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from armtwin.bridge import BridgeFault, JointMapping, ProtocolError, check_command
from armtwin.bridge.hebi_backend import mstop_triggered, position_limit_violated
from armtwin.bridge.protocol import MAX_LINE, checksum, encode, format_number, next_seq, parse
from armtwin.errors import ArmtwinError

verbs = st.text(alphabet="ABCDEFGHIJKLMNOPQRSTUVWXYZ_", min_size=1, max_size=12)
args = st.lists(st.text(alphabet="0123456789.-+abcXYZ", min_size=1, max_size=15), max_size=4)


@settings(max_examples=200, deadline=None)
@given(seq=st.integers(0, 65535), verb=verbs, a=args)
def test_encode_parse_roundtrip(seq, verb, a):
    line = encode(seq, verb, *a)
    assert line.endswith(b"\n") and len(line) <= MAX_LINE
    msg = parse(line)
    assert (msg.seq, msg.verb, msg.args) == (seq, verb, tuple(a))
    assert parse(line.replace(b"\n", b"\r\n")) == msg        # Arduino println ending


@settings(max_examples=200, deadline=None)
@given(seq=st.integers(1, 65535), verb=verbs, a=args, pos=st.integers(0, 200), flip=st.integers(1, 127))
def test_any_single_byte_corruption_is_rejected(seq, verb, a, pos, flip):
    line = bytearray(encode(seq, verb, *a))
    i = pos % (len(line) - 1)                              # not the terminator
    line[i] ^= flip
    with pytest.raises(ProtocolError) as exc:
        parse(bytes(line))
    assert exc.value.code in ("BADSUM", "PARSE")


def test_checksum_is_xor_of_body():
    assert checksum("1 READ") == 0x31 ^ 0x20 ^ 0x52 ^ 0x45 ^ 0x41 ^ 0x44
    line = encode(1, "READ")
    assert line == b"1 READ*%02X\n" % checksum("1 READ")


@pytest.mark.parametrize("bad,code", [
    (b"hello\n", "PARSE"), (b"1 READ*zz\n", "PARSE"), (b"1 READ*1\n", "PARSE"),
    (b"x" * 200 + b"\n", "LONG"), (b"1 READ\x00*00\n", "PARSE"),
])
def test_malformed_lines(bad, code):
    with pytest.raises(ProtocolError) as exc:
        parse(bad)
    assert exc.value.code == code
    assert isinstance(exc.value, ArmtwinError)


def test_structure_errors_with_valid_checksum():
    for body in ["07 READ", "1  READ", "1 read", "1 READ ", "70000 READ", "1 MOVE 1 2 3 4 5 6 7"]:
        with pytest.raises(ProtocolError) as exc:
            parse(f"{body}*{checksum(body):02X}\n")
        assert exc.value.code == "PARSE", body


def test_format_number_and_seq_wrap():
    assert format_number(-0.001) == "0.00" and format_number(12.345) == "12.35"
    with pytest.raises(ProtocolError):
        format_number(float("nan"))
    assert next_seq(65535) == 1 and next_seq(1) == 2


@settings(max_examples=100, deadline=None)
@given(scale=st.lists(st.sampled_from([-2.0, -1.0, 0.5, 1.0, 3.0]), min_size=3, max_size=3),
       offset=st.lists(st.floats(-1, 1), min_size=3, max_size=3),
       q=st.lists(st.floats(-3, 3), min_size=3, max_size=3))
def test_mapping_roundtrip(scale, offset, q):
    m = JointMapping(scale, offset)
    q = np.asarray(q)
    assert np.allclose(m.to_real(m.to_model(q)), q, atol=1e-12)
    assert np.allclose(m.to_model(q), np.asarray(scale) * q + np.asarray(offset))


def test_mapping_of_the_original_arm():
    m = JointMapping([1, -1, -1], [0, 0, 0.5])   # J2, J3 scale -1, J3 offset 0.5 rad
    assert np.allclose(m.to_model([0.1, 0.2, 0.3]), [0.1, -0.2, 0.2])
    with pytest.raises(ArmtwinError):
        JointMapping([1, 0, 1], [0, 0, 0])


@pytest.mark.parametrize("q", [[0.0, 0.0], [0, 0, 0, 0], [0, float("nan"), 0], [float("inf"), 0, 0], "abc"])
def test_check_command_rejects(q):
    with pytest.raises(BridgeFault) as exc:
        check_command(q, 3)
    assert exc.value.kind == "command"


def test_mstop_decision():
    assert mstop_triggered([1, 1, 1]) is False
    assert mstop_triggered([1, 0, 1]) is True                      # raw 0 = Triggered
    assert mstop_triggered([0, 0, 0], present=[False] * 3) is False  # field not reported
    assert position_limit_violated([2, 4, 2]) and not position_limit_violated([2, 1, 3])
