"""The observable set: what a robot starting at the scene's starts could ever see.

Free ground-truth voxels 6-connected to the starts inside the box, plus the occupied voxels
that touch them (6-neighbours). Coverage is the share of this set that the robot's map knows;
sealed cavities (the inside of a closed box, of a thick wall) are never part of it.
"""

from __future__ import annotations

import hashlib

import numpy as np
from scipy import ndimage

from opal_explore.errors import OpalInputError
from opal_explore.world.scene import Scene

SIX = ndimage.generate_binary_structure(3, 1)


def observable_set(scene: Scene) -> np.ndarray:
    """bool (grid.shape), cached on the scene (keyed by its starts)."""
    starts = np.asarray(scene.starts, dtype=np.float64).reshape(-1, 3)
    key = "observable:" + hashlib.sha1(starts.tobytes()).hexdigest()
    if key in scene.cache:
        return scene.cache[key]
    if len(starts) == 0:
        raise OpalInputError(f"scene {scene.name} has no starts: the observable set is undefined")
    idx = scene.grid.index_of(starts)
    idx = np.minimum(np.maximum(idx, 0), np.asarray(scene.grid.shape) - 1)
    free = ~scene.occupied
    labels, n_labels = ndimage.label(free, structure=SIX)
    lut = np.zeros(n_labels + 1, dtype=bool)
    lut[labels[tuple(idx.T)]] = True
    lut[0] = False  # a start inside an obstacle reaches nothing
    reached = lut[labels]
    touching = ndimage.binary_dilation(reached, structure=SIX) & scene.occupied
    observable = reached | touching
    scene.cache[key] = observable
    return observable
