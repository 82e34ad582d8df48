"""Poses and angles shared by every package."""

from __future__ import annotations

import math
from typing import NamedTuple, TypeVar

import numpy as np


class Pose(NamedTuple):
    x: float
    y: float
    z: float
    yaw: float  # rad, counter-clockwise from +x

    @property
    def xyz(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z], dtype=np.float64)

    @classmethod
    def from_xyz(cls, xyz, yaw: float = 0.0) -> Pose:
        return cls(float(xyz[0]), float(xyz[1]), float(xyz[2]), float(yaw))


AngleT = TypeVar("AngleT", float, np.ndarray)


def wrap_angle(a: AngleT) -> AngleT:
    """Angle wrapped into [-pi, pi) (element-wise for an array of angles)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def bearing(from_xyz, to_xyz) -> float:
    """Yaw that faces ``to_xyz`` from ``from_xyz`` in the xy plane."""
    d = np.asarray(to_xyz, dtype=float) - np.asarray(from_xyz, dtype=float)
    return math.atan2(d[1], d[0])
