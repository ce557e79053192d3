"""The harvest loop: perceive → order → decide → plan → time-parameterise → execute → verify → log.

This is the only module that calls the stages in sequence. One call of :func:`run_harvest` harvests
one simulated scene (or drives a real backend) and returns a :class:`HarvestResult` holding one
:class:`FruitRecord` per fruit attempt / abstention / failure, so every fruit is accounted for.

Outcome definitions (also in the README):
- *attempt*: a target the strategy chose to act on (the decision said attempt).
- *success*: the fruit was detached, held between the fingers through lift and transfer, and ended in
  the basket, with no damage event.
- *obstacle hit*: any robot contact with a non-target fruit during that fruit's attempt.
- *paper success* (the paper's criterion, "securely lifts the strawberry without slippage or collision"):
  in the basket with no obstacle hit, slip, damage (jaw or neighbour) or mis-capture.
- *yield*: fruit in the basket over all fruit present (fruit knocked off by another attempt count as lost).
Every event of an attempt (``obstacle_hit``, ``neighbour_damage``, ``slip``, ``mis_capture``, ``knocked_off``,
``damage``, ``dropped``) comes from the simulated contact and is logged with the record that caused it.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .contact_log import NeighbourTracker, compare_contacts
from .hit_phase import hit_log, hit_phases, hits_before_close
from .separate import separate
from .settle import hold_until_still
from .transfer import plan_transfer
from .observe import NULL_OBSERVER, capture_frame
from .order import targets, unripe_target
from .records import OUTCOMES, FruitRecord, HarvestResult, HarvestSummary, _f, _summarise, decision_record

ProgressFn = Callable[[FruitRecord], None]

log = logging.getLogger(__name__)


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
        max_grasps: the planner tries the decision's grasp and then its ranked alternatives, up to this
            many in all, until one can be planned (1 = the decision's grasp only).
        counterfactual: when a decision abstains but has a grasp it would have executed
            (``Decision.best_grasp``), execute it in a copy of the world too and log the outcome under
            ``decision.counterfactual`` (see :mod:`uncle_exec.harvest.counterfactual`); the harvest goes on
            from the restored state.
    """

    method: str = "uncle-grasp"
    profile: str = "fruit_aware"
    alpha: float = 0.0
    max_passes: int = 2
    detector: str = "sim"
    k: int = 20
    max_grasps: int = 8
    counterfactual: bool = False
    order: str = "nearest"  # harvest order policy (harvest/order.py): nearest, least_occluded, clear_the_way


def order_nearest_first(tcp_position: np.ndarray, centroids: dict[int, np.ndarray]) -> list[int]:
    """Fruit ids sorted by Euclidean distance of their centroid (world, m) from the TCP (ties by id)."""
    return sorted(centroids, key=lambda fid: (float(np.linalg.norm(centroids[fid] - tcp_position)), fid))


NEIGHBOUR_SOURCES = ("completed", "partial", "truth")


