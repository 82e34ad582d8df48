"""Experiments as YAML files: scenes × methods × runs, a reference method, what to report.

The paper's three ship with the package (``opal_explore/data/experiments/``):
``lm-vs-geometric`` (Fig. 5), ``radius-sweep`` (Fig. 6) and ``eden-vs-nfp10`` (Table I), and the
study of its future work, ``pan-policies`` (issue 20: OPAL-NFP10 under each pan policy).
A user's own experiment is a YAML file with the same keys::

    name: my-study
    description: one line
    scenes: [office-small, complex_office]
    methods: [opal-nfp@10, nearest]
    reference: nearest          # gains in tables and figures are against it
    runs: 50                    # run r uses start r mod 25 and seed r
    profile: falcon-sim         # optional, with `set: [section.key=value, ...]`
    table: [auc, distance, compute, elapsed]
    figures: [auc, distance, elapsed, elapsed_minus_pan, compute]   # or elapsed_vs_auc

Methods the study names that cannot run here are *missing*, not unknown: a sweep stops before
it starts and names them with the reason, and ``--skip-missing`` runs the rest. Today that is
the language-model selectors (opal-v/of/l@R) when no model can be used (the extra ``[llm]``,
the key variable, the server: checked once before the sweep).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from opal_explore.config import Config
from opal_explore.errors import OpalInputError
from opal_explore.evaluation.metrics import (
    DEFAULT_FIGURES,
    DEFAULT_TABLE,
    check_figure_keys,
    check_metric_keys,
)

# Method names of the study that a version may not provide (yet): baselines, the oracle and
# the language-model selectors (which also need a model server).
PLANNED_METHODS = re.compile(r"^(fuel|falcon|eden|oracle|opal-(v|of|l)@(global|[0-9]+(\.[0-9]+)?)(\+(full|partial|gated|in-flight|gated-partial))?)$")

_KEYS = {"name", "description", "paper", "scenes", "methods", "reference", "runs", "profile", "set",
         "table", "figures"}


@dataclass(frozen=True)
class Experiment:
    name: str
    scenes: tuple[str, ...]
    methods: tuple[str, ...]  # canonical names, in the file's order
    runs: int
    reference: str  # canonical
    description: str = ""
    paper: str = ""  # where in the paper
    profile: str = Config.profile
    sets: tuple[str, ...] = ()
    table: tuple[str, ...] = DEFAULT_TABLE
    figures: tuple[str, ...] = DEFAULT_FIGURES
    source: str = ""  # the file it was read from


def _builtin_dir():
    return resources.files("opal_explore") / "data" / "experiments"


def experiment_names() -> list[str]:
    """Names of the built-in experiments."""
    return sorted(p.name[: -len(".yaml")] for p in _builtin_dir().iterdir() if p.name.endswith(".yaml"))


def experiment_summaries() -> list[tuple[str, str]]:
    """``(name, description · paper place)`` of each built-in experiment (for --help)."""
    out = []
    for name in experiment_names():
        try:
            data = yaml.safe_load((_builtin_dir() / f"{name}.yaml").read_text()) or {}
        except (OSError, yaml.YAMLError):
            data = {}
        text = str(data.get("description", ""))
        out.append((name, f"{text} ({data['paper']})" if data.get("paper") else text))
    return out


def canonical_method(name: str) -> str:
    """The registry's canonical spelling (imported late: the registry pulls in the whole stack)."""
    from opal_explore.strategies.registry import canonical_method as canon

    return canon(name)


def load_experiment(name_or_path: str | Path) -> Experiment:
    """A built-in experiment by name, or a user's experiment YAML file."""
    text = str(name_or_path)
    builtin = _builtin_dir() / f"{text}.yaml"
    if "/" not in text and not text.endswith((".yaml", ".yml")) and builtin.is_file():
        return parse_experiment(builtin.read_text(), where=f"experiment {text}", source=f"builtin:{text}")
    path = Path(text).expanduser()
    if not path.is_file():
        raise OpalInputError(f"unknown experiment {text!r}: neither a built-in "
                             f"({', '.join(experiment_names())}) nor an experiment YAML file")
    try:
        content = path.read_text()
    except OSError as exc:
        raise OpalInputError(f"experiment file {path}: {exc.strerror or exc}") from exc
    return parse_experiment(content, where=f"experiment file {path}", source=str(path.resolve()),
                            base=path.resolve().parent)


