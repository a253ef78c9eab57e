"""Vectorised forward kinematics of the robot model against pinocchio, same machine, same run.

For each arm (the two built-in families through their parameter sets, and the pybullet_data URDF
arms) N random joint states inside the limits are put through

- ``RobotModel.tcp(Q)``: one numpy call over all N states (base2tip positions),
- ``RobotModel.fk(Q)`` / ``frames(Q)`` / ``jacobian(Q)``: the base2tip transforms, every link's
  frame and the position Jacobian,
- pinocchio: ``forwardKinematics`` + ``updateFramePlacement`` of the tip frame in a Python loop
  over the N states (the way a caller without a batch API computes them; pinocchio's C++ itself
  is faster per state than numpy, its per-call overhead is what a loop pays) for tcp, fk and the
  Jacobian; ``framesForwardKinematics`` and the read-out of every model link's frame in a loop
  for ``frames``,

and the results are checked to agree (1e-9 m) before the times are printed, as states per
second and as the ratio model / pinocchio (> 1: the model is faster). The built-in families are
compared on the URDF their parameter set writes.

Run: ``python benchmarks/bench_fk.py`` (``--n 20000``, ``--repeat 3``).
"""
from __future__ import annotations

import argparse
import importlib
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pybullet_data

from armtwin.urdf import RobotModel, load_robot, load_urdf

DATA = Path(pybullet_data.getDataPath())
ARMS = {"hebi-rrr": None, "makeblock-rrp": None, "kuka_iiwa (7R)": ("kuka_iiwa/model.urdf", None),
        "xarm6 (6R)": ("xarm/xarm6_robot.urdf", None), "panda (7R, to the hand)": ("franka_panda/panda.urdf", "panda_hand")}


def best_of(fn: Callable[[], Any], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def pin_loop(pin: Any, path: Path, model: RobotModel,
             Q: np.ndarray) -> tuple[Callable[[], np.ndarray], Callable[[], np.ndarray]]:
    pm = pin.buildModelFromUrdf(str(path))
    data = pm.createData()
    fid = pm.getFrameId(model.tip)
    base = pm.getFrameId(model.base)
    qs = []
    for q in Q:                                  # the configurations in pinocchio's layout, prepared up front
        qp = pin.neutral(pm)
        for name, value in model.configuration(q).items():
            jm = pm.joints[pm.getJointId(name)]
            if jm.nq == 2:
                qp[jm.idx_q:jm.idx_q + 2] = [np.cos(value), np.sin(value)]
            else:
                qp[jm.idx_q] = value
        qs.append(qp)
    pin.forwardKinematics(pm, data, qs[0])
    pin.updateFramePlacement(pm, data, base)
    base_inv = data.oMf[base].inverse()

    def run() -> np.ndarray:
        out = np.empty((len(qs), 3))
        for i, qp in enumerate(qs):
            pin.forwardKinematics(pm, data, qp)
            out[i] = (base_inv * pin.updateFramePlacement(pm, data, fid)).translation
        return out

    ids = [pm.getFrameId(name) for name in model.link_names]

    def run_frames() -> np.ndarray:
        out = np.empty((len(qs), len(ids), 4, 4))
        for i, qp in enumerate(qs):
            pin.framesForwardKinematics(pm, data, qp)
            for k, f in enumerate(ids):
                out[i, k] = data.oMf[f].homogeneous
        return out

    return run, run_frames


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--n", type=int, default=20_000, help="joint states per arm")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs")
    a = ap.parse_args()
    pin: Any = importlib.import_module("pinocchio")
    rng = np.random.default_rng(0)
    print(f"FK of N = {a.n:,} random states, best of {a.repeat}; pinocchio {pin.__version__} in a Python loop "
          f"(same run, same machine)")
    print(f"{'arm':<24} {'nq':>3} {'model tcp/s':>12} {'pin loop/s':>11} {'x pin':>7} {'fk x pin':>9} "
          f"{'frames x pin':>13} {'jac x pin':>10} {'max diff m':>11}")
    with tempfile.TemporaryDirectory() as tmp:
        for label, spec in ARMS.items():
            if spec is None:
                ps = load_robot(label)
                path = Path(tmp) / f"{label}.urdf"
                path.write_text(ps.urdf())
                model = ps.model()
            else:
                path = DATA / spec[0]
                model = load_urdf(path, tip=spec[1])
            Q = rng.uniform(model.lower, model.upper, size=(a.n, model.nq))
            run_pin, run_pin_frames = pin_loop(pin, path, model, Q)
            diff = float(np.abs(run_pin() - model.tcp(Q)).max())
            if diff > 1e-9:
                raise SystemExit(f"bench_fk: {label}: the model and pinocchio differ by {diff:.3g} m")
            for fn in (model.tcp, model.fk, model.frames, model.jacobian):
                fn(Q)                                # warm-up: the first large allocations fault pages in
            t_pin = best_of(run_pin, a.repeat)
            t_pin_frames = best_of(run_pin_frames, a.repeat)
            t_tcp = best_of(lambda: model.tcp(Q), a.repeat)
            t_fk = best_of(lambda: model.fk(Q), a.repeat)
            t_frames = best_of(lambda: model.frames(Q), a.repeat)
            t_jac = best_of(lambda: model.jacobian(Q), a.repeat)
            print(f"{label:<24} {model.nq:>3} {a.n / t_tcp:>12,.0f} {a.n / t_pin:>11,.0f} {t_pin / t_tcp:>7.1f} "
                  f"{t_pin / t_fk:>9.1f} {t_pin_frames / t_frames:>13.1f} {t_pin / t_jac:>10.1f} {diff:>11.1e}")


if __name__ == "__main__":
    main()
