"""Calibration of any chain over named model quantities: the identifiability analysis, the fits
(real origins off by a few mm, 0.1 mm noise: the fitted FK within 0.5 mm of the real arm), the
standard errors, D-optimal poses and the URDF rewrite that changes nothing else."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from armtwin.errors import ArmtwinError
from armtwin.identify import (analyse_identifiability, chain_regressor, identify_chain, rewrite_chain_urdf,
                              suggest_chain_poses)
from armtwin.urdf import RobotModel, load_robot, load_urdf

from _arms import ARM4, arm4_urdf, external_urdf, linked_copy, random_q

NOISE_M = 1e-4


def _real_arm(model: RobotModel, seed: int, *, offsets: bool = True, names=None) -> RobotModel:
    """The 'real' arm: every origin component off by up to 4 mm, every zero offset by up to 10 mrad
    (2 mm for a prismatic joint)."""
    rng = np.random.default_rng(seed)
    values = {}
    for name in (names or model.parameter_names(offsets=offsets)):
        if name.endswith(".offset"):
            prismatic = model.joint(name[:-7]).type == "prismatic"
            values[name] = rng.uniform(-0.002, 0.002) if prismatic else rng.uniform(-0.01, 0.01)
        else:
            values[name] = model.parameter(name) + rng.uniform(-0.004, 0.004)
    return model.with_parameters(values)


def _measure(real: RobotModel, n: int, seed: int, noise: float = NOISE_M) -> tuple[np.ndarray, np.ndarray]:
    Q = random_q(real, n, seed)
    rng = np.random.default_rng(seed + 1)
    return Q, real.tcp(Q) + rng.normal(0.0, noise, size=(n, 3)) if noise else real.tcp(Q)


def _worst_mm(a: RobotModel, b: RobotModel, seed: int = 99) -> float:
    Q = random_q(a, 300, seed)
    return float(np.linalg.norm(a.tcp(Q) - b.tcp(Q), axis=-1).max() * 1000)


@pytest.fixture(scope="module")
def arm4(tmp_path_factory) -> Path:
    return arm4_urdf(tmp_path_factory.mktemp("arm4"))


def _model(name: str, arm4: Path) -> RobotModel:
    if name in ("hebi-rrr", "makeblock-rrp"):
        return load_robot(name).model()
    return load_urdf(arm4) if name == "arm4" else load_urdf(external_urdf(name))


def test_identifiability_report_names_what_tcp_positions_cannot_tell_apart():
    model = load_urdf(external_urdf("kuka"))
    report = analyse_identifiability(model)
    assert report.candidates == model.parameter_names()
    assert set(report.identifiable) | set(report.held) == set(report.candidates)
    assert not set(report.identifiable) & set(report.held)
    # joints 1 and 2 turn about axes through one point: only the sum of their z origins shows
    assert report.relations["lbr_iiwa_joint_2.origin.z"] == pytest.approx({"lbr_iiwa_joint_1.origin.z": 1.0})
    # the TCP (link 7's origin) sits on joint 7's axis: its offset moves nothing; joints 1-5's are fitted
    assert report.relations["lbr_iiwa_joint_7.offset"] == {}
    assert [k for k in report.identifiable if k.endswith(".offset")] == [f"lbr_iiwa_joint_{j}.offset" for j in range(1, 6)]
    lines = report.lines()
    assert len(lines) == len(report.held)
    assert "lbr_iiwa_joint_7.offset: held, it does not move the TCP position" in lines
    assert any(line.startswith("lbr_iiwa_joint_2.origin.z: held, it moves the TCP like 1 lbr_iiwa_joint_1.origin.z")
               for line in lines)
    # the identifiable columns have full rank, and adding any held one breaks it
    A = chain_regressor(model, random_q(model, 40, 3), report.identifiable).reshape(-1, len(report.identifiable))
    assert np.linalg.matrix_rank(A) == len(report.identifiable) and report.condition_number < 100


@pytest.mark.parametrize("name", ["arm4", "xarm", "panda"])
def test_held_translations_move_the_tcp_exactly_as_their_relation_says(name, arm4):
    model = load_urdf(external_urdf("panda"), tip="panda_hand") if name == "panda" else _model(name, arm4)
    report = analyse_identifiability(model)
    Q = random_q(model, 30, 4)
    checked = 0
    for held, rel in report.relations.items():
        if held.endswith(".offset") or any(k.endswith(".offset") for k in rel):
            continue                                       # offsets relate to first order only
        d = 0.01
        moved = {held: model.parameter(held) + d, **{k: model.parameter(k) - c * d for k, c in rel.items()}}
        assert np.abs(model.with_parameters(moved).tcp(Q) - model.tcp(Q)).max() < 1e-12, held
        checked += 1
    assert checked >= 3


@pytest.mark.parametrize("name", ["hebi-rrr", "makeblock-rrp", "arm4", "xarm", "kuka"])
def test_nonlinear_calibration_brings_the_model_within_half_a_millimetre(name, arm4):
    model = _model(name, arm4)
    real = _real_arm(model, seed=7)
    Q, tcp = _measure(real, 50, seed=8)
    fit = identify_chain(model, Q, tcp, method="nonlinear")
    assert _worst_mm(model, real) > 3.0                     # the nominal model is millimetres to centimetres off
    assert _worst_mm(fit.model, real) < 0.5
    assert set(fit.parameters) == set(fit.identifiability.identifiable)
    assert fit.held == {k: model.parameter(k) for k in fit.identifiability.held}
    assert 0.7 * NOISE_M < fit.residual_rms_m < 1.3 * NOISE_M and np.isfinite(fit.condition_number)
    assert fit.residuals.shape == (50, 3)


def test_lstsq_is_exact_for_origin_translations(arm4):
    """The TCP is affine in the origins: one linear solve recovers noise-free data exactly."""
    model = load_urdf(arm4)
    real = _real_arm(model, seed=9, offsets=False)
    Q, tcp = _measure(real, 20, seed=10, noise=0.0)
    fit = identify_chain(model, Q, tcp, method="lstsq")
    assert not any(k.endswith(".offset") for k in fit.identifiability.candidates)
    assert _worst_mm(fit.model, real) < 1e-9
    assert fit.residual_rms_m < 1e-12
    noisy = identify_chain(model, *_measure(real, 40, seed=11), method="lstsq")
    assert _worst_mm(noisy.model, real) < 0.5


def test_standard_errors_cover_the_truth(arm4):
    model = load_urdf(arm4)
    report = analyse_identifiability(model)
    real = _real_arm(model, seed=12, names=report.identifiable)        # held ones exact: fits comparable
    misses = 0
    for seed in range(4):
        Q, tcp = _measure(real, 40, seed=20 + seed)
        fit = identify_chain(model, Q, tcp, sigma=NOISE_M, identifiability=report)
        err = np.array([fit.parameters[k] - real.parameter(k) for k in fit.parameters])
        std = np.array([fit.std[k] for k in fit.parameters])
        assert np.all(std > 0) and np.all(np.abs(err) < 5 * std)
        misses += int(np.sum(np.abs(err) > 2 * std))
        assert fit.covariance is not None and np.allclose(np.sqrt(np.diag(fit.covariance)), std)
    assert misses <= 0.15 * 4 * len(report.identifiable)               # about 5 % expected beyond 2 sigma


def test_too_few_poses_is_one_error(arm4):
    model = load_urdf(arm4)
    Q, tcp = _measure(model, 3, seed=13)
    with pytest.raises(ArmtwinError, match=r"cannot identify \d+ parameters from 3 pose\(s\) \(rank deficient\)"):
        identify_chain(model, Q, tcp)
    with pytest.raises(ArmtwinError, match=r"joint states must be \(N, 4\)"):
        identify_chain(model, Q[:, :3], tcp)
    with pytest.raises(ArmtwinError, match="unknown model quantity 'joint9.offset'"):
        identify_chain(model, Q, tcp, parameters=["joint9.offset"])


def test_d_optimal_poses_beat_random_ones_and_calibrate(arm4):
    model = load_urdf(arm4)
    report = analyse_identifiability(model)
    cand = random_q(model, 400, 14)
    k = 12
    picked = suggest_chain_poses(model, cand, k, identifiability=report)
    assert len(set(picked.tolist())) == k

    def logdet(idx):
        Y = chain_regressor(model, cand[idx], report.identifiable).reshape(-1, len(report.identifiable))
        return np.linalg.slogdet(Y.T @ Y)[1]

    rng = np.random.default_rng(15)
    assert logdet(picked) > max(logdet(rng.choice(len(cand), k, replace=False)) for _ in range(20))
    more = suggest_chain_poses(model, cand, 4, identifiability=report, given_q=cand[picked])
    both = np.concatenate([picked, more])
    assert logdet(both) > max(logdet(np.concatenate([picked, rng.choice(len(cand), 4)])) for _ in range(20))
    real = _real_arm(model, seed=16)
    rng = np.random.default_rng(17)
    tcp = real.tcp(cand[picked]) + rng.normal(0, NOISE_M, size=(k, 3))
    assert _worst_mm(identify_chain(model, cand[picked], tcp, identifiability=report).model, real) < 0.5
    with pytest.raises(ArmtwinError, match=r"must be an \(M, 4\) array"):
        suggest_chain_poses(model, cand[:, :3], 3)
    with pytest.raises(ArmtwinError, match="cannot pick 500 poses from 400"):
        suggest_chain_poses(model, cand, 500)


def _origin_lines_only(old: str, new: str, joints: set[str]) -> None:
    """Every line equal, except ``<origin>`` lines of ``joints`` whose difference is inside xyz/rpy values."""
    a, b = old.splitlines(keepends=True), new.splitlines(keepends=True)
    assert len(a) == len(b)
    current = None
    changed = set()
    for la, lb in zip(a, b):
        m = re.search(r'<joint\s+name="([^"]+)"', la)
        current = m.group(1) if m else current
        if la == lb:
            continue
        assert "<origin" in la and current in joints, la
        strip = re.compile(r'(xyz|rpy)="[^"]*"')
        assert strip.sub("", la) == strip.sub("", lb)
        changed.add(current)
    assert changed


def _check_urdf(path: Path) -> None:
    exe = shutil.which("check_urdf")
    assert exe, "check_urdf (Debian package liburdfdom-tools) must be installed"
    out = subprocess.run([exe, str(path)], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


@pytest.mark.parametrize("name", ["arm4", "xarm"])
def test_rewritten_urdf_holds_the_fit_and_nothing_else_changes(name, tmp_path, tmp_path_factory):
    src = arm4_urdf(tmp_path) if name == "arm4" else linked_copy("xarm", tmp_path)
    model = load_urdf(src)
    real = _real_arm(model, seed=18)
    fit = identify_chain(model, *_measure(real, 50, seed=19))
    out = src.with_name("corrected.urdf")
    changes = rewrite_chain_urdf(src, fit.parameters, out)
    assert {c[0] for c in changes} <= {k.rsplit(".", 2)[0] if ".origin." in k else k[:-7] for k in fit.parameters}
    _origin_lines_only(src.read_text(), out.read_text(), {c[0] for c in changes})
    _check_urdf(out)
    again = load_urdf(out)
    Q = random_q(model, 200, 20)
    assert np.abs(again.fk(Q) - fit.model.fk(Q)).max() < 1e-9        # offsets folded into the origins
    assert _worst_mm(again, real) < 0.5
    # never the input, never an existing file without force, never where the meshes would not resolve
    with pytest.raises(ArmtwinError, match="one of this command's inputs"):
        rewrite_chain_urdf(src, fit.parameters, src, force=True)
    with pytest.raises(ArmtwinError, match="exists; refusing to overwrite"):
        rewrite_chain_urdf(src, fit.parameters, out)
    assert rewrite_chain_urdf(src, fit.parameters, out, force=True) == changes
    away = tmp_path_factory.mktemp("away")                            # no package folder above it
    with pytest.raises(ArmtwinError, match="would not resolve from"):
        rewrite_chain_urdf(src, fit.parameters, away / "corrected.urdf")
    assert not (away / "corrected.urdf").exists()


def test_a_joint_without_origin_gets_one(tmp_path):
    text = ARM4.replace('    <origin xyz="0.05 0 0" rpy="0 0 0"/>\n', "", 1)      # joint3's origin
    src = arm4_urdf(tmp_path, text=text)
    model = load_urdf(src)
    assert model.parameter("joint3.origin.x") == 0.0
    values = {"joint3.origin.x": 0.051, "joint3.offset": 0.001, "joint2.offset": 0.02}
    out = tmp_path / "arm4_description" / "urdf" / "moved.urdf"
    changes = rewrite_chain_urdf(src, values, out)
    assert ("joint3", "xyz", "", "0.052 0 0") in changes                # the prismatic offset moves it along x
    _check_urdf(out)
    Q = random_q(model, 50, 21)
    assert np.abs(load_urdf(out).fk(Q) - model.with_parameters(values).fk(Q)).max() < 1e-12
