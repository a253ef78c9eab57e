"""Headless pictures of a twin (PyBullet's TinyRenderer works in DIRECT mode)."""

from __future__ import annotations

import numpy as np
from ._bullet import pb

from armtwin.errors import ArmtwinError

from .camera import FOV_DEG


_RED = (0.9, 0.1, 0.1, 1.0)


def default_camera(twin) -> dict:
    """The family's three-quarter view that frames the arm's reach."""
    return twin.params.family.camera(twin.params.lengths)


def render_rgb(twin, width: int = 640, height: int = 480, highlight: bool = True, camera: dict | None = None) -> np.ndarray:
    if not (16 <= width <= 4096 and 16 <= height <= 4096):
        raise ArmtwinError(f"image size must be 16..4096 pixels per side; got {width}x{height}")
    cam = dict(default_camera(twin), **(camera or {}))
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
        _, _, rgba, _, _ = pb.getCameraImage(
            width, height, viewMatrix=view, projectionMatrix=proj, renderer=pb.ER_TINY_RENDERER,
            lightDirection=(1.0, -0.6, 2.0), shadow=0, physicsClientId=c,
        )
    finally:
        for link, color in recolored:
            pb.changeVisualShape(twin.robot_id, link, rgbaColor=color, physicsClientId=c)
    img = np.reshape(np.asarray(rgba, dtype=np.uint8), (height, width, 4))
    return np.ascontiguousarray(img[:, :, :3])
