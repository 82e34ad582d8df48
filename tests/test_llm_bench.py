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
         "strategy.llm.cache_hits", "llm_cache_hits")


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
