"""The Z1 adapter against the recording double of z1_sdk's ``unitree_arm_interface``."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from uncle_exec.errors import UserError
from uncle_exec.execution.clock import VirtualClock
from uncle_exec.execution.safety import SafetyConfig
from uncle_exec.execution.z1 import END, Z1Backend
from uncle_exec.planning.trajectory import JointTrajectory, time_parameterize, z1_limits

DOUBLES = str(Path(__file__).parent / "doubles")
LIM = z1_limits()
Q0 = np.array([0.0, 1.5, -1.0, -0.5, 0.0, 0.0])
Q1 = Q0 + np.array([0.5, -0.3, 0.4, 0.2, -0.3, 0.8])


@pytest.fixture
def sdk(monkeypatch):
    monkeypatch.syspath_prepend(DOUBLES)
    monkeypatch.delitem(sys.modules, "unitree_arm_interface", raising=False)
    import unitree_arm_interface as mod

    clock = VirtualClock(100.0)
    monkeypatch.setattr(mod, "clock", clock.now)
    monkeypatch.setattr(mod, "initial_q", Q0.copy())
    return mod, clock


def backend(sdk, **kw) -> Z1Backend:
    mod, clock = sdk
    return Z1Backend(clock=clock, **kw)


def traj(scale=1.0):
    return time_parameterize(np.array([Q0, Q1, Q0]), LIM, 0.002, scale=scale)


def test_without_sdk_the_message_says_how_to_build_it(monkeypatch):
    monkeypatch.delitem(sys.modules, "unitree_arm_interface", raising=False)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if "doubles" not in p])
    with pytest.raises(UserError, match="z1_sdk") as exc:
        Z1Backend()
    assert "cmake" in str(exc.value) and "PYTHONPATH" in str(exc.value)


def test_stream_has_the_right_rate_order_and_values(sdk):
    mod, clock = sdk
    b = backend(sdk)
    arm = b.arm
    tr = traj()
    rep = b.execute(tr, phase="approach")
    assert rep.ok, rep.reason
    assert rep.n_commands == len(tr) and rep.max_error == 0.0
    names = [r.name for r in arm.records]
    assert names[0] == "setFsmLowcmd"
    body = names[1:]
    assert body == ["setArmCmd", "setGripperCmd", "sendRecv"] * len(tr)
    sends = [r for r in arm.records if r.name == "sendRecv"]
    np.testing.assert_allclose(np.diff([r.t for r in sends]), 0.002, atol=1e-12)
    cmds = [r for r in arm.records if r.name == "setArmCmd"]
    q = np.array([c.args[0] for c in cmds])
    qd = np.array([c.args[1] for c in cmds])
    tau = np.array([c.args[2] for c in cmds])
    np.testing.assert_array_equal(q, tr.q)
    np.testing.assert_array_equal(qd, tr.qd)
    np.testing.assert_allclose(tau, 2.0 * np.sin(tr.q))  # the SDK model's inverse dynamics, passed through
    g = [r for r in arm.records if r.name == "setGripperCmd"]
    assert all(r.args == g[0].args for r in g)  # the gripper target is held while the arm moves
    np.testing.assert_allclose(b.state().q, tr.q[-1])


def test_real_clock_paces_the_stream():
    """With wall time the stream cannot run faster than 500 Hz (a lower bound only, never flaky)."""
    sys.path.insert(0, DOUBLES)
    try:
        sys.modules.pop("unitree_arm_interface", None)
        import unitree_arm_interface as mod

        mod.initial_q = Q0.copy()
        b = Z1Backend()
        n = 100
        rep = b.stream(lambda k, t: (Q0, np.zeros(6)) if k < n else END)
        ts = [r.t for r in b.arm.records if r.name == "sendRecv"]
        assert rep.ok and len(ts) == n
        assert ts[-1] - ts[0] >= (n - 1) * 0.002 * 0.95
    finally:
        sys.path.remove(DOUBLES)
        sys.modules.pop("unitree_arm_interface", None)


def test_out_of_limit_trajectory_is_refused_before_sending(sdk):
    b = backend(sdk)
    tr = traj()
    fast = JointTrajectory(tr.t[: len(tr) // 2 + 1], tr.q[::2], tr.qd[::2] * 2, tr.qdd[::2] * 4, tr.dt)
    rep = b.execute(fast)
    assert not rep.ok and rep.reason.startswith("refused") and "velocity" in rep.reason
    assert not [r for r in b.arm.records if r.name == "setArmCmd"]


def test_start_far_from_the_arm_is_refused(sdk):
    b = backend(sdk)
    rep = b.execute(time_parameterize(np.array([Q1, Q0]), LIM, 0.002))
    assert not rep.ok and "from the trajectory start" in rep.reason
    assert not [r for r in b.arm.records if r.name == "setArmCmd"]


def test_wrong_period_is_a_user_error(sdk):
    b = backend(sdk)
    with pytest.raises(UserError, match="0.002"):
        b.execute(time_parameterize(np.array([Q0, Q1]), LIM, 1 / 240))


def test_tracking_fault_aborts_with_a_damped_stop(sdk):
    b = backend(sdk, safety=SafetyConfig(tracking_limit=0.05))
    b.arm.plant_offset = np.r_[0.0, 0.08, 0, 0, 0, 0]  # the arm sags 0.08 rad on J2
    rep = b.execute(traj())
    assert not rep.ok and "tracking" in rep.reason
    cmds = [r for r in b.arm.records if r.name == "setArmCmd"]
    # one command goes out, the next cycle measures the sag and aborts: then only the damped stop
    # (measured position, zero velocity) for 0.1 s
    np.testing.assert_array_equal(cmds[0].args[0], Q0)
    assert len(cmds) == 1 + 50
    stop = cmds[1:]
    assert all(not np.any(c.args[1]) for c in stop)
    assert stop[0].args[0][1] == pytest.approx(Q0[1] + 0.08)


def test_watchdog_when_the_source_goes_silent(sdk):
    b = backend(sdk, safety=SafetyConfig(hold_s=0.05))
    tr = traj()
    rep = b.stream(lambda k, t: (tr.q[k], tr.qd[k]) if k < 200 else None)
    assert not rep.ok and "watchdog" in rep.reason
    cmds = [r for r in b.arm.records if r.name == "setArmCmd"]
    # 200 fresh + 2 carried within the window + 25 braking/hold cycles + damped stop
    assert 200 + 2 + 25 <= len(cmds) <= 200 + 2 + 26 + 60
    q = np.array([c.args[0] for c in cmds])
    assert np.linalg.norm(q[-1] - q[-2]) < 1e-12  # at rest at the end


def test_ctrl_c_is_an_estop(sdk):
    b = backend(sdk)
    tr = traj()

    def source(k, t):
        if k == 50:
            raise KeyboardInterrupt
        return tr.q[k], tr.qd[k]

    with pytest.raises(KeyboardInterrupt):
        b.stream(source)
    assert b.safety.estopped
    cmds = [r for r in b.arm.records if r.name == "setArmCmd"]
    assert len(cmds) > 50 and not np.any(cmds[-1].args[1])  # damped stop after the interrupt


def test_gripper_mapping(sdk):
    b = backend(sdk)
    res = b.gripper(0.04, 10.0)
    g = [r for r in b.arm.records if r.name == "setGripperCmd"][-1]
    assert g.args == pytest.approx((-math.pi / 4, 0.0, 1.0))
    assert res.reason == "reached" and res.width == pytest.approx(0.04, abs=1e-3)
    with pytest.raises(UserError):
        b.gripper(float("nan"), 1.0)


def test_dry_run_needs_no_sdk_and_checks_the_whole_stream(monkeypatch):
    monkeypatch.delitem(sys.modules, "unitree_arm_interface", raising=False)
    b = Z1Backend(dry_run=True)
    rep = b.execute(traj())
    assert rep.ok and rep.n_commands == len(traj())
    tr = traj()
    bad = JointTrajectory(tr.t, tr.q + np.r_[0, 0, 1.2, 0, 0, 0] * np.linspace(0, 1, len(tr))[:, None], tr.qd, tr.qdd, tr.dt)
    rep = Z1Backend(dry_run=True).execute(bad)
    assert not rep.ok and "position" in rep.reason
