"""A turn in place sensed as the panorama its frames cover (``sim.pan_panorama``, issue 19 item 1),
and no frame rendered twice at an unchanged pose (item 2)."""

from __future__ import annotations

import copy
import math
from dataclasses import replace

import numpy as np
import pytest

from opal_explore.camera import CameraModel, CylinderSector
from opal_explore.config import Config
from opal_explore.geometry import Pose
from opal_explore.mapping import OccupancyMap
from opal_explore.planning.trajectory import Trajectory, pan_trajectory
from opal_explore.sensing import render_depth
from opal_explore.sim import mission as mission_mod
from opal_explore.sim.mission import Mission
from opal_explore.sim.sensor import TurnSensor, render_into_map, turn_weight
from opal_explore.strategies.registry import make_strategy
from opal_explore.world.starts import sample_starts, scene_starts

CFG = Config()


def pan_poses(xyz, yaw0: float) -> list[Pose]:
    """The frames of a pan from ``xyz`` on the mission's motion clock (one every 1 / rate s)."""
    traj = pan_trajectory(xyz, yaw0, CFG.vehicle, CFG.planner.traj_dt_s)
    dt = 1.0 / CFG.camera.rate_hz
    return [Pose.from_xyz(*traj.sample(t)) for t in np.arange(dt, traj.duration + 1e-9, dt)]


def turn_sensor(cam: CameraModel) -> TurnSensor:
    return TurnSensor(cam, CFG.sim.panorama_col_oversample, CFG.sim.panorama_row_oversample,
                      turn_weight(cam, CFG.vehicle.yaw_rate_max_dps, CFG.camera.rate_hz))


def test_a_weighted_update_is_that_many_updates(office_small):
    """An update of weight w moves the log-odds as w frames in a row do (clamped once: they all
    move the same way); the states and the known voxels are the same."""
    cam = CameraModel(CFG.camera)
    p = scene_starts(office_small, n=1, seed=0)[0]
    pose = Pose.from_xyz(p, 0.7)
    depth = render_depth(office_small, cam, pose)
    once, six = OccupancyMap(office_small.grid, CFG.map), OccupancyMap(office_small.grid, CFG.map)
    once.set_update_weight(6.0)
    once.integrate(cam, pose, depth)
    once.set_update_weight(1.0)
    for _ in range(6):
        six.integrate(cam, pose, depth)
    assert np.array_equal(once.state, six.state) and np.array_equal(once.blocked, six.blocked)
    assert np.allclose(once.logodds, six.logodds, rtol=0, atol=1e-6)
    assert (once.logodds == np.float32(once.l_min)).sum() > 1000  # six misses: the free ones saturate
    assert turn_weight(cam, 90.0, 10.0) == pytest.approx(9.96, abs=0.01)  # a pan's frames see an azimuth ten times


def test_the_cylinder_sees_as_high_and_as_low_as_the_frames():
    cam = CameraModel(CFG.camera)
    v_img = -cam.ray_dirs.reshape(cam.height_px, cam.width_px, 3)[:, 0, 2]  # the image's rows' v
    assert np.allclose(cam.panorama_rows(1), v_img, rtol=0, atol=1e-15)
    rows2 = cam.panorama_rows(2)
    assert len(rows2) == 2 * cam.height_px - 1 and np.allclose(rows2[::2], v_img, rtol=0, atol=1e-15)
    step = cam.panorama_step_rad(3)
    assert round(2 * math.pi / step) * step == pytest.approx(2 * math.pi, abs=1e-12)
    assert step <= 2 * math.atan(math.tan(math.radians(CFG.camera.hfov_deg) / 2) / cam.width_px) / 3
    sec = CylinderSector(cam, 40, step, 2)
    d = sec.unit_dirs.reshape(sec.height_px, sec.width_px, 3)
    bearings = np.arctan2(d[0, :, 1], d[0, :, 0])
    assert np.allclose(np.diff(bearings), step) and bearings[0] == pytest.approx(-bearings[-1])
    assert (sec.column_slope_step > 0).all()  # every column is swept, none walked ray by ray
    with pytest.raises(ValueError):
        CylinderSector(cam, int(math.pi / step) + 1, step, 2)  # wider than 90 degrees


def test_a_sector_renders_and_integrates_as_a_frame_does(office_small):
    """The fused sweep of a sector gives the map update of its depth integrated on its own: the
    map's free and occupied rules are the frames'."""
    cam = CameraModel(CFG.camera)
    sec = CylinderSector(cam, 60, cam.panorama_step_rad(3), 2)
    p = scene_starts(office_small, n=3, seed=0)[1]
    a, b = OccupancyMap(office_small.grid, CFG.map), OccupancyMap(office_small.grid, CFG.map)
    for yaw in (0.3, 1.2, 2.9):
        pose = Pose.from_xyz(p, yaw)
        depth, ua = render_into_map(office_small, sec, pose, a)
        assert np.array_equal(depth, render_depth(office_small, sec, pose))
        ub = b.integrate(sec, pose, depth)
        assert np.array_equal(np.sort(ua.newly_known), np.sort(ub.newly_known))
    assert (depth > 0).any()
    assert np.array_equal(a.logodds, b.logodds) and np.array_equal(a.state, b.state)


