"""The fruit-aware table's baseline grasp: centroid of the partial cloud, frontal approach, jaws horizontal."""

import numpy as np

from uncle_exec.grasping.decision import decide
from uncle_exec.grasping.oracle import synthetic_observation
from uncle_exec.grasping.strategies import STRATEGIES, resolve_strategy
from uncle_exec.world.fruit import sample_shape


def test_centroid_partial_grasps_the_partial_centroid_without_completion():
    rng = np.random.default_rng(3)
    shape = sample_shape(rng)
    surface = shape.surface_points(3000, rng) + np.array([0.5, 0.0, 0.9])
    frontal = np.array([1.0, 0.0, 0.0])
    obs = synthetic_observation(surface, frontal, rng=rng)
    d = decide(obs, "centroid-partial", None, np.random.default_rng(0), alpha=0.0)
    assert d.attempt and d.grasp is not None
    partial_centre = obs.points_world.mean(axis=0)
    np.testing.assert_allclose(d.grasp.pose[:3, 3], partial_centre, atol=1e-9)
    # the partial centroid sits in front of the true one (toward the camera): the paper's naive bias
    assert partial_centre[0] < surface.mean(axis=0)[0] - 0.003
    x, z = d.grasp.pose[:3, 0], d.grasp.pose[:3, 2]
    assert abs(x[2]) < 1e-9 and np.dot(z, frontal) > 0.999


def test_extra_strategy_is_not_part_of_the_ablation_six():
    assert "centroid-partial" not in STRATEGIES and len(STRATEGIES) == 6
    assert resolve_strategy("Centroid (Partial)").name == "centroid-partial"


def test_centroid_grasp_width_falls_back_to_the_cloud_extent():
    """A shell with no point on the closing line still gets the jaw width of its extent along x."""
    from uncle_exec.grasping.sampler import centroid_grasp

    rng = np.random.default_rng(0)
    # four clusters at y = ±2 cm, z = ±1 cm: the closing line (along y, through the centroid at z = 0) misses them all
    corners = np.array([[0.0, sy * 0.02, sz * 0.01] for sy in (-1, 1) for sz in (-1, 1)])
    pts = np.repeat(corners, 50, axis=0) + rng.normal(0, 2e-4, (200, 3)) + np.array([0.5, 0, 0.9])
    g = centroid_grasp(pts, np.array([1.0, 0.0, 0.0]))
    assert np.allclose(np.abs(g.poses[0][:3, 0]), [0, 1, 0], atol=1e-9)
    assert 0.038 < g.widths[0] < 0.042
