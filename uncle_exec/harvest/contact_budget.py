"""Planned against measured neighbour contact, pooled per comparison arm (the yield model's check).

A compliant plan (``fruit_aware``) may push a neighbour by up to the profile's budget. Each executed attempt
logs, per neighbour the plan pushes, the planned displacement and force beside what the contact log measured
(:func:`~uncle_exec.harvest.contact_log.compare_contacts`): the neighbour's peak displacement in the push phases
(transit, approach, the closing, while touched and 0.5 s after) and over the whole attempt, and the peak force.
This pools those rows over an arm's trials: how many planned contacts kept within the budget (Wilson 95 %),
and the medians and 95th percentiles of planned and measured displacement [mm] and force [N].
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def _stats(values: list[float], scale: float = 1.0) -> dict:
    """Median, 95th percentile and max of ``values`` × ``scale`` (NaN when empty)."""
    if not values:
        return {"median": float("nan"), "p95": float("nan"), "max": float("nan")}
    v = np.asarray(values, float) * scale
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95)), "max": float(v.max())}


@dataclass
class ContactBudget:
    """Planned-contact rows of one arm (``contacts[].rows`` of the compare trial records)."""

    rows: list[dict] = field(default_factory=list)

    def add(self, trial: dict) -> None:
        for c in trial.get("contacts", ()):
            self.rows.extend(r for r in c.get("rows", ()) if r.get("push_within_budget") is not None)

    def row(self, rate) -> dict:
        """Per-arm summary; ``rate(k, n)`` gives the proportion with its interval."""
        r = self.rows
        return {"planned_contacts": len(r),
                "contact_push_within_budget": rate(sum(bool(x["push_within_budget"]) for x in r), len(r)),
                "contact_within_budget": rate(sum(bool(x["within_budget"]) for x in r), len(r)),
                "contact_planned_mm": _stats([x["planned_displacement_m"] for x in r], 1e3),
                "contact_measured_push_mm": _stats([x["measured_push_displacement_m"] for x in r], 1e3),
                "contact_measured_mm": _stats([x["measured_displacement_m"] for x in r], 1e3),
                "contact_planned_force_n": _stats([x["planned_force_n"] for x in r]),
                "contact_measured_force_n": _stats([x["measured_force_n"] for x in r])}
