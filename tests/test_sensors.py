"""Sensors beyond the pinhole camera (``sensor.kind``, issue 20 item 2): the depth camera on a
spinning mount and the 360-degree LiDAR, and their bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from opal_explore.camera import CameraModel, LidarModel
from opal_explore.cli import main
from opal_explore.config import SENSOR_KINDS, Config, make_config
from opal_explore.errors import OpalInputError
from opal_explore.geometry import Pose
from opal_explore.grid import GridSpec
from opal_explore.mapping import OccupancyMap
from opal_explore.mapping.occupancy import OCCUPIED, UNKNOWN
from opal_explore.sim.mission import STATE_CODES, Mission
from opal_explore.sim.sensor import LidarSensor, mount_yaw, render_into_map
from opal_explore.strategies.registry import make_strategy
from opal_explore.world.scene import Scene
from opal_explore.world.starts import scene_starts


def cfg_of(*sets: str) -> Config:
    return make_config(sets=list(sets))


# ---------------------------------------------------------------- the spinning mount


def test_the_mount_s_angle_is_its_rate_times_the_motion_time():
    assert mount_yaw(0.0, 360.0) == 0.0
    assert mount_yaw(0.25, 360.0) == pytest.approx(math.pi / 2, abs=1e-12)
    assert mount_yaw(0.5, 360.0) == pytest.approx(-math.pi, abs=1e-12)  # wrapped into [-pi, pi)
    assert mount_yaw(0.75, 360.0) == pytest.approx(-math.pi / 2, abs=1e-12)
    assert mount_yaw(1.0, 360.0) == pytest.approx(0.0, abs=1e-12)
    assert mount_yaw(0.1, 90.0) == pytest.approx(math.radians(9.0), abs=1e-12)
    assert mount_yaw(3.0, 120.0) == pytest.approx(0.0, abs=1e-12)  # three seconds: one turn


def mission(scene, cfg: Config, method: str = "opal-nfp@10") -> Mission:
    start = scene_starts(scene, n=25, seed=0)[0]
    return Mission(scene=scene, cfg=cfg, strategy=make_strategy(method), start_xyz=np.asarray(start, float),
                   seed=0, start_index=0, method=method)


def test_a_pan_with_the_mount_takes_one_turn_of_it_and_the_body_stays_still(office_small):
    m = mission(office_small, cfg_of("sensor.kind=spinning", "sensor.mount_rate_dps=360"))
    body0 = m.pose
    m._pan()
    assert m.clock.pan_s == pytest.approx(1.0, abs=1e-12) and m.clock.exec_s == 0.0
    assert m.counts["pans"] == 1 and m.counts["frames"] == 10  # a frame every 0.1 s of the turn
    rows = np.asarray(m._traj)
    assert (rows[:, 4] == body0.yaw).all() and (rows[:, 1:4] == body0.xyz).all()  # the body: still
    assert (rows[:, 5] == STATE_CODES["pan"]).all()
    sensed = m._sensed[0]  # the camera looked where the mount had turned it, after 1 s: all round once
    assert sensed.yaw == pytest.approx(body0.yaw + mount_yaw(1.0, 360.0), abs=1e-9)
    slow = mission(office_small, cfg_of("sensor.kind=spinning", "sensor.mount_rate_dps=120"))
    slow._pan()
    assert slow.clock.pan_s == pytest.approx(3.0, abs=1e-12) and slow.counts["frames"] == 30
    cam = mission(office_small, Config())  # the body's own pan: 360 degrees at the yaw limits
    cam._pan()
    assert cam.clock.pan_s == pytest.approx(5.0, abs=1e-9)
    assert np.ptp(np.unwrap(np.asarray(cam._traj)[:, 4])) > math.radians(300)


def test_a_spinning_mission_pans_at_the_mount_s_cost_and_logs_it(office_small):
    m = mission(office_small, cfg_of("sensor.kind=spinning"))
    r = m.run()
    met = r.metrics
    assert met.pans > 0 and met.time_pan_s == pytest.approx(met.pans * 1.0, abs=1e-6)
    assert met.sensor == {"kind": "spinning", "mount_rate_dps": 360.0, "pan_s_each": 1.0,
                          "mount_pans": met.pans, "pans_unneeded": 0, "pan_body_yaw": "still",
                          "rgb": "mount camera", "plans_for": "spinning", "plan_vfov_deg": 73.7,
                          "plan_all_round": True}
    panned = [d for d in r.decisions if d["pan"]]
    assert len(panned) == met.pans and all(d["pan_sweep"]["sensor"] == "spinning" and d["pan_sweep"]["pan_s"] == 1.0
                                           and d["pan_sweep"]["body_yaw"] == "still" for d in panned)
    pan_rows = r.trajectory[r.trajectory[:, 5] == STATE_CODES["pan"]]
    assert len(np.unique(np.round(pan_rows[:, 4], 9))) <= met.pans  # one body yaw a pan
    assert met.coverage_pct >= 95.0 and met.collisions == 0 and met.kernels_compiled_in_mission == 0


# ---------------------------------------------------------------- the LiDAR


def closed_box() -> Scene:
    """A 4 x 4 x 3 m room closed on every side (walls, floor and ceiling one voxel thick)."""
    grid = GridSpec((0.0, 0.0, 0.0), 0.1, (40, 40, 30))
    occ = np.zeros(grid.shape, dtype=bool)
    occ[[0, -1], :, :] = occ[:, [0, -1], :] = occ[:, :, [0, -1]] = True
    return Scene("closed-box", grid, occ, starts=np.array([[2.0, 2.0, 1.5]]))


def wall_sectors(omap: OccupancyMap, scene: Scene, pose: Pose, n: int, state=None) -> np.ndarray:
    """Per azimuth sector of ``360 / n`` degrees (from the pose, counter-clockwise from +x) the
    side-wall voxels (not floor, not ceiling) the map knows (or holds in ``state``)."""
    walls = scene.occupied.copy()
    walls[:, :, [0, -1]] = False
    idx = np.argwhere(walls)
    known = omap.state.reshape(scene.grid.shape)[tuple(idx.T)]
    keep = known != UNKNOWN if state is None else known == state
    c = scene.grid.center_of(idx[keep])
    az = np.arctan2(c[:, 1] - pose.y, c[:, 0] - pose.x) % (2 * math.pi)
    return np.bincount((az // (2 * math.pi / n)).astype(int) % n, minlength=n)


def test_a_lidar_scan_from_the_centre_of_a_closed_box_marks_the_walls_all_round():
    scene, cfg = closed_box(), Config()
    pose = Pose(2.0, 2.0, 1.5, 0.3)
    lidar = LidarSensor(LidarModel(cfg.sensor))
    omap = OccupancyMap(scene.grid, cfg.map)
    depths, upd = lidar.sense(scene, pose, omap)
    assert lidar.rays_cast == 32 * 1024 and [d.shape for d in depths] == [(32, 256)] * 4
    assert all((d > 0).all() for d in depths)  # every beam hits a wall, the floor or the ceiling
    known = wall_sectors(omap, scene, pose, 12)
    assert (known >= 150).all(), known  # every 30-degree sector
    for _ in range(2):  # three scans: a wall voxel hit three times is OCCUPIED (FUEL's model)
        lidar.sense(scene, pose, omap)
    assert (wall_sectors(omap, scene, pose, 12, OCCUPIED) >= 150).all()
    cam = CameraModel(cfg.camera)  # the camera's frame from the same pose sees its 90 degrees only
    cmap = OccupancyMap(scene.grid, cfg.map)
    render_into_map(scene, cam, pose, cmap)
    seen = wall_sectors(cmap, scene, pose, 12)
    centres = (np.arange(12) + 0.5) * math.pi / 6
    off = np.abs((centres - pose.yaw + math.pi) % (2 * math.pi) - math.pi)
    assert (seen[off > math.radians(45 + 15)] == 0).all() and (seen[off < math.radians(30)] > 0).all()
    assert int((seen > 0).sum()) <= 5


def test_the_lidar_s_beams_span_its_vertical_field_in_four_sectors():
    lid = LidarModel(cfg_of("sensor.lidar_beams=16", "sensor.lidar_vfov_deg=30").sensor)  # a VLP-16
    assert lid.n_beams == 16 and np.degrees(lid.elevations_rad[[0, -1]]) == pytest.approx([15.0, -15.0])
    d = lid.sectors[0].unit_dirs.reshape(16, 256, 3)
    el = np.degrees(np.arcsin(d[:, 0, 2]))
    assert el == pytest.approx(np.linspace(15.0, -15.0, 16), abs=1e-9)
    az = np.degrees(np.arctan2(d[0, :, 1], d[0, :, 0]))
    assert az[[0, -1]] == pytest.approx([-45.0 + 360 / 2048, 45.0 - 360 / 2048], abs=1e-9)
    assert all((s.column_slope_step > 0).all() for s in lid.sectors)  # swept, none walked ray by ray
    assert np.degrees(lid.sector_yaws(0.0)) == pytest.approx([0.0, 90.0, 180.0, 270.0])


def test_a_lidar_mission_never_pans_and_logs_the_pan_as_a_no_op(office_small):
    r = mission(office_small, cfg_of("sensor.kind=lidar")).run()
    met = r.metrics
    assert met.pans == 0 and met.time_pan_s == 0.0 and met.look_arounds == 0
    assert not (r.trajectory[:, 5] == STATE_CODES["pan"]).any()
    s = met.strategy
    assert s["pans_asked"] == 0 and s["pans_skipped"] == s["branch_points"] > 0
    branch = [d for d in r.decisions if d.get("pan_sweep", {}).get("sensor") == "lidar"]
    assert len(branch) >= 1 and all(d["pan_sweep"]["pan_s"] == 0.0 and not d["pan"] for d in branch)
    assert met.sensor["kind"] == "lidar" and met.sensor["pan_s_each"] == 0.0 and met.sensor["rgb"] == "body camera"
    # every branch point's pan was the one the LiDAR made unnecessary: OPAL skipped it itself
    assert met.sensor["pans_unneeded"] == s["pans_skipped"] == s["branch_points"]
    assert (met.sensor["model"], met.sensor["plans_for"], met.sensor["plan_vfov_deg"]) == ("os0-32", "lidar", 90.0)
    assert met.rays_cast == (met.frames - met.frames_unchanged) * 32 * 1024  # a scan a frame
    assert met.coverage_pct >= 95.0 and met.collisions == 0 and met.kernels_compiled_in_mission == 0


def test_the_observable_set_follows_the_lidar_s_field():
    from opal_explore.observable import settings_of
    assert settings_of(Config())["vfov_deg"] == 73.7 and settings_of(cfg_of("sensor.kind=spinning"))["vfov_deg"] == 73.7
    lid = settings_of(cfg_of("sensor.kind=lidar", "sensor.lidar_vfov_deg=30", "sensor.lidar_max_range_m=4"))
    assert (lid["vfov_deg"], lid["max_range_m"]) == (30.0, 4.0)


def test_the_camera_s_metrics_name_no_sensor(office_small):
    m = mission(office_small, Config())
    assert m.sensor_kind == "camera" and m._lidar is None
    assert "sensor" not in m._result("x", 0.0).metrics.to_dict()


# ---------------------------------------------------------------- bad input


def test_the_sensor_kinds():
    assert SENSOR_KINDS == ("camera", "spinning", "lidar") and Config().sensor.kind == "camera"


@pytest.mark.parametrize("sets, match", [
    (["sensor.kind=sonar"], r"unknown sensor kind 'sonar' \(choices: camera, spinning, lidar; "
                            r"LiDAR models, sensor.lidar_model: os0-32, os0-128, vlp-16\)"),
    (["sensor.kind=lidar", "sensor.lidar_model=os1-64"],
     r"unknown LiDAR model 'os1-64' \(choices: os0-32, os0-128, vlp-16; sensor kinds: camera, spinning, lidar\)"),
    (["sensor.kind=lidar", "sensor.lidar_beams=0"], "sees nothing"),
    (["sensor.kind=lidar", "sensor.lidar_vfov_deg=0"], "sees nothing"),
    (["sensor.kind=lidar", "sensor.lidar_max_range_m=0"], "sees nothing"),
    (["sensor.kind=lidar", "sensor.lidar_max_range_m=-1"], "sees nothing"),
    (["sensor.kind=lidar", "sensor.lidar_columns=6"], "sees nothing"),
    (["sensor.kind=spinning", "sensor.mount_rate_dps=0"], "mount_rate_dps must be a positive number"),
])
def test_a_sensor_that_does_not_exist_or_sees_nothing_is_refused(sets, match):
    with pytest.raises(OpalInputError, match=match):
        make_config(sets=sets)


@pytest.mark.parametrize("item", ["sensor.kind=sonar", "sensor.lidar_beams=0", "sensor.lidar_vfov_deg=0",
                                  "sensor.lidar_max_range_m=0", "sensor.lidar_model=hdl-64"])
def test_a_bad_sensor_on_the_command_line_is_one_line_and_exit_2(tmp_path, capsys, item):
    out = tmp_path / "run"
    code = main(["explore", "--scene", "office-small", "--set", "sensor.kind=lidar", "--set", item,
                 "--out", str(out), "--quiet"])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln]
    assert code == 2 and len(err) == 1 and err[0].startswith("opal: error:")
    if "sonar" in item or "model" in item:
        assert "camera, spinning, lidar" in err[0] and "os0-32, os0-128, vlp-16" in err[0]
    else:
        assert "sees nothing" in err[0]
    assert not out.exists()


def test_a_named_lidar_sets_its_numbers_beneath_the_explicit_ones(tmp_path):
    assert Config().sensor.lidar_model == "os0-32" and cfg_of().sensor.lidar_beams == 32
    s = cfg_of("sensor.kind=lidar", "sensor.lidar_model=os0-128").sensor
    assert (s.lidar_beams, s.lidar_vfov_deg, s.lidar_columns, s.lidar_rate_hz, s.lidar_max_range_m) == \
        (128, 90.0, 1024, 10.0, 5.0)
    v = cfg_of("sensor.kind=lidar", "sensor.lidar_model=vlp-16").sensor
    assert (v.lidar_beams, v.lidar_vfov_deg, v.lidar_columns) == (16, 30.0, 1800)
    own = cfg_of("sensor.kind=lidar", "sensor.lidar_model=os0-128", "sensor.lidar_max_range_m=8",
                 "sensor.lidar_beams=64").sensor  # explicit settings win over the model's
    assert (own.lidar_beams, own.lidar_vfov_deg, own.lidar_max_range_m) == (64, 90.0, 8.0)
    yml = tmp_path / "c.yaml"
    yml.write_text("sensor: {kind: lidar, lidar_model: os0-128}\n")
    assert make_config(yaml_path=yml).sensor.lidar_beams == 128
    assert make_config(yaml_path=yml, sets=["sensor.lidar_model=os0-32"]).sensor.lidar_beams == 32
    assert LidarModel(s).n_beams == 128


# ---------------------------------------------------------------- RGB for the model selectors


class FrameCountingSelector:
    """Wants the pan frames; records the yaws it got at each branch point, chooses the lowest cost."""

    name = "frame-counter"
    wants_pan_frames = True
    seen: list[dict] = []

    def select(self, candidates, context):
        from opal_explore.decision.selectors import Selection

        FrameCountingSelector.seen.append({"yaws": [f.yaw for f in context.pan_frames],
                                           "shapes": [f.image.shape for f in context.pan_frames],
                                           "pose_yaw": context.belief.pose.yaw})
        return Selection(candidates[0].id)


def _frames_mission(scene, *sets):
    from opal_explore.strategies.opal import OpalStrategy

    FrameCountingSelector.seen = []
    cfg = cfg_of(*sets, "sim.max_decisions=14")
    strategy = OpalStrategy(10.0, pan=True, selector=FrameCountingSelector(), name="opal-nfp@10")
    strategy.prepare(cfg)
    start = scene_starts(scene, n=25, seed=0)[0]
    m = Mission(scene=scene, cfg=cfg, strategy=strategy, start_xyz=np.asarray(start, float), seed=0,
                start_index=0, method="opal-nfp@10")
    return m, m.run()


def test_the_spinning_mount_s_camera_gives_the_selectors_frames_at_its_yaws(office_small):
    cfg = cfg_of("sensor.kind=spinning")
    step = math.radians(cfg.opal.pan_rgb_step_deg)
    _, r = _frames_mission(office_small, "sensor.kind=spinning", "opal.pan_policy=in-flight")
    seen = FrameCountingSelector.seen
    assert seen, "no branch point: not a test"
    cam = cfg.camera
    for s in seen:  # no pan in flight, yet a full turn of the mount's frames, 30 degrees apart
        assert len(s["yaws"]) == round(2 * math.pi / step) == 12
        assert all(sh == (cam.rgb_height_px, cam.rgb_width_px, 3) for sh in s["shapes"])
        d = np.diff(s["yaws"])
        assert d == pytest.approx(np.full(11, step), abs=1e-12)
        # the first looks where the mount has turned the camera, not along the body's yaw
    offs = [math.remainder(s["yaws"][0] - s["pose_yaw"], 2 * math.pi) for s in seen]
    assert np.ptp(offs) > step  # the mount's angle varies between decisions
    assert r.metrics.sensor["pans_unneeded"] == r.metrics.strategy["pans_skipped"] > 0


def test_a_full_pan_with_the_mount_gives_frames_at_the_mount_s_yaws(office_small):
    m = mission(office_small, cfg_of("sensor.kind=spinning"))
    m.strategy.wants_rgb = True
    yaw0 = m.pose.yaw + mount_yaw(m.clock.motion_s, 360.0)
    m._pan()
    step = math.radians(m.cfg.opal.pan_rgb_step_deg)
    ys = [f.yaw for f in m._pan_frames]
    assert len(ys) == 12 and ys[0] == pytest.approx(yaw0 + 0.0, abs=1e-9)  # a whole turn: back where it started
    assert np.diff(ys) == pytest.approx(np.full(11, step), abs=1e-12)


def test_a_lidar_s_body_camera_gives_the_selectors_its_forward_frame(office_small):
    m, _ = _frames_mission(office_small, "sensor.kind=lidar")
    seen = FrameCountingSelector.seen
    assert seen and all(len(s["yaws"]) == 1 and s["yaws"][0] == s["pose_yaw"] for s in seen)
    assert m.cfg.sensor.lidar_body_camera


def test_a_selector_reading_frames_cannot_fly_a_lidar_without_a_camera(office_small, tmp_path, capsys):
    from opal_explore.strategies.opal import OpalStrategy

    cfg = cfg_of("sensor.kind=lidar", "sensor.lidar_body_camera=false")
    with pytest.raises(OpalInputError, match="reads RGB frames, but sensor.kind=lidar with "
                                              "sensor.lidar_body_camera=false carries no camera"):
        OpalStrategy(10.0, pan=True, selector=FrameCountingSelector(), name="opal-nfp@10").prepare(cfg)
    with pytest.raises(OpalInputError, match="carries no camera"):
        start = scene_starts(office_small, n=25, seed=0)[0]
        Mission(scene=office_small, cfg=cfg, strategy=OpalStrategy(10.0, pan=True, selector=FrameCountingSelector()),
                start_xyz=np.asarray(start, float), seed=0, start_index=0)
    mission(office_small, cfg)  # a method that reads no frames flies it
