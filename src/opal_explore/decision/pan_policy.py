"""How OPAL looks around at a branch point (``opal.pan_policy``; docs/pan-study.md).

The paper pans 360 degrees in place at every branch point (``full``). The cheaper policies read
the map alone to see what a pan could still show:

* **reach** (:func:`pan_reach`): the frontier cells (of every cluster, tiny ones included;
  downsampled, as the coverage test counts them) that a turn here could newly see: nearer than
  the sensor's range less ``opal.pan_reach_margin_m``, inside its vertical half-field (at
  the image's centre column), with no OCCUPIED voxel on the segment from the camera (UNKNOWN ones
  may turn out free) and outside the part of the current frame a turn counts as seen
  (:func:`half_view`). The field is the sensor's (``config.sensor_view``): the body camera's; the
  spinning mount's camera, whose current frame counts as seeing nothing yet (in flight it passes an
  azimuth 2-3 times a turn at 360 deg/s and 10 Hz, fewer than the 3 hits a wall needs,
  :func:`settle_frames`; its turn at a branch point shows every azimuth); a LiDAR, whose every scan
  has seen all round: nothing is in reach (OPAL's pan is a no-op with it anyway).
  Their azimuths, binned every ``opal.pan_sector_deg`` (a bin needs ``opal.pan_sector_min_cells``),
  are the *sectors* a pan must look at; every other yaw shows only what the map already knows
  near the vicinity's frontiers.
* **partial**: the shortest turn whose view (the camera's horizontal field less a margin a side:
  ``opal.pan_view_margin_deg``, or the yaw turned while the map needs to see a wall before it
  calls it occupied, 3 frames of 9 degrees, :func:`half_view`) passes over every sector (:func:`sweep_plan`): the
  complement of one gap between sectors is the arc to see; the yaw goes to the nearer end of it
  and across to the other (two rest-to-rest turns at the yaw limits), or the full 360 degrees when
  that is not faster. No sector: no pan.
* **gated**: no pan when it could not change the lowest-cost choice (:func:`gate`): the pan can
  newly see at most ``opal.gate_max_seen_share`` of the lowest-cost candidate's cells (so it cannot
  cover it: ``frontier.covered_fraction``), and no other candidate could undercut its cost even
  over a straight line to its best viewpoint (the planner cost of the Euclidean distance, a lower
  bound of every grid path the pan could open). Else the full pan. What it does not bound:
  frontiers the pan would create, and viewpoints re-sampled after it.
* **gated-partial**: the gate first; where it lets the pan happen, the partial sweep.
* **in-flight**: no stop: the choice is made on the map as it is (as OPAL-NF would), and the yaw
  sweeps the sectors (the same plan, ending with the turn to the viewpoint's yaw) while the drone
  flies toward it, within the yaw limits; T_pan stays 0.

Each keeps OPAL's decision rule; the decision record says which policy acted and why
(``pan_policy``, ``pan_sweep``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from opal_explore.belief import Belief, YawSweep
from opal_explore.config import sensor_view
from opal_explore.decision.vicinity import FrontierEval
from opal_explore.mapping.occupancy import OCCUPIED, logit
from opal_explore.planning.cost import planner_cost
from opal_explore.planning.yaw_profile import YawProfile, yaw_limits

TWO_PI = 2.0 * math.pi


@dataclass
class Reach:
    """What a turn at the pose could newly see of the frontiers inside r_v (see the module)."""

    azimuths: np.ndarray  # (N,) rad: bearings of the cells in reach
    seen_share: dict[int, float]  # frontier id -> share of its (downsampled) cells in reach
    cells: dict[int, int] = field(default_factory=dict)  # frontier id -> (downsampled) cells counted


def _in_sight(omap, cam: np.ndarray, pts: np.ndarray, step_vox: float) -> np.ndarray:
    """Whether each point is seen from ``cam`` through the map: no OCCUPIED voxel on the segment
    (sampled every ``step_vox`` voxels, the end voxel left out)."""
    if len(pts) == 0:
        return np.zeros(0, dtype=bool)
    grid = omap.grid
    d = pts - cam
    dist = np.linalg.norm(d, axis=1)
    n = int(math.ceil(float(dist.max()) / (step_vox * grid.resolution))) + 1
    s = np.linspace(0.0, 1.0, n + 1)[1:-1]  # inner samples
    ok = np.ones(len(pts), dtype=bool)
    if s.size == 0:
        return ok
    samples = cam[None, None, :] + d[:, None, :] * s[None, :, None]  # (N, S, 3)
    # leave out the samples inside the end voxel (the frontier cell itself is FREE)
    near_end = (1.0 - s)[None, :] * dist[:, None] < 0.5 * grid.resolution
    idx = grid.index_of(samples.reshape(-1, 3))
    inside = np.all((idx >= 0) & (idx < np.asarray(grid.shape)), axis=1)
    occ = np.zeros(len(idx), dtype=bool)
    occ[inside] = omap.state[grid.flat(idx[inside])] == OCCUPIED
    occ = occ.reshape(len(pts), len(s)) & ~near_end
    ok &= ~occ.any(axis=1)
    return ok


def settle_frames(cfg) -> int:
    """Frames that must see a wall before the map calls it OCCUPIED: ``logit(p_occ) / logit(p_hit)``
    hits, rounded up (3 with FUEL's sensor model). A wall seen by fewer is FREE in the map."""
    return max(1, math.ceil(logit(cfg.map.p_occ) / logit(cfg.map.p_hit) - 1e-9))


def half_view(cfg) -> float:
    """The half-field (rad) a turn counts as seen: the camera's horizontal half-field less the
    larger of ``opal.pan_view_margin_deg`` and the yaw a turn at the rate limit makes while
    :func:`settle_frames` frames are taken (3 x 9 degrees): an azimuth at the edge of a turn is
    then seen often enough to settle, as every azimuth of the full pan is (about ten frames)."""
    step_deg = cfg.vehicle.yaw_rate_max_dps / cfg.camera.rate_hz
    margin = max(cfg.opal.pan_view_margin_deg, settle_frames(cfg) * step_deg)
    return math.radians(max(cfg.camera.hfov_deg / 2.0 - margin, 0.0))


def pan_reach(belief: Belief, evals: list[FrontierEval]) -> Reach:
    """The frontier cells a turn here could newly see: of every cluster (tiny ones included:
    a cell in reach lies inside r_v whatever its cluster's average), else of ``evals``'."""
    cfg = belief.cfg
    o, view = cfg.opal, sensor_view(cfg)
    grid = belief.omap.grid
    cam = np.asarray(belief.pose.xyz, dtype=float)
    reach_m = view.max_range_m - o.pan_reach_margin_m
    half_v = math.radians(view.vfov_deg) / 2.0
    # the current frame has seen (often enough) what lies inside this: the body camera's, none of a
    # spinning mount's (each of its frames is too brief to settle a wall), all round for a LiDAR
    half_h = {"camera": half_view(cfg), "spinning": -1.0, "lidar": math.pi}[view.kind]
    yaw = float(belief.pose.yaw)
    azimuths: list[np.ndarray] = []
    share: dict[int, float] = {}
    counted: dict[int, int] = {}
    every = getattr(belief.frontiers, "all", None)  # tiny clusters too: a pan shows them as well
    clusters = every() if every is not None else [e.frontier for e in evals]
    for f in clusters:
        cells = f.downsampled if f.downsampled.size else f.cells
        pts = grid.center_of(grid.unflat(cells))
        d = pts - cam
        horiz = np.hypot(d[:, 0], d[:, 1])
        dist = np.hypot(horiz, d[:, 2])
        az = np.arctan2(d[:, 1], d[:, 0])
        ok = (dist <= reach_m) & (np.abs(np.arctan2(d[:, 2], horiz)) <= half_v)
        ok &= np.abs((az - yaw + math.pi) % TWO_PI - math.pi) > half_h  # outside the current frame
        idx = np.nonzero(ok)[0]
        if idx.size:
            seen = _in_sight(belief.omap, cam, pts[idx], o.pan_sight_step_voxels)
            ok[idx[~seen]] = False
        share[int(f.id)] = float(np.count_nonzero(ok)) / max(1, len(cells))
        counted[int(f.id)] = int(len(cells))
        azimuths.append(az[ok])
    return Reach(np.concatenate(azimuths) if azimuths else np.zeros(0), share, counted)


def sectors(azimuths: np.ndarray, sector_rad: float, min_cells: int) -> list[tuple[float, float]]:
    """The arcs ``(start, width)`` (rad, start in [-pi, pi), counter-clockwise) of the merged
    azimuth bins holding at least ``min_cells`` of ``azimuths``."""
    n_bins = max(1, int(round(TWO_PI / sector_rad)))
    width = TWO_PI / n_bins
    if azimuths.size == 0:
        return []
    b = np.floor((np.asarray(azimuths) + math.pi) / width).astype(np.int64) % n_bins
    need = np.bincount(b, minlength=n_bins) >= min_cells
    if not need.any():
        return []
    if need.all():
        return [(-math.pi, TWO_PI)]
    s0 = int(np.nonzero(~need)[0][0])  # walk from a bin that needs no look, so that no arc wraps
    arcs: list[tuple[float, float]] = []
    first, run = 0, 0
    for k in range(1, n_bins + 1):
        i = (s0 + k) % n_bins  # the last one is s0 again: it closes the run before it
        if need[i]:
            first, run = (i, 1) if run == 0 else (first, run + 1)
        elif run:
            arcs.append((-math.pi + first * width, run * width))
            run = 0
    return arcs


def _turn_time(turns, rate_max: float, acc_max: float) -> float:
    return float(sum(YawProfile.fastest(t, rate_max, acc_max).duration for t in turns if t != 0.0))


def sweep_plan(arcs: list[tuple[float, float]], yaw0: float, half_view: float, rate_max: float,
               acc_max: float, final_yaw: float | None = None) -> tuple[float, ...]:
    """The fastest turns (signed rad, rest-to-rest each) from ``yaw0`` whose view (``half_view``
    a side) passes over every arc; with ``final_yaw``, followed by the turn to it (an in-flight
    pan), which then takes part in the choice. Empty when nothing needs a look."""
    if not arcs:
        return ()
    starts = np.array([a for a, _ in arcs])
    ends = starts + np.array([w for _, w in arcs])
    order = np.argsort(starts)
    starts, ends = starts[order], ends[order]
    best: tuple[float, tuple[float, ...]] = (math.inf, ())
    for g in range(len(starts)):
        # the arc to see: from the start of arc g round to the end of the arc before it
        lo = float(starts[g])
        hi = float(ends[g - 1]) if len(starts) > 1 else float(ends[g])
        while hi <= lo:
            hi += TWO_PI
        a, b = lo + half_view, hi - half_view
        base = lo + (yaw0 - lo) % TWO_PI
        for p in (base, base - TWO_PI):
            y_lo, y_hi = min(p, a), max(p, b)
            d_lo, d_hi = p - y_lo, y_hi - p
            for turns in ((-d_lo, d_lo + d_hi), (d_hi, -(d_hi + d_lo))):
                turns = tuple(t for t in turns if abs(t) > 1e-9)
                end = yaw0 + sum(turns)
                tail = () if final_yaw is None else (math.remainder(final_yaw - end, TWO_PI),)
                t = _turn_time(turns + tail, rate_max, acc_max)
                if t < best[0] - 1e-12:
                    best = (t, turns)
    return best[1]


@dataclass
class PanPlan:
    """What a policy does at one branch point: pan (with ``sweep`` None: the full 360 degrees),
    or not (``skipped``: why), and the decision record's account of it."""

    pan: bool
    sweep: YawSweep | None
    record: dict


def _arcs_deg(arcs: list[tuple[float, float]]) -> list[list[float]]:
    return [[round(math.degrees(a), 1), round(math.degrees(a + w), 1)] for a, w in arcs]


def plan_sweep(belief: Belief, evals: list[FrontierEval], final_yaw: float | None = None
               ) -> tuple[YawSweep | None, dict]:
    """The sectors of the unknown space in reach and the turns through them (see the module);
    ``(None, record)`` when no sector needs a look."""
    cfg = belief.cfg
    reach = pan_reach(belief, evals)
    arcs = sectors(reach.azimuths, math.radians(cfg.opal.pan_sector_deg), cfg.opal.pan_sector_min_cells)
    rate_max, acc_max = yaw_limits(cfg.vehicle)
    yaw0 = float(belief.pose.yaw)
    turns = sweep_plan(arcs, yaw0, half_view(cfg), rate_max, acc_max, final_yaw)
    rec = {"sectors_deg": _arcs_deg(arcs), "cells_in_reach": int(reach.azimuths.size),
           "turns_deg": [round(math.degrees(t), 1) for t in turns],
           "swept_deg": round(math.degrees(sum(abs(t) for t in turns)), 1)}
    if not turns:
        return None, rec
    yaws, y = [], yaw0
    for t in turns:
        y += t
        yaws.append(y)
    return YawSweep(anchor=yaw0, yaws=tuple(yaws)), rec


def plan_partial(belief: Belief, evals: list[FrontierEval]) -> PanPlan:
    """``partial``: turn through the sectors only; the full pan when that is not faster; no pan
    when no sector needs a look."""
    sweep, rec = plan_sweep(belief, evals)
    if sweep is None:
        return PanPlan(False, None, {**rec, "skipped": "no unknown sector in reach"})
    rate_max, acc_max = yaw_limits(belief.cfg.vehicle)
    turns = sweep.turns_from(belief.pose.yaw)
    if _turn_time(turns, rate_max, acc_max) >= _turn_time((TWO_PI,), rate_max, acc_max):
        return PanPlan(True, None, {**rec, "turns_deg": [360.0], "swept_deg": 360.0,
                                    "note": "the sectors' sweep is no faster than the full pan"})
    return PanPlan(True, sweep, rec)


def gate(belief: Belief, evals: list[FrontierEval], v: list[FrontierEval]) -> PanPlan:
    """``gated``: skip the pan when it could not change the lowest-cost choice (see the module)."""
    cfg = belief.cfg
    reach = pan_reach(belief, evals)
    best = v[0]  # V is lowest cost first
    seen = reach.seen_share.get(best.id, 0.0)
    rec: dict = {"lowest_cost_id": best.id, "lowest_seen_share": round(seen, 4),
                 "seen_share": {str(k): round(s, 4) for k, s in reach.seen_share.items()}}
    if seen > cfg.opal.gate_max_seen_share:
        return PanPlan(True, None, {**rec, "turns_deg": [360.0],
                                    "reason": "the pan could cover the lowest-cost candidate"})
    here = np.asarray(belief.pose.xyz, dtype=float)
    yaw = float(belief.pose.yaw)
    grid_res = belief.omap.grid.resolution
    bounds = {}
    for e in v[1:]:
        vp = e.frontier.viewpoints[e.viewpoint_index if e.viewpoint_index is not None else 0]
        straight = max(0.0, float(np.linalg.norm(np.asarray(vp.pos) - here)) - grid_res)  # the field
        lb = planner_cost(straight, yaw, float(vp.yaw), cfg.vehicle, cfg.planner.w_dir)  # counts from the voxel
        bounds[str(e.id)] = round(lb, 4)
        if best.cost is not None and lb < best.cost:
            return PanPlan(True, None, {**rec, "turns_deg": [360.0], "lower_bounds_s": bounds,
                                        "reason": f"candidate {e.id} could undercut it over a straight line"})
    return PanPlan(False, None, {**rec, "lower_bounds_s": bounds, "skipped": "the pan could not change the choice"})
