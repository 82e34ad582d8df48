"""Local selector policies (paper Sec. III-D): choose one frontier from the vicinity set V.

Geometric selectors live here; the language-model selectors (V, OF, L) share the interface:
``select(candidates, context) -> Selection`` over candidates sorted by planner cost.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from opal_explore.decision.vicinity import FrontierEval


@dataclass
class Selection:
    chosen_id: int
    info: dict[str, Any] = field(default_factory=dict)  # selector evidence for decisions.jsonl


class Selector:
    name = "selector"

    def select(self, candidates: list[FrontierEval], context: dict[str, Any]) -> Selection:
        raise NotImplementedError


class LowestCostSelector(Selector):
    """NFP / NF: the admissible frontier with the lowest shared planner cost (ties: lowest id)."""

    name = "lowest-cost"

    def select(self, candidates: list[FrontierEval], context: dict[str, Any]) -> Selection:
        if not candidates:
            raise ValueError("select() needs at least one candidate")
        best = min(candidates, key=lambda e: (e.cost, e.id))
        return Selection(chosen_id=best.id)
