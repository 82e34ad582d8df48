"""Where opal_explore keeps what it computes or downloads once: the user cache folder (voxelised
scenes, compiled kernels, fetched benchmark scenes). ``$OPAL_CACHE_DIR``, else the platform's
user cache folder from platformdirs (Linux: ``$XDG_CACHE_HOME/opal_explore``, else
``~/.cache/opal_explore``); never beside a scene file, which may be read-only."""

from __future__ import annotations

import os
from pathlib import Path

import platformdirs


def cache_dir() -> Path:
    """The user cache folder of opal_explore (not created here)."""
    if os.environ.get("OPAL_CACHE_DIR"):
        return Path(os.environ["OPAL_CACHE_DIR"]).expanduser()
    return Path(platformdirs.user_cache_dir("opal_explore", appauthor=False))
