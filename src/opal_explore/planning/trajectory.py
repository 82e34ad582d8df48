"""Time-parametrised trajectories: blended corners, speed profile, yaw profile (DESIGN.md "Trajectory").

A waypoint path becomes a rest-to-rest trajectory in three steps:

1. Geometry: each interior corner is blended by a circular arc tangent to both segments; its
   trim (corner to tangent point) is at most half of each adjacent segment and its deviation
   from the corner at most ``planner.corner_deviation_m``. A reversal (turn > 179.9 deg) is a
   stop point instead.
2. Speed along the arc length ``s``: ``v <= v_max``, ``v <= sqrt(k a_max r)`` on arcs (the
   centripetal part stays below ``k a_max``), tangential acceleration ``<= sqrt(1 - k^2) a_max``
   on arcs and ``<= a_max`` on lines, so that the total acceleration never exceeds ``a_max``.
   A forward and a backward pass over a fine discretisation of ``s`` give the knot speeds;
   between knots the tangential acceleration is constant, so the limits hold between samples too.
3. Yaw: a rest-to-rest trapezoid (or triangle) along the shortest wrap, at the yaw-rate and
   yaw-acceleration limits, stretched in time over the translation (rates scale by 1/c,
   accelerations by 1/c^2). When the turn needs longer than the translation, the translation is
   slowed to last as long (``planner.slow_for_yaw``, FUEL's and FALCON's ``time_lb``): the
   largest cruise speed cap that makes it so, found by bisection, with a moving start braking
   down to the cap. Without that setting the drone holds its final position until the yaw is done.

``continue_trajectory`` splices a new path onto a moving drone (the periodic re-plan to the same
target): it starts from the current speed instead of rest, straight ahead along the current
velocity to a lead point, and its yaw starts from the current yaw and yaw rate.

Everything is sampled on a uniform grid of ``planner.traj_dt_s`` (last sample exactly at the
end) from the analytic profile: ``vel``, ``acc``, ``yaw_rate`` and ``yaw_acc`` are exact.
Yaw values are continuous (not wrapped), so a full pan reads ``yaw0 -> yaw0 + 2 pi``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numba import njit

from opal_explore.config import PlannerConfig, VehicleConfig
from opal_explore.errors import OpalInputError
from opal_explore.geometry import wrap_angle

_DS_M = 0.05  # arc-length step of the speed discretisation
_MIN_PIECE_INTERVALS = 2  # so that a piece between two stop points can still be flown
_STOP_TURN_RAD = math.pi - math.radians(0.1)  # sharper turns stop at the corner instead of blending
_STRAIGHT_RAD = 1e-6  # flatter corners need no arc
_LEAD_MARGIN_M = 0.3  # a splice's lead point lies this far beyond the braking distance
_REFIT_FACTOR = 0.25  # a corner blend that cuts into the clearance is refitted this much smaller
_MIN_BLEND_M = 0.01  # below this a refitted corner stops at its waypoint instead
_SLOW_CAP_MIN_MPS = 1e-3  # the slowest cruise a yaw-limited translation is slowed to
_SLOW_CAP_ITERATIONS = 30  # bisection steps for that cap (to ~2e-9 of v_max)
_LINE, _ARC = 0, 1


# ---------------------------------------------------------------------------------------------
# path geometry and speed profile
# ---------------------------------------------------------------------------------------------


@dataclass
class _Profile:
    """The geometric path (lines and arcs) and the speed knots along it, in the trajectory's
    own time base. Kept with a trajectory so that braking follows the exact path."""

    kind: np.ndarray  # (P,) _LINE or _ARC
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
        line = kind == _LINE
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
                   kv: np.ndarray, kt: np.ndarray, ka: np.ndarray) -> tuple[np.ndarray, ...]:
    """Knot speeds, times and accelerations under the largest speed cap whose profile lasts at
    least ``min_duration`` (bisection; a start faster than the cap brakes down to it at the
    smallest acceleration limit, so the limits still hold). The given fastest profile when even
    a crawl is quicker (a near-zero path)."""
    ds = np.diff(ks)
    brake = np.sqrt(np.maximum(v0 * v0 - 2.0 * float(alim.min()) * ks, 0.0))

    def capped(cap: float) -> tuple[np.ndarray, ...]:
        v = _speed_passes(ds, np.minimum(vlim, np.maximum(cap, brake)), alim, v0)
        return (v, *_knot_times(ks, v))

    lo, hi = _SLOW_CAP_MIN_MPS, float(vlim.max())
    slow = capped(lo)
    if slow[1][-1] < min_duration:
        return kv, kt, ka
    for _ in range(_SLOW_CAP_ITERATIONS):
        mid = 0.5 * (lo + hi)
        trial = capped(mid)
        if trial[1][-1] >= min_duration:
            lo, slow = mid, trial
        else:
            hi = mid
    return slow


def _knot_times(ks: np.ndarray, kv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Times at the knots and the constant tangential acceleration of each interval."""
    ds = np.diff(ks)
    vs = kv[:-1] + kv[1:]
    dt = np.where(vs > 0, 2.0 * ds / np.where(vs > 0, vs, 1.0), 0.0)
    kt = np.concatenate([[0.0], np.cumsum(dt)])
    ka = np.where(ds > 0, (kv[1:] ** 2 - kv[:-1] ** 2) / (2.0 * np.where(ds > 0, ds, 1.0)), 0.0)
    return kt, ka


