"""The observable set from the camera's reach (observable.py), its cache, and its CLI."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from opal_explore import observable as ob
from opal_explore.cli import main
from opal_explore.config import Config, ObservableConfig
from opal_explore.errors import OpalInputError
from opal_explore.world import load_scene
from opal_explore.world.scene import Scene
from shared_scenes import closet_room

pytestmark = pytest.mark.usefixtures("own_cache")


def reference_reachable(scene: Scene, cfg: Config, start) -> np.ndarray:
    """Free voxels whose clearance ball holds no occupied voxel, in the flight band, 26-connected
    to the start's voxel: computed with scipy, independently of the planner."""
    r = cfg.map.clearance_m / scene.grid.resolution
    edt = ndimage.distance_transform_edt(~scene.occupied)
    ok = edt > r + 1e-9
    lo = math.ceil(r - 0.5 - 1e-9)
    band = np.zeros_like(ok)
    band[lo:-lo, lo:-lo, lo:-lo] = True
    labels, _ = ndimage.label(ok & band, structure=np.ones((3, 3, 3), bool))
    s = tuple(scene.grid.index_of(start)[0])
    return labels == labels[s]


def reference_seen(scene: Scene, poses: np.ndarray, dirs: np.ndarray, range_m: float) -> np.ndarray:
    """Voxels the rays enter before the first occupied one (included) within the range: a plain
    numpy voxel walk of all rays of a pose in lockstep, independent of the kernel."""
    res = scene.grid.resolution
    seen = np.zeros(scene.grid.shape, dtype=bool)
    n = np.asarray(scene.grid.shape)
    step = np.where(dirs > 0, 1, -1)
    with np.errstate(divide="ignore"):
        delta = np.where(dirs != 0, np.abs(1.0 / dirs), np.inf)
    rows = np.arange(len(dirs))
    for p in poses:
        g = p / res
        v = np.tile(np.floor(g).astype(int), (len(dirs), 1))
        tmax = np.where(dirs > 0, v + 1 - g, g - v) * delta
        alive = np.ones(len(dirs), dtype=bool)
        while alive.any():
            vi = v[alive]
            seen[vi[:, 0], vi[:, 1], vi[:, 2]] = True
            alive[alive] = ~scene.occupied[vi[:, 0], vi[:, 1], vi[:, 2]]
            a = np.argmin(tmax, axis=1)
            s = tmax[rows, a]
            tmax[rows, a] += delta[rows, a]
            v[rows, a] += step[rows, a]
            out = (v[rows, a] < 0) | (v[rows, a] >= n[a]) | (s > range_m / res)
            alive &= ~out
    return seen


def test_observable_set_is_what_the_camera_sees_from_reachable_poses():
    scene = closet_room()
    cfg = Config(observable=ObservableConfig(ray_step_deg=6.0))  # a coarse panorama keeps the reference walk short
    obs = ob.compute_observable(scene, cfg, scene.starts[0])
    np.testing.assert_array_equal(obs.reachable, reference_reachable(scene, cfg, scene.starts[0]))
    dirs = ob.panorama_dirs(cfg.camera.vfov_deg, cfg.observable.ray_step_deg)
    expected = reference_seen(scene, obs.positions, dirs, cfg.camera.max_range_m)
    np.testing.assert_array_equal(obs.mask, expected)
    # the closet is reachable and seen; the space beyond the slot is neither reachable nor whole
    closet, beyond = (slice(51, 65), slice(1, 39), slice(1, 24)), (slice(66, 79), slice(1, 39), slice(1, 24))
    assert obs.reachable[closet].any() and not obs.reachable[beyond].any()
    assert obs.mask[closet][~scene.occupied[closet]].mean() > 0.97
    seen_beyond = obs.mask[beyond].sum()
    assert 0 < seen_beyond < 0.5 * (~scene.occupied[beyond]).sum()
    # the old flood leaked through the slot and counted all of it
    old = ob.flood_observable_set(scene)
    assert old[beyond].all()
    assert obs.count < old.sum()


def test_observable_set_is_cached_per_component_and_recomputed_for_another_version(monkeypatch):
    scene = closet_room()
    cfg = Config()
    first = ob.compute_observable(scene, cfg, scene.starts[0])
    assert not first.from_cache and first.path is not None and first.path.is_file()
    fresh = closet_room()  # a new scene object: no memo, reads the file
    again = ob.compute_observable(fresh, cfg, np.array([5.8, 2.0, 1.0]))  # the closet: same component
    assert again.from_cache and again.count == first.count
    np.testing.assert_array_equal(again.mask, first.mask)
    monkeypatch.setattr(ob, "VERSION", ob.VERSION + 1)  # a newer definition: the old file is not reused
    newer = ob.compute_observable(closet_room(), cfg, scene.starts[0])
    assert not newer.from_cache and newer.version == ob.VERSION


