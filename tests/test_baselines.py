"""The baselines' core steps on small hand-made cases (fuel, falcon, eden), the tour solver,
the registry, and one short mission each."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from fakes import FakeFinder, frontier_at, open_map
from opal_explore.belief import Belief
from opal_explore.config import Config, TspConfig, make_config
from opal_explore.errors import OpalInputError
from opal_explore.frontiers.finder import Frontier
from opal_explore.frontiers.viewpoints import Viewpoint
from opal_explore.geometry import Pose
from opal_explore.grid import GridSpec
from opal_explore.mapping.occupancy import OCCUPIED
from opal_explore.planning.search import GridPlanner
from opal_explore.planning.tsp import solve_open_tour, tour_cost
from opal_explore.strategies.common import flat_of
from opal_explore.strategies.eden import (
    EdenStrategy,
    TopoGraph,
    local_scores,
    lookahead_points,
    route_regions,
)
from opal_explore.strategies.falcon import ZoneMap, zone_labels
from opal_explore.strategies.fuel import (
    LINE_OF_SIGHT,
    LOWER_BOUND,
    SEARCHED,
    FuelStrategy,
    PoseRow,
    good_viewpoints,
    hop_lengths,
    refine_local,
    top_viewpoint,
)
from opal_explore.strategies.registry import make_strategy

# -- tour solver ---------------------------------------------------------------------------------


def test_open_tour_is_exact_for_small_cases_and_lkh_agrees():
    pts = np.array([[0, 0], [-1.5, 0], [1.2, 0], [3.0, 0], [5.0, 1.0], [-4.0, 0.5], [2.0, 3.0], [7.0, -1.0]])
    cost = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    exact = solve_open_tour(cost, TspConfig(exact_max_nodes=8))
    lkh = solve_open_tour(cost, TspConfig(exact_max_nodes=2))
    assert exact.solver == "exact" and lkh.solver == "lkh"
    assert lkh.cost == pytest.approx(exact.cost, rel=1e-6)
    assert tour_cost(cost, exact.order) == pytest.approx(exact.cost)


def test_open_tour_falls_back_to_greedy_and_says_why():
    cost = np.abs(np.subtract.outer(np.arange(10.0), np.arange(10.0)))
    t = solve_open_tour(cost, TspConfig(exact_max_nodes=2, lkh_max_nodes=5))
    assert t.solver == "greedy" and "lkh_max_nodes" in t.fallback
    assert t.order == list(range(1, 10))


def test_open_tour_records_an_lkh_failure_and_flies_greedy(monkeypatch):
    """LKH raising (a crash, a malformed tour) never stops the mission: greedy tour, reason kept."""
    import elkai

    class Broken:
        def __init__(self, *_a, **_k):
            pass

        def solve_tsp(self, runs=1):
            return [0, 3, 3]  # malformed: a node twice, others missing

    monkeypatch.setattr(elkai, "DistanceMatrix", Broken)
    cost = np.abs(np.subtract.outer(np.arange(10.0), np.arange(10.0)))
    t = solve_open_tour(cost, TspConfig(exact_max_nodes=2))
    assert t.solver == "greedy" and t.fallback.startswith("RuntimeError: LKH returned a malformed tour")
    assert t.order == list(range(1, 10))


# -- fuel ----------------------------------------------------------------------------------------


def test_fuel_tour_order_of_three_frontiers():
    """Viewpoints at x = -1.5, 1.2, 3.0 from the drone at 0: nearest-first (1.2, 3.0, -1.5) costs
    7.5 m, the tour (-1.5, 1.2, 3.0) 6.0 m; FUEL takes the tour, so it goes to the far side first."""
    grid = GridSpec.from_bounds((-5, -3, 0), (6, 3, 2), 0.1)
    omap = open_map(grid)
    fronts = [frontier_at(1, (1.2, 0.05, 1.05)), frontier_at(2, (3.0, 0.05, 1.05)),
              frontier_at(3, (-1.5, 0.05, 1.05))]
    b = Belief(pose=Pose(0.05, 0.05, 1.05, 0.0), t_s=0.0, omap=omap, frontiers=FakeFinder(fronts),
               planner=GridPlanner(grid), cfg=Config())
    d = FuelStrategy().decide(b)
    assert d.record["tour_ids"] == [3, 1, 2]
    assert d.target.frontier_id == 3
    assert d.record["tour_cost_s"] == pytest.approx(6.0 / 2.0, abs=0.05)  # 6.0 m at 2 m/s


def test_fuel_in_flight_weighs_the_heading_change_of_the_first_leg():
    """The same three clusters as above, asked in flight (a periodic re-plan) while flying +x at
    2 m/s: turning back to x = -1.5 costs w_dir * pi = 4.7 s more (FUEL's computeCost), so the
    tour now sweeps the side the drone is heading to first and ends at -1.5 (7.45 m, whether it
    takes 1.2 or 3.0 first: the same length)."""
    grid = GridSpec.from_bounds((-5, -3, 0), (6, 3, 2), 0.1)
    omap = open_map(grid)
    fronts = [frontier_at(1, (1.2, 0.05, 1.05)), frontier_at(2, (3.0, 0.05, 1.05)),
              frontier_at(3, (-1.5, 0.05, 1.05))]
    b = Belief(pose=Pose(0.05, 0.05, 1.05, 0.0), t_s=0.0, omap=omap, frontiers=FakeFinder(fronts),
               planner=GridPlanner(grid), cfg=Config(), in_flight=True, velocity=np.array([2.0, 0.0, 0.0]))
    d = FuelStrategy().decide(b)
    assert d.record["tour_ids"][-1] == 3 and d.target.frontier_id in (1, 2)
    assert d.record["tour_cost_s"] == pytest.approx(7.45 / 2.0, abs=0.05)  # straight on: no turn
    b.velocity = np.array([-2.0, 0.0, 0.0])  # flying -x: the far side first, as at rest
    assert FuelStrategy().decide(b).record["tour_ids"] == [3, 1, 2]


def test_fuel_takes_a_lesser_viewpoint_when_no_good_one_is_reachable():
    """One cluster: its best viewpoint (coverage 40) lies behind a wall with no door, its other
    (coverage 10, below FUEL's max_decay 0.8 of the best) in the open. FUEL's good viewpoints are
    the best alone, unreachable; instead of ending the flight with a frontier left, the lesser
    one stands in (seen on a generated two-storey building, where FUEL stopped at 93 %)."""
    grid = GridSpec.from_bounds((-5, -3, 0), (6, 3, 2), 0.1)
    omap = open_map(grid, wall_x=1.0)
    best = Viewpoint(pos=np.array([2.55, 0.05, 1.05]), yaw=0.0, coverage=40)
    lesser = Viewpoint(pos=np.array([-1.45, 0.05, 1.05]), yaw=0.0, coverage=10)
    f = Frontier(id=7, cells=np.array([70], dtype=np.int64), average=np.array([2.0, 0.05, 1.05]),
                 viewpoints=[best, lesser], tiny=False, bbox=(np.zeros(3, int), np.zeros(3, int)))
    b = Belief(pose=Pose(0.05, 0.05, 1.05, 0.0), t_s=0.0, omap=omap, frontiers=FakeFinder([f]),
               planner=GridPlanner(grid), cfg=Config())
    fuel = FuelStrategy()
    d = fuel.decide(b)
    assert d.action == "go" and d.target.frontier_id == 7
    np.testing.assert_allclose(d.target.position, lesser.pos)
    assert fuel.summary()["widened_to_all_viewpoints"] == 1


def _wall_case():
    """The drone at the origin, a wall at x = 1 with its only door at y = 5.5..6.5. Cluster 1's
    viewpoint is 2.5 m away behind the wall (path ~12 m, beyond the 8 m search bound), cluster
    2's is 9.05 m away in the open, in line of sight."""
    grid = GridSpec.from_bounds((-10, -3, 0), (6, 8, 2), 0.1)
    omap = open_map(grid, wall_x=1.0, door_y=(5.5, 6.5))
    fronts = [frontier_at(1, (2.55, 0.05, 1.05)), frontier_at(2, (-9.0, 0.05, 1.05))]
    b = Belief(pose=Pose(0.05, 0.05, 1.05, 0.0), t_s=0.0, omap=omap, frontiers=FakeFinder(fronts),
               planner=GridPlanner(grid), cfg=Config())
    return b, fronts


def test_fuel_pose_row_is_bounded_with_line_of_sight_and_lower_bounds():
    b, fronts = _wall_case()
    full = b.planner.distance_field(b.omap, b.pose.xyz)  # the exact row, for comparison
    exact_behind = full.length(flat_of(b.omap.grid, fronts[0].viewpoints[0].pos))
    assert 10.0 < exact_behind < 14.0
    row = PoseRow(b, fronts, [[0], [0]], bound_m=8.0)
    assert row.kind.tolist() == [LOWER_BOUND, LOWER_BOUND]  # neither within 8 m of path
    assert row.length[0] == pytest.approx(8.0)  # max(2.5 m straight, 8 m bound)
    assert not row.exact(0)  # the wall blocks the straight line
    assert row.exact(1) and row.kind[1] == LINE_OF_SIGHT and row.length[1] == pytest.approx(9.05)
    assert row.path_field(1) is None  # straight: no grid path yet, the mission would plan it
    row.settle([0])  # unbounded, stops once cluster 1's viewpoint is settled
    assert row.kind[0] == SEARCHED and row.length[0] == pytest.approx(exact_behind, abs=1e-4)
    assert row.kind[1] == SEARCHED  # nearer than cluster 1's: settled on the way, with its path
    assert row.path_field(0) is not None and row.path_field(1) is row.path_field(0)


def test_fuel_tour_starting_on_a_lower_bound_settles_it_and_picks_what_the_exact_row_gives():
    """Lower bounds: 8 m to cluster 1 (behind the wall) < 9.05 m to cluster 2, so the first tour
    starts at 1; settling it (~12 m) makes 2 first, as the exact row does."""
    b, fronts = _wall_case()
    s = FuelStrategy()
    d = s.decide(b)
    assert d.target.frontier_id == 2 and d.record["tour_ids"] == [2, 1]
    assert d.record["pose_searches"] == 2 and s.counters["pose_first_searches"] == 1
    assert d.target.path is not None and len(d.target.path) == 91  # the settling search's grid path


# -- falcon --------------------------------------------------------------------------------------


def test_falcon_zone_split_of_a_cell_cut_by_a_wall():
    """Two 10-voxel cells side by side; a wall cuts the first: three zones, one per side of the
    wall and the second cell's."""
    space = np.ones((20, 10, 4), dtype=bool)
    space[4, :, :] = False  # wall through cell 0 (x in 0..9)
    lab, n = zone_labels(space, 10)
    assert n == 3
    left, right, other = lab[0, 0, 0], lab[9, 0, 0], lab[15, 0, 0]
    assert len({left, right, other}) == 3 and lab[4, 0, 0] == 0
    assert (lab[:4] == left).all() and (lab[5:10] == right).all() and (lab[10:] == other).all()


def _zone_view(zm: ZoneMap):
    """A label-free view of a ZoneMap: the partition (frozensets of block indices), each zone's
    unknown count and centroid, and adjacency between partition members."""
    parts, by_label = {}, {}
    flat = zm.lab.ravel()
    for lab_id in np.unique(flat[flat > 0]):
        key = frozenset(np.flatnonzero(flat == lab_id).tolist())
        parts[key] = (int(zm.unk[lab_id]), tuple(np.round(zm.centroids(np.array([lab_id]))[0], 6)))
        by_label[int(lab_id)] = key
    edges = {frozenset((by_label[a], by_label[b])) for a, b in zm.edges}
    return parts, edges


def test_falcon_incremental_zones_match_a_rebuild():
    """Zones updated from change boxes equal zones built from scratch on the final map: the same
    partition, unknown counts, centroids and adjacency; only the touched cells are relabelled."""
    rng = np.random.default_rng(3)
    grid = GridSpec((0.0, 0.0, 0.0), 0.1, (40, 30, 10))
    state = rng.choice([0, 1, 1, 1, 2], size=grid.shape).astype(np.uint8)
    changes = [(np.zeros(3, dtype=np.int64), np.array(grid.shape) - 1)]
    inc = ZoneMap(grid, 2, 1.0)  # cells of 5 blocks = 10 voxels
    inc.sync(state, changes)
    assert inc.cells_relabelled == 4 * 3 * 1
    for lo, hi in [((3, 4, 0), (8, 9, 9)), ((25, 0, 2), (39, 29, 6)), ((0, 0, 0), (1, 1, 1))]:
        state[lo[0]:hi[0] + 1, lo[1]:hi[1] + 1, lo[2]:hi[2] + 1] = rng.choice(
            [0, 1, 2], size=tuple(b - a + 1 for a, b in zip(lo, hi, strict=True)))
        changes.append((np.array(lo), np.array(hi)))
        inc.sync(state, changes)
    assert inc.cells_relabelled == 12 + 1 + 2 * 3 + 1
    fresh = ZoneMap(grid, 2, 1.0)
    fresh.sync(state, None)
    assert _zone_view(inc) == _zone_view(fresh)


# -- eden ----------------------------------------------------------------------------------------


def test_eden_region_routing_follows_graph_distances():
    """Region 0 is nearest in a straight line but behind a wall (graph distance 12 m); regions 1
    and 2 lie on the drone's side: the route visits 1, 2, then 0."""
    drone_to = np.array([12.0, 3.0, 5.0])
    between = np.array([[0.0, 9.0, 7.0], [9.0, 0.0, 2.0], [7.0, 2.0, 0.0]])
    assert route_regions(drone_to, between, TspConfig()) == [1, 2, 0]
    assert route_regions(np.array([np.inf, 4.0]), np.zeros((2, 2)), TspConfig()) == [1]


def test_eden_graph_has_no_edge_through_a_wall():
    grid = GridSpec.from_bounds((0, 0, 0), (8, 4, 2), 0.1)
    omap = open_map(grid, wall_x=4.0, door_y=(1.0, 2.0))
    ec = Config().eden
    g = TopoGraph(grid, ec)
    g.update(omap, GridPlanner(grid))
    ids, mat = g.matrix()
    assert len(ids) >= 8
    for a, nb in g.edges.items():
        for b, length in nb.items():
            pa, pb = g.pos[a], g.pos[b]
            assert length >= np.linalg.norm(pa - pb) - 1e-6
    crossing = [(a, b) for a, nb in g.edges.items() for b in nb if (g.pos[a][0] - 4) * (g.pos[b][0] - 4) < 0]
    assert crossing  # the door connects the two sides
    for a, b in crossing:  # and the length of a crossing edge is that of a path through the door
        pa, pb = g.pos[a], g.pos[b]
        if not (1.0 < pa[1] < 2.0 and 1.0 < pb[1] < 2.0):
            assert g.edges[a][b] > np.linalg.norm(pa - pb) + 0.05


def test_eden_graph_edges_are_no_longer_than_the_setting_allows():
    grid = GridSpec.from_bounds((0, 0, 0), (8, 4, 2), 0.1)
    omap = open_map(grid, wall_x=4.0, door_y=(1.0, 2.0))
    short = TopoGraph(grid, replace(Config().eden, edge_max_diagonals=0.2))  # 0.69 m: under a cell's 2 m
    short.update(omap, GridPlanner(grid))
    assert len(short.pos) >= 8 and not any(short.edges.values())
    ids, _ = short.matrix()
    positions = np.array([short.pos[i] for i in ids])
    here = positions[0] + [0.1, 0.0, 0.0]
    assert short.attach(omap, here, ids, positions) == 0  # the nearest node in sight
    unreachable = TopoGraph(grid, replace(Config().eden, attach_reach_cells=0.01))  # 2 cm
    unreachable.pos = short.pos
    assert unreachable.attach(omap, here, ids, positions) is None


def test_eden_local_layer_penalises_heading_change():
    """EDEN's GetGainExp1: same path length, one viewpoint ahead of the last flight direction and
    one to the side: flying on wins by the turn time; hovering (no direction) scores them equally."""
    lengths = np.array([3.0, 3.0])
    offs = np.array([[3.0, 0, 0], [0.0, 3.0, 0]])
    yt = np.zeros(2)
    s = local_scores(lengths, offs, yt, np.array([1.0, 0, 0]), 2.0, 3.0, 0.3, 0.5, 0.5, 1.75)
    assert s[0] == pytest.approx(math.exp(-0.3 * 1.5))  # straight ahead: t = L / v_max
    # to the side: theta = 2 acos(0) = pi, r = 3 / sin(pi / 2) = 3 m, omega = sqrt(3 * 0.5 / 3), v1 = 2
    omega = math.sqrt(0.5)
    assert s[1] == pytest.approx(math.exp(-0.3 * (1.5 + 0.5 * math.pi / omega)))
    h = local_scores(lengths, offs, yt, None, 2.0, 3.0, 0.3, 0.5, 0.5, 1.75)
    assert h[0] == pytest.approx(h[1]) == pytest.approx(math.exp(-0.3 * 1.5))  # hovering: no turn cost
    # the yaw time counts when it exceeds the flight time: 1.75 * 1 s > 1.5 s
    assert local_scores(lengths, offs, np.array([1.0, 0.0]), None, 2.0, 3.0, 0.3, 0.5, 0.5, 1.75)[0] == \
        pytest.approx(math.exp(-0.3 * 1.75))
    assert local_scores(np.array([np.inf, 3.0]), offs, yt, None, 2.0, 3.0, 0.3, 0.5, 0.5, 1.75)[0] == 0.0


# -- registry and experiments --------------------------------------------------------------------


def test_baselines_are_known_methods_and_reject_settings_they_lack():
    for name in ("fuel", "falcon", "eden"):
        assert make_strategy(name).name == name
    with pytest.raises(OpalInputError, match="no radius"):
        make_strategy("eden@10")


def test_baseline_settings_are_validated():
    with pytest.raises(OpalInputError, match="fuel.max_decay"):
        make_config(sets=["fuel.max_decay=2"])
    with pytest.raises(OpalInputError, match="tsp.lkh_runs"):
        make_config(sets=["tsp.lkh_runs=0"])


# -- short missions ------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["fuel", "falcon", "eden"])
def test_baseline_short_mission_on_office_small(method):
    from opal_explore.evaluation.run import explore_metrics

    # fuel's legs here are about 1 m (13 decisions in 12 m): a 0.5 s period re-decides in flight
    sets = ["sim.max_distance_m=12"] + (["fuel.replan_period_s=0.5"] if method == "fuel" else [])
    cfg = make_config(sets=sets)
    m = explore_metrics("office-small", method, cfg, start_index=0, seed=0)
    assert m["collisions"] == 0
    assert m["distance_m"] >= 12 and m["finished_reason"] == "distance_limit"
    assert m["coverage_pct"] > 15
    assert m["strategy"]["decisions"] >= 1  # at rest: the start
    assert m["strategy"]["decisions"] + m["strategy"].get("redecisions", 0) >= 2  # then in flight
    assert m["decisions_in_flight"] >= 1
    assert sum(m["decisions_in_flight_by_trigger"].values()) == m["decisions_in_flight"]
    assert m["kernels_compiled_in_mission"] == 0  # the warm-up compiled them all before


def test_mission_counts_kernels_compiled_on_its_clock_not_those_loaded():
    from numba import njit
    from numba.core import event as numba_event

    from opal_explore.planning.block_search import block_path_length
    from opal_explore.sim.mission import _CompileCounter

    wall = np.ones((3, 3, 1), dtype=bool)
    wall[1, :2, 0] = False
    block_path_length(wall, (0, 0, 0), (2, 0, 0), 1.0)  # compiled by the warm-up: loaded
    counter = _CompileCounter()
    with numba_event.install_listener("numba:compile", counter):
        assert block_path_length(wall, (0, 0, 0), (2, 0, 0), 1.0) == pytest.approx(2 + 2 * 2 ** 0.5)  # round the wall
        assert counter.compiled == 0
        assert njit(lambda x: x + 1)(1) == 2
    assert counter.compiled == 1


# -- fuel: FUEL's candidate filters, refinement hops and FSM numbers -----------------------------


def _cluster(fid: int, vps: list[tuple[tuple[float, float, float], int]]) -> Frontier:
    views = [Viewpoint(pos=np.asarray(p, dtype=float), yaw=0.0, coverage=c) for p, c in vps]
    return Frontier(id=fid, cells=np.array([fid * 10], dtype=np.int64), average=views[0].pos.copy(),
                    viewpoints=views, tiny=False, bbox=(np.zeros(3, int), np.zeros(3, int)))


def test_fuel_good_viewpoints_skip_the_near_ones_and_stop_at_the_decayed_coverage():
    """FUEL's getViewpointsInfo: coverage must stay above int(0.8 * 50) = 40 (so 40 stops the
    scan), viewpoints within 0.75 m of the drone are skipped unless none is left."""
    here = np.array([0.0, 0.0, 1.0])
    f = _cluster(1, [((0.5, 0.0, 1.0), 50), ((2.0, 0.0, 1.0), 45), ((0.2, 0.3, 1.0), 44),
                     ((3.0, 0.0, 1.0), 41), ((4.0, 0.0, 1.0), 40), ((5.0, 0.0, 1.0), 39)])
    assert good_viewpoints(f, 15, 0.8) == [0, 1, 2, 3]
    assert good_viewpoints(f, 15, 0.8, here, 0.75) == [1, 3]
    assert good_viewpoints(f, 1, 0.8, here, 0.75) == [1]
    near = _cluster(2, [((0.5, 0.0, 1.0), 50), ((0.0, 0.6, 1.0), 45)])
    assert good_viewpoints(near, 15, 0.8, here, 0.75) == [0, 1]  # all near: the limit is dropped
    assert top_viewpoint(f, here, 0.75) == 1 and top_viewpoint(near, here, 0.75) == 0


def test_fuel_refinement_hops_are_costed_by_grid_search():
    """Cluster A has two equal viewpoints 1 m either side of the drone's line: a1 at y = -1 and a2
    at y = +1 (both 2.0 m from the drone); the last cluster's one viewpoint b at (2, -2) lies
    behind a wall at x = 1.5 that ends at y = 0.5. Straight lines pick a1 (2.24 m to b, a2 3.6 m);
    the grid search knows both go round the wall's end, a1's (~4.9 m) longer than a2's (~3.9 m)."""
    grid = GridSpec.from_bounds((-3, -4, 0), (5, 4, 2), 0.1)
    omap = open_map(grid)
    c = grid.center_of(grid.unflat(np.arange(grid.size)))
    wall = (np.abs(c[:, 0] - 1.5) < 0.1) & (c[:, 1] < 0.5)
    omap.set_states(np.flatnonzero(wall), OCCUPIED)
    b = Belief(pose=Pose(-0.95, 0.05, 1.05, 0.0), t_s=0.0, omap=omap, frontiers=FakeFinder([]),
               planner=GridPlanner(grid), cfg=Config())
    a = np.array([[0.55, -0.95, 1.05], [0.55, 1.05, 1.05]])
    dst = np.array([[2.55, -1.95, 1.05]])
    straight = np.linalg.norm(a - dst, axis=1)
    hops = hop_lengths(b, a, dst, 8.0)
    assert hops[1, 0] > straight[1] - 1e-6 and hops[0, 0] > straight[0] + 2.0  # round the wall
    assert hops[0, 0] > hops[1, 0]
    far = hop_lengths(b, a, dst, 1.0)  # bounded at 1 m: neither found, the lower bounds
    np.testing.assert_allclose(far[:, 0], straight)
    pos, yaws = [a, dst], [np.zeros(2), np.zeros(1)]
    first = np.array([2.0 / 2.0, 2.0 / 2.0])
    assert refine_local(first, pos, yaws, 2.0, 90.0) == [0, 0]  # straight lines: a1
    assert refine_local(first, pos, yaws, 2.0, 90.0, [hops]) == [1, 0]  # grid search: a2


def test_fuel_and_eden_triggers_follow_their_settings_and_fuel_watches_every_cluster():
    """Each FSM number comes from its own setting (distinct values here, so none is read for
    another); EDEN watches no cluster of its own: its covered rule is the frontier's."""
    cfg = make_config(sets=["fuel.replan_period_s=1.1", "fuel.near_end_s=0.3", "fuel.covered_fraction=0.35",
                            "fuel.covered_min_time_s=0.7", "fuel.replan_lag_s=0.15", "fuel.radius_far_m=4.5",
                            "eden.replan_period_s=1.3",
                            "eden.near_end_s=0.25", "eden.replan_lag_s=0.05"])
    t = FuelStrategy().triggers(cfg)
    assert (t.in_flight, t.period_s, t.near_end_s, t.covered_fraction, t.min_time_s, t.lag_s, t.truncate_m) == \
        (True, 1.1, 0.3, 0.35, 0.7, 0.15, 4.5)
    assert FuelStrategy().redecide_period_s(cfg) == 1.1
    e = EdenStrategy().triggers(cfg)
    assert (e.in_flight, e.period_s, e.near_end_s, e.covered_fraction, e.lag_s) == (True, 1.3, 0.25, None, 0.05)
    assert EdenStrategy().redecide_period_s(cfg) == 1.3
    cfg = Config()
    grid = GridSpec.from_bounds((-5, -3, 0), (6, 3, 2), 0.1)
    fronts = [frontier_at(1, (1.2, 0.05, 1.05)), frontier_at(2, (3.0, 0.05, 1.05)),
              frontier_at(3, (-1.5, 0.05, 1.05))]
    b = Belief(pose=Pose(0.05, 0.05, 1.05, 0.0), t_s=0.0, omap=open_map(grid), frontiers=FakeFinder(fronts),
               planner=GridPlanner(grid), cfg=cfg)
    d = FuelStrategy().decide(b)
    assert d.target.frontier_id == 3
    assert sorted(int(w[0]) for w in d.target.watch) == [10, 20]  # the cells of clusters 1 and 2


def test_fuel_refinement_skips_a_viewpoint_nearer_than_min_candidate_dist():
    """One cluster, its best viewpoint 0.5 m from the drone, its second 2 m away: FUEL's
    refinement does not consider the near one (min_candidate_dist 0.75 m); set to 0, it does."""
    grid = GridSpec.from_bounds((-5, -3, 0), (6, 3, 2), 0.1)
    f = _cluster(4, [((0.55, 0.05, 1.05), 50), ((2.05, 0.05, 1.05), 45)])
    b = Belief(pose=Pose(0.05, 0.05, 1.05, 0.0), t_s=0.0, omap=open_map(grid), frontiers=FakeFinder([f]),
               planner=GridPlanner(grid), cfg=Config())
    assert FuelStrategy().decide(b).record["viewpoint_index"] == 1
    b.cfg = make_config(sets=["fuel.min_candidate_dist_m=0"])
    assert FuelStrategy().decide(b).record["viewpoint_index"] == 0


# -- eden: the grid path's lookahead point, amp, the reached rule --------------------------------


def test_eden_aims_the_turn_at_the_grid_path_lookahead_point():
    """The drone at the origin, a wall at x = 1 with a door at y = 2..3; a viewpoint at (2, 0)
    behind it: its grid path first heads to the door, so the point 2.4 m along it lies toward +y,
    not toward +x where the viewpoint is. Flying +y, the turn onto that point is small."""
    grid = GridSpec.from_bounds((-3, -3, 0), (5, 5, 2), 0.1)
    omap = open_map(grid, wall_x=1.0, door_y=(2.0, 3.0))
    planner = GridPlanner(grid)
    here = np.array([0.05, 0.05, 1.05])
    pts = np.array([[2.05, 0.05, 1.05], [-1.95, 0.05, 1.05], [0.05, 1.05, 1.05]])
    flats = np.array([flat_of(grid, p) for p in pts], dtype=np.int64)
    field = planner.distance_field(omap, here, targets=flats)
    lengths = field.lengths(flats)
    aim = lookahead_points(field, flats, pts, lengths, 2.4)
    assert aim[0, 1] > 1.0 and aim[0, 0] < 1.0  # toward the door
    assert abs(field.length(flat_of(grid, aim[0])) - 2.4) < 0.15  # 2.4 m along the path
    np.testing.assert_allclose(aim[1:], pts[1:])  # straight paths of 2.0 and 1.0 m: the viewpoint
    yt = np.zeros(3)
    up = np.array([0.0, 1.0, 0.0])
    s_aim = local_scores(lengths, aim - here, yt, up, 2.0, 3.0, 0.3, 0.5, 0.5, 1.75)
    s_vp = local_scores(lengths, pts - here, yt, up, 2.0, 3.0, 0.3, 0.5, 0.5, 1.75)
    assert s_aim[0] > s_vp[0]  # the path's direction is nearly the flight's
    np.testing.assert_allclose(s_aim[1:], s_vp[1:])


def test_eden_halves_short_paths_and_drops_a_reached_target():
    """Two clusters in the open: one viewpoint 1.0 m away (a path under 1.5 m: half score), one
    2.5 m away. Without amp the near one wins (exp(-0.3 * 0.5) > exp(-0.3 * 1.25)); with it
    0.5 * 0.861 = 0.43 < 0.687, the far one. Having reached it (within 1.04 m, yaw within
    0.25 rad), EDEN drops that viewpoint and turns to the other."""
    grid = GridSpec.from_bounds((-5, -3, 0), (6, 3, 2), 0.1)
    near, far = frontier_at(1, (1.05, 0.05, 1.05)), frontier_at(2, (-2.45, 0.05, 1.05))
    b = Belief(pose=Pose(0.05, 0.05, 1.05, 0.0), t_s=0.0, omap=open_map(grid), frontiers=FakeFinder([near, far]),
               planner=GridPlanner(grid), cfg=Config())
    eden = EdenStrategy()
    d = eden.decide(b)
    assert d.target.frontier_id == 2
    assert d.record["score"] == pytest.approx(math.exp(-0.3 * 2.5 / 2.0), abs=2e-3)
    b.cfg = make_config(sets=["eden.short_path_factor=1"])
    assert EdenStrategy().decide(b).target.frontier_id == 1
    b.cfg = Config()
    b.pose = Pose(-1.95, 0.05, 1.05, 0.1)  # 0.5 m from the target, yaw 0.1 rad off: reached
    d2 = eden.decide(b)
    assert eden.counters["reached_removed"] == 1 and d2.target.frontier_id == 1
