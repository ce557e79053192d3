"""Each filter rejects exactly the crafted grasps it should; contacts and the sampler's conventions."""

from __future__ import annotations

import numpy as np
import pytest

from uncle_exec.grasping.contacts import find_contacts
from uncle_exec.grasping.filters import (
    apply_chain,
    approach_filter,
    clearance_filter,
    global_uncertainty_check,
    jaw_lines,
    local_uncertainty_filter,
    vertical_filter,
)
from uncle_exec.grasping.normals import estimate_normals
from uncle_exec.grasping.sampler import AntipodalSampler, centroid_grasp, frames_from_axes
from uncle_exec.grasping.types import GraspSet


def make_set(x, z, origin=None) -> GraspSet:
    x = np.atleast_2d(np.asarray(x, dtype=float))
    z = np.atleast_2d(np.asarray(z, dtype=float))
    g = len(x)
    o = np.zeros((g, 3)) if origin is None else np.atleast_2d(np.asarray(origin, dtype=float))
    return GraspSet(frames_from_axes(x, z, o), np.full(g, 0.03), np.linspace(1, 0.5, g), np.zeros((g, 2, 3)))


def sphere(n=3000, r=0.02, seed=0):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    return r * d / np.linalg.norm(d, axis=1, keepdims=True)


def test_approach_filter_cosine_threshold():
    f = np.array([1.0, 0, 0])
    angles = np.radians([0, 40, 44, 46, 90, 180])
    z = np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], axis=1)
    x = np.tile([0, 0, 1.0], (len(angles), 1))
    r = approach_filter(make_set(x, z), f, 0.7)
    assert r.mask.tolist() == [True, True, True, False, False, False]  # cos 45.57° = 0.7
    assert r.reasons[0] == "" and r.reasons[3].startswith("approach: a·f = 0.695")


def test_vertical_filter_rejects_strictly_above_threshold():
    zc = np.array([0.0, 0.4, 0.49, 0.51, -0.9])
    x = np.stack([np.sqrt(1 - zc**2), np.zeros_like(zc), zc], axis=1)
    z = np.tile([0, 1.0, 0], (len(zc), 1))
    r = vertical_filter(make_set(x, z), 0.5)
    assert r.mask.tolist() == [True, True, True, False, False]
    assert "|x·z| = 0.900" in r.reasons[4]


def brute_clearance(g: GraspSet, pts, w, t0, length):
    out = []
    ts = np.linspace(t0, t0 + length, 1001)
    for i in range(len(g)):
        c, x, a = g.centers[i], g.closing[i], g.approach[i]
        d = []
        for sgn in (-1, 1):
            line = c + sgn * (w / 2) * x + ts[:, None] * a
            d.append(np.min(np.linalg.norm(pts[:, None, :] - line[None], axis=2)))
        out.append(min(d))
    return np.array(out)


def test_clearance_filter_crafted_widths_and_offsets():
    pts = sphere()
    x = np.tile([0, 1.0, 0], (4, 1))
    z = np.tile([1.0, 0, 0], (4, 1))
    origins = np.array([[0, 0, 0], [0, 0, 0], [0, 0.007, 0], [0, 0, 0.03]])
    g = make_set(x, z, origins)
    # jaws at ±30 mm from a 20 mm sphere: 10 mm clear; shifted 7 mm: 3 mm; above the fruit: clear
    r = clearance_filter(g, pts, opening=0.06, tau=0.005)
    assert r.mask.tolist()[0] and not r.mask[2] and r.mask[3]
    r45 = clearance_filter(g.subset(np.array([1])), pts, opening=0.045, tau=0.005)  # 2.5 mm gap
    assert not r45.mask[0] and "clearance" in r45.reasons[0]


def test_clearance_lines_run_from_behind_to_ahead_of_the_jaw_centre():
    g = make_set([[0, 1.0, 0]], [[1.0, 0, 0]])
    starts, a = jaw_lines(g, 0.06, -0.10, 0.2)
    assert np.allclose(starts[0, 0], [-0.10, -0.03, 0]) and np.allclose(a[0], [1, 0, 0])
    ahead = np.array([[0.05, 0.03, 0.0]])  # on the +y jaw line 5 cm ahead of the jaw centre
    far = np.array([[0.15, 0.03, 0.0]])  # beyond the line's end
    behind = np.array([[-0.09, -0.03, 0.0]])
    assert not clearance_filter(g, ahead).mask[0]
    assert clearance_filter(g, far).mask[0]
    assert not clearance_filter(g, behind).mask[0]


def test_clearance_prefilter_matches_brute_force():
    rng = np.random.default_rng(3)
    pts = sphere(400)
    x = rng.normal(size=(30, 3))
    z = rng.normal(size=(30, 3))
    g = make_set(x, z, rng.normal(scale=0.01, size=(30, 3)))
    ref = brute_clearance(g, pts, 0.06, -0.1, 0.2) > 0.005 + 1e-4
    got = clearance_filter(g, pts, 0.06, -0.1, 0.2, 0.005).mask
    near = np.abs(brute_clearance(g, pts, 0.06, -0.1, 0.2) - 0.005) < 2e-4
    assert np.array_equal(got[~near], ref[~near])


