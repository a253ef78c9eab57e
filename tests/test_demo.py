"""A fast variant of ``armtwin demo`` (small grid, two targets): the correction loop works."""

from __future__ import annotations

import json

import numpy as np
import pytest

from armtwin.cli import main


@pytest.fixture(scope="module")
def demo_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    code = main(["demo", "--bins", "21", "--targets", "2", "--no-cache", "--out", str(out), "--json"])
    assert code == 0
    report = json.loads((out / "report.json").read_text())
    return out, report


def test_after_correction_every_target_is_hit_within_the_grid_resolution(demo_report):
    _, r = demo_report
    before, after = np.array(r["tcp_error_before_m"]), np.array(r["tcp_error_after_m"])
    assert len(before) == len(after) == 2
    assert np.all(after < r["grid_resolution_m"])
    assert after.max() * 5 <= before.min()


def test_identified_lengths_are_within_2mm_of_the_true_ones(demo_report):
    _, r = demo_report
    assert r["measurement_noise_m"] == 0.001
    for k, true in r["true"].items():
        assert abs(r["identified"][k] - true) < 0.002, k
        assert r["std"][k] > 0
    assert any(abs(r["twin_initial"][k] - r["true"][k]) > 0.01 for k in r["true"])


def test_report_and_files(demo_report):
    out, r = demo_report
    for key in ("robot", "true", "twin_initial", "identified", "std", "tcp_error_before_m",
                "tcp_error_after_m", "grid_resolution_m", "seconds", "explanation"):
        assert key in r
    assert r["explanation"]["n_samples"] == 10
    assert max(r["explanation"]["avg_dev_m"].values()) < 1e-5
    for name in ("twin-corrected.urdf", "twin-corrected.toml", "measurements.csv", "before-after.png"):
        assert (out / name).stat().st_size > 0
    from armtwin.urdf import load_params

    corrected = load_params(str(out / "twin-corrected.toml"))
    assert corrected.lengths == pytest.approx(r["identified"], abs=1e-12)


def test_demo_view_draws_the_twin_over_the_true_arm(tmp_path, monkeypatch):
    """--view: the view's robot is the true arm; the twin before/after are overlays."""
    import armtwin.view.demo as loop_mod

    seen = {}
    original = loop_mod.DemoView.close

    def close_and_record(self):
        h = self.view.server.scene.get_handle_by_name
        seen["before"] = h("/overlay/before/visual")
        seen["after"] = h("/overlay/after/visual")
        seen["target"] = h("/points/target_1/marker")
        seen["runs"] = self.runs
        original(self)

    monkeypatch.setattr(loop_mod.DemoView, "close", close_and_record)
    code = main(["demo", "--bins", "21", "--targets", "1", "--no-cache", "--out", str(tmp_path),
                 "--view", "--view-hold", "0"])
    assert code == 0
    assert seen["runs"] == 2
    assert seen["after"].visible and not seen["before"].visible
    assert seen["target"] is not None


def test_the_corrected_set_carries_the_identified_uncertainty(demo_report):
    """The report counts path states uncertain under the prior and under the identified
    covariance; the corrected parameter set stores that covariance."""
    out, r = demo_report
    u = r["uncertain_path_states"]
    b, a = u["before"], u["after"]
    assert b["samples"] == a["samples"] == 16 and b["states"] > 0 and a["states"] > 0
    assert a["uncertain"] <= b["uncertain"]
    assert max(a["std_m"].values()) * 10 < max(b["std_m"].values())
    from armtwin.urdf import load_params

    corrected = load_params(str(out / "twin-corrected.toml"))
    assert corrected.uncertainty is not None
    assert corrected.uncertainty.std == pytest.approx(r["std"], rel=1e-9)
    assert a["std_m"] == pytest.approx(r["std"], rel=1e-9)
