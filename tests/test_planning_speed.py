"""The planner's fast paths give the answers of the plain ones: per-scene obstacle data and worlds reused
across queries, axis-aligned obstacle boxes in the broad phases, grouped distance bounds, the screen's
pruning, single-threaded BLAS."""

from __future__ import annotations

import coal
import numpy as np
import pytest

from uncle_exec.geometry import ObstacleSpec, make_pose
from uncle_exec.planning import CheckContext, CollisionWorld, PlanFailure, load_profile, plan_pick
from uncle_exec.planning.blas import single_threaded_blas
from uncle_exec.planning.collision import PreparedObstacles
from uncle_exec.planning.grasp_screen import GripperScreen, line_poses
from uncle_exec.planning.obstacles import GROUPED_PAIRS, ObstacleSet, coal_shape, fruit_obstacles_from_cloud, rounding_radius
from uncle_exec.planning.pick import PlanningScene, grasp_poses
from uncle_exec.planning.world_scene import centroid_grasp

T_WB = make_pose((0.0, 0.0, 0.8))


def _rot(rng) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def _mixed_specs(rng, n_fruit: int = 6) -> list[ObstacleSpec]:
    """A gutter-like long box, a shelf, stems and hull / sphere / ellipsoid fruit in front of the arm (world)."""
    specs = [ObstacleSpec("gutter", "static", "box", np.array([0.05, 0.6, 0.03]), make_pose((0.52, 0.0, 1.13))),
             ObstacleSpec("shelf", "static", "box", np.array([0.3, 0.3, 0.01]), make_pose((0.3, 0.0, 0.55)))]
    for i in range(n_fruit):
        c = np.array([0.42 + 0.03 * (i % 2), -0.15 + 0.06 * i, 1.0 + 0.02 * (i % 3)])
        T = np.eye(4)
        T[:3, :3] = _rot(rng)
        T[:3, 3] = c + np.array([0.0, 0.0, 0.06])
        specs.append(ObstacleSpec(f"peduncle_{i}", "stem", "cylinder", np.array([0.002, 0.08]), T))
        cloud = c + rng.normal(size=(200, 3)) * np.array([0.012, 0.012, 0.018])
        rep = ("hull", "sphere", "ellipsoid")[i % 3]
        specs.append(fruit_obstacles_from_cloud(cloud, i, rep, 0.002))
    T = np.eye(4)
    T[:3, :3] = _rot(rng)
    T[:3, 3] = (0.35, 0.2, 1.05)
    specs.append(ObstacleSpec("post", "static", "capsule", np.array([0.01, 0.3]), T))
    return specs


def _coal_point_distance(spec: ObstacleSpec, T_ref_obs: np.ndarray, p: np.ndarray) -> float:
    d = coal.distance(coal.Sphere(1e-9), coal.Transform3s(np.eye(3), p), coal_shape(spec),
                      coal.Transform3s(T_ref_obs[:3, :3], T_ref_obs[:3, 3]), coal.DistanceRequest(), coal.DistanceResult())
    return d - rounding_radius(spec)


# ---------------------------------------------------------------- obstacle bounds
def test_aabb_gaps_and_grouped_bounds_are_lower_bounds_of_coal_distance():
    """Against coal: the axis-aligned-box gap never exceeds the exact distance for every shape kind, and
    the obstacle-by-obstacle path of pair_bounds (many pairs) equals the per-pair path."""
    rng = np.random.default_rng(0)
    specs = _mixed_specs(rng)
    poses = np.array([s.pose for s in specs])
    oset = ObstacleSet(specs, poses)
    pts = np.array([0.42, 0.0, 1.05]) + rng.uniform(-0.35, 0.35, size=(400, 3))
    idx = rng.integers(0, len(specs), size=len(pts))
    exact = np.array([_coal_point_distance(specs[m], poses[m], p) for p, m in zip(pts, idx)])
    gaps = oset.aabb_gaps(pts, idx)
    assert np.all(gaps <= np.maximum(exact, 0.0) + 1e-6)
    assert np.mean(gaps > 0.0) > 0.5  # most points lie outside the boxes: the test is not vacuous
    # grouped (> GROUPED_PAIRS pairs) vs per-pair evaluation of the same bounds
    big_idx = rng.integers(0, len(specs), size=GROUPED_PAIRS + 500)
    big_pts = np.array([0.42, 0.0, 1.05]) + rng.uniform(-0.3, 0.3, size=(len(big_idx), 3))
    grouped = oset.pair_bounds(big_pts, big_idx)
    per_pair = np.concatenate([oset.pair_bounds(big_pts[i:i + 500], big_idx[i:i + 500])
                               for i in range(0, len(big_idx), 500)])
    np.testing.assert_allclose(grouped, per_pair, atol=1e-12)
    ex = np.array([_coal_point_distance(specs[m], poses[m], p) for p, m in zip(big_pts[:300], big_idx[:300])])
    assert np.all(grouped[:300] <= ex + 1e-6)  # coal GJK distances are good to ~1e-7 m


