"""FALCON's pieces on small hand-made cases (the SOP solvers: tests/test_sop.py): the layered
refinement, zones (free / unknown, incremental == rebuild with centres and edge lengths),
frontier-to-zone assignment by viewpoint, edge costs = grid path lengths, the
unknown penalty in the coverage-path costs, the local tour ending at the next node, triggers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fakes import FakeFinder, frontier_at, open_map
from opal_explore.config import Config, make_config
from opal_explore.grid import GridSpec
from opal_explore.mapping.occupancy import FREE, OCCUPIED, UNKNOWN
from opal_explore.planning.block_search import block_path_length
from opal_explore.planning.sop import layered_path
from opal_explore.strategies.falcon import (
    ZONE_FREE,
    ZONE_UNKNOWN,
    FalconStrategy,
    ZoneMap,
    assign_frontiers,
)


def test_layered_path_takes_the_viewpoint_that_leads_to_the_end():
    """Two layers of two candidates; the first layer's cheaper candidate leads away from the end
    node, so the chain through the dearer one wins."""
    first = np.array([1.0, 1.5])
    hops = [np.array([[5.0, 5.0], [1.0, 1.0]])]
    last = np.array([0.2, 3.0])
    choice, total = layered_path(first, hops, last)
    assert choice == [1, 0] and total == pytest.approx(1.5 + 1.0 + 0.2)


# -- zones ----------------------------------------------------------------------------------------


def _room_state() -> tuple[GridSpec, np.ndarray]:
    """A 4 x 2 x 0.4 m box at 0.1 m: x < 2 m known free, x >= 2 m unknown, a wall at x = 1 m
    with a door at y in [1.4, 1.8)."""
    grid = GridSpec((0.0, 0.0, 0.0), 0.1, (40, 20, 4))
    state = np.full(grid.shape, UNKNOWN, dtype=np.uint8)
    state[:20] = FREE
    state[10:12, :, :] = OCCUPIED
    state[10:12, 14:18, :] = FREE
    return grid, state


def test_zones_split_free_and_unknown_per_cell():
    grid, state = _room_state()
    zm = ZoneMap(grid, 2, 2.0)  # blocks of 0.2 m, cells of 10 blocks (2 m)
    zm.sync(state, None)
    live = zm.live()
    kinds = {int(z): int(zm.kind[z]) for z in live}
    # cell 0 (x < 2 m): the wall with its door leaves one free zone; cell 1 (x >= 2 m): one unknown
    assert sorted(kinds.values()) == [ZONE_FREE, ZONE_UNKNOWN]
    free = next(z for z, k in kinds.items() if k == ZONE_FREE)
    unk = next(z for z, k in kinds.items() if k == ZONE_UNKNOWN)
    assert zm.count[free] == 10 * 10 * 2 - 1 * 8 * 2  # 200 blocks minus the wall's 16
    assert zm.count[unk] == 200 and zm.unk[unk] == 200
    # FALCON joins a free zone to an unknown one inside a cell only (its "portal"): none here
    assert zm.edges == {}
    # the free zone's centre is one of its blocks
    a = zm.anchor[free]
    assert zm.lab[a[0], a[1], a[2]] == free


def test_edges_are_falcons_portal_free_and_unknown_kinds():
    """Cell 0 (x < 2 m) free then unknown, cell 1 unknown: a portal inside cell 0 (free zone to
    its unknown zone), an unknown edge across the face (cell 0's unknown to cell 1's), and no
    free-to-unknown edge across a face. Each is the grid path between the two centres."""
    grid, state = _room_state()
    state[16:20] = UNKNOWN
    zm = ZoneMap(grid, 2, 2.0)
    zm.sync(state, None)
    live = zm.live()
    cell = {int(z): int(zm.anchor[z][0] // zm.cell) for z in live}
    free0 = next(z for z in cell if zm.kind[z] == ZONE_FREE)
    unk0 = next(z for z in cell if zm.kind[z] == ZONE_UNKNOWN and cell[z] == 0)
    unk1 = next(z for z in cell if zm.kind[z] == ZONE_UNKNOWN and cell[z] == 1)
    key = lambda a, b: (min(a, b), max(a, b))  # noqa: E731
    assert set(zm.edges) == {key(free0, unk0), key(unk0, unk1)}
    straight = float(np.linalg.norm(zm.anchor[unk0] - zm.anchor[unk1])) * zm.res
    assert zm.edges[key(unk0, unk1)] == pytest.approx(straight)  # open unknown space: the segment
    # the free centre lies beyond the wall's door from nothing here: the portal is at least straight
    assert zm.edges[key(free0, unk0)] >= float(np.linalg.norm(zm.anchor[free0] - zm.anchor[unk0])) * zm.res - 1e-9


def test_clearance_cuts_free_zones_at_a_narrow_door_and_a_neighbour_cell_joins_them():
    """A wall across cell 0 with a 0.6 m door: without clearance one free zone; with FALCON's
    0.5 m the door's blocks are too near the wall, so two free zones, each joined to the free
    zone of cell 1 beside them (free edges across faces), none to the other (same cell)."""
    grid = GridSpec((0.0, 0.0, 0.0), 0.1, (40, 20, 4))
    state = np.full(grid.shape, FREE, dtype=np.uint8)
    state[:20, 10:12, :] = OCCUPIED  # wall at y = 1 m across cell 0 (x < 2 m) ...
    state[8:14, 10:12, :] = FREE  # ... with a door at x in [0.8, 1.4)
    plain = ZoneMap(grid, 2, 2.0, min_samples=1)
    plain.sync(state, None)
    assert sum(1 for z in plain.live() if plain.kind[z] == ZONE_FREE and plain.anchor[z][0] < 10) == 1
    clear = ZoneMap(grid, 2, 2.0, min_samples=1, clearance_m=0.5)
    clear.sync(state, None)
    free0 = [int(z) for z in clear.live() if clear.kind[z] == ZONE_FREE and clear.anchor[z][0] < 10]
    free1 = [int(z) for z in clear.live() if clear.kind[z] == ZONE_FREE and clear.anchor[z][0] >= 10]
    assert len(free0) == 2 and len(free1) == 1
    assert (clear.lab[4:7, 5, :] == 0).all() and (plain.lab[4:7, 5, :] > 0).all()  # the door's blocks: in no zone
    key = lambda a, b: (min(a, b), max(a, b))  # noqa: E731
    assert set(clear.edges) == {key(free0[0], free1[0]), key(free0[1], free1[0])}
    # free blocks a path may cross keep no clearance: the door stays passable
    assert clear.free[5, 5, 0] and not clear.free[2, 5, 0]  # the door passable, the wall not


def test_incremental_zones_with_clearance_match_a_rebuild():
    """With the clearance a change reaches the cells its margin touches: incremental == rebuild."""
    rng = np.random.default_rng(11)
    grid = GridSpec((0.0, 0.0, 0.0), 0.1, (40, 30, 10))
    state = np.where(rng.random(grid.shape) < 0.998, FREE, OCCUPIED).astype(np.uint8)
    state[30:, :, :] = UNKNOWN
    changes = [(np.zeros(3, dtype=np.int64), np.array(grid.shape) - 1)]
    inc = ZoneMap(grid, 2, 1.0, min_samples=3, min_unknown_share=0.02, clearance_m=0.2)
    inc.sync(state, changes)
    for lo, hi in [((9, 9, 0), (9, 9, 9)), ((19, 3, 2), (20, 4, 3)), ((28, 0, 0), (33, 29, 9))]:
        box = tuple(slice(a, b + 1) for a, b in zip(lo, hi, strict=True))
        state[box] = rng.choice([UNKNOWN, FREE, OCCUPIED], size=state[box].shape)
        changes.append((np.array(lo), np.array(hi)))
        inc.sync(state, changes)
    fresh = ZoneMap(grid, 2, 1.0, min_samples=3, min_unknown_share=0.02, clearance_m=0.2)
    fresh.sync(state, None)
    assert len(inc.edges) > 10
    assert _view(inc) == _view(fresh)


def test_planar_zones_come_from_the_slice_layer_and_sit_at_its_height():
    """FALCON's 2-D variant: a wall that stops below the slice does not cut it, one above the
    floor that reaches the slice does; the centres lie at the slice's height; the clearance
    reads the layers around the slice (an obstacle just under it counts)."""
    grid = GridSpec((0.0, 0.0, 0.0), 0.1, (40, 20, 20))  # 4 x 2 x 2 m
    state = np.full(grid.shape, FREE, dtype=np.uint8)
    state[:20, 10:12, :5] = OCCUPIED  # a low wall (0.5 m) across cell 0
    zm = ZoneMap(grid, 2, 2.0, min_samples=1, slice_z_m=1.0)
    zm.sync(state, None)
    assert zm.bshape == (20, 10, 1) and zm.kz == 10
    free = [int(z) for z in zm.live() if zm.kind[z] == ZONE_FREE]
    assert len(free) == 2  # one per cell: the low wall is not in the slice
    assert np.allclose(zm.centres(np.array(free))[:, 2], 1.05)
    state[:20, 10:12, :15] = OCCUPIED  # now up to 1.5 m: through the slice
    cut = ZoneMap(grid, 2, 2.0, min_samples=1, slice_z_m=1.0)
    cut.sync(state, None)
    assert sum(1 for z in cut.live() if cut.kind[z] == ZONE_FREE) == 3
    # a shelf 0.3 m under the slice is within the 0.5 m clearance: the blocks above it leave the zones
    low = np.full(grid.shape, FREE, dtype=np.uint8)
    low[12:16, 4:8, 7] = OCCUPIED
    clear = ZoneMap(grid, 2, 2.0, min_samples=1, clearance_m=0.5, slice_z_m=1.0)
    clear.sync(low, None)
    assert clear.lab[7, 3, 0] == 0 and clear.free[7, 3, 0]  # above the shelf: passable, in no zone
    assert clear.lab[2, 3, 0] > 0


def test_planar_incremental_zones_match_a_rebuild():
    """2-D variant with clearance: changes far above the slice change nothing, near it they do;
    incremental == rebuild."""
    rng = np.random.default_rng(5)
    grid = GridSpec((0.0, 0.0, 0.0), 0.1, (40, 30, 20))
    state = np.where(rng.random(grid.shape) < 0.998, FREE, OCCUPIED).astype(np.uint8)
    state[30:, :, :] = UNKNOWN
    changes = [(np.zeros(3, dtype=np.int64), np.array(grid.shape) - 1)]
    inc = ZoneMap(grid, 2, 1.0, min_samples=3, min_unknown_share=0.02, clearance_m=0.2, slice_z_m=1.0)
    inc.sync(state, changes)
    before = inc.cells_relabelled
    for lo, hi in [((0, 0, 17), (39, 29, 19)), ((9, 9, 7), (12, 12, 8)), ((27, 0, 0), (33, 29, 19))]:
        box = tuple(slice(a, b + 1) for a, b in zip(lo, hi, strict=True))
        state[box] = rng.choice([UNKNOWN, FREE, OCCUPIED], size=state[box].shape)
        changes.append((np.array(lo), np.array(hi)))
        inc.sync(state, changes)
        if lo[2] == 17:
            assert inc.cells_relabelled == before  # 1.7 m and up: beyond the slice's clearance
    fresh = ZoneMap(grid, 2, 1.0, min_samples=3, min_unknown_share=0.02, clearance_m=0.2, slice_z_m=1.0)
    fresh.sync(state, None)
    assert len(inc.edges) > 5
    assert _view(inc) == _view(fresh)


def test_unknown_zone_needs_its_share_of_the_cell():
    grid, state = _room_state()
    state[20:, :, :] = FREE
    state[30:32, 0:2, :] = UNKNOWN  # a 2 x 2 x 4-voxel pocket = 1 x 1 x 2 blocks: 2 of 200
    zm = ZoneMap(grid, 2, 2.0, min_samples=1, min_unknown_share=0.1)
    zm.sync(state, None)
    assert not any(zm.kind[z] == ZONE_UNKNOWN for z in zm.live())
    zm2 = ZoneMap(grid, 2, 2.0, min_samples=1, min_unknown_share=0.0)
    zm2.sync(state, None)
    assert sum(zm2.kind[z] == ZONE_UNKNOWN for z in zm2.live()) == 1


def test_edge_cost_is_the_grid_path_length_around_a_wall():
    """Free blocks with a wall between the two centres: the path goes around the wall's end,
    longer than the straight line; the edge of two touching zones holds that length."""
    mask = np.ones((10, 10, 1), dtype=bool)
    mask[5, 0:8, 0] = False  # wall at x = 5 from y = 0 to 7
    d = block_path_length(mask, np.array([2, 2, 0]), np.array([8, 2, 0]), 0.2)
    straight = 6 * 0.2
    assert d > straight + 0.5
    # exact: (2,2) -> (4,7) -> (5,8) -> (6,7) -> (8,2)? the 26-connected optimum is 2 diagonals + rest
    # lower bound: via the gap corner (5, 8): |(3, 6)| + |(3, 6)| in octile steps
    octile = 2 * (3 * math.sqrt(2) + 3) * 0.2
    assert d == pytest.approx(octile)
    assert math.isinf(block_path_length(mask, np.array([2, 2, 0]), np.array([5, 2, 0]), 0.2))


def _view(zm: ZoneMap):
    parts, by_label = {}, {}
    flat = zm.lab.ravel()
    for z in np.unique(flat[flat > 0]):
        key = frozenset(np.flatnonzero(flat == z).tolist())
        parts[key] = (int(zm.kind[z]), int(zm.unk[z]), tuple(zm.anchor[z].tolist()),
                      tuple(np.round(zm.centroids(np.array([z]))[0], 6)))
        by_label[int(z)] = key
    edges = {frozenset((by_label[a], by_label[b])): round(w, 9) for (a, b), w in zm.edges.items()}
    return parts, edges


def test_incremental_zones_with_kinds_centres_and_edge_lengths_match_a_rebuild():
    rng = np.random.default_rng(7)
    grid = GridSpec((0.0, 0.0, 0.0), 0.1, (40, 30, 10))
    state = rng.choice([UNKNOWN, FREE, FREE, FREE, OCCUPIED], size=grid.shape).astype(np.uint8)
    state[:, :, :] = np.where(rng.random(grid.shape) < 0.85, FREE, state)
    changes = [(np.zeros(3, dtype=np.int64), np.array(grid.shape) - 1)]
    inc = ZoneMap(grid, 2, 1.0, min_samples=3, min_unknown_share=0.02)
    inc.sync(state, changes)
    for lo, hi in [((3, 4, 0), (8, 9, 9)), ((25, 0, 2), (39, 29, 6))]:
        box = tuple(slice(a, b + 1) for a, b in zip(lo, hi, strict=True))
        state[box] = rng.choice([UNKNOWN, FREE, OCCUPIED], size=state[box].shape)
        changes.append((np.array(lo), np.array(hi)))
        inc.sync(state, changes)
    fresh = ZoneMap(grid, 2, 1.0, min_samples=3, min_unknown_share=0.02)
    fresh.sync(state, None)
    assert len(inc.edges) > 10
    assert _view(inc) == _view(fresh)


def test_frontiers_go_to_zones_by_their_viewpoint():
    """A viewpoint in the free zone beyond the wall's door joins that zone; a viewpoint inside
    the wall joins the free zone of its cell; one in an unknown cell without a free zone, none."""
    grid, state = _room_state()
    state[12:20, :, :] = FREE
    state[10:12, 14:18, :] = OCCUPIED  # close the door: two free zones in cell 0
    zm = ZoneMap(grid, 2, 2.0)
    zm.sync(state, None)
    left = int(zm.lab[2, 5, 0])
    right = int(zm.lab[8, 5, 0])
    assert left != right and zm.kind[left] == ZONE_FREE and zm.kind[right] == ZONE_FREE
    pts = np.array([[0.3, 1.0, 0.2], [1.7, 1.0, 0.2], [3.0, 1.0, 0.2]])
    assert assign_frontiers(zm, pts) == [left, right, None]


# -- the strategy ---------------------------------------------------------------------------------


def test_triggers_follow_falcons_fsm_settings():
    """Each trigger from its own setting (distinct values, so none is read for another)."""
    cfg = make_config(sets=["falcon.replan_thresh3_s=2.5", "falcon.min_view_finish_fraction=0.3",
                            "falcon.radius_far_m=6", "falcon.replan_thresh1_s=0.08", "falcon.replan_thresh2_s=0.4",
                            "falcon.replan_duration_s=0.15"])
    t = FalconStrategy().triggers(cfg)
    assert (t.period_s, t.covered_fraction, t.truncate_m, t.near_end_s, t.min_time_s, t.lag_s) == (
        2.5, 0.3, 6.0, 0.08, 0.4, 0.15)
    assert t.in_flight and FalconStrategy().redecide_period_s(cfg) == 2.5


def test_cp_costs_use_grid_paths_and_the_unknown_penalty():
    """FALCON's seconds: drone row the searched length / v_max + |dz| / z_speed to a free node,
    (far + distance) * factor to an unknown one; free node to free node: the grid path between
    their positions within the search radius; into an unknown node: the connectivity graph's
    path (grid-path edges) in seconds, times the factor."""
    from scipy.sparse import csr_matrix

    grid, state = _room_state()
    state[16:20] = UNKNOWN  # cell 0 ends in unknown space: a portal to its free zone
    zm = ZoneMap(grid, 2, 2.0)
    zm.sync(state, None)
    live = zm.live()
    free = int(next(z for z in live if zm.kind[z] == ZONE_FREE))
    unk = int(next(z for z in live if zm.kind[z] == ZONE_UNKNOWN))
    comp = np.full(zm.next_label, -1, dtype=np.int64)
    comp[live] = np.arange(len(live))
    (a, b), w = next(iter(zm.edges.items()))
    graph = csr_matrix(([w], ([comp[a]], [comp[b]])), shape=(len(live), len(live)))
    nodes = [{"kind": ZONE_FREE, "zone": free, "pos": zm.centres(np.array([free]))[0], "fronts": [0]},
             {"kind": ZONE_UNKNOWN, "zone": unk, "pos": zm.centres(np.array([unk]))[0], "fronts": []}]
    node_pos = np.array([n["pos"] for n in nodes])
    pos = np.array([0.3, 0.3, 0.2])

    class Field:
        def lengths(self, flats):
            return np.array([1.5, np.inf])[: len(flats)]

    cfg = Config()  # 2 m/s, z at 1 m/s
    cost = FalconStrategy._cp_matrix(zm, graph, comp, nodes, node_pos, pos, Field(), grid, cfg, None)
    eu = float(np.linalg.norm(node_pos[1] - pos))
    assert cost[0, 1] == pytest.approx(1.5 / 2.0 + abs(node_pos[0][2] - pos[2]))
    assert cost[0, 2] == pytest.approx((1000.0 + eu) * 2.0)
    assert w >= float(np.linalg.norm(node_pos[0] - node_pos[1])) - 1e-9  # a grid path's length
    t_graph = w / 2.0 + abs(node_pos[0][2] - node_pos[1][2])
    assert cost[1, 2] == pytest.approx(2.0 * t_graph) and cost[2, 1] == pytest.approx(2.0 * t_graph)  # x factor
    # flying away from the free node at 2 m/s adds FALCON's velocity change: 2 * 2 / 3 s
    away = -2.0 * (node_pos[0] - pos) / np.linalg.norm(node_pos[0] - pos)
    moving = FalconStrategy._cp_matrix(zm, graph, comp, nodes, node_pos, pos, Field(), grid, cfg, away)
    assert moving[0, 1] == pytest.approx(cost[0, 1] + 4.0 / 3.0)
    # with the path's shape (falcon.path_shape): its corner terms and summed climb, and the
    # velocity against its first segment, not the straight line
    from opal_explore.strategies.falcon import _DroneTerms

    first = np.array([[0.0, 1.0, 0.0], [np.nan] * 3])
    terms = _DroneTerms((first, np.array([0.25, np.inf]), np.array([0.5, np.inf])), [0, 1], node_pos, pos)
    shaped = FalconStrategy._cp_matrix(zm, graph, comp, nodes, node_pos, pos, Field(), grid, cfg, None, terms)
    assert shaped[0, 1] == pytest.approx(1.5 / 2.0 + 0.5 / 1.0 + 0.25)
    along = FalconStrategy._cp_matrix(zm, graph, comp, nodes, node_pos, pos, Field(), grid, cfg,
                                      np.array([0.0, 2.0, 0.0]), terms)
    assert along[0, 1] == pytest.approx(shaped[0, 1])  # at v_max along the first segment: no change
    # two free nodes within the search radius: the grid path between them, no factor
    nodes2 = [{**nodes[0], "pos": np.array([0.3, 0.3, 0.1])}, {**nodes[0], "pos": np.array([1.7, 0.3, 0.1])}]
    pos2 = np.array([n["pos"] for n in nodes2])
    c2 = FalconStrategy._cp_matrix(zm, graph, comp, nodes2, pos2, pos, Field(), grid, cfg, None)
    assert c2[1, 2] == pytest.approx(zm.path_length(pos2[0], pos2[1], through_unknown=False) / 2.0)
    assert c2[1, 2] > 2.5 / 2.0  # straight 1.4 m; around the wall, through the door at y 1.4 - 1.8 m


def test_local_tour_covers_the_first_zone_and_ends_towards_the_next_node():
    """A known 15 x 5 m hall in three 5 m cells; frontiers 1, 2 in the drone's cell, 3 in the
    middle cell, 4 in the far one: the coverage path runs cell 0, 1, 2; the local tour is 1, 2
    (ending at the middle cell's node), the drone flies to 1 and watches every other frontier
    (FALCON's isFrontierCovered); with falcon.watch_all_frontiers off, only the local tour's 2."""
    from opal_explore.belief import Belief
    from opal_explore.geometry import Pose
    from opal_explore.planning.search import GridPlanner

    grid = GridSpec.from_bounds((0, 0, 0), (15, 5, 2), 0.1)
    omap = open_map(grid)
    fronts = [frontier_at(1, (2.05, 2.55, 1.05)), frontier_at(2, (4.05, 2.55, 1.05)),
              frontier_at(3, (7.55, 2.55, 1.05)), frontier_at(4, (12.55, 2.55, 1.05))]
    b = Belief(pose=Pose(0.55, 2.55, 1.05, 0.0), t_s=0.0, omap=omap, frontiers=FakeFinder(fronts),
               planner=GridPlanner(grid), cfg=Config())
    s = FalconStrategy()
    d = s.decide(b)
    r = d.record
    assert r["cp_nodes"] == 3 and r["cp_tour_kinds"] == [ZONE_FREE] * 3
    assert r["local_tour_ids"] == [1, 2] and r["deferred_ids"] == [] and r["sop_end"] == ZONE_FREE
    assert d.target.frontier_id == 1 and len(d.target.watch) == 3
    for w, f in zip(d.target.watch, fronts[1:], strict=True):
        np.testing.assert_array_equal(w, f.cells)
    b.cfg = make_config(sets=["falcon.watch_all_frontiers=false"])
    d = FalconStrategy().decide(b)
    assert d.target.frontier_id == 1 and len(d.target.watch) == 1
    np.testing.assert_array_equal(d.target.watch[0], fronts[1].cells)


def test_falcon_flies_with_falcons_cluster_split_and_the_others_with_the_shared_one():
    """FALCON's frontier finder splits clusters at cluster_size_xy (2.5 m): the mission builds
    falcon's finder, and its belief's settings, from falcon.cluster_size_xy_m; fuel keeps the
    shared frontier.split_radius_m."""
    from opal_explore.sim.mission import Mission
    from opal_explore.strategies.fuel import FuelStrategy
    from opal_explore.world.scene import Scene

    grid = GridSpec.from_bounds((0, 0, 0), (6, 4, 2), 0.1)
    scene = Scene(name="hall", grid=grid, occupied=np.zeros(grid.shape, bool))
    cfg = make_config(sets=["falcon.cluster_size_xy_m=3.1", "frontier.split_radius_m=1.7"])
    start = np.array([3.0, 2.0, 1.0])
    falcon = Mission(scene=scene, cfg=cfg, strategy=FalconStrategy(), start_xyz=start)
    fuel = Mission(scene=scene, cfg=cfg, strategy=FuelStrategy(), start_xyz=start)
    assert falcon.finder.cfg.split_radius_m == 3.1 and falcon.cfg.frontier.split_radius_m == 3.1
    assert fuel.finder.cfg.split_radius_m == 1.7 and fuel.cfg.frontier.split_radius_m == 1.7
    assert falcon.cfg.frontier.covered_fraction == cfg.frontier.covered_fraction  # the rest: shared
    # FALCON's viewpoints kept clear of obstacles (ff.yaml min_candidate_occupied_clearance)
    assert falcon.finder.cfg.clear_of_occupied_m == cfg.falcon.min_candidate_occupied_clearance_m > 0
    assert fuel.finder.cfg.clear_of_occupied_m == 0.0
    # FALCON's z-score cut of its viewpoints (ff.yaml viewpoint_z_score_cutoff): falcon's finder only
    assert falcon.finder.cfg.unknown_view_cut and falcon.finder.cfg.unknown_view_z == cfg.falcon.viewpoint_z_score_cutoff
    assert not fuel.finder.cfg.unknown_view_cut
    off = make_config(sets=["falcon.viewpoint_unknown_cut=false", "falcon.viewpoint_z_score_cutoff=-0.5"])
    falcon_off = Mission(scene=scene, cfg=off, strategy=FalconStrategy(), start_xyz=start)
    assert not falcon_off.finder.cfg.unknown_view_cut and falcon_off.finder.cfg.unknown_view_z == -0.5


def test_refinement_skips_a_viewpoint_within_min_candidate_dist_unless_it_is_the_only_one():
    """FALCON's getViewpointsInfo: the frontier's best viewpoint 0.3 m from the drone is skipped
    for its second one (coverage within max_decay); with only the near one, it is kept."""
    from dataclasses import replace as dc_replace

    from opal_explore.belief import Belief
    from opal_explore.frontiers.viewpoints import Viewpoint
    from opal_explore.geometry import Pose
    from opal_explore.planning.search import GridPlanner

    grid = GridSpec.from_bounds((0, 0, 0), (5, 5, 2), 0.1)
    omap = open_map(grid)
    near, far = np.array([1.15, 2.55, 1.05]), np.array([3.05, 2.55, 1.05])
    f = frontier_at(1, near)
    two = dc_replace(f, viewpoints=[f.viewpoints[0], Viewpoint(pos=far, yaw=0.0, coverage=39)])

    def chosen(front) -> np.ndarray:
        b = Belief(pose=Pose(0.85, 2.55, 1.05, 0.0), t_s=0.0, omap=omap, frontiers=FakeFinder([front]),
                   planner=GridPlanner(grid), cfg=Config())
        return FalconStrategy().decide(b).target.position

    np.testing.assert_allclose(chosen(two), far, atol=1e-9)
    np.testing.assert_allclose(chosen(f), near, atol=1e-9)


def test_zone_dimension_follows_the_box_unless_set():
    """FALCON's map configs: 2-D zones for its single-storey maps, 3-D for the taller ones; ours
    by the box's height (falcon.planar_max_height_m) unless falcon.map_dimension says."""
    from opal_explore.errors import OpalInputError
    from opal_explore.strategies.falcon import zone_dimension

    storey, two = GridSpec.from_bounds((0, 0, 0), (10, 8, 3), 0.1), GridSpec.from_bounds((0, 0, 0), (10, 8, 6), 0.1)
    cfg = Config().falcon
    assert zone_dimension(storey, cfg) == 2 and zone_dimension(two, cfg) == 3
    assert zone_dimension(storey, make_config(sets=["falcon.map_dimension=3"]).falcon) == 3
    assert zone_dimension(two, make_config(sets=["falcon.planar_max_height_m=6.5"]).falcon) == 2
    with pytest.raises(OpalInputError, match="falcon.map_dimension"):
        make_config(sets=["falcon.map_dimension=4"])
    with pytest.raises(OpalInputError, match="sop_exact_max_frontiers must be at most 16"):
        make_config(sets=["falcon.sop_exact_max_frontiers=17"])
