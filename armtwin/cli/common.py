"""Argument helpers shared by the command groups."""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from armtwin.urdf import builtin_robots, load_robot
from armtwin.values import fmt_vec  # noqa: F401  (re-exported for the command modules)


def add_robot_args(parser: argparse.ArgumentParser, *, positional: bool = True, set_flag: str = "--set") -> None:
    """``ROBOT`` (built-in name, parameter-set TOML or URDF path), ``--base``/``--tip`` (the chain
    of a URDF) and repeatable ``--set NAME=VALUE``."""
    names = ", ".join(builtin_robots())
    if positional:
        parser.add_argument("robot", metavar="ROBOT",
                            help=f"built-in parameter set ({names}), a parameter-set TOML or a URDF file (*.urdf)")
    parser.add_argument(
        set_flag, dest="set", action="append", default=[], metavar="NAME=VALUE",
        help="override one value, e.g. l3=0.27 or limits.upper=2,1.8,2.5 (repeatable)",
    )
    add_chain_args(parser)


def add_chain_args(parser: argparse.ArgumentParser) -> None:
    """``--base LINK`` / ``--tip LINK``: the chain of a URDF robot."""
    parser.add_argument("--base", metavar="LINK", default=None,
                        help="URDF robot: the chain's base link (default: the root link)")
    parser.add_argument("--tip", metavar="LINK", default=None,
                        help="URDF robot: the chain's tip link, the TCP (default: the only leaf reached through "
                        "movable joints)")


def add_command(sub, name: str, func, help: str, description: str | None = None, *, robot: bool = True,
                scene: bool = False) -> argparse.ArgumentParser:
    """A subcommand ``name`` that runs ``func(args)``; with ``robot`` the ``ROBOT`` and ``--set``
    arguments, with ``scene`` the ``--scene`` option."""
    p = sub.add_parser(name, help=help, description=description or help[:1].upper() + help[1:] + ".")
    if robot:
        add_robot_args(p)
    if scene:
        add_scene_arg(p)
    p.set_defaults(func=func)
    return p


def robot_from_args(args, robot: str | None = None, *, notes: bool = True):
    """The robot of ``ROBOT``, ``--set``, ``--base`` and ``--tip``; with ``notes`` the lines about
    its chain (joints held off it, defaults filled in) go to stderr."""
    out = load_robot(robot if robot is not None else args.robot, overrides=args.set,
                     base=getattr(args, "base", None), tip=getattr(args, "tip", None))
    if notes:
        for line in out.notes:
            sys.stderr.write(f"armtwin: note: {line}\n")
    return out


def add_scene_arg(parser: argparse.ArgumentParser, default: str | None = "default") -> None:
    parser.add_argument(
        "--scene", default=default, metavar="FILE",
        help="scene TOML file, a built-in scene name, 'default' (the robot family's default scene) "
        f"or 'none' (default: {default})",
    )


def scene_from_args(args, ps):
    from armtwin.twin import robot_scene

    return robot_scene(getattr(args, "scene", None), ps)


class _Number:
    """An argparse type for one number with bounds; argparse puts the option's name in front of
    the message (``argument --latency: expected a finite number >= 0; got 'nan'``)."""

    def __init__(self, name: str, *, integer: bool = False, gt: float | None = None, ge: float | None = None,
                 lt: float | None = None, le: float | None = None):
        self.__name__ = name
        self.integer, self.gt, self.ge, self.lt, self.le = integer, gt, ge, lt, le
        bounds = [f"> {gt:g}" if gt is not None else "", f">= {ge:g}" if ge is not None else "",
                  f"< {lt:g}" if lt is not None else "", f"<= {le:g}" if le is not None else ""]
        self.expected = ("a whole number" if integer else "a finite number") + "".join(
            f" {b}" for b in bounds if b)
        if sum(b != "" for b in bounds) == 2:
            self.expected = self.expected.replace(" <", " and <", 1)

    def __call__(self, text: str):
        text = str(text).strip()
        try:
            value: float = int(text) if self.integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {self.expected}; got {text!r}") from None
        if not self.integer and not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"expected {self.expected}; got {text!r}")
        if ((self.gt is not None and not value > self.gt) or (self.ge is not None and not value >= self.ge)
                or (self.lt is not None and not value < self.lt) or (self.le is not None and not value <= self.le)):
            raise argparse.ArgumentTypeError(f"expected {self.expected}; got {text!r}")
        return value

    def __repr__(self) -> str:
        return self.__name__


#: The argparse types of every numeric option (one place; the message names the option).
finite_float = _Number("finite_float")
nonnegative_float = _Number("nonnegative_float", ge=0.0)
positive_float = _Number("positive_float", gt=0.0)
positive_int = _Number("positive_int", integer=True, ge=1)
seed_int = _Number("seed", integer=True, ge=0, le=2**63 - 1)
port_int = _Number("port", integer=True, ge=0, le=65535)
open_unit_float = _Number("open_unit_float", gt=0.0, lt=1.0)
#: a coordinate (m) of a point for the arm, and a distance (m): within armtwin.values.MAX_DISTANCE_M
coordinate = _Number("coordinate", ge=-100.0, le=100.0)
distance = _Number("distance", gt=0.0, le=100.0)


