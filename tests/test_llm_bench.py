"""``opal bench`` with model methods against a loopback OpenAI-compatible server: one shared answer
cache, model and provider in results.csv, and a sweep rerun against the filled cache that sends
no request and gives the same results (office-small, one run each, a few decisions)."""

from __future__ import annotations

import pytest

from llm_servers import OpenAIServer
from opal_explore.evaluation.report import write_report
from opal_explore.evaluation.store import WALL_COLUMNS, read_results_csv
from opal_explore.evaluation.sweep import SweepRequest, run_sweep

METHODS = ("opal-l@3.5", "opal-of@3.5")
TIMED = ("wall_s", "time_compute_s", "time_elapsed_s", "time_elapsed_minus_pan_s", "time_onboard_s",
         "compute_per_decision_median_ms", "compile_s", "strategy.llm.latency_s", "llm_latency_s",
         "strategy.llm.cache_hits", "llm_cache_hits", "time_planning_s", "time_planning_in_flight_s",
         "planning_in_flight_share", "time_redecide_s")


def sweep(out, base_url: str, cache=None):
    sets = ["sim.max_decisions=6", "llm.provider=openai", "llm.model=fake-vlm", f"llm.base_url={base_url}"]
    if cache is not None:
        sets.append(f"llm.cache_dir={cache}")
    req = SweepRequest(out=out, scenes=("office-small",), methods=METHODS, runs=1,
                       workers=1, sets=tuple(sets), progress=False)
    return run_sweep(req, log=lambda s: None)


def test_model_methods_share_one_cache_and_a_rerun_against_it_sends_nothing(tmp_path):
    with OpenAIServer(["valid-last"]) as srv:
        s1 = sweep(tmp_path / "a", srv.base_url)
        sent = len(srv.generation_requests)
        port = srv.port
        assert (s1.done, s1.failed) == (2, 0)
        assert sweep(tmp_path / "a", srv.base_url).ran == 0  # resumed: nothing to do
    cache = tmp_path / "a" / "llm-cache"
    assert sent >= 2 and len(list(cache.glob("*/*.json"))) == sent  # one entry per query, both methods
    rows_a = read_results_csv(tmp_path / "a" / "results.csv")
    assert [r["method"] for r in rows_a] == list(METHODS)
    for r in rows_a:
        assert (r["llm_provider"], r["llm_model"]) == ("openai", "fake-vlm")
        assert int(r["llm_queries"]) == int(r["strategy.llm.queries"]) > 0
        assert (r["llm_fallback_share"], r["llm_fallback_flag"], r["selector_answers_outside_v"]) == ("0.0", "false", "0")
    assert sum(int(r["llm_queries"]) for r in rows_a) == sent
    # a fresh sweep against the filled cache, with the server gone: the same results, no request
    s2 = sweep(tmp_path / "b", f"http://127.0.0.1:{port}/v1", cache=cache)
    assert (s2.done, s2.failed) == (2, 0)
    rows_b = read_results_csv(tmp_path / "b" / "results.csv")
    assert len(list(cache.glob("*/*.json"))) == sent
    for ra, rb in zip(rows_a, rows_b, strict=True):
        same = {k for k in ra if k not in TIMED and k not in WALL_COLUMNS and not k.startswith("llm.")}
        assert {k: ra[k] for k in same} == {k: rb[k] for k in same}
        assert rb["llm_cache_hits"] == rb["llm_queries"] and ra["llm_cache_hits"] == "0"
        assert float(rb["llm_latency_s"]) == pytest.approx(float(ra["llm_latency_s"]), abs=1e-3)
    # the report's table: AUC and distance equal; compute and elapsed measured again (the
    # replayed queries' latency is charged as it was recorded)
    ta, tb = (write_report(tmp_path / r, figures=False).markdown for r in "ab")
    assert ta.split("| Computation")[0] == tb.split("| Computation")[0]
    assert "| Coverage-distance" in ta and "| Distance" in ta