def _clean_waypoints(waypoints) -> np.ndarray:
    p = np.asarray(waypoints, dtype=np.float64)
    if p.ndim == 1 and p.shape == (3,):
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] == 0:
        raise OpalInputError(f"waypoints must be an (N, 3) array with N >= 1, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise OpalInputError("waypoints contain a non-finite coordinate")
    keep = np.concatenate([[True], np.linalg.norm(np.diff(p, axis=0), axis=1) > 1e-9])
    return p[keep]


def _build_profile(p: np.ndarray, vcfg: VehicleConfig, pcfg: PlannerConfig, v0: float = 0.0,
                   corner_dev: np.ndarray | None = None, min_duration: float = 0.0) -> _Profile:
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

    # corners: trim length, arc and stop flag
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
        if theta > _STOP_TURN_RAD or dev <= 0:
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

    # pieces in order: line, (arc), line, ...
    kinds, lens, p0s, ds_, cens, us, ws, rads, vlims, alims, corners = [], [], [], [], [], [], [], [], [], [], []
    stop_after: list[bool] = []  # the junction after this piece is a stop point
    zero3 = np.zeros(3)
    for i in range(n - 1):
        start = p[i] + trim[i] * seg_dir[i]
        length = seg_len[i] - trim[i] - trim[i + 1]
        if length > 1e-12:
            kinds.append(_LINE)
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
            kinds.append(_ARC)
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

    # knots: every piece split into >= 2 intervals of <= _DS_M
    ks_parts, vl_parts, al_parts, pc_parts = [np.zeros(1)], [np.zeros(1)], [], []
    for q, length in enumerate(lens_a):
        m = max(_MIN_PIECE_INTERVALS, int(math.ceil(length / _DS_M)))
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
    kt, ka = _knot_times(ks, kv)
    if kt[-1] < min_duration:
        kv, kt, ka = _slowed_speeds(ks, vlim, alim, float(v0), min_duration, kv, kt, ka)
    return _Profile(kind=np.asarray(kinds, dtype=np.int64), s0=s0, length=lens_a,
                    p0=np.asarray(p0s), d=np.asarray(ds_), center=np.asarray(cens),
                    u=np.asarray(us), w=np.asarray(ws), radius=np.asarray(rads), ks=ks, kv=kv,
                    kt=kt, ka=ka, klim=alim, kpiece=kpiece, corner=np.asarray(corners, dtype=np.int64),
                    dev=devs)


# ---------------------------------------------------------------------------------------------
# yaw profile
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _YawProfile:
    """Rest-to-rest trapezoid: accelerate for t_a, cruise at rate for t_c, decelerate for t_a."""

    delta: float  # signed total turn, rad
    t_a: float
    t_c: float
    rate: float  # cruise rate magnitude, rad/s
    acc: float  # acceleration magnitude, rad/s^2

    @property
    def duration(self) -> float:
        return 2.0 * self.t_a + self.t_c

    @classmethod
    def fastest(cls, delta: float, rate_max: float, acc_max: float) -> _YawProfile:
        a = abs(delta)
        if a == 0.0:
            return cls(0.0, 0.0, 0.0, 0.0, 0.0)
        if a >= rate_max * rate_max / acc_max:
            t_a = rate_max / acc_max
            return cls(delta, t_a, a / rate_max - t_a, rate_max, acc_max)
        t_a = math.sqrt(a / acc_max)
        return cls(delta, t_a, 0.0, acc_max * t_a, acc_max)

    def stretched(self, duration: float) -> _YawProfile:
        """The same profile slowed down in time to last ``duration``."""
        if self.duration <= 0.0 or duration <= self.duration:
            return self
        c = duration / self.duration
        return _YawProfile(self.delta, self.t_a * c, self.t_c * c, self.rate / c, self.acc / (c * c))

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(angle turned, rate, acceleration) at times t, signed like delta."""
        t = np.asarray(t, dtype=np.float64)
        sg = math.copysign(1.0, self.delta)
        if self.delta == 0.0:
            z = np.zeros_like(t)
            return z, z.copy(), z.copy()
        ta, tc, a, w = self.t_a, self.t_c, self.acc, self.rate
        big = self.duration
        ang = np.empty_like(t)
        rate = np.empty_like(t)
        acc = np.empty_like(t)
        p1 = t < ta
        p2 = (t >= ta) & (t < ta + tc)
        p3 = (t >= ta + tc) & (t < big)
        p4 = t >= big
        ang[p1] = 0.5 * a * t[p1] ** 2
        rate[p1] = a * t[p1]
        acc[p1] = a
        ang[p2] = 0.5 * a * ta * ta + w * (t[p2] - ta)
        rate[p2] = w
        acc[p2] = 0.0
        rem = big - t[p3]
        ang[p3] = abs(self.delta) - 0.5 * a * rem**2
        rate[p3] = a * rem
        acc[p3] = -a
        ang[p4] = abs(self.delta)
        rate[p4] = 0.0
        acc[p4] = 0.0
        return sg * ang, sg * rate, sg * acc


@dataclass(frozen=True)
class _DecelYaw(_YawProfile):
    """Yaw already turning at ``rate`` (sign of delta): decelerate to rest at ``acc`` in ``t_a``."""

    @property
    def duration(self) -> float:
        return self.t_a

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.minimum(np.asarray(t, dtype=np.float64), self.t_a)
        sg = math.copysign(1.0, self.delta)
        ang = self.rate * t - 0.5 * self.acc * t * t
        rate = self.rate - self.acc * t
        acc = np.where(np.asarray(t) < self.t_a, -self.acc, 0.0)
        return sg * ang, sg * rate, sg * acc


@dataclass(frozen=True)
class _ContinuedYaw:
    """Yaw turning at ``w0`` at t = 0: ramp at ``acc`` to the cruise rate ``wc`` (t1), cruise
    (tc), ramp at ``acc`` to rest (t3). With ``acc`` the limit, the cruise rate sets the turned
    angle, which grows monotonically with it (its derivative is tc >= 0)."""

    w0: float
    wc: float
    acc: float
    t1: float
    tc: float
    t3: float

    @property
    def duration(self) -> float:
        return self.t1 + self.tc + self.t3

    @property
    def delta(self) -> float:
        return 0.5 * (self.w0 + self.wc) * self.t1 + self.wc * self.tc + 0.5 * self.wc * self.t3

    @classmethod
    def _with(cls, w0: float, wc: float, duration: float, acc: float) -> _ContinuedYaw:
        t1, t3 = abs(wc - w0) / acc, abs(wc) / acc
        return cls(w0, wc, acc, t1, max(0.0, duration - t1 - t3), t3)

    @staticmethod
    def _rate_range(w0: float, duration: float, rate_max: float, acc_max: float) -> tuple[float, float]:
        """Cruise rates that fit in ``duration`` (ramps no longer than it), within the rate limit."""
        reach = acc_max * duration
        return max(-rate_max, 0.5 * (w0 - reach)), min(rate_max, 0.5 * (w0 + reach))

    @classmethod
    def _reachable(cls, delta: float, w0: float, duration: float, rate_max: float,
                   acc_max: float) -> bool:
        """Whether some profile turns ``delta`` from rate ``w0`` to rest in ``duration``: the
        reachable angles run between the full-rate profiles either way (they bound every other)."""
        if acc_max * duration < abs(w0) - 1e-12:
            return False
        lo, hi = cls._rate_range(w0, duration, rate_max, acc_max)
        return (cls._with(w0, lo, duration, acc_max).delta - 1e-12 <= delta
                <= cls._with(w0, hi, duration, acc_max).delta + 1e-12)

    @classmethod
    def solve(cls, delta: float, w0: float, duration: float, rate_max: float,
              acc_max: float) -> _ContinuedYaw | None:
        """The profile that turns ``delta`` from rate ``w0`` to rest in exactly ``duration``, or
        None when that duration is too short."""
        if not cls._reachable(delta, w0, duration, rate_max, acc_max):
            return None
        lo, hi = cls._rate_range(w0, duration, rate_max, acc_max)
        for _ in range(200):  # bisection on the cruise rate, to machine precision
            mid = 0.5 * (lo + hi)
            if mid in (lo, hi):
                break
            if cls._with(w0, mid, duration, acc_max).delta < delta:
                lo = mid
            else:
                hi = mid
        return cls._with(w0, 0.5 * (lo + hi), duration, acc_max)

    @classmethod
    def shortest_duration(cls, delta: float, w0: float, rate_max: float, acc_max: float) -> float:
        """Least time to turn ``delta`` from rate ``w0`` to rest within the limits (the reachable
        angles only widen with time: a profile that ends at rest can hold there)."""
        t_stop = abs(w0) / acc_max
        stop_angle = 0.5 * w0 * t_stop
        lo = t_stop
        hi = t_stop + _YawProfile.fastest(delta - stop_angle, rate_max, acc_max).duration + 1e-9
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if mid in (lo, hi):
                break
            if not cls._reachable(delta, w0, mid, rate_max, acc_max):
                lo = mid
            else:
                hi = mid
        return hi

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(angle turned, rate, acceleration) at times t."""
        t = np.asarray(t, dtype=np.float64)
        a1 = math.copysign(self.acc, self.wc - self.w0) if self.wc != self.w0 else 0.0
        a3 = -math.copysign(self.acc, self.wc) if self.wc != 0.0 else 0.0
        ang1 = self.w0 * self.t1 + 0.5 * a1 * self.t1 ** 2
        ang2 = ang1 + self.wc * self.tc
        t2 = self.t1 + self.tc
        tau1 = np.clip(t, 0.0, self.t1)
        tau3 = np.clip(t - t2, 0.0, self.t3)
        p1 = t < self.t1
        p3 = (t >= t2) & (t < self.duration)
        ang = np.where(p1, self.w0 * tau1 + 0.5 * a1 * tau1 ** 2,
                       np.where(t < t2, ang1 + self.wc * (t - self.t1),
                                ang2 + self.wc * tau3 + 0.5 * a3 * tau3 ** 2))
        rate = np.where(p1, self.w0 + a1 * tau1, np.where(t < t2, self.wc, self.wc + a3 * tau3))
        rate = np.where(t >= self.duration, 0.0, rate)
        acc = np.where(p1, a1, np.where(p3, a3, 0.0))
        return ang, rate, acc


_AnyYaw = _YawProfile | _ContinuedYaw


@dataclass(frozen=True)
class _YawTrack:
    """A yaw profile anchored at its start yaw, in the trajectory's own time base."""

    yaw0: float
    prof: _AnyYaw

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(yaw, rate, acceleration) at times t."""
        ang, rate, acc = self.prof.at(t)
        return self.yaw0 + ang, rate, acc


def _yaw_limits(vcfg: VehicleConfig) -> tuple[float, float]:
    return math.radians(vcfg.yaw_rate_max_dps), math.radians(vcfg.yaw_acc_max_dps2)


def _time_grid(duration: float, dt: float) -> np.ndarray:
    """Uniform samples 0, dt, 2 dt, ... with the last one exactly at ``duration``."""
    if not (dt > 0 and math.isfinite(dt)):
        raise OpalInputError(f"trajectory time step must be a positive number, got {dt!r}")
    if duration <= 0.0:
        return np.zeros(1)
    n = int(math.floor(duration / dt + 1e-9))
    t = np.arange(n + 1, dtype=np.float64) * dt
    if duration - t[-1] > 1e-9:
        t = np.append(t, duration)
    else:
        t[-1] = duration
    return t


# ---------------------------------------------------------------------------------------------
# Trajectory
# ---------------------------------------------------------------------------------------------


@dataclass
class Trajectory:
    """A sampled, time-parametrised trajectory with yaw.

    Samples are uniform in time (``planner.traj_dt_s``; the last is exactly at the end). ``yaw``
    is continuous (not wrapped). ``s`` is the arc length travelled along the path. Trajectories
    built here start at ``t = 0``; ``segment`` keeps the time stamps of its parent.
    """

    t: np.ndarray  # (N,) s
    pos: np.ndarray  # (N, 3) m
    vel: np.ndarray  # (N, 3) m/s
    acc: np.ndarray  # (N, 3) m/s^2
    yaw: np.ndarray  # (N,) rad, continuous
    yaw_rate: np.ndarray  # (N,) rad/s
    yaw_acc: np.ndarray | None = None  # (N,) rad/s^2 (None: finite differences of yaw_rate)
    s: np.ndarray | None = None  # (N,) m travelled along the path
    profile: _Profile | None = field(default=None, repr=False, compare=False)
    yaw_track: _YawTrack | None = field(default=None, repr=False, compare=False)  # exact yaw profile

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def length(self) -> float:
        """Path length flown (m)."""
        if self.s is not None:
            return float(self.s[-1] - self.s[0])
        return float(np.sum(np.linalg.norm(np.diff(self.pos, axis=0), axis=1)))

    @cached_property
    def final_braking_s(self) -> float:
        """How long the translation's last deceleration lasts (the run of braking intervals
        that ends at rest); 0 without a path profile."""
        prof = self.profile
        if prof is None:
            return 0.0
        i = prof.ka.shape[0]
        while i > 0 and prof.ka[i - 1] < -1e-9:
            i -= 1
        return float(prof.kt[-1] - prof.kt[i])

    def length_after(self, t: float) -> float:
        """Path length (m) still to fly after time t."""
        if self.profile is not None:
            return float(self.profile.ks[-1]) - self.profile.speed_at(float(t))[1]
        if self.s is not None:
            return float(self.s[-1] - np.interp(t, self.t, self.s))
        return 0.0

    def _interp(self, t: float) -> tuple[int, float, float]:
        """(sample index i, h, fraction) of time t, clamped to the ends."""
        n = self.t.shape[0]
        t = min(max(float(t), float(self.t[0])), float(self.t[-1]))
        i = int(np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, max(0, n - 2)))
        if n == 1:
            return 0, 0.0, 0.0
        h = float(self.t[i + 1] - self.t[i])
        return i, h, (t - float(self.t[i])) / h if h > 0 else 0.0

    def sample(self, t: float) -> tuple[np.ndarray, float]:
        """(pos (3,), yaw) at time t, clamped to the ends: exact from the path and yaw profiles
        when the trajectory has them, else cubic Hermite between samples."""
        if self.profile is not None and self.yaw_track is not None:
            tt = np.array([min(max(float(t), float(self.t[0])), float(self.t[-1]))])
            return self.profile.state(tt)[0][0], float(self.yaw_track.at(tt)[0][0])
        i, h, x = self._interp(t)
        if self.t.shape[0] == 1:
            return self.pos[0].copy(), float(self.yaw[0])
        h00 = 2 * x**3 - 3 * x**2 + 1
        h10 = x**3 - 2 * x**2 + x
        h01 = -2 * x**3 + 3 * x**2
        h11 = x**3 - x**2
        pos = (h00 * self.pos[i] + h10 * h * self.vel[i] + h01 * self.pos[i + 1]
               + h11 * h * self.vel[i + 1])
        yaw = (h00 * self.yaw[i] + h10 * h * self.yaw_rate[i] + h01 * self.yaw[i + 1]
               + h11 * h * self.yaw_rate[i + 1])
        return pos, float(yaw)

    def segment(self, t0: float, t1: float) -> Trajectory:
        """The part between t0 and t1 (clamped), with interpolated end samples and the parent's
        time stamps."""
        lo, hi = float(self.t[0]), float(self.t[-1])
        t0 = min(max(float(t0), lo), hi)
        t1 = min(max(float(t1), t0), hi)
        inner = np.nonzero((self.t > t0 + 1e-12) & (self.t < t1 - 1e-12))[0]
        ts = np.concatenate([[t0], self.t[inner], [t1]]) if t1 > t0 else np.array([t0])
        yaw = np.array([self.sample(t)[1] for t in ts])

        def lin(a: np.ndarray | None) -> np.ndarray | None:
            if a is None:
                return None
            if a.ndim == 1:
                return np.interp(ts, self.t, a)
            return np.stack([np.interp(ts, self.t, a[:, c]) for c in range(a.shape[1])], axis=1)

        if self.profile is not None:  # exact states on the path
            pos, vel, acc, s = self.profile.state(ts)
        else:
            pos = np.array([self.sample(t)[0] for t in ts])
            vel, acc, s = lin(self.vel), lin(self.acc), lin(self.s)
        return Trajectory(t=ts, pos=pos, vel=vel, acc=acc, yaw=yaw, yaw_rate=lin(self.yaw_rate),
                          yaw_acc=lin(self.yaw_acc), s=s, profile=self.profile, yaw_track=self.yaw_track)


def _assemble(t: np.ndarray, pos, vel, acc, s, yaw0: float, yaw_prof: _AnyYaw,
              profile: _Profile | None) -> Trajectory:
    track = _YawTrack(float(yaw0), yaw_prof)
    yaw, rate, yacc = track.at(t)
    return Trajectory(t=t, pos=pos, vel=vel, acc=acc, yaw=yaw, yaw_rate=rate, yaw_acc=yacc,
                      s=s, profile=profile, yaw_track=track)


def state_at(traj: Trajectory, t: float) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(position, velocity, yaw, yaw rate) of a trajectory at time t: exact from its path and yaw
    profiles when it has them (see ``Trajectory.sample``), else interpolated from the samples."""
    t = min(max(float(t), float(traj.t[0])), float(traj.t[-1]))
    tt = np.array([t])
    pos, yaw = traj.sample(t)
    if traj.profile is not None:
        vel = traj.profile.state(tt)[1][0]
    else:
        vel = np.array([np.interp(t, traj.t, traj.vel[:, c]) for c in range(3)])
    if traj.yaw_track is not None:
        rate = float(traj.yaw_track.at(tt)[1][0])
    else:
        rate = float(np.interp(t, traj.t, traj.yaw_rate))
    return pos, vel, yaw, rate


