"""How the DP's cost grows with the battery (issue 23, item 3): the shipped plug-in wagon
(maps/plugin_wagon_cng.toml) with 1 to 6 strings of its 94 cells (3.5 to 21 kWh), a charge-depleting
trip from SoC 0.9 with a free end and the grid's CO2 counted, each solve in its own process: the
levels, the wall time (warm: the kernels compiled by a first solve that is not timed), the peak
memory of the process (ru_maxrss), the optimum with its error estimate.

Two ways to solve it:

* ``--method mixed`` (the default method): over the whole window and coarse to fine in a corridor
  (``corridor_soc``), with the corridor's optimum against the whole window's where both ran. Its
  levels follow the charge (a level is a current), so its cost grows with the pack.
* ``--method grid`` (``--soc-levels 100 --torque-points 21``): levels over the window, the
  torque on a control grid, the cost-to-go interpolated: the same levels and controls for every
  pack, so the same cost; ``--reference`` adds, per pack, the grid at four times the levels and
  the torque points (300 x 81 by default) as the converged optimum the result is measured against.

    NUMBA_NUM_THREADS=2 .venv/bin/python benchmarks/bench_plugin.py [--cycle WLTC_3b] [--strings 1,2,3,6]
        [--method mixed|grid] [--corridor 0.02] [--transitions physics] [--level-current 50]
        [--soc-levels 100 --torque-points 21 --reference] [--json out.json]

The long trips of the README: ``--cycle NREL2VAIL --strings 1,3,6 --method grid --reference``
and ``--cycle 'WLTC_3b*4' ...`` the same; with the mixed method ``--cycle NREL2VAIL --strings 3
--level-current 50`` and ``WORKBENCH_MEMORY_LIMIT_GIB=8``.

Prints a Markdown table and, with --json, writes the rows. A solve the memory limit refuses is a
row with its reason (WORKBENCH_MEMORY_LIMIT_GIB, default 2).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

CHILD = r"""
import json, resource, sys, time
from workbench.models.design import variant
from workbench.models.vehicle import Vehicle
from workbench.shipped import MAPS_DIR
from workbench.solvers.optimize import optimize
from workbench.errors import WorkbenchError

cycle, strings, corridor, transitions, level_a = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4], sys.argv[5]
method, levels, points, estimate = sys.argv[6], int(sys.argv[7]), int(sys.argv[8]), sys.argv[9] == "1"
corridor = None if corridor == "none" else float(corridor)
if method == "grid":
    level = {"method": "grid", "soc_levels": levels, "torque_points": points, "error_estimate": estimate}
else:
    level = {} if level_a == "default" else {"level_current_a": float(level_a)}
v = variant(Vehicle.load(MAPS_DIR / "plugin_wagon_cng.toml"), {"battery.strings_in_parallel": strings})
problem = dict(soc_min=0.2, soc_max=0.95, soc_initial=0.9, final_soc="free", grid_co2_g_per_kwh=400.0,
               transitions=transitions, corridor_soc=corridor, with_reference=False, **level)
from workbench.models.cycle import DriveCycle
optimize(v, DriveCycle.load(cycle).part(0, 60), **problem)  # compiles (not timed)
row = {"strings": strings, "energy_kwh": v.battery.energy_kwh, "corridor_soc": corridor, "method": method,
       "torque_points": points if method == "grid" else None, "estimate": estimate}
t0 = time.perf_counter()
try:
    r = optimize(v, cycle, **problem)
    row.update({"levels": r.settings.soc_levels + 1, "seconds": time.perf_counter() - t0, "g_per_km": r.co2_g_per_km,
                "error_estimate": r.error_estimate_g_per_km, "soc_final": float(r.soc[-1]),
                "grid_kwh": r.grid_electricity_kwh, "corridor_levels": r.counts.get("corridor_mean_levels"),
                "evaluations": r.counts.get("state_control_evaluations"),
                "widened": r.counts.get("corridor_widened")})
except WorkbenchError as e:
    row.update({"refused": str(e)[:160], "seconds": time.perf_counter() - t0})
