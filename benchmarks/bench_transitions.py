"""Engine starts and gear shifts priced by physics against the paper's free ones (issue 26), on
every shipped cycle the default hybrid can drive: the default optimum (mixed method, its error
estimate) with ``transitions="physics"`` and with ``"free"``, their starts and shifts, the energy
those take by physics (paid or not) and the runtime.

    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/bench_transitions.py [--cycle NEDC ...] [--json out.json]

Prints a Markdown table (the README's) and, with --json, writes the rows.
"""

from __future__ import annotations

import argparse
import json
import os
import time

from workbench.errors import WorkbenchError
from workbench.shipped import CYCLES_DIR
from workbench.solvers.optimize import optimize


def row(cycle: str, kind: str) -> dict:
    t0 = time.perf_counter()
    r = optimize(None, cycle, transitions=kind, with_reference=False)
    s = r.summary()
    c = s["counts"]
    return {"cycle": cycle, "transitions": kind, "co2_g_per_km": s["co2_g_per_km"],
            "error_estimate_g_per_km": s["co2_g_per_km_error_estimate"], "engine_starts": s["engine_starts"],
            "gear_shifts": s["gear_shifts"], "start_energy_kj": s["start_energy_j"] / 1e3,
            "shift_energy_kj": s["shift_energy_j"] / 1e3, "battery_kj": s["transition_battery_energy_j"] / 1e3,
            "soc_final": s["soc_final"], "soc_deficit": c.get("soc_deficit", 0.0),
            "runtime_s": time.perf_counter() - t0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycle", action="append", default=None)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    cycles = a.cycle or sorted(p.stem for p in CYCLES_DIR.glob("*.csv"))
    rows = []
    print("| cycle | physics g/km (bar) | starts / shifts | start kJ | shift kJ | battery kJ | free g/km | starts / shifts "
          "| by physics: battery kJ (unpaid) | physics - free | time s (physics / free) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for cycle in cycles:
        try:
            p, f = row(cycle, "physics"), row(cycle, "free")
        except WorkbenchError as e:
            print(f"| {cycle} | not driveable: {str(e).splitlines()[0][:90]} |||||||||")
            continue
        rows += [p, f]
        print(f"| {cycle} | {p['co2_g_per_km']:.3f} ({p['error_estimate_g_per_km']:.3f}) | {p['engine_starts']} / "
              f"{p['gear_shifts']} | {p['start_energy_kj']:.1f} | {p['shift_energy_kj']:+.1f} | {p['battery_kj']:+.1f} | "
              f"{f['co2_g_per_km']:.3f} | {f['engine_starts']} / {f['gear_shifts']} | {f['battery_kj']:+.1f} | "
              f"{p['co2_g_per_km'] - f['co2_g_per_km']:+.3f} | {p['runtime_s']:.1f} / {f['runtime_s']:.1f} |", flush=True)
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    if a.json:
        with open(a.json, "x") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
