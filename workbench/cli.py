"""Command line: ``workbench optimize``, ``workbench torques``, ``workbench cycles``."""

from __future__ import annotations

import argparse
from pathlib import Path
import sys

from .errors import InfeasibleError, InputError, WorkbenchError
from .files import write_atomically
from .progress import say as say_line


def _final_soc(text: str):
    if text in ("sustain", "free"):
        return text
    try:
        if ":" in text:  # a window LO:HI
            lo, hi = text.split(":")
            return (float(lo), float(hi))
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not 'sustain', 'free', a SoC such as 0.58 or a window such as "
                                         "0.599:0.601") from None


def _common(p):
    from .models.vehicle import DEFAULT_VEHICLE

    p.add_argument("--vehicle", default=DEFAULT_VEHICLE, help="vehicle name in maps/ or path to a .toml (default %(default)s)")
    p.add_argument("--cycle", default="NEDC", help="cycle name in cycles/ or path to a .csv, or a trip of them: 'WLTC_3b*4', "
                   "'NEDC+NREL2VAIL' (default %(default)s)")
    p.add_argument("--step", type=float, default=0.5, help="time step [s] (default %(default)s)")


def _notebook_parameters_help() -> str:
    """The parameters every notebook declares (read from the notebooks' parameters cells)."""
    import json

    from .shipped import NOTEBOOK_DIR

    lines = ["notebook parameters (--set KEY=VALUE, --grid KEY=V1,V2):"]
    for path in sorted(NOTEBOOK_DIR.glob("*.ipynb")):
        try:
            cells = json.loads(path.read_text(encoding="utf-8"))["cells"]
        except (OSError, ValueError, KeyError):
            continue
        for cell in cells:
            if "parameters" in cell.get("metadata", {}).get("tags", []):
                source = "".join(cell["source"]).splitlines()
                names = [ln.split("=")[0].split(":")[0].strip() for ln in source if "=" in ln and not ln.startswith((" ", "#"))]
                names = [n for n in names if n not in ("RESULTS_PATH", "INTERACTIVE")]
                lines.append(f"  {path.stem}: {', '.join(names)}")
    return "\n".join(lines)


