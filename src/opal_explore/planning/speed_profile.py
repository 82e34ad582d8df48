"""A waypoint path as lines and blended arcs with a speed profile along it (the first two steps of
planning/trajectory.py's docstring): corner arcs within ``planner.corner_deviation_m``, knot
speeds from forward and backward passes under v_max, a_max and the centripetal share on arcs,
and, for a translation that must last as long as a yaw turn, the largest speed cap that makes it so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from opal_explore.config import PlannerConfig, VehicleConfig
from opal_explore.errors import OpalInputError

_STRAIGHT_RAD = 1e-6  # flatter corners need no arc (numerics: an arc of that angle is no arc)
LINE, ARC = 0, 1

# ---------------------------------------------------------------------------------------------
# path geometry and speed profile
# ---------------------------------------------------------------------------------------------


@dataclass
class PathProfile:
    """The geometric path (lines and arcs) and the speed knots along it, in the trajectory's
    own time base. Kept with a trajectory so that braking follows the exact path."""

    kind: np.ndarray  # (P,) LINE or ARC
    s0: np.ndarray  # (P,) arc length at the piece start
    length: np.ndarray  # (P,)
    p0: np.ndarray  # (P, 3) line start
    d: np.ndarray  # (P, 3) line direction (unit)
    center: np.ndarray  # (P, 3) arc centre
    u: np.ndarray  # (P, 3) unit vector centre -> arc start
    w: np.ndarray  # (P, 3) unit tangent at the arc start
    radius: np.ndarray  # (P,) arc radius (0 for lines)
    ks: np.ndarray  # (M,) knot arc lengths
    kv: np.ndarray  # (M,) knot speeds
    kt: np.ndarray  # (M,) knot times
    ka: np.ndarray  # (M-1,) tangential acceleration per interval
    klim: np.ndarray  # (M-1,) tangential acceleration limit per interval
    kpiece: np.ndarray  # (M-1,) piece of each interval
    corner: np.ndarray  # (P,) the waypoint an arc blends (-1 for lines)
    dev: np.ndarray  # (N,) the corner deviation used at each waypoint (m)

    @property
    def duration(self) -> float:
        return float(self.kt[-1])

    def state(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """(pos, vel, acc, s) at times t (array); at rest at the path end after the last knot."""
        t = np.asarray(t, dtype=np.float64)
        m = self.ks.shape[0]
        i = np.clip(np.searchsorted(self.kt, t, side="right") - 1, 0, m - 2)
        tau = np.clip(t - self.kt[i], 0.0, None)
        a = self.ka[i]
        v = self.kv[i] + a * tau
        s = self.ks[i] + self.kv[i] * tau + 0.5 * a * tau * tau
        done = t >= self.kt[-1]
        v = np.where(done, 0.0, np.clip(v, 0.0, None))
        a = np.where(done, 0.0, a)
        s = np.where(done, self.ks[-1], np.minimum(s, self.ks[i + 1]))
        piece = np.where(done, self.kpiece[-1], self.kpiece[i])
        pos, tan, curv = self.geometry(s, piece)
        vel = v[:, None] * tan
        acc = a[:, None] * tan + (v * v)[:, None] * curv
        return pos, vel, acc, s

    def piece_at(self, t: np.ndarray) -> np.ndarray:
        """The piece flown at times t (the last one after the last knot)."""
        m = self.ks.shape[0]
        i = np.clip(np.searchsorted(self.kt, np.asarray(t, dtype=np.float64), side="right") - 1, 0, m - 2)
        return np.where(np.asarray(t) >= self.kt[-1], self.kpiece[-1], self.kpiece[i])

    def speed_at(self, t: float) -> tuple[int, float, float]:
        """(interval, s, v) at time t."""
        m = self.ks.shape[0]
        if t >= self.kt[-1]:
            return m - 2, float(self.ks[-1]), 0.0
        i = int(np.clip(np.searchsorted(self.kt, t, side="right") - 1, 0, m - 2))
        tau = max(0.0, t - float(self.kt[i]))
        a = float(self.ka[i])
        v = max(0.0, float(self.kv[i]) + a * tau)
        s = min(float(self.ks[i]) + float(self.kv[i]) * tau + 0.5 * a * tau * tau, float(self.ks[i + 1]))
        return i, s, v

    def geometry(self, s: np.ndarray, piece: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, unit tangent and curvature vector (kappa * normal) at arc lengths s of the
        given pieces."""
        loc = np.clip(s - self.s0[piece], 0.0, self.length[piece])
        kind = self.kind[piece]
        r = self.radius[piece]
        line = kind == LINE
        pos = np.empty((s.shape[0], 3))
        tan = np.empty((s.shape[0], 3))
        curv = np.zeros((s.shape[0], 3))
        if line.any():
            pl = piece[line]
            pos[line] = self.p0[pl] + loc[line, None] * self.d[pl]
            tan[line] = self.d[pl]
        arc = ~line
        if arc.any():
            pa = piece[arc]
            ra = r[arc]
            phi = loc[arc] / ra
            c, sn = np.cos(phi)[:, None], np.sin(phi)[:, None]
            radial = c * self.u[pa] + sn * self.w[pa]
            pos[arc] = self.center[pa] + ra[:, None] * radial
            tan[arc] = -sn * self.u[pa] + c * self.w[pa]
            curv[arc] = -radial / ra[:, None]
        return pos, tan, curv


