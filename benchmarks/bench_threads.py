"""Threads on a quiet and on a busy machine: is the default ever slower than one thread?

    python benchmarks/bench_threads.py [--repeat 7] [--cycles NEDC,WLTC_3b] [--busy 2]

Warm runs (the numba cache loaded first) of the default `optimize` (the mixed method with its
error estimate, no conventional reference) on each cycle, in a fresh process per setting: numba's
default thread count against NUMBA_NUM_THREADS=1, first as the machine is ("quiet": whatever
else runs on it, shown by its load), then beside ``--busy`` processes that only burn CPU
(``python -c 'while True: pass'``, stopped at the end). Prints the min and the median wall time
of ``--repeat`` runs, the median CPU time of the process, and the load before each. Asserts
nothing. It measures whatever ``import workbench`` finds (PYTHONPATH=<another checkout> measures
that one).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

CHILD = r"""
import json, statistics, sys, time
from workbench import DriveCycle, Vehicle, optimize
vehicle = Vehicle.load()
out = {}
for name in sys.argv[1].split(","):
    cycle = DriveCycle.load(name)
    r = optimize(vehicle, cycle, with_reference=False)  # warm: the kernels loaded (or compiled) once
    wall, cpu = [], []
    for _ in range(int(sys.argv[2])):
        t, c = time.perf_counter(), time.process_time()
        r = optimize(vehicle, cycle, with_reference=False)
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    out[name] = {"min_s": min(wall), "median_s": statistics.median(wall), "cpu_median_s": statistics.median(cpu),
                 "co2_g_per_km": r.co2_g_per_km}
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
    p.add_argument("--repeat", type=int, default=7)
    p.add_argument("--cycles", default="NEDC,WLTC_3b")
    p.add_argument("--busy", type=int, default=2, help="processes burning CPU in the second part")
    a = p.parse_args()
    cycles = a.cycles.split(",")
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"{cores} cores; warm default optimize, {a.repeat} runs per setting; wall min / median, CPU median [s]")
    print(f"{'machine':<22} {'threads':<10} " + " ".join(f"{c:>28}" for c in cycles) + "   load before")
    burners = []
    try:
        for condition in ("as it is", f"+ {a.busy} busy processes"):
            if burners == [] and condition != "as it is":
                burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(a.busy)]
                time.sleep(2.0)  # let the scheduler see them
            for label, threads in (("default", None), ("1", "1")):
                load = os.getloadavg()[0]
                res = run(a.cycles, a.repeat, threads)
                cells = " ".join(f"{res[c]['min_s']:8.3f} / {res[c]['median_s']:6.3f} / {res[c]['cpu_median_s']:6.3f}"
                                 for c in cycles)
                print(f"{condition:<22} {label:<10} {cells}   {load:5.1f}", flush=True)
    finally:
        for b in burners:  # only the processes this script started
            b.kill()
            b.wait()
    print("g CO2/km: " + ", ".join(f"{c} {res[c]['co2_g_per_km']:.3f}" for c in cycles))


if __name__ == "__main__":
    main()
