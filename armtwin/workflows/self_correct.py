"""The twin corrects itself while the arm works (``mirror``, ``execute`` and ``pick-place`` with
``--correct``; ``demo --online``).

:class:`SelfCorrector` sits in the control loop. Every cycle (the mirror loop's ``on_cycle``, the
safety layer's ``on_state``) hands it the joint sample (:meth:`SelfCorrector.step`), which

1. pairs it with the TCP source's samples (:class:`~armtwin.bridge.correcting.TcpFeed`) and folds
   every matched one into the :class:`~armtwin.identify.OnlineEstimator` (outliers gated, counted,
   never absorbed; a sample without a standard error gets ``default_sigma``);
2. every ``check_every_s`` of the arm's clock asks whether the estimate has left the twin's values
   by more than ``swap_sigmas`` (Mahalanobis, as normal sigmas) and by more than ``swap_tcp_m`` of
   TCP over a lattice of collision-free joint states (:meth:`~armtwin.identify.OnlineEstimator.moved`),
   with the information well conditioned (its condition number at most ``poor_condition``) and
   the estimate's own TCP standard error over that lattice (:func:`tcp_std`) below the change, so
   the new twin is expected nearer the truth than the old one (an early estimate of a few poses
   is far from the twin, and far from the truth too). Then a background thread writes the next
   numbered parameter set and URDF (``ROBOT-corrected-K.toml`` / ``.urdf`` in ``out_dir``: K the
   first number free for both, never over an existing file, each written atomically), builds the
   new twins and offers them to the loop's :class:`~armtwin.bridge.correcting.TwinSwap` slots
   (a URDF robot: its chain's identifiable origin translations are estimated,
   :class:`~armtwin.workflows.chain_correct.ChainAffine`;
   the corrected twin is the URDF with them rewritten, mesh paths absolute, and a robot TOML
   naming it with the robot's limits, mapping and home);
3. commits an offered twin at this cycle boundary (so every verdict of a cycle comes from one
   loaded twin, and the old one stays in use until the new one is loaded), then refills the
   planner's tables for it in the background (:class:`~armtwin.workflows.refill.Refiller`: the
   Dask cluster where configured, else a worker process);
4. while the information is poor (not identifiable, or its condition number above
   ``poor_condition``) it suggests the most informative next pose among the candidates
   (:meth:`~armtwin.identify.OnlineEstimator.next_pose`; collision-free lattice states, or what
   the planner reaches from where the arm stands: :meth:`SelfCorrector.set_candidates`);
5. publishes the estimate on the stream bus (:class:`~armtwin.bridge.stream.Estimate`: MCAP and live
   ``/armtwin/estimate``) and keeps its history (:attr:`SelfCorrector.history`).

On a virtual clock (``wait=True``) the loop waits at the cycle boundary for the background work
it started, so a run is reproducible; on a real clock it never waits.
"""
from __future__ import annotations

import math
import os
import queue
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from armtwin.errors import ArmtwinError

if TYPE_CHECKING:
    from .chain_correct import ChainAffine

#: the most joint states of a URDF robot's lattice (its bins per joint shrink to fit)
MAX_LATTICE = 4096

__all__ = ["CorrectOptions", "SelfCorrector", "tcp_std", "write_new"]


@dataclass
class CorrectOptions:
    """How the twin corrects itself (SI units; see the module docstring)."""

    forget: float = 1.0
    gate_sigmas: float = 5.0
    swap_sigmas: float = 3.0
    swap_tcp_m: float = 0.001
    default_sigma: float = 0.001
    check_every_s: float = 0.5
    publish_every_s: float = 0.1
    history_every_s: float = 0.1
    poor_condition: float = 1000.0
    lattice_bins: int = 5
    out_dir: str | os.PathLike = "."
    prefix: str | None = None
    wait: bool = False
    cache_dir: Any = None

    def check(self) -> "CorrectOptions":
        def bad(what: str, got, expected: str):
            raise ArmtwinError(f"{what} must be {expected}; got {got}")

        if not 0.5 <= float(self.forget) <= 1.0:
            bad("--forget", self.forget, "in [0.5, 1] (1: no forgetting; 0.99: a memory of 100 samples)")
        for what, v in (("--gate", self.gate_sigmas), ("--swap-sigmas", self.swap_sigmas),
                        ("the swap threshold in mm", self.swap_tcp_m), ("--tcp-sigma", self.default_sigma),
                        ("the check interval", self.check_every_s)):
            if not (math.isfinite(float(v)) and float(v) > 0):
                bad(what, v, "a finite number > 0")
        if not 0 < float(self.default_sigma) <= 1.0:
            bad("--tcp-sigma", self.default_sigma, "in (0, 1] m")
        folder = Path(self.out_dir)
        if not folder.is_dir():
            bad("the folder for corrected parameter sets", str(folder), "an existing folder")
        if not os.access(folder, os.W_OK):
            bad("the folder for corrected parameter sets", str(folder), "a folder this user can write to")
        return self


