"""Jerk-limited joint trajectories from planned joint paths (ruckig, segment by segment).

A planned path is a polyline in joint space, every straight edge of which the planner checked for
collisions. :func:`time_parameterize` turns it into a :class:`JointTrajectory` sampled at a
backend's control period ``dt``:

* ``mode="phase"`` (default): every edge is one rest-to-rest ruckig solve with phase
  synchronisation, so all joints start, accelerate and stop together and the arm stays on the
  straight joint-space line the planner validated (to floating-point precision).
* ``mode="blended"``: interior waypoints get non-zero velocities, which is faster but leaves the
  validated lines. Every sampled state is re-checked with the ``validity`` callback (and the
  position limits); an edge that fails falls back to rest at both of its ends, until every edge
  passes (all-rest is the phase-synchronised trajectory).

The community ruckig cannot do intermediate waypoints offline (it calls a cloud service), so they
are never enabled: every solve is state to state. Collinear waypoints (dense interpolated paths)
are merged first, so a path of many close points does not stop at each of them.

Units: rad, rad/s, rad/s², rad/s³, s. Arrays are ``(T, 6)`` for T samples of the 6 arm joints.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np
from ruckig import DurationDiscretization, InputParameter, Result, Ruckig, RuckigError, Synchronization, Trajectory

log = logging.getLogger(__name__)

DOF = 6


class TrajectoryError(ValueError):
    """A path or limit set that cannot be time-parameterised (the message says why)."""


class JointLimitsLike(Protocol):
    """Anything with the five ``(6,)`` limit arrays of :class:`uncle_exec.robot.JointLimits`."""

    lower: Any
    upper: Any
    velocity: Any
    acceleration: Any
    jerk: Any


@dataclass(frozen=True)
class ArrayLimits:
    """Joint limits as plain arrays (rad, rad/s, rad/s², rad/s³), each ``(6,)``."""

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray


def z1_limits(acceleration: float = 10.0, jerk: float = 100.0) -> ArrayLimits:
    """The Z1 limits of the example-robot-data URDF (position, |q̇| ≤ 3.1415 rad/s).

    The URDF gives no acceleration or jerk limit: 10 rad/s² and 100 rad/s³ (defaults) are a
    conservative choice for the 4 kg arm with 30/60 N·m motors (the controller's own MoveJ moves are
    slower); a robot model or scenario can pass its own.
    """
    d = math.pi / 180.0
    return ArrayLimits(
        lower=np.array([-150, 0, -165, -87, -77, -160], float) * d,
        upper=np.array([150, 170, 0, 87, 77, 160], float) * d,
        velocity=np.full(DOF, 3.1415),
        acceleration=np.full(DOF, float(acceleration)),
        jerk=np.full(DOF, float(jerk)),
    )


def as_limits(limits: JointLimitsLike) -> ArrayLimits:
    """Copy any limits object into validated float arrays; raise :class:`TrajectoryError` if malformed."""
    arrs = {}
    for name in ("lower", "upper", "velocity", "acceleration", "jerk"):
        a = np.asarray(getattr(limits, name), dtype=float).reshape(-1)
        if a.shape != (DOF,) or not np.all(np.isfinite(a)):
            raise TrajectoryError(f"limits.{name} must be 6 finite numbers, got {a.tolist()}")
        arrs[name] = a
    if np.any(arrs["lower"] > arrs["upper"]):
        raise TrajectoryError("limits.lower must not exceed limits.upper")
    for name in ("velocity", "acceleration", "jerk"):
        if np.any(arrs[name] <= 0):
            raise TrajectoryError(f"limits.{name} must be positive")
    return ArrayLimits(**arrs)


def scaled_limits(limits: JointLimitsLike, scale: float) -> ArrayLimits:
    """Uniform time scaling: velocity × s, acceleration × s², jerk × s³ (so a move takes ≈ 1/s as long)."""
    lim = as_limits(limits)
    if not (0.0 < scale <= 1.0):
        raise TrajectoryError(f"scale must be in (0, 1], got {scale}")
    return ArrayLimits(lim.lower, lim.upper, lim.velocity * scale, lim.acceleration * scale**2, lim.jerk * scale**3)


@dataclass(frozen=True)
class PhaseSpan:
    """Samples ``start … stop`` (inclusive) of a trajectory belong to the path segment ``name``."""

    name: str
    start: int
    stop: int


@dataclass
class JointTrajectory:
    """A joint trajectory sampled every ``dt`` seconds.

    Attributes:
        t: ``(T,)`` s, ``t[k] = k·dt``.
        q, qd, qdd: ``(T, 6)`` rad, rad/s, rad/s²; ``q[0]`` and ``q[-1]`` are the path's ends exactly.
        dt: the control period the samples are for [s].
        phases: which samples belong to which path segment (``PhaseSpan``), may be empty.
        waypoints: ``(W, 6)`` the (merged) waypoints the trajectory passes through at rest or blended.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    dt: float
    phases: list[PhaseSpan] = field(default_factory=list)
    waypoints: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, float).reshape(-1)
        n = len(self.t)
        for name in ("q", "qd", "qdd"):
            a = np.asarray(getattr(self, name), float)
            if a.shape != (n, DOF):
                raise TrajectoryError(f"trajectory {name} must have shape ({n}, 6), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise TrajectoryError(f"trajectory {name} contains NaN or inf")
            setattr(self, name, a)
        if n == 0:
            raise TrajectoryError("a trajectory needs at least one sample")
        if not (self.dt > 0 and math.isfinite(self.dt)):
            raise TrajectoryError(f"trajectory dt must be positive, got {self.dt}")
        if self.waypoints is not None:
            self.waypoints = np.asarray(self.waypoints, float).reshape(-1, DOF)

    @property
    def duration(self) -> float:
        """Time of the last sample [s]."""
        return float(self.t[-1])

    def __len__(self) -> int:
        return len(self.t)

    def phase_at(self, k: int) -> str:
        """Name of the segment sample ``k`` belongs to ('' when none)."""
        for span in self.phases:
            if span.start <= k <= span.stop:
                return span.name
        return ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "dt": self.dt,
            "t": self.t.tolist(),
            "q": self.q.tolist(),
            "qd": self.qd.tolist(),
            "qdd": self.qdd.tolist(),
            "phases": [{"name": p.name, "start": p.start, "stop": p.stop} for p in self.phases],
            "waypoints": None if self.waypoints is None else self.waypoints.tolist(),
        }

    def to_json(self, path: str | Path | None = None) -> str:
        """Serialise (full float precision); also write it to ``path`` when given."""
        text = json.dumps(self.to_dict())
        if path is not None:
            Path(path).write_text(text)
        return text

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> JointTrajectory:
        try:
            return cls(
                t=np.asarray(data["t"], float),
                q=np.asarray(data["q"], float),
                qd=np.asarray(data["qd"], float),
                qdd=np.asarray(data["qdd"], float),
                dt=float(data["dt"]),
                phases=[PhaseSpan(str(p["name"]), int(p["start"]), int(p["stop"])) for p in data.get("phases", [])],
                waypoints=None if data.get("waypoints") is None else np.asarray(data["waypoints"], float),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise TrajectoryError(f"not a joint trajectory: {exc}") from None

    @classmethod
    def from_json(cls, text_or_path: str | Path) -> JointTrajectory:
        """Read from a JSON string or a file path."""
        text = str(text_or_path)
        if not text.lstrip().startswith("{"):
            p = Path(text)
            if not p.is_file():
                raise TrajectoryError(f"{p}: file not found")
            text = p.read_text()
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise TrajectoryError(f"not valid JSON: {exc}") from None
        if not isinstance(data, dict):
            raise TrajectoryError("a trajectory JSON must be an object")
        return cls.from_dict(data)


def concatenate(parts: Sequence[tuple[str, JointTrajectory]]) -> JointTrajectory:
    """Join trajectories that meet at rest (``parts[i]`` ends where ``parts[i+1]`` starts) into one."""
    if not parts:
        raise TrajectoryError("nothing to concatenate")
    dt = parts[0][1].dt
    qs, qds, qdds, phases, wps = [], [], [], [], []
    offset = 0
    for i, (name, tr) in enumerate(parts):
        if abs(tr.dt - dt) > 1e-12:
            raise TrajectoryError("all parts must share one dt")
        first = 0 if i == 0 else 1
        if i > 0 and np.max(np.abs(tr.q[0] - qs[-1][-1])) > 1e-9:
            raise TrajectoryError(f"part {name!r} does not start where the previous one ends")
        qs.append(tr.q[first:])
        qds.append(tr.qd[first:])
        qdds.append(tr.qdd[first:])
        start = offset if i == 0 else offset - 1
        offset += len(tr) - first
        phases.append(PhaseSpan(name, max(start, 0), offset - 1))
        if tr.waypoints is not None:
            wps.append(tr.waypoints if i == 0 else tr.waypoints[1:])
    q = np.concatenate(qs)
    return JointTrajectory(
        t=np.arange(len(q)) * dt,
        q=q,
        qd=np.concatenate(qds),
        qdd=np.concatenate(qdds),
        dt=dt,
        phases=phases,
        waypoints=np.concatenate(wps) if wps else None,
    )


def merge_collinear(path: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """Drop waypoints that lie on the straight line between their kept neighbours.

    Greedy: from an anchor, extend the edge as far as every skipped point stays within ``tol`` [rad]
    (Euclidean, joint space) of the new edge and the motion does not reverse. Duplicate points go too.
    The result passes through ``path[0]`` and ``path[-1]`` exactly and is a subset of ``path``.
    """
    path = np.asarray(path, float)
    keep = [0]
    n = len(path)
    i = 0
    while i < n - 1:
        j = i + 1
        while j + 1 < n:
            a, b = path[i], path[j + 1]
            seg = b - a
            L2 = float(seg @ seg)
            mids = path[i + 1 : j + 1]
            if L2 <= 0.0:  # back at the anchor: merge only if nothing moved in between
                if np.all(np.linalg.norm(mids - a, axis=1) <= tol):
                    j += 1
                    continue
                break
            s = (mids - a) @ seg / L2
            dev = np.linalg.norm(mids - a - np.outer(s, seg), axis=1)
            if np.all(dev <= tol) and np.all(np.diff(np.concatenate(([0.0], s, [1.0]))) >= -1e-12):
                j += 1
            else:
                break
        if np.linalg.norm(path[j] - path[keep[-1]]) > 0.0 or j == n - 1:
            keep.append(j)
        i = j
    out = path[keep]
    # a zero-length last edge (path ends on a duplicate) collapses
    if len(out) >= 2 and np.linalg.norm(out[-1] - out[-2]) == 0.0:
        out = np.delete(out, -2, axis=0)
    return out


def _validate_path(path: Any, lim: ArrayLimits, tol: float = 1e-9) -> np.ndarray:
    q = np.asarray(path, dtype=float)
    if q.ndim != 2 or q.shape[1] != DOF or len(q) < 1:
        raise TrajectoryError(f"path must have shape (n, 6) with n ≥ 1, got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise TrajectoryError("path contains NaN or inf")
    bad = (q < lim.lower - tol) | (q > lim.upper + tol)
    if np.any(bad):
        k, j = np.argwhere(bad)[0]
        raise TrajectoryError(
            f"waypoint {k} joint {j + 1} = {q[k, j]:.4f} rad is outside [{lim.lower[j]:.4f}, {lim.upper[j]:.4f}]"
        )
    return np.clip(q, lim.lower, lim.upper)


def _solve(
    q0: np.ndarray, q1: np.ndarray, v0: np.ndarray, v1: np.ndarray, lim: ArrayLimits, dt: float, phase: bool
) -> Trajectory:
    inp = InputParameter(DOF)
    inp.current_position = q0.tolist()
    inp.current_velocity = v0.tolist()
    inp.current_acceleration = [0.0] * DOF
    inp.target_position = q1.tolist()
    inp.target_velocity = v1.tolist()
    inp.target_acceleration = [0.0] * DOF
    inp.max_velocity = lim.velocity.tolist()
    inp.max_acceleration = lim.acceleration.tolist()
    inp.max_jerk = lim.jerk.tolist()
    inp.synchronization = Synchronization.Phase if phase else Synchronization.Time
    inp.duration_discretization = DurationDiscretization.Discrete  # duration = whole number of cycles
    traj = Trajectory(DOF)
    try:
        res = Ruckig(DOF, dt).calculate(inp, traj)
    except RuckigError as exc:
        raise TrajectoryError(f"ruckig rejected the segment: {exc}") from None
    if res not in (Result.Working, Result.Finished):
        raise TrajectoryError(f"ruckig could not solve the segment ({res})")
    return traj


def _sample(traj: Trajectory, q0: np.ndarray, q1: np.ndarray, dt: float) -> tuple[np.ndarray, ...]:
    """Samples at 0, dt, …, duration (inclusive); the end points are set to the exact waypoints."""
    n = max(1, int(round(traj.duration / dt)))
    P = np.empty((n + 1, DOF))
    V = np.empty((n + 1, DOF))
    A = np.empty((n + 1, DOF))
    for k in range(n + 1):
        p, v, a = traj.at_time(min(k * dt, traj.duration))
        P[k], V[k], A[k] = p, v, a
    P[0], P[-1] = q0, q1
    return P, V, A


def _waypoint_velocities(wp: np.ndarray, lim: ArrayLimits, fraction: float) -> np.ndarray:
    """Heuristic blend velocities at interior waypoints (zero at both ends and at reversals).

    Direction: the mean of the unit in/out edge directions; speed: ``fraction`` of the largest
    speed along it within the joint velocity limits, and no more than a stop within the shorter
    neighbouring edge at the acceleration limit allows (v² ≤ a·d).
    """
    n = len(wp)
    v = np.zeros_like(wp)
    for i in range(1, n - 1):
        d_in, d_out = wp[i] - wp[i - 1], wp[i + 1] - wp[i]
        l_in, l_out = np.linalg.norm(d_in), np.linalg.norm(d_out)
        if l_in == 0 or l_out == 0:
            continue
        u_in, u_out = d_in / l_in, d_out / l_out
        if u_in @ u_out <= 0.0:
            continue
        u = u_in + u_out
        u /= np.linalg.norm(u)
        with np.errstate(divide="ignore"):
            s_v = np.min(np.where(np.abs(u) > 1e-12, lim.velocity / np.abs(u), np.inf))
            s_a = np.min(np.where(np.abs(u) > 1e-12, lim.acceleration / np.abs(u), np.inf))
        s = fraction * min(s_v, math.sqrt(s_a * min(l_in, l_out))) * float(u_in @ u_out)
        v[i] = s * u
    return v


def time_parameterize(
    path: Any,
    limits: JointLimitsLike,
    dt: float,
    scale: float = 1.0,
    mode: Literal["phase", "blended"] = "phase",
    validity: Callable[[np.ndarray], bool] | None = None,
    merge_tol: float = 1e-6,
    blend_fraction: float = 0.6,
    name: str = "motion",
) -> JointTrajectory:
    """Time-parameterise a joint path with ruckig, one state-to-state solve per edge.

    Args:
        path: ``(n, 6)`` joint waypoints [rad], inside the position limits.
        limits: joint limits (``lower/upper/velocity/acceleration/jerk``, each ``(6,)``).
        dt: control period of the backend [s] (0.002 for the Z1 SDK; the physics step in sim).
        scale: uniform slow-down in (0, 1] (velocity × s, acceleration × s², jerk × s³).
        mode: ``"phase"`` (rest at every waypoint, exact straight edges) or ``"blended"``.
        validity: ``validity(q (6,)) -> bool`` for blended mode; every sampled state of a blended edge
            is checked and an edge that fails falls back to rest-to-rest (required for blended mode).
        merge_tol: collinearity tolerance [rad] for merging waypoints first.
        blend_fraction: fraction of the admissible speed used at blended waypoints.
        name: segment name recorded in ``phases``.

    Returns:
        A :class:`JointTrajectory` with ``t[k] = k·dt`` that starts at ``path[0]`` and ends at
        ``path[-1]`` at rest, within every (scaled) limit.

    Raises:
        TrajectoryError: malformed path or limits, a waypoint outside the position limits, bad mode.
    """
    if not (isinstance(dt, (int, float)) and dt > 0 and math.isfinite(dt)):
        raise TrajectoryError(f"dt must be a positive number of seconds, got {dt}")
    lim = scaled_limits(limits, scale)
    q = _validate_path(path, lim)
    if mode not in ("phase", "blended"):
        raise TrajectoryError(f"mode must be 'phase' or 'blended', got {mode!r}")
    if mode == "blended" and validity is None:
        raise TrajectoryError("blended mode needs a validity callback to re-check the sampled trajectory")
    wp = merge_collinear(q, merge_tol)
    if len(wp) == 1:
        z = np.zeros((1, DOF))
        return JointTrajectory(np.zeros(1), wp.copy(), z, z.copy(), float(dt), [PhaseSpan(name, 0, 0)], wp.copy())
    n_edges = len(wp) - 1
    vel = np.zeros_like(wp) if mode == "phase" else _waypoint_velocities(wp, lim, blend_fraction)
    pieces: list[tuple[np.ndarray, np.ndarray, np.ndarray] | None] = [None] * n_edges

    def solve_edge(i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        at_rest = not np.any(vel[i]) and not np.any(vel[i + 1])
        tr = _solve(wp[i], wp[i + 1], vel[i], vel[i + 1], lim, dt, phase=at_rest)
        return _sample(tr, wp[i], wp[i + 1], dt)

    for i in range(n_edges):
        pieces[i] = solve_edge(i)
    if mode == "blended":
        for _ in range(n_edges + 1):
            failed = [i for i in range(n_edges) if _edge_invalid(pieces[i], vel[i], vel[i + 1], lim, validity)]
            if not failed:
                break
            log.debug("blended edges %s failed re-validation; resting at their ends", failed)
            redo: set[int] = set()
            for i in failed:
                vel[i] = 0.0
                vel[i + 1] = 0.0
                redo.update(k for k in (i - 1, i, i + 1) if 0 <= k < n_edges)
            for k in sorted(redo):
                pieces[k] = solve_edge(k)
    P = np.concatenate([pieces[0][0]] + [p[0][1:] for p in pieces[1:]])  # type: ignore[index]
    V = np.concatenate([pieces[0][1]] + [p[1][1:] for p in pieces[1:]])  # type: ignore[index]
    A = np.concatenate([pieces[0][2]] + [p[2][1:] for p in pieces[1:]])  # type: ignore[index]
    V[0] = V[-1] = 0.0
    A[0] = A[-1] = 0.0
    return JointTrajectory(np.arange(len(P)) * dt, P, V, A, float(dt), [PhaseSpan(name, 0, len(P) - 1)], wp)


def _edge_invalid(
    piece: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
    v0: np.ndarray,
    v1: np.ndarray,
    lim: ArrayLimits,
    validity: Callable[[np.ndarray], bool] | None,
) -> bool:
    if piece is None:
        return True
    if not np.any(v0) and not np.any(v1):
        return False  # rest-to-rest: on the validated line
    P = piece[0]
    if np.any(P < lim.lower - 1e-9) or np.any(P > lim.upper + 1e-9):
        return True
    return validity is not None and not all(bool(validity(p)) for p in P)


def polyline_tube(path: Any, radius: float) -> Callable[[np.ndarray], bool]:
    """A validity callback for blended mode: ``q`` (6,) is valid when it lies within ``radius``
    [rad] (Euclidean, joint space) of the polyline ``path`` (n, 6) the planner validated.

    With the Z1's reach (< 1 m) a joint-space deviation r moves the TCP by less than about r metres,
    so ``radius`` = 1e-3 keeps a blended trajectory within ~1 mm of the checked path.
    """
    wp = np.asarray(path, float).reshape(-1, DOF)
    a, d = wp[:-1], np.diff(wp, axis=0)
    L2 = np.einsum("ij,ij->i", d, d)
    keep = L2 > 0
    a, d, L2 = a[keep], d[keep], L2[keep]
    r = float(radius)

    def valid(q: np.ndarray) -> bool:
        q = np.asarray(q, float).reshape(DOF)
        if len(a) == 0:
            return bool(np.linalg.norm(q - wp[0]) <= r)
        s = np.clip(np.einsum("ij,ij->i", q - a, d) / L2, 0.0, 1.0)
        return bool(np.min(np.linalg.norm(q - a - s[:, None] * d, axis=1)) <= r)

    return valid


def parameterize_segments(
    segments: Sequence[Any],
    limits: JointLimitsLike,
    dt: float,
    scale: float = 1.0,
    **kwargs: Any,
) -> list[tuple[str, JointTrajectory]]:
    """Time-parameterise each planned segment (objects with ``.name`` and ``.q (n, 6)``, e.g. a
    ``PickPlan.segments`` list), in order; each starts and ends at rest."""
    out = []
    for seg in segments:
        name = str(getattr(seg, "name", "motion"))
        out.append((name, time_parameterize(seg.q, limits, dt, scale=scale, name=name, **kwargs)))
    return out


def parameterize_dense(path: Any, limits: JointLimitsLike, dt: float, scale: float = 1.0, tube: float = 1e-3,
                       name: str = "motion") -> JointTrajectory:
    """For densely sampled paths (Cartesian lines solved by IK every few mm): blended mode inside a
    ``tube`` [rad] around the validated polyline (:func:`polyline_tube`), so the arm does not stop
    at every point; edges whose blend leaves the tube rest at their ends."""
    return time_parameterize(path, limits, dt, scale=scale, mode="blended", validity=polyline_tube(path, tube), name=name)
