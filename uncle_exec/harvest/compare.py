"""``uncle-exec compare fruit-aware``: the paper's table "Effect of fruit-aware planning", and its 2 × 2.

Protocol (paper: 0 % occlusion, centroid grasping): every arm harvests the same scenes (same scenario
and seed). The grasp is centred on the target cloud's centroid, approaching along the frontal
direction with the jaws horizontal. Arms = cloud source × planner profile:

- ``partial + naive``         the paper's baseline: partial clouds, neighbours not modelled;
- ``completed + fruit_aware`` the paper's fruit-aware setting: completed clouds, neighbours as obstacles;
- ``partial + fruit_aware`` and ``completed + naive`` separate the two factors the paper could not.

Per arm, with Wilson 95 % intervals: ``yield`` (fruit in the basket over all fruit present, so fruit
knocked off by another attempt count as lost), success over attempts (in the basket, undamaged), the
paper's criterion ("securely lifts the strawberry without slippage or collision": in the basket with no
hit, slip, damage or mis-capture), the obstacle-hit rate, and the plain in-basket rate of attempts with
a hit (``inbasket_given_hit``) and without one (``inbasket_given_no_hit``) — the paper's criterion
excludes hits by definition, so only the plain rate can show what a hit costs; a refused plan cannot hit, so
``inbasket_given_no_hit_executed`` counts only the executed picks without a hit. ``events`` counts every
execution event by kind. The same split by hits *before the jaws held the target* (transit, approach, the closing;
the cut is defined in :mod:`uncle_exec.harvest.hit_phase`) goes beside it: ``hit_rate_before_close``,
``inbasket_given_hit_before_close``, ``inbasket_given_no_hit_before_close`` (and ``…_executed``), and the paper's
criterion split the same way (``paper_success_given_…``, 0 given a hit by definition, and ``secure_given_…``: the
criterion without its collision clause). Contacts while the fruit is held are exposure, not the paper's mechanism. The gripper is the paper's (``w40``, w = 0.04 m) unless ``--gripper w60``.
``losses`` counts the attempts by where they went (refused, paper success, in the basket
with a flaw, or lost and how: :mod:`uncle_exec.harvest.losses`).
Trials are written one line each to ``compare.jsonl`` (atomic rewrite) with one record per attempt
(hits, events, target displacement, slip), and ``--resume`` skips done ones.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass
from pathlib import Path

from ..console import emit, progress
from ..errors import UserError
from .contact_budget import ContactBudget
from .hit_phase import BeforeCloseSplit
from .losses import attempt_label
from .trials import run_trials
from .viz import add_viz_arguments, per_trial_viz

PAPER = {"naive": {"success": 0.723, "hit": 0.433}, "fruit_aware": {"success": 0.896, "hit": 0.140}}
ARMS: tuple[tuple[str, str], ...] = (("partial", "naive"), ("completed", "fruit_aware"),
                                      ("partial", "fruit_aware"), ("completed", "naive"),
                                      ("completed", "fruit_aware_strict"))
"""The last arm keeps the neighbours rigid (it refuses where no free way in exists): what the compliant
``fruit_aware`` planner changes."""
METHOD_FOR_SOURCE = {"partial": "centroid-partial", "completed": "centroid-completed"}
DEFAULT_SCENARIOS = ("clustered",)
PAPER_GRIPPER = "w40"


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval for k successes in n trials (NaN, NaN when n = 0)."""
    if n == 0:
        return float("nan"), float("nan")
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


def _rate(k: int, n: int) -> dict:
    lo, hi = wilson(k, n)
    return {"k": k, "n": n, "rate": k / n if n else float("nan"), "ci95": [lo, hi]}


