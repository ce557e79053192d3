"""Planning building blocks: profiles, obstacle fitting, distance bounds, kinematics, collision world, IK."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pybullet as p
import pytest
from scipy.spatial.transform import Rotation

from uncle_exec.errors import ConfigError
from uncle_exec.geometry import ObstacleSpec, make_pose
from uncle_exec.planning import CheckContext, CollisionWorld, ObstacleError, fruit_obstacles_from_cloud, load_profile
from uncle_exec.planning.ik import solve_ik
from uncle_exec.planning.kinematics import BatchKinematics, SphereModel, displacement_weights
from uncle_exec.planning.obstacles import DistanceBound, ObstacleSet, coal_shape


# ---------------------------------------------------------------- profiles
def test_shipped_profiles_validate_and_differ_only_in_fruit():
    fa, st, nv = load_profile("fruit_aware"), load_profile("fruit_aware_strict"), load_profile("naive")
    assert fa.models_kind("fruit") and st.models_kind("fruit") and not nv.models_kind("fruit")
    assert fa.models_kind("static") and nv.models_kind("stem")
    assert not fa.models_kind("leaf")
    a, b = st.model_dump(), nv.model_dump()
    assert {k for k in a if a[k] != b[k]} == {"name", "obstacles"}
    # fruit_aware = the strict profile + the approach search + compliant neighbours + the separation move + the
    # detach pull towards the open side of the cluster
    c = fa.model_dump()
    assert {k for k in a if a[k] != c[k]} == {"name", "approach_search", "compliant", "separation", "lift_side"}
    assert st.lift_side == nv.lift_side == 0.0 < fa.lift_side
    assert st.approach_search is None and st.compliant is None and nv.compliant is None
    assert st.separation is None and nv.separation is None and fa.separation is not None
    assert fa.compliant.max_displacement <= 0.010 and fa.compliant.plan_depth <= fa.compliant.max_displacement


@pytest.mark.parametrize(
    "text, needle",
    [("bogus_key: 1\n", "bogus_key"), ("time_budget: -1\n", "time_budget"), ("planner: Dijkstra\n", "planner"),
     ("obstacles: [static, rocks]\n", "obstacles"), ("ik: {restarts: 0}\n", "ik.restarts"),
     ("approach_tilts: [0.3, 2.0]\n", "approach_tilts")],
)
def test_bad_profile_is_rejected_with_its_key(tmp_path, text, needle):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load_profile(f)
    assert needle in str(exc.value) and str(f) in str(exc.value)


def test_missing_profile_file():
    with pytest.raises(ConfigError, match="not found"):
        load_profile("no_such_profile")


# ---------------------------------------------------------------- obstacles
def _blob(rng, n=300, centre=(0.4, 0.1, 0.9), semi=(0.018, 0.02, 0.025)):
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    R = Rotation.from_euler("xyz", rng.uniform(-1, 1, 3)).as_matrix()
    return (d * semi) @ R.T + centre


@pytest.mark.parametrize("rep", ["sphere", "ellipsoid", "hull"])
def test_fruit_obstacle_contains_its_cloud_with_clearance(rep):
    rng = np.random.default_rng(0)
    pts = _blob(rng)
    spec = fruit_obstacles_from_cloud(pts, 3, rep, clearance=0.004)
    assert spec.kind == "fruit" and spec.fruit_id == 3 and spec.name == "fruit_3"
    # exact signed distance from coal: every point is inside the obstacle
    shape = coal_shape(spec)
    T = coal.Transform3s(spec.pose[:3, :3], spec.pose[:3, 3])
    probe = coal.Sphere(1e-6)
    inside = 0
    for q in pts[::10]:
        d = coal.distance(probe, coal.Transform3s(np.eye(3), q), shape, T, coal.DistanceRequest(), coal.DistanceResult())
        inside += d <= 0.0
    assert inside == len(pts[::10])
    if rep == "sphere":  # radius = farthest point + clearance
        c = pts.mean(axis=0)
        assert spec.size[0] == pytest.approx(np.linalg.norm(pts - c, axis=1).max() + 0.004)


@pytest.mark.parametrize("points", [np.zeros((3, 3)), np.full((10, 3), np.nan), np.zeros((10, 2))])
def test_fruit_obstacle_rejects_bad_clouds(points):
    with pytest.raises(ObstacleError):
        fruit_obstacles_from_cloud(points, 0)


def test_fruit_obstacle_rejects_unknown_representation():
    with pytest.raises(ObstacleError, match="representation"):
        fruit_obstacles_from_cloud(np.random.default_rng(0).normal(size=(20, 3)), 0, "blob")


def _specs(rng):
    R = make_pose((0.1, -0.2, 0.3), Rotation.from_euler("xyz", [0.3, -0.5, 1.1]).as_quat())
    hull = fruit_obstacles_from_cloud(_blob(rng), 9, "hull", 0.0)
    hull.pose = R @ hull.pose
    return [
        ObstacleSpec("s", "static", "sphere", np.array([0.05]), R),
        ObstacleSpec("b", "static", "box", np.array([0.05, 0.1, 0.02]), R),
        ObstacleSpec("c", "stem", "cylinder", np.array([0.01, 0.2]), R),
        ObstacleSpec("k", "stem", "capsule", np.array([0.02, 0.1]), R),
        ObstacleSpec("e", "fruit", "ellipsoid", np.array([0.02, 0.03, 0.05]), R),
        hull,
    ]


def test_distance_bounds_are_lower_bounds_of_coal_distance():
    rng = np.random.default_rng(1)
    specs = _specs(rng)
    oset = ObstacleSet(specs, np.array([s.pose for s in specs]))
    pts = rng.uniform(-0.3, 0.4, size=(300, 3)) + np.array([0.1, -0.2, 0.3])
    probe = coal.Sphere(1e-9)
    for m, spec in enumerate(specs):
        bound = DistanceBound(spec, spec.pose)(pts)
        grouped = oset.pair_bounds(pts, np.full(len(pts), m))
        assert np.allclose(bound, grouped)
        shape = coal_shape(spec)
        T = coal.Transform3s(spec.pose[:3, :3], spec.pose[:3, 3])
        true = np.array([coal.distance(probe, coal.Transform3s(np.eye(3), q), shape, T, coal.DistanceRequest(),
                                       coal.DistanceResult()) for q in pts])
        outside = true > 1e-4
        assert np.all(bound[outside] <= true[outside] + 1e-6), spec.shape
        assert np.all(bound[~outside] <= 1e-4), spec.shape  # inside / touching is never reported as free
        if spec.shape in ("sphere", "box", "cylinder", "capsule"):  # exact outside
            assert np.allclose(bound[outside], true[outside], atol=1e-6), spec.shape


# ---------------------------------------------------------------- kinematics and spheres
def test_batch_kinematics_matches_pinocchio(robot):
    rng = np.random.default_rng(2)
    Q = rng.uniform(robot.limits.lower, robot.limits.upper, size=(40, 6))
    F = BatchKinematics(robot).joint_frames(Q)
    for k, q in enumerate(Q):
        pin.forwardKinematics(robot.pin_model, robot.pin_data, q)
        for j in range(1, 7):
            assert np.allclose(F[k, j], robot.pin_data.oMi[j].homogeneous, atol=1e-12)


def test_spheres_cover_every_collision_primitive(robot):
    rng = np.random.default_rng(3)
    sm = SphereModel.from_robot(robot)
    for gi, go in enumerate(robot.geom_model.geometryObjects):
        g = go.geometry
        if isinstance(g, coal.Cylinder):
            r, h = g.radius, g.halfLength
            u = rng.uniform(-1, 1, size=(2000, 3))
            u = u[np.hypot(u[:, 0], u[:, 1]) <= 1]
            local = np.column_stack([u[:, 0] * r, u[:, 1] * r, u[:, 2] * h])
        else:
            local = rng.uniform(-1, 1, size=(2000, 3)) * np.array(g.halfSide)
        P = np.array(go.placement.homogeneous)
        pts = local @ P[:3, :3].T + P[:3, 3]  # in the joint frame
        sel = sm.geom == gi
        d = np.linalg.norm(pts[:, None] - sm.centre[sel][None], axis=-1) - sm.radius[sel][None]
        assert np.all(d.min(axis=1) <= 1e-12), go.name


def test_displacement_bound_holds_for_every_sphere_centre(robot):
    rng = np.random.default_rng(4)
    sm = SphereModel.from_robot(robot)
    w = displacement_weights(robot, sm)
    kin = BatchKinematics(robot)
    for _ in range(30):
        qa = rng.uniform(robot.limits.lower, robot.limits.upper)
        qb = np.clip(qa + rng.normal(0, 0.02, 6), robot.limits.lower, robot.limits.upper)
        ts = np.linspace(0, 1, 51)[:, None]
        C = sm.world_centres(kin.joint_frames(qa + (qb - qa) * ts))
        path_len = np.linalg.norm(np.diff(C, axis=0), axis=-1).sum(axis=0)  # (S,)
        assert np.all(path_len <= w @ np.abs(qb - qa) + 1e-12)


# ---------------------------------------------------------------- collision world vs PyBullet
def test_collision_world_agrees_with_pybullet_closest_points(robot):
    rng = np.random.default_rng(5)
    T_wb = make_pose((0.1, 0.0, 0.7))
    specs = [
        ObstacleSpec("box", "static", "box", np.array([0.05, 0.2, 0.05]), make_pose((0.55, 0.0, 1.05))),
        ObstacleSpec("ball", "fruit", "sphere", np.array([0.025]), make_pose((0.5, 0.15, 0.95)), fruit_id=1),
        ObstacleSpec("stem", "stem", "cylinder", np.array([0.004, 0.2]), make_pose((0.45, -0.15, 1.0))),
    ]
    world = CollisionWorld(robot, specs, T_wb, margin=0.0, resolution=0.0)
    cid = p.connect(p.DIRECT)
    try:
        arm = robot.load_pybullet(cid, T_wb, visual=False)
        bodies = []
        for s in specs:
            if s.shape == "box":
                cs = p.createCollisionShape(p.GEOM_BOX, halfExtents=s.size.tolist(), physicsClientId=cid)
            elif s.shape == "sphere":
                cs = p.createCollisionShape(p.GEOM_SPHERE, radius=float(s.size[0]), physicsClientId=cid)
            else:
                cs = p.createCollisionShape(p.GEOM_CYLINDER, radius=float(s.size[0]), height=float(s.size[1]),
                                            physicsClientId=cid)
            bodies.append(p.createMultiBody(0, cs, basePosition=s.pose[:3, 3].tolist(), physicsClientId=cid))
        agree = checked = 0
        hits = 0
        for _ in range(300):
            q = np.clip(robot.q_ready + rng.normal(0, 0.35, 6), robot.limits.lower, robot.limits.upper)
            if robot.self_collision(q):
                continue
            arm.set_q(q)
            d = min([c[8] for b in bodies for c in p.getClosestPoints(arm.body_id, b, 0.05, physicsClientId=cid)
                     if c[3] > 0] + [0.05])  # moving links only
            if abs(d) < 1e-3:
                continue  # grazing: the two engines' tolerances differ
            checked += 1
            ours = not world.is_free(q)
            hits += ours
            agree += ours == (d < 0)
        assert checked > 200 and hits > 10
        assert agree == checked
    finally:
        p.disconnect(cid)


def test_check_context_lets_only_the_fingers_touch_the_target(robot):
    T = robot.fk(robot.q_ready)
    ball = ObstacleSpec("fruit_0", "fruit", "sphere", np.array([0.02]), make_pose(T[:3, 3]), fruit_id=0)
    world = CollisionWorld(robot, [ball], np.eye(4), finger_width=0.03)  # fingers close on a 4 cm ball
    assert not world.is_free(robot.q_ready)
    assert world.is_free(robot.q_ready, CheckContext(ignore=("fruit_0",)))
    assert world.is_free(robot.q_ready, CheckContext(ignore_all_links=("fruit_0",)))
    # a ball reaching the palm is not excused by the finger allowance
    palm = robot.fk_frames(robot.q_ready)["gripper_palm"]
    big = ObstacleSpec("fruit_0", "fruit", "sphere", np.array([0.02]), make_pose(palm[:3, 3] + 0.03 * palm[:3, 2]),
                       fruit_id=0)
    world2 = CollisionWorld(robot, [big], np.eye(4), finger_width=0.03)
    assert not world2.is_free(robot.q_ready, CheckContext(ignore=("fruit_0",)))


def test_edge_check_catches_a_small_obstacle_between_distant_states(robot):
    # a 3 cm fruit on the TCP's path halfway along a long joint-1 swing
    qa, qb = robot.q_ready.copy(), robot.q_ready.copy()
    qa[0], qb[0] = -0.8, 0.8
    mid = robot.fk(robot.q_ready)[:3, 3]
    ball = ObstacleSpec("fruit_5", "fruit", "sphere", np.array([0.015]), make_pose(mid), fruit_id=5)
    world = CollisionWorld(robot, [ball], np.eye(4))
    assert world.is_free(qa) and world.is_free(qb)
    assert not world.check_edge(qa, qb)
    assert world.edge_steps(qa, qb) >= 1.6 * world.weights[0] / world.resolution - 1


# ---------------------------------------------------------------- IK
def test_ik_reaches_random_poses_and_prefers_the_nearest_solution(robot):
    rng = np.random.default_rng(6)
    for _ in range(15):
        q_true = rng.uniform(robot.limits.lower * 0.9, robot.limits.upper * 0.9)
        T = robot.fk(q_true)
        seed = np.clip(q_true + rng.normal(0, 0.05, 6), robot.limits.lower, robot.limits.upper)
        res = solve_ik(robot, T, seed, rng)
        assert res.ok, res.detail
        assert robot.limits.contains(res.q)
        Tq = robot.fk(res.q)
        assert np.linalg.norm(Tq[:3, 3] - T[:3, 3]) < 1e-4
        assert np.linalg.norm(Rotation.from_matrix(Tq[:3, :3].T @ T[:3, :3]).as_rotvec()) < 1e-3
        assert np.linalg.norm(res.q - q_true) < 0.05  # the branch of the seed, not another one


def test_ik_failure_reasons(robot):
    rng = np.random.default_rng(7)
    far = make_pose((2.0, 0.0, 0.3))
    res = solve_ik(robot, far, robot.q_ready, rng, restarts=3)
    assert not res.ok and res.reason == "unreachable"
    # horizontal approach 0.18 m above the base, 0.4 m in front: only beyond joint 4's limit
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[0, 1, 0], [0, 0, 1], [1, 0, 0]]).astype(float)
    T[:3, 3] = (0.40, 0.05, 0.18)
    res = solve_ik(robot, T, robot.q_ready, rng, restarts=6)
    assert not res.ok and res.reason == "joint_limits"
    # reachable, but every solution collides with a wall put around the target
    wall = ObstacleSpec("wall", "static", "box", np.array([0.02, 0.3, 0.3]), make_pose((0.46, 0, 0.4)))
    world = CollisionWorld(robot, [wall], np.eye(4))
    T_ok = robot.fk(robot.q_ready)
    res = solve_ik(robot, T_ok, robot.q_ready, rng, restarts=4, is_free=world.is_free)
    assert not res.ok and res.reason == "in_collision"
