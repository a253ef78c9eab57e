"""The firmware's C++ protocol parser compiled with g++ must agree with the Python side."""
import shutil
import subprocess
from pathlib import Path

import pytest

from armtwin.bridge.protocol import ProtocolError, checksum, encode, parse

FW = Path(__file__).resolve().parents[1] / "bridge" / "firmware"


@pytest.fixture(scope="module")
def checker(tmp_path_factory):
    gxx = shutil.which("g++")
    assert gxx, "g++ is needed to compile the firmware's parser (apt-get install g++)"
    exe = tmp_path_factory.mktemp("fw") / "protocol_check"
    subprocess.run([gxx, "-std=c++11", "-Wall", "-Wextra", "-Werror", "-O1", "-o", str(exe),
                    str(FW / "test" / "host_check" / "protocol_check.cpp"), str(FW / "src" / "protocol.cpp")],
                   check=True, capture_output=True, text=True)
    return exe


def _run(exe, lines):
    out = subprocess.run([str(exe)], input="".join(lines), capture_output=True, text=True, check=True).stdout
    return out.splitlines()


def _python_view(line: str) -> str:
    try:
        m = parse(line.encode("latin-1"))
    except ProtocolError as exc:
        return f"ERR {exc.code}"
    return " ".join(["OK", str(m.seq), m.verb, str(len(m.args)), *m.args])


def test_cpp_and_python_agree_on_parsing(checker):
    good = [encode(1, "READ").decode(), encode(42, "MOVE", 10.0, -20.5, 30.0, 10.0).decode(),
            encode(0, "READY", "armtwin-mb", "1").decode().replace("\n", "\r\n"),
            encode(65535, "ANG", "1.00", "2.00", "3.00", "4").decode()]
    bodies = ["07 READ", "1  READ", "1 read", "1 READ ", "70000 READ", "1 MOVE 1 2 3 4 5 6 7", "12 X 1234567890123456"]
    bad = [f"{b}*{checksum(b):02X}\n" for b in bodies]
    bad += ["1 READ*00\n", "1 READ*5a\n", "garbage\n", "1 READ\n", "x" * 120 + "\n"]
    lines = good + bad
    assert _run(checker, lines) == [_python_view(s) for s in lines]
    assert sum(v.startswith("OK") for v in _run(checker, lines)) == len(good)


def test_cpp_formats_lines_python_parses(checker):
    out = _run(checker, ["FMT 5 MOVE 1.00 2.00 3.00\n", "FMT 0 READY armtwin-mb 1\n", "FMT 7 OK\n"])
    assert out == [encode(5, "MOVE", "1.00", "2.00", "3.00").decode().strip(),
                   encode(0, "READY", "armtwin-mb", "1").decode().strip(), encode(7, "OK").decode().strip()]


def test_gripper_firmware_reads_its_grip_argument(checker):
    lines = [encode(5, "GRIP", a).decode() for a in ("OPEN", "CLOSE", "STATE", "HALF")]
    out = _run(checker, lines)
    assert [o.rsplit(" ", 1)[1] for o in out] == ["[open]", "[close]", "[state]", "[bad]"]


@pytest.mark.parametrize("flags", [[], ["-DARMTWIN_GRIPPER"]], ids=["arm", "gripper"])
def test_firmware_main_compiles_against_the_documented_apis(flags):
    """src/main.cpp (both builds) against stub headers declaring Arduino's, MeSmartServo's and
    Servo's documented APIs: catches typos and signature mistakes without a toolchain."""
    gxx = shutil.which("g++")
    assert gxx, "g++ is needed to compile the firmware's sources (apt-get install g++)"
    stubs = FW / "test" / "host_check" / "stubs"
    res = subprocess.run([gxx, "-std=c++11", "-fsyntax-only", "-Wall", "-Wextra", "-Werror", *flags,
                          "-I", str(stubs), str(FW / "src" / "main.cpp")], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
