"""The planner's escape zone serves only a drone inside the clearance, never a shortcut."""

from __future__ import annotations

import numpy as np

from opal_explore.config import MapConfig
from opal_explore.grid import GridSpec
from opal_explore.mapping.occupancy import FREE, OCCUPIED, OccupancyMap
from opal_explore.planning.search import GridPlanner, shortcut


def room_with_wall() -> OccupancyMap:
    grid = GridSpec.from_bounds((0, 0, 0), (6, 6, 2), 0.1)
    omap = OccupancyMap(grid, MapConfig(clearance_m=0.3))
    states = np.full(grid.size, FREE, dtype=np.uint8)
    occ = np.zeros(grid.shape, bool)
    occ[30, 10:40, :] = True  # a wall along y at x = 3.0 m, ending at y = 4.0 m
    states[occ.ravel()] = OCCUPIED
    omap.set_states(np.arange(grid.size), states)
    return omap


def test_paths_from_a_traversable_start_stay_traversable():
    omap = room_with_wall()
    grid = omap.grid
    start = np.array([2.45, 3.85, 1.0])  # traversable, 0.5 m from the wall, 0.4 m below its end
    goal = np.array([3.55, 3.85, 1.0])
    assert omap.traversable_flat(grid.flat(grid.index_of(start)))[0]
    planner = GridPlanner(grid)
    path = planner.search(omap, start, goal, escape_radius_m=0.6)
    assert path is not None
    assert omap.traversable_flat(grid.flat(grid.index_of(path))).all()
    # around the wall end with 0.3 m clearance: longer than the 1.1 m straight line
    assert np.linalg.norm(np.diff(path, axis=0), axis=1).sum() > 1.5
    short = shortcut(omap, path, escape_radius_m=0.6)
    dense = np.concatenate([np.linspace(a, b, 50) for a, b in zip(short[:-1], short[1:], strict=True)])
    assert omap.traversable_flat(grid.flat(grid.index_of(dense))).all()
    field = planner.distance_field(omap, start, escape_radius_m=0.6)
    assert omap.traversable_flat(grid.flat(grid.index_of(field.path(int(grid.flat(grid.index_of(goal))[0]))))).all()


def test_a_start_inside_the_clearance_may_leave_through_known_free_space():
    omap = room_with_wall()
    grid = omap.grid
    start = np.array([2.85, 2.05, 1.0])  # 0.1 m from the wall: not traversable
    assert not omap.traversable_flat(grid.flat(grid.index_of(start)))[0]
    path = GridPlanner(grid).search(omap, start, np.array([1.0, 2.0, 1.0]), escape_radius_m=0.6)
    assert path is not None and omap.traversable_flat(grid.flat(grid.index_of(path[-1:])))[0]
    assert GridPlanner(grid).search(omap, start, np.array([1.0, 2.0, 1.0]), escape_radius_m=0.0) is None


def test_a_corner_blend_that_cuts_into_the_clearance_is_refitted():
    from dataclasses import replace

    from opal_explore.config import PlannerConfig, VehicleConfig
    from opal_explore.planning.trajectory import check_limits, time_parametrize
    from opal_explore.sim.mission import fit_trajectory

    omap = room_with_wall()
    grid = omap.grid
    # over the wall's end (x = 3.0-3.1 m, y < 4.0 m) with legs just outside the clearance
    path = np.array([[0.8, 3.0, 1.05], [3.05, 4.45, 1.05], [5.2, 3.0, 1.05]])
    dense = np.concatenate([np.linspace(a, b, 200) for a, b in zip(path[:-1], path[1:], strict=True)])
    assert omap.traversable_flat(grid.flat(grid.index_of(dense))).all()

    def blocked(pos):
        return ~omap.traversable_flat(grid.flat(grid.index_of(pos)))

    vcfg, pcfg = VehicleConfig(), PlannerConfig(corner_deviation_m=0.4)
    wide = time_parametrize(path, 0.0, 0.0, vcfg, pcfg)
    assert blocked(wide.pos).any()  # the wide blend cuts into the wall end's clearance
    traj, fell_back = fit_trajectory(path, 0.0, 0.0, vcfg, pcfg, blocked)
    assert fell_back and not blocked(traj.pos).any()
    assert traj.duration < time_parametrize(path, 0.0, 0.0, vcfg, replace(pcfg, corner_deviation_m=0.0)).duration
    assert np.allclose(traj.pos[-1], path[-1]) and check_limits(traj, vcfg)["ok"]
    same, again = fit_trajectory(path, 0.0, 0.0, vcfg, PlannerConfig(corner_deviation_m=0.0), blocked)
    assert not again and not blocked(same.pos).any()


def test_only_the_corner_that_cuts_into_the_clearance_is_refitted():
    from opal_explore.config import PlannerConfig, VehicleConfig
    from opal_explore.planning.trajectory import time_parametrize
    from opal_explore.sim.mission import fit_trajectory

    omap = room_with_wall()
    grid = omap.grid
    # over the wall's end as above, then a second corner in the open at (5.2, 3.0)
    path = np.array([[0.8, 3.0, 1.05], [3.05, 4.45, 1.05], [5.2, 3.0, 1.05], [5.2, 1.0, 1.05]])

    def blocked(pos):
        return ~omap.traversable_flat(grid.flat(grid.index_of(pos)))

    vcfg, pcfg = VehicleConfig(), PlannerConfig(corner_deviation_m=0.4)
    traj, fell_back = fit_trajectory(path, 0.0, 0.0, vcfg, pcfg, blocked)
    dev = traj.profile.dev
    assert fell_back and not blocked(traj.pos).any()
    assert dev[1] < 0.4 and dev[2] == 0.4  # the wall-end corner refitted, the open one kept
    both = time_parametrize(path, 0.0, 0.0, vcfg, pcfg, corner_dev=np.array([0.4, dev[1], dev[1], 0.4]))
    assert traj.duration < both.duration - 0.05  # the open corner's wide arc is faster


def test_the_escape_zone_keeps_the_body_off_known_walls():
    from opal_explore.planning.search import escape_voxels
    from opal_explore.sim.collision import CollisionChecker
    from opal_explore.world.scene import Scene

    omap = room_with_wall()
    grid = omap.grid
    ijk = np.array([[29, 20, 10], [28, 20, 10], [27, 20, 10], [28, 45, 10], [0, 5, 5]])
    unknown = grid.flat(np.array([[28, 46, 10]]))
    omap.set_states(unknown, 0)
    # next to the wall; two voxels off it; three; next to an unknown voxel (allowed); on the box face
    np.testing.assert_array_equal(escape_voxels(omap, grid.flat(ijk)), [False, True, True, True, False])
    assert not escape_voxels(omap, unknown)[0]
    start = np.array([2.95, 2.05, 1.05])  # in the voxel next to the wall
    path = GridPlanner(grid).search(omap, start, np.array([1.0, 2.0, 1.0]), escape_radius_m=0.6)
    assert path is not None
    truth = Scene(name="wall", grid=grid, occupied=(omap.state == OCCUPIED).reshape(grid.shape))
    dense = np.concatenate([np.linspace(a, b, 50) for a, b in zip(path[:-1], path[1:], strict=True)])
    away = grid.flat(grid.index_of(dense)) != grid.flat(grid.index_of(start))[0]
    assert away.any() and not CollisionChecker(truth, 0.1).colliding(dense[away]).any()
