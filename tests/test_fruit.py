"""Procedural strawberry shapes: closed meshes, realistic sizes, uniform sampling, determinism."""

import numpy as np
import pytest
import trimesh

from uncle_exec.world.fruit import DENSITY, KINDS, StrawberryShape, sample_shape


@pytest.fixture(scope="module")
def shapes():
    rng = np.random.default_rng(123)
    return [sample_shape(rng) for _ in range(40)]


def test_meshes_are_watertight_and_outward(shapes):
    for s in shapes:
        v, f = s.mesh()
        m = trimesh.Trimesh(v, f, process=False)
        assert m.is_watertight and m.is_winding_consistent
        assert m.volume > 0  # outward normals
        assert s.volume() == pytest.approx(m.volume, rel=1e-9)
        np.testing.assert_allclose(s.centroid(), m.center_mass, atol=1e-9)
        c = s.centroid()
        c += 1.0  # the caller's copy: the shape's own centroid (computed once) is unchanged
        np.testing.assert_allclose(s.centroid(), m.center_mass, atol=1e-9)
        assert s.surface_area() == pytest.approx(m.area, rel=1e-9)
        m.density = s.mass / m.volume
        np.testing.assert_allclose(s.inertia(), m.moment_inertia, rtol=1e-6, atol=1e-12)


def test_sizes_masses_and_frame(shapes):
    for s in shapes:
        v, _ = s.mesh()
        assert 0.025 <= s.length <= 0.045
        assert 0.015 <= s.mass <= 0.025
        assert s.mass == pytest.approx(DENSITY * s.volume())
        assert 0.010 <= s.max_radius <= 0.025
        np.testing.assert_allclose(s.max_radius, np.hypot(v[:, 0], v[:, 1]).max())
        # hangs from the calyx at the origin along -z
        assert v[:, 2].max() == pytest.approx(0.0, abs=1e-12)
        assert v[:, 2].min() == pytest.approx(-s.length)
        c = s.centroid()
        assert -s.length < c[2] < 0 and np.hypot(c[0], c[1]) < 2e-3
    assert {s.kind for s in shapes} == set(KINDS)


def test_kinds_differ_in_shape():
    rng = np.random.default_rng(5)
    # globose fruit are widest lower down and have blunter tips than conical fruit
    def widest_depth(s):
        v, _ = s.mesh()
        r = np.hypot(v[:, 0], v[:, 1])
        return -v[np.argmax(r), 2] / s.length

    con = [widest_depth(sample_shape(rng, "conical")) for _ in range(10)]
    glo = [widest_depth(sample_shape(rng, "globose")) for _ in range(10)]
    assert max(con) < min(glo)
    wedge = sample_shape(rng, "wedge")
    v, _ = wedge.mesh()
    assert np.ptp(v[:, 1]) < 0.9 * np.ptp(v[:, 0])  # flattened cross-section


def _distance_to_mesh(shape, pts):
    import open3d as o3d

    v, f = shape.mesh()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(f.astype(np.uint32)))
    return scene.compute_distance(o3d.core.Tensor(pts.astype(np.float32))).numpy()


def test_surface_points_uniform_and_on_surface(shapes):
    s = shapes[0]
    pts = s.surface_points(20000, np.random.default_rng(0))
    assert pts.shape == (20000, 3)
    m = trimesh.Trimesh(*s.mesh(), process=False)
    assert np.max(_distance_to_mesh(s, pts[:2000])) < 1e-6
    # uniformity: the fraction of points below a plane matches that part's area fraction
    # (cut at a ring of vertices, so every triangle lies wholly on one side)
    v, f = s.mesh()
    ring_z = np.unique(v[:, 2])
    z_cut = ring_z[np.argmin(np.abs(ring_z + 0.5 * s.length))]
    below = np.all(v[f][:, :, 2] <= z_cut + 1e-12, axis=1)
    frac_area = m.area_faces[below].sum() / m.area
    frac_pts = np.mean(pts[:, 2] < z_cut)
    assert frac_pts == pytest.approx(frac_area, abs=0.015)


def test_deterministic_in_rng():
    a = sample_shape(np.random.default_rng(7))
    b = sample_shape(np.random.default_rng(7))
    c = sample_shape(np.random.default_rng(8))
    assert a == b
    np.testing.assert_array_equal(a.mesh()[0], b.mesh()[0])
    np.testing.assert_array_equal(a.surface_points(100, np.random.default_rng(1)), b.surface_points(100, np.random.default_rng(1)))
    assert a != c


def test_bad_parameters_rejected():
    with pytest.raises(ValueError):
        StrawberryShape(kind="banana", length=0.03, radius=0.015, p=0.3, q=1.0)
    with pytest.raises(ValueError):
        StrawberryShape(kind="conical", length=-0.03, radius=0.015, p=0.3, q=1.0)
    with pytest.raises(ValueError):
        sample_shape(np.random.default_rng(0), kind="banana")
    with pytest.raises(ValueError):
        sample_shape(np.random.default_rng(0)).surface_points(-1, np.random.default_rng(0))
