"""Per-family defaults of the table environments (each family's module holds them as
``Family.tasks``; :data:`FAMILY_DEFAULTS` is the view keyed by family name).

Every entry is reachable by the family's built-in robot in its default scene (hebi-rrr in
``default-rrr``, makeblock-rrp in ``default-rrp``) at the default 16 bins per joint; the
environments check any goal at construction and raise ArmtwinError when it cannot be reached.

- ``goal``: Reach's target TCP (x, y, z) in metres, base frame.
- ``pick``, ``place``: PickPlace's pick and place points (m).
- ``tolerance``: radius (m) of the target regions around those points.
- ``held_radius``: radius (m) of the sphere held between pick and place.
"""

from __future__ import annotations

from typing import Any

from armtwin.errors import ArmtwinError

DEFAULT_BINS = 16


def _table() -> dict[str, dict]:
    from dataclasses import asdict

    from armtwin.urdf import FAMILIES

    return {name: asdict(f.tasks) for name, f in FAMILIES.items() if f.tasks is not None}


#: family name -> its task defaults (each family's module holds them: ``Family.tasks``)
FAMILY_DEFAULTS: dict[str, dict] = _table()


def resolve(family: str | None, key: str, value: Any) -> Any:
    """``value``, or the family's default for ``key`` when it is None (``family`` None: a URDF
    robot, whose tolerance and held sphere have the general defaults and whose points must be
    given)."""
    if value is not None:
        return value
    from armtwin.urdf import get_family

    if family is None:
        from armtwin.urdf.robot import TASK_HELD_RADIUS_M, TASK_TOLERANCE_M

        defaults = {"tolerance": TASK_TOLERANCE_M, "held_radius": TASK_HELD_RADIUS_M}
        if key in defaults:
            return defaults[key]
        raise ArmtwinError(f"no default {key} for a URDF robot (only a robot family has task defaults); "
                           f"pass {key}= explicitly")
    tasks = get_family(family).tasks
    if tasks is None:
        raise ArmtwinError(f"no default {key} for robot family {family!r} (its module defines no task "
                           f"defaults); pass {key}= explicitly")
    return getattr(tasks, key)
