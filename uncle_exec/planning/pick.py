"""``plan_pick`` and ``plan_place``: the planner's entry points.

Frames: the scene, grasp and drop poses are in the world frame; internally everything is moved once
into the robot base frame (``T_world_base``) and all joint paths are in ``ARM_JOINTS`` order [rad].

A pick is four segments:

* ``transit``  q_start → q_pregrasp, joint space (straight line, else OMPL); the target fruit is an
  obstacle for every link;
* ``approach`` pre-grasp → grasp, straight TCP line along the approach axis (IK every
  ``cartesian_step``); the fingers may touch the target fruit, every other link may not;
* ``lift``     grasp → grasp − lift_back·approach + lift_up·z (detach pull), fruit held at the TCP;
* ``retreat``  further back along −approach, fruit held.

When the grasp as given is blocked (a neighbour where a finger must go), variants of it with the same
grasp centre are tried: rolled about the approach axis, then with the approach tilted (see
:mod:`.grasp_screen`). A gripper-only sweep with exact distances screens each variant before any IK.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from ..geometry import ObstacleSpec, invert_pose, make_pose
from ..robot import RobotModel
from .collision import CheckContext, CheckStats, CollisionWorld, PreparedObstacles
from .grasp_screen import ROOMY, GraspVariant, GripperScreen, grasp_variants, screen_sweeps
from .blas import blas_single_threaded
from .cartesian import cartesian_line
from .ik import solve_ik
from .joint_planner import plan_joint_path
from .obstacles import ObstacleError
from .profile import PlannerProfile, load_profile

log = logging.getLogger(__name__)


@dataclass
class PlanningScene:
    """What the planner plans in.

    Attributes:
        robot: the loaded :class:`RobotModel`.
        T_world_base: (4, 4) robot base pose in the world.
        obstacles: every known obstacle (world frame); the profile picks the classes it models.
        q_start: (6,) current arm configuration [rad].
    """

    robot: RobotModel
    T_world_base: np.ndarray
    obstacles: list[ObstacleSpec]
    q_start: np.ndarray


@dataclass
class PathSegment:
    """One joint path: ``name`` (transit/approach/lift/retreat/place) and waypoints ``q`` (n, 6) [rad]."""

    name: str
    q: np.ndarray


@dataclass
class PlanFailure:
    """Why a query failed: ``stage`` (input, pregrasp, approach, lift, retreat, transit, place) and
    ``reason`` (start_in_collision, goal_in_collision, unreachable, joint_limits, in_collision, timeout,
    no_path, bad_input), with a human-readable ``detail``."""

    stage: str
    reason: str
    detail: str = ""
    timings: dict[str, float] = field(default_factory=dict)
    checks: int = 0

    def __str__(self) -> str:
        return f"{self.stage}: {self.reason}" + (f" ({self.detail})" if self.detail else "")


@dataclass
class PickPlan:
    """A planned pick.

    Attributes:
        segments: transit, approach, lift, retreat (in that order).
        q_pregrasp, q_grasp, q_lift, q_retreat: (6,) key configurations.
        timings: seconds per stage (ik, transit, approach, lift, retreat, total).
        checks: collision states checked; narrow: exact coal calls among them.
        method: ``straight`` or the OMPL planner used for the transit.
        attached_radius: radius [m] of the fruit model held at the TCP after the grasp.
        profile: profile name.
        finger_width: jaw opening [m] the plan assumes up to the grasp (open the gripper to it before
            the transit; the planner modelled the fingers at this opening).
        T_world_grasp: (4, 4) the grasp pose planned: the given one, or, when that was blocked, a variant
            with the same centre rolled about its approach axis (π and profile ``approach_rolls``) and/or
            its approach tilted (profile ``approach_tilts``, within ``min_approach_dot`` of the given
            approach, jaw within ``max_jaw_vertical``). Execute this pose, not the given one.
    """

    segments: list[PathSegment]
    q_pregrasp: np.ndarray
    q_grasp: np.ndarray
    q_lift: np.ndarray
    q_retreat: np.ndarray
    timings: dict[str, float]
    checks: int
    narrow: int = 0
    method: str = "straight"
    attached_radius: float = 0.0
    profile: str = ""
    finger_width: float = 0.0
    T_world_grasp: np.ndarray | None = None

    def segment(self, name: str) -> PathSegment:
        return next(s for s in self.segments if s.name == name)

    def full_path(self) -> np.ndarray:
        """(n, 6) all segments joined (shared end points once)."""
        parts = [self.segments[0].q] + [s.q[1:] for s in self.segments[1:]]
        return np.concatenate(parts, axis=0)


@dataclass
class _Query:
    world: CollisionWorld
    profile: PlannerProfile
    stats: CheckStats
    deadline: float
    rng: np.random.Generator


TARGET_STEM_PREFIXES = ("peduncle_",)
"""Stems named ``<prefix><fruit_id>`` belong to that fruit: the fingers may touch them in the approach and
the pull of the lift breaks them, so they stop being obstacles once the fruit is grasped."""


def _is_target_stem(spec: ObstacleSpec, fruit_id: int | None) -> bool:
    return fruit_id is not None and spec.kind == "stem" and any(
        spec.name == f"{p}{fruit_id}" for p in TARGET_STEM_PREFIXES)


def grasp_poses(T_world_grasp: np.ndarray, profile: PlannerProfile) -> dict[str, np.ndarray]:
    """World TCP poses (4, 4) ``pregrasp``, ``grasp``, ``lift``, ``retreat`` for a grasp pose."""
    T = np.asarray(T_world_grasp, dtype=float)
    a = T[:3, 2]
    out = {"grasp": T.copy()}
    out["pregrasp"] = T.copy()
    out["pregrasp"][:3, 3] -= profile.standoff * a
    out["lift"] = T.copy()
    out["lift"][:3, 3] += -profile.lift_back * a + np.array([0.0, 0.0, profile.lift_up])
    out["retreat"] = out["lift"].copy()
    out["retreat"][:3, 3] -= profile.retreat * a
    return out


def _check_pose(T: np.ndarray, what: str) -> str | None:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return f"{what} must be a finite (4, 4) matrix"
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-5 or np.linalg.det(R) < 0:
        return f"{what} rotation is not orthonormal / right-handed"
    return None


def _scene_fingerprint(scene: PlanningScene) -> tuple:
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


def _scene_cache(scene: PlanningScene) -> dict:
    """The scene's planning cache (prepared obstacles, built worlds), reset when the scene changed."""
    fp = _scene_fingerprint(scene)
    cache = scene.__dict__.get("_planning_cache")
    if cache is None or cache["fingerprint"] != fp:
        cache = {"fingerprint": fp, "prepared": None, "worlds": {}}
        scene.__dict__["_planning_cache"] = cache
    return cache


