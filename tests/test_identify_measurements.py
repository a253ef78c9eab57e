"""Measurement CSVs: reading, and every bad-input case through the CLI (one line, exit 2,
nothing written)."""

import json

import pytest

from armtwin.cli import main
from armtwin.identify import read_measurements
from armtwin.errors import ArmtwinError
from armtwin.urdf import FAMILIES, load_params

GOOD_RRR = ("t,q1,q2,q3,x,y,z\n"
            "0.0,1.06,0.59,-0.88,0.229,0.324,0.109\n"
            "1.5,-0.68,1.02,-1.52,0.222,-0.234,0.11\n"
            "2.0,1.26,0.29,-0.4,0.17,0.393,0.107\n")
GOOD_RRP = ("q1,q2,q3,x,y,z\n"
            "-0.5061,0.9599,-0.048,0.194,-0.011,-0.09\n"
            "0.6283,0.6283,-0.043,0.145,0.124,-0.0855\n"
            "-0.8029,-1.1694,0,0.083,-0.135,-0.0425\n")


def _write(tmp_path, text, name="m.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_reads_extra_columns_and_sigma(tmp_path):
    m = read_measurements(_write(tmp_path, GOOD_RRR), FAMILIES["rrr"])
    assert m.q.shape == (3, 3) and m.tcp.shape == (3, 3) and m.sigma is None
    assert m.q[1].tolist() == [-0.68, 1.02, -1.52]
    assert m.tcp[2].tolist() == [0.17, 0.393, 0.107]
    assert m.rows == (2, 3, 4)
    text = "z,y,x,q3,q2,q1,sx,sy,sz\n0.109,0.324,0.229,-0.88,0.59,1.06,0.001,0.002,0.003\n"
    m = read_measurements(_write(tmp_path, text, "s.csv"), FAMILIES["rrr"])
    assert m.q[0].tolist() == [1.06, 0.59, -0.88]
    assert m.sigma is not None and m.sigma[0].tolist() == [0.001, 0.002, 0.003]


@pytest.mark.parametrize("text, row, column", [
    ("q1,q2,q3,x,y\n0.1,0.2,0.3,0.1,0.2\n", 1, "z"),                                # missing
    ("q1,q2,q3,x,y,z\n1.06,0.59,-0.88,abc,0.324,0.109\n", 2, "x"),                 # non-numeric
    ("q1,q2,q3,x,y,z\n1.06,0.59,-0.88,0.229,0.324,0.109\n1.0,nan,0,0.2,0.3,0.1\n", 3, "q2"),
    ("q1,q2,q3,x,y,z\n1.06,0.59,-0.88,0.229,0.324,0.109\n1.0,0.2,9.5,0.2,0.3,0.1\n", 3, "q3"),
    ("q1,q2,q3,x,y,z,sx,sy\n1.06,0.59,-0.88,0.229,0.324,0.109,0.001,0.001\n", 1, "sz"),
    ("q1,q2,q3,x,y,z\n1.06,0.59,-0.88,0.229,0.324\n", 2, "z"),                     # short row
])
def test_bad_cells_name_file_row_column_via_cli(tmp_path, capsys, text, row, column):
    path = _write(tmp_path, text)
    urdf_out, params_out = tmp_path / "out.urdf", tmp_path / "out.toml"
    rc = main(["identify", "hebi-rrr", str(path), "--zero-x", "0.435",
               "--write-urdf", str(urdf_out), "--write-params", str(params_out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("armtwin: error: ")
    assert str(path) in err and f"row {row}" in err and f"column '{column}'" in err
    assert not urdf_out.exists() and not params_out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.csv"]


def test_joint_outside_limits_is_an_error_naming_the_limits(tmp_path):
    ps = load_params("hebi-rrr")
    q2 = float(ps.upper[1]) + 0.1
    path = _write(tmp_path, f"q1,q2,q3,x,y,z\n0.1,{q2},0.0,0.3,0.0,0.1\n")
    with pytest.raises(ArmtwinError, match=r"row 2, column 'q2'.*outside the joint limits"):
        read_measurements(path, ps.family, limits=ps)
    # without limits the row is accepted
    assert read_measurements(path, ps.family).q[0, 1] == pytest.approx(q2)


@pytest.mark.parametrize("text", ["", "\n\n", "# only a comment\n"])
def test_empty_file(tmp_path, capsys, text):
    path = _write(tmp_path, text)
    assert main(["identify", "hebi-rrr", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(path) in err and "empty" in err


def test_header_only_and_missing_file(tmp_path, capsys):
    path = _write(tmp_path, "q1,q2,q3,x,y,z\n")
    assert main(["identify", "hebi-rrr", str(path)]) == 2
    assert "no data rows" in capsys.readouterr().err
    assert main(["identify", "hebi-rrr", str(tmp_path / "nope.csv")]) == 2
    assert "no such measurement file" in capsys.readouterr().err


def test_wrong_family_for_the_file(tmp_path, capsys):
    # robot 2's data read as robot 1: within rrr's limits, but rows disagree on o1
    path = _write(tmp_path, GOOD_RRP)
    with pytest.raises(ArmtwinError, match=r"row \d, column 'y'.*rrr robot"):
        read_measurements(path, FAMILIES["rrr"])
    # robot 1's data read as robot 2: the linear axis column is out of range / rows disagree on l4
    path1 = _write(tmp_path, GOOD_RRR, "r1.csv")
    with pytest.raises(ArmtwinError, match=r"row \d, column 'z'.*rrp robot"):
        read_measurements(path1, FAMILIES["rrp"])
    out = tmp_path / "o.toml"
    assert main(["identify", "makeblock-rrp", str(path1), "--write-params", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(path1) in err and "row 2" in err and "column 'q3'" in err
    assert not out.exists()
    # a declared family is checked too
    path2 = _write(tmp_path, "# family: rrp\n" + GOOD_RRR, "d.csv")
    with pytest.raises(ArmtwinError, match=r"row 1, column 'family'.*'rrp'"):
        read_measurements(path2, FAMILIES["rrr"])


def test_identify_cli_json_and_outputs(tmp_path, capsys):
    path = _write(tmp_path, GOOD_RRR)
    assert main(["identify", "hebi-rrr", str(path), "--zero-x", "0.435", "--method", "per-point",
                 "--json"]) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["robot"] == "hebi-rrr" and js["n_points"] == 3 and len(js["per_point"]) == 3
    assert js["per_point"][0]["o1"] == pytest.approx(0.0414, abs=5e-5)
    params_out = tmp_path / "fit.toml"
    assert main(["identify", "hebi-rrr", str(path), "--zero-x", "0.435",
                 "--write-params", str(params_out)]) == 0
    out = capsys.readouterr().out
    assert "Fitted" in out and "Nominal" in out and "l1: 0.086000 ->" in out
    fitted = load_params(str(params_out))
    assert fitted.lengths["o1"] == pytest.approx(0.0418, abs=1e-4)
    # no overwrite without --force; with --force it works
    assert main(["identify", "hebi-rrr", str(path), "--write-params", str(params_out)]) == 2
    assert "refusing to overwrite" in capsys.readouterr().err
    assert main(["identify", "hebi-rrr", str(path), "--zero-x", "0.435",
                 "--write-params", str(params_out), "--force"]) == 0


def test_failed_fit_writes_nothing(tmp_path, capsys):
    path = _write(tmp_path, "q1,q2,q3,x,y,z\n0.3,0.4,-0.5,0.3,0.1,0.2\n")
    out = tmp_path / "o.urdf"
    assert main(["identify", "hebi-rrr", str(path), "--write-urdf", str(out)]) == 2
    err = capsys.readouterr().err
    assert "not determined" in err and err.count("\n") == 1
    assert not out.exists()
