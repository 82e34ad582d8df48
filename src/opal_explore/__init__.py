"""OPAL: omnidirectional path-efficient aerial 3D exploration, in simulation."""

from opal_explore import kernel_cache as _kernel_cache

__version__ = "0.1.0"

# before any kernel is defined: numba's cache folder, keyed by the kernels' sources
_kernel_cache.configure_cache()
