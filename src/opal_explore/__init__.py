"""OPAL: omnidirectional path-efficient aerial 3D exploration, in simulation."""

from opal_explore import compiled as _compiled

__version__ = "0.1.0"

# before any kernel is defined: numba's cache folder, keyed by the kernels' sources
_compiled.configure_cache()