@dataclass
class Harvester:
    """Runs one harvest on a built world with one backend.

    Args:
        world: a built :class:`~uncle_exec.world.scene.World` (the simulated scene; its camera is the robot camera).
        settings: method, profile, occlusion, passes.
        rng: all randomness of the run (perception noise, leaf sides, dropout, grasp sampling).
        completion_model: shared :class:`~uncle_exec.grasping.completion.model.CompletionModel` (loaded once if None).
        neighbour_clouds: what the planner's fruit obstacles are built from: ``completed`` (the
            deterministic completion of each neighbour's partial cloud), ``partial`` (the partial cloud
            itself) or ``truth`` (ground-truth surface; an upper bound for the study, not for deployment).
    """

    world: Any
    settings: HarvestSettings
    rng: np.random.Generator
    completion_model: Any = None
    neighbour_clouds: str = "completed"
    on_record: ProgressFn | None = None
    records: list[FruitRecord] = field(default_factory=list)
    observer: Any = None  # a harvest.observe.HarvestObserver (recording, video); None: nothing watches

    def __post_init__(self) -> None:
        from ..execution.pybullet_backend import PyBulletBackend
        from ..planning.edge_checker import warm_up
        from ..planning.profile import load_profile

        if self.neighbour_clouds not in NEIGHBOUR_SOURCES:
            raise ValueError(f"neighbour_clouds must be one of {NEIGHBOUR_SOURCES}, got {self.neighbour_clouds!r}")
        self.profile = load_profile(self.settings.profile)
        # the checker's compiled kernels are loaded before the first query, not inside its CPU budget (measured: the
        # first pick of a fresh process ran out of its 1 s budget on loaded cores, "pregrasp: timeout")
        warm_up()
        self.backend = PyBulletBackend(self.world)
        self.observer = self.observer or NULL_OBSERVER
        self.backend.step_observers.append(self.observer.on_step)
        self.separated: set[int] = set()  # fruit whose way in was pushed clear once (harvest/separate.py)

    @property
    def model(self):
        """The completion model, loaded on first use (partial-cloud runs never load it)."""
        if self.completion_model is None:
            from ..grasping.completion.model import CompletionModel

            self.completion_model = CompletionModel.load()
        return self.completion_model

    # ------------------------------------------------------------------ perception
    def _perceive(self) -> dict[int, Any]:
        from ..perception import perceive

        reuse, self._reuse = getattr(self, "_reuse", None), None  # set by a dynamic order policy (harvest/order.py)
        if reuse is not None and reuse[0] == self.world.sim_time:
            return reuse[1]
        frame = capture_frame(self.observer, self.world, self.rng)
        obs = perceive(self.world, self.rng, alpha=self.settings.alpha, detector=self.settings.detector, frame=frame)
        self.observer.on_perception(self.world.sim_time, frame, {o.instance_id: o for o in obs})
        return {o.instance_id: o for o in obs}

    def _neighbour_cloud(self, fid: int, obs) -> np.ndarray | None:
        """(N,3) world cloud the planner models fruit ``fid`` with, or None when it is not modelled."""
        if self.neighbour_clouds == "truth":
            return self.world.gt_surface_points(fid, 400, np.random.default_rng(fid))
        if obs is None or not obs.observed or len(obs.points_world) < 10:
            return None  # an unseen neighbour stays unmodelled: the planner cannot know it
        if self.neighbour_clouds == "partial":
            return obs.points_world
        comp = self.model.complete(obs.points_world, k=1, rng=np.random.default_rng(fid), dropout=False)
        return comp.mean

    def _obstacles(self, target: int, observations: dict[int, Any]) -> list:
        from ..planning import fruit_obstacles_from_cloud

        specs = list(self.world.static_obstacle_specs())
        for f in self.world.fruits:
            fid = f.fruit_id
            if fid == target:
                continue
            if self.neighbour_clouds == "truth" and not self.world.fruit_attached(fid):
                continue  # ground truth: a fruit no longer hanging is no obstacle there (perceived modes see for themselves)
            cloud = self._neighbour_cloud(fid, observations.get(fid))
            if cloud is not None:
                specs.append(fruit_obstacles_from_cloud(cloud, fid, self.profile.obstacle_representation,
                                                        self.profile.clearance))
        return specs

    # ------------------------------------------------------------------ one fruit
    def _record(self, rec: FruitRecord) -> FruitRecord:
        self.records.append(rec)
        log.info("fruit %d pass %d: %s (%s) decision=%s plan=%s hits=%s", rec.fruit_id, rec.pass_index,
                 rec.outcome, rec.reason, rec.decision, {k: rec.plan.get(k) for k in ("status", "reason", "seconds")},
                 rec.obstacle_hits)
        self.observer.on_record(rec, self.world.sim_time)
        if self.on_record:
            self.on_record(rec)
        return rec

    def attempt(self, fid: int, pass_index: int, order: int) -> FruitRecord:
        """Perceive, decide, plan and execute one target; always returns a record (never raises for a
        per-fruit failure)."""
        from ..grasping.decision import decide

        world = self.world
        t_sim0 = float(world.sim_time)
        timings: dict[str, float] = {}
        rec = FruitRecord(fruit_id=fid, pass_index=pass_index, order=order, outcome="failed", reason="")
        if world.fruit_in_basket(fid):
            rec.outcome, rec.reason = "success", "already in the basket"
            return rec
        if not world.fruit_attached(fid):
            rec.reason = "fruit was no longer on the plant before its turn (knocked off or dropped earlier)"
            return self._record(rec)

        self.observer.on_attempt(fid, pass_index, t_sim0)
        t0 = time.perf_counter()
        observations = self._perceive()
        timings["perception"] = time.perf_counter() - t0
        obs = observations.get(fid)
        if obs is not None and unripe_target(world, fid, obs, rec):  # unripe: no target (harvest/order.py)
            rec.timings = timings
            return self._record(rec)
        if obs is None or not obs.observed:
            rec.outcome = "not_observed"
            rec.reason = obs.reason if obs is not None else "not detected"
            rec.timings = timings
            return self._record(rec)

        t0 = time.perf_counter()
        d = decide(obs, self.settings.method, _LazyModel(self), self.rng, alpha=self.settings.alpha,
                   params=self._decision_params(), keep_artifacts=self.observer.wants_details)
        timings["decision"] = time.perf_counter() - t0
        self.observer.on_decision(fid, d, obs, world.sim_time)
        for stage, sec in d.timings.items():
            timings[f"decision.{stage}"] = float(sec)
        rec.decision = decision_record(d, obs)
        if not d.attempt or d.grasp is None:
            rec.outcome, rec.reason, rec.timings = "abstain", d.reason, timings
            best = getattr(d, "best_grasp", None)
            if self.settings.counterfactual and best is not None:
                from .counterfactual import counterfactual_pick

                rec.decision["counterfactual"] = counterfactual_pick(
                    self, fid, [best] + list(d.alternatives), observations, FruitRecord(fid, -1, -1, "failed", "", attempted=True))
            return self._record(rec)
        rec.attempted = True
        rec.decision["grasp_position"] = [float(v) for v in d.grasp.pose[:3, 3]]
        rec.decision["grasp_width"] = float(d.grasp.width)

        self._execute_pick(fid, [d.grasp] + list(getattr(d, "alternatives", [])), observations, rec, timings)
        rec.robot_time_s = float(world.sim_time) - t_sim0
        rec.timings = timings
        if rec.outcome == "separated":  # a push cleared the way: its own record, then look, decide and plan again
            self._record(rec)
            return self.attempt(fid, pass_index, order)
        return self._record(rec)

    def _gone(self, fid: int) -> set[int]:
        """Fruit not to watch for stillness: ``fid`` and every fruit taken, dropped or knocked off so far."""
        gone = {int(fid)} | {int(e.fruit_id) for e in self.backend.monitor.events
                             if e.kind in ("knocked_off", "dropped") and e.fruit_id is not None}
        for r in self.records:
            gone |= set(r.knocked_off) | ({r.fruit_id} if r.detached else set())
        return gone

    def _decision_params(self):
        """Decision parameters for the gripper in use: the jaw opening w of the clearance filter is the
        gripper's (0.04 m for the paper's), never wider than the default."""
        from ..grasping.params import DecisionParams

        base = DecisionParams()
        w = float(self.world.robot.gripper_max_width)
        if w >= base.jaw_opening - 1e-9:
            return None
        return DecisionParams(jaw_opening=w, max_width=max(base.min_width, w - 2 * base.tau))

    def _plan_first_feasible(self, fid: int, grasps: list, scene) -> tuple[Any, int, list[str]]:
        return plan_first_feasible(scene, fid, grasps, self.profile, self.settings.max_grasps)

    def _execute_pick(self, fid: int, grasps: list, observations: dict[int, Any], rec: FruitRecord,
                      timings: dict[str, float]) -> None:
        from ..planning import PlanFailure, PlanningScene
        from ..planning.trajectory import TrajectoryError, parameterize_segments

        world, backend, robot = self.world, self.backend, self.world.robot
        self._t_attempt = float(world.sim_time)  # hit times are logged from here
        t0 = time.perf_counter()
        scene = PlanningScene(robot, world.T_world_base, self._obstacles(fid, observations), world.arm.get_q())
        plan, used, failures = self._plan_first_feasible(fid, grasps, scene)
        timings["planning"] = time.perf_counter() - t0
        if isinstance(plan, PlanFailure):
            rec.outcome = "plan_failed"
            rec.reason = str(plan) + (f" ({len(failures)} grasps tried)" if len(failures) > 1 else "")
            rec.plan = {"status": "failed", "stage": plan.stage, "reason": plan.reason, "detail": plan.detail,
                        "seconds": timings["planning"], "checks": plan.checks, "grasps_tried": failures}
            separate(self, fid, grasps[0], scene, plan, rec)  # no way in: push the blocking neighbour aside
            return
        grasp = grasps[used]
        rec.plan = {"status": "ok", "method": plan.method, "seconds": timings["planning"], "checks": plan.checks,
                    "grasp_rank": used, "grasps_tried": failures + ["ok"],
                    "timings": {k: float(v) for k, v in plan.timings.items()}}
        rec.decision["executed_grasp_position"] = [float(v) for v in grasp.pose[:3, 3]]
        rec.plan["neighbours"] = getattr(plan, "neighbours", "hard")
        rec.plan["detach"] = getattr(plan, "detach", "pull")
        rec.plan["planned_contacts"] = [c.as_dict() for c in getattr(plan, "contacts", [])]
        dt = float(world.scenario.physics.timestep)
        try:
            t0 = time.perf_counter()
            trajs = dict(parameterize_segments(plan.segments, robot.limits, dt))
            timings["trajectory"] = time.perf_counter() - t0
        except TrajectoryError as exc:
            rec.reason = f"trajectory: {exc}"
            return
        self.observer.on_plan(fid, plan, scene.obstacles, trajs, world.sim_time)
        backend.target_fruit_id = fid
        events: list = []
        t_exec = time.perf_counter()
        # the planner modelled the fingers at plan.finger_width: open to exactly that before the transit
        open_width = float(getattr(plan, "finger_width", 0.0)) or min(robot.gripper_max_width, float(grasp.width) + 0.01)
        backend.gripper(open_width)
        T_exec = getattr(plan, "T_world_grasp", None)
        if T_exec is not None:  # the planner may roll a blocked grasp about its approach axis
            rec.plan["grasp_roll_changed"] = bool(not np.allclose(T_exec, grasp.pose, atol=1e-9))
        ok = True
        tracker = NeighbourTracker(world, fid).__enter__()  # measured neighbour contact, until the fruit is placed
        backend.step_observers.append(tracker.on_step)  # and in which phase
        c_plan = world_centroid(world, fid)
        for name in ("transit", "approach"):
            report = backend.execute(trajs[name], phase=name)
            events += report.events
            ok = ok and report.ok
        c_close = world_centroid(world, fid)
        T_tcp = world.arm.tcp_pose_world()
        rec.target_displacement_mm = float(1e3 * np.linalg.norm(c_close - c_plan))
        rec.grasp_offset_mm = [float(v) for v in 1e3 * (T_tcp[:3, :3].T @ (c_close - T_tcp[:3, 3]))]
        grip = backend.gripper(0.0)
        rec.execution["grip"] = {"width": float(grip.width), "force": float(grip.force), "reason": grip.reason}
        for name in ("lift", "retreat"):
            report = backend.execute(trajs[name], phase=name)
            events += report.events
            ok = ok and report.ok
        rec.detached = not world.fruit_attached(fid)
        place, rec.execution["transfer"] = plan_transfer(world, self.profile, scene, plan.attached_radius)
        if isinstance(place, PlanFailure):
            rec.execution["place"] = str(place)
        else:
            (_, traj_place), = parameterize_segments([place], robot.limits, dt)
            report = backend.execute(traj_place, phase="place")
            events += report.events
        backend.gripper(robot.gripper_max_width)
        # the arm holds while the fruit falls and until the plant is still, as the camera sees it (still monitored)
        rec.execution["settle"] = hold_until_still(self, self._gone(fid))
        backend.monitor.check_stuck(world.sim_time)  # a fruit wedged across the open jaws is not released
        tracker.__exit__(None, None, None)
        backend.step_observers.remove(tracker.on_step)
        rec.execution["measured_contacts"] = tracker.measured()
        budget = self.profile.compliant.max_displacement if self.profile.compliant is not None else None
        rec.execution["contact_check"] = compare_contacts(rec.plan["planned_contacts"], rec.execution["measured_contacts"], budget)
        timings["execution"] = time.perf_counter() - t_exec
        monitor = backend.monitor
        backend.target_fruit_id = None

        events = list(monitor.events)  # everything this attempt caused (settling included)
        rec.obstacle_hits = sorted({int(e.fruit_id) for e in events if e.kind == "obstacle_hit" and e.fruit_id is not None})
        rec.hit_log = hit_log(events, monitor.hold_t, t0=float(self._t_attempt))
        rec.hit_phases, rec.hits_before_close = hit_phases(rec.hit_log), hits_before_close(rec.hit_log)
        rec.execution["hold_t_s"] = None if monitor.hold_t is None else float(monitor.hold_t) - float(self._t_attempt)
        rec.damage = any(e.kind == "damage" for e in events)
        dropped = any(e.kind == "dropped" for e in events)
        rec.in_basket = bool(world.fruit_in_basket(fid))
        for e in events:
            rec.events[e.kind] = rec.events.get(e.kind, 0) + 1
        rec.knocked_off = sorted({int(e.fruit_id) for e in events if e.kind == "knocked_off"})
        rec.neighbour_damage = sorted({int(e.fruit_id) for e in events if e.kind == "neighbour_damage"})
        rec.slip = any(e.kind == "slip" for e in events)
        rec.mis_capture = sorted({e.body for e in events if e.kind == "mis_capture"})
        rec.execution.update({
            "ok": bool(ok), "scene_contacts": sorted({e.body for e in events if e.kind == "scene_contact"}),
            "dropped": dropped, "n_events": len(events), "slip_max_mm": float(1e3 * monitor.slip_max),
            "pivot_max_deg": float(monitor.pivot_max),
            "neighbour_loads": {str(k): v for k, v in sorted(monitor.neighbour_loads.items())},
        })
        rec.paper_success = bool(rec.in_basket and not rec.obstacle_hits and not rec.slip and not rec.damage
                                 and not rec.neighbour_damage and not rec.mis_capture)
        seen = sorted(k for k in rec.events if k not in ("scene_contact", "detached"))
        tail = f" (events: {', '.join(seen)})" if seen else ""
        if rec.in_basket and not rec.damage and not dropped:
            rec.outcome, rec.reason = "success", "fruit in the basket" + tail
        else:
            rec.outcome = "failed"
            rec.reason = ("damage: grip force above threshold" if rec.damage else
                          "not detached (peduncle held)" if not rec.detached else
                          "dropped during transfer" if dropped else
                          "stuck in the open jaws" if rec.events.get("stuck_in_jaws") else
                          f"place: {rec.execution['place']}" if "place" in rec.execution else "fruit missed the basket") + tail

    # ------------------------------------------------------------------ the loop
    def run(self) -> HarvestResult:
        """Harvest every fruit: nearest-first from the TCP, abstentions revisited on later passes."""
        t_wall = time.perf_counter()
        self.observer.on_start(self.world, self.world.robot, self.world.T_world_base)
        t0 = time.perf_counter()
        first = self._perceive()
        tcp = self.world.arm.tcp_pose_world()[:3, 3]
        centroids = {fid: o.centroid_world for fid, o in first.items() if o.observed and fid < 1000}
        order = order_nearest_first(tcp, centroids)
        unseen = [f.fruit_id for f in self.world.fruits if f.fruit_id not in centroids]
        log.info("initial perception %.2f s: order %s, unseen %s", time.perf_counter() - t0, order, unseen)
        pending = order + unseen
        for pass_index in range(max(1, self.settings.max_passes)):
            deferred = []
            for k, fid in enumerate(targets(self, pending)):
                try:
                    rec = self.attempt(fid, pass_index, k)
                except Exception as exc:  # a bug or a physics fault in one fruit must not end the harvest
                    log.exception("fruit %d: attempt raised", fid)
                    rec = self._record(FruitRecord(fid, pass_index, k, "failed", f"error: {type(exc).__name__}: {exc}"))
                if rec.outcome in ("abstain", "not_observed"):
                    deferred.append(fid)
            pending = deferred
            if not pending:
                break
        summary = _summarise(self.records, len(self.world.fruits), time.perf_counter() - t_wall)
        return HarvestResult(self.records, summary, {
            "seed": int(self.world.seed), "method": self.settings.method, "profile": self.settings.profile,
            "alpha": self.settings.alpha, "neighbour_clouds": self.neighbour_clouds,
            "max_passes": self.settings.max_passes, "detector": self.settings.detector,
        })


