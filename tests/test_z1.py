"""The Z1 adapter against the controller double (tests/doubles: z1_sdk's interface + a z1_controller stand-in).

The double runs in wall time (a controller thread at 500 Hz, the SDK's send thread), so these tests take
the arm's real motion time; the scenarios are shared between tests to keep the file at ~20 s. Every
assertion is about behaviour the packet log records (what the controller received and did).
"""

from __future__ import annotations

import math
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from uncle_exec.errors import UserError
from uncle_exec.execution.safety import SafetyConfig
from uncle_exec.execution.z1 import END, Z1Backend
from uncle_exec.planning.trajectory import JointTrajectory, time_parameterize, z1_limits

pytestmark = pytest.mark.realtime  # the controller double streams in real time: run alone (Makefile)

DOUBLES = str(Path(__file__).parent / "doubles")
LIM = z1_limits()
HOME = np.zeros(6)
READY = np.array([0.0, 1.5, -1.0, -0.5, 0.0, 0.0])
PICK = READY + np.array([0.3, -0.2, 0.25, 0.1, 0.0, 0.3])
FRUIT_W = 0.03  # m between the jaws


def traj(a, b, scale=1.0) -> JointTrajectory:
    return time_parameterize(np.array([a, b]), LIM, 0.002, scale=scale)


def load_double():
    """Import the SDK double fresh (and its controller module)."""
    sys.path.insert(0, DOUBLES)
    for m in ("unitree_arm_interface", "z1_controller_double"):
        sys.modules.pop(m, None)
    import unitree_arm_interface as mod

    return mod


def unload_double(mod) -> None:
    mod.shutdown()
    for m in ("unitree_arm_interface", "z1_controller_double"):
        sys.modules.pop(m, None)
    while DOUBLES in sys.path:
        sys.path.remove(DOUBLES)


@pytest.fixture
def sdk():
    mod = load_double()
    yield mod
    unload_double(mod)


def timed(windows, fn, *a, **kw):
    t = time.monotonic()
    try:
        return fn(*a, **kw)
    finally:
        windows.append((t, time.monotonic()))


def limp_away(mod, ctrl):
    return mod.ctl.limp_away_from_rest(ctrl)


# ---------------------------------------------------------------------------------------- the main session
@pytest.fixture(scope="module")
def two_picks():
    """Start at home, leave it, open, approach, close on a fruit, retreat, idle 3 s, a second pick, close()."""
    mod = load_double()
    ctrl = mod.start_controller(object_width=FRUIT_W)
    out: dict = {"mod": mod, "ctrl": ctrl, "reports": [], "grips": [], "windows": [], "error": None}
    try:
        t = time.monotonic()
        b = Z1Backend()
        out["start_s"] = time.monotonic() - t
        out["b"] = b

        def ex(a, z):  # planned from the measured joints, as the harvest does
            out["reports"].append(timed(out["windows"], b.execute, traj(b.state().q, z)))

        ex(HOME, READY)
        out["grips"].append(b.gripper(0.08, 10.0))
        ex(READY, PICK)
        out["grips"].append(b.gripper(0.0, 10.0))
        out["squeeze_target"] = float(b.arm._cmd["q"][6])
        ex(PICK, READY)
        out["state_before_idle"] = ctrl.state
        out["idle"] = (time.monotonic(), time.monotonic() + 3.0)
        time.sleep(3.0)
        out["state_after_idle"] = ctrl.state
        ex(READY, PICK)
        ex(PICK, READY)
        out["q_before_close"] = ctrl.q.copy()
        t = time.monotonic()
        b.close()
        out["close_s"] = time.monotonic() - t
    except Exception as exc:  # reported by the tests below
        out["error"] = exc
    yield out
    unload_double(mod)


def test_a_session_that_starts_at_home_is_not_refused(two_picks):
    assert two_picks["error"] is None, two_picks["error"]
    reps = two_picks["reports"]
    assert len(reps) == 5 and all(r.ok for r in reps), [r.reason for r in reps]
    assert two_picks["start_s"] < 1.0


