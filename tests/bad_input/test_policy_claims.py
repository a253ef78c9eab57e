"""Class 4 (claims of "free"): a policy file trained with ``--samples`` holds collision
probabilities and the robust plan's outcomes; an edit that makes either call a colliding state or
move free is refused on load by every reader (``run``, ``execute``, ``view``, ``explain``), and
the view's risk colour is 1 wherever the nominal table collides.

A policy whose outcomes were edited to "neutral" where its own table collides once loaded, and its
probability arrays could be zeroed without a word; both robots."""

from __future__ import annotations

import json

import numpy as np
import pytest

from armtwin.rl import load_policy
from armtwin.rl.planners import FAILURE, NEUTRAL
from _npz import edited_npz

TRAIN = {
    "hebi-rrr": ["hebi-rrr", "--goal", "0.3", "0", "0.2", "--tolerance", "0.15"],
    "makeblock-rrp": ["makeblock-rrp", "--goal", "0.15", "-0.06", "-0.1", "--tolerance", "0.05"],
}
STD = ["--set", "uncertainty.std.l2=0.003", "--set", "uncertainty.std.l3=0.003"]


@pytest.fixture(scope="module", params=sorted(TRAIN))
def sampled(request, tmp_path_factory):
    from armtwin.cli import main

    out = tmp_path_factory.mktemp("claims") / "robust.npz"
    assert main(["train", *TRAIN[request.param], "--bins", "8", *STD, "--samples", "3", "--workers", "1",
                 "--no-cache", "-o", str(out)]) == 0
    with np.load(out) as z:
        return out, {k: z[k] for k in z.files}


def _write(path, data, **changes):
    return edited_npz(data, path, **changes)


def _edits(data):
    cp, mp, out = data["collision_probability"], data["motion_collision_probability"], data["outcome"]
    meta = json.loads(str(data["meta"]))
    meta["uncertainty"]["robust"] = 0.99
    return {
        "outcome frees the collisions": (dict(outcome=np.where(out == FAILURE, NEUTRAL, out).astype(np.int8)),
                                         "colliding moves free"),
        "probabilities zeroed": (dict(collision_probability=np.zeros_like(cp), motion_collision_probability=np.zeros_like(mp)),
                                 "differs in"),
        "robust threshold raised": (dict(meta=np.array(json.dumps(meta))), "differs in"),
        "outcome dropped": (dict(outcome=None), "differs in"),
        "a NaN probability": (dict(collision_probability=np.where(np.arange(cp.size) == 5, np.nan, cp).astype(np.float32)),
                              "outside 0..1"),
        "a probability of 1.5": (dict(motion_collision_probability=(mp + 1.5).astype(np.float32)), "outside 0..1"),
        "integers": (dict(collision_probability=cp.astype(np.int8)), "expected floats"),
        "transposed": (dict(motion_collision_probability=np.ascontiguousarray(mp.T)), "of shape (512, 6)"),
        "only one array": (dict(motion_collision_probability=None), "both arrays"),
    }


def test_an_edited_claim_of_free_is_refused_by_every_reader(sampled, cli, tmp_path):
    path, data = sampled
    pf = load_policy(path)
    freed_by_plan = (pf.outcome == FAILURE) & (pf.table.failure_mask() == 0)
    assert freed_by_plan.any()                  # the robust plan avoids moves the nominal table allows
    readers = [["run", "{}"], ["execute", "{}", "--backend", "sim", "--fast"], ["explain", "{}", "--samples", "4"],
               ["view", pf.ps.name, "--policy", "{}", "--duration", "0.1"]]
    for i, (name, (changes, needle)) in enumerate(_edits(data).items()):
        bad = _write(tmp_path / f"bad{i}.npz", data, **changes)
        for argv in readers if i == 0 else readers[:1]:
            _, err = cli(*[a.format(bad) for a in argv])
            assert "damaged policy file" in err and needle in err, (name, argv, err)


def test_the_risk_colour_is_one_where_the_nominal_table_collides(sampled, tmp_path):
    """Probabilities of 0 at states the nominal table says collide change no plan (the robust
    table collides there anyway), so such a file loads; the view still colours them 1."""
    from armtwin.workflows.risk import plan_risk

    path, data = sampled
    pf = load_policy(path)
    zeroed = np.where(pf.collides, np.float32(0.0), data["collision_probability"]).astype(np.float32)
    pf = load_policy(_write(tmp_path / "zeroed.npz", data, collision_probability=zeroed))
    risk = plan_risk(pf)
    assert risk is not None and pf.collision_probability is not None
    rows = np.arange(pf.grid.n_states)
    nominal = pf.collides | pf.table.failure_mask()[rows, pf.policy.astype(np.int64)]
    assert pf.collides.any() and np.all(risk[nominal] == 1.0)
    assert np.all(risk >= pf.collision_probability)
