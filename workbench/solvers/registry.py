"""The solvers by method name. A new method is one module with a :class:`~workbench.solvers.base.Solver`
subclass and one line here; the entry point, the result builder and the CLI take it from here."""

from __future__ import annotations

from importlib import import_module

METHODS = {
    "exact": "workbench.solvers.exact:ExactSolver",      # the paper's SoC-level method (ch. 4)
    "grid": "workbench.solvers.grid:GridSolver",         # DPM / DynaProg: control grid, interpolated cost-to-go
    "mixed": "workbench.solvers.mixed:MixedSolver",      # exact levels where continuous, interpolated where fixed
}


def solver(method: str):
    """The solver class of a method name."""
    module, _, name = METHODS[method].partition(":")
    return getattr(import_module(module), name)
