"""Hits by execution phase: the cut at the jaws' hold, the per-attempt log and the compare split."""

import pytest

from uncle_exec.execution.types import ContactEvent
from uncle_exec.harvest.compare import aggregate
from uncle_exec.harvest.hit_phase import before_close, hit_log, hit_phases, hits_before_close, secure_lift


def _hit(t, phase, fid, force=1.0):
    return ContactEvent(t, "obstacle_hit", fid, f"fruit:{fid}", phase, force, "finger_left")


def test_the_cut_at_the_hold_by_hand():
    hold = 2.0
    assert before_close(_hit(0.5, "transit", 1), hold) and before_close(_hit(1.5, "approach", 1), hold)
    assert before_close(_hit(1.9, "grip", 1), hold) and before_close(_hit(2.0, "grip", 1), hold)  # the closing
    assert not before_close(_hit(2.01, "grip", 1), hold)  # the squeeze after the jaws held
    for phase in ("lift", "retreat", "place", "release", "sep_push"):
        assert not before_close(_hit(1.0, phase, 1), hold)
    assert before_close(_hit(5.0, "grip", 1), None)  # the jaws never held: the whole closing counts


def test_hit_log_phases_and_peak_forces():
    events = [_hit(3.0, "lift", 4, 0.2), _hit(1.0, "transit", 3, 7.4), _hit(1.2, "approach", 3, 0.3),
              ContactEvent(1.1, "scene_contact", None, "stem:truss_0", "approach", 2.0),
              ContactEvent(2.5, "slip", 0, "fruit:0", "lift", 0.0)]
    log = hit_log(events, hold_t=2.0, t0=0.5)
    assert [(h["fruit_id"], h["phase"], h["before_close"]) for h in log] == [
        (3, "transit", True), (3, "approach", True), (4, "lift", False)]  # time order, hits only
    assert log[0]["t_s"] == pytest.approx(0.5) and log[0]["peak_force_n"] == pytest.approx(7.4)
    assert hit_phases(log) == {"approach": [3], "lift": [4], "transit": [3]}
    assert hits_before_close(log) == [3]


def test_secure_lift_is_the_paper_criterion_without_its_collision_clause():
    ok = {"in_basket": True, "events": {"obstacle_hit": 2}, "neighbour_damage": [], "mis_capture": []}
    assert secure_lift(ok)
    assert not secure_lift({**ok, "events": {"slip": 1}})
    assert not secure_lift({**ok, "neighbour_damage": [2]})
    assert not secure_lift({**ok, "in_basket": False})


def test_compare_splits_attempts_by_hits_before_close():
    def att(before, later, basket, outcome="success", paper=False, slip=False):
        return {"hits": sorted(set(before) | set(later)), "hits_before_close": before, "in_basket": basket,
                "outcome": outcome, "paper_success": paper, "events": {"slip": 1} if slip else {},
                "neighbour_damage": [], "mis_capture": []}

    attempts = [att([1], [], False, "failed"), att([1], [2], True), att([1], [], True, slip=True),
                att([], [2], True),  # touched only while held: exposure, not a pre-closure hit
                att([], [], True, paper=True), att([], [], False, "plan_failed"),
                att([5], [], False, "separated"),  # the separation push: not a pick
                {"hits": [], "in_basket": True, "outcome": "success"}]  # an older log without the split
    rec = {"clouds": "completed", "profile": "naive", "n_fruit": 8, "n_attempted": 8, "n_success": 4,
           "n_hit_attempts": 4, "attempts": attempts}
    row = {(r["clouds"], r["profile"]): r for r in aggregate([rec])}[("completed", "naive")]

    def kn(key):
        return row[key]["k"], row[key]["n"]

    assert kn("hit_rate_before_close") == (3, 6)
    assert kn("inbasket_given_hit_before_close") == (2, 3)
    assert kn("inbasket_given_no_hit_before_close") == (2, 3)
    assert kn("inbasket_given_no_hit_before_close_executed") == (2, 2)
    assert kn("secure_given_hit_before_close") == (1, 3)  # the slip
    assert kn("paper_success_given_hit_before_close") == (0, 3)
    assert kn("paper_success_given_no_hit_before_close") == (1, 3)
    assert (row["inbasket_given_hit"]["k"], row["inbasket_given_hit"]["n"]) == (3, 4)  # all-phase keys unchanged


def test_the_monitor_marks_the_hold_when_both_jaws_close_on_the_target():
    """A real centroid pick: the hold time lies inside the closing, and the closing's events are before it."""
    from uncle_exec.execution.demo import plan_centroid_pick
    from uncle_exec.execution.pybullet_backend import PyBulletBackend
    from uncle_exec.planning.trajectory import parameterize_segments
    from uncle_exec.world import World

    w = World.build("greenhouse", seed=0)
    try:
        w.settle(0.5)
        plan, _ = plan_centroid_pick(w, 0)
        b = PyBulletBackend(w, target_fruit_id=0)
        trajs = dict(parameterize_segments(plan.segments, w.robot.limits, b.dt))
        b.gripper(plan.finger_width)
        for name in ("transit", "approach"):
            b.execute(trajs[name], name)
        assert b.monitor.hold_t is None
        t_close = w.sim_time
        b.gripper(0.0)
        hold = b.monitor.hold_t
        assert hold is not None and t_close < hold < w.sim_time  # set while closing, before the squeeze settled
        b.execute(trajs["lift"], "lift")
        assert b.monitor.hold_t == hold  # the first hold, kept
    finally:
        w.close()
