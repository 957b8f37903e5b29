"""Sweeps: speed against error over a grid of scene settings (``validate sweep``, docs/sweeps.md).

- ``spec``: what a sweep is (``SweepSpec``), from a sweep file or the command line;
- ``grid``: every point's scene and reference scene;
- ``run``: rendering and measuring the points (``run_sweep``); ``results``: what they measured;
- ``analysis``: fits, Pareto front, cost at a target error;
- ``outputs``: sweep.json, sweep.csv and the plots (drawn by ``plots``, SVG); ``tradeoffs``: the
  fitting helpers.
"""

from validate.sweeps.analysis import ERROR_METRIC, analyse, floor_values, series, x_values
from validate.sweeps.grid import Point, points, reference_fingerprint, specular_only
from validate.sweeps.results import PointResult, SweepFailure, SweepResult
from validate.sweeps.run import downsample_to, region_metrics, run_sweep
from validate.sweeps.spec import (
    DEFAULT_ERROR_TARGET,
    Analysis,
    Axis,
    SweepSpec,
    default_analysis,
    discover,
    fmt_value,
    is_sweep_file,
    load_sweep,
    make_spec,
)

__all__ = ["DEFAULT_ERROR_TARGET", "ERROR_METRIC", "Analysis", "Axis", "Point", "PointResult",
           "SweepFailure", "SweepResult", "SweepSpec", "analyse", "default_analysis", "discover",
           "downsample_to", "floor_values", "fmt_value", "is_sweep_file", "load_sweep",
           "make_spec", "points", "reference_fingerprint", "region_metrics", "run_sweep",
           "series", "specular_only", "x_values"]
