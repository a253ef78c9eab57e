"""Robot families, parameter sets, the kinematic robot model (from a parameter set or any URDF),
symbolic forward kinematics and the URDF writer.

The bottom layer of armtwin: nothing here imports PyBullet.
"""

from .chain_select import ChainLayout
from .families import FAMILIES, JOINT_NAMES, LINK_NAMES, Family, get_family, register_family
from .params import GEOMETRY_KEYS, ParameterSet, apply_overrides, builtin_robots, load_robot, parse_robot_toml
from .meshes import MESH_FORMATS, load_mesh, resolve_mesh, urdf_with_absolute_meshes
from .model import Geometry, Joint, Link, RobotModel
from .uncertainty import LengthUncertainty
from .urdf_import import load_urdf
from .writer import joint_origins, link_shapes, urdf_text

__all__ = [
    "ChainLayout",
    "FAMILIES",
    "Family",
    "GEOMETRY_KEYS",
    "Geometry",
    "JOINT_NAMES",
    "Joint",
    "LINK_NAMES",
    "LengthUncertainty",
    "Link",
    "MESH_FORMATS",
    "ParameterSet",
    "RobotModel",
    "apply_overrides",
    "builtin_robots",
    "get_family",
    "joint_origins",
    "link_shapes",
    "load_mesh",
    "load_robot",
    "load_urdf",
    "parse_robot_toml",
    "register_family",
    "resolve_mesh",
    "urdf_text",
    "urdf_with_absolute_meshes",
]