def test_results_and_report_flag_model_runs_whose_answers_mostly_fell_back(tmp_path):
    """A hand-made store: opal-v's runs on map-a fell back 1 of 10 and 4 of 10 times (one run over
    10 %), on map-b never; the table marks map-a's opal-v values and a note names the runs."""
    from opal_explore.evaluation.store import N_STARTS, ResultStore, SceneEntry, SweepDefinition
    from opal_explore.io import write_csv

    out = tmp_path / "sweep"
    scenes = {s: SceneEntry(s, s, "0" * 64, [[0.0, 0.0, 1.0]] * N_STARTS) for s in ("map-a", "map-b")}
    definition = SweepDefinition(config={"llm": {"fallback_flag_share": 0.1}}, scenes=scenes,
                                 methods=["opal-nfp@3.5", "opal-v@3.5"], runs=2, reference="opal-nfp@3.5",
                                 table=["auc", "distance"], figures=["auc"])
    store = ResultStore(out)
    store.lock()
    store.write_definition(definition)
    header = ["scene", "method", "run", "status", "coverage_pct", "distance_m", "d_max_m", "auc_pct_m",
              "time_elapsed_s", "time_pan_s", "time_compute_s", "time_elapsed_minus_pan_s", "llm_queries",
              "llm_fallbacks", "llm_fallback_share", "error"]
    rows = []
    for scene in scenes:
        for method in definition.methods:
            for run in range(2):
                queries = 10 if method == "opal-v@3.5" else 0
                fallbacks = {("map-a", 0): 1, ("map-a", 1): 4}.get((scene, run), 0) if queries else 0
                # run 1 on map-a predates the share column: derived from fallbacks / queries
                share = "" if (scene, run) == ("map-a", 1) else (fallbacks / queries if queries else 0.0)
                rows.append([scene, method, run, "done", 95.0, 100.0 + run, 120.0, 5000.0 + run, 300.0, 30.0,
                             10.0, 270.0, queries, fallbacks, share, ""])
    write_csv(out / "results.csv", header, rows)
    store.unlock()
    rep = write_report(out, figures=False)
    md = (rep.folder / "table.md").read_text()
    v_rows = [line for line in md.splitlines() if line.startswith("|  | opal-v@3.5 |")
              or line.startswith("| Coverage-distance AUC (%·m) ↑ | opal-v@3.5 |")]
    assert v_rows and all(line.split("|")[3].strip().rstrip("*").endswith("†") for line in v_rows)  # map-a
    assert all("†" not in line.split("|")[4] for line in v_rows)  # map-b: no fallback
    assert not any("†" in line for line in md.splitlines() if "| opal-nfp@3.5 |" in line)
    note = ("Note: † more than 10 % of the model's answers fell back to the NFP choice (column "
            "llm_fallback_share of results.csv): opal-v@3.5 on map-a in 1 of 2 runs (up to 40 %)")
    assert note in md
    tex = (rep.folder / "table.tex").read_text()
    assert r"$^{\dagger}$" in tex and "†" not in tex
    assert "†" in (rep.folder / "table.csv").read_text()


def test_a_run_from_before_the_share_gets_it_in_results_csv():
    from opal_explore.evaluation.store import SweepDefinition, fallback_share_fields

    d = SweepDefinition(config={"llm": {"fallback_flag_share": 0.25}}, scenes={}, methods=[], runs=1)
    assert fallback_share_fields({"llm_queries": 8, "llm_fallbacks": 3}, d) == {
        "llm_fallback_share": 0.375, "llm_fallback_flag": True}
    assert fallback_share_fields({"llm_queries": 8, "llm_fallbacks": 2}, d)["llm_fallback_flag"] is False
    assert fallback_share_fields({"llm_queries": 0, "llm_fallbacks": 0}, SweepDefinition(
        config={}, scenes={}, methods=[], runs=1)) == {"llm_fallback_share": 0.0, "llm_fallback_flag": False}


def test_bench_counts_the_flagged_runs_of_results_csv(tmp_path):
    from opal_explore.evaluation.sweep import fallback_flagged as _fallback_flagged
    from opal_explore.io import write_csv

    assert _fallback_flagged(tmp_path) == 0  # no results.csv yet
    write_csv(tmp_path / "results.csv", ["scene", "method", "run", "status", "llm_fallback_flag", "error"],
              [["a", "opal-v@3.5", 0, "done", "true", ""], ["a", "opal-v@3.5", 1, "done", "false", ""],
               ["a", "opal-v@3.5", 2, "failed", "", "boom"], ["b", "opal-v@3.5", 0, "done", "true", ""]])
    assert _fallback_flagged(tmp_path) == 2
