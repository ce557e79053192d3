"""The six grasp-selection strategies of the paper's ablation (Table "ablation_config"), named for what runs here.

"CGNet" in the paper is Contact-GraspNet; here the project's antipodal sampler takes its place, so the
canonical names say ``sampler``. The paper's names are accepted as aliases.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

from ..errors import UserError


@dataclass(frozen=True)
class Strategy:
    """Which pipeline parts a strategy enables.

    Attributes:
        name: canonical name; paper_name: the paper's label.
        completion: "none" (partial cloud), "single" (one pass, dropout off), "mc" (K MC-dropout passes).
        generator: "sampler" (antipodal sampler, top score) or "centroid" (one centroid grasp).
        geometric: approach, vertical and jaw-clearance filters.
        uncertainty: global and local uncertainty filters and the LCB rule.
    """

    name: str
    paper_name: str
    completion: Literal["none", "single", "mc"]
    generator: Literal["sampler", "centroid"]
    geometric: bool
    uncertainty: bool


STRATEGIES: dict[str, Strategy] = {
    s.name: s
    for s in (
        Strategy("sampler-partial", "CGNet (Partial)", "none", "sampler", False, False),
        Strategy("sampler-geom-partial", "CGNet+Geom (Partial)", "none", "sampler", True, False),
        Strategy("centroid-completed", "Centroid (Completed)", "single", "centroid", False, False),
        Strategy("sampler-completed", "CGNet (Completed)", "single", "sampler", False, False),
        Strategy("sampler-geom-completed", "CGNet+Geom (Completed)", "single", "sampler", True, False),
        Strategy("uncle-grasp", "UNCLE-Grasp", "mc", "sampler", True, True),
    )
}
"""The six strategies of the paper's ablation table."""

EXTRA_STRATEGIES: dict[str, Strategy] = {
    # the baseline grasp of the paper's fruit-aware planning table: centroid of the partial cloud
    "centroid-partial": Strategy("centroid-partial", "Centroid (Partial)", "none", "centroid", False, False),
}
ALL_STRATEGIES: dict[str, Strategy] = {**STRATEGIES, **EXTRA_STRATEGIES}


def _key(name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", name.lower())


_ALIASES: dict[str, str] = {}
for _s in ALL_STRATEGIES.values():
    _ALIASES[_key(_s.name)] = _s.name
    _ALIASES[_key(_s.paper_name)] = _s.name
    _ALIASES[_key(_s.paper_name.replace("+Geometric", "+Geom"))] = _s.name
_ALIASES[_key("uncle")] = "uncle-grasp"
_ALIASES[_key("CGNet+Geometric (Completed)")] = "sampler-geom-completed"
_ALIASES[_key("CGNet+Geometric (Partial)")] = "sampler-geom-partial"


def resolve_strategy(name: str) -> Strategy:
    """The strategy for a canonical name or a paper alias (case, spaces and punctuation ignored).

    Raises:
        UserError: unknown name (the message lists the choices).
    """
    key = _key(str(name))
    if key not in _ALIASES:
        choices = ", ".join(f"{s.name} ({s.paper_name!r})" for s in ALL_STRATEGIES.values())
        raise UserError(f"unknown grasp method {name!r}; choose one of: {choices}")
    return ALL_STRATEGIES[_ALIASES[key]]
