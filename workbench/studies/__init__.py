"""Studies on top of the solvers and strategies: the saving breakdown, sweeps, convergence,
driveability fronts and the small examples of the notebooks."""

from . import analysis
from .analysis import (battery_variant, bellman_example, gear_chatter, driveability_fronts, driveability_pareto, grid_convergence,
                       level_resolution, preview_study, saving_breakdown, sensitivity, value_of_charge)

__all__ = ["analysis", "battery_variant", "bellman_example", "gear_chatter", "driveability_fronts", "driveability_pareto",
           "grid_convergence", "level_resolution", "preview_study", "saving_breakdown", "sensitivity", "value_of_charge"]