row["peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print("ROW " + json.dumps(row))
"""


def child(cycle, strings, corridor, transitions, level_current, method="mixed", levels=0, points=0, estimate=True) -> dict:
    """One solve in its own process (its own peak memory): the row it prints."""
    out = subprocess.run([sys.executable, "-c", CHILD, cycle, str(strings), corridor, transitions, level_current, method,
                          str(levels), str(points), "1" if estimate else "0"], capture_output=True, text=True)
    line = [x for x in out.stdout.splitlines() if x.startswith("ROW ")]
    return json.loads(line[-1][4:]) if line else {"strings": strings, "corridor_soc": corridor, "refused": out.stderr[-300:]}


def grid_table(a) -> list:
    """The grid method at fixed levels and torque points for every pack, and (``--reference``)
    at four times both, the converged optimum the result is measured against."""
    rows = []
    for k in (int(x) for x in a.strings.split(",")):
        row = child(a.cycle, k, "none", a.transitions, "default", "grid", a.soc_levels, a.torque_points)
        if a.reference:
            ref = child(a.cycle, k, "none", a.transitions, "default", "grid", 3 * a.soc_levels, 4 * a.torque_points - 3,
                        estimate=False)
            row["reference"] = ref
        rows.append(row)
        print(row, flush=True)
    print(f"\n{a.cycle}, from SoC 0.9, free end, grid 400 g/kWh, transitions {a.transitions}, grid method at "
          f"{a.soc_levels} levels x {a.torque_points} torque points, with its error estimate; warm, "
          f"NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', 'all')}\n")
    print("| strings | kWh | levels | torque points | state x control evaluations | time [s] | peak [MB] | g/km | error bar "
          "| converged (levels x points) | off the converged |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        if "g_per_km" not in r:
            print(f"| {r['strings']} | {r.get('energy_kwh', float('nan')):.1f} | | | | {r.get('seconds', float('nan')):.1f} | "
                  f"{r.get('peak_mb', float('nan')):.0f} | refused: {r.get('refused', '')[:90]} | | | |")
            continue
        ref = r.get("reference") or {}
        conv = (f"{ref['g_per_km']:.3f} ({ref['levels'] - 1} x {ref['torque_points']})" if "g_per_km" in ref else "")
        off = f"{100 * (r['g_per_km'] - ref['g_per_km']) / ref['g_per_km']:+.3f} %" if "g_per_km" in ref else ""
        print(f"| {r['strings']} | {r['energy_kwh']:.1f} | {r['levels'] - 1} | {r['torque_points']} | {r['evaluations']:,} | "
              f"{r['seconds']:.1f} | {r['peak_mb']:.0f} | {r['g_per_km']:.3f} | {r['error_estimate'] or 0:.3f} | {conv} | {off} |")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycle", default="WLTC_3b")
    ap.add_argument("--strings", default="1,2,3,6")
    ap.add_argument("--corridor", default="0.02")
    ap.add_argument("--transitions", default="physics", choices=["physics", "free"])
    ap.add_argument("--level-current", default="default",
                    help="level_current_a of the solves (default: the settings'; 50 for the long trips of the README)")
    ap.add_argument("--method", default="mixed", choices=["mixed", "grid"])
    ap.add_argument("--soc-levels", type=int, default=100, help="the grid method's levels over the window")
    ap.add_argument("--torque-points", type=int, default=21, help="the grid method's torque points")
    ap.add_argument("--reference", action="store_true", help="the grid method: also its converged optimum per pack")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    if a.method == "grid":
        rows = grid_table(a)
        if a.json:
            with open(a.json, "w") as f:
                json.dump(rows, f, indent=1)
        return
    rows = []
    for k in (int(x) for x in a.strings.split(",")):
        for corridor in ("none", a.corridor):
            row = child(a.cycle, k, corridor, a.transitions, a.level_current)
            rows.append(row)
            print(row, flush=True)
    print(f"\n{a.cycle}, from SoC 0.9, free end, grid 400 g/kWh, transitions {a.transitions}, level current "
          f"{a.level_current}\n")
    print("| strings | kWh | corridor | levels | corridor levels/step | time [s] | peak [MB] | g/km | error bar | vs whole window |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    whole = {r["strings"]: r for r in rows if r.get("corridor_soc") is None and "g_per_km" in r}
    for r in rows:
        if "g_per_km" not in r:
            print(f"| {r['strings']} | {r.get('energy_kwh', float('nan')):.1f} | {r.get('corridor_soc') or '-'} | | | "
                  f"{r.get('seconds', float('nan')):.1f} | {r.get('peak_mb', float('nan')):.0f} | refused: {r.get('refused', '')[:90]} | | |")
            continue
        ref = whole.get(r["strings"])
        diff = "" if ref is None or r.get("corridor_soc") is None else f"{r['g_per_km'] - ref['g_per_km']:+.2e}"
        print(f"| {r['strings']} | {r['energy_kwh']:.1f} | {r.get('corridor_soc') or '-'} | {r['levels']} | "
              f"{r['corridor_levels'] or '-' if r.get('corridor_levels') is None else round(r['corridor_levels'])} | "
              f"{r['seconds']:.1f} | {r['peak_mb']:.0f} | {r['g_per_km']:.3f} | {r['error_estimate'] or 0:.4f} | {diff} |")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
