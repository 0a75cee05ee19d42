"""Real-time strategies learned from the optimum (issue 24, item 2), causal strategies of the
simulator like ECMS (:class:`~workbench.control.simulator.Strategy`).

* :class:`Imitation` (``torque="imitated"``): the model's most probable gear and engine flag
  among those the step allows, and its split of the mode's window: the DP's decisions
  imitated.
* :class:`Imitation` (``torque="price"``): the gear and the engine flag imitated, the motor
  torque within them chosen by ECMS at the model's price of charge. The imitated part holds what
  a one-step ECMS cannot plan (an engine start pays now for what the run saves later); the price
  holds the torque, where a wrong prediction costs little.
* :class:`LearnedPriceECMS`: ECMS over every decision of the step at the model's price of
  charge (the DP's co-state, predicted from the features), with ECMS's usual SoC penalty.

Each sees the features of :mod:`workbench.learn.features` (a short history of the speed kept as
it drives). A model that reads the route ahead (its grade by distance: a navigation map, never
the speeds ahead) makes its strategies declare a preview of the route (``sees_route_ahead``):
they read the route's height profile once, at the start, and nothing else of it. A request the simulator would refuse (a limit, the SoC window) is counted
(``infeasible_requests``) and replaced by ECMS at the predicted price within the same gear and
engine flag, else over every decision: no limit is broken. ``speed_noise_mps`` and
``soc_noise`` add seeded Gaussian noise to the speed and the SoC the model sees (sensors), the
simulator judging the true ones. ``inference_s`` sums the model's own time (the features and the
network), ``decisions`` counts the steps.
"""

from __future__ import annotations

import time

import numpy as np

from ..control.simulator import Strategy
from ..control.strategies import ECMS, equivalence_factor_of_price
from ..errors import InfeasibleError
from ..models.powertrain import ENGINE_FUELLED
from .features import LEVEL_ROUTE, N_STATE, RoadHistory, action_mode, command_of_action, judged, route_profile, state_row
from .model import Model, load

DEADBAND = 0.02           # a split this close to 0 is 0: the motor idle (the DP's engine alone)
PRICE_RANGE = (0.25, 4.0)  # the price is kept within this share of the training's median price
DEFAULT_PRIOR_G = 0.3      # the learned prior's weight [g] where the model's file names none
PRIOR_CANDIDATES_G = (0.1, 0.2, 0.3, 0.5)  # the weights the training tries on its validation cycles


class LearnedStrategy(Strategy):
    """What the learned strategies share: the model, the features in the loop, the noise and the counts."""

    def __init__(self, model, name: str | None = None, speed_noise_mps: float = 0.0, soc_noise: float = 0.0, seed: int = 0,
                 points: int = 25):
        self.model = model if isinstance(model, Model) else load(model)
        self.sees_route_ahead = self.model.reads_route_ahead  # the simulator gives sim.cycle to such a strategy only
        self.speed_noise_mps, self.soc_noise, self.seed, self.points = float(speed_noise_mps), float(soc_noise), seed, points
        self.name = name or self.default_name()

    def default_name(self) -> str:
        return "learned"

    def reset(self, sim):
        self.model.check_vehicle(sim.vehicle, sim.settings.step_s, source=f"strategy '{self.name}'")
        route = route_profile(sim.cycle) if self.sees_route_ahead else LEVEL_ROUTE
        self.x = np.empty(len(self.model.header["features"]["names"]))   # the row, written in place each step
        self.road = RoadHistory(sim.vehicle, sim.settings.step_s, route, out=self.x[:-N_STATE])
        self.rng = np.random.default_rng(self.seed)
        self.ecms = ECMS(points=self.points)
        self.ecms.reset(sim)
        self.n_gears = sim.vehicle.n_gears
        self.infeasible_requests = 0
        self.decisions = 0
        self.inference_s = 0.0

    def infer(self, view):
        """The model's (logits, split, price) for this step, from what the sensors say."""
        t0 = time.perf_counter()
        speed = view.speed_mps + (self.rng.normal(0, self.speed_noise_mps) if self.speed_noise_mps else 0.0)
        soc = view.soc + (self.rng.normal(0, self.soc_noise) if self.soc_noise else 0.0)
        self.road.row(view, max(speed, 0.0))
        state_row(soc, view.soc_target, view.previous_slot, view.previous_gear, self.n_gears, out=self.x[-N_STATE:])
        out = self.model.predict_row(self.x)
        self.inference_s += time.perf_counter() - t0
        self.decisions += 1
        return out

    def price(self, raw_g_per_soc: float) -> float:
        lo, hi = PRICE_RANGE
        scale = self.model.costate_scale
        return float(min(max(raw_g_per_soc, lo * scale), hi * scale))

    def ecms_at(self, view, sim, price: float, keep=None, extra=None):
        s = equivalence_factor_of_price(sim.vehicle, price, view.soc)
        return self.ecms.decide(view, sim, s, view.soc_target, keep=keep, extra_cost_g=extra)

    def decisions_per_s(self) -> float:
        """The model's decisions per second of its own time (features and network)."""
        return self.decisions / self.inference_s if self.inference_s > 0 else float("nan")


IMITATE = ("all", "slot", "engine", "prior")


