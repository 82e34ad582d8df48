"""The ``opal`` command: explore a scene, list or generate scenes, run sweeps and report on them.

The top floor: one module per command group (``explore`` with ``replay``, ``scenes``, ``bench``,
``report``, ``warmup``), each adding its subcommand to the parser and holding its handler; the
library below never imports this package. Bad input never ends in a traceback: one line naming
the problem on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import sys

from opal_explore.cli import bench, explore, report, scenes, warmup
from opal_explore.errors import OpalInputError, OpalRunError

EXAMPLES = """examples:
  opal explore --scene office-small --method opal-nfp@10 --start 0 --seed 0 --out runs/demo
  opal scenes fetch complex_office
  opal explore --scene complex_office --method opal-nf@global --out runs/co
  opal scenes list
  opal scenes observable leaky-tunnel
  opal scenes generate --kind building --seed 3 --out scenes/b3
  opal bench --scenes office-small --methods opal-nfp@10,nearest --runs 4 --workers 2 --out results/q
  opal bench --experiment radius-sweep --skip-missing --out results/rs
  opal report results/q
  opal explore --scene office-small --method opal-nfp@10 --live        # watch it in rerun
  opal explore --scene office-small --method opal-nfp@10 --rrd run.rrd # save a recording
  opal replay runs/demo --rrd demo.rrd                                  # from a run folder
  opal warmup          # compile the kernels once (make does it at install)
  opal explore --scene office-small --method opal-v@3.5 --llm-provider gemini --llm-model gemini-2.0-flash
  opal explore --scene office-small --method opal-l@3.5 --llm-provider openai \\
               --llm-base-url http://localhost:11434/v1 --llm-model qwen2.5vl --llm-cache runs/llm-cache
  opal explore --scene office-small --method opal-nfp@10 --selector mypkg.mine:MySelector
"""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="opal", description="OPAL aerial exploration in simulation: explore scenes with OPAL "
        "and baselines in one shared geometric stack.",
        epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    from opal_explore import __version__

    p.add_argument("--version", action="version", version=f"opal {__version__} (opal_explore)")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    explore.add_parsers(sub)  # explore, replay
    scenes.add_parser(sub)
    bench.add_parser(sub)
    warmup.add_parser(sub)
    report.add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        return args.handler(args)
    except OpalInputError as exc:
        print(f"opal: error: {exc}", file=sys.stderr)
        return 2
    except OpalRunError as exc:
        print(f"opal: run failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("opal: interrupted", file=sys.stderr)
        return 130
