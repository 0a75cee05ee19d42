"""Write the notebooks in notebooks/ (without outputs). The .py source here is what is reviewed;
run it after editing: ``python tools/build_notebooks.py``."""

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

OUT = Path(__file__).resolve().parent.parent / "notebooks"

IMPORTS = """import workbench as wb
from workbench.studies import analysis
from workbench.viz import plots
from workbench.report import record
plots.setup_notebook()"""


def md(text):
    return new_markdown_cell(text.strip("\n"))


def code(text, tags=None):
    c = new_code_cell(text.strip("\n"))
    if tags:
        c.metadata["tags"] = tags
    return c


def params(text):
    return code(text, ["parameters"])


def write(name, cells):
    nb = new_notebook(cells=cells, metadata={
        "kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"},
        "language_info": {"name": "python"}})
    nbformat.write(nb, str(OUT / f"{name}.ipynb"))


# =============================================================================================
write("01_required_torques", [
    md("""
# 1 · Required torques: the backward vehicle model

The optimiser needs, for every time step of the route and every gear, the speed and the torque
the power train must deliver at the gearbox input. They follow from the speed trace alone: the
causal chain is read backwards, from the wheels to the engine (*backward* or *quasi-static*
simulation, chapter 2 of the paper)."""),
    code(IMPORTS),
    params("""
VEHICLE = "hybrid_wagon_cng"
CYCLE = "NEDC"
STEP_S = 0.5
T_START = None   # a part of the cycle [s], None for all of it
T_END = None
RESULTS_PATH = None"""),
    code("""
vehicle = wb.Vehicle.load(VEHICLE)
cycle = wb.DriveCycle.load(CYCLE).part(T_START, T_END)
plots.cycle_figure(cycle)"""),
    md(r"""
## Driving resistance (eq. 2.1)

$$F_{dr} = F_{rr} + F_{wd} + F_a + F_{sl}
 = m g c_r \cos\alpha + \tfrac{\rho}{2} c_d A v^2 + m a + m g \sin\alpha$$

Each step of width $\Delta t$ uses the mean of its end speeds and the acceleration
$a = (v_1 - v_0)/\Delta t$; then $F_a\,\bar v\,\Delta t$ is exactly the change of kinetic energy.
A vehicle file may give coast-down coefficients $F = f_0 + f_1 v + f_2 v^2$ instead of
$c_r$, $c_d$, $A$."""),
    code("""
req = wb.required_torques(vehicle, cycle, STEP_S)
plots.driving_resistance_figure(vehicle, req)"""),
    md(r"""
## From the wheel to the engine (eqs. 2.2-2.5)

$$\tau_{wh} = F_{dr}\, r_{wh} + 4 J_{wh}\, \alpha_{wh} \qquad (2.2)$$

The paper calls $r_{wh}$ the wheel *diameter*; the lever arm of the tyre force is the rolling
**radius**, which is what the code uses. Through the gearbox with overall ratio $i_n$ and the
constant efficiency $\eta$ (eq. 2.3) — dividing by $\eta$ while power flows to the wheels and
multiplying by it when it flows back (braking):

$$\tau_{in} = \frac{\tau_{wh}}{i_n\,\eta}\ (\tau_{wh} \ge 0), \qquad \tau_{in} = \frac{\tau_{wh}\,\eta}{i_n}\ (\tau_{wh} < 0)$$

The engine side (engine, clutches and motor) is always accelerated (eq. 2.4). As printed,
eq. 2.4 adds $\omega_{wh}^2\, i_n\, J_{en}$, which is not a torque (its unit is
$\mathrm{kg\,m^2\,s^{-2}}$ times $i_n$, and it does not vanish at constant speed). The physically
right term is the inertia times the angular acceleration of the engine shaft:

$$\tau_{en} = \tau_{in} + J_{en}\, i_n\, \alpha_{wh} \quad (2.4, \text{corrected}), \qquad
 \omega_{en} = \omega_{wh}\, i_n \quad (2.5)$$"""),
    code("""
drive = wb.driveability(vehicle, req)
plots.required_torque_figure(vehicle, req, drive)"""),
    md(r"""
A gear is **driveable** (eq. 4.2) when both machines together exceed the required torque, and
the engine or the motor can turn at its speed. Below idle speed a running engine turns at idle
with a slipping clutch. Hollow points cannot be driven in that gear; first gear overspeeds on the
extra-urban part."""),
    code("""
plots.required_torque_timeseries_figure(req)"""),
    code("""
summary = wb.torque_summary(vehicle, req)
summary"""),
    code("""
record({"vehicle": vehicle.name, "cycle": cycle.name, "steps": req.n_steps, "distance_km": req.distance_m / 1000,
        "driveable_share": dict(zip(summary.gear.astype(str), summary.driveable_share_of_moving_time)),
        "peak_required_torque_nm": dict(zip(summary.gear.astype(str), summary.peak_required_torque_nm)),
        "undriveable_steps": int(drive.undriveable_steps().size)}, RESULTS_PATH)"""),
])

