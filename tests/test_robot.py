"""The composed Z1 harvester: PyBullet vs pinocchio, limits from the URDF, gripper geometry, ready pose."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pybullet as p
import pytest
from scipy.spatial.transform import Rotation

from uncle_exec.geometry import make_pose, transform_points
from uncle_exec.robot import ARM_JOINTS, FINGER_JOINTS, stock_z1_urdf


def _rot_err(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.linalg.norm(Rotation.from_matrix(Ra.T @ Rb).as_rotvec()))


def test_composed_urdf_is_self_contained(robot):
    text = robot.urdf_path.read_text()
    assert "package://" not in text
    root = ET.fromstring(text)
    links = {lk.get("name") for lk in root.iter("link")}
    joints = {j.get("name"): j for j in root.findall("joint")}
    assert "gripperStator" not in links and "gripperMover" not in links
    assert {"gripper_palm", "finger_left", "finger_right", "tcp"} <= links
    assert joints["gripper_mount"].find("parent").get("link") == "link06"
    for mesh in root.iter("mesh"):
        assert mesh.get("filename").startswith("/")


def test_pybullet_and_pinocchio_agree_on_tcp(robot, client):
    rng = np.random.default_rng(7)
    T_world_base = make_pose((0.3, -0.2, 0.75), Rotation.from_euler("z", 0.4).as_quat())
    arm = robot.load_pybullet(client, T_world_base, visual=False)
    worst_p, worst_r = 0.0, 0.0
    for _ in range(120):
        q = rng.uniform(robot.limits.lower, robot.limits.upper)
        arm.set_q(q)
        assert np.allclose(arm.get_q(), q)
        T_pb = arm.tcp_pose_world()
        T_pin = T_world_base @ robot.fk(q)
        worst_p = max(worst_p, float(np.linalg.norm(T_pb[:3, 3] - T_pin[:3, 3])))
        worst_r = max(worst_r, _rot_err(T_pb[:3, :3], T_pin[:3, :3]))
    assert worst_p < 1e-6
    assert worst_r < 1e-6


def test_limits_come_from_the_stock_urdf(robot):
    root = ET.parse(stock_z1_urdf()).getroot()
    joints = {j.get("name"): j for j in root.findall("joint")}
    for i, name in enumerate(ARM_JOINTS):
        lim = joints[name].find("limit")
        assert robot.limits.lower[i] == pytest.approx(float(lim.get("lower")))
        assert robot.limits.upper[i] == pytest.approx(float(lim.get("upper")))
        assert robot.limits.velocity[i] == pytest.approx(float(lim.get("velocity")))
    assert np.all(robot.limits.velocity <= 3.1415 + 1e-12)
    assert np.all(robot.limits.acceleration > 0) and np.all(robot.limits.jerk > robot.limits.acceleration)


def test_jacobian_matches_finite_differences(robot):
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(robot.limits.lower * 0.8, robot.limits.upper * 0.8)
        J = robot.jacobian(q)
        T0 = robot.fk(q)
        h = 1e-6
        for k in range(6):
            dq = np.zeros(6)
            dq[k] = h
            T1 = robot.fk(q + dq)
            v = (T1[:3, 3] - T0[:3, 3]) / h
            w = Rotation.from_matrix(T1[:3, :3] @ T0[:3, :3].T).as_rotvec() / h
            assert np.allclose(J[:3, k], v, atol=1e-5)
            assert np.allclose(J[3:, k], w, atol=1e-5)


def test_gripper_stroke_and_force_limit(robot, client):
    arm = robot.load_pybullet(client, np.eye(4), visual=False)
    assert robot.gripper_max_width >= 0.060
    assert robot.finger_length >= 0.060
    for j in arm.finger_joints:
        info = p.getJointInfo(arm.body_id, int(j), physicsClientId=client)
        assert info[2] == p.JOINT_PRISMATIC
        assert info[9] - info[8] >= 0.030  # each finger's travel
        assert info[10] == pytest.approx(robot.gripper_max_force)  # effort limit = closing force
        assert info[10] > 0
    arm.set_q(robot.q_ready)
    T_tcp = arm.tcp_pose_world()
    for width in (0.0, 0.03, robot.gripper_max_width):
        arm.set_finger_width(width)
        assert arm.finger_width() == pytest.approx(width)
        # inner faces of the finger boxes, measured with PyBullet closest points against a thin probe
        gaps = []
        for side, link in (("left", "finger_left"), ("right", "finger_right")):
            aabb_lo, aabb_hi = p.getAABB(arm.body_id, arm.link_index[link], physicsClientId=client)
            corners = np.array(np.meshgrid(*zip(aabb_lo, aabb_hi))).T.reshape(-1, 3)
            local = transform_points(np.linalg.inv(T_tcp), corners)
            gaps.append(-local[:, 0].max() if side == "left" else local[:, 0].min())
        # TCP x = closing axis, origin at the jaw centre: each inner face at width/2 (AABB margin ~1 mm)
        assert gaps[0] == pytest.approx(width / 2, abs=2e-3)
        assert gaps[1] == pytest.approx(width / 2, abs=2e-3)


def test_a_5cm_fruit_fits_between_open_fingers(robot, client):
    arm = robot.load_pybullet(client, np.eye(4), visual=False)
    arm.set_q(robot.q_ready)
    centre = arm.tcp_pose_world()[:3, 3]
    sph = p.createCollisionShape(p.GEOM_SPHERE, radius=0.025, physicsClientId=client)
    fruit = p.createMultiBody(0, sph, basePosition=centre.tolist(), physicsClientId=client)
    arm.set_finger_width(robot.gripper_max_width)
    d_open = min(
        c[8] for c in p.getClosestPoints(arm.body_id, fruit, 0.05, physicsClientId=client)
    )
    assert d_open > 0.0
    arm.set_finger_width(0.03)
    closest = p.getClosestPoints(arm.body_id, fruit, 0.05, physicsClientId=client)
    hit_links = {c[3] for c in closest if c[8] < 0}
    assert hit_links == {arm.link_index["finger_left"], arm.link_index["finger_right"]}


def test_q_ready_is_collision_free_and_looks_forward(robot, client):
    assert robot.limits.contains(robot.q_ready)
    assert not robot.self_collision(robot.q_ready)
    T = robot.fk(robot.q_ready)
    assert T[0, 3] > 0.3 and T[2, 3] > 0.2
    assert T[:3, 2] @ np.array([1.0, 0, 0]) > 0.99  # approach axis along +x of the base
    # independent check: PyBullet self-distances between non-adjacent links
    arm = robot.load_pybullet(client, np.eye(4), visual=False)
    arm.set_q(robot.q_ready)
    pairs = [("link00", "link03"), ("link00", "gripper_palm"), ("link02", "link04"), ("link02", "finger_left"),
             ("link03", "gripper_palm"), ("link04", "finger_right")]
    for a, b in pairs:
        pts = p.getClosestPoints(arm.body_id, arm.body_id, 0.1, arm.link_index[a], arm.link_index[b],
                                 physicsClientId=client)
        assert all(c[8] > 0 for c in pts)


def test_folded_zero_pose_self_collides(robot):
    # the stock folded pose q = 0 puts link06 against link02: the checker must see it
    assert robot.self_collision(np.zeros(6))


def test_finger_joint_names_and_order(robot, client):
    arm = robot.load_pybullet(client, np.eye(4), visual=False)
    names = [p.getJointInfo(arm.body_id, int(j), physicsClientId=client)[1].decode() for j in arm.arm_joints]
    assert tuple(names) == ARM_JOINTS
    fnames = [p.getJointInfo(arm.body_id, int(j), physicsClientId=client)[1].decode() for j in arm.finger_joints]
    assert tuple(fnames) == FINGER_JOINTS
