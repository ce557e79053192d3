"""The lift segment's detach motion: straight pull vs bend-and-twist, geometry by hand and planned picks."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from uncle_exec.geometry import make_pose
from uncle_exec.planning import PickPlan, PlanningScene, fruit_obstacles_from_cloud, load_profile, plan_pick
from uncle_exec.planning.detach import DetachSettings, detach_rotation, lift_waypoints
from uncle_exec.planning.limits import path_outside, robot_planning_limits
from uncle_exec.planning.pick import grasp_poses
from uncle_exec.planning.world_scene import centroid_grasp

T_WB = make_pose((0.0, 0.0, 0.75))
UP = np.array([0.0, 0.0, 1.0])


def _angle(Ra, Rb):
    return float(np.linalg.norm(Rotation.from_matrix(Ra.T @ Rb).as_rotvec()))


def test_rotation_by_hand():
    g = centroid_grasp(np.array([0.45, -0.1, 1.05]), T_WB, width=0.035, pitch=0.35).pose
    st = DetachSettings(motion="bend_twist", bend=0.5, twist=0.0)
    R = detach_rotation(g, UP, st, 1.0, 1.0)
    # a pure bend turns the TCP 0.5 rad about its own approach axis: the approach stays, the jaw axis turns
    assert np.allclose(R[:, 2], g[:3, 2], atol=1e-12)
    assert _angle(g[:3, :3], R) == pytest.approx(0.5)
    assert float(R[:, 0] @ g[:3, 0]) == pytest.approx(np.cos(0.5))
    # a pure twist turns it about the world vertical; half-way through rotate_fraction it is half done
    st = DetachSettings(motion="bend_twist", bend=0.0, twist=0.6, rotate_fraction=0.5)
    R = detach_rotation(g, UP, st, -1.0, 0.25)
    assert np.allclose(Rotation.from_matrix(R @ g[:3, :3].T).as_rotvec(), -0.3 * UP, atol=1e-12)
    assert np.allclose(detach_rotation(g, UP, st, 1.0, 0.9), detach_rotation(g, UP, st, 1.0, 0.5))
    assert np.allclose(detach_rotation(g, UP, st, 0.0, 1.0), g[:3, :3])


def test_waypoints_follow_the_pull_line_and_turn_about_the_grasp_centre():
    prof = load_profile("fruit_aware")
    g = centroid_grasp(np.array([0.45, -0.1, 1.05]), T_WB, width=0.035, pitch=0.35).pose
    poses = grasp_poses(g, prof)
    st = DetachSettings(motion="bend_twist", bend=0.5, twist=0.6)
    way = lift_waypoints(poses["grasp"], poses["lift"], UP, st, 1.0, prof.cartesian_step)
    assert np.allclose(way[0], poses["grasp"]) and np.allclose(way[-1][:3, 3], poses["lift"][:3, 3])
    p0, p1 = poses["grasp"][:3, 3], poses["lift"][:3, 3]
    d = (p1 - p0) / np.linalg.norm(p1 - p0)
    for T in way:  # every TCP position on the pull line (the rotation is about the TCP, the grasp centre)
        r = T[:3, 3] - p0
        assert np.linalg.norm(r - (r @ d) * d) < 1e-12
    steps = [_angle(a[:3, :3], b[:3, :3]) for a, b in zip(way[:-1], way[1:])]
    assert max(steps) <= st.rotation_step + 1e-9
    assert _angle(way[0][:3, :3], way[-1][:3, :3]) == pytest.approx(
        _angle(np.eye(3), (Rotation.from_rotvec(0.6 * UP) * Rotation.from_rotvec(0.5 * g[:3, 2])).as_matrix()))
    assert DetachSettings().signs() == [0.0]
    assert st.signs() == [1.0, -1.0, 0.0]


def test_planned_bend_twist_pick(robot):
    """A planned bend-and-twist pick turns the held fruit as stated, inside the planning limits."""
    target = (T_WB @ np.array([0.45, -0.14, 0.30, 1.0]))[:3]
    rng = np.random.default_rng(0)
    d = rng.normal(size=(300, 3))
    cloud = target + 0.02 * d / np.linalg.norm(d, axis=1, keepdims=True)
    scene = PlanningScene(robot, T_WB, [fruit_obstacles_from_cloud(cloud, 0, "hull", 0.002)], robot.q_ready)
    g = centroid_grasp(target, T_WB, width=0.04, pitch=0.2)
    prof = load_profile("fruit_aware")
    prof.detach = DetachSettings(motion="bend_twist", bend=0.5, twist=0.6)
    plan = plan_pick(scene, 0, g, prof)
    assert isinstance(plan, PickPlan), str(plan)
    assert plan.detach in ("bend_twist+1", "bend_twist-1")
    T0 = T_WB @ robot.fk(plan.q_grasp)
    T1 = T_WB @ robot.fk(plan.q_lift)
    want = np.linalg.norm((Rotation.from_rotvec(0.6 * UP) * Rotation.from_rotvec(0.5 * T0[:3, 2])).as_rotvec())
    assert _angle(T0[:3, :3], T1[:3, :3]) == pytest.approx(want, abs=2e-3)
    pull = grasp_poses(plan.T_world_grasp, prof)["lift"][:3, 3]
    assert np.linalg.norm(T1[:3, 3] - pull) < 1e-3
    lim = robot_planning_limits(robot)
    for s in plan.segments:
        assert path_outside(s.q, lim) is None
    # the retreat keeps the turned grip
    T2 = T_WB @ robot.fk(plan.q_retreat)
    assert _angle(T1[:3, :3], T2[:3, :3]) < 2e-3
    straight = plan_pick(scene, 0, g, "fruit_aware")
    assert isinstance(straight, PickPlan) and straight.detach == "pull"
    assert _angle((T_WB @ robot.fk(straight.q_grasp))[:3, :3], (T_WB @ robot.fk(straight.q_lift))[:3, :3]) < 2e-3


def test_open_side_and_the_sideways_pull_by_hand():
    from uncle_exec.planning.detach import open_side
    from uncle_exec.planning.pick import lift_options

    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # jaw x = world y, approach z = world x
    T[:3, 3] = (0.45, 0.0, 1.0)
    near_minus = np.array([[0.45, -0.040, 1.0], [0.45, 0.055, 1.0]])  # 40 mm on the -jaw side, 55 mm on the +jaw side
    assert open_side(T, near_minus) == 1.0
    assert open_side(T, near_minus * [1, -1, 1]) == -1.0
    assert open_side(T, near_minus[:1]) == 1.0  # the side without a neighbour is open
    assert open_side(T, near_minus + [0.0, 0.0, 0.5]) == 0.0  # none within reach
    assert open_side(T, np.zeros((0, 3))) == 0.0
    prof = load_profile("fruit_aware").model_copy(update={"lift_side": 0.02})
    poses = grasp_poses(T, prof)
    opts = lift_options(poses, prof, UP, side=1.0)
    assert len(opts) == 2 and opts[0]["side"] == 1.0 and "side" not in opts[1]
    assert np.allclose(opts[0]["lift"][:3, 3] - poses["lift"][:3, 3], [0.0, 0.02, 0.0])  # 20 mm along +jaw (world y)
    assert np.allclose(opts[0]["retreat"][:3, 3] - opts[0]["lift"][:3, 3], poses["retreat"][:3, 3] - poses["lift"][:3, 3])
    assert np.allclose(opts[1]["lift"], poses["lift"])  # then the pull as it is
    assert len(lift_options(poses, prof, UP, side=0.0)) == 1
    assert len(lift_options(poses, prof.model_copy(update={"lift_side": 0.0}), UP, side=1.0)) == 1  # lift_side 0: never sideways
