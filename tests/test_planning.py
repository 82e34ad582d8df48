"""Grid search (Dijkstra distance fields, A*), line-of-sight shortcut and the planner cost."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from opal_explore.config import MapConfig, VehicleConfig, make_config
from opal_explore.errors import OpalInputError
from opal_explore.grid import GridSpec
from opal_explore.mapping.occupancy import FREE, OCCUPIED, UNKNOWN, OccupancyMap
from opal_explore.planning import (
    GridPlanner,
    path_length,
    planner_cost,
    segment_free,
    shortcut,
)
from opal_explore.planning.search import best_per_group
from opal_explore.planning.search_kernel import compact, octile_key

RES = 0.1
SQ2, SQ3 = math.sqrt(2.0), math.sqrt(3.0)


def make_map(shape, clearance_m=0.0, occupied=(), unknown=()) -> OccupancyMap:
    """All-FREE map of the given shape at 0.1 m, then occupied / unknown voxel indices."""
    grid = GridSpec((0.0, 0.0, 0.0), RES, tuple(shape))
    omap = OccupancyMap(grid, MapConfig(resolution_m=RES, clearance_m=clearance_m))
    omap.set_states(np.arange(grid.size), FREE)
    for idx, state in ((occupied, OCCUPIED), (unknown, UNKNOWN)):
        idx = np.asarray(idx, dtype=np.int64).reshape(-1, 3)
        if len(idx):
            omap.set_states(grid.flat(idx), state)
    return omap


def centre(grid: GridSpec, ijk) -> np.ndarray:
    return grid.center_of([ijk])[0]


def flat(grid: GridSpec, ijk) -> int:
    return int(grid.flat([ijk])[0])


def octile(d) -> float:
    a, b, c = sorted(np.abs(d))[::-1]
    return RES * (SQ3 * c + SQ2 * (b - c) + (a - b))


def reference_lengths(omap: OccupancyMap, start_flat: int) -> np.ndarray:
    """scipy Dijkstra over traversable voxels (the start always allowed), 26-connected."""
    grid = omap.grid
    ok = omap.traversable_mask().reshape(-1).copy()
    ok[start_flat] = True
    ijk = grid.unflat(np.flatnonzero(ok))
    rows, cols, w = [], [], []
    for d in np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij")).reshape(3, -1).T:
        if not d.any():
            continue
        nb = ijk + d
        inside = grid.in_range(nb)
        a, b = ijk[inside], nb[inside]
        fb = grid.flat(b)
        keep = ok[fb]
        rows.append(grid.flat(a[keep]))
        cols.append(fb[keep])
        w.append(np.full(keep.sum(), RES * math.sqrt(np.abs(d).sum())))
    m = coo_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))),
                   shape=(grid.size, grid.size)).tocsr()
    return dijkstra(m, indices=start_flat)


def random_map(seed=0, shape=(24, 20, 8), clearance_m=0.1, p_occ=0.08) -> OccupancyMap:
    rng = np.random.default_rng(seed)
    occ = np.argwhere(rng.random(shape) < p_occ)
    return make_map(shape, clearance_m=clearance_m, occupied=occ)


def traversable_start(omap: OccupancyMap, seed=0) -> np.ndarray:
    trav = np.flatnonzero(omap.traversable_mask().reshape(-1))
    return omap.grid.center_of(omap.grid.unflat([np.random.default_rng(seed).choice(trav)]))[0]


# ------------------------------------------------------------------------------ lengths


def test_straight_and_diagonal_lengths_equal_the_analytic_values_on_an_empty_map():
    omap = make_map((30, 30, 12))
    g = omap.grid
    field = GridPlanner(g).distance_field(omap, centre(g, (0, 0, 0)))
    for ijk in [(20, 0, 0), (0, 25, 0), (0, 0, 11), (10, 10, 0), (11, 0, 11), (11, 11, 11),
                (25, 7, 3), (5, 29, 11)]:
        assert field.length(flat(g, ijk)) == pytest.approx(octile(ijk), rel=1e-6)
    assert field.length(flat(g, (20, 0, 0))) == pytest.approx(2.0, rel=1e-6)
    assert field.length(flat(g, (11, 11, 11))) == pytest.approx(11 * SQ3 * RES, rel=1e-6)
    assert field.n_settled == g.size


def test_detour_around_a_wall_has_the_analytic_length():
    # one-voxel-thick slab; a wall at i = 5 over j = 0..7 leaves a gap at j >= 8
    wall = [(5, j, 0) for j in range(8)]
    omap = make_map((11, 11, 1), occupied=wall)
    g = omap.grid
    planner = GridPlanner(g)
    field = planner.distance_field(omap, centre(g, (0, 0, 0)))
    expected = 2 * RES * (5 * SQ2 + 3)  # via the wall end (5, 8), octile on both sides
    assert field.length(flat(g, (10, 0, 0))) == pytest.approx(expected, rel=1e-6)
    path = planner.search(omap, centre(g, (0, 0, 0)), centre(g, (10, 0, 0)))
    assert path_length(path) == pytest.approx(expected, rel=1e-6)
    assert g.index_of(path)[:, 1].max() >= 8
    same = planner.search(omap, centre(g, (0, 0, 0)), centre(g, (0, 0, 0)))
    assert same.shape == (1, 3)


def test_lengths_equal_a_reference_dijkstra_on_a_cluttered_map():
    omap = random_map(seed=3)
    g = omap.grid
    start = traversable_start(omap, seed=1)
    s_flat = flat(g, g.index_of(start)[0])
    ref = reference_lengths(omap, s_flat)
    got = GridPlanner(g).distance_field(omap, start, escape_radius_m=0.0).lengths(np.arange(g.size))
    assert np.array_equal(np.isfinite(got), np.isfinite(ref))
    fin = np.isfinite(ref)
    assert fin.sum() > 500
    # integer bucket keys may pick a path longer by at most 0.02 %
    assert np.all(got[fin] >= ref[fin] - 1e-5)
    assert np.allclose(got[fin], ref[fin], rtol=3e-4, atol=1e-5)


def test_octile_heuristic_is_consistent_and_exact_on_an_empty_grid():
    steps = [np.array(d) for d in np.ndindex(3, 3, 3)]
    w = {1: 1000, 2: 1414, 3: 1732}
    for d in np.ndindex(7, 7, 7):
        d = np.array(d) - 3
        h = octile_key(*d)
        for s in steps:
            s = s - 1
            n = int(np.abs(s).sum())
            if n:
                assert h <= w[n] + octile_key(*(d - s))
    assert octile_key(3, 2, 1) == 1732 + 1414 + 1000


# ------------------------------------------------------------------------------ paths


def test_paths_never_touch_non_traversable_voxels():
    omap = random_map(seed=5, clearance_m=0.15, p_occ=0.04)
    g = omap.grid
    trav = omap.traversable_mask().reshape(-1)
    start = traversable_start(omap, seed=2)
    planner = GridPlanner(g)
    field = planner.distance_field(omap, start, escape_radius_m=0.0)
    reached = np.flatnonzero(np.isfinite(field.lengths(np.arange(g.size))))
    assert len(reached) > 200
    for target in np.random.default_rng(0).choice(reached, 25, replace=False):
        path = field.path(int(target))
        idx = g.index_of(path)
        assert np.all(trav[g.flat(idx)])
        assert np.all(np.abs(np.diff(idx, axis=0)).max(axis=1) == 1)  # 26-neighbour steps
        assert path_length(path) == pytest.approx(field.length(int(target)), rel=1e-5)
        assert np.allclose(path[0], g.center_of(g.index_of(start))[0])
        astar = planner.search(omap, start, path[-1], escape_radius_m=0.0)
        assert np.all(trav[g.flat(g.index_of(astar))])
        assert path_length(astar) == pytest.approx(path_length(path), rel=3e-4)
        field = planner.distance_field(omap, start, escape_radius_m=0.0)


def test_a_start_inside_the_clearance_escapes_through_free_voxels_only():
    occ = [(10, j, k) for j in range(20) for k in range(6)]  # a wall at i = 10
    omap = make_map((20, 20, 6), clearance_m=0.3, occupied=occ)
    g = omap.grid
    start = centre(g, (8, 10, 3))  # 0.2 m from the wall: blocked
    assert not omap.traversable_flat(flat(g, (8, 10, 3)))
    planner = GridPlanner(g)
    goal = centre(g, (3, 10, 3))
    assert planner.search(omap, start, goal, escape_radius_m=0.0) is None
    path = planner.search(omap, start, goal, escape_radius_m=0.6)
    assert path is not None
    idx = g.index_of(path)
    fl = g.flat(idx)
    trav = omap.traversable_flat(fl)
    near = np.linalg.norm(path - g.center_of(g.index_of(start)), axis=1) <= 0.6 + 1e-9
    assert np.all(trav | (near & (omap.state[fl] == FREE)))
    assert not np.all(trav)  # it did use the escape zone
    field = planner.distance_field(omap, start, escape_radius_m=0.6)
    assert field.length(flat(g, (3, 10, 3))) == pytest.approx(path_length(path), rel=3e-4)


def test_unreachable_goals_give_inf_and_none():
    # a closed box of occupied voxels around the far corner
    box = [(i, j, k) for i in range(12, 20) for j in range(12, 20) for k in range(6)
           if i in (12, 19) or j in (12, 19) or k in (0, 5)]
    omap = make_map((20, 20, 6), occupied=box)
    g = omap.grid
    planner = GridPlanner(g)
    inside = (15, 15, 2)
    field = planner.distance_field(omap, centre(g, (1, 1, 1)))
    assert field.length(flat(g, inside)) == math.inf
    assert field.path(flat(g, inside)) is None
    assert field.length(flat(g, (12, 12, 2))) == math.inf  # occupied voxel
    assert planner.search(omap, centre(g, (1, 1, 1)), centre(g, inside)) is None
    assert planner.search(omap, centre(g, (1, 1, 1)), [50.0, 0.0, 0.0]) is None  # outside the box


def test_max_length_bounds_the_search():
    omap = random_map(seed=7, p_occ=0.05)
    g = omap.grid
    start = traversable_start(omap, seed=3)
    planner = GridPlanner(g)
    full = planner.distance_field(omap, start).copy()
    bounded = planner.distance_field(omap, start, max_length_m=0.75)
    all_flat = np.arange(g.size)
    lf, lb = full.lengths(all_flat), bounded.lengths(all_flat)
    assert np.all(lb[np.isfinite(lb)] <= 0.75 + 1e-6)
    assert np.array_equal(np.isfinite(lb), lf <= 0.75 + 1e-6)
    assert np.allclose(lb[np.isfinite(lb)], lf[np.isfinite(lb)])
    assert bounded.n_settled < full.n_settled
    far = int(np.flatnonzero(np.isfinite(lf) & (lf > 1.0))[0])
    assert planner.search(omap, start, centre(g, g.unflat([far])[0]), max_length_m=0.75) is None
    assert planner.search(omap, start, centre(g, g.unflat([far])[0]), max_length_m=lf[far] + 0.01) is not None


def test_the_search_stops_once_every_target_is_settled():
    omap = make_map((40, 40, 6))
    g = omap.grid
    planner = GridPlanner(g)
    start = centre(g, (2, 2, 2))
    targets = g.flat([(5, 4, 2), (8, 2, 3), (3, 9, 1)])
    field = planner.distance_field(omap, start, targets=targets)
    for t in targets:
        assert field.length(int(t)) == pytest.approx(octile(g.unflat([t])[0] - (2, 2, 2)), rel=1e-6)
    assert field.n_settled < g.size / 10
    # unreachable targets (occupied) do not keep the search running
    omap.set_states(g.flat([(30, 30, 2)]), OCCUPIED)
    field = planner.distance_field(omap, start, targets=g.flat([(30, 30, 2)]))
    assert field.n_settled == 1


def test_a_second_search_gives_the_results_of_a_fresh_planner():
    omap = random_map(seed=11, p_occ=0.05)
    g = omap.grid
    a, b = traversable_start(omap, seed=4), traversable_start(omap, seed=5)
    used = GridPlanner(g)
    used.distance_field(omap, a)
    used.search(omap, a, b)
    used.distance_field(omap, a, max_length_m=0.5, targets=g.flat(g.index_of([b])))
    second = used.distance_field(omap, b)
    fresh = GridPlanner(g).distance_field(omap, b)
    all_flat = np.arange(g.size)
    assert np.array_equal(second.lengths(all_flat), fresh.lengths(all_flat))
    assert second.n_settled == fresh.n_settled
    target = int(np.flatnonzero(np.isfinite(fresh.lengths(all_flat)))[-1])
    assert np.array_equal(second.path(target), fresh.path(target))
    assert np.array_equal(used.search(omap, b, a), GridPlanner(g).search(omap, b, a))


def test_a_field_is_stale_after_the_next_search_unless_copied():
    omap = make_map((10, 10, 4))
    g = omap.grid
    planner = GridPlanner(g)
    field = planner.distance_field(omap, centre(g, (0, 0, 0)))
    kept = field.copy()
    planner.distance_field(omap, centre(g, (9, 9, 3)))
    with pytest.raises(RuntimeError, match="stale"):
        field.length(5)
    assert kept.length(flat(g, (9, 0, 0))) == pytest.approx(0.9, rel=1e-6)
    assert len(kept.path(flat(g, (9, 0, 0)))) == 10


def test_bad_start_raises_input_error():
    omap = make_map((10, 10, 4))
    planner = GridPlanner(omap.grid)
    with pytest.raises(OpalInputError, match="outside the map"):
        planner.distance_field(omap, [5.0, 0.5, 0.2])
    with pytest.raises(OpalInputError, match="start position"):
        planner.search(omap, [np.nan, 0.0, 0.0], [0.5, 0.5, 0.2])


# ------------------------------------------------------------------------------ group stop


def test_group_stop_settles_until_no_group_can_improve_and_reads_the_best_per_group():
    omap = make_map((40, 10, 4))
    g = omap.grid
    planner = GridPlanner(g)
    start = centre(g, (2, 5, 2))
    a, b, c = flat(g, (12, 5, 2)), flat(g, (32, 5, 2)), flat(g, (22, 5, 2))  # 1, 3 and 2 m away
    targets = [a, b, c, a]  # a serves both groups (another yaw: another slack)
    groups = [0, 0, 1, 1]
    slack = [0.0, 0.0, 2.5, 2.8]
    field = planner.distance_field(omap, start, targets=targets, groups=groups, target_slack_m=slack)
    best, index = best_per_group(field, targets, groups, slack)
    # group 0: a at 1 m; group 1: c costs max(2, 2.5), a costs max(1, 2.8)
    np.testing.assert_allclose(best, [1.0, 2.5], rtol=1e-6)
    assert index.tolist() == [0, 2]
    # the search stopped just past radius 2.5 m: b (3 m) was never needed, nearer voxels are exact
    assert field.length(b) == math.inf
    assert field.length(flat(g, (26, 5, 2))) == pytest.approx(2.4, rel=1e-6)
    assert field.n_settled < planner.distance_field(omap, start, targets=targets).n_settled


def test_group_stop_gives_the_per_group_minimum_of_a_full_search_on_cluttered_maps():
    for seed in range(6):
        omap = random_map(seed=seed, shape=(30, 26, 8), p_occ=0.1)
        g = omap.grid
        rng = np.random.default_rng(seed)
        start = traversable_start(omap, seed=seed)
        trav = np.flatnonzero(omap.traversable_mask().reshape(-1))
        targets = rng.choice(trav, 40)
        targets[-4:] = targets[:4]  # shared voxels, in other groups with other slacks
        targets[5] = flat(g, np.argwhere(omap.state.reshape(g.shape) != FREE)[0])  # never enterable
        groups = rng.integers(0, 6, targets.size)
        slack = np.where(rng.random(targets.size) < 0.5, 0.0, rng.uniform(0.0, 2.5, targets.size))
        planner = GridPlanner(g)
        for budget in (None, 1.2):
            full = planner.distance_field(omap, start, max_length_m=budget).copy()
            field = planner.distance_field(omap, start, max_length_m=budget, targets=targets,
                                           groups=groups, target_slack_m=slack)
            best, index = best_per_group(field, targets, groups, slack)
            ref_best, ref_index = best_per_group(full, targets, groups, slack)
            assert np.array_equal(best, ref_best) and np.array_equal(index, ref_index)
            assert np.isfinite(best).sum() >= 2
            # whatever the group search settled carries the full search's length
            all_flat = np.arange(g.size)
            got = field.lengths(all_flat)
            fin = np.isfinite(got)
            assert np.array_equal(got[fin], full.lengths(all_flat)[fin])
            assert field.n_settled <= full.n_settled
    # on a map where every group has a near viewpoint, the stop saves most of the search
    omap = random_map(seed=1, shape=(40, 40, 8), p_occ=0.05)
    g = omap.grid
    planner = GridPlanner(g)
    start = traversable_start(omap, seed=1)
    s = g.index_of(start)[0]
    near = [flat(g, s + d) for d in ((3, 0, 0), (0, 3, 0), (-3, 0, 0), (0, -3, 0))]
    near = [t for t in near if omap.traversable_flat(t)]
    field = planner.distance_field(omap, start, targets=near, groups=np.arange(len(near)))
    assert np.isfinite(best_per_group(field, near, np.arange(len(near)))[0]).all()
    assert field.n_settled < g.size / 4


def test_group_stop_rejects_inconsistent_inputs():
    omap = make_map((10, 10, 4))
    planner = GridPlanner(omap.grid)
    start = centre(omap.grid, (1, 1, 1))
    with pytest.raises(OpalInputError, match="one id per target"):
        planner.distance_field(omap, start, targets=[5, 6], groups=[0])
    with pytest.raises(OpalInputError, match="non-negative integers"):
        planner.distance_field(omap, start, targets=[5, 6], groups=[0, -1])
    with pytest.raises(OpalInputError, match="non-negative integers"):
        planner.distance_field(omap, start, targets=[5, 6], groups=[0.0, 1.0])
    with pytest.raises(OpalInputError, match="target_slack_m"):
        planner.distance_field(omap, start, targets=[5, 6], groups=[0, 1], target_slack_m=[0.0, np.nan])
    with pytest.raises(OpalInputError, match="needs groups"):
        planner.distance_field(omap, start, targets=[5, 6], target_slack_m=[0.0, 1.0])
    with pytest.raises(OpalInputError, match="need targets"):
        planner.distance_field(omap, start, groups=[0, 1])


def test_queue_compaction_drops_stale_entries_and_keeps_bucket_order():
    # bucket 5 lists voxels 0, 1 and bucket 7 voxels 2..5 (entry e holds voxel e); voxel 2 is
    # done, voxels 1 and 5 have moved to keys of other buckets since: their entries are stale
    key = np.array([5, 3, -1, 7, 4096 + 7, 9], dtype=np.int32)
    ent_vox = np.arange(8, dtype=np.int32)
    ent_next = np.array([1, -1, 3, 4, 5, -1, -1, -1], dtype=np.int32)
    head = np.full(4096, -1, dtype=np.int32)
    head[5], head[7] = 0, 2
    n = compact(ent_vox, ent_next, head, key, 1, 1, False, 0, 0, 0)

    def bucket(b):
        out, e = [], head[b]
        while e >= 0:
            out.append(int(ent_vox[e]))
            e = ent_next[e]
        return out

    assert n == 3 and bucket(5) == [0] and bucket(7) == [3, 4]
    assert sorted(int(e) for e in head if e >= 0) == [0, 1]  # entries refilled from 0


def test_a_tiny_queue_pool_gives_the_results_of_a_full_one():
    omap = random_map(seed=2, shape=(20, 20, 6), p_occ=0.1)
    g = omap.grid
    start = traversable_start(omap, seed=2)
    all_flat = np.arange(g.size)
    ref = GridPlanner(g).distance_field(omap, start)
    ref_lengths, ref_parent = ref.lengths(all_flat), ref._parent.copy()

    def run(cap):
        planner = GridPlanner(g)
        planner._ent_vox = np.zeros(cap, dtype=np.int32)
        planner._ent_next = np.zeros(cap, dtype=np.int32)
        return planner.distance_field(omap, start)

    lo, hi = 1, g.size + 32  # smallest pool that holds the open voxels: compacts most often
    while lo < hi:
        mid = (lo + hi) // 2
        try:
            run(mid)
            hi = mid
        except RuntimeError:
            lo = mid + 1
    assert lo < 300  # far below the grid size: entries are recycled and compacted
    field = run(lo)
    fin = np.isfinite(ref_lengths)
    assert np.array_equal(field.lengths(all_flat), ref_lengths)
    assert np.array_equal(field._parent[fin], ref_parent[fin])


# ------------------------------------------------------------------------------ shortcut


def _dense_segment_ok(omap, a, b, start, esc=0.6) -> bool:
    g = omap.grid
    n = max(2, int(np.linalg.norm(b - a) / 0.002) + 1)
    pts = a + np.linspace(0, 1, n)[:, None] * (b - a)
    fl = g.flat(g.index_of(pts))
    s = g.center_of(g.index_of(start))[0]
    near = np.linalg.norm(g.center_of(g.unflat(fl)) - s, axis=1) <= esc + 1e-9
    return bool(np.all(omap.traversable_flat(fl) | (near & (omap.state[fl] == FREE))
                       | (fl == g.flat(g.index_of(start))[0])))


def test_shortcut_segments_are_collision_free_and_the_path_is_not_longer():
    # rooms: walls with doorways
    occ = [(15, j, k) for j in range(40) for k in range(8) if not 30 <= j <= 35]
    occ += [(i, 20, k) for i in range(15, 40) for k in range(8) if not 30 <= i <= 35]
    occ += [(28, j, k) for j in range(0, 12) for k in range(8)]
    omap = make_map((40, 40, 8), clearance_m=0.2, occupied=occ)
    g = omap.grid
    planner = GridPlanner(g)
    start, goal = centre(g, (5, 5, 4)), centre(g, (35, 5, 4))
    path = planner.search(omap, start, goal)
    assert path is not None
    short = shortcut(omap, path)
    assert np.array_equal(short[0], path[0]) and np.array_equal(short[-1], path[-1])
    assert len(short) < len(path)
    assert path_length(short) <= path_length(path) + 1e-9
    for a, b in zip(short[:-1], short[1:], strict=True):
        assert _dense_segment_ok(omap, a, b, path[0])


def test_shortcut_straightens_a_path_in_open_space():
    omap = make_map((30, 30, 6))
    g = omap.grid
    path = GridPlanner(g).search(omap, centre(g, (1, 1, 2)), centre(g, (28, 13, 3)))
    short = shortcut(omap, path)
    assert len(short) == 2
    assert path_length(short) == pytest.approx(np.linalg.norm(path[-1] - path[0]))


def test_segment_check_refuses_to_cut_a_blocked_corner():
    omap = make_map((4, 4, 1), occupied=[(1, 0, 0)])
    g = omap.grid
    a, b = centre(g, (0, 0, 0)), centre(g, (1, 1, 0))  # passes exactly through the corner
    assert not segment_free(omap, a, b, escape_radius_m=0.0)
    assert segment_free(omap, centre(g, (0, 1, 0)), centre(g, (1, 2, 0)), escape_radius_m=0.0)
    assert not segment_free(omap, centre(g, (0, 0, 0)), centre(g, (3, 0, 0)), escape_radius_m=0.0)


# ------------------------------------------------------------------------------ cost


def test_planner_cost_on_hand_computed_examples():
    v = VehicleConfig()  # 2 m/s, 90 deg/s
    # path term dominates: 4 m / 2 m/s = 2 s > quarter turn 1 s
    assert planner_cost(4.0, 0.0, math.pi / 2, v, 1.5) == pytest.approx(2.0)
    # yaw term dominates: 1 m -> 0.5 s < half turn 2 s
    assert planner_cost(1.0, 0.0, math.pi, v, 1.5) == pytest.approx(2.0)
    # the yaw difference wraps: 3.0 -> -3.0 is 0.283 rad, not 6 rad
    assert planner_cost(0.0, 3.0, -3.0, v, 1.5) == pytest.approx((2 * math.pi - 6.0) / (math.pi / 2))
    # heading change: moving along +x, the path starts along +y: + 1.5 * pi/2
    c = planner_cost(4.0, 0.0, 0.0, v, 1.5, velocity=[1.0, 0.0, 0.0], direction=[0.0, 2.0, 0.0])
    assert c == pytest.approx(2.0 + 1.5 * math.pi / 2)
    # reversing: + 1.5 * pi
    c = planner_cost(4.0, 0.0, 0.0, v, 1.5, velocity=[0.5, 0.0, 0.0], direction=[-1.0, 0.0, 0.0])
    assert c == pytest.approx(2.0 + 1.5 * math.pi)
    # hovering: no heading term
    c = planner_cost(4.0, 0.0, 0.0, v, 1.5, velocity=[1e-5, 0.0, 0.0], direction=[0.0, 1.0, 0.0])
    assert c == pytest.approx(2.0)
    assert planner_cost(math.inf, 0.0, 0.0, v, 1.5) == math.inf
    real = VehicleConfig(v_max_mps=1.0, yaw_rate_max_dps=60.0)
    assert planner_cost(1.0, 0.0, math.pi, real, 1.5) == pytest.approx(3.0)


def test_falcon_path_cost_on_hand_computed_examples():
    from opal_explore.planning.cost import falcon_path_cost

    v = VehicleConfig()  # 2 m/s, 3 m/s^2, 90 deg/s, 90 deg/s^2
    # 4 m at 2 m/s, no turn, hovering: 2 s
    assert falcon_path_cost(4.0, 0.0, 0.0, 0.0, v, 1.0) == pytest.approx(2.0)
    # 1 m rising 0.5 m: 0.5 + 0.5 s; a half turn: 1 s to full rate over pi/4, then 3 pi/4 at pi/2: 2.5 s
    assert falcon_path_cost(1.0, 0.5, 0.0, math.pi, v, 1.0) == pytest.approx(2.5)
    # a small turn (under pi/4) accelerates only: sqrt(2 * 0.5 / (pi/2))
    assert falcon_path_cost(0.0, 0.0, 0.0, 0.5, v, 1.0) == pytest.approx(math.sqrt(1.0 / (math.pi / 2)))
    # flying at 2 m/s against the path: (2 - 2)^2 / 12 + 2 * 2 / 3
    c = falcon_path_cost(4.0, 0.0, 0.0, 0.0, v, 1.0, velocity=[-2.0, 0, 0], direction=[1.0, 0, 0])
    assert c == pytest.approx(2.0 + 4.0 / 3.0)
    # across it at 1 m/s: (2 - 0)^2 / 12; along it at 1 m/s: (2 - 1)^2 / 12 (rows of directions)
    c = falcon_path_cost(np.array([1.0, 2.0]), 0.0, 0.0, 0.0, v, 1.0, velocity=[0, 1.0, 0],
                         direction=np.array([[1.0, 0, 0], [0, 3.0, 0]]))
    assert c == pytest.approx([0.5 + 4.0 / 12.0, 1.0 + 1.0 / 12.0])
    # hovering: no velocity term; an unreachable pair stays unreachable
    assert falcon_path_cost(4.0, 0.0, 0.0, 0.0, v, 1.0, velocity=[1e-4, 0, 0], direction=[-1.0, 0, 0]) == pytest.approx(2.0)
    assert falcon_path_cost(math.inf, 0.0, 0.0, math.pi, v, 1.0) == math.inf


def test_the_hover_speed_setting_decides_when_the_costs_count_the_velocity():
    from opal_explore.planning.cost import falcon_path_cost

    slow = VehicleConfig(hover_speed_mps=1e-5)  # 1e-4 m/s now counts as moving
    # FUEL's form: a quarter turn of heading, 1.5 * pi/2 on top of 4 m / 2 m/s
    args = (4.0, 0.0, 0.0)
    assert planner_cost(*args, VehicleConfig(), 1.5, velocity=[1e-4, 0, 0], direction=[0, 1.0, 0]) == pytest.approx(2.0)
    assert planner_cost(*args, slow, 1.5, velocity=[1e-4, 0, 0], direction=[0, 1.0, 0]) == pytest.approx(
        2.0 + 1.5 * math.pi / 2)
    # FALCON's form: against the path at 1e-4 m/s, (2 - 1e-4)^2 / 12 + 2e-4 / 3 on top
    c = falcon_path_cost(4.0, 0.0, 0.0, 0.0, slow, 1.0, velocity=[-1e-4, 0, 0], direction=[1.0, 0, 0])
    assert c == pytest.approx(2.0 + (2.0 - 1e-4) ** 2 / 12.0 + 2e-4 / 3.0)
    with pytest.raises(OpalInputError, match="vehicle.hover_speed_mps"):
        make_config(sets=["vehicle.hover_speed_mps=-1"])


def test_planner_cost_rejects_a_negative_length():
    with pytest.raises(OpalInputError, match="path length"):
        planner_cost(-1.0, 0.0, 0.0, VehicleConfig(), 1.5)


# ------------------------------------------------------------------------------ path shapes

def test_path_shapes_straight_when_free_and_one_costed_corner_per_turn_around_a_wall():
    from opal_explore.planning.path_shape import path_shapes

    wall = [(5, j, 0) for j in range(8)]  # a wall at i = 5 over j = 0..7, open at j >= 8
    omap = make_map((11, 11, 1), occupied=wall)
    g = omap.grid
    start = centre(g, (0, 0, 0))
    field = GridPlanner(g).distance_field(omap, start)
    targets = np.array([centre(g, (0, 6, 0)), centre(g, (10, 0, 0)), [9.0, 9.0, 0.05]])
    first, corners, climb = path_shapes(field, omap, start, targets, 2.0, 3.0, escape_radius_m=0.0)
    # in sight: the straight segment, no corner, its direction
    assert corners[0] == 0.0 and climb[0] == 0.0
    np.testing.assert_allclose(first[0], [0.0, 1.0, 0.0], atol=1e-12)
    # behind the wall: the shortened path turns round the wall's end; each turn costs FALCON's
    # (vm - |vm cos a|)^2 / (2 vm am), plus 2 |vm cos a| / am if it reverses
    assert first[1, 1] > 0.5  # it leaves towards the gap, not at the wall
    assert 0.0 < corners[1] < 2 * (2.0 ** 2 / (2 * 2.0 * 3.0) + 2 * 2.0 / 3.0)
    # out of the grid: not reached
    assert np.isnan(first[2]).all() and corners[2] == np.inf


def test_path_shapes_a_right_angle_turn_costs_falcons_two_half_turns():
    from opal_explore.planning.path_shape import path_shapes

    # an L corridor: free column i = 0 and row j = 10, everything else occupied
    occ = [(i, j, 0) for i in range(11) for j in range(11) if not (i == 0 or j == 10)]
    omap = make_map((11, 11, 1), occupied=occ)
    g = omap.grid
    start = centre(g, (0, 0, 0))
    field = GridPlanner(g).distance_field(omap, start)
    first, corners, _ = path_shapes(field, omap, start, [centre(g, (10, 10, 0))], 2.0, 3.0, escape_radius_m=0.0)
    np.testing.assert_allclose(first[0], [0.0, 1.0, 0.0], atol=1e-12)
    # the grid path turns by a diagonal step: two 45 degree corners, each (vm - vm cos 45)^2 / (2 vm am)
    half = (2.0 - 2.0 * math.cos(math.pi / 4)) ** 2 / (2 * 2.0 * 3.0)
    assert corners[0] == pytest.approx(2 * half)
