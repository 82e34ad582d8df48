"""OPAL's decision layer (paper Sec. III) as one strategy.

At every decision epoch: reachable-vicinity filter (Eq. 1) -> decision gate on |V| ->
  |V| = 0: recovery through the selection tree memory (DFS backtracking), then the nearest
           reachable frontier anywhere when the tree is exhausted (our addition: exploration must
           finish), then finish;
  |V| = 1: go, continuing the current tree node;
  |V| > 1: branch point: a 360-degree pan first when the variant pans (NFP, V, OF, L), then the
           frontiers and V are recomputed and the local selector chooses; the choice becomes a node.

How a branch point pans is the pan policy (``opal.pan_policy``, or the method name's ``+policy``:
``opal-nfp@10+partial``; ``decision/pan_policy.py``): ``full`` (the paper), ``partial`` (only the
sectors with unknown space in reach), ``gated`` (no pan when it could not change the choice),
``in-flight`` (no stop: the yaw sweeps those sectors on the way) or ``gated-partial`` (the gate,
then only the sectors). The decision rule is the same.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from opal_explore.belief import Belief, Decision, ReplanTriggers, Target
from opal_explore.config import require_rgb_camera
from opal_explore.decision.llm_selector import LanguageModelSelector
from opal_explore.decision.pan_policy import gate as pan_gate
from opal_explore.decision.pan_policy import plan_partial, plan_sweep
from opal_explore.decision.selectors import (
    LowestCostSelector,
    Selection,
    SelectionContext,
    Selector,
)
from opal_explore.decision.tree import SelectionTree
from opal_explore.decision.vicinity import (
    FrontierEval,
    Gate,
    by_cost,
    decision_gate,
    evaluate_frontiers,
    score_viewpoints,
    vicinity_set,
)
from opal_explore.strategies.base import Strategy


def _same_id(fid: int, answer: object) -> bool:
    """A selector's answer names frontier ``fid`` (an int, or a whole float; never a bool)."""
    if isinstance(answer, bool) or not isinstance(answer, int | float | np.integer | np.floating):
        return False
    return float(answer) == fid


def frontier_target(e: FrontierEval, field, grid) -> Target:
    """Target for an admissible frontier: its best viewpoint first, the other reachable ones after."""
    f = e.frontier
    assert e.viewpoint_index is not None
    vp = f.viewpoints[e.viewpoint_index]
    flat = int(grid.flat(grid.index_of(vp.pos))[0])
    others = [(np.asarray(v.pos, dtype=float), float(v.yaw)) for i, v in enumerate(f.viewpoints)
              if i != e.viewpoint_index]
    return Target(kind="frontier", position=np.asarray(vp.pos, dtype=float), yaw=float(vp.yaw),
                  frontier_id=f.id, cells=f.cells, path=field.path(flat), alternatives=others)


