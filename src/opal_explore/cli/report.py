"""``opal report``: the tables and figures of a sweep (``evaluation.report``)."""

from __future__ import annotations

import argparse


def add_parser(sub) -> None:
    r = sub.add_parser(
        "report", help="tables and figures of a sweep (paper Table I, Figs. 5-6)",
        description="Write the per-map table (markdown, CSV, LaTeX), a per-map summary and the "
        "figures (grouped bars relative to the reference, coverage-distance curves per map) of a "
        "sweep into OUT/report/. Can be run at any time, also while the sweep runs.")
    r.add_argument("folder", help="the sweep's result folder (opal bench --out)")
    r.add_argument("--reference", default=None, help="method the gains are against (default: the sweep's)")
    r.add_argument("--out", default=None, help="report folder (default: FOLDER/report)")
    r.add_argument("--no-figures", action="store_true", help="tables only")
    r.add_argument("--panels", action="store_true",
                   help="also write each bar panel of bars.png as its own figure, bars_<metric>.png")
    r.set_defaults(handler=cmd_report)


def cmd_report(args: argparse.Namespace) -> int:
    """``opal report``: write the report, print the table and the files."""
    from opal_explore.evaluation.report import write_report

    rep = write_report(args.folder, reference=args.reference, report_dir=args.out, figures=not args.no_figures,
                       panels=args.panels)
    print(rep.markdown)
    print(f"wrote {len(rep.files)} files to {rep.folder} ({rep.wall_s:.1f} s):")
    for f in rep.files:
        print(f"  {f.name}")
    return 0
