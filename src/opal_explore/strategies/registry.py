"""Method names -> strategies: ``opal-nf@R``, ``opal-nfp@R`` (R in metres or ``global``), ``nearest``,
the baselines ``fuel``, ``falcon``, ``eden``, and ``oracle`` (the one that reads the ground truth)."""

from __future__ import annotations

import math
import re

from opal_explore.errors import OpalInputError
from opal_explore.strategies.base import Strategy

_OPAL = re.compile(r"^opal-(nf|nfp)@(global|[0-9]+(?:\.[0-9]+)?)$")

ALIASES = {"nearest": "opal-nf@global"}

BASELINES = ("fuel", "falcon", "eden")  # the baselines in the same stack (docs/baselines.md)

METHOD_HELP = (
    "opal-nfp@R  OPAL, nearest frontier after a 360-degree pan at branch points (R in m or 'global')\n"
    "opal-nf@R   OPAL, nearest frontier without the pan\n"
    "nearest     nearest frontier anywhere (= opal-nf@global)\n"
    "fuel        FUEL-style: LKH tour over every cluster's best viewpoint, local refinement\n"
    "falcon      FALCON-style: coverage tour over <= 5 m cells split into zones, frontiers inside the next zone\n"
    "eden        EDEN-style: topological graph routes between regions, local gain/cost score with a heading penalty\n"
    "oracle      reads the ground truth: a viewpoint set covering the observable set, LKH tour (the yardstick)"
)


def canonical_method(name: str) -> str:
    """The canonical spelling of a method name (aliases resolved, radius normalised)."""
    n = ALIASES.get(name.strip().lower(), name.strip().lower())
    m = _OPAL.match(n)
    if not m:
        return n
    r = m.group(2)
    return f"opal-{m.group(1)}@{r if r == 'global' else f'{float(r):g}'}"


def make_strategy(name: str) -> Strategy:
    """Build the strategy a method name denotes, or raise OpalInputError naming the problem."""
    from opal_explore.strategies.opal import OpalStrategy

    canon = canonical_method(name)
    if "@" in canon and canon.split("@", 1)[0] in BASELINES:
        raise OpalInputError(f"method {name!r}: {canon.split('@', 1)[0]} has no radius setting "
                             f"(its settings are the config section {canon.split('@', 1)[0]}.*)")
    if canon in BASELINES:
        return _make_baseline(canon)
    if canon == "oracle":
        from opal_explore.strategies.oracle import GroundTruthOracle

        return GroundTruthOracle()
    m = _OPAL.match(canon)
    if m:
        kind, r = m.groups()
        r_v = None if r == "global" else float(r)
        if r_v is not None and not (math.isfinite(r_v) and r_v > 0):
            raise OpalInputError(f"method {name!r}: the vicinity radius must be positive")
        label = "nearest" if name.strip().lower() == "nearest" else canon
        return OpalStrategy(r_v_m=r_v, pan=(kind == "nfp"), name=label)
    raise OpalInputError(f"unknown method {name!r} (known: opal-nfp@R, opal-nf@R with R in metres "
                         "or 'global', nearest, fuel, falcon, eden, oracle)")


def _make_baseline(name: str) -> Strategy:
    if name == "fuel":
        from opal_explore.strategies.fuel import FuelStrategy

        return FuelStrategy()
    if name == "falcon":
        from opal_explore.strategies.falcon import FalconStrategy

        return FalconStrategy()
    from opal_explore.strategies.eden import EdenStrategy

    return EdenStrategy()