def world_centroid(world, fid: int) -> np.ndarray:
    """True solid centroid (3,) [m, world] of fruit ``fid`` now."""
    T = world.fruit_pose(fid)
    return T[:3, :3] @ world.fruits[fid].shape.centroid() + T[:3, 3]


def plan_first_feasible(scene, fid: int, grasps: list, profile, max_grasps: int = 8) -> tuple[Any, int, list[str]]:
    """Plan the grasps in the decision's order (best score first, at most ``max_grasps``) until one is feasible.

    Returns (plan, or the first grasp's PlanFailure; index of the planned grasp or −1; ``stage:reason`` of each
    failed grasp).
    """
    from ..planning import PlanFailure, plan_pick

    first_failure, failures = None, []
    for i, g in enumerate(grasps[: max(1, int(max_grasps))]):
        plan = plan_pick(scene, fid, g, profile)
        if not isinstance(plan, PlanFailure):
            return plan, i, failures
        failures.append(f"{plan.stage}:{plan.reason}")
        first_failure = first_failure or plan
    return first_failure, -1, failures


class _LazyModel:
    """Hands ``decide`` a completion model that is only loaded when a strategy completes a cloud."""

    def __init__(self, harvester: Harvester):
        self._h = harvester

    def complete(self, *args, **kwargs):
        return self._h.model.complete(*args, **kwargs)


