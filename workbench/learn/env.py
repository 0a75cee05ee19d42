"""A ``gymnasium.Env`` where learned controllers meet the DP optimum (issue 24, item 4).

The environment steps :class:`~workbench.control.simulator.Simulator`, the causal simulator
every strategy runs in, with the models and limits the DP uses: a command is judged by
``Simulator.evaluate`` (the power train's windows, the pack's current and power limits, the SoC
window, the pulse of an engine start or a gear shift, TR.1-TR.5), so no policy can break a limit.
A request the power train refuses is counted (``info["infeasible_requests"]``) and replaced by
the cheapest feasible command of the step at the episode's price of charge (a one-step ECMS over
the windows), so that an episode always reaches the end of its cycle.

* **Episode**: one drive cycle, chosen by the seeded ``np_random`` among ``cycles`` (or named in
  ``reset(options={"cycle": ...})``); one step of the cycle per ``step``.
* **Observation** (float32, :meth:`HybridEnv.observation_names`): the features of
  :mod:`workbench.learn.features`, the same a learned policy is trained on: the road of the step
  (speed, acceleration, grade, standstill, per gear the required torque, the input speed and
  whether the gear can drive it), a short history of the speed, and the state (SoC, SoC minus the
  SoC to sustain, whether the engine ran and the gear of the step before). Causal: nothing of a
  later step.
* **Action**: ``{"gear": 0..G (0 neutral), "engine_on": 0 | 1, "split": [-1, 1]}``
  (:func:`~workbench.learn.features.command_of_action`). The split places the motor torque in
  the window of the mode the gear and the engine flag select: 0 the torque of the window nearest
  0 (the motor idle, without current, where the window holds 0), -1 its lower end (the most
  charging), +1 its upper (the most assisting), linear in between. Engine on: hybrid (the engine
  alone where the motor cannot share), at standstill charging. Engine off: electric driving, or
  recuperation where the step brakes (friction braking where the motor cannot take any), at
  standstill off.
* **Reward**: minus the step's CO2 [g] and the charge it spent, priced at ``price_g_per_soc`` [g
  per unit of SoC]: r_t = -(CO2_t + price (SoC_t - SoC_t+1)). The return of an episode is minus
  its SoC-corrected CO2 [g], the figure :func:`workbench.control.compare.compare` ranks
  strategies by. The default price is the DP optimum's marginal cost of charge on the cycle
  (:func:`~workbench.control.compare.soc_correction_factor`).
* **Reference**: :meth:`HybridEnv.reference_return` is the DP optimum's return on the same
  episode (its SoC-corrected CO2, negated, with its error bar); the last step's ``info`` carries it.
"""

from __future__ import annotations

import numpy as np

try:
    import gymnasium as gym
    from gymnasium import spaces
except ImportError as e:  # the core stays light: learning is an extra
    raise ImportError("workbench.learn.env needs gymnasium: pip install 'hev-workbench[learn]'") from e

from ..control.compare import soc_correction_factor
from ..control.simulator import Command, Simulator
from ..errors import InfeasibleError, InputError
from ..models.cycle import DriveCycle
from ..models.powertrain import ENGINE_FUELLED, Mode
from ..solvers.optimize import load_cycle, load_vehicle, optimize
from ..solvers.settings import Settings
from ..units import KM_PER_M
from .features import OBS_BOUND, command_of_action, feature_names, judged, road_table, route_profile, state_row

FALLBACK_POINTS = 5        # the fallback's torques across each continuous window


