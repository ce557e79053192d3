"""The harvest on the real Z1: camera frames → perception → decision → planning → safety layer → arm.

The same stages as the simulated loop (:mod:`uncle_exec.harvest.loop`), without a simulator: the scenario
gives the static scene and the robot base (:mod:`uncle_exec.real.scene`), frames come from a camera
source (:mod:`uncle_exec.real.perception`), fruit obstacles come from the observed clouds, and every
trajectory is generated with the safety layer's own limits (``SafetyLayer.trajectory_limits()``) at the
SDK period (0.002 s) and streamed through it to :class:`~uncle_exec.execution.z1.Z1Backend`.

The random stream is the simulated one: ``default_rng([seed, 7919])`` drawn in the same order
(first perception, then per fruit: perception, decision, and after a pick the frames of the hold until
still, whose last one is the next fruit's perception), so a recording rendered from the simulator gives
the decisions the simulated run takes on those frames.

Dry run (``dry_run=True``): nothing is sent and the arm is not needed. Every fruit is planned from the
arm's present joint state (the arm does not move between fruit), the pick and the place are
time-parameterised, each trajectory is streamed through the safety layer's dry run
(:func:`uncle_exec.execution.dryrun.dry_run`), consecutive trajectories must join within the stream-start
tolerance, and the trajectories are written as JSON next to the log. Outcomes: ``planned`` (everything
passed), ``abstain``, ``plan_failed`` (planner, time parameterisation or safety check; reason given),
``not_observed``.

Real run: the Z1 session starts at the folded home pose (q = 0, which the collision model cannot plan
from), so after a confirmation (type ``yes``) the arm first moves along a straight joint line to the ready
pose; then per fruit: open the jaws, transit,
approach, close, lift, retreat, re-plan the place from the measured joints, place, open, and hold over
the basket until the plant is still. A refused or aborted stream stops the run (the remaining fruit are
left untouched). Whether the fruit came off is checked on the hold's last frame: ``success`` means it is
no longer seen where it hung (the basket is not observed), ``failed`` says why not.

What the simulated executor does after a pick, the real one does with the same code: the place is planned
around the pick's neighbour fruit models and the static scene, around the static scene alone only when no
such path exists (:func:`~uncle_exec.harvest.transfer.plan_transfer_from`; ``plan.transfer`` for the place
planned from the retreat pose, ``execution.transfer`` for the one re-planned from the measured joints), and
after the jaws open the arm holds while the camera watches, until every fruit still to pick has kept its
perceived centre within 2 mm over 3 frames 0.2 s apart, at most 4 s
(:func:`~uncle_exec.harvest.settle.wait_until_still` on this camera and the arm's clock; ``execution.settle``:
waited s, frames, still or capped, spread).
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import UserError
from ..harvest.observe import NULL_OBSERVER
from ..harvest.settle import SETTLE, SettleSettings, wait_until_still
from ..harvest.transfer import plan_transfer_from
from ..harvest.loop import FruitRecord, HarvestResult, _summarise, decision_record, order_nearest_first, plan_first_feasible
from .perception import FrameFeed, PerceivedFrame, observe_frame, track
from .scene import basket_drop_pose, robot_base_pose, static_scene_specs

log = logging.getLogger(__name__)

REAL_OUTCOMES = ("success", "failed", "abstain", "not_observed", "plan_failed", "planned")
PHASES = ("transit", "approach", "lift", "retreat", "place")
ConfirmFn = Callable[[str], bool]


def ask_operator(message: str) -> bool:
    """Print ``message`` on stderr and read one line from stdin; True only for ``yes``."""
    sys.stderr.write(f"{message}\nType 'yes' to move the arm: ")
    sys.stderr.flush()
    return sys.stdin.readline().strip().lower() == "yes"


@dataclass
class RealHarvestSettings:
    """Knobs of a real (or dry-run) harvest.

    Attributes:
        method, profile, alpha, max_passes: as in :class:`~uncle_exec.harvest.loop.HarvestSettings`.
        detector: ``color`` or ``sim`` (simulator masks, only for frames that carry ``seg``; see
            :func:`~uncle_exec.real.perception.detect`).
        neighbour_clouds: ``completed`` (needs the completion weights; ``partial`` is used, and said,
            when they are missing) or ``partial``.
        dry_run: plan and check only (see the module docstring).
        plants: also model the scenario's procedural plants as obstacles (simulated recordings only).
        seed: the run's seed (default the scenario's).
        max_grasps: the decision's grasp and then its ranked alternatives are planned in order, up to this many.
    """

    method: str = "uncle-grasp"
    profile: str = "fruit_aware"
    alpha: float = 0.0
    max_passes: int = 2
    detector: str = "color"
    neighbour_clouds: str = "completed"
    dry_run: bool = True
    max_grasps: int = 8
    plants: bool = False
    seed: int | None = None


@dataclass
class RealHarvester:
    """One harvest of a real scene (or a replay of one).

    Args:
        scenario: the loaded scenario (static scene, robot base, basket).
        feed: where frames come from and with which camera pose.
        settings: see :class:`RealHarvestSettings`.
        out_dir: where ``trajectories/*.json`` are written (the log is written by the caller).
        backend: a connected :class:`~uncle_exec.execution.z1.Z1Backend` (real runs; unused in dry runs).
        robot: the :class:`~uncle_exec.robot.RobotModel` (loaded when None).
        confirm: asked once before the first motion (real runs); None = :func:`ask_operator`.
        body_to_fruit: simulator body → fruit ids of a simulated recording (stable ids, sim masks).
        known_fruit: fruit ids ``0 … n−1`` known to exist (simulated recordings); 0 on real scenes.
        q_start: arm joints [rad] for a dry run (default: the frame's stored ``q`` or ``q_ready``).
        arm_version: the Z1's controller version for a dry run's limits (a real run takes the backend's).
        settle: the hold until still after each pick (real runs).
    """

    scenario: Any
    feed: FrameFeed
    settings: RealHarvestSettings
    out_dir: Path
    backend: Any = None
    robot: Any = None
    confirm: ConfirmFn | None = None
    body_to_fruit: dict[int, int] = field(default_factory=dict)
    known_fruit: int = 0
    q_start: np.ndarray | None = None
    arm_version: str = "V3.6"
    completion_model: Any = None
    records: list[FruitRecord] = field(default_factory=list)
    observer: Any = None  # a harvest.observe.HarvestObserver (--record); None: nothing watches
    settle: SettleSettings = SETTLE

    def __post_init__(self) -> None:
        from ..execution.safety import SafetyLayer
        from ..execution.z1 import SDK_DT
        from ..execution.z1_config import intersect_limits
        from ..grasping.strategies import resolve_strategy
        from ..planning.profile import load_profile
        from ..planning.trajectory import z1_limits
        from ..robot import RobotModel

        s = self.settings
        if not s.dry_run and self.backend is None:
            raise UserError("a real harvest needs a connected Z1 backend (or use --dry-run)")
        self.robot = self.robot or RobotModel.load()
        self.profile = load_profile(s.profile)
        self.strategy = resolve_strategy(s.method)
        self.seed = int(self.scenario.seed if s.seed is None else s.seed)
        self.rng = np.random.default_rng([self.seed, 7919])  # the simulated harvest's stream
        self.T_world_base = robot_base_pose(self.scenario)
        self.static_specs = static_scene_specs(self.scenario, self.seed, plants=s.plants)
        self.drop_pose = basket_drop_pose(self.scenario)
        if self.backend is not None and not s.dry_run:
            self.safety = self.backend.safety
            self.dt = float(self.backend.dt)
        else:
            # the limits the arm's controller would apply (URDF ∩ its version's clamps)
            self.safety = SafetyLayer(intersect_limits(z1_limits(), None, None, self.arm_version), SDK_DT, None,
                                      self.robot.fk)
            self.dt = SDK_DT
        self.traj_limits = self.safety.trajectory_limits()
        self.stable_ids = bool(self.body_to_fruit)
        self.centroids: dict[int, np.ndarray] = {}
        self.neighbours_used = s.neighbour_clouds
        self._confirmed = False
        self.stopped: str | None = None
        self.trajectory_files: list[Path] = []
        self.observer = self.observer or NULL_OBSERVER
        self.clock_s = 0.0  # the run's motion clock [s]: streamed (or dry-run checked) trajectory time so far
        self._reuse: PerceivedFrame | None = None  # the hold's last frame: the next attempt's perception
        if self.backend is not None and not s.dry_run:
            self.backend.state_observers.append(self.observer.on_arm_state)
        self.observer.on_start(None, self.robot, self.T_world_base)
        if self.strategy.completion != "none" or s.neighbour_clouds == "completed":
            self._load_model(required=self.strategy.completion != "none")

    # ------------------------------------------------------------------ set-up helpers
    def _load_model(self, required: bool) -> None:
        if self.completion_model is not None:
            return
        from ..grasping.completion.model import CompletionModel

        try:
            self.completion_model = CompletionModel.load()
        except UserError as exc:
            if required:
                raise UserError(f"method {self.strategy.name} needs the completion model: {exc}") from None
            log.warning("completion weights missing (%s): neighbour fruit are modelled from their partial clouds", exc)
            self.neighbours_used = "partial (completion weights missing)"

    def arm_q(self, extras: dict[str, np.ndarray] | None = None) -> np.ndarray:
        """The arm's joints now [rad]: measured (real run), else given / recorded / ``q_ready``."""
        if not self.settings.dry_run:
            return np.asarray(self.backend.state().q, float).copy()
        if self.q_start is None:
            q = (extras or {}).get("q")
            self.q_start = np.asarray(q if q is not None else self.robot.q_ready, float).reshape(6).copy()
        return self.q_start.copy()

    def _write_trajectory(self, name: str, traj) -> Path:
        path = self.out_dir / "trajectories" / f"{name}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        from ..results_io import write_atomic

        write_atomic(path, traj.to_json())
        self.trajectory_files.append(path)
        return path

    # ------------------------------------------------------------------ perception
    def perceive(self, rng: np.random.Generator | None = None) -> PerceivedFrame:
        """Read the next frame and observe it (``rng`` defaults to the run's stream)."""
        frame, extras, index = self.feed.read()
        obs, used = observe_frame(frame, rng if rng is not None else self.rng, self.settings.alpha,
                                  self.settings.detector, self.body_to_fruit, self.known_fruit)
        self.observer.on_perception(self._now(), frame, obs)
        return PerceivedFrame(frame, obs, used, index, extras)

    def _obstacles(self, target_instance: int, observations: dict[int, Any]) -> list:
        from ..planning import fruit_obstacles_from_cloud

        specs = list(self.static_specs)
        for iid, o in observations.items():
            if iid == target_instance or not o.observed or len(o.points_world) < 10:
                continue
            cloud = o.points_world
            if self.neighbours_used == "completed":
                cloud = self.completion_model.complete(cloud, k=1, rng=np.random.default_rng(iid), dropout=False).mean
            specs.append(fruit_obstacles_from_cloud(cloud, iid, self.profile.obstacle_representation,
                                                    self.profile.clearance))
        return specs

    # ------------------------------------------------------------------ one fruit
    def _record(self, rec: FruitRecord) -> FruitRecord:
        self.records.append(rec)
        log.info("fruit %d pass %d: %s (%s)", rec.fruit_id, rec.pass_index, rec.outcome, rec.reason)
        self.observer.on_record(rec, self._now())
        return rec

    def _now(self) -> float:
        """The run's clock [s]: the arm's stream clock on a real run, streamed trajectory time in a dry run."""
        if self.backend is not None and not self.settings.dry_run:
            return float(self.backend.state().t)
        return self.clock_s

    def attempt(self, fid: int, pass_index: int, order: int) -> FruitRecord:
        """Perceive, decide, plan, check (and in a real run execute) one target; always returns a record."""
        from ..grasping.decision import decide

        timings: dict[str, float] = {}
        rec = FruitRecord(fruit_id=fid, pass_index=pass_index, order=order, outcome="failed", reason="")
        self.observer.on_attempt(fid, pass_index, self._now())
        t0 = time.perf_counter()
        pf, self._reuse = self._reuse or self.perceive(), None  # nothing moved since the hold's last frame
        timings["perception"] = time.perf_counter() - t0
        obs = track(fid, self.centroids.get(fid), pf.observations, self.stable_ids)
        if obs is None or not obs.observed:
            rec.outcome, rec.timings = "not_observed", timings
            rec.reason = (obs.reason if obs is not None else None) or "not seen again in this frame"
            return self._record(rec)
        self.centroids[fid] = obs.centroid_world.copy()
        t0 = time.perf_counter()
        d = decide(obs, self.strategy.name, self.completion_model, self.rng, alpha=self.settings.alpha,
                   keep_artifacts=self.observer.wants_details)
        timings["decision"] = time.perf_counter() - t0
        self.observer.on_decision(fid, d, obs, self._now())
        for stage, sec in d.timings.items():
            timings[f"decision.{stage}"] = float(sec)
        rec.decision = {**decision_record(d, obs), "frame": int(pf.frame_index), "detector": pf.detector,
                        "instance_id": int(obs.instance_id)}
        if not d.attempt or d.grasp is None:
            rec.outcome, rec.reason, rec.timings = "abstain", d.reason, timings
            return self._record(rec)
        rec.attempted = True
        rec.decision["grasp_position"] = [float(v) for v in d.grasp.pose[:3, 3]]
        rec.decision["grasp_width"] = float(d.grasp.width)
        trajs = self._plan(fid, obs.instance_id, [d.grasp] + list(d.alternatives), pf, rec, timings, pf.extras)
        if trajs is not None:
            if self.settings.dry_run:
                self._check(trajs, rec)
            else:
                self._execute(fid, trajs, rec, timings)
        rec.timings = timings
        return self._record(rec)

    def _plan(self, fid: int, instance: int, grasp: list, pf: PerceivedFrame, rec: FruitRecord, timings: dict[str, float],
              extras: dict[str, np.ndarray]) -> dict[str, Any] | None:
        """Pick and place paths → trajectories (``None`` and a ``plan_failed`` record on failure)."""
        from ..planning import PlanFailure, PlanningScene
        from ..planning.trajectory import TrajectoryError, parameterize_segments

        t0 = time.perf_counter()
        q0 = self.arm_q(extras)
        obstacles = self._obstacles(instance, pf.observations)
        grasps = grasp if isinstance(grasp, list) else [grasp]
        plan, used, failures = plan_first_feasible(PlanningScene(self.robot, self.T_world_base, obstacles, q0), fid,
                                                   grasps, self.profile, self.settings.max_grasps)
        if isinstance(plan, PlanFailure):
            timings["planning"] = time.perf_counter() - t0
            rec.outcome, rec.reason = "plan_failed", str(plan)
            rec.plan = {"status": "failed", "stage": plan.stage, "reason": plan.reason, "detail": plan.detail,
                        "seconds": timings["planning"], "checks": plan.checks, "grasps_tried": failures}
            return None
        place, transfer = self._plan_transfer(plan.q_retreat, obstacles, plan.attached_radius)
        timings["planning"] = time.perf_counter() - t0
        rec.plan = {"status": "ok", "method": plan.method, "seconds": timings["planning"], "checks": plan.checks,
                    "timings": {k: float(v) for k, v in plan.timings.items()}, "q_start": q0.tolist(),
                    "finger_width": float(plan.finger_width), "attached_radius": float(plan.attached_radius),
                    "grasp_rank": used, "grasps_tried": failures + ["ok"], "transfer": transfer}
        if isinstance(place, PlanFailure):
            rec.outcome, rec.reason = "plan_failed", f"place: {place}"
            rec.plan.update({"status": "failed", "stage": "place", "reason": place.reason, "detail": place.detail})
            return None
        try:
            t0 = time.perf_counter()
            trajs = dict(parameterize_segments([*plan.segments, place], self.traj_limits, self.dt))
            timings["trajectory"] = time.perf_counter() - t0
        except TrajectoryError as exc:
            rec.outcome, rec.reason = "plan_failed", f"trajectory: {exc}"
            rec.plan["status"] = "failed"
            return None
        rec.plan["trajectory_s"] = {k: float(t.duration) for k, t in trajs.items()}
        self.observer.on_plan(fid, plan, obstacles, trajs, self._now())
        files = {k: str(self._write_trajectory(f"pass{rec.pass_index}_fruit{fid}_{k}", t).relative_to(self.out_dir))
                 for k, t in trajs.items()}
        rec.plan["trajectories"] = files
        return {"trajs": trajs, "plan": plan, "q0": q0, "obstacles": obstacles}

    def _plan_transfer(self, q: np.ndarray, pick_obstacles: list, attached_radius: float) -> tuple[Any, dict]:
        """The place from ``q`` around the pick's neighbour models and the static scene (as the simulated executor
        plans it, :func:`~uncle_exec.harvest.transfer.plan_transfer_from`); (path or PlanFailure, what it was
        planned around)."""
        return plan_transfer_from(self.robot, self.T_world_base, list(self.static_specs), q, self.drop_pose,
                                  self.profile, pick_obstacles, attached_radius)

    def _check(self, planned: dict[str, Any], rec: FruitRecord) -> None:
        """Dry run: every trajectory through the safety layer, joined end to start."""
        from ..execution.dryrun import dry_run

        trajs, q_prev = planned["trajs"], planned["q0"]
        tol = 0.02
        checks: dict[str, Any] = {}
        problems: list[str] = []
        for name in PHASES:
            tr = trajs[name]
            gap = float(np.max(np.abs(tr.q[0] - q_prev)))
            rep, violations = dry_run(tr, self.safety.limits, self.safety.cfg, self.robot.fk, phase=name)
            self.observer.on_motion(name, tr, self.clock_s)
            self.clock_s += float(rep.duration)
            checks[name] = {"ok": bool(rep.ok and not violations), "reason": rep.reason, "n_commands": rep.n_commands,
                            "duration_s": float(rep.duration), "violations": len(violations), "start_gap_rad": gap,
                            "clamped": int(rep.clamped)}
            if gap > tol:
                problems.append(f"{name} starts {gap:.4f} rad from where the arm would be")
            if not rep.ok or violations:
                first = f", first {violations[0].kind} at sample {violations[0].index}" if violations else ""
                problems.append(f"{name}: {rep.reason} ({len(violations)} violations{first})")
            q_prev = tr.q[-1]
        rec.execution = {"dry_run": checks}
        if problems:
            rec.outcome, rec.reason = "plan_failed", "safety check: " + "; ".join(problems)
        else:
            total = sum(c["duration_s"] for c in checks.values())
            rec.outcome, rec.reason = "planned", f"pick and place planned and passed the safety layer ({total:.2f} s of motion)"

    # ------------------------------------------------------------------ real motion
    def _confirm_once(self, fid: int, trajs: dict[str, Any], message: str | None = None) -> bool:
        if self._confirmed:
            return True
        total = sum(float(trajs[n].duration) for n in PHASES) if trajs else 0.0
        msg = message or (f"About to move the Z1 for fruit {fid}: {', '.join(PHASES)} ({total:.1f} s of motion). "
                          "Keep the e-stop within reach.")
        ok = (self.confirm or ask_operator)(msg)
        self._confirmed = bool(ok)
        return self._confirmed

    def _execute(self, fid: int, planned: dict[str, Any], rec: FruitRecord, timings: dict[str, float]) -> None:
        from ..planning import PlanFailure
        from ..planning.trajectory import parameterize_segments

        trajs, plan, backend, robot = planned["trajs"], planned["plan"], self.backend, self.robot
        if not self._confirm_once(fid, trajs):
            rec.outcome, rec.reason = "failed", "the operator did not confirm the first motion: nothing moved"
            self.stopped = rec.reason
            return
        t_exec = time.perf_counter()
        reports: dict[str, Any] = {}
        force = float(robot.gripper_max_force)

        def run(name: str, traj) -> bool:
            rep = backend.execute(traj, phase=name)
            reports[name] = {"ok": bool(rep.ok), "reason": rep.reason, "n_commands": int(rep.n_commands),
                             "duration_s": float(rep.duration), "max_tracking_error": float(np.max(rep.max_tracking_error))}
            rec.robot_time_s += float(rep.duration)
            if not rep.ok:
                rec.reason = f"{name}: {rep.reason}"
                self.stopped = f"fruit {fid}: {rec.reason}"
            return bool(rep.ok)

        ok = True
        backend.gripper(float(plan.finger_width) or robot.gripper_max_width, force)
        for name in ("transit", "approach"):
            ok = ok and run(name, trajs[name])
        if ok:
            grip = backend.gripper(0.0, force)
            rec.execution["grip"] = {"width": float(grip.width), "contact": bool(grip.contact), "reason": grip.reason}
            for name in ("lift", "retreat"):
                ok = ok and run(name, trajs[name])
        if ok:
            q = np.asarray(backend.state().q, float)
            place, rec.execution["transfer"] = self._plan_transfer(q, planned["obstacles"], plan.attached_radius)
            if isinstance(place, PlanFailure):
                ok, rec.reason = False, f"place re-plan from the measured joints: {place}"
            else:
                (_, tr), = parameterize_segments([place], self.traj_limits, self.dt)
                self._write_trajectory(f"pass{rec.pass_index}_fruit{fid}_place_executed", tr)
                ok = run("place", tr)
            backend.gripper(robot.gripper_max_width, force)
        timings["execution"] = time.perf_counter() - t_exec
        rec.execution["streams"] = reports
        rec.execution["ok"] = bool(ok)
        if "grip" in rec.execution and self.stopped is None:
            # the jaws closed on the plant and opened again: hold until it is still (its last frame is the next look)
            t0 = time.perf_counter()
            rec.execution["settle"] = self.hold_until_still(fid)
            timings["settle"] = time.perf_counter() - t0
        if not ok:
            rec.outcome = "failed"
            return
        # is the fruit gone from where it hung? (the hold's last frame)
        last = self._reuse if self._reuse is not None else self.perceive()
        still = track(fid, self.centroids.get(fid), last.observations, self.stable_ids)
        rec.detached = still is None or not still.observed
        if rec.detached:
            rec.outcome, rec.reason = "success", "picked and placed; the fruit is no longer seen where it hung (basket not observed)"
        else:
            rec.outcome, rec.reason = "failed", "not detached: the fruit is still seen where it hung"

    def hold_until_still(self, fid: int) -> dict:
        """Hold the arm (the SDK's thread keeps it stiff) until the fruit still to pick are still in the camera:
        :func:`~uncle_exec.harvest.settle.wait_until_still` on this feed and the arm's clock.

        Watched: every fruit of :attr:`centroids` but ``fid`` and those detached earlier, each tracked from where
        it was seen last (:func:`~uncle_exec.real.perception.track`: the same id with simulator ids, else the
        nearest detection within :data:`~uncle_exec.real.perception.TRACK_GATE`). Their centroids are updated to
        the last frame, which becomes the next attempt's perception.

        Returns:
            The hold's record (``waited_s`` after the first ``hold_s``, ``frames``, ``still``: False when it ran to
            ``max_wait_s``, ``spread_mm``, ``moving``).
        """
        clock = self.backend.clock
        gone = {int(fid)} | {int(r.fruit_id) for r in self.records if r.detached}
        seen = {k: c.copy() for k, c in self.centroids.items() if k not in gone}

        def perceive() -> tuple[PerceivedFrame, dict[int, np.ndarray]]:
            pf = self.perceive()
            centres = {}
            for k in seen:
                o = track(k, seen[k], pf.observations, self.stable_ids)
                if o is not None and o.observed:
                    centres[k] = seen[k] = np.asarray(o.centroid_world, float).copy()
            return pf, centres

        out, self._reuse = wait_until_still(perceive, clock.now, lambda s: clock.sleep_until(clock.now() + s),
                                            self.settle)
        self.centroids.update(seen)
        return out

    def leave_home(self) -> None:
        """Real run from the folded home pose: confirm, then a straight joint move to ``q_ready``."""
        at_home = getattr(self.backend, "at_home", None)
        if self.settings.dry_run or at_home is None or not at_home():
            return
        msg = ("About to unfold the Z1 from its home pose to the ready pose (a straight joint move), then pick "
               "fruit. Keep the e-stop within reach.")
        if not self._confirm_once(-1, {}, msg):
            self.stopped = "the operator did not confirm the first motion: nothing moved"
            return
        rep = self.backend.move_to(self.robot.q_ready, phase="leave_home")
        log.info("left home: %s (%d commands, %.2f s)", rep.reason, rep.n_commands, rep.duration)
        if not rep.ok:
            self.stopped = f"leaving the home pose: {rep.reason}"

    # ------------------------------------------------------------------ the loop
    def run(self) -> HarvestResult:
        """Nearest-first from the TCP, abstentions revisited on later passes (as the simulated loop)."""
        t_wall = time.perf_counter()
        self.leave_home()
        first = self.perceive()
        q = self.arm_q(first.extras)
        tcp = (self.T_world_base @ self.robot.fk(q))[:3, 3]
        centroids = {fid: o.centroid_world for fid, o in first.observations.items()
                     if o.observed and (fid < 1000 or not self.stable_ids)}
        self.centroids = {k: v.copy() for k, v in centroids.items()}
        order = order_nearest_first(tcp, centroids)
        unseen = [fid for fid in range(self.known_fruit) if fid not in centroids]
        log.info("initial perception: order %s, unseen %s", order, unseen)
        pending = [] if self.stopped else order + unseen
        for pass_index in range(max(1, self.settings.max_passes)):
            deferred = []
            for k, fid in enumerate(pending):
                rec = self.attempt(fid, pass_index, k)
                if self.stopped:
                    break
                if rec.outcome in ("abstain", "not_observed"):
                    deferred.append(fid)
            pending = deferred
            if not pending or self.stopped:
                break
        n_fruit = max(self.known_fruit, len(set(order) | set(unseen)))
        summary = _summarise(self.records, n_fruit, time.perf_counter() - t_wall)
        s = self.settings
        return HarvestResult(self.records, summary, {
            "seed": self.seed, "method": self.strategy.name, "profile": s.profile, "alpha": s.alpha,
            "neighbour_clouds": self.neighbours_used, "max_passes": s.max_passes, "detector": s.detector,
            "backend": "z1", "dry_run": bool(s.dry_run), "dt": self.dt, "plants_modelled": bool(s.plants),
            "frames_read": self.feed.count, "stopped": self.stopped,
        })
