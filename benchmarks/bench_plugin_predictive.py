"""What the receding-horizon controller needs on a plug-in's long trip (issue 23, item 4): the
plug-in wagon with one string of cells (3.5 kWh), trips of WLTC 3b repeated, from SoC 0.9 with a
free end and the grid's CO2 counted. The DP (mixed, in its corridor) against the predictive
controller (``Predictive``, perfect preview) with horizons of seconds and the charge left at the
horizon priced

- at the grid's price (what the electricity that puts it back costs in CO2, per unit of SoC over
  the window: the controller knows nothing of the trip), and
- at the best constant price for the trip (the least g/km of a sweep of prices: what an oracle
  that knew the whole trip would give it, the "price of charge for the whole trip").

    .venv/bin/python benchmarks/bench_plugin_predictive.py [--repeats 1,2,4] [--horizons 10,60]
        [--factors 1.0,1.1,1.25,1.5,1.75,2.0] [--level-current 10] [--json out.json]

Prints a Markdown table of g/km (the grid's CO2 included), the controller's excess over the DP,
the final SoC and the wall time of each drive.
"""

from __future__ import annotations

import argparse
import json
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", default="1,2,4")
    ap.add_argument("--horizons", default="10,60")
    ap.add_argument("--factors", default="1.0,1.1,1.25,1.5,1.75,2.0", help="prices swept, times the grid's")
    ap.add_argument("--level-current", type=float, default=10.0)
    ap.add_argument("--grid", type=float, default=400.0, help="the grid's CO2 intensity [g/kWh]")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()

    import workbench as wb
    from workbench.control.predictive import Predictive
    from workbench.control.simulator import simulate
    from workbench.models.design import variant
    from workbench.solvers.base import grid_price_g_per_soc
    from workbench.solvers.settings import Settings

    vehicle = variant(wb.Vehicle.load("plugin_wagon_cng"), {"battery.strings_in_parallel": 1})
    base = dict(soc_min=0.2, soc_max=0.95, soc_initial=0.9, final_soc="free", step_s=1.0,
                level_current_a=a.level_current, grid_co2_g_per_kwh=a.grid)
    settings = Settings(**base)
    grid_price = grid_price_g_per_soc(vehicle, settings)  # g per unit of SoC: recharging from the bottom
    print(f"{vehicle.name}, {vehicle.battery.energy_kwh:.2f} kWh; the grid's price {grid_price:.0f} g per unit of SoC "
          f"({a.grid:g} g/kWh)")
    rows = []
    for repeats in (int(x) for x in a.repeats.split(",")):
        trip = wb.trip(["WLTC_3b"] * repeats, name=f"WLTC_3b x {repeats}")
        t0 = time.perf_counter()
        dp = wb.optimize(vehicle, trip, corridor_soc=0.05, with_reference=False, **base)
        rows.append({"trip": trip.name, "controller": "DP (corridor)", "g_per_km": dp.co2_g_per_km,
                     "error_estimate": dp.error_estimate_g_per_km, "soc_final": float(dp.soc[-1]),
                     "seconds": time.perf_counter() - t0})
        print(rows[-1], flush=True)
        for horizon in (float(x) for x in a.horizons.split(",")):
            sweep = {}
            for factor in (float(x) for x in a.factors.split(",")):
                t0 = time.perf_counter()
                r = simulate(vehicle, trip, Predictive(horizon_s=horizon, price_g_per_soc=factor * grid_price), settings)
                sweep[factor] = (r.co2_g_per_km, float(r.soc[-1]), time.perf_counter() - t0)
                print(f"  {trip.name} {horizon:g} s x{factor:g}: {sweep[factor]}", flush=True)
            best = min(sweep, key=lambda f: sweep[f][0])
            for label, factor in (("grid's price", 1.0), (f"best price (x{best:g} the grid's)", best)):
                if factor not in sweep:
                    continue
                g, soc, s = sweep[factor]
                rows.append({"trip": trip.name, "controller": f"predictive {horizon:g} s, {label}", "g_per_km": g,
                             "above_dp_percent": 100 * (g / dp.co2_g_per_km - 1), "soc_final": soc, "seconds": s})
    print("\n| trip | controller | g/km | above the DP | final SoC | s |\n|---|---|---|---|---|---|")
    for r in rows:
        g = f"{r['g_per_km']:.2f}" + (f" (+0/-{r['error_estimate']:.2f})" if r.get("error_estimate") is not None else "")
        above = f"{r['above_dp_percent']:+.2f} %" if "above_dp_percent" in r else ""
        print(f"| {r['trip']} | {r['controller']} | {g} | {above} | {r['soc_final']:.3f} | {r['seconds']:.1f} |")
    if a.json:
        with open(a.json, "x") as f:  # never over a file that is there
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
