"""Design-study throughput on Dask: solves per second with 1 and 2 local workers (and in this
process), the scheduler's overhead per task, the memory of a worker. Prints figures, asserts
nothing; benchmarks/README.md turns them into the scale plan.

    .venv/bin/python benchmarks/bench_sweep.py [--variants 16] [--cycle NEDC]
"""

from __future__ import annotations

import argparse
import os
import time

from workbench import DriveCycle, Vehicle
from workbench.models.design import variant
from workbench.studies.design import solve_task, task_key
from workbench.studies.execution import WarmUp, batch_size, open_client, run_tasks
from workbench.solvers import Settings


def _noop(x):
    return x


def _rss_mib():
    import psutil

    return psutil.Process().memory_info().rss / 2**20


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", type=int, default=16)
    ap.add_argument("--cycle", default="NEDC")
    a = ap.parse_args()
    base = Vehicle.load()
    cycle = DriveCycle.load(a.cycle)
    settings = Settings()
    scales = [0.4 + 0.8 * i / max(1, a.variants - 1) for i in range(a.variants)]
    tasks = []
    for k in scales:
        v = variant(base, {"motor.power_scale": round(k, 4)})
        tasks.append((task_key(v, cycle, settings), (v, cycle, settings)))
    print(f"{a.variants} variants (motor.power_scale {scales[0]:g}-{scales[-1]:g}) of the default vehicle on {cycle.name}, "
          f"default settings (with the error estimate: three solves per task); machine: {os.cpu_count()} cores")

    solve_task(tasks[0][1])  # this process warmed (numba cache loaded)
    t0 = time.perf_counter()
    run_tasks(solve_task, tasks, scheduler="synchronous", progress=False)
    serial_s = time.perf_counter() - t0
    print(f"  in this process:  {serial_s:6.1f} s   {a.variants / serial_s:5.2f} tasks/s")
    rates = {}
    for workers in (1, 2):
        t0 = time.perf_counter()
        client, cluster = open_client("local", workers)
        try:
            client.wait_for_workers(workers)
            client.register_plugin(WarmUp(), name=WarmUp.name)
            start_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            client.gather(client.map(solve_task, [p for _, p in tasks], pure=False))
            wall = time.perf_counter() - t0
        finally:
            client.close()
            cluster.close()
        rates[workers] = a.variants / wall
        print(f"  {workers} local worker(s): {wall:6.1f} s   {rates[workers]:5.2f} tasks/s   "
              f"(cluster start and numba warm-up before it: {start_s:.1f} s)")
    print(f"  speed-up 2 workers / 1 worker: {rates[2] / rates[1]:.2f}")
    stats = {}
    t0 = time.perf_counter()
    run_tasks(solve_task, tasks, scheduler="local", workers=2, progress=False, stats=stats)
    print(f"  the whole sweep through run_tasks (start, warm-up, batches of "
          f"{batch_size(len(tasks), 2)}): {time.perf_counter() - t0:.1f} s")

    client, cluster = open_client("local", 2)
    try:
        client.wait_for_workers(2)
        n = 2000
        client.gather(client.map(_noop, range(50)))  # warm the connection
        t0 = time.perf_counter()
        client.gather(client.map(_noop, range(n), pure=False))
        per_task_ms = 1e3 * (time.perf_counter() - t0) / n
        print(f"  scheduler overhead: {per_task_ms:.2f} ms per task ({n} empty tasks on 2 workers)")
        client.gather(client.map(solve_task, [p for _, p in tasks[:4]], pure=False))
        rss = client.run(_rss_mib)
        print("  memory per worker after solves: " + ", ".join(f"{m:.0f} MiB" for m in rss.values()))
        print(f"  this process: {_rss_mib():.0f} MiB")
    finally:
        client.close()
        cluster.close()


if __name__ == "__main__":
    main()
