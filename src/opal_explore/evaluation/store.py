"""The result store of a sweep: resumable, extendable, and never half-written.

    OUT/sweep.json                     the sweep definition: settings, scenes (ground-truth digest
                                       and the 25 starts of each), methods, runs, report settings
    OUT/runs/<scene>/<method>/<run>/   one run folder (as ``opal explore`` writes it), or, for a
                                       failed run, a folder holding only error.json
    OUT/results.csv                    one row per finished or failed run: every field of
                                       metrics.json plus run, status, auc_pct_m, d_max_m,
                                       time_elapsed_minus_pan_s and error

The run folders are the truth; results.csv is derived from them and rewritten as runs finish.
Run folders appear in one rename (``io.RunFolder``), so a run killed in flight leaves only a
hidden stage, removed on resume, and the run is rerun. Everything is checked before anything
is written: a corrupt file or a sweep definition that differs from the stored one is an
OpalInputError and the folder is left as it was.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import shutil
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from opal_explore.config import Config
from opal_explore.errors import OpalInputError
from opal_explore.evaluation.experiments import canonical_method
from opal_explore.evaluation.metrics import (
    CurveSummary,
    curve_summary,
    d_max_per_scene,
    explored_volume_m3,
    read_curve,
    volume_rate_m3ps,
)
from opal_explore.io import RunFolder, atomic_write_json, check_writable, to_jsonable, write_csv
from opal_explore.world.scene import Scene
from opal_explore.world.starts import N_STARTS  # run r uses start r mod N_STARTS and seed r

FORMAT_VERSION = 1
SWEEP_FILE = "sweep.json"
RESULTS_FILE = "results.csv"
RUNS_DIR = "runs"
ERROR_FILE = "error.json"
LOCK_FILE = ".lock"

# results.csv: these first, then every other metrics.json field (nested ones as a.b), then error.
LEAD_COLUMNS = (
    "scene", "method", "run", "status", "start_index", "start_xyz", "seed",
    "coverage_pct", "distance_m", "d_max_m", "auc_pct_m",
    "time_elapsed_s", "time_exec_s", "time_pan_s", "time_compute_s", "time_elapsed_minus_pan_s",
    "time_onboard_s", "time_planning_s", "time_planning_in_flight_s", "mean_flight_speed_mps",
    "stops_per_100m", "pans", "branch_points", "recoveries", "collisions", "finished_reason", "wall_s",
)
# Columns that depend on the machine's speed (measured wall time), not on the run's seed.
WALL_COLUMNS = ("wall_s", "time_compute_s", "time_elapsed_s", "time_elapsed_minus_pan_s", "time_onboard_s",
                "time_planning_s", "time_planning_in_flight_s", "planning_in_flight_share", "time_redecide_s")
REQUIRED_METRICS = ("distance_m", "coverage_pct", "time_elapsed_s", "time_exec_s", "time_pan_s",
                    "time_compute_s")
STATUSES = ("done", "failed")
WALL_COLUMNS = (*WALL_COLUMNS, "volume_rate_m3ps")  # the explored volume over T_elapsed (holds T_compute)


def run_seed(run: int) -> int:
    return run


def run_start_index(run: int) -> int:
    return run % N_STARTS


def scene_digest(scene: Scene) -> str:
    """SHA-256 of what a run's result depends on in a scene: grid, occupancy, colours, listed starts."""
    h = hashlib.sha256()
    h.update(json.dumps([scene.grid.origin, scene.grid.resolution, scene.grid.shape]).encode())
    h.update(np.packbits(np.ascontiguousarray(scene.occupied, dtype=bool)).tobytes())
    if scene.colors is not None:
        h.update(np.ascontiguousarray(scene.colors).tobytes())
    h.update(np.ascontiguousarray(np.asarray(scene.starts, dtype=np.float64)).tobytes())
    return h.hexdigest()