def _world_for(scene: PlanningScene, profile: PlannerProfile, target_fruit_id: int | None,
               target_centre: np.ndarray | None, target_radius: float | None):
    """Collision world with the modelled obstacles; returns (world, target obstacle name or None).

    Worlds are cached on the scene (keyed on the profile's collision settings, the target and the jaw
    opening); the obstacle arrays and coal shapes are shared by all worlds of one scene."""
    opening = None
    if target_radius is not None:
        # rounded up to OPENING_STEP: the fingers' geometry is cached per opening, and a wider modelled
        # opening is the one the gripper is then opened to (plan.finger_width)
        opening = np.ceil((2.0 * target_radius + profile.pregrasp_opening) / OPENING_STEP - 1e-9) * OPENING_STEP
    given = [s for s in scene.obstacles if s.kind == "fruit" and s.fruit_id == target_fruit_id] \
        if target_fruit_id is not None else []
    cache = _scene_cache(scene)
    key = None
    if given or target_fruit_id is None:  # a synthesised target sphere depends on the grasp: not cached
        kinds = tuple(sorted({s.kind for s in scene.obstacles if profile.models_kind(s.kind)}))
        key = (id(scene.robot), kinds, profile.margin, profile.motion_resolution, target_fruit_id,
               None if opening is None else round(float(opening), 9))
        if key in cache["worlds"]:
            return cache["worlds"][key]
    specs = [s for s in scene.obstacles if profile.models_kind(s.kind) and not
             (s.kind == "fruit" and s.fruit_id == target_fruit_id)]
    target_name = None
    if target_fruit_id is not None:
        if given:
            specs += given
            target_name = given[0].name
        elif target_centre is not None:
            target_name = f"fruit_{target_fruit_id}"
            specs.append(ObstacleSpec(target_name, "fruit", "sphere", np.array([target_radius]),
                                      make_pose(target_centre), fruit_id=target_fruit_id))
    if cache["prepared"] is None:
        cache["prepared"] = PreparedObstacles(list(scene.obstacles), scene.T_world_base, skip_invalid=True)
    world = CollisionWorld(scene.robot, specs, scene.T_world_base, profile.margin, profile.motion_resolution,
                           finger_width=opening, prepared=cache["prepared"])
    if key is not None:
        if len(cache["worlds"]) >= WORLD_CACHE_SIZE:
            cache["worlds"].pop(next(iter(cache["worlds"])))
        cache["worlds"][key] = (world, target_name)
    return world, target_name