@dataclass
class ArmTotals:
    source: str
    profile: str
    fruit: int = 0
    attempts: int = 0
    successes: int = 0
    hit_attempts: int = 0
    clean_successes: int = 0
    in_basket_fruit: int = 0
    paper_successes: int = 0
    basket_hit: int = 0
    basket_no_hit: int = 0
    executed_no_hit: int = 0
    basket_no_hit_executed: int = 0
    events: dict | None = None
    refused: int = 0
    damaged: int = 0
    before_close: BeforeCloseSplit | None = None  # hits before the jaws held the target (hit_phase.py)
    contacts: ContactBudget | None = None  # planned against measured neighbour contact (contact_budget.py)
    losses: dict | None = None  # attempts per label of where they went (losses.py)

    def row(self) -> dict:
        s_lo, s_hi = wilson(self.successes, self.attempts)
        h_lo, h_hi = wilson(self.hit_attempts, self.attempts)
        c_lo, c_hi = wilson(self.clean_successes, self.attempts)
        n = self.attempts
        return {"clouds": self.source, "profile": self.profile, "fruit": self.fruit, "attempts": self.attempts,
                "success": self.successes / n if n else float("nan"),
                "success_ci95": [s_lo, s_hi],
                "hit_rate": self.hit_attempts / n if n else float("nan"),
                "hit_ci95": [h_lo, h_hi],
                "clean_success": self.clean_successes / n if n else float("nan"),
                "clean_success_ci95": [c_lo, c_hi],
                "yield": _rate(self.in_basket_fruit, self.fruit),
                "paper_success": _rate(self.paper_successes, n),
                "inbasket_given_hit": _rate(self.basket_hit, self.hit_attempts),
                "inbasket_given_no_hit": _rate(self.basket_no_hit, n - self.hit_attempts),
                "inbasket_given_no_hit_executed": _rate(self.basket_no_hit_executed, self.executed_no_hit),
                "events": dict(sorted((self.events or {}).items())),
                "refusal_rate": self.refused / n if n else float("nan"),
                "refusal_ci95": list(wilson(self.refused, n)),
                "damage_rate": self.damaged / n if n else float("nan"),
                "damage_ci95": list(wilson(self.damaged, n)),
                "losses": dict(sorted((self.losses or {}).items(), key=lambda kv: (-kv[1], kv[0]))),
                **(self.before_close or BeforeCloseSplit()).row(_rate), **(self.contacts or ContactBudget()).row(_rate)}


def _attempt(r) -> dict:
    """The per-attempt record of compare.jsonl from a harvest FruitRecord."""
    ex = r.execution or {}
    return {"fruit_id": r.fruit_id, "outcome": r.outcome, "reason": r.reason, "hits": list(r.obstacle_hits),
            "events": dict(r.events), "in_basket": bool(r.in_basket), "paper_success": bool(r.paper_success),
            "target_displacement_mm": r.target_displacement_mm, "grasp_offset_mm": r.grasp_offset_mm,
            "slip_max_mm": ex.get("slip_max_mm"), "pivot_max_deg": ex.get("pivot_max_deg"), "knocked_off": list(r.knocked_off),
            "neighbour_damage": list(r.neighbour_damage), "mis_capture": list(r.mis_capture),
            "detached": bool(r.detached), "hit_phases": {k: list(v) for k, v in r.hit_phases.items()},
            "hits_before_close": list(r.hits_before_close), "hit_log": [dict(h) for h in r.hit_log],
            "hold_t_s": ex.get("hold_t_s"), "settle": ex.get("settle")}


