"""The PyBullet backend on the greenhouse scene: a planned pick, gripping, obstacle hits."""

import numpy as np
import pytest

from uncle_exec.errors import UserError
from uncle_exec.execution.contacts import summarize
from uncle_exec.execution.demo import centroid_grasp, plan_centroid_pick
from uncle_exec.execution.pybullet_backend import PyBulletBackend
from uncle_exec.geometry import invert_pose
from uncle_exec.planning.trajectory import parameterize_segments, time_parameterize


@pytest.fixture(scope="module")
def world():
    from uncle_exec.world.scene import World

    w = World.build("greenhouse", seed=0)
    yield w
    w.close()


@pytest.fixture(scope="module")
def pick(world):
    from uncle_exec.planning.pick import PickPlan

    plan, grasp = plan_centroid_pick(world, 0)
    assert isinstance(plan, PickPlan), f"the planner found no pick of fruit 0 in greenhouse/seed 0: {plan}"
    return plan, grasp


def test_tracks_a_planned_pick_and_grips(world, pick):
    plan, grasp = pick
    b = PyBulletBackend(world, target_fruit_id=0)
    trajs = dict(parameterize_segments(plan.segments, world.robot.limits, b.dt))
    for name in ("transit", "approach"):
        rep = b.execute(trajs[name], name)
        assert rep.ok, rep.reason
        assert rep.max_error <= 0.02, (name, rep.max_tracking_error)
        assert rep.n_commands == len(trajs[name])
    # the grasp pose: the TCP is within 5 mm of where the grasp wants it
    tcp = world.arm.tcp_pose_world()
    assert np.linalg.norm(tcp[:3, 3] - grasp.pose[:3, 3]) <= 0.005
    assert rep.tcp_error <= 0.005
    np.testing.assert_allclose(b.state().q, plan.q_grasp, atol=0.02)
    # force-limited closing stops on the fruit, at about its diameter, with both jaws in contact
    g = b.gripper(0.0, 8.0)
    assert g.contact and g.reason in ("contact", "force_limit")
    d = 2 * world.fruits[0].shape.max_radius
    assert abs(g.width - d) < 0.006
    assert g.force <= 2 * 8.0 * 1.05  # the averaged jaw forces stay at the commanded limit
    assert b.monitor.holding
    n_grip = len([e for e in b.events() if e.phase == "grip"])
    rep = b.execute(trajs["lift"], "lift")
    assert rep.ok and rep.max_error <= 0.02
    # the lift report carries the events since the approach report, those of the closing jaws too
    assert {e.phase for e in rep.events} <= {"grip", "lift"}
    assert len([e for e in rep.events if e.phase == "grip"]) == n_grip
    assert all(e.phase in ("transit", "approach", "grip", "lift") for e in b.events())
    assert all(e.kind != "obstacle_hit" or e.fruit_id != 0 for e in b.events())


def test_neighbour_contact_is_an_obstacle_hit_with_its_fruit_id():
    import pybullet as p

    from uncle_exec.planning.ik import solve_ik
    from uncle_exec.world.scene import World

    w = World.build("greenhouse", seed=0)
    try:
        b = PyBulletBackend(w, target_fruit_id=0)
        # a finger pad centred on fruit 1 (a neighbour of the target): start 6 cm short of it along
        # the approach axis and push straight through it
        G = centroid_grasp(w, 1, pitch=0.3).pose
        G[:3, 3] -= G[:3, 0] * w.robot.gripper_max_width / 2
        rng = np.random.default_rng(0)
        Tb = invert_pose(w.T_world_base)
        qs = []
        for back in (0.06, -0.02):
            T = G.copy()
            T[:3, 3] -= back * G[:3, 2]
            ik = solve_ik(w.robot, Tb @ T, qs[-1] if qs else w.arm.get_q(), rng)
            assert ik.ok, ik.detail
            qs.append(ik.q)
        w.arm.set_q(qs[0])
        p.performCollisionDetection(physicsClientId=w.client)
        assert not p.getContactPoints(bodyA=w.arm.body_id, bodyB=w.fruits[1].body_id, physicsClientId=w.client)
        tr = time_parameterize(np.array(qs), w.robot.limits, b.dt, scale=0.3)
        rep = b.execute(tr, "approach")
        hits = [e for e in rep.events if e.kind == "obstacle_hit"]
        assert 1 in {e.fruit_id for e in hits}, rep.events
        assert all(e.fruit_id != 0 and e.phase == "approach" and e.force >= 0 for e in hits)
        first = next(e for e in hits if e.fruit_id == 1)
        assert first.body == "fruit:1" and first.link.startswith("finger")  # which robot link touched it
        assert summarize(b.events())["obstacle_hit"] == len([e for e in b.events() if e.kind == "obstacle_hit"])
    finally:
        w.close()


def test_bad_streams_are_refused_in_sim(world):
    b = PyBulletBackend(world)
    q = world.arm.get_q()
    far = time_parameterize(np.array([q + 0.3, q]), world.robot.limits, b.dt)
    rep = b.execute(far)
    assert not rep.ok and "from the trajectory start" in rep.reason
    with pytest.raises(UserError, match="re-generate"):
        b.execute(time_parameterize(np.array([q, q + 0.1]), world.robot.limits, 0.002))
    with pytest.raises(UserError):
        b.gripper(float("nan"))


def test_execute_pick_blends_dense_segments():
    from uncle_exec.execution.pick_runner import execute_pick
    from uncle_exec.planning.pick import PickPlan
    from uncle_exec.planning.trajectory import parameterize_dense, parameterize_segments
    from uncle_exec.world.scene import World

    w = World.build("greenhouse", seed=0)
    try:
        plan, _ = plan_centroid_pick(w, 0)
        assert isinstance(plan, PickPlan)
        b = PyBulletBackend(w, target_fruit_id=0)
        res = execute_pick(b, plan, w.robot.limits, grip_force=8.0)
        assert res.ok, res.reason
        assert [r.phase for r in res.reports] == [s.name for s in plan.segments]
        assert all(r.max_error <= 0.02 for r in res.reports)
        assert res.grip is not None and res.grip.contact
        phase_total = sum(tr.duration for _, tr in parameterize_segments(plan.segments, w.robot.limits, b.dt))
        blended_total = sum(
            parameterize_dense(s.q, w.robot.limits, b.dt).duration if s.name != "transit" and len(s.q) > 2
            else time_parameterize(s.q, w.robot.limits, b.dt).duration for s in plan.segments)
        assert blended_total <= phase_total + 1e-9  # blending never makes a pick slower
        # executed motion = the trajectories plus at most the settle time after each segment
        assert blended_total - 1e-9 <= res.motion_s <= blended_total + b.settle_s * len(plan.segments) + 1e-6
    finally:
        w.close()
