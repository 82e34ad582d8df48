"""A mission's figures as one typed record: :class:`MissionMetrics`, written as metrics.json.

The mission fills in its own figures (``sim/mission.py``); ``evaluation.run.explore`` adds the warm-up's
``compile_s`` and the field's volume figures (``evaluation.run.field_metrics``). Frozen, like the settings:
each stage makes a new record with ``dataclasses.replace``, so that no reader sees one half
filled. ``to_dict()`` gives metrics.json's keys in the file's order; the model fields appear
only for a run with a model (``llm_provider`` set), ``kernels_compiled_in_mission`` once
``Mission.run`` added it, ``compile_s`` and the volume figures once ``explore`` added them, exactly as the dict written before (same keys, same order, same
values: the same bytes). Readers of run folders on disk (``evaluation/store.py``) keep reading
the JSON mapping: folders written by older versions lack some keys.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

_MODEL_FIELDS = frozenset({"llm_provider", "llm_model", "llm_cache_hits", "llm_prompt_tokens",
                           "llm_completion_tokens", "llm_latency_s"})
_VOLUME_FIELDS = frozenset({"voxel_size_m", "explored_volume_m3", "volume_rate_m3ps", "tsp_solver"})


@dataclass(frozen=True, kw_only=True)
class MissionMetrics:
    """metrics.json, field by field (docs/architecture.md, ``sim/`` and ``evaluation/``)."""

    scene: str
    method: str
    start_index: int | None
    start_xyz: list[float]
    seed: int
    coverage_pct: float  # of the observable set
    observable_voxels: int
    observable_set_definition: str
    observable_set_version: int
    known_observable_voxels: int
    distance_m: float
    time_elapsed_s: float  # T_exec + T_pan + T_compute
    time_exec_s: float
    time_pan_s: float
    time_compute_s: float
    time_onboard_s: float
    pans: int
    branch_points: int
    recoveries: int
    collisions: int
    finished_reason: str
    wall_s: float
    decisions: int
    decision_epochs: int
    compute_per_decision_median_ms: float
    frames: int
    frames_unchanged: int
    rays_cast: int
    replans: int
    replans_periodic: int
    time_planning_s: float
    time_planning_in_flight_s: float
    planning_in_flight_share: float
    decisions_in_flight: int
    decisions_in_flight_by_trigger: dict[str, int]
    in_flight_keeps: int
    in_flight_switches: int
    in_flight_turnbacks: int  # switches to a target behind the drone (more than 90 deg off its velocity)
    in_flight_stops: int
    splice_failures: int
    replans_in_flight: int
    stops: int
    stops_by_cause: dict[str, int]
    stops_per_100m: float
    mean_flight_speed_mps: float
    redecisions_periodic: int
    redecision_switches: int
    time_redecide_s: float
    corner_fallbacks: int
    look_arounds: int
    validation_fallbacks: int
    given_up_frontiers: int
    selector_answers_outside_v: int
    llm_queries: int
    llm_fallbacks: int
    llm_fallback_share: float
    llm_fallback_flag: bool
    # a run with a model only (written when llm_provider is set; token counts may be None)
    llm_provider: str | None = None
    llm_model: str | None = None
    llm_cache_hits: int | None = None
    llm_prompt_tokens: int | None = None
    llm_completion_tokens: int | None = None
    llm_latency_s: float | None = None
    strategy: dict[str, Any] = field(default_factory=dict)  # the strategy's own summary
    profile: str
    kernels_compiled_in_mission: int | None = None  # added by Mission.run (written once set): should be 0
    # added by evaluation.run.explore (written once set)
    compile_s: float | None = None  # the warm-up before the first mission, outside T_elapsed
    voxel_size_m: float | None = None
    explored_volume_m3: float | None = None
    volume_rate_m3ps: float | None = None  # None when T_elapsed is 0
    tsp_solver: str | None = None
    sensor: dict[str, Any] | None = None  # sensor.kind other than the camera: what it was, what its pans cost


    def to_dict(self) -> dict[str, Any]:
        """metrics.json's mapping: every figure in the file's order, the optional groups only
        when present."""
        out: dict[str, Any] = {}
        for f in fields(self):
            if f.name in _MODEL_FIELDS and self.llm_provider is None:
                continue
            if f.name in _VOLUME_FIELDS and self.voxel_size_m is None:
                continue
            if f.name in ("kernels_compiled_in_mission", "compile_s", "sensor") and getattr(self, f.name) is None:
                continue
            out[f.name] = getattr(self, f.name)
        return out
