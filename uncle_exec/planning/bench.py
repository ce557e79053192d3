"""``uncle-exec bench plan``: pick-planning success and latency over the shipped scenarios, and the speed of
the collision checker (sphere broad phase + coal) against a coal-only check."""

from __future__ import annotations

import json
import logging
import time
from collections import Counter
from pathlib import Path

import numpy as np

from ..console import emit, progress
from .blas import blas_single_threaded

log = logging.getLogger(__name__)


def register_bench(sub) -> None:
    p = sub.add_parser("plan", help="pick planning over ≥100 queries: success, median/p95 time, checks/s")
    p.add_argument("--scenarios", nargs="+", default=["greenhouse", "dense_cluster"], help="scenario names or paths")
    p.add_argument("--seeds", type=int, default=8, help="layouts per scenario (seeds 0 … N−1, default 8)")
    p.add_argument("--profiles", nargs="+", default=["fruit_aware", "fruit_aware_strict", "naive"], help="planner profiles")
    p.add_argument("--pitches", type=float, nargs="+", default=[0.35], help="approach tilts [rad], one query each")
    p.add_argument("--recheck", action="store_true",
                   help="re-check every plan with PyBullet (1 mm TCP steps): neighbour-fruit hit rate")
    p.add_argument("--verdict-states", type=int, default=0,
                   help="also compare the checker's verdicts with a coal-only reference on this many random states "
                        "per scenario and context (0: skip)")
    p.add_argument("--fallback", action="store_true",
                   help="also plan every successful pick's transit again with OMPL alone (no straight line or detour)")
    p.add_argument("--fingerprints", type=Path, default=None,
                   help="write what every query returned (failure reason, or a digest of the plan) to this JSON file")
    p.add_argument("--reference", type=Path, default=None,
                   help="compare what every query returned with a --fingerprints file of another version")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=run)


@blas_single_threaded
def _checker_speed(world, scene, profile, n: int = 256, repeats: int = 20) -> dict:
    """States/s of the batched checker vs a per-state coal loop on the same configurations (same answers),
    with single-threaded BLAS like the planner's entry points."""
    import coal

    from .collision import CollisionWorld

    specs = [s for s in scene.obstacles if profile.models_kind(s.kind)]
    cw = CollisionWorld(world.robot, specs, world.T_world_base, profile.margin, profile.motion_resolution)
    rng = np.random.default_rng(0)
    r = world.robot
    lim = cw.limits  # the planning limits: states beyond them count as colliding, which coal alone cannot know
    Q = np.clip(r.q_ready + rng.normal(0, 0.4, (n, 6)), lim.lower, lim.upper)
    t0 = time.perf_counter()
    for _ in range(repeats):
        flags = cw.check_states(Q)
    batched = n * repeats / (time.perf_counter() - t0)
    single_n = 64
    t0 = time.perf_counter()
    for q in Q[:single_n]:
        cw.is_free(q)
    single = single_n / (time.perf_counter() - t0)
    # coal only: every moving primitive against every obstacle, one state at a time
    req = coal.CollisionRequest()
    req.security_margin = cw.eff_margin
    geo = cw.geo
    moving = [g for g in range(len(geo.names)) if geo.joint[g] > 0]
    coal_flags = []
    t0 = time.perf_counter()
    for q in Q[:single_n]:
        F = cw.kin.joint_frames(q[None])[0]
        hit = False
        for g in moving:
            T = F[geo.joint[g]] @ geo.placements[g]
            tg = coal.Transform3s(T[:3, :3], T[:3, 3])
            shape = r.geom_model.geometryObjects[g].geometry
            for ob in cw.obstacles:
                if coal.collide(shape, tg, ob.shape, ob.transform, req, coal.CollisionResult()):
                    hit = True
                    break
            if hit:
                break
        coal_flags.append(hit or r.self_collision(q))
    coal_rate = single_n / (time.perf_counter() - t0)
    agree = float(np.mean(np.array(coal_flags) == flags[:single_n]))
    return {"batched_states_per_s": batched, "single_state_per_s": single, "coal_only_states_per_s": coal_rate,
            "agreement_with_coal_only": agree, "colliding_fraction": float(flags.mean()), "obstacles": len(specs)}


