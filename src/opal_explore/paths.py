"""Where opal_explore keeps what it computes once: the user cache folder (voxelised scenes,
compiled kernels). ``$OPAL_CACHE_DIR``, else ``$XDG_CACHE_HOME/opal_explore``, else
``~/.cache/opal_explore``; never beside a scene file, which may be read-only."""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    """The user cache folder of opal_explore (not created here)."""
    if os.environ.get("OPAL_CACHE_DIR"):
        return Path(os.environ["OPAL_CACHE_DIR"]).expanduser()
    if os.environ.get("XDG_CACHE_HOME"):
        return Path(os.environ["XDG_CACHE_HOME"]).expanduser() / "opal_explore"
    return Path.home() / ".cache" / "opal_explore"