def _hold(p: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, ...]:
    n = t.shape[0]
    return np.repeat(p[None, :], n, axis=0), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n)


def time_parametrize(waypoints, yaw_start: float, yaw_end: float, vehicle_cfg: VehicleConfig,
                     planner_cfg: PlannerConfig, corner_dev: np.ndarray | None = None) -> Trajectory:
    """Rest-to-rest trajectory through ``waypoints`` (N, 3) from ``yaw_start`` to ``yaw_end``.

    Corners are blended (see the module docstring); v_max, a_max, the yaw rate and the yaw
    acceleration hold everywhere. Duration = max(translation, yaw turn). A single waypoint
    gives a turn in place. ``corner_dev``: per waypoint, see :func:`refit_corners`.
    """
    p = _clean_waypoints(waypoints)
    for name, val in (("yaw_start", yaw_start), ("yaw_end", yaw_end)):
        if not math.isfinite(float(val)):
            raise OpalInputError(f"{name} must be a finite angle, got {val!r}")
    rate_max, acc_max = _yaw_limits(vehicle_cfg)
    yaw_prof = _YawProfile.fastest(wrap_angle(float(yaw_end) - float(yaw_start)), rate_max, acc_max)
    t_lb = yaw_prof.duration if planner_cfg.slow_for_yaw else 0.0
    profile = _build_profile(p, vehicle_cfg, planner_cfg, 0.0, corner_dev, t_lb) if p.shape[0] >= 2 else None
    t_trans = profile.duration if profile is not None else 0.0
    duration = max(t_trans, yaw_prof.duration)
    yaw_prof = yaw_prof.stretched(t_trans)
    t = _time_grid(duration, planner_cfg.traj_dt_s)
    if profile is None:
        pos, vel, acc, s = _hold(p[0], t)
    else:
        pos, vel, acc, s = profile.state(t)
    return _assemble(t, pos, vel, acc, s, float(yaw_start), yaw_prof, profile)