def test_no_packet_makes_the_arm_limp_away_from_rest(two_picks):
    ctrl = two_picks["ctrl"]
    bad = limp_away(two_picks["mod"], ctrl)
    assert not bad, f"{len(bad)} limp packets, first at joints {np.round(bad[0].q_meas, 3)}"
    assert all(np.all(r.packet.kp[:6] > 0) for r in ctrl.log if r.applied)
    # literally: no packet of any kind with a zero arm gain while the arm was away from home
    assert not [r for r in ctrl.log if np.max(np.abs(r.q_meas)) > 0.05 and np.any(r.packet.kp[:6] <= 0)]


def test_no_command_far_from_the_arm_outside_a_streamed_trajectory(two_picks):
    ctrl, win = two_picks["ctrl"], two_picks["windows"]
    inside = lambda t: any(a <= t <= b for a, b in win)  # noqa: E731
    far = [(r.t, float(np.max(np.abs(r.packet.q[:6] - r.q_meas)))) for r in ctrl.log if r.applied and not inside(r.t)]
    assert far and max(d for _, d in far) <= 0.05, max(far, key=lambda x: x[1])


def test_no_fall_to_passive_while_idling_3_s_between_picks(two_picks):
    ctrl = two_picks["ctrl"]
    mod = two_picks["mod"]
    assert two_picks["state_before_idle"] == two_picks["state_after_idle"] == mod.ctl.LOWCMD
    assert not [tr for tr in ctrl.transitions if "no packet" in tr[3]]
    # the hold covered the idle: packets kept coming (1,500 at 500 Hz; a loaded machine stalls the double's threads)
    a, b = two_picks["idle"]
    assert sum(1 for r in ctrl.log if a <= r.t <= b and r.applied) > 300


def test_close_ends_in_jointctrl_at_home_within_a_bound(two_picks):
    ctrl, mod = two_picks["ctrl"], two_picks["mod"]
    assert ctrl.state == mod.ctl.JOINTCTRL and np.max(np.abs(ctrl.q)) < 1e-6
    bound = np.max(np.abs(two_picks["q_before_close"])) / mod.ctl.BACK_TO_START_SPEED + 2.0
    assert two_picks["close_s"] <= bound


def test_no_sdk_call_blocks_longer_than_2_s(two_picks):
    arm = two_picks["b"].arm
    long = [(r.name, r.t_end - r.t) for r in arm.records if r.t_end - r.t > 2.0 and r.name != "backToStart"]
    assert not long
    # the return home lasts as long as the motion it makes (≤ 1.5 rad at 1 rad/s here)
    assert all(r.t_end - r.t < 1.5 / 1.0 + 1.0 for r in arm.records if r.name == "backToStart")


def test_the_grip_is_a_position_squeeze_past_the_measured_contact(two_picks):
    mod = two_picks["mod"]
    opened, closed = two_picks["grips"]
    assert opened.reason == "reached" and not opened.contact
    assert closed.contact and closed.reason == "contact"
    a_obj = mod.ctl.angle_for_width(FRUIT_W)
    contact_angle = two_picks["b"].last_gripper_angle
    assert contact_angle == pytest.approx(a_obj, abs=0.01)
    assert two_picks["squeeze_target"] == pytest.approx(contact_angle + two_picks["b"].cfg.gripper_squeeze, abs=1e-9)


def test_streams_go_out_at_500_hz_with_gravity_feed_forward(two_picks):
    """Inside a stream: setArmCmd, setGripperCmd, sendRecv per cycle, q as planned, tau = the SDK model's ID."""
    arm, rep0 = two_picks["b"].arm, two_picks["reports"][0]
    a, b = two_picks["windows"][0]
    recs = [r for r in arm.records if a <= r.t <= b and r.thread == "MainThread"]
    cmds = [r for r in recs if r.name == "setArmCmd"]
    sends = [r for r in recs if r.name == "sendRecv"]
    tr = traj(HOME, READY)
    streamed = np.array([c.args[0] for c in cmds[-len(tr) - 1:-1]])  # the last one is the hold after it
    np.testing.assert_array_equal(streamed, tr.q)
    model = arm._ctrlComp.armModel
    k = len(tr) // 2
    c = cmds[-len(tr) - 1 + k]
    np.testing.assert_allclose(c.args[2], model.inverseDynamics(tr.q[k], tr.qd[k], tr.qdd[k], np.zeros(6)), atol=1e-9)
    ts = np.array([r.t for r in sends[-len(tr):]])
    assert ts[-1] - ts[0] >= (len(tr) - 1) * 0.002 * 0.95  # paced, never faster than 500 Hz
    assert rep0.n_commands == len(tr)


