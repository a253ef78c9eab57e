"""Interactive controls for a :class:`~armtwin.view.TwinView`: joint sliders and a plan player.

``JointControls(view)`` adds one viser slider per joint (within the joint limits) that moves the
view's twin; the view's read-out then shows the TCP from the symbolic model and from the twin.
With ``planner`` — a callable ``planner(q) -> (path_q (N, nq), path_tcp (N, 3))`` that plans
from joint state ``q``, or ``(path_q, path_tcp, risk (N,))`` with each state's collision
probability (a policy trained with ``--samples``) — it draws the planned TCP path (its states
coloured by the risk) and adds a "Play plan" button that
re-plans from the sliders' state and animates the path. The planner is a plain callable so
this module needs nothing from ``armtwin.rl`` (the command line builds it from a policy file).
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING, Callable

import numpy as np

from armtwin.errors import ArmtwinError

if TYPE_CHECKING:
    from .live import TwinView

#: q -> (path_q, path_tcp) or (path_q, path_tcp, risk or None)
Planner = Callable[[np.ndarray], tuple]


class JointControls:
    """Sliders (and optionally a plan player) in the GUI of ``view``; ``q0`` is the start state."""

    def __init__(self, view: TwinView, q0=None, planner: Planner | None = None, dt: float = 0.05):
        ps = view.ps
        self.view = view
        self.planner = planner
        self.dt = float(dt)
        q0 = ps.home if q0 is None else ps.check_q(q0, "start state")
        self._q = np.array(q0, dtype=float)
        self._lock = threading.Lock()
        self._quiet = False
        self._playing = threading.Event()
        self.path_q: np.ndarray | None = None
        self.path_tcp: np.ndarray | None = None
        self.path_risk: np.ndarray | None = None
        gui = view.server.gui
        self.sliders = []
        with gui.add_folder("Joints"):
            for j, name in enumerate(ps.joint_names):
                unit = ps.joint_unit(j)
                lo, hi = float(ps.lower[j]), float(ps.upper[j])
                step = 0.0005 if unit == "m" else 0.005
                slider = gui.add_slider(f"{name} ({unit})", min=lo, max=hi, step=step, initial_value=float(self._q[j]))
                slider.on_update(self._slider_moved(j))
                self.sliders.append(slider)
        self.play_button = None
        if planner is not None:
            with gui.add_folder("Plan"):
                self.plan_md = gui.add_markdown("")
                self.play_button = gui.add_button("Play plan")
                self.play_button.on_click(self._on_play)
            self.replan()
        view.set_q(self._q)

    # ------------------------------------------------------------------ state
    @property
    def q(self) -> np.ndarray:
        """The sliders' joint state (base to tip)."""
        with self._lock:
            return self._q.copy()

    def set_q(self, q) -> None:
        """Move the sliders (and the twin) to ``q``; validated against the joint limits."""
        q = self.view.ps.check_q(q)
        with self._lock:
            self._q = q.copy()
            self._quiet = True
        try:
            for slider, v in zip(self.sliders, q):
                slider.value = float(v)
        finally:
            with self._lock:
                self._quiet = False
        self.view.set_q(q)

    def _slider_moved(self, j: int):
        def callback(event) -> None:
            with self._lock:
                if self._quiet:
                    return
                self._q[j] = float(event.target.value)
                q = self._q.copy()
            self.view.set_q(q)

        return callback

    # ------------------------------------------------------------------ plan
    def replan(self) -> None:
        """Plan from the sliders' state and draw the planned TCP path."""
        if self.planner is None:
            raise ArmtwinError("no planner: start the view with a policy to plan")
        planned = self.planner(self.q)
        path_q, path_tcp = planned[0], planned[1]
        risk = None if len(planned) < 3 or planned[2] is None else np.asarray(planned[2], dtype=float)
        path_q = np.asarray(path_q, dtype=float)
        path_tcp = np.asarray(path_tcp, dtype=float)
        n = self.view.ps.nq
        if path_q.ndim != 2 or path_q.shape[1] != n or path_tcp.shape != (len(path_q), 3):
            raise ArmtwinError(f"planner returned paths of shapes {path_q.shape} and {path_tcp.shape}; "
                               f"expected (N, {n}) joint states and (N, 3) TCP positions")
        if len(path_q) == 0:
            raise ArmtwinError("the planner returned an empty path; expected at least the start state")
        if risk is not None and risk.shape != (len(path_q),):
            raise ArmtwinError(f"planner returned {risk.shape} risks for {len(path_q)} path states; expected one each")
        keep = np.r_[True, np.any(np.diff(path_q, axis=0) != 0, axis=1)]  # drop "stay" repeats
        path_q, path_tcp = path_q[keep], path_tcp[keep]
        risk = None if risk is None else risk[keep]
        self.path_q, self.path_tcp, self.path_risk = path_q, path_tcp, risk
        self.view.show_path(path_tcp, risk=risk)
        self.plan_md.content = f"**plan:** {len(path_q) - 1} steps, ends at TCP " + \
            "(" + ", ".join(f"{x:+.3f}" for x in path_tcp[-1]) + ") m"
        if risk is not None:
            self.plan_md.content += (f"; {int(np.count_nonzero(risk > 0))} of {len(risk)} states collide in some "
                                     f"sampled twins (worst {100 * float(risk.max()):.0f} %)")

    def _on_play(self, _event) -> None:
        try:
            self.play()
        except ArmtwinError as exc:  # a GUI click has no caller to raise to: show it
            self.view.set_status(f"plan failed: {exc}")

    def play(self) -> bool:
        """Re-plan from the sliders, animate the path and leave the sliders at its end.

        Returns False (and does nothing) while a playback is already running.
        """
        if self._playing.is_set():
            return False
        self._playing.set()
        try:
            if self.play_button is not None:
                self.play_button.disabled = True
            self.replan()
            path_q = self.path_q
            assert path_q is not None  # replan sets the path or raises
            self.view.play(path_q, dt=self.dt)
            self.set_q(path_q[-1])
            return True
        finally:
            if self.play_button is not None:
                self.play_button.disabled = False
            self._playing.clear()