def write_new(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically, never over an existing file (FileExistsError)."""
    from armtwin.io import atomic_write

    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.new")
    atomic_write(tmp, text)
    try:
        os.link(tmp, path)            # fails when path exists: no file is ever replaced
    finally:
        os.unlink(tmp)


@dataclass
class _Built:
    version: int
    ps: Any
    urdf_text: str
    toml_path: Path
    urdf_path: Path
    p: np.ndarray
    std: np.ndarray
    moved_sigmas: float
    tcp_effect_m: float
    t: float


class SelfCorrector:
    """The twin's online correction in a control loop (module docstring).

    ``ps``: the user's parameter set (the twin in use at first); ``scene``; ``source``: a TCP
    source (:func:`armtwin.bridge.open_tcp_source`); ``matcher``: a
    :class:`~armtwin.bridge.TcpMatcher`; ``bus``: where estimates go; ``client``: a Dask client for
    the refills; ``log(text)``: one line per event (a swap, a suggestion).
    """

    def __init__(self, ps, scene, source, *, options: CorrectOptions | None = None, matcher=None, bus=None,
                 client=None, log: Callable[[str], None] | None = None):
        from armtwin.bridge.correcting import TcpFeed
        from armtwin.identify import OnlineEstimator, regressor_for
        from armtwin.urdf import UrdfRobot

        from .chain_correct import chain_estimated
        from .refill import Refiller

        # what the background thread needs, imported here: an import there would hold the
        # interpreter (and the control loop) for a second
        import lxml.etree  # noqa: F401
        import yourdfpy  # noqa: F401

        self.opts = (options or CorrectOptions()).check()
        self.ps0 = ps
        self.scene = scene
        #: the robot family (None: a URDF robot, whose estimate is :attr:`chain`'s origin translations)
        self.family = getattr(ps, "family", None)
        self.chain: "ChainAffine | None" = None
        self.identifiability = None
        if self.family is not None:
            affine: Any = regressor_for(self.family)
            ref = np.asarray(ps.p, dtype=float)
        elif isinstance(ps, UrdfRobot):
            self.chain, self.identifiability = chain_estimated(ps)
            affine, ref = self.chain, self.chain.p0
        else:
            raise ArmtwinError(f"the twin corrects a robot family's parameter set or a URDF robot; got {ps!r}")
        self.names = tuple(affine.param_names)
        self.est = OnlineEstimator(affine, forget=self.opts.forget, gate_sigmas=self.opts.gate_sigmas)
        self.feed = TcpFeed(source, matcher)
        self.bus = bus
        self.log = log or (lambda text: None)
        self.refiller = Refiller(client, self.opts.cache_dir)
        self.prefix = self.opts.prefix or f"{ps.name}-corrected"
        self.slots: list = []
        self.version = 0                       # of the twin in use
        self.twin_ps = ps
        #: the estimated quantities' values in the twin in use
        self.twin_p = ref.copy()
        self.built: dict[int, _Built] = {}
        self.swaps: list[dict] = []
        self.history: list[dict] = []
        self.suggestion: dict | None = None
        self.skipped: list[str] = []           # estimates that made no valid parameter set
        self.invalid = 0                       # observations the estimator refused (not finite)
        self.configurations: np.ndarray | None = None
        self.candidates: np.ndarray | None = None
        self.config_rows: np.ndarray | None = None
        self._candidate_rows: np.ndarray | None = None
        self.candidates_what = "collision-free lattice states"
        self.tables: dict[int, dict] = {}
        self.on_swap: list[Callable[[dict], None]] = []
        self.last_verdict = None
        self.tcp_std_m = math.nan
        #: :meth:`status_text` as of the last record (made on the control thread; any thread reads it)
        self.status_line = "estimate: no TCP samples yet"
        self.epoch: float | None = None
        self.t_last = math.nan
        self.cycles = 0
        self._ref_p = ref.copy()
        self._grids: list[tuple[Any, float | None]] = []
        self._last_check = self._last_pub = self._last_hist = -math.inf
        self._accepted_at_check = -1
        self._jobs: queue.Queue = queue.Queue()
        self._busy = False
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None
        self._closed = False

    # --- set-up ------------------------------------------------------------------------------------
    def attach(self, twin, *, close_retired: bool = False):
        """Wrap ``twin`` in a :class:`~armtwin.bridge.correcting.TwinSwap` the control loop uses
        instead (the first one attached is the safety layer's: its swap is checked against where
        the arm stands). Returns it."""
        from armtwin.bridge.correcting import TwinSwap
        from armtwin.identify import lattice

        swap = TwinSwap(twin, close_retired=close_retired)
        self.slots.append(swap)
        if self.configurations is None:
            bins = self.opts.lattice_bins
            while self.chain is not None and bins > 2 and bins ** self.ps0.nq > MAX_LATTICE:
                bins -= 1
            Q = lattice(self.ps0.lower, self.ps0.upper, bins)
            collides, _ = twin.check_batch(Q)
            self.configurations = Q[~collides] if (~collides).any() else Q
            self.config_rows = self._rows(self.configurations)
            if self.candidates is None:
                self.candidates, self._candidate_rows = self.configurations, self.config_rows
        return swap

    def set_candidates(self, candidates_q, what: str) -> None:
        """The joint states (M, nq) a suggested pose is chosen among (``what`` names them)."""
        Q = np.atleast_2d(np.asarray(candidates_q, dtype=float))
        if len(Q):
            self.candidates, self.candidates_what = Q, what
            self._candidate_rows = self._rows(Q)

    def _rows(self, Q: np.ndarray) -> np.ndarray:
        return self.chain.rows(Q) if self.chain is not None else self.est.effect_rows(Q)

    def request_tables(self, grid, held_radius: float | None = None) -> None:
        """Refill a table of ``grid`` (holding an object of ``held_radius``) for every new twin."""
        self._grids.append((grid, held_radius))

    def add_tables(self, version: int, tables: dict) -> None:
        """Tables (held radius -> Table) of twin ``version`` filled elsewhere (the first twin's)."""
        merged = dict(self.tables.get(version, {}))
        merged.update({_key(k): v for k, v in tables.items()})
        self.tables[version] = merged

    def table(self, version: int, held_radius: float | None = None):
        """The refilled table of twin ``version`` for ``held_radius``, or None while it fills."""
        return self.tables.get(version, {}).get(_key(held_radius))

    @property
    def building(self) -> bool:
        """Whether a corrected twin is being built (or its tables filled) in the background."""
        return bool(self._busy or not self._jobs.empty())

    @property
    def twin(self):
        """The safety layer's twin in use."""
        return self.slots[0].current

    # --- the control loop ---------------------------------------------------------------------------
    def step(self, state, t_unix: float | None = None) -> None:
        """One cycle: ``state`` a joint sample (``t`` on the arm's clock, ``q``, ``valid``);
        ``t_unix`` its time on the stream's time base (the mirror loop's sample time)."""
        if self._error is not None:
            error, self._error = self._error, None
            raise error
        t = float(state.t)
        if self.epoch is None:
            self.epoch = (float(t_unix) if t_unix is not None else time.time()) - t
        self.cycles += 1
        self.t_last = t
        for m in self.feed.step(state):
            self._observe(m)
        self._commit(state)
        if t - self._last_check >= self.opts.check_every_s:
            self._last_check = t
            self._check(t)
        if self.opts.wait and (self._busy or not self._jobs.empty()):
            self._settle(state)
        if t - self._last_hist >= self.opts.history_every_s:
            self._last_hist = t
            self._record(t)
        if self.bus is not None and t - self._last_pub >= self.opts.publish_every_s:
            self._last_pub = t
            self.publish(t)

    def on_state(self, state, q_cmd=None) -> None:
        """The safety layer's per-cycle callback (``SafeArm.on_state``)."""
        self.step(state)

    def _observe(self, m) -> None:
        sigma = m.sigma if m.sigma is not None else self.opts.default_sigma
        try:
            self.est.add(m.q, m.tcp, sigma, m.t)
        except ArmtwinError:
            self.invalid += 1

    def _check(self, t: float) -> None:
        est = self.est
        if est.rls.n_accepted == self._accepted_at_check:
            return
        self._accepted_at_check = est.rls.n_accepted
        assert self.config_rows is not None
        v = est.rls.moved(self._ref_p, self.config_rows, sigmas=self.opts.swap_sigmas, tcp_m=self.opts.swap_tcp_m)
        self.last_verdict = v
        p, cov = est.p, est.covariance
        self.tcp_std_m = math.nan if cov is None else tcp_std(self.config_rows, cov)
        # well conditioned: the information (the suggestion's threshold), and the estimate's own TCP
        # uncertainty below the change (the new twin is expected nearer the truth than the old one)
        well = est.condition_number <= self.opts.poor_condition and self.tcp_std_m < v.tcp_effect_m
        if v.moved and well and not self._busy and all(s.pending is None for s in self.slots):
            if p is not None and cov is not None:
                self._submit(self._build, p.copy(), cov.copy(), v.sigmas, v.tcp_effect_m, t)
        self._suggest(t)

    def _suggest(self, t: float) -> None:
        from armtwin.identify import NextPose

        est = self.est
        poor = not est.identifiable or est.condition_number > self.opts.poor_condition
        if not poor or self.candidates is None or self._candidate_rows is None:
            if self.suggestion is not None:
                self.log(f"the information is good now (condition number {est.condition_number:.3g})")
            self.suggestion = None
            return
        gains = est.rls.gains(self._candidate_rows, self.opts.default_sigma)
        index = int(np.argmax(gains))
        best = NextPose(index, float(gains[index]), gains)
        q = self.candidates[index]
        same = self.suggestion is not None and np.allclose(self.suggestion["q"], q)
        rank = est.rls.rank
        self.suggestion = {"t": t, "q": [float(v) for v in q], "gain": float(best.gain), "among": len(self.candidates),
                           "what": self.candidates_what, "condition_number": float(est.condition_number),
                           "rank": int(rank)}
        if not same:
            why = (f"rank {rank} of {len(self.names)}" if rank < len(self.names)
                   else f"condition number {est.condition_number:.3g}")
            self.log(f"the information is poor ({why}): the most informative next pose is q=({', '.join(f'{v:.3f}' for v in q)}) "
                     f"(D-optimal gain {best.gain:.2f}, among {len(self.candidates)} {self.candidates_what})")

    # --- background work --------------------------------------------------------------------------
    def _submit(self, fn, *args) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._work, name="self-correct", daemon=True)
            self._thread.start()
        self._busy = True
        self._jobs.put((fn, args))

    def _work(self) -> None:
        while True:
            job = self._jobs.get()
            try:
                if job is None:
                    return
                fn, args = job
                try:
                    fn(*args)
                except BaseException as exc:       # handed to the control thread at its next cycle
                    self._error = exc if isinstance(exc, ArmtwinError) else ArmtwinError(
                        f"the twin's correction failed in the background: {type(exc).__name__}: {exc}")
            finally:
                self._busy = not self._jobs.empty()
                self._jobs.task_done()

    def _settle(self, state) -> None:
        """Wait for the background work (a virtual clock), committing what it offers."""
        while True:
            self._jobs.join()
            if self._error is not None:
                error, self._error = self._error, None
                raise error
            if not self._commit(state):
                return

    def _next_paths(self) -> tuple[int, Path, Path]:
        folder = Path(self.opts.out_dir)
        for k in range(1, 100_000):
            toml, urdf = folder / f"{self.prefix}-{k}.toml", folder / f"{self.prefix}-{k}.urdf"
            if not toml.exists() and not urdf.exists():
                return k, toml, urdf
        raise ArmtwinError(f"no free number for {self.prefix}-K.toml in {folder}")

    def _build(self, p: np.ndarray, cov: np.ndarray, sigmas: float, effect: float, t: float) -> None:
        """Write the next numbered parameter set (a URDF robot: robot TOML) and URDF, build the
        twins, offer them."""
        from armtwin.twin import Twin

        values = dict(zip(self.names, map(float, p)))
        write = self._write_family if self.chain is None else self._write_urdf
        for _ in range(100):
            _, toml_path, urdf_path = self._next_paths()
            try:
                ps_new, urdf_text = write(values, cov, toml_path, urdf_path)
            except FileExistsError:
                continue                           # another run took this number meanwhile
            except _Skip as exc:
                if len(self.skipped) < 20:
                    self.skipped.append(f"t={t:.2f} s: {exc}")
                return
            break
        else:
            raise ArmtwinError(f"could not write a new {self.prefix}-K.toml in {self.opts.out_dir}")
        version = max(self.built, default=0) + 1
        built = _Built(version, ps_new, urdf_text, toml_path, urdf_path, p, np.sqrt(np.diag(cov)), sigmas, effect, t)
        twins = []
        try:
            for _ in self.slots:
                twins.append(Twin(ps_new, self.scene, urdf_path=urdf_path))
        except BaseException:
            for tw in twins:
                tw.close()
            raise
        self.built[version] = built
        self._ref_p = p
        for slot, tw in zip(self.slots, twins):
            slot.offer(tw, version, toml_path.name)

    def _write_family(self, values: dict[str, float], cov: np.ndarray, toml_path: Path,
                      urdf_path: Path) -> tuple[Any, str]:
        from armtwin.identify import urdf_with_lengths
        from armtwin.identify.rewrite import identified_params

        assert self.family is not None
        stem = toml_path.stem
        try:
            ps_new = identified_params(self.ps0, values, name=stem, covariance=cov)
        except ArmtwinError as exc:
            raise _Skip(str(exc)) from None
        urdf_text, _ = urdf_with_lengths(self.ps0.urdf(), self.family, values, geometry=self.ps0.geometry, name=stem)
        write_new(urdf_path, urdf_text)
        try:
            write_new(toml_path, ps_new.to_toml())
        except FileExistsError:
            os.unlink(urdf_path)
            raise
        return ps_new, urdf_text

    def _write_urdf(self, values: dict[str, float], cov: np.ndarray, toml_path: Path,
                    urdf_path: Path) -> tuple[Any, str]:
        from .chain_correct import write_corrected_urdf

        try:
            return write_corrected_urdf(self.ps0, values, toml_path, urdf_path, write_new)
        except ArmtwinError as exc:
            raise _Skip(str(exc)) from None

    def _values_of(self, robot: Any) -> np.ndarray:
        """The estimated quantities' values in ``robot``."""
        if self.chain is None:
            return np.asarray(robot.p, dtype=float).copy()
        model = robot.model()
        return np.array([model.parameter(k) for k in self.names], dtype=float)

    def _refill(self, version: int) -> None:
        b = self.built[version]
        tables = {}
        for grid, held in list(self._grids):
            tables[_key(held)] = self.refiller.fill(b.ps, self.scene, b.urdf_text, grid, held)
        self.add_tables(version, tables)

    def _commit(self, state) -> bool:
        if not self.slots or self.slots[0].pending is None:
            return False
        event = self.slots[0].commit(state.q, float(state.t))
        if event is None:
            return False
        for slot in self.slots[1:]:
            slot.commit(None, float(state.t))
        b = self.built[event.version]
        self.version, self.twin_ps = event.version, b.ps
        self.twin_p = self._values_of(b.ps)
        info = {"version": event.version, "t": float(state.t), "decided_t": b.t, "params": str(b.toml_path),
                "urdf": str(b.urdf_path), "parameters": dict(zip(self.names, map(float, b.p))),
                "std": dict(zip(self.names, map(float, b.std))), "moved_sigmas": float(b.moved_sigmas),
                "tcp_effect_m": float(b.tcp_effect_m), "verdicts_before": event.verdicts_before,
                "deferred_cycles": event.deferred}
        self.swaps.append(info)
        self.log(f"twin {event.version} in use at t={state.t:.2f} s ({b.toml_path.name}, {b.urdf_path.name}): "
                 + ", ".join(f"{k} {v:.4f}±{1000 * s:.2f}mm" for k, v, s in zip(self.names, b.p, b.std))
                 + f"; it had moved {b.moved_sigmas:.1f} sigmas, {1000 * b.tcp_effect_m:.1f} mm of TCP")
        self._record(float(state.t))
        if self.bus is not None:
            self.publish(float(state.t), note=f"twin {event.version} in use: {b.toml_path.name}")
        if self._grids:
            self._submit(self._refill, event.version)
        for fn in list(self.on_swap):
            fn(info)
        return True

    # --- views -----------------------------------------------------------------------------------
    def _record(self, t: float) -> None:
        self.status_line = self.status_text()
        est = self.est
        p, std = est.p, est.rls.std
        self.history.append({"t": t, "p": None if p is None else [float(v) for v in p],
                             "std": None if std is None else [float(v) for v in std],
                             "condition_number": float(est.condition_number), "twin_version": self.version,
                             "twin_p": [float(v) for v in self.twin_p], "accepted": int(est.rls.n_accepted),
                             "rejected": int(est.rls.n_rejected)})

    def estimate(self, t: float, note: str = ""):
        """The estimator now as an :class:`~armtwin.bridge.stream.Estimate` (``t`` arm clock)."""
        from armtwin.bridge.stream import Estimate

        est = self.est
        n = len(self.names)
        p = est.p if est.p is not None else np.full(n, np.nan)
        std = est.rls.std if est.rls.std is not None else np.full(n, np.nan)
        v = self.last_verdict
        return Estimate(t=(self.epoch or 0.0) + t, names=self.names, p=np.asarray(p, float).copy(),
                        std=np.asarray(std, float).copy(), twin_p=self.twin_p.copy(),
                        twin_version=self.version, condition_number=float(est.condition_number),
                        n_accepted=int(est.rls.n_accepted), n_rejected=int(est.rls.n_rejected),
                        moved_sigmas=math.nan if v is None else float(v.sigmas),
                        tcp_effect_m=math.nan if v is None else float(v.tcp_effect_m), note=note)

    def publish(self, t: float, note: str = "") -> None:
        if self.bus is not None:
            self.bus.publish(self.estimate(t, note))

    def status_text(self) -> str:
        """One compact line: the estimate and its standard errors (mm), the condition number, the
        observations in and out, the twin in use."""
        est = self.est
        st = self.feed.source.stats
        head = f"twin {self.version}  in {est.rls.n_accepted} out {est.rls.n_rejected + st.n_rejected}"
        if est.p is None or est.rls.std is None:
            return f"{head}  estimate: rank {est.rls.rank} of {len(self.names)}"
        vals = " ".join(f"{k}={v:.4f}±{1000 * s:.2f}" for k, v, s in zip(self.names, est.p, est.rls.std))
        return f"{head}  {vals} (m±mm)  cond {est.condition_number:.3g}"

    def summary(self) -> dict:
        """What the correction did (JSON-able; SI units)."""
        est = self.est
        feed = self.feed.summary()
        verdicts = {} if not self.slots else {str(k): v for k, v in self.slots[0].verdicts.items()}
        return {
            "parameters": est.parameters, "std": est.std, "condition_number": float(est.condition_number),
            "identifiable": bool(est.identifiable), "observations": int(est.rls.n_accepted),
            "outliers": int(est.rls.n_rejected), "invalid": int(self.invalid),
            "outlier_t": [float(v) for v in est.rls.rejected_t][-100:], "tcp_source": feed,
            "twin_version": self.version, "twin_parameters": dict(zip(self.names, map(float, self.twin_p))),
            "swaps": list(self.swaps), "verdicts_per_twin": verdicts,
            "swap_deferred_cycles": 0 if not self.slots else int(self.slots[0].deferred),
            "swap_last_refusal": None if not self.slots else self.slots[0].last_refusal,
            "skipped": list(self.skipped), "suggestion": self.suggestion,
            "held": [] if self.identifiability is None else list(self.identifiability.held),
            "refills": {"filled": self.refiller.fills, "cached": self.refiller.cached},
            "last_check": None if self.last_verdict is None else self.last_verdict.reason,
        }

    def close(self) -> None:
        """Stop the background thread (after the work it has), the refill worker, the TCP source
        and every twin slot (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._thread is not None:
                self._jobs.put(None)
                self._thread.join()
        finally:
            self.refiller.close()
            self.feed.close()
            for slot in self.slots:
                slot.close()


class _Skip(Exception):
    """An estimate that makes no valid robot (the reason, counted in ``skipped``)."""


def tcp_std(effect_rows: np.ndarray, covariance: np.ndarray) -> float:
    """The largest standard error (m) of the TCP along any direction over the configurations whose
    rows ``Y (K, 3, n)`` are given, for parameters of ``covariance``: ``max sqrt(λmax(Y P Yᵀ))``."""
    C = np.einsum("kij,jl,kml->kim", effect_rows, covariance, effect_rows)
    return float(np.sqrt(max(float(np.linalg.eigvalsh(C).max()), 0.0)))


def _key(held_radius) -> float:
    return -1.0 if held_radius is None else round(float(held_radius), 9)
