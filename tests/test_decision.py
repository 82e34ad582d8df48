"""The OPAL decision layer on hand-made beliefs: vicinity filter, gate, pan rule, tree recovery."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fakes import FakeFinder
from opal_explore.belief import Belief
from opal_explore.config import Config
from opal_explore.decision.pan import match_frontier_views
from opal_explore.decision.tree import SelectionTree
from opal_explore.decision.vicinity import decision_gate, evaluate_frontiers, vicinity_set
from opal_explore.frontiers.finder import Frontier
from opal_explore.frontiers.viewpoints import Viewpoint
from opal_explore.geometry import Pose
from opal_explore.grid import GridSpec
from opal_explore.strategies.opal import OpalStrategy
from opal_explore.strategies.registry import make_strategy

GRID = GridSpec.from_bounds((-20, -20, 0), (20, 20, 3), 0.1)


class FakeField:
    """Path length = straight-line distance to reachable voxels, inf elsewhere."""

    def __init__(self, start, reachable: set[int], max_length):
        self.start, self.reachable, self.max_length = np.asarray(start), reachable, max_length

    def length(self, flat: int) -> float:
        return float(self.lengths(np.array([flat]))[0])

    def lengths(self, flat) -> np.ndarray:
        flat = np.asarray(flat, dtype=np.int64).ravel()
        pts = GRID.center_of(GRID.unflat(flat))
        d = np.linalg.norm(pts - self.start, axis=1)
        ok = np.array([f in self.reachable for f in flat])
        if self.max_length is not None:
            ok &= d <= self.max_length
        return np.where(ok, d, np.inf)

    def path(self, flat: int) -> np.ndarray:
        return np.array([self.start, GRID.center_of(GRID.unflat(np.array([flat])))[0]])


class FakePlanner:
    def __init__(self):
        self.reachable: set[int] = set()
        self.calls: list[float | None] = []

    def allow(self, *points):
        for p in points:
            self.reachable.add(int(GRID.flat(GRID.index_of(p))[0]))

    def distance_field(self, omap, start, max_length_m=None, targets=None, **group_stop):
        self.calls.append(max_length_m)
        return FakeField(start, self.reachable, max_length_m)


class FakeMap:
    grid = GRID


def frontier(fid: int, xy, cells=None) -> Frontier:
    """A frontier whose single viewpoint lies 1.5 m short of it along -x."""
    avg = np.array([xy[0], xy[1], 1.0])
    vp = Viewpoint(pos=avg - np.array([1.5, 0, 0]), yaw=0.0, coverage=40)
    cells = np.array(cells if cells is not None else [fid * 1000 + k for k in range(3)], dtype=np.int64)
    return Frontier(id=fid, cells=cells, average=avg, viewpoints=[vp], tiny=False,
                    bbox=(np.zeros(3, int), np.zeros(3, int)))


def belief(frontiers, planner, pose=(0.0, 0.0, 1.0)) -> Belief:
    return Belief(pose=Pose(*pose, 0.0), t_s=0.0, omap=FakeMap(), frontiers=FakeFinder(frontiers),
                  planner=planner, cfg=Config())


def reachable_planner(frontiers) -> FakePlanner:
    p = FakePlanner()
    for f in frontiers:
        p.allow(f.viewpoints[0].pos)
    return p


def test_vicinity_set_keeps_admissible_frontiers_inside_r_v():
    fs = [frontier(1, (2, 0)), frontier(2, (4, 0)), frontier(3, (8, 0)), frontier(4, (1, 1))]
    planner = reachable_planner(fs[:3])  # frontier 4 is near but has no path
    evals, _ = evaluate_frontiers(belief(fs, planner), r_v_m=5.0)
    by_id = {e.id: e for e in evals}
    assert [e.id for e in vicinity_set(evals)] == [1, 2]  # Eq. 1, lowest cost first
    assert by_id[3].admissible is None and by_id[3].cost is None  # outside r_v: not evaluated
    assert by_id[4].admissible is False
    # cost = path length / v_max (hovering, yaw change 0): frontier 1's viewpoint is 0.5 m away
    assert by_id[1].cost == pytest.approx(np.linalg.norm([0.5, 0, 0]) / 2.0, abs=0.06)
    # the search is bounded for a finite radius and unbounded for global
    assert planner.calls[-1] == pytest.approx(2.0 * (5.0 + 2.5))
    evals, _ = evaluate_frontiers(belief(fs, planner), r_v_m=None)
    assert planner.calls[-1] is None
    assert [e.id for e in vicinity_set(evals)] == [1, 2, 3]


def test_decision_gate_cardinalities():
    assert decision_gate(0) == "recover"
    assert decision_gate(1) == "go"
    assert decision_gate(2) == "branch"
    assert decision_gate(7) == "branch"


def test_nf_never_pans_and_picks_the_lowest_cost():
    fs = [frontier(5, (4, 0)), frontier(6, (2.5, 0)), frontier(7, (3, 2.5))]
    s = make_strategy("opal-nf@10")
    d = s.decide(belief(fs, reachable_planner(fs)))
    assert d.action == "go" and d.target.frontier_id == 6
    assert d.record["gate"] == "branch" and d.record["pan"] is False
    assert d.record["vicinity_ids"] == [6, 5, 7]  # by planner cost
    assert d.record["tree_node"] == 0 and d.record["parent_node"] is None


def test_nfp_pans_only_when_more_than_one_candidate():
    one = [frontier(1, (3, 0)), frontier(2, (30, 0))]
    s = make_strategy("opal-nfp@10")
    d = s.decide(belief(one, reachable_planner(one)))
    assert d.action == "go" and d.record["gate"] == "go" and d.record["pan"] is False
    two = [frontier(3, (3, 0)), frontier(4, (0, 4))]
    s = make_strategy("opal-nfp@10")
    b = belief(two, reachable_planner(two))
    d = s.decide(b)
    assert d.action == "pan" and d.record is None
    d = s.decide(b)  # after the pan: recomputed V, then the selector
    assert d.action == "go" and d.record["pan"] is True
    assert sorted(d.record["vicinity_ids_before_pan"]) == [3, 4]
    assert d.record["chosen_id"] == 3 and d.record["selector"] == "lowest-cost"
    assert s.tree.nodes[0].candidates.keys() == {3, 4}


def test_recovery_returns_to_nearest_ancestor_with_unresolved_candidates():
    s = OpalStrategy(r_v_m=3.5, pan=False)
    cells = {k: np.array([k * 100 + 1, k * 100 + 2]) for k in range(1, 5)}
    a = s.tree.add_branch((0, 0, 1), {1: cells[1], 2: cells[2]}, chosen_id=1)
    b = s.tree.add_branch((6, 0, 1), {3: cells[3], 4: cells[4]}, chosen_id=3)
    assert b.parent == a.id and s.tree.current == b.id
    # candidate 2 is still open (a current cluster overlaps its cells), 3 and 4 are resolved
    far = [frontier(9, (-12, 0), cells=[201, 999])]
    planner = reachable_planner(far)
    planner.allow((0, 0, 1), (6, 0, 1))
    d = s.decide(belief(far, planner, pose=(12, 0, 1)))
    assert d.record["gate"] == "recover"
    assert d.target.kind == "relay" and d.record["recovery_to"] == {"node": a.id}
    np.testing.assert_allclose(d.target.position, [0, 0, 1])
    # if the deeper node still has an open candidate, it comes first (DFS order)
    s2 = OpalStrategy(r_v_m=3.5, pan=False)
    s2.tree.add_branch((0, 0, 1), {1: cells[1], 2: cells[2]}, chosen_id=1)
    b2 = s2.tree.add_branch((6, 0, 1), {3: cells[3], 4: cells[4]}, chosen_id=3)
    both = [frontier(9, (-12, 0), cells=[201]), frontier(10, (14, 8), cells=[401])]
    p2 = reachable_planner(both)
    p2.allow((0, 0, 1), (6, 0, 1))
    d = s2.decide(belief(both, p2, pose=(12, 0, 1)))
    assert d.record["recovery_to"] == {"node": b2.id}


def test_relay_node_with_nothing_to_do_is_exhausted_and_recovery_moves_up():
    s = OpalStrategy(r_v_m=3.5, pan=False)
    a = s.tree.add_branch((0, 0, 1), {1: np.array([101]), 2: np.array([201])}, chosen_id=1)
    b = s.tree.add_branch((6, 0, 1), {3: np.array([301])}, chosen_id=3)
    fs = [frontier(9, (-12, 0), cells=[201, 301])]  # overlaps a candidate of both nodes, far away
    planner = reachable_planner(fs)
    planner.allow((0, 0, 1), (6, 0, 1))
    d = s.decide(belief(fs, planner, pose=(12, 0, 1)))
    assert d.record["recovery_to"] == {"node": b.id}
    s.on_arrival(None, d.target)
    d = s.decide(belief(fs, planner, pose=(6, 0, 1)))  # decided again at b: V is empty there
    assert s.tree.nodes[b.id].exhausted
    assert d.record["recovery_to"] == {"node": a.id}


def test_exhausted_tree_falls_back_to_nearest_reachable_frontier_then_finishes():
    s = OpalStrategy(r_v_m=3.5, pan=True)
    fs = [frontier(1, (20, 0)), frontier(2, (-9, 0)), frontier(3, (5, 12))]
    planner = reachable_planner(fs[:2])
    d = s.decide(belief(fs, planner))
    assert d.action == "go" and d.record["recovery_to"] == {"frontier": 2}
    d = s.decide(belief(fs, FakePlanner()))
    assert d.action == "finish" and d.reason == "no_reachable_frontier"


def test_tree_ancestors_are_nearest_first():
    t = SelectionTree()
    n0 = t.add_branch((0, 0, 0), {1: np.array([1])}, 1)
    n1 = t.add_branch((1, 0, 0), {2: np.array([2])}, 2)
    n2 = t.add_branch((2, 0, 0), {3: np.array([3])}, 3)
    assert t.ancestors(n2.id) == [n2.id, n1.id, n0.id]
    assert t.recovery_node(lambda cells: int(cells[0]) in (1, 2)) == n1.id
    n1.exhausted = True
    assert t.recovery_node(lambda cells: int(cells[0]) in (1, 2)) == n0.id


def test_frontier_view_match_takes_the_closest_yaw_within_45_degrees():
    yaws = [math.radians(a) for a in range(0, 360, 30)]
    m = match_frontier_views((0, 0, 1), {1: np.array([1.0, 0.1, 1]), 2: np.array([-1.0, -1.0, 1]),
                                         3: np.array([0.0, 5.0, 1])}, yaws)
    assert m[1][0] == 0 and m[1][1] < 6
    assert m[2][0] == 7 and m[2][1] == pytest.approx(15.0, abs=1e-6)  # -135 deg -> frame at 210
    assert m[3][0] == 3
    assert match_frontier_views((0, 0, 1), {1: np.array([1.0, 1.0, 1])}, [math.radians(180)]) == {}


def test_method_names():
    assert make_strategy("nearest").r_v_m is None and not make_strategy("nearest").pan
    s = make_strategy("opal-nfp@3.5")
    assert s.r_v_m == 3.5 and s.pan and s.name == "opal-nfp@3.5"
    assert make_strategy("opal-nf@global").name == "opal-nf@global"
    from opal_explore.errors import OpalInputError

    for bad in ("opal-nfp@", "opal-xyz@3", "fuel2", "opal-nfp@-1", "opal-nfp@0"):
        with pytest.raises(OpalInputError):
            make_strategy(bad)
