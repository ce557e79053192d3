"""Obstacle data of one scene in the robot base frame, shared by the collision worlds built on it.

Frames: specs come in the world frame and are stored in the robot base frame (``T_world_base``⁻¹ · pose).
"""

from __future__ import annotations

import numpy as np

from ..geometry import ObstacleSpec
from .obstacles import ObstacleError, ObstacleSet, bounding_radius, coal_shape, rounding_radius, validate_spec


class _Obstacle:
    """One obstacle in the base frame; its coal shape is built on first use (most never need it)."""

    def __init__(self, spec: ObstacleSpec, T_base_obs: np.ndarray):
        import coal

        self.spec = spec
        self.T_base_obs = T_base_obs
        self.radius = bounding_radius(spec)
        self.transform = coal.Transform3s(T_base_obs[:3, :3], T_base_obs[:3, 3])
        self._shape = None

    @property
    def shape(self):
        if self._shape is None:
            self._shape = coal_shape(self.spec)
        return self._shape


class PreparedObstacles:
    """Robot-independent obstacle data of one scene, shared by every :class:`CollisionWorld` built on it.

    Validating the specs, moving them into the base frame, the distance-bound arrays (hull support
    planes included) and the coal shapes (built on first use, then kept) cost milliseconds per world;
    a scene planned many times (every fruit of a layout, pick and place) pays them once.

    Args:
        specs: obstacle specs in the *world* frame.
        T_world_base: (4, 4) robot base pose in the world.
        skip_invalid: leave malformed specs out instead of raising.
        shared: obstacles already prepared for this base pose, by ``id(spec)`` (another prepared set of the same
            scene): their base-frame data and coal shapes are reused, and the new ones are added to it.

    Raises:
        ObstacleError: a malformed spec (unless ``skip_invalid``).
    """

    def __init__(self, specs: list[ObstacleSpec], T_world_base: np.ndarray, skip_invalid: bool = False,
                 shared: dict[int, _Obstacle] | None = None):
        self.T_world_base = np.array(T_world_base, dtype=float)
        T_base_world = np.linalg.inv(self.T_world_base)
        self.specs = []
        for spec in specs:
            try:
                validate_spec(spec)
            except ObstacleError:
                if not skip_invalid:
                    raise
                continue  # left out: a world that models it builds afresh and reports it
            self.specs.append(spec)
        self.obstacles = []
        for s in self.specs:
            ob = None if shared is None else shared.get(id(s))
            if ob is None or ob.spec is not s:
                ob = _Obstacle(s, T_base_world @ np.asarray(s.pose, dtype=float))
                if shared is not None:
                    shared[id(s)] = ob
            self.obstacles.append(ob)
        self.index = {id(s): i for i, s in enumerate(self.specs)}
        self.obs_set = ObstacleSet(self.specs, np.array([o.T_base_obs for o in self.obstacles]).reshape(-1, 4, 4))
        self.rounding = np.array([rounding_radius(s) for s in self.specs])
        self._reqs: dict[float, list] = {}
        self._clusters = None

    def clusters(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The obstacle groups (:func:`~.sphere_checker.obstacle_clusters`) of the obstacles ``idx`` (K,), numbered
        0 … K−1 in that order: the scene's groups, built once, with the other obstacles left out (a group's
        bounding sphere still holds its remaining members); empty groups dropped."""
        from .sphere_checker import obstacle_clusters

        if self._clusters is None:
            self._clusters = obstacle_clusters(self.obs_set.centre, self.obs_set.radius)
        order, start, gc, gr = self._clusters
        pos = np.full(len(self.specs), -1, dtype=np.int64)
        pos[np.asarray(idx, dtype=np.int64)] = np.arange(len(idx))
        new = pos[order]
        keep = new >= 0
        group = np.repeat(np.arange(len(gr)), np.diff(start))[keep]
        counts = np.bincount(group, minlength=len(gr))
        used = counts > 0
        start2 = np.concatenate([[0], np.cumsum(counts[used])]).astype(np.int64)
        return (np.ascontiguousarray(new[keep]), start2, np.ascontiguousarray(gc[used]),
                np.ascontiguousarray(gr[used]))

    def indices(self, specs: list[ObstacleSpec]) -> np.ndarray | None:
        """Positions of ``specs`` (the very objects) among the prepared ones, or None if one is not there."""
        out = [self.index.get(id(s), -1) for s in specs]
        if any(i < 0 or self.specs[i] is not s for i, s in zip(out, specs)):
            return None
        return np.array(out, dtype=int)

    def requests(self, eff_margin: float) -> list:
        """One coal request per prepared obstacle, security margin ``eff_margin`` + its rounding radius."""
        key = round(float(eff_margin), 12)
        if key not in self._reqs:
            import coal

            reqs = []
            for r in self.rounding:
                req = coal.CollisionRequest()
                req.security_margin = float(eff_margin + r)
                reqs.append(req)
            self._reqs[key] = reqs
        return self._reqs[key]
