"""The planner cost shared by every method (DESIGN.md "Planner cost"; FUEL/FALCON form)."""

from __future__ import annotations

import math

import numpy as np

from opal_explore.config import VehicleConfig
from opal_explore.errors import OpalInputError
from opal_explore.geometry import wrap_angle

_HOVER_MPS = 1e-3  # below this speed the drone counts as hovering: no heading change


def heading_change(velocity=None, direction=None) -> float:
    """Angle (rad, in [0, pi]) between the current velocity and the first path direction;
    0 when hovering or when either vector is missing or ~0."""
    if velocity is None or direction is None:
        return 0.0
    v = np.asarray(velocity, dtype=np.float64).reshape(-1)
    d = np.asarray(direction, dtype=np.float64).reshape(-1)
    nv, nd = float(np.linalg.norm(v)), float(np.linalg.norm(d))
    if nv < _HOVER_MPS or nd < 1e-9:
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
    t_pos = length_m / vehicle_cfg.v_max_mps + w_dir * heading_change(velocity, direction)
    t_yaw = abs(wrap_angle(float(yaw_to) - float(yaw_from))) / math.radians(vehicle_cfg.yaw_rate_max_dps)
    return max(t_pos, t_yaw)
