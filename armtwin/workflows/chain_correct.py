"""A URDF robot's self-correction (:mod:`armtwin.workflows.self_correct`): the estimated
quantities are the chain's identifiable origin translations (:func:`chain_estimated`, the TCP affine
in them: :class:`ChainAffine`), a corrected twin is the URDF with them rewritten
(:func:`write_corrected_urdf`)."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable

import numpy as np

from armtwin.errors import ArmtwinError

__all__ = ["ChainAffine", "chain_estimated", "write_corrected_urdf"]


class ChainAffine:
    """A URDF chain's TCP, affine in the named origin translations ``names``: ``tcp(q) = Y(q) @ p
    + c(q)``, ``Y`` the chain regressor (exact: the rotations do not depend on the translations),
    ``c(q) = tcp(q) - Y(q) @ p0`` with ``p0`` the model's values (the
    :class:`~armtwin.identify.online.AffineModel` of :class:`~armtwin.identify.OnlineEstimator`)."""

    def __init__(self, model: Any, names: tuple[str, ...]):
        self.model = model
        self.param_names = tuple(names)
        self.p0 = np.array([model.parameter(k) for k in self.param_names], dtype=float)

    def rows(self, Q: Any) -> np.ndarray:
        """``Y`` (K, 3, n) of joint states (K, nq), in one pass."""
        from armtwin.identify.chain import chain_regressor

        return chain_regressor(self.model, Q, self.param_names)

    def Y(self, q: Any) -> np.ndarray:
        return self.rows(q)[0]

    def c(self, q: Any) -> np.ndarray:
        return np.asarray(self.model.tcp(q), dtype=float).reshape(3) - self.Y(q) @ self.p0  # xyz


def chain_estimated(robot: Any) -> tuple[ChainAffine, Any]:
    """The :class:`ChainAffine` of a URDF robot's identifiable origin translations, and the
    :class:`~armtwin.identify.chain.Identifiability` report (what is held, and why)."""
    from armtwin.identify.chain import analyse_identifiability

    model = robot.model()
    report = analyse_identifiability(model, model.parameter_names(offsets=False))
    if not report.identifiable:
        raise ArmtwinError(f"{robot.name}: no origin translation of the chain {model.base} -> {model.tip} moves the "
                           "TCP; expected a chain whose TCP the joints move (choose --tip)")
    return ChainAffine(model, report.identifiable), report


def write_corrected_urdf(robot: Any, values: dict[str, float], toml_path: Path, urdf_path: Path,
                         write_new: Callable[[Path, str], None]) -> tuple[Any, str]:
    """Write ``robot``'s URDF with ``values`` (named origin components, absolute) in its joint
    origins to ``urdf_path`` (every mesh path absolute, so it loads from any folder) and a robot
    TOML naming it, with the robot's limits, mapping and home, to ``toml_path`` (both by
    ``write_new``: FileExistsError when one is there, and then neither is left). Returns the new
    :class:`~armtwin.urdf.UrdfRobot` and the URDF text its twin loads; ArmtwinError when the
    rewritten URDF does not load as a valid robot (nothing is left then)."""
    import tempfile
    from dataclasses import replace

    from armtwin.identify.chain_rewrite import chain_urdf_text
    from armtwin.urdf import load_robot

    model = robot.model()
    with tempfile.TemporaryDirectory() as tmp:
        absolute = Path(tmp) / "absolute.urdf"
        absolute.write_text(robot.urdf(), encoding="utf-8")
        text, _ = chain_urdf_text(absolute, values, model=model)
    write_new(urdf_path, text)
    try:
        loaded = load_robot(urdf_path, base=model.base, tip=model.tip)
        new = replace(robot, name=toml_path.stem, kinematics=loaded.model(), source=str(toml_path))
        new.validate()
        write_new(toml_path, new.to_toml())
    except BaseException:
        os.unlink(urdf_path)
        raise
    return new, new.urdf()