@blas_single_threaded
def plan_pick(scene: PlanningScene, target_fruit_id: int, grasp, profile: PlannerProfile | str = "fruit_aware"
              ) -> PickPlan | PlanFailure:
    """Plan transit, approach, lift and retreat for ``grasp`` (a ``Grasp``: world ``pose`` (4, 4), ``width`` [m]).

    Never raises for a bad grasp or an impossible query: returns :class:`PlanFailure` with the stage
    and reason instead.
    """
    t_start = time.perf_counter()
    profile = load_profile(profile)
    timings: dict[str, float] = {}
    stats = CheckStats()

    def fail(stage: str, reason: str, detail: str = "") -> PlanFailure:
        timings["total"] = time.perf_counter() - t_start
        log.info("plan_pick fruit %s failed at %s: %s %s", target_fruit_id, stage, reason, detail)
        return PlanFailure(stage, reason, detail, timings, stats.states)

    robot = scene.robot
    T_grasp = np.asarray(getattr(grasp, "pose", grasp), dtype=float)
    msg = _check_pose(T_grasp, "grasp pose") or _check_pose(scene.T_world_base, "T_world_base")
    q_start = np.asarray(scene.q_start, dtype=float)
    if msg is None and (q_start.shape != (6,) or not np.all(np.isfinite(q_start))):
        msg = f"q_start must be 6 finite joint values, got {q_start.shape}"
    width = float(getattr(grasp, "width", robot.gripper_max_width / 2))
    if msg is None and not (0.0 < width <= robot.gripper_max_width):
        msg = f"grasp width {width * 1000:.1f} mm outside the gripper's 0 … {robot.gripper_max_width * 1000:.0f} mm"
    if msg:
        return fail("input", "bad_input", msg)
    try:
        world, target_name = _world_for(scene, profile, target_fruit_id, T_grasp[:3, 3], width / 2.0)
    except ObstacleError as exc:
        return fail("input", "bad_input", str(exc))
    # the held fruit: a sphere at the TCP with the grasp's half width (its equator radius). Its length
    # along the hanging axis is not modelled; a bounding sphere of the whole fruit would already touch
    # the gutter the fruit hangs in front of.
    attached_r = width / 2.0
    held = tuple(n for n in [target_name] + [o.spec.name for o in world.obstacles if _is_target_stem(o.spec, target_fruit_id)] if n)
    ctx_transit = CheckContext(label="transit")
    ctx_approach = CheckContext(ignore=held, label="approach")
    ctx_held = CheckContext(ignore_all_links=held, attached_radius=attached_r, label="lift")

    T_bw = invert_pose(np.asarray(scene.T_world_base, dtype=float))
    if not world.is_free(q_start, ctx_transit, stats):
        hits = world.colliding_obstacles(q_start, ctx_transit)
        return fail("transit", "start_in_collision", "start configuration collides with "
                    + (", ".join(hits) or "joint limits"))

    # 1-2. pre-grasp IK and the straight approach / lift / retreat lines, for the grasp and its variants
    # (rolls, then tilts), screened gripper-only first so that blocked variants cost no IK
    tried: list[tuple[str, tuple]] = []
    screened_out: list[tuple[str, tuple]] = []
    screen = None
    if world.obstacles:
        screen = world.memo.get(("screen", held))
        if screen is None:
            screen = world.memo[("screen", held)] = GripperScreen(world, ignore=held)
    q_pre = None
    for var in _ordered_variants(T_grasp, T_bw, profile, screen, world, screened_out):
        if var.tilted and tried and not screened_out and not any(g[1] in COLLISION_REASONS for _, g in tried):
            break  # tilts are for tight spots: an out-of-reach or joint-limited grasp stays one when tilted
        poses = {k: T_bw @ v for k, v in grasp_poses(var.T_world, profile).items()}
        got = _grasp_side(robot, world, poses, q_start, profile, ctx_transit, ctx_approach, ctx_held, stats, timings,
                          diagnose=True)
        if len(got) == 2:  # (q_pre, segments); failures are (stage, reason, detail)
            q_pre, segs = got
            T_grasp = var.T_world
            break
        tried.append((var.label(), got))
        if got[1] == "timeout" or time.perf_counter() - t_start > profile.time_budget:
            return fail(got[0], "timeout", f"budget {profile.time_budget:.2f} s spent")
    if q_pre is None:
        # report the attempt that got furthest (pregrasp < approach < lift < retreat), and how the others ended
        every = tried + screened_out
        depth = {"pregrasp": 0, "approach": 1, "lift": 2, "retreat": 3}
        label, (stage, reason, detail) = max(every, key=lambda rt: depth.get(rt[1][0], -1))
        others = sorted({f"{st}:{rs}" for _, (st, rs, _) in every})
        extra = f", {len(screened_out)} of them by the gripper screen" if screened_out else ""
        return fail(stage, reason, f"{detail} ({label}; {len(every)} grasp variants failed: {', '.join(others)}{extra})")

    # 3. transit to the pre-grasp
    t0 = time.perf_counter()
    remaining = profile.time_budget - (t0 - t_start)
    jp = plan_joint_path(world, q_start, q_pre, ctx_transit, profile.planner, remaining, profile.simplify_time,
                         profile.range, profile.try_straight_line, profile.seed, stats,
                         profile.via_samples)
    timings["transit"] = time.perf_counter() - t0
    if jp.path is None:
        return fail("transit", jp.reason or "no_path", jp.detail)
    timings["total"] = time.perf_counter() - t_start
    return PickPlan(
        segments=[PathSegment("transit", jp.path)] + [PathSegment(n, segs[n]) for n in ("approach", "lift", "retreat")],
        q_pregrasp=q_pre, q_grasp=segs["approach"][-1], q_lift=segs["lift"][-1], q_retreat=segs["retreat"][-1],
        timings=timings, checks=stats.states, narrow=stats.narrow, method=jp.method, attached_radius=attached_r,
        profile=profile.name, finger_width=world.finger_width, T_world_grasp=T_grasp,
    )


