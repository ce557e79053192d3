"""``uncle-exec bench trajectory`` and ``uncle-exec bench sim``.

* trajectory: time-parameterisation time per pick (all four segments of a planned centroid pick),
  phase mode and blended mode (tube 1e-3 rad), at the Z1's 0.002 s and the simulator's 1/240 s.
* sim: planned picks executed on the simulated arm with :func:`execute_pick` (transit, approach,
  close, lift, retreat); the real-time factor is simulated seconds per wall-clock second.
"""

from __future__ import annotations

import logging
import statistics
import time

import numpy as np

from ..console import emit, progress

log = logging.getLogger(__name__)


def register_bench(sub) -> None:
    p = sub.add_parser("trajectory", help="ruckig time-parameterisation time per planned pick")
    p.add_argument("--scenario", default="greenhouse")
    p.add_argument("--seeds", type=int, default=2, help="scene seeds 0 … N−1")
    p.add_argument("--repeat", type=int, default=5, help="timing repetitions per pick")
    p.add_argument("--max-picks", type=int, default=None, help="stop after this many planned picks")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=bench_trajectory)
    s = sub.add_parser("sim", help="simulated execution speed (real-time factor) of planned picks")
    s.add_argument("--scenario", default="greenhouse")
    s.add_argument("--seeds", type=int, default=1)
    s.add_argument("--max-picks", type=int, default=None, help="stop after this many planned picks")
    s.add_argument("--dense", choices=("blended", "phase"), default="blended",
                   help="how the dense approach/lift/retreat segments are time-parameterised")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=bench_sim)


def _planned_picks(scenario: str, seeds: int, max_picks: int | None = None):
    """(world, fid, plan, grasp) for every fruit of every seed the planner can pick (at most ``max_picks``)."""
    from ..planning.pick import PickPlan
    from ..world.scene import World
    from .demo import plan_centroid_pick

    out = []
    for seed in range(seeds):
        world = World.build(scenario, seed=seed)
        q0 = world.arm.get_q()
        for f in progress(world.fruits, f"planning picks (seed {seed})"):
            world.arm.set_q(q0)
            try:
                plan, grasp = plan_centroid_pick(world, f.fruit_id)
            except Exception as exc:  # another stage's bug must not end the benchmark: log it, go on
                log.warning("planning fruit %d (seed %d) raised %s: %s", f.fruit_id, seed, type(exc).__name__, exc)
                continue
            if isinstance(plan, PickPlan):
                out.append((world, f.fruit_id, plan, grasp))
            if max_picks is not None and len(out) >= max_picks:
                world.arm.set_q(q0)
                return out
        world.arm.set_q(q0)
    return out


def bench_trajectory(args) -> int:
    from ..robot import RobotModel
    from ..planning.trajectory import parameterize_dense, parameterize_segments

    limits = RobotModel.load().limits
    picks = _planned_picks(args.scenario, args.seeds, args.max_picks)
    rows, result = [], {"picks": len(picks), "modes": {}}
    for mode in ("phase", "blended"):
        for dt in (0.002, 1.0 / 240.0):
            times, durations, samples = [], [], []
            for _, _, plan, _ in picks:
                best = float("inf")
                for _ in range(max(1, args.repeat)):
                    t0 = time.perf_counter()
                    if mode == "phase":
                        trajs = [tr for _, tr in parameterize_segments(plan.segments, limits, dt)]
                    else:
                        trajs = [parameterize_dense(s.q, limits, dt, name=s.name) for s in plan.segments]
                    best = min(best, time.perf_counter() - t0)
                times.append(best)
                durations.append(sum(tr.duration for tr in trajs))
                samples.append(sum(len(tr) for tr in trajs))
            key = f"{mode}@{1 / dt:.0f}Hz"
            stats = {
                "median_ms": 1e3 * statistics.median(times) if times else None,
                "max_ms": 1e3 * max(times) if times else None,
                "motion_s": statistics.median(durations) if durations else None,
                "samples": statistics.median(samples) if samples else None,
            }
            result["modes"][key] = stats
            rows.append([key, len(picks), stats["median_ms"], stats["max_ms"], stats["motion_s"], stats["samples"]])
    emit(result, args.json, f"trajectory generation per pick ({args.scenario})",
         ["mode", "picks", "median ms", "max ms", "motion s (median)", "samples"], rows)
    return 0


def bench_sim(args) -> int:
    from .pick_runner import execute_pick
    from .pybullet_backend import PyBulletBackend

    picks = _planned_picks(args.scenario, args.seeds, args.max_picks)
    rows, runs = [], []
    for world, fid, plan, _ in progress(picks, "executing picks"):
        world.arm.set_q(plan.segments[0].q[0])
        b = PyBulletBackend(world, target_fruit_id=fid)
        sim0, wall0 = world.sim_time, time.perf_counter()
        res = execute_pick(b, plan, world.robot.limits, dense=args.dense)
        sim_s, wall_s = world.sim_time - sim0, time.perf_counter() - wall0
        b.gripper(world.robot.gripper_max_width)
        err = max((r.max_error for r in res.reports), default=0.0)
        kinds = sorted({e.kind for e in res.events})
        runs.append({"fruit": fid, "ok": res.ok, "sim_s": sim_s, "motion_s": res.motion_s, "wall_s": wall_s,
                     "rtf": sim_s / wall_s, "max_error_rad": err, "events": kinds})
        rows.append([fid, sim_s, res.motion_s, wall_s, sim_s / wall_s, err, ", ".join(kinds) or "-"])
    rtf = [r["rtf"] for r in runs]
    result = {"runs": runs, "median_rtf": statistics.median(rtf) if rtf else None, "dense": args.dense,
              "physics_hz": None if not picks else 1.0 / picks[0][0].scenario.physics.timestep}
    rows.append(["median", None, None, None, result["median_rtf"],
                 float(np.max([r["max_error_rad"] for r in runs])) if runs else None, ""])
    emit(result, args.json, f"simulated pick execution ({args.scenario}, {args.dense} dense segments)",
         ["fruit", "sim s", "motion s", "wall s", "real-time factor", "max err rad", "events"], rows)
    return 0