@dataclass
class SceneEntry:
    """A scene of the sweep: where it came from, what it is, and its start list (stored once)."""

    name: str
    spec: str  # built-in name or absolute file path
    digest: str
    starts: list[list[float]]  # (N_STARTS, 3) world xyz


@dataclass
class SweepDefinition:
    config: dict[str, Any]  # the effective Config, as Config.to_dict()
    scenes: dict[str, SceneEntry]  # by name, in sweep order
    methods: list[str]  # canonical names
    runs: int
    profile: str = Config.profile
    sets: list[str] = field(default_factory=list)
    experiments: list[str] = field(default_factory=list)
    reference: str | None = None
    table: list[str] | None = None
    figures: list[str] | None = None
    left_out: dict[str, str] = field(default_factory=dict)  # methods skipped as missing -> reason

    def to_json(self) -> dict[str, Any]:
        return {"format_version": FORMAT_VERSION, "config": self.config, "profile": self.profile,
                "sets": self.sets, "experiments": self.experiments,
                "scenes": [vars(s) for s in self.scenes.values()], "methods": self.methods,
                "runs": self.runs, "reference": self.reference, "table": self.table,
                "figures": self.figures, "left_out": self.left_out}

    @classmethod
    def from_json(cls, data: Any, where: str) -> SweepDefinition:
        try:
            if data.get("format_version") != FORMAT_VERSION:
                raise ValueError(f"format_version {data.get('format_version')!r}, expected {FORMAT_VERSION}")
            scenes = {}
            for s in data["scenes"]:
                entry = SceneEntry(name=str(s["name"]), spec=str(s["spec"]), digest=str(s["digest"]),
                                   starts=[[float(v) for v in p] for p in s["starts"]])
                if len(entry.starts) != N_STARTS or any(len(p) != 3 for p in entry.starts):
                    raise ValueError(f"scene {entry.name}: expected {N_STARTS} starts of 3 numbers")
                scenes[entry.name] = entry
            runs = data["runs"]
            if not isinstance(runs, int) or runs < 0:
                raise ValueError("runs must be a whole number")
            if not isinstance(data["config"], dict):
                raise ValueError("config must be a mapping")
            return cls(config=data["config"], scenes=scenes, methods=[str(m) for m in data["methods"]],
                       runs=runs, profile=str(data.get("profile", Config.profile)),
                       sets=list(data.get("sets") or []), experiments=list(data.get("experiments") or []),
                       reference=data.get("reference"), table=data.get("table"),
                       figures=data.get("figures"), left_out=dict(data.get("left_out") or {}))
        except (AttributeError, KeyError, TypeError, ValueError) as exc:
            raise OpalInputError(f"{where}: not a sweep definition ({exc}); restore it or choose "
                                 "another output folder") from exc


def _flat(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, Mapping):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


# settings that do not change a run's outcome: a resumed sweep may give them otherwise
NOT_COMPARED = frozenset({"llm.cache_dir"})


def merge_definitions(stored: SweepDefinition | None, new: SweepDefinition, out: Path) -> SweepDefinition:
    """The stored sweep extended by the new request (scenes, methods, runs), or OpalInputError
    when a run would have other settings than the stored ones under the same name."""
    if stored is None:
        return new
    here = _flat(new.config)
    there = _flat(stored.config)
    defaults = _flat(Config().to_dict())
    for key in sorted(set(here) | set(there)):
        if key in NOT_COMPARED:
            continue
        if key not in there and key in defaults and here.get(key) == defaults[key]:
            continue  # a setting newer than the stored sweep, at its default: the same runs
        if here.get(key) != there.get(key):
            raise OpalInputError(
                f"output folder {out} holds a sweep with other settings ({key}: {there.get(key)!r} "
                f"there, {here.get(key)!r} here): choose another --out or the same settings")
    scenes = dict(stored.scenes)
    for name, entry in new.scenes.items():
        old = scenes.get(name)
        if old is None:
            scenes[name] = entry
        elif old.digest != entry.digest:
            raise OpalInputError(
                f"scene {name}: its ground truth differs from the one the sweep in {out} ran on "
                f"({old.spec}): rename the scene or choose another --out")
    methods = list(dict.fromkeys([*stored.methods, *new.methods]))
    left_out = {k: v for k, v in {**stored.left_out, **new.left_out}.items() if k not in methods}
    return SweepDefinition(
        config=stored.config, scenes=scenes, methods=methods, runs=max(stored.runs, new.runs),
        profile=stored.profile, sets=stored.sets,
        experiments=list(dict.fromkeys([*stored.experiments, *new.experiments])),
        reference=new.reference or stored.reference, table=new.table or stored.table,
        figures=new.figures or stored.figures, left_out=left_out)


