"""The real-robot harvest path on frames rendered from the simulator and saved to disk.

Reference for the decisions: the simulated perception (``perceive`` on the live world, given the same
frames) and ``decide``, drawn from the simulated harvest's random stream in the simulated loop's order.
"""

import dataclasses
import json
from dataclasses import replace
import sys
from pathlib import Path

import numpy as np
import pytest

from uncle_exec.errors import UserError
from uncle_exec.execution.safety import SafetyConfig, SafetyLayer
from uncle_exec.geometry import invert_pose
from uncle_exec.grasping.decision import decide
from uncle_exec.harvest.loop import FruitRecord, order_nearest_first
from uncle_exec.perception import perceive
from uncle_exec.perception.camera import render_frame
from uncle_exec.perception.sources import RecordedSource
from uncle_exec.planning.trajectory import JointTrajectory, z1_limits
from uncle_exec.real.cli import run_real_harvest
from uncle_exec.real.harvest import REAL_OUTCOMES, RealHarvestSettings
from uncle_exec.real.perception import record_sim_scene
from uncle_exec.world import World, load_scenario


DOUBLES = str(Path(__file__).parent / "doubles")
SCENARIO = "greenhouse"


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """The settled greenhouse world (kept for the reference) and a 2-frame recording of it."""
    sc = load_scenario(SCENARIO)
    rec = record_sim_scene(sc, tmp_path_factory.mktemp("rec") / "frames", frames=2)
    world = World.build(sc)
    world.settle(1.0)
    yield sc, world, rec
    world.close()


def simulated_decisions(world, frames, method, detector, alpha=0.0, passes=2):
    """(fruit id, pass, Decision) in the simulated loop's order on ``frames`` (the last one repeats)."""
    rng = np.random.default_rng([int(world.seed), 7919])
    it = iter(frames)

    def frame():
        nonlocal last
        last = next(it, last)
        return last

    last = None
    first = {o.instance_id: o for o in perceive(world, rng, alpha, detector, frame=frame())}
    cents = {f: o.centroid_world for f, o in first.items() if o.observed and f < 1000}
    pending = order_nearest_first(world.arm.tcp_pose_world()[:3, 3], cents)
    pending += [f.fruit_id for f in world.fruits if f.fruit_id not in cents]
    out = []
    for p in range(passes):
        deferred = []
        for fid in pending:
            obs = {o.instance_id: o for o in perceive(world, rng, alpha, detector, frame=frame())}.get(fid)
            if obs is None or not obs.observed:
                out.append((fid, p, None))
                deferred.append(fid)
                continue
            d = decide(obs, method, None, rng, alpha=alpha)
            out.append((fid, p, d))
            if not d.attempt:
                deferred.append(fid)
        pending = deferred
        if not pending:
            break
    return out


def test_static_scene_and_drop_pose_match_the_world(scene):
    from uncle_exec.real.scene import basket_drop_pose, robot_base_pose, static_scene_specs

    sc, world, _ = scene
    by_name = {s.name: s for s in world.static_obstacle_specs()}
    with_plants = static_scene_specs(sc, plants=True)
    for s in with_plants:
        w = by_name[s.name]
        assert s.shape == w.shape and np.allclose(s.pose, w.pose) and np.allclose(s.size, w.size)
    # what the world has beyond these is exactly the plant's moving stems: one peduncle per fruit and the truss
    # segments they hang from (they move with the fruit, so on the real arm they come from perception)
    extra = {n for n in by_name if n not in {s.name for s in with_plants}}
    assert {n for n in extra if n.startswith("peduncle_")} == {f"peduncle_{i}" for i in range(len(world.fruits))}
    assert all(n.startswith(("peduncle_", "truss_")) and by_name[n].kind == "stem" for n in extra)
    assert any(n.startswith("truss_") for n in extra)
    bare = static_scene_specs(sc)
    assert bare and all(s.kind not in ("leaf", "stem") for s in bare)
    assert {s.name for s in bare} >= {"gutter_front", "pedestal", "basket_floor"}
    assert np.allclose(basket_drop_pose(sc), world.basket_drop_pose())
    assert np.allclose(robot_base_pose(sc), world.T_world_base)


