"""Pictures of runs: top-down and side views of the final map with the flight, coverage curves."""

from opal_explore.viz.curves import coverage_curve_png, hold_resample
from opal_explore.viz.topdown import PixelFrame, side_view_png, topdown_png

__all__ = ["PixelFrame", "coverage_curve_png", "hold_resample", "side_view_png", "topdown_png"]
