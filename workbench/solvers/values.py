"""Terminal values: what the charge left at the end of a backward pass is worth, and the best
decision of a step against it.

A causal controller (workbench.control.predictive) decides each step by the least CO2_t dt +
V_{t+1}(SoC after the decision). V_{t+1} is one of three objects with the same two methods:

* a solver's cost-to-go over a window of steps (:class:`workbench.solvers.mixed.CostToGo`, from
  ``solver("mixed")().backward(problem, terminal_value_g=..., start=..., end=...)``);
* :class:`PriceLine`, the charge priced linearly, V(SoC) = price (target - SoC) (ECMS's);
* :class:`EndWindow`, the cycle's end condition on the last step: 0 inside a SoC window, inf
  outside.

``at(t, soc)`` gives V_{t+1} at an array of SoCs (Python, the reference) and
``best_decision(t, co2_g_per_s, battery_power_w, soc, step_s, battery, window)`` the index of the
step's best candidate, compiled (the kernels' numbers, in the same order of operations as
workbench.control.strategies.feasible_candidates with :meth:`at`). A controller so needs no
kernel and no solver internals.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kernels


@dataclass(frozen=True)
class PriceLine:
    """V(SoC) = price_g_per_soc (target_soc - SoC) [g CO2]: the charge left priced linearly.

    Parameters
    ----------
    price_g_per_soc : float
        The price of charge [g] of CO2 per unit of SoC (1.0 = the whole capacity).
    target_soc : float
        The SoC at which the charge left is worth nothing.
    """

    price_g_per_soc: float
    target_soc: float

    def at(self, t: int, soc) -> np.ndarray:
        """V at each SoC (the step does not matter).

        Parameters
        ----------
        t : int
            The step (unused: the price is the same in every step).
        soc : float or array_like
            SoCs (fractions of the capacity).

        Returns
        -------
        numpy.ndarray
            V [g CO2] at each SoC, the shape of ``soc``: negative above the target.
        """
        return self.price_g_per_soc * (self.target_soc - np.asarray(soc, float))

    def best_decision(self, t: int, co2_g_per_s, battery_power_w, soc: float, step_s: float, battery, window) -> int:
        """The candidate with the least CO2 dt + V(SoC after it) among those the pack (``battery``,
        a BatteryModel) allows from ``soc`` whose next SoC stays in ``window`` (lo, hi); -1 if none.

        Parameters
        ----------
        t : int
            The step being decided (the value does not depend on it).
        co2_g_per_s : numpy.ndarray
            The CO2 rate of each candidate decision of the step [g/s], shape (k,).
        battery_power_w : numpy.ndarray
            The battery terminal power of each candidate [W] (positive: charging), shape (k,).
        soc : float
            The SoC now (a fraction of the capacity).
        step_s : float
            The step's duration [s].
        battery : BatteryModel
            The pack's compiled model (``vehicle.battery.model``): the current of each power at
            this SoC (eq. 2.10), its limits at this SoC and the SoC after the step (eq. 2.8).
        window : tuple of float
            (lo, hi): the SoC window the next SoC must stay in.

        Returns
        -------
        int
            The index of the best candidate, or -1 if none keeps the limits and the window (or
            none has a finite value).
        """
        return int(kernels.best_candidate_priced(co2_g_per_s, battery_power_w, float(soc), float(step_s), battery,
                                                 kernels.SocWindow(*map(float, window)), float(self.price_g_per_soc),
                                                 float(self.target_soc)))


@dataclass(frozen=True)
class EndWindow:
    """V(SoC) = 0 inside [lo, hi] (within 1e-9), inf outside: the cycle's end condition.

    Parameters
    ----------
    lo : float
        The least final SoC.
    hi : float
        The largest final SoC.
    """

    lo: float
    hi: float

    def at(self, t: int, soc) -> np.ndarray:
        """V at each SoC: 0 inside the end window (within 1e-9), inf outside.

        Parameters
        ----------
        t : int
            The step (unused: the end window holds for the last step).
        soc : float or array_like
            SoCs (fractions of the capacity).

        Returns
        -------
        numpy.ndarray
            V [g CO2] at each SoC, the shape of ``soc``: 0.0 or inf.
        """
        s = np.asarray(soc, float)
        return np.where((s >= self.lo - 1e-9) & (s <= self.hi + 1e-9), 0.0, np.inf)

    def best_decision(self, t: int, co2_g_per_s, battery_power_w, soc: float, step_s: float, battery, window) -> int:
        """As :meth:`PriceLine.best_decision`, against the end window: the candidate with the least
        CO2 dt among those that keep the limits and the window and land in [lo, hi].

        Parameters
        ----------
        t : int
            The step being decided (the value does not depend on it; the end window is the last step's).
        co2_g_per_s : numpy.ndarray
            The CO2 rate of each candidate decision of the step [g/s], shape (k,).
        battery_power_w : numpy.ndarray
            The battery terminal power of each candidate [W] (positive: charging), shape (k,).
        soc : float
            The SoC now (a fraction of the capacity).
        step_s : float
            The step's duration [s].
        battery : BatteryModel
            The pack's compiled model (``vehicle.battery.model``): the current of each power at
            this SoC (eq. 2.10), its limits at this SoC and the SoC after the step (eq. 2.8).
        window : tuple of float
            (lo, hi): the SoC window the next SoC must stay in.

        Returns
        -------
        int
            The index of the best candidate, or -1 if none keeps the limits and the window (or
            none has a finite value).
        """
        return int(kernels.best_candidate_in_end_window(co2_g_per_s, battery_power_w, float(soc), float(step_s), battery,
                                                        kernels.SocWindow(*map(float, window)),
                                                        kernels.SocWindow(float(self.lo), float(self.hi))))
