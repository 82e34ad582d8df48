"""The benchmark harness: sweeps (local processes, Ray), result store, the paper's metrics
(coverage-distance AUC over a per-map d_max, time decomposition), tables and figures.

    opal bench --experiment radius-sweep --skip-missing --out results/rs     # sweep.py
    opal report results/rs                                                   # report.py

``metrics.py`` (AUC, gains), ``experiments.py`` (the paper's experiments as YAML),
``store.py`` (the resumable result folder), ``sweep.py`` (scheduling and backends),
``report.py`` (tables), ``figures.py`` (figures).
"""

from __future__ import annotations


def _bench_epilog() -> str:
    from opal_explore.evaluation.experiments import experiment_summaries

    lines = ["built-in experiments (the paper's; the built-in buildings stand in for its HM3D maps):"]
    for name, text in experiment_summaries():
        lines.append(f"  {name:16s} {text}")
    lines += [
        "",
        "Run r of every method uses the scene's start r mod 25 (listed starts first, then seeded",
        "samples, stored in OUT/sweep.json) and seed r. The model methods (opal-v/of/l@R) take the",
        "--llm-* flags and share one answer cache (default OUT/llm-cache): a sweep rerun against a",
        "filled cache sends no request. When no model can be used (extra [llm], key variable,",
        "server: checked before the sweep starts) they stop it; --skip-missing runs the rest.",
        "",
        "examples:",
        "  opal bench --scenes office-small,complex_office \\",
        "             --methods opal-nfp@10,opal-nfp@3.5,nearest --runs 4 --workers 2 --out results/q",
        "  opal bench --experiment radius-sweep --skip-missing --out results/rs",
        "  opal bench --experiment radius-sweep --skip-missing --out results/rs   # resumes",
        "  opal bench --experiment eden-vs-nfp10 --skip-missing --backend ray --address auto --out results/t1",
        "  GEMINI_API_KEY=... opal bench --experiment lm-vs-geometric --runs 4 --out results/lm",
        "  opal bench --experiment lm-vs-geometric --llm-provider openai --llm-model qwen2.5vl \\",
        "             --llm-base-url http://localhost:11434/v1 --out results/lm-local",
        "  opal report results/q",
    ]
    return "\n".join(lines)


BENCH_EPILOG = _bench_epilog()
