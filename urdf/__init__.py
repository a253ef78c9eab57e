"""Robot families, parameter sets, symbolic forward kinematics and the URDF writer.

The bottom layer of armtwin: nothing here imports PyBullet.
"""

from .families import FAMILIES, JOINT_NAMES, LINK_NAMES, Family, get_family, register_family
from .params import GEOMETRY_KEYS, ParameterSet, apply_overrides, builtin_robots, load_robot, parse_robot_toml
from .uncertainty import LengthUncertainty
from .writer import joint_origins, link_shapes, urdf_text

__all__ = [
    "FAMILIES",
    "Family",
    "GEOMETRY_KEYS",
    "JOINT_NAMES",
    "LINK_NAMES",
    "LengthUncertainty",
    "ParameterSet",
    "apply_overrides",
    "builtin_robots",
    "get_family",
    "joint_origins",
    "link_shapes",
    "load_robot",
    "parse_robot_toml",
    "register_family",
    "urdf_text",
]
