"""The benchmark harness: sweeps (local processes, Ray), result store, the paper's metrics
(coverage-distance AUC over a per-map d_max, time decomposition), tables and figures.

    opal bench --experiment radius-sweep --skip-missing --out results/rs     # sweep.py
    opal report results/rs                                                   # report.py

``run.py`` (one run from names and numbers: the warm-up, the mission, its metrics' volume
figures, its run folder; ``opal explore`` and every sweep fly through it),
``metrics.py`` (AUC, gains), ``experiments.py`` (the paper's experiments as YAML),
``store.py`` (the resumable result folder), ``sweep.py`` (the request, scheduling, recording),
``tasks.py`` (one run as a task), ``pool.py`` and ``ray_backend.py`` (the backends),
``results.py`` (a sweep's checked results and statistics), ``report.py`` (tables),
``figures.py`` (figures). The commands that drive them are ``cli/bench.py`` and ``cli/report.py``.
"""

from __future__ import annotations