def test_a_boxed_in_start_is_one_clear_error():
    scene = closet_room()
    occ = scene.occupied.copy()
    occ[16:24, 16:24, 8:16] = True
    occ[17:23, 17:23, 9:15] = False  # a sealed 0.6 m cell around the start: no pose keeps 0.3 m
    boxed = Scene("boxed", scene.grid, occ, starts=np.array([[2.0, 2.0, 1.2]]))
    with pytest.raises(OpalInputError, match="boxed in"):
        ob.compute_observable(boxed, Config(), boxed.starts[0])


def test_closed_scene_count_stays_with_the_flood():
    scene = load_scene("office-small")
    new = ob.observable_set(scene, Config(), scene.starts[0])
    old = ob.flood_observable_set(scene)
    assert abs(int(new.sum()) - int(old.sum())) <= 0.01 * old.sum()
    assert not (new & ~old).any()


def test_leaky_tunnel_flood_counts_the_whole_box_camera_reach_does_not():
    scene = load_scene("leaky-tunnel")
    old = ob.flood_observable_set(scene)
    new = ob.observable_set(scene, Config(), scene.starts[0])
    free = ~scene.occupied
    assert old[free].mean() > 0.99  # the flood leaked through the ceiling's holes
    assert new.sum() < 0.6 * old.sum()


def test_leaky_tunnel_wall_cracks_are_5_to_10_cm_and_each_leaks_a_6_connected_flood():
    """Every crack of the cloud (a 5-10 cm cut) empties one voxel column of the scene, floor to
    ceiling, and below the ceiling (no ceiling hole involved) the tunnel's free space runs
    6-connected through each crack into the margin outside the walls."""
    from opal_explore.world.tunnel import N_CRACKS, leaky_tunnel_cloud

    cloud = leaky_tunnel_cloud(0)
    assert len(cloud.cracks) == N_CRACKS
    assert ((cloud.crack_widths >= 0.05) & (cloud.crack_widths <= 0.10)).all()
    scene = load_scene("leaky-tunnel")
    g = scene.grid
    top = int(g.index_of(np.array([[0.0, 0.0, 2.05]]))[0][2])  # the last free layer (the ceiling at 2.2 m, on a voxel face, marks both)
    below = ~scene.occupied[:, :, : top + 1]
    labels, _ = ndimage.label(below, structure=ndimage.generate_binary_structure(3, 1))
    tunnel = labels[tuple(g.index_of(scene.starts[:1])[0])]
    margin = labels[tuple(g.index_of(np.array([[-0.3, 4.6, 1.1]]))[0])]  # west of the tunnels
    assert tunnel > 0 and margin == tunnel
    for x, y in cloud.cracks:
        i, j, _ = g.index_of(np.array([[x, y, 1.1]]))[0]
        assert below[i, j, 1:top + 1].all()  # the voxel column of the crack, floor to ceiling
        sides = [labels[a, b, 10] for a, b in ((i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1)) if below[a, b, 10]]
        assert len(sides) >= 2 and all(lab == tunnel for lab in sides)
    # without the cracks the margin stays apart below the ceiling: the cracks are the leak
    plugged = below.copy()
    for x, y in cloud.cracks:
        i, j, _ = g.index_of(np.array([[x, y, 1.1]]))[0]
        plugged[i, j, :] = False
    lab2, _ = ndimage.label(plugged, structure=ndimage.generate_binary_structure(3, 1))
    assert lab2[tuple(g.index_of(scene.starts[:1])[0])] != lab2[tuple(g.index_of(np.array([[-0.3, 4.6, 1.1]]))[0])]


def test_scenes_observable_cli_prints_and_draws(tmp_path, capsys):
    assert main(["scenes", "observable", "office-small"]) == 0
    out = capsys.readouterr().out
    assert "observable voxels" in out and "camera-reach v1" in out and "poses" in out
    png = [line.split()[-1] for line in out.splitlines() if line.strip().startswith("picture")]
    assert png and png[0].endswith(".png")
    assert open(png[0], "rb").read(8) == b"\x89PNG\r\n\x1a\n"
    assert main(["scenes", "observable", "office-small"]) == 0
    assert "from the cache" in capsys.readouterr().out
    assert main(["scenes", "observable", "no-such-scene"]) == 2
