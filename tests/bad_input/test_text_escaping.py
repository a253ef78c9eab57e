"""Class 1a: text from user files goes escaped into every generated file (URDF, TOML, CSV, JSON).

A hostile parameter-set name once ended the URDF header comment and PyBullet loaded a robot
without collision shapes; a newline in a name made the TOML unreadable.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from armtwin.urdf import load_robot
from armtwin.urdf.params import MAX_NAME_CHARS, parse_robot_toml

PS = load_robot("hebi-rrr")

HOSTILE = [
    '--> </robot><robot name="evil"><link name="base_link"/></robot><!--',
    'quote " apostrophe \' amp & lt < gt >',
    "line one\nline two\r\n\ttabbed",
    "\x00nul \x01\x1b[31mred\x7f \x08\x0c",
    "ünïcødé 🤖 \ufffe\uffff \u2028",
    "]]> <![CDATA[ x ]]>",
    "\\u0000 \\n literal backslashes \\",
    '"""triple""" \'\'\'single\'\'\'',
    "x" * MAX_NAME_CHARS,
]


def _named(name: str, description: str = ""):
    return dataclasses.replace(PS.with_lengths({}, name=name), description=description)


@settings(max_examples=150, deadline=None)
@given(name=st.text(min_size=1, max_size=MAX_NAME_CHARS), description=st.text(max_size=400))
def test_toml_round_trip_for_any_string(name, description):
    ps = _named(name, description)
    back = parse_robot_toml(ps.to_toml(), "<round trip>")
    assert (back.name, back.description) == (name, description)
    assert back.to_toml() == ps.to_toml()
    assert back.urdf() == ps.urdf()


@pytest.mark.parametrize("name", HOSTILE, ids=range(len(HOSTILE)))
def test_hostile_names_keep_every_collision_shape(name, make_twin, bullet_client):
    """The URDF parses as one robot with its five collision shapes, PyBullet loads them all and
    the twin's verdicts are those of the plain robot (the post still collides)."""
    from armtwin.twin import Twin

    from armtwin.twin._bullet import pb

    ps = _named(name, name)
    root = ET.fromstring(ps.urdf())
    assert root.tag == "robot" and len(root.findall("link")) == 5
    assert len(root.findall("./link/collision")) == 5
    rng = np.random.default_rng(3)
    Q = rng.uniform(ps.lower, ps.upper, (300, 3))
    with Twin(PS, "default") as plain:
        want = plain.check_batch(Q)[0]
    twin = make_twin(ps, "default")
    shapes = sum(len(pb.getCollisionShapeData(twin.robot_id, i, physicsClientId=bullet_client))
                 for i in twin.link_index.values())
    assert shapes == 5
    assert np.array_equal(twin.check_batch(Q)[0], want) and want.any()


def test_a_name_too_long_for_pybullet_is_refused():
    from armtwin.errors import ArmtwinError

    with pytest.raises(ArmtwinError, match=f"at most {MAX_NAME_CHARS}"):
        PS.with_lengths({}, name="x" * (MAX_NAME_CHARS + 1))
    with pytest.raises(ArmtwinError, match="name is 5000 characters long"):
        load_robot("hebi-rrr", ["name=" + "y" * 5000])


def test_cli_round_trips_a_hostile_name(tmp_path, cli):
    """``urdf`` of a TOML whose name breaks naive writers gives one parseable robot; ``train``
    (worker processes rebuild the twin from its TOML) and ``identify --write-params`` work."""
    name = HOSTILE[0] + "\n" + HOSTILE[2] + HOSTILE[3]
    src = tmp_path / "hostile.toml"
    src.write_text(_named(name, "desc\nwith \"quotes\"").to_toml(), encoding="utf-8")
    out, _ = cli("urdf", src, status=0)
    root = ET.fromstring(out)
    assert len(root.findall("./link/collision")) == 5 and "evil" not in [l.get("name") for l in root]

    cli("train", src, "--goal", "0.3", "0.0", "0.2", "--bins", "8", "--tolerance", "0.15",
        "-o", tmp_path / "p.npz", "--no-cache", status=0)

    q = np.random.default_rng(0).uniform(PS.lower, PS.upper, (12, 3))
    meas = tmp_path / "m.csv"
    meas.write_text("q1,q2,q3,x,y,z\n" + "".join(",".join(map(repr, map(float, [*a, *b]))) + "\n"
                                                 for a, b in zip(q, PS.tcp(q))))
    cli("identify", src, meas, "--write-params", tmp_path / "fit.toml", status=0)
    assert load_robot(str(tmp_path / "fit.toml")).name == name + "-identified"


def test_csv_log_cells_are_quoted_and_json_lines_strict(tmp_path):
    from armtwin.bridge.log import SAMPLE_COLUMNS, SampleLog

    flags = ['device-error:a,b"c', "new\nline"]
    sample = {"joint1": float("nan"), "joint2": float("inf"), "joint3": 0.5, "x": 1.0, "y": 2.0, "z": 3.0, "t": 0.0,
              "seq": 1, "valid": True, "age": 0.0, "collision": False, "flags": flags}
    with SampleLog(tmp_path / "s.csv") as log:
        log.put(sample)
    rows = list(csv.reader(io.StringIO((tmp_path / "s.csv").read_text())))
    assert rows[0] == list(SAMPLE_COLUMNS) and len(rows) == 2 and len(rows[1]) == len(SAMPLE_COLUMNS)
    assert rows[1][-1] == "|".join(flags).replace("\n", "\\n")          # control characters escaped

    with SampleLog(tmp_path / "s.jsonl") as log:
        log.put(sample)

    def no_constants(c):
        raise AssertionError(f"{c} is not JSON")

    obj = json.loads((tmp_path / "s.jsonl").read_text(), parse_constant=no_constants)
    assert obj["joint1"] is None and obj["joint2"] is None and obj["flags"] == flags


def test_messages_are_one_printable_line(cli, tmp_path):
    """A file name with terminal escapes and a newline is shown escaped, on one line."""
    bad = tmp_path / "evil\x1b[2J\nname.toml"
    bad.write_text("name = 1\n")
    _, err = cli("urdf", bad)
    assert "\x1b" not in err and "\\x1b" in err


def test_print_json_writes_null_for_non_finite(capsys):
    from armtwin.cli.common import print_json

    print_json({"a": float("nan"), "b": np.array([1.0, np.inf]), "c": np.float32(2.5)})
    out = capsys.readouterr().out
    assert json.loads(out, parse_constant=lambda c: pytest.fail(c)) == {"a": None, "b": [1.0, None], "c": 2.5}
