"""Threads on a quiet and on a busy machine: is the default ever slower than one thread?

    python benchmarks/bench_threads.py [--repeat 7] [--cycles NEDC,WLTC_3b] [--busy 2]

Warm runs (the numba cache loaded first) of the default `optimize` (the mixed method with its
error estimate, no conventional reference) on each cycle, in a fresh process per setting: numba's
default thread count against NUMBA_NUM_THREADS=1, first as the machine is ("quiet": whatever
else runs on it, shown by its load), then beside ``--busy`` processes that only burn CPU
(``python -c 'while True: pass'``, stopped at the end). The two settings take turns, ``--rounds``
processes each of ``--repeat`` runs, so that the machine's other work weighs on both alike.
Prints the min and the median wall time, the median CPU time of the process, how many runs had
their coarser solves in a second thread, and the load. Asserts nothing. It measures whatever ``import workbench`` finds (PYTHONPATH=<another checkout> measures
that one).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

CHILD = r"""
import importlib, json, statistics, sys, time
from workbench import DriveCycle, Vehicle, optimize
vehicle = Vehicle.load()
out = {}
beside = []  # the runs whose coarser solves went to a second thread (where the code has them)
entry = importlib.import_module("workbench.solvers.optimize")
if hasattr(entry, "coarse_solves_beside"):
    real = entry.coarse_solves_beside
    entry.coarse_solves_beside = lambda problem: beside.append(real(problem)) or beside[-1]
for name in sys.argv[1].split(","):
    cycle = DriveCycle.load(name)
    r = optimize(vehicle, cycle, with_reference=False)  # warm: the kernels loaded (or compiled) once
    wall, cpu = [], []
    beside.clear()
    for _ in range(int(sys.argv[2])):
        t, c = time.perf_counter(), time.process_time()
        r = optimize(vehicle, cycle, with_reference=False)
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    out[name] = {"wall_s": wall, "cpu_s": cpu, "co2_g_per_km": r.co2_g_per_km,
                 "beside": sum(b is not None for b in beside[-len(wall):])}
print(json.dumps(out))
"""


def run(cycles: str, repeat: int, threads: str | None) -> dict:
    env = dict(os.environ)
    env.pop("NUMBA_NUM_THREADS", None)
    if threads is not None:
        env["NUMBA_NUM_THREADS"] = threads
    out = subprocess.run([sys.executable, "-c", CHILD, cycles, str(repeat)], env=env, capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--repeat", type=int, default=7, help="runs per process")
    p.add_argument("--rounds", type=int, default=2, help="processes per setting, the settings taking turns")
    p.add_argument("--cycles", default="NEDC,WLTC_3b")
    p.add_argument("--busy", type=int, default=2, help="processes burning CPU in the second part")
    a = p.parse_args()
    cycles = a.cycles.split(",")
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"{cores} cores; warm default optimize, {a.rounds} x {a.repeat} runs per setting (the settings taking turns); "
          "wall min / median, CPU median [s]; runs with the coarser solves beside")
    print(f"{'machine':<22} {'threads':<10} " + " ".join(f"{c:>34}" for c in cycles) + "   load")
    burners = []
    try:
        for condition in ("as it is", f"+ {a.busy} busy processes"):
            if condition != "as it is":
                burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(a.busy)]
                time.sleep(2.0)  # let the scheduler see them
            settings = (("default", None), ("1", "1"))
            runs = {label: [] for label, _ in settings}
            loads = []
            for _ in range(a.rounds):
                for label, threads in settings:
                    loads.append(os.getloadavg()[0])
                    runs[label].append(run(a.cycles, a.repeat, threads))
            for label, _ in settings:
                cells = []
                for c in cycles:
                    wall = [w for r in runs[label] for w in r[c]["wall_s"]]
                    cpu = [x for r in runs[label] for x in r[c]["cpu_s"]]
                    beside = sum(r[c]["beside"] for r in runs[label])
                    cells.append(f"{min(wall):7.3f} / {statistics.median(wall):6.3f} / {statistics.median(cpu):6.3f} "
                                 f"{beside:2d}/{len(wall)}")
                print(f"{condition:<22} {label:<10} {' '.join(cells)}   {min(loads):.1f}-{max(loads):.1f}", flush=True)
    finally:
        for b in burners:  # only the processes this script started
            b.kill()
            b.wait()
    last = runs["1"][-1]
    print("g CO2/km: " + ", ".join(f"{c} {last[c]['co2_g_per_km']:.3f}" for c in cycles))


if __name__ == "__main__":
    main()
