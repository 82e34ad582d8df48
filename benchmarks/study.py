"""What the paper-size study costs on this machine (issue 19, item 5): a fixed mini-study, this
tree against another (``--against REV``), one after the other. Prints, never asserts.

    python benchmarks/study.py                        # this tree only
    python benchmarks/study.py --against main         # this tree, then main, and the ratios
    python benchmarks/study.py --against HEAD~3 --scenes office-small --runs 2 --repeats 2

The mini-study: a few scenes (built-in ones, and fetched benchmark scenes when they are in the
user cache: a scene that is not is skipped with a line) × the paper's six methods (the
``radius-sweep`` experiment's: OPAL-NFP at r_v = 3.5, 5, 10 m and global, EDEN, FALCON) × a
few runs, flown as an ``opal bench`` sweep on ``--workers`` workers (its progress bar shows the
ETA). Printed per method: wall seconds per simulated second (each mission's ``wall_s`` over its
``T_elapsed``, the median over its runs and scenes); for the whole mini-study: its sweep's wall
time, and the paper-size study (4 maps × 6 methods × 50 runs = 1200 missions) extrapolated from
it on the same workers: ``sweep wall × 1200 / missions of the mini-study`` (the mini-study's
scenes stand in for the paper's maps, as the issue's own estimate did).

``--against REV``: a temporary ``git worktree`` of REV (removed afterwards) flies the same
mini-study right after this tree's, on the same machine; the ratio (this tree / REV) is the
figure. REV runs on this venv with ``PYTHONPATH`` at its ``src`` when its dependencies equal
this tree's (checked in pyproject.toml: a package on ``PYTHONPATH`` comes before the editable
install), else in a venv of its own (``make .venv/.installed-dev`` in the worktree). Each tree
compiles its kernels first (``opal warmup``, its own kernel cache), then flies an untimed
warm-up sweep (one short run per scene and start: scene caches, observable sets, every worker
process's kernels) before the timed sweep: nothing compiles inside a timed span. With
``--repeats K`` the trees alternate K times and every figure is the median over the repeats.
"""

from __future__ import annotations

import argparse
import csv
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import tomllib

from _common import REPO
from opal_explore.config import usable_cpus

PAPER_RUNS = 50  # the paper: 50 runs a map
PAPER_MAPS = 4
DEFAULT_SCENES = "office-small,complex_office"
WARM_DISTANCE_M = 1.0  # the warm-up sweep's runs: just off the ground


@dataclass
class Tree:
    """One source tree the mini-study flies: its interpreter and environment."""

    label: str
    commit: str
    python: str
    env: dict[str, str]
    src: Path

    def opal(self, *args: str, **kw) -> subprocess.CompletedProcess:
        return subprocess.run([self.python, "-m", "opal_explore.cli", *args], env=self.env, text=True, **kw)


@dataclass
class Figures:
    """What one timed mini-study gave."""

    sweep_wall_s: float
    missions: int
    per_method: dict[str, list[float]] = field(default_factory=dict)  # wall / simulated s of each run
    failed: int = 0


def _git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(REPO), *args], check=True, capture_output=True, text=True).stdout.strip()


def _deps(root: Path) -> tuple[list[str], list[str]]:
    project = tomllib.loads((root / "pyproject.toml").read_text())["project"]
    return sorted(project.get("dependencies", [])), sorted(project.get("optional-dependencies", {}).get("dev", []))


def _scenes(text: str, say) -> list[str]:
    """Built-in names stay; benchmark scenes become their fetched YAML, or are skipped with a line."""
    from opal_explore.world.builtin import BUILTINS
    from opal_explore.world.registry import REGISTRY, fetched_yaml

    out = []
    for name in (s.strip() for s in text.split(",") if s.strip()):
        if name in BUILTINS or Path(name).is_file():
            out.append(name)
        elif name in REGISTRY:
            path = fetched_yaml(name)
            if path is None:
                say(f"{name}: not in the user cache (opal scenes fetch {name}): skipped")
            else:
                out.append(str(path))
        else:
            raise SystemExit(f"study: unknown scene {name!r}")
    if not out:
        raise SystemExit("study: no scene left to fly")
    return out


def this_tree() -> Tree:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO / "src"), *filter(None, [env.get("PYTHONPATH")])])
    commit = _git("rev-parse", "--short", "HEAD") + ("+changes" if _git("status", "--porcelain", "--untracked-files=no")
                                                    else "")
    return Tree("this tree", commit, sys.executable, env, REPO / "src")


