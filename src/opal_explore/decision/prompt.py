"""The language-model selectors' prompt (paper Fig. 4) and the parsing of the model's answer.

One template for the three variants; what differs is the evidence attached:

    V   map slab + matched pan frames + metadata
    OF  matched pan frames + metadata
    L   metadata only (coordinates, planner cost, alignment score of the matched frame)

The answer is a JSON object ``{"selected_frontier_id", "confidence", "reasoning"}``, possibly in a
code fence or with text around it.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

VARIANTS: dict[str, dict[str, bool]] = {
    "v": {"slab": True, "frames": True},
    "of": {"slab": False, "frames": True},
    "l": {"slab": False, "frames": False},
}


@dataclass(frozen=True)
class FrontierLine:
    """What the prompt says of one candidate."""

    id: int
    position: tuple[float, float, float]  # a_f, world metres
    cost: float  # shared planner cost
    alignment: float | None  # score of the matched pan frame in [0, 1]; None: no aligned frame


def _xyz(p) -> str:
    return f"x: {p[0]:.2f}, y: {p[1]:.2f}, z: {p[2]:.2f}"


def _guidance_evidence(variant: str) -> str:
    return {"v": "the attached map slabs, visual pan frames, and A* planner costs",
            "of": "the attached visual pan frames and A* planner costs",
            "l": "the frontier coordinates, A* planner costs and pan-frame alignment scores"}[variant]


def _state_lines(variant: str) -> list[str]:
    lines = []
    if VARIANTS[variant]["slab"]:
        lines.append("- Map visualization slabs are provided for local spatial context.")
    lines.append("- Frontier coordinates and planner costs are included in the text metadata.")
    if VARIANTS[variant]["frames"]:
        lines.append("- Frontier pan frames are ordered by frontier ID when an aligned frame exists.")
    else:
        lines.append("- No images are attached; the alignment score says how squarely a camera frame "
                     "taken during the 360-degree pan faced the frontier.")
    return lines


def frontier_sentence(variant: str, f: FrontierLine) -> str:
    head = f"Frontier {f.id}: position is {_xyz(f.position)}; planner cost is {f.cost:.2f}; "
    if f.alignment is None:
        return head + ("no aligned pan frame attached" if VARIANTS[variant]["frames"] else "no aligned pan frame")
    if VARIANTS[variant]["frames"]:
        return head + f"directional alignment score of attached pan frame is {f.alignment:.2f}"
    return head + f"directional alignment score of its pan frame is {f.alignment:.2f}"


def prompt_text(variant: str, robot_xyz, frontiers: list[FrontierLine]) -> str:
    """The prompt of Fig. 4 for ``variant`` (v, of, l), candidates in the given order."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown selector variant {variant!r}")
    ids = [f.id for f in frontiers]
    lines = [
        "Prompt header",
        "You are selecting the next frontier for an autonomous exploration robot in an unknown indoor "
        "environment.",
        "",
        "Task",
        "Select the single best frontier to explore next and map the unknown indoor environment as "
        "efficiently as possible.",
        "",
        "Guidance",
        f"- Evaluate {_guidance_evidence(variant)}.",
        "- Balance the need to uncover massive new navigable space with the goal of minimizing total "
        "travel distance.",
        "- Make your decision based entirely on the provided evidence.",
        "",
        "Current state data",
        *_state_lines(variant),
        "",
        f"Robot current position is {_xyz(robot_xyz)}",
        "",
        "Available frontiers include",
        *(frontier_sentence(variant, f) for f in frontiers),
        "",
        "Constraints and output format",
        f"- Valid frontier IDs for this request are [{', '.join(str(i) for i in ids)}].",
        "- Return the stable frontier ID from that list, not the temporary array index.",
    ]
    if VARIANTS[variant]["frames"]:
        lines.append("- If a frontier has no attached pan frame, rely on the remaining evidence only.")
    lines += [
        "",
        "Respond with a JSON object containing",
        '{"selected_frontier_id": <int>, "confidence": <float between 0.0 and 1.0>, '
        '"reasoning": "<2-3 sentence explanation grounded in the evidence>"}',
    ]
    return "\n".join(lines)


_FENCE = re.compile(r"```(?:json|JSON)?\s*(.*?)```", re.S)


@dataclass
class Answer:
    chosen_id: int | None  # None: unusable, see ``problem``
    confidence: float | None = None
    reasoning: str | None = None
    problem: str | None = None  # why the answer cannot be used


def _json_object(text: str) -> Any:
    """The first JSON object in ``text``: inside a code fence, or the outermost braces."""
    candidates = [m.group(1) for m in _FENCE.finditer(text)] + [text]
    for c in candidates:
        c = c.strip()
        try:
            return json.loads(c)
        except ValueError:
            pass
        start = c.find("{")
        while start >= 0:
            try:
                obj, _ = json.JSONDecoder().raw_decode(c[start:])
                return obj
            except ValueError:
                start = c.find("{", start + 1)
    raise ValueError("no JSON object in the answer")


def _as_id(value: Any) -> int | None:
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, float) and math.isfinite(value) and value.is_integer():
        return int(value)
    if isinstance(value, str) and re.fullmatch(r"\s*-?[0-9]+\s*", value):
        return int(value)
    return None


def parse_answer(text: str, valid_ids: list[int]) -> Answer:
    """The model's choice, or the problem that makes it unusable (bad JSON, missing or invalid id)."""
    try:
        obj = _json_object(text)
    except ValueError:
        return Answer(None, problem="malformed JSON: no JSON object in the answer")
    if not isinstance(obj, dict):
        return Answer(None, problem="malformed JSON: the answer is not an object")
    conf = obj.get("confidence")
    conf = float(conf) if isinstance(conf, (int, float)) and not isinstance(conf, bool) else None
    reasoning = obj.get("reasoning")
    reasoning = reasoning if isinstance(reasoning, str) else None
    if "selected_frontier_id" not in obj:
        return Answer(None, conf, reasoning, problem="malformed JSON: no selected_frontier_id")
    fid = _as_id(obj["selected_frontier_id"])
    if fid is None:
        return Answer(None, conf, reasoning,
                      problem=f"selected_frontier_id {obj['selected_frontier_id']!r} is not an id")
    if fid not in valid_ids:
        return Answer(None, conf, reasoning, problem=f"id {fid} is not in the valid list {valid_ids}")
    return Answer(fid, conf, reasoning)