@dataclass
class RunRecord:
    """One run as the store knows it: finished (metrics + curve summary) or failed (error)."""

    scene: str
    method: str
    run: int
    status: str  # "done" | "failed"
    metrics: dict[str, Any] | None = None
    curve: CurveSummary | None = None
    error: str | None = None

    @property
    def key(self) -> tuple[str, str, int]:
        return (self.scene, self.method, self.run)


class ResultStore:
    """The files of one sweep under ``out``: read, check, lock, write."""

    def __init__(self, out: str | Path) -> None:
        self.out = Path(out)
        self.runs_dir = self.out / RUNS_DIR
        self.sweep_path = self.out / SWEEP_FILE
        self.results_path = self.out / RESULTS_FILE
        self._lock_fd: int | None = None

    # ---- reading and checking (no writes) ----

    def read_definition(self) -> SweepDefinition | None:
        """The stored definition; None for a new or empty folder. OpalInputError when ``out`` is
        a file, a folder of other things, or holds a corrupt sweep.json."""
        if self.out.exists() and not self.out.is_dir():
            raise OpalInputError(f"output folder {self.out} exists and is not a folder")
        if not self.out.is_dir():
            return None
        if not self.sweep_path.exists():
            others = [p.name for p in self.out.iterdir() if p.name != LOCK_FILE]
            if others:
                raise OpalInputError(f"output folder {self.out} holds other files ({others[0]}, ...) "
                                     f"but no {SWEEP_FILE}: choose a new or empty folder")
            return None
        try:
            data = json.loads(self.sweep_path.read_text())
        except OSError as exc:
            raise OpalInputError(f"{self.sweep_path}: {exc.strerror or exc}") from exc
        except ValueError as exc:
            raise OpalInputError(f"{self.sweep_path}: not valid JSON ({exc}); restore it or choose "
                                 "another output folder") from exc
        return SweepDefinition.from_json(data, str(self.sweep_path))

    def check_results_csv(self, definition: SweepDefinition | None) -> None:
        """OpalInputError when results.csv exists but is not a table this store wrote."""
        if not self.results_path.exists():
            return
        read_results_csv(self.results_path, definition)

    def scan(self, definition: SweepDefinition) -> dict[tuple[str, str, int], RunRecord]:
        """Every run folder under runs/, read and checked; hidden stages of killed runs are ignored."""
        records: dict[tuple[str, str, int], RunRecord] = {}
        if not self.runs_dir.is_dir():
            return records
        for scene_dir in sorted(self.runs_dir.iterdir()):
            if scene_dir.name.startswith("."):
                continue
            if scene_dir.name not in definition.scenes or not scene_dir.is_dir():
                raise OpalInputError(f"{scene_dir}: not a scene of the sweep in {self.out} "
                                     f"({', '.join(definition.scenes)}): move it away")
            for method_dir in sorted(scene_dir.iterdir()):
                if method_dir.name.startswith("."):
                    continue
                if method_dir.name not in definition.methods or not method_dir.is_dir():
                    raise OpalInputError(f"{method_dir}: not a method of the sweep in {self.out} "
                                         f"({', '.join(definition.methods)}): move it away")
                for run_dir in method_dir.iterdir():
                    if run_dir.name.startswith("."):
                        continue
                    if not (run_dir.is_dir() and run_dir.name.isdigit()):
                        raise OpalInputError(f"{run_dir}: not a run folder (runs are numbered 0, 1, ...): "
                                             "move it away")
                    rec = self.read_run(scene_dir.name, method_dir.name, int(run_dir.name))
                    records[rec.key] = rec
        return records

    def run_dir(self, scene: str, method: str, run: int) -> Path:
        return self.runs_dir / scene / method / str(run)

    def read_run(self, scene: str, method: str, run: int) -> RunRecord:
        """The record of one run folder, or OpalInputError naming the folder and the problem."""
        folder = self.run_dir(scene, method, run)
        hint = "delete the folder to rerun that run"
        metrics_path = folder / "metrics.json"
        if metrics_path.exists():
            try:
                metrics = json.loads(metrics_path.read_text())
            except (OSError, ValueError) as exc:
                raise OpalInputError(f"run folder {folder}: metrics.json is not readable JSON ({exc}); {hint}") from exc
            if not isinstance(metrics, dict):
                raise OpalInputError(f"run folder {folder}: metrics.json is not a mapping; {hint}")
            missing = [k for k in REQUIRED_METRICS if not _is_number(metrics.get(k))]
            if missing:
                raise OpalInputError(f"run folder {folder}: metrics.json lacks {', '.join(missing)}; {hint}")
            if metrics.get("scene", scene) != scene or canonical_method(str(metrics.get("method", method))) != method:
                raise OpalInputError(f"run folder {folder}: holds a run of {metrics.get('scene')} / "
                                     f"{metrics.get('method')}, not {scene} / {method}; {hint}")
            if "seed" in metrics and metrics["seed"] != run_seed(run):
                raise OpalInputError(f"run folder {folder}: seed {metrics['seed']}, run {run} uses seed "
                                     f"{run_seed(run)}; {hint}")
            try:
                curve = read_curve(folder / "curve.csv")
            except OpalInputError as exc:
                raise OpalInputError(f"run folder {folder}: {exc}; {hint}") from exc
            summary = curve_summary(curve[:, 0], curve[:, 2], float(metrics["distance_m"]))
            return RunRecord(scene, method, run, "done", metrics=metrics, curve=summary)
        error_path = folder / ERROR_FILE
        if error_path.exists():
            try:
                err = json.loads(error_path.read_text())
                message = str(err["error"])
            except (OSError, ValueError, KeyError, TypeError) as exc:
                raise OpalInputError(f"run folder {folder}: {ERROR_FILE} is not readable ({exc}); {hint}") from exc
            return RunRecord(scene, method, run, "failed", error=message)
        raise OpalInputError(f"run folder {folder}: neither metrics.json nor {ERROR_FILE}; {hint}")

    # ---- writing (call lock() first) ----

    def lock(self) -> None:
        """Hold OUT/.lock for the life of this process: one sweep writes a folder at a time."""
        if self._lock_fd is not None:
            return
        check_writable(self.out)
        self.out.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.out / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            import fcntl

            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except ImportError:  # not POSIX: no lock
            pass
        except OSError as exc:
            os.close(fd)
            raise OpalInputError(f"output folder {self.out} is in use by another 'opal bench'") from exc
        self._lock_fd = fd

    def unlock(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    def clean_stale(self) -> int:
        """Remove the hidden stages left by runs killed in flight; returns how many."""
        n = 0
        if not self.runs_dir.is_dir():
            return 0
        for method_dir in self.runs_dir.glob("*/*"):
            for p in method_dir.glob(".*"):
                if ".partial-" in p.name or ".old-" in p.name or p.name.endswith(".tmp"):
                    if p.is_dir():
                        shutil.rmtree(p, ignore_errors=True)
                    else:
                        p.unlink(missing_ok=True)
                    n += 1
        for p in self.out.glob(".*.tmp"):
            p.unlink(missing_ok=True)
        return n

    def write_definition(self, definition: SweepDefinition) -> None:
        atomic_write_json(self.sweep_path, definition.to_json())

    def write_files(self, scene: str, method: str, run: int, files: Mapping[str, bytes]) -> None:
        """A run folder from its files (runs that ran on another machine), in one rename."""
        from opal_explore.io import atomic_write_bytes

        with RunFolder(self.run_dir(scene, method, run)) as stage:
            for rel, data in files.items():
                if Path(rel).is_absolute() or ".." in Path(rel).parts:
                    raise OpalInputError(f"run file {rel!r} lies outside its run folder")
                path = Path(stage) / rel
                path.parent.mkdir(parents=True, exist_ok=True)
                atomic_write_bytes(path, data)

    def write_failure(self, scene: str, method: str, run: int, error: str, kind: str,
                      details: Mapping[str, Any] | None = None) -> RunRecord:
        """Record a failed run as a folder holding error.json (replacing any earlier attempt);
        the hidden stage a killed run left behind goes too."""
        folder = self.run_dir(scene, method, run)
        for p in folder.parent.glob(f".{run}.*"):
            if ".partial-" in p.name or ".old-" in p.name:
                shutil.rmtree(p, ignore_errors=True)
        with RunFolder(self.run_dir(scene, method, run)) as stage:
            atomic_write_json(Path(stage) / ERROR_FILE,
                              {"scene": scene, "method": method, "run": run, "kind": kind, "error": error,
                               **(details or {})})
        return RunRecord(scene, method, run, "failed", error=error)

    def write_results(self, records: Mapping[tuple[str, str, int], RunRecord],
                      definition: SweepDefinition) -> None:
        header, rows = results_table(records, definition)
        write_csv(self.results_path, header, rows)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _cell(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float) and not math.isfinite(v):
        return ""
    if isinstance(v, (list, tuple)):
        return json.dumps(to_jsonable(v))
    return v


def _volume_columns(metrics: Mapping[str, Any], definition: SweepDefinition) -> dict[str, float]:
    """explored_volume_m3 and volume_rate_m3ps of a run (evaluation.metrics): from metrics.json,
    else from its known observable voxels and the sweep's map.resolution_m (runs written before
    the volume was recorded); nothing when the run has no known-voxel count."""
    if "known_observable_voxels" not in metrics:
        return {}
    voxel = metrics.get("voxel_size_m") or definition.config.get("map", {}).get("resolution_m")
    if not voxel:
        return {}
    volume = metrics.get("explored_volume_m3")
    if volume is None:
        volume = explored_volume_m3(metrics["known_observable_voxels"], voxel)
    rate = volume_rate_m3ps(float(volume), float(metrics["time_elapsed_s"]))
    out = {"voxel_size_m": float(voxel), "explored_volume_m3": round(float(volume), 4)}
    if math.isfinite(rate):
        out["volume_rate_m3ps"] = round(rate, 5)
    return out


LEGACY_OBSERVABLE = ("flood6", 0)  # what a metrics.json without observable_set_* was divided by


@dataclass(frozen=True)
class OracleRef:
    """One oracle run as the yardstick: its final coverage, its distance when it first reached
    it (from curve.csv) and its whole distance."""

    coverage_pct: float
    distance_at_final_m: float
    distance_m: float


def oracle_refs(done: Iterable[RunRecord]) -> dict[tuple[str, int | None], list[OracleRef]]:
    """The oracle runs per (scene, start index), and per (scene, None) over all its starts: the
    yardsticks of ``distance_over_oracle`` (the same start when the sweep has it)."""
    out: dict[tuple[str, int | None], list[OracleRef]] = {}
    for r in done:
        if r.method != "oracle" or r.metrics is None or r.curve is None:
            continue
        d = float(r.metrics["distance_m"])
        at = r.curve.distance_at(r.curve.c_final_pct)
        ref = OracleRef(r.curve.c_final_pct, at if math.isfinite(at) else d, d)
        if d > 0:
            out.setdefault((r.scene, run_start_index(r.run)), []).append(ref)
            out.setdefault((r.scene, None), []).append(ref)
    return out


def oracle_columns(rec: RunRecord, refs: list[OracleRef]) -> dict[str, Any]:
    """``distance_over_oracle``: the run's distance when it first reached the oracle run's final
    coverage over the oracle's distance to that coverage (mean over the oracle runs it is
    compared with; empty when it never got there); ``distance_total_over_oracle``: the plain
    ratio of whole distances; the coverage and the run's distance of that comparison."""
    assert rec.metrics is not None and rec.curve is not None
    d = float(rec.metrics["distance_m"])
    at = [(rec.curve.distance_at(o.coverage_pct), o) for o in refs]
    ratios = [a / o.distance_at_final_m for a, o in at if math.isfinite(a) and o.distance_at_final_m > 0]
    reached = [a for a, _ in at if math.isfinite(a)]
    return {"oracle_coverage_pct": round(sum(o.coverage_pct for o in refs) / len(refs), 4),
            "distance_at_oracle_coverage_m": round(sum(reached) / len(reached), 4) if reached else None,
            "distance_over_oracle": round(sum(ratios) / len(ratios), 4) if ratios else None,
            "distance_total_over_oracle": round(d / (sum(o.distance_m for o in refs) / len(refs)), 4)}


def fallback_share_fields(metrics: Mapping[str, Any], definition: SweepDefinition) -> dict[str, Any]:
    """``llm_fallback_share`` (fallbacks / queries) and ``llm_fallback_flag`` (the share above the
    sweep's ``llm.fallback_flag_share``) of a run whose metrics.json predates them."""
    from opal_explore.config import LlmConfig

    queries = int(metrics.get("llm_queries") or 0)
    share = int(metrics.get("llm_fallbacks") or 0) / queries if queries else 0.0
    threshold = (definition.config.get("llm") or {}).get("fallback_flag_share", LlmConfig.fallback_flag_share)
    return {"llm_fallback_share": round(share, 4), "llm_fallback_flag": share > float(threshold)}


def results_table(records: Mapping[tuple[str, str, int], RunRecord],
                  definition: SweepDefinition) -> tuple[list[str], list[list[Any]]]:
    """Header and rows of results.csv: AUC and d_max over the finished runs of each scene."""
    done = [r for r in records.values() if r.status == "done" and r.curve is not None]
    d_max = d_max_per_scene((r.scene, r.curve.d_term_m) for r in done)  # type: ignore[union-attr]
    scene_order = {s: i for i, s in enumerate(definition.scenes)}
    method_order = {m: i for i, m in enumerate(definition.methods)}
    ordered = sorted(records.values(), key=lambda r: (scene_order.get(r.scene, len(scene_order)), r.scene,
                                                      method_order.get(r.method, len(method_order)),
                                                      r.method, r.run))
    oracle = oracle_refs(done)
    flat_rows: list[dict[str, Any]] = []
    extra: dict[str, None] = {}
    for rec in ordered:
        entry = definition.scenes.get(rec.scene)
        start = entry.starts[run_start_index(rec.run)] if entry else None
        row: dict[str, Any] = {}
        if rec.status == "done" and rec.metrics is not None and rec.curve is not None:
            row.update(_flat(rec.metrics))
            row["d_max_m"] = round(d_max[rec.scene], 4)
            row["auc_pct_m"] = round(rec.curve.auc(d_max[rec.scene]), 4)
            row["time_elapsed_minus_pan_s"] = round(float(rec.metrics["time_elapsed_s"])
                                                    - float(rec.metrics["time_pan_s"]), 4)
            row.update(_volume_columns(rec.metrics, definition))
            # runs written before the observable set had a version used the 6-connected flood
            row.setdefault("observable_set_definition", LEGACY_OBSERVABLE[0])
            row.setdefault("observable_set_version", LEGACY_OBSERVABLE[1])
            if "llm_queries" in row and "llm_fallback_share" not in row:  # runs from before the share
                row.update(fallback_share_fields(row, definition))
            refs = oracle.get((rec.scene, run_start_index(rec.run))) or oracle.get((rec.scene, None))
            if refs:
                row.update(oracle_columns(rec, refs))
        row.update({"scene": rec.scene, "method": rec.method, "run": rec.run, "status": rec.status,
                    "start_index": run_start_index(rec.run), "seed": run_seed(rec.run),
                    "error": rec.error or ""})
        if start is not None:
            row["start_xyz"] = [round(v, 6) for v in start]
        for k in row:
            if k not in LEAD_COLUMNS and k != "error":
                extra.setdefault(k, None)
        flat_rows.append(row)
    header = [*LEAD_COLUMNS, *extra, "error"]
    rows = [[_cell(r.get(k)) for k in header] for r in flat_rows]
    return header, rows


def read_results_csv(path: str | Path, definition: SweepDefinition | None = None) -> list[dict[str, str]]:
    """The rows of a results.csv, or OpalInputError naming the line that is wrong."""
    path = Path(path)
    fix = "move it away to rebuild it from the run folders"
    try:
        with path.open(newline="") as f:
            table = list(csv.reader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise OpalInputError(f"{path}: not readable ({exc}); {fix}") from exc
    if not table:
        raise OpalInputError(f"{path}: empty; {fix}")
    header = table[0]
    missing = [c for c in ("scene", "method", "run", "status") if c not in header]
    if missing:
        raise OpalInputError(f"{path}: not a results table (no column {missing[0]}); {fix}")
    rows = []
    for n, values in enumerate(table[1:], start=2):
        if len(values) != len(header):
            raise OpalInputError(f"{path}: line {n} has {len(values)} fields for {len(header)} columns; {fix}")
        row = dict(zip(header, values, strict=True))
        if not row["run"].isdigit() or row["status"] not in STATUSES:
            raise OpalInputError(f"{path}: line {n} has no valid run number and status; {fix}")
        if definition is not None and (row["scene"] not in definition.scenes
                                       or row["method"] not in definition.methods):
            raise OpalInputError(f"{path}: line {n} names {row['scene']} / {row['method']}, which the "
                                 f"sweep definition does not hold; {fix}")
        rows.append(row)
    return rows


def definition_scene(name: str, spec: str, scene: Scene, stored: SweepDefinition | None) -> SceneEntry:
    """The sweep's entry for a loaded scene: the stored starts when the ground truth is the same,
    else the scene's start list computed now (listed starts first, then seeded samples)."""
    digest = scene_digest(scene)
    if stored is not None and name in stored.scenes and stored.scenes[name].digest == digest:
        return stored.scenes[name]
    from opal_explore.world.starts import scene_starts

    starts = scene_starts(scene, n=N_STARTS, seed=0)
    return SceneEntry(name=name, spec=spec, digest=digest,
                      starts=[[round(float(v), 6) for v in p] for p in starts])


def iter_pending(definition: SweepDefinition, scenes: Iterable[str], methods: Iterable[str], runs: int,
                 records: Mapping[tuple[str, str, int], RunRecord], retry_failed: bool):
    """``(scene, method, run)`` still to run, run index first so that a partial sweep is balanced."""
    scenes, methods = list(scenes), list(methods)
    for r in range(runs):
        for s in scenes:
            for m in methods:
                rec = records.get((s, m, r))
                if rec is None or (rec.status == "failed" and retry_failed):
                    yield s, m, r
