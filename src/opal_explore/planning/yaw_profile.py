"""Yaw profiles of trajectories: the rest-to-rest trapezoid (stretched over a translation), a turn
braked from its current rate, a turn continued from a moving yaw (splices), all exact in time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from opal_explore.config import VehicleConfig

_BISECTION_CAP = 200  # numerics, not a setting: the bisections below stop at machine precision
#                       (mid equal to an end) long before; the cap only bounds a pathological input

# ---------------------------------------------------------------------------------------------
# yaw profile
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class YawProfile:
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
    def fastest(cls, delta: float, rate_max: float, acc_max: float) -> YawProfile:
        a = abs(delta)
        if a == 0.0:
            return cls(0.0, 0.0, 0.0, 0.0, 0.0)
        if a >= rate_max * rate_max / acc_max:
            t_a = rate_max / acc_max
            return cls(delta, t_a, a / rate_max - t_a, rate_max, acc_max)
        t_a = math.sqrt(a / acc_max)
        return cls(delta, t_a, 0.0, acc_max * t_a, acc_max)

    def stretched(self, duration: float) -> YawProfile:
        """The same profile slowed down in time to last ``duration``."""
        if self.duration <= 0.0 or duration <= self.duration:
            return self
        c = duration / self.duration
        return YawProfile(self.delta, self.t_a * c, self.t_c * c, self.rate / c, self.acc / (c * c))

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
class DecelYaw(YawProfile):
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
class ContinuedYaw:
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
    def _with(cls, w0: float, wc: float, duration: float, acc: float) -> ContinuedYaw:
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
              acc_max: float) -> ContinuedYaw | None:
        """The profile that turns ``delta`` from rate ``w0`` to rest in exactly ``duration``, or
        None when that duration is too short."""
        if not cls._reachable(delta, w0, duration, rate_max, acc_max):
            return None
        lo, hi = cls._rate_range(w0, duration, rate_max, acc_max)
        for _ in range(_BISECTION_CAP):  # bisection on the cruise rate, to machine precision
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
        hi = t_stop + YawProfile.fastest(delta - stop_angle, rate_max, acc_max).duration + 1e-9
        for _ in range(_BISECTION_CAP):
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


@dataclass(frozen=True)
class YawSequence:
    """Yaw pieces flown one after the other, each from where the last ended: a turn braked to
    rest (``DecelYaw``, when the yaw was turning), then rest-to-rest trapezoids at the limits
    through a sweep's turns, the last of them the turn to the final yaw. Every piece holds the
    yaw-rate and yaw-acceleration limits and ends at rest, so the whole does. ``sweep_s``: when
    the sweep is done (all but the last piece)."""

    pieces: tuple[YawProfile, ...]

    @classmethod
    def through(cls, turns, rate_max: float, acc_max: float, rate_now: float = 0.0) -> YawSequence:
        """Brake a turning yaw (``rate_now``) to rest, then turn by each of ``turns`` (signed rad)."""
        pieces: list[YawProfile] = []
        if abs(rate_now) > 1e-12:
            t_y = abs(rate_now) / acc_max
            pieces.append(DecelYaw(math.copysign(0.5 * abs(rate_now) * t_y, rate_now), t_y, 0.0,
                                   abs(rate_now), acc_max))
        pieces += [YawProfile.fastest(float(d), rate_max, acc_max) for d in turns if float(d) != 0.0]
        return cls(tuple(pieces))

    @property
    def duration(self) -> float:
        return float(sum(p.duration for p in self.pieces))

    @property
    def delta(self) -> float:
        return float(sum(p.delta for p in self.pieces))

    @property
    def sweep_s(self) -> float:
        return float(sum(p.duration for p in self.pieces[:-1]))

    def stretched(self, duration: float) -> YawSequence:
        """Not stretched: the sweep looks around early, at the limits, while the drone is still
        near where it was planned."""
        return self

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(angle turned, rate, acceleration) at times t."""
        t = np.asarray(t, dtype=np.float64)
        ang, rate, acc = np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)
        t0, turned = 0.0, 0.0
        for k, p in enumerate(self.pieces):
            last = k == len(self.pieces) - 1
            m = (t >= t0) & ((t < t0 + p.duration) | last)
            if m.any():
                a, r, c = p.at(t[m] - t0)
                ang[m], rate[m], acc[m] = turned + a, r, c
            t0 += p.duration
            turned += p.delta
        return ang, rate, acc


AnyYaw = YawProfile | ContinuedYaw | YawSequence


@dataclass(frozen=True)
class YawTrack:
    """A yaw profile anchored at its start yaw, in the trajectory's own time base."""

    yaw0: float
    prof: AnyYaw

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(yaw, rate, acceleration) at times t."""
        ang, rate, acc = self.prof.at(t)
        return self.yaw0 + ang, rate, acc


def yaw_limits(vcfg: VehicleConfig) -> tuple[float, float]:
    return math.radians(vcfg.yaw_rate_max_dps), math.radians(vcfg.yaw_acc_max_dps2)
