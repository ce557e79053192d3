"""Force-closure ε: hand-checkable polytopes, an independent brute-force facet enumeration, the bracket."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from uncle_exec.grasping.contacts import contact_wrenches
from uncle_exec.grasping.epsilon import epsilon_bracket, epsilon_exact


def brute_force_eps(w: np.ndarray) -> float:
    """ε by enumerating every 6-subset's hyperplane (independent of qhull); 0 if the origin is not inside."""
    n = len(w)
    best = np.inf
    combos = np.array(list(itertools.combinations(range(n), 6)))
    p = w[combos]  # (C, 6, 6)
    # hyperplane n·x = d through the 6 points: solve [p, -1] [n; d] = 0 via SVD null space
    a = np.concatenate([p, -np.ones((len(combos), 6, 1))], axis=2)  # (C, 6, 7)
    _, s, vt = np.linalg.svd(a)
    ok = s[:, -1] > 1e-9  # rank 6: a unique hyperplane
    nd = vt[:, -1, :]
    for (normal_d, good) in zip(nd, ok):
        if not good:
            continue
        nrm, d = normal_d[:6], normal_d[6]
        k = np.linalg.norm(nrm)
        if k < 1e-12:
            continue
        nrm, d = nrm / k, d / k
        side = w @ nrm - d
        if np.all(side <= 1e-9):
            pass
        elif np.all(side >= -1e-9):
            nrm, d = -nrm, -d
        else:
            continue  # not a supporting hyperplane
        if d <= 1e-12:
            return 0.0  # origin on or outside this facet
        best = min(best, d)
    return float(best)


def octahedron_wrenches(mu: float, n_dir: int, r: float = 0.02) -> np.ndarray:
    """Six contacts at the vertices of a regular octahedron on a sphere, pushing inward."""
    c = np.vstack([np.eye(3), -np.eye(3)]) * r
    return contact_wrenches(c, -c / r, np.zeros(3), mu, n_dir, r).reshape(-1, 6)


def test_cross_polytope_and_cube_have_textbook_inradius():
    cross = np.vstack([np.eye(6), -np.eye(6)])
    assert epsilon_exact(cross).eps == pytest.approx(1 / np.sqrt(6), rel=1e-9)
    assert epsilon_bracket(cross).eps == pytest.approx(1 / np.sqrt(6), rel=1e-9)
    cube = np.array(list(itertools.product([-1.0, 1.0], repeat=6)))
    assert epsilon_exact(cube).eps == pytest.approx(1.0, rel=1e-9)
    fast = epsilon_bracket(cube)
    assert fast.eps <= 1.0 + 1e-9 <= fast.upper + 2e-9
    assert epsilon_bracket(cube, max_iter=40, facets_per_iter=64).eps == pytest.approx(1.0, rel=1e-9)


def test_octahedron_contacts_match_brute_force_facets():
    w = octahedron_wrenches(mu=0.5, n_dir=4)  # 24 wrenches: C(24, 6) hyperplanes
    ref = brute_force_eps(w)
    assert ref > 0
    assert epsilon_exact(w).eps == pytest.approx(ref, rel=1e-7)
    b = epsilon_bracket(w, max_iter=50, facets_per_iter=64)
    assert b.exact and b.eps == pytest.approx(ref, rel=1e-7)


def test_single_two_point_hard_grasp_has_zero_eps():
    c = np.array([[0.02, 0.0, 0.0], [-0.02, 0.0, 0.0]])
    w = contact_wrenches(c, -c / 0.02, np.zeros(3), 0.5, 8, 0.02).reshape(-1, 6)
    for r in (epsilon_exact(w), epsilon_bracket(w)):
        assert r.eps == 0.0 and r.exact
        assert "rank 5" in r.reason


def test_soft_finger_single_grasp_is_force_closure():
    c = np.array([[0.02, 0.0, 0.0], [-0.02, 0.0, 0.0]])
    w = contact_wrenches(c, -c / 0.02, np.zeros(3), 0.5, 8, 0.02, model="soft", torsion=0.005).reshape(-1, 6)
    assert epsilon_exact(w).eps > 0


def test_grasps_that_together_enclose_origin_have_positive_eps():
    rng = np.random.default_rng(0)
    d = rng.normal(size=(6, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    c = np.concatenate([d, -d]) * 0.02  # six antipodal grasps on a 2 cm sphere
    w = contact_wrenches(c, -c / 0.02, np.zeros(3), 0.5, 8, 0.02).reshape(-1, 6)
    ex = epsilon_exact(w)
    assert ex.eps > 0.05
    b = epsilon_bracket(w)
    assert 0 < b.eps <= ex.eps + 1e-9 <= b.upper + 2e-9


def test_origin_outside_gives_zero_with_reason():
    rng = np.random.default_rng(1)
    w = rng.normal(size=(40, 6))
    w[:, 0] = np.abs(w[:, 0]) + 0.1  # every wrench pushes along +x
    for r in (epsilon_exact(w), epsilon_bracket(w)):
        assert r.eps == 0.0 and "origin outside" in r.reason


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bracket_contains_exact_value_and_converges(seed):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(8, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    c = np.concatenate([d, -d]) * 0.02 + rng.normal(scale=0.002, size=(16, 3))
    n = np.concatenate([-d, d])
    w = contact_wrenches(c, n, np.zeros(3), 0.5, 6, 0.02).reshape(-1, 6)  # 96 wrenches
    ex = epsilon_exact(w).eps
    fast = epsilon_bracket(w)  # default budget: a valid bracket
    assert fast.eps <= ex + 1e-9 and ex <= fast.upper + 1e-9
    assert fast.eps >= 0.5 * ex  # stated error: the default budget keeps at least half of ε on such sets
    full = epsilon_bracket(w, n_directions=64, max_iter=60, facets_per_iter=64)
    assert full.eps == pytest.approx(ex, rel=1e-6)


def test_too_few_and_empty_sets():
    assert epsilon_bracket(np.zeros((0, 6))).eps == 0.0
    r = epsilon_exact(np.eye(6))
    assert r.eps == 0.0 and "need >= 7" in r.reason
    nan = np.full((10, 6), np.nan)
    assert epsilon_bracket(nan).reason == "non-finite wrenches"


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(8, 40), shift=st.floats(-0.6, 0.6))
def test_bracket_always_contains_exact(seed, n, shift):
    rng = np.random.default_rng(seed)
    w = rng.normal(size=(n, 6)) + shift  # origin inside or outside depending on the shift
    ex = epsilon_exact(w).eps
    b = epsilon_bracket(w)
    assert b.eps <= ex + 1e-9 and ex <= b.upper + 1e-9


def test_eps_scales_and_is_rotation_invariant():
    rng = np.random.default_rng(4)
    w = rng.normal(size=(30, 6))
    q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    e = epsilon_exact(w).eps
    assert e > 0
    assert epsilon_exact(2.5 * w).eps == pytest.approx(2.5 * e, rel=1e-9)
    assert epsilon_exact(w @ q.T).eps == pytest.approx(e, rel=1e-9)
