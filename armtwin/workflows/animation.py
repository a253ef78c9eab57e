"""Animations of a joint path in the twin (``run --render``, ``pick-place --render``).

:func:`path_frames` renders up to ``max_frames`` pictures of the path from one fixed camera
fitted to everything the animation shows — every link of the arm in every frame, the scene's
obstacles, the marked points and the carried object — so the arm never leaves the picture;
:func:`save_path_animation` writes them as a GIF.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from armtwin.twin.camera import box_corners, fit_camera

if TYPE_CHECKING:
    from pathlib import Path

#: at most this many frames in an animation
MAX_FRAMES = 60
#: the carried object's colour
OBJECT_RGBA = (0.2, 0.75, 0.3, 1.0)
#: m: the radius of a marked point
MARKER_RADIUS_M = 0.006


def frame_indices(n: int, max_frames: int = MAX_FRAMES) -> np.ndarray:
    """Indices into a path of ``n`` states: evenly spaced, first and last included."""
    return np.linspace(0, n - 1, min(n, max_frames)).round().astype(int)


def path_camera(twin, path_q, points=(), held=None, held_radius=None, width: int = 320, height: int = 240) -> dict:
    """The fixed camera (``twin.render(camera=...)``) whose picture holds every link of the arm
    at every state of ``path_q`` (N, nq), the scene's obstacles, every point of ``points`` and,
    where ``held`` (N,) is set, the sphere of ``held_radius`` at the TCP."""
    path_q = np.asarray(path_q, dtype=float).reshape(-1, twin.model.nq)
    pts = [box_corners(twin.link_bounds(q)) for q in path_q] + [box_corners(twin.obstacle_bounds())]
    r = MARKER_RADIUS_M if held_radius is None else max(MARKER_RADIUS_M, float(held_radius))
    ball = r * np.vstack([np.eye(3), -np.eye(3)])
    pts += [np.asarray(xyz, dtype=float) + ball for xyz in points]
    if held is not None and held_radius is not None:
        pts += [twin.tcp(q) + ball for q in path_q[np.asarray(held, dtype=bool)]]
    return fit_camera(np.vstack(pts), width, height, margin=0.15)


def path_frames(twin, path_q, points=(), held=None, held_radius=None, *, width: int = 320, height: int = 240,
                max_frames: int = MAX_FRAMES) -> list[np.ndarray]:
    """Pictures (height, width, 3) of ``path_q`` (N, nq) in ``twin``: ``points`` ``(xyz, rgba)``
    drawn as discs over the picture (rings where something hides them); with ``held`` (N,) bool
    over ``path_q`` the object (radius ``held_radius``) lies at the first point until it is
    gripped, moves with the TCP while it is carried and lies at the second point once released."""
    path_q = np.asarray(path_q, dtype=float).reshape(-1, twin.model.nq)
    idx = frame_indices(len(path_q), max_frames)
    camera = path_camera(twin, path_q[idx], [xyz for xyz, _ in points],
                         None if held is None else np.asarray(held, dtype=bool)[idx], held_radius, width, height)
    overlay = [(xyz, MARKER_RADIUS_M, rgba[:3]) for xyz, rgba in points]    # stay visible behind the arm
    lying, phase, frames = None, None, []
    try:
        for i in idx:
            carried = held is not None and bool(held[i])
            now = None if held is None else ("carried" if carried else ("before" if not held[:i].any() else "after"))
            if now != phase and held is not None and held_radius is not None:
                if lying is not None:
                    twin.remove_marker(lying)
                    lying = None
                if now != "carried":
                    lying = twin.add_marker(points[0 if now == "before" else 1][0], held_radius, OBJECT_RGBA)
                phase = now
            twin.set_held(held_radius if carried else None)
            frames.append(twin.render(path_q[i], width=width, height=height, highlight=False, camera=camera,
                                      points=overlay))
    finally:
        twin.set_held(None)
        if lying is not None:
            twin.remove_marker(lying)
    return frames


def save_path_animation(twin, path_q, out, points=(), held=None, held_radius=None) -> "Path":
    """:func:`path_frames` written to ``out`` as a GIF (atomically); returns its path."""
    from armtwin.io import save_gif

    return save_gif(path_frames(twin, path_q, points, held, held_radius), out)
