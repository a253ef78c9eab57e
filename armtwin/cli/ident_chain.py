"""``identify`` and ``suggest-poses`` for a URDF robot: calibration of any chain over named model
quantities (:mod:`armtwin.identify.chain`): the identifiability report, lstsq or nonlinear fits
with standard errors and the condition number, D-optimal poses for the identifiable parameters,
and ``--write-urdf`` rewriting exactly the identified origins of the robot's URDF. The family
robots keep the commands of :mod:`armtwin.cli.ident` (their lengths, the paper's per-point method).
"""

from __future__ import annotations

import sys

import numpy as np

from armtwin.errors import ArmtwinError
from armtwin.io import atomic_write

from .common import print_json

#: random candidate poses a URDF robot's suggest-poses picks from (seeded)
CANDIDATES = 2000


def _key(q) -> int:
    return hash(np.asarray(q, dtype=float).tobytes())


def cmd_identify_chain(args, robot, read) -> int:
    """``identify`` of a URDF robot (the outputs were checked by the caller; ``read()`` gives the
    measurements: a CSV, or a recording matched as for a family)."""
    from armtwin.identify import analyse_identifiability, identify_chain
    from armtwin.identify.chain_rewrite import rewrite_chain_urdf

    if args.method == "per-point":
        raise ArmtwinError(f"--method per-point is the paper's method for a robot family's lengths; {robot.name} is "
                           "a URDF robot: expected --method lstsq or nonlinear")
    if args.write_params:
        raise ArmtwinError(f"--write-params writes a family parameter set; {robot.name} is a URDF robot: expected "
                           "--write-urdf OUT (the URDF with the identified joint origins)")
    if args.urdf:
        raise ArmtwinError(f"--urdf names the URDF of a parameter set; {robot.name} is its own URDF "
                           f"({robot.urdf_path}): expected --write-urdf OUT alone")
    if args.zero_x is not None:
        raise ArmtwinError("--zero-x belongs to the per-point method of a robot family; expected it without a URDF robot")
    model = robot.model()
    meas = read()
    names = model.parameter_names(offsets=args.method == "nonlinear")
    report = analyse_identifiability(model, names)
    fit = identify_chain(model, meas.q, meas.tcp, method=args.method, sigma=meas.sigma, identifiability=report)
    log = sys.stderr if args.json else sys.stdout
    if args.json:
        print_json(dict(fit.to_json(), robot=robot.name, measurements=meas.path, joint_names=list(model.joint_names)))
    else:
        log.write(f"{robot.name} (URDF, {model.nq} joints: {model.base} -> {model.tip}) from {meas.path}: "
                  f"{len(report.identifiable)} of {len(report.candidates)} parameters identifiable from TCP "
                  f"positions, {len(report.held)} held\n")
        log.write("\n".join(fit.lines()) + "\n")
    if args.write_urdf:
        changes = rewrite_chain_urdf(robot.urdf_path, fit.parameters, args.write_urdf, force=args.force, model=model)
        log.write(f"wrote URDF {args.write_urdf} ({len(changes)} origin attributes changed, every other byte kept)\n")
        for joint, key, old, new in changes:
            log.write(f"  {joint} origin {key}: {old or '(none)'} -> {new}\n")
    return 0


def cmd_suggest_chain(args, robot, scene) -> int:
    """``suggest-poses`` of a URDF robot: ``args.k`` D-optimal poses among seeded random
    candidates that are collision-free and reached from home on a straight joint line the twin
    checks (how ``measure`` moves a URDF robot)."""
    from armtwin.identify import analyse_identifiability, read_measurements, suggest_chain_poses
    from armtwin.twin import Twin
    from armtwin.workflows.measure_campaign import straight_line_free

    model = robot.model()
    given = read_measurements(args.given, robot, limits=robot).q if args.given else None
    rng = np.random.default_rng(args.seed)
    count = args.candidates or CANDIDATES
    Q = rng.uniform(robot.lower, robot.upper, size=(count, model.nq))
    report = analyse_identifiability(model, model.parameter_names(offsets=args.offsets))
    with Twin(robot, scene) as twin:
        cand = Q[~twin.check_batch(Q)[0]]
        # pick D-optimally, then keep the picks reached from home on a free straight line; drop
        # the others from the candidates and pick again (the line checks are the costly part)
        reached: dict[int, bool] = {}
        while True:
            if args.k > len(cand):
                raise ArmtwinError(f"cannot pick {args.k} poses from {len(cand)} of {count} random joint states that "
                                   f"are collision-free and reached from home {robot.home.round(4).tolist()} on a "
                                   "straight joint line; expected fewer poses, more --candidates or a scene that "
                                   "leaves room for the arm")
            idx = suggest_chain_poses(model, cand, args.k, given_q=given, identifiability=report)
            bad = [int(i) for i in idx if not reached.setdefault(_key(cand[i]), straight_line_free(twin, robot.home,
                                                                                                 cand[i]))]
            if not bad:
                break
            cand = np.delete(cand, bad, axis=0)
    text = ",".join(model.joint_names) + "\n" + "".join(",".join(f"{v:.9g}" for v in cand[i]) + "\n" for i in idx)
    sys.stderr.write(f"{len(report.identifiable)} of {len(report.candidates)} parameters identifiable from TCP "
                     f"positions; held: {len(report.held)}\n")
    for line in report.lines():
        sys.stderr.write(f"  {line}\n")
    if args.output:
        atomic_write(args.output, text)
        sys.stderr.write(f"wrote {len(idx)} poses to {args.output} (D-optimal for {len(report.identifiable)} "
                         f"parameters, from {len(cand)} collision-free candidates of {count}, each reached from "
                         "home on a straight joint line)\n")
    else:
        sys.stdout.write(text)
    return 0
