"""One typed configuration for a mission: every setting lives here once, with its unit in its name.

Profiles (DESIGN.md): ``falcon-sim`` (default; FALCON's simulation settings) and
``falcon-real`` (FALCON's real-robot settings). Both limit depth to 5 m as the paper does.
Override from a YAML file (nested mapping, same names) and from ``--set section.key=value``.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, get_type_hints

import yaml

from opal_explore.errors import OpalInputError


@dataclass(frozen=True)
class VehicleConfig:
    v_max_mps: float = 2.0
    a_max_mps2: float = 3.0
    yaw_rate_max_dps: float = 90.0
    yaw_acc_max_dps2: float = 90.0
    body_radius_m: float = 0.1  # sphere checked against the ground truth for collisions
    hover_speed_mps: float = 1e-3  # slower counts as hovering: the planner costs (planning/cost.py) then add no
    #                                heading or velocity change (FUEL's ViewNode::computeCost: |v| > 1e-3, and
    #                                FALCON's computePathCost likewise); here because the costs read the vehicle's state


@dataclass(frozen=True)
class CameraConfig:
    hfov_deg: float = 90.0
    vfov_deg: float = 73.7
    width_px: int = 160  # effective depth rays across
    height_px: int = 120  # effective depth rays down
    min_range_m: float = 0.1
    max_range_m: float = 5.0
    rate_hz: float = 10.0
    rgb_width_px: int = 160  # RGB camera on the same mount (language-model variants)
    rgb_height_px: int = 120


SENSOR_KINDS = ("camera", "spinning", "lidar")  # sensor.kind (sim/sensor.py, docs/pan-study.md)
# sensor.lidar_model: named LiDARs, each the SensorConfig fields it sets (beneath a config file's and
# --set's own lidar_* settings, which win). Ouster OS0 datasheet rev. 7 (1024x10 mode, 90 deg vertical
# field, 32 or 128 beams); Velodyne VLP-16 datasheet (16 beams over +-15 deg, 0.2 deg azimuth at 10 Hz).
# The range is no preset's: every LiDAR keeps sensor.lidar_max_range_m (the camera's 5 m by default).
LIDAR_MODELS: dict[str, dict[str, Any]] = {
    "os0-32": {"lidar_beams": 32, "lidar_vfov_deg": 90.0, "lidar_columns": 1024, "lidar_rate_hz": 10.0},
    "os0-128": {"lidar_beams": 128, "lidar_vfov_deg": 90.0, "lidar_columns": 1024, "lidar_rate_hz": 10.0},
    "vlp-16": {"lidar_beams": 16, "lidar_vfov_deg": 30.0, "lidar_columns": 1800, "lidar_rate_hz": 10.0},
}


@dataclass(frozen=True)
class SensorConfig:
    """Which depth sensor the drone carries (issue 20 item 2; ``sim/sensor.py``, docs/pan-study.md).

    ``camera``: the forward pinhole depth camera of :class:`CameraConfig` on the body (the paper's;
    a pan turns the body). ``spinning``: the same camera on a mount that turns at ``mount_rate_dps``
    about the vertical axis, independent of the body's yaw (the paper's future work): the camera's
    yaw is the body's plus ``mount_rate_dps`` times the motion time (flight and pans), frames at
    ``camera.rate_hz``; a pan holds the body still for one turn of the mount, ``360 / mount_rate_dps``
    s. ``lidar``: a 360-degree scanning LiDAR, by default the Ouster OS0-32 (32 beams evenly over a
    90-degree vertical field, +-45 deg; 1024 columns a turn at 10 Hz, the sensor's "1024x10" mode;
    Ouster OS0 datasheet, rev. 7), its range clipped to the camera's 5 m so that comparisons are
    fair (the OS0 reaches 35-50 m); a pan is unnecessary (OPAL's is a no-op of zero time). The RGB
    camera (model selectors' pan frames) is the camera's: on the spinning mount with ``spinning``,
    on the body with ``lidar`` (``lidar_body_camera``). ``lidar_model`` names a LiDAR of
    ``LIDAR_MODELS`` (its beams, field, columns and rate; explicit ``lidar_*`` settings win).
    ``plan_for_sensor``: the frontier viewpoints' coverage and the pan policies' reach use the
    sensor's field (all round for the mount and the LiDAR; ``config.sensor_view``), else the body
    camera's whatever the sensor (the rule before 2026-12-21; measured that day, the mount at 360
    deg/s keeps more AUC with it, the LiDAR less: docs/pan-study.md)."""

    kind: str = "camera"  # camera | spinning | lidar (SENSOR_KINDS)
    lidar_model: str = "os0-32"  # lidar: a named LiDAR (LIDAR_MODELS) whose numbers the lidar_* fields default to
    plan_for_sensor: bool = True  # viewpoints and pan reach follow the sensor's field (False: the camera's, as before)
    lidar_body_camera: bool = True  # lidar: an RGB camera on the body beside it (camera.rgb_*), the model
    #                                 selectors' frames; False: no camera, a model selector cannot fly
    mount_rate_dps: float = 360.0  # spinning: the mount's turn rate (deg/s), counter-clockwise
    lidar_beams: int = 32  # lidar: beams (rows) of one scan, evenly spaced over the vertical field (OS0-32)
    lidar_vfov_deg: float = 90.0  # lidar: vertical field, centred on the horizon (OS0: +-45 deg; VLP-16: 30)
    lidar_columns: int = 1024  # lidar: azimuth samples of one 360-degree scan (OS0 1024x10 mode), a multiple of 4
    lidar_rate_hz: float = 10.0  # lidar: scans a second (OS0 1024x10 mode)
    lidar_min_range_m: float = 0.1  # lidar: nearest return (the camera's, for a fair comparison; the OS0's is ~0.3 m)
    lidar_max_range_m: float = 5.0  # lidar: farthest return (the camera's 5 m; the OS0's own is 35-50 m)


@dataclass(frozen=True)
class MapConfig:
    resolution_m: float = 0.1
    p_hit: float = 0.65  # FUEL's sensor model
    p_miss: float = 0.35
    p_min: float = 0.12
    p_max: float = 0.90
    p_occ: float = 0.80
    clearance_m: float = 0.3  # planning clearance from occupied and unknown; flight band = box shrunk by it
    start_free_radius_m: float = 0.1  # the drone's own body space is known free at take-off


@dataclass(frozen=True)
class FrontierConfig:
    min_cluster_cells: int = 100  # smaller clusters are kept as "tiny": never targets
    split_radius_m: float = 2.0  # split a cluster whose downsampled cells lie farther in xy
    downsample: int = 3  # cells per axis merged for split and coverage tests
    viewpoint_ring_min_m: float = 1.5
    viewpoint_ring_max_m: float = 2.5
    viewpoint_rings: int = 4
    viewpoint_angle_step_deg: float = 15.0
    min_viewpoint_coverage: int = 15  # keep candidates covering more than this many cells
    max_viewpoints: int = 15  # ranked viewpoints kept per cluster
    coverage_through_unknown: bool = False  # coverage rays pass unknown voxels (the old rule); False:
    #                                         unknown voxels stop them (FUEL/FALCON frontier_finder.cpp countVisibleCells)
    clear_of_occupied_m: float = 0.0  # > 0: candidates with no occupied voxel within this (a cube) are
    #                                   preferred, the others kept only when no clear one covers enough
    #                                   (FALCON's isNearOccupied); 0: no preference (FUEL's; the shared default)
    unknown_view_cut: bool = False  # true: of the candidates left, keep those whose camera looks into more
    #                                unknown voxels than the mean + unknown_view_z standard deviations (all if
    #                                none does; FALCON's z-score cut, frontier_finder.cpp sampleViewpoints;
    #                                every candidate's coverage is then counted exactly); false: FUEL's (shared)
    unknown_view_z: float = 0.0  # ... the cut's z-score (ff.yaml viewpoint_z_score_cutoff)
    unknown_view_fan: int = 3  # ... its rays end on a (2n + 1)^2 grid of the far plane at max range
    #                            (perception_utils.cpp cam_fov_voxels_: steps of y_max / 3 and z_max / 3)
    covered_fraction: float = 0.2  # a target is covered when this share of its cells left the frontier
    update_margin_m: float = 1.0  # the changed box grows by this before the rescan


@dataclass(frozen=True)
class PlannerConfig:
    w_dir: float = 1.5  # FUEL's weight of the heading change in the planner cost
    corner_deviation_m: float = 0.08  # largest distance a blended corner may cut from the grid path
    traj_dt_s: float = 0.05  # sampling step of executed trajectories
    # how a path becomes a trajectory (planning/speed_profile.py, trajectory.py; ours, no original)
    profile_step_m: float = 0.05  # arc-length step of the speed knots (limits hold exactly between them)
    profile_min_piece_intervals: int = 2  # knots per line or arc at least, so a piece between two stops can be flown
    stop_turn_margin_deg: float = 0.1  # a corner within this of a reversal (a turn > 180 - this) stops instead of blending
    yaw_slow_min_mps: float = 1e-3  # slow_for_yaw: the slowest cruise a translation is capped to (a crawl)
    yaw_slow_bisections: int = 30  # ... bisection steps for the largest cap that lasts the turn (to ~2e-9 of v_max)
    corner_refit_factor: float = 0.25  # a corner blend that cuts into the clearance is refitted this much smaller ...
    corner_min_blend_m: float = 0.01  # ... and below this deviation stops at its waypoint instead (refit_corners)
    splice_lead_margin_m: float = 0.3  # a splice leaves the current heading this far beyond the braking distance
    #                                    (room for the corner blended there; trajectory.lead_point)
    escape_radius_m: float = 0.6  # FREE voxels this close to the start may be crossed to leave the clearance margin
    corner_normal_acc_share: float = 0.7  # k: centripetal share of a_max on blended corners (v <= sqrt(k a_max r))
    replan_period_s: float = 3.0  # motion time between re-plans to the same target (FALCON; FUEL uses 1.5)
    replan_min_gain_m: float = 0.5  # a re-planned path replaces the current one only when this much shorter
    slow_for_yaw: bool = True  # a turn that outlasts the translation slows the translation to end with it
    #                            (FUEL's and FALCON's time_lb); False: hold the end position until the yaw is done
    last_direction_min_step_m: float = 0.3  # the baselines' last flight direction spans at least this much of
    #                                         the recent trace (strategies/common.last_direction)


@dataclass(frozen=True)
class OpalConfig:
    pan_match_max_deg: float = 45.0  # frontier-view match threshold (Sec. III-C)
    pan_rgb_step_deg: float = 30.0  # RGB frames are sampled every this many degrees of a pan
    vicinity_path_factor: float = 2.0  # q_t(f)=1 needs a path no longer than factor * (r_v + ring max)
    max_target_attempts: int = 2  # a frontier reached this often without being covered is given up
    slab_size_m: float = 12.0  # side of the top-down map slab, centred on the robot
    slab_px: int = 480  # the slab image's side in pixels
    slab_band_m: float = 0.5  # the slab shows the map within this height of the robot (max over the band)
    relay_reach_voxels: int = 2  # a relay node nearer than this many voxels is reached: with nothing
    #                              admissible around it, it is exhausted (recovery, strategies/opal.py)
    # how a branch point looks around before the choice (decision/pan_policy.py, docs/pan-study.md):
    # full (the paper's 360-degree pan in place) | partial | gated | in-flight | gated-partial (PAN_POLICIES)
    pan_policy: str = "full"
    pan_sector_deg: float = 10.0  # partial, in-flight: azimuth bins of the unknown space in reach
    pan_sector_min_cells: int = 1  # ... a bin with fewer frontier cells in reach needs no look
    pan_view_margin_deg: float = 5.0  # a bin counts as seen this far inside the camera's horizontal edge
    pan_reach_margin_m: float = 0.2  # a frontier cell is in reach this much short of camera.max_range_m
    pan_sight_step_voxels: float = 0.5  # line-of-sight samples from the camera to a cell, in voxels
    gate_max_seen_share: float = 0.2  # gated: the lowest-cost candidate is kept when the pan can newly see at
    #                                   most this share of its cells (frontier.covered_fraction: it cannot be covered)


PAN_POLICIES = ("full", "partial", "gated", "in-flight", "gated-partial")  # opal.pan_policy (decision/pan_policy.py)
TSP_SOLVERS = ("lkh", "ortools", "fast-tsp", "greedy")  # tsp.solver (planning/tsp.py)


@dataclass(frozen=True)
class TspConfig:
    """The tour solver shared by the tour-based baselines (planning/tsp.py)."""

    solver: str = "lkh"  # lkh (elkai; LKH is academic/non-commercial only) | ortools (extra [tsp],
    #                      Apache-2.0) | fast-tsp (extra [tsp], MIT) | greedy; why lkh is the default:
    #                      docs/benchmarks.md "Tour solvers" (benchmarks/tours.py)
    lkh_runs: int = 1  # LKH restarts per solve (elkai); bounds the solve time (elkai holds the GIL)
    lkh_max_nodes: int = 150  # larger instances get the recorded greedy fallback instead of the solver
    exact_max_nodes: int = 6  # up to this many nodes besides the depot: exact DP instead of the solver
    or_opt_passes: int = 4  # the greedy tours' or-opt: at most this many improving passes over the tour (ours;
    #                         planning/tsp.py greedy_tour; falcon's greedy SOP has falcon.sop_greedy_passes)
    cost_scale: float = 1000.0  # the solvers take integers: costs (s) are scaled by this (FUEL uses 100)
    time_limit_ms: float = 50.0  # wall-clock budget of ortools' guided search and of fast-tsp per solve
    one_off_time_limit_ms: float = 1000.0  # ... for a one-off solve with a timeout (the oracle's tour)
    retry_time_limit_ms: float = 1000.0  # ortools: a guided search that found no first tour within its limit (a loaded
    #                                      machine) retries unguided for at least this long (ours)


@dataclass(frozen=True)
class FuelConfig:
    """FUEL-style tour over the clusters (Zhou et al. 2021; FUEL's exploration_manager/launch/algorithm.xml)."""

    replan_period_s: float = 1.5  # motion time between tour re-plans in flight (fsm/thresh_replan3); 0: off
    near_end_s: float = 0.5  # re-plan when the trajectory has less than this left (fsm/thresh_replan1)
    near_end_before_braking: bool = True  # ... counted from where our braking starts (FUEL's B-spline still flies there)
    covered_min_time_s: float = 0.5  # no covered-frontier re-plan before this long on a trajectory (fsm/thresh_replan2)
    covered_fraction: float = 0.2  # any cluster with this share of its cells no longer frontier asks for a
    #                                re-plan (frontier/min_view_finish_fraction; frontier_finder.cpp isFrontierCovered)
    replan_lag_s: float = 0.2  # a plan made in flight starts this long after the decision (fsm/replan_time)
    radius_far_m: float = 5.0  # re-decide after this much path on one plan (planExploreMotion's radius_far cut)
    max_first_searches: int = 3  # a tour starting on a lower-bounded cluster settles it this many times, then the whole row (ours)
    min_candidate_dist_m: float = 0.75  # viewpoints nearer the drone are skipped by the refinement and the
    #                                     refinement radius (frontier/min_candidate_dist; getViewpointsInfo)
    refine_local: bool = True  # exploration/refine_local
    refined_num: int = 7  # clusters along the tour whose viewpoints are refined (exploration/refined_num)
    refined_radius_m: float = 5.0  # stop refining past this distance once 2 are in (exploration/refined_radius)
    top_view_num: int = 15  # viewpoints per cluster considered by the refinement (exploration/top_view_num)
    max_decay: float = 0.8  # ... with coverage >= this share of the cluster's best (exploration/max_decay)
    search_max_m: float = 8.0  # the cost searches (pose to viewpoint, viewpoint to viewpoint) stop at this
    #                             path length; beyond, the lower bound max(straight line, this) stands in
    #                             (FUEL: A* with a 1 ms limit, astar/max_search_time, and a fallback cost)


@dataclass(frozen=True)
class FalconConfig:
    """FALCON's hierarchical planner (Zhang et al. 2024; HKUST-Aerial-Robotics/FALCON, package
    falcon_planner). Files: hgrid.yaml = exploration_preprocessing/config/hgrid.yaml,
    ff.yaml = exploration_preprocessing/config/frontier_finder.yaml, em.yaml =
    exploration_manager/config/exploration_manager.yaml, hg.cpp =
    exploration_preprocessing/src/hierarchical_grid.cpp, em.cpp =
    exploration_manager/src/exploration_manager.cpp."""

    # space decomposition
    cell_size_max_m: float = 5.0  # cells at most this long on each side (hgrid.yaml cell_size_max)
    map_dimension: int = 0  # 3: zones of 3-D components (hg.cpp getCCLCenters); 2: of the voxel layer at
    #                         slice_height_m, cells as columns (getCCLCenters2D); 0: by the box, as FALCON's map
    #                         configs choose (config/map/*.yaml: 2 for its single-storey maps, 2 m boxes; 3 for
    #                         duplex_office, 4 m, and power_plant): 2 when the box is at most planar_max_height_m tall
    planar_max_height_m: float = 3.0  # one storey (a storey is 2.4-3 m; two need 4.8 m or more)
    slice_height_m: float = 1.0  # the 2-D variant's layer, above the box's floor (getCCLCenters2D: height = 1.0)
    zone_downsample: int = 2  # voxels per block side, one sample per block (hgrid.yaml ccl_step)
    min_zone_samples: int = 10  # a zone of fewer blocks is dropped (hg.cpp getCCLCenters2D, num_voxels < 10)
    min_unknown_share: float = 0.1  # an unknown zone needs this share of its cell's blocks (hgrid.yaml min_unknown_num_scale)
    free_clearance_m: float = 0.5  # free zones keep farther than this off obstacles (hg.cpp getCCLCenters*
    #                                isFreeInflated: ESDF > 0.5); paths between zones may pass nearer. 0: no clearance
    # coverage path and its costs
    hybrid_search_radius_m: float = 15.0  # grid search within this, graph search beyond (em.yaml)
    unknown_penalty_factor: float = 2.0  # cost factor on paths into unknown zones / through unknown (em.yaml)
    far_cost_m: float = 1000.0  # added to costs beyond the search radius and from the drone to unknown zones (hg.cpp calculateCostMatrixSingleThread)
    z_speed_mps: float = 1.0  # a path's height change costs |dz| / this (pathfinding path_cost_evaluator.cpp computePathCost, "max z velocity")
    # local planner
    sop_exact_max_frontiers: int = 12  # the SOP exact (subset DP, 2^m: 40 ms at 12 frontiers x 30 chain nodes) up to
    #                                    this many frontiers, else the greedy SOP (ours; FALCON: branch and bound, 1 s)
    sop_chain_max_nodes: int = 0  # the SOP sees this many coverage-path nodes after the first, open after; 0: all
    #                               (FALCON's whole grid_tour2_; ours before 2026-12-21: 4)
    sop_greedy_passes: int = 8  # beyond the exact limit: nearest neighbour, then at most this many or-opt passes
    #                             (ours; FALCON: its branch and bound from nearest neighbour, 1 s)
    sop_greedy_segment: int = 3  # ... moving runs of up to this many frontiers, forwards or reversed
    sop_search_factor: float = 2.0  # a frontier's SOP search is bounded at factor * its farthest target + slack (ours)
    sop_search_slack_m: float = 2.0  # ... within the hybrid search radius
    path_shape: bool = True  # costs read the paths as FALCON's computePathCost: the first segment's direction,
    #                          a velocity-change term per corner, the climb summed (false: the straight line,
    #                          no corners, the ends' height difference; ours before 2026-12-21)
    sop_drone_velocity: bool = False  # an ablation, not FALCON's: the SOP's drone row with the velocity change
    #                                   (FALCON's: computeCost(..., Vector3d::Zero(), ...) in planExploreMotionHGrid)
    refined_num: int = 7  # frontiers of the local tour refined (em.yaml refined_num)
    refined_radius_m: float = 5.0  # ... stopping past this once two are in (em.yaml refined_radius)
    max_decay: float = 0.8  # candidate viewpoints cover at least this share of the best one (em.yaml)
    top_view_num: int = 15  # at most this many candidate viewpoints per frontier (em.yaml)
    min_candidate_dist_m: float = 0.5  # the refinement skips viewpoints nearer the drone, unless none is left
    #                                    (ff.yaml min_candidate_dist; frontier_finder.cpp getViewpointsInfo)
    cluster_size_xy_m: float = 2.5  # falcon's frontier finder splits clusters at this (ff.yaml cluster_size_xy;
    #                                 the shared frontier.split_radius_m is FUEL's 2.0)
    min_candidate_occupied_clearance_m: float = 0.5  # falcon's viewpoints this clear of obstacles are preferred
    #                                   (ff.yaml; frontier_finder.cpp sampleViewpoints, isNearOccupied)
    viewpoint_unknown_cut: bool = True  # falcon's viewpoints cut to those looking into more unknown voxels
    #                                     than the mean (frontier_finder.cpp sampleViewpoints; false: no cut,
    #                                     ours before 2026-12-21, an ablation)
    viewpoint_z_score_cutoff: float = 0.0  # ... above the mean by this many standard deviations (ff.yaml)
    # re-planning (exploration_manager/src/exploration_fsm.cpp and em.yaml fsm/)
    min_view_finish_fraction: float = 0.25  # any frontier this much covered asks for a re-plan (ff.yaml)
    watch_all_frontiers: bool = True  # the covered trigger watches every frontier, dormant ones too, as
    #                                   FALCON's isFrontierCovered (frontier_finder.cpp); false: only the
    #                                   local tour's (ours before 2026-12-21, an ablation)
    replan_thresh1_s: float = 0.05  # re-plan when the trajectory has less than this left (em.yaml fsm/replan_thresh1)
    near_end_before_braking: bool = False  # 0.05 s before the end is the arrival, in FALCON too
    replan_thresh2_s: float = 0.2  # no covered check before this long on a trajectory (em.yaml fsm/replan_thresh2)
    replan_thresh3_s: float = 3.0  # re-plan every this long (em.yaml fsm/replan_thresh3)
    replan_duration_s: float = 0.1  # the new plan starts this long after the tick (em.yaml fsm/replan_duration_default)
    radius_far_m: float = 7.0  # a plan is cut after this much path (em.cpp planTrajToView radius_far)


@dataclass(frozen=True)
class EdenConfig:
    """EDEN-style dual layer (EDEN/Exploration/eden/resource/eden_sim_classical_office_low.yaml)."""

    node_spacing_m: float = 2.0  # topological graph: at most one node per cell of this size
    blocked_retry_every: int = 4  # graph updates between re-checks of edges found blocked (ours)
    blocked_retry_pairs: int = 8  # blocked node pairs re-checked then (ours)
    region_size_m: float = 3.0  # frontiers are grouped into regions on this grid (Frontier/grid_scale)
    lambda_e: float = 0.3  # local score exp(-lambda_e * t) (Exp/lambdaE)
    lambda_a: float = 0.5  # turn rate omega = sqrt(a_max * lambda_a / r) of the turn cost in t (Exp/lambdaA)
    acc_gain: float = 0.5  # weight of the turn time theta / omega in t (MR_DTG/AccGain)
    yaw_gain: float = 1.75  # weight of the yaw time |dyaw| / yaw_rate_max in t (MR_DTG/YawGain)
    h_thresh_m: float = 7.0  # local layer: regions within 0.8 * this of path join the first routed one (MR_DTG/H_thresh)
    replan_period_s: float = 1.25  # motion time between re-decisions in flight (Exp/replan_duration); 0: off
    near_end_s: float = 0.15  # re-plan this long before the trajectory ends (eden.cpp: replan_t_ = min(
    #                           replan_duration, duration - 0.15))
    near_end_before_braking: bool = False  # 0.15 s before the end is the arrival, in EDEN too
    replan_lag_s: float = 0.1  # a plan made in flight starts this long after the decision (Exp/reach_out_t)
    reach_m: float = 1.039  # a target within this distance of the drone ... (eden.cpp ViewPointsCheck:
    reach_yaw_rad: float = 0.25  # ... and this yaw is reached: dropped, re-plan (|LowResMap/node_*| = |(0.6, 0.6, 0.6)|)
    lookahead_m: float = 2.4  # the score's turn direction and radius aim at the grid path's point this far
    #                           along (mr_dtg_plus_path_search.cpp FindFastExpTarget: path_temp[4], nodes of 0.6 m)
    short_path_m: float = 1.5  # paths shorter score half (FindFastExpTarget: amp, a path of fewer than four
    #                            0.6 m nodes: at most two steps, under 2.5 steps of 0.6 m)
    short_path_factor: float = 0.5  # ... this factor (amp)
    h_near_share: float = 0.8  # local layer: regions within this share of h_thresh_m of path join (FindFastExpTarget)
    hover_speed_mps: float = 0.01  # slower is hovering: the last flight direction stands in (EDEN's |vs| < 0.01)
    edge_max_diagonals: float = 1.5  # an edge stands for a grid path of at most this many node-cell diagonals (ours)
    attach_tries: int = 6  # a point attaches to the first of its this many nearest nodes in line of sight (ours) ...
    attach_reach_cells: float = 2.5  # ... among those within this many node cells (else the nearest of them)
    local_search_factor: float = 2.0  # the local layer's first search stops at factor * (route + ring max) + slack,
    local_search_slack_m: float = 5.0  # ... at least 0.8 h_thresh_m (ours: the regions it scores lie within)


@dataclass(frozen=True)
class ObservableConfig:
    """How the observable set (coverage's denominator) samples the camera's reach (observable.py)."""

    pose_spacing_m: float = 1.0  # one reachable pose per cube of this edge (lattice of sampled positions)
    ray_step_deg: float = 1.0  # angular step of the panoramic rays, in azimuth and in elevation


@dataclass(frozen=True)
class OracleConfig:
    """The ground-truth oracle (strategies/oracle.py): set cover of the observable set, LKH tour."""

    cover_fraction: float = 0.98  # the planned flight (viewpoints and legs' frames) sees this share of the observable set
    finish_fraction: float = 0.98  # after the tour, extra viewpoints until the map knows this share
    min_gain_voxels: int = 50  # ... or when the best viewpoint would add fewer voxels than this
    ray_step_deg: float = 1.0  # panoramas of the simulated flight and of the in-flight check
    cover_ray_step_deg: float = 1.0  # panoramas of the set cover's gains
    candidate_spacing_m: float = 2.0  # viewpoint candidates: the best-seeing sampled pose per cube of this size
    tsp_timeout_s: float = 30.0  # LKH's budget; beyond it (or on failure) a nearest-neighbour tour
    lkh_runs: int = 4  # LKH restarts of the tours inside the local search
    lkh_runs_final: int = 8  # LKH restarts of the final tour
    min_progress_m: float = 0.3  # a leg shorter than this toward an unseen viewpoint is no progress
    stop_cost_m: float = 10.0  # a viewpoint's stop (its pan) as distance, in the tour-aware choice of viewpoints
    second_stop_cost_m: float = 4.0  # the cover and local search once more with this stop cost, the shortest tour
    #   that sees the goal wins (greedy covers are brittle: on office-small each of 10 and 4 m gave the shorter tour on
    #   some start); equal to stop_cost_m: one search
    third_stop_cost_m: float = 10.0  # ... and a third time with this one; equal to either of the others (default): no
    #   third search. At 2 m (2026-12-21) leaky-tunnel start 0 flew 53.3 m against 55.2 (opal-nfp@10 1.010 -> 1.039x
    #   the oracle) but office-small start 1 a shorter tour to a lower coverage (36.1 m to 98.41 % against 36.7 m to
    #   98.54 %), where opal-nfp@10 reached it at 0.974x: the planned tour is not the distance at equal coverage
    leg_frame_period_s: float = 0.3  # the simulated flight: a leg's camera frames this often along its trajectory
    #                                  (the camera's 0.1 s frames overlap; every third keeps the renders few)
    local_search_rounds: int = 8  # tour, simulate, swap, drop redundant viewpoints, top up: at most this often
    cover_accept_share: float = 0.8  # thresholded lazy greedy: a re-rendered candidate is taken when its gain per
    #                                  metre is at least this share of the best upper bound left (the classic lazy
    #                                  greedy takes 1.0: ~7x more renders on a 40 x 40 m building for a cover a few
    #                                  viewpoints smaller)
    arrive_tol_m: float = 0.05  # in flight: a viewpoint this close is reached (its pan follows)
    max_replans: int = 8  # in-flight re-plans of the rest after the tour (each appends a tour of extra viewpoints)
    swap_tries: int = 8  # local search: per viewpoint, the poses with the largest detour savings tried in its place
    #                      (0: no swaps)
    swap_min_saving_m: float = 0.2  # ... a move must shorten the detour by at least this much (below it, noise of the
    #                                 path lengths rather than a shorter tour)
    keep_tried_panoramas: bool = False  # keep the panoramas of rejected swap poses (memory against renders)
    arrival_points: int = 4  # a leg arrives facing from its grid path's point this many before the end (counting
    #                          the end) to the end: 3 steps, 0.3 m at 0.1 m voxels, where one step alone gives
    #                          only 45-degree headings (ours; used by the plan's simulated flight and in flight)
    partial_leg_ahead_points: int = 3  # a leg cut where the belief ends faces the path's point this many further on
    graph_joined_share: float = 0.5  # a pose whose pose-graph row reaches fewer than this share of the poses also
    #                                  gets a grid Dijkstra row (the graph does not join it; PathLengths.rows)


SOP_DP_MAX_FRONTIERS = 16  # planning/sop.py: the exact SOP's tables hold 2^m x (m + 1) costs a stage (9 MB at 16)
SOP_DP_MAX_TABLE_BYTES = 64_000_000  # ... and (L + 1) int8 parent tables of 2^m x (m + 1) for L chain nodes (1.1 MB
#                                      a node at 16 frontiers, 53 kB at 12): beyond this, the greedy SOP
LLM_PROVIDERS = ("gemini", "openai")  # llm.provider
LLM_ON_ERROR = ("fallback", "fail")  # llm.on_error


@dataclass(frozen=True)
class LlmConfig:
    """The language-model selectors' client (opal-v/of/l@R): ``llm/`` and ``decision/llm_selector.py``.

    The API key itself is never a setting: ``api_key_env`` names the environment variable holding it."""

    provider: str = "gemini"  # gemini (Google's google-genai SDK) | openai (any OpenAI-compatible server)
    model: str = "gemini-2.0-flash"  # the paper's model
    base_url: str = ""  # the server; empty: the provider's own (Ollama: http://localhost:11434/v1)
    api_key_env: str = ""  # variable holding the key; empty: GEMINI_API_KEY / OPENAI_API_KEY
    timeout_s: float = 30.0  # one request's limit; past it the decision falls back
    retries: int = 3  # further attempts after HTTP 429 or 5xx
    backoff_s: float = 1.0  # wait before the first retry; doubles at each further one
    temperature: float = 0.0
    max_output_tokens: int = 512
    cache_dir: str = ""  # answers on disk, keyed by model + prompt + images; empty: none (bench: OUT/llm-cache)
    on_error: str = "fallback"  # fallback: the NFP choice, reason recorded | fail: the run fails
    fallback_flag_share: float = 0.10  # a run whose fallbacks / queries exceeds this is flagged (CLI, csv, report)


@dataclass(frozen=True)
class SimConfig:
    frontier_period_s: float = 0.5  # frontier refresh and target checks while moving
    near_end_s: float = 0.5  # decide again in flight this long before a target is reached (FUEL thresh_replan1)
    near_end_before_braking: bool = True  # nearest and the oracle count near_end_s back from where the final braking starts
    near_end_repeat_s: float = 0.5  # ... and, so counted, having kept the target, ask again this often until it is reached
    decision_lag_s: float = 0.1  # a plan decided in flight takes over this long after the tick (one frame)
    splice_tries: int = 4  # switch times tried along the current trajectory before braking instead
    splice_step_s: float = 0.25  # between those switch times
    stop_speed_mps: float = 0.1  # slower than this after flying faster counts as a stop
    stop_end_window_s: float = 0.25  # a stop this close (s) to the end of a plan's translation is its arrival (stops_by_cause)
    look_around_spacing_m: float = 1.0  # no recovery look-around within this of an earlier one
    trace_len: int = 600  # recent positions kept in the belief (the map slab draws them)
    max_time_s: float = 3600.0  # simulated elapsed-time limit
    max_distance_m: float = 3000.0
    max_decisions: int = 5000  # decisions at rest and in flight
    pan_panorama: bool = False  # a turn in place (pan, look-around) senses the cylinder its frames cover,
    #                             each ray once, not every frame (sim.sensor.TurnSensor; docs/decisions.md)
    panorama_col_oversample: int = 3  # the cylinder's columns per pinhole centre column step (azimuth)
    panorama_row_oversample: int = 2  # and its rows per pinhole row step (elevation)
    panorama_weighted: bool = True  # a panorama ray's update counts for the frames of a turn at the yaw-rate
    #                                 limit that see its azimuth (about 10), so the log-odds end where the frames' do


@dataclass(frozen=True)
class SceneFetchConfig:
    """Downloads of the public benchmark scenes (``opal scenes fetch``, world/registry.py). Not a
    section of a mission's :class:`Config`: nothing here changes what a mission does."""

    base_url: str = "https://raw.githubusercontent.com"  # files at BASE/OWNER/REPO/COMMIT/PATH
    mirror_env: str = "OPAL_SCENE_MIRROR"  # environment variable that replaces base_url (mirrors, tests)
    timeout_s: float = 30.0  # connect / read timeout of one download request
    progress_after_s: float = 2.0  # a download still running after this long shows a progress bar
    chunk_bytes: int = 65536  # download chunk size


@dataclass(frozen=True)
class ViewConfig:
    """Watching a run in rerun (``viz/rerun_log``, ``opal explore --live``, ``opal replay``). Not a
    section of a mission's :class:`Config`: the logger only observes."""

    log_every: int = 10  # the heavy entities (map, frontiers, depth, RGB) every this many frames
    rgb_every_logs: int = 4  # ... and an RGB frame (a second ray cast) at every this many of those logs
    pose_batch_frames: int = 50  # poses and coverage go out in columns of this many frames (and at decisions)
    map_tile_voxels: int = 24  # the map's point clouds: one per column tile of this many voxels a side (2.4 m)
    frontier_tile_factor: int = 2  # frontier tiles are this many map tiles a side: a change re-sends its
    #                                clusters' tiles, and fewer, larger ones cost less
    trace_strip_frames: int = 400  # the trace goes out as line strips of at most this many frames
    ceiling_gap_m: float = 1.0  # a ceiling voxel (held back to decisions) has free space under it this deep
    log_queue_jobs: int = 64  # the logging thread's queue: a full one makes the mission wait, nothing is dropped
    grpc_port: int = 9876  # rerun's gRPC port: of the viewer (--live) or of the recording's server (--web); rerun's default
    web_port: int = 9090  # the port of rerun's web viewer page (--web)


@dataclass(frozen=True)
class SweepConfig:
    """How ``opal bench`` runs a sweep (evaluation/sweep.py). Not a section of a mission's
    :class:`Config`: nothing here changes what a mission does."""

    time_limit_s: float = 3600.0  # wall time one run may take before it is stopped and recorded as failed; 0: none


@dataclass(frozen=True)
class ScheduleConfig:
    """How a sweep orders its runs and foresees its end (``evaluation/schedule.py``), and how
    its Ray backend meets a cluster. Not a section of a mission's :class:`Config`: nothing here
    changes what a run does. The cost model: one mission's wall seconds on one quiet core =
    the method's factor × the scene's free volume (m³: voxels not occupied in the exploration
    box). OPAL's factor is office-small's quiet 8.9 s over its 301 m³; the others keep the
    ratios of the medians of wall_s / free volume measured on office-small and simple_room
    (2026-12-20, 24 runs, docs/benchmarks.md): EDEN 0.57 and FALCON 0.91 of OPAL's; FUEL
    (twice FALCON), the oracle and the model selectors are guesses. A sweep rescales them by
    what its own finished runs took."""

    opal_s_per_m3: float = 0.030  # OPAL without a model (opal-nf@R, opal-nfp@R, nearest)
    model_s_per_m3: float = 0.060  # OPAL with a model selector (opal-v/of/l@R): the answers' latency on top
    eden_s_per_m3: float = 0.017
    falcon_s_per_m3: float = 0.027
    fuel_s_per_m3: float = 0.050
    oracle_s_per_m3: float = 0.060  # its flight is OPAL-like; planning on the observable set comes first
    ray_probe_timeout_s: float = 5.0  # a Ray address that does not accept a connection this long: exit 2
    ray_node_lost_retries: int = 2  # a run whose Ray node or worker died goes to another this often


@dataclass(frozen=True)
class Config:
    profile: str = "falcon-sim"
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    map: MapConfig = field(default_factory=MapConfig)
    frontier: FrontierConfig = field(default_factory=FrontierConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    opal: OpalConfig = field(default_factory=OpalConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    tsp: TspConfig = field(default_factory=TspConfig)
    fuel: FuelConfig = field(default_factory=FuelConfig)
    falcon: FalconConfig = field(default_factory=FalconConfig)
    eden: EdenConfig = field(default_factory=EdenConfig)
    observable: ObservableConfig = field(default_factory=ObservableConfig)
    oracle: OracleConfig = field(default_factory=OracleConfig)
    llm: LlmConfig = field(default_factory=LlmConfig)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def validate(self) -> None:
        """Reject settings no mission can run with, naming the setting (the first wrong one, in
        the order of the checks below)."""
        self._check_positive()
        self._check_sensor_and_map()
        self._check_sensor_kind()
        self._check_flight_and_tours()
        self._check_llm_and_opal()

    def _check_positive(self) -> None:
        """The settings that must be positive numbers."""
        positive = {
            "vehicle.v_max_mps": self.vehicle.v_max_mps,
            "vehicle.a_max_mps2": self.vehicle.a_max_mps2,
            "vehicle.yaw_rate_max_dps": self.vehicle.yaw_rate_max_dps,
            "vehicle.yaw_acc_max_dps2": self.vehicle.yaw_acc_max_dps2,
            "camera.max_range_m": self.camera.max_range_m,
            "camera.rate_hz": self.camera.rate_hz,
            "camera.width_px": self.camera.width_px,
            "camera.height_px": self.camera.height_px,
            "map.resolution_m": self.map.resolution_m,
            "sim.frontier_period_s": self.sim.frontier_period_s,
            "planner.traj_dt_s": self.planner.traj_dt_s,
            "planner.replan_period_s": self.planner.replan_period_s,
            "planner.profile_step_m": self.planner.profile_step_m,
            "planner.profile_min_piece_intervals": self.planner.profile_min_piece_intervals,
            "planner.yaw_slow_min_mps": self.planner.yaw_slow_min_mps,
            "planner.yaw_slow_bisections": self.planner.yaw_slow_bisections,
            "planner.corner_min_blend_m": self.planner.corner_min_blend_m,
            "eden.h_near_share": self.eden.h_near_share,
            "eden.edge_max_diagonals": self.eden.edge_max_diagonals,
            "eden.attach_tries": self.eden.attach_tries,
            "eden.attach_reach_cells": self.eden.attach_reach_cells,
            "eden.local_search_factor": self.eden.local_search_factor,
            "tsp.cost_scale": self.tsp.cost_scale,
            "fuel.refined_radius_m": self.fuel.refined_radius_m,
            "falcon.cluster_size_xy_m": self.falcon.cluster_size_xy_m,
            "fuel.search_max_m": self.fuel.search_max_m,
            "falcon.cell_size_max_m": self.falcon.cell_size_max_m,
            "falcon.hybrid_search_radius_m": self.falcon.hybrid_search_radius_m,
            "falcon.unknown_penalty_factor": self.falcon.unknown_penalty_factor,
            "falcon.replan_thresh3_s": self.falcon.replan_thresh3_s,
            "eden.node_spacing_m": self.eden.node_spacing_m,
            "eden.region_size_m": self.eden.region_size_m,
            "eden.blocked_retry_every": self.eden.blocked_retry_every,
            "falcon.z_speed_mps": self.falcon.z_speed_mps,
            "falcon.sop_search_factor": self.falcon.sop_search_factor,
            "sim.trace_len": self.sim.trace_len,
            "fuel.radius_far_m": self.fuel.radius_far_m,
            "observable.pose_spacing_m": self.observable.pose_spacing_m,
            "observable.ray_step_deg": self.observable.ray_step_deg,
            "oracle.tsp_timeout_s": self.oracle.tsp_timeout_s,
            "oracle.leg_frame_period_s": self.oracle.leg_frame_period_s,
            "oracle.swap_min_saving_m": self.oracle.swap_min_saving_m,
            "oracle.candidate_spacing_m": self.oracle.candidate_spacing_m,
            "oracle.cover_ray_step_deg": self.oracle.cover_ray_step_deg,
            "eden.lambda_a": self.eden.lambda_a,
            "eden.h_thresh_m": self.eden.h_thresh_m,
            "fuel.covered_fraction": self.fuel.covered_fraction,
            "sim.splice_tries": self.sim.splice_tries,
            "sim.splice_step_s": self.sim.splice_step_s,
            "sim.stop_speed_mps": self.sim.stop_speed_mps,
            "sim.panorama_col_oversample": self.sim.panorama_col_oversample,
            "sim.panorama_row_oversample": self.sim.panorama_row_oversample,
        }
        for name, value in positive.items():
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise OpalInputError(f"setting {name} must be a positive number, got {value!r}")

    def _check_sensor_and_map(self) -> None:
        """The camera's field of view and range, the sensor model, the clearance, the re-plan gain."""
        if not 0 < self.camera.hfov_deg < 180 or not 0 < self.camera.vfov_deg < 180:
            raise OpalInputError("settings camera.hfov_deg and camera.vfov_deg must lie in (0, 180)")
        if self.camera.min_range_m >= self.camera.max_range_m:
            raise OpalInputError("setting camera.min_range_m must be below camera.max_range_m")
        for name in ("p_hit", "p_miss", "p_min", "p_max", "p_occ"):
            p = getattr(self.map, name)
            if not 0 < p < 1:
                raise OpalInputError(f"setting map.{name} must lie in (0, 1), got {p!r}")
        if not self.map.p_miss < 0.5 < self.map.p_hit:
            raise OpalInputError("settings need map.p_miss < 0.5 < map.p_hit")
        if self.map.clearance_m < 0:
            raise OpalInputError("setting map.clearance_m must not be negative")
        if not self.planner.replan_min_gain_m >= 0:
            raise OpalInputError("setting planner.replan_min_gain_m must not be negative")
        if not 0 < self.planner.corner_refit_factor < 1:  # else a refitted corner never shrinks to a stop
            raise OpalInputError("setting planner.corner_refit_factor must lie in (0, 1)")

    def _check_sensor_kind(self) -> None:
        """The sensor's kind, the spinning mount's rate, a LiDAR field that sees something."""
        sn = self.sensor
        check_sensor_kind(sn.kind, "setting sensor.kind")
        check_lidar_model(sn.lidar_model, "setting sensor.lidar_model")
        if not (math.isfinite(sn.mount_rate_dps) and sn.mount_rate_dps > 0):
            raise OpalInputError(f"setting sensor.mount_rate_dps must be a positive number, got {sn.mount_rate_dps!r}")
        lidar = (f"a LiDAR needs sensor.lidar_beams >= 1 (got {sn.lidar_beams!r}), sensor.lidar_vfov_deg in (0, 180) "
                 f"(got {sn.lidar_vfov_deg!r}), sensor.lidar_columns a positive multiple of 4 (got {sn.lidar_columns!r}), "
                 f"sensor.lidar_rate_hz > 0 (got {sn.lidar_rate_hz!r}) and 0 <= sensor.lidar_min_range_m < "
                 f"sensor.lidar_max_range_m (got {sn.lidar_min_range_m!r}, {sn.lidar_max_range_m!r}): a field that sees nothing")
        if not (sn.lidar_beams >= 1 and 0 < sn.lidar_vfov_deg < 180 and sn.lidar_columns >= 4
                and sn.lidar_columns % 4 == 0 and math.isfinite(sn.lidar_rate_hz) and sn.lidar_rate_hz > 0
                and 0 <= sn.lidar_min_range_m < sn.lidar_max_range_m and math.isfinite(sn.lidar_max_range_m)):
            raise OpalInputError(lidar)

    def _check_flight_and_tours(self) -> None:
        """Non-negative times and distances of the flight, the tour solver, counts, shares."""
        for name in ("fuel.replan_period_s", "falcon.replan_thresh1_s", "falcon.replan_thresh2_s",
                     "falcon.radius_far_m", "eden.replan_period_s",
                     "fuel.near_end_s", "fuel.covered_min_time_s", "fuel.replan_lag_s", "fuel.min_candidate_dist_m",
                     "falcon.free_clearance_m", "falcon.min_candidate_dist_m", "falcon.slice_height_m",
                     "falcon.planar_max_height_m", "falcon.min_candidate_occupied_clearance_m",
                     "frontier.clear_of_occupied_m",
                     "eden.near_end_s", "eden.replan_lag_s", "eden.reach_m", "eden.reach_yaw_rad",
                     "eden.lookahead_m", "eden.short_path_m", "eden.short_path_factor",
                     "eden.lambda_e", "eden.acc_gain", "eden.yaw_gain", "sim.near_end_s", "sim.decision_lag_s",
                     "planner.stop_turn_margin_deg", "planner.splice_lead_margin_m", "eden.hover_speed_mps",
                     "vehicle.hover_speed_mps",
                     "eden.local_search_slack_m", "tsp.or_opt_passes", "falcon.sop_greedy_passes",
                     "falcon.sop_chain_max_nodes", "sim.near_end_repeat_s"):
            sec, key = name.split(".")
            v = getattr(getattr(self, sec), key)
            if not (math.isfinite(v) and v >= 0):
                raise OpalInputError(f"setting {name} must be a non-negative number, got {v!r}")
        for name in ("frontier.unknown_view_z", "falcon.viewpoint_z_score_cutoff"):  # a z-score: any sign
            sec, key = name.split(".")
            if not math.isfinite(getattr(getattr(self, sec), key)):
                raise OpalInputError(f"setting {name} must be a finite number, got {getattr(getattr(self, sec), key)!r}")
        if self.falcon.sop_exact_max_frontiers > SOP_DP_MAX_FRONTIERS:
            raise OpalInputError(f"setting falcon.sop_exact_max_frontiers must be at most {SOP_DP_MAX_FRONTIERS} "
                                 f"(the exact SOP's subset tables), got {self.falcon.sop_exact_max_frontiers!r}")
        if self.falcon.map_dimension not in (0, 2, 3):
            raise OpalInputError(f"setting falcon.map_dimension must be 0 (by the box), 2 or 3, "
                                 f"got {self.falcon.map_dimension!r}")
        if self.tsp.solver not in TSP_SOLVERS:
            raise OpalInputError(f"setting tsp.solver must be one of {', '.join(TSP_SOLVERS)}, "
                                 f"got {self.tsp.solver!r}")
        for name in ("time_limit_ms", "one_off_time_limit_ms", "retry_time_limit_ms"):
            v = getattr(self.tsp, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise OpalInputError(f"setting tsp.{name} must be a positive number, got {v!r}")
        for name in ("tsp.lkh_runs", "tsp.lkh_max_nodes", "fuel.refined_num", "fuel.top_view_num",
                     "falcon.zone_downsample", "falcon.refined_num", "falcon.top_view_num",
                     "falcon.sop_exact_max_frontiers", "falcon.sop_greedy_segment", "oracle.lkh_runs",
                     "oracle.lkh_runs_final", "oracle.local_search_rounds", "oracle.arrival_points",
                     "oracle.partial_leg_ahead_points", "frontier.unknown_view_fan"):
            sec, key = name.split(".")
            if getattr(getattr(self, sec), key) < 1:
                raise OpalInputError(f"setting {name} must be at least 1")
        if not 0 <= self.falcon.max_decay <= 1 or not 0 <= self.falcon.min_unknown_share <= 1:
            raise OpalInputError("settings falcon.max_decay and falcon.min_unknown_share must lie in [0, 1]")
        if not 0 < self.falcon.min_view_finish_fraction <= 1:
            raise OpalInputError("setting falcon.min_view_finish_fraction must lie in (0, 1]")
        if not self.fuel.covered_fraction <= 1:
            raise OpalInputError("setting fuel.covered_fraction must lie in (0, 1]")
        if not 0 <= self.fuel.max_decay <= 1:
            raise OpalInputError("setting fuel.max_decay must lie in [0, 1]")
        if not 0 <= self.oracle.graph_joined_share <= 1:
            raise OpalInputError("setting oracle.graph_joined_share must lie in [0, 1]")
        if not 0 < self.oracle.cover_fraction <= 1 or not 0 <= self.oracle.finish_fraction <= 1:
            raise OpalInputError("settings oracle.cover_fraction and oracle.finish_fraction must lie in (0, 1]")
        for name in ("stop_cost_m", "second_stop_cost_m", "third_stop_cost_m"):
            v = getattr(self.oracle, name)
            if not (math.isfinite(v) and v >= 0):
                raise OpalInputError(f"setting oracle.{name} must not be negative, got {v!r}")
        if not 0 < self.frontier.covered_fraction <= 1:
            raise OpalInputError("setting frontier.covered_fraction must lie in (0, 1]")

    def _check_llm_and_opal(self) -> None:
        """The model client's settings and OPAL's pan."""
        llm = self.llm
        if llm.provider not in LLM_PROVIDERS:
            raise OpalInputError(f"setting llm.provider must be gemini or openai, got {llm.provider!r}")
        if llm.on_error not in LLM_ON_ERROR:
            raise OpalInputError(f"setting llm.on_error must be fallback or fail, got {llm.on_error!r}")
        if not llm.model.strip():
            raise OpalInputError("setting llm.model must name a model")
        if not (math.isfinite(llm.fallback_flag_share) and 0 <= llm.fallback_flag_share <= 1):
            raise OpalInputError(f"setting llm.fallback_flag_share must lie in [0, 1], got {llm.fallback_flag_share!r}")
        if not (math.isfinite(llm.timeout_s) and llm.timeout_s > 0):
            raise OpalInputError(f"setting llm.timeout_s must be a positive number, got {llm.timeout_s!r}")
        if llm.retries < 0 or not (math.isfinite(llm.backoff_s) and llm.backoff_s >= 0):
            raise OpalInputError("settings llm.retries and llm.backoff_s must not be negative")
        if not (math.isfinite(llm.temperature) and 0 <= llm.temperature <= 2):
            raise OpalInputError(f"setting llm.temperature must lie in [0, 2], got {llm.temperature!r}")
        if llm.max_output_tokens < 1:
            raise OpalInputError("setting llm.max_output_tokens must be at least 1")
        if not 0 < self.opal.pan_rgb_step_deg <= 360 or not 0 < self.opal.pan_match_max_deg <= 180:
            raise OpalInputError("settings opal.pan_rgb_step_deg must lie in (0, 360] and "
                                 "opal.pan_match_max_deg in (0, 180]")
        self._check_pan_policy()

    def _check_pan_policy(self) -> None:
        """OPAL's pan policy and its numbers."""
        o = self.opal
        check_pan_policy(o.pan_policy, "setting opal.pan_policy")
        if not 0 < o.pan_sector_deg <= 90 or not 0 <= o.pan_view_margin_deg < self.camera.hfov_deg / 2:
            raise OpalInputError("settings opal.pan_sector_deg must lie in (0, 90] and opal.pan_view_margin_deg "
                                 "in [0, camera.hfov_deg / 2)")
        if o.pan_sector_min_cells < 1 or not o.pan_sight_step_voxels > 0:
            raise OpalInputError("settings opal.pan_sector_min_cells must be at least 1 and "
                                 "opal.pan_sight_step_voxels positive")
        if not 0 <= o.pan_reach_margin_m < self.camera.max_range_m or not 0 <= o.gate_max_seen_share <= 1:
            raise OpalInputError("settings opal.pan_reach_margin_m must lie in [0, camera.max_range_m) and "
                                 "opal.gate_max_seen_share in [0, 1]")


def check_sensor_kind(name: str, where: str) -> str:
    """``name`` when it is a sensor kind, else OpalInputError (one line, listing them and the LiDAR models)."""
    if name not in SENSOR_KINDS:
        raise OpalInputError(f"{where}: unknown sensor kind {name!r} (choices: {', '.join(SENSOR_KINDS)}; "
                             f"LiDAR models, sensor.lidar_model: {', '.join(LIDAR_MODELS)})")
    return name


def check_lidar_model(name: str, where: str) -> str:
    """``name`` when it is a LiDAR model of ``LIDAR_MODELS``, else OpalInputError (one line, listing them)."""
    if name not in LIDAR_MODELS:
        raise OpalInputError(f"{where}: unknown LiDAR model {name!r} (choices: {', '.join(LIDAR_MODELS)}; "
                             f"sensor kinds: {', '.join(SENSOR_KINDS)})")
    return name


def sensor_field(cfg: Config) -> tuple[float, float]:
    """``(vertical field deg, range m)`` of the depth sensor ``cfg`` flies with: the camera's, or the
    LiDAR's (what the observable set sweeps at every pose)."""
    if cfg.sensor.kind == "lidar":
        return cfg.sensor.lidar_vfov_deg, cfg.sensor.lidar_max_range_m
    return cfg.camera.vfov_deg, cfg.camera.max_range_m


@dataclass(frozen=True)
class SensorView:
    """The field a method plans its looks with (``config.sensor_view``): the frontier viewpoints'
    coverage (``frontiers/viewpoints.py``) and the pan policies' reach (``decision/pan_policy.py``).
    ``all_round``: every azimuth is seen from the pose (a LiDAR's scan, the spinning mount's turn),
    within ``vfov_deg`` about the horizon; else a level frustum of ``hfov_deg`` x ``vfov_deg`` at the yaw."""

    min_range_m: float
    max_range_m: float
    hfov_deg: float  # the look's horizontal field (unused when all_round)
    vfov_deg: float
    all_round: bool
    kind: str  # the sensor it stands for: camera | spinning | lidar


def camera_view(camera: CameraConfig) -> SensorView:
    """The body camera's level frustum as a :class:`SensorView` (the planning field of the camera)."""
    return SensorView(camera.min_range_m, camera.max_range_m, camera.hfov_deg, camera.vfov_deg, False, "camera")


def sensor_view(cfg: Config) -> SensorView:
    """What the drone's sensor sees from a pose, for planning: the body camera's frustum; the
    spinning mount's camera all round (its field and range, every azimuth over one turn); the
    LiDAR all round in its vertical field and range. With ``sensor.plan_for_sensor`` False, the
    camera's frustum whatever the sensor (the rule before 2026-12-21)."""
    c, sn = cfg.camera, cfg.sensor
    if sn.kind == "lidar" and sn.plan_for_sensor:
        return SensorView(sn.lidar_min_range_m, sn.lidar_max_range_m, 360.0, sn.lidar_vfov_deg, True, "lidar")
    if sn.kind == "spinning" and sn.plan_for_sensor:
        return SensorView(c.min_range_m, c.max_range_m, 360.0, c.vfov_deg, True, "spinning")
    return camera_view(c)


def rgb_camera(cfg: Config) -> str | None:
    """Where the RGB camera the model selectors read sits (``sensor.kind``): ``"body"`` (the depth
    camera's, or the body camera beside a LiDAR, ``sensor.lidar_body_camera``), ``"mount"`` (the
    spinning mount's), or None (a LiDAR alone: no camera)."""
    kind = cfg.sensor.kind
    if kind == "spinning":
        return "mount"
    if kind == "lidar" and not cfg.sensor.lidar_body_camera:
        return None
    return "body"


def require_rgb_camera(cfg: Config, who: str) -> None:
    """OpalInputError (one line) when ``who`` reads RGB frames and the drone carries no camera."""
    if rgb_camera(cfg) is None:
        raise OpalInputError(f"{who} reads RGB frames, but sensor.kind=lidar with sensor.lidar_body_camera=false "
                             "carries no camera: set sensor.lidar_body_camera=true, or fly sensor.kind=camera or spinning")


def check_pan_policy(name: str, where: str) -> str:
    """``name`` when it is a pan policy, else OpalInputError (one line, listing them)."""
    if name not in PAN_POLICIES:
        raise OpalInputError(f"{where}: unknown pan policy {name!r} (choices: {', '.join(PAN_POLICIES)})")
    return name


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask where the OS has one, else the
    machine's count): thread pools and worker counts are sized by the machine, never by a constant."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # no affinity masks (macOS, Windows)
        return max(1, os.cpu_count() or 1)


PROFILES: dict[str, dict[str, dict[str, Any]]] = {
    "falcon-sim": {},
    "falcon-real": {
        "vehicle": {"v_max_mps": 1.0, "a_max_mps2": 1.0, "yaw_rate_max_dps": 60.0, "yaw_acc_max_dps2": 60.0},
        "camera": {"hfov_deg": 87.0, "vfov_deg": 58.0},
    },
}


def _sections() -> dict[str, type]:
    hints = get_type_hints(Config)
    return {f.name: hints[f.name] for f in dataclasses.fields(Config) if f.name != "profile"}


def _coerce(value: Any, typ: Any, name: str) -> Any:
    """Convert a YAML or command-line value to the field's type, or say which setting is wrong."""
    if isinstance(value, str) and typ is not str:
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise OpalInputError(f"setting {name}: cannot read value {value!r}") from exc
    if typ is bool:
        if isinstance(value, bool):
            return value
    elif typ is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif typ is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        if isinstance(value, str):  # YAML 1.1 reads 1e9 (no dot) and inf as strings
            try:
                return float(value)
            except ValueError:
                raise OpalInputError(f"setting {name} must be float, got {value!r}") from None
    elif typ is str:
        if isinstance(value, str):
            return value
    else:
        return value
    raise OpalInputError(f"setting {name} must be {typ.__name__}, got {value!r}")


def apply_overrides(cfg: Config, overrides: dict[str, Any], where: str = "override") -> Config:
    """``cfg`` with a nested mapping ``{section: {key: value}}`` (as a YAML file holds it)
    applied: a new config (the dataclasses are frozen: a mission's settings never change under it)."""
    sections = _sections()
    if not isinstance(overrides, dict):
        raise OpalInputError(f"{where}: expected a mapping of sections, got {type(overrides).__name__}")
    changed: dict[str, Any] = {}
    for sec_name, values in overrides.items():
        if sec_name == "profile":
            continue
        if sec_name not in sections:
            raise OpalInputError(f"{where}: unknown config section {sec_name!r} (known: {', '.join(sections)})")
        if not isinstance(values, dict):
            raise OpalInputError(f"{where}: section {sec_name!r} must be a mapping")
        section = changed.get(sec_name, getattr(cfg, sec_name))
        hints = get_type_hints(type(section))
        coerced = {}
        for key, value in values.items():
            if key not in hints:
                known = ", ".join(hints)
                raise OpalInputError(f"{where}: unknown setting {sec_name}.{key} (known: {known})")
            coerced[key] = _coerce(value, hints[key], f"{sec_name}.{key}")
        changed[sec_name] = dataclasses.replace(section, **coerced)
    return dataclasses.replace(cfg, **changed) if changed else cfg


def parse_set(items: list[str] | None) -> dict[str, dict[str, Any]]:
    """``["camera.max_range_m=4", ...]`` -> nested mapping for :func:`apply_overrides`."""
    out: dict[str, dict[str, Any]] = {}
    for item in items or []:
        if "=" not in item or "." not in item.split("=", 1)[0]:
            raise OpalInputError(f"--set {item!r}: expected section.key=value, e.g. vehicle.v_max_mps=1.5")
        key, value = item.split("=", 1)
        sec, name = key.strip().split(".", 1)
        out.setdefault(sec, {})[name] = value.strip()
    return out


def make_config(profile: str = "falcon-sim", yaml_path: str | Path | None = None,
                sets: list[str] | None = None) -> Config:
    """Profile, then YAML file, then ``--set`` items; validated."""
    cfg = Config()
    data: dict[str, Any] = {}
    if yaml_path is not None:
        path = Path(yaml_path)
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except OSError as exc:
            raise OpalInputError(f"config file {path}: {exc.strerror or exc}") from exc
        except yaml.YAMLError as exc:
            raise OpalInputError(f"config file {path}: not valid YAML ({str(exc).splitlines()[0]})") from exc
        if not isinstance(data, dict):
            raise OpalInputError(f"config file {path}: expected a mapping of sections")
        profile = data.get("profile", profile)
    if profile not in PROFILES:
        raise OpalInputError(f"unknown profile {profile!r} (known: {', '.join(PROFILES)})")
    base = apply_overrides(dataclasses.replace(cfg, profile=profile), PROFILES[profile], where=f"profile {profile}")
    overrides = [(data, f"config file {yaml_path}"), (parse_set(sets), "--set")]
    cfg = base
    for values, where in overrides:
        cfg = apply_overrides(cfg, values, where=where) if values else cfg
    if cfg.sensor.lidar_model != base.sensor.lidar_model:  # a named LiDAR: its numbers beneath the explicit ones
        preset = LIDAR_MODELS[check_lidar_model(cfg.sensor.lidar_model, "setting sensor.lidar_model")]
        cfg = apply_overrides(base, {"sensor": preset}, where=f"LiDAR model {cfg.sensor.lidar_model}")
        for values, where in overrides:
            cfg = apply_overrides(cfg, values, where=where) if values else cfg
    cfg.validate()
    return cfg


def dump_yaml(cfg: Config) -> str:
    return yaml.safe_dump(cfg.to_dict(), sort_keys=False)
