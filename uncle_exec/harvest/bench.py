"""``uncle-exec bench harvest``: wall time of a full simulated harvest and each stage's share."""

from __future__ import annotations

import argparse
import platform
import statistics
import time

from ..console import emit, progress


def register_bench(bench_sub) -> None:
    p = bench_sub.add_parser("harvest", help="wall time of the default harvest, with each stage's share")
    p.add_argument("--scenario", default="greenhouse")
    p.add_argument("--method", default="uncle-grasp")
    p.add_argument("--profile", default="fruit_aware")
    p.add_argument("--repeats", type=int, default=3, help="harvests (seeds seed … seed+repeats−1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench_harvest)
    from .pick_curves import register_bench as register_pick_curves

    register_pick_curves(bench_sub)
    from .hit_curves import register_bench as register_hit_curves

    register_hit_curves(bench_sub)


def cmd_bench_harvest(args: argparse.Namespace) -> int:
    from ..grasping.completion.model import CompletionModel
    from .loop import HarvestSettings, run_harvest

    model = CompletionModel.load()
    walls, robot, harvested, fruit = [], [], 0, 0
    stages: dict[str, float] = {}
    for i in progress(range(args.repeats), "bench harvest", enabled=not args.json):
        t0 = time.perf_counter()
        res = run_harvest(args.scenario, HarvestSettings(method=args.method, profile=args.profile),
                          seed=args.seed + i, completion_model=model)
        walls.append(time.perf_counter() - t0)
        robot.append(res.summary.robot_time_s)
        harvested += res.summary.n_success
        fruit += res.summary.n_fruit
        for k, v in res.summary.stage_seconds.items():
            if "." not in k:
                stages[k] = stages.get(k, 0.0) + v
    total_stage = sum(stages.values()) or 1.0
    result = {
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(), "python": platform.python_version(),
        "scenario": args.scenario, "method": args.method, "profile": args.profile, "repeats": args.repeats,
        "wall_s_median": statistics.median(walls), "wall_s": walls, "robot_time_s_median": statistics.median(robot),
        "harvested": harvested, "fruit": fruit,
        "stage_share": {k: v / total_stage for k, v in sorted(stages.items(), key=lambda kv: -kv[1])},
        "stage_seconds_per_harvest": {k: v / args.repeats for k, v in stages.items()},
    }
    rows = [["wall time per harvest (median, s)", result["wall_s_median"]],
            ["robot time per harvest (median, s)", result["robot_time_s_median"]],
            ["harvested / fruit", f"{harvested} / {fruit}"]]
    rows += [[f"share: {k}", f"{100 * v:.1f} % ({result['stage_seconds_per_harvest'][k]:.2f} s)"]
             for k, v in result["stage_share"].items()]
    emit(result, args.json, f"bench harvest: {args.scenario}, {args.method} + {args.profile}", ["metric", "value"], rows)
    return 0