def _recheck(world, plan, prof, fid: int, s: dict) -> None:
    """Count plans touching a neighbouring fruit, and plans touching any obstacle the profile models."""
    from .verify import recheck_plan
    from .world_scene import body_labels

    bodies = body_labels(world, ("static", "stem", "fruit"))
    bodies.pop(f"peduncle_{fid}", None)
    rep = recheck_plan(world.robot, world.arm, plan, bodies, target=f"fruit_{fid}")
    fruit_hit = any(c.body.startswith("fruit_") for c in rep.contacts)
    # static parts and stems are modelled by every profile; fruit only by fruit-aware ones
    modelled = any(prof.models_kind("fruit") or not c.body.startswith("fruit_") for c in rep.contacts)
    # hard: static parts and stems always; a neighbour unless the plan planned to push it (compliant)
    pushed = {f"fruit_{c.fruit_id}" for c in getattr(plan, "contacts", [])}
    hard = any(not c.body.startswith("fruit_") or (prof.models_kind("fruit") and c.body not in pushed)
               for c in rep.contacts)
    depth = max([-c.distance for c in rep.contacts if c.body in pushed], default=0.0)
    s["rechecked"] = s.get("rechecked", 0) + 1
    s["fruit_hits"] = s.get("fruit_hits", 0) + fruit_hit
    s["modelled_contacts"] = s.get("modelled_contacts", 0) + modelled
    s["hard_contacts"] = s.get("hard_contacts", 0) + hard
    s["max_push_depth_m"] = max(s.get("max_push_depth_m", 0.0), depth)


def _count_separation(scene, fid: int, grasp, failure, prof, s: dict, scenario: str) -> None:
    """For a refused pick of a profile with a separation move: is the push planned (the harvest loop would
    push, perceive again and plan again)? Counted per scenario; its planning CPU time apart from the pick's."""
    from .separation import SEPARATION_STAGES, plan_separation

    if getattr(prof, "separation", None) is None or failure.stage not in SEPARATION_STAGES:
        return
    c0 = time.process_time()
    sep = plan_separation(scene, fid, grasp, failure, prof)
    ok = not isinstance(sep, type(failure))
    by = s.setdefault("sep_by", {}).setdefault(scenario, [0, 0])
    by[1] += 1
    by[0] += ok
    s.setdefault("sep_cpu", []).append(time.process_time() - c0)


