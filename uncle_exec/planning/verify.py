"""Independent re-check of planned paths with PyBullet's own collision queries.

The planner's checker (spheres + coal) is not used here: each path is densified so that the TCP moves
at most ``tcp_spacing`` (and every link at most ``link_spacing``) between states, the PyBullet arm is
teleported to every state and ``getClosestPoints`` is asked for contacts against the given bodies.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..robot import PyBulletRobot, RobotModel

FINGER_LINKS = ("finger_left", "finger_right")


@dataclass
class Contact:
    """A contact found by the re-check: segment, state index, robot link name, body label, distance [m]."""

    segment: str
    index: int
    link: str
    body: str
    distance: float


@dataclass
class RecheckReport:
    """Outcome: ``contacts`` (empty = clean), states checked, min distance seen per body [m]."""

    contacts: list[Contact] = field(default_factory=list)
    states: int = 0
    min_distance: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.contacts


def densify_tcp(robot: RobotModel, path: np.ndarray, tcp_spacing: float = 0.001, link_spacing: float = 0.002
                ) -> np.ndarray:
    """(m, 6) states along ``path`` (n, 6) with TCP steps ≤ ``tcp_spacing`` and joint steps ≤ link_spacing / 1 m."""
    path = np.atleast_2d(np.asarray(path, dtype=float))
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(np.ceil(np.abs(b - a).max() / link_spacing)))  # 1 m lever arm bound
        while True:
            Q = a + (b - a) * (np.arange(0, n + 1)[:, None] / n)
            P = np.array([robot.fk(q)[:3, 3] for q in Q])
            if np.linalg.norm(np.diff(P, axis=0), axis=1).max() <= tcp_spacing or n > 100000:
                break
            n *= 2
        out.append(Q[1:])
    return np.concatenate(out, axis=0)


def recheck_plan(robot: RobotModel, arm: PyBulletRobot, plan, bodies: dict[str, int], target: str | None = None,
                 tcp_spacing: float = 0.001, margin: float = 0.0) -> RecheckReport:
    """:func:`recheck_segments` for a ``PickPlan`` with the fingers at the plan's ``finger_width``."""
    arm.set_finger_width(plan.finger_width)
    try:
        return recheck_segments(robot, arm, plan.segments, bodies, target, tcp_spacing, margin)
    finally:
        arm.set_finger_width(robot.gripper_max_width)


def recheck_segments(robot: RobotModel, arm: PyBulletRobot, segments, bodies: dict[str, int],
                     target: str | None = None, tcp_spacing: float = 0.001, margin: float = 0.0) -> RecheckReport:
    """Re-check ``segments`` (objects with ``name`` and ``q`` (n, 6)) against PyBullet ``bodies`` (label → body id).

    The ``target`` body may touch the fingers in ``approach`` and is ignored in ``lift``/``retreat``/``place``
    (it is held). A contact is a closest-point distance < ``margin`` (0: touching or penetrating).
    """
    import pybullet as p

    cid = arm.client
    names = {idx: name for name, idx in arm.link_index.items()}
    finger_idx = {arm.link_index[n] for n in FINGER_LINKS}
    rep = RecheckReport(min_distance={b: float("inf") for b in bodies})
    for seg in segments:
        Q = densify_tcp(robot, seg.q, tcp_spacing)
        rep.states += len(Q)
        moving = [j for n, j in arm.link_index.items() if j >= 0 and n not in ("link00", "tcp")]
        by_body = {b: label for label, b in bodies.items()}
        for i, q in enumerate(Q):
            arm.set_q(q)
            near = set()
            for j in moving:  # broad phase: bodies overlapping the links' AABBs (+1 cm)
                lo, hi = p.getAABB(arm.body_id, j, physicsClientId=cid)
                for b, _ in p.getOverlappingObjects(np.subtract(lo, 0.01), np.add(hi, 0.01), physicsClientId=cid) or ():
                    if b in by_body:
                        near.add(b)
            for body in near:
                label = by_body[body]
                held = label == target and seg.name in ("lift", "retreat", "place")
                if held:
                    continue
                for c in p.getClosestPoints(arm.body_id, body, max(margin, 0.0) + 0.01, physicsClientId=cid):
                    d, link = float(c[8]), int(c[3])
                    if label == target and seg.name == "approach" and link in finger_idx:
                        continue
                    if link == -1 or names.get(link) == "link00":
                        continue  # the fixed base link may rest on its pedestal
                    rep.min_distance[label] = min(rep.min_distance[label], d)
                    if d < margin:
                        rep.contacts.append(Contact(seg.name, i, names.get(link, str(link)), label, d))
    return rep