def rev_tree(rev: str, folder: Path, kernel_cache: Path, say) -> Tree:
    """A temporary worktree of REV, on this venv when the dependencies match, else its own."""
    commit = _git("rev-parse", "--short", rev)
    _git("worktree", "add", "--detach", str(folder), commit)
    env = dict(os.environ)
    env["NUMBA_CACHE_DIR"] = str(kernel_cache)
    env.pop("PYTHONPATH", None)
    if _deps(folder) == _deps(REPO):
        python = sys.executable
        env["PYTHONPATH"] = str(folder / "src")
        say(f"{rev} ({commit}): same dependencies, this venv with PYTHONPATH={folder / 'src'}")
    else:
        say(f"{rev} ({commit}): other dependencies than this tree's: a venv of its own (make .venv/.installed-dev)")
        subprocess.run(["make", "-C", str(folder), ".venv/.installed-dev"], check=True, env=env)
        python = str(folder / ".venv" / "bin" / "python")
    tree = Tree(f"{rev}", commit, python, env, folder / "src")
    found = subprocess.run([python, "-c", "import opal_explore; print(opal_explore.__file__)"], env=env, text=True,
                           capture_output=True, check=True).stdout.strip()
    if not Path(found).resolve().is_relative_to(tree.src.resolve()):
        raise SystemExit(f"study: {rev} imports opal_explore from {found}, not from {tree.src}")
    return tree


def _bench_args(scenes: list[str], methods: list[str], runs: int, workers: int, out: Path) -> list[str]:
    return ["bench", "--scenes", ",".join(scenes), "--methods", ",".join(methods), "--runs", str(runs),
            "--workers", str(workers), "--out", str(out)]


def warm(tree: Tree, scenes: list[str], runs: int, workers: int, folder: Path, say) -> None:
    """Kernels compiled (or loaded) and every scene's caches and observable sets filled, untimed."""
    say(f"{tree.label}: opal warmup")
    tree.opal("warmup", check=True, capture_output=True)
    say(f"{tree.label}: warm-up sweep (one short run per scene and start)")
    res = tree.opal(*_bench_args(scenes, ["opal-nf@global"], runs, workers, folder), "--quiet",
                    "--set", f"sim.max_distance_m={WARM_DISTANCE_M}", capture_output=True)
    if res.returncode != 0:
        raise SystemExit(f"study: the warm-up sweep of {tree.label} failed:\n{res.stderr[-2000:]}")


def fly(tree: Tree, scenes: list[str], methods: list[str], runs: int, workers: int, folder: Path, say) -> Figures:
    """The timed mini-study: an ``opal bench`` sweep (its progress bar on stderr)."""
    say(f"{tree.label}: the mini-study")
    t0 = time.perf_counter()
    res = tree.opal(*_bench_args(scenes, methods, runs, workers, folder), stdout=subprocess.PIPE)
    took = time.perf_counter() - t0
    if res.returncode != 0:
        raise SystemExit(f"study: the mini-study of {tree.label} failed (exit {res.returncode}):\n{res.stdout}")
    m = re.search(r"flown now in (\d+(?:\.\d+)?) s", res.stdout)
    figures = Figures(sweep_wall_s=float(m.group(1)) if m else took, missions=0)
    with open(folder / "results.csv", newline="") as f:
        for row in csv.DictReader(f):
            if row.get("status") != "done":
                figures.failed += 1
                continue
            figures.missions += 1
            sim = float(row["time_elapsed_s"])
            if sim > 0:
                figures.per_method.setdefault(row["method"], []).append(float(row["wall_s"]) / sim)
    figures.missions += figures.failed
    return figures


def _hours(seconds: float) -> str:
    return f"{seconds / 3600.0:.2f} h" if seconds >= 3600 else f"{seconds / 60.0:.1f} min"


def _median(values: list[float]) -> float:
    return statistics.median(values) if values else float("nan")


