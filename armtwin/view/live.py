"""Live 3D view of a twin in the browser, served by viser (optional extra ``armtwin[view]``).

``TwinView(ps, scene)`` starts a viser server (127.0.0.1, a free port by default) that shows

- the robot from ``ps.urdf()`` (loaded through yourdfpy by ``viser.extras.ViserUrdf``), drawn
  red while the twin reports a collision (the colliding pairs are named in the read-out),
- the scene's obstacles and ground plane, the TCP marker, a translucent ghost of a commanded
  target (``set_ghost``), goal / pick / place points with tolerance spheres (``add_point``)
  and a planned TCP path (``show_path``; given each state's collision probability, its states
  are drawn as dots from blue, free in every sampled twin, through yellow to red: :func:`risk_rgb`),
- a read-out of the TCP from the symbolic model (``ps.family.fk``) and from the PyBullet twin,
  and a status line (``set_status``).

Callers hand joint states to ``set_q`` from any thread; it only stores the latest value (the
latest wins) and returns at once. The view's own thread picks it up and redraws at up to
``rate_hz`` (60 by default), so a slow browser or a slow network never slows the caller:
viser queues the messages on its own event loop.

The view owns one ``Twin`` (its own DIRECT client, or one handed in with ``twin=``) and uses it
only from its drawing thread. Joint states are in the model's coordinates (the twin's q),
base to tip, SI units.
"""

from __future__ import annotations

import contextlib
import io
import ipaddress
import socket
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from armtwin.errors import ArmtwinError
from armtwin.values import fmt_vec, vec3

from .guard import start_viser
from .text import md_text, plain_text

if TYPE_CHECKING:  # viser is an optional extra: imported for real only when a view starts
    import viser

    from armtwin.twin import Scene, Twin
    from armtwin.urdf import ParameterSet

#: colours (RGB 0..255)
HIT_RGB = (230, 30, 30)
GHOST_RGBA = (0.45, 0.75, 1.0, 0.35)
TCP_RGB = (255, 200, 0)
OBSTACLE_RGB = (120, 160, 120)
POINT_RGB = {"goal": (40, 180, 60), "pick": (40, 120, 230), "place": (200, 60, 200)}
PATH_RGB = (20, 110, 240)
#: a path state's colour at a small and at a certain collision probability (see risk_rgb)
RISK_LOW_RGB, RISK_HIGH_RGB = (250, 200, 20), HIT_RGB

INSTALL_HINT = "install it with: pip install 'armtwin[view]'"


def risk_rgb(probability) -> np.ndarray:
    """(N, 3) uint8 colours for collision probabilities (N,) in 0..1: ``PATH_RGB`` where it is 0
    (the state is free in every sampled twin), else from ``RISK_LOW_RGB`` (yellow) at a small
    probability to ``RISK_HIGH_RGB`` (red) at 1."""
    p = np.asarray(probability, dtype=float).reshape(-1)
    if not np.all(np.isfinite(p)) or np.any(p < 0) or np.any(p > 1):
        raise ArmtwinError(f"collision probabilities must be numbers in 0..1; got {p[:5].tolist()} ...")
    lo, hi = np.array(RISK_LOW_RGB, float), np.array(RISK_HIGH_RGB, float)
    rgb = lo + p[:, None] * (hi - lo)
    rgb[p == 0] = PATH_RGB
    return np.rint(rgb).astype(np.uint8)


@dataclass(frozen=True)
class Frame:
    """What the view drew last: joint state, TCP (model and twin), collision and contacts."""

    q: np.ndarray
    tcp_model: np.ndarray
    tcp_twin: np.ndarray | None  # None when the twin rejected q (outside the joint limits)
    collision: bool
    contacts: tuple[tuple[str, str], ...]
    error: str | None
    seq: int


def is_loopback(host: str) -> bool:
    """True when ``host`` (an address or a name) resolves to loopback addresses only."""
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(host, None)
    except socket.gaierror as exc:
        raise ArmtwinError(f"cannot resolve view host {host!r} ({exc}); expected an address such as 127.0.0.1") from None
    return all(_is_loopback_sockaddr(info[4]) for info in infos)


def _is_loopback_sockaddr(sockaddr: tuple) -> bool:
    """True for an IPv4/IPv6 socket address on loopback (an IPv6 scope such as ``%lo`` is dropped)."""
    addr = sockaddr[0]
    return isinstance(addr, str) and ipaddress.ip_address(addr.split("%")[0]).is_loopback


