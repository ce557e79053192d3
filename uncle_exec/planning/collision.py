"""The planner's collision world: the Z1 harvester against the modelled obstacles, many states at once.

Two phases per batch of configurations (robot base frame):

1. broad phase in numpy: the conservative sphere model (:class:`SphereModel`) against distance lower
   bounds of every obstacle, and sphere pairs for self-collision. A state with no flagged pair is free.
2. narrow phase with coal for the flagged (state, robot primitive, obstacle) triples only — the exact
   primitives of ``RobotModel.geom_model`` with ``security_margin``; self-collision flags go through
   ``pinocchio.computeCollisions``. So the answer is exact for the modelled shapes; the spheres only
   decide what needs the exact test.

Every obstacle must stay more than ``margin + resolution / 2`` away from the robot at a checked state.
With :meth:`CollisionWorld.check_edge` spacing states so that no robot point moves more than
``resolution`` between neighbours, every point of the continuous motion is within ``resolution / 2``
of a checked state's point: the whole edge keeps at least ``margin`` from every obstacle.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..geometry import ObstacleSpec
from ..robot import RobotModel
from .kinematics import BatchKinematics, SphereModel, displacement_weights
from .obstacles import DistanceBound, coal_shape, validate_spec

log = logging.getLogger(__name__)

FINGER_GEOMS = ("finger_left", "finger_right")


@dataclass
class CheckContext:
    """What one motion phase allows.

    Attributes:
        ignore: names of obstacles the fingers may touch (the target fruit in the final approach).
        ignore_all_links: names of obstacles ignored by every link (the target fruit once attached).
        attached_radius: radius [m] of a fruit held at the TCP (checked against the obstacles), or None.
        label: phase name for logs.
    """

    ignore: tuple[str, ...] = ()
    ignore_all_links: tuple[str, ...] = ()
    attached_radius: float | None = None
    label: str = "transit"


@dataclass
class CheckStats:
    """Counters of one query: states checked, narrow-phase coal calls, edges checked."""

    states: int = 0
    narrow: int = 0
    edges: int = 0
    seconds: float = 0.0

    def add(self, other: CheckStats) -> None:
        self.states += other.states
        self.narrow += other.narrow
        self.edges += other.edges
        self.seconds += other.seconds


@dataclass
class _Obstacle:
    spec: ObstacleSpec
    T_base_obs: np.ndarray
    bound: DistanceBound
    shape: object
    transform: object


class CollisionWorld:
    """Robot vs obstacles (+ self-collision), in the robot base frame.

    Args:
        robot: the loaded :class:`RobotModel`.
        obstacles: obstacle specs in the *world* frame (only the ones the profile models).
        T_world_base: (4, 4) robot base pose in the world.
        margin: distance [m] kept from every obstacle.
        resolution: largest displacement [m] of any robot point between checked states of an edge.
    """

    def __init__(self, robot: RobotModel, obstacles: list[ObstacleSpec], T_world_base: np.ndarray,
                 margin: float = 0.002, resolution: float = 0.002):
        import coal

        self.robot = robot
        self.margin = float(margin)
        self.resolution = float(resolution)
        self.eff_margin = self.margin + self.resolution / 2.0
        self.T_world_base = np.asarray(T_world_base, dtype=float)
        T_base_world = np.linalg.inv(self.T_world_base)
        self.kin = BatchKinematics(robot)
        spheres = SphereModel.from_robot(robot)
        self.self_spheres = spheres
        self.spheres = spheres.subset(spheres.joint > 0)  # the fixed base link cannot move into anything
        self.weights = displacement_weights(robot, spheres)
        geoms = robot.geom_model.geometryObjects
        self.geom_names = [g.name for g in geoms]
        self.geom_is_finger = np.array([any(g.name.startswith(f) for f in FINGER_GEOMS) for g in geoms])
        self.geom_placements = [np.array(g.placement.homogeneous) for g in geoms]
        self.geom_joint = np.array([int(g.parentJoint) for g in geoms])
        self.tcp_in_j6 = np.array(robot.pin_model.frames[robot.tcp_frame_id].placement.homogeneous)
        self.obstacles: list[_Obstacle] = []
        for spec in obstacles:
            validate_spec(spec)
            T = T_base_world @ np.asarray(spec.pose, dtype=float)
            self.obstacles.append(_Obstacle(spec, T, DistanceBound(spec, T), coal_shape(spec),
                                            coal.Transform3s(T[:3, :3], T[:3, 3])))
        self.names = [o.spec.name for o in self.obstacles]
        if self.obstacles:
            self.obs_centres = np.array([o.T_base_obs[:3, 3] for o in self.obstacles])
            self.obs_radii = np.array([o.bound.bound_radius for o in self.obstacles])
        else:
            self.obs_centres = np.zeros((0, 3))
            self.obs_radii = np.zeros(0)
        # self-collision sphere pairs from the robot's filtered geometry pairs
        pairs = {(cp.first, cp.second) for cp in robot.geom_model.collisionPairs}
        g = self.self_spheres.geom
        a, b = np.triu_indices(len(g), k=1)
        keep = np.array([(int(g[i]), int(g[j])) in pairs or (int(g[j]), int(g[i])) in pairs for i, j in zip(a, b)])
        self.self_a, self.self_b = a[keep], b[keep]
        # level-1 self test: one bounding sphere per robot primitive (about its spheres' centroid)
        ng = len(geoms)
        self.gb_joint = np.zeros(ng, dtype=int)
        self.gb_centre = np.zeros((ng, 3))
        self.gb_radius = np.zeros(ng)
        for gi in range(ng):
            sel = self.self_spheres.geom == gi
            if not sel.any():
                continue
            c = self.self_spheres.centre[sel].mean(axis=0)
            self.gb_joint[gi] = self.self_spheres.joint[sel][0]
            self.gb_centre[gi] = c
            self.gb_radius[gi] = (np.linalg.norm(self.self_spheres.centre[sel] - c, axis=1)
                                  + self.self_spheres.radius[sel]).max()
        gp = np.array(sorted(pairs)) if pairs else np.zeros((0, 2), dtype=int)
        self.gpair_a, self.gpair_b = gp[:, 0], gp[:, 1]
        self._gb = SphereModel(self.gb_joint, self.gb_centre, self.gb_radius, np.arange(ng))
        self._req = coal.CollisionRequest()
        self._req.security_margin = self.eff_margin
        self._coal = coal

    # ------------------------------------------------------------------ states
    def tcp_poses(self, frames: np.ndarray) -> np.ndarray:
        """(N, 4, 4) TCP poses (base frame) from joint frames (N, 7, 4, 4)."""
        return frames[:, 6] @ self.tcp_in_j6

    def check_states(self, Q: np.ndarray, ctx: CheckContext | None = None, stats: CheckStats | None = None,
                     first_only: bool = False) -> np.ndarray:
        """Collision flags (N,) bool (True = in collision) for configurations ``Q`` (N, 6) [rad].

        States outside the joint limits count as in collision. ``first_only`` may stop after the first
        colliding state (the remaining flags are then False and must not be trusted).
        """
        ctx = ctx or CheckContext()
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        n = len(Q)
        if stats is not None:
            stats.states += n
        lim = self.robot.limits
        bad = np.any(Q < lim.lower - 1e-9, axis=1) | np.any(Q > lim.upper + 1e-9, axis=1)
        frames = self.kin.joint_frames(Q)
        bad |= self._obstacle_hits(frames, ctx, stats, first_only and bad.any())
        bad |= self._self_hits(Q, frames, ~bad, stats)
        return bad

    def _obstacle_hits(self, frames, ctx: CheckContext, stats, skip: bool) -> np.ndarray:
        n = frames.shape[0]
        hit = np.zeros(n, dtype=bool)
        if not self.obstacles or skip:
            return hit
        C = self.spheres.world_centres(frames)  # (N, S, 3)
        R = self.spheres.radius
        G = self.spheres.geom
        if ctx.attached_radius is not None:
            tcp = self.tcp_poses(frames)[:, :3, 3]
            C = np.concatenate([C, tcp[:, None, :]], axis=1)
            R = np.append(R, ctx.attached_radius)
            G = np.append(G, -1)
        # coarse: sphere centres vs obstacle bounding spheres
        diff = C[:, :, None, :] - self.obs_centres[None, None]  # (N, S, M, 3)
        d2 = np.einsum("nsmk,nsmk->nsm", diff, diff)
        cand = d2 < (R[None, :, None] + self.obs_radii[None, None, :] + self.eff_margin) ** 2
        for m, ob in enumerate(self.obstacles):
            name = ob.spec.name
            if name in ctx.ignore_all_links:
                cand[:, :, m] = False
            elif name in ctx.ignore:
                finger = np.append(self.geom_is_finger, False)[G]
                cand[:, finger, m] = False
        ns, ss, ms = np.nonzero(cand)
        if len(ns) == 0:
            return hit
        # fine: per-shape distance lower bounds on the candidates only
        flag = np.zeros(len(ns), dtype=bool)
        for m in np.unique(ms):
            sel = ms == m
            dist = self.obstacles[m].bound(C[ns[sel], ss[sel]])
            flag[sel] = dist < R[ss[sel]] + self.eff_margin
        ns, gs, ms = ns[flag], G[ss[flag]], ms[flag]
        if len(ns) == 0:
            return hit
        # exact: coal on unique (state, primitive, obstacle) triples
        triples = np.unique(np.stack([ns, gs, ms], axis=1), axis=0)
        coal = self._coal
        for k, gi, m in triples:
            if hit[k]:
                continue
            if stats is not None:
                stats.narrow += 1
            if gi < 0:  # attached fruit: a sphere at the TCP
                T = self.tcp_poses(frames[k : k + 1])[0]
                shape = coal.Sphere(float(ctx.attached_radius))
            else:
                T = frames[k, self.geom_joint[gi]] @ self.geom_placements[gi]
                shape = self.robot.geom_model.geometryObjects[int(gi)].geometry
            res = coal.CollisionResult()
            ob = self.obstacles[m]
            if coal.collide(shape, coal.Transform3s(T[:3, :3], T[:3, 3]), ob.shape, ob.transform, self._req, res):
                hit[k] = True
        return hit

    def _self_hits(self, Q, frames, active: np.ndarray, stats) -> np.ndarray:
        import pinocchio as pin

        hit = np.zeros(len(Q), dtype=bool)
        idx = np.nonzero(active)[0]
        if len(idx) == 0:
            return hit
        pad = self.resolution / 2.0
        # level 1: bounding sphere per primitive, only the filtered primitive pairs
        Cg = self._gb.world_centres(frames[idx])
        diff = Cg[:, self.gpair_a] - Cg[:, self.gpair_b]
        lim1 = (self.gb_radius[self.gpair_a] + self.gb_radius[self.gpair_b] + pad) ** 2
        idx = idx[np.any(np.einsum("npk,npk->np", diff, diff) < lim1, axis=1)]
        if len(idx) == 0:
            return hit
        # level 2: covering spheres
        C = self.self_spheres.world_centres(frames[idx])
        r = self.self_spheres.radius
        diff = C[:, self.self_a] - C[:, self.self_b]
        lim2 = (r[self.self_a] + r[self.self_b] + pad) ** 2
        flagged = idx[np.any(np.einsum("npk,npk->np", diff, diff) < lim2, axis=1)]
        rm = self.robot
        for k in flagged:
            if stats is not None:
                stats.narrow += 1
            if pin.computeCollisions(rm.pin_model, rm.pin_data, rm.geom_model, rm.geom_data, Q[k], True):
                hit[k] = True
        return hit

    def is_free(self, q: np.ndarray, ctx: CheckContext | None = None, stats: CheckStats | None = None) -> bool:
        """True when the single configuration ``q`` (6,) is collision-free."""
        return not bool(self.check_states(np.asarray(q, dtype=float)[None], ctx, stats)[0])

    def colliding_obstacles(self, q: np.ndarray, ctx: CheckContext | None = None) -> list[str]:
        """Names of the obstacles (and ``"self"``) in collision at ``q`` (6,): for failure messages."""
        ctx = ctx or CheckContext()
        frames = self.kin.joint_frames(np.asarray(q, dtype=float)[None])
        out = []
        full = list(self.obstacles)
        for m, ob in enumerate(full):
            self.obstacles = [ob]
            self.obs_centres, self.obs_radii = ob.T_base_obs[None, :3, 3], np.array([ob.bound.bound_radius])
            try:
                if self._obstacle_hits(frames, ctx, None, False)[0]:
                    out.append(ob.spec.name)
            finally:
                self.obstacles = full
        if full:
            self.obs_centres = np.array([o.T_base_obs[:3, 3] for o in full])
            self.obs_radii = np.array([o.bound.bound_radius for o in full])
        if self._self_hits(np.asarray(q, dtype=float)[None], frames, np.array([True]), None)[0]:
            out.append("self")
        return out

    # ------------------------------------------------------------------ edges
    def edge_steps(self, qa: np.ndarray, qb: np.ndarray, attached_radius: float | None = None) -> int:
        """Number of intervals so that no robot point moves more than ``resolution`` per interval."""
        w = self.weights
        if attached_radius is not None:
            w = w + attached_radius  # the held fruit's surface lies within its radius of the TCP
        disp = float(np.dot(w, np.abs(np.asarray(qb) - np.asarray(qa))))
        return max(1, int(np.ceil(disp / self.resolution)))

    def check_edge(self, qa: np.ndarray, qb: np.ndarray, ctx: CheckContext | None = None,
                   stats: CheckStats | None = None, check_ends: bool = True) -> bool:
        """True when the straight joint-space edge qa → qb (6,) is collision-free (dense, early exit).

        States are visited coarse-to-fine (bit-reversed order) in growing batches, so a blocked edge
        is usually rejected after a few dozen states.
        """
        qa, qb = np.asarray(qa, dtype=float), np.asarray(qb, dtype=float)
        n = self.edge_steps(qa, qb, (ctx.attached_radius if ctx else None))
        if stats is not None:
            stats.edges += 1
        ts = _coarse_to_fine(n, check_ends)
        start = 0
        batch = 16
        while start < len(ts):
            t = ts[start : start + batch]
            Q = qa + (qb - qa) * t[:, None]
            if self.check_states(Q, ctx, stats, first_only=True).any():
                return False
            start += batch
            batch *= 4
        return True

    def check_path(self, path: np.ndarray, ctx: CheckContext | None = None, stats: CheckStats | None = None) -> bool:
        """True when every edge of the polyline ``path`` (n, 6) is free (its end states included)."""
        Q = self.densify(path, ctx)
        if stats is not None:
            stats.edges += max(1, len(np.atleast_2d(path)) - 1)
        order = _coarse_to_fine(len(Q) - 1, True)
        idx = np.rint(order * (len(Q) - 1)).astype(int)
        start, batch = 0, 32
        while start < len(idx):
            if self.check_states(Q[idx[start : start + batch]], ctx, stats, first_only=True).any():
                return False
            start += batch
            batch *= 4
        return True

    def densify(self, path: np.ndarray, ctx: CheckContext | None = None) -> np.ndarray:
        """(m, 6) states along the polyline ``path`` (n, 6), spaced by the displacement bound (ends included)."""
        path = np.atleast_2d(np.asarray(path, dtype=float))
        r = ctx.attached_radius if ctx else None
        parts = [path[:1]]
        for a, b in zip(path[:-1], path[1:]):
            n = self.edge_steps(a, b, r)
            t = np.arange(1, n + 1)[:, None] / n
            parts.append(a + (b - a) * t)
        return np.concatenate(parts, axis=0)


def _coarse_to_fine(n: int, ends: bool) -> np.ndarray:
    """Parameters k / n, k = 0 … n (ends optional), ordered so every prefix is spread over [0, 1]."""
    k = np.arange(0 if ends else 1, n + 1 if ends else n)
    if len(k) == 0:
        return np.zeros(0)
    bits = max(1, int(np.ceil(np.log2(n + 1))))
    rev = np.zeros_like(k)
    for b in range(bits):
        rev |= ((k >> b) & 1) << (bits - 1 - b)
    order = np.argsort(rev, kind="stable")
    return k[order] / float(n)

