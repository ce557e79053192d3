"""``uncle-exec plan SCENARIO --fruit N --profile P``: plan one pick in a scenario and draw it."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..console import emit
from ..errors import UserError

log = logging.getLogger(__name__)


def register(sub) -> None:
    p = sub.add_parser("plan", help="plan one pick (IK, fruit-aware collision world, OMPL) and draw the path")
    p.add_argument("scenario", nargs="?", default="greenhouse", help="scenario name or YAML path (default: greenhouse)")
    p.add_argument("--fruit", type=int, default=0, help="target fruit id (default 0)")
    p.add_argument("--profile", default="fruit_aware", help="planner profile name or YAML path (default fruit_aware)")
    p.add_argument("--seed", type=int, default=None, help="override the scenario's seed")
    p.add_argument("--pitch", type=float, default=0.35, help="centroid-grasp approach tilt below horizontal [rad]")
    p.add_argument("--out", type=Path, default=Path("plan.png"), help="picture of the path (default plan.png)")
    p.add_argument("--no-render", action="store_true", help="skip the picture")
    p.add_argument("--recheck", action="store_true", help="re-check the path densely with PyBullet (1 mm TCP steps)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..world.scene import World
    from .pick import PlanFailure, plan_pick
    from .profile import load_profile
    from .world_scene import body_labels, centroid_grasp, fruit_centre, scene_from_world

    profile = load_profile(args.profile)
    world = World.build(args.scenario, seed=args.seed)
    try:
        if not 0 <= args.fruit < len(world.fruits):
            raise UserError(f"--fruit {args.fruit}: the scenario has fruit 0 … {len(world.fruits) - 1}")
        fid = args.fruit
        scene = scene_from_world(world, profile, np.random.default_rng(world.seed), q_start=world.robot.q_ready)
        grasp = centroid_grasp(fruit_centre(world, fid), world.T_world_base,
                               width=2.0 * world.fruits[fid].shape.max_radius, pitch=args.pitch)
        plan = plan_pick(scene, fid, grasp, profile)
        result: dict = {"scenario": world.scenario.name, "seed": world.seed, "fruit": fid, "profile": profile.name}
        if isinstance(plan, PlanFailure):
            result.update(ok=False, stage=plan.stage, reason=plan.reason, detail=plan.detail,
                          timings_ms={k: v * 1000 for k, v in plan.timings.items()}, checks=plan.checks)
            rows = [["result", "failed"], ["stage", plan.stage], ["reason", plan.reason], ["detail", plan.detail]]
        else:
            result.update(ok=True, method=plan.method, checks=plan.checks, narrow_checks=plan.narrow,
                          finger_width=plan.finger_width,
                          timings_ms={k: v * 1000 for k, v in plan.timings.items()},
                          segments={s.name: {"waypoints": len(s.q), "q": s.q} for s in plan.segments})
            rows = [["result", "planned"], ["transit", plan.method], ["states checked", plan.checks]]
            rows += [[f"{s.name} waypoints", len(s.q)] for s in plan.segments]
            rows += [[f"time {k} (ms)", v * 1000] for k, v in plan.timings.items()]
            if args.recheck:
                from .verify import recheck_plan

                bodies = body_labels(world, tuple(profile.obstacles))
                bodies.pop(f"peduncle_{fid}", None)
                rep = recheck_plan(world.robot, world.arm, plan, bodies, target=f"fruit_{fid}")
                result["recheck"] = {"states": rep.states, "contacts": [c.__dict__ for c in rep.contacts[:20]]}
                rows += [["recheck states", rep.states], ["recheck contacts", len(rep.contacts)]]
            if not args.no_render:
                from .render import render_plan

                world.arm.set_q(plan.q_grasp)
                world.arm.set_finger_width(plan.finger_width)
                out = render_plan(world, world.robot, plan.segments, scene.obstacles, args.out,
                                  f"{world.scenario.name} seed {world.seed}, fruit {fid}, {profile.name}", fid)
                result["picture"] = str(out)
                rows.append(["picture", str(out)])
        emit(result, args.json, f"plan: fruit {fid} with {profile.name}", ["quantity", "value"], rows)
        return 0 if result["ok"] else 1
    finally:
        world.close()
