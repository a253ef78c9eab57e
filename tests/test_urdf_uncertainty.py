"""The parameter set's ``[uncertainty]``: parsing, validation, ``--set``, the TOML round trip and
identification's export (pure: no PyBullet)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from armtwin.cli import main
from armtwin.errors import ArmtwinError
from armtwin.identify import identify
from armtwin.identify.rewrite import identified_params
from armtwin.urdf import LengthUncertainty, load_params, parse_robot_toml

NAMES = ("l1", "l2", "l3", "o1")


def _with_section(section: str, robot: str = "hebi-rrr") -> str:
    return load_params(robot).to_toml() + "\n" + section


def test_std_alone_is_uncorrelated_and_lengths_left_out_are_exact():
    ps = parse_robot_toml(_with_section("[uncertainty]\nstd = {l2 = 0.002, l3 = 0.001}\n"))
    assert ps.uncertainty is not None
    assert ps.uncertainty.std == {"l1": 0.0, "l2": 0.002, "l3": 0.001, "o1": 0.0}
    np.testing.assert_array_equal(ps.uncertainty.covariance, np.diag([0, 4e-6, 1e-6, 0]))


@pytest.mark.parametrize("robot", ["hebi-rrr", "makeblock-rrp"])
def test_round_trip_keeps_the_covariance_bit_for_bit(robot):
    base = load_params(robot)
    rng = np.random.default_rng(3)
    a = rng.normal(size=(4, 4)) * 1e-4
    cov = a @ a.T                                       # correlated, positive definite
    ps = base.with_uncertainty(LengthUncertainty(tuple(base.family.param_names), cov))
    again = parse_robot_toml(ps.to_toml())
    assert again.uncertainty is not None
    np.testing.assert_array_equal(again.uncertainty.covariance, cov)
    assert again.to_toml() == ps.to_toml()
    assert again.urdf() == base.urdf()                  # the URDF does not carry it
    assert load_params(robot).uncertainty is None        # the shipped sets claim nothing


def test_set_std_by_hand_keeps_the_correlations():
    cov = np.array([[4e-8, 2e-8, 0, 0], [2e-8, 4e-8, 0, 0], [0, 0, 1e-8, 0], [0, 0, 0, 1e-8]])
    ps = load_params("hebi-rrr").with_uncertainty(LengthUncertainty(NAMES, cov))
    ps2 = load_params(ps, ["uncertainty.std.l2=0.002"])
    assert ps2.uncertainty is not None
    c2 = ps2.uncertainty.covariance
    assert ps2.uncertainty.std["l2"] == pytest.approx(0.002)
    corr = lambda c: c[0, 1] / np.sqrt(c[0, 0] * c[1, 1])  # noqa: E731
    assert corr(c2) == pytest.approx(corr(cov))
    assert c2[0, 0] == cov[0, 0] and c2[2, 2] == cov[2, 2]
    # from nothing: one uncorrelated length
    ps3 = load_params("hebi-rrr", ["uncertainty.std.l3=0.001"])
    assert ps3.uncertainty is not None
    np.testing.assert_array_equal(ps3.uncertainty.covariance, np.diag([0, 0, 1e-6, 0]))


@pytest.mark.parametrize("section, message", [
    ("[uncertainty]\n", "empty"),
    ("[uncertainty]\nstd = {l9 = 0.001}\n", "unknown key 'l9'"),
    ("[uncertainty]\nstd = {l2 = -0.001}\n", "std.l2 must be >= 0"),
    ("[uncertainty]\nstd = {l2 = nan}\n", "finite"),
    ("[uncertainty]\nstd = {l2 = 0.1}\n", "std.l2 = 0.1 m is implausible"),     # > 25 % of 0.175 m
    ("[uncertainty]\nstd = {o1 = 0.06}\n", "std.o1 = 0.06 m is implausible"),   # > 5 cm
    ("[uncertainty]\nsigma = {l2 = 0.001}\n", "unknown key 'sigma'"),
    ("[uncertainty]\ncovariance = [[1e-6, 0], [0, 1e-6]]\n", "4 rows of 4 numbers"),
    ("[uncertainty]\ncovariance = [[1e-6, 2e-7, 0, 0], [0, 1e-6, 0, 0], [0, 0, 1e-6, 0], [0, 0, 0, 1e-6]]\n",
     "symmetric"),
    ("[uncertainty]\ncovariance = [[1e-6, 2e-6, 0, 0], [2e-6, 1e-6, 0, 0], [0, 0, 1e-6, 0], [0, 0, 0, 1e-6]]\n",
     "positive semi-definite"),
    ("[uncertainty]\ncovariance = [[1e-6, 0, 0, 0], [0, 1e-6, 0, 0], [0, 0, 1e-6, 0], [0, 0, 0, inf]]\n", "finite"),
    ("[uncertainty]\nstd = {l2 = 0.002}\ncovariance = [[1e-6, 0, 0, 0], [0, 1e-6, 0, 0], [0, 0, 1e-6, 0], "
     "[0, 0, 0, 1e-6]]\n", "disagrees with the covariance"),
    ("[uncertainty]\nstd = 0.001\n", "must be a table"),
])
def test_bad_uncertainty_is_one_error_naming_it(section, message):
    with pytest.raises(ArmtwinError, match=message):
        parse_robot_toml(_with_section(section), "arm.toml")


@pytest.mark.parametrize("override, message", [
    ("uncertainty.std.l2=-0.002", "must be >= 0"),
    ("uncertainty.std.l2=abc", "expected a number"),
    ("uncertainty.std.l2=0.2", "implausible"),
    ("uncertainty.std.q1=0.001", "unknown parameter"),
])
def test_bad_set_is_an_error(override, message):
    with pytest.raises(ArmtwinError, match=message):
        load_params("hebi-rrr", [override])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, 0.004), min_size=4, max_size=4), st.floats(-0.99, 0.99))
def test_any_valid_covariance_reads_back_and_stays_positive(std, rho):
    """A covariance built from standard errors and a correlation is accepted and read back; its
    ``with_std`` stays positive semi-definite."""
    d = np.diag(std)
    r = np.eye(4)
    r[1, 2] = r[2, 1] = rho
    cov = d @ r @ d
    ps = load_params("hebi-rrr").with_uncertainty(LengthUncertainty(NAMES, cov))
    again = parse_robot_toml(ps.to_toml())
    assert again.uncertainty is not None
    np.testing.assert_array_equal(again.uncertainty.covariance, cov)
    c2 = again.uncertainty.with_std("l3", 0.003).covariance
    assert np.linalg.eigvalsh(c2).min() >= -1e-9 * max(np.abs(c2).max(), 1e-30)


def _measurements(ps, n=30, noise=1e-4, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.uniform(ps.lower, ps.upper, size=(n, 3))
    return q, ps.tcp(q) + rng.normal(0, noise, size=(n, 3))


@pytest.mark.parametrize("method", ["lstsq", "nonlinear", "per-point"])
def test_identification_exports_its_covariance(method):
    ps = load_params("hebi-rrr")
    q, tcp = _measurements(ps)
    zero_x = float(ps.tcp(np.zeros(3))[0])
    if method == "per-point":
        from armtwin.identify.perpoint import per_point_condition

        q, tcp = q[per_point_condition(ps.family, q) < 100], tcp[per_point_condition(ps.family, q) < 100]
    fit = identify(ps.family, q, tcp, zero_x=zero_x, method=method)
    assert fit.covariance is not None
    cov = fit.covariance
    np.testing.assert_array_equal(cov, cov.T)
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), [fit.std[k] for k in ps.family.param_names], rtol=1e-12)
    new = identified_params(ps, fit.parameters, offsets=fit.offsets, covariance=cov)
    assert new.uncertainty is not None
    back = parse_robot_toml(new.to_toml())
    assert back.uncertainty is not None
    np.testing.assert_array_equal(back.uncertainty.covariance, cov)


def test_identify_write_params_writes_the_uncertainty(tmp_path, capsys):
    ps = load_params("hebi-rrr")
    q, tcp = _measurements(ps, n=12, noise=2e-4, seed=1)
    csv = tmp_path / "m.csv"
    csv.write_text("q1,q2,q3,x,y,z\n" + "".join(",".join(f"{v:.9g}" for v in (*a, *b)) + "\n"
                                                for a, b in zip(q, tcp)))
    out = tmp_path / "fitted.toml"
    assert main(["identify", "hebi-rrr", str(csv), "--write-params", str(out)]) == 0
    assert "[uncertainty] std" in capsys.readouterr().out
    fitted = load_params(str(out))
    fit = identify(ps.family, q, tcp)
    assert fitted.uncertainty is not None and fit.covariance is not None
    # the CSV holds 9 significant digits
    np.testing.assert_allclose(fitted.uncertainty.covariance, fit.covariance, rtol=1e-4,
                               atol=1e-4 * np.abs(fit.covariance).max())
    assert 0 < fitted.uncertainty.std["l2"] < 1e-3          # ~0.2 mm noise, 12 poses
    # an exact fit has no standard errors: the set claims no uncertainty rather than the old one
    base = load_params("hebi-rrr", ["uncertainty.std.l2=0.003"])
    assert identified_params(base, fit.parameters).uncertainty is None


def test_with_std_from_a_vanishing_std_overflows_nothing():
    """Scaling a row whose std is subnormal (value / old overflows) keeps every entry finite."""
    import warnings

    names = ("l1", "l2", "l3", "o1")
    tiny = 1e-157                 # its variance 1e-314 is subnormal; (0.002 / tiny) ** 2 overflows
    cov = np.diag([tiny ** 2, 1e-6, 1e-6, 1e-6])
    cov[0, 1] = cov[1, 0] = 0.5 * tiny * 1e-3
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = LengthUncertainty(names, cov).with_std("l1", 0.002).covariance
    assert np.all(np.isfinite(got)) and got[0, 0] == pytest.approx(4e-6)
    assert abs(got[0, 1]) <= 0.002 * 1e-3 + 1e-18
    assert np.linalg.eigvalsh(got).min() >= -1e-15
