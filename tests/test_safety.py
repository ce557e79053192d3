"""The safety layer: refuses or clamps out-of-limit streams, watchdog, tracking abort, e-stop."""

import threading

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uncle_exec.execution.safety import Mode, SafetyAbort, SafetyConfig, SafetyLayer
from uncle_exec.planning.trajectory import ArrayLimits, time_parameterize, z1_limits

LIM = z1_limits()
DT = 0.002
Q0 = np.array([0.0, 1.5, -1.0, -0.5, 0.0, 0.0])


def layer(**cfg) -> SafetyLayer:
    s = SafetyLayer(LIM, DT, SafetyConfig(**cfg))
    s.reset(Q0, 0.0)
    return s


def run(s: SafetyLayer, qs, qds=None, sent=None):
    """Feed every command, one per cycle, measured = last sent; return the sent commands (also
    appended to ``sent`` as they go, so a caller keeps them when the layer aborts)."""
    sent = [] if sent is None else sent
    for k, q in enumerate(qs):
        t = (k + 1) * DT
        s.submit(q, np.zeros(6) if qds is None else qds[k], t)
        sent.append(s.command(t, sent[-1].q if sent else Q0))
    return sent


def assert_sent_within(s: SafetyLayer, sent):
    q = np.array([Q0] + [c.q for c in sent])
    assert np.all(q >= s.q_lo - 1e-12) and np.all(q <= s.q_hi + 1e-12)
    v = np.diff(q, axis=0) / DT
    assert np.all(np.abs(v) <= s.v_max * (1 + 1e-9) + 1e-9)
    a = np.diff(np.vstack([np.zeros(6), v]), axis=0) / DT
    assert np.all(np.abs(a) <= s.a_max * (1 + 1e-9) + 1e-6)
    assert np.all(np.abs(np.diff(q, axis=0)) <= s.cfg.max_step + 1e-12)
    qd = np.array([c.qd for c in sent]).reshape(-1, 6)
    assert np.all(np.abs(qd) <= s.v_max + 1e-12)


def good_traj():
    s = layer()
    return time_parameterize(np.array([Q0, Q0 + np.r_[0.8, -0.3, 0.4, 0.2, -0.5, 1.0]]), s.trajectory_limits(), DT)


def test_valid_stream_passes_unchanged():
    tr = good_traj()
    s = layer()
    assert s.check_trajectory(tr, q_start=Q0) == []
    sent = run(s, tr.q, tr.qd)
    np.testing.assert_array_equal(np.array([c.q for c in sent]), tr.q)
    assert s.stats.clamped == 0 and s.mode is Mode.RUNNING


def _bad_streams():
    tr = good_traj()
    fast = tr.q[::3]  # three times faster: velocity and acceleration over the limit
    jump = tr.q.copy()
    jump[100:] += np.r_[0.05, 0, 0, 0, 0, 0]  # a 0.05 rad step in one cycle
    wide = ArrayLimits(LIM.lower, LIM.upper + 2.0, LIM.velocity, LIM.acceleration, LIM.jerk)
    beyond = time_parameterize(np.array([Q0, Q0 + np.r_[0, 0, 1.5, 0, 0, 0]]), wide, DT).q  # J3 past its 0 rad limit
    kink = tr.q.copy()
    kink[200:] = kink[200]  # full speed to standstill in one cycle: acceleration
    return {"fast": (fast, "velocity"), "jump": (jump, "step"), "beyond": (beyond, "position"), "kink": (kink, "acceleration")}


@pytest.mark.parametrize("name", ["fast", "jump", "beyond", "kink"])
def test_out_of_limit_streams_are_refused_or_clamped(name):
    qs, kind = _bad_streams()[name]
    from uncle_exec.planning.trajectory import JointTrajectory

    tr = JointTrajectory(np.arange(len(qs)) * DT, qs, np.zeros_like(qs), np.zeros_like(qs), DT)
    kinds = {v.kind for v in layer().check_trajectory(tr, q_start=Q0)}
    assert kind in kinds
    s = layer(on_violation="refuse")
    with pytest.raises(SafetyAbort) as exc:
        run(s, qs)
    assert s.mode is Mode.DAMPED and exc.value.kind in kinds
    s = layer(on_violation="clamp")
    sent = run(s, qs)
    assert s.stats.clamped > 0
    assert_sent_within(s, sent)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["refuse", "clamp"]))
