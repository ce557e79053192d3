"""What a harvest records: one :class:`FruitRecord` per fruit decision, the :class:`HarvestSummary` over them, and
the logged numbers of a decision. Shared by the simulated loop (:mod:`uncle_exec.harvest.loop`) and the real-arm
harvest (:mod:`uncle_exec.real.harvest`), so both write the same log format."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

OUTCOMES = ("success", "failed", "abstain", "not_observed", "plan_failed", "separated", "unripe")


@dataclass
class FruitRecord:
    """What happened to one fruit in one pass (one line of ``harvest.jsonl``).

    Times: ``*_s`` wall-clock seconds of this process; ``robot_time_s`` simulated/real robot time.
    """

    fruit_id: int
    pass_index: int
    order: int
    outcome: str
    reason: str
    attempted: bool = False
    decision: dict[str, Any] = field(default_factory=dict)
    plan: dict[str, Any] = field(default_factory=dict)
    execution: dict[str, Any] = field(default_factory=dict)
    obstacle_hits: list[int] = field(default_factory=list)
    damage: bool = False
    detached: bool = False
    in_basket: bool = False
    robot_time_s: float = 0.0
    timings: dict[str, float] = field(default_factory=dict)
    events: dict[str, int] = field(default_factory=dict)  # event kind -> count in this attempt
    paper_success: bool = False
    knocked_off: list[int] = field(default_factory=list)  # neighbours this attempt knocked off the plant
    neighbour_damage: list[int] = field(default_factory=list)
    slip: bool = False
    mis_capture: list[str] = field(default_factory=list)  # what the jaws closed on besides the target
    target_displacement_mm: float | None = None  # target centre moved between planning and jaw closing
    grasp_offset_mm: list[float] | None = None  # target centre in the TCP frame at closing (x = jaw axis)
    hit_phases: dict[str, list[int]] = field(default_factory=dict)  # execution phase -> neighbours touched in it
    hits_before_close: list[int] = field(default_factory=list)  # neighbours touched before the jaws held (hit_phase.py)
    hit_log: list[dict[str, Any]] = field(default_factory=list)  # each hit: fruit, phase, time, peak force, link


@dataclass
class HarvestSummary:
    """Rates over all fruit of the scene (the paper's metrics) plus timings."""

    n_fruit: int
    n_attempted: int
    n_success: int
    n_obstacle_hit_attempts: int
    success_rate: float
    attempt_rate: float
    success_over_attempts: float
    obstacle_hit_rate: float
    robot_time_s: float
    cycle_time_per_harvest_s: float
    wall_time_s: float
    stage_seconds: dict[str, float]
    n_in_basket: int = 0
    n_paper_success: int = 0
    n_knocked_off: int = 0
    yield_: float = float("nan")  # in the basket over all fruit present
    paper_success_over_attempts: float = float("nan")
    events: dict[str, int] = field(default_factory=dict)


@dataclass
class HarvestResult:
    records: list[FruitRecord]
    summary: HarvestSummary
    config: dict[str, Any]


def _summarise(records: list[FruitRecord], n_fruit: int, wall_s: float) -> HarvestSummary:
    """Aggregate per-fruit records; a fruit counts once, by its last record."""
    last: dict[int, FruitRecord] = {}
    attempted_ids: set[int] = set()
    hit_ids: set[int] = set()
    for r in records:
        last[r.fruit_id] = r
        if r.attempted:
            attempted_ids.add(r.fruit_id)
            if r.obstacle_hits:
                hit_ids.add(r.fruit_id)
    n_success = sum(1 for r in last.values() if r.outcome == "success")
    n_att = len(attempted_ids)
    n_basket = sum(1 for r in last.values() if r.in_basket)
    n_paper = sum(1 for r in last.values() if r.paper_success)
    events: dict[str, int] = {}
    for r in records:
        for k, v in r.events.items():
            events[k] = events.get(k, 0) + int(v)
    robot_t = float(sum(r.robot_time_s for r in records))
    stages: dict[str, float] = {}
    for r in records:
        for k, v in r.timings.items():
            stages[k] = stages.get(k, 0.0) + float(v)
    return HarvestSummary(
        n_fruit=n_fruit,
        n_attempted=n_att,
        n_success=n_success,
        n_obstacle_hit_attempts=len(hit_ids),
        success_rate=n_success / n_fruit if n_fruit else float("nan"),
        attempt_rate=n_att / n_fruit if n_fruit else float("nan"),
        success_over_attempts=n_success / n_att if n_att else float("nan"),
        obstacle_hit_rate=len(hit_ids) / n_att if n_att else float("nan"),
        robot_time_s=robot_t,
        cycle_time_per_harvest_s=robot_t / n_success if n_success else float("nan"),
        wall_time_s=wall_s,
        stage_seconds=stages,
        n_in_basket=n_basket,
        n_paper_success=n_paper,
        n_knocked_off=events.get("knocked_off", 0),
        yield_=n_basket / n_fruit if n_fruit else float("nan"),
        paper_success_over_attempts=n_paper / n_att if n_att else float("nan"),
        events=events,
    )



def decision_record(d, obs) -> dict[str, Any]:
    """The logged numbers of one decision (``Decision`` ``d`` on ``FruitObservation`` ``obs``): JSON-able."""
    return {
        "attempt": bool(d.attempt), "reason": d.reason, "U_global": _f(d.U_global), "eps_k": [float(e) for e in d.eps_k],
        "eps_mean": _f(d.eps_mean), "eps_std": _f(d.eps_std), "z_alpha": _f(d.z_alpha), "lcb": _f(d.lcb),
        "n_candidates": int(d.n_candidates), "n_retained": int(d.n_retained),
        "n_retained_k": [int(v) for v in getattr(d, "n_retained_k", [])], "visible_fraction": _f(obs.visible_fraction), "n_points": int(len(obs.points_world)),
        **perceived_record(obs),
    }


def perceived_record(obs) -> dict[str, Any]:
    """What perception saw of a fruit beyond its cloud: the true visible fraction and the ripeness read from colour."""
    extra = getattr(obs, "extra", None) or {}
    return {k: (_f(extra[k]) if k != "ripeness" else extra[k]) for k in ("visible_fraction_true", "ripeness", "red_share")
            if k in extra}


def _f(v) -> float | None:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if np.isfinite(x) else None
