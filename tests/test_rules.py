"""The rules that have one home each (issue 18): the lowest-cost order, angle wrapping, block
views of a voxel array and the half neighbourhood, checked against brute force."""

from __future__ import annotations

import itertools
import math
from types import SimpleNamespace

import numpy as np

from opal_explore.decision.vicinity import FrontierEval, by_cost, lowest_cost
from opal_explore.geometry import wrap_angle
from opal_explore.grid import HALF_NEIGHBOURS, block_view


def _eval(fid: int, cost: float) -> FrontierEval:
    return FrontierEval(frontier=SimpleNamespace(id=fid), distance_m=0.0, in_radius=True, admissible=True, cost=cost)


def test_lowest_cost_breaks_ties_by_the_lower_id():
    evals = [_eval(7, 2.0), _eval(5, 1.0), _eval(3, 1.0), _eval(9, 0.5)]
    assert [e.id for e in by_cost(evals)] == [9, 3, 5, 7]
    assert lowest_cost(evals[:3]).id == 3


def test_wrap_angle_of_an_array_is_the_scalar_wrap_of_each_angle():
    a = np.array([-7.0, -math.pi, -0.1, 0.0, math.pi, 3.5, 12.0])
    w = wrap_angle(a)
    assert np.all((w >= -math.pi) & (w < math.pi))
    assert np.array_equal(w, np.array([wrap_angle(float(x)) for x in a]))
    assert np.allclose(np.cos(w), np.cos(a)) and np.allclose(np.sin(w), np.sin(a))


def test_block_view_reduces_each_padded_block():
    rng = np.random.default_rng(3)
    a = rng.random((5, 7, 3)) < 0.2
    v = block_view(a, 2, fill=False)
    assert v.shape == (3, 2, 4, 2, 2, 2)
    for i, j, k in itertools.product(range(3), range(4), range(2)):
        block = a[2 * i:2 * i + 2, 2 * j:2 * j + 2, 2 * k:2 * k + 2]
        assert v[i, :, j, :, k, :].any() == block.any()
    u = block_view(np.zeros((3, 3, 3), dtype=np.uint8), 2, fill=9)
    assert u[1, 1, 1, 1, 1, 1] == 9 and u[0, 0, 0, 0, 0, 0] == 0  # padding holds the fill


def test_half_neighbours_meet_each_pair_once():
    half = set(HALF_NEIGHBOURS)
    assert len(half) == 13
    neg = {(-a, -b, -c) for a, b, c in half}
    assert not half & neg
    assert half | neg == {o for o in itertools.product((-1, 0, 1), repeat=3) if o != (0, 0, 0)}
