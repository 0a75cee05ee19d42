"""DAgger (Ross, Gordon and Bagnell, "A reduction of imitation learning and structured prediction
to no-regret online learning", AISTATS 2011): the states a learned strategy drives into,
labelled by the optimum (issue 24).

A model trained on the optima's own paths has seen only the states the DP visits. In the loop
it drifts off them (a start the DP would not make, a SoC lower than the DP's, a gear held longer)
and meets states it never saw; its errors compound. DAgger lets the learned strategy drive every
training cycle again and labels each state it visits with what the optimum does *there*: the
global DP applied step by step from the learner's own state (:class:`~workbench.control.predictive.Predictive`
with the whole cycle as its horizon, a perfect preview and the slot of the step before as a
state: ``MixedSolver.backward_with_slots``, the DP's own cost-to-go over (slot, SoC), each
candidate priced against it from the SoC after the pulse of its change of slot, TR.5). The new
rows (the learner's features, the optimum's slot and split; no price of charge, which the
optimum shows only along its own path) are added to the data, the model is trained again on all
of it, and the rounds repeat.

The held-out cycles are never driven: DAgger drives the dataset's training cycles only
(``Dataset.training_cycles``), and every row it adds is checked against the split.
"""

from __future__ import annotations

import time

import numpy as np

from ..control.simulator import Strategy, simulate
from ..errors import InfeasibleError
from ..models.powertrain import CONTINUOUS_MODES, ENGINE_FUELLED
from ..progress import say
from .features import N_STATE, RoadHistory, route_profile, slot_class, split_of_torque

#: the expert's horizon [s]: beyond any cycle's end, so that its plan is the whole cycle's DP
WHOLE_CYCLE_S = 1e9
#: what a model trained with DAgger leaves unread: nothing. Trained on the optima's paths alone, a
#: model that reads the step before (the engine flag, the gear) copies it (the DP keeps both in 98 %
#: of its steps) and holds them in the loop (model.LEFT_OUT); DAgger's rows show it the states its
#: own holding leads to, labelled with when the optimum changes. Measured with `workbench learn
#: train` (the learned prior's mean gap to the DP on the two validation cycles): 1.16 % without
#: the step before and without DAgger, 1.13 % with both and 2 rounds, 0.93 % with 3 rounds. On the
#: held-out cycles 2 rounds bring the starts and shifts to the DP's and Artemis urban from +2.27 to
#: +1.39 %, but HWFET from +1.13 to +2.33 % (the gear held on the motorway): see the README.
DAGGER_LEFT_OUT = ()


def expert():
    """The optimum as a controller: the global DP (with the slot of the step before as a state)
    applied step by step from whatever state the drive is in. Its price of charge is not used
    (a horizon past the cycle's end keeps the cycle's own end condition)."""
    from ..control.predictive import Predictive

    return Predictive(horizon_s=WHOLE_CYCLE_S, price_g_per_soc=1000.0, name="the optimum, step by step")


class Labelled(Strategy):
    """``learner`` drives; ``teacher`` (default :func:`expert`) is asked at every state the drive
    reaches and its decision recorded (``features``, ``slot_class``, ``split``, a row a step). The
    row's road features are made here, on the route driven (the route ahead included, whether the
    learner reads it or not: the rows are the dataset's, as :func:`~workbench.learn.features.road_table`
    makes them), its state features are the learner's (what the step before did, its SoC)."""

    sees_route_ahead = True  # the teacher plans on the whole cycle

    def __init__(self, learner, teacher=None):
        self.learner, self.teacher = learner, teacher if teacher is not None else expert()
        self.name = f"{learner.name}, labelled by {self.teacher.name}"

    def reset(self, sim):
        self.teacher.reset(sim)
        self.learner.reset(sim)
        self.road = RoadHistory(sim.vehicle, sim.settings.step_s, route_profile(sim.cycle))
        self.features, self.slot_class, self.split = [], [], []

    def control(self, view, sim):
        taught = self.teacher.control(view, sim)
        cmd = self.learner.control(view, sim)
        t = view.step
        column, mode = sim.decode(t, taught)
        m = int(mode)
        self.features.append(np.concatenate([self.road.row(view), self.learner.x[-N_STATE:]]))
        self.slot_class.append(slot_class(taught.gear, bool(ENGINE_FUELLED[m]), sim.vehicle.n_gears))
        self.split.append(split_of_torque(sim.windows, t, column, m, taught.motor_torque_nm) if CONTINUOUS_MODES[m]
                          else np.nan)
        return cmd


