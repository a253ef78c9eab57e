"""Headless pictures of a twin (PyBullet's TinyRenderer works in DIRECT mode)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from ._bullet import pb

from armtwin.errors import ArmtwinError

from .camera import FOV_DEG, box_corners, fit_camera

if TYPE_CHECKING:
    from .twin import Twin


_RED = (0.9, 0.1, 0.1, 1.0)


def default_camera(twin: "Twin", width: int = 640, height: int = 480) -> dict:
    """The family's three-quarter view that frames the arm's reach; for a URDF robot the same
    view fitted to the arm's links at the current state and the scene's obstacles."""
    cam = twin.params.camera()
    if cam is not None:
        return cam
    points = box_corners(np.concatenate([twin.link_bounds(), twin.obstacle_bounds()]))
    return fit_camera(points, width, height)


def render_rgb(twin: "Twin", width: int = 640, height: int = 480, highlight: bool = True, camera: dict | None = None,
               points: Any = ()) -> np.ndarray:
    """The picture; ``points`` ``(xyz, radius_m, rgb)`` are drawn over it as discs that stay
    visible behind the arm or an obstacle (a filled disc where the point is in sight, a ring
    where something hides it)."""
    if not (16 <= width <= 4096 and 16 <= height <= 4096):
        raise ArmtwinError(f"image size must be 16..4096 pixels per side; got {width}x{height}")
    cam = dict(default_camera(twin, width, height), **(camera or {}))
    c = twin.client
    view = pb.computeViewMatrixFromYawPitchRoll(
        cameraTargetPosition=cam["target"], distance=cam["distance"], yaw=cam["yaw"],
        pitch=cam["pitch"], roll=0.0, upAxisIndex=2, physicsClientId=c,
    )
    proj = pb.computeProjectionMatrixFOV(fov=FOV_DEG, aspect=width / height, nearVal=0.01, farVal=20.0, physicsClientId=c)
    recolored: list[tuple[int, tuple]] = []
    if highlight:
        hit_links = {n for pair in twin.contacts() for n in pair if n in twin.link_index}
        for data in pb.getVisualShapeData(twin.robot_id, physicsClientId=c):
            name = twin.link_name.get(data[1])
            if name in hit_links:
                recolored.append((data[1], data[7]))
                pb.changeVisualShape(twin.robot_id, data[1], rgbaColor=_RED, physicsClientId=c)
    try:
        _, _, rgba, depth, _ = pb.getCameraImage(
            width, height, viewMatrix=view, projectionMatrix=proj, renderer=pb.ER_TINY_RENDERER,
            lightDirection=(1.0, -0.6, 2.0), shadow=0, physicsClientId=c,
        )
    finally:
        for link, color in recolored:
            pb.changeVisualShape(twin.robot_id, link, rgbaColor=color, physicsClientId=c)
    img = np.ascontiguousarray(np.reshape(np.asarray(rgba, dtype=np.uint8), (height, width, 4))[:, :, :3])
    if len(points):
        depth = np.reshape(np.asarray(depth, dtype=np.float32), (height, width))
        _draw_points(img, depth, points, np.reshape(view, (4, 4)).T, np.reshape(proj, (4, 4)).T)
    return img


def _draw_points(img: np.ndarray, depth: np.ndarray, points, view: np.ndarray, proj: np.ndarray) -> None:
    """Discs for world points on an image with its OpenGL depth buffer, view and projection."""
    height, width = depth.shape
    vv, uu = np.mgrid[0:height, 0:width]
    focal = 0.5 * height / np.tan(np.radians(FOV_DEG) / 2)
    for xyz, radius, rgb in points:
        eye = view @ np.append(np.asarray(xyz, dtype=float), 1.0)        # camera frame: looks along -z
        if eye[2] >= -1e-6:
            continue                                                     # behind the camera
        clip = proj @ eye
        ndc = clip[:3] / clip[3]
        u, v = (ndc[0] + 1) * 0.5 * width, (1 - ndc[1]) * 0.5 * height
        r = max(3.0, float(radius) * focal / -eye[2])
        ui, vi = int(np.clip(u, 0, width - 1)), int(np.clip(v, 0, height - 1))
        hidden = depth[vi, ui] < 0.5 * (ndc[2] + 1) - 1e-5               # something nearer at the centre
        d = np.hypot(uu - u, vv - v)
        colour = np.asarray([round(255 * c) for c in rgb[:3]], dtype=np.uint8)
        inner = r - 3.0 if hidden else -1.0                              # a ring, or a disc
        img[(d <= r + 1.0) & (d > inner - 1.0)] = 0                      # with a dark rim
        img[(d <= r) & (d > inner)] = colour