def run_trial(scenario: str, seed: int, source: str, profile: str, gripper: str = PAPER_GRIPPER) -> dict:
    """One arm on one scene: a full harvest (one pass, α = 0) with ``gripper``; returns the per-trial record."""
    from ..world import load_scenario
    from .loop import HarvestSettings, run_harvest
    from .viz import trial_observers

    sc = load_scenario(scenario)
    sc.robot.gripper = gripper
    settings = HarvestSettings(method=METHOD_FOR_SOURCE[source], profile=profile, alpha=0.0, max_passes=1)
    observer = trial_observers(f"{Path(scenario).stem}-{seed}-{source}-{profile}")  # --record / --video DIR
    try:
        res = run_harvest(sc, settings, seed=seed, neighbour_clouds=source, observer=observer)
    finally:
        outputs = observer.close()
    s = res.summary
    return {**({"outputs": {k: str(v) for k, v in outputs.items()}} if outputs else {}),
            "scenario": scenario, "seed": seed, "clouds": source, "profile": profile, "gripper": gripper,
            "n_fruit": s.n_fruit, "n_attempted": s.n_attempted, "n_success": s.n_success,
            "n_hit_attempts": s.n_obstacle_hit_attempts, "n_in_basket": s.n_in_basket,
            "n_paper_success": s.n_paper_success, "events": s.events,
            "outcomes": [[r.fruit_id, r.outcome, r.obstacle_hits, r.reason] for r in res.records],
            "attempts": [_attempt(r) for r in res.records if r.attempted],
            "robot_time_s": s.robot_time_s, "wall_time_s": s.wall_time_s,
            "n_refused": sum(1 for r in res.records if r.outcome == "plan_failed"),
            "n_damage": sum(1 for r in res.records if r.attempted and _damaged(r)),
            "contacts": [{"fruit_id": r.fruit_id, "neighbours": r.plan.get("neighbours"),
                          "rows": r.execution.get("contact_check", [])} for r in res.records
                         if r.plan.get("planned_contacts") or r.execution.get("contact_check")]}


def _damaged(rec) -> bool:
    """An attempt that damaged fruit: a damage event on the target, or a neighbour damaged by its contact."""
    return bool(rec.damage or getattr(rec, "neighbour_damage", None) or (rec.events or {}).get("neighbour_damage"))


def _error_record(job: tuple, message: str) -> dict:
    """The record of a trial that raised or whose worker died."""
    sc, seed, src, prof, grip = job
    return {"scenario": sc, "seed": seed, "clouds": src, "profile": prof, "gripper": grip, "error": message}


def _safe_trial(job: tuple) -> dict:
    """``run_trial`` that turns an exception into a recorded error (one broken trial must not lose the others)."""
    try:
        return run_trial(*job)
    except Exception as exc:  # noqa: BLE001
        return _error_record(job, f"{type(exc).__name__}: {exc}")


def aggregate(records: list[dict]) -> list[dict]:
    """Pool the trials of each arm (see the module docstring); trials with an error are left out."""
    totals = {(src, prof): ArmTotals(src, prof, events={}, before_close=BeforeCloseSplit(), contacts=ContactBudget(),
                                     losses={})
              for src, prof in ARMS}
    for r in records:
        t = totals.get((r["clouds"], r["profile"]))
        if t is None or "error" in r:
            continue
        t.fruit += r["n_fruit"]
        t.attempts += r["n_attempted"]
        t.successes += r["n_success"]
        t.hit_attempts += r["n_hit_attempts"]
        t.refused += r.get("n_refused", 0)
        t.damaged += r.get("n_damage", 0)
        t.clean_successes += sum(1 for _fid, outcome, hits, _why in r.get("outcomes", ()) if outcome == "success" and not hits)
        t.in_basket_fruit += int(r.get("n_in_basket", 0))
        t.contacts.add(r)
        t.paper_successes += int(r.get("n_paper_success", 0))
        for a in r.get("attempts", ()):
            t.before_close.add(a)
            label = attempt_label(a)
            t.losses[label] = t.losses.get(label, 0) + 1
            if a["hits"]:
                t.basket_hit += int(a["in_basket"])
            else:
                t.basket_no_hit += int(a["in_basket"])
                if a.get("outcome") != "plan_failed":  # the pick was executed (a refused plan cannot hit)
                    t.executed_no_hit += 1
                    t.basket_no_hit_executed += int(a["in_basket"])
        for k, v in (r.get("events") or {}).items():
            t.events[k] = t.events.get(k, 0) + int(v)
    return [t.row() for t in totals.values()]


