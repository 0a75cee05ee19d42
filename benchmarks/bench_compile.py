"""The first call: `workbench optimize` (the default vehicle on the NEDC) in a fresh process on an
empty numba cache, and a second process on that cache. Prints, asserts nothing.

    python benchmarks/bench_compile.py [--repeat 3] [-- <workbench optimize options>]

For each of ``--repeat`` empty caches (temporary folders): the wall time and the CPU time (user +
sys) of the whole process, the compile time of each kernel (CPU seconds of its first call, its
callees included where it compiles them first: numba's compile events), and then a second process
on the same cache (it must compile nothing: numba's cache misses). The least of the repeats is the
figure to quote (other work on the machine only adds); the machine's load is printed beside each.
It measures whatever ``import workbench`` finds (PYTHONPATH=<another checkout> measures that one).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

CHILD = r"""
import contextlib, io, json, sys, time
from numba.core import event

depth, compile_cpu = [], {}


class Timer(event.Listener):
    def on_start(self, ev):
        depth.append(time.process_time())

    def on_end(self, ev):
        started = depth.pop()
        if not depth:  # a kernel called from Python (its callees are inside it)
            name = getattr(getattr(ev.data.get("dispatcher"), "py_func", None), "__name__", "?")
            compile_cpu[name] = compile_cpu.get(name, 0.0) + time.process_time() - started


event.register("numba:compile", Timer())
from workbench.cli import main
from workbench.solvers import kernels

err = io.StringIO()
with contextlib.redirect_stdout(io.StringIO()) as out, contextlib.redirect_stderr(err):
    rc = main(["optimize", *sys.argv[1:]])
co2 = next((line.strip() for line in out.getvalue().splitlines() if line.strip().startswith("CO2 ")), "")
misses = {n: sum(d.stats.cache_misses.values()) for n, d in vars(kernels).items() if hasattr(d, "stats")}
print(json.dumps({"rc": rc, "compile_cpu_s": compile_cpu, "cache_misses": sum(misses.values()), "co2": co2,
                  "said": [line for line in err.getvalue().splitlines() if "compiling" in line]}))
"""


def child(cache_dir: str, options: list[str]) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    before = os.times()
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", CHILD, *options], env=env, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    after = os.times()
    res = json.loads(out.stdout.strip().splitlines()[-1])
    res["wall_s"] = wall
    res["cpu_s"] = (after.children_user - before.children_user) + (after.children_system - before.children_system)
    return res


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("options", nargs="*", help="options of `workbench optimize` (after --)")
    a = p.parse_args()
    runs = []
    for i in range(a.repeat):
        with tempfile.TemporaryDirectory(prefix="workbench-numba-") as cache:
            load = os.getloadavg()[0]
            cold = child(cache, a.options)
            warm = child(cache, a.options)
        runs.append(cold)
        kernels = sorted(cold["compile_cpu_s"].items(), key=lambda kv: -kv[1])
        print(f"run {i + 1}: load {load:4.1f}  first process {cold['wall_s']:6.2f} s wall, {cold['cpu_s']:6.2f} s CPU "
              f"(compiling {sum(cold['compile_cpu_s'].values()):5.2f} s)  second process {warm['wall_s']:5.2f} s wall, "
              f"{warm['cpu_s']:5.2f} s CPU, {warm['cache_misses']} kernels compiled", flush=True)
        print("       " + ", ".join(f"{n} {s:.2f}" for n, s in kernels))
    print(f"least of {a.repeat}: first call {min(r['wall_s'] for r in runs):.2f} s wall, "
          f"{min(r['cpu_s'] for r in runs):.2f} s CPU; {runs[0]['co2']}")
    print(f"said: {runs[0]['said']}")


if __name__ == "__main__":
    main()