def pan_trajectory(pos, yaw_start: float, vehicle_cfg: VehicleConfig, dt: float,
                   angle_rad: float = 2.0 * math.pi) -> Trajectory:
    """Turn in place by ``angle_rad`` (signed, counter-clockwise positive) with the yaw trapezoid
    at the yaw-rate and yaw-acceleration limits (falcon-sim: 360 deg in 5.0 s)."""
    p = np.asarray(pos, dtype=np.float64).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise OpalInputError(f"pan position must be 3 finite numbers, got {pos!r}")
    rate_max, acc_max = _yaw_limits(vehicle_cfg)
    yaw_prof = _YawProfile.fastest(float(angle_rad), rate_max, acc_max)
    t = _time_grid(yaw_prof.duration, dt)
    return _assemble(t, *_hold(p, t), float(yaw_start), yaw_prof, None)


def refit_corners(build: Callable[[np.ndarray | None], Trajectory | None],
                  blocked: Callable[[np.ndarray], np.ndarray]) -> tuple[Trajectory | None, bool]:
    """The trajectory ``build(corner_dev)`` whose samples ``blocked`` (a mask per sample) all
    accept, and whether some corner had to blend less than the setting.

    A blended corner cuts inside the polyline and so may enter the clearance the grid path kept.
    Only the corners whose arcs hold blocked samples are refitted, each blending a quarter as
    much, then (below 1 cm) stopping at its waypoint; the other corners keep their arcs, so a
    door frame does not slow the turns in the open room around it. ``build(None)`` uses the
    setting everywhere; None from ``build`` (an infeasible splice) is returned as is."""
    traj = build(None)
    fell_back = False
    while traj is not None and traj.profile is not None:
        mask = np.asarray(blocked(traj.pos), dtype=bool)
        if not mask.any():
            break
        prof = traj.profile
        hit = prof.corner[prof.piece_at(traj.t[mask])]
        hit = np.unique(hit[hit >= 0])  # an arc's corner has a deviation above 0
        if hit.size == 0:  # a line leaves the clearance: the polyline itself, not a blend
            break
        dev = prof.dev.copy()
        dev[hit] = np.where(dev[hit] * _REFIT_FACTOR >= _MIN_BLEND_M, dev[hit] * _REFIT_FACTOR, 0.0)
        fell_back = True
        traj = build(dev)
    return traj, fell_back