# ---------------------------------------------------------------------------------------- start-up cases
def test_start_from_jointctrl_away_from_home_goes_home_first(sdk):
    ctrl = sdk.start_controller(READY, state="JOINTCTRL")
    b = Z1Backend()
    try:
        assert not limp_away(sdk, ctrl), "a PASSIVE request or zero-gain command away from rest"
        applied = [r for r in ctrl.log if r.applied]
        assert max(float(np.max(np.abs(r.packet.q[:6] - r.q_meas))) for r in applied) <= 0.05
        assert ctrl.state == sdk.ctl.LOWCMD and np.max(np.abs(ctrl.q)) < 1e-3
        names = [r.name for r in b.arm.records if r.name in ("backToStart", "setFsmLowcmd")]
        assert names == ["backToStart", "setFsmLowcmd"]
    finally:
        b.close()


def test_passive_away_from_home_is_refused_without_touching_the_arm(sdk):
    ctrl = sdk.start_controller(READY + np.r_[0, -0.4, 0.3, 0, 0, 0], state="PASSIVE")
    time.sleep(0.3)  # a limp arm settles where it can
    with pytest.raises(UserError, match="PASSIVE .limp.") as exc:
        Z1Backend()
    assert "home" in str(exc.value)
    assert not [r for r in ctrl.log if int(r.packet.state) in (sdk.ctl.PASSIVE, sdk.ctl.LOWCMD)]


def test_no_controller_is_reported_within_2_s(sdk):
    t = time.monotonic()
    with pytest.raises(UserError, match="no answer from z1_controller"):
        _bounded(Z1Backend, 3.0)
    assert time.monotonic() - t < 2.0


def _bounded(fn, timeout):
    """Call ``fn`` in a thread; fail the test if it does not return within ``timeout`` s."""
    box = {}

    def run():
        try:
            box["v"] = fn()
        except BaseException as exc:  # noqa: BLE001
            box["e"] = exc

    th = threading.Thread(target=run, daemon=True)
    th.start()
    th.join(timeout)
    assert not th.is_alive(), f"still blocked after {timeout} s"
    if "e" in box:
        raise box["e"]
    return box["v"]


def test_a_lost_controller_is_reported_within_1_s(sdk):
    ctrl = sdk.start_controller()
    b = Z1Backend()
    killed = {}

    def source(k, t):
        if k == 100:
            killed["t"] = time.monotonic()
            ctrl.kill()
        return (HOME, np.zeros(6)) if k < 400 else END

    rep = _bounded(lambda: b.stream(source), 3.0)
    reported = time.monotonic() - killed["t"]
    assert not rep.ok and "stopped answering" in rep.reason and reported < 1.0
    t = time.monotonic()
    _bounded(b.close, 3.0)
    assert time.monotonic() - t < 2.0
    after = [r for r in b.arm.records if r.t >= killed["t"]]
    assert after and max(r.t_end - r.t for r in after) <= 0.6  # one receive timeout, then nothing more is tried
    again = b.execute(traj(HOME, READY))
    assert not again.ok and "gone" in again.reason


def test_a_controller_fallen_to_passive_aborts_the_stream_and_is_no_contact(sdk):
    ctrl = sdk.start_controller(object_width=FRUIT_W, gripper_q=-1.0)
    b = Z1Backend()
    try:
        b.arm.loopOff()  # the hold stops (a frozen process): the controller times out to a sticky PASSIVE
        time.sleep(2.3)
        assert ctrl.state == sdk.ctl.PASSIVE
        g = b.gripper(0.0, 10.0)
        assert not g.contact and g.reason != "contact"
        rep = b.execute(traj(HOME, READY))
        assert not rep.ok and "LOWCMD" in rep.reason
    finally:
        b.close()


