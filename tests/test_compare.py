"""The fruit-aware comparison: Wilson intervals, aggregation, and a small real run that resumes."""

import json

import pytest

from uncle_exec.cli import main
from uncle_exec.harvest.compare import ARMS, aggregate, wilson


def test_wilson_interval_matches_hand_computation():
    lo, hi = wilson(8, 10)
    # p = 0.8, z = 1.96: centre (0.8 + 0.19208) / 1.38416, half 1.96·sqrt(0.016 + 0.0009604) / 1.38416
    assert lo == pytest.approx(0.49016, abs=1e-4) and hi == pytest.approx(0.94332, abs=1e-4)
    assert wilson(0, 0) != wilson(0, 0)  # NaN for no trials


def test_aggregate_pools_attempts_per_arm_and_skips_errors():
    recs = [
        {"clouds": "partial", "profile": "naive", "n_fruit": 5, "n_attempted": 5, "n_success": 3, "n_hit_attempts": 2},
        {"clouds": "partial", "profile": "naive", "n_fruit": 5, "n_attempted": 4, "n_success": 4, "n_hit_attempts": 1,
         "outcomes": [[0, "success", [], ""], [1, "success", [2], ""], [2, "failed", [], ""], [3, "success", [], ""]]},
        {"clouds": "completed", "profile": "fruit_aware", "error": "boom"},
    ]
    rows = {(r["clouds"], r["profile"]): r for r in aggregate(recs)}
    naive = rows[("partial", "naive")]
    assert (naive["attempts"], naive["success"], naive["hit_rate"]) == (9, 7 / 9, 3 / 9)
    assert naive["clean_success"] == 2 / 9  # successes without a hit, from the per-fruit outcomes
    assert rows[("completed", "fruit_aware")]["attempts"] == 0
    assert set(rows) == set(ARMS)


@pytest.mark.slow
def test_small_compare_runs_every_arm_and_resumes(tmp_path, capsys):
    out = tmp_path / "cmp"
    args = ["compare", "fruit-aware", "--trials", "1", "--workers", "2", "--out", str(out), "--json"]
    assert main(args) == 0
    first = json.loads(capsys.readouterr().out)
    lines = (out / "compare.jsonl").read_text().splitlines()
    assert len(lines) == len(ARMS) and not first["errors"]
    assert all(r["attempts"] >= 1 for r in first["arms"])
    assert main(args + ["--resume"]) == 0  # nothing left to run: same table
    again = json.loads(capsys.readouterr().out)
    assert again["arms"] == first["arms"]
    assert len((out / "compare.jsonl").read_text().splitlines()) == len(ARMS)


def test_aggregate_yield_inbasket_given_hit_and_events():
    att = [{"hits": [1], "in_basket": False, "outcome": "failed"},
           {"hits": [], "in_basket": True, "outcome": "success"},
           {"hits": [], "in_basket": False, "outcome": "plan_failed"}]
    recs = [{"clouds": "partial", "profile": "naive", "n_fruit": 4, "n_attempted": 3, "n_success": 1, "n_hit_attempts": 1,
             "n_in_basket": 1, "n_paper_success": 1, "events": {"obstacle_hit": 2, "slip": 1}, "attempts": att}]
    row = {(r["clouds"], r["profile"]): r for r in aggregate(recs)}[("partial", "naive")]
    assert (row["yield"]["k"], row["yield"]["n"]) == (1, 4)  # over all fruit present, not over attempts
    assert (row["inbasket_given_hit"]["k"], row["inbasket_given_hit"]["n"]) == (0, 1)
    assert (row["inbasket_given_no_hit"]["k"], row["inbasket_given_no_hit"]["n"]) == (1, 2)
    assert (row["inbasket_given_no_hit_executed"]["k"], row["inbasket_given_no_hit_executed"]["n"]) == (1, 1)
    assert row["events"] == {"obstacle_hit": 2, "slip": 1}
    lo, hi = row["yield"]["ci95"]
    assert lo < 0.25 < hi


def test_aggregate_pools_planned_against_measured_contact():
    def row(planned, push, whole, budget=0.010):
        return {"planned_displacement_m": planned, "planned_force_n": 0.2, "measured_displacement_m": whole,
                "measured_push_displacement_m": push, "measured_force_n": 0.3,
                "push_within_budget": push <= budget, "within_budget": whole <= budget}

    recs = [{"clouds": "completed", "profile": "fruit_aware", "n_fruit": 3, "n_attempted": 3, "n_success": 3,
             "n_hit_attempts": 1, "contacts": [{"fruit_id": 0, "rows": [row(0.004, 0.006, 0.030), row(0.002, 0.012, 0.012)]},
                                               {"fruit_id": 1, "rows": [row(0.005, 0.003, 0.004)]}]}]
    r = {(a["clouds"], a["profile"]): a for a in aggregate(recs)}[("completed", "fruit_aware")]
    assert r["planned_contacts"] == 3
    assert (r["contact_push_within_budget"]["k"], r["contact_push_within_budget"]["n"]) == (2, 3)
    assert (r["contact_within_budget"]["k"], r["contact_within_budget"]["n"]) == (1, 3)
    assert r["contact_planned_mm"]["median"] == pytest.approx(4.0)
    assert r["contact_measured_push_mm"]["max"] == pytest.approx(12.0)


def test_every_attempt_gets_one_label_of_where_it_went():
    from uncle_exec.harvest.losses import attempt_label

    base = {"outcome": "failed", "hits": [], "events": {}, "in_basket": False, "paper_success": False,
            "detached": True, "hold_t_s": 1.2, "neighbour_damage": [], "mis_capture": []}
    cases = [({"outcome": "plan_failed", "hold_t_s": None}, "refused"),
             ({"outcome": "success", "in_basket": True, "paper_success": True}, "paper success"),
             ({"in_basket": True, "hits": [2], "events": {"slip": 1}}, "in basket: hit + slip"),
             ({"in_basket": True, "mis_capture": ["fruit:3"]}, "in basket: mis-capture"),
             ({"hold_t_s": None, "detached": False, "hits": [1]}, "lost: never held after a hit"),
             ({"detached": False}, "lost: not detached"),
             ({"events": {"dropped": 1, "slip": 1}}, "lost: dropped"),
             ({"events": {"stuck_in_jaws": 1}}, "lost: stuck in the jaws"),
             ({}, "lost: missed the basket")]
    for change, label in cases:
        assert attempt_label({**base, **change}) == label, change
    recs = [{"clouds": "completed", "profile": "naive", "n_fruit": 3, "n_attempted": 3, "n_success": 1, "n_hit_attempts": 1,
             "attempts": [{**base, **cases[4][0]}, {**base, **cases[1][0]}, {**base, **cases[1][0]}]}]
    row = {(r["clouds"], r["profile"]): r for r in aggregate(recs)}[("completed", "naive")]
    assert row["losses"] == {"paper success": 2, "lost: never held after a hit": 1}  # most frequent first