def int_range(low: int, high: int, name: str = "int_range") -> _Number:
    """argparse type: a whole number within [low, high] (a count whose cost grows with it)."""
    return _Number(name, integer=True, ge=low, le=high)


def check_grid_cost(n_states: int, what: str, **options) -> None:
    """:func:`armtwin.rl.grid.check_grid_cost` (imported when a command needs it, not for ``--help``)."""
    from armtwin.rl.grid import check_grid_cost as check

    check(n_states, what, **options)


def check_fill_cost(ps, grid, obstacles: int, what: str, **options) -> None:
    """:func:`armtwin.rl.grid.check_fill_cost` (imported when a command needs it)."""
    from armtwin.rl.grid import check_fill_cost as check

    check(ps, grid, obstacles, what, **options)


def add_force_arg(parser: argparse.ArgumentParser, what: str = "existing output files") -> None:
    parser.add_argument("--force", action="store_true", help=f"allow overwriting {what} (never an input)")


def check_output(args, path, *inputs, what: str = "output", stream: bool = False, force: bool | None = None):
    """:func:`armtwin.io.check_output_path` for ``path`` with the command's ``--force`` (or
    ``force``) and its inputs (the robot file, the scene file, a Dask scheduler file and any
    ``inputs`` given), never inside the table cache; None passes through."""
    from armtwin.io import check_output_path

    if path is None:
        return None
    srcs = [getattr(args, "robot", None), getattr(args, "scene", None), getattr(args, "scheduler", None), *inputs]
    return check_output_path(path, force=bool(getattr(args, "force", False)) if force is None else force,
                             inputs=srcs, what=what, stream=stream, reserved=reserved_folders())


def reserved_folders() -> list:
    """The folders no output may go into: the table cache (its entries are replaced by armtwin)."""
    from armtwin.rl.cache import default_cache_dir

    return [default_cache_dir()]


def check_distinct_outputs(*outputs) -> None:
    """:func:`armtwin.io.check_distinct_outputs` of ``(option, path)`` pairs."""
    from armtwin.io import check_distinct_outputs as check

    check(outputs)


def interrupted_status(exc: BaseException) -> int:
    """Exit status of an interrupted command: 128 + the signal number (Ctrl-C 130, SIGTERM 143,
    SIGHUP 129)."""
    import signal

    return 128 + int(getattr(exc, "signum", signal.SIGINT))


def print_json(obj) -> None:
    """``obj`` as strict JSON on stdout (non-finite numbers as null)."""
    from armtwin.values import json_safe

    json.dump(json_safe(obj), sys.stdout, indent=2, default=_json_default, allow_nan=False)
    sys.stdout.write("\n")


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def require_file(path: str, what: str) -> None:
    """Raise one line unless ``path`` is a readable regular file (missing, a folder, a device)."""
    from pathlib import Path

    from armtwin.io import check_regular_file

    check_regular_file(Path(path), what, limit=1 << 62)


# --- one way to give joint states, one JSON style ----------------------------------------------
def add_q_arg(parser: argparse.ArgumentParser, flag: str = "--q", *, what: str = "joint state", dest: str | None = None,
              required: bool = False, default_text: str = "") -> None:
    """``--q Q [Q ...]`` (or ``--start``, ``--home``): one value per joint of the robot, base to
    tip; :func:`joint_state` checks the count and the limits against the robot."""
    kw = {"dest": dest} if dest else {}
    parser.add_argument(flag, nargs="+", type=finite_float, metavar="Q", required=required, **kw,
                        help=f"{what}: one value per joint, base to tip (rad, or m for a linear axis)"
                        + (f"; default: {default_text}" if default_text else ""))


def joint_state(ps, values, flag: str):
    """``values`` from :func:`add_q_arg` checked against ``ps`` (count and limits), or None."""
    return None if values is None else ps.check_q(values, what=flag)


def add_json_arg(parser: argparse.ArgumentParser, what: str = "the result") -> None:
    parser.add_argument("--json", action="store_true",
                        help=f"print {what} as one JSON object on stdout (see README, 'Commands'; messages go to stderr)")


def json_report(command: str, ps=None, **fields) -> dict:
    """The one JSON style of every ``--json`` output: ``command``, ``robot`` (when there is one),
    the robot's ``joint_names`` and ``joint_units`` (joint vectors are lists base to tip in those
    units), then the command's fields; SI units, lengths in m with ``_m`` in the key, times ``_s``."""
    out: dict = {"command": command}
    if ps is not None:
        out.update(robot=ps.name, joint_names=list(ps.joint_names), joint_units=list(ps.units))
    out.update(fields)
    return out
