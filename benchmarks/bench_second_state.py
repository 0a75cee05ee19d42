"""What a second state would cost the DP (docs/architecture.md, "A second state in the DP"):
the mixed and the grid method timed on the NEDC at N SoC levels (warm: compiled and run once
before), their stage tables and backward recursions apart, with the transitions and the tables'
memory, so that N x M states can be extrapolated from measured figures.

    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/bench_second_state.py [--repeat 3] [--json out.json]

Prints one row per (method, N): the best of ``--repeat`` runs of each part, and the machine's
load average before and after (the figures are those of a shared machine under that load).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

from workbench import Settings
from workbench.solvers import solver
from workbench.solvers.optimize import prepare


def best_of(repeat: int, run):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = run()
        times.append(time.perf_counter() - t0)
    return min(times), out


def mixed_row(levels: int, repeat: int) -> dict:
    problem = prepare(None, "NEDC", Settings(soc_levels=levels, error_estimate=False))
    method = solver("mixed")()
    method.backward(problem, tables=method.tables(problem))  # warm
    t_tables, tables = best_of(repeat, lambda: method.tables(problem))
    t_back, ahead = best_of(repeat, lambda: method.backward(problem, tables=tables))
    n, x = problem.required.n_steps, levels + 1
    B, K = tables.cost.shape[1], tables.cost.shape[2]
    return {"method": "mixed", "levels": x, "steps": n, "stage_tables_s": t_tables, "backward_s": t_back,
            "transitions": int(ahead.evaluated), "voltage_blocks": B, "level_steps": K,
            "cost_to_go_bytes": (n + 1) * x * 8, "stage_table_bytes": n * B * K * 20}


def grid_row(levels: int, repeat: int) -> dict:
    s = Settings(method="grid", soc_levels=levels, error_estimate=False)
    problem = prepare(None, "NEDC", s)
    method = solver("grid")()
    method.solve(problem, lambda line: None)  # warm
    lines = []
    t_solve, _ = best_of(repeat, lambda: method.solve(problem, lines.append))
    n, x = problem.required.n_steps, levels + 1
    return {"method": "grid", "levels": x, "steps": n, "solve_s": t_solve, "cost_to_go_bytes": (n + 1) * x * 8,
            "said": [line for line in lines if "transitions" in line or "backward" in line][-1:]}


def synthetic_recursions(levels: int = 541, steps: int = 2360, level_steps: int = 25, second=(10, 20, 40),
                         repeat: int = 3) -> list[dict]:
    """A backward recursion of the mixed method's shape written for this benchmark (not a
    solver): every state takes ``level_steps`` level steps a step (the mixed method's K at this
    N, about its transitions per state); with a second state of M points each transition also
    interpolates the cost-to-go linearly in it (two reads and a weight, the next U_1 of eq. RC.2
    lying between its points). Timed warm per (N, M): what the interpolation and the M-fold
    state space cost the same inner loop, apart from the solver's other work."""
    from numba import njit

    @njit(cache=False, nogil=True, error_model="numpy")
    def one_state(cost, out, steps):
        n_x, k = cost.shape
        nxt = np.zeros(n_x)
        now = np.empty(n_x)
        for _ in range(steps):
            for x in range(n_x):
                best = np.inf
                for j in range(k):
                    y = x - k // 2 + j
                    if 0 <= y < n_x:
                        v = cost[x, j] + nxt[y]
                        if v < best:
                            best = v
                now[x] = best
            nxt, now = now, nxt
        out[0] = nxt[n_x // 2]

    @njit(cache=False, nogil=True, error_model="numpy")
    def two_states(cost, lower, weight, out, steps):
        n_x, k = cost.shape
        m = lower.shape[1]
        nxt = np.zeros((n_x, m))
        now = np.empty((n_x, m))
        for _ in range(steps):
            for x in range(n_x):
                for i in range(m):
                    best = np.inf
                    for j in range(k):
                        y = x - k // 2 + j
                        if 0 <= y < n_x:
                            lo, w = lower[j, i], weight[j, i]
                            v = cost[x, j] + (1.0 - w) * nxt[y, lo] + w * nxt[y, lo + 1]
                            if v < best:
                                best = v
                    now[x, i] = best
            nxt, now = now, nxt
        out[0] = nxt[n_x // 2, m // 2]

    rng = np.random.default_rng(0)
    cost = rng.random((levels, level_steps))
    out = np.zeros(1)
    one_state(cost, out, 2)  # compile
    t1, _ = best_of(repeat, lambda: one_state(cost, out, steps))
    rows = [{"method": "synthetic", "levels": levels, "second_points": 1, "steps": steps, "backward_s": t1,
             "transitions": levels * level_steps * steps}]
    for m in second:
        # the next U_1 of each level step from each U_1 point: somewhere between two points
        lower = rng.integers(0, m - 1, size=(level_steps, m)).astype(np.int64)
        weight = rng.random((level_steps, m))
        two_states(cost, lower, weight, out, 2)
        t, _ = best_of(repeat, lambda: two_states(cost, lower, weight, out, steps))
        rows.append({"method": "synthetic", "levels": levels, "second_points": m, "steps": steps, "backward_s": t,
                     "transitions": levels * m * level_steps * steps, "per_transition_vs_one_state": t / (m * t1)})
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--json", default=None)
    parser.add_argument("--only-synthetic", action="store_true", help="the synthetic recursions alone")
    args = parser.parse_args()
    load_before = os.getloadavg()
    rows = [] if args.only_synthetic else [mixed_row(levels, args.repeat) for levels in (135, 270, 540, 1080, 2160)]
    rows += [] if args.only_synthetic else [grid_row(levels, args.repeat) for levels in (100, 200, 400)]
    rows += synthetic_recursions(repeat=args.repeat)
    load_after = os.getloadavg()
    info = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
            "load_average_before": load_before, "load_average_after": load_after,
            "numba_threads": os.environ.get("NUMBA_NUM_THREADS")}
    for r in rows:
        print({k: (round(v, 4) if isinstance(v, float) else v) for k, v in r.items()})
    print(info)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "info": info}, f, indent=1, default=float)
    if args.only_synthetic:
        return
    mixed = [r for r in rows if r["method"] == "mixed"]
    x = np.log([r["levels"] for r in mixed])
    for part in ("stage_tables_s", "backward_s"):
        slope = np.polyfit(x, np.log([r[part] for r in mixed]), 1)[0]
        print(f"mixed {part}: time ~ N^{slope:.2f}")


if __name__ == "__main__":
    main()