def test_a_turn_casts_its_circle_once(office_small):
    cam = CameraModel(CFG.camera)
    ts = turn_sensor(cam)
    p = scene_starts(office_small, n=1, seed=0)[0]
    omap = OccupancyMap(office_small.grid, CFG.map)
    poses = pan_poses(p, 0.3)
    first = ts.sense(office_small, poses[0], omap)
    assert first is not None and first.box_lo is not None
    for q in poses[1:]:
        assert ts.sense(office_small, q, omap) is not None
    rows = len(cam.panorama_rows(CFG.sim.panorama_row_oversample))
    assert ts.rays_cast == ts.n_full * rows  # the whole circle, each column once
    again = ts.sense(office_small, poses[5], omap)  # the turn covered everything already
    assert again is not None and again.box_lo is None and ts.rays_cast == ts.n_full * rows
    assert ts.sense(office_small, Pose(p[0] + 0.05, p[1], p[2], 0.0), omap) is None  # not in place
    ts.reset()
    assert ts.sense(office_small, Pose(p[0] + 0.05, p[1], p[2], 0.0), omap) is not None


def approach_then_pan(scene, xyz, cam):
    """The map a mission holds when it pans at ``xyz``: the take-off sphere 2 m back along a free
    line, 20 frames flown along it facing ahead; and the yaw of that line."""
    occ = scene.occupied
    for ang in np.arange(0.0, 2.0 * math.pi, math.pi / 4.0):
        d = np.array([math.cos(ang), math.sin(ang), 0.0])
        pts = [xyz - d * s + o for s in np.arange(0.0, 2.05, 0.05)
               for o in (np.zeros(3), *(0.35 * e for e in np.vstack([np.eye(3), -np.eye(3)])))]
        idx = scene.grid.index_of(np.asarray(pts))
        if scene.grid.in_range(idx).all() and not occ[tuple(idx.T)].any():
            break
    else:
        return None
    base = OccupancyMap(scene.grid, CFG.map)
    base.mark_free_sphere(xyz - 2.0 * d, CFG.map.start_free_radius_m)
    for s in np.linspace(2.0, 0.0, 21):
        render_into_map(scene, cam, Pose.from_xyz(xyz - d * s, float(ang)), base)
    return base, float(ang)


def test_the_panorama_knows_the_frames_map(office_small):
    """At six positions of office-small, a pan after an approach (as in a mission). The frames'
    known voxels are not a fixed target: the same frames taken 4.5 degrees later change
    0.05-0.18 % of them (shadow edges, walls at grazing incidence: a ray set turned a little
    sees past an edge or hits a wall voxel, or not). The panorama's differ by 0.14-0.47 % (it
    knows 0.04-0.35 % fewer: its rays are regular, the frames' union denser in azimuth), so
    it is held to within 3.5 times that spread, 0.6 % of the voxels, and 0.5 % fewer or more.
    The issue's 0.1 % is not met pan by pan (docs/decisions.md, "A pan senses its panorama")."""
    cam = CameraModel(CFG.camera)
    ts = turn_sensor(cam)
    checked = 0
    for xyz in sample_starts(office_small, 8, seed=3, clearance_m=CFG.map.clearance_m):
        got = approach_then_pan(office_small, xyz, cam)
        if got is None:
            continue
        base, yaw = got
        poses = pan_poses(xyz, yaw)
        frames, pano, later = copy.deepcopy(base), copy.deepcopy(base), copy.deepcopy(base)
        for q in poses:
            render_into_map(office_small, cam, q, frames)
            render_into_map(office_small, cam, Pose(q.x, q.y, q.z, q.yaw + math.radians(4.5)), later)
        ts.reset()
        for q in poses:
            ts.sense(office_small, q, pano)
        ka, kb, kc = frames.state != 0, pano.state != 0, later.state != 0
        n = int(ka.sum())
        assert n > int((base.state != 0).sum()) + 10000  # the pan saw much that the approach did not
        assert abs(int(kb.sum()) - n) <= 0.005 * n
        differ, spread = int((ka != kb).sum()), int((ka != kc).sum())
        assert differ <= 0.006 * n and differ <= 3.5 * spread
        both = ka & kb  # weighted, the log-odds end where the frames' do
        assert np.median(np.abs(frames.logodds[both] - pano.logodds[both])) == 0.0
        assert (frames.state[both] != pano.state[both]).sum() <= 0.001 * n
        checked += 1
    assert checked >= 5


