"""Class 2 (round two, second bullet): user strings reach a terminal or a spreadsheet escaped.

A robot or scene name with terminal escapes (``ESC]0;...BEL`` retitles the terminal, ``ESC[2J``
clears it) was printed raw by ``train``; a newline in a name forges an output line. Every command
now writes its stdout and stderr through :func:`armtwin.text.terminal_safe` and prints names and
paths with :func:`armtwin.text.shown`; CSV text cells a spreadsheet would run as a formula
(``=``, ``+``, ``-``, ``@``) get a leading apostrophe."""

from __future__ import annotations

import csv
import dataclasses
import io
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from armtwin.rl.envs.defaults import FAMILY_DEFAULTS
from armtwin.text import csv_text, shown, terminal_safe
from armtwin.urdf import load_robot

EVIL = "\x1b]0;pwned\x07\x1b[2J\x1b[31m\u202eevil\rFAKE\nFAKE line\x9b1m\x00"
RAW = ("\x1b", "\x07", "\r", "\x9b", "\x00", "\u202e")


def _clean(text: str) -> None:
    """No raw control character of the name, no line the name forged."""
    assert not any(c in text for c in RAW), repr(text[:400])
    assert not any(line.startswith("FAKE") for line in text.splitlines()), text[:400]


@pytest.fixture(scope="module")
def hostile(tmp_path_factory):
    """A robot, a scene, measurements and a policy under hostile names (hebi-rrr's numbers)."""
    from armtwin.cli import main

    d = tmp_path_factory.mktemp("hostile")
    ps = dataclasses.replace(load_robot("hebi-rrr").with_lengths({}, name="arm" + EVIL), description=EVIL)
    (d / "r.toml").write_text(ps.to_toml(), encoding="utf-8")
    scene = 'name = "scene\\u001b]0;x\\u0007\\nFAKE"\n[[obstacle]]\nname = "post\\u001b[2J\\nFAKE"\nshape = "cylinder"\n' \
            'radius = 0.03\nlength = 0.3\nposition = [0.27, 0.12, 0.15]\n'
    (d / "s.toml").write_text(scene)
    q = np.random.default_rng(0).uniform(ps.lower, ps.upper, (12, 3))
    tcp = ps.tcp(q) + np.random.default_rng(1).normal(0, 1e-4, q.shape)
    (d / "m.csv").write_text("q1,q2,q3,x,y,z\n" + "".join(",".join(map(repr, map(float, [*a, *b]))) + "\n" for a, b in zip(q, tcp)))
    assert main(["train", str(d / "r.toml"), "--scene", str(d / "s.toml"), "--goal", "0.3", "0", "0.2", "--bins", "8",
                 "--tolerance", "0.15", "--no-cache", "-o", str(d / "p.npz")]) == 0
    return d


def _commands(d, out):
    task = FAMILY_DEFAULTS["rrr"]
    sim = ["--backend", "sim", "--fast"]
    return [
        ["fk", d / "r.toml", "0", "0", "0"],
        ["check", d / "r.toml", "--scene", d / "s.toml", "--samples", "20"],
        ["urdf", d / "r.toml", "-o", out / "x\x1b[2J\nFAKE.urdf"],
        ["train", d / "r.toml", "--scene", d / "s.toml", "--goal", "0.3", "0", "0.2", "--bins", "8", "--tolerance",
         "0.15", "--no-cache", "-o", out / "p\x1b]0;t\x07.npz"],
        ["run", d / "p.npz"],
        ["run", d / "p.npz", "--json"],
        ["explain", d / "p.npz", "--samples", "4"],
        ["identify", d / "r.toml", d / "m.csv"],
        ["identify", d / "r.toml", d / "m.csv", "--json", "--write-params", out / "fit\x07\nFAKE.toml"],
        ["pick-place", d / "r.toml", "--scene", "none", "--pick", *map(str, task["pick"]), "--place",
         *map(str, task["place"]), "--bins", "12", "--no-cache"],
        ["mirror", d / "r.toml", *sim, "--scene", d / "s.toml", "--duration", "0.05"],
        ["execute", d / "p.npz", *sim],
        ["render", d / "r.toml", "--scene", d / "s.toml", "-o", out / "r\x1b[2J.png", "--size", "32x24"],
    ]