class OpalStrategy(Strategy):
    """OPAL-NF / OPAL-NFP (and, with a model selector, OPAL-V / OF / L) at vicinity radius r_v."""

    def __init__(self, r_v_m: float | None, pan: bool, selector: Selector | None = None,
                 name: str | None = None, pan_policy: str | None = None) -> None:
        if r_v_m is not None and not (math.isfinite(r_v_m) and r_v_m > 0):
            raise ValueError(f"r_v must be a positive radius or None (global), got {r_v_m!r}")
        self.r_v_m = r_v_m
        self.pan = pan
        self.pan_policy = pan_policy  # None: the settings' opal.pan_policy
        self._policy_used: str | None = None  # the policy the last branch point read
        self.selector = selector or LowestCostSelector()
        # the pan's frames: the model selectors read its RGB frames (V and OF attach them, L their
        # alignment); a selector with wants_pan_frames gets RGB and depth frames
        own = bool(getattr(self.selector, "wants_pan_frames", False))
        self.wants_rgb = pan and (own or isinstance(self.selector, LanguageModelSelector))
        self.wants_depth = pan and own
        self.selector_spec: str | None = None  # a researcher's selector, as --selector named it
        self.name = name or f"opal-{'nfp' if pan else 'nf'}@{'global' if r_v_m is None else f'{r_v_m:g}'}"
        self.tree = SelectionTree()
        self._pending_pan: dict[str, Any] | None = None  # set between a pan request and its selection
        self._arrived_node: int | None = None  # tree node the robot relayed back to
        self.counters = {"branch_points": 0, "recoveries": 0, "relays": 0, "fallbacks": 0,
                         "selector_answers_outside_v": 0}
        # what the pan policy did: pans asked for, pans it left out, degrees turned in place and
        # in flight (the full pan counts 360; an in-flight sweep as planned: a decision in flight
        # that keeps its target flies on without it)
        self.pan_counts = {"pans_asked": 0, "pans_skipped": 0, "pan_swept_deg": 0.0, "in_flight_sweeps": 0,
                           "in_flight_swept_deg": 0.0}

    def triggers(self, cfg) -> ReplanTriggers:
        """The default triggers, with near_end counted from the end itself: OPAL's gate reads the
        vicinity where it would pan, at the viewpoint (Section III), not a braking distance
        before it."""
        return replace(super().triggers(cfg), near_end_before_braking=False, near_end_repeat_s=0.0)

    # -- the decision epoch -------------------------------------------------------------------

    def decide(self, belief: Belief) -> Decision:
        if self._pending_pan is not None:
            return self._decide_after_pan(belief)
        evals, field = evaluate_frontiers(belief, self.r_v_m)
        v = vicinity_set(evals)
        gate = decision_gate(len(v))
        rec = self._record(evals, v, gate)
        at_node, self._arrived_node = self._arrived_node, None
        if gate == "go":
            if at_node is not None:
                self.tree.current = at_node
            return self._go(v[0], field, belief, rec)
        if gate == "branch":
            self.counters["branch_points"] += 1
            if self.pan:
                return self._branch_point(belief, evals, v, field, rec, at_node)
            return self._branch(v, field, belief, rec, at_node)
        if at_node is not None:
            self.tree.nodes[at_node].exhausted = True  # decided again here and found nothing
        return self._recover(belief, evals, field, rec)

    def policy(self, cfg) -> str:
        """The pan policy this strategy flies with: its name's, else the settings'."""
        return self.pan_policy or cfg.opal.pan_policy

    def _branch_point(self, belief: Belief, evals: list[FrontierEval], v: list[FrontierEval], field,
                      rec: dict, at_node: int | None) -> Decision:
        """|V| > 1 of a variant that pans: pan as the policy says (the full 360 degrees, the
        sectors only, or none), or choose now and sweep on the way (in-flight)."""
        policy = self._policy_used = self.policy(belief.cfg)
        sensor = belief.cfg.sensor
        if sensor.kind == "lidar":  # every scan is a 360-degree look: the pan is a no-op of zero time
            self.pans_unneeded += 1
            return self._skip_pan(v, field, belief, rec, at_node, policy, {
                "sensor": "lidar", "pan_s": 0.0, "skipped": "the 360-degree LiDAR sees all round every scan"})
        pending = {"before": [e.id for e in v], "node": at_node, "policy": policy,
                   "sweep": {"turns_deg": [360.0], "swept_deg": 360.0}}
        if sensor.kind == "spinning" and policy != "in-flight":  # in-flight: the mount sweeps on the way
            return self._branch_point_spinning(belief, evals, v, field, rec, at_node, pending)
        if policy == "full":
            return self._ask_pan(pending, 360.0)
        if policy == "in-flight":
            return self._branch_in_flight(belief, evals, v, field, rec, at_node)
        plan = plan_partial(belief, evals) if policy == "partial" else pan_gate(belief, evals, v)
        if policy == "gated-partial" and plan.pan:  # the gate lets it pan: only the sectors
            gated = plan.record
            plan = plan_partial(belief, evals)
            plan.record = {**plan.record, "gate": gated}
        if not plan.pan:
            return self._skip_pan(v, field, belief, rec, at_node, policy, plan.record)
        pending["sweep"] = plan.record
        return self._ask_pan(pending, float(plan.record.get("swept_deg", 360.0)), plan.sweep)

    def _ask_pan(self, pending: dict, swept_deg: float, sweep=None) -> Decision:
        """Ask the mission for the pan ``pending`` describes (``sweep``: a partial pan's turns)."""
        self._pending_pan = pending
        self.pan_counts["pans_asked"] += 1
        self.pan_counts["pan_swept_deg"] += swept_deg
        return Decision(action="pan", sweep=sweep)

    def _skip_pan(self, v: list[FrontierEval], field, belief: Belief, rec: dict, at_node: int | None,
                  policy: str, why: dict) -> Decision:
        """No pan at this branch point (``why``, logged as its ``pan_sweep``): choose now, with no
        fresh frames."""
        self.pan_counts["pans_skipped"] += 1
        rec.update(pan_policy=policy, pan_sweep=why)
        return self._branch(v, field, belief, rec, at_node, fresh_frames=False)

    def _branch_point_spinning(self, belief: Belief, evals: list[FrontierEval], v: list[FrontierEval], field,
                               rec: dict, at_node: int | None, pending: dict) -> Decision:
        """A pan with the spinning mount: the body holds still for one turn of the mount
        (``360 / sensor.mount_rate_dps`` s), whatever sectors a partial pan would turn through; the
        gate may still skip it (``gated``, ``gated-partial``)."""
        policy = pending["policy"]
        pan_s = 360.0 / belief.cfg.sensor.mount_rate_dps
        note = {"sensor": "spinning", "pan_s": round(pan_s, 4), "body_yaw": "still",
                "mount_rate_dps": belief.cfg.sensor.mount_rate_dps}
        if policy in ("gated", "gated-partial"):
            plan = pan_gate(belief, evals, v)
            if not plan.pan:
                return self._skip_pan(v, field, belief, rec, at_node, policy, {**plan.record, **note, "pan_s": 0.0})
            note = {**plan.record, **note}
        pending["sweep"] = {**note, "turns_deg": [], "mount_turn_deg": 360.0, "swept_deg": 0.0}
        return self._ask_pan(pending, 0.0)

    def _branch_in_flight(self, belief: Belief, evals: list[FrontierEval], v: list[FrontierEval], field,
                          rec: dict, at_node: int | None) -> Decision:
        """``in-flight``: the choice on the map as it is, then the sectors swept while flying to it."""
        d = self._branch(v, field, belief, rec, at_node, fresh_frames=False)
        assert d.target is not None and d.record is not None
        if belief.cfg.sensor.kind == "spinning":  # the mount looks all round on the way: no body sweep
            self.pan_counts["pans_skipped"] += 1
            self.pans_unneeded += 1
            d.record.update(pan_policy="in-flight", pan_sweep={"sensor": "spinning", "pan_s": 0.0,
                                                               "skipped": "the spinning mount looks all round in flight"})
            return d
        sweep, srec = plan_sweep(belief, evals, final_yaw=d.target.yaw)
        d.target.sweep = sweep
        if sweep is None:
            self.pan_counts["pans_skipped"] += 1
            srec["skipped"] = "no unknown sector in reach"
        else:
            self.pan_counts["in_flight_sweeps"] += 1
            self.pan_counts["in_flight_swept_deg"] += float(srec["swept_deg"])
        d.record.update(pan_policy="in-flight", pan_sweep=srec)
        return d

    def _decide_after_pan(self, belief: Belief) -> Decision:
        pending, self._pending_pan = self._pending_pan, None
        assert pending is not None
        evals, field = evaluate_frontiers(belief, self.r_v_m)
        v = vicinity_set(evals)
        rec = self._record(evals, v, "branch")
        rec["pan"] = True
        rec["vicinity_ids_before_pan"] = pending["before"]
        rec["pan_policy"] = pending["policy"]
        rec["pan_sweep"] = pending["sweep"]
        if not v:
            if pending["node"] is not None:
                self.tree.nodes[pending["node"]].exhausted = True
            return self._recover(belief, evals, field, rec)
        return self._branch(v, field, belief, rec, pending["node"])

    def on_arrival(self, belief: Belief, target: Target) -> None:
        if target.kind == "relay":
            self._arrived_node = target.node

    # -- gate outcomes ------------------------------------------------------------------------

    def _go(self, e: FrontierEval, field, belief: Belief, rec: dict) -> Decision:
        rec["chosen_id"] = e.id
        self._tree_fields(rec)
        return Decision(action="go", target=frontier_target(e, field, belief.omap.grid), record=rec)

    def _branch(self, v: list[FrontierEval], field, belief: Belief, rec: dict,
                at_node: int | None, fresh_frames: bool = True) -> Decision:
        """The local selector's choice among V; ``fresh_frames``: a pan has just taken its frames
        (a skipped or in-flight pan has none: the frames of an earlier pan are not shown; a sensor
        whose camera sees without a pan gives its own, ``Belief.look_frames``: the spinning mount's
        last turn, a LiDAR's body camera)."""
        frames: list = []
        if self.wants_rgb:
            if fresh_frames:
                frames = list(belief.pan_frames)
            elif belief.look_frames is not None:
                frames = list(belief.look_frames())
        context = SelectionContext(belief=belief, r_v_m=self.r_v_m, tree=self.tree, pan_frames=frames)
        answer = self.selector.select(v, context)
        sel = answer if isinstance(answer, Selection) else Selection(  # a researcher's may answer anything
            chosen_id=getattr(answer, "chosen_id", None), info=getattr(answer, "info", None) or {})
        chosen = next((e for e in v if _same_id(e.id, sel.chosen_id)), None)
        if chosen is None:  # a selector must answer with an id from V; fall back to the lowest cost
            rec["selector_fallback"] = (f"id {sel.chosen_id!r} not in V" if hasattr(answer, "chosen_id")
                                        else f"answer {answer!r:.80} is no Selection")
            self.counters["selector_answers_outside_v"] += 1
            chosen = v[0]
        rec["selector"] = getattr(self.selector, "name", type(self.selector).__name__)
        rec["selector_info"] = (sel.info if isinstance(sel.info, dict) else {"info": repr(sel.info)}) or None
        rec["chosen_id"] = chosen.id
        candidates = {e.id: e.frontier.cells for e in v}
        if at_node is not None:
            self.tree.choose_again(at_node, candidates, chosen.id)
        else:
            self.tree.add_branch(belief.pose.xyz, candidates, chosen.id)
        self._tree_fields(rec)
        return Decision(action="go", target=frontier_target(chosen, field, belief.omap.grid), record=rec)

    def _recover(self, belief: Belief, evals: list[FrontierEval], field, rec: dict) -> Decision:
        """|V| = 0: relay to the nearest ancestor with unresolved candidates, else nearest anywhere."""
        self.counters["recoveries"] += 1
        grid = belief.omap.grid
        if self.r_v_m is not None:  # the vicinity search was bounded: search the whole belief
            field = belief.planner.distance_field(belief.omap, belief.pose.xyz, max_length_m=None)
            evals = [FrontierEval(frontier=e.frontier, distance_m=e.distance_m, in_radius=True)
                     for e in evals]
            for e in evals:
                score_viewpoints(e, field, belief.pose.yaw, belief.cfg.vehicle, belief.cfg.planner.w_dir, grid)
        open_ids = {e.id for e in evals if e.admissible}
        finder = belief.frontiers

        def is_open(cells: np.ndarray) -> bool:
            return bool(finder.overlapping_ids(cells) & open_ids)

        def reachable(p: np.ndarray) -> bool:
            return math.isfinite(field.length(int(grid.flat(grid.index_of(p))[0])))

        here = belief.pose.xyz
        while True:
            nid = self.tree.recovery_node(is_open, reachable)
            if nid is None:
                break
            node = self.tree.nodes[nid]
            if np.linalg.norm(node.position - here) < belief.cfg.opal.relay_reach_voxels * grid.resolution:
                node.exhausted = True  # standing on it with nothing admissible nearby
                continue
            self.counters["relays"] += 1
            rec["recovery_to"] = {"node": nid}
            self._tree_fields(rec)
            flat = int(grid.flat(grid.index_of(node.position))[0])
            target = Target(kind="relay", position=node.position.copy(), yaw=belief.pose.yaw,
                            path=field.path(flat), node=nid)
            return Decision(action="go", target=target, record=rec)
        reach = by_cost(e for e in evals if e.admissible)
        if not reach:
            self._tree_fields(rec)
            return Decision(action="finish", reason="no_reachable_frontier", record=rec)
        self.counters["fallbacks"] += 1
        best = reach[0]
        rec["recovery_to"] = {"frontier": best.id}
        rec["chosen_id"] = best.id
        self._tree_fields(rec)
        return Decision(action="go", target=frontier_target(best, field, grid), record=rec)

    # -- records ------------------------------------------------------------------------------

    def _record(self, evals: list[FrontierEval], v: list[FrontierEval], gate: Gate) -> dict[str, Any]:
        return {
            "method": self.name,
            "r_v": self.r_v_m,
            "frontiers": [e.record() for e in evals],
            "vicinity_ids_before_pan": None,
            "vicinity_ids": [e.id for e in v],
            "gate": gate,
            "pan": False,
            "selector": None,
            "chosen_id": None,
            "recovery_to": None,
        }

    def _tree_fields(self, rec: dict) -> None:
        cur = self.tree.current
        rec["tree_node"] = cur
        rec["parent_node"] = None if cur is None else self.tree.nodes[cur].parent

    # -- the selector's hooks ----------------------------------------------------------------

    def prepare(self, cfg, say=None) -> None:
        """A model selector gets its client here: the key, the server and the extra are checked
        before the mission starts (OpalInputError, one line), and that the drone carries a camera
        for a selector that reads RGB frames."""
        self._policy_used = self.policy(cfg) if self.pan else None
        if self.wants_rgb:
            require_rgb_camera(cfg, f"{self.name}'s selector ({getattr(self.selector, 'name', type(self.selector).__name__)})")
        if isinstance(self.selector, LanguageModelSelector) and self.selector.client is None:
            from opal_explore.llm import open_client

            self.selector.client = open_client(cfg.llm, say=say)
        if isinstance(self.selector, LanguageModelSelector):
            self.selector.fallback_flag_share = cfg.llm.fallback_flag_share
            self.selector.warm_up()

    def take_charged_compute_s(self) -> float:
        take = getattr(self.selector, "take_charged_compute_s", None)
        return float(take()) if take is not None else 0.0

    def evidence(self) -> dict[str, dict[str, bytes]]:
        return dict(getattr(self.selector, "evidence", {}) or {})

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {**self.counters, "tree_nodes": len(self.tree.nodes)}
        if self.pan:
            out["pan_policy"] = self.pan_policy or self._policy_used or "full"
            out.update({k: round(v, 1) if isinstance(v, float) else v for k, v in self.pan_counts.items()})
        if isinstance(self.selector, LanguageModelSelector):
            out["llm"] = self.selector.summary()
        elif not isinstance(self.selector, LowestCostSelector):
            out["selector"] = getattr(self, "selector_spec", None) or type(self.selector).__name__
        return out
