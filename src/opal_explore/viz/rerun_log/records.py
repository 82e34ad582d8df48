"""What one frame, pan or decision sends to rerun: poses and coverage in columns, pans, the
decision record with r_v, its frontiers, V and the choice, viewpoints, depth frames, the camera,
the ground truth and the decision's map slab (shared by the live logger and the replay)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from opal_explore.viz.rerun_log.entities import (
    CAMERA,
    CANDIDATES,
    CHOSEN,
    COVERAGE,
    DECISION_FRONTIERS,
    DECISIONS,
    DRONE,
    FREE_STATE,
    OCCUPIED_STATE,
    PANS,
    PLAN,
    PLAN_RGB,
    SCENE,
    SIM_TIME,
    TRAVELLED,
    VICINITY,
    VIEWPOINTS,
    id_colors,
)
from opal_explore.viz.rerun_log.stream import require_rerun

if TYPE_CHECKING:
    from opal_explore.grid import GridSpec


def log_viewpoints(rec, ids, positions) -> None:
    """Each active frontier's best viewpoint, in its cluster's colour, labelled with its id."""
    rr = require_rerun()
    xyz = np.asarray(positions, dtype=np.float32).reshape(-1, 3)
    ids = np.asarray(ids, dtype=np.int64)
    rec.log(VIEWPOINTS, rr.Points3D(xyz, colors=id_colors(ids), radii=np.float32(0.06),
                                    labels=[str(i) for i in ids] if len(ids) <= 40 else None))


def log_ground_truth(rec, grid: GridSpec, occupied: np.ndarray) -> None:
    rr = require_rerun()
    xyz = grid.center_of(grid.unflat(np.flatnonzero(np.asarray(occupied).ravel()))).astype(np.float32)
    rec.log(SCENE, rr.Points3D(xyz, colors=[(150, 150, 150)], radii=np.float32(0.3 * grid.resolution)),
            static=True)


def send_poses(rec, rows: np.ndarray) -> None:
    """Drone poses and coverage of many frames in one columnar send (a Transform3D logged per
    frame costs about 2 ms): ``rows`` (N, 7) t_s, travelled_m, x, y, z, yaw, coverage_pct."""
    rr = require_rerun()
    rows = np.asarray(rows, dtype=np.float64).reshape(-1, 7)
    if not len(rows):
        return
    times = [rr.TimeColumn(SIM_TIME, duration=rows[:, 0]),
             rr.TimeColumn(TRAVELLED, sequence=np.round(100.0 * rows[:, 1]).astype(np.int64))]
    half = 0.5 * rows[:, 5]
    zero = np.zeros(len(rows))
    quat = np.stack([zero, zero, np.sin(half), np.cos(half)], axis=1).astype(np.float32)
    rec.send_columns(DRONE, indexes=times,
                     columns=rr.Transform3D.columns(translation=rows[:, 2:5].astype(np.float32), quaternion=quat))
    rec.send_columns(COVERAGE, indexes=times, columns=rr.Scalars.columns(scalars=rows[:, 6]))


def log_pans(rec, xyz: np.ndarray) -> None:
    rr = require_rerun()
    rec.log(PANS, rr.Points3D(np.asarray(xyz, dtype=np.float32).reshape(-1, 3), colors=[(255, 200, 0)],
                              radii=np.float32(0.12), labels=None))


def decision_text(record: dict[str, Any]) -> str:
    """One line a researcher reads in the decision log: trigger, gate, |V|, the choice and its cost."""
    costs = {f.get("id"): f.get("cost") for f in record.get("frontiers") or []}
    chosen = record.get("chosen_id")
    v = record.get("vicinity_ids")
    parts = [f"t={record.get('t', 0):.1f}s", f"[{record.get('trigger', '')}]",
             str(record.get("action") or record.get("gate") or "")]
    if v is not None:
        parts.append(f"|V|={len(v)} {v[:8]}".replace("]", ", ...]" if len(v) > 8 else "]"))
    if record.get("pan"):
        parts.append("after pan")
    if chosen is not None:
        c = costs.get(chosen)
        parts.append(f"-> frontier {chosen}" + (f" (cost {c:.2f})" if c is not None else ""))
    if record.get("recovery_to"):
        parts.append(f"recovery to {record['recovery_to']}")
    if record.get("validation") == "failed":
        parts.append("validation failed")
    return " ".join(p for p in parts if p)


def log_decision(rec, record: dict[str, Any], plan: np.ndarray | None = None) -> None:
    """A decision record (the decisions.jsonl entry): the text event, r_v around the decision
    pose, every frontier the record lists (a_f, coloured by cluster id), the candidate set V
    (labelled id: cost), the chosen frontier and its viewpoint, the planned path (the record's
    waypoints, else ``plan``)."""
    rr = require_rerun()
    level = "WARN" if record.get("validation") == "failed" or record.get("recovery_to") else "INFO"
    rec.log(DECISIONS, rr.TextLog(decision_text(record), level=level))
    pose = np.asarray(record.get("pose", [0, 0, 0])[:3], dtype=np.float32)
    r_v = record.get("r_v")
    if r_v is not None:
        rec.log(VICINITY, rr.Ellipsoids3D(centers=[pose], half_sizes=[[r_v, r_v, r_v]],
                                          colors=[(80, 160, 255, 70)], line_radii=np.float32(0.005),
                                          fill_mode="majorwireframe", labels=[f"r_v = {r_v:g} m"]))
    else:
        rec.log(VICINITY, rr.Clear(recursive=False))
    fr = {f.get("id"): f for f in record.get("frontiers") or []}
    all_ids = np.asarray(list(fr), dtype=np.int64)
    rec.log(DECISION_FRONTIERS, rr.Points3D(
        np.asarray([fr[i]["average"] for i in fr], dtype=np.float32).reshape(-1, 3),
        colors=id_colors(all_ids), radii=np.float32(0.08), labels=[str(i) for i in all_ids],
        show_labels=False))
    v = [i for i in (record.get("vicinity_ids") or []) if i in fr]
    cand = np.asarray([fr[i]["average"] for i in v], dtype=np.float32).reshape(-1, 3)
    labels = [f"{i}: {fr[i]['cost']:.2f}" if fr[i].get("cost") is not None else str(i) for i in v]
    rec.log(CANDIDATES, rr.Points3D(cand, colors=id_colors(np.asarray(v)), radii=np.float32(0.15), labels=labels))
    chosen = record.get("chosen_id")
    if chosen in fr:
        f = fr[chosen]
        pts = [f["average"]] + ([f["viewpoint"][:3]] if f.get("viewpoint") else [])
        rec.log(CHOSEN, rr.Points3D(np.asarray(pts, dtype=np.float32), colors=[(255, 40, 40)],
                                    radii=np.float32(0.22), labels=[f"chosen {chosen}"] + [""] * (len(pts) - 1)))
    else:
        rec.log(CHOSEN, rr.Clear(recursive=False))
    if record.get("plan") is not None:
        plan = np.asarray(record["plan"], dtype=np.float32).reshape(-1, 3)
    if plan is not None and len(plan) >= 2:
        rec.log(PLAN, rr.LineStrips3D([np.asarray(plan, dtype=np.float32)], colors=[PLAN_RGB],
                                      radii=np.float32(0.03)))


def depth_image(rr, depth: np.ndarray, max_range_m: float):
    """A depth frame as rerun's DepthImage in uint16 millimetres (half the bytes of float32)."""
    mm = np.nan_to_num(np.asarray(depth, dtype=np.float32) * 1000.0, nan=0.0, posinf=0.0)
    return rr.DepthImage(np.clip(mm, 0, 65535).astype(np.uint16), meter=1000.0,
                         depth_range=[0.0, 1000.0 * max_range_m])


