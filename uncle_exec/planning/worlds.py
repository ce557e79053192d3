"""The collision worlds of a planning scene, built once and cached on it.

A scene is planned many times (every fruit of a layout, pick and place, hard and compliant neighbours):
the obstacle arrays and coal shapes are prepared once per scene (:class:`~.collision.PreparedObstacles`)
and each collision world (one per target, profile settings, jaw opening and softening depth) is kept.
Frames: specs in the world frame; worlds in the robot base frame. m.
"""

from __future__ import annotations

import numpy as np

from ..geometry import ObstacleSpec, make_pose
from .collision import CollisionWorld, PreparedObstacles
from .compliance import is_soft, soften
from .profile import PlannerProfile

OPENING_STEP = 0.0005
"""m grid of modelled jaw openings."""


def _scene_fingerprint(scene) -> tuple:
    """What a scene's cached collision data depends on: the obstacle objects, their shapes and poses,
    and the base pose (a scene edited in place gets fresh data)."""
    parts = [np.asarray(scene.T_world_base, dtype=float).tobytes()]
    for s in scene.obstacles:
        v = b"" if s.vertices is None else np.asarray(s.vertices, dtype=float).tobytes()
        parts.append(b"|".join([str((id(s), s.name, s.kind, s.shape, s.fruit_id)).encode(),
                                np.asarray(s.pose, dtype=float).tobytes(), np.asarray(s.size, dtype=float).tobytes(), v]))
    return hash(tuple(parts)), len(parts)


WORLD_CACHE_SIZE = 64
"""Collision worlds kept per scene (one per target fruit, profile and jaw opening)."""


def _scene_cache(scene) -> dict:
    """The scene's planning cache (prepared obstacles, built worlds), reset when the scene changed."""
    fp = _scene_fingerprint(scene)
    cache = scene.__dict__.get("_planning_cache")
    if cache is None or cache["fingerprint"] != fp:
        cache = {"fingerprint": fp, "prepared": None, "worlds": {}}
        scene.__dict__["_planning_cache"] = cache
    return cache


def _world_for(scene, profile: PlannerProfile, target_fruit_id: int | None,
               target_centre: np.ndarray | None, target_radius: float | None, soft_depth: float = 0.0,
               pregrasp_opening: float | None = None, cache: dict | None = None):
    """Collision world with the modelled obstacles; returns (world, target obstacle name or None).

    ``soft_depth`` > 0: the neighbouring fruit (kind ``fruit``, not the target) are softened by that
    depth [m] (:func:`~.compliance.soften`): the compliant world of the profile's contact budget.
    ``pregrasp_opening`` [m] overrides the profile's (the fingers are modelled at grasp width + it).

    Worlds are cached on the scene (keyed on the profile's collision settings, the target, the jaw
    opening and the softening); the obstacle arrays and coal shapes are shared by all worlds of one scene.
    ``cache``: the scene's cache (:func:`_scene_cache`) when the caller already holds it (one query's worlds: the
    scene cannot change in between), else looked up."""
    opening = None
    if target_radius is not None:
        # rounded up to OPENING_STEP: the fingers' geometry is cached per opening, and a wider modelled
        # opening is the one the gripper is then opened to (plan.finger_width)
        extra = profile.pregrasp_opening if pregrasp_opening is None else pregrasp_opening
        opening = np.ceil((2.0 * target_radius + extra) / OPENING_STEP - 1e-9) * OPENING_STEP
    given = [s for s in scene.obstacles if s.kind == "fruit" and s.fruit_id == target_fruit_id] \
        if target_fruit_id is not None else []
    cache = _scene_cache(scene) if cache is None else cache
    key = None
    if given or target_fruit_id is None:  # a synthesised target sphere depends on the grasp: not cached
        kinds = tuple(sorted({s.kind for s in scene.obstacles if profile.models_kind(s.kind)}))
        key = (id(scene.robot), kinds, profile.margin, profile.motion_resolution, target_fruit_id,
               None if opening is None else round(float(opening), 9), round(float(soft_depth), 9))
        if key in cache["worlds"]:
            return cache["worlds"][key]
    specs = [s for s in scene.obstacles if profile.models_kind(s.kind) and not
             (s.kind == "fruit" and s.fruit_id == target_fruit_id)]
    if soft_depth > 0.0:
        soft = cache.setdefault("soft", {})
        for s in scene.obstacles:  # every fruit model once per depth (each is some target's neighbour)
            k = (id(s), round(float(soft_depth), 9))
            if s.kind == "fruit" and k not in soft:
                soft[k] = soften(s, soft_depth)
        specs = [soft[(id(s), round(float(soft_depth), 9))] if is_soft(s, target_fruit_id) else s for s in specs]
    target_name = None
    if target_fruit_id is not None:
        if given:
            specs += given
            target_name = given[0].name
        elif target_centre is not None:
            target_name = f"fruit_{target_fruit_id}"
            specs.append(ObstacleSpec(target_name, "fruit", "sphere", np.array([target_radius]),
                                      make_pose(target_centre), fruit_id=target_fruit_id))
    pkey = "prepared" if soft_depth <= 0.0 else ("prepared", round(float(soft_depth), 9))
    if cache.get(pkey) is None:  # the softened specs of a depth share one prepared set too
        base = list(scene.obstacles) if soft_depth <= 0.0 else \
            [cache["soft"].get((id(s), round(float(soft_depth), 9)), s) for s in scene.obstacles] + \
            [s for s in scene.obstacles if s.kind == "fruit"]  # the hard models too: each is some query's target
        # one coal shape per spec and scene: the hard fruit models of the softened set are the hard set's
        cache[pkey] = PreparedObstacles(base, scene.T_world_base, skip_invalid=True,
                                        shared=cache.setdefault("obstacles", {}))
    world = CollisionWorld(scene.robot, specs, scene.T_world_base, profile.margin, profile.motion_resolution,
                           finger_width=opening, prepared=cache[pkey])
    if key is not None:
        if len(cache["worlds"]) >= WORLD_CACHE_SIZE:
            cache["worlds"].pop(next(iter(cache["worlds"])))
        cache["worlds"][key] = (world, target_name)
    return world, target_name



class _LazyWorlds:
    """The query's collision worlds, hard neighbours first, each built on first use (``build(depth)``)."""

    def __init__(self, build, depths: list[float]):
        self._build, self._depths, self._got = build, depths, {}

    def __len__(self) -> int:
        return len(self._depths)

    def __getitem__(self, i: int):
        if i not in self._got:
            self._got[i] = self._build(self._depths[i])
        return self._got[i]

    def __iter__(self):
        return (self[i] for i in range(len(self)))