def test_ctrl_c_holds_where_the_arm_is(sdk):
    ctrl = sdk.start_controller()
    b = Z1Backend()
    try:
        tr = traj(HOME, READY)

        def source(k, t):
            if k == 300:
                raise KeyboardInterrupt
            return tr.q[k], tr.qd[k]

        with pytest.raises(KeyboardInterrupt):
            b.stream(source)
        assert b.safety.estopped and b.session.looping  # the SDK's thread holds
        time.sleep(0.1)
        assert ctrl.state == sdk.ctl.LOWCMD
        np.testing.assert_allclose(b.session.hold_q, ctrl.q, atol=0.02)
        assert np.max(np.abs(ctrl.q)) > 0.05  # held out there, not dropped and not sent home
    finally:
        b.safety.clear_estop()
        b.close()
    assert ctrl.state == sdk.ctl.JOINTCTRL


def test_watchdog_when_the_source_goes_silent(sdk):
    sdk.start_controller()
    b = Z1Backend(safety=SafetyConfig(hold_s=0.05))
    try:
        tr = traj(HOME, READY)
        rep = b.stream(lambda k, t: (tr.q[k], tr.qd[k]) if k < 200 else None)
        assert not rep.ok and "watchdog" in rep.reason
        assert b.session.looping
    finally:
        b.close()


# ---------------------------------------------------------------------------------------- refusals, no motion
def test_out_of_limit_trajectory_is_refused_before_sending(sdk):
    sdk.start_controller()
    b = Z1Backend()
    try:
        n = len([r for r in b.arm.records if r.name == "setArmCmd"])
        tr = traj(HOME, READY)
        fast = JointTrajectory(tr.t[: len(tr) // 2 + 1], tr.q[::2], tr.qd[::2] * 2, tr.qdd[::2] * 4, tr.dt)
        rep = b.execute(fast)
        assert not rep.ok and rep.reason.startswith("refused") and "velocity" in rep.reason
        far = b.execute(traj(READY, PICK))
        assert not far.ok and "from the trajectory start" in far.reason
        with pytest.raises(UserError, match="0.002"):
            b.execute(time_parameterize(np.array([HOME, READY]), LIM, 1 / 240))
        after = [r for r in b.arm.records if r.name == "setArmCmd"][n:]  # only the hold is re-sent
        assert all(np.array_equal(c.args[0], HOME) and not np.any(c.args[1]) for c in after)
    finally:
        b.close()


def test_without_sdk_the_message_says_how_to_build_it(monkeypatch):
    monkeypatch.delitem(sys.modules, "unitree_arm_interface", raising=False)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if "doubles" not in p])
    with pytest.raises(UserError, match="z1_sdk") as exc:
        Z1Backend()
    assert "cmake" in str(exc.value) and "PYTHONPATH" in str(exc.value)


def test_dry_run_needs_no_sdk_and_checks_the_whole_stream(monkeypatch):
    monkeypatch.delitem(sys.modules, "unitree_arm_interface", raising=False)
    b = Z1Backend(dry_run=True)
    tr = traj(READY, PICK)
    rep = b.execute(tr)
    assert rep.ok and rep.n_commands == len(tr)
    bad = JointTrajectory(tr.t, tr.q + np.r_[0, 0, 1.2, 0, 0, 0] * np.linspace(0, 1, len(tr))[:, None], tr.qd, tr.qdd, tr.dt)
    rep = Z1Backend(dry_run=True).execute(bad)
    assert not rep.ok and "position" in rep.reason
    g = Z1Backend(dry_run=True).gripper(0.04, 1.0)
    assert g.reason == "dry_run" and g.width == pytest.approx(0.04)
    with pytest.raises(UserError):
        b.gripper(math.nan, 1.0)