COLLISION_REASONS = ("in_collision", "goal_in_collision")

OPENING_STEP = 0.0005
"""m grid of modelled jaw openings."""

SCREEN_STEP = 0.005
"""m between the gripper poses screened along a variant's approach line (twice that on the lift and retreat
lines, where the gripper moves away from the fruit). A collision between screened poses is left to the full
check that follows; a screened collision is a real one."""


def _ordered_variants(T_grasp, T_bw, profile: PlannerProfile, screen, world: CollisionWorld,
                      screened_out: list[tuple[str, tuple]]):
    """Yield the grasp variants worth an IK, best first.

    Variants come in :func:`grasp_variants` order; each is screened (gripper-only, exact distances) at
    its pre-grasp pose and along its approach / lift / retreat lines. One whose gripper comes closer
    than the margin is skipped and recorded in ``screened_out`` as (label, (stage, reason, detail)), like
    a failed attempt; one with ``ROOMY`` more room is yielded at once; tighter ones wait and are yielded
    after the roomy ones, the roomiest first. Every untilted variant comes before every tilted one.
    """
    variants = grasp_variants(T_grasp, grasp_rolls(profile), list(profile.approach_tilts), profile.max_jaw_vertical,
                              profile.min_approach_dot)
    if screen is None:
        yield from variants
        return
    cap = world.eff_margin + ROOMY
    for group in ([v for v in variants if not v.tilted], [v for v in variants if v.tilted]):
        if not group:
            continue
        # every variant's poses at once: the pre-grasp pose, then its approach, lift and retreat lines
        sweeps = screen_sweeps(np.array([v.T_world for v in group]), T_bw, profile, SCREEN_STEP)
        starts = np.concatenate([[0], np.cumsum([len(sw) for sw, _ in sweeps])])
        lb_all = screen.bounds(np.concatenate([sw for sw, _ in sweeps]), cap)
        pose_min = lb_all.reshape(len(lb_all), -1).min(axis=1, initial=np.inf)  # (n,) nothing within cap: inf
        tight: list[tuple[float, int, GraspVariant]] = []
        for i, (var, (poses, ends)) in enumerate(zip(group, sweeps)):
            lb = lb_all[starts[i]:starts[i + 1]]
            pm = pose_min[starts[i]:starts[i + 1]]
            # the pre-grasp pose alone first (its own failure reason), then the three lines
            c = cap
            for sl in (slice(0, 1), slice(1, None)):
                if pm[sl].min() >= cap:  # no part within cap of any obstacle: the clearance is the cap
                    continue
                ci, near, at = screen.clearance(poses[sl], cap, world.margin, part_lb=lb[sl])
                if ci < world.margin:
                    if sl.start == 0:
                        stage, reason, where = "pregrasp", "goal_in_collision", "pre-grasp pose"
                    else:  # the earliest blocked line names the failure
                        k = int(np.searchsorted(ends[1:] - 1, at, side="right"))
                        for j in range(k):
                            sj = slice(int(ends[j]), int(ends[j + 1]))
                            cj, nj, _ = screen.clearance(poses[sj], cap, world.margin, part_lb=lb[sj])
                            if cj < world.margin:
                                k, near = j, nj
                                break
                        stage = ("approach", "lift", "retreat")[k]
                        reason, where = "in_collision", f"{stage} line"
                    screened_out.append((var.label(), (stage, reason, f"gripper at the {where} hits {near}")))
                    break
                c = min(c, ci)
            else:
                if c >= cap:
                    yield var
                else:
                    tight.append((-c, i, var))
        for _, _, var in sorted(tight, key=lambda t: (t[0], t[1])):
            yield var


