"""Pick-and-place on an arm: a planned task (:func:`armtwin.rl.pickplace.plan_pick_place`, or a
path file that ``armtwin pick-place -o`` wrote) driven through the safety layer, with the
gripper acting between the motions.

The joint path is split at the gripper events; each piece runs with
:func:`armtwin.bridge.execute_path`, then the gripper closes or opens and the safety twin holds
(or lets go of) the object, so the lift and the carry are collision-checked with it. The TCP
error on the arm is taken at the grasp and at the release: the simulated arm's true TCP, or on
hardware the twin's TCP at the measured joints. The report is one JSON-able dict.
"""

from __future__ import annotations

import time

import numpy as np

from armtwin.errors import ArmtwinError


def split_at_events(path_q, events) -> list[tuple[np.ndarray, str | None]]:
    """``[(path piece, gripper action after it or None), ...]`` from a joint path (N, nq) and
    ``events`` ``[(index into path_q, "close" | "open"), ...]`` (the action follows that point)."""
    path_q = np.asarray(path_q, dtype=float)
    pieces, start = [], 0
    for index, action in sorted(events, key=lambda e: e[0]):
        if not 0 <= index < len(path_q) or action not in ("close", "open"):
            raise ArmtwinError(f"gripper event ({index}, {action!r}) is not an open/close at a point of the "
                               f"{len(path_q)}-point path")
        pieces.append((path_q[start:index + 1], action))
        start = index + 1
    if start < len(path_q):
        pieces.append((path_q[start:], None))
    return pieces


def run_task(arm, gripper, pieces, *, held_radius: float | None, pick=None, place=None, measure_tcp=None,
             settle_tol: "float | np.ndarray" = 0.002, on_sample=None) -> dict:
    """Drive ``pieces`` (:func:`split_at_events`) on ``arm`` (a :class:`~armtwin.bridge.SafeArm`)
    with ``gripper``. ``measure_tcp()`` gives the arm's TCP (default: the safety twin's TCP at the
    measured joints). Returns ``{ok, pick_error_m, place_error_m, gripper, seconds, wall_seconds,
    final_q}``; ``ok`` is False when the simulated gripper closed on nothing."""
    from armtwin.bridge import execute_path

    twin, ps = arm.twin, arm.twin.params
    clock = arm.backend.clock

    def tcp_now():
        if measure_tcp is not None:
            return np.asarray(measure_tcp(), dtype=float)
        return twin.tcp(np.clip(arm.read().q, ps.lower, ps.upper))

    t0, w0 = clock(), time.perf_counter()
    events: list[dict] = []
    errors: dict[str, float | None] = {"close": None, "open": None}
    targets = {"close": pick, "open": place}
    grasped = True
    twin.set_held(None)
    try:
        for piece, action in pieces:
            if len(piece):
                execute_path(arm, piece, settle_tol=settle_tol, on_sample=on_sample)
            if action is None:
                continue
            arm.backend.sleep(0.1)                     # come to rest before the gripper acts
            tcp = tcp_now()
            if targets[action] is not None:
                errors[action] = float(np.linalg.norm(tcp - np.asarray(targets[action], dtype=float)))
            state = gripper.close_grip() if action == "close" else gripper.open_grip()
            event = {"t": round(float(clock() - t0), 4), "action": action, "state": state,
                     "tcp": [float(v) for v in tcp]}
            sim_events = getattr(gripper, "events", None)
            if sim_events and sim_events[-1].get("grasped") is not None:
                event["grasped"] = bool(sim_events[-1]["grasped"])
                grasped &= event["grasped"]
            events.append(event)
            twin.set_held(held_radius if action == "close" else None)
    finally:
        twin.set_held(None)
    return {"ok": bool(grasped), "pick_error_m": errors["close"], "place_error_m": errors["open"], "gripper": events,
            "seconds": round(float(clock() - t0), 3), "wall_seconds": round(time.perf_counter() - w0, 3),
            "final_q": [float(v) for v in arm.read().q]}


#: the ``format`` entry of a task file; files of ``TASK_FORMATS`` are read, older ones (without
#: the checksum over their arrays) are refused with a request to plan again
TASK_FORMAT = "armtwin-task-3"
TASK_FORMATS = (TASK_FORMAT,)
OLD_TASK_FORMATS = ("armtwin-task-1", "armtwin-task-2")


def save_task(path, plan, ps, scene) -> None:
    """Write ``plan`` (a :class:`~armtwin.rl.pickplace.TaskPlan`) as a path file ``execute``
    takes: ``path_q`` (N, nq) and the robot's ``joint_names``, the robot (TOML), the scene as data with its hash (mesh
    files by absolute path and checksum, as a policy file holds it:
    :func:`armtwin.rl.policy_io.scene_data`), the gripper events (``gripper_index``,
    ``gripper_action``), ``held_radius``, ``pick`` and ``place``, and the checksum over them
    (:func:`armtwin.io.npz_bytes`; atomic)."""
    import json

    from armtwin.io import atomic_write, npz_bytes
    from armtwin.rl.policy_io import scene_data

    events = plan.gripper_events()
    atomic_write(path, npz_bytes(dict(
        format=np.array(TASK_FORMAT), path_q=plan.path_q(), robot=np.array(ps.name),
        joint_names=np.array(list(ps.joint_names)),
        ps_toml=np.array(ps.to_toml()), scene=np.array(json.dumps(scene_data(scene))),
        scene_hash=np.array(scene.hash()), gripper_index=np.array([i for i, _ in events], dtype=np.int64),
        gripper_action=np.array([a for _, a in events]), held_radius=np.array(float(plan.held_radius)),
        pick=np.asarray(plan.pick, dtype=float), place=np.asarray(plan.place, dtype=float)), compress=False))