def register_compare(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("compare", help="comparisons: `compare fruit-aware` reproduces the paper's fruit-aware planning table; "
                       "`compare sequencing` crosses harvest order policies with passes (harvest/sequencing.py)")
    p.add_argument("which", choices=("fruit-aware", "sequencing"))
    p.add_argument("--trials", type=int, default=10, help="scenes per scenario (each arm harvests every scene)")
    p.add_argument("--scenarios", nargs="+", default=None,
                   help="scenarios to use (default: clustered; sequencing: greenhouse_occluded)")
    p.add_argument("--seed", type=int, default=1000, help="first scene seed")
    p.add_argument("--out", type=Path, default=None, help="results folder (default results/compare-<which>)")
    p.add_argument("--policies", nargs="+", default=None, help="sequencing: order policies (default: all)")
    p.add_argument("--passes", type=int, default=3, help="sequencing: most passes (rows for 1 and this many)")
    p.add_argument("--resume", action="store_true", help="keep finished trials of --out and run the rest")
    p.add_argument("--workers", type=int, default=1, help="worker processes")
    p.add_argument("--gripper", choices=("w40", "w60"), default=None,
                   help="jaw opening: w40 = the paper's 0.04 m (fruit-aware default), w60 = the project's 0.06 m "
                        "(sequencing default: the scenario's own gripper)")
    p.add_argument("--arms", nargs="+", default=None, metavar="CLOUDS:PROFILE",
                   help="run only these arms (e.g. completed:fruit_aware partial:naive); default: all")
    p.add_argument("--json", action="store_true")
    add_viz_arguments(p, per_trial=True)
    p.set_defaults(func=run_compare_command)  # ends with the exit-status rule of .run_status
    return p


def run_compare_command(args: argparse.Namespace) -> int:
    """``compare``: :func:`cmd_compare`, then 1 when its log holds an errored trial."""
    from .run_status import compare_status

    args.scenarios = args.scenarios or list(DEFAULT_SCENARIOS)
    args.gripper = args.gripper or PAPER_GRIPPER
    args.out = args.out or Path("results/compare-fruit-aware")
    return cmd_compare(args) or compare_status(args.out)


def cmd_compare(args: argparse.Namespace) -> int:
    from ..results_io import write_jsonl
    from .run_status import check_compare_args

    if args.trials < 1:
        raise UserError("--trials must be at least 1")
    check_compare_args(args)  # seed, workers, scenarios, --out and a log to resume: before the first trial
    log_path = args.out / "compare.jsonl"
    done: list[dict] = []
    if args.resume and log_path.is_file():
        done = [json.loads(line) for line in log_path.read_text().splitlines() if line.strip()]
    done = [r for r in done if r.get("gripper", "w60") == args.gripper]
    have = {(r["scenario"], r["seed"], r["clouds"], r["profile"], r.get("gripper", "w60")) for r in done}
    arms = ARMS
    if getattr(args, "arms", None):
        arms = tuple(tuple(a.split(":", 1)) for a in args.arms)
        bad = [a for a in arms if a not in ARMS]
        if bad:
            raise UserError(f"unknown arm(s) {bad}; expected CLOUDS:PROFILE among {[f'{c}:{p}' for c, p in ARMS]}")
    jobs = [(sc, args.seed + i, src, prof, args.gripper) for sc in args.scenarios for i in range(args.trials)
            for src, prof in arms]
    todo = [j for j in jobs if j not in have]
    with per_trial_viz(args):
        for rec in progress(run_trials(_safe_trial, todo, args.workers, _error_record), "compare fruit-aware", total=len(todo), enabled=not args.json):
            done.append(rec)
            write_jsonl(log_path, done)
    rows = aggregate(done)
    result = {"protocol": {"scenarios": args.scenarios, "trials_per_scenario": args.trials, "first_seed": args.seed,
                           "grasp": "centroid", "alpha": 0.0, "gripper": args.gripper}, "arms": rows, "paper": PAPER,
              "errors": [r for r in done if "error" in r]}
    table = []

    def fmt(d: dict) -> str:
        return f'{d["rate"]:.3f} [{d["ci95"][0]:.3f}, {d["ci95"][1]:.3f}]' if d["n"] else "-"

    for r in rows:
        paper = PAPER.get(r["profile"]) if (r["clouds"], r["profile"]) in ARMS[:2] else None
        table.append([f'{r["clouds"]} + {r["profile"]}', r["attempts"], fmt(r["yield"]),
                      f'{r["success"]:.3f} [{r["success_ci95"][0]:.3f}, {r["success_ci95"][1]:.3f}]',
                      fmt(r["paper_success"]),
                      f'{r["hit_rate"]:.3f} [{r["hit_ci95"][0]:.3f}, {r["hit_ci95"][1]:.3f}]',
                      fmt(r["inbasket_given_hit"]), fmt(r["inbasket_given_no_hit"]),
                      fmt(r["hit_rate_before_close"]), fmt(r["inbasket_given_hit_before_close"]),
                      fmt(r["inbasket_given_no_hit_before_close"]),
                      f'{r["refusal_rate"]:.3f} [{r["refusal_ci95"][0]:.3f}, {r["refusal_ci95"][1]:.3f}]',
                      f'{r["damage_rate"]:.3f}',
                      ", ".join(f"{k} {v}" for k, v in r["events"].items() if k not in ("scene_contact", "detached")),
                      f'{paper["success"]:.3f} / {paper["hit"]:.3f}' if paper else "-"])
    emit(result, args.json, f"Effect of fruit-aware planning (centroid grasping, 0 % occlusion, gripper {args.gripper}; "
         "95 % Wilson intervals)",
         ["arm", "attempts", "yield", "in basket, undamaged / attempts", "paper criterion", "obstacle-hit rate",
          "in basket | hit", "in basket | no hit", "hit before close", "in basket | hit before close",
          "in basket | no hit before close", "refusals", "damage", "events", "paper success / hit"], table)
    if not args.json:
        print_contact_budget(rows)
        print_losses(rows)
    return 0


def print_contact_budget(rows: list[dict]) -> None:
    """The planned-against-measured contact table of the arms that planned contacts (:mod:`.contact_budget`)."""
    from ..console import print_table

    def mm(d: dict) -> str:
        return f'{d["median"]:.1f} / {d["p95"]:.1f} / {d["max"]:.1f}'

    table = [[f'{r["clouds"]} + {r["profile"]}', r["planned_contacts"],
              f'{r["contact_push_within_budget"]["rate"]:.2f} [{r["contact_push_within_budget"]["ci95"][0]:.2f}, '
              f'{r["contact_push_within_budget"]["ci95"][1]:.2f}]',
              f'{r["contact_within_budget"]["rate"]:.2f}', mm(r["contact_planned_mm"]), mm(r["contact_measured_push_mm"]),
              mm(r["contact_measured_mm"]), f'{r["contact_planned_force_n"]["median"]:.2f}',
              mm(r["contact_measured_force_n"])] for r in rows if r["planned_contacts"]]
    if table:
        print_table("Planned against measured neighbour contact (displacement mm, force N: median / p95 / max)",
                    ["arm", "planned contacts", "push phases within budget", "whole attempt within budget",
                     "planned mm", "measured, push phases mm", "measured, whole attempt mm", "planned force N",
                     "measured force N"], table)


def print_losses(rows: list[dict]) -> None:
    """Where each arm's attempts went (:mod:`.losses`), one row per arm."""
    from ..console import print_table

    table = [[f'{r["clouds"]} + {r["profile"]}', r["attempts"], ", ".join(f"{k} {v}" for k, v in r["losses"].items())]
             for r in rows if r["attempts"]]
    if table:
        print_table("Where the attempts went (each attempt once)", ["arm", "attempts", "labels"], table)
