"""The language-model selectors OPAL-V, OPAL-OF and OPAL-L (paper Sec. III-C, III-D, Fig. 4).

At a branch point, after the pan: each candidate is matched to the pan frame facing it
(``pan.match_frontier_views``), the prompt of Fig. 4 is written (``prompt.py``), the evidence of
the variant is attached (V: map slab + frames, OF: frames, L: none), and the model is asked
through a client (``opal_explore.llm``: this module sends nothing itself). An answer that cannot
be used (bad JSON, an id outside the list, a timeout, an error) falls back to the NFP choice,
the lowest planner cost, and the reason is recorded; with ``llm.on_error = fail`` it ends the run.
Each query's evidence (prompt, images, answer) is kept for the run folder.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from opal_explore.config import LlmConfig
from opal_explore.decision.pan import alignment_score, match_frontier_views
from opal_explore.decision.prompt import VARIANTS, FrontierLine, parse_answer, prompt_text
from opal_explore.decision.selectors import Selection, SelectionContext, Selector
from opal_explore.decision.vicinity import FrontierEval, lowest_cost
from opal_explore.errors import OpalRunError
from opal_explore.geometry import wrap_angle
from opal_explore.io import encode_png
from opal_explore.llm.base import ModelClient, ModelError, ModelRequest


def decision_points(tree, frontiers) -> list[tuple[np.ndarray, bool]]:
    """The tree memory's branch points with whether each is still active (not exhausted, and a
    current frontier still overlaps one of its candidates)."""
    if tree is None:
        return []
    out = []
    for node in tree.nodes:
        active = not node.exhausted and any(frontiers.overlapping_ids(c) for c in node.candidates.values())
        out.append((node.position, bool(active)))
    return out


class LanguageModelSelector(Selector):
    """``variant``: ``v``, ``of`` or ``l``. ``client`` is set before the mission (strategy.prepare)."""

    def __init__(self, variant: str, client: ModelClient | None = None) -> None:
        if variant not in VARIANTS:
            raise ValueError(f"unknown language-model selector variant {variant!r}")
        self.variant = variant
        self.name = f"llm-{variant}"
        self.client = client
        self.counters: dict[str, Any] = {"queries": 0, "fallbacks": 0, "cache_hits": 0, "prompt_tokens": 0,
                                         "completion_tokens": 0, "latency_s": 0.0}
        self.evidence: dict[str, dict[str, bytes]] = {}  # folder name -> files, for the run folder
        self.fallback_flag_share = LlmConfig.fallback_flag_share  # set from the settings (strategy.prepare)
        self._charge_s = 0.0

    # -- the request ----------------------------------------------------------------------------

    def build_request(self, candidates: list[FrontierEval], context: SelectionContext):
        """``(ModelRequest, files, frame matches)`` for the candidates, as :meth:`select` sends it."""
        belief = context.belief
        cfg = belief.cfg
        want = VARIANTS[self.variant]
        pan_xyz = belief.pose.xyz
        ordered = sorted(candidates, key=lambda e: e.id)
        frames = list(context.pan_frames or [])
        max_deg = cfg.opal.pan_match_max_deg
        matches = match_frontier_views(pan_xyz, {e.id: e.frontier.average for e in ordered},
                                       [f.yaw for f in frames], max_deg)
        lines = [FrontierLine(e.id, tuple(float(v) for v in e.frontier.average), float(e.cost),
                              alignment_score(matches[e.id][1], max_deg) if e.id in matches else None)
                 for e in ordered]
        text = prompt_text(self.variant, pan_xyz, lines)
        parts: list[str | bytes] = [text]
        files: dict[str, bytes] = {}
        shown = []  # the prompt as sent, images named
        if want["slab"]:
            img, _ = self.slab(candidates, context)
            png = encode_png(img)
            label = (f"Map slab: top-down local map, {cfg.opal.slab_size_m:g} m across, north up; free "
                     "white, occupied black, unknown grey, recent trace blue, robot red, candidate "
                     "frontiers yellow with their IDs, decision points green (active) or grey (exhausted).")
            parts += [label, png]
            files["slab.png"] = png
            shown += [label, "[image: slab.png]"]
        match_info = []
        for e, line in zip(ordered, lines, strict=True):
            if e.id not in matches:
                continue
            k, err = matches[e.id]
            yaw_deg = math.degrees(wrap_angle(frames[k].yaw))
            match_info.append({"frontier": e.id, "frame": k, "yaw_deg": round(yaw_deg, 2),
                               "error_deg": round(err, 2), "alignment": round(float(line.alignment), 4)})
            if want["frames"]:
                png = encode_png(frames[k].image)
                label = (f"Pan frame for frontier {e.id} (camera yaw {yaw_deg:.0f} deg, "
                         f"alignment score {line.alignment:.2f}):")
                name = f"frame-frontier-{e.id}.png"
                parts += [label, png]
                files[name] = png
                shown += [label, f"[image: {name}]"]
        files["prompt.txt"] = ("\n\n".join([text, *shown]) + "\n").encode("utf-8")
        req = ModelRequest(tuple(parts), temperature=cfg.llm.temperature,
                           max_output_tokens=cfg.llm.max_output_tokens)
        return req, files, match_info

    def slab(self, candidates: list[FrontierEval], context: SelectionContext):
        """The map slab of this decision (``decision.slab.map_slab``)."""
        from opal_explore.decision.slab import map_slab

        belief = context.belief
        o = belief.cfg.opal
        return map_slab(belief.omap.grid, belief.omap.state, belief.pose.xyz, belief.pose.yaw,
                        size_m=o.slab_size_m, px=o.slab_px, band_m=o.slab_band_m, trace=belief.trace,
                        candidates={e.id: (e.frontier.average, e.frontier.cells) for e in candidates},
                        decision_points=decision_points(context.tree, belief.frontiers))

    def warm_up(self) -> None:
        """Load what the first query would otherwise load inside a decision epoch (Pillow, the
        label font, the PNG encoder): one-time costs are not the selector's T_compute."""
        from opal_explore.decision.slab import map_slab
        from opal_explore.grid import GridSpec

        grid = GridSpec.from_bounds((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), 0.5)
        img, _ = map_slab(grid, np.zeros(grid.size, np.uint8), (0.5, 0.5, 0.5), 0.0, size_m=1.0, px=32,
                          band_m=0.5, trace=[(0.2, 0.2, 0.5), (0.5, 0.5, 0.5)],
                          candidates={1: (np.array([0.7, 0.7, 0.5]), np.array([0], np.int64))},
                          decision_points=[(np.array([0.3, 0.6, 0.5]), True)])
        encode_png(img)

    # -- the choice -----------------------------------------------------------------------------

    def select(self, candidates: list[FrontierEval], context: SelectionContext) -> Selection:
        if not candidates:
            raise ValueError("select() needs at least one candidate")
        if self.client is None:
            raise RuntimeError("the language-model selector has no client (strategy.prepare was not called)")
        belief = context.belief
        nfp = lowest_cost(candidates)
        valid = sorted(e.id for e in candidates)
        request, files, match_info = self.build_request(candidates, context)
        n = self.counters["queries"]
        self.counters["queries"] += 1
        reply, problem, answer = None, None, None
        try:
            reply = self.client.complete(request)
        except ModelError as err:
            problem, latency, cached, attempts = err.reason, err.latency_s, err.cached, err.attempts
        else:
            latency, cached, attempts = reply.latency_s, reply.cached, reply.attempts
            answer = parse_answer(reply.text, valid)
            problem = answer.problem
            self.counters["prompt_tokens"] += reply.prompt_tokens or 0
            self.counters["completion_tokens"] += reply.completion_tokens or 0
        self.counters["latency_s"] += latency
        if cached:
            self.counters["cache_hits"] += 1
            self._charge_s += latency  # a replayed answer costs the time the query took
        chosen = nfp.id if problem is not None else int(answer.chosen_id)
        if problem is not None:
            self.counters["fallbacks"] += 1
        name = f"query-{n:04d}"
        info = {
            "variant": self.variant, "provider": getattr(self.client, "provider", None),
            "model": getattr(self.client, "model", None), "query": n, "valid_ids": valid,
            "nfp_id": nfp.id, "frames": match_info, "images": sorted(k for k in files if k.endswith(".png")),
            "answer": None if answer is None else {"selected_frontier_id": answer.chosen_id,
                                                   "confidence": answer.confidence,
                                                   "reasoning": answer.reasoning},
            "fallback": problem, "latency_s": round(latency, 4), "cached": cached, "attempts": attempts,
            "prompt_tokens": None if reply is None else reply.prompt_tokens,
            "completion_tokens": None if reply is None else reply.completion_tokens,
            "evidence": f"evidence/{name}",
        }
        files["answer.json"] = (json.dumps({**info, "raw_reply": None if reply is None else reply.text,
                                            "chosen_id": chosen, "t_s": round(belief.t_s, 4)},
                                           indent=1) + "\n").encode("utf-8")
        self.evidence[name] = files
        if problem is not None and belief.cfg.llm.on_error == "fail":
            raise OpalRunError(f"model query {n} failed ({problem}) and llm.on_error is fail")
        return Selection(chosen_id=chosen, info=info)

    def take_charged_compute_s(self) -> float:
        """Recorded latency of the answers replayed from the cache since the last call."""
        s, self._charge_s = self._charge_s, 0.0
        return s

    def summary(self) -> dict[str, Any]:
        c = dict(self.counters)
        c["latency_s"] = round(c["latency_s"], 4)
        share = c["fallbacks"] / c["queries"] if c["queries"] else 0.0
        c["fallback_share"] = round(share, 4)
        c["fallback_flag"] = share > self.fallback_flag_share  # a run that is partly OPAL-NFP
        return {"provider": getattr(self.client, "provider", None), "model": getattr(self.client, "model", None),
                "variant": self.variant, **c}
