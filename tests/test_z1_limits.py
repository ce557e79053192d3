"""Z1 limits (URDF ∩ SDK model ∩ controller version), the margin-band start rule, the gripper map."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from uncle_exec.config import validate_mapping
from uncle_exec.errors import ConfigError, UserError
from uncle_exec.execution.safety import SafetyAbort, SafetyConfig, SafetyLayer
from uncle_exec.execution.z1 import Z1Backend
from uncle_exec.execution.z1_config import CONTROLLER_LIMITS_DEG, Z1Config, intersect_limits
from uncle_exec.execution.z1_gripper import GripperMap, StallDetector, calibrate_on_arm, close_target
from uncle_exec.planning.trajectory import time_parameterize, z1_limits


DOUBLES = str(Path(__file__).parent / "doubles")
HOME = np.zeros(6)
READY = np.array([0.0, 1.5, -1.0, -0.5, 0.0, 0.0])
D = math.pi / 180


def test_the_intersection_takes_the_narrowest_bound_per_joint():
    urdf = z1_limits()
    sdk_min = list(np.r_[-150, 0, -165.33, -87, -77, -160] * D)
    sdk_max = list(np.r_[150, 165, 0, 87, 77, 160] * D)
    v36 = intersect_limits(urdf, sdk_min, sdk_max, "V3.6")
    assert v36.upper[1] == pytest.approx(165 * D)  # the SDK model's 165° beats the URDF's and V3.6's 170°
    assert v36.lower[2] == pytest.approx(-150.35 * D)  # V3.6's −150.35° beats −165° and −165.33°
    np.testing.assert_array_equal(np.delete(v36.lower, 2), np.delete(urdf.lower, 2))
    sdk = intersect_limits(urdf, None, None, "sdk-model")
    assert sdk.lower[2] == pytest.approx(-165 * D) and sdk.upper[1] == pytest.approx(165 * D)
    assert set(CONTROLLER_LIMITS_DEG) >= {"V3.6", "sdk-model"}
    with pytest.raises(ConfigError, match="unknown arm version"):
        validate_mapping({"arm_version": "V9"}, Z1Config, "z1.yaml")


def test_a_trajectory_past_the_controller_clamp_is_refused_for_its_version():
    # joint 3 to −155°: inside the URDF (−165°) but past V3.6's clamp (−150.35°)
    target = READY.copy()
    target[2] = -155 * D
    tr = time_parameterize(np.array([READY, target]), z1_limits(), 0.002)
    rep = Z1Backend(dry_run=True).execute(tr)
    assert not rep.ok and "joint 3" in rep.reason
    assert Z1Backend(dry_run=True, config=Z1Config(arm_version="sdk-model")).execute(tr).ok


def layer() -> SafetyLayer:
    return SafetyLayer(z1_limits(), 0.002, SafetyConfig())


def test_a_start_on_the_limit_that_leaves_inward_is_accepted():
    s = layer()
    tr = time_parameterize(np.array([HOME, READY]), z1_limits(), 0.002)
    assert s.check_trajectory(tr, q_start=HOME) == []
    s.reset(HOME, 0.0)
    for k in range(len(tr)):
        s.submit(tr.q[k], tr.qd[k], k * 0.002)
        c = s.command(k * 0.002, tr.q[max(k - 1, 0)])
        np.testing.assert_array_equal(c.q, tr.q[k])


def test_moving_deeper_into_the_margin_band_is_refused():
    s = layer()
    q = READY.copy()
    q[1] = 0.004  # inside the 0.005 rad band of joint 2's lower limit
    out = q.copy()
    out[1] = 0.002  # toward the limit
    tr = time_parameterize(np.array([q, out]), z1_limits(), 0.002)
    v = s.check_trajectory(tr, q_start=q)
    assert v and v[0].kind == "position" and v[0].joint == 1
    s.reset(q, 0.0)
    s.submit(q + np.r_[0, -1e-4, 0, 0, 0, 0], np.zeros(6), 0.002)
    with pytest.raises(SafetyAbort, match="joint 2"):
        s.command(0.002, q)
    # holding still in the band is fine, and so is leaving it
    s.reset(q, 0.0)
    s.submit(q, np.zeros(6), 0.002)
    assert s.command(0.002, q).q[1] == pytest.approx(0.004)
    # the old rule is kept away from the band: a trajectory that ends in it is refused
    v = s.check_trajectory(time_parameterize(np.array([READY, q]), z1_limits(), 0.002), q_start=READY)
    assert v and v[-1].kind == "position"


def test_the_gripper_map_and_the_squeeze_rule():
    lin = GripperMap.build(None, 0.08)
    assert lin.width(-math.pi / 4) == pytest.approx(0.04) and lin.angle(0.04) == pytest.approx(-math.pi / 4)
    assert close_target(0.0, -1.0, 0.05) == pytest.approx(-0.95)  # closing: lead by the squeeze only
    assert close_target(-1.2, -0.3, 0.05) == -1.2  # opening: straight to the target
    st = StallDetector(0.002, 0.02, 0.1, 0.01)
    seq = [st.update(-0.5 + 0.01 * min(k, 20), 0.0) for k in range(80)]
    assert not any(seq[:70]) and seq[-1]  # stalled for 0.1 s short of 0: contact
    reached = StallDetector(0.002, 0.02, 0.1, 0.01)
    assert not any(reached.update(0.0, 0.0) for _ in range(100))  # at the target: no contact
    with pytest.raises(UserError):
        GripperMap.build(Z1Config(gripper={"angles": [-1.0, -0.5], "widths": [0.02, 0.05]}).gripper, 0.08)


@pytest.fixture
def sdk():
    sys.path.insert(0, DOUBLES)
    for m in ("unitree_arm_interface", "z1_controller_double"):
        sys.modules.pop(m, None)
    import unitree_arm_interface as mod

    yield mod
    mod.shutdown()
    for m in ("unitree_arm_interface", "z1_controller_double"):
        sys.modules.pop(m, None)
    sys.path.remove(DOUBLES)


@pytest.mark.realtime  # streams to the controller double in real time: run alone (Makefile)
def test_gripper_calibration_recovers_a_nonlinear_jaw(sdk):
    ctrl = sdk.start_controller(gripper_q=-1.5)
    b = Z1Backend()
    gauges = iter([0.02, 0.045, 0.07])

    def operator(prompt):  # puts the next gauge between the opened jaws
        ctrl.object_width = next(gauges)

    try:
        cal = calibrate_on_arm(b, [0.02, 0.045, 0.07], ask=operator)
    finally:
        b.close()
    m = GripperMap.build(cal, 0.08)
    lin = GripperMap.build(None, 0.08)
    probe = [sdk.ctl.angle_for_width(w) for w in (0.03, 0.06)]
    err = max(abs(m.width(a) - sdk.ctl.true_width(a)) for a in probe)
    err_lin = max(abs(lin.width(a) - sdk.ctl.true_width(a)) for a in probe)
    assert err < 0.002 < err_lin  # the calibrated map is within 2 mm where the linear guess is not


@pytest.mark.realtime  # streams to the controller double in real time: run alone (Makefile)
def test_the_controller_double_clamps_to_its_version_and_times_out_sticky(sdk):
    ctl = sdk.ctl
    c = ctl.Controller(READY, ctl.LOWCMD, "V3.6")
    try:
        q = READY.copy()
        q[2] = -155 * D
        pkt = ctl.Packet(ctl.LOWCMD, np.r_[q, 0.0], np.zeros(7), np.r_[c.g(q), 0.0], np.r_[[30.0] * 6, 20.0],
                         np.full(7, 2000.0))
        for _ in range(150):
            c.receive(pkt)
            time.sleep(0.004)
        assert c.clamped > 0 and c.q[2] > -150.4 * D  # stops at the clamp, silently
        c.alive = False  # stop its thread, then run its cycles by hand
        c._thread.join()
        c.alive = True
        # 2 s of controller cycles without a packet: PASSIVE, and a later LOWCMD request is ignored
        for _ in range(int(ctl.TIMEOUT_S / ctl.DT) + 2):
            c.tick(time.monotonic())
        assert c.state == ctl.PASSIVE and c.latched
        c.receive(pkt)
        c.tick(time.monotonic() + 1.0)
        assert c.state == ctl.PASSIVE
        assert c.log[-1].state_after == ctl.PASSIVE and not c.log[-1].applied
    finally:
        c.kill()