@njit(cache=True, nogil=True)
def _speed_passes(ds, vlim, alim, v0):
    """Forward/backward passes: largest knot speeds with v <= vlim and |v^2 jump| <= 2 a ds,
    from speed v0 to rest. The backward pass lowers v[0] below v0 when v0 cannot be braked."""
    m = vlim.shape[0]
    v = vlim.copy()
    v[0] = v0
    v[m - 1] = 0.0
    for i in range(m - 1):
        reach = math.sqrt(v[i] * v[i] + 2.0 * alim[i] * ds[i])
        if v[i + 1] > reach:
            v[i + 1] = reach
    for i in range(m - 2, -1, -1):
        reach = math.sqrt(v[i + 1] * v[i + 1] + 2.0 * alim[i] * ds[i])
        if v[i] > reach:
            v[i] = reach
    return v


def _slowed_speeds(ks: np.ndarray, vlim: np.ndarray, alim: np.ndarray, v0: float, min_duration: float,
                   kv: np.ndarray, kt: np.ndarray, ka: np.ndarray, pcfg: PlannerConfig) -> tuple[np.ndarray, ...]:
    """Knot speeds, times and accelerations under the largest speed cap whose profile lasts at
    least ``min_duration`` (``planner.yaw_slow_bisections`` bisection steps down to
    ``planner.yaw_slow_min_mps``; a start faster than the cap brakes down to it at the smallest
    acceleration limit, so the limits still hold). The given fastest profile when even that
    crawl is quicker (a near-zero path)."""
    ds = np.diff(ks)
    brake = np.sqrt(np.maximum(v0 * v0 - 2.0 * float(alim.min()) * ks, 0.0))

    def capped(cap: float) -> tuple[np.ndarray, ...]:
        v = _speed_passes(ds, np.minimum(vlim, np.maximum(cap, brake)), alim, v0)
        return (v, *knot_times(ks, v))

    lo, hi = float(pcfg.yaw_slow_min_mps), float(vlim.max())
    slow = capped(lo)
    if slow[1][-1] < min_duration:
        return kv, kt, ka
    for _ in range(int(pcfg.yaw_slow_bisections)):
        mid = 0.5 * (lo + hi)
        trial = capped(mid)
        if trial[1][-1] >= min_duration:
            lo, slow = mid, trial
        else:
            hi = mid
    return slow