def test_random_streams_never_send_out_of_limit(seed, mode):
    rng = np.random.default_rng(seed)
    steps = rng.normal(0, 0.01, (150, 6)) * rng.choice([0.1, 1, 5], size=(150, 1))
    qs = Q0 + np.cumsum(steps, axis=0)
    s = layer(on_violation=mode)
    sent: list = []
    try:
        run(s, qs, sent=sent)
    except SafetyAbort:
        assert mode == "refuse"  # refused at the first offending command: all sent before were fine
    assert_sent_within(s, sent)


def test_nan_is_refused_even_when_clamping():
    s = layer(on_violation="clamp")
    with pytest.raises(SafetyAbort, match="nan"):
        run(s, [Q0, np.full(6, np.nan)])


def test_watchdog_holds_then_damps():
    tr = good_traj()
    s = layer(hold_s=0.1)
    sent = run(s, tr.q[:300])
    assert s.mode is Mode.RUNNING
    v_before = np.linalg.norm((sent[-1].q - sent[-2].q) / DT)
    assert v_before > 1.0  # moving fast when the commands stop
    t = 300 * DT
    # one late cycle inside the two-period window: no trip, the last command is repeated
    c0 = s.command(t + DT, sent[-1].q)
    assert c0.mode is Mode.RUNNING and not c0.fresh
    modes, qs = [], []
    for k in range(2, 100):
        c = s.command(t + k * DT, qs[-1] if qs else c0.q)
        modes.append(c.mode)
        qs.append(c.q)
    late = c0.q
    assert modes[0] is Mode.RUNNING  # exactly two periods late: still within the window
    assert modes[1] is Mode.HOLD  # no fresh command for more than two periods
    assert "watchdog" in s.reason
    hold = np.array([sent[-1].q, late] + [q for q, m in zip(qs, modes) if m is not Mode.DAMPED])
    v = np.linalg.norm(np.diff(hold, axis=0) / DT, axis=1)
    assert v[0] <= v_before + 1e-9 and np.all(np.diff(v) <= 1e-9)  # braking, never faster
    assert v[-1] < 1e-9  # at rest before the hold time ends
    assert Mode.DAMPED in modes  # after hold_s
    # latched: a fresh command after the trip is not obeyed
    s.submit(tr.q[300], tr.qd[300], t + 0.3)
    c = s.command(t + 0.3, qs[-1])
    assert c.mode is Mode.DAMPED and np.array_equal(c.q, qs[-1]) and not np.any(c.qd)


def test_tracking_error_aborts():
    tr = good_traj()
    s = layer(tracking_limit=0.05)
    run(s, tr.q[:50])
    s.submit(tr.q[50], tr.qd[50], 51 * DT)
    with pytest.raises(SafetyAbort, match="tracking"):
        s.command(51 * DT, tr.q[49] + np.r_[0, 0.06, 0, 0, 0, 0])


def test_workspace_box_with_robot_fk():
    from uncle_exec.robot import RobotModel

    robot = RobotModel.load()
    p = robot.fk(Q0)[:3, 3]
    cfg = SafetyConfig(workspace_lo=tuple(p - 0.05), workspace_hi=tuple(p + 0.05))
    s = SafetyLayer(LIM, DT, cfg, fk=robot.fk)
    s.reset(Q0, 0.0)
    tr = good_traj()
    bad = [v for v in s.check_trajectory(tr) if v.kind == "workspace"]
    assert bad and bad[0].index > 0
    with pytest.raises(SafetyAbort, match="workspace"):
        run(s, tr.q)


def test_estop_from_another_thread():
    tr = good_traj()
    s = layer()
    run(s, tr.q[:10])
    th = threading.Thread(target=s.estop, args=("button",))
    th.start()
    th.join()
    s.submit(tr.q[10], tr.qd[10], 11 * DT)
    c = s.command(11 * DT, tr.q[9])
    assert c.mode is Mode.ESTOP and not np.any(c.qd) and np.array_equal(c.q, tr.q[9])
    s.reset(tr.q[9], 0.0)  # still latched after a reset
    assert s.command(DT).mode is Mode.ESTOP
    s.clear_estop()
    s.reset(tr.q[9], 0.0)
    s.submit(tr.q[10], tr.qd[10], DT)
    assert s.command(DT).mode is Mode.RUNNING
