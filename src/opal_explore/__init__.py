"""OPAL: omnidirectional path-efficient aerial 3D exploration, in simulation."""

__version__ = "0.1.0"