def lead_point(traj: Trajectory, t_now: float, vehicle_cfg: VehicleConfig) -> np.ndarray:
    """Where a splice at ``t_now`` leaves the current heading: straight ahead along the current
    velocity by the braking distance v^2 / (2 a_max) plus a margin (for the corner blended
    there), so that the drone can stop at it; the current position when at rest."""
    pos, vel, _, _ = state_at(traj, t_now)
    v = float(np.linalg.norm(vel))
    if v <= 1e-9:
        return pos
    return pos + vel / v * (v * v / (2.0 * float(vehicle_cfg.a_max_mps2)) + _LEAD_MARGIN_M)


def continue_trajectory(traj: Trajectory, t_now: float, path, yaw_end: float,
                        vehicle_cfg: VehicleConfig, planner_cfg: PlannerConfig,
                        corner_dev: np.ndarray | None = None) -> Trajectory | None:
    """Leave ``traj`` at ``t_now`` without stopping: from its state there (position, velocity,
    yaw, yaw rate, all continuous) through ``path`` (N, 3) to rest at ``path[-1]`` with ``yaw_end``.

    While moving, ``path[0]`` must lie straight ahead along the current velocity (else
    OpalInputError): :func:`lead_point` gives one far enough to stop at. Corners
    are blended as in :func:`time_parametrize`; v_max, a_max and the yaw limits hold everywhere.
    The yaw goes from the current yaw and rate to ``yaw_end`` (shortest wrap) at rest, stretched
    over the translation when it is faster; when slower, the translation is slowed to match
    (``planner.slow_for_yaw``; else the drone holds its final position until it is done). Starts at t = 0. Returns None when the current speed cannot be kept at the
    start (the first leg is too short to slow down for what follows): the splice is infeasible.
    ``corner_dev``: per waypoint of the cleaned path with the current position first, see
    :func:`refit_corners`.
    """
    if not math.isfinite(float(yaw_end)):
        raise OpalInputError(f"yaw_end must be a finite angle, got {yaw_end!r}")
    p_now, vel, yaw_now, rate_now = state_at(traj, t_now)
    v0 = float(np.linalg.norm(vel))
    p = _clean_waypoints(np.vstack([p_now, _clean_waypoints(path)]))
    if v0 > 1e-9:
        first = p[1] - p[0] if p.shape[0] >= 2 else np.zeros(3)
        n = float(np.linalg.norm(first))
        if n == 0.0 or float(first @ vel) / (n * v0) < 1.0 - 1e-9:
            raise OpalInputError("continue_trajectory: path[0] must lie ahead along the current velocity")
    rate_max, acc_max = _yaw_limits(vehicle_cfg)
    delta = wrap_angle(float(yaw_end) - yaw_now)
    t_yaw = _ContinuedYaw.shortest_duration(delta, rate_now, rate_max, acc_max)
    profile = None
    if p.shape[0] >= 2:
        profile = _build_profile(p, vehicle_cfg, planner_cfg, v0, corner_dev,
                                 t_yaw if planner_cfg.slow_for_yaw else 0.0)
        if profile.kv[0] < v0 * (1.0 - 1e-9):
            return None
    t_trans = profile.duration if profile is not None else 0.0
    duration = max(t_trans, t_yaw)
    yaw_prof = _ContinuedYaw.solve(delta, rate_now, duration, rate_max, acc_max)
    assert yaw_prof is not None  # duration is at least the shortest one
    t = _time_grid(duration, planner_cfg.traj_dt_s)
    if profile is None:
        pos, vel_s, acc, s = _hold(p[0], t)
    else:
        pos, vel_s, acc, s = profile.state(t)
    return _assemble(t, pos, vel_s, acc, s, yaw_now, yaw_prof, profile)


