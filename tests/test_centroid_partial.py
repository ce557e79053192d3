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
