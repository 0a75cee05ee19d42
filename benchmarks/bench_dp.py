"""Speed figures of the DP: compilation, cache, warm runtimes. Prints, asserts nothing.

    python benchmarks/bench_dp.py [--quick]

1. compile: a fresh process with an empty numba cache, first call against second call;
2. cache: a second process on that cache must not recompile (its first call is as fast as warm);
3. warm: the default on the NEDC (the mixed method, with its error estimate), then the paper's
   grid (0.5 s, 1000 levels over SoC 0.55-0.65, all gears), the median of several runs,
   transitions evaluated and per second, peak memory (max RSS);
4. the 139.7 km NREL-to-Vail route at 0.5 s, the default;
5. the same backward recursion written as straightforward vectorised numpy, in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import json, resource, sys, time
sys.path.insert(0, {root!r})
t0 = time.perf_counter()
import workbench
from workbench import optimize
t_import = time.perf_counter() - t0
t0 = time.perf_counter(); r = optimize(with_reference=False); first = time.perf_counter() - t0
t0 = time.perf_counter(); r = optimize(with_reference=False); second = time.perf_counter() - t0
optimize(method="exact", soc_levels=1000, with_reference=False, error_estimate=False)
from workbench.solvers import kernels
misses = sum(sum(f.stats.cache_misses.values()) for f in vars(kernels).values() if hasattr(f, "stats"))
print(json.dumps({{"import_s": t_import, "first_s": first, "second_s": second, "cache_misses": misses,
                  "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}}))
"""


