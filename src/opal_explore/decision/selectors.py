"""Local selector policies (paper Sec. III-D): choose one frontier from the vicinity set V.

Every selector, geometric, language-model (V, OF, L) or a researcher's own, implements
:class:`Selector`: ``select(candidates, context) -> Selection`` over the candidates sorted by
planner cost, with a typed :class:`SelectionContext`. A selector that sets
``wants_pan_frames = True`` gets the pan's RGB and depth frames in ``context.pan_frames``
(OPAL asks the mission to render them during the 360-degree pan; docs/selectors.md).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

from opal_explore.belief import Belief, PanFrame
from opal_explore.decision.tree import SelectionTree
from opal_explore.decision.vicinity import FrontierEval, lowest_cost


@dataclass
class Selection:
    chosen_id: int
    info: dict[str, Any] = field(default_factory=dict)  # selector evidence for decisions.jsonl


@dataclass
class SelectionContext:
    """What a selector sees at a branch point besides the candidates.

    ``pan_frames`` are the frames of the pan just flown at this branch point (empty without a
    pan, e.g. on ``opal-nf@R``, or when the selector does not want them): each a
    ``PanFrame(yaw, image, depth)`` with the RGB image (uint8, rgb_height x rgb_width x 3) and,
    for a selector with ``wants_pan_frames``, the depth camera's frame at the same pose (float32
    metres, height x width, 0 where nothing is hit within range)."""

    belief: Belief  # pose, map, frontiers, planner, recent trace, cfg, t_s
    r_v_m: float | None  # the vicinity radius (None: global)
    tree: SelectionTree | None  # the selection tree memory
    pan_frames: list[PanFrame] = field(default_factory=list)

    # read-only mapping access, for selectors written against the former dict context
    def __getitem__(self, key: str) -> Any:
        if key not in self:
            raise KeyError(key)
        return getattr(self, key)

    def __contains__(self, key: object) -> bool:
        return key in ("belief", "r_v_m", "tree", "pan_frames")

    def get(self, key: str, default: Any = None) -> Any:
        return getattr(self, key) if key in self else default


class Selector(ABC):
    """A local selector. ``name`` is shown as ``selector`` in decisions.jsonl; with
    ``wants_pan_frames`` the pan renders RGB and depth frames for it (``context.pan_frames``)."""

    name: str = "selector"
    wants_pan_frames: bool = False

    @abstractmethod
    def select(self, candidates: list[FrontierEval], context: SelectionContext) -> Selection:
        """One id of ``candidates`` (V, lowest planner cost first); an id outside V falls back to
        the lowest cost and is counted (``selector_answers_outside_v``)."""


class LowestCostSelector(Selector):
    """NFP / NF: the admissible frontier with the lowest shared planner cost (ties: lowest id)."""

    name = "lowest-cost"

    def select(self, candidates: list[FrontierEval], context: SelectionContext) -> Selection:
        if not candidates:
            raise ValueError("select() needs at least one candidate")
        best = lowest_cost(candidates)
        return Selection(chosen_id=best.id)