def test_recorded_frames_are_the_simulator_frames(scene):
    _, world, rec = scene
    live = render_frame(world.client, world.camera_spec())
    saved = RecordedSource(rec).record(0).frame
    assert np.array_equal(saved.depth, live.depth) and np.array_equal(saved.seg, live.seg)
    assert np.allclose(saved.T_world_cam, live.T_world_cam)


@pytest.mark.parametrize("method,detector", [("sampler-partial", "color"), ("centroid-partial", "sim")])
def test_dry_run_replay_takes_the_simulated_decisions(scene, tmp_path, method, detector):
    sc, world, rec = scene
    settings = RealHarvestSettings(method=method, detector=detector, neighbour_clouds="partial", dry_run=True)
    result, h = run_real_harvest(sc, f"recorded:{rec}", settings, tmp_path)
    frames = [r.frame for r in RecordedSource(rec)]
    ref = simulated_decisions(world, frames, method, detector)
    assert [(r.fruit_id, r.pass_index) for r in result.records] == [(f, p) for f, p, _ in ref]
    for r, (_, _, d) in zip(result.records, ref):
        assert r.outcome in REAL_OUTCOMES
        if d is None:
            assert r.outcome == "not_observed"
            continue
        assert r.decision["attempt"] == d.attempt and r.decision["reason"] == d.reason
        assert r.decision["n_candidates"] == d.n_candidates and r.decision["eps_k"] == [float(e) for e in d.eps_k]
        if d.attempt:
            assert np.array_equal(r.decision["grasp_position"], d.grasp.pose[:3, 3])
            assert r.outcome in ("planned", "plan_failed") and r.reason
        else:
            assert r.outcome == "abstain"
    assert any(r.outcome == "planned" for r in result.records)
    assert result.config["dry_run"] and result.summary.n_fruit == len(world.fruits)
    # every written trajectory re-checked independently: SDK period, joins, no safety-layer violation
    layer = SafetyLayer(z1_limits(), 0.002, SafetyConfig(), h.robot.fk)
    for r in (r for r in result.records if r.outcome == "planned"):
        q_prev = np.asarray(r.plan["q_start"])
        for phase in ("transit", "approach", "lift", "retreat", "place"):
            tr = JointTrajectory.from_json(tmp_path / r.plan["trajectories"][phase])
            assert tr.dt == 0.002 and np.max(np.abs(tr.q[0] - q_prev)) < 1e-6
            assert layer.check_trajectory(tr, q_start=tr.q[0]) == []
            q_prev = tr.q[-1]


def test_handeye_gives_the_recorded_camera_pose(scene):
    from uncle_exec.perception.handeye import HandEyeResult, Residuals
    from uncle_exec.real.cli import camera_pose_fn
    from uncle_exec.real.perception import FrameFeed

    _, world, rec = scene
    r0 = RecordedSource(rec).record(0)
    q, T_wc, T_wb = r0.extras["q"], r0.frame.T_world_cam, world.T_world_base
    res = Residuals(translation_rms_mm=0, translation_max_mm=0, rotation_rms_deg=0, rotation_max_deg=0, reprojection_rms_px=0)
    T_fc = invert_pose(T_wb @ world.robot.fk_frames(q)["link06"]) @ T_wc
    for he in (HandEyeResult(mode="eye-in-hand", method="x", T_flange_cam=T_fc.tolist(), n_views=0, n_used=0, residuals=res),
               HandEyeResult(mode="eye-to-hand", method="x", T_base_cam=(invert_pose(T_wb) @ T_wc).tolist(), n_views=0,
                             n_used=0, residuals=res)):
        wrong_q = lambda: np.zeros(6)  # noqa: E731 - the recorded q must win over the arm's
        frame, _, _ = FrameFeed(RecordedSource(rec), camera_pose_fn(he, world.robot, T_wb, wrong_q)).read()
        assert np.allclose(frame.T_world_cam, T_wc, atol=1e-9)


@pytest.fixture
def sdk():
    """The SDK double with the controller double started PASSIVE at home (as after power-on)."""
    sys.path.insert(0, DOUBLES)
    for m in ("unitree_arm_interface", "z1_controller_double", "z1_harvest_dryrun"):
        sys.modules.pop(m, None)
    import unitree_arm_interface as mod

    mod.start_controller()
    yield mod
    mod.shutdown()
    for m in ("unitree_arm_interface", "z1_controller_double", "z1_harvest_dryrun"):
        sys.modules.pop(m, None)
    sys.path.remove(DOUBLES)