def table(trees: list[Tree], results: dict[str, list[Figures]], methods: list[str], workers: int) -> list[str]:
    """The printed table: per method and for the whole study, each tree, and this / REV."""
    labels = [t.label for t in trees]
    head = f"{'':28s}" + "".join(f"{f'{t.label} ({t.commit})':>26s}" for t in trees)
    if len(trees) == 2:
        head += f"{'ratio (this / ' + trees[1].label + ')':>30s}"
    lines = [head, "wall s per simulated s (median of runs):"]

    def row(name: str, values: list[float], fmt) -> str:
        text = f"  {name:26s}" + "".join(f"{fmt(v):>26s}" for v in values)
        if len(values) == 2 and values[1] > 0:
            text += f"{values[0] / values[1]:>30.2f}"
        return text

    for method in methods:
        values = [_median([_median(f.per_method.get(method, [])) for f in results[lab]]) for lab in labels]
        lines.append(row(method, values, lambda v: f"{v:.3f}"))
    allruns = [_median([_median([x for runs in f.per_method.values() for x in runs]) for f in results[lab]])
               for lab in labels]
    lines.append(row("every run", allruns, lambda v: f"{v:.3f}"))
    walls = [_median([f.sweep_wall_s for f in results[lab]]) for lab in labels]
    missions = results[labels[0]][0].missions
    lines.append(f"mini-study ({missions} missions, {workers} workers):")
    lines.append(row("sweep wall time", walls, lambda v: f"{v:.0f} s"))
    paper = PAPER_MAPS * len(methods) * PAPER_RUNS
    lines.append(row(f"paper-size study ({paper} runs)", [w * paper / max(1, missions) for w in walls], _hours))
    failed = {lab: sum(f.failed for f in results[lab]) for lab in labels}
    if any(failed.values()):
        lines.append("failed runs (left out of the medians): "
                     + ", ".join(f"{lab}: {n}" for lab, n in failed.items()))
    return lines


def main() -> None:
    from opal_explore.evaluation.experiments import load_experiment
    paper_methods = list(load_experiment("radius-sweep").methods)
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--against", metavar="REV", default=None,
                   help="fly the same mini-study on this git revision too (a temporary worktree) and print the ratios")
    p.add_argument("--scenes", default=DEFAULT_SCENES,
                   help="built-in or fetched benchmark scenes; absent benchmark scenes are skipped (default: %(default)s)")
    p.add_argument("--methods", default=",".join(paper_methods), help="default: the paper's six (%(default)s)")
    p.add_argument("--runs", type=int, default=1, help="runs per scene and method (default: %(default)s)")
    p.add_argument("--workers", type=int, default=usable_cpus(),
                   help="parallel missions (default: the CPUs this process may use, %(default)s)")
    p.add_argument("--repeats", type=int, default=1,
                   help="fly the trees alternately this often; figures are medians over the repeats (default: %(default)s)")
    p.add_argument("--kernel-cache", default=None, metavar="DIR",
                   help="kernel cache of the REV tree (default: a temporary one: REV compiles its kernels "
                   "once per call, before anything is timed; numba keys its cache by the source files' paths, "
                   "and the worktree's path is new each time)")
    p.add_argument("--keep", default=None, metavar="DIR", help="keep the sweeps' result folders here")
    args = p.parse_args()
    if args.runs < 1 or args.workers < 1 or args.repeats < 1:
        raise SystemExit("study: --runs, --workers and --repeats must be at least 1")

    def say(line: str) -> None:
        print(f"study: {line}", file=sys.stderr, flush=True)

    scenes = _scenes(args.scenes, say)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    n = len(scenes) * len(methods) * args.runs
    print(f"mini-study: {len(scenes)} scenes ({', '.join(Path(s).stem for s in scenes)}) x {len(methods)} methods "
          f"x {args.runs} run(s) = {n} missions on {args.workers} workers, {args.repeats} repeat(s); "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}", flush=True)
    tmp = Path(tempfile.mkdtemp(prefix="opal-study-"))
    keep = Path(args.keep).resolve() if args.keep else None
    trees = [this_tree()]
    try:
        if args.against:
            kernels = Path(args.kernel_cache).resolve() if args.kernel_cache else tmp / "kernels"
            trees.append(rev_tree(args.against, tmp / "rev", kernels, say))
        for tree in trees:
            warm(tree, scenes, args.runs, args.workers, tmp / f"warm-{tree.commit}", say)
        results: dict[str, list[Figures]] = {t.label: [] for t in trees}
        for k in range(args.repeats):
            for tree in trees:
                folder = tmp / f"study-{tree.commit}-{k}"
                results[tree.label].append(fly(tree, scenes, methods, args.runs, args.workers, folder, say))
                if keep:
                    shutil.copytree(folder, keep / folder.name, dirs_exist_ok=True)
        print(f"load average after: {os.getloadavg()[0]:.1f}")
        for line in table(trees, results, methods, args.workers):
            print(line)
    finally:
        if args.against and (tmp / "rev").exists():
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(tmp / "rev")],
                           capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