def log_pinhole(rec, cam) -> None:
    """The camera's pinhole under the drone (FLU body frame), static."""
    rr = require_rerun()
    fx = 0.5 * cam.width_px / math.tan(math.radians(cam.hfov_deg) / 2)
    fy = 0.5 * cam.height_px / math.tan(math.radians(cam.vfov_deg) / 2)
    rec.log(CAMERA, rr.Pinhole(focal_length=[fx, fy], width=cam.width_px, height=cam.height_px,
                               camera_xyz=rr.ViewCoordinates.FLU, image_plane_distance=0.4), static=True)


def slab_image(grid: GridSpec, state: np.ndarray, z: float, frontier_cells: np.ndarray | None = None,
               frontier_ids: np.ndarray | None = None) -> np.ndarray:
    """uint8 (ny, nx, 3) top-down slab of the belief at height z: unknown grey, free white,
    occupied black, frontier cells in their cluster colour; north (+y) up."""
    nx, ny, nz = grid.shape
    k = int(np.clip(math.floor((z - grid.origin[2]) / grid.resolution), 0, nz - 1))
    s = np.asarray(state).reshape(grid.shape)[:, :, k]
    img = np.full((nx, ny, 3), 150, np.uint8)
    img[s == FREE_STATE] = 240
    img[s == OCCUPIED_STATE] = 20
    if frontier_cells is not None and len(frontier_cells):
        ijk = grid.unflat(frontier_cells)
        on = ijk[:, 2] == k
        img[ijk[on, 0], ijk[on, 1]] = id_colors(frontier_ids[on])
    return np.ascontiguousarray(img.transpose(1, 0, 2)[::-1])