def child(cache_dir: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    out = subprocess.run([sys.executable, "-c", CHILD.format(root=str(ROOT))], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def numpy_backward(cost, block_of_level, k_lo, v_final):
    """V_t(i) = min_k c_t(b(i), k) + V_{t+1}(i + k), vectorised over levels and level steps."""
    import numpy as np

    n, _, kn = cost.shape
    x = len(v_final)
    ks = k_lo + np.arange(kn)
    j = np.arange(x)[:, None] + ks[None, :]
    outside = (j < 0) | (j >= x)
    jc = np.clip(j, 0, x - 1)
    v = v_final.copy()
    policy = np.empty((n, x), np.int16)
    for t in range(n - 1, -1, -1):
        total = cost[t][block_of_level][:, :] + v[jc]
        total[outside] = np.inf
        best = np.argmin(total, axis=1)
        policy[t] = np.where(np.isfinite(total[np.arange(x), best]), ks[best], -32768)
        v = total[np.arange(x), best]
    return v, policy


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="skip the Vail route and repeat less")
    p.add_argument("--repeat", type=int, default=7)
    a = p.parse_args()
    import numpy as np

    sys.path.insert(0, str(ROOT))
    from workbench import DriveCycle, Vehicle, optimize
    from workbench.solvers import kernels

    with tempfile.TemporaryDirectory() as cache:
        cold = child(cache)
        again = child(cache)
    print("compile and cache (fresh processes, NEDC, the default)")
    print(f"  first call, empty numba cache    {cold['first_s']:7.2f} s   (second call in that process {cold['second_s']:.2f} s)")
    print(f"  compile time (first - second)    {cold['first_s'] - cold['second_s']:7.2f} s")
    print(f"  first call, second process       {again['first_s']:7.2f} s   -> {again['cache_misses']} kernels compiled "
          f"(numba cache misses; the first process had {cold['cache_misses']})")
    print(f"  peak memory (max RSS, process)   {cold['max_rss_mb']:7.0f} MB  (Python + numpy + numba + LLVM + the DP)")

    vehicle, nedc = Vehicle.load(), DriveCycle.load("NEDC")
    optimize(vehicle, nedc, with_reference=False)  # warm up this process
    times = []
    for _ in range(3 if a.quick else a.repeat):
        t0 = time.perf_counter()
        r = optimize(vehicle, nedc, with_reference=False)
        times.append(time.perf_counter() - t0)
    default = float(np.median(times))
    print("\nwarm, the default: NEDC, 0.5 s, the mixed method at the default level current, with its error estimate")
    print(f"  wall time (median of {len(times)})        {default:7.3f} s   (min {min(times):.3f} s; goal <= 0.3 s)")
    print(f"  CO2                              {r.co2_g_per_km:9.3f} +- {r.error_estimate_g_per_km:.3f} g/km "
          f"({r.settings.soc_levels} levels)")
    paper = dict(method="exact", soc_levels=1000, with_reference=False, error_estimate=False)
    optimize(vehicle, nedc, **paper)
    times = []
    for _ in range(3 if a.quick else a.repeat):
        t0 = time.perf_counter()
        r = optimize(vehicle, nedc, **paper)
        times.append(time.perf_counter() - t0)
    c = r.counts
    tab = r.decision_tables
    arrays_mb = sum(x.nbytes for x in (tab.policy, tab.column, tab.motor_torque_nm, tab.mode, tab.cost_g)) / 2**20
    warm = float(np.median(times))
    print("\nwarm, paper grid: NEDC, 0.5 s, 1001 SoC levels over 0.55-0.65, 5 gears")
    print(f"  wall time (median of {len(times)})        {warm:7.3f} s   (min {min(times):.3f} s; target <= 1 s, aim 0.3 s)")
    print(f"  transitions evaluated            {c['transitions_evaluated']:>13,}  (eq. 3.1 would need {c['decisions_eq_3_1']:,})")
    print(f"  column x mode x level-step evals {c['stage_evaluations']:>13,}")
    print(f"  transitions per second           {c['transitions_evaluated'] / warm:>13,.0f}  (whole solve)")
    print(f"  CO2                              {r.co2_g_per_km:9.3f} g/km")
    print(f"  decision tables kept             {arrays_mb:7.1f} MB")

    # the same recursion in numpy
    grid = tab.soc_grid
    v_final = np.full(len(grid), np.inf)
    v_final[500] = 0.0
    t0 = time.perf_counter()
    v_np, pol_np = numpy_backward(tab.cost_g, tab.block_of_level, tab.k_lo, v_final)
    t_np = time.perf_counter() - t0
    n, x = tab.policy.shape
    best_slot = np.empty((n, x, 1, 1), np.int16)
    best_k = np.empty((n, x, 1, 1), np.int16)
    v_nb = v_final[:, None, None].copy()
    t0 = time.perf_counter()
    kernels.backward(tab.cost_g[..., None], tab.block_of_level, tab.k_lo, v_nb,
                     kernels.Driveability(0.0, 0.0, np.zeros(n, bool), 0), best_slot, best_k, 0, n)
    t_nb = time.perf_counter() - t0
    same = np.isclose(v_np[500], v_nb[500, 0, 0], rtol=1e-12) and np.array_equal(pol_np[:, 500], best_k[:, 500, 0, 0])
    print("\nbackward recursion alone, same stage costs")
    print(f"  numba kernel                     {t_nb:7.3f} s")
    print(f"  vectorised numpy                 {t_np:7.3f} s   ratio {t_np / t_nb:5.1f} x   (same V_0 and policy: {same})")

    if not a.quick:
        vail = DriveCycle.load("NREL2VAIL")
        t0 = time.perf_counter()
        rv = optimize(vehicle, vail, with_reference=False)
        t_v = time.perf_counter() - t0
        print(f"\nNREL to Vail, 139.7 km, 0.5 s, the default ({rv.settings.soc_levels} levels, with the error estimate)")
        print(f"  wall time                        {t_v:7.2f} s   (goal <= 5 s)")
        print(f"  transitions evaluated            {rv.counts['transitions_evaluated']:>13,}")
        print(f"  CO2                              {rv.co2_g_per_km:9.3f} +- {rv.error_estimate_g_per_km:.3f} g/km")


if __name__ == "__main__":
    main()