def run(args) -> int:
    from ..world.scene import World
    from .pick import PlanFailure, plan_pick
    from .profile import load_profile
    from .world_scene import centroid_grasp, fruit_centre, scene_from_world

    profiles = [load_profile(p) for p in args.profiles]
    jobs = [(sc, seed) for sc in args.scenarios for seed in range(args.seeds)]
    per = {p.name: {"t": [], "ok": 0, "n": 0, "states": 0, "reasons": Counter(), "methods": Counter()} for p in profiles}
    checker = None
    from ..errors import UserError
    from .checker_bench import StageTimes, compare_fingerprints, forced_fallback, plan_fingerprint, scene_checks

    reference = None
    if args.reference is not None:
        try:
            reference = json.loads(Path(args.reference).read_text())
        except (OSError, ValueError) as exc:
            raise UserError(f"--reference {args.reference}: cannot read a fingerprints file ({exc})") from None
    prints: dict[str, dict] = {}
    from .edge_checker import warm_up

    warm_up()  # compiled kernels loaded before the first timed query
    stages = {p.name: StageTimes() for p in profiles}
    verdicts: dict = {}
    fallback: dict = {p.name: [] for p in profiles}
    for sc, seed in progress(jobs, "planning"):
        world = World.build(sc, seed=seed)
        try:
            for prof in profiles:
                scene = scene_from_world(world, prof, np.random.default_rng(seed), q_start=world.robot.q_ready)
                if checker is None and prof.models_kind("fruit"):
                    checker = _checker_speed(world, scene, prof)
                if args.verdict_states > 0 and prof.models_kind("fruit") and sc not in verdicts:
                    verdicts[sc] = scene_checks(world, scene, prof, args.verdict_states, seed)
                for f in world.fruits:
                    for pitch in args.pitches:
                        g = centroid_grasp(fruit_centre(world, f.fruit_id), world.T_world_base,
                                           2.0 * f.shape.max_radius, pitch)
                        t0, c0 = time.perf_counter(), time.process_time()
                        plan = plan_pick(scene, f.fruit_id, g, prof)
                        dt = time.perf_counter() - t0
                        dc = time.process_time() - c0  # CPU seconds: what a loaded machine does not inflate
                        s = per[prof.name]
                        sc_ok = s.setdefault("by_scenario", {}).setdefault(world.scenario.name, [0, 0])
                        sc_ok[1] += 1
                        sc_ok[0] += not isinstance(plan, PlanFailure)
                        s["n"] += 1
                        s["t"].append(dt)
                        s.setdefault("t_by", {}).setdefault(world.scenario.name, []).append(dt)
                        s.setdefault("c_by", {}).setdefault(world.scenario.name, []).append(dc)
                        s["states"] += plan.checks
                        prints[f"{world.scenario.name}/{seed}/{prof.name}/{f.fruit_id}/{pitch:g}"] = plan_fingerprint(plan)
                        stages[prof.name].add(plan.timings, dt, getattr(plan, "method", None), dc)
                        if isinstance(plan, PlanFailure):
                            s["reasons"][f"{plan.stage}:{plan.reason}"] += 1
                            _count_separation(scene, f.fruit_id, g, plan, prof, s, world.scenario.name)
                        else:
                            s["ok"] += 1
                            s["methods"][plan.method] += 1
                            s["compliant"] = s.get("compliant", 0) + (getattr(plan, "neighbours", "") == "compliant")
                            if args.recheck:
                                _recheck(world, plan, prof, f.fruit_id, s)
                            if args.fallback:
                                fallback[prof.name].append(forced_fallback(scene, prof, f.fruit_id, g, plan))
        finally:
            world.close()
    rows, result = [], {"profiles": {}, "checker": checker, "scenarios": args.scenarios, "seeds": args.seeds}
    for name, s in per.items():
        t = np.array(s["t"]) if s["t"] else np.zeros(1)
        entry = {
            "queries": s["n"], "success_rate": s["ok"] / max(1, s["n"]), "median_ms": float(np.median(t) * 1000),
            "p95_ms": float(np.percentile(t, 95) * 1000), "max_ms": float(t.max() * 1000),
            "states_checked": s["states"], "states_per_s_overall": s["states"] / max(t.sum(), 1e-9),
            "transit_methods": dict(s["methods"]), "failures": dict(s["reasons"].most_common()),
            "rechecked": s.get("rechecked", 0),
            "neighbour_fruit_hit_rate": s.get("fruit_hits", 0) / max(1, s.get("rechecked", 0)),
            "plans_touching_a_modelled_obstacle": s.get("modelled_contacts", 0),
            "plans_touching_a_hard_obstacle": s.get("hard_contacts", 0),
            "max_planned_push_rechecked_m": s.get("max_push_depth_m", 0.0),
            "compliant_plans": s.get("compliant", 0),
            "success_by_scenario": {k: v[0] / max(1, v[1]) for k, v in s.get("by_scenario", {}).items()},
            "ms_by_scenario": {k: {"median": float(np.median(v) * 1000), "p95": float(np.percentile(v, 95) * 1000)}
                               for k, v in s.get("t_by", {}).items()},
            "cpu_ms_by_scenario": {k: {"median": float(np.median(v) * 1000), "p95": float(np.percentile(v, 95) * 1000)}
                                   for k, v in s.get("c_by", {}).items()},
            # refused picks whose separation move (push, perceive again, plan again) is planned
            "separation_planned_by_scenario": {k: {"planned": v[0], "refused": v[1]} for k, v in s.get("sep_by", {}).items()},
            "success_or_separation_by_scenario": {
                k: (v[0] + s.get("sep_by", {}).get(k, [0, 0])[0]) / max(1, v[1]) for k, v in s.get("by_scenario", {}).items()},
            "separation_cpu_ms_median": float(np.median(s["sep_cpu"]) * 1000) if s.get("sep_cpu") else None,
        }
        entry.update(stages[name].summary())
        if fallback[name]:
            ft = np.array([r["seconds"] for r in fallback[name]]) * 1000.0
            entry["ompl_fallback"] = {
                "queries": len(ft), "success_rate": float(np.mean([r["ok"] for r in fallback[name]])),
                "median_ms": float(np.median(ft)), "p95_ms": float(np.percentile(ft, 95)), "max_ms": float(ft.max()),
                "cpu_median_ms": float(np.median([r["cpu_seconds"] for r in fallback[name]]) * 1000.0),
                "cpu_p95_ms": float(np.percentile([r["cpu_seconds"] for r in fallback[name]], 95) * 1000.0),
                "cpu_max_ms": float(np.max([r["cpu_seconds"] for r in fallback[name]]) * 1000.0),
                "transit_cpu_ms": {q: float(np.percentile([r["default_cpu_seconds"] for r in fallback[name]], p) * 1000.0)
                                   for q, p in (("median", 50), ("p95", 95), ("max", 100))},
                "median_states": float(np.median([r["states"] for r in fallback[name]])),
                "paths_failing_recheck": int(sum(r["ok"] and not r["rechecked_free"] for r in fallback[name]))}
        result["profiles"][name] = entry
        rows.append([name, entry["queries"], entry["success_rate"], entry["median_ms"], entry["p95_ms"],
                     entry["states_per_s_overall"], ", ".join(f"{k} {v}" for k, v in s["reasons"].most_common(3))])
    if checker:
        rows.append(["checker (batched)", 256, checker["agreement_with_coal_only"], None, None,
                     checker["batched_states_per_s"],
                     f"single {checker['single_state_per_s']:.0f}/s, coal-only {checker['coal_only_states_per_s']:.0f}/s"])
    if verdicts:
        result["verdicts"] = verdicts
    if args.fingerprints is not None:
        Path(args.fingerprints).write_text(json.dumps(prints, indent=1, sort_keys=True))
    if reference is not None:
        result["reference"] = compare_fingerprints(prints, reference)
        rows.append(["same as reference", result["reference"]["compared"],
                     result["reference"]["identical"] / max(1, result["reference"]["compared"]), None, None, None,
                     f"{result['reference']['differ']} differ"])
    emit(result, args.json, "pick planning", ["profile", "queries", "success", "median ms", "p95 ms", "states/s",
                                              "top failures / notes"], rows)
    if not args.json:
        srows = []
        for name, st in stages.items():
            summ = st.summary()
            srows += [[name, stage, c["median_ms"], c["p95_ms"], c["max_ms"], v["median_ms"], v["p95_ms"], v["max_ms"]]
                      for stage, c in summ["stages_cpu_ms"].items() for v in [summ["stages_ms"][stage]]]
        emit({}, False, "pick planning per stage (ms over every query: CPU, then wall)",
             ["profile", "stage", "CPU median", "CPU p95", "CPU max", "wall median", "wall p95", "wall max"], srows)
        frows = [[n, f["queries"], f["success_rate"], f["median_ms"], f["p95_ms"], f["max_ms"], f["cpu_median_ms"],
                  f["cpu_p95_ms"], f["transit_cpu_ms"]["median"], f["transit_cpu_ms"]["p95"]]
                 for n, e in result["profiles"].items() for f in [e.get("ompl_fallback")] if f]
        if frows:
            emit({}, False, "transit planned again: OMPL alone (RRTConnect) and the default way, same queries",
                 ["profile", "queries", "OMPL success", "OMPL median ms", "p95", "max", "CPU median", "CPU p95",
                  "default CPU median", "default CPU p95"], frows)
        for sc, v in verdicts.items():
            emit({}, False, f"checker verdicts vs coal only ({sc})", ["context", "states", "colliding", "disagree"],
                 [[k, e["states"], e["colliding"], e["disagree"]] for k, e in v["agreement"].items()])
    return 0
