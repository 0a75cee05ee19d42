"""What preview is worth, and what it costs to compute: the predictive controller
(workbench.control.Predictive) over its horizon on the NEDC, the WLTC and the NREL-to-Vail route,
next to the DP, tuned ECMS and A-ECMS. Prints the tables (SoC-corrected g/km, the share of the
DP's saving captured, ms per decision) and the runtime of each study; does not assert.

    python benchmarks/bench_preview.py [CYCLE ...] [--horizons 0,5,10,20,60,120,300,whole] [--preview perfect]
                                       [--scheduler synchronous|local]

Run it with NUMBA_NUM_THREADS=1 for the one-core figures (the controller plans with one thread
anyway; the DP and the price of charge use all cores otherwise).
"""

import argparse
import os
import sys
import time

import pandas as pd

from workbench import Vehicle
from workbench.studies import preview_study
from workbench.studies.analysis import WHOLE_CYCLE


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("cycles", nargs="*", default=["NEDC", "WLTC_3b", "NREL2VAIL"])
    ap.add_argument("--horizons", default="0,5,10,20,60,120,300,whole")
    ap.add_argument("--preview", default="perfect")
    ap.add_argument("--scheduler", default="synchronous",
                    help="synchronous (one after the other: the one-core figures with NUMBA_NUM_THREADS=1) or local "
                         "(a Dask worker per core, as `workbench preview` runs by default)")
    a = ap.parse_args(argv)
    horizons = [WHOLE_CYCLE if h == "whole" else float(h) for h in a.horizons.split(",")]
    vehicle = Vehicle.load()
    print(f"numba threads: {os.environ.get('NUMBA_NUM_THREADS', 'all')}; preview {a.preview}; horizons {a.horizons}")
    for cycle in a.cycles:
        t0 = time.perf_counter()
        df = preview_study(vehicle, cycle, horizons, a.preview, scheduler=a.scheduler)
        took = time.perf_counter() - t0
        df["decisions/s"] = 1000.0 / df["ms_per_decision"]
        base = df.attrs["battery_unused_g_per_km"]
        print(f"\n{cycle}: price of charge {df.attrs['price_g_per_soc']:.0f} g per unit SoC; "
              f"battery unused {'n/a' if base is None else f'{base:.2f} g/km'}; study {took:.0f} s")
        cols = ["strategy", "corrected_g_per_km", "saving_captured_percent", "preview_gain_percent", "ms_per_decision",
                "decisions/s", "longest_plan_ms", "runtime_s"]
        with pd.option_context("display.width", 200, "display.max_columns", 20):
            print(df[cols].to_string(index=False, float_format=lambda x: f"{x:.2f}", na_rep=""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