def _polyline_profile(points: np.ndarray, v0: float, a_lim: float) -> _Profile:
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
    return _Profile(kind=np.full(npc, _LINE, dtype=np.int64), s0=ks[:-1], length=lens, p0=pts[:-1],
                    d=seg / lens[:, None], center=z, u=z, w=z, radius=np.zeros(npc), ks=ks, kv=kv,
                    kt=np.zeros(npc + 1), ka=np.zeros(npc), klim=np.full(npc, a_lim),
                    kpiece=np.arange(npc, dtype=np.int64), corner=np.full(npc, -1, dtype=np.int64),
                    dev=np.zeros(npc + 1))


def braking_trajectory(traj: Trajectory, t_now: float, vehicle_cfg: VehicleConfig,
                       dt: float) -> Trajectory:
    """Stop along the remaining path from the state at ``t_now``, as hard as the limits allow
    (a_max on lines, the tangential share on arcs, so the total stays <= a_max), and bring a
    turning yaw to rest at the yaw-acceleration limit. Starts at t = 0.

    If the path ran out first (numerically only: the rest-to-rest plan always leaves room) it
    stops at the path end. Trajectories without a path profile (pans, hand-made ones) brake along
    their sampled positions.
    """
    t_now = min(max(float(t_now), float(traj.t[0])), float(traj.t[-1]))
    p_now, _, yaw_now, rate_now = state_at(traj, t_now)
    _, yaw_acc_max = _yaw_limits(vehicle_cfg)
    yaw_prof = _YawProfile(0.0, 0.0, 0.0, 0.0, 0.0)
    if abs(rate_now) > 1e-12:
        t_y = abs(rate_now) / yaw_acc_max
        delta = math.copysign(0.5 * abs(rate_now) * t_y, rate_now)
        yaw_prof = _DecelYaw(delta, t_y, 0.0, abs(rate_now), yaw_acc_max)

    prof = traj.profile
    if prof is not None:
        i, s_now, v_now = prof.speed_at(t_now)
        base = prof
    else:
        v_now = float(np.linalg.norm(np.array([np.interp(t_now, traj.t, traj.vel[:, c])
                                               for c in range(3)])))
        ahead = traj.pos[traj.t > t_now]
        base = _polyline_profile(np.vstack([p_now[None, :], ahead]), v_now,
                                 float(vehicle_cfg.a_max_mps2)) if v_now > 1e-9 and len(ahead) else None
        i, s_now = 0, 0.0

    if base is None or v_now <= 1e-9:
        t = _time_grid(yaw_prof.duration, dt)
        return _assemble(t, *_hold(np.asarray(p_now), t), yaw_now, yaw_prof, None)

    # knots from s_now: decelerate at each interval's tangential limit until at rest
    ks = [s_now]
    kv = [v_now]
    klim: list[float] = []
    kpiece: list[int] = []
    m = base.ks.shape[0]
    j = i
    while True:
        lim = float(base.klim[j])
        s_next = float(base.ks[j + 1])
        ds = s_next - ks[-1]
        v2 = kv[-1] ** 2 - 2.0 * lim * ds
        klim.append(lim)
        kpiece.append(int(base.kpiece[j]))
        if v2 <= 0.0:
            ks.append(ks[-1] + kv[-1] ** 2 / (2.0 * lim))
            kv.append(0.0)
            break
        if j + 1 >= m - 1:  # path end reached while still moving: stop at its end
            ks.append(s_next)
            kv.append(0.0)
            break
        ks.append(s_next)
        kv.append(math.sqrt(v2))
        j += 1
    ks_a, kv_a = np.asarray(ks), np.asarray(kv)
    kt, ka = _knot_times(ks_a, kv_a)
    brake = _Profile(kind=base.kind, s0=base.s0, length=base.length, p0=base.p0, d=base.d,
                     center=base.center, u=base.u, w=base.w, radius=base.radius, ks=ks_a, kv=kv_a,
                     kt=kt, ka=ka, klim=np.asarray(klim), kpiece=np.asarray(kpiece, dtype=np.int64),
                     corner=base.corner, dev=base.dev)
    duration = max(brake.duration, yaw_prof.duration)
    t = _time_grid(duration, dt)
    pos, vel, acc, s = brake.state(t)
    return _assemble(t, pos, vel, acc, s - s_now, yaw_now, yaw_prof, brake)


