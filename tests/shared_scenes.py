"""Where the FALCON benchmark scenes are: read in place, never copied into the repository.

``OPAL_SHARED_SCENES`` names the folder; otherwise the first ``shared/scenes`` beside the
checkout or one of its parents (the workspace keeps them at ``../shared/scenes``), then the
workspace's own ``/work/shared/scenes`` (for a clone made elsewhere, e.g. in /tmp).
"""

from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def find_shared_scenes() -> Path:
    env = os.environ.get("OPAL_SHARED_SCENES")
    if env:
        return Path(env)
    candidates = [p / "shared" / "scenes" for p in REPO.parents] + [Path("/work/shared/scenes")]
    for c in candidates:
        if (c / "complex_office.yaml").is_file():
            return c
    return REPO.parent / "shared" / "scenes"  # missing: the error names the expected place


SHARED = find_shared_scenes()