def test_obstacle_subset_matches_a_set_built_from_the_subset():
    rng = np.random.default_rng(1)
    specs = _mixed_specs(rng)
    poses = np.array([s.pose for s in specs])
    full = ObstacleSet(specs, poses)
    pick = np.array([5, 0, 3, 9, 1])
    sub, ref = full.subset(pick), ObstacleSet([specs[i] for i in pick], poses[pick])
    pts = rng.uniform(-0.5, 1.2, size=(200, 3))
    np.testing.assert_array_equal(sub.all_bounds(pts), ref.all_bounds(pts))
    np.testing.assert_array_equal(sub.aabb_gaps(pts, np.arange(200) % 5), ref.aabb_gaps(pts, np.arange(200) % 5))


# ---------------------------------------------------------------- shared collision data
def test_world_on_prepared_obstacles_answers_like_a_fresh_world(robot):
    """Same flags, clearances, colliding names and edge answers; the coal shapes are built once per scene."""
    rng = np.random.default_rng(2)
    specs = _mixed_specs(rng)
    prep = PreparedObstacles(specs, T_WB)
    subset = [s for s in specs if s.kind != "stem"][::-1]  # another order and a subset
    fresh = CollisionWorld(robot, subset, T_WB, 0.0015, 0.002, finger_width=0.045)
    shared = CollisionWorld(robot, subset, T_WB, 0.0015, 0.002, finger_width=0.045, prepared=prep)
    assert shared.names == fresh.names
    assert shared.obstacles[0] is prep.obstacles[prep.index[id(subset[0])]]
    Q = np.clip(robot.q_ready + rng.normal(0, 0.5, (300, 6)), robot.limits.lower, robot.limits.upper)
    for ctx in (CheckContext(), CheckContext(ignore=("fruit_0",)), CheckContext(ignore_all_links=("fruit_1",),
                                                                                    attached_radius=0.02)):
        flags = fresh.check_states(Q, ctx)
        assert 0 < flags.sum() < len(Q)  # a mix of free and colliding states
        np.testing.assert_array_equal(shared.check_states(Q, ctx), flags)
        np.testing.assert_array_equal(shared.clearance(Q, ctx), fresh.clearance(Q, ctx))
        free = Q[~flags][:6]
        for a, b in zip(free[:-1], free[1:]):
            assert shared.check_edge(a, b, ctx) == fresh.check_edge(a, b, ctx)
    hit = Q[np.argmax(fresh.check_states(Q))]
    assert shared.colliding_obstacles(hit) == fresh.colliding_obstacles(hit)
    # a spec that is not among the prepared ones, or another base pose: built afresh, same answers
    extra = ObstacleSpec("ball", "fruit", "sphere", np.array([0.03]), make_pose((0.4, 0.0, 1.0)))
    w = CollisionWorld(robot, subset + [extra], T_WB, prepared=prep)
    assert w.names[-1] == "ball"
    moved = CollisionWorld(robot, subset, make_pose((0.0, 0.1, 0.8)), prepared=prep)
    ref = CollisionWorld(robot, subset, make_pose((0.0, 0.1, 0.8)))
    np.testing.assert_array_equal(moved.check_states(Q), ref.check_states(Q))