def test_every_command_prints_user_strings_escaped(hostile, cli, tmp_path):
    for argv in _commands(hostile, tmp_path):
        out, err = cli(*argv, status=None)
        _clean(out)
        _clean(err)
        if "--json" in argv:
            json.loads(out)                                  # JSON stays JSON (its own escapes)


def test_a_hostile_name_in_an_error_line(hostile, cli, tmp_path):
    _, err = cli("train", hostile / "r.toml", "--goal", "9", "9", "9", "-o", tmp_path / "p.npz")
    _clean(err)
    assert err.count("\n") == 1


def test_json_keeps_the_name_and_escapes_it(hostile, cli):
    out, _ = cli("identify", hostile / "r.toml", hostile / "m.csv", "--json", status=0)
    assert json.loads(out)["robot"] == "arm" + EVIL and "\x1b" not in out


HOSTILE = [EVIL, "\x1b[6n", "\x1bP+q\x1b\\", "a\u2028b\u2029c", "\ufeffbom", "tab\there", "\x7fdel", "bell\x07",
           "\u200bzero\u200dwidth", "\u2066isolate\u2069", "plain ünïcødé 🤖"]


@pytest.mark.parametrize("text", HOSTILE, ids=range(len(HOSTILE)))
def test_shown_and_terminal_safe(text):
    one = shown(text)
    assert one.isprintable() or all(c.isprintable() for c in one)
    assert "\n" not in one and "\t" not in one and "\r" not in one
    out = terminal_safe(text)
    assert all(c.isprintable() or c in "\n\t" for c in out)
    kept = terminal_safe(text, keep="\n\t\r")
    assert all(c.isprintable() or c in "\n\t\r" for c in kept)
    if text.isprintable():
        assert one == text == out                            # printable text is left alone


@settings(max_examples=200, deadline=None)
@given(st.text())
def test_no_text_gets_through_raw(text):
    for out in (shown(text), csv_text(text)):
        assert all(c.isprintable() for c in out), repr(out)


@pytest.mark.parametrize("cell,want", [
    ("=HYPERLINK(\"http://x\")", "'=HYPERLINK(\"http://x\")"), ("+1+1", "'+1+1"), ("-2+3", "'-2+3"),
    ("@SUM(A1)", "'@SUM(A1)"), ("\t=1", "'\\t=1"), ("\r=1", "'\\r=1"), ("stale|clock", "stale|clock"),
    ("device-error:=1", "device-error:=1"), ("", ""),
])
def test_csv_text_cells_are_no_formulas(cell, want):
    assert csv_text(cell) == want


def test_a_log_names_what_a_device_said_without_a_formula(tmp_path):
    """Flags and text cells of a sample log (a device names them) open in a spreadsheet as text;
    the numbers, negative ones too, stay numbers."""
    from armtwin.bridge.log import SAMPLE_COLUMNS, SampleLog

    sample = {"joint1": -0.5, "joint2": 0.25, "joint3": -1.0, "x": 1.0, "y": -2.0, "z": 3.0, "t": 0.0, "seq": 1, "valid": True,
              "age": 0.0, "collision": False, "flags": ["=cmd|' /C calc'!A0", "x"]}
    for fmt in ("csv", "jsonl"):
        with SampleLog(tmp_path / f"s.{fmt}") as log:
            log.put(sample)
            log.put(dict(sample, flags=["-1+1"]))
            log.put(dict(sample, flags=["@evil\x1b[2J"]))
    rows = list(csv.DictReader(io.StringIO((tmp_path / "s.csv").read_text())))
    assert [r["flags"] for r in rows] == ["'=cmd|' /C calc'!A0|x", "'-1+1", "'@evil\\x1b[2J"]
    assert rows[0]["joint1"] == "-0.5" and rows[0]["y"] == "-2.0" and list(rows[0]) == list(SAMPLE_COLUMNS)
    lines = [json.loads(line) for line in (tmp_path / "s.jsonl").read_text().splitlines()]
    assert lines[0]["flags"] == ["=cmd|' /C calc'!A0", "x"]         # JSON carries the text itself, escaped by JSON
    assert "\x1b" not in (tmp_path / "s.jsonl").read_text()


def test_the_status_line_escapes_what_a_device_says(capsys):
    from armtwin.cli.hil import _status_printer

    show = _status_printer()
    show("seq 1  q=(+0.000,+0.000,+0.000)  ok  device-error:\x1b]0;x\x07,\rFAKE")
    err = capsys.readouterr().err
    _clean(err)
    assert "\\x1b]0;x\\x07" in err
