"""The executor's hold until the plant is still, and the transfer planned around the neighbours."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pybullet as p
import pytest

from uncle_exec.harvest.loop import Harvester, HarvestSettings
from uncle_exec.execution.clock import VirtualClock
from uncle_exec.harvest.settle import SETTLE, _spread, hold_until_still, wait_until_still
from uncle_exec.harvest.transfer import plan_transfer
from uncle_exec.planning import PlanningScene, fruit_obstacles_from_cloud, load_profile
from uncle_exec.planning.collision import CheckContext, CollisionWorld
from uncle_exec.world import World, load_scenario


def test_spread_is_the_largest_distance_between_frames_of_one_fruit():
    a = {0: np.zeros(3), 1: np.array([1.0, 0.0, 0.0]), 2: np.zeros(3)}
    b = {0: np.array([0.0, 0.003, 0.0]), 1: np.array([1.0, 0.0, 0.0])}
    c = {0: np.array([0.0, -0.001, 0.0]), 1: np.array([1.0, 0.0, 0.0005])}
    spread, who = _spread([a, b, c])
    assert who == 0 and spread == pytest.approx(0.004)  # 3 mm up to 1 mm down; fruit 2 is not in every frame
    assert _spread([a, {}]) == (0.0, None)


@pytest.mark.parametrize("perception_s, frame_times", [(0.0, [0.0, 0.2, 0.4]), (0.15, [0.0, 0.2, 0.4]),
                                                        (0.3, [0.0, 0.3, 0.6])])
def test_frames_are_spaced_from_when_each_was_taken(perception_s, frame_times):
    """The shared hold on any clock: a perception that takes time (the real camera and detector) does not stretch
    the 0.2 s spacing, and one slower than the period is followed at once; a still scene ends after 3 frames."""
    clock, taken = VirtualClock(10.0), []

    def perceive():
        taken.append(clock.now())
        clock.t += perception_s
        return len(taken), {7: np.array([0.1, 0.2, 0.3])}

    out, last = wait_until_still(perceive, clock.now, lambda s: clock.sleep_until(clock.now() + s))
    assert last == 3 and out["frames"] == 3 and out["still"] and out["spread_mm"] == 0.0
    np.testing.assert_allclose(np.array(taken) - taken[0], frame_times, atol=1e-12)
    assert taken[0] == pytest.approx(10.0 + SETTLE.hold_s)
    assert out["waited_s"] == pytest.approx(frame_times[-1] + perception_s)


def test_a_swing_is_waited_out_until_three_frames_agree():
    """A fruit whose perceived centre swings ±a·e^(−t/τ) (a = 20 mm, τ = 0.5 s, half period 0.2 s, so every frame
    sees an extreme): the hold ends with the first 3-frame window within 2 mm, computed by hand from the same rule."""
    clock = VirtualClock()
    a, tau = 0.02, 0.5
    pos = lambda t: a * np.exp(-t / tau) * (-1.0) ** round(t / 0.2)  # noqa: E731

    def perceive():
        return None, {0: np.array([pos(clock.now()), 0.0, 0.0])}

    out, _ = wait_until_still(perceive, clock.now, lambda s: clock.sleep_until(clock.now() + s), SETTLE)
    # by hand: windows of 3 frames 0.2 s apart; a window spread above 8 mm is dropped and the next starts 0.6 s on
    t, window, frames = SETTLE.hold_s, [], 0
    while True:
        window.append(pos(t))
        frames += 1
        if len(window) == 3:
            spread = max(window) - min(window)
            if spread <= SETTLE.tolerance_m:
                break
            window = window[1:] if spread <= 4 * SETTLE.tolerance_m else []
            t += 0.2 if window else 0.6
        else:
            t += 0.2
        assert t - SETTLE.hold_s <= SETTLE.max_wait_s
    assert out["still"] and out["frames"] == frames and out["waited_s"] == pytest.approx(t - SETTLE.hold_s)
    assert frames > 3


@pytest.fixture(scope="module")
def harvester():
    sc = load_scenario("clustered")
    sc.robot.gripper = "w40"
    world = World.build(sc, seed=1002)
    world.settle(1.0)
    h = Harvester(world, HarvestSettings(method="centroid-partial", profile="fruit_aware", max_passes=1),
                  np.random.default_rng(0), None, "partial")
    yield h
    world.close()


def _speed(world, fid):
    return float(np.linalg.norm(world.fruit_velocity(fid)[0]))


def test_a_still_plant_is_seen_still_at_once_and_a_swinging_one_is_waited_for(harvester):
    h, world = harvester, harvester.world
    out = hold_until_still(h, set())
    assert out["still"] and out["frames"] == SETTLE.frames
    assert out["waited_s"] == pytest.approx(SETTLE.period_s * (SETTLE.frames - 1), abs=0.01)
    assert h._reuse[0] == world.sim_time  # the last frame is the next perception
    # set one fruit swinging (0.25 m/s sideways: a ~20 mm swing on its peduncle) and hold again
    fid = world.fruits[0].fruit_id
    p.resetBaseVelocity(world.fruits[fid].body_id, [0.0, 0.25, 0.0], [0.0, 0.0, 0.0], physicsClientId=world.client)
    world.step(1)
    assert _speed(world, fid) > 0.1
    out = hold_until_still(h, set(), replace(SETTLE, hold_s=0.0))
    assert out["waited_s"] > SETTLE.period_s * SETTLE.frames  # it did not stop at the first window
    if out["still"]:  # then the fruit is indeed nearly at rest (a 2 mm spread over 0.4 s: < ~15 mm/s)
        assert out["spread_mm"] <= 1e3 * SETTLE.tolerance_m and _speed(world, fid) < 0.03
    else:
        assert out["waited_s"] == pytest.approx(SETTLE.max_wait_s, abs=0.01) and out["moving"] is not None
    # fruit excluded (taken, knocked off: they may roll in the basket) are not waited for; a swinging fruit moves its
    # truss-mates too, so the whole truss is left out here
    p.resetBaseVelocity(world.fruits[fid].body_id, [0.0, 0.25, 0.0], [0.0, 0.0, 0.0], physicsClientId=world.client)
    world.step(1)
    assert hold_until_still(h, {f.fruit_id for f in world.fruits}, replace(SETTLE, hold_s=0.0))["frames"] == SETTLE.frames


def test_the_transfer_keeps_clear_of_the_neighbour_models_and_falls_back_to_static(harvester):
    world = harvester.world
    prof = load_profile("fruit_aware")
    fruit = [fruit_obstacles_from_cloud(world.gt_surface_points(f.fruit_id, 300, np.random.default_rng(f.fruit_id)),
                                        f.fruit_id, "hull", prof.clearance) for f in world.fruits]
    scene = PlanningScene(world.robot, world.T_world_base, list(world.static_obstacle_specs()) + fruit, world.arm.get_q())
    place, info = plan_transfer(world, prof, scene, 0.017)
    assert info == {"around": "neighbours", "neighbours": len(fruit)} and place.name == "place"
    cw = CollisionWorld(world.robot, fruit, world.T_world_base, prof.margin, prof.motion_resolution)
    assert cw.check_path(place.q, CheckContext(attached_radius=0.017, label="place"))
    # a neighbour model around the held fruit (the arm starts inside it): planned around the static parts alone
    T_tcp = world.arm.tcp_pose_world()
    from uncle_exec.geometry import ObstacleSpec
    blob = ObstacleSpec("fruit_99", "fruit", "sphere", np.array([0.05]), _pose(T_tcp[:3, 3]), fruit_id=99)
    scene2 = PlanningScene(world.robot, world.T_world_base, [blob], world.arm.get_q())
    place, info = plan_transfer(world, prof, scene2, 0.017)
    assert info["around"] == "static" and "neighbours_failed" in info and place.name == "place"
    # a profile that models no fruit never plans around them
    assert plan_transfer(world, load_profile("naive"), scene2, 0.017)[1] == {"around": "static", "neighbours": 0}


def _pose(t):
    T = np.eye(4)
    T[:3, 3] = t
    return T
