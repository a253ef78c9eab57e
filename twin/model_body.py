"""Any :class:`~armtwin.urdf.RobotModel` as a PyBullet body, joints addressed by name.

The body comes from the model's URDF (a family's generated text, or the user's file with every
mesh path made absolute by :func:`armtwin.urdf.urdf_with_absolute_meshes`, so the temporary copy
PyBullet loads finds them). The chain's joints are set from a joint vector, the joints off the
chain at the model's holds; :meth:`ModelBody.link_frames` reads every link's URDF frame back in
the model's base frame — the reference the numpy FK is tested against, and the first step of a
twin for any arm (``Twin`` itself still loads the family URDFs).
"""

from __future__ import annotations

import os
import tempfile
from typing import TYPE_CHECKING, Sequence

import numpy as np

from armtwin.errors import ArmtwinError

from ._bullet import pb

if TYPE_CHECKING:
    from armtwin.urdf import ParameterSet, RobotModel

__all__ = ["ModelBody"]


def _quat_matrix(q: Sequence[float]) -> np.ndarray:
    x, y, z, w = (float(v) for v in q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


class ModelBody:
    """``model`` loaded into PyBullet client ``client`` (fixed base at the world origin).

    ``params``: the parameter set of a family model (its URDF is generated); a model from a URDF
    file loads that file. ``flags``: PyBullet's ``loadURDF`` flags (default: implicit cylinders;
    masses and inertias do not matter to frames or contacts).
    """

    def __init__(self, model: "RobotModel", client: int, *, params: "ParameterSet | None" = None,
                 flags: int | None = None) -> None:
        from armtwin.urdf import urdf_with_absolute_meshes

        self.model = model
        self.client = client
        if params is not None:
            text = params.urdf()
        elif model.source is not None:
            text = urdf_with_absolute_meshes(model.source)
        else:
            raise ArmtwinError(f"{model.name}: a model without a URDF file needs its parameter set (params=...)")
        fl = pb.URDF_USE_IMPLICIT_CYLINDER if flags is None else flags
        fd, path = tempfile.mkstemp(prefix="armtwin-model-", suffix=".urdf")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(text)
            try:
                self.body = pb.loadURDF(path, useFixedBase=True, flags=fl, physicsClientId=client)
            except pb.error as exc:
                raise ArmtwinError(f"{model.where}: PyBullet cannot load the URDF ({exc})") from None
        finally:
            os.unlink(path)
        self.link_index: dict[str, int] = {model.root: -1}
        self.joint_index: dict[str, int] = {}
        for i in range(pb.getNumJoints(self.body, physicsClientId=client)):
            info = pb.getJointInfo(self.body, i, physicsClientId=client)
            self.joint_index[info[1].decode()] = i
            self.link_index[info[12].decode()] = i
        lost = [n for n in (*model.joint_names, *model.held) if n not in self.joint_index]
        if lost:
            raise ArmtwinError(f"{model.where}: PyBullet's body has no joints {', '.join(lost)}")
        self._chain = [self.joint_index[n] for n in model.joint_names]
        self._held = [(self.joint_index[n], v + model.joint(n).offset) for n, v in model.held.items()]

    def set_q(self, q: object) -> None:
        """Set the chain to ``q`` (nq,) and the joints off the chain to their holds."""
        arr = np.asarray(q, dtype=float).reshape(self.model.nq)
        offs = [j.offset for j in self.model.joints]
        for idx, v, off in zip(self._chain, arr, offs):
            pb.resetJointState(self.body, idx, float(v + off), physicsClientId=self.client)
        for idx, v in self._held:
            pb.resetJointState(self.body, idx, float(v), physicsClientId=self.client)

    def _world(self, link: str) -> np.ndarray:
        T = np.eye(4)
        idx = self.link_index[link]
        if idx < 0:
            return T
        st = pb.getLinkState(self.body, idx, computeForwardKinematics=True, physicsClientId=self.client)
        T[:3, :3] = _quat_matrix(st[5])
        T[:3, 3] = st[4]
        return T

    def link_frames(self, Q: object, links: Sequence[str] | None = None) -> np.ndarray:
        """base2link transforms (N, L, 4, 4) of ``links`` (default: every link of the model, in
        ``model.link_names`` order) at the joint states ``Q`` (N, nq), as PyBullet computes them."""
        names = list(self.model.link_names if links is None else links)
        lost = [n for n in names if n not in self.link_index]
        if lost:
            raise ArmtwinError(f"PyBullet's body has no links {', '.join(lost)}")
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        out = np.empty((len(Q), len(names), 4, 4))
        for i, q in enumerate(Q):
            self.set_q(q)
            base_inv = np.linalg.inv(self._world(self.model.base))
            for k, n in enumerate(names):
                out[i, k] = base_inv @ self._world(n)
        return out

    def link_aabb(self, q: object, link: str) -> np.ndarray:
        """PyBullet's axis-aligned box (2, 3) around ``link``'s collision shapes at ``q``, in the
        model's base frame axes (the root's, translated: exact where the base is the root), with
        PyBullet's collision margin."""
        if link not in self.link_index:
            raise ArmtwinError(f"PyBullet's body has no link {link!r}")
        self.set_q(q)
        lo, hi = pb.getAABB(self.body, self.link_index[link], physicsClientId=self.client)
        return np.array([lo, hi], dtype=float) - self._world(self.model.base)[:3, 3]

    def remove(self) -> None:
        """Take the body out of the client."""
        pb.removeBody(self.body, physicsClientId=self.client)