def _import_viser():
    try:
        import viser
        from viser.extras import ViserUrdf
    except ImportError:
        raise ArmtwinError(f"the live view needs viser (and yourdfpy); {INSTALL_HINT}") from None
    return viser, ViserUrdf


class TwinView:
    """A viser server showing one robot, its scene and whatever the caller streams to it.

    ``TwinView(ps, scene, host="127.0.0.1", port=0)``: ``port=0`` picks a free port; ``url``
    is the address to open. ``twin`` (optional) is a ``Twin`` of the same robot and scene to
    use instead of a new one (it is not closed by ``close``). ``announce`` prints the URL to
    stderr. Use as a context manager or call ``close()``.
    """

    def __init__(self, ps: ParameterSet, scene: Scene | str | Path | None = None, host: str = "127.0.0.1",
                 port: int = 0, *, twin: Twin | None = None, rate_hz: float = 60.0, announce: bool = True):
        viser, ViserUrdf = _import_viser()
        from armtwin.twin import Twin, load_scene

        if isinstance(port, bool) or not isinstance(port, (int, np.integer)) or not 0 <= int(port) <= 65535:
            raise ArmtwinError(f"view port must be an integer 0..65535 (0 = any free port); got {port!r}")
        if not (isinstance(rate_hz, (int, float)) and 30.0 <= rate_hz <= 240.0):
            raise ArmtwinError(f"view rate_hz must be within 30..240; got {rate_hz!r}")
        self.ps = ps
        self.scene: Scene = load_scene(scene, ps.family.name)
        self._loopback = is_loopback(host)
        self._period = 1.0 / float(rate_hz)
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._closed = False
        self._pending_q: np.ndarray = ps.home
        self._pending_collision: bool | None = None
        self._pending_ghost: np.ndarray | None = None
        self._ghost_dirty = False
        self._pending_status = ""
        self._status_dirty = False
        self._seq = 1
        self._drawn_seq = 0
        self._frame: Frame | None = None
        self.frames_drawn = 0
        self._tmp = tempfile.TemporaryDirectory(prefix="armtwin-view-")
        self._own_twin = twin is None
        self._twin: Twin | None = Twin(ps, self.scene) if twin is None else twin
        self._server: viser.ViserServer | None = None
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # viser prints a banner we replace
                # only the view's own page may connect (armtwin.view.guard)
                server, self.guard = start_viser(viser, host, int(port))
                self._server = server
            if int(port) != 0 and int(server.get_port()) != int(port):
                # viser moves on to the next free port; a port asked for by number is that port or an error
                raise ArmtwinError(f"cannot serve the view on {host}:{port}: the port is in use; expected a free "
                                   "port (or --port 0 for any free one)")
            self._build(ViserUrdf)
        except OSError as exc:
            self._teardown()
            raise ArmtwinError(f"cannot start the view server on {host}:{port} ({exc}); expected a free port") from None
        except BaseException:
            self._teardown()
            raise
        self.host = host
        self.port = int(self.server.get_port())
        shown = socket.gethostname() if host in ("0.0.0.0", "::", "") else host
        shown = f"[{shown}]" if ":" in shown else shown
        self.url = f"http://{shown}:{self.port}"
        if not self._loopback:
            print(f"armtwin: warning: the view listens on {host}, which is not loopback: anyone who can "
                  "reach this machine can watch and move the twin; use --host 127.0.0.1 to keep it local",
                  file=sys.stderr)
        if announce:
            print(f"armtwin: live view at {self.url} (open it in a browser)", file=sys.stderr)
        self._thread = threading.Thread(target=self._run, name="armtwin-view", daemon=True)
        self._thread.start()
        self._wake.set()  # draw the initial state at once

    # ------------------------------------------------------------------ building
    def _build(self, ViserUrdf) -> None:
        import yourdfpy

        s = self.server
        s.scene.set_up_direction("+z")
        s.gui.configure_theme(control_width="medium", show_share_button=False)
        urdf_path = Path(self._tmp.name) / "robot.urdf"     # never a file name from the robot's name
        urdf_path.write_text(self.ps.urdf(), encoding="utf-8")

        def load():
            return yourdfpy.URDF.load(urdf_path, build_scene_graph=True, load_meshes=True,
                                      build_collision_scene_graph=False, load_collision_meshes=False)

        first = load()
        names = list(first.actuated_joint_names)
        if sorted(names) != sorted(self.ps.family.joint_names):
            raise ArmtwinError(f"{self.ps.name}: URDF joints {names} do not match {self.ps.family.joint_names}")
        self._cfg_index = [names.index(j) for j in self.ps.family.joint_names]
        self._robot = ViserUrdf(s, first, root_node_name="/robot/model")
        self._robot_hit = ViserUrdf(s, load(), root_node_name="/robot/hit", mesh_color_override=HIT_RGB)
        self._robot_hit.show_visual = False
        self._ghost = ViserUrdf(s, load(), root_node_name="/ghost", mesh_color_override=GHOST_RGBA)
        self._ghost.show_visual = False
        reach = float(np.sum(np.abs(self.ps.p))) or 0.3
        self._tcp_marker = s.scene.add_icosphere("/tcp", radius=max(0.012, 0.03 * reach), color=TCP_RGB)
        self._add_obstacles(s, reach)
        self._points: dict[str, tuple] = {}
        self._overlays: dict[str, tuple] = {}
        self._path = None
        self._risk = None
        self._frame_camera(s)
        with s.gui.add_folder("Twin"):
            self._status_md = s.gui.add_markdown("**status:** starting")
            self._readout_md = s.gui.add_markdown("")

    def _add_obstacles(self, s, reach: float) -> None:
        from viser import transforms as vtf

        self.obstacle_nodes: dict[str, object] = {}
        for ob in self.scene.obstacles:
            wxyz = vtf.SO3.from_rpy_radians(*ob.rpy).wxyz
            name = f"/obstacles/{_node_name(ob.name)}"
            kw = dict(color=OBSTACLE_RGB, position=ob.position, wxyz=wxyz)
            if ob.shape == "box":
                h = s.scene.add_box(name, dimensions=ob.size, **kw)
            elif ob.shape == "sphere":
                h = s.scene.add_icosphere(name, radius=ob.radius, **kw)
            elif ob.shape == "cylinder":
                h = s.scene.add_cylinder(name, radius=ob.radius, height=ob.length, **kw)
            else:
                vertices, faces = ob.load_mesh()
                h = s.scene.add_mesh_simple(name, vertices, faces, **kw)
            self.obstacle_nodes[ob.name] = h
        size = max(1.0, 3.0 * reach)
        z = self.scene.ground_z
        s.scene.add_grid("/ground", width=size, height=size, cell_size=0.05, section_size=0.25,
                         position=(0.0, 0.0, 0.0 if z is None else z), plane_opacity=0.15 if z is not None else 0.0,
                         plane_color=(200, 200, 200))

    def _frame_camera(self, s) -> None:
        """Aim the initial camera at the robot's workspace (sampled over its joint limits)."""
        grid = np.stack(np.meshgrid(*[np.linspace(lo, hi, 4) for lo, hi in zip(self.ps.lower, self.ps.upper)],
                                    indexing="ij"), axis=-1).reshape(-1, 3)
        pts = np.vstack([self.ps.family.fk(grid, self.ps.p), np.zeros((1, 3))])
        centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        centre[2] = max(centre[2], 0.0) * 0.5
        radius = float(np.max(np.linalg.norm(pts - centre, axis=1))) or 0.3
        direction = np.array([1.0, -1.4, 0.9])
        direction /= np.linalg.norm(direction)
        s.initial_camera.look_at = tuple(centre)
        s.initial_camera.position = tuple(centre + 1.9 * radius * direction)
        s.initial_camera.up = (0.0, 0.0, 1.0)
        self.camera_look_at = centre
        self.camera_position = centre + 1.9 * radius * direction

    # ------------------------------------------------------------------ public API
    @property
    def server(self) -> viser.ViserServer:
        """The viser server (raises ArmtwinError once the view is closed)."""
        if self._server is None:
            raise ArmtwinError("the view is closed; expected an open TwinView")
        return self._server

    def set_q(self, q, collision: bool | None = None) -> None:
        """Show joint state ``q`` (thread-safe, never waits for drawing; the latest value wins).

        ``collision`` None lets the view's twin decide (links red on contact); a bool overrides it.
        """
        arr = vec3(q, "joint state", unit="joint")
        with self._lock:
            self._pending_q = arr
            self._pending_collision = None if collision is None else bool(collision)
            self._seq += 1
        self._wake.set()

    def set_status(self, text: str) -> None:
        """Replace the status line (feedback age, stale/ok, faults, ...)."""
        with self._lock:
            self._pending_status = str(text)
            self._status_dirty = True
            self._seq += 1
        self._wake.set()

    def set_ghost(self, q) -> None:
        """Show a translucent ghost of the arm at ``q`` (e.g. the last commanded target); None hides it."""
        arr = None if q is None else vec3(q, "ghost joint state", unit="joint")
        with self._lock:
            self._pending_ghost = arr
            self._ghost_dirty = True
            self._seq += 1
        self._wake.set()

    def add_point(self, name: str, xyz, tolerance: float, kind: str | None = None) -> None:
        """A marker at ``xyz`` (m, base frame) with a translucent tolerance sphere of radius ``tolerance`` (m).

        ``kind`` (goal, pick, place; default from the name) picks the colour. Adding a name again moves it.
        """
        if not isinstance(name, str) or not name.strip() or "/" in name:
            raise ArmtwinError(f"point name must be a non-empty string without '/'; got {name!r}")
        p = vec3(xyz, f"point {name!r} position")
        if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float, np.floating)) \
                or not np.isfinite(tolerance) or tolerance < 0:
            raise ArmtwinError(f"point {name!r}: tolerance must be a finite number >= 0 (m); got {tolerance!r}")
        kind = kind or next((k for k in POINT_RGB if k in name.lower()), "goal")
        rgb = POINT_RGB.get(kind, POINT_RGB["goal"])
        self._check_open()
        s = self.server
        base = f"/points/{_node_name(name)}"
        marker = s.scene.add_icosphere(f"{base}/marker", radius=0.008, color=rgb, position=p)
        tol = s.scene.add_icosphere(f"{base}/tolerance", radius=max(float(tolerance), 1e-4), color=rgb,
                                    opacity=0.25, position=p, visible=tolerance > 0)
        label = s.scene.add_label(f"{base}/label", plain_text(f"{name} ±{tolerance * 1000:.0f} mm"),
                                  position=p + [0, 0, 0.02])
        self._points[name] = (marker, tol, label)

    def add_overlay(self, name: str, ps, rgba=(0.9, 0.2, 0.2, 0.45)) -> None:
        """Another robot drawn over this one (e.g. a twin with other lengths), translucent ``rgba``.

        It has the same joints as the view's robot; :meth:`set_overlay` poses or hides it. With the
        overlay at the same joint state, the difference between the two drawings is the kinematic
        error between the two descriptions.
        """
        import yourdfpy

        _, ViserUrdf = _import_viser()
        if not isinstance(name, str) or not name.strip() or "/" in name:
            raise ArmtwinError(f"overlay name must be a non-empty string without '/'; got {name!r}")
        if ps.family.joint_names != self.ps.family.joint_names:
            raise ArmtwinError(f"overlay {name!r}: joints {ps.family.joint_names} differ from the view's "
                               f"{self.ps.family.joint_names}")
        self._check_open()
        path = Path(self._tmp.name) / f"overlay-{_node_name(name)}.urdf"
        path.write_text(ps.urdf(), encoding="utf-8")
        urdf = yourdfpy.URDF.load(path, build_scene_graph=True, load_meshes=True,
                                  build_collision_scene_graph=False, load_collision_meshes=False)
        handle = ViserUrdf(self.server, urdf, root_node_name=f"/overlay/{_node_name(name)}",
                           mesh_color_override=tuple(rgba))
        handle.show_visual = False
        names = list(urdf.actuated_joint_names)
        self._overlays[name] = (handle, [names.index(j) for j in ps.family.joint_names], ps)

    @property
    def overlays(self) -> tuple[str, ...]:
        """Names of the overlays added so far."""
        return tuple(self._overlays)

    def set_overlay(self, name: str, q) -> None:
        """Pose the overlay ``name`` at ``q`` (model joints, base to tip); None hides it."""
        if name not in self._overlays:
            raise ArmtwinError(f"no overlay named {name!r}; expected one of {sorted(self._overlays)}")
        handle, index, _ = self._overlays[name]
        self._check_open()
        if q is None:
            handle.show_visual = False
            return
        arr = vec3(q, f"overlay {name!r} joint state", unit="joint")
        cfg = np.empty(3)
        cfg[index] = arr
        with self.server.atomic():
            handle.update_cfg(cfg)
            handle.show_visual = True

    def show_path(self, tcp_points, risk=None) -> None:
        """Draw a polyline through ``tcp_points`` (N, 3) (m, base frame); an empty array removes it.
        ``risk`` (N,): each state's collision probability (a policy trained with ``--samples``):
        the states are drawn as dots coloured by it (:func:`risk_rgb`), each segment in its
        riskier end's colour."""
        pts = np.asarray(tcp_points, dtype=float) if not isinstance(tcp_points, str) else np.empty((0, 1))
        if pts.size == 0:
            pts = pts.reshape(0, 3)
        if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
            raise ArmtwinError(f"path must be an (N, 3) array of finite TCP positions (m); got shape {pts.shape}")
        colors = p_risk = None
        if risk is not None:
            p_risk = risk = np.asarray(risk, dtype=float).reshape(-1)
            if risk.shape != (len(pts),):
                raise ArmtwinError(f"risk must give one collision probability per path point ({len(pts)}); "
                                   f"got {risk.shape}")
            colors = risk_rgb(risk)
        self._check_open()
        for handle in (self._path, self._risk):
            if handle is not None:
                handle.remove()
        self._path = self._risk = None
        if len(pts) >= 2:
            segs = np.stack([pts[:-1], pts[1:]], axis=1)
            seg_rgb = PATH_RGB
            if colors is not None and p_risk is not None:
                worse = np.where(p_risk[:-1] >= p_risk[1:], 0, 1) + np.arange(len(pts) - 1)
                seg_rgb = np.repeat(colors[worse][:, None, :], 2, axis=1)
            self._path = self.server.scene.add_line_segments("/path", segs, colors=seg_rgb, thickness=0.004)
        elif len(pts) == 1:
            self._path = self.server.scene.add_icosphere("/path", radius=0.006, color=PATH_RGB, position=pts[0])
        if colors is not None and len(pts):
            self._risk = self.server.scene.add_point_cloud("/path_risk", pts, colors, point_size=0.012,
                                                           point_shape="circle")

    def play(self, path_q, dt: float = 0.05) -> None:
        """Animate the joint path ``path_q`` (N, 3), one state every ``dt`` seconds (blocks until done)."""
        Q = np.asarray(path_q, dtype=float) if not isinstance(path_q, str) else np.empty((0, 1))
        if Q.ndim != 2 or Q.shape[1] != 3 or len(Q) == 0 or not np.all(np.isfinite(Q)):
            raise ArmtwinError(f"path_q must be a non-empty (N, 3) array of finite joint states; got shape {Q.shape}")
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not (0.0 < dt <= 10.0):
            raise ArmtwinError(f"dt must be a number of seconds in (0, 10]; got {dt!r}")
        for j, q in enumerate(Q):
            self.ps.check_q(q, f"path_q row {j}")
        self._check_open()
        t0 = time.monotonic()
        for j, q in enumerate(Q):
            self.set_q(q)
            if self._stop.wait(max(0.0, t0 + (j + 1) * dt - time.monotonic())):
                return

    def flush(self, timeout: float = 5.0) -> Frame:
        """Wait until everything set so far is drawn; return the frame (raises ArmtwinError on timeout)."""
        self._check_open()
        with self._cond:
            target = self._seq
            self._wake.set()
            if not self._cond.wait_for(lambda: self._drawn_seq >= target or self._closed, timeout):
                raise ArmtwinError(f"the view did not redraw within {timeout} s")
            if self._frame is None:
                raise ArmtwinError("the view was closed before it drew a frame")
            return self._frame

    @property
    def frame(self) -> Frame | None:
        """The last drawn frame (None before the first one)."""
        with self._lock:
            return self._frame

    def close(self) -> None:
        """Stop the drawing thread and the server; close the view's own twin. Safe to call twice."""
        if self._closed:
            return
        self._stop.set()
        self._wake.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._teardown()

    def __enter__(self) -> "TwinView":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ drawing thread
    def _check_open(self) -> None:
        if self._closed:
            raise ArmtwinError("the view is closed; expected an open TwinView")

    def _teardown(self) -> None:
        if self._server is not None:
            with contextlib.redirect_stdout(io.StringIO()):  # and "(viser) Server stopped"
                self._server.stop()
            self._server = None
        if self._own_twin and self._twin is not None:
            self._twin.close()
        self._twin = None
        self._tmp.cleanup()

    def _run(self) -> None:
        last_q = None
        last_collision = object()
        while not self._stop.is_set():
            self._wake.wait(timeout=0.5)
            if self._stop.is_set():
                break
            self._wake.clear()
            start = time.monotonic()
            with self._lock:
                seq = self._seq
                q, collision = self._pending_q, self._pending_collision
                ghost = self._pending_ghost if self._ghost_dirty else False
                status = self._pending_status if self._status_dirty else None
                self._ghost_dirty = self._status_dirty = False
            try:
                frame = self._frame
                if frame is None or last_q is None or not np.array_equal(q, last_q) or collision != last_collision:
                    frame = self._draw_robot(q, collision, seq)
                    last_q, last_collision = q, collision
                if ghost is not False:
                    self._draw_ghost(ghost)
                if status is not None:
                    self._status_md.content = f"**status:** {md_text(status)}" if status else ""
                frame = Frame(frame.q, frame.tcp_model, frame.tcp_twin, frame.collision, frame.contacts,
                              frame.error, seq)
            except Exception as exc:  # keep drawing: report the fault in the status line
                frame = Frame(q, self.ps.family.fk(q, self.ps.p), None, False, (), f"view error: {exc}", seq)
                try:
                    self._status_md.content = f"**view error:** {md_text(exc)}"
                except Exception:
                    pass
            with self._cond:
                self._frame = frame
                self._drawn_seq = seq
                self.frames_drawn += 1
                self._cond.notify_all()
            # cap the redraw rate; a newer q waiting meanwhile is drawn on the next turn
            self._stop.wait(max(0.0, self._period - (time.monotonic() - start)))

    def _cfg(self, q: np.ndarray) -> np.ndarray:
        cfg = np.empty(3)
        cfg[self._cfg_index] = q
        return cfg

    def _draw_robot(self, q: np.ndarray, collision: bool | None, seq: int) -> Frame:
        tcp_model = np.asarray(self.ps.family.fk(q, self.ps.p), dtype=float)
        twin = self._twin
        if twin is None:
            raise ArmtwinError("the view is closed; expected an open TwinView")
        tcp_twin: np.ndarray | None = None
        contacts: tuple[tuple[str, str], ...] = ()
        error: str | None = None
        try:
            twin.set_q(q)
            tcp_twin = np.asarray(twin.tcp(), dtype=float)
            if collision is None:
                contacts = tuple((a, b) for a, b in twin.contacts())
                collision = bool(contacts)
        except ArmtwinError as exc:
            error = str(exc)
            collision = bool(collision)
        cfg = self._cfg(q)
        with self.server.atomic():
            self._robot.update_cfg(cfg)
            self._robot_hit.update_cfg(cfg)
            self._robot.show_visual = not collision
            self._robot_hit.show_visual = collision
            self._tcp_marker.position = tuple(tcp_twin if tcp_twin is not None else tcp_model)
        lines = [f"**q:** {fmt_vec(q, signed=True)}", f"**TCP model:** {fmt_vec(tcp_model, signed=True)} m", f"**TCP twin:** {fmt_vec(tcp_twin, signed=True)} m"]
        if tcp_twin is not None:
            lines.append(f"**model − twin:** {np.linalg.norm(tcp_model - tcp_twin) * 1000:.2f} mm")
        if collision:
            names = ", ".join(f"{md_text(a)}–{md_text(b)}" for a, b in contacts) or "reported by the caller"
            lines.append(f"**COLLISION:** {names}")
        if error:
            lines.append(f"**outside limits:** {md_text(error)}")
        self._readout_md.content = "  \n".join(lines)
        return Frame(q, tcp_model, tcp_twin, bool(collision), contacts, error, seq)

    def _draw_ghost(self, ghost: np.ndarray | None) -> None:
        if ghost is None:
            self._ghost.show_visual = False
            return
        with self.server.atomic():
            self._ghost.update_cfg(self._cfg(ghost))
            self._ghost.show_visual = True


def _node_name(name: str) -> str:
    """A scene-tree-safe version of a user name (no '/', no spaces)."""
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name) or "_"
