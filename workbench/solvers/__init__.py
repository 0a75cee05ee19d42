"""The dynamic programs: settings, the solvers by method name (:mod:`.registry`), the one result
type, the entry point :func:`optimize` and the forward :func:`replay`."""

from .optimize import optimize, prepare, replay
from .registry import METHODS, solver
from .result import OptimizationResult
from .settings import Settings

__all__ = ["METHODS", "OptimizationResult", "Settings", "optimize", "prepare", "replay", "solver"]