@pytest.mark.slow
@pytest.mark.realtime  # streams to the controller double in real time: run alone (Makefile)
def test_a_whole_recorded_harvest_through_the_controller_double(scene, sdk, tmp_path):
    """The real-arm path in wall time (about 30 s): start at home, unfold, pick and place, holds while
    perceiving and planning and until the plant is still, return home; judged on the controller double's packet log."""
    from z1_harvest_dryrun import run_through_double

    sc, world, rec = scene
    s = run_through_double("greenhouse", rec, tmp_path)
    log = s["packet_log"]
    assert s["confirmations"] == 1  # asked once, before the first motion (leaving home)
    assert s["streams"] >= 5 and s["streams_ok"] >= 5, s["stopped"]
    assert log["limp_packets_away_from_rest"] == 0 and log["falls_to_passive_on_timeout"] == 0
    assert log["max_hold_offset_rad"] <= 0.05
    assert log["final_state"] == "JOINTCTRL" and max(abs(v) for v in log["final_q"]) < 1e-6, (
        log["final_state"], s["stopped"], s["back_to_start_s"], s["session"][-6:])
    assert s["longest_sdk_call_s"] < 2.0
    # the recording does not change, so a picked fruit is still seen where it hung: an honest failure
    assert all(o in ("failed", "abstain", "not_observed", "plan_failed") for _, o in s["outcomes"])
    # after each pick the arm held over the basket until the (unchanging) scene was seen still: 3 frames; the place
    # was planned around the neighbour models (or, failing that, the static scene)
    assert s["holds"] and all(h["still"] and h["frames"] == 3 for h in s["holds"]), s["holds"]
    assert len(s["transfers"]) == len(s["holds"]) and all(t["around"] in ("neighbours", "static") for t in s["transfers"])


@pytest.mark.realtime  # streams to the controller double in real time: run alone (Makefile)
def test_declined_confirmation_moves_nothing(scene, sdk, tmp_path):
    mod = sdk
    sc, _, rec = scene
    settings = RealHarvestSettings(method="centroid-partial", detector="sim", neighbour_clouds="partial", dry_run=False)
    result, h = run_real_harvest(sc, f"recorded:{rec}", settings, tmp_path, confirm=lambda msg: False)
    # the session held the home pose (and returned to it on close); nothing else was ever commanded
    arm = h.backend.arm
    cmds = [r for r in arm.records if r.name == "setArmCmd"]
    assert cmds and all(np.array_equal(c.args[0], np.zeros(6)) and not np.any(c.args[1]) for c in cmds)
    assert all(r.args == (0.0, 0.0, 0.0) for r in arm.records if r.name == "setGripperCmd")
    assert result.config["stopped"] and "did not confirm" in result.config["stopped"] and not result.records
    assert mod.current.state == mod.ctl.JOINTCTRL and not mod.ctl.limp_away_from_rest(mod.current)


def test_without_the_sdk_a_clear_message(scene, monkeypatch, tmp_path):
    from uncle_exec.cli import main

    monkeypatch.delitem(sys.modules, "unitree_arm_interface", raising=False)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if "doubles" not in p])
    sc, _, rec = scene
    with pytest.raises(UserError, match="z1_sdk") as exc:
        run_real_harvest(sc, f"recorded:{rec}", RealHarvestSettings(dry_run=False), tmp_path)
    assert "--dry-run" in str(exc.value)
    assert main(["harvest", SCENARIO, "--backend", "z1", "--camera", f"recorded:{rec}", "--out", str(tmp_path / "o")]) == 2
    assert not (tmp_path / "o").exists()