# =============================================================================================
write("02_component_maps", [
    md("""
# 2 · Component maps: motor current map, battery, engine CO2 map

The three machines of the power train are described by measured maps (chapter 2 of the paper).
The data are ADVISOR's public measurements, converted into the project's own files (see
`maps/README.md` for the formats and `tools/convert_source_data.py` for what was done)."""),
    code(IMPORTS + "\nimport numpy as np"),
    params("""
VEHICLE = "hybrid_wagon_cng"
SOC_MIN = 0.55
SOC_MAX = 0.65
RESULTS_PATH = None"""),
    code("""
vehicle = wb.Vehicle.load(VEHICLE)
motor, battery, engine = vehicle.motor, vehicle.battery, vehicle.engine
plots.motor_current_map_figure(motor)"""),
    md(r"""
## The electric motor: a current map (eq. 2.6, Fig. 2-2)

The map gives the DC current $I(\tau, n)$ drawn at a constant measuring voltage $U_{meas}$, so
that the electrical power is

$$P_{em}(\tau, n) = I(\tau, n)\, U_{meas} \qquad (2.6)$$

Why not an efficiency map? Efficiency relates mechanical to electrical power. At standstill the
mechanical power $\tau\,\omega$ is zero, so is the efficiency, and the electrical power — the
current needed to hold a torque — cannot be recovered from it. The current can:"""),
    code("""
plots.standstill_current_figure(motor)"""),
    md(r"""
ADVISOR publishes efficiency maps, so the current map here is *derived*: losses
$L = P_{el} - P_{mech}$ from the efficiency where it is defined; at 0 rpm the losses of the first
measured speed at the same torque (copper losses depend on torque); none at zero torque and zero
speed. Near standstill a stronger generating torque costs *more* current than it gives (the
losses exceed the mechanical power), so the generating limit used is where the current is least —
the dashed line. Between the limits the current rises strictly with torque at every speed, so the
DP can find the torque for an exact current (chapter 4)."""),
    code("""
analysis.motor_roundtrip_table(motor).round(3)"""),
    md(r"""
## The battery (eqs. 2.7-2.10, Fig. 2-4)

A Randles model without its dynamic parts: the terminal voltage is the SoC-dependent internal
voltage plus the drop over the internal resistance, with the current positive when charging:

$$U_{term} = U_i(SoC) + I\,R_i \qquad (2.7)$$

SoC integrates the current. The paper writes $SoC(t) = C_{bat}\int I\,dt + SoC_0$ (2.8) and calls
$C_{bat}$ an equivalent capacity; dimensionally it is the **inverse** of the charge capacity,
$C_{bat} = 1/Q$ (in 1/(A s)), which is how the code reads it. With $I = P/U_{term}$ (2.9):

$$I = \frac{-U_i + \sqrt{U_i^2 + 4 P R_i}}{2 R_i} \qquad (2.10)$$

where $P$ is the terminal power, positive when charging; $R_i$ is the charge or discharge
resistance according to its sign. Discharge beyond $U_i^2 / (4R_i)$ is impossible."""),
    code("""
plots.battery_figure(battery, (SOC_MIN, SOC_MAX))"""),
    code("""
analysis.battery_power_table(battery, 0.6).round(3)   # the last column reproduces the first"""),
    md("""
## The engine CO2 map (Fig. 2-5)

CO2 mass flow over speed and torque. The natural-gas engine is the Saturn 1.9 l map scaled to
1.6 l at the same mean effective pressure, burning natural gas at the same efficiency: 56 g CO2
per MJ of fuel instead of 73.4 g/MJ for gasoline. The contour shows specific CO2 in g/kWh."""),
    code("""
plots.engine_map_figure(engine)"""),
    code("""
record({"motor": motor.name, "u_meas_v": motor.u_meas_v, "motor_max_torque_nm": float(motor.max_torque_nm_curve.max()),
        "standstill_current_at_max_torque_a": float(motor.current_a_at(0.0, motor.max_torque_nm(0.0))),
        "battery_u_internal_at_0_6_v": float(battery.u_internal(0.6)), "battery_capacity_ah": battery.capacity_as / 3600,
        "engine_min_specific_co2_g_per_kwh": float(np.nanmin(engine.specific_co2_map_g_per_kwh())), "engine_idle_co2_g_per_s": engine.idle_co2_g_per_s},
       RESULTS_PATH)"""),
])

