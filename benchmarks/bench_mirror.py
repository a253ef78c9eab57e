"""Mirror loop benchmark: 100 Hz sustained with the sim backend.

Prints the achieved rate, p50/p99 cycle work time, the twin-update share of a cycle, the
share of the 10 ms budget used at p99, and ratios against a baseline measured in the same run
(the bare ``backend.read()`` loop without twin or log), and the cost of writing an MCAP file and
serving Foxglove live beside the CSV log (their encoding threads share the interpreter). Run: ``python benchmarks/bench_mirror.py``
(``--seconds S`` for a longer run).
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from armtwin.bridge import SimBackend, mirror
from armtwin.twin import Twin, load_scene
from armtwin.urdf import load_robot


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--robot", default="hebi-rrr")
    a = ap.parse_args()
    ps = load_robot(a.robot)
    scene = load_scene("default", family=ps.family.name)

    # baseline: the bare read loop (virtual clock, no twin, no log)
    base = SimBackend(ps, scene, realtime=False, feedback_noise=0.001, seed=0)
    base.connect()
    n = 5000
    t = []
    for _ in range(n):
        w0 = time.perf_counter()
        base.read()
        t.append(time.perf_counter() - w0)
        base.sleep(0.01)
    base_p50 = float(np.percentile(t, 50))
    base.close()

    with Twin(ps, scene) as twin, tempfile.TemporaryDirectory() as tmp:
        # unpaced throughput (virtual clock), with log
        sim = SimBackend(ps, scene, realtime=False, feedback_noise=0.001, seed=0)
        sim.connect()
        sim.write([1.0, 0.8, -0.5])
        w0 = time.perf_counter()
        fast = mirror(sim, twin, rate_hz=100, max_samples=n, log_path=Path(tmp) / "fast.csv").summary()
        fast_rate = n / (time.perf_counter() - w0)
        sim.close()

        # 100 Hz sustained in real time, with a CSV log
        sim = SimBackend(ps, scene, realtime=True, feedback_noise=0.001, seed=0)
        sim.connect()
        sim.write([1.0, 0.8, -0.5])
        s = mirror(sim, twin, rate_hz=100, duration_s=a.seconds, log_path=Path(tmp) / "rt.csv").summary()
        sim.close()

        # the same with a CSV log, an MCAP file and the live Foxglove server at once (armtwin[ros])
        from armtwin.bridge.feed import stream_bus

        sim = SimBackend(ps, scene, realtime=True, feedback_noise=0.001, seed=0)
        sim.connect()
        sim.write([1.0, 0.8, -0.5])
        bus = stream_bus([Path(tmp) / "all.csv", Path(tmp) / "all.mcap"], foxglove_port=0)
        m = mirror(sim, twin, rate_hz=100, duration_s=a.seconds, bus=bus).summary()
        sim.close()
        mcap_kb = (Path(tmp) / "all.mcap").stat().st_size / 1024

    print(f"mirror {a.robot} with the sim backend and the default scene, CSV log")
    print(f"  real time, {a.seconds:.0f} s at 100 Hz: achieved {s['rate_hz']:.2f} Hz, {s['samples']} samples, "
          f"overruns {s['overruns']}, log drops {s['dropped']}")
    print(f"  cycle work time p50 {s['cycle_p50_ms']:.3f} ms, p99 {s['cycle_p99_ms']:.3f} ms "
          f"(p99 uses {s['cycle_p99_ms'] / 10.0:.1%} of the 10 ms budget)")
    print(f"  twin update (set_q + TCP + collision) share of the work: {s['twin_share']:.1%}")
    print(f"  baseline bare backend.read(): p50 {base_p50 * 1e3:.4f} ms; mirror cycle p50 / baseline = "
          f"{s['cycle_p50_ms'] / 1e3 / base_p50:.1f}x")
    print(f"  unpaced (virtual clock): {fast_rate:.0f} cycles/s = {fast_rate / 100:.0f}x the 100 Hz target; "
          f"p50 {fast['cycle_p50_ms']:.3f} ms")
    print(f"  CSV + MCAP + live Foxglove server: achieved {m['rate_hz']:.2f} Hz, overruns {m['overruns']}, drops "
          f"{m['drops']}; cycle p50 {m['cycle_p50_ms']:.3f} ms ({m['cycle_p50_ms'] / s['cycle_p50_ms']:.2f}x CSV "
          f"only), p99 {m['cycle_p99_ms']:.3f} ms ({m['cycle_p99_ms'] / s['cycle_p99_ms']:.2f}x); MCAP "
          f"{mcap_kb / a.seconds:.0f} KiB/s")


if __name__ == "__main__":
    main()
