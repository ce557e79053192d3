"""The harvest loop: perceive → order → decide → plan → time-parameterise → execute → verify → log.

This is the only module that calls the stages in sequence. One call of :func:`run_harvest` harvests
one simulated scene (or drives a real backend) and returns a :class:`HarvestResult` holding one
:class:`FruitRecord` per fruit attempt / abstention / failure, so every fruit is accounted for.

Outcome definitions (also in the README):
- *attempt*: a target the strategy chose to act on (the decision said attempt).
- *success*: the fruit was detached, held between the fingers through lift and transfer, and ended in
  the basket, with no damage event.
- *obstacle hit*: any robot contact with a non-target fruit during that fruit's attempt.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .geometry import ObstacleSpec

log = logging.getLogger(__name__)

OUTCOMES = ("success", "failed", "abstain", "not_observed", "plan_failed")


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


@dataclass
class HarvestResult:
    records: list[FruitRecord]
    summary: HarvestSummary
    config: dict[str, Any]


@dataclass
class HarvestSettings:
    """Knobs of one harvest run.

    Attributes:
        method: grasp strategy name (``uncle-grasp``, ``centroid-completed``, …; see grasping).
        profile: planner profile name or path (``fruit_aware``, ``naive``).
        alpha: synthetic leaf occlusion level (0 … 0.4).
        max_passes: abstained targets are revisited after the others, up to this many passes in all.
        detector: ``sim`` (simulator masks) or ``color`` (colour segmenter on RGB).
        k: MC-dropout completions per decision.
    """

    method: str = "uncle-grasp"
    profile: str = "fruit_aware"
    alpha: float = 0.0
    max_passes: int = 2
    detector: str = "sim"
    k: int = 20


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
    )


ProgressFn = Callable[[FruitRecord], None]


def order_nearest_first(tcp_position: np.ndarray, centroids: dict[int, np.ndarray]) -> list[int]:
    """Fruit ids sorted by Euclidean distance of their centroid (world, m) from the TCP (ties by id)."""
    return sorted(centroids, key=lambda fid: (float(np.linalg.norm(centroids[fid] - tcp_position)), fid))


def obstacle_specs_for(target_id: int, observations: dict[int, Any], neighbour_clouds: dict[int, np.ndarray],
                       static_specs: list[ObstacleSpec], profile) -> list[ObstacleSpec]:
    """The obstacle model the planner sees for one target: static scene + (profile permitting) neighbour fruit."""
    from .planning import fruit_obstacles_from_cloud

    specs = [s for s in static_specs if profile.models_kind(s.kind)]
    if profile.models_kind("fruit"):
        for fid, cloud in neighbour_clouds.items():
            if fid == target_id or cloud is None or len(cloud) < 4:
                continue
            specs.append(fruit_obstacles_from_cloud(cloud, fid, profile.obstacle_representation, profile.clearance))
    return specs