def test_gripper_screen_clearance_matches_brute_force_coal(robot):
    """The screen's pruned clearance equals the minimum exact coal distance over every gripper part and
    every obstacle (capped), on poses that pass near long boxes, stems and fruit."""
    rng = np.random.default_rng(4)
    specs = _mixed_specs(rng)
    world = CollisionWorld(robot, specs, T_WB, 0.0015, 0.002, finger_width=0.045)
    screen = GripperScreen(world, ignore=("fruit_2",))
    T_bw = np.linalg.inv(T_WB)
    cap = world.eff_margin + 0.003
    req = coal.DistanceRequest()
    for fid in range(6):
        centre = specs[2 + 2 * fid].pose[:3, 3]
        g = centroid_grasp(centre + rng.normal(0, 0.01, 3), T_WB, 0.04, 0.3)
        W = {k: T_bw @ v for k, v in grasp_poses(g.pose, load_profile("fruit_aware")).items()}
        poses = np.concatenate([line_poses(W["pregrasp"], W["grasp"], 0.005), line_poses(W["grasp"], W["lift"], 0.01)])
        got, _, _ = screen.clearance(poses, cap)
        best = cap
        for P in poses:
            for geom, T_tp in screen.parts:
                T = P @ T_tp
                for o, act, r in zip(world.obstacles, screen.active, screen.rounding):
                    if act:
                        d = coal.distance(geom, coal.Transform3s(T[:3, :3], T[:3, 3]), o.shape, o.transform, req,
                                          coal.DistanceResult()) - r
                        best = min(best, d)
        assert got == pytest.approx(best, abs=1e-9)


# ---------------------------------------------------------------- plan_pick with the per-scene cache
def _scene(robot, rng) -> PlanningScene:
    return PlanningScene(robot, T_WB.copy(), _mixed_specs(rng), robot.q_ready.copy())


def _same(a, b) -> bool:
    if isinstance(a, PlanFailure) or isinstance(b, PlanFailure):
        return isinstance(a, PlanFailure) and isinstance(b, PlanFailure) and (a.stage, a.reason) == (b.stage, b.reason)
    return a.method == b.method and np.array_equal(a.full_path(), b.full_path()) and np.array_equal(
        a.T_world_grasp, b.T_world_grasp)


def test_cached_scene_plans_equal_fresh_scene_plans_and_follow_edits(robot):
    """Every query on one (cached) scene gives the plan a brand-new scene gives; the fruit-aware and
    naive profiles share the scene; moving an obstacle in place or replacing the list refreshes the cache."""
    scene = _scene(robot, np.random.default_rng(5))
    grasps = {i: centroid_grasp(s.pose[:3, 3], T_WB, 0.04, 0.35) for i, s in
              ((s.fruit_id, s) for s in scene.obstacles if s.kind == "fruit")}
    outcomes = []
    # a generous budget: under a loaded machine a 1 s budget could end one run and not the other
    profiles = [load_profile(n).model_copy(update={"time_budget": 20.0}) for n in ("fruit_aware", "naive")]
    for prof in profiles:
        for fid, g in grasps.items():
            cached = plan_pick(scene, fid, g, prof)
            again = plan_pick(scene, fid, g, prof)
            fresh = plan_pick(_scene(robot, np.random.default_rng(5)), fid, g, prof)
            assert _same(cached, again) and _same(cached, fresh), (prof.name, fid)
            outcomes.append((prof, fid, cached))
    ok = [(p, f, c) for p, f, c in outcomes if not isinstance(c, PlanFailure)]
    assert ok  # some plans succeed: the comparison covers real paths
    assert len(scene.__dict__["_planning_cache"]["worlds"]) >= len(grasps)
    # edit in place: move the shelf to where the gripper waits before a planned approach, drop a stem
    prof, fid, plan = ok[0]
    T_pre = grasp_poses(plan.T_world_grasp, prof)["pregrasp"]

    def edit(sc: PlanningScene) -> None:
        sc.obstacles[1].pose[:3, 3] = T_pre[:3, 3]
        sc.obstacles = [s for s in sc.obstacles if s.name != "peduncle_3"]

    edit(scene)
    edited = plan_pick(scene, fid, grasps[fid], prof)
    assert not _same(edited, plan)  # the edit matters
    ref_scene = _scene(robot, np.random.default_rng(5))
    edit(ref_scene)
    assert _same(edited, plan_pick(ref_scene, fid, grasps[fid], prof))


def test_single_threaded_blas_nests_and_keeps_results():
    a = np.random.default_rng(6).normal(size=(3000, 3))
    b = np.random.default_rng(7).normal(size=(3, 64))
    ref = a @ b
    with single_threaded_blas():
        with single_threaded_blas():
            inner = a @ b
        mid = a @ b
    after = a @ b
    for x in (inner, mid, after):
        np.testing.assert_allclose(x, ref, rtol=1e-12, atol=1e-12)