class _OneLineParser(argparse.ArgumentParser):
    """argparse, with an error in one line (the usage block of every option would bury it) that
    says where the options are listed; exit 2 as before."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    p = _OneLineParser(prog="workbench", description="Globally optimal operation of a parallel hybrid by dynamic programming.")
    p.add_argument("--version", action="version", version=f"workbench {__version__} (distribution hev-workbench)")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_OneLineParser)
    o = sub.add_parser("optimize", help="minimum-CO2 operation over a cycle, with the conventional references",
                       description="The minimum-CO2 operation of the hybrid over a cycle (the default method: mixed), its "
                       "discretisation error estimate, the paper's method at its grid beside it, and the conventional car.")
    _common(o)
    o.add_argument("--soc-min", type=float, default=0.55, help="lower end of the SoC window (default %(default)s)")
    o.add_argument("--soc-max", type=float, default=0.65, help="upper end of the SoC window (default %(default)s)")
    o.add_argument("--soc-initial", type=float, default=None, help="default: the window's centre")
    o.add_argument("--levels", type=int, default=None,
                   help="SoC intervals in the window (default: from the level current, see --level-current)")
    o.add_argument("--level-current", type=float, default=None, metavar="A",
                   help="battery current of one SoC level per step, eq. 4.1 (default: 1/24 of the motor's largest current)")
    from .solvers.registry import METHODS
    o.add_argument("--method", choices=sorted(METHODS), default=None,
                   help="solver (default mixed; exact where driveability penalties need it)")
    o.add_argument("--converge", type=float, default=None, metavar="TOL",
                   help="refine the SoC resolution until the error estimate is below TOL g/km")
    o.add_argument("--no-paper-grid", action="store_true",
                   help="do not also solve the paper's exact method at its grid (1000 levels) for comparison")
    o.add_argument("--recuperation", type=float, default=None, help="share of the decelerating torque the motor may take")
    o.add_argument("--final-soc", type=_final_soc, default="sustain", help="sustain | free | a target SoC (at least) | a window LO:HI such as 0.599:0.601")
    o.add_argument("--grid-co2", type=float, default=None, metavar="G_PER_KWH",
                   help="a plug-in's charge-depleting problem (with --final-soc free, a target or a window): count the "
                        "grid's CO2 of recharging the pack to its initial SoC after the trip, at this intensity [g/kWh]")
    o.add_argument("--charging-efficiency", type=float, default=0.9,
                   help="with --grid-co2 or the prices: the share of the grid's electricity that reaches the pack "
                        "(default %(default)s)")
    o.add_argument("--fuel-price", type=float, default=None, metavar="EUR_PER_KG",
                   help="with --electricity-price: the objective is money, the fuel's cost [EUR/kg of fuel; gasoline: "
                        "EUR/l / 0.745] plus the grid's electricity that recharges the pack (--grid-co2 is then reported, "
                        "not minimised)")
    o.add_argument("--electricity-price", type=float, default=None, metavar="EUR_PER_KWH",
                   help="with --fuel-price: the grid's electricity price at the socket [EUR/kWh]")
    o.add_argument("--corridor", type=float, default=None, metavar="SOC",
                   help="mixed method, for large packs: solve a quarter of the levels, then only within SOC of that "
                        "optimum (widened until twice the width gives the same optimum)")
    o.add_argument("--voltage-blocks", type=int, default=None, help="level methods: SoC blocks for U_i, R_i (default: one per 0.01 of SoC)")
    o.add_argument("--torque-points", type=int, default=21, help="grid method: motor-torque points per gear")
    o.add_argument("--shift-penalty", type=float, default=0.0, help="g CO2-equivalent per gear shift (driveability)")
    o.add_argument("--start-penalty", type=float, default=0.0, help="g CO2-equivalent per engine start")
    o.add_argument("--min-shift-interval", type=float, default=0.0, help="at least this many seconds between shifts")
    o.add_argument("--no-shift-braking", action="store_true", help="no gear shift while braking")
    o.add_argument("--prescribed-gears", action="store_true",
                   help="hold the cycle's gear column (its 'gear' values); the DP chooses only mode and motor torque")
    o.add_argument("--transitions", choices=["physics", "free"], default=None,
                   help="engine starts and gear shifts: 'physics' (the motor pays the energy to spin the engine up and "
                        "to bring the gearbox input to its new speed; the default of the mixed and grid methods) or "
                        "'free' (the paper's assumption; the exact method's only one). With physics the free optimum "
                        "is shown beside it")
    o.add_argument("--kinematics", choices=["mean", "forward"], default="mean",
                   help="stage kinematics: mean speed over the step (default) or the speed at its start with the "
                        "forward-difference acceleration (as in DPM and DynaProg examples)")
    o.add_argument("--csv", help="write the time series to this CSV file")
    o.add_argument("--json", help="write the result (summary, reference, settings, time series) to this JSON file")
    o.add_argument("--quiet", action="store_true", help="no progress lines")
    t = sub.add_parser("torques", help="required engine torque per gear over a cycle (eqs. 2.1-2.5)",
                       description="Per gear: the share of moving time it can drive, the peak required torque and speed.")
    _common(t)
    sub.add_parser("cycles", help="list the shipped cycles with duration and distance",
                   description="The shipped drive cycles: duration, distance, top speed, prescribed gears, grade.")
    sub.add_parser("vehicles", help="list the shipped vehicles", description="The shipped vehicle files (maps/*.toml).")
    cmp_ = sub.add_parser("compare", help="the DP optimum against real-time strategies (SoC-corrected)",
                          description="The DP optimum (three methods) against tuned ECMS, adaptive ECMS and a rule-based "
                          "strategy, every figure corrected for its final SoC at the optimum's marginal cost of charge.")
    from .models.vehicle import DEFAULT_VEHICLE
    cmp_.add_argument("--vehicle", default=DEFAULT_VEHICLE, help="vehicle name in maps/ or path to a .toml (default %(default)s)")
    cmp_.add_argument("--cycle", action="append", default=None, help="one or more (repeat the option); default NEDC")
    cmp_.add_argument("--step", type=float, default=0.5, help="time step [s] (default %(default)s)")
    cmp_.add_argument("--levels", type=int, default=None, help="SoC levels of the DP (default: from the level current)")
    cmp_.add_argument("--soc-min", type=float, default=0.55, help="lower end of the SoC window (default %(default)s)")
    cmp_.add_argument("--soc-max", type=float, default=0.65, help="upper end of the SoC window (default %(default)s)")
    cmp_.add_argument("--recorded", help="also evaluate a recorded trajectory (CSV: gear, motor_torque_nm[, engine_on, "
                      "control_mode, time_s])")
    cmp_.add_argument("--csv", help="write the table to this CSV file")
    from .control.registry import strategies
    cmp_.add_argument("--strategy", action="append", default=[],
                      choices=[n for n in strategies() if n not in COMPARED_ALWAYS],
                      help="also a strategy that is not in the shipped set: 'predictive' (receding-horizon DP with a preview), "
                           "or one another package registers (entry points workbench.strategies), built without arguments")
    cmp_.add_argument("--horizon", type=float, default=None, help="the predictive strategy's horizon [s] (default 20)")
    cmp_.add_argument("--horizon-m", type=float, default=None,
                      help="the predictive strategy's horizon in metres of road ahead instead [m]")
    cmp_.add_argument("--preview", choices=["perfect", "smoothed", "noisy"], default="perfect",
                      help="what the predictive strategy sees of the road ahead (default %(default)s)")
    cmp_.add_argument("--quiet", action="store_true", help="no progress lines")
    ct = sub.add_parser("compare-topologies", help="where to put the motor: the optimum of P0-P4 and series on the same parts",
                        description="The optimum (the default method, its error estimate) of each arrangement of the motor "
                        "on each cycle, with the saving against the conventional car and where it comes from.")
    ct.add_argument("--vehicle", action="append", default=None, metavar="LABEL=FILE",
                    help="an arrangement and its vehicle file (repeat; default P0, P1, P2, P3, P4 and series of the shipped wagon)")
    ct.add_argument("--cycle", action="append", default=None, help="one or more (repeat the option); default NEDC")
    ct.add_argument("--step", type=float, default=0.5, help="time step [s] (default %(default)s)")
    ct.add_argument("--csv", help="write the table to this CSV file")
    ct.add_argument("--quiet", action="store_true", help="no progress lines")
    pv = sub.add_parser("preview", help="what a preview of the road ahead is worth: the predictive controller over horizons",
                        description="The receding-horizon DP controller (workbench.control.Predictive) at each horizon, "
                        "against the DP optimum, tuned ECMS and A-ECMS, SoC-corrected: g/km, the share of the DP's saving "
                        "captured and the computing time per decision. Prints the table, writes the figure.")
    pv.add_argument("--vehicle", default=DEFAULT_VEHICLE, help="vehicle name in maps/ or path to a .toml (default %(default)s)")
    pv.add_argument("--cycle", default="NEDC", help="a shipped cycle or a cycle file (default %(default)s)")
    pv.add_argument("--horizons", default="0,5,10,20,60,120,300,whole",
                    help="comma-separated horizons in s, in metres of road ahead with an 'm' (500m), 'whole' for the "
                         "whole cycle (default %(default)s)")
    pv.add_argument("--preview", choices=["perfect", "smoothed", "noisy"], default="perfect",
                    help="what the controller sees ahead: the cycle itself, route data (speeds smoothed), or noisy speeds "
                         "(default %(default)s)")
    pv.add_argument("--replan", type=float, default=None,
                    help="re-planning interval [s] (default: a fifth of the horizon, and at least 1 s)")
    pv.add_argument("--figure", default=None, help="write the figure to this HTML file (default preview_<cycle>.html)")
    pv.add_argument("--csv", default=None, help="write the table to this CSV file")
    pv.add_argument("--no-ecms", action="store_true", help="without the ECMS and A-ECMS rows")
    pv.add_argument("--scheduler", default=None,
                    help="run the controllers as Dask tasks: 'local' (one worker per core, each on one thread), "
                         "tcp://HOST:PORT, or 'synchronous' (one after the other here). Default: local where Dask is "
                         "installed and the machine has several cores, else synchronous. ms per decision is measured "
                         "in each worker, beside the others: for one core alone use synchronous with NUMBA_NUM_THREADS=1")
    pv.add_argument("--workers", type=int, default=None, help="workers of the local cluster (default: one per core)")
    pv.add_argument("--quiet", action="store_true", help="no progress lines")
    sw = sub.add_parser("sweep", help="a design study: the optimum of every component-size variant on every cycle (Dask)",
                        description="The optimum of every combination of --vary values on every --cycle, in parallel on "
                        "Dask (a local cluster by default, or --scheduler tcp://HOST:PORT), each result stored as it "
                        "finishes: the same command again resumes an interrupted study and recomputes nothing. Writes "
                        "<out>/results.csv, results.parquet, study.json and tasks/.",
                        epilog="example: workbench sweep --cycle NEDC --cycle WLTC_3b --vary battery.strings_in_parallel=1,2,3 "
                        "--vary motor.power_scale=0.6,0.8,1,1.2 --out study")
    sw.add_argument("--vehicle", default=DEFAULT_VEHICLE, help="vehicle name in maps/ or path to a .toml (default %(default)s)")
    sw.add_argument("--cycle", action="append", default=None, help="one or more (repeat the option); default NEDC")
    sw.add_argument("--vary", action="append", default=[], metavar="SECTION.KEY=V1,V2",
                    help="a vehicle-file key and its values, e.g. motor.power_scale=0.6,0.8,1 (repeat: all combinations)")
    sw.add_argument("--out", required=True, help="folder for the table and the stored results (new, empty, or this study's)")
    sw.add_argument("--scheduler", default=None,
                    help="'local' (a LocalCluster, one worker per core), 'synchronous' (this process) or a Dask "
                         "scheduler address tcp://HOST:PORT (default: local, or this process for fewer than 4 tasks)")
    sw.add_argument("--workers", type=int, default=None, help="workers of the local cluster (default: one per core)")
    sw.add_argument("--step", type=float, default=0.5, help="time step [s] (default %(default)s)")
    sw.add_argument("--levels", type=int, default=None, help="SoC levels of the DP (default: from the level current)")
    sw.add_argument("--soc-min", type=float, default=0.55, help="lower end of the SoC window (default %(default)s)")
    sw.add_argument("--soc-max", type=float, default=0.65, help="upper end of the SoC window (default %(default)s)")
    sw.add_argument("--quiet", action="store_true", help="no progress lines")
    ln = sub.add_parser("learn", help="a real-time strategy learned from the optimum: dataset, train, evaluate",
                        description="Learning from the optimum (issue 24; needs the 'learn' extra for the environment "
                        "only). 'dataset': the DP optimum of every training cycle and of synthetic cycles drawn from them "
                        "(a Markov chain), as rows of causal features and the DP's decisions and price of charge, written to "
                        "--out (.npz; the optima are kept in <out>.optima/ and a second call solves only what is missing). "
                        "'train': a model (a numpy network, or the linear baseline) on a dataset, written to --out (.npz, "
                        "with its feature definition, vehicle and split). 'evaluate': the learned strategies against the "
                        "DP, tuned ECMS, A-ECMS and the predictive controller on held-out cycles, SoC-corrected.",
                        epilog="example: workbench learn dataset --out learn/data.npz && workbench learn train --data "
                        "learn/data.npz --out learn/network.npz && workbench learn evaluate --model learn/network.npz")
    ln.add_argument("action", choices=["dataset", "train", "evaluate"])
    ln.add_argument("--vehicle", default=DEFAULT_VEHICLE, help="vehicle name in maps/ or path to a .toml (default %(default)s)")
    ln.add_argument("--cycle", action="append", default=None,
                    help="dataset: the training cycles (default NEDC, UDDS, Artemis_road, Artemis_motorway_130); "
                         "evaluate: the held-out cycles (default the model's held-out cycles); repeat the option")
    ln.add_argument("--held-out", action="append", default=None,
                    help="dataset: the cycles kept out of training (default WLTC_3b, Artemis_urban, HWFET, NREL2VAIL)")
    ln.add_argument("--synthetic", type=int, default=24, help="dataset: synthetic training cycles (default %(default)s)")
    ln.add_argument("--synthetic-duration", type=float, default=1800.0, help="dataset: their length [s] (default %(default)s)")
    ln.add_argument("--grade-sigma", type=float, default=0.03,
                    help="dataset: the synthetic cycles' hills, the spread of their grade (0: flat, as the shipped "
                         "training cycles) (default %(default)s: about 3 %%)")
    ln.add_argument("--validation", type=int, default=2,
                    help="dataset: synthetic cycles solved but not trained on; train chooses the learned prior's weight on "
                         "them (default %(default)s)")
    ln.add_argument("--seed", type=int, default=0, help="the synthetic cycles' and the training's seed (default %(default)s)")
    ln.add_argument("--data", help="train: the dataset file")
    ln.add_argument("--kind", choices=["network", "linear"], default="network", help="train: the model (default %(default)s)")
    ln.add_argument("--epochs", type=int, default=60, help="train: passes over the data (default %(default)s)")
    ln.add_argument("--dagger", type=int, default=None,
                    help="train: DAgger rounds: the learned prior drives the training cycles again, the optimum (the "
                         "global DP applied step by step) labels every state it reaches, and the model is trained again "
                         "on all the rows; with DAgger the model also reads what the step before did (default 2; "
                         "0: trained on the optima's paths only)")
    ln.add_argument("--no-route-ahead", action="store_true",
                    help="train: a model that does not read the route's grade ahead (no navigation map: its strategies "
                         "see the present step and the past only)")
    ln.add_argument("--model", action="append", default=None, help="evaluate: a model file (repeat to compare models)")
    ln.add_argument("--out", help="dataset, train: the file to write (.npz; never overwritten)")
    ln.add_argument("--csv", help="evaluate: write the table to this CSV file")
    ln.add_argument("--no-predictive", action="store_true", help="evaluate: without the predictive controller")
    ln.add_argument("--no-noise", action="store_true", help="evaluate: without the noisy-sensor rows")
    ln.add_argument("--step", type=float, default=0.5, help="dataset: time step [s] (default %(default)s)")
    ln.add_argument("--scheduler", default=None, help="dataset, train --dagger: as for sweep ('local', 'synchronous', tcp://HOST:PORT)")
    ln.add_argument("--workers", type=int, default=None, help="dataset, train --dagger: workers of the local cluster")
    ln.add_argument("--quiet", action="store_true", help="no progress lines")
    rep = sub.add_parser("report", help="execute the notebooks with papermill into reports/<run>/ (HTML, results, index)",
                         description="Execute the notebooks headlessly with papermill, one run per parameter combination, "
                         "into <out>/<run>/ with HTML that works offline, and write <out>/index.html.",
                         epilog=_notebook_parameters_help(), formatter_class=argparse.RawDescriptionHelpFormatter)
    rep.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="a notebook parameter, e.g. --set CYCLE=WLTC_3b --set LEVELS=500 (YAML values)")
    rep.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2",
                     help="expand into one run per value, e.g. --grid CYCLE=NEDC,UDDS (combinations of all --grid)")
    rep.add_argument("--params", help="a YAML file: 'parameters: {...}' and optionally 'grid: {KEY: [values]}'")
    rep.add_argument("--notebooks", default=None, help="comma-separated names or number prefixes (default: all)")
    rep.add_argument("--out", default="reports", help="output folder (default %(default)s)")
    rep.add_argument("--scheduler", default=None,
                     help="run the runs as Dask tasks: 'local' (a LocalCluster), 'synchronous' or tcp://HOST:PORT "
                          "(default: one after the other in this process)")
    rep.add_argument("--workers", type=int, default=None, help="workers of the local cluster (default: one per core)")
    rep.add_argument("--resume", action="store_true",
                     help="keep the runs that finished successfully in --out with the same parameters; run the rest")
    return p


def transitions_line(summary: dict, series: bool = False) -> str:
    """What a result's starts and shifts take by physics (workbench.models.transitions), paid or not
    (``series``: a series hybrid's genset starts and changes of its speed, TR.7)."""
    paid = summary["transitions"] == "physics"
    what = ("to start the genset", "at its speed changes") if series else ("to start the engine", "at the shifts")
    return (f"{summary['start_energy_j'] / 1e3:.1f} kJ {what[0]}, {summary['shift_energy_j'] / 1e3:+.1f} kJ "
            f"{what[1]}, {summary['transition_battery_energy_j'] / 1e3:+.1f} kJ from the battery"
            + ("" if paid else " (not paid)"))


def cmd_optimize(a) -> int:
    from .solvers import Settings, optimize

    check_outputs(a, (("--csv", a.csv), ("--json", a.json)))
    from .models import DriveCycle

    if isinstance(a.cycle, str):
        DriveCycle.load(a.cycle).check_moves()  # g CO2/km needs a distance: refused before the computation
    settings = Settings(step_s=a.step, soc_min=a.soc_min, soc_max=a.soc_max, soc_levels=a.levels,
                        level_current_a=a.level_current, soc_initial=a.soc_initial, final_soc=a.final_soc, method=a.method,
                        voltage_blocks=a.voltage_blocks, torque_points=a.torque_points,
                        shift_penalty_g=a.shift_penalty, start_penalty_g=a.start_penalty,
                        min_shift_interval_s=a.min_shift_interval, no_shift_when_braking=a.no_shift_braking,
                        prescribed_gears=a.prescribed_gears, kinematics=a.kinematics, transitions=a.transitions,
                        grid_co2_g_per_kwh=a.grid_co2, charging_efficiency=a.charging_efficiency, corridor_soc=a.corridor,
                        fuel_price_eur_per_kg=a.fuel_price, electricity_price_eur_per_kwh=a.electricity_price)
    say = None if a.quiet else say_line
    settings.validate()  # bad options refused at once, before the compile message (optimize checks again)
    vehicle = a.vehicle
    if a.recuperation is not None:  # the vehicle's physics, not a solver option: a variant of its file
        from .models.design import variant
        from .solvers.optimize import load_vehicle

        if not 0.0 <= a.recuperation <= 1.0:  # named as the option the user gave, not as the file's key (NaN too)
            raise InputError("--recuperation", f"{a.recuperation:g}", "is not a share in [0, 1] of the braking torque")
        vehicle = variant(load_vehicle(a.vehicle), {"hybrid.recuperation_share": a.recuperation})
    from .solvers.optimize import load_vehicle, refuse_a_second_state

    vehicle = load_vehicle(vehicle)  # a vehicle the DP cannot take is refused before the compile message too
    refuse_a_second_state(vehicle)
    from .solvers.jit import announce_compilation

    paper_grid = not a.no_paper_grid and settings.chosen_method != "exact" and not settings.is_augmented
    announce_compilation((settings.chosen_method, "exact") if paper_grid else (settings.chosen_method,), say)
    r = optimize(vehicle, a.cycle, settings, progress=say, converge_g_per_km=a.converge)
    s = r.summary()
    series = vehicle.is_series
    ref = r.reference
    paper = None
    if not a.no_paper_grid and r.method != "exact" and not settings.is_augmented:
        from dataclasses import replace

        try:
            paper = optimize(vehicle, a.cycle, replace(settings, method="exact", soc_levels=1000, level_current_a=None,
                                                         error_estimate=False, corridor_soc=None), with_reference=False)
        except WorkbenchError as e:
            paper = e
    free = None
    if s["transitions"] == "physics" and not a.no_paper_grid:  # the paper's free starts and shifts, beside
        from dataclasses import replace

        try:
            free = optimize(vehicle, a.cycle, replace(settings, transitions="free", error_estimate=False), with_reference=False)
        except WorkbenchError as e:
            free = e
    extra = "".join([", the cycle's gears" if settings.prescribed_gears else "",
                     ", forward-difference kinematics" if settings.kinematics == "forward" else ""])
    print(f"\nOptimal operation: {s['vehicle']} on {s['cycle']}  (method {s['method']}, {s['step_s']:g} s, "
          f"{s['soc_levels']} SoC levels in [{settings.soc_min}, {settings.soc_max}], "
          + (f"{settings.torque_points} torque points, the cost-to-go interpolated" if s["method"] == "grid"
             else f"{s['level_current_a']:.2f} A per level") + f"{extra})")
    from .solvers.result import with_error_bar

    est = s["co2_g_per_km_error_estimate"]
    co2 = with_error_bar(s["co2_g_per_km"], est) + ("" if est is None else
                                                     f": the converged optimum lies at most {est:.2f} below")
    rows = [("CO2", co2)]
    if s["end_price_g_per_soc"] is not None:  # the mixed method's soft charge-sustaining end: the headline is corrected
        rows = [("CO2, SoC-corrected", co2),
                ("CO2 of the decisions", f"{s['co2_g_per_km_uncorrected']:.2f} g/km, the final SoC {s['soc_deficit']:.2e} below "
                 f"the target, priced at {s['end_price_g_per_soc']:.0f} g per unit SoC (+{s['end_correction_g']:.3f} g; "
                 "the marginal price of charge at the start)")]
    if s["grid_co2_g_per_kwh"] is not None:  # a charge-depleting problem: the headline is the engine's and the grid's CO2
        rows = [("CO2, engine and grid", co2),
                ("CO2 of the engine", f"{s['fuel_co2_g_per_km']:.2f} g/km (tank to wheel)"),
                ("CO2 of the grid", f"{s['grid_co2_g_per_km']:.2f} g/km: {s['grid_electricity_kwh']:.3f} kWh from the grid to "
                 f"recharge to SoC {s['soc_initial']:.4f} at {s['grid_co2_g_per_kwh']:g} g/kWh (charging efficiency "
                 f"{s['charging_efficiency']:g})"),
                ("electric distance", f"{s['electric_distance_km']:.3f} of {s['distance_km']:.3f} km")]
    # what the comparisons below compare: the cost where the DP minimised it, else the CO2
    key, unit, digits = ("cost_eur_per_100km", "EUR/100 km", 4) if s["objective"] == "money" else ("co2_g_per_km", "g/km", 3)
    if s["objective"] == "money":  # the DP minimised the cost: it has the error bar, the CO2 figures are its results
        cost_est = s["cost_eur_per_100km_error_estimate"]
        cost = with_error_bar(s["cost_eur_per_100km"], cost_est, "EUR/100 km") + (
            "" if cost_est is None else f": the converged optimum lies at most {cost_est:.2f} below")
        grid = (f"{s['grid_co2_g_per_km']:.2f} g/km at {s['grid_co2_g_per_kwh']:g} g/kWh" if s["grid_co2_g_per_kwh"] is not None
                else "not counted (no --grid-co2)")
        rows = [("cost, fuel and electricity", cost),
                ("prices", f"{s['fuel_price_eur_per_kg']:g} EUR/kg of fuel, {s['electricity_price_eur_per_kwh']:g} EUR/kWh "
                 f"(one kWh costs what the fuel of {s['electricity_weight_g_per_kwh']:.0f} g of CO2 costs)"),
                ("electricity from the grid", f"{s['grid_electricity_kwh']:.3f} kWh to recharge to SoC {s['soc_initial']:.4f} "
                 f"(charging efficiency {s['charging_efficiency']:g}; negative: a credit)"),
                ("CO2 of the engine", f"{s['fuel_co2_g_per_km']:.2f} g/km (tank to wheel; of the money optimum)"),
                ("CO2 of the grid", grid),
                ("electric distance", f"{s['electric_distance_km']:.3f} of {s['distance_km']:.3f} km")]
    note = s["counts"].get("error_estimate_note")
    if note:  # why there is none, or why it came from finer resolutions
        rows.append(("error estimate", note))
    if isinstance(paper, WorkbenchError):
        rows.append(("the paper's method, its grid", f"not solvable: {paper}"))
    elif paper is not None:
        ps = paper.summary()
        change = f"{100 * (ps[key] / s[key] - 1):+.1f} %" if s[key] > 0 else f"{ps[key] - s[key]:+.2f} {unit}"
        rows.append(("the paper's method, its grid", f"{ps[key]:.2f} {unit} (exact levels, 1000 levels: "
                     f"{change}, electric driving rounded to levels)"))
    total = f"{s['co2_g']:.1f} g" + ("" if s["grid_co2_g_per_kwh"] is None else
                                      f" from the engine, {s['grid_co2_g_per_km'] * s['distance_km']:.1f} g from the grid")
    rows += [("CO2 total", total),
            ("distance", f"{s['distance_km']:.3f} km"), ("SoC initial -> final", f"{s['soc_initial']:.4f} -> {s['soc_final']:.4f}"),
            ("SoC range used", f"{s['soc_min_reached']:.4f} - {s['soc_max_reached']:.4f}"),
            ("SoC final, replayed", f"{s['soc_final_replayed']:.6f} (the decisions run forward through the model)"),
            (("genset speed changes / starts" if series else "gear shifts / engine starts"),
             f"{s['gear_shifts']} / {s['engine_starts']}"),
            ("starts and shifts", transitions_line(s, series)),
            ("runtime", f"{s['runtime_s']:.2f} s (with the error estimate; the first call also compiles the kernels)")]
    if isinstance(free, WorkbenchError):
        rows.append(("starts and shifts free", f"not solvable: {free}"))
    elif free is not None:
        fs = free.summary()
        rows.append(("starts and shifts free", f"{fs[key]:.2f} {unit} (the paper's assumption: "
                     f"{fs[key] - s[key]:+.2f} {unit}), {fs['gear_shifts']} {'speed changes' if series else 'shifts'} / "
                     f"{fs['engine_starts']} starts, {transitions_line(fs, series)}"))
    if s["resolution_study"]:
        rows.append(("resolution study", ", ".join(f"{x['soc_levels']} levels"
                                                   f"{' x %d torque points' % x['torque_points'] if 'torque_points' in x else ''}"
                                                   f" {x[key]:.{digits}f}" for x in s["resolution_study"]) + f" {unit}"))
    finer = s["counts"].get("finer_control_grid")
    if finer:  # the grid method's bound also takes the change a finer control grid makes
        from .solvers.optimize import ERROR_BAR_FACTOR

        rows.append(("finer control grid", f"{finer['soc_levels']} levels x {finer['torque_points']} torque points "
                     f"{finer[key]:.{digits}f} {unit} (the error estimate is {ERROR_BAR_FACTOR:g} times the larger change)"))
    c = s["counts"]
    if "rounded_to_level_steps" in c:
        rows.append(("steps rounded to a level", f"{c['rounded_to_level_steps']} ({c['rounded_to_level_friction_energy_j'] / 1000:.1f} kJ to the brakes)"))
    for label, value in rows:
        print(f"  {label:<30} {value}")
    print("  operating modes (share of time):")
    for name, share in s["modes"].items():
        if share["time_share"] > 0:
            print(f"    {name:<28} {100 * share['time_share']:5.1f} %")
    print(f"\nConventional reference: {ref['vehicle'] or 'none'}")
    best = ref["conventional_best_gear_co2_g_per_km"]
    pres = ref["conventional_prescribed_gears_co2_g_per_km"]
    if pres is not None:
        print(f"  {'prescribed gears':<30} {pres:.2f} g/km   hybrid saves {100 * (1 - s['co2_g_per_km'] / pres):.1f} %")
    if best is not None:
        print(f"  {'best gear per step':<30} {best:.2f} g/km   hybrid saves {100 * (1 - s['co2_g_per_km'] / best):.1f} %")
    for note in ref.get("notes", []):
        print(f"  note: {note}")
    steps = None
    if ref["vehicle"] is not None:  # the decomposition runs from that conventional car to the hybrid
        try:
            from .studies.analysis import saving_breakdown

            from .models import Vehicle

            hybrid = vehicle if isinstance(vehicle, Vehicle) else _load_vehicle(a.vehicle)  # the variant, if one
            steps = saving_breakdown(r, hybrid, _load_cycle(a.cycle), conventional=hybrid.reference)
        except WorkbenchError as e:
            print(f"  (no saving decomposition: {e})")
    if steps:
        print("\nWhere the saving comes from (g CO2/km; the fuel switch is not hybridisation):")
        for st in steps:
            change = "" if st is steps[0] else f"{st['change_g_per_km']:+8.2f}"
            print(f"  {st['step']:<32} {st['co2_g_per_km']:8.2f} {change}")
        if s["transitions"] == "physics":
            print("  (the steps before the optimum take engine starts and gear shifts free; the optimum pays them"
                  + (f": {s['co2_g_per_km'] - free.summary()['co2_g_per_km']:+.2f} g/km of its battery-use step)"
                     if free is not None and not isinstance(free, WorkbenchError) else ")"))
    if a.csv:
        write_atomically(a.csv, lambda tmp: r.to_dataframe().to_csv(tmp, index=False))
        print(f"time series written to {a.csv}")
    if a.json:
        write_atomically(a.json, lambda tmp: r.to_json(tmp))
        print(f"result written to {a.json}")
    return 0


def _load_vehicle(name):
    from .models import Vehicle

    return Vehicle.load(name)


def _load_cycle(name):
    from .models import DriveCycle

    return DriveCycle.load(name)


def cmd_torques(a) -> int:
    from .models import DriveCycle, Vehicle, required_torques, torque_summary

    import math

    from .solvers.optimize import MAX_STEPS

    if a.step is not None and not (math.isfinite(a.step) and a.step > 0):
        raise InputError("--step", str(a.step), "must be a positive number of seconds")
    v = Vehicle.load(a.vehicle)
    c = DriveCycle.load(a.cycle)
    c.check_moves()
    if a.step is not None and c.duration_s / a.step > MAX_STEPS:
        raise InputError("--step", f"{a.step:g}", f"makes {c.duration_s / a.step:,.0f} steps of {c.name}; at most {MAX_STEPS:,}")
    from .models.longitudinal import refuse_series_gears

    refuse_series_gears(v, "the required torque per gear")   # before anything is printed
    req = required_torques(v, c, a.step)
    print(f"Required engine-side torque per gear: {v.name} on {c.name} ({req.n_steps} steps of {req.step_s:g} s, "
          f"{req.distance_m / 1000:.3f} km)")
    print(torque_summary(v, req).to_string(index=False, float_format=lambda x: f"{x:.3f}"))
    return 0


def cmd_preview(a) -> int:
    import math

    from .studies import preview_study
    from .studies.analysis import WHOLE_CYCLE, distinct_horizons
    from .studies.execution import check_scheduler

    check_scheduler(a.scheduler, reach=True)  # before any work: a wrong address is known at once
    horizons, horizons_m, given = [], [], []
    for text in a.horizons.split(","):
        text = text.strip()
        metres = text.endswith("m")
        number = text[:-1].strip() if metres or text.endswith("s") else text
        try:
            h = WHOLE_CYCLE if text in ("whole", "inf") else float(number)
        except ValueError:
            raise InputError("--horizons", text, "is not a number of seconds, of metres (500m) or 'whole'") from None
        if not (h >= 0 and (math.isfinite(h) or h == WHOLE_CYCLE)) or (metres and not math.isfinite(h)):
            raise InputError("--horizons", text, "must be a number of seconds or metres >= 0, or 'whole'")
        (horizons_m if metres else horizons).append(h)
        given.append((text, None if metres else h, h if metres else None))
    if a.replan is not None and not (math.isfinite(a.replan) and a.replan > 0):
        raise InputError("--replan", str(a.replan), "must be a positive number of seconds")
    from .models import DriveCycle

    cycle = DriveCycle.load(a.cycle)
    cycle.check_moves()
    distinct_horizons(given, cycle)
    figure = a.figure or f"preview_{cycle.name}.html"
    check_outputs(a, (("--figure", figure), ("--csv", a.csv)))
    say = None if a.quiet else say_line
    if a.workers is not None and a.workers < 1:
        raise InputError("--workers", str(a.workers), "is not a positive whole number")
    df = preview_study(a.vehicle, cycle, horizons, a.preview, replan_every_s=a.replan, with_ecms=not a.no_ecms, progress=say,
                       scheduler=a.scheduler, workers=a.workers, horizons_m=horizons_m)
    shown = df.copy()
    shown["failure"] = shown["failure"].fillna("")
    for col in ("ms_per_decision", "longest_plan_ms"):  # the DP's row has none: blank, not 'None'
        shown[col] = [f"{x:.2f}" if isinstance(x, (int, float)) and math.isfinite(x) else "" for x in shown[col]]
    cols = ["strategy", "corrected_g_per_km", "saving_captured_percent", "preview_gain_percent", "ms_per_decision",
            "longest_plan_ms", "failure"]
    print(f"\nWhat preview is worth: {df.attrs['cycle']}, preview '{a.preview}', charge priced at "
          f"{df.attrs['price_g_per_soc']:.0f} g CO2 per unit SoC (the DP's marginal cost); g/km SoC-corrected")
    base = df.attrs["battery_unused_g_per_km"]
    print("  saving captured: of the DP's saving over the hybrid that never uses its battery"
          + (f" ({base:.2f} g/km)" if base is not None else " (not defined here: that car cannot drive this cycle)")
          + "; preview gain: of the gap between no preview (0 s) and the DP")
    print(shown[cols].rename(columns={"corrected_g_per_km": "g/km", "saving_captured_percent": "saving captured %",
                                      "preview_gain_percent": "preview gain %", "ms_per_decision": "ms/decision",
                                      "longest_plan_ms": "longest plan ms"})
          .to_string(index=False, float_format=lambda x: f"{x:.2f}", na_rep=""))
    for name, note in df.attrs.get("share_notes", {}).items():
        print(f"  {'saving captured' if name.startswith('saving') else 'preview gain'} %: not given: {note}")
    from .viz import plots

    fig = plots.preview_figure(df)
    write_atomically(figure, lambda tmp: fig.write_html(str(tmp), include_plotlyjs=True))
    print(f"figure written to {figure}")
    if a.csv:
        write_atomically(a.csv, lambda tmp: df.to_csv(tmp, index=False))
        print(f"table written to {a.csv}")
    return 0


def cmd_cycles(a) -> int:
    from .models import DriveCycle

    for name in DriveCycle.names():
        c = DriveCycle.load(name)
        print(f"{name:<22} {c.duration_s:7.0f} s {c.distance_m / 1000:8.3f} km  max {c.max_speed_kmh:6.1f} km/h"
              f"{'  gears' if c.gear is not None else ''}{'  grade' if (c.grade_m_per_m != 0).any() else ''}")
    return 0


def cmd_vehicles(a) -> int:
    from .models import Vehicle

    for name in Vehicle.names():
        v = Vehicle.load(name)
        kind = "hybrid" if v.is_hybrid else "conventional"
        ref = f"  (saving against {v.reference})" if v.reference else ""
        print(f"{name:<32} {kind:<13} {v.mass_kg:6.0f} kg  {v.n_gears} gears  {v.name}{ref}")
    return 0


# the registered strategies compare() runs anyway (ECMS tuned, A-ECMS, rule-based) or that need data
# of their own (a recorded trajectory: --recorded)
COMPARED_ALWAYS = ("ecms", "rule-based", "recorded")


def _registered_strategy(name: str):
    """An instance of a registered strategy built without arguments, or InputError saying so."""
    from .control.registry import STRATEGIES, strategy

    cls = strategy(name)
    try:
        return cls()
    except TypeError as e:
        raise InputError("--strategy", name, f"{STRATEGIES.origin(name)} registers {STRATEGIES[name]!r}, which cannot be "
                         f"built without arguments ({e})") from None


def cmd_compare(a) -> int:
    import pandas as pd

    from .control import Recorded, compare
    from .solvers import Settings

    check_outputs(a, (("--csv", a.csv),))
    if "predictive" not in a.strategy:  # the predictive strategy's options say nothing without it
        for flag, value, default in (("--horizon", a.horizon, None), ("--horizon-m", a.horizon_m, None),
                                     ("--preview", a.preview, "perfect")):
            if value != default:
                raise InputError(flag, str(value), "applies to the predictive strategy: add --strategy predictive")
    settings = Settings(step_s=a.step, soc_levels=a.levels, soc_min=a.soc_min, soc_max=a.soc_max)
    settings.validate()
    recorded = Recorded.from_csv(a.recorded) if a.recorded else None  # read (and checked) before any solve
    say = None if a.quiet else say_line
    from .models import DriveCycle

    for cycle in a.cycle or ["NEDC"]:
        DriveCycle.load(cycle).check_moves()  # every cycle read and checked before the first solve
    tables = []
    for cycle in a.cycle or ["NEDC"]:
        extra = [recorded] if recorded else []
        for name in dict.fromkeys(a.strategy):  # in the order given, each once
            if name == "predictive":
                from .control import Predictive

                extra.append(Predictive(horizon_s=a.horizon, horizon_m=a.horizon_m, preview=a.preview))
            else:
                extra.append(_registered_strategy(name))
        table, _ = compare(a.vehicle, cycle, settings, progress=say, extra=extra)
        table.insert(0, "cycle", cycle)
        tables.append(table)
        lam = table.attrs["soc_correction_g_per_unit_soc"]
        print(f"\n{cycle}: SoC correction {lam:.1f} g CO2 per unit SoC ({table.attrs['soc_correction_method']})")
        shown = table.rename(columns={"co2_g_per_km": "g/km", "soc_final": "final SoC", "soc_corrected_co2_g_per_km": "corrected g/km",
                                      "gap_to_optimum_percent": "gap %", "gear_shifts_per_min": "shifts/min",
                                      "engine_starts": "starts", "runtime_s": "runtime s"}).drop(columns="cycle")
        print(shown.to_string(index=False, float_format=lambda x: f"{x:.3f}"))
    if a.csv:
        write_atomically(a.csv, lambda tmp: pd.concat(tables).to_csv(tmp, index=False))
        print(f"table written to {a.csv}")
    return 0


def cmd_compare_topologies(a) -> int:
    import numpy as np

    from .solvers import Settings
    from .studies.analysis import compare_topologies

    check_outputs(a, (("--csv", a.csv),))
    vehicles = None
    if a.vehicle:
        vehicles = {}
        for item in a.vehicle:
            label, sep, path = item.partition("=")
            if not sep or not label or not path:
                raise InputError("--vehicle", item, "give an arrangement as LABEL=FILE (P3=my_p3.toml)")
            vehicles[label] = path
    settings = Settings(step_s=a.step)
    settings.validate()
    table = compare_topologies(vehicles, a.cycle or ["NEDC"], settings, progress=None if a.quiet else say_line)
    for cycle, part in table.groupby("cycle", sort=False):
        print(f"\n{cycle}: the optimum of each arrangement (g CO2/km, SoC-corrected; the saving against the conventional "
              "car in its best gear; the change of start-stop with fuel cut, and of the battery's use)")
        shown = part.assign(**{"g/km": [f"{x:.2f} (+0/-{e:.2f})" if np.isfinite(x) else "-"
                                        for x, e in zip(part.co2_g_per_km, part.error_g_per_km)]})
        shown = shown[["arrangement", "g/km", "saving_percent", "start_stop_fuel_cut_g_per_km", "battery_use_g_per_km",
                       "electric_time_share", "recuperated_kj", "braking_kj", "engine_starts", "gear_shifts", "runtime_s"]]
        print(shown.rename(columns={"saving_percent": "saving %", "start_stop_fuel_cut_g_per_km": "start-stop g/km",
                                    "battery_use_g_per_km": "battery g/km", "electric_time_share": "electric time",
                                    "recuperated_kj": "recuperated kJ", "braking_kj": "braking kJ", "engine_starts": "starts",
                                    "gear_shifts": "shifts", "runtime_s": "runtime s"})
              .to_string(index=False, float_format=lambda x: f"{x:.2f}"))
        for note in dict.fromkeys(n for n in part.note if n):
            print(f"  note: {note}")
        if (part.topology == "series").any():
            print("  series: its start-stop column is its genset following the motor's power without the battery, its shifts "
                  "are changes of the genset's speed")
    if a.csv:
        write_atomically(a.csv, lambda tmp: table.to_csv(tmp, index=False))
        print(f"table written to {a.csv}")
    return 0


def cmd_sweep(a) -> int:
    from .solvers import Settings
    from .studies.design import parse_vary, sweep

    if not a.vary:
        raise InputError("--vary", "(none)", "give at least one, e.g. --vary battery.strings_in_parallel=1,2,3")
    if a.workers is not None and a.workers < 1:
        raise InputError("--workers", str(a.workers), "is not a positive whole number")
    if not a.out.strip():
        raise InputError("--out", repr(a.out), "is empty; give a folder")
    for parent in Path(a.out).resolve().parents:
        if parent.exists() and not parent.is_dir():
            raise InputError("--out", a.out, f"{parent} is a file, not a folder")
    vary = {}
    for text in a.vary:
        key, values = parse_vary(text)
        if key in vary:
            raise InputError("--vary", key, "is given twice; put all its values in one --vary")
        vary[key] = values
    settings = Settings(step_s=a.step, soc_levels=a.levels, soc_min=a.soc_min, soc_max=a.soc_max)
    table = sweep(a.vehicle, a.cycle or ["NEDC"], vary, settings, scheduler=a.scheduler, workers=a.workers, out=a.out,
                  progress=not a.quiet)
    att = table.attrs
    computed = (f"{att['run_computed']} computed on {att['run_workers']} worker(s) ({att['run_scheduler']})"
                if att["run_computed"] else "none computed")
    print(f"\nDesign study: {att['vehicle']}; {table['variant'].nunique()} variant(s) x {len(att['cycles'])} cycle(s) = "
          f"{len(table)} optimum(s): {computed}, {att['run_from_store']} read from the store, {att['run_wall_s']:.1f} s")
    ok = table[table["status"] == "ok"]
    for cycle in att["cycles"]:
        rows = ok[ok["cycle"] == cycle]
        if rows.empty:
            print(f"  {cycle}: no variant could be solved")
            continue
        best = rows.loc[rows["co2_g_per_km"].idxmin()]
        values = ", ".join(f"{k}={best[k]:g}" if isinstance(best[k], (int, float)) else f"{k}={best[k]}" for k in att["vary"])
        from .solvers.result import with_error_bar

        bound = best['error_estimate_g_per_km']
        print(f"  {cycle}: lowest {with_error_bar(best['co2_g_per_km'], None if bound != bound else bound, 'g CO2/km')} with {values} "
              f"({best['added_mass_kg']:+.0f} kg); range {rows['co2_g_per_km'].min():.2f}-{rows['co2_g_per_km'].max():.2f}")
    bad = table[table["status"] != "ok"]
    for _, row in bad.iterrows():
        print(f"  variant {row['variant']} on {row['cycle']}: {row['status']}: {row['reason']}")
    print(f"Table: {Path(a.out) / 'results.csv'} (and results.parquet)")
    return 0 if bad.empty else 3


def input_files(a) -> dict:
    """The files a command reads (cycle, vehicle and its component maps, recorded trajectory,
    parameters), resolved: an output path is never one of them."""
    from .models.schema import VEHICLE_SCHEMA
    from .models.vehicle import Vehicle, _component_file

    from .models.cycle import cycle_files

    out = {}
    for attr, kind in (("cycle", "cycle"), ("vehicle", "vehicle"), ("recorded", "recorded trajectory"), ("params", "parameters")):
        value = getattr(a, attr, None)
        for x in value if isinstance(value, list) else [value]:
            if attr == "cycle":  # a trip's parts that are files too ("route.csv*2")
                for path in cycle_files(x):
                    out[path] = "the cycle file"
            elif isinstance(x, str) and Path(x).is_file():
                out[Path(x).resolve()] = f"the {kind} file"
    vehicle = getattr(a, "vehicle", None)
    if isinstance(vehicle, str):
        try:
            v = Vehicle.load(vehicle)
        except InputError:
            return out  # the command itself says what is wrong with it
        for section, keys in VEHICLE_SCHEMA.items():
            for key, spec in keys.items():
                names = (v.source_data or {}).get(section, {}).get(key) if section else None
                if spec.kind not in ("file", "files") or names is None:
                    continue
                for name in names if isinstance(names, list) else [names]:
                    try:
                        out[_component_file(v.path, section, key, {section: {key: name}})] = f"[{section}] {key} of the vehicle"
                    except InputError:
                        pass
    return out


def cmd_learn(a) -> int:
    from .solvers import Settings

    needs = {"dataset": ("--out",), "train": ("--data", "--out"), "evaluate": ("--model",)}[a.action]
    for flag in needs:
        if getattr(a, flag.lstrip("-").replace("-", "_")) is None:
            raise InputError(flag, "missing", f"'workbench learn {a.action}' needs {' and '.join(needs)}")
    foreign = {"dataset": ("--data", "--model", "--csv"), "train": ("--cycle", "--held-out", "--model", "--csv"),
               "evaluate": ("--data", "--out", "--held-out")}[a.action]
    for flag in foreign:
        if getattr(a, flag.lstrip("-").replace("-", "_")) is not None:
            raise InputError(flag, str(getattr(a, flag.lstrip("-").replace("-", "_"))), f"is not an option of 'learn {a.action}'")
    for flag, path in (("--out", a.out),):
        if path is not None and Path(path).exists():
            raise InputError(flag, path, "exists: a dataset or model file is never overwritten; choose another name")
        if path is not None and Path(path).suffix != ".npz":
            raise InputError(flag, path, "a dataset or model file ends in .npz")
    for flag, value, least in (("--seed", a.seed, 0), ("--epochs", a.epochs, 1), ("--synthetic", a.synthetic, 0),
                               ("--validation", a.validation, 0), ("--dagger", 0 if a.dagger is None else a.dagger, 0)):
        if value < least:
            raise InputError(flag, str(value), f"must be a whole number >= {least}")
    if a.action != "dataset":
        for flag, value, default in (("--step", a.step, 0.5), ("--synthetic", a.synthetic, 24), ("--validation", a.validation, 2),
                                     ("--synthetic-duration", a.synthetic_duration, 1800.0), ("--grade-sigma", a.grade_sigma, 0.03)):
            if value != default:
                raise InputError(flag, str(value), f"is an option of 'learn dataset', not of 'learn {a.action}'")
    if a.no_route_ahead and a.action != "train":
        raise InputError("--no-route-ahead", "given", f"is an option of 'learn train', not of 'learn {a.action}'")
    if a.dagger is not None and a.action != "train":
        raise InputError("--dagger", str(a.dagger), f"is an option of 'learn train', not of 'learn {a.action}'")
    check_outputs(a, (("--out", a.out), ("--csv", a.csv)))
    if a.action == "dataset":
        from .learn.dataset import HELD_OUT, TRAINING, dataset

        settings = Settings(step_s=a.step)
        settings.validate()
        out = Path(a.out)
        ds = dataset(a.vehicle, a.cycle or TRAINING, a.held_out or HELD_OUT, settings, synthetic=a.synthetic,
                     synthetic_duration_s=a.synthetic_duration, seed=a.seed, validation=a.validation,
                     grade_sigma=a.grade_sigma,
                     store=out.with_name(out.stem + ".optima"),
                     scheduler=a.scheduler, workers=a.workers, progress=not a.quiet)
        ds.save(out)
        for name, o in ds.optima.items():
            said = f"{o['co2_g_per_km']:.2f} g/km, {o['steps']} steps" if o["status"] == "ok" else f"{o['status']}: {o['reason']}"
            print(f"  {name}: {said}")
        for name, why in ds.synthetic_dropped.items():
            print(f"  {name}: not driveable, replaced ({why.split(':')[0]})")
        print(f"{len(ds)} rows from {sum(o['status'] == 'ok' for o in ds.optima.values())} optima written to {out}; held out: "
              f"{', '.join(n for n, _ in ds.cycles.held_out)}")
        return 0
    if a.action == "train":
        from .learn.dataset import load_dataset
        from .learn.features import PREVIEW_FEATURES
        from .learn.model import LEFT_OUT, train

        ds = load_dataset(a.data, a.vehicle)
        a.dagger = 2 if a.dagger is None else a.dagger
        if a.dagger:
            from .learn.dagger import DAGGER_LEFT_OUT, train_with_dagger

            left_out = DAGGER_LEFT_OUT + (PREVIEW_FEATURES if a.no_route_ahead else ())
            model, ds = train_with_dagger(ds, a.dagger, scheduler=a.scheduler, workers=a.workers, progress=not a.quiet,
                                          kind=a.kind, epochs=a.epochs, seed=a.seed, left_out=left_out)
        else:
            left_out = LEFT_OUT + (PREVIEW_FEATURES if a.no_route_ahead else ())
            model = train(ds, kind=a.kind, epochs=a.epochs, seed=a.seed, progress=not a.quiet, left_out=left_out)
        model.save(a.out)
        h = model.header
        print(f"{h['kind']} trained on {h['rows']} rows of {len(h['split']['training'])} cycles: the DP's gear and engine "
              f"flag on {100 * h['training_accuracy_slot']:.1f} % of the training rows; "
              f"{'it reads the route grade ahead' if model.reads_route_ahead else 'it does not read the route ahead'}; "
              f"written to {a.out}")
        for r in h.get("dagger", []):
            print(f"DAgger round {r['round']}: {r['rows']} states of the learner labelled by the optimum (the learner chose "
                  f"its slot in {100 * (r['learner_agrees'] or 0):.1f} % of them)"
                  + (f"; the learner left the SoC window on {', '.join(r['stopped'])}" if r["stopped"] else ""))
        if h.get("validation_gap_percent"):
            gaps = ", ".join(f"{g:g} g: " + (f"{v:+.2f} %" if v is not None else "leaves the SoC window")
                             for g, v in h["validation_gap_percent"].items())
            print(f"the learned prior's weight {h['prior_g']:g} g, chosen on {', '.join(h['validation_cycles'])} (not trained "
                  f"on) by the mean gap to the DP: {gaps}")
        return 0
    import pandas as pd

    from .learn.evaluate import NOISE, evaluate
    from .learn.model import load

    stems = [Path(m).stem for m in a.model]
    if len(set(stems)) < len(stems):
        raise InputError("--model", ", ".join(a.model), "two model files of one name: their rows would be mixed; rename one")
    models = {stem: load(m) for stem, m in zip(stems, a.model)}
    first = next(iter(models.values())).split
    cycles = a.cycle or list(first.held_out_sources) or [n for n, _ in first.held_out]
    table = evaluate(models, cycles, a.vehicle, None, predictive=not a.no_predictive,
                     noise=None if a.no_noise else NOISE, progress=not a.quiet)
    shown = table.rename(columns={"soc_corrected_co2_g_per_km": "corrected g/km", "gap_to_dp_percent": "gap %",
                                  "engine_starts": "starts", "gear_shifts": "shifts", "infeasible_requests": "refused",
                                  "decisions_per_s": "decisions/s"})
    for cycle, part in shown.groupby("cycle", sort=False):
        print(f"\n{cycle} (the DP's error bar {part['dp_error_bar_percent'].iloc[0]:.2f} %):")
        print(part[["strategy", "corrected g/km", "gap %", "starts", "shifts", "refused", "decisions/s"]].to_string(
            index=False, float_format=lambda x: f"{x:.2f}"))
    print()
    for cycle, g in table.attrs["goal"].items():
        print(f"{cycle}: {g['strategy']} (named in advance): {g.get('gap_to_dp_percent', float('nan')):+.2f} % against the DP; within "
              f"1.5 %: {'yes' if g['within_1_5_percent'] else 'no'}; better than A-ECMS: {'yes' if g['better_than_a_ecms'] else 'no'}")
    if a.csv:
        write_atomically(a.csv, lambda tmp: pd.DataFrame(table).to_csv(tmp, index=False))
        print(f"table written to {a.csv}")
    return 0


def check_outputs(a, outputs) -> None:
    """Every output path checked before the computation (check_output_path), none given twice,
    and none of them a file the command reads: an output never replaces an input."""
    given = [(option, path) for option, path in outputs if path is not None]
    for option, path in given:
        check_output_path(path, option)
    inputs = input_files(a)
    seen = {}
    for option, path in given:
        target = Path(path).resolve()
        if target in inputs:
            raise InputError(option, path, f"is {inputs[target]}: an output never replaces a file the command reads")
        if target in seen:
            raise InputError(f"{seen[target]}/{option}", path, "is given for both: one file would overwrite the other")
        seen[target] = option


def check_output_path(path: str, option: str) -> None:
    """Before any computation: an output file goes into an existing, writable folder and is not
    a folder itself (the error would otherwise come after the whole computation)."""
    import os
    from pathlib import Path

    p = Path(path)
    if not str(path).strip():
        raise InputError(option, repr(path), "is empty; give a file name")
    if p.is_dir() or str(path).endswith(("/", "\\")):
        raise InputError(option, path, "is a folder; give a file name")
    if p.exists() and not p.is_file():
        raise InputError(option, path, "is not a regular file (a device or a pipe is never replaced)")
    folder = p.parent if str(p.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(option, path, f"the folder {folder} does not exist")
    if not os.access(folder, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise InputError(option, path, "is not writable")


def _unique_key_loader(where: str):
    """A yaml.SafeLoader that refuses a key given twice in one mapping (YAML itself would take the
    last one silently), naming the line of both."""
    import yaml

    class UniqueKeyLoader(yaml.SafeLoader):
        def construct_mapping(self, node, deep=False):
            seen = {}
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                try:
                    first = seen.get(key)
                except TypeError:  # an unhashable key: the constructor says what is wrong with it
                    break
                if first is not None:
                    raise InputError(where, f"line {key_node.start_mark.line + 1}", f"key {key!r} is given twice (first on "
                                     f"line {first}); YAML would keep only the last: give it once")
                seen[key] = key_node.start_mark.line + 1
            return super().construct_mapping(node, deep=deep)

    return UniqueKeyLoader


def _safe_yaml(text: str, where: str):
    """YAML without anchors and aliases (a few hundred bytes of aliases expand to gigabytes),
    without Python tags and without a key given twice; an error names the place."""
    import yaml

    try:
        if any(isinstance(t, (yaml.AliasToken, yaml.AnchorToken)) for t in yaml.scan(text)):
            raise InputError(where, "YAML", "anchors and aliases (& and *) are not accepted; write the values out")
        return yaml.load(text, Loader=_unique_key_loader(where))  # noqa: S506 - a SafeLoader
    except yaml.YAMLError as e:
        first = str(e).splitlines()[0] if str(e) else "not valid YAML"
        mark = getattr(e, "problem_mark", None)
        place = f"line {mark.line + 1}" if mark is not None else "YAML"
        raise InputError(where, place, first) from None


def read_study(path: str) -> dict:
    """A report study file: 'parameters: {...}' and optionally 'grid: {KEY: [values]}'."""
    from pathlib import Path

    p = Path(path)
    if not p.is_file():
        raise InputError(path, "file", "does not exist")
    if p.stat().st_size > 1_000_000:
        raise InputError(path, "file", f"{p.stat().st_size:,} bytes is too large for a study file")
    data = _safe_yaml(p.read_text(encoding="utf-8", errors="replace"), path)
    data = {} if data is None else data
    if not isinstance(data, dict):
        raise InputError(path, "top level", "needs 'parameters:' and optionally 'grid:'")
    unknown = sorted(set(data) - {"parameters", "grid"})
    if unknown:
        raise InputError(path, f"key {unknown[0]!r}", "unknown; a study has 'parameters:' and 'grid:'")
    for key in ("parameters", "grid"):
        if data.get(key) is not None and not isinstance(data[key], dict):
            raise InputError(path, key, f"needs KEY: value lines, not {type(data[key]).__name__}")
    return data


def _yaml_value(text: str, where: str = "value"):
    return _safe_yaml(text, where)


REPORT_MODULES = ("papermill", "nbconvert", "nbformat", "yaml", "latex2mathml", "plotly", "ipykernel")


def cmd_report(a) -> int:
    import importlib.util

    missing = [m for m in REPORT_MODULES if importlib.util.find_spec(m) is None]
    if missing:
        print(f"workbench: error: 'workbench report' needs the report extra ({', '.join(missing)} missing): "
              "pip install 'hev-workbench[report]'", file=sys.stderr)
        return 2
    from .report import NOTEBOOKS, headline, run_report

    base, grid = {}, {}
    if a.params:
        data = read_study(a.params)
        base.update(data.get("parameters") or {})
        grid.update(data.get("grid") or {})
    for item in a.set:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise InputError("--set", item, "needs KEY=VALUE")
        base[key.strip()] = _yaml_value(value, f"--set {item}")
    for item in a.grid:
        key, sep, values = item.partition("=")
        if not sep or not key.strip():
            raise InputError("--grid", item, "needs KEY=V1,V2")
        grid[key.strip()] = [_yaml_value(v, f"--grid {item}") for v in values.split(",")]
    both = sorted(set(base) & set(grid))
    if both:
        raise InputError("--set/--grid", both[0], "is given a value and a grid of values; give one of them")
    notebooks = NOTEBOOKS
    if a.notebooks:
        wanted = [w.strip() for w in a.notebooks.split(",") if w.strip()]  # '01,' is notebook 01, not all of them
        notebooks = [nb for nb in NOTEBOOKS if any(nb == w or nb.startswith(w) for w in wanted)]
        if not notebooks:
            raise InputError("--notebooks", a.notebooks, f"matches no notebook; there are {NOTEBOOKS}")
    import signal

    def stop(signum, frame):  # SIGTERM (a batch system, kill): stop like Ctrl-C, so the kernel is shut down,
        raise KeyboardInterrupt  # the lock released and the index written

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        if a.scheduler is not None:
            from .studies.execution import check_scheduler

            check_scheduler(a.scheduler)
        if a.workers is not None and a.workers < 1:
            raise InputError("--workers", str(a.workers), "is not a positive whole number")
        statuses = run_report(base, grid, notebooks, a.out, progress=say_line, scheduler=a.scheduler, workers=a.workers,
                              resume=a.resume)
    except ValueError as e:
        print(f"workbench: error: {e}", file=sys.stderr)
        return 2
    finally:
        signal.signal(signal.SIGTERM, previous)
    from pathlib import Path
    print(f"\nReport: {Path(a.out).resolve() / 'index.html'}")
    for st in statuses:
        h = headline(st["results"])
        line = f"  {st['run']:<40}"
        if h["co2_g_per_km"] is not None:
            line += f" {h['co2_g_per_km']:.2f} g CO2/km"
            if h["saving_vs_best_gear"] is not None:
                line += f", {100 * h['saving_vs_best_gear']:.1f} % below the conventional gasoline car in its best gear"
            if h["saving_vs_same_engine"] is not None:
                line += f" ({100 * h['saving_vs_same_engine']:.1f} % below the hybrid's engine in a conventional car)"
        else:
            done = ", ".join(f"{nb} {info['seconds']:.0f} s" for nb, info in st["notebooks"].items() if info.get("ok"))
            line += f" {done} (no headline: notebook 04 did not run)"
        print(line + ("" if st["ok"] else f"  FAILED: {st['error']}"))
    return 0 if all(st["ok"] for st in statuses) else 4


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    try:
        return {"optimize": cmd_optimize, "torques": cmd_torques, "cycles": cmd_cycles, "vehicles": cmd_vehicles,
                "report": cmd_report, "compare": cmd_compare, "preview": cmd_preview, "sweep": cmd_sweep,
                "compare-topologies": cmd_compare_topologies, "learn": cmd_learn}[a.command](a)
    except BrokenPipeError:  # the output was piped into a program that stopped reading (| head)
        sys.stderr.close()
        return 0
    except OSError as e:  # a full disk, a read-only folder: the file is named, nothing half-written is left
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        print(f"workbench: error: {where}{e.strerror or e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # the kernel of an interrupted report dies with it; its client's pending future would report
        # "Kernel died" at exit through asyncio's logger: expected here, not the user's business
        import logging

        logging.getLogger("asyncio").setLevel(logging.CRITICAL)
        print("workbench: interrupted (no result file was written; a report's index lists its finished runs; a sweep "
              "keeps its finished optimums in <out>/tasks/ and the same command resumes it)", file=sys.stderr)
        return 130
    except InfeasibleError as e:
        print(f"workbench: infeasible: {e}", file=sys.stderr)
        return 3
    except WorkbenchError as e:
        print(f"workbench: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
