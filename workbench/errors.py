"""Errors that name the file, the place and the reason."""

from __future__ import annotations


class WorkbenchError(Exception):
    """Base class of every error the workbench raises on purpose."""


class InputError(WorkbenchError, ValueError):
    """Bad input data: a malformed map, a cycle with negative speed, a missing file.

    The message always has the form ``<source>: <place>: <reason>``.
    """

    def __init__(self, source: object, place: str, reason: str):
        self.source = str(source)
        self.place = place
        self.reason = reason
        super().__init__(f"{self.source}: {place}: {reason}")


class InfeasibleError(WorkbenchError):
    """The problem has no feasible solution; the message says which step and which constraint."""

    def __init__(self, message: str, step: int | None = None, time_s: float | None = None):
        self.step = step
        self.time_s = time_s
        super().__init__(message)


class ReplayError(WorkbenchError):
    """A result whose decisions, run forward through the continuous model, do not give its own
    SoC and CO2 (beyond the stated tolerance): it is not returned."""
