"""The headless PyBullet digital twin: a robot from its URDF, in a scene of obstacles.

Scenes (:mod:`armtwin.twin.scene`) are plain TOML and load without PyBullet; the names that need
PyBullet (the :class:`Twin`, contact rules, clients) import it on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from armtwin.lazy import lazy_names

from .scene import GROUND_NAME, Obstacle, Scene, builtin_scenes, load_scene, parse_scene, robot_scene

if TYPE_CHECKING:   # PyBullet: imported on first use, see __getattr__
    from .client import disconnect_client, new_direct_client
    from .contact import CONTACT_TOLERANCE, confirmed
    from .twin import Twin

_BULLET = {"Twin": "twin", "CONTACT_TOLERANCE": "contact", "confirmed": "contact",
           "new_direct_client": "client", "disconnect_client": "client"}

__all__ = ["CONTACT_TOLERANCE", "GROUND_NAME", "Obstacle", "Scene", "Twin", "builtin_scenes", "confirmed",
           "disconnect_client", "load_scene", "new_direct_client", "parse_scene",
           "robot_scene"]

__getattr__ = lazy_names(__name__, _BULLET)
