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
    """V(SoC) = price_g_per_soc (target_soc - SoC) [g CO2]: the charge left priced linearly."""

    price_g_per_soc: float
    target_soc: float

    def at(self, t: int, soc) -> np.ndarray:
        """V at each SoC (the step does not matter)."""
        return self.price_g_per_soc * (self.target_soc - np.asarray(soc, float))

    def best_decision(self, t: int, co2_g_per_s, battery_power_w, soc: float, step_s: float, battery, window) -> int:
        """The candidate with the least CO2 dt + V(SoC after it) among those the pack (``battery``,
        a BatteryModel) allows from ``soc`` whose next SoC stays in ``window`` (lo, hi); -1 if none."""
        return int(kernels.best_candidate_priced(co2_g_per_s, battery_power_w, float(soc), float(step_s), battery,
                                                 kernels.SocWindow(*map(float, window)), float(self.price_g_per_soc),
                                                 float(self.target_soc)))


@dataclass(frozen=True)
class EndWindow:
    """V(SoC) = 0 inside [lo, hi] (within 1e-9), inf outside: the cycle's end condition."""

    lo: float
    hi: float

    def at(self, t: int, soc) -> np.ndarray:
        s = np.asarray(soc, float)
        return np.where((s >= self.lo - 1e-9) & (s <= self.hi + 1e-9), 0.0, np.inf)

    def best_decision(self, t: int, co2_g_per_s, battery_power_w, soc: float, step_s: float, battery, window) -> int:
        """As :meth:`PriceLine.best_decision`, against the end window."""
        return int(kernels.best_candidate_in_end_window(co2_g_per_s, battery_power_w, float(soc), float(step_s), battery,
                                                        kernels.SocWindow(*map(float, window)),
                                                        kernels.SocWindow(float(self.lo), float(self.hi))))
