"""Accuracy per second: every method at several resolutions against a converged reference.

    python benchmarks/bench_accuracy.py [--quick] [--cycles NEDC,WLTC_3b,NREL2VAIL]

For each cycle: g CO2/km, the error against the converged reference (the mixed method at a level
current of 1 A, 4320 levels for the default vehicle; on the NEDC also 0.25 A, 17 280 levels),
the error estimate the result carries, the warm runtime (the best of two runs, error estimate
included where the method computes it), and the peak memory of the arrays it allocates
(tracemalloc, numpy's allocations). Prints a table; asserts nothing.
"""

from __future__ import annotations

import argparse
import sys
import time
import tracemalloc
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

CONVERGED_NEDC_0_25_A = 80.1864  # the mixed method at 0.25 A per level (17 280 levels), 27 s; still falling ~0.004 per halving


#: the methods compared on the paper's model: starts and shifts free (the exact method takes only
#: those; with them priced the mixed method's reference at 4320 levels would need 12 times the
#: cost-to-go's memory, about 1 GB on the NEDC)
TRANSITIONS = "free"


def run(vehicle, cycle, **settings):
    from workbench import optimize

    settings.setdefault("transitions", TRANSITIONS)
    tracemalloc.start()  # the first run warms up (compiled, files cached) and measures the memory
    r = optimize(vehicle, cycle, with_reference=False, **settings)
    peak = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
    times = []
    for _ in range(2):  # untraced: tracemalloc slows every allocation down
        t0 = time.perf_counter()
        r = optimize(vehicle, cycle, with_reference=False, **settings)
        times.append(time.perf_counter() - t0)
    return r, min(times), peak


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="the NEDC only, fewer resolutions")
    p.add_argument("--cycles", default="NEDC,WLTC_3b,NREL2VAIL")
    a = p.parse_args()
    from workbench import DriveCycle, Vehicle, optimize

    vehicle = Vehicle.load()
    cycles = ["NEDC"] if a.quick else a.cycles.split(",")
    print(f"{'cycle':<10} {'method':<7} {'levels':>6} {'torques':>7} {'g/km':>9} {'error':>8} {'err %':>7} {'estimate':>8} "
          f"{'time s':>7} {'peak MB':>8}")
    for name in cycles:
        cycle = DriveCycle.load(name)
        ref = optimize(vehicle, cycle, level_current_a=1.0, with_reference=False, error_estimate=False,
                       transitions=TRANSITIONS).co2_g_per_km
        if name == "NEDC":
            ref = min(ref, CONVERGED_NEDC_0_25_A)
        cases = [("mixed", dict(soc_levels=n)) for n in ((270, 540, 1080) if a.quick else (135, 270, 540, 1080, 2160))]
        cases += [("exact", dict(soc_levels=n, error_estimate=False)) for n in ((1000,) if a.quick else (1000, 2000, 4000))]
        cases += [("grid", dict(soc_levels=n, torque_points=21, error_estimate=False)) for n in ((200,) if a.quick else (100, 200, 400))]
        if not a.quick:
            cases.append(("grid", dict(soc_levels=1000, torque_points=51, error_estimate=False)))
        for method, s in cases:
            r, dt, peak = run(vehicle, cycle, method=method, **s)
            err = r.co2_g_per_km - ref
            est = "" if r.error_estimate_g_per_km is None else f"{r.error_estimate_g_per_km:8.3f}"
            print(f"{name:<10} {method:<7} {r.settings.soc_levels:>6} {s.get('torque_points', ''):>7} {r.co2_g_per_km:9.3f} "
                  f"{err:8.3f} {100 * err / ref:7.3f} {est:>8} {dt:7.2f} {peak:8.0f}", flush=True)
        print(f"{name:<10} reference (mixed, 1 A per level{', and 0.25 A' if name == 'NEDC' else ''}): {ref:.4f} g/km", flush=True)


if __name__ == "__main__":
    main()