def run_harvest(scenario, settings: HarvestSettings | None = None, seed: int | None = None,
                neighbour_clouds: str = "completed", completion_model=None,
                on_record: ProgressFn | None = None, world_hook: Callable[[Any], None] | None = None,
                observer: Any = None) -> HarvestResult:
    """Build the scenario's world, harvest it and close it.

    Args:
        scenario: a :class:`~uncle_exec.world.scenario.Scenario`, a path or a shipped name.
        seed: overrides the scenario's seed (layout and run randomness).
        world_hook: called with the built world before and after the harvest (pictures).
        observer: a :class:`~uncle_exec.harvest.observe.HarvestObserver` (``--record``, ``--video``); the caller closes it.
    """
    from ..world import World

    settings = settings or HarvestSettings()
    world = World.build(scenario, seed=seed)
    try:
        world.settle(1.0)
        if world_hook:
            world_hook(world)
        rng = np.random.default_rng([int(world.seed), 7919])
        h = Harvester(world, settings, rng, completion_model, neighbour_clouds, on_record, observer=observer)
        result = h.run()
        if world_hook:
            world_hook(world)
        return result
    finally:
        world.close()


def run_trial(trial) -> dict[str, Any]:
    """One sweep trial (``uncle_exec.experiments.spec.TrialSpec``): a harvest of ``trial.fruit_per_trial`` fruit.

    Returns a JSON-able mapping with ``records`` (one per fruit decision) and ``summary``; wall-clock
    numbers sit under ``timings`` / ``seconds`` / ``wall_time_s`` / ``stage_seconds`` keys only.
    """
    import dataclasses

    from ..console import to_jsonable
    from ..world import load_scenario

    sc = load_scenario(trial.scenario)
    sc.fruit.count = int(trial.fruit_per_trial)
    sc.fruit.clusters = min(sc.fruit.clusters, sc.fruit.count)
    settings = HarvestSettings(method=trial.method, profile=trial.profile, alpha=float(trial.alpha),
                               counterfactual=trial.method == "uncle-grasp")  # the method with an LCB
    from .viz import trial_observers

    observer = trial_observers(trial.key)  # sweep --record / --video DIR: one file per trial
    try:
        res = run_harvest(sc, settings, seed=int(trial.seed), observer=observer)
    finally:
        outputs = observer.close()
    return {"records": [to_jsonable(dataclasses.asdict(r)) for r in res.records],
            "summary": to_jsonable(dataclasses.asdict(res.summary)),
            **({"outputs": {k: str(v) for k, v in outputs.items()}} if outputs else {})}
