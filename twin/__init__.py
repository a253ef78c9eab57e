"""The headless PyBullet digital twin: a robot from its URDF, in a scene of obstacles."""

from ._bullet import pb  # noqa: F401  (imported first: silences the banner)
from .render import save_gif, save_png
from .scene import Obstacle, Scene, builtin_scenes, load_scene, parse_scene
from .twin import CONTACT_TOLERANCE, Twin, confirmed

__all__ = [
    "CONTACT_TOLERANCE",
    "Obstacle",
    "Scene",
    "Twin",
    "builtin_scenes",
    "confirmed",
    "load_scene",
    "parse_scene",
    "save_gif",
    "save_png",
]
