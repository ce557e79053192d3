"""The separation step of a harvest attempt: push the blocking neighbour aside, then the loop looks again.

When a pick cannot be planned even with compliant neighbours and the profile has a ``separation`` move
(:mod:`uncle_exec.planning.separation`), the attempt executes that push with the closed gripper, lets the
plant settle and ends as its own record (outcome ``separated``, the numbers under
``execution["separation"]``: the gap before and after, the pushed neighbour's peak displacement and contact force
during the push and where it came to rest); the loop then perceives, decides and plans the same fruit again, once.
World frame, m, s.
"""

from __future__ import annotations

import logging
import time
from dataclasses import replace

import numpy as np

from .settle import SETTLE, hold_until_still

log = logging.getLogger(__name__)

def separate(h, fid: int, grasp, scene, failure, rec) -> bool:
    """Plan and execute the push for fruit ``fid`` after ``failure``; True when the push was executed (the
    record then holds it), False when none applies or none could be planned (``rec.execution["separation"]``
    says why)."""
    from ..planning import PlanFailure
    from ..planning.separation import SEPARATION_STAGES, plan_separation
    from ..planning.trajectory import TrajectoryError, parameterize_segments
    from .contact_log import NeighbourTracker

    prof = h.profile
    if prof.separation is None or failure.stage not in SEPARATION_STAGES or fid in h.separated:
        return False
    h.separated.add(fid)
    world, backend, robot = h.world, h.backend, h.world.robot
    t0 = time.perf_counter()
    sep = plan_separation(scene, fid, grasp, failure, prof)
    info: dict = {"planning_s": time.perf_counter() - t0, "after": str(failure)}
    if isinstance(sep, PlanFailure):
        info.update(status="failed", reason=str(sep))
        rec.execution["separation"] = info
        log.info("fruit %d: no separation move (%s)", fid, sep)
        return False
    info.update(status="ok", **sep.as_dict())
    dt = float(world.scenario.physics.timestep)
    try:
        trajs = parameterize_segments(sep.segments, robot.limits, dt)
    except TrajectoryError as exc:
        info.update(status="failed", reason=f"trajectory: {exc}")
        rec.execution["separation"] = info
        return False
    before = {f.fruit_id: _centre(world, f.fruit_id) for f in world.fruits if world.fruit_attached(f.fruit_id)}
    gap0 = _gap(world, fid, sep.neighbour)
    backend.target_fruit_id = fid
    backend.gripper(0.0)
    ok = True
    with NeighbourTracker(world, fid) as tracker:  # how far the push moved each neighbour while it lasted
        backend.step_observers.append(tracker.on_step)
        for name, traj in trajs:
            report = backend.execute(traj, phase=name)
            ok = ok and report.ok
        backend.stop(float(prof.separation.settle))
        backend.step_observers.remove(tracker.on_step)
    events = list(backend.monitor.events)
    info["settle"] = hold_until_still(h, h._gone(fid), replace(SETTLE, hold_s=0.0))  # perceive again once still
    backend.target_fruit_id = None
    peak = {m["fruit_id"]: m for m in tracker.measured()}
    moved = {k: float(np.linalg.norm(_centre(world, k) - c)) for k, c in before.items() if world.fruit_attached(k)}
    info.update(executed=bool(ok), gap_before_m=gap0, gap_after_m=_gap(world, fid, sep.neighbour),
                neighbour_moved_m=moved.get(sep.neighbour, 0.0), target_moved_m=moved.get(fid, 0.0),
                neighbour_peak_m=float(peak.get(sep.neighbour, {}).get("displacement_any_m", 0.0)),
                neighbour_force_n=float(peak.get(sep.neighbour, {}).get("force_n", 0.0)),
                knocked_off=sorted({int(e.fruit_id) for e in events if e.kind == "knocked_off"}),
                neighbour_damage=sorted({int(e.fruit_id) for e in events if e.kind == "neighbour_damage"}))
    rec.execution["separation"] = info
    rec.obstacle_hits = sorted({int(e.fruit_id) for e in events if e.kind == "obstacle_hit" and e.fruit_id is not None})
    rec.knocked_off, rec.neighbour_damage = info["knocked_off"], info["neighbour_damage"]
    for e in events:
        rec.events[e.kind] = rec.events.get(e.kind, 0) + 1
    rec.outcome = "separated"
    rec.reason = (f"pushed fruit {sep.neighbour} {sep.push * 1000:.0f} mm aside ({failure}); gap "
                  f"{gap0 * 1000:.1f} → {info['gap_after_m'] * 1000:.1f} mm after {prof.separation.settle:.1f} s")
    log.info("fruit %d: %s", fid, rec.reason)
    return True


def _centre(world, fid: int) -> np.ndarray:
    T = world.fruit_pose(fid)
    return T[:3, :3] @ world.fruits[fid].shape.centroid() + T[:3, 3]


def _gap(world, a: int, b: int) -> float:
    """Surface gap [m] between fruit ``a`` and ``b``: centre distance minus both largest radii (a lower bound
    of the true gap; compared before and after, the same bound)."""
    d = float(np.linalg.norm(_centre(world, a) - _centre(world, b)))
    return d - world.fruits[a].shape.max_radius - world.fruits[b].shape.max_radius