def grasp_rolls(profile: PlannerProfile) -> list[float]:
    """Rolls [rad] about the approach axis tried for a grasp, in order.

    The parallel jaw is symmetric: a grasp and the same grasp turned by π about its approach axis
    close on the same contacts, so π comes right after the grasp as given, and every profile roll is
    tried on both sides. The two can need very different wrist angles (joint6 spans ±160°, not ±180°).
    """
    extra = [r for r in profile.approach_rolls if r != 0.0]
    return [0.0, np.pi] + [a for r in extra for a in (r, np.pi + r)]


def _roll(angle: float) -> np.ndarray:
    """(4, 4) rotation by ``angle`` about the TCP's approach axis (z)."""
    c, s = np.cos(angle), np.sin(angle)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


def _grasp_side(robot, world, poses, q_start, profile, ctx_transit, ctx_approach, ctx_held, stats, timings,
                diagnose: bool = True):
    """IK for the pre-grasp and the three straight lines; ((q_pre, segments) | (stage, reason, detail)).
    ``diagnose``: name the obstacles a blocked line hits (costs a few more checks)."""
    t_start = time.perf_counter()
    ik = profile.ik
    rng = np.random.default_rng(profile.seed)
    t0 = time.perf_counter()
    res = solve_ik(robot, poses["pregrasp"], q_start, rng, ik.restarts, ik.max_iterations, ik.damping,
                   ik.position_tolerance, ik.rotation_tolerance,
                   is_free=lambda q: world.is_free(q, ctx_transit, stats), extra_seeds=(robot.q_ready,))
    timings["ik"] = timings.get("ik", 0.0) + time.perf_counter() - t0
    if not res.ok:
        reason = "goal_in_collision" if res.reason == "in_collision" else (res.reason or "unreachable")
        return ("pregrasp", reason, res.detail)
    segs = {}
    q_from = res.q
    for name, a, b, ctx in (("approach", "pregrasp", "grasp", ctx_approach), ("lift", "grasp", "lift", ctx_held),
                            ("retreat", "lift", "retreat", ctx_held)):
        t0 = time.perf_counter()
        path, why = cartesian_line(robot, q_from, poses[a], poses[b], profile.cartesian_step)
        ok = path is not None and world.check_path(path, ctx, stats)
        timings[name] = timings.get(name, 0.0) + time.perf_counter() - t0
        if path is None:
            return (name, "unreachable", why)
        if not ok and not diagnose:
            return (name, "in_collision", "")
        if not ok:
            dense = world.densify(path, ctx)
            bad = world.first_collision(dense, ctx)
            hits = world.colliding_obstacles(dense[bad if bad is not None else -1], ctx)
            return (name, "in_collision", f"{name} line hits {', '.join(hits) or 'an obstacle between waypoints'}")
        segs[name] = path
        q_from = path[-1]
        if time.perf_counter() - t_start > profile.time_budget:
            return (name, "timeout", "")
    return res.q, segs