def test_cli_dry_run_writes_the_simulated_log_format(scene, tmp_path, capsys):
    from uncle_exec.cli import main

    _, _, rec = scene
    out = tmp_path / "run"
    rc = main(["harvest", SCENARIO, "--backend", "z1", "--camera", f"recorded:{rec}", "--dry-run", "--method",
               "centroid-partial", "--neighbours", "partial", "--passes", "1", "--out", str(out), "--json"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    lines = [json.loads(x) for x in (out / "harvest.jsonl").read_text().splitlines()]
    summary = json.loads((out / "summary.json").read_text())
    sim_keys = {f.name for f in dataclasses.fields(FruitRecord)}  # the simulated harvest's record, field for field
    assert {"fruit_id", "outcome", "decision", "plan", "execution", "obstacle_hits", "in_basket"} <= sim_keys
    assert lines and all(set(x) == sim_keys for x in lines)
    assert set(summary) == {"config", "summary"} and summary["config"]["dry_run"] is True
    assert summary["summary"]["n_fruit"] == doc["summary"]["n_fruit"] == 5
    assert {x["outcome"] for x in lines} <= set(REAL_OUTCOMES)


def test_bad_camera_and_realsense_without_handeye(scene, tmp_path):
    sc, _, _ = scene
    with pytest.raises(UserError, match="unknown camera"):
        run_real_harvest(sc, "webcam", RealHarvestSettings(), tmp_path)
    with pytest.raises(UserError, match="--handeye"):
        run_real_harvest(sc, "realsense", RealHarvestSettings(), tmp_path)
    with pytest.raises(UserError, match="not a recording"):
        run_real_harvest(sc, f"recorded:{tmp_path}", RealHarvestSettings(method="centroid-partial"), tmp_path)


def _z1_virtual_arm(robot):
    """The Z1 backend's own dry run (no SDK: an ideal arm through the safety layer, a virtual clock that jumps),
    standing at the ready pose."""
    from uncle_exec.execution.clock import VirtualClock
    from uncle_exec.execution.z1 import Z1Backend
    from uncle_exec.planning.trajectory import time_parameterize

    backend = Z1Backend(fk=robot.fk, dry_run=True, clock=VirtualClock())
    q = robot.q_ready
    assert backend.execute(time_parameterize(np.array([q, q]), z1_limits(), 0.002)).ok  # one sample: it stands there
    return backend


class _Perceptions:
    """Counts the perceptions of a harvest (the observer hook is called once per frame perceived)."""

    wants_details = False

    def __init__(self):
        self.n = 0

    def __getattr__(self, name):
        return lambda *a, **k: {} if name == "close" else None

    def on_perception(self, t, frame, observations):
        self.n += 1


def test_the_real_hold_waits_until_the_frames_agree_and_is_capped(tmp_path):
    """The real arm's hold after a pick on frames where one fruit moves: it goes on once every fruit still to pick
    kept its perceived centre within 2 mm over 3 frames 0.2 s apart (on the arm's clock), waits a whole window
    after a far spread, ignores the fruit it excludes, and ends at its cap while the scene keeps moving."""
    import pybullet as p

    from uncle_exec.harvest.settle import SETTLE
    from uncle_exec.perception.sources import FrameRecorder, SimCameraSource
    from uncle_exec.real.harvest import RealHarvester
    from uncle_exec.real.perception import FrameFeed, body_map

    sc = load_scenario(SCENARIO)
    # offsets [mm] of one fruit along world y, one per frame: frame 0 at rest (the first perception), then the holds
    hold0 = [5.0, -5.0, 3.0]                                  # the moving fruit is the one excluded: 3 frames
    hold1 = [5.0, -5.0, 3.0, 0.5, 0.0, 0.0]                   # spread 10 mm > 8 mm: a 0.6 s wait, then 3 frames agree
    hold2 = [1.5, -1.5] * 3                                   # 3 mm: never still, never far: capped (at 1 s here)
    with World.build(sc) as world:
        world.settle(1.0)
        moved = world.fruits[0].fruit_id
        body = world.fruits[moved].body_id
        pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=world.client)
        meta = {"source": "sim", "seed": int(world.seed), "n_fruit": len(world.fruits),
                "body_to_fruit": {str(b): int(f) for b, f in world.body_to_fruit.items()}}
        src = SimCameraSource(world, np.random.default_rng(world.seed))
        q = world.arm.get_q()
        with FrameRecorder(tmp_path / "frames", meta) as rec:
            for dy in [0.0] + hold0 + hold1 + hold2:
                p.resetBasePositionAndOrientation(body, [pos[0], pos[1] + 1e-3 * dy, pos[2]], orn,
                                                  physicsClientId=world.client)
                rec.write(src.read(), q=q, T_base_tcp=world.robot.fk(q))
        robot = world.robot
    source = RecordedSource(tmp_path / "frames")
    backend = _z1_virtual_arm(robot)
    h = RealHarvester(sc, FrameFeed(source), RealHarvestSettings(method="centroid-partial", detector="sim",
                      neighbour_clouds="partial", dry_run=False, seed=int(meta["seed"])), tmp_path, backend=backend,
                      robot=robot, body_to_fruit=body_map(meta), known_fruit=len(meta["body_to_fruit"]))
    first = h.perceive()
    h.centroids = {f: o.centroid_world.copy() for f, o in first.observations.items() if o.observed}
    other = next(f for f in h.centroids if f != moved)
    assert moved in h.centroids and len(h.centroids) >= 2
    t0 = backend.clock.now()

    out = h.hold_until_still(moved)  # the moving fruit is the one just picked: only the others are watched
    assert out["still"] and out["frames"] == SETTLE.frames and h._reuse.frame_index == 3
    assert out["waited_s"] == pytest.approx(2 * SETTLE.period_s)
    assert backend.clock.now() - t0 == pytest.approx(SETTLE.hold_s + 2 * SETTLE.period_s)

    out = h.hold_until_still(other)
    assert out["still"] and out["frames"] == 6 and h._reuse.frame_index == 3 + 6
    # frames at 0, 0.2, 0.4 s (10 mm apart: far), a whole window later at 1.0, then 1.2 and 1.4 s (agreeing)
    assert out["waited_s"] == pytest.approx(2 * SETTLE.period_s + SETTLE.frames * SETTLE.period_s + 2 * SETTLE.period_s)
    assert out["spread_mm"] < 1.0
    # the watched fruit's centroid is now where the last frame saw it (back at rest, within the perception noise)
    assert np.linalg.norm(h.centroids[moved] - first.observations[moved].centroid_world) < 1e-3

    h.settle = replace(SETTLE, max_wait_s=1.0)  # the cap as it works at 4 s, in fewer frames
    out = h.hold_until_still(other)
    assert not out["still"] and out["moving"] == moved and out["frames"] == 6  # a frame at 0, 0.2, …, 1.0 s
    assert out["waited_s"] == pytest.approx(1.0) and 2.0 < out["spread_mm"] < 8.0


def test_a_real_run_holds_after_each_pick_and_places_around_the_neighbours(scene, tmp_path):
    """The real-arm execution path (Z1 backend without the SDK: its virtual arm and clock) on the still recording:
    after each pick the hold ends after 3 frames, the last one is the next attempt's perception, and the place is
    planned around the pick's neighbour models, as the records say."""
    from uncle_exec.harvest.settle import SETTLE
    from uncle_exec.real.harvest import RealHarvester
    from uncle_exec.real.perception import FrameFeed, body_map

    sc, world, rec = scene
    source = RecordedSource(rec)
    seen = _Perceptions()
    h = RealHarvester(sc, FrameFeed(source), RealHarvestSettings(method="centroid-partial", detector="sim",
                      neighbour_clouds="partial", dry_run=False, max_passes=1, plants=True,
                      seed=int(source.metadata["seed"])), tmp_path, backend=_z1_virtual_arm(world.robot),
                      robot=world.robot, body_to_fruit=body_map(source.metadata),
                      known_fruit=int(source.metadata["n_fruit"]), observer=seen, confirm=lambda msg: True)
    result = h.run()
    picks = [r for r in result.records if "grip" in r.execution]
    assert picks, [(r.fruit_id, r.outcome, r.reason) for r in result.records]
    for r in picks:
        s = r.execution["settle"]
        assert s["still"] and s["frames"] == SETTLE.frames and s["waited_s"] == pytest.approx(2 * SETTLE.period_s)
        assert r.plan["transfer"]["around"] in ("neighbours", "static")
        assert r.execution["transfer"]["around"] in ("neighbours", "static")
        # the recording does not change: the fruit is still seen where it hung, on the hold's last frame
        assert r.outcome == "failed" and "still seen" in r.reason
    # every fruit has neighbours in view: the place was planned around them (the count is the pick scene's models)
    assert any(r.execution["transfer"] == {"around": "neighbours", "neighbours": len(world.fruits) - 1} for r in picks)
    # perceptions: the first, one per attempt that did not follow a hold, and the holds' frames
    after_hold = sum(1 for a, b in zip(result.records, result.records[1:]) if "settle" in a.execution)
    assert seen.n == 1 + len(result.records) - after_hold + SETTLE.frames * len(picks)
