"""The benchmark harness: sweeps (local processes, Ray), result store, the paper's metrics
(coverage-distance AUC over a per-map d_max, time decomposition), tables and figures.

    opal bench --experiment radius-sweep --skip-missing --out results/rs     # sweep.py
    opal report results/rs                                                   # report.py

``metrics.py`` (AUC, gains), ``experiments.py`` (the paper's experiments as YAML),
``store.py`` (the resumable result folder), ``sweep.py`` (scheduling and backends),
``report.py`` (tables), ``figures.py`` (figures).
"""

from __future__ import annotations

