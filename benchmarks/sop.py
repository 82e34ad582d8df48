"""FALCON's SOP solvers (planning/sop.py): the compiled staged DP against the numpy DP it replaced,
its cost over the whole coverage path against the chain cut to a few nodes, and the greedy SOP
(nearest neighbour + or-opt) against the exact one.

Instances: the SOPs of real FALCON missions (office-small and office-medium, start 0, flown with
the whole coverage path in the SOP, ``falcon.sop_chain_max_nodes=0``, every instance kept up to
``--per-mission`` evenly spaced), and random ones (points in a 10 m square). Prints, per set of
instances, the median CPU time of each solver (best of ``--repeats``) and their ratio; the
greedy SOP's cost over the exact one; how often the cut chain's local tour differs from the whole
chain's. Asserts only that the two DPs agree (cost and order) where both run.

    python benchmarks/sop.py                     # record into a temp folder, then compare
    python benchmarks/sop.py --record DIR        # ... keep the instances in DIR
    python benchmarks/sop.py --instances DIR     # compare on instances recorded before
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

MISSIONS = [("office-small", 0), ("office-medium", 0)]
RANDOM = [(6, 5), (8, 5), (10, 5), (10, 30), (12, 30), (14, 30), (10, 100), (12, 100)]  # (frontiers, chain nodes)
NUMPY_MAX_STATES = 2_000_000  # the numpy DP runs only where (L + 1) 2^m (m + 1) is at most this (it is slow)


def record(folder: Path, per_mission: int) -> None:
    """Fly each mission with the SOP wrapped; one ``<scene>.npz`` of instances per mission."""
    from opal_explore.config import make_config
    from opal_explore.evaluation.run import explore
    from opal_explore.strategies import falcon

    folder.mkdir(parents=True, exist_ok=True)
    original = falcon.solve_chain_sop
    for scene, start in MISSIONS:
        kept: list[tuple[np.ndarray, ...]] = []

        def wrapped(first, pair, f_chain, seg, cfg, _kept=kept):
            _kept.append(tuple(np.array(a, dtype=np.float64) for a in (first, pair, f_chain, seg)))
            return original(first, pair, f_chain, seg, cfg)

        falcon.solve_chain_sop = wrapped
        try:
            cfg = make_config(sets=["falcon.sop_chain_max_nodes=0"])
            t0 = time.perf_counter()
            m = explore(scene, "falcon", cfg, start_index=start, seed=start).metrics.to_dict()
            wall = time.perf_counter() - t0
        finally:
            falcon.solve_chain_sop = original
        pick = np.unique(np.linspace(0, len(kept) - 1, min(per_mission, len(kept))).round().astype(int)) if kept else []
        arrays = {f"i{k:04d}_{name}": kept[i][j] for k, i in enumerate(pick)
                  for j, name in enumerate(("first", "pair", "fchain", "seg"))}
        np.savez_compressed(folder / f"{scene}.npz", **arrays)
        sizes = [(len(kept[i][0]), kept[i][2].shape[1]) for i in pick]
        info = {"scene": scene, "start": start, "solves": len(kept), "kept": len(pick), "sizes": sizes,
                "wall_s": round(wall, 1), "distance_m": m["distance_m"]}
        (folder / f"{scene}.json").write_text(json.dumps(info) + "\n")
        print(f"recorded {scene} s{start}: {len(kept)} SOPs, kept {len(pick)} "
              f"(frontiers {min(s[0] for s in sizes)}-{max(s[0] for s in sizes)}, "
              f"chain {min(s[1] for s in sizes)}-{max(s[1] for s in sizes)}), mission {wall:.0f} s", flush=True)


def load(folder: Path) -> dict[str, list[tuple[np.ndarray, ...]]]:
    sets = {}
    for f in sorted(folder.glob("*.npz")):
        z = np.load(f)
        keys = sorted({k.split("_")[0] for k in z.files})
        sets[f.stem] = [tuple(z[f"{k}_{n}"] for n in ("first", "pair", "fchain", "seg")) for k in keys]
    return sets


def random_sets(per_size: int) -> dict[str, list[tuple[np.ndarray, ...]]]:
    from test_sop import _instance

    rng = np.random.default_rng(0)
    return {f"random m={m} L={L}": [_instance(rng, m, L) for _ in range(per_size)] for m, L in RANDOM}


def cut(inst: tuple[np.ndarray, ...], nodes: int) -> tuple[np.ndarray, ...]:
    first, pair, fc, seg = inst
    return first, pair, fc[:, :nodes], seg[: max(nodes - 1, 0)]


def best_time(fn, repeats: int) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeats):
        t0 = time.process_time()  # CPU time: the machine's other jobs do not count
        out = fn()
        best = min(best, time.process_time() - t0)
    return best, out


def compare(sets: dict[str, list[tuple[np.ndarray, ...]]], repeats: int, cut_nodes: int) -> None:
    from opal_explore.config import SOP_DP_MAX_FRONTIERS, FalconConfig
    from opal_explore.planning.sop import solve_chain_sop, sop_table_bytes
    from test_sop import _numpy_chain_sop

    exact = FalconConfig(sop_exact_max_frontiers=SOP_DP_MAX_FRONTIERS)
    greedy = replace(exact, sop_exact_max_frontiers=0)
    solve_chain_sop(*random_sets(1)["random m=6 L=5"][0], exact)  # compiled or loaded before any clock
    solve_chain_sop(*random_sets(1)["random m=6 L=5"][0], greedy)
    print(f"\n{'instances':<22} {'n':>4} {'m med':>5} {'L med':>5} | {'numpy ms':>9} {'numba ms':>9} {'ratio':>6} | "
          f"{'whole ms':>9} {'cut ms':>7} {'tour differs':>12} | {'greedy ms':>9} {'greedy/exact':>12} {'worst':>6}")
    for label, insts in sets.items():
        insts = [i for i in insts if len(i[0]) <= SOP_DP_MAX_FRONTIERS]
        if not insts:
            continue
        t_np, t_nb, t_cut, t_whole, t_gr, ratios, differs, n_np = [], [], [], [], [], [], 0, 0
        for inst in insts:
            m, L = len(inst[0]), inst[2].shape[1]
            short = cut(inst, cut_nodes)
            # the numpy DP against the compiled one on the cut chain (the numpy DP's usual size)
            if sop_table_bytes(m, min(L, cut_nodes)) <= NUMPY_MAX_STATES:
                a, ref = best_time(lambda s=short: _numpy_chain_sop(*s), 1)
                b, sol = best_time(lambda s=short: solve_chain_sop(*s, exact), repeats)
                assert (sol.cost, sol.order, sol.deferred) == ref, label  # the same answer, or no ratio
                t_np.append(a)
                t_nb.append(b)
                n_np += 1
            tc, sol_cut = best_time(lambda s=short: solve_chain_sop(*s, exact), repeats)
            tw, sol_whole = best_time(lambda s=inst: solve_chain_sop(*s, exact), repeats)
            tg, sol_gr = best_time(lambda s=inst: solve_chain_sop(*s, greedy), repeats)
            t_cut.append(tc)
            t_whole.append(tw)
            t_gr.append(tg)
            ratios.append(sol_gr.cost / sol_whole.cost if sol_whole.cost > 0 else 1.0)
            differs += sol_cut.order != sol_whole.order
        med = statistics.median
        np_col = (f"{1000 * med(t_np):>9.2f} {1000 * med(t_nb):>9.3f} {med(t_np) / max(med(t_nb), 1e-9):>6.0f}"
                  if n_np else f"{'-':>9} {'-':>9} {'-':>6}")
        print(f"{label:<22} {len(insts):>4} {med([len(i[0]) for i in insts]):>5.0f} "
              f"{med([i[2].shape[1] for i in insts]):>5.0f} | {np_col} | {1000 * med(t_whole):>9.3f} "
              f"{1000 * med(t_cut):>7.3f} {100 * differs / len(insts):>11.0f}% | {1000 * med(t_gr):>9.3f} "
              f"{med(ratios):>12.4f} {max(ratios):>6.3f}")
    print(f"\nnumpy / numba: the chain cut to {cut_nodes} nodes (numpy DP where its tables hold at most "
          f"{NUMPY_MAX_STATES:,} states; same cost and order asserted); whole: the whole chain, exact; "
          f"tour differs: the cut chain's local tour is not the whole chain's; greedy: nearest neighbour + "
          f"or-opt on the whole chain, cost over the exact one. CPU times, best of {repeats}, medians.")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--record", help="fly the missions and keep the SOP instances in this folder")
    ap.add_argument("--instances", help="compare on the instances in this folder (recorded before)")
    ap.add_argument("--per-mission", type=int, default=60, help="instances kept per mission")
    ap.add_argument("--per-size", type=int, default=10, help="random instances per size")
    ap.add_argument("--repeats", type=int, default=3, help="solves per instance and solver: the best time counts")
    ap.add_argument("--cut", type=int, default=4, help="chain nodes of the cut chain (the old default)")
    ap.add_argument("--no-missions", action="store_true", help="random instances only")
    args = ap.parse_args()
    sets = random_sets(args.per_size)
    if args.instances:
        sets = {**load(Path(args.instances)), **sets}
    elif not args.no_missions:
        with tempfile.TemporaryDirectory(prefix="opal-sop-") as tmp:
            folder = Path(args.record or tmp)
            record(folder, args.per_mission)
            sets = {**load(folder), **sets}
    compare(sets, args.repeats, args.cut)


if __name__ == "__main__":
    main()
