"""The planner cost shared by every method (DESIGN.md "Planner cost"; FUEL/FALCON form)."""

from __future__ import annotations

import math

import numpy as np

from opal_explore.config import VehicleConfig
from opal_explore.errors import OpalInputError
from opal_explore.geometry import wrap_angle


def heading_change(velocity=None, direction=None,
                   hover_speed_mps: float = VehicleConfig.hover_speed_mps) -> float:
    """Angle (rad, in [0, pi]) between the current velocity and the first path direction;
    0 when hovering (slower than ``hover_speed_mps``, ``vehicle.hover_speed_mps``) or when
    either vector is missing or ~0."""
    if velocity is None or direction is None:
        return 0.0
    v = np.asarray(velocity, dtype=np.float64).reshape(-1)
    d = np.asarray(direction, dtype=np.float64).reshape(-1)
    nv, nd = float(np.linalg.norm(v)), float(np.linalg.norm(d))
    if nv < hover_speed_mps or nd < 1e-9:
        return 0.0
    return math.acos(max(-1.0, min(1.0, float(v @ d) / (nv * nd))))


def planner_cost(length_m: float, yaw_from: float, yaw_to: float, vehicle_cfg: VehicleConfig,
                 w_dir: float, velocity=None, direction=None) -> float:
    """``max(length / v_max + w_dir * heading_change, |wrap(yaw_to - yaw_from)| / yaw_rate_max)``
    in seconds; inf for an unreachable target (``length_m`` inf)."""
    length_m = float(length_m)
    if math.isnan(length_m) or length_m < 0:
        raise OpalInputError(f"path length must be a non-negative number, got {length_m!r}")
    if math.isinf(length_m):
        return math.inf
    turn = heading_change(velocity, direction, vehicle_cfg.hover_speed_mps)
    t_pos = length_m / vehicle_cfg.v_max_mps + w_dir * turn
    t_yaw = abs(wrap_angle(float(yaw_to) - float(yaw_from))) / math.radians(vehicle_cfg.yaw_rate_max_dps)
    return max(t_pos, t_yaw)


def falcon_yaw_time(delta_rad, yaw_rate_max: float, yaw_acc_max: float) -> np.ndarray:
    """FALCON's yaw term (``PathCostEvaluator::computePathCost``): the time to turn by
    ``|wrap(delta)|`` at ``yaw_acc_max`` up to ``yaw_rate_max``, then at that rate (rad/s, rad/s^2)."""
    diff = np.abs(wrap_angle(np.asarray(delta_rad, dtype=np.float64)))
    knee = 0.5 * yaw_rate_max * yaw_rate_max / yaw_acc_max
    return np.where(diff < knee, np.sqrt(2.0 * diff / yaw_acc_max),
                    yaw_rate_max / yaw_acc_max + (diff - knee) / yaw_rate_max)


def falcon_path_cost(length_m, dz_m, yaw_from, yaw_to, vehicle_cfg: VehicleConfig, z_speed_mps: float,
                     velocity=None, direction=None, corners_s=0.0) -> np.ndarray:
    """FALCON's path cost in seconds (pathfinding ``PathCostEvaluator::computePathCost``), broadcast
    over arrays: ``max(L / v_max + velocity change + |dz| / z_speed, yaw time)``. The velocity
    change, when the drone moves faster than ``vehicle.hover_speed_mps`` (1 mm/s), is
    ``(v_max - |v_c|)^2 / (2 v_max a_max)``, plus ``2 |v_c| / a_max`` when ``v_c < 0``, with ``v_c`` the velocity along ``direction`` (the
    path's first step; rows of an (N, 3) array, or one vector). FALCON adds the same term at every
    corner of the path and sums the path's height changes: ``corners_s`` (s) and ``dz_m`` carry
    them when the caller read the paths (``planning/path_shape.py``); without, ``dz_m`` is the ends'
    height difference (a lower bound) and ``corners_s`` 0. inf stays inf."""
    vm, am = float(vehicle_cfg.v_max_mps), float(vehicle_cfg.a_max_mps2)
    pos = (np.asarray(length_m, dtype=np.float64) / vm + np.abs(np.asarray(dz_m, dtype=np.float64)) / z_speed_mps
           + np.asarray(corners_s, dtype=np.float64))
    if velocity is not None and direction is not None:
        v = np.asarray(velocity, dtype=np.float64).reshape(3)
        if float(np.linalg.norm(v)) > vehicle_cfg.hover_speed_mps:
            d = np.asarray(direction, dtype=np.float64)
            n = np.linalg.norm(d, axis=-1)
            vc = np.where(n > 1e-9, (d @ v) / np.where(n > 1e-9, n, 1.0), 0.0)
            pos = pos + (vm - np.abs(vc)) ** 2 / (2.0 * vm * am) + np.where(vc < 0, 2.0 * np.abs(vc) / am, 0.0)
    yaw = falcon_yaw_time(np.asarray(yaw_to, dtype=np.float64) - np.asarray(yaw_from, dtype=np.float64),
                          math.radians(vehicle_cfg.yaw_rate_max_dps), math.radians(vehicle_cfg.yaw_acc_max_dps2))
    return np.maximum(pos, yaw)