class _Hover:
    """A strategy that decides to stay where it is (a target at its own pose), then finishes."""

    name = "hover"
    wants_rgb = False
    wants_depth = False

    def __init__(self, times: int):
        self.left = times
        self.inner = make_strategy("opal-nfp@10")

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def decide(self, belief):
        from opal_explore.belief import Decision, Target
        if self.left == 0:
            return Decision(action="finish", reason="done")
        self.left -= 1
        p = belief.pose
        return Decision(action="go", target=Target(kind="relay", position=p.xyz, yaw=p.yaw))


def counting(monkeypatch) -> list[int]:
    calls = [0]
    real = mission_mod.render_into_map

    def counted(*args, **kwargs):
        calls[0] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(mission_mod, "render_into_map", counted)
    return calls


class _NoSkip(Mission):
    """The mission as it was: every frame rendered, at an unchanged pose too."""

    def _frame(self, pose, state, turn=None):
        self._sensed = None
        super()._frame(pose, state, turn)


def held(pose: Pose, duration_s: float) -> Trajectory:
    """A trajectory that holds ``pose`` (no motion, no turn) for ``duration_s``."""
    t = np.arange(0.0, duration_s + 1e-9, CFG.planner.traj_dt_s)
    n = len(t)
    return Trajectory(t=t, pos=np.repeat(pose.xyz[None, :], n, axis=0), vel=np.zeros((n, 3)),
                      acc=np.zeros((n, 3)), yaw=np.full(n, pose.yaw), yaw_rate=np.zeros(n))


def test_no_frame_is_rendered_twice_at_an_unchanged_pose(office_small, monkeypatch):
    calls = counting(monkeypatch)
    start = scene_starts(office_small, n=1, seed=0)[0]
    # waiting for decisions at rest: five decisions to stay, then finish (after one look-around
    # turn: frontiers are left): the take-off frame and the turn's, none while hovering
    m = Mission(scene=office_small, cfg=CFG, strategy=_Hover(5), start_xyz=start)
    r = m.run()
    met = r.metrics.to_dict()
    assert met["decision_epochs"] == 7 and met["look_arounds"] == 1 and met["time_compute_s"] > 0
    assert calls[0] == met["frames"] == 1 + 50 and met["frames_unchanged"] == 0
    # a held pose on the motion clock: its frames are counted, not rendered again; the map knows
    # the same voxels as with every frame rendered (the log-odds do not: repeated frames push
    # them to saturation)
    maps = []
    for cls in (Mission, _NoSkip):
        calls[0] = 0
        m = cls(scene=office_small, cfg=CFG, strategy=make_strategy("opal-nfp@10"), start_xyz=start)
        m._frame(m.pose, "execute")
        m._fly(held(m.pose, 1.0), "execute")
        go = pan_trajectory(m.pose.xyz, m.pose.yaw, CFG.vehicle, CFG.planner.traj_dt_s, angle_rad=1.0)
        m._fly(go, "execute")
        m._fly(held(m.pose, 0.5), "execute")
        maps.append((calls[0], m.counts["frames"], m.counts["frames_unchanged"], m.omap))
    (n_skip, frames, unchanged, a), (n_all, frames_all, unchanged_all, b) = maps
    assert frames == frames_all and unchanged_all == 0
    assert unchanged >= 10 and n_skip == n_all - unchanged
    assert np.array_equal(a.state != 0, b.state != 0)
    assert not np.array_equal(a.logodds, b.logodds)


def test_a_panorama_mission_keeps_its_frames_and_their_records(office_small, monkeypatch):
    """With ``sim.pan_panorama``: every pan still ticks its frames (trajectory, curve, the
    observer's depth frames of the camera's size), no pan frame renders a camera frame, and the
    map is the one the panorama senses."""
    calls = counting(monkeypatch)
    cfg = replace(CFG, sim=replace(CFG.sim, pan_panorama=True, max_decisions=6))
    seen = []

    class Observer:
        def frame(self, mission, pose, state, depth):
            seen.append((state, depth.shape))

        def pan(self, mission, xyz):
            """Pans are seen through their frames here."""

        def decision(self, mission, record, traj):
            """Decisions are not watched here."""

    start = scene_starts(office_small, n=1, seed=0)[0]
    m = Mission(scene=office_small, cfg=cfg, strategy=make_strategy("opal-nfp@10"), start_xyz=start,
                observer=Observer())
    r = m.run()
    met = r.metrics.to_dict()
    pans = int((r.trajectory[:, 5] == mission_mod.STATE_CODES["pan"]).sum())
    assert met["pans"] >= 1 and pans >= 45 * met["pans"]
    assert len(seen) == met["frames"] == len(r.curve) and all(s == (120, 160) for _, s in seen)
    assert calls[0] == met["frames"] - pans - met["frames_unchanged"]  # the turns cast their panorama
    assert met["rays_cast"] == calls[0] * 160 * 120 + m._turn.rays_cast
    rows = len(m.camera.panorama_rows(cfg.sim.panorama_row_oversample))
    assert m._turn.rays_cast == met["pans"] * m._turn.n_full * rows
