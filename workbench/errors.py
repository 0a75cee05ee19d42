"""Errors that name the file, the place and the reason."""

from __future__ import annotations


class WorkbenchError(Exception):
    """Base class of every error the workbench raises on purpose."""


class InputError(WorkbenchError, ValueError):
    """Bad input data: a malformed map, a cycle with negative speed, a missing file.

    The message always has the form ``<source>: <place>: <reason>``.

    Parameters
    ----------
    source : object
        Where the input came from: a file path, or a name such as ``"settings"`` (kept as its text).
    place : str
        Where in it: a key, a column, a line, an option.
    reason : str
        What is wrong with it, and where possible what to do.
    """

    def __init__(self, source: object, place: str, reason: str):
        self.source = str(source)
        self.place = place
        self.reason = reason
        super().__init__(f"{self.source}: {place}: {reason}")


class InfeasibleError(WorkbenchError):
    """The problem has no feasible solution; the message says which step and which constraint.

    Parameters
    ----------
    message : str
        The whole message: the step and the rule or limit that cannot be met.
    step : int, optional
        The index of the time step that cannot be driven, where there is one.
    time_s : float, optional
        The time of that step in the cycle [s], where known.
    """

    def __init__(self, message: str, step: int | None = None, time_s: float | None = None):
        self.step = step
        self.time_s = time_s
        super().__init__(message)


class ReplayError(WorkbenchError):
    """A result whose decisions, run forward through the continuous model, do not give its own
    SoC and CO2 (beyond the stated tolerance): it is not returned."""
