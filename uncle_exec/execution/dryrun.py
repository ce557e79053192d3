"""Run a whole trajectory through the safety layer without any arm (``--dry-run``).

The virtual arm follows every sent command exactly and starts at the trajectory's first sample, so
what is reported is the stream itself: which samples break which limit, and (clamp mode) how much
had to be clamped.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from ..planning.trajectory import JointLimitsLike, JointTrajectory
from .safety import Mode, SafetyAbort, SafetyConfig, SafetyLayer, Violation
from .types import ExecutionReport


def dry_run(
    traj: JointTrajectory,
    limits: JointLimitsLike,
    config: SafetyConfig | None = None,
    fk: Callable[[np.ndarray], np.ndarray] | None = None,
    phase: str = "",
) -> tuple[ExecutionReport, list[Violation]]:
    """Check ``traj`` offline and stream it cycle by cycle through a :class:`SafetyLayer` at its own
    ``dt``. Returns the report (``ok`` False when the layer refused or aborted) and every violation."""
    wall0 = time.perf_counter()
    layer = SafetyLayer(limits, traj.dt, config, fk)
    violations = layer.check_trajectory(traj, q_start=traj.q[0])
    layer.reset(traj.q[0], 0.0)
    sent = traj.q[0].copy()
    max_dev = np.zeros(6)
    ok, reason, n = True, "done", 0
    try:
        for k in range(len(traj)):
            t = k * traj.dt
            layer.submit(traj.q[k], traj.qd[k], t)
            cmd = layer.command(t, sent)
            sent = cmd.q
            n += 1
            max_dev = np.maximum(max_dev, np.abs(cmd.q - traj.q[k]))
            if cmd.mode in (Mode.DAMPED, Mode.ESTOP):
                ok, reason = False, layer.reason
                break
    except SafetyAbort as exc:
        ok, reason = False, f"safety abort ({exc})"
    if ok and layer.stats.clamped:
        reason = f"done with {layer.stats.clamped} clamped commands"
    rep = ExecutionReport(ok=ok, reason=reason, phase=phase, n_commands=n, duration=n * traj.dt,
                          max_tracking_error=max_dev, wall_time=time.perf_counter() - wall0, clamped=layer.stats.clamped)
    return rep, violations
