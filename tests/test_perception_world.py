"""perceive() on the real World (default scenario): clouds on their own fruit surface, colour masks, misses."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pybullet as p
import pytest

from uncle_exec.geometry import transform_points
from uncle_exec.perception.camera import render_frame
from uncle_exec.perception.detectors import ColorDetector, SimulatorDetector, mask_iou, match_to_fruit
from uncle_exec.perception.pipeline import perceive
from uncle_exec.world.scene import World


@pytest.fixture(scope="module")
def world():
    w = World.build("greenhouse", seed=0)
    yield w
    w.close()


def _distance_scene(world, fid):
    v, f = world.fruits[fid].shape.mesh()
    sc = o3d.t.geometry.RaycastingScene()
    sc.add_triangles(
        o3d.core.Tensor(transform_points(world.fruit_pose(fid), v).astype(np.float32)),
        o3d.core.Tensor(np.asarray(f, np.uint32)),
    )
    return sc


def _dist(sc, pts):
    return sc.compute_distance(o3d.core.Tensor(pts.astype(np.float32))).numpy()


def test_each_cloud_lies_on_its_own_fruit(world):
    obs = perceive(world, np.random.default_rng(0))
    assert [o.instance_id for o in obs] == [f.fruit_id for f in world.fruits]
    scenes = {f.fruit_id: _distance_scene(world, f.fruit_id) for f in world.fruits}
    n_obs = 0
    for o in obs:
        if not o.observed:
            assert o.reason
            continue
        n_obs += 1
        own = _dist(scenes[o.instance_id], o.points_world)
        assert np.mean(own < 0.003) >= 0.95
        # no point belongs to a neighbour (closer to another fruit) or lies off the fruit (leaf, stem, gutter)
        for fid, sc in scenes.items():
            if fid != o.instance_id:
                assert np.all(_dist(sc, o.points_world) > own)
        assert own.max() < 0.005
        assert 0.0 < o.visible_fraction <= 1.0
        np.testing.assert_allclose(o.centroid_world, o.points_world.mean(axis=0))
    assert n_obs >= max(1, len(world.fruits) - 1)


def test_colour_segmenter_matches_simulator_masks(world):
    frame = render_frame(world.client, world.camera_spec())
    sim = {d.instance_id: d.mask for d in SimulatorDetector(world.body_to_fruit).detect(frame)}
    dets = {d.instance_id: d for d in match_to_fruit(ColorDetector().detect(frame), frame.seg, world.body_to_fruit)}
    spec = world.camera_spec()
    checked = 0
    for f in world.fruits:
        if not f.ripe or f.fruit_id not in sim:
            continue
        # unoccluded: the visible mask covers (nearly) the whole projected silhouette
        from uncle_exec.perception.pipeline import silhouette_pixels

        v, _ = f.shape.mesh()
        area, _ = silhouette_pixels(transform_points(world.fruit_pose(f.fruit_id), v), spec.T_world_cam, spec.K, frame.shape)
        if sim[f.fruit_id].sum() < 0.9 * area:
            continue
        assert f.fruit_id in dets
        assert mask_iou(dets[f.fruit_id].mask, sim[f.fruit_id]) >= 0.8
        checked += 1
    assert checked >= 1
    obs = perceive(world, np.random.default_rng(0), detector="color", frame=frame)
    assert sum(o.observed for o in obs) >= checked


def test_occlusion_and_misses_are_explicit(world):
    base = perceive(world, np.random.default_rng(1))
    occ = perceive(world, np.random.default_rng(1), alpha=0.3)
    for b, o in zip(base, occ):
        if b.observed and o.observed:
            assert len(o.points_world) < len(b.points_world) and o.occlusion_removed > 0
    # a wall right in front of the lens hides every fruit
    spec = world.camera_spec()
    pos = transform_points(spec.T_world_cam, np.array([[0.0, 0.0, 0.15]]))[0]
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=[0.3, 0.3, 0.3], physicsClientId=world.client)
    wall = p.createMultiBody(0, -1, vis, basePosition=(pos + 0.3 * spec.T_world_cam[:3, 2]).tolist(), physicsClientId=world.client)
    try:
        hidden = perceive(world, np.random.default_rng(2))
        assert all(not o.observed and o.reason.startswith("hidden") for o in hidden)
    finally:
        p.removeBody(wall, physicsClientId=world.client)
    # a camera looking away: every fruit is outside the image
    class Away:
        def __init__(self, w):
            self._w = w
            self.client, self.fruits, self.body_to_fruit, self.fruit_pose = w.client, w.fruits, w.body_to_fruit, w.fruit_pose

        def camera_spec(self):
            s = self._w.camera_spec()
            T = s.T_world_cam.copy()
            T[:3, :3] = T[:3, :3] @ np.diag([-1.0, 1.0, -1.0])  # turn 180° about the image y axis
            s.T_world_cam = T
            return s

    away = perceive(Away(world), np.random.default_rng(3))
    assert all(not o.observed and o.reason == "outside the image" for o in away)
    with pytest.raises(ValueError, match="detector"):
        perceive(world, np.random.default_rng(0), detector="yolo")  # type: ignore[arg-type]
