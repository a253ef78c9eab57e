"""Run a joint path on the arm through the safety layer, mirroring while it moves, and report
the final measured joints and TCP against the plan."""
from __future__ import annotations

from typing import Any, Callable

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike


@dataclass
class ExecuteReport:
    """Outcome of :func:`execute_path` (SI units)."""

    final_q: np.ndarray            # measured joints at the end
    planned_q: np.ndarray          # the path's last joint state
    final_tcp_twin: np.ndarray     # twin TCP of the measured joints
    planned_tcp: np.ndarray        # twin TCP of the planned final joints
    measured_tcp: np.ndarray | None  # an external TCP measurement (sim: noisy ground truth)
    tcp_error: float               # |final_tcp_twin - planned_tcp| (m)
    measured_tcp_error: float | None  # |measured_tcp - planned_tcp| (m)
    max_tracking_error: np.ndarray  # per joint, max |measured - commanded| over the run
    rms_tracking_error: np.ndarray  # per joint
    cycles: int
    duration_s: float

    def to_dict(self) -> dict:
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in asdict(self).items()}


def execute_path(arm: Any, path_q: ArrayLike, *, settle_tol: "float | np.ndarray" = 0.01, timeout_s: float | None = None,
                 measure_tcp: Callable[[], np.ndarray] | None = None, on_sample: Callable[..., Any] | None = None) -> ExecuteReport:
    """Follow ``path_q`` (N, nq) with ``arm`` (a :class:`SafeArm`); ``measure_tcp()`` (optional)
    gives an external TCP measurement at the end; ``on_sample(state, q_cmd)`` sees every cycle
    (e.g. a mirror :class:`Sampler`). Faults propagate as ``BridgeFault`` after the arm stopped."""
    path = np.asarray(path_q, dtype=float)
    errs = []
    previous = arm.on_state

    def on_state(state, q_cmd):
        if state.valid:
            errs.append(np.abs(state.q - q_cmd))
        if on_sample is not None:
            on_sample(state, q_cmd)
        if previous is not None:
            previous(state, q_cmd)

    arm.on_state = on_state
    t0 = arm.backend.clock()
    try:
        final = arm.follow(path, settle_tol=settle_tol, timeout_s=timeout_s)
    finally:
        arm.on_state = previous
    duration = arm.backend.clock() - t0
    twin, ps = arm.twin, arm.twin.params
    final_q = np.asarray(final.q, dtype=float)
    final_tcp = twin.tcp(np.clip(final_q, ps.lower, ps.upper))
    planned_tcp = twin.tcp(arm.sanitize(path[-1]))
    measured = None if measure_tcp is None else np.asarray(measure_tcp(), dtype=float)
    e = np.asarray(errs) if errs else np.zeros((1, path.shape[1]))
    return ExecuteReport(
        final_q=final_q, planned_q=path[-1].copy(), final_tcp_twin=final_tcp, planned_tcp=planned_tcp,
        measured_tcp=measured, tcp_error=float(np.linalg.norm(final_tcp - planned_tcp)),
        measured_tcp_error=None if measured is None else float(np.linalg.norm(measured - planned_tcp)),
        max_tracking_error=e.max(axis=0), rms_tracking_error=np.sqrt(np.mean(e ** 2, axis=0)),
        cycles=len(errs), duration_s=float(duration))
