"""Execution events that come out of the simulated contact: compression, neighbour damage, mis-capture,
knocked-off neighbours, slip."""

import numpy as np
import pybullet as p
import pytest

from uncle_exec.execution.contacts import BRUISE_FORCE, ContactMonitor, compression
from uncle_exec.execution.demo import plan_centroid_pick
from uncle_exec.execution.pybullet_backend import PyBulletBackend
from uncle_exec.planning.trajectory import parameterize_segments


def test_compression_by_hand():
    assert compression(np.array([[10.0, 0, 0], [-10.0, 0, 0]])) == pytest.approx(10.0)  # squeezed from both sides
    assert compression(np.array([[10.0, 0, 0]])) == 0.0  # a single push accelerates, it does not squeeze
    assert compression(np.array([[6.0, 0, 0], [0, 8.0, 0]])) == pytest.approx(0.5 * (14.0 - 10.0))


def test_knocked_off_neighbour_is_charged_to_the_running_attempt():
    from uncle_exec.world import World

    w = World.build("greenhouse", seed=0)
    try:
        w.settle(0.3)
        mon = ContactMonitor(w, target_fruit_id=0)
        p.removeConstraint(w.fruits[3].constraint_id, physicsClientId=w.client)
        w.fruits[3].constraint_id = None
        w.step()
        new = mon.update(w.sim_time, "approach", w.scenario.physics.timestep)
        assert [(e.kind, e.fruit_id, e.phase) for e in new if e.kind == "knocked_off"] == [("knocked_off", 3, "approach")]
        w.step()
        assert not [e for e in mon.update(w.sim_time, "approach", 1 / 240) if e.kind == "knocked_off"]  # once
    finally:
        w.close()


def _close_on_fruit_0(w, target: int) -> PyBulletBackend:
    """Plan the centroid pick of fruit 0 in ``w`` (settled 0.5 s first), tell the monitor ``target`` is the target,
    run transit and approach, close the jaws and hold 0.2 s; the backend afterwards."""
    w.settle(0.5)
    plan, _ = plan_centroid_pick(w, 0)
    b = PyBulletBackend(w, target_fruit_id=target)
    trajs = dict(parameterize_segments(plan.segments, w.robot.limits, b.dt))
    b.gripper(plan.finger_width)
    for name in ("transit", "approach"):
        b.execute(trajs[name], name)
    b.gripper(0.0)
    b.stop(0.2)
    return b


@pytest.mark.slow
def test_jaws_closed_on_a_neighbour_squeeze_it_and_count_as_mis_capture():
    """Plan a pick of fruit 0 but tell the monitor the target is fruit 2: the jaws then squeeze a 'neighbour'
    with 10 N per jaw — above the 9.8 N bruise force — and hold it between them."""
    from uncle_exec.world import World

    w = World.build("greenhouse", seed=0)
    try:
        b = _close_on_fruit_0(w, target=2)
        b.stop(0.1)
        kinds = {(e.kind, e.fruit_id) for e in b.events()}
        assert ("mis_capture", 0) in kinds
        assert ("neighbour_damage", 0) in kinds
        assert b.monitor.neighbour_loads[0]["peak_compression_n"] >= BRUISE_FORCE
        assert ("obstacle_hit", 0) in kinds
    finally:
        w.close()


def test_a_fruit_between_open_jaws_is_stuck_and_a_released_one_is_not():
    """Jaws closed on the target: it touches both, so it counts as stuck; opened to the full 0.06 m it hangs free of
    the fingers and nothing is reported."""
    from uncle_exec.world import World

    w = World.build("greenhouse", seed=0)
    try:
        b = _close_on_fruit_0(w, target=0)
        stuck = b.monitor.check_stuck(w.sim_time)
        assert [(e.kind, e.fruit_id) for e in stuck] == [("stuck_in_jaws", 0)] and stuck[0].force > 1.0
        b.gripper(w.robot.gripper_max_width)
        b.stop(0.3)
        assert w.robot.gripper_max_width > 0.05 and b.monitor.check_stuck(w.sim_time) == []
    finally:
        w.close()


def _hold_against(b, w, fid: int, force_n: float, seconds: float):
    """Hold the arm still in phase ``lift`` for ``seconds`` while ``force_n`` [N] pulls fruit ``fid`` (its peduncle
    removed) out of the jaws along the TCP's approach axis; the backend's monitor measures the slip."""
    from uncle_exec.planning.joint_trajectory import JointTrajectory

    p.removeConstraint(w.fruits[fid].constraint_id, physicsClientId=w.client)
    w.fruits[fid].constraint_id = None
    body = w.fruits[fid].body_id
    pull = -force_n * w.arm.tcp_pose_world()[:3, 2]  # back out of the jaws, against the approach

    def push(t, phase, events):
        pos, _ = p.getBasePositionAndOrientation(body, physicsClientId=w.client)
        p.applyExternalForce(body, -1, pull.tolist(), pos, p.WORLD_FRAME, physicsClientId=w.client)

    n = int(round(seconds / b.dt))
    q = np.repeat(w.arm.get_q()[None], n, axis=0)
    b.step_observers.append(push)
    b.execute(JointTrajectory(np.arange(n) * b.dt, q, np.zeros_like(q), np.zeros_like(q), b.dt), "lift")
    b.step_observers.remove(push)


@pytest.mark.parametrize("force_n,slips", [(2.0, False), (30.0, True)])
def test_slip_is_measured_at_the_pads_below_and_beyond_the_grip_capacity(force_n, slips):
    """Jaws closed on fruit 0 at 10 N per jaw with pad friction 0.5: a 2 N pull along the approach (a fifth of the
    2 mu N = 10 N capacity) moves it in the jaws by well under the 5 mm slip distance; a 30 N pull slides it out
    (a ``slip`` event, the measured slip beyond 5 mm)."""
    from uncle_exec.execution.contacts import SLIP_DISTANCE
    from uncle_exec.world import World

    w = World.build("greenhouse", seed=0)
    try:
        b = _close_on_fruit_0(w, target=0)
        _hold_against(b, w, 0, force_n, 0.5)
        kinds = [e.kind for e in b.events()]
        assert ("slip" in kinds) == slips, (kinds, b.monitor.slip_max)
        if slips:
            assert b.monitor.slip_max > SLIP_DISTANCE
        else:
            assert b.monitor.slip_max < 0.2 * SLIP_DISTANCE
    finally:
        w.close()
