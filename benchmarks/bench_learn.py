"""Decisions per second of the learned strategies (issue 24): the model's own time per decision
(the features of the step and the network, what the issue's 50 us bound is about), the whole
step of each learned strategy in the simulator (the model plus the ECMS over the step's
candidates it drives), and batch inference over a dataset's rows. Prints figures, asserts nothing.

    .venv/bin/python benchmarks/bench_learn.py [--model learn/network.npz] [--cycle WLTC_3b]

Without --model it trains a small network and the linear baseline on the NEDC's optimum (a
minute), which is enough for timings (not for accuracy)."""

from __future__ import annotations

import argparse
import time

import numpy as np

REPEATS = 3


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", action="append", default=None)
    ap.add_argument("--cycle", default="WLTC_3b")
    a = ap.parse_args()

    from workbench.control.simulator import Simulator, simulate
    from workbench.learn.dataset import dataset
    from workbench.learn.features import RoadHistory, route_profile, state_row
    from workbench.learn.model import load, train
    from workbench.learn.policies import Imitation, LearnedPriceECMS
    from workbench.solvers.optimize import load_cycle, load_vehicle

    vehicle = load_vehicle(None)
    if a.model:
        models = {m: load(m) for m in a.model}
    else:
        data = dataset(vehicle, cycles=["NEDC"], held_out=[a.cycle], synthetic=0, soc_offsets=(0.0,),
                       scheduler="synchronous", progress=False)
        models = {kind: train(data, kind=kind, epochs=10, progress=False) for kind in ("network", "linear")}
    cycle = load_cycle(a.cycle)
    sim = Simulator(vehicle, cycle)
    views = [sim.view(t, 0.6, 0) for t in range(sim.req.n_steps)]
    for name, m in models.items():
        x = np.empty(len(m.header["features"]["names"]))  # the row in place, as the strategies write it
        per = np.inf
        for _ in range(REPEATS):  # the best of a few passes: the first warms the caches up
            road = RoadHistory(vehicle, sim.settings.step_s, route_profile(cycle), out=x[:-4])
            t0 = time.perf_counter()
            for v in views:
                road.row(v)
                state_row(v.soc, v.soc_target, 4, 2, vehicle.n_gears, out=x[-4:])
                m.predict_row(x)
            per = min(per, (time.perf_counter() - t0) / len(views))
        rows = np.tile(x, (100_000, 1))
        t1 = time.perf_counter()
        m.predict(rows)
        batch = (time.perf_counter() - t1) / len(rows)
        print(f"{name} ({m.kind}, {sum(w.size for w in m.weights)} weights): features + network {1e6 * per:.1f} us a decision "
              f"({1 / per:,.0f} per second); batch of 100 000 rows {1e6 * batch:.2f} us a row")
        for st in (Imitation(m, imitate="all"), Imitation(m, imitate="slot"), Imitation(m, imitate="prior", prior_g=0.3),
                   LearnedPriceECMS(m)):
            t2 = time.perf_counter()
            simulate(vehicle, cycle, st, with_reference=False)
            whole = (time.perf_counter() - t2) / len(views)
            print(f"  {st.name}: the model {1e6 / st.decisions_per_s():.1f} us a decision; the whole step in the "
                  f"simulator {1e6 * whole:.0f} us ({1 / whole:,.0f} steps per second)")


if __name__ == "__main__":
    main()
