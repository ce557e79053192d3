"""Execute a planned pick on any backend: transit, approach, close the jaws, lift, retreat.

Each segment is time-parameterised at the backend's period and executed as its own phase (the
jaws act between approach and lift, at rest). Dense Cartesian segments (approach, lift, retreat:
IK every few mm) are blended inside a 1e-3 rad tube around the planned path by default, so the arm
does not stop at every point; ``dense="phase"`` keeps every edge exactly on the planned lines.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any, Literal

from ..planning.trajectory import JointLimitsLike, TrajectoryError, parameterize_dense, time_parameterize
from .types import ArmBackend, ContactEvent, ExecutionReport, GripperResult

log = logging.getLogger(__name__)

DENSE_SEGMENTS = ("approach", "lift", "retreat")


@dataclass
class PickExecution:
    """Outcome of :func:`execute_pick`: ``ok`` (every phase ran to its end), ``reason`` of the first
    failure, per-phase reports, the gripper result and every event seen."""

    ok: bool
    reason: str
    reports: list[ExecutionReport] = field(default_factory=list)
    grip: GripperResult | None = None
    events: list[ContactEvent] = field(default_factory=list)
    motion_s: float = 0.0


def execute_pick(
    backend: ArmBackend,
    plan: Any,
    limits: JointLimitsLike,
    grip_width: float = 0.0,
    grip_force: float | None = None,
    scale: float = 1.0,
    dense: Literal["blended", "phase"] = "blended",
    tube: float = 1e-3,
) -> PickExecution:
    """Run ``plan.segments`` (``PathSegment(name, q (n, 6))``) in order on ``backend``; close the
    jaws to ``grip_width`` [m] with ``grip_force`` [N] (default 10 N, the jaw's nominal force)
    after the approach. Never raises for a bad
    plan: a segment that cannot be time-parameterised is a failed result with the reason."""
    out = PickExecution(True, "done")
    n_events = len(backend.events())
    for seg in plan.segments:
        try:
            if dense == "blended" and seg.name in DENSE_SEGMENTS and len(seg.q) > 2:
                traj = parameterize_dense(seg.q, limits, backend.dt, scale=scale, tube=tube, name=seg.name)
            else:
                traj = time_parameterize(seg.q, limits, backend.dt, scale=scale, name=seg.name)
        except TrajectoryError as exc:
            out.ok, out.reason = False, f"{seg.name}: {exc}"
            break
        rep = backend.execute(traj, seg.name)
        out.reports.append(rep)
        out.motion_s += rep.duration
        if not rep.ok:
            out.ok, out.reason = False, f"{seg.name}: {rep.reason}"
            break
        if seg.name == "approach":
            out.grip = backend.gripper(grip_width, 10.0 if grip_force is None else grip_force)
    out.events = backend.events()[n_events:]
    return out
