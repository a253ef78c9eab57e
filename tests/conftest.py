"""Shared fixtures: one session-scoped PyBullet DIRECT client, twins built on it, markers."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import settings

# Property tests draw the same examples on every run (a failing CI run can be re-run and a passing
# one does not fail by luck the next time); HYPOTHESIS_PROFILE=explore draws new ones each run.
settings.register_profile("armtwin", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "armtwin"))


def pytest_configure(config):
    """Transition-table caches go to a folder of this run, never into the user's ~/.cache
    (set before collection, so module-level code and subprocesses see it too)."""
    import os
    import tempfile

    if "ARMTWIN_TEST_CACHE" not in os.environ:
        os.environ["ARMTWIN_TEST_CACHE"] = tempfile.mkdtemp(prefix="armtwin-test-cache-")
        config._armtwin_cache = os.environ["ARMTWIN_TEST_CACHE"]
    os.environ["XDG_CACHE_HOME"] = os.environ["ARMTWIN_TEST_CACHE"]


def pytest_unconfigure(config):
    import shutil

    folder = getattr(config, "_armtwin_cache", None)
    if folder:
        shutil.rmtree(folder, ignore_errors=True)


def pytest_addoption(parser):
    parser.addoption("--hardware", action="store_true", default=False,
                     help="run tests marked 'hardware' (a real arm must be attached)")


#: the slowest tests of other files (tens of seconds each on 2 cores), marked ``slow`` here in one
#: place: ``pytest -m "not slow"`` leaves them out, CI runs them. ``file::test`` (every
#: parametrisation); tests/test_layout.py checks that each still names a test.
SLOW_TESTS = (
    "test_cli_uncertainty.py::test_explain_counts_uncertain_path_states",
    "test_cli_uncertainty.py::test_two_local_workers_write_the_serial_file",
    "test_demo_defaults.py::test_the_default_demo_corrects_the_twin",
    "test_demo.py::test_after_correction_every_target_is_hit_within_the_grid_resolution",
    "test_demo.py::test_identified_lengths_are_within_2mm_of_the_true_ones",
    "test_demo.py::test_report_and_files",
    "test_demo.py::test_the_corrected_set_carries_the_identified_uncertainty",
    "test_demo.py::test_demo_view_draws_the_twin_over_the_true_arm",
    "test_workflows_pick_place.py::test_pick_place_in_the_twin_and_on_the_simulated_arm",
    "test_workflows_calibration.py::test_explain_warns_when_zero_x_contradicts_the_poses",
    "test_cli_cluster.py::test_train_with_samples_on_the_cluster_writes_the_serial_file",
    "test_cli_cluster.py::test_one_large_fill_is_spread_over_the_cluster_in_slabs",
    "test_rl_cluster.py::test_a_worker_killed_mid_fill_is_retried",
    "test_rl_cluster.py::test_two_local_workers_give_the_serial_arrays",
    "test_rl_uncertainty.py::test_a_fill_in_slabs_equals_the_whole_fill",
    "test_rl_uncertainty.py::test_far_states_are_0_deep_ones_1_and_one_sigma_between",
    "test_fill_generic.py::test_free_states_next_to_the_makeblock_block_keep_their_free_moves",   # 200 examples
)


def pytest_collection_modifyitems(config, items):
    slow = pytest.mark.slow
    for item in items:
        if f"{item.path.name}::{getattr(item, 'originalname', item.name)}" in SLOW_TESTS:
            item.add_marker(slow)
    if config.getoption("--hardware"):
        return
    skip = pytest.mark.skip(reason="needs a real arm: run with pytest --hardware")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="session")
def bullet_client():
    """One PyBullet DIRECT client for the whole test session."""
    from armtwin.twin import disconnect_client, new_direct_client

    cid = new_direct_client()
    yield cid
    disconnect_client(cid)


@pytest.fixture
def make_twin(bullet_client):
    """Factory: ``make_twin(ps, scene=None)`` builds a Twin on the session client.

    The client holds one twin at a time: building a new one resets the simulation.
    """
    from armtwin.twin import Twin

    def factory(ps, scene=None, **kw):
        return Twin(ps, scene, client=bullet_client, **kw)

    return factory


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