@blas_single_threaded
def plan_place(scene: PlanningScene, q_start: np.ndarray, T_world_drop: np.ndarray,
               profile: PlannerProfile | str = "fruit_aware", attached_radius: float | None = None,
               ) -> PathSegment | PlanFailure:
    """Joint path (segment ``place``) from ``q_start`` to a TCP pose ``T_world_drop`` (4, 4) above the basket.

    ``attached_radius``: radius [m] of the fruit held at the TCP (checked against the obstacles).
    """
    t_start = time.perf_counter()
    profile = load_profile(profile)
    stats = CheckStats()
    msg = _check_pose(T_world_drop, "drop pose")
    if msg:
        return PlanFailure("place", "bad_input", msg)
    try:
        world, _ = _world_for(scene, profile, None, None, None)
    except ObstacleError as exc:
        return PlanFailure("input", "bad_input", str(exc))
    ctx = CheckContext(attached_radius=attached_radius, label="place")
    T = invert_pose(np.asarray(scene.T_world_base, dtype=float)) @ np.asarray(T_world_drop, dtype=float)
    rng = np.random.default_rng(profile.seed)
    ik = profile.ik
    res = solve_ik(scene.robot, T, np.asarray(q_start, dtype=float), rng, ik.restarts, ik.max_iterations, ik.damping,
                   ik.position_tolerance, ik.rotation_tolerance, is_free=lambda q: world.is_free(q, ctx, stats),
                   extra_seeds=(scene.robot.q_ready,))
    if not res.ok:
        return PlanFailure("place", res.reason or "unreachable", res.detail)
    remaining = profile.time_budget - (time.perf_counter() - t_start)
    jp = plan_joint_path(world, q_start, res.q, ctx, profile.planner, remaining, profile.simplify_time,
                         profile.range, profile.try_straight_line, profile.seed, stats,
                         profile.via_samples)
    if jp.path is None:
        return PlanFailure("place", jp.reason or "no_path", jp.detail, checks=stats.states)
    return PathSegment("place", jp.path)
