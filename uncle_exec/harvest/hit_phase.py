"""When in an attempt the robot touched a neighbour: hits by execution phase, and the cut at the jaws' hold.

The paper's mechanism ("unmodeled neighbouring fruit induce unintended contacts [during the end-effector approach],
resulting in collisions or slippage even when the selected grasp … is geometrically feasible") is about contacts made
*before* the jaws hold the target. Contacts made while the fruit is held (the detach pull, the carry to the basket,
the release) are exposure: an attempt that gets its fruit off spends longer near the neighbours and swings its
truss-mates, so it touches them more often whatever the contact costs. The two are kept apart here.

The cut (:func:`before_close`): an ``obstacle_hit`` event (one contact episode of one robot link with one non-target
fruit in one phase, reported at its first step with its peak normal force) is *before close* when its episode began

* in phase ``transit`` or ``approach``, or
* in phase ``grip`` (the jaws moving: the pre-shaping before the transit and the closing on the target) at or before
  the simulated time the jaws held the target (``ContactMonitor.hold_t``: both jaws touching the target and the
  fingers stopped, the moment :meth:`~uncle_exec.execution.contacts.ContactMonitor.start_hold` is called). If the
  jaws never held the target, every ``grip`` episode counts.

Everything else (``grip`` after the hold — the squeeze settling —, ``lift``, ``retreat``, ``place``, ``release``, the
settle after release, and the separation push's own ``sep_*`` phases) is not before close. Times are simulated
seconds, forces N.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

BEFORE_CLOSE_PHASES = ("transit", "approach")
"""Phases whose every hit is before the jaws hold the target."""
CLOSING_PHASE = "grip"
"""The jaws' phase: before close up to the hold time, after it the jaws hold the fruit."""
EPS_T = 1e-9  # s: an episode beginning on the hold's own step is before close


def before_close(event, hold_t: float | None) -> bool:
    """True when contact ``event`` (a ContactEvent: ``phase``, ``t``) began before the jaws held the target
    (the module docstring's cut); ``hold_t`` is the hold's simulated time [s], None when the jaws never held."""
    if event.phase in BEFORE_CLOSE_PHASES:
        return True
    if event.phase == CLOSING_PHASE:
        return hold_t is None or float(event.t) <= float(hold_t) + EPS_T
    return False


def hit_log(events: list, hold_t: float | None, t0: float = 0.0) -> list[dict[str, Any]]:
    """One entry per ``obstacle_hit`` episode in ``events``, in time order: ``fruit_id``, ``phase``, ``t_s`` (since
    ``t0``, the attempt's start [s]), ``peak_force_n`` (the episode's peak normal force), ``link`` (the robot link)
    and ``before_close``."""
    out = []
    for e in sorted((e for e in events if e.kind == "obstacle_hit" and e.fruit_id is not None), key=lambda e: e.t):
        out.append({"fruit_id": int(e.fruit_id), "phase": str(e.phase), "t_s": float(e.t) - float(t0),
                    "peak_force_n": float(e.force), "link": str(e.link), "before_close": before_close(e, hold_t)})
    return out


def hit_phases(log: list[dict[str, Any]]) -> dict[str, list[int]]:
    """{phase: sorted ids of the fruit touched in it} from a :func:`hit_log`."""
    out: dict[str, set[int]] = {}
    for h in log:
        out.setdefault(h["phase"], set()).add(int(h["fruit_id"]))
    return {k: sorted(v) for k, v in sorted(out.items())}


def hits_before_close(log: list[dict[str, Any]]) -> list[int]:
    """Sorted ids of the fruit touched before the jaws held the target, from a :func:`hit_log`."""
    return sorted({int(h["fruit_id"]) for h in log if h["before_close"]})


def secure_lift(attempt: dict[str, Any]) -> bool:
    """The paper's criterion without its collision clause, from a compare.jsonl attempt: in the basket with no slip,
    no damage to the target or a neighbour and no mis-capture. (The full criterion also excludes every hit, so given a
    hit it is 0 by definition; this is what a hit can cost the lift itself.)"""
    ev = attempt.get("events") or {}
    return bool(attempt.get("in_basket") and not ev.get("slip") and not ev.get("damage")
                and not attempt.get("neighbour_damage") and not attempt.get("mis_capture"))


class BeforeCloseSplit:
    """Per arm: attempts split by whether a neighbour was touched before the jaws held the target.

    Counts the compare.jsonl attempts that carry ``hits_before_close`` (older logs do not: those are left out, so
    ``n`` says how many were classified). A ``separated`` record (the separation push, a deliberate contact with the
    closed gripper; the pick that follows has its own record) is not a pick and is left out. ``executed``: the plan
    was not refused (a refused plan cannot hit)."""

    def __init__(self) -> None:
        self.n = self.hit = 0
        self.basket = {True: 0, False: 0}
        self.secure = {True: 0, False: 0}
        self.paper = {True: 0, False: 0}
        self.executed_no_hit = self.basket_no_hit_executed = self.secure_no_hit_executed = 0

    def add(self, attempt: dict[str, Any]) -> None:
        if "hits_before_close" not in attempt or attempt.get("outcome") == "separated":
            return
        hit = bool(attempt["hits_before_close"])
        self.n += 1
        self.hit += int(hit)
        self.basket[hit] += int(bool(attempt.get("in_basket")))
        self.secure[hit] += int(secure_lift(attempt))
        self.paper[hit] += int(bool(attempt.get("paper_success")))
        if not hit:
            if attempt.get("outcome") != "plan_failed":
                self.executed_no_hit += 1
                self.basket_no_hit_executed += int(bool(attempt.get("in_basket")))
                self.secure_no_hit_executed += int(secure_lift(attempt))

    def row(self, _rate: Callable[[int, int], dict[str, Any]]) -> dict[str, Any]:
        """The compare JSON keys of the split, each ``_rate(k, n)`` (compare's ``{k, n, rate, ci95}``, Wilson 95 %)."""
        no = self.n - self.hit
        return {"hit_rate_before_close": _rate(self.hit, self.n),
                "inbasket_given_hit_before_close": _rate(self.basket[True], self.hit),
                "inbasket_given_no_hit_before_close": _rate(self.basket[False], no),
                "inbasket_given_no_hit_before_close_executed": _rate(self.basket_no_hit_executed, self.executed_no_hit),
                "secure_given_hit_before_close": _rate(self.secure[True], self.hit),
                "secure_given_no_hit_before_close": _rate(self.secure[False], no),
                "secure_given_no_hit_before_close_executed": _rate(self.secure_no_hit_executed, self.executed_no_hit),
                "paper_success_given_hit_before_close": _rate(self.paper[True], self.hit),  # 0 by definition
                "paper_success_given_no_hit_before_close": _rate(self.paper[False], no)}
