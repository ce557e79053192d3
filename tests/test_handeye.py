"""Hand–eye calibration: exact algebra of every solver, synthetic PyBullet views with known truth, YAML, CLI."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from uncle_exec.errors import ConfigError, UserError
from uncle_exec.geometry import invert_pose, make_pose
from uncle_exec.perception.board import BoardSpec, BoardView, detect_board, project
from uncle_exec.perception.capture_cli import register
from uncle_exec.perception.handeye import (
    METHODS,
    CalibrationView,
    calibrate_recording,
    calibrate_views,
    load_handeye,
    pose_error,
    save_handeye,
)
from uncle_exec.perception.handeye_sim import render_handeye_views
from uncle_exec.perception.sources import FrameRecorder
from uncle_exec.robot import RobotModel

K = np.array([[615.0, 0, 320], [0, 615.0, 240], [0, 0, 1]])
MM, DEG = 2e-3, 0.5  # the required accuracy


def _random_pose(rng, t_scale=0.3):
    return make_pose(rng.uniform(-t_scale, t_scale, 3), Rotation.random(random_state=rng.integers(1 << 31)).as_quat())


def _exact_views(mode, X, C, rng, n=8):
    """Views whose board poses follow the chain exactly (no image)."""
    obj = BoardSpec().cv()[0].getChessboardCorners().astype(float)
    views = []
    for _ in range(n):
        A = _random_pose(rng, 0.4)
        B = invert_pose(X) @ (invert_pose(A) if mode == "eye-in-hand" else A) @ C
        views.append(CalibrationView(A, BoardView(B, obj, project(obj, B, K), 0.0), K, np.zeros(5)))
    return views


@pytest.mark.parametrize("mode", ["eye-in-hand", "eye-to-hand"])
def test_every_solver_recovers_an_exact_transform(mode):
    rng = np.random.default_rng(5)
    X, C = _random_pose(rng, 0.1), _random_pose(rng, 0.5)
    views = _exact_views(mode, X, C, rng)
    for method in METHODS:
        res = calibrate_views(views, mode, method, refine_result=False)
        dt, dr = pose_error(res.transform(), X)
        assert dt < 1e-5 and dr < 1e-4, (method, dt, dr)
        assert res.residuals.translation_rms_mm < 1e-2 and res.residuals.reprojection_rms_px < 1e-2


def test_bad_inputs_are_clear_errors():
    rng = np.random.default_rng(1)
    X, C = _random_pose(rng, 0.1), _random_pose(rng, 0.5)
    views = _exact_views("eye-in-hand", X, C, rng, n=4)
    with pytest.raises(UserError, match="at least 3 views"):
        calibrate_views(views[:2])
    same = [CalibrationView(views[0].T_base_flange, v.detection, K, np.zeros(5)) for v in views]
    with pytest.raises(UserError, match="too alike"):
        calibrate_views(same)
    with pytest.raises(UserError, match="unknown hand-eye method"):
        calibrate_views(views, method="magic")
    with pytest.raises(UserError, match="unknown hand-eye mode"):
        calibrate_views(views, mode="eye-on-head")  # type: ignore[arg-type]
    assert "board not found" in detect_board(np.full((480, 640, 3), 255, np.uint8), K, BoardSpec())
    with pytest.raises(ValueError, match="marker_length"):
        BoardSpec(marker_length=0.05)


@pytest.fixture(scope="module")
def eye_in_hand_recording(tmp_path_factory):
    """12 synthetic eye-in-hand views recorded through the capture command."""
    out = tmp_path_factory.mktemp("he") / "rec"
    _cli(["capture", "--source", "sim:greenhouse", "--board", "eye-in-hand", "--frames", "12", "--out", str(out), "--seed", "3"])
    return out


def _cli(argv):
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(argv)
    return args.func(args)


def test_eye_in_hand_recovers_the_wrist_camera(eye_in_hand_recording, tmp_path, capsys):
    rec = eye_in_hand_recording
    capsys.readouterr()
    assert _cli(["calibrate", "hand-eye", str(rec), "--out", str(tmp_path / "he.yaml"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["n_used"] == 12 and summary["mode"] == "eye-in-hand"
    assert summary["truth_error"]["translation_mm"] < MM * 1000 and summary["truth_error"]["rotation_deg"] < DEG

    truth = json.loads((rec / "index.json").read_text())["metadata"]["truth"]["T_flange_cam"]
    res = load_handeye(tmp_path / "he.yaml")
    dt, dr = pose_error(res.transform(), np.array(truth))
    assert dt < MM and dr < DEG
    assert res.residuals.reprojection_rms_px < 1.0
    # T_tcp_cam is the same camera expressed from the TCP
    robot = RobotModel.load()
    q = robot.q_ready
    T_flange_tcp = invert_pose(robot.fk_frames(q)["link06"]) @ robot.fk(q)
    np.testing.assert_allclose(T_flange_tcp @ np.array(res.T_tcp_cam), res.transform(), atol=1e-9)
    # the camera's world pose at some q follows the chain through the model's FK
    T_wb = make_pose([0.0, 0.0, 0.75])
    q2 = q + 0.1
    T_wc = res.camera_pose_world(q2, robot, T_wb)
    expected = T_wb @ robot.fk_frames(q2)["link06"] @ np.array(truth)
    assert pose_error(T_wc, expected)[0] < MM
    # the closed form alone (no refinement) is kept when asked for, and lands close
    plain = calibrate_recording(rec, "eye-in-hand", "tsai", refine_result=False)
    assert plain.method == "tsai" and pose_error(plain.transform(), np.array(truth))[0] < 0.02


def test_eye_to_hand_recovers_the_fixed_camera(tmp_path):
    synth = render_handeye_views(12, "eye-to-hand", seed=1)
    assert len(synth.views) == 12
    with FrameRecorder(tmp_path / "e2h", metadata={"board": BoardSpec().model_dump()}) as rec:
        for v in synth.views:
            rec.write(v.frame, q=v.q)  # only joints: the flange pose comes from the model's FK
    res = calibrate_recording(tmp_path / "e2h", "eye-to-hand")
    dt, dr = pose_error(res.transform(), synth.T_true)
    assert dt < MM and dr < DEG
    assert res.T_flange_cam is None and res.T_base_cam is not None
    np.testing.assert_allclose(res.camera_pose_world(np.zeros(6), None, np.eye(4)), res.transform())
    # the board scatter around its consensus is small and the saved YAML reads back identically
    assert res.residuals.translation_rms_mm < 2.0 and res.residuals.rotation_rms_deg < 0.5
    back = load_handeye(save_handeye(res, tmp_path / "e2h.yaml"))
    assert back == res


def test_recording_without_arm_poses_and_broken_yaml(tmp_path):
    synth = render_handeye_views(3, "eye-in-hand", seed=0)
    with FrameRecorder(tmp_path / "noarm") as rec:
        rec.write(synth.views[0].frame)
    with pytest.raises(UserError, match="no arm pose"):
        calibrate_recording(tmp_path / "noarm")
    bad = tmp_path / "bad.yaml"
    bad.write_text("mode: eye-in-hand\nmethod: tsai\nT_flange_cam: [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\n"
                   "n_views: 3\nn_used: 3\nresiduals: {translation_rms_mm: 0, translation_max_mm: 0, rotation_rms_deg: 0,"
                   " rotation_max_deg: 0, reprojection_rms_px: 0}\n")
    with pytest.raises(ConfigError, match="rigid"):
        load_handeye(bad)
    bad.write_text("mode: eye-in-hand\nmethod: tsai\nn_views: 3\nn_used: 3\nresidual: {}\n")
    with pytest.raises(ConfigError, match="unknown key 'residual'"):
        load_handeye(bad)
