"""``opal bench``: a sweep (scenes x methods x runs) from the command line (``evaluation.sweep``)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from opal_explore.cli.common import add_llm_args, llm_sets
from opal_explore.config import Config, SweepConfig
from opal_explore.errors import OpalInputError


def bench_epilog() -> str:
    """The built-in experiments and how a sweep's runs are chosen, under ``opal bench --help``."""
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


def add_parser(sub) -> None:
    b = sub.add_parser(
        "bench", help="run a sweep (scenes x methods x runs) into a resumable result store",
        description="Run the paper's evaluation: every method on every scene, run r from the "
        "scene's start r mod 25 with seed r. Rerunning the same command resumes; adding scenes, "
        "methods or runs extends the sweep. Writes OUT/sweep.json, OUT/runs/<scene>/<method>/<run>/ "
        "and OUT/results.csv.",
        epilog=bench_epilog(), formatter_class=argparse.RawDescriptionHelpFormatter)
    b.add_argument("--experiment", help="built-in experiment name or an experiment YAML file")
    b.add_argument("--scenes", help="comma-separated scenes (built-in names or files); overrides the experiment's")
    b.add_argument("--methods", help="comma-separated methods; overrides the experiment's")
    b.add_argument("--runs", type=int, help="runs per scene and method (default: the experiment's, else 1)")
    b.add_argument("--out", required=True, help="result folder (created, or resumed)")
    b.add_argument("--workers", type=int, default=None, help="parallel runs (default: the CPUs this process may use)")
    b.add_argument("--backend", default="process", choices=["process", "ray"],
                   help="local process pool or Ray (default: %(default)s)")
    b.add_argument("--address", default=None, help="Ray cluster address, e.g. 'auto' (default: a local instance)")
    b.add_argument("--skip-missing", action="store_true",
                   help="run the methods that exist and leave out those that do not (yet)")
    b.add_argument("--retry-failed", action="store_true", help="rerun the runs recorded as failed")
    b.add_argument("--time-limit-s", type=float, default=SweepConfig.time_limit_s,
                   help="wall time one run may take before it is stopped and recorded as failed; 0: none "
                   "(default: %(default)g)")
    b.add_argument("--reference", default=None, help="reference method of the report (default: the experiment's)")
    b.add_argument("--profile", default=None, help=f"settings profile (default: the experiment's, else {Config.profile})")
    b.add_argument("--config", default=None, help="YAML file with settings overrides")
    b.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one setting for every run (repeatable)")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    add_llm_args(b, bench=True)
    b.set_defaults(handler=cmd_bench)


def _split(text: str | None) -> tuple[str, ...] | None:
    if text is None:
        return None
    items = tuple(t.strip() for t in text.split(",") if t.strip())
    if not items:
        raise OpalInputError(f"expected a comma-separated list, got {text!r}")
    return items


def cmd_bench(args: argparse.Namespace) -> int:
    """``opal bench``: parse, run the sweep, say where the results are."""
    from opal_explore.evaluation.experiments import load_experiment, parse_methods
    from opal_explore.evaluation.sweep import fallback_flagged, request_for, run_sweep

    experiment = load_experiment(args.experiment) if args.experiment else None
    if args.runs is not None and args.runs < 1:
        raise OpalInputError(f"--runs {args.runs}: need at least 1")
    if args.workers is not None and args.workers < 1:
        raise OpalInputError(f"--workers {args.workers}: need at least 1")
    if args.time_limit_s is not None and args.time_limit_s < 0:
        raise OpalInputError(f"--time-limit-s {args.time_limit_s:g}: must not be negative")
    methods = parse_methods(args.methods) if args.methods else None
    extra: dict[str, Any] = {}
    if args.profile:
        extra["profile"] = args.profile
    req = request_for(experiment, args.out, scenes=_split(args.scenes), methods=methods, runs=args.runs,
                      config_path=args.config, sets=(*args.set, *llm_sets(args)), reference=args.reference,
                      skip_missing=args.skip_missing, retry_failed=args.retry_failed, workers=args.workers,
                      backend=args.backend, address=args.address, time_limit_s=args.time_limit_s or None,
                      progress=not args.quiet, **extra)
    summary = run_sweep(req)
    print(f"{summary.out}: {summary.done} of {summary.total} runs done, {summary.failed} failed"
          + (" (--retry-failed reruns them)" if summary.failed else "")
          + f"; {summary.ran} flown now in {summary.wall_s:.0f} s")
    print(f"  results   {summary.out / 'results.csv'}")
    flagged = fallback_flagged(summary.out)
    if flagged:
        print(f"  warning   {flagged} model run(s) fell back to the NFP choice on more than "
              "llm.fallback_flag_share of their queries (results.csv llm_fallback_flag; † in the report)")
    if summary.interrupted:
        print("  interrupted: rerun the same command to resume", file=sys.stderr)
        return 130
    print(f"  report    opal report {summary.out}")
    return 0
