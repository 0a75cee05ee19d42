"""Does the error bar hold? The default result's error bound against the converged optimum, over
a corpus of cycles and problem variants broader than the tests.

    python benchmarks/bench_error_bar.py [--workers 2] [--cycles NEDC,UDDS] [--variants default,step_1s]
    python benchmarks/bench_error_bar.py --report      # the coverage table from the stored runs only
    python benchmarks/bench_error_bar.py --add-half    # one more solve at h/2 per case (finer-default study)

For every case (a shipped cycle but US06 x a problem variant: steps of 0.25 and 1 s, forward
kinematics, recuperation shares 0.1 and 0.95, battery and motor sizes, auxiliaries, free and window
ends, a wider SoC window) it solves the default method at its default resolution h (the result as
a user gets it, with its bound) and at 8h, and the reference at h/4 and h/8 (and h/16 for the
default variant: 0.5 A per level for the default vehicle). Every result is a feasible operation of
the continuous model, so J(h) >= J*; the converged optimum J* is the finest solve less a tail
(:func:`converged`). Each case is stored as one line of ``benchmarks/results/error_bar_corpus.jsonl``
as it finishes (a run resumes where it stopped), and the coverage of the bound (and of the
candidates it was chosen from) is printed. Prints; asserts nothing. About 3 h on this 2-core
machine while other work ran; ``--report`` takes a second.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
STORE = ROOT / "benchmarks" / "results" / "error_bar_corpus.jsonl"

CYCLES = ["NEDC", "WLTC_3a", "WLTC_3b", "UDDS", "HWFET", "Artemis_urban", "Artemis_road", "Artemis_motorway_130",
          "NREL2VAIL"]  # US06: the default hybrid cannot drive it (tests/test_trust.py)

# name -> (vehicle change, settings)
VARIANTS = {
    "default": (None, {}),
    "step_0.25s": (None, {"step_s": 0.25}),
    "step_1s": (None, {"step_s": 1.0}),
    "forward_kinematics": (None, {"kinematics": "forward"}),
    "recuperation_0.95": ("recuperation:0.95", {}),
    "recuperation_0.1": ("recuperation:0.1", {}),
    "battery_x0.5": ("battery:0.5", {}),
    "battery_x2": ("battery:2", {}),
    "motor_x0.5": ("motor:0.5", {}),
    "motor_x1.5": ("motor:1.5", {}),
    "auxiliaries_700W": ("aux:700", {}),
    "end_free": (None, {"final_soc": "free"}),
    "end_window": (None, {"final_soc": (0.57, 0.63)}),
    "window_0.4-0.8": (None, {"soc_min": 0.4, "soc_max": 0.8}),
}

FINEST = 16        # the reference at h/16, for the variants below (it checks the extrapolation from h/4 and h/8)
FINEST_FOR = ("default",)
MAX_CELLS = 4.0e8  # steps x levels of the finest solve; beyond it the reference stops at h/8


def build_vehicle(change):
    from workbench import Vehicle

    v = Vehicle.load()
    if change is None:
        return v
    kind, value = change.split(":")
    if kind == "battery":
        return v.with_battery_strings(float(value))
    if kind == "motor":
        return dataclasses.replace(v, motor=v.motor.scaled(float(value)))
    if kind == "recuperation":  # the vehicle's physics, not a setting
        return dataclasses.replace(v, recuperation_share=float(value))
    if kind == "aux":
        return dataclasses.replace(v, auxiliary_power_w=float(value))
    raise ValueError(change)


def solve_case(cycle_name: str, variant: str) -> dict:
    from workbench import DriveCycle, optimize
    from workbench.solvers.resolution import default_level_current_a

    change, settings = VARIANTS[variant]
    vehicle = build_vehicle(change)
    cycle = DriveCycle.load(cycle_name)
    h_a = default_level_current_a(vehicle)
    started = time.perf_counter()
    default = optimize(vehicle, cycle, with_reference=False, **settings)   # the result as a user gets it
    default_s = time.perf_counter() - started
    row = {"cycle": cycle_name, "variant": variant, "level_current_a": h_a, "soc_levels": default.settings.soc_levels,
           "co2_g_per_km": default.co2_g_per_km, "estimate_g_per_km": default.error_estimate_g_per_km,
           "estimate_note": default.counts.get("error_estimate_note"), "default_s": default_s,
           "steps": len(default.gear)}
    j = {}
    levels = default.settings.soc_levels
    study = {row["soc_levels"]: row["co2_g_per_km"] for row in default.resolution_study}
    for factor in (1, 2, 4, 8):  # J(h), J(2h), J(4h), J(8h): the coarse side, on the same levels rule as the estimate
        n = max(levels // factor, 2)
        if n in study:
            j[str(factor)] = study[n]
            continue
        try:
            j[str(factor)] = optimize(vehicle, cycle, with_reference=False, error_estimate=False, soc_levels=n,
                                      **settings).co2_g_per_km
        except Exception as e:  # noqa: BLE001 - a coarse resolution may be infeasible: recorded, not fatal
            j[str(factor)] = None
            row.setdefault("errors", []).append(f"{n} levels: {e}")
    for divisor in (4, 8, FINEST):
        n = levels * divisor
        if divisor == FINEST and (variant not in FINEST_FOR or n * row["steps"] > MAX_CELLS):
            break
        t0 = time.perf_counter()
        j[f"1/{divisor}"] = optimize(vehicle, cycle, with_reference=False, error_estimate=False, soc_levels=n,
                                     **settings).co2_g_per_km
        row[f"time_1/{divisor}_s"] = time.perf_counter() - t0
    row["j"] = j
    return row


def _priority(case):
    """A half fraction of the design first (every cycle's default, and each variant on every other
    cycle), so that a run stopped early is balanced; the other half next; the long route last."""
    cycle, variant = case
    c, v = CYCLES.index(cycle) if cycle in CYCLES else 0, list(VARIANTS).index(variant)
    first_half = v == 0 or (c + v) % 2 == 0
    return (not first_half, cycle == "NREL2VAIL", c, v)


def _key(row):
    return row["cycle"], row["variant"]


FINER = STORE.with_name("error_bar_finest.jsonl")  # h/16 solves added afterwards (--check-tails)


def stored() -> dict:
    out = {}
    if STORE.exists():
        for line in STORE.read_text().splitlines():
            if line.strip():
                row = json.loads(line)
                out[_key(row)] = row
    if FINER.exists():
        for line in FINER.read_text().splitlines():
            if line.strip():
                extra = json.loads(line)
                if _key(extra) in out and "j" in out[_key(extra)]:
                    if "j_finest" in extra:
                        out[_key(extra)]["j"][f"1/{FINEST}"] = extra["j_finest"]
                    if "j_half" in extra:
                        out[_key(extra)]["j"]["1/2"] = extra["j_half"]
                        out[_key(extra)]["time_1/2_s"] = extra["time_s"]
    return out


def add_half():
    """Solve h/2 for every stored case (for the estimators that use one finer solve)."""
    from workbench import DriveCycle, optimize

    for key, row in sorted(stored().items(), key=lambda kv: _priority(kv[0])):
        if "j" not in row or "1/2" in row["j"]:
            continue
        change, settings = VARIANTS[row["variant"]]
        t0 = time.perf_counter()
        r = optimize(build_vehicle(change), DriveCycle.load(row["cycle"]), with_reference=False, error_estimate=False,
                     soc_levels=row["soc_levels"] * 2, **settings)
        with FINER.open("a") as out:
            out.write(json.dumps({"cycle": row["cycle"], "variant": row["variant"], "j_half": r.co2_g_per_km,
                                  "time_s": time.perf_counter() - t0}) + "\n")


def check_tails():
    """Solve h/16 for the cases whose extrapolated tail below h/8 is more than half their error
    against h/8 (where the extrapolation matters most), and store it in FINER."""
    from workbench import DriveCycle, optimize

    for key, row in stored().items():
        if "j" not in row or f"1/{FINEST}" in row["j"]:
            continue
        star, finest = converged(row["j"])
        if finest - star <= 0.5 * (row["co2_g_per_km"] - finest):
            continue
        change, settings = VARIANTS[row["variant"]]
        r = optimize(build_vehicle(change), DriveCycle.load(row["cycle"]), with_reference=False, error_estimate=False,
                     soc_levels=row["soc_levels"] * FINEST, **settings)
        with FINER.open("a") as out:
            out.write(json.dumps({"cycle": row["cycle"], "variant": row["variant"], "j_finest": r.co2_g_per_km}) + "\n")
        print(f"{key}: tail {finest - star:.4f} extrapolated; h/16 {r.co2_g_per_km:.4f} ({finest - r.co2_g_per_km:+.4f} below h/8)",
              flush=True)


def _worker(args):
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    cycle_name, variant = args
    try:
        return solve_case(cycle_name, variant)
    except Exception as e:  # noqa: BLE001 - an infeasible variant is a line of the table, not the end of the run
        return {"cycle": cycle_name, "variant": variant, "failed": f"{type(e).__name__}: {e}"}


# ----------------------------------------------------------------------------------------------
# Estimators, from the stored J values (J(h) is the result; J(2h), J(4h), J(8h) coarser)
# ----------------------------------------------------------------------------------------------
def estimators(j1, j2, j4, j8):
    d1, d2 = abs(j2 - j1), abs(j4 - j2)
    d3 = abs(j8 - j4) if j8 is not None else None
    out = {"max(d1,d2)": max(d1, d2)}
    out["2 max(d1,d2)"] = 2 * max(d1, d2)
    out["max(d1,d2,d3/2)"] = max(d1, d2, d3 / 2) if d3 is not None else None
    out["d1+d2"] = d1 + d2
    out["1.5 (d1+d2)"] = 1.5 * (d1 + d2)
    out["2 (d1+d2)"] = 2 * (d1 + d2)
    out["2.5 max(d1,d2)"] = 2.5 * max(d1, d2)
    out["3 max(d1,d2)"] = 3 * max(d1, d2)
    out["max(2 d1, d2)"] = max(2 * d1, d2)
    out["max(2 d1, d2, d3/2)"] = max(2 * d1, d2, d3 / 2) if d3 is not None else None
    out["max(3 d1, 1.5 d2, d3/2)"] = max(3 * d1, 1.5 * d2, d3 / 2) if d3 is not None else None
    return out


TAIL_RATIO = 0.7  # the change per halving at the fine end, as a share of the previous one (NEDC: 0.005 then 0.004)


def converged(j) -> tuple[float, float]:
    """The converged optimum J* of a case, and the finest solve it comes from (h/16 or h/8).

    Every result of the mixed method is a feasible operation of the continuous model (it replays
    exactly), so J(h) >= J* at every resolution, and the finest solve is itself above J*. The
    rest below it is taken as a geometric series of the last change D (h/8 -> h/16, or h/4 -> h/8)
    with ratio r = 0.7 per halving: D r / (1 - r) = 2.33 D. Slower than first order (r = 0.5),
    as the NEDC's fine solves are (0.005 from h/8 to h/16, 0.004 from h/16 to h/32); a fitted
    ratio would be wild, since J changes unevenly (two cases where it predicted a tail of 0.04 and
    0.16 g/km moved 0.002 at the next halving)."""
    if j.get(f"1/{FINEST}") is not None:
        coarse, fine = j["1/8"], j[f"1/{FINEST}"]
    elif j.get("1/4") is not None:
        coarse, fine = j["1/4"], j["1/8"]
    else:
        return j["1/8"], j["1/8"]
    return fine - max(coarse - fine, 0.0) * TAIL_RATIO / (1 - TAIL_RATIO), fine


def coverage_of_finer_default(ok, errors):
    """The same for a default at twice the levels: the result J(h/2), its bar from J(h/2), J(h), J(2h)."""
    import numpy as np

    print("\nIf the default were h/2 (its bar from J(h/2), J(h), J(2h)); time: the h/2 solve against the default's 3 solves")
    print(f"{'estimator':<26}{'covered (J*)':>13}{'share':>8}{'worst ratio':>12}{'median bar/err':>15}{'mean error':>11}")
    cases = [(r, err - (r["j"]["1"] - r["j"]["1/2"])) for r, err in zip(ok, errors) if "1/2" in r["j"]]
    if not cases:
        return
    for k in (1.0, 1.5, 2.0, 2.5):
        covered, worst, over = 0, 0.0, []
        for r, err in cases:
            j = r["j"]
            e = k * max(abs(j["1/2"] - j["1"]), abs(j["1"] - j["2"]))
            covered += abs(err) <= e + 1e-9
            worst = max(worst, abs(err) / e if e > 0 else float("inf"))
            over.append(e / max(abs(err), 1e-6))
        print(f"{f'{k:g} max(d0,d1)':<26}{covered:>8}/{len(cases):<4}{covered / len(cases):>8.1%}{worst:>12.2f}"
              f"{np.median(over):>15.1f}{np.mean([e for _, e in cases]):>11.4f}")
    ratio = [r["time_1/2_s"] / r["default_s"] for r, _ in cases if r.get("time_1/2_s") and r.get("default_s")]
    print(f"time of one h/2 solve / the default with its estimate: median {np.median(ratio):.2f} (a loaded machine)")


def report(rows, markdown: bool = False):
    import numpy as np

    ok = [r for r in rows if "failed" not in r and r.get("estimate_g_per_km") is not None and r["j"].get("1/8") is not None]
    print(f"\n{len(rows)} cases stored, {len(ok)} with an estimate and a reference; "
          f"failed: {[(_key(r), r['failed'][:160]) for r in rows if 'failed' in r]}; no estimate: "
          f"{[(_key(r), r.get('estimate_note')) for r in rows if 'failed' not in r and r.get('estimate_g_per_km') is None]}")
    print(f"\n{'cycle':<22}{'variant':<20}{'levels':>7}{'g/km':>9}{'J-finest':>10}{'J-J*':>8}{'estimate':>9}{'ratio':>7}")
    errors, plain = [], []
    for r in ok:
        star, finest = converged(r["j"])
        err, err_plain = r["co2_g_per_km"] - star, r["co2_g_per_km"] - finest
        errors.append(err)
        plain.append(err_plain)
        ratio = abs(err) / r["estimate_g_per_km"] if r["estimate_g_per_km"] > 0 else float("inf")
        print(f"{r['cycle']:<22}{r['variant']:<20}{r['soc_levels']:>7}{r['co2_g_per_km']:>9.3f}{err_plain:>10.4f}{err:>8.4f}"
              f"{r['estimate_g_per_km']:>9.4f}{ratio:>7.2f}{'  MISS' if ratio > 1 else ''}")
    errors, plain = np.array(errors), np.array(plain)
    print(f"\nJ(h) - finest: min {plain.min():+.4f}, max {plain.max():+.4f} g/km, below zero in "
          f"{int(np.sum(plain < -1e-9))} of {len(plain)} (the result is a feasible trajectory: J(h) >= J*)")
    print(f"\n{'estimator':<26}{'covered (J*)':>13}{'share':>8}{'cov. (finest)':>15}{'worst ratio':>12}{'median bar/err':>15}")
    for name in estimators(1, 1, 1, 1):
        covered, covered_plain, worst, over, n = 0, 0, 0.0, [], 0
        for r, err, errp in zip(ok, errors, plain):
            j = r["j"]
            if None in (j["1"], j["2"], j["4"]):
                continue
            e = estimators(j["1"], j["2"], j["4"], j.get("8"))[name]
            if e is None:
                continue
            n += 1
            covered += abs(err) <= e + 1e-9
            covered_plain += abs(errp) <= e + 1e-9
            worst = max(worst, abs(err) / e if e > 0 else float("inf"))
            over.append(e / max(abs(err), 1e-6))
        print(f"{name:<26}{covered:>8}/{n:<4}{covered / max(n, 1):>8.1%}{covered_plain:>10}/{n:<4}{worst:>12.2f}"
              f"{np.median(over):>15.1f}")
    coverage_of_finer_default(ok, errors)
    shipped_coverage(ok, errors)


def shipped_coverage(ok, errors):
    """The bound the workbench ships (workbench.solvers.optimize.error_bound), by cycle and by variant."""
    from collections import defaultdict

    from workbench.solvers.optimize import ERROR_BAR_FACTOR, error_bound

    by = {"cycle": defaultdict(lambda: [0, 0]), "variant": defaultdict(lambda: [0, 0])}
    share = []
    for r, err in zip(ok, errors):
        j = r["j"]
        e = error_bound([j["1"], j["2"], j["4"]])
        hit = abs(err) <= e + 1e-9
        share.append(e / r["co2_g_per_km"])
        for kind in by:
            by[kind][r[kind]][0] += hit
            by[kind][r[kind]][1] += 1
    n, covered = len(ok), sum(v[0] for v in by["cycle"].values())
    print(f"\nThe shipped bound ({ERROR_BAR_FACTOR:g} x the larger change): covers {covered} of {n} ({covered / n:.1%}); "
          f"the bound is {100 * min(share):.3f}-{100 * max(share):.3f} % of the result (median "
          f"{100 * sorted(share)[len(share) // 2]:.3f} %)")
    for kind, table in by.items():
        print(f"  by {kind}: " + ", ".join(f"{k} {a}/{b}" for k, (a, b) in table.items()))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--cycles", default=",".join(CYCLES))
    p.add_argument("--variants", default=",".join(VARIANTS))
    p.add_argument("--report", action="store_true", help="only print the table of the stored runs")
    p.add_argument("--add-half", action="store_true", help="solve h/2 for every stored case")
    p.add_argument("--check-tails", action="store_true", help="solve h/16 where the extrapolated tail matters most")
    a = p.parse_args()
    if a.check_tails:
        check_tails()
        return
    if a.add_half:
        add_half()
        return
    done = stored()
    if not a.report:
        todo = [(c, v) for c in a.cycles.split(",") for v in a.variants.split(",") if (c, v) not in done]
        todo.sort(key=_priority)
        print(f"{len(done)} cases stored, {len(todo)} to solve", flush=True)
        STORE.parent.mkdir(parents=True, exist_ok=True)
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(a.workers) as pool, STORE.open("a") as out:
            for row in pool.map(_worker, todo):
                out.write(json.dumps(row) + "\n")
                out.flush()
                done[_key(row)] = row
                print(f"{row['cycle']} {row['variant']}: " + (row["failed"] if "failed" in row else
                      f"{row['co2_g_per_km']:.3f} +- {row['estimate_g_per_km']} g/km, ref {row['j']}"), flush=True)
    report(list(done.values()))


if __name__ == "__main__":
    main()
