"""Frontier-view match (paper Sec. III-C): pair each frontier with the pan frame facing it.

Each frontier gets the RGB frame whose yaw is closest to the frontier's bearing from the pan pose
(smallest wrapped angular error); matches beyond ``max_error_deg`` (``opal.pan_match_max_deg``,
45 degrees) are discarded.
"""

from __future__ import annotations

import math

import numpy as np

from opal_explore.config import OpalConfig
from opal_explore.geometry import bearing, wrap_angle


def match_frontier_views(pan_xyz, frontier_averages: dict[int, np.ndarray], frame_yaws: list[float],
                         max_error_deg: float = OpalConfig.pan_match_max_deg) -> dict[int, tuple[int, float]]:
    """``{frontier id: (frame index, yaw error in degrees)}`` for the frontiers with a match."""
    out: dict[int, tuple[int, float]] = {}
    if not frame_yaws:
        return out
    yaws = np.asarray(frame_yaws, dtype=float)
    for fid, a_f in frontier_averages.items():
        b = bearing(pan_xyz, a_f)
        errs = np.array([abs(wrap_angle(b - y)) for y in yaws])
        i = int(np.argmin(errs))
        err_deg = math.degrees(float(errs[i]))
        if err_deg <= max_error_deg:
            out[int(fid)] = (i, err_deg)
    return out


def alignment_score(err_deg: float, max_error_deg: float = OpalConfig.pan_match_max_deg) -> float:
    """1 when the frame looks straight at the frontier, 0 at the match threshold."""
    return max(0.0, 1.0 - err_deg / max_error_deg)
