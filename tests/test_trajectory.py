"""Ruckig time-parameterisation: limits by finite differences, exact ends, straight edges, blending."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from uncle_exec.planning.trajectory import (
    JointTrajectory,
    TrajectoryError,
    concatenate,
    merge_collinear,
    time_parameterize,
    z1_limits,
)

LIM = z1_limits()
TOL = 1e-6  # relative slack for float rounding in the finite differences


def assert_within_limits(tr: JointTrajectory, lim=LIM, scale=1.0):
    v, a, j = lim.velocity * scale, lim.acceleration * scale**2, lim.jerk * scale**3
    dt = tr.dt
    q = tr.q
    assert np.all(q >= lim.lower - 1e-12) and np.all(q <= lim.upper + 1e-12)
    assert np.all(np.abs(np.diff(q, axis=0) / dt) <= v * (1 + TOL))
    if len(q) >= 3:
        assert np.all(np.abs(np.diff(q, 2, axis=0) / dt**2) <= a * (1 + TOL) + 1e-6)
    if len(q) >= 4:
        assert np.all(np.abs(np.diff(q, 3, axis=0) / dt**3) <= j * (1 + TOL) + 1e-3)
    # the analytic samples too
    assert np.all(np.abs(tr.qd) <= v * (1 + TOL))
    assert np.all(np.abs(tr.qdd) <= a * (1 + TOL))


def on_polyline_distance(q: np.ndarray, wp: np.ndarray) -> np.ndarray:
    """Distance of each row of ``q`` to the nearest edge of the polyline ``wp``."""
    best = np.full(len(q), np.inf)
    for a, b in zip(wp[:-1], wp[1:]):
        d = b - a
        if d @ d == 0.0:  # repeated waypoint (e.g. both clipped to a joint limit): distance to the point
            best = np.minimum(best, np.linalg.norm(q - a, axis=1))
            continue
        s = np.clip((q - a) @ d / (d @ d), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(q - a - np.outer(s, d), axis=1))
    return best


waypoint_sets = st.integers(min_value=0, max_value=2**32 - 1).flatmap(
    lambda seed: st.tuples(st.just(seed), st.integers(2, 6), st.sampled_from([0.002, 1 / 240]), st.floats(0.3, 1.0))
)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(waypoint_sets)
def test_random_waypoints_within_limits_exact_ends_straight_edges(params):
    seed, n, dt, scale = params
    rng = np.random.default_rng(seed)
    # feasible: inside the limits; small random steps as a planner's path would have
    wp = [rng.uniform(LIM.lower + 0.2, LIM.upper - 0.2)]
    for _ in range(n - 1):
        wp.append(np.clip(wp[-1] + rng.normal(0, 0.5, 6), LIM.lower, LIM.upper))
    wp = np.array(wp)
    tr = time_parameterize(wp, LIM, dt, scale=scale)
    assert_within_limits(tr, LIM, scale)
    assert np.array_equal(tr.q[0], wp[0]) and np.array_equal(tr.q[-1], wp[-1])
    assert np.all(tr.qd[0] == 0) and np.all(tr.qd[-1] == 0)
    np.testing.assert_allclose(tr.t, np.arange(len(tr)) * dt)
    # every sample lies on one of the validated straight edges (phase synchronisation)
    assert on_polyline_distance(tr.q, wp).max() < 1e-9
    # every (merged) waypoint is passed exactly, at rest
    for w in tr.waypoints:
        k = np.argmin(np.linalg.norm(tr.q - w, axis=1))
        assert np.linalg.norm(tr.q[k] - w) < 1e-12
        assert np.abs(tr.qd[k]).max() < 1e-9


def test_phase_sync_edge_is_straight_per_sample():
    """Within one edge, q(t) − q0 is parallel to q1 − q0 at every sample and moves monotonically."""
    q0 = np.array([0.1, 0.5, -0.8, 0.0, 0.2, -0.3])
    q1 = np.array([1.2, 1.4, -0.2, 0.6, -0.4, 1.5])
    tr = time_parameterize(np.array([q0, q1]), LIM, 0.002)
    d = q1 - q0
    s = (tr.q - q0) @ d / (d @ d)
    np.testing.assert_allclose(tr.q, q0 + np.outer(s, d), atol=1e-12)
    assert np.all(np.diff(s) >= -1e-15) and s[0] == 0 and abs(s[-1] - 1) < 1e-15
    # the joint with the largest |Δq| cruises at (just under: the duration is rounded up to whole
    # cycles) its velocity limit on this long move
    assert LIM.velocity[5] * 0.99 <= np.max(np.abs(tr.qd[:, 5])) <= LIM.velocity[5]


def test_dense_collinear_path_does_not_crawl():
    wp = np.array([[0.0, 0.5, -0.5, 0.0, 0.0, 0.0], [1.0, 1.0, -1.0, 0.3, 0.2, 0.1], [0.2, 1.2, -0.3, -0.3, 0.0, 0.5]])
    dense = np.concatenate([np.linspace(wp[0], wp[1], 200, endpoint=False), np.linspace(wp[1], wp[2], 201)])
    sparse = time_parameterize(wp, LIM, 0.002)
    fast = time_parameterize(dense, LIM, 0.002)
    assert len(fast.waypoints) == 3
    assert fast.duration == pytest.approx(sparse.duration)
    np.testing.assert_allclose(fast.q, sparse.q, atol=1e-9)
    # without merging every dense point would be a stop: far slower
    crawl = time_parameterize(dense[:40], LIM, 0.002, merge_tol=-1.0)
    assert crawl.duration > 5 * time_parameterize(dense[:40], LIM, 0.002).duration


def test_merge_collinear_keeps_corners_and_drops_duplicates():
    a, b, c = np.zeros(6), np.r_[1.0, 0, 0, 0, 0, 0], np.r_[1.0, 1.0, 0, 0, 0, 0]
    path = np.array([a, a, (a + b) / 2, b, b, (b + c) / 2, c, c])
    out = merge_collinear(path)
    np.testing.assert_array_equal(out, np.array([a, b, c]))
    # a reversal along the same line is a corner, not a merge
    out = merge_collinear(np.array([a, b, a]))
    assert len(out) == 3


def test_scale_slows_uniformly():
    wp = np.array([[0.0, 0.5, -0.5, 0.0, 0.0, 0.0], [1.0, 1.0, -1.0, 0.3, 0.2, 0.1]])
    full = time_parameterize(wp, LIM, 0.002)
    half = time_parameterize(wp, LIM, 0.002, scale=0.5)
    assert half.duration == pytest.approx(2 * full.duration, abs=0.004)
    assert_within_limits(half, LIM, 0.5)


def _bent_path():
    a = np.array([-0.6, 1.0, -1.0, 0.0, 0.0, 0.0])
    b = a + np.r_[0.6, 0, 0, 0, 0, 0]
    c = b + np.r_[0.5, 0.5, 0, 0, 0, 0]
    d = c + np.r_[0.0, 0.4, -0.4, 0, 0, 0]
    return np.array([a, b, c, d])


def test_blended_is_faster_and_revalidated():
    wp = _bent_path()
    phase = time_parameterize(wp, LIM, 0.002)
    free = time_parameterize(wp, LIM, 0.002, mode="blended", validity=lambda q: True)
    assert free.duration < phase.duration - 0.05
    assert_within_limits(free)
    assert np.array_equal(free.q[0], wp[0]) and np.array_equal(free.q[-1], wp[-1])
    assert on_polyline_distance(free.q, wp).max() > 1e-4  # it did leave the validated lines
    # a tube of 1 cm (joint space) around the validated path: every sample of the result is inside it
    tube = lambda q: on_polyline_distance(q[None], wp)[0] <= 0.01  # noqa: E731
    tubed = time_parameterize(wp, LIM, 0.002, mode="blended", validity=tube)
    assert on_polyline_distance(tubed.q, wp).max() <= 0.01
    assert tubed.duration <= phase.duration + 1e-9
    assert_within_limits(tubed)
    # only the validated lines are valid: every edge falls back to rest-to-rest = phase mode
    strict = time_parameterize(wp, LIM, 0.002, mode="blended", validity=lambda q: on_polyline_distance(q[None], wp)[0] < 1e-9)
    np.testing.assert_allclose(strict.q, phase.q, atol=1e-12)


def test_json_round_trip_and_concatenate(tmp_path):
    wp = _bent_path()
    a = time_parameterize(wp[:2], LIM, 0.002, name="approach")
    b = time_parameterize(wp[1:], LIM, 0.002, name="lift")
    both = concatenate([("approach", a), ("lift", b)])
    assert len(both) == len(a) + len(b) - 1
    assert both.phase_at(0) == "approach" and both.phase_at(len(both) - 1) == "lift"
    path = tmp_path / "traj.json"
    both.to_json(path)
    back = JointTrajectory.from_json(path)
    np.testing.assert_array_equal(back.q, both.q)
    np.testing.assert_array_equal(back.qdd, both.qdd)
    assert back.phases == both.phases and back.dt == both.dt


@pytest.mark.parametrize(
    "path, kwargs, msg",
    [
        (np.full((2, 6), np.nan), {}, "NaN"),
        (np.zeros((3, 5)), {}, "shape"),
        (np.array([[0, 0.5, -0.5, 0, 0, 0], [3.0, 0.5, -0.5, 0, 0, 0]]), {}, "outside"),
        (np.zeros((2, 6)), {"scale": 0.0}, "scale"),
        (np.zeros((2, 6)), {"mode": "blended"}, "validity"),
        (np.zeros((2, 6)), {"dt": -1.0}, "dt"),
    ],
)
def test_bad_input_is_a_clear_error(path, kwargs, msg):
    kw = {"dt": 0.002, **kwargs}
    with pytest.raises(TrajectoryError, match=msg):
        time_parameterize(path, LIM, **kw)


def test_single_point_and_robot_model_limits():
    from uncle_exec.robot import RobotModel

    lim = RobotModel.load().limits
    q = RobotModel.load().q_ready
    tr = time_parameterize(np.array([q, q]), lim, 0.002)
    assert len(tr) == 1 and np.array_equal(tr.q[0], q)
    tr = time_parameterize(np.array([q, q + 0.1]), lim, 0.002)
    assert_within_limits(tr, lim)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([0.002, 1 / 240]))
def test_blended_random_paths_stay_in_limits_and_tube(seed, dt):
    from uncle_exec.planning.trajectory import polyline_tube

    rng = np.random.default_rng(seed)
    step = rng.normal(0, 0.2, 6)
    wp = [rng.uniform(LIM.lower + 0.2, LIM.upper - 0.2)]
    for _ in range(int(rng.integers(2, 10))):
        wp.append(np.clip(wp[-1] + step + rng.normal(0, 0.05, 6), LIM.lower, LIM.upper))
    wp = np.array(wp)
    tr = time_parameterize(wp, LIM, dt, mode="blended", validity=polyline_tube(wp, 0.01))
    assert_within_limits(tr, LIM)
    assert np.array_equal(tr.q[0], wp[0]) and np.array_equal(tr.q[-1], wp[-1])
    assert on_polyline_distance(tr.q, wp).max() <= 0.01
    assert tr.duration <= time_parameterize(wp, LIM, dt).duration + 1e-9


def _drifting_path(seed: int) -> np.ndarray:
    """The blended property test's path for ``seed``: a drift with noise, 3-10 waypoints."""
    rng = np.random.default_rng(seed)
    step = rng.normal(0, 0.2, 6)
    wp = [rng.uniform(LIM.lower + 0.2, LIM.upper - 0.2)]
    for _ in range(int(rng.integers(2, 10))):
        wp.append(np.clip(wp[-1] + step + rng.normal(0, 0.05, 6), LIM.lower, LIM.upper))
    return np.array(wp)


