"""The online estimator: the cost of one sample against a batch refit, and how far behind a
drifting length it runs with forgetting.

1. Cost: one :meth:`OnlineEstimator.add` (gate, QR update, solve, covariance, condition number)
   against the baseline of refitting ``identify(..., method="lstsq")`` on every observation so
   far, the same answer (tests/test_identify_online.py), at N observations, in the same run.
2. Drift: the issue's ``l3=+0.001/60`` (1 mm per minute) on random poses within the limits, one
   TCP sample (1 mm noise) every 0.1 s for ``--seconds``; the lag is the mean of
   ``(true - estimate) / rate`` after the first third, against the theory ``λ/(1-λ) · 0.1 s``;
   the error is the RMS of ``estimate - truth``; without forgetting it only grows.

Run: ``python benchmarks/bench_online.py`` (``--robot makeblock-rrp``, ``--seconds 600``,
``--forget 0.99 0.995 0.998``).
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from armtwin.identify import OnlineEstimator, identify, regressor_for
from armtwin.urdf import load_robot


def cost(ps, sizes: list[int]) -> None:
    reg = regressor_for(ps.family)
    rng = np.random.default_rng(0)
    n = max(sizes)
    q = rng.uniform(ps.lower, ps.upper, (n, 3))
    tcp = reg.tcp(q, ps.p) + rng.normal(0.0, 1e-3, (n, 3))
    zero_x = float(reg.tcp(np.zeros(3), ps.p)[0])
    est = OnlineEstimator(reg, zero_x=zero_x)
    per = []
    done = 0
    print(f"{ps.name}: one online sample against a batch lstsq refit of all N observations (same run)")
    print(f"{'N':>8} {'online us':>10} {'refit us':>10} {'refit / online':>15}")
    for size in sorted(sizes):
        t0 = time.perf_counter()
        for k in range(done, size):
            est.add(q[k], tcp[k], 0.001, t=float(k))
        per.append((time.perf_counter() - t0) / (size - done))
        done = size
        reps = max(1, 2000 // size)
        t0 = time.perf_counter()
        res = identify(ps.family, q[:size], tcp[:size], zero_x=zero_x, sigma=0.001)
        for _ in range(reps - 1):
            res = identify(ps.family, q[:size], tcp[:size], zero_x=zero_x, sigma=0.001)
        refit = (time.perf_counter() - t0) / reps
        p = est.p
        assert p is not None and np.allclose(p, res.p, rtol=1e-9, atol=0)
        print(f"{size:>8,} {per[-1] * 1e6:>10.0f} {refit * 1e6:>10.0f} {refit / per[-1]:>15.1f}")


def drift(ps, forgets: list[float], seconds: float) -> None:
    reg = regressor_for(ps.family)
    j = ps.family.param_names.index("l3")
    dt, rate = 0.1, 0.001 / 60
    n = int(round(seconds / dt))
    rng = np.random.default_rng(1)
    q = rng.uniform(ps.lower, ps.upper, (n, 3))
    t = np.arange(n) * dt
    truth = ps.p[j] + rate * t
    P = np.tile(ps.p, (n, 1))
    P[:, j] = truth
    tcp = np.einsum("nij,nj->ni", reg.Y(q), P) + reg.c(q) + rng.normal(0.0, 1e-3, (n, 3))
    steady = slice(n // 3, None)
    print(f"\n{ps.name}: l3 drifting by +1 mm per 60 s, one TCP sample (1 mm noise) per {dt} s, {seconds:g} s")
    print(f"{'forget':>7} {'memory s':>9} {'lag s':>7} {'theory s':>9} {'rms err mm':>11} {'mean std mm':>12}")
    for lam in [*forgets, 1.0]:
        est = OnlineEstimator(reg, forget=lam)
        got, std = np.full(n, np.nan), np.full(n, np.nan)
        for k in range(n):
            u = est.add(q[k], tcp[k], 0.001, t[k])
            if u.p is not None and u.std is not None:
                got[k], std[k] = u.p[j], u.std[j]
        lag = float(np.mean(truth[steady] - got[steady]) / rate)
        err = float(np.sqrt(np.mean((got[steady] - truth[steady]) ** 2)))
        theory = lam / (1 - lam) * dt if lam < 1 else float("inf")
        memory = dt / (1 - lam) if lam < 1 else float("inf")
        print(f"{lam:>7g} {memory:>9.1f} {lag:>7.1f} {theory:>9.1f} {err * 1000:>11.3f} {np.mean(std[steady]) * 1000:>12.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--robot", default="hebi-rrr")
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 1000, 10_000])
    ap.add_argument("--forget", type=float, nargs="+", default=[0.99, 0.995, 0.998])
    ap.add_argument("--seconds", type=float, default=600.0)
    a = ap.parse_args()
    ps = load_robot(a.robot)
    cost(ps, a.sizes)
    drift(ps, a.forget, a.seconds)


if __name__ == "__main__":
    main()
