"""Incremental frontier clusters with stable ids and ranked viewpoints (FUEL / FALCON)."""

from opal_explore.frontiers.finder import Frontier, FrontierFinder, downsample_cells
from opal_explore.frontiers.viewpoints import Viewpoint, ViewpointSampler

__all__ = ["Frontier", "FrontierFinder", "Viewpoint", "ViewpointSampler", "downsample_cells"]