# =============================================================================================
write("03_dynamic_programming", [
    md("""
# 3 · Dynamic programming: Bellman's principle, decision counts, SoC resolution

> "An optimal policy has the property that whatever the initial state and initial decision are,
> the remaining decisions must constitute an optimal policy with regard to the state resulting
> from the first decision." — Bellman, 1957"""),
    code(IMPORTS),
    params("""
STEPS = 6          # the small example: steps, the first and the last with one state
STATES = 4
SEED = 3
VEHICLE = "hybrid_wagon_cng"
SOC_WINDOW = 0.1
LEVELS = [250, 1000, 4000]
STEP_WIDTHS_S = [0.5, 1.0]
RESULTS_PATH = None"""),
    md(r"""
## A small example, solved step by step (Fig. 3-1)

For every state of the current step only the cheapest way from the states of the previous step
has to be kept: the best cost to arrive at each state is the cheapest sum of a predecessor's best
cost and the transition. Move the slider to follow the solution from left to right; the red path
is the optimum, read backwards from the single end state."""),
    code("""
example = analysis.bellman_example(STEPS, STATES, SEED)
plots.bellman_figure(example)"""),
    md(r"""
## How many decisions? (eqs. 3.1 and 3.2)

With $n$ steps, $x$ states and one state in the first and the last step, the DP compares

$$d = x^2 (n - 3) + 2x \qquad (3.1)$$

transitions, while brute force enumerates all $c = x^{n-2}$ paths (3.2). The example above is
checked against both:"""),
    code("""
{"dp_decisions": example.decisions, "eq_3_1": analysis.decisions_eq_3_1(STATES, STEPS),
 "brute_force_paths": example.combinations, "eq_3_2": analysis.combinations_eq_3_2(STATES, STEPS),
 "dp_optimum": example.optimum, "brute_force_optimum": example.brute_force_optimum}"""),
    code("""
plots.decision_count_figure()"""),
    md(r"""
## The hybrid's state: SoC levels, and what one level means (eq. 4.1)

The state is the battery SoC, divided into levels. A step up or down by one level in one time
step needs the current

$$I = \frac{\Delta SoC}{C_{bat}\,\Delta t} \qquad (4.1)$$

and, through the battery and the current map, a motor torque. Levels and step width together set
the *torque resolution* of the optimisation — which must stay reasonable at low motor speeds.
The paper chose 0.5 s and 1000 levels over 10 % SoC. The decisions of the real problem are far
fewer than eq. 3.1 says, since only the level steps that the machines can make are possible."""),
    code("""
vehicle = wb.Vehicle.load(VEHICLE)
tables = [analysis.level_resolution(vehicle, SOC_WINDOW, n, dt) for n in LEVELS for dt in STEP_WIDTHS_S]
plots.resolution_figure(tables)"""),
    code("""
record({"dp_decisions": example.decisions, "eq_3_1": analysis.decisions_eq_3_1(STATES, STEPS),
        "brute_force_paths": example.combinations, "optimum": example.optimum,
        "brute_force_optimum": example.brute_force_optimum,
        "level_current_a": {f"{int(t['levels'][0])} levels, {t['step_s'][0]} s": float(t['level_current_a'][0]) for t in tables}},
       RESULTS_PATH)"""),
])