def test_blended_seam_does_not_step_when_ruckig_stops_short():
    """The property test's case (seed 3931085737, 240 Hz): ruckig's first edge ends 2.9e-9 rad short of its waypoint
    on joint 5, the jerk is at its limit on both sides of the seam, and a step there read 100.032 rad/s³ in the
    third difference. The pieces now join exactly, so no sampled jerk exceeds the limit, not even by rounding."""
    from uncle_exec.planning import trajectory as T

    dt = 1 / 240
    wp = _drifting_path(3931085737)
    tr = time_parameterize(wp, LIM, dt, mode="blended", validity=T.polyline_tube(wp, 0.01))
    # the case still is what it was: the first edge's solve stops short by ~3e-9 rad on joint 5
    w = merge_collinear(wp)
    vel = T._waypoint_velocities(w, LIM, 0.6)
    raw = T._solve(w[0], w[1], vel[0], vel[1], T._margin(LIM), dt)
    assert 1e-9 < abs(raw.at_time(raw.duration)[0][4] - w[1][4]) < 1e-8
    jerk = np.abs(np.diff(tr.q, 3, axis=0)) / dt**3
    assert jerk.max() <= LIM.jerk[0]  # hard: no tolerance
    assert np.max(np.abs(np.diff(tr.q, 2, axis=0)) / dt**2) <= LIM.acceleration[0]
    assert np.max(np.abs(np.diff(tr.q, axis=0)) / dt) <= LIM.velocity[0]
    # the jerk is at its limit across the seam (sample 77 = the first edge's end): the case is tight, not slack
    seam = len(T._sample(raw, (w[0], vel[0]), (w[1], vel[1]), dt, LIM)[0]) - 1
    assert jerk[seam - 3 : seam + 1, 4].max() > 0.9999 * LIM.jerk[4]
    np.testing.assert_array_equal(tr.q[0], wp[0])
    np.testing.assert_array_equal(tr.q[-1], wp[-1])


