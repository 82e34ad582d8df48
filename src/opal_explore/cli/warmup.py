"""``opal warmup``: compile every kernel now (a fresh install does this once; ``make`` runs it)."""

from __future__ import annotations

import argparse
import sys


def add_parser(sub) -> None:
    w = sub.add_parser(
        "warmup", help="compile every kernel now (done once per machine and version; make runs it)",
        description="Compile the numba kernels of every mission into the user cache folder, two "
        "processes at once. opal explore and opal bench do this themselves before their first "
        "mission; run it at install time so that the first mission starts at once.")
    w.set_defaults(handler=cmd_warmup)


def cmd_warmup(args: argparse.Namespace) -> int:
    """Every part of the warm-up (``opal_explore.warmup``), then where the kernels are."""
    from opal_explore.kernel_cache import cache_folder
    from opal_explore.warmup import warm_up

    took = warm_up(say=lambda s: print(s, file=sys.stderr, flush=True))
    print(f"kernels ready in {cache_folder()} ({took:.1f} s)")
    return 0