def dagger_task(payload) -> dict:
    """One training cycle driven by the model's learned prior and labelled by the optimum (a
    module-level function for the sweep engine's workers): the rows, and how the drive ended."""
    from .policies import Imitation

    model, vehicle, cycle, settings = payload
    run = Labelled(Imitation(model, imitate="prior"))
    t0 = time.perf_counter()
    ended = "ok"
    try:
        simulate(vehicle, cycle, run, settings, with_reference=False)
    except InfeasibleError as e:  # the learner left the SoC window: the states before are rows all the same
        ended = f"stopped at step {e.step}: {str(e).splitlines()[0]}"
    n = len(run.slot_class)
    return {"features": np.array(run.features).reshape(n, -1), "slot_class": np.array(run.slot_class, np.int64),
            "split": np.array(run.split, float), "cycle": np.full(n, cycle.name, dtype=object), "ended": ended,
            "runtime_s": time.perf_counter() - t0}


def dagger_rows(model, data, scheduler=None, workers=None, progress: bool = True) -> dict:
    """The rows of one DAgger round: ``model``'s learned prior drives every training cycle of
    ``data`` from the SoC to sustain, and the optimum labels each state (:class:`Labelled`).
    Returns ``features``, ``slot_class``, ``split``, ``cycle`` and ``ended`` ({cycle: "ok" or
    where the drive stopped})."""
    from ..errors import InputError
    from ..studies.execution import run_tasks

    if not data.training_cycles:
        raise InputError("dagger", "dataset", "the dataset holds no training cycles to drive again (it was made by an "
                         "older workbench): make the dataset again")
    tasks = [(f"dagger:{k}:{c.name}", (model, data.vehicle, c, data.settings)) for k, c in enumerate(data.training_cycles)]
    got = run_tasks(dagger_task, tasks, scheduler=scheduler, workers=workers,
                    desc="DAgger: the learner's states labelled by the optimum", progress=progress, largest_batch=1)
    parts = [got[key] for key, _ in tasks]
    out = {k: np.concatenate([p[k] for p in parts]) for k in ("features", "slot_class", "split", "cycle")}
    out["ended"] = {p["cycle"][0] if len(p["cycle"]) else key: p["ended"] for (key, _), p in zip(tasks, parts)}
    return out


def train_with_dagger(data, rounds: int, scheduler=None, workers=None, progress: bool = True, choose: bool = True,
                      left_out=None, **train_kw):
    """A model trained on ``data`` and then ``rounds`` times on the data with DAgger's rows added
    (:func:`dagger_rows`, the last model's states); the learned prior's weight is chosen at the
    end only; ``left_out`` the features not read (default :data:`DAGGER_LEFT_OUT`, none, with
    DAgger; :data:`~workbench.learn.model.LEFT_OUT` with 0 rounds).
    Returns (model, the aggregated dataset); the model's header says what each round added
    (``dagger``)."""
    from ..errors import InputError
    from .model import LEFT_OUT, train

    if isinstance(rounds, bool) or not isinstance(rounds, int) or rounds < 0:
        raise InputError("train_with_dagger", "rounds", f"{rounds!r} is not a whole number of rounds >= 0")
    train_kw["left_out"] = left_out if left_out is not None else (DAGGER_LEFT_OUT if rounds else LEFT_OUT)
    rounds_done = []
    model = train(data, choose=choose and rounds == 0, progress=progress, **train_kw)
    for r in range(1, rounds + 1):
        agree = None
        rows = dagger_rows(model, data, scheduler=scheduler, workers=workers, progress=progress)
        if len(rows["slot_class"]):
            agree = float(np.mean(np.argmax(model.predict(rows["features"])["logits"], 1) == rows["slot_class"]))
        stopped = sorted(c for c, e in rows["ended"].items() if e != "ok")
        rounds_done.append({"round": r, "rows": int(len(rows["slot_class"])), "learner_agrees": agree, "stopped": stopped})
        if progress:
            say(f"DAgger round {r}: {len(rows['slot_class'])} states of the learner labelled by the optimum; the learner "
                f"chose the optimum's slot in {100 * (agree or 0):.1f} % of them" + (f"; stopped on {stopped}" if stopped else ""))
        data = data.extended(rows, r)
        model = train(data, choose=choose and r == rounds, progress=progress, **train_kw)
    model.header["dagger"] = rounds_done
    return model, data