class HybridEnv(gym.Env):
    """The hybrid over a drive cycle as a reinforcement-learning environment.

    Parameters
    ----------
    vehicle : Vehicle or str, optional
        The hybrid (default: the shipped wagon).
    cycles : str, DriveCycle or sequence of them
        The episodes' cycles (at least one); ``reset`` picks one with the environment's seeded
        random generator unless ``options={"cycle": name or index}``.
    settings : Settings, optional
        The step, the SoC window and the initial SoC; the DP reference solves the same problem.
    price_g_per_soc : float, optional
        The price of a unit of SoC in the reward [g CO2], finite and > 0; default the DP optimum's
        marginal cost of charge on each cycle (two DP solves per cycle, once).
    reference : bool
        Put the DP optimum's return in the last step's ``info`` (a DP solve per cycle, once).

    Raises
    ------
    InputError
        No cycle, a cycle or vehicle that cannot be loaded, a price that is not a positive number,
        settings with the grid's electricity or prices counted (not in the reward yet).
    """

    metadata = {"render_modes": []}

    def __init__(self, vehicle=None, cycles=("NEDC",), settings: Settings | None = None,
                 price_g_per_soc: float | None = None, reference: bool = True):
        super().__init__()
        self.vehicle = load_vehicle(vehicle)
        if isinstance(cycles, (str, DriveCycle)):
            cycles = (cycles,)
        cycles = list(cycles)
        if not cycles:
            raise InputError("HybridEnv", "cycles", "no cycle: an episode is one drive cycle")
        self.cycles = [load_cycle(c) for c in cycles]
        self.settings = settings or Settings()
        if self.settings.grid_co2_g_per_kwh is not None or self.settings.fuel_price_eur_per_kg is not None:
            raise InputError("HybridEnv", "settings", "a charge-depleting objective (grid_co2_g_per_kwh or the prices) is "
                             "not in the reward yet: it prices charge at the charge-sustaining DP's marginal cost")
        if price_g_per_soc is not None and (isinstance(price_g_per_soc, bool) or not isinstance(price_g_per_soc, (int, float))
                                            or not (0 < price_g_per_soc < float("inf"))):
            raise InputError("HybridEnv", "price_g_per_soc", f"{price_g_per_soc!r} is not a positive finite price [g per "
                             "unit of SoC]")
        self.price_given = None if price_g_per_soc is None else float(price_g_per_soc)
        self.with_reference = bool(reference)
        G = self.vehicle.n_gears
        self.n_gears = G
        self.action_space = spaces.Dict({"gear": spaces.Discrete(G + 1), "engine_on": spaces.Discrete(2),
                                         "split": spaces.Box(-1.0, 1.0, (1,), np.float32)})
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (len(feature_names(G)),), np.float32)
        self._sims, self._prices, self._references, self._roads = {}, {}, {}, {}
        self._episode = None

    # ------------------------------------------------------------------ the episodes' cycles
    def _index(self, which) -> int:
        if isinstance(which, (int, np.integer)) and not isinstance(which, bool) and 0 <= which < len(self.cycles):
            return int(which)
        names = [c.name for c in self.cycles]
        if isinstance(which, str) and which in names:
            return names.index(which)
        raise InputError("HybridEnv", "reset options 'cycle'", f"{which!r} is none of the episodes' cycles {names}")

    def simulator(self, which=0) -> Simulator:
        """The simulator of one of the episodes' cycles (by index or name), made once."""
        k = self._index(which)
        if k not in self._sims:
            self._sims[k] = Simulator(self.vehicle, self.cycles[k], self.settings)
        return self._sims[k]

    def price(self, which=0) -> float:
        """The reward's price of a unit of SoC on one of the cycles [g CO2]."""
        k = self._index(which)
        if k not in self._prices:
            self._prices[k] = self.price_given if self.price_given is not None else float(
                soc_correction_factor(self.vehicle, self.cycles[k], self.settings))
        return self._prices[k]

    def reference_return(self, which=0) -> dict:
        """The DP optimum on one of the cycles, in the reward's terms: ``return`` (minus its CO2 and
        the charge it spent at the episode's price [g]), ``error_bar`` [g] (the optimum may be that
        much lower: the return that much higher), ``co2_g_per_km`` and ``soc_final``."""
        k = self._index(which)
        if k not in self._references:
            r = optimize(self.vehicle, self.cycles[k], self.settings, with_reference=False)
            price = self.price(k)
            km = r.distance_m * KM_PER_M
            bar = (r.error_estimate_g_per_km or 0.0) * km
            self._references[k] = {"return": -(r.co2_g + price * (float(r.soc[0]) - float(r.soc[-1]))), "error_bar": bar,
                                   "co2_g_per_km": float(r.co2_g_per_km), "soc_final": float(r.soc[-1])}
        return self._references[k]

    # ------------------------------------------------------------------ gymnasium's interface
    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - {"cycle"}
        if unknown:
            raise InputError("HybridEnv", "reset options", f"unknown {sorted(unknown)}: the only option is 'cycle'")
        k = self._index(options["cycle"]) if "cycle" in options else int(self.np_random.integers(len(self.cycles)))
        sim = self.simulator(k)
        self._episode = {"cycle": k, "t": 0, "soc": float(sim.settings.initial_soc), "slot": int(sim.transitions.initial_slot),
                         "gear": 0, "u1": 0.0, "co2_g": 0.0, "return": 0.0, "infeasible": 0}
        return self._observation(), {"cycle": sim.cycle.name, "steps": sim.req.n_steps}

    def step(self, action):
        ep = self._episode
        if ep is None or ep["t"] >= self.simulator(ep["cycle"]).req.n_steps:
            raise InputError("HybridEnv", "step", "call reset() first: the episode has ended or not begun")
        sim, t = self.simulator(ep["cycle"]), ep["t"]
        price = self.price(ep["cycle"])
        cmd = self._command(sim, t, action)
        e = self._judge(sim, t, cmd) if cmd is not None else None
        refused = e is None
        if refused:
            ep["infeasible"] += 1
            cmd, e = self._fallback(sim, t, price)
        reward = -(e["co2_g"] + price * (ep["soc"] - e["soc_next"]))
        ep.update(t=t + 1, soc=float(e["soc_next"]), slot=int(e["slot"]), gear=int(cmd.gear), u1=float(e["polarisation_next_v"]))
        ep["co2_g"] += e["co2_g"]
        ep["return"] += reward
        terminated = ep["t"] == sim.req.n_steps
        info = {"co2_g": float(e["co2_g"]), "mode": Mode(int(e["mode"])).name, "infeasible_request": refused}
        if terminated:
            km = sim.req.distance_m * KM_PER_M
            info.update(episode_co2_g=ep["co2_g"], soc_final=ep["soc"], episode_return=ep["return"],
                        infeasible_requests=ep["infeasible"],
                        soc_corrected_g_per_km=-ep["return"] / km if km > 0 else None)
            if self.with_reference:
                info["dp_reference"] = self.reference_return(ep["cycle"])
        return self._observation(), float(reward), terminated, False, info

    # ------------------------------------------------------------------ observation and action
    @classmethod
    def observation_names(cls, n_gears: int) -> list[str]:
        """What each entry of the observation is: the features of :mod:`workbench.learn.features`."""
        return feature_names(n_gears)

    def road(self, which=0) -> np.ndarray:
        """The road features of every step of one of the cycles (:func:`~workbench.learn.features.road_table`), made once."""
        k = self._index(which)
        if k not in self._roads:
            sim = self.simulator(k)
            self._roads[k] = road_table(sim.req, sim.driveable, self.vehicle, route_profile(sim.cycle))
        return self._roads[k]

    def _observation(self) -> np.ndarray:
        ep = self._episode
        sim = self.simulator(ep["cycle"])
        t = min(ep["t"], sim.req.n_steps - 1)  # after the last step: its features, the SoC reached
        x = np.concatenate([self.road(ep["cycle"])[t],
                            state_row(ep["soc"], sim.settings.initial_soc, ep["slot"], ep["gear"], self.n_gears)])
        return x.astype(np.float32)

    def _command(self, sim: Simulator, t: int, action) -> Command | None:
        """The command an action asks for at step t (:func:`~workbench.learn.features.command_of_action`);
        None where its gear or mode is not allowed."""
        try:
            g, on, u = int(action["gear"]), bool(int(action["engine_on"])), float(np.ravel(action["split"])[0])
        except (KeyError, TypeError, ValueError, IndexError) as err:
            raise InputError("HybridEnv", "action", f"{action!r} is not {{'gear': 0..{self.n_gears}, 'engine_on': 0 or 1, "
                             f"'split': [-1..1]}} ({err})") from None
        return command_of_action(sim.windows, t, g, on, u)

    def _judge(self, sim: Simulator, t: int, cmd: Command) -> dict | None:
        """The simulator's judgement of a command (its numbers), None where it breaks a rule, a
        limit or the SoC window."""
        ep = self._episode
        return judged(sim, t, cmd, ep["soc"], polarisation_v=ep["u1"], previous_slot=ep["slot"])

    def _fallback(self, sim: Simulator, t: int, price: float):
        """The cheapest feasible command of step t at the price of charge among the step's
        candidates (``PowertrainWindows.candidates``: every allowed column and mode,
        FALLBACK_POINTS torques across a continuous window): what the step does when the policy's
        request is refused."""
        win, soc = sim.windows, self._episode["soc"]
        best = None
        for c, m, te in zip(*win.candidates(t, FALLBACK_POINTS)):
            gear = 0 if c == win.neutral else int(c) + 1
            cmd = Command(gear=gear, motor_torque_nm=float(te), engine_on=bool(ENGINE_FUELLED[m]), mode=Mode(int(m)))
            e = self._judge(sim, t, cmd)
            if e is not None:
                cost = e["co2_g"] + price * (soc - e["soc_next"])
                if best is None or cost < best[0]:
                    best = (cost, cmd, e)
        if best is None:
            raise InfeasibleError(f"{sim.cycle.name}: {sim.where(t)}: no command of the power train can take this step "
                                  f"from SoC {soc:.4f}", step=t)
        return best[1], best[2]