@pytest.mark.parametrize("seed, dt", [(1724, 0.002), (3931085737, 1 / 240)])
def test_blended_cases_that_stepped_at_a_seam_stay_within_every_limit(seed, dt):
    """The largest seam overshoots found over 4,000 seeds of the property test's generator (101.6 rad/s³ at 500 Hz for
    seed 1724, 100.03 at 240 Hz for 3931085737), now within every limit with no tolerance."""
    from uncle_exec.planning.trajectory import polyline_tube

    wp = _drifting_path(seed)
    q = time_parameterize(wp, LIM, dt, mode="blended", validity=polyline_tube(wp, 0.01)).q
    assert np.all(np.abs(np.diff(q, 3, axis=0)) / dt**3 <= LIM.jerk)
    assert np.all(np.abs(np.diff(q, 2, axis=0)) / dt**2 <= LIM.acceleration)
    assert np.all(np.abs(np.diff(q, axis=0)) / dt <= LIM.velocity)


def test_end_correction_reaches_the_target_state_within_its_bound():
    """The quintic that takes out a piece's end error: zero with its first two derivatives at the start, exactly
    the error at the end, and its largest velocity / acceleration / jerk below the stated bound (checked on a
    fine grid and by finite differences of the corrected samples)."""
    from uncle_exec.planning.trajectory import _end_correction

    T_, err = 0.3, np.array([[2e-9, -1e-9], [3e-8, 0.0], [-1e-7, 5e-8]])
    tau = np.linspace(0.0, 1.0, 30001)
    c, cd, cdd, bound = _end_correction(T_, tau, err)
    np.testing.assert_allclose(np.stack([c[-1], cd[-1], cdd[-1]]), err, rtol=1e-12, atol=1e-20)
    assert not np.any(c[0]) and not np.any(cd[0]) and not np.any(cdd[0])
    dt = T_ / (len(tau) - 1)
    jerk = np.diff(cdd, axis=0) / dt
    assert np.all(np.abs(cd).max(axis=0) <= bound[0]) and np.all(np.abs(cdd).max(axis=0) <= bound[1])
    assert np.all(np.abs(jerk).max(axis=0) <= bound[2])
    # a position error alone: the bound is the exact maximum, 60·δ/T³ for the jerk (at both ends), 1.875·δ/T speed
    c, cd, cdd, bound = _end_correction(T_, tau, np.array([[1e-9], [0.0], [0.0]]))
    assert bound[2, 0] == pytest.approx(60e-9 / T_**3) and bound[0, 0] == pytest.approx(1.875e-9 / T_)
    assert np.abs(np.diff(cdd[:, 0]) / dt).max() == pytest.approx(bound[2, 0], rel=1e-3)
    assert np.abs(cd[:, 0]).max() == pytest.approx(bound[0, 0], rel=1e-6)