# =============================================================================================
write("04_optimal_operation", [
    md(r"""
# 4 · The optimal operation on a cycle

The DP of chapter 4: states are SoC levels; in every step each driveable gear is tried and every
SoC level step the machines allow. A step of $k$ levels needs the exact battery current
$I_k = k\,\Delta SoC / (C_{bat}\,\Delta t)$ (eq. 4.1), the terminal power
$P = (U_i + R_i I_k)\,I_k$ (eqs. 2.7, 2.9), the motor current $-P/U_{meas}$ and so the motor torque
from the current map inverted at the step's speed (eq. 2.6); the engine gives the rest, within

$$\tau_{dr}(i,t) - \tau_{max,ce}(n) \le \tau_{em}(t) \le \min\big(\tau_{max,em}(n),\ \tau_{dr}(i,t)\big) \qquad (4.2)$$

and its CO2 comes from the map. The recursion runs backwards over the steps,
$V_t(i) = \min_{g,k}\, c_t(i, g, k) + V_{t+1}(i+k)$, from the final SoC level
(charge-sustaining: the initial one). Every modelling assumption is listed in
`result.assumptions`."""),
    code(IMPORTS + "\nimport numpy as np"),
    params("""
VEHICLE = "hybrid_wagon_cng"
CYCLE = "NEDC"
STEP_S = 0.5
SOC_MIN = 0.55
SOC_MAX = 0.65
LEVELS = 1000
METHOD = "exact"
RECUPERATION = None        # None: the vehicle's share (a third)
BATTERY_FACTOR = 1.0       # strings in parallel; the levels scale with it (one level keeps its current)
T_START = None
T_END = None
INTERACTIVE = True         # the explorer at the end; papermill sets False
RESULTS_PATH = None"""),
    code("""
settings = wb.Settings(step_s=STEP_S, soc_min=SOC_MIN, soc_max=SOC_MAX, soc_levels=LEVELS, method=METHOD,
                       recuperation_share=RECUPERATION)
vehicle, settings = analysis.battery_variant(wb.Vehicle.load(VEHICLE), settings, BATTERY_FACTOR)
cycle = wb.DriveCycle.load(CYCLE).part(T_START, T_END)
result = wb.optimize(vehicle, cycle, settings)
s = result.summary()
{k: s[k] for k in ("co2_g_per_km", "co2_g", "distance_km", "soc_initial", "soc_final", "runtime_s", "gear_shifts", "engine_starts")}"""),
    md("""
## Torques, gear and SoC (Fig. 6-1)

Zoom in on any part: all panels share the time axis. The paper's findings are visible:
recuperation in every deceleration (the motor takes up to a third of the braking torque), the
engine's load point shifted up at constant speed to charge the battery, electric driving at low
load, and the battery drawn down just before the long final deceleration recharges it."""),
    code("""
plots.result_figure(result)"""),
    code("""
plots.mode_share_figure(result)"""),
    md("""
## Engine operating points, with and without the hybrid

The conventional car (same engine efficiency, gasoline) in its best gear runs at low load where
specific CO2 is high; the hybrid moves the engine's points up to better efficiency, or switches it
off."""),
    code("""
ref = wb.conventional_co2(wb.Vehicle.load("conventional_wagon_gasoline"), cycle, STEP_S, "best")
plots.engine_map_figure(vehicle.engine, analysis.engine_points(result, ref), title="Engine operating points on the CO2 map")"""),
    md("""
## Against the conventional car, and where the saving comes from

The waterfall goes from the conventional gasoline car on the prescribed gears to the hybrid
optimum: choosing the best gear, burning natural gas, carrying the hybrid's extra mass, switching
the engine off at standstill and in braking, and finally using the battery (recuperation,
load-point shifting, boost and electric driving)."""),
    code("""
steps = analysis.saving_breakdown(result, vehicle, cycle)
plots.saving_waterfall_figure(steps)"""),
    code("""
import pandas as pd
pd.DataFrame(steps)"""),
    md("""
## Explore

Change the cycle, the battery size, the SoC window, the levels or the recuperation share: the
optimiser re-runs and the figure updates (not run by papermill)."""),
    code("""
if INTERACTIVE:
    from workbench.viz.explorer import explorer
    display(explorer(cycle=CYCLE if CYCLE in wb.DriveCycle.names() else "NEDC"))"""),
    code("""
ref_all = result.reference
record({"co2_g_per_km": result.co2_g_per_km, "co2_g": result.co2_g, "distance_km": result.distance_m / 1000,
        "soc_initial": float(result.soc[0]), "soc_final": float(result.soc[-1]), "runtime_s": result.runtime_s,
        "conventional_best_gear_co2_g_per_km": ref_all["conventional_best_gear_co2_g_per_km"],
        "conventional_prescribed_gears_co2_g_per_km": ref_all["conventional_prescribed_gears_co2_g_per_km"],
        "saving_vs_best_gear": 1 - result.co2_g_per_km / ref_all["conventional_best_gear_co2_g_per_km"],
        "modes": {k: v["time_share"] for k, v in result.mode_shares().items()},
        "breakdown": {x["step"]: x["co2_g_per_km"] for x in steps}}, RESULTS_PATH)"""),
])