def knot_times(ks: np.ndarray, kv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Times at the knots and the constant tangential acceleration of each interval."""
    ds = np.diff(ks)
    vs = kv[:-1] + kv[1:]
    dt = np.where(vs > 0, 2.0 * ds / np.where(vs > 0, vs, 1.0), 0.0)
    kt = np.concatenate([[0.0], np.cumsum(dt)])
    ka = np.where(ds > 0, (kv[1:] ** 2 - kv[:-1] ** 2) / (2.0 * np.where(ds > 0, ds, 1.0)), 0.0)
    return kt, ka


def clean_waypoints(waypoints) -> np.ndarray:
    p = np.asarray(waypoints, dtype=np.float64)
    if p.ndim == 1 and p.shape == (3,):
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] == 0:
        raise OpalInputError(f"waypoints must be an (N, 3) array with N >= 1, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise OpalInputError("waypoints contain a non-finite coordinate")
    keep = np.concatenate([[True], np.linalg.norm(np.diff(p, axis=0), axis=1) > 1e-9])
    return p[keep]


def _corner_arcs(p: np.ndarray, seg_len: np.ndarray, seg_dir: np.ndarray, devs: np.ndarray,
                 stop_turn_rad: float):
    """Each interior corner of the path p: its trim (corner to tangent point, at most half of
    each adjacent segment), its arc (radius, angle, centre, unit vector centre -> start, unit
    tangent at the start) within the deviation cap ``devs[j]``, or a stop point (a turn sharper
    than ``stop_turn_rad``, or a cap of 0). Returns (trim (N,), arcs, stop (N,), waypoint ->
    index into arcs)."""
    n = p.shape[0]
    trim = np.zeros(n)
    arcs: list[tuple[float, float, np.ndarray, np.ndarray, np.ndarray]] = []
    stop = np.zeros(n, dtype=bool)
    arc_at: dict[int, int] = {}
    for j in range(1, n - 1):
        d_in, d_out = seg_dir[j - 1], seg_dir[j]
        theta = math.acos(float(np.clip(d_in @ d_out, -1.0, 1.0)))
        if theta < _STRAIGHT_RAD:
            continue
        dev = float(devs[j])
        if theta > stop_turn_rad or dev <= 0:
            stop[j] = True
            continue
        half = 0.5 * theta
        r = 0.5 * min(seg_len[j - 1], seg_len[j]) / math.tan(half)
        if dev < math.inf:
            r = min(r, dev / (1.0 / math.cos(half) - 1.0))
        trim[j] = r * math.tan(half)
        perp = d_out - (d_out @ d_in) * d_in
        n_a = perp / np.linalg.norm(perp)
        a_pt = p[j] - trim[j] * d_in
        center = a_pt + r * n_a
        arc_at[j] = len(arcs)
        arcs.append((r, theta, center, -n_a, d_in.copy()))
    return trim, arcs, stop, arc_at


def build_profile(p: np.ndarray, vcfg: VehicleConfig, pcfg: PlannerConfig, v0: float = 0.0,
                   corner_dev: np.ndarray | None = None, min_duration: float = 0.0) -> PathProfile:
    """Lines and blending arcs through waypoints p (N >= 2, no repeats), with the speed knots
    from speed ``v0`` at p[0] (``kv[0] < v0`` when that speed cannot be braked in time) to rest.
    ``corner_dev`` (N,) caps each corner's deviation (default: ``planner.corner_deviation_m``
    everywhere); a corner with 0 is a stop point. A profile faster than ``min_duration`` is
    slowed to it (:func:`_slowed_speeds`)."""
    v_max = float(vcfg.v_max_mps)
    a_max = float(vcfg.a_max_mps2)
    k = float(pcfg.corner_normal_acc_share)
    if not 0.0 < k < 1.0:
        raise OpalInputError(f"setting planner.corner_normal_acc_share must lie in (0, 1), got {k!r}")
    a_arc = math.sqrt(1.0 - k * k) * a_max
    n = p.shape[0]
    devs = np.full(n, float(pcfg.corner_deviation_m)) if corner_dev is None else np.asarray(corner_dev, dtype=float)
    if devs.shape != (n,):
        raise OpalInputError(f"corner_dev must have one value per waypoint ({n}), got shape {devs.shape}")
    seg = np.diff(p, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    seg_dir = seg / seg_len[:, None]

    stop_turn_rad = math.pi - math.radians(float(pcfg.stop_turn_margin_deg))
    trim, arcs, stop, arc_at = _corner_arcs(p, seg_len, seg_dir, devs, stop_turn_rad)

    # pieces in order: line, (arc), line, ...
    kinds, lens, p0s, ds_, cens, us, ws, rads, vlims, alims, corners = [], [], [], [], [], [], [], [], [], [], []
    stop_after: list[bool] = []  # the junction after this piece is a stop point
    zero3 = np.zeros(3)
    for i in range(n - 1):
        start = p[i] + trim[i] * seg_dir[i]
        length = seg_len[i] - trim[i] - trim[i + 1]
        if length > 1e-12:
            kinds.append(LINE)
            lens.append(length)
            p0s.append(start)
            ds_.append(seg_dir[i])
            cens.append(zero3)
            us.append(zero3)
            ws.append(zero3)
            rads.append(0.0)
            vlims.append(v_max)
            alims.append(a_max)
            corners.append(-1)
            stop_after.append(bool(stop[i + 1]))
        if i + 1 in arc_at:
            r, theta, center, u, w = arcs[arc_at[i + 1]]
            kinds.append(ARC)
            lens.append(r * theta)
            p0s.append(zero3)
            ds_.append(zero3)
            cens.append(center)
            us.append(u)
            ws.append(w)
            rads.append(r)
            vlims.append(min(v_max, math.sqrt(k * a_max * r)))
            alims.append(a_arc)
            corners.append(i + 1)
            stop_after.append(False)
    lens_a = np.asarray(lens)
    s0 = np.concatenate([[0.0], np.cumsum(lens_a)[:-1]])

    # knots: every piece split into >= planner.profile_min_piece_intervals intervals of <= planner.profile_step_m
    ks_parts, vl_parts, al_parts, pc_parts = [np.zeros(1)], [np.zeros(1)], [], []
    step_m, min_intervals = float(pcfg.profile_step_m), int(pcfg.profile_min_piece_intervals)
    for q, length in enumerate(lens_a):
        m = max(min_intervals, int(math.ceil(length / step_m)))
        s_knots = s0[q] + length * np.arange(1, m + 1) / m
        vl = np.full(m, vlims[q])
        if q + 1 < len(lens_a):
            vl[-1] = min(vlims[q], vlims[q + 1])
        if stop_after[q]:
            vl[-1] = 0.0
        ks_parts.append(s_knots)
        vl_parts.append(vl)
        al_parts.append(np.full(m, alims[q]))
        pc_parts.append(np.full(m, q, dtype=np.int64))
    ks = np.concatenate(ks_parts)
    vlim = np.concatenate(vl_parts)
    vlim[0] = min(vlims[0], vlim[0])
    alim = np.concatenate(al_parts)
    kpiece = np.concatenate(pc_parts)
    kv = _speed_passes(np.diff(ks), vlim, alim, float(v0))
    kt, ka = knot_times(ks, kv)
    if kt[-1] < min_duration:
        kv, kt, ka = _slowed_speeds(ks, vlim, alim, float(v0), min_duration, kv, kt, ka, pcfg)
    return PathProfile(kind=np.asarray(kinds, dtype=np.int64), s0=s0, length=lens_a,
                       p0=np.asarray(p0s), d=np.asarray(ds_), center=np.asarray(cens),
                       u=np.asarray(us), w=np.asarray(ws), radius=np.asarray(rads), ks=ks, kv=kv,
                       kt=kt, ka=ka, klim=alim, kpiece=kpiece, corner=np.asarray(corners, dtype=np.int64),
                       dev=devs)


def polyline_profile(points: np.ndarray, v0: float, a_lim: float) -> PathProfile:
    """Line pieces through dense samples (fallback for trajectories without a path profile)."""
    keep = np.concatenate([[True], np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-12])
    pts = points[keep]
    seg = np.diff(pts, axis=0)
    lens = np.linalg.norm(seg, axis=1)
    npc = lens.shape[0]
    z = np.zeros((npc, 3))
    ks = np.concatenate([[0.0], np.cumsum(lens)])
    kv = np.zeros(npc + 1)
    kv[0] = v0
    return PathProfile(kind=np.full(npc, LINE, dtype=np.int64), s0=ks[:-1], length=lens, p0=pts[:-1],
                       d=seg / lens[:, None], center=z, u=z, w=z, radius=np.zeros(npc), ks=ks, kv=kv,
                       kt=np.zeros(npc + 1), ka=np.zeros(npc), klim=np.full(npc, a_lim),
                       kpiece=np.arange(npc, dtype=np.int64), corner=np.full(npc, -1, dtype=np.int64),
                       dev=np.zeros(npc + 1))
