"""The separation move: where no pick fits, a push of the blocking neighbour with the closed gripper."""

from __future__ import annotations

import numpy as np
import pytest

from uncle_exec.geometry import ObstacleSpec, make_pose
from uncle_exec.planning import PlanFailure, load_profile, plan_pick
from uncle_exec.planning.separation import blocking_neighbour, plan_separation, push_geometry, spec_centre
from uncle_exec.planning.verify import recheck_segments
from uncle_exec.planning.world_scene import body_labels, centroid_grasp, fruit_centre, scene_from_world


def _fruit(fid: int, centre) -> ObstacleSpec:
    return ObstacleSpec(f"fruit_{fid}", "fruit", "sphere", np.array([0.018]), make_pose(np.asarray(centre, float)),
                        fruit_id=fid)


def test_push_goes_sideways_away_from_the_target():
    """Approach +x; neighbour 30 mm to the +y side and 10 mm deeper: the push runs along +y only (the depth
    along the approach is removed), starts r + gap beyond the target centre and sweeps ``push``; in and out
    are ``standoff`` back along the approach."""
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[0, 1, 0], [0, 0, 1], [1, 0, 0]])  # jaw +y, approach +x
    T[:3, 3] = [0.4, 0.0, 0.9]
    g = push_geometry(T, 0.02, np.array([0.41, 0.03, 0.9]), gap=0.004, push=0.015, standoff=0.06)
    assert np.allclose(g["u"], [0, 1, 0])
    assert np.allclose(g["in"][:3, 3], [0.4, 0.024, 0.9])
    assert np.allclose(g["push"][:3, 3], [0.4, 0.039, 0.9])
    assert np.allclose(g["pre"][:3, 3], [0.34, 0.024, 0.9]) and np.allclose(g["out"][:3, 3], [0.34, 0.039, 0.9])
    assert np.allclose(g["push"][:3, :3], T[:3, :3])
    assert push_geometry(T, 0.02, np.array([0.45, 0.0, 0.9]), 0.004, 0.015, 0.06) is None  # dead ahead: no side


def test_blocking_neighbour_is_the_one_the_failure_names_else_the_nearest():
    obs = [_fruit(1, [0.4, 0.05, 0.9]), _fruit(2, [0.4, -0.03, 0.9]), _fruit(7, [0.4, 0.0, 0.9])]
    assert blocking_neighbour(obs, 7, np.array([0.4, 0.0, 0.9]), "approach line hits fruit_1 (roll 0)").fruit_id == 1
    assert blocking_neighbour(obs, 7, np.array([0.4, 0.0, 0.9]), "approach line hits fruit_7").fruit_id == 2
    assert blocking_neighbour(obs, 7, np.array([0.4, 0.0, 0.9])).fruit_id == 2
    assert np.allclose(spec_centre(obs[0]), [0.4, 0.05, 0.9])
    assert blocking_neighbour([_fruit(7, [0.4, 0, 0.9])], 7, np.zeros(3)) is None


SEED, T = 5, 5
"""A dense_cluster layout and fruit whose approach no variant fits, even with compliant neighbours (its neighbours lie
2-2.6 mm away on both sides of the jaw axis)."""


