"""Running a pick-and-place on an arm from the command line (``pick-place --backend``, and
``execute`` of a task file): the backend and gripper options, and one routine that opens both,
drives the task through the safety layer and returns the report
(:func:`armtwin.workflows.pick_place.run_task`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from armtwin.rl import Grid


def add_gripper_arg(p) -> None:
    p.add_argument("--gripper-port", metavar="DEV",
                   help="serial port of a gripper board (the firmware built with 'pio run -e gripper'); the sim "
                   "backend simulates its gripper, a Makeblock board without this option is asked itself")


def run_on_arm(args, ps, scene, path_q, events, *, held_radius, pick=None, place=None, view=None,
               command: str = "pick-place", bins: "int | tuple | Grid" = 24, backend=None) -> dict:
    """Open the backend of ``args`` and its gripper, drive ``path_q`` with the gripper ``events``
    from where the arm stands (joined by :func:`armtwin.workflows.travel.path_from`, on a table of
    ``bins`` per joint when a straight segment is not proven free) through the safety layer (every
    cycle on the stream of ``args``' outputs, live server and ``view``, when any); the report of
    :func:`~armtwin.workflows.pick_place.run_task` plus the backend's name (and, on the simulated
    arm, where the object ended up). ``backend``: one opened (and checked) already, else one from
    ``args``."""
    from armtwin.bridge import SafeArm, SimGripper, open_gripper
    from armtwin.twin import Twin
    from armtwin.workflows.pick_place import run_task, split_at_events
    from armtwin.workflows.travel import arm_q, path_from, settle_tolerance

    from .hil import backend_from_args, stream_feed, stream_outputs

    if backend is None:
        backend = backend_from_args(args, ps, scene)
    sim = args.backend == "sim"
    streaming = bool(stream_outputs(args)) or getattr(args, "foxglove", None) is not None or view is not None
    feed = None
    with Twin(ps, scene) as twin, backend:
        gripper = open_gripper(backend, port=getattr(args, "gripper_port", None),
                               objects=[pick] if sim and pick is not None else None)
        gripper.connect()
        try:
            feed = stream_feed(args, ps, scene, backend, command, view) if streaming else None
            on_sample = None if feed is None else feed.on_state
            arm = SafeArm(backend, twin)
            path_q, lead = path_from(twin, arm_q(arm), path_q, bins=bins,
                                     cache_dir=False if getattr(args, "no_cache", False) else None)
            events = [(i + lead, action) for i, action in events]
            report = run_task(arm, gripper, split_at_events(path_q, events), held_radius=held_radius, pick=pick,
                              place=place, measure_tcp=backend.true_tcp if sim else None,
                              settle_tol=settle_tolerance(ps, 0.0005), on_sample=on_sample)
            report["lead_in_points"] = lead
            if isinstance(gripper, SimGripper) and pick is not None:
                report["object_final_m"] = [float(v) for v in np.asarray(gripper.object_positions()[0])]
        finally:
            gripper.close()
            if feed is not None:
                feed.close()
                feed.sampler.twin.close()
    report["backend"] = args.backend
    return report
