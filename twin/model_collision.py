"""Collision verdicts of any robot model's body in a scene: the arm against the obstacles, the
ground and itself, in any PyBullet client — a twin's ``in_collision`` for an arm that is not a
family's (a URDF's :class:`~armtwin.urdf.RobotModel` loaded by
:class:`~armtwin.twin.model_body.ModelBody`).

Self-collision is PyBullet's (``URDF_USE_SELF_COLLISION``: parent-child pairs skipped) minus the
pairs that touch in every sampled joint state (real meshes often touch a grandparent at every
pose: an SRDF's "disable_collisions" list, found here by sampling and listed in
:attr:`ModelCollision.allowed`). A contact counts when it is deeper than
:data:`~armtwin.twin.twin.CONTACT_TOLERANCE` and a fresh closest-point query confirms it (the
twin's rule: no verdict depends on the state checked before). Bodies of the client that are not
this arm or its obstacles are ignored (a shared client may hold others).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ._bullet import pb
from .model_body import ModelBody
from .scene import Scene
from .scene_bodies import add_scene_bodies
from .contact import CONTACT_TOLERANCE, confirmed

if TYPE_CHECKING:
    from armtwin.urdf import ParameterSet, RobotModel

__all__ = ["ModelCollision"]

#: joint states sampled to find the pairs that always touch
ALWAYS_SAMPLES = 64


class ModelCollision:
    """``model``'s body and ``scene``'s obstacles in ``client`` (see the module docstring).
    ``params``: the parameter set of a family model."""

    def __init__(self, model: "RobotModel", scene: Scene, client: int, *, params: "ParameterSet | None" = None,
                 seed: int = 0) -> None:
        self.model, self.scene, self.client = model, scene, client
        flags = pb.URDF_USE_SELF_COLLISION | pb.URDF_USE_IMPLICIT_CYLINDER
        self.body = ModelBody(model, client, params=params, flags=flags)
        self.robot = self.body.body
        self.obstacles = add_scene_bodies(scene, client)
        self.name_of = {bid: name for name, bid in self.obstacles.items()}
        self.link_name = {i: n for n, i in self.body.link_index.items()}
        self.allowed = self._always_touching(seed)
        for a, b in self.allowed:
            ia, ib = self.body.link_index.get(a), self.body.link_index.get(b)
            if ia is not None and ib is not None:
                pb.setCollisionFilterPair(self.robot, self.robot, ia, ib, 0, physicsClientId=client)
            else:
                link, other = (a, b) if ia is not None else (b, a)
                pb.setCollisionFilterPair(self.robot, self.obstacles[other], self.body.link_index[link], -1, 0,
                                          physicsClientId=client)
        self.checks = 0

    def _pairs_now(self) -> set[tuple[str, str]]:
        c, rid = self.client, self.robot
        pb.performCollisionDetection(physicsClientId=c)
        found = set()
        for pt in pb.getContactPoints(bodyA=rid, physicsClientId=c):
            if (pt[2] == rid or pt[2] in self.name_of) and pt[8] < -CONTACT_TOLERANCE and confirmed(pt, c):
                a = self.link_name[pt[3]]
                b = self.link_name[pt[4]] if pt[2] == rid else self.name_of.get(pt[2], "?")
                found.add((min(a, b), max(a, b)))
        return found

    def _always_touching(self, seed: int) -> frozenset[tuple[str, str]]:
        """Pairs in contact at the zero state and at every one of :data:`ALWAYS_SAMPLES` seeded
        random joint states (links touching through their structure, the base on the ground)."""
        rng = np.random.default_rng(seed)
        m = self.model
        Q = np.vstack([np.clip(np.zeros(m.nq), m.lower, m.upper), rng.uniform(m.lower, m.upper, (ALWAYS_SAMPLES, m.nq))])
        common: set[tuple[str, str]] | None = None
        for q in Q:
            self.body.set_q(q)
            pairs = self._pairs_now()
            common = pairs if common is None else common & pairs
            if not common:
                break
        return frozenset(common or ())

    def contacts(self, q) -> list[tuple[str, str]]:
        """Colliding pairs (link or obstacle names) at joint state ``q``."""
        self.body.set_q(q)
        return sorted(self._pairs_now())

    def collides(self, q) -> bool:
        """Whether joint state ``q`` (nq,) collides (the limits are the caller's to check)."""
        self.checks += 1
        c, rid = self.client, self.robot
        self.body.set_q(q)
        pb.performCollisionDetection(physicsClientId=c)
        mine = self.name_of
        return any((pt[2] == rid or pt[2] in mine) and pt[8] < -CONTACT_TOLERANCE and confirmed(pt, c)
                   for pt in pb.getContactPoints(bodyA=rid, physicsClientId=c))

    def remove(self) -> None:
        """Take the arm and the obstacles out of the client."""
        for bid in self.obstacles.values():
            pb.removeBody(bid, physicsClientId=self.client)
        self.body.remove()