# =============================================================================================
write("05_sensitivity", [
    md("""
# 5 · Sensitivity: grid convergence, battery, SoC window, recuperation, cycles

How much do the results depend on the discretisation, and how does the saving potential change
with the hardware and the route?"""),
    code(IMPORTS),
    params("""
VEHICLE = "hybrid_wagon_cng"
CYCLE = "NEDC"
STEP_S = 0.5
LEVELS = 1000
CONVERGENCE_LEVELS = [250, 500, 1000, 2000]
CONVERGENCE_GRID_LEVELS = [100, 200, 400]
BATTERY_FACTORS = [0.5, 1.0, 2.0, 4.0]
SOC_WINDOWS = [0.05, 0.1, 0.2]
RECUPERATION_SHARES = [0.0, 0.333, 0.667, 1.0]
CYCLES = ["NEDC", "WLTC_3b", "UDDS", "HWFET", "US06", "Artemis_urban", "Artemis_road", "Artemis_motorway_130", "NREL2VAIL"]
RESULTS_PATH = None"""),
    code("""
vehicle = wb.Vehicle.load(VEHICLE)
cycle = wb.DriveCycle.load(CYCLE)
settings = wb.Settings(step_s=STEP_S, soc_levels=LEVELS)"""),
    md("""
## Grid convergence

The exact-level method (the paper's) approaches the optimum from above as the levels get finer:
at the paper's grid one level of 0.5 s is 4.3 A, about 1.3 kW, and electric driving must round its
current to a whole level. The grid method (DPM/DynaProg style: motor torque on a control grid,
cost-to-go interpolated) is nearly grid-independent at much coarser SoC grids. Both approach each
other."""),
    code("""
conv = analysis.grid_convergence(vehicle, cycle, CONVERGENCE_LEVELS, CONVERGENCE_GRID_LEVELS, STEP_S, progress=print)
plots.convergence_figure(conv)"""),
    code("""
conv"""),
    md("""
## Battery capacity

Strings in parallel: capacity and current limits up, resistance down. The levels are scaled with
the capacity so that one level keeps its current (eq. 4.1); at a fixed number of levels a larger
battery would get a coarser torque resolution."""),
    code("""
battery = analysis.sweep(vehicle, cycle, "battery_factor", BATTERY_FACTORS, settings)
plots.sweep_figure(battery, "battery_factor", "Saving against battery capacity", "battery capacity factor [-]")"""),
    md("## SoC window (levels scaled to keep the level size)"),
    code("""
window = analysis.sweep(vehicle, cycle, "soc_window", SOC_WINDOWS, settings)
plots.sweep_figure(window, "soc_window", "Saving against the usable SoC window", "SoC window width [-]")"""),
    md("## Recuperation share"),
    code("""
recup = analysis.sweep(vehicle, cycle, "recuperation_share", RECUPERATION_SHARES, settings)
plots.sweep_figure(recup, "recuperation_share", "Saving against the recuperated share of the braking torque", "recuperation share [-]")"""),
    md("""
## Cycles, and the real route with grade

The Vail route climbs over the Rocky Mountains: its grade comes from the recorded elevation over
distance (the forward-looking information of the paper's title). A cycle the hybrid cannot drive
within its battery's limits (US06 asks for more boost current than the 6 Ah pack's 100 A at
117 km/h) stays in the table with the reason in `error`."""),
    code("""
cycles = analysis.sweep(vehicle, cycle, "cycle", CYCLES, settings, progress=print)
plots.sweep_figure(cycles, "cycle", "Saving on different cycles", "cycle")"""),
    code("""
cycles"""),
    code("""
record({"convergence": conv.to_dict(orient="list"), "battery": battery.to_dict(orient="list"),
        "soc_window": window.to_dict(orient="list"), "recuperation": recup.to_dict(orient="list"),
        "cycles": cycles.to_dict(orient="list")}, RESULTS_PATH)"""),
])
# =============================================================================================
write("06_strategies", [
    md(r"""
# 6 · Real-time strategies against the optimum, and the price of driveability

The DP optimum is a benchmark: "the determined energy consumption ... can be used as a benchmark
for an implemented real-time strategy of operation". Causal strategies see only the present
step. They are simulated through the same models and limits as the DP and give the same result
type. A strategy that ends at another SoC than it started is corrected by the CO2 equivalent of
the difference,

$$m_{CO2}^{corr} = m_{CO2} - \lambda\,(SoC_{end} - SoC_0), \qquad
\lambda = \frac{m^*_{CO2}(SoC_{end} = SoC_0 + \delta) - m^*_{CO2}(SoC_{end} = SoC_0 - \delta)}{2\delta}$$

the DP optimum's marginal cost of charge on the same cycle ($\delta = 0.005$)."""),
    code(IMPORTS + "\nimport pandas as pd\nfrom workbench import control"),
    params("""
VEHICLE = "hybrid_wagon_cng"
CYCLE = "NEDC"
STEP_S = 0.5
LEVELS = 1000
T_START = None
T_END = None
PARETO_CYCLES = ["NEDC", "WLTC_3b"]
PARETO_PENALTIES = [0.0, 0.1, 0.3, 1.0, 3.0]
PARETO_LEVELS = 500
RESULTS_PATH = None"""),
    code("""
vehicle = wb.Vehicle.load(VEHICLE)
cycle = wb.DriveCycle.load(CYCLE).part(T_START, T_END)
settings = wb.Settings(step_s=STEP_S, soc_levels=LEVELS)
table, results = control.compare(vehicle, cycle, settings, progress=print)
table"""),
    md("""
The strategies: **ECMS** with its equivalence factor tuned (bisection) until it ends where it
started on this cycle — it needs the cycle in advance; **A-ECMS**, which moves the factor with a PI
controller on the SoC error and needs no cycle knowledge; a **rule-based** strategy of the kind used
in production (electric launch, load-point shift below the target SoC, assistance at high power,
a speed-based shift schedule). Both DP methods are listed: the exact-level method at the paper's
grid rounds electric driving to whole levels and is a few per cent above the grid method."""),
    code("""
plots.strategy_soc_figure(results)"""),
    code("""
points = {name: r.engine_points() for name, r in results.items() if not name.startswith("DP, exact")}
plots.engine_map_figure(vehicle.engine, points, title="Engine operating points: the optimum and each strategy")"""),
    code("""
plots.result_figure(results["rule-based"])"""),
    md(r"""
## The price of driveability

The plain optimum shifts gears and starts the engine whenever it saves a fraction of a gram. With
the previous gear and the engine state as extra states, the DP can charge a penalty (in g CO2
equivalent) per shift or per start: $V_t(i, p) = \min_s \big[P(p, s) + \min_k c_t(i, k, s) + V_{t+1}(i+k, s)\big]$.
As the penalty grows, shifts and starts fall and CO2 rises: the Pareto front."""),
    code("""
fronts = analysis.driveability_fronts(vehicle, PARETO_CYCLES, PARETO_PENALTIES,
                                      wb.Settings(step_s=STEP_S, soc_levels=PARETO_LEVELS), progress=print)
plots.pareto_figure(fronts)"""),
    code("""
pd.concat(fronts, names=["front"]).reset_index(level=0)"""),
    code("""
record({"comparison": table.to_dict(orient="list"), "soc_correction_g_per_unit_soc": table.attrs["soc_correction_g_per_unit_soc"],
        "pareto": {k: v.to_dict(orient="list") for k, v in fronts.items()}}, RESULTS_PATH)"""),
])
print("notebooks written to", OUT)
