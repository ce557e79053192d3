"""Synthetic leaf occlusion: geometry of the appendix model, edge cases, calibration against the paper."""

from __future__ import annotations

import numpy as np
import pytest

from uncle_exec.perception.calibration import fit_leaf_model, measure_occlusion, scene_partial_views
from uncle_exec.perception.occlusion import (
    PAPER_ALPHAS,
    PAPER_REMOVED,
    LeafModel,
    apply_leaf_occlusion,
    view_frame,
)


def _box_cloud(n=8000, half=(0.02, 0.015, 0.01)):
    """Uniform random points in a box plus its 8 corners (so the bounding box is known exactly)."""
    h = np.asarray(half)
    corners = np.stack(np.meshgrid(*[[-x, x] for x in h], indexing="ij"), axis=-1).reshape(-1, 3)
    return np.vstack([corners, np.random.default_rng(5).uniform(-h, h, (n, 3))])


def test_view_frame_is_opencv_camera_axes():
    # looking along world +x with no roll: image right = world -y, image down = world -z
    R = view_frame(np.array([2.0, 0.0, 0.0]))
    np.testing.assert_allclose(R[:, 0], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(R[:, 1], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(R[:, 2], [1, 0, 0], atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0)
    # looking straight down still gives a proper rotation
    Rd = view_frame(np.array([0.0, 0.0, -1.0]))
    np.testing.assert_allclose(Rd.T @ Rd, np.eye(3), atol=1e-12)


def test_mask_matches_hand_computed_ellipse_and_slab():
    pts = _box_cloud() + np.array([0.4, 0.1, 0.9])  # world frame, arbitrary offset
    leaf = LeafModel(d=0.1, t_leaf=0.006)
    alpha = 0.15
    res = apply_leaf_occlusion(pts, alpha, np.random.default_rng(0), view_dir=np.array([1.0, 0, 0]), leaf=leaf, side="+x")
    # view +x = world -y: the leaf lies on the y_min face, normal +y world; a1 = view y = world -z;
    # a2 = view z = world +x.
    c = np.array([0.4, 0.1, 0.9])
    y_min = pts[:, 1].min()
    a = alpha * 0.1
    b = 0.4 * a
    u = -(pts[:, 2] - c[2])
    v = pts[:, 0] - c[0]
    depth = pts[:, 1] - y_min
    expected = ((u / a) ** 2 + (v / b) ** 2 <= 1) & (np.abs(depth) <= 0.006)
    assert expected.sum() > 20
    np.testing.assert_array_equal(res.removed_mask, expected)
    np.testing.assert_allclose(res.leaf_center, [c[0], y_min, c[2]], atol=1e-12)
    np.testing.assert_allclose(res.leaf_normal, [0, 1, 0], atol=1e-12)
    assert res.kept.shape == (len(pts) - expected.sum(), 3)
    assert res.removed_fraction == pytest.approx(expected.mean())


def test_alpha_zero_removes_nothing_and_removal_grows_with_alpha():
    pts = np.random.default_rng(3).normal(0, 0.006, (2000, 3))  # fruit-sized blob
    fr = []
    for alpha in (0.0, 0.1, 0.2, 0.3, 0.4):
        r = apply_leaf_occlusion(pts, alpha, np.random.default_rng(7), view_dir=np.array([0, 1.0, 0]))
        fr.append(r.removed_fraction)
        assert r.removed_mask.sum() + len(r.kept) == len(pts)
    assert fr[0] == 0.0
    assert all(b >= a for a, b in zip(fr, fr[1:]))
    assert fr[-1] > 0.3


def test_deterministic_and_translation_invariant():
    pts = np.random.default_rng(4).normal(0, 0.01, (500, 3))
    r1 = apply_leaf_occlusion(pts, 0.2, np.random.default_rng(11), view_dir=np.array([1.0, 1.0, -0.3]))
    r2 = apply_leaf_occlusion(pts + 5.0, 0.2, np.random.default_rng(11), view_dir=np.array([1.0, 1.0, -0.3]))
    np.testing.assert_array_equal(r1.removed_mask, r2.removed_mask)
    assert r1.side == r2.side


def test_bad_and_degenerate_inputs():
    rng = np.random.default_rng(0)
    vd = np.array([1.0, 0, 0])
    empty = apply_leaf_occlusion(np.zeros((0, 3)), 0.3, rng, vd)
    assert empty.kept.shape == (0, 3) and empty.removed_fraction == 0.0 and "empty" in empty.reason
    single = apply_leaf_occlusion(np.array([[0.1, 0.2, 0.3]]), 0.3, rng, vd)
    assert single.removed_mask.shape == (1,) and single.reason is None
    with pytest.raises(ValueError, match="non-finite"):
        apply_leaf_occlusion(np.full((5, 3), np.nan), 0.1, rng, vd)
    with pytest.raises(ValueError, match="shape"):
        apply_leaf_occlusion(np.zeros((5, 2)), 0.1, rng, vd)
    with pytest.raises(ValueError, match="alpha"):
        apply_leaf_occlusion(np.zeros((5, 3)), -0.1, rng, vd)
    with pytest.raises(ValueError, match="view_dir"):
        apply_leaf_occlusion(np.zeros((5, 3)), 0.1, rng, np.zeros(3))
    with pytest.raises(ValueError, match="side"):
        apply_leaf_occlusion(np.zeros((5, 3)), 0.1, rng, vd, side="+z")
    with pytest.raises(ValueError, match="positive"):
        LeafModel(d=0.0)


def test_calibrated_defaults_reproduce_paper_levels():
    """Held-out fruit perceived in built worlds (not the calibration seeds): means within ±8 pp on 60 views."""
    views = scene_partial_views("greenhouse", 60, seed=500)
    stats = measure_occlusion(views, LeafModel(), np.random.default_rng(1))
    for i, (alpha, (mean, _)) in enumerate(zip(PAPER_ALPHAS, PAPER_REMOVED)):
        assert abs(stats.removed[i].mean() - mean) < 0.08, (alpha, stats.removed[i].mean(), mean)
    # occlusion moves the centroid of the partial cloud, more at higher alpha
    shift = np.nanmean(stats.shift, axis=1)
    assert shift[0] == 0.0 and shift[4] > shift[2] > shift[1]


def test_fit_recovers_defaults_region():
    views = scene_partial_views("greenhouse", 40, seed=900)
    leaf, loss = fit_leaf_model(
        views, np.random.default_rng(0), d_grid=np.linspace(0.03, 0.09, 13), t_grid=np.linspace(0.01, 0.05, 9)
    )
    assert loss < 0.01
    assert abs(leaf.d - LeafModel().d) < 0.015


def test_isolated_views_lie_on_the_scenario_camera_geometry():
    from uncle_exec.perception.calibration import sample_partial_views

    views = sample_partial_views(5, np.random.default_rng(7))
    for v in views:
        assert len(v.points_world) > 100 and abs(np.linalg.norm(v.view_dir) - 1) < 1e-9
        eye = v.T_world_cam[:3, 3]
        d = np.linalg.norm(v.T_world_fruit[:3, 3] - eye)
        assert 0.3 < d < 0.7  # the default range of the shipped mast camera (0.39-0.61 m to the aim point)
        assert eye[2] > v.T_world_fruit[2, 3]  # looking down at the fruit