class Imitation(LearnedStrategy):
    """The DP's decisions imitated: ``imitate="all"`` the gear, the engine flag and the split of
    the mode's window; ``"slot"`` the gear and the engine flag, the motor torque within them by
    ECMS at the predicted price; ``"engine"`` the engine flag only, the gear and the torque by
    ECMS at the predicted price; ``"prior"`` ECMS at the predicted price over every decision, each
    charged ``prior_g`` times minus the log of the model's probability of its gear and engine flag
    (the network's confidence weighed against the grams: where it is sure, it is followed; where
    it hesitates, ECMS decides)."""

    def __init__(self, model, imitate: str = "prior", prior_g: float | None = None, **kw):
        if imitate not in IMITATE:
            from ..errors import InputError

            raise InputError("Imitation", "imitate", f"{imitate!r} is none of {IMITATE}")
        model = model if isinstance(model, Model) else load(model)
        # the prior's weight: given, else the one the training chose on its validation cycles
        self.imitate = imitate
        self.prior_g = float(model.header.get("prior_g", DEFAULT_PRIOR_G) if prior_g is None else prior_g)
        super().__init__(model, **kw)

    def default_name(self) -> str:
        what = {"all": "gear, engine and torque", "slot": "gear and engine; torque at the learned price",
                "engine": "engine; gear and torque at the learned price",
                "prior": f"ECMS at the learned price with the learned prior, {self.prior_g:g} g"}[self.imitate]
        return f"imitation ({self.model.kind}: {what})"

    def control(self, view, sim):
        logits, split, raw = self.infer(view)
        price = self.price(raw)
        G, t = self.n_gears, view.step
        if self.imitate == "prior":
            z = logits - logits.max()
            minus_log_p = np.log(np.exp(z).sum()) - z          # -log softmax, per slot class
            return self.ecms_at(view, sim, price, extra=lambda cols, modes: self.prior_g * minus_log_p[
                2 * cols + ENGINE_FUELLED[modes]])
        if self.imitate == "engine":  # the engine flag of the most probable allowed slot; ECMS chooses within it
            for cls in np.argsort(-logits):
                col, on = divmod(int(cls), 2)
                if action_mode(sim.windows, t, col, bool(on)) is None:
                    continue
                got = self.ecms_at(view, sim, price, lambda cols, modes, on=on: ENGINE_FUELLED[modes] == bool(on))
                if not self.ecms.kept:
                    self.infeasible_requests += 1  # no decision with this engine flag keeps the limits: ECMS over all
                return got
        for cls in np.argsort(-logits):
            col, on = divmod(int(cls), 2)
            gear = 0 if col == G else col + 1
            cmd = command_of_action(sim.windows, t, gear, bool(on), 0.0 if abs(split) < DEADBAND else split)
            if cmd is None:
                continue  # not allowed in this step: the next most probable
            keep = lambda cols, modes, col=col, on=on: (cols == col) & (ENGINE_FUELLED[modes] == bool(on))  # noqa: E731
            if self.imitate == "slot":
                got = self.ecms_at(view, sim, price, keep)
                if self.ecms.kept:
                    return got
            elif judged(sim, t, cmd, view.soc) is not None:
                return cmd
            self.infeasible_requests += 1  # the model's request breaks a limit here: ECMS within it, else over all
            return self.ecms_at(view, sim, price, keep)
        self.infeasible_requests += 1
        return self.ecms_at(view, sim, price)


class LearnedPriceECMS(LearnedStrategy):
    """ECMS over every decision of the step at the predicted price of charge."""

    def default_name(self) -> str:
        return f"ECMS at the learned price ({self.model.kind})"

    def control(self, view, sim):
        _, _, raw = self.infer(view)
        return self.ecms_at(view, sim, self.price(raw))


def choose_prior(model: Model, data, candidates=PRIOR_CANDIDATES_G) -> tuple[float, dict]:
    """The learned prior's weight with the least mean gap to the DP on the dataset's validation
    cycles (synthetic, never trained on; the held-out cycles are never looked at), SoC-corrected at
    the training's median price of charge: (weight, {weight: mean gap [%]}); the default weight
    and {} without validation cycles. A weight whose drive leaves the SoC window on a validation
    cycle scores inf (None in the header); where every weight does, the default is kept."""
    from ..control.simulator import simulate

    if not data.validation:
        return DEFAULT_PRIOR_G, {}
    price = model.costate_scale
    s0 = data.settings.initial_soc
    gaps = {}
    for g in candidates:
        each = []
        for cycle, rec in data.validation:
            try:
                r = simulate(data.vehicle, cycle, Imitation(model, imitate="prior", prior_g=g), data.settings,
                             with_reference=False)
            except InfeasibleError:  # it cannot drive this validation cycle within the window
                each.append(float("inf"))
                continue
            mine = r.co2_g + price * (s0 - float(r.soc[-1]))
            best = rec["co2_g"] + price * (s0 - rec["soc_final"])
            each.append(100 * (mine / best - 1))
        gaps[float(g)] = float(np.mean(each))
    best = min(gaps, key=gaps.get)
    shown = {g: (v if np.isfinite(v) else None) for g, v in gaps.items()}  # JSON has no inf
    return (best if np.isfinite(gaps[best]) else DEFAULT_PRIOR_G), shown