def check_limits(traj: Trajectory, vehicle_cfg: VehicleConfig, tol: float = 1e-6,
                 finite_differences: bool = False) -> dict:
    """Largest speed, acceleration, yaw rate and yaw acceleration of a trajectory, and whether
    they stay within the vehicle's limits (relative tolerance ``tol``).

    Analytic arrays by default; ``finite_differences=True`` uses differences of the samples
    (mean values over each step, so they are bounded by the analytic maxima).
    """
    if finite_differences or traj.yaw_acc is None:
        h = np.diff(traj.t)
        h = np.where(h > 0, h, np.inf)
    if finite_differences:
        speed = np.linalg.norm(np.diff(traj.pos, axis=0), axis=1) / h
        acc = np.linalg.norm(np.diff(traj.vel, axis=0), axis=1) / h
        yaw_rate = np.abs(np.diff(traj.yaw)) / h
        yaw_acc = np.abs(np.diff(traj.yaw_rate)) / h
    else:
        speed = np.linalg.norm(traj.vel, axis=1)
        acc = np.linalg.norm(traj.acc, axis=1)
        yaw_rate = np.abs(traj.yaw_rate)
        yaw_acc = np.abs(traj.yaw_acc) if traj.yaw_acc is not None else np.abs(np.diff(traj.yaw_rate)) / h

    def peak(a: np.ndarray) -> float:
        return float(a.max()) if a.size else 0.0

    out = {
        "max_speed_mps": peak(speed),
        "max_acc_mps2": peak(acc),
        "max_yaw_rate_dps": math.degrees(peak(yaw_rate)),
        "max_yaw_acc_dps2": math.degrees(peak(yaw_acc)),
    }
    limits = {
        "max_speed_mps": vehicle_cfg.v_max_mps,
        "max_acc_mps2": vehicle_cfg.a_max_mps2,
        "max_yaw_rate_dps": vehicle_cfg.yaw_rate_max_dps,
        "max_yaw_acc_dps2": vehicle_cfg.yaw_acc_max_dps2,
    }
    violations = [k for k, lim in limits.items() if out[k] > lim * (1.0 + tol) + tol]
    out["violations"] = violations
    out["ok"] = not violations
    return out