@pytest.mark.slow
def test_dense_cluster_push_is_planned_where_no_pick_fits_and_keeps_off_hard_obstacles(robot):
    """dense_cluster seed 5, fruit 5 (its approach blocked even with compliant neighbours): the separation move
    is planned; its TCP ends the sweep ``push`` along the push direction from where it came in (FK, independent
    of the planner), and a PyBullet re-check (1 mm TCP steps, closed gripper) of the pushing segments touches no
    gutter, stem or truss except the pushed neighbour's own peduncle, and the transit touches nothing."""
    from uncle_exec.world.scene import World

    prof = load_profile("fruit_aware")
    world = World.build("dense_cluster", seed=SEED)
    try:
        scene = scene_from_world(world, prof, np.random.default_rng(SEED), q_start=robot.q_ready)
        f = world.fruits[T]
        g = centroid_grasp(fruit_centre(world, T), world.T_world_base, 2.0 * f.shape.max_radius, 0.35)
        fail = plan_pick(scene, T, g, prof)
        assert isinstance(fail, PlanFailure) and fail.stage == "approach"
        sep = plan_separation(scene, T, g, fail, prof)
        assert not isinstance(sep, PlanFailure), str(sep)
        assert [s.name for s in sep.segments] == ["sep_transit", "sep_in", "sep_push", "sep_out", "sep_return"]
        assert np.allclose(sep.segments[-1].q[-1], robot.q_ready)  # back where it started
        T_wb = world.T_world_base
        tcp = lambda q: (T_wb @ robot.fk(q))[:3, 3]  # noqa: E731
        q_push = sep.segments[2].q
        assert np.linalg.norm(tcp(q_push[0]) - sep.p_in) < 1e-3
        assert np.linalg.norm(tcp(q_push[-1]) - (sep.p_in + sep.push * sep.direction)) < 1e-3
        assert abs(sep.direction @ g.pose[:3, 2]) < 1e-9  # sideways to the approach
        hard = body_labels(world, ("static", "stem"))
        hard.pop(f"peduncle_{sep.neighbour}", None)
        world.arm.set_finger_width(0.0)
        try:
            rep = recheck_segments(robot, world.arm, sep.segments[1:4], hard)
            assert not rep.contacts, rep.contacts
            everything = {**body_labels(world, ("static", "stem", "fruit"))}
            rep = recheck_segments(robot, world.arm, [sep.segments[0], sep.segments[4]], everything)
            assert not rep.contacts, rep.contacts
        finally:
            world.arm.set_finger_width(robot.gripper_max_width)
    finally:
        world.close()


@pytest.mark.slow
def test_harvest_separation_step_pushes_the_neighbour_and_records_its_numbers(robot):
    """The harvest's separation step on dense_cluster seed 5, fruit 5 (truth neighbour models): the push is
    planned and executed in PyBullet, the record says ``separated`` with the pushed neighbour, which the
    closed gripper touched and moved while pushing (the simulation, not the plan, says how far, and where it
    came to rest); a second call for the same fruit does nothing (one push per fruit)."""
    from uncle_exec.harvest.loop import Harvester, HarvestSettings
    from uncle_exec.harvest.records import FruitRecord
    from uncle_exec.harvest.separate import separate
    from uncle_exec.planning import PlanningScene
    from uncle_exec.world.scene import World

    world = World.build("dense_cluster", seed=SEED)
    try:
        world.settle(1.0)
        h = Harvester(world, HarvestSettings(profile="fruit_aware"), np.random.default_rng(0), None, "truth")
        scene = PlanningScene(world.robot, world.T_world_base, h._obstacles(T, {}), world.arm.get_q())
        f = world.fruits[T]
        g = centroid_grasp(fruit_centre(world, T), world.T_world_base, 2.0 * f.shape.max_radius, 0.35)
        fail = plan_pick(scene, T, g, h.profile)
        assert isinstance(fail, PlanFailure)
        rec = FruitRecord(T, 0, 0, "plan_failed", "", attempted=True)
        assert separate(h, T, g, scene, fail, rec), rec.execution
        sep = rec.execution["separation"]
        assert rec.outcome == "separated" and sep["status"] == "ok" and sep["executed"]
        assert sep["neighbour"] != T and sep["neighbour"] in rec.obstacle_hits
        assert sep["neighbour_peak_m"] > 0.002 and sep["neighbour_force_n"] > 0.0
        assert {"gap_before_m", "gap_after_m", "target_moved_m", "planning_s", "settle"} <= set(sep)
        assert not separate(h, T, g, scene, fail, FruitRecord(T, 0, 0, "plan_failed", ""))
    finally:
        world.close()
