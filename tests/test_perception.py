"""Camera, preprocessing, detectors and per-instance extraction on small PyBullet scenes built here."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest
import trimesh

from uncle_exec.perception.calibration import DEFAULT_K, look_at
from uncle_exec.perception.camera import SimpleCameraSpec, add_depth_noise, render_frame
from uncle_exec.perception.detectors import ColorDetector, SimulatorDetector, mask_iou, match_to_fruit
from uncle_exec.perception.pipeline import observe_instances
from uncle_exec.perception.preprocess import (
    PreprocessParams,
    backproject,
    cam_to_world,
    extract_instance,
    filter_depth,
    remove_outliers,
    voxel_downsample,
)

RED = [0.85, 0.08, 0.08, 1.0]
GREEN = [0.15, 0.55, 0.15, 1.0]


def _sphere(c, centre, radius, rgba=RED):
    ico = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    vis = p.createVisualShape(
        p.GEOM_MESH, vertices=ico.vertices.tolist(), indices=ico.faces.ravel().tolist(), rgbaColor=rgba, physicsClientId=c
    )
    return p.createMultiBody(0, -1, vis, basePosition=list(centre), physicsClientId=c)


def _box(c, centre, half, rgba=GREEN):
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=list(half), rgbaColor=rgba, physicsClientId=c)
    return p.createMultiBody(0, -1, vis, basePosition=list(centre), physicsClientId=c)


def _camera(eye=(0.0, 0.0, 1.0), target=(1.0, 0.0, 1.0), noise=False):
    return SimpleCameraSpec(640, 480, DEFAULT_K, look_at(np.array(eye), np.array(target)), noise=noise)


def test_plane_depth_and_backprojection(client):
    _box(client, (0.51, 0.0, 1.0), (0.01, 0.4, 0.4))  # front face at x = 0.5 m
    spec = _camera()
    frame = render_frame(client, spec)
    assert frame.rgb.shape == (480, 640, 3) and frame.depth.dtype == np.float32
    valid = frame.depth > 0
    assert valid.mean() > 0.9
    assert np.abs(frame.depth[valid] - 0.5).max() < 0.002  # z-buffer → metric depth
    pts, _ = backproject(frame.depth, frame.K)
    pw = cam_to_world(pts, spec.T_world_cam)
    assert np.abs(pw[:, 0] - 0.5).max() < 0.002
    # lateral extent: the image's right edge maps to world -y, and the field of view is that of K
    half_width = 0.5 * 320 / 615.0
    assert pw[:, 1].min() == pytest.approx(-half_width, abs=0.003)


def test_tilted_camera_sphere_radius_and_centre(client):
    centre = np.array([0.38, 0.06, 1.03])
    body = _sphere(client, centre, 0.02)
    spec = _camera(eye=(0.0, -0.1, 0.9), target=(0.4, 0.0, 1.0))
    frame = render_frame(client, spec)
    pts, _ = backproject(frame.depth, frame.K, frame.seg == body)
    pw = cam_to_world(pts, spec.T_world_cam)
    # independent least-squares sphere fit: |p|² = 2 c·p + (r² − |c|²)
    A = np.hstack([2 * pw, np.ones((len(pw), 1))])
    sol, *_ = np.linalg.lstsq(A, (pw**2).sum(axis=1), rcond=None)
    c_fit = sol[:3]
    r_fit = np.sqrt(sol[3] + c_fit @ c_fit)
    assert abs(r_fit - 0.02) / 0.02 < 0.05
    assert np.linalg.norm(c_fit - centre) < 0.002
    # each visible point's depth matches the analytic ray-sphere intersection within 2 mm
    dist = np.abs(np.linalg.norm(pw - centre, axis=1) - 0.02)
    assert np.quantile(dist, 0.99) < 0.002


def _two_fruit_scene(c):
    a = _sphere(c, (0.40, 0.00, 1.00), 0.018)
    b = _sphere(c, (0.45, 0.028, 0.99), 0.016)  # neighbour, partly behind a
    leaf = _box(c, (0.37, -0.02, 1.015), (0.002, 0.02, 0.012))  # thin leaf in front of a
    _box(c, (0.60, 0.0, 1.0), (0.01, 0.4, 0.4), rgba=[0.6, 0.6, 0.6, 1])  # background wall
    return {a: 0, b: 1}, {0: ((0.40, 0.00, 1.00), 0.018), 1: ((0.45, 0.028, 0.99), 0.016)}, leaf


def test_instance_clouds_lie_on_their_own_surface(client):
    body_to_fruit, gt, _ = _two_fruit_scene(client)
    spec = _camera()
    frame = render_frame(client, spec)
    dets = SimulatorDetector(body_to_fruit).detect(frame)
    assert [d.instance_id for d in dets] == [0, 1]
    obs = observe_instances(frame, dets, np.random.default_rng(0))
    for o in obs:
        assert o.observed, o.reason
        centre, r = gt[o.instance_id]
        d_own = np.abs(np.linalg.norm(o.points_world - np.array(centre), axis=1) - r)
        assert np.mean(d_own < 0.003) >= 0.95
        assert d_own.max() < 0.006  # nothing from the wall, the leaf or the neighbour
        oc, orad = gt[1 - o.instance_id]
        assert np.all(np.linalg.norm(o.points_world - np.array(oc), axis=1) > orad + 0.002)
        assert len(o.points_world) > 30
        np.testing.assert_allclose(np.linalg.norm(o.frontal), 1.0)
        np.testing.assert_allclose(cam_to_world(o.points_cam, spec.T_world_cam), o.points_world, atol=1e-9)


def test_noise_model_statistics_and_pipeline_stays_on_surface(client):
    body_to_fruit, gt, _ = _two_fruit_scene(client)
    clean = render_frame(client, _camera())
    noisy = add_depth_noise(clean.depth, np.random.default_rng(1))
    both = (clean.depth > 0) & (noisy > 0)
    rel = (noisy[both] - clean.depth[both]) / clean.depth[both]
    assert 0.006 < rel.std() < 0.0095
    assert np.allclose(np.round(noisy[both] / 0.001) * 0.001, noisy[both], atol=1e-6)  # 1 mm steps
    assert (noisy[clean.depth > 0] == 0).mean() > 0  # some invalid pixels (edges)
    frame = render_frame(client, _camera(noise=True), np.random.default_rng(2))
    again = render_frame(client, _camera(noise=True), np.random.default_rng(2))
    np.testing.assert_array_equal(frame.depth, again.depth)  # deterministic under a seed
    obs = observe_instances(frame, SimulatorDetector(body_to_fruit).detect(frame), np.random.default_rng(0))
    for o in obs:
        centre, r = gt[o.instance_id]
        d_own = np.abs(np.linalg.norm(o.points_world - np.array(centre), axis=1) - r)
        assert o.observed and np.median(d_own) < 0.003


def test_colour_segmenter_iou_on_unoccluded_red_fruit(client):
    ids = {}
    for k, (y, z) in enumerate([(-0.08, 1.0), (0.0, 1.03), (0.09, 0.98)]):
        ids[_sphere(client, (0.42, y, z), 0.017 + 0.002 * k)] = k
    _box(client, (0.45, 0.0, 1.08), (0.01, 0.15, 0.02))  # green leaf away from the fruit
    _box(client, (0.60, 0.0, 1.0), (0.01, 0.4, 0.4), rgba=[0.55, 0.45, 0.35, 1])  # brown background
    frame = render_frame(client, _camera())
    sim = {d.instance_id: d.mask for d in SimulatorDetector(ids).detect(frame)}
    dets = match_to_fruit(ColorDetector().detect(frame), frame.seg, ids)
    assert sorted(d.instance_id for d in dets) == [0, 1, 2]
    for d in dets:
        assert mask_iou(d.mask, sim[d.instance_id]) >= 0.8


def test_fruit_hidden_behind_leaf_is_reported_not_observed(client):
    a = _sphere(client, (0.45, 0.0, 1.0), 0.015)
    _box(client, (0.35, 0.0, 1.0), (0.003, 0.05, 0.05))  # leaf hides it fully
    frame = render_frame(client, _camera())
    dets = SimulatorDetector({a: 0}).detect(frame)
    assert dets == []
    # a detection with an empty mask (e.g. from another detector) gives a reason, not a crash
    from uncle_exec.perception.detectors import Detection

    obs = observe_instances(frame, [Detection(0, np.zeros(frame.shape, bool), 1.0)], np.random.default_rng(0))
    assert not obs[0].observed and "no visible pixels" in obs[0].reason
    assert obs[0].points_world.shape == (0, 3) and np.all(np.isnan(obs[0].centroid_world))


def test_occlusion_in_pipeline_removes_points_deterministically(client):
    body_to_fruit, _, _ = _two_fruit_scene(client)
    frame = render_frame(client, _camera())
    dets = SimulatorDetector(body_to_fruit).detect(frame)
    base = observe_instances(frame, dets, np.random.default_rng(3))
    occ = observe_instances(frame, dets, np.random.default_rng(3), alpha=0.3)
    occ2 = observe_instances(frame, dets, np.random.default_rng(3), alpha=0.3)
    for b, o, o2 in zip(base, occ, occ2):
        assert len(o.points_world) < len(b.points_world)
        assert o.occlusion_removed == pytest.approx(1 - len(o.points_world) / len(b.points_world))
        assert o.visible_fraction < b.visible_fraction
        np.testing.assert_array_equal(o.points_world, o2.points_world)


def test_degenerate_inputs():
    K = DEFAULT_K
    with pytest.raises(ValueError, match="non-empty"):
        filter_depth(np.zeros((0, 0)))
    nan_depth = np.full((48, 64), np.nan, np.float32)
    f = filter_depth(nan_depth)
    assert np.all(f == 0)
    pts, pix = backproject(f, K)
    assert pts.shape == (0, 3) and pix.shape == (0, 2)
    assert voxel_downsample(pts, 0.002, 3).shape == (0, 3)
    assert extract_instance(pts, K, np.ones((48, 64), bool)).shape == (0, 3)
    assert remove_outliers(pts).shape == (0, 3)
    one = np.array([[0.01, 0.02, 0.4]])
    assert voxel_downsample(one, 0.002, 1).shape == (1, 3)
    assert voxel_downsample(one, 0.002, 3).shape == (0, 3)  # below minimum support
    assert remove_outliers(one).shape == (1, 3)
    with pytest.raises(ValueError):
        voxel_downsample(one, 0.0)
    with pytest.raises(ValueError, match="uint8"):
        ColorDetector().red_mask(np.zeros((4, 4), np.float32))


def test_voxel_downsample_matches_hand_computed_centroids():
    pts = np.array([[0.0005, 0.0005, 0.0005], [0.0015, 0.0005, 0.0005], [0.0025, 0, 0], [0.0031, 0, 0], [0.0035, 0, 0]])
    out = voxel_downsample(pts, 0.002, 2)
    # voxel (0,0,0) holds the first two points, voxel (1,0,0) the last three
    np.testing.assert_allclose(out, [[0.001, 0.0005, 0.0005], [0.00303333333, 0, 0]], atol=1e-9)


def test_outlier_removal_drops_far_cluster():
    rng = np.random.default_rng(0)
    surface = rng.normal(0, 0.008, (400, 3))
    far = np.array([0.2, 0.0, 0.0]) + rng.normal(0, 0.001, (5, 3))
    kept = remove_outliers(np.vstack([surface, far]), PreprocessParams().outlier_neighbors, 3.0)
    assert np.all(np.linalg.norm(kept, axis=1) < 0.1)
    assert len(kept) >= 380