def _str_list(data: dict[str, Any], key: str, where: str) -> tuple[str, ...]:
    value = data.get(key)
    if isinstance(value, str):
        value = [v for v in value.split(",") if v.strip()]
    if not isinstance(value, list) or not value or not all(isinstance(v, str) and v.strip() for v in value):
        raise OpalInputError(f"{where}: {key!r} must be a non-empty list of names")
    return tuple(v.strip() for v in value)


def parse_experiment(text: str, where: str, source: str = "", base: Path | None = None) -> Experiment:
    """An Experiment from YAML text; scene files are relative to ``base`` (the file's folder)."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise OpalInputError(f"{where}: not valid YAML ({str(exc).splitlines()[0]})") from exc
    if not isinstance(data, dict):
        raise OpalInputError(f"{where}: expected a mapping with name, scenes, methods, runs")
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise OpalInputError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(sorted(_KEYS))})")
    name = data.get("name")
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9._-]+", name):
        raise OpalInputError(f"{where}: 'name' must be a word of letters, digits, '.', '_' or '-'")
    scenes = _str_list(data, "scenes", where)
    if base is not None:  # scene files are relative to the experiment file
        scenes = tuple(str((base / s).resolve()) if (base / s).is_file() else s for s in scenes)
    methods = dedupe(canonical_method(m) for m in _str_list(data, "methods", where))
    runs = data.get("runs", 1)
    if not isinstance(runs, int) or isinstance(runs, bool) or runs < 1:
        raise OpalInputError(f"{where}: 'runs' must be a positive whole number, got {runs!r}")
    reference = canonical_method(str(data.get("reference", methods[0])))
    if reference not in methods:
        raise OpalInputError(f"{where}: reference {reference!r} is not one of its methods")
    sets = data.get("set", [])
    if not isinstance(sets, list) or not all(isinstance(s, str) for s in sets):
        raise OpalInputError(f"{where}: 'set' must be a list of section.key=value items")
    profile = data.get("profile", Config.profile)
    if not isinstance(profile, str):
        raise OpalInputError(f"{where}: 'profile' must be a profile name")
    table = check_metric_keys(data.get("table", DEFAULT_TABLE), where)
    figures = check_figure_keys(data.get("figures", DEFAULT_FIGURES), where)
    return Experiment(name=name, scenes=scenes, methods=methods, runs=runs, reference=reference,
                      description=str(data.get("description", "")), paper=str(data.get("paper", "")),
                      profile=profile, sets=tuple(sets), table=table, figures=figures, source=source)


def dedupe(items) -> tuple[str, ...]:
    """Items in first-seen order without repeats."""
    return tuple(dict.fromkeys(items))


def parse_methods(text: str) -> tuple[str, ...]:
    """``--methods a,b,c`` as canonical names; an unknown name is an OpalInputError."""
    names = dedupe(canonical_method(m) for m in text.split(",") if m.strip())
    if not names:
        raise OpalInputError("--methods: give at least one method, e.g. opal-nfp@10,nearest")
    return names


def check_methods(methods: tuple[str, ...]) -> tuple[tuple[str, ...], dict[str, str]]:
    """Split methods into those this version can run and the missing ones (name -> reason).

    A name that is neither runnable nor one of the study's planned methods is a typo:
    OpalInputError, whatever ``--skip-missing`` says.
    """
    from opal_explore.strategies.registry import make_strategy

    runnable: list[str] = []
    missing: dict[str, str] = {}
    for m in methods:
        try:
            make_strategy(m)
        except OpalInputError as exc:
            if not PLANNED_METHODS.match(m):
                raise
            msg = str(exc)
            missing[m] = "not implemented yet" if msg.startswith("unknown method") else msg
        else:
            runnable.append(m)
    return tuple(runnable), missing
