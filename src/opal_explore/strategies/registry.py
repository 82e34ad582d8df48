"""Method names -> strategies: ``opal-nf@R``, ``opal-nfp@R`` and the language-model selectors
``opal-v@R``, ``opal-of@R``, ``opal-l@R`` (R in metres or ``global``), ``nearest``, the baselines
``fuel``, ``falcon``, ``eden``, and ``oracle`` (the one that reads the ground truth).

A researcher's own selector replaces the local selector of ``opal-nf@R`` / ``opal-nfp@R`` without
editing the package: ``make_strategy("opal-nfp@10", selector="mypkg.mine:MySelector")``, or the
name of an entry point in the group ``opal_explore.selectors`` (docs/selectors.md)."""

from __future__ import annotations

import math
import re

from opal_explore.config import check_pan_policy
from opal_explore.errors import OpalInputError
from opal_explore.strategies.base import Strategy

# an OPAL name may end in "+policy": the pan policy of that method (else the settings' opal.pan_policy)
_OPAL = re.compile(r"^opal-(nf|nfp|v|of|l)@(global|[0-9]+(?:\.[0-9]+)?)(?:\+([a-z-]+))?$")

MODEL_KINDS = ("v", "of", "l")  # the language-model selectors (they pan, like NFP)
SELECTOR_GROUP = "opal_explore.selectors"  # entry points naming a researcher's selectors

ALIASES = {"nearest": "opal-nf@global"}

BASELINES = ("fuel", "falcon", "eden")  # the baselines in the same stack (docs/baselines.md)

METHOD_HELP = (
    "opal-nfp@R  OPAL, nearest frontier after a 360-degree pan at branch points (R in m or 'global')\n"
    "opal-nf@R   OPAL, nearest frontier without the pan\n"
    "opal-v@R    OPAL with a vision-language model choosing from map slab + pan frames + metadata\n"
    "opal-of@R   OPAL with a vision-language model choosing from pan frames + metadata\n"
    "opal-l@R    OPAL with a language model choosing from metadata only\n"
    "  +POLICY   after an OPAL name that pans: how it pans at branch points, one of\n"
    "            full, partial, gated, in-flight, gated-partial (opal-nfp@10+partial;\n"
    "            default: opal.pan_policy)\n"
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
    r, policy = m.group(2), m.group(3)
    return f"opal-{m.group(1)}@{r if r == 'global' else f'{float(r):g}'}" + (f"+{policy}" if policy else "")


def is_model_method(name: str) -> bool:
    """True for the language-model methods (opal-v/of/l@R), which need a model client."""
    m = _OPAL.match(canonical_method(name))
    return bool(m) and m.group(1) in MODEL_KINDS


def load_selector(spec: str):
    """A researcher's selector: ``module.path:ClassName``, or an entry point's name in the group
    ``opal_explore.selectors``; instantiated without arguments. OpalInputError names the problem."""
    import importlib
    from importlib.metadata import entry_points

    spec = spec.strip()
    where = f"--selector {spec!r}"
    if ":" in spec:
        mod_name, _, attr = spec.partition(":")
        try:
            module = importlib.import_module(mod_name)
        except ImportError as exc:
            raise OpalInputError(f"{where}: cannot import module {mod_name!r} ({exc})") from None
        target = module
        for part in attr.split("."):
            target = getattr(target, part, None)
            if target is None:
                raise OpalInputError(f"{where}: module {mod_name!r} has no {attr!r}")
    else:
        found = [ep for ep in entry_points(group=SELECTOR_GROUP) if ep.name == spec]
        if not found:
            known = sorted(ep.name for ep in entry_points(group=SELECTOR_GROUP))
            raise OpalInputError(f"{where}: neither module:Class nor an entry point of {SELECTOR_GROUP} "
                                 f"(installed: {', '.join(known) or 'none'})")
        try:
            target = found[0].load()
        except Exception as exc:
            raise OpalInputError(f"{where}: entry point cannot be loaded ({type(exc).__name__}: {exc})") from None
    try:
        selector = target() if callable(target) else target
    except Exception as exc:
        raise OpalInputError(f"{where}: cannot create it without arguments ({type(exc).__name__}: {exc})") from None
    if not callable(getattr(selector, "select", None)):
        raise OpalInputError(f"{where}: {type(selector).__name__} has no select(candidates, context) method")
    return selector


def make_strategy(name: str, selector: str | None = None) -> Strategy:
    """Build the strategy a method name denotes, or raise OpalInputError naming the problem.
    ``selector`` (``module:Class`` or an entry point name) replaces OPAL-NF/NFP's local selector."""
    from opal_explore.strategies.opal import OpalStrategy

    canon = canonical_method(name)
    if "@" in canon and canon.split("@", 1)[0] in BASELINES:
        raise OpalInputError(f"method {name!r}: {canon.split('@', 1)[0]} has no radius setting "
                             f"(its settings are the config section {canon.split('@', 1)[0]}.*)")
    m = _OPAL.match(canon)
    if selector and not (m and m.group(1) in ("nf", "nfp")):
        raise OpalInputError(f"--selector replaces the local selector of opal-nf@R or opal-nfp@R, "
                             f"not of {canon}")
    if canon in BASELINES:
        return _make_baseline(canon)
    if canon == "oracle":
        from opal_explore.strategies.oracle import GroundTruthOracle

        return GroundTruthOracle()
    if m:
        kind, r, policy = m.groups()
        if policy is not None:
            if kind == "nf":
                raise OpalInputError(f"method {name!r}: opal-nf@R does not pan, so it takes no pan policy "
                                     f"(the ones that pan: opal-nfp, opal-v, opal-of, opal-l)")
            check_pan_policy(policy, f"method {name!r}")
        r_v = None if r == "global" else float(r)
        if r_v is not None and not (math.isfinite(r_v) and r_v > 0):
            raise OpalInputError(f"method {name!r}: the vicinity radius must be positive")
        label = "nearest" if name.strip().lower() == "nearest" else canon
        if kind in MODEL_KINDS:
            from opal_explore.decision.llm_selector import LanguageModelSelector

            return OpalStrategy(r_v_m=r_v, pan=True, selector=LanguageModelSelector(kind), name=label,
                                pan_policy=policy)
        if selector:
            strategy = OpalStrategy(r_v_m=r_v, pan=(kind == "nfp"), selector=load_selector(selector),
                                    name=label, pan_policy=policy)
            strategy.selector_spec = selector.strip()
            return strategy
        return OpalStrategy(r_v_m=r_v, pan=(kind == "nfp"), name=label, pan_policy=policy)
    raise OpalInputError(f"unknown method {name!r} (known: opal-nfp@R, opal-nf@R, opal-v@R, opal-of@R, "
                         "opal-l@R with R in metres or 'global' and an optional +POLICY, nearest, fuel, "
                         "falcon, eden, oracle)")


def _make_baseline(name: str) -> Strategy:
    if name == "fuel":
        from opal_explore.strategies.fuel import FuelStrategy

        return FuelStrategy()
    if name == "falcon":
        from opal_explore.strategies.falcon import FalconStrategy

        return FalconStrategy()
    from opal_explore.strategies.eden import EdenStrategy

    return EdenStrategy()