def test_local_uncertainty_filter_uses_closing_region_points():
    pts = sphere()
    u = np.where(pts[:, 1] > 0, 0.03, 0.001)  # +y half uncertain
    x = np.tile([1.0, 0, 0], (3, 1))
    z = np.tile([0, 0, 1.0], (3, 1))
    g = make_set(x, z, [[0, 0.015, 0], [0, -0.015, 0], [0, 0, 0.1]])
    r = local_uncertainty_filter(g, pts, u, 0.01, half_width=0.03)
    assert r.mask.tolist() == [False, True, False]
    assert "U_local = 30.00 mm" in r.reasons[0]
    assert "no point in the closing region" in r.reasons[2]


def test_global_check_and_chain_order():
    assert global_uncertainty_check(0.005, 0.01) == ""
    assert "U_global = 20.00 mm" in global_uncertainty_check(0.02, 0.01)
    assert global_uncertainty_check(float("nan"), 0.01) != ""
    f = np.array([1.0, 0, 0])
    g = make_set([[0, 0, 1.0], [0, 1.0, 0], [0, 1.0, 0]], [[0, 1.0, 0], [1.0, 0, 0], [-1.0, 0, 0]])
    keep, by, counts = apply_chain(g, [lambda s: approach_filter(s, f), lambda s: vertical_filter(s)])
    assert keep.tolist() == [False, True, False]
    assert by.tolist() == ["approach", "", "approach"]  # first failing filter
    assert counts == {"approach": 2, "vertical": 0}


def test_contacts_step_to_the_surface_along_the_closing_axis():
    pts = sphere(20000)
    g = make_set([[1.0, 0, 0]], [[0, 0, 1.0]], [[0, 0.01, 0]])
    c, ok = find_contacts(g, pts, 0.002)
    assert ok[0]
    half = np.sqrt(0.02**2 - 0.01**2)  # chord half-length at y = 1 cm
    assert c[0, 0, 0] == pytest.approx(-half, abs=1.5e-3) and c[0, 1, 0] == pytest.approx(half, abs=1.5e-3)
    _, ok2 = find_contacts(make_set([[1.0, 0, 0]], [[0, 0, 1.0]], [[0, 0.05, 0]]), pts, 0.002)
    assert not ok2[0]


def test_sampler_grasps_are_antipodal_and_follow_the_convention():
    pts = sphere(2048)
    n = estimate_normals(pts)
    assert np.all(np.einsum("ij,ij->i", n, pts) > 0)  # outward
    g = AntipodalSampler().generate(pts, n, 200, np.random.default_rng(0))
    assert len(g) == 200
    r = g.poses[:, :3, :3]
    assert np.allclose(np.einsum("gji,gjk->gik", r, r), np.eye(3), atol=1e-9)
    assert np.allclose(np.cross(g.approach, g.closing), r[:, :, 1])  # y = z × x
    assert np.allclose(g.widths, 0.04, atol=2e-3)  # diameters of the 2 cm sphere
    d = g.contacts[:, 1] - g.contacts[:, 0]
    assert np.allclose(d / np.linalg.norm(d, axis=1, keepdims=True), g.closing)
    assert np.all(g.scores > np.cos(np.arctan(0.5)))
    g2 = AntipodalSampler().generate(pts, n, 200, np.random.default_rng(0))
    assert np.array_equal(g.poses, g2.poses)  # deterministic


def test_centroid_grasp_horizontal_jaws_frontal_approach():
    pts = sphere(4000) + np.array([0.4, 0.1, 0.3])
    f = np.array([1.0, 1.0, -0.2])
    g = centroid_grasp(pts, f)
    assert np.allclose(g.approach[0], f / np.linalg.norm(f))
    assert abs(g.closing[0, 2]) < 1e-12
    assert np.allclose(g.centers[0], pts.mean(axis=0))
    assert g.widths[0] == pytest.approx(0.04, abs=2e-3)


def test_partial_view_normals_face_the_camera():
    pts = sphere(3000)
    f = np.array([1.0, 0, 0])
    vis = pts[pts @ f < 0]
    n = estimate_normals(vis, view_dir=f)
    assert np.all(n @ f <= 0)
    assert np.mean(np.einsum("ij,ij->i", n, vis / 0.02)) > 0.95  # and agree with the true outward normals


def test_one_sided_view_gets_surface_normal_grasps():
    pts = sphere(3000)
    f = np.array([1.0, 0, 0])
    vis = pts[pts @ f < -0.004]  # camera-facing cap, no antipodal pairs
    n = estimate_normals(vis, view_dir=f)
    g = AntipodalSampler().generate(vis, n, 100, np.random.default_rng(0))
    assert len(g) == 100
    fill = g.scores < 0.5
    assert fill.mean() > 0.9
    assert np.all(np.linalg.norm(g.centers[fill], axis=1) < 0.02)  # jaw centres inside the fruit
    assert np.mean(g.approach[fill] @ f) > 0.5  # approaching from the camera side
    only = AntipodalSampler(surface_normal=False).generate(vis, n, 100, np.random.default_rng(0))
    assert len(only) == int((~fill).sum()) and np.all(only.scores >= 0.89)
