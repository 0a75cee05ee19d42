"""Every notebook runs headlessly with small parameters; the batch runner and the explorer work."""

import json
import re

import nbformat
import pytest

from workbench.report import NOTEBOOK_DIR, NOTEBOOKS, execute, run_report

SMALL = {
    "01_required_torques": {"T_END": 300},
    "02_component_maps": {},
    "03_dynamic_programming": {"LEVELS": [500, 1000], "STEP_WIDTHS_S": [0.5]},
    "04_optimal_operation": {"T_START": 780, "T_END": 1180},
    "05_sensitivity": {"LEVELS": 200, "CONVERGENCE_LEVELS": [100, 200], "CONVERGENCE_GRID_LEVELS": [50],
                       "CONVERGENCE_MIXED_LEVELS": [135, 270],
                       "BATTERY_FACTORS": [1.0, 2.0], "SOC_WINDOWS": [0.1], "RECUPERATION_SHARES": [0.0, 0.333],
                       "CYCLES": ["NEDC", "US06"]},
    "06_strategies": {"T_END": 390, "LEVELS": 500, "PARETO_CYCLES": ["NEDC"], "PARETO_PENALTIES": [0.0, 1.0],
                      "PARETO_LEVELS": 200},
    "07_preview": {"T_START": 780, "T_END": 1180, "HORIZONS": [0, 10], "HORIZONS_M": [1000], "COMPARE_HORIZON_S": 10.0},
    "08_design_study": {},  # it reads the shipped sweep table: no solve
    "09_topologies": {"T_END": 120.0},  # the shipped study table, six optima on the NEDC's first 120 s
    "10_plugin": {"TRIP_T_END": 1022.0, "REPEATS": [1, 2], "GRIDS": [50.0, 900.0]},  # WLTC 3b low and medium (to rest), once and twice
    "11_learning": {"TRAINING_CYCLES": ["NEDC", "UDDS"], "SYNTHETIC": 1, "SYNTHETIC_DURATION_S": 300.0, "SOC_OFFSETS": [0.0],
                    "EPOCHS": 15, "DAGGER": 1, "EVALUATE_CYCLES": ["HWFET"], "SHOW_CYCLE": "HWFET", "PREDICTIVE": False, "NOISY": False},
}


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_committed_notebooks_have_no_outputs_and_a_parameters_cell(name):
    nb = nbformat.read(str(NOTEBOOK_DIR / f"{name}.ipynb"), as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(not c.get("outputs") and c.get("execution_count") is None for c in code)
    tagged = [c for c in code if "parameters" in c.metadata.get("tags", [])]
    assert len(tagged) == 1
    assert "RESULTS_PATH: Optional[str] = None" in tagged[0].source
    # papermill --help-notebook shows a type and a help text for every parameter
    import papermill as pm

    params = pm.inspect_notebook(str(NOTEBOOK_DIR / f"{name}.ipynb"))
    assert params and all(p["inferred_type_name"] not in ("None", "") and p["help"] for p in params.values()), params
    # no stray control characters (a LaTeX '\\tau' written as a tab, say)
    assert not any(ord(ch) < 32 and ch != "\n" for c in nb.cells for ch in c.source)
    assert any(c.cell_type == "markdown" and "$" in c.source for c in nb.cells) or name == "05_sensitivity"


# the notebooks' share of the fixture below, longest first (s, one thread): 07 39, 05 28, 06 20, the others 7-9
LONGEST_FIRST = ("07_preview", "10_plugin", "11_learning", "05_sensitivity", "06_strategies")


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    """Every notebook run once with SMALL, as :func:`execute` runs it in a report. The notebooks
    are independent (each its own kernel, its own files in ``out``), so they run two at a time
    where two cores are free (each in a process of its own, as a report's workers run them):
    the same notebooks, parameters and records as one after the other, in about half the time."""
    import multiprocessing
    import os
    from concurrent.futures import ProcessPoolExecutor

    out = tmp_path_factory.mktemp("notebooks")
    order = [*LONGEST_FIRST, *(n for n in NOTEBOOKS if n not in LONGEST_FIRST)]
    assert sorted(order) == sorted(NOTEBOOKS)
    workers = max(1, min(2, len(os.sched_getaffinity(0))))
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        running = {name: pool.submit(execute, name, SMALL[name], out) for name in order}
        return {name: running[name].result() for name in NOTEBOOKS}, out


def test_learning_notebook_records_a_held_out_table_and_the_environments_returns(executed):
    r = executed[0]["11_learning"]
    assert r["held_out"] == ["WLTC_3b", "Artemis_urban", "HWFET", "NREL2VAIL"]
    assert set(r["trained_on"]) == {"NEDC", "UDDS", "synthetic-0"} and not set(r["trained_on"]) & set(r["held_out"])
    assert list(r["gap_to_dp_percent"]) == ["HWFET"]
    gaps = r["gap_to_dp_percent"]["HWFET"]
    assert gaps["DP optimum"] == 0.0 and "A-ECMS" in gaps and any("learned prior" in k for k in gaps)
    assert min(gaps.values()) >= -0.5  # nothing beats the optimum by more than its error bar (0.2-0.3 % here)
    assert abs(r["costate_median_g_per_soc"] / r["marginal_cost_g_per_soc"] - 1) < 0.15
    assert 0.5 < r["held_out_engine_share"] <= 1.0
    # one DAgger round: the network's own states of every training cycle, labelled by the optimum;
    # the network reads what the step before did, the linear baseline (no DAgger) does not
    (round_,) = r["dagger"]
    assert round_["round"] == 1 and round_["rows"] > 1000 and 0.5 < round_["learner_agrees"] < 1.0
    assert "engine ran the step before" in r["network_reads"] and "engine ran the step before" not in r["linear_reads"]
    env = r["env_returns"]
    assert env["dp"] > env["naive"] and env["dp"] >= env["network"] - 1.0
    cem = r["cem_returns"]  # the cross-entropy agent improves on its first draws and stays below the DP
    assert cem["agent"] > cem["first_draws_mean"] and cem["dp"] >= cem["agent"] - 1.0


def test_plugin_notebook_records_the_plans_against_the_optimum_and_the_grid(executed):
    r = executed[0]["10_plugin"]
    assert r["strings"] == 1 and 3.4 < r["battery_kwh"] < 3.6
    above = r["plans_above_optimum_percent"]
    assert list(above) == ["WLTC_3b[0-1022] x 1", "WLTC_3b[0-1022] x 2"]
    for trip, plans in above.items():
        assert set(plans) == {"blended", "cd-cs", "grid-price"}
        assert min(plans.values()) > -1.0, trip  # the optimum is the least (to the level grid's tolerance)
        assert plans["cd-cs"] > plans["grid-price"], trip
    # the trip twice as long spends the pack further: the plans that must spend it end lower
    ends = r["soc_end"]
    assert ends["WLTC_3b[0-1022] x 2"]["cd-cs"] < ends["WLTC_3b[0-1022] x 1"]["cd-cs"]
    g = r["by_grid_g_per_km"]
    assert g["900"]["DP optimum"] > g["50"]["DP optimum"]
    assert g["900"]["grid-price"] < g["900"]["blended"]  # on a coal-heavy grid spending the pack loses
    # with a free end and no limit binding, charge is worth the grid's price of putting it back
    assert r["value_of_charge_median_g_per_kwh"]["900"] == pytest.approx(900.0 * r["grid_j_per_stored_j"], rel=0.02)


def test_required_torques_notebook_records_the_nedc_part(executed):
    r = executed[0]["01_required_torques"]
    assert r["steps"] == 600 and r["undriveable_steps"] == 0
    assert r["driveable_share"]["3"] == 1.0
    assert r["peak_required_torque_nm"]["5"] > r["peak_required_torque_nm"]["1"]


def test_component_maps_notebook_records_the_maps(executed):
    r = executed[0]["02_component_maps"]
    assert r["battery_u_internal_at_0_6_v"] == pytest.approx(40 * 7.7294)
    assert r["standstill_current_at_max_torque_a"] > 20
    assert 550 < r["engine_min_specific_co2_g_per_kwh"] < 650  # 56 g/MJ at 34 % efficiency: 593 g/kWh


def test_dp_notebook_matches_brute_force_and_eq_3_1(executed):
    r = executed[0]["03_dynamic_programming"]
    assert r["optimum"] == r["brute_force_optimum"]
    assert r["dp_decisions"] == r["eq_3_1"] == 56
    assert r["level_current_a"]["1000 levels, 0.5 s"] == pytest.approx(4.32)
    # the toy solved forward (the paper's drawing) gives the backward (the solvers') optimum and path
    assert r["forward_optimum"] == r["optimum"] and r["forward_path_equal"]
    # the real cost-to-go: the optimum at the start; from more charge than the optimal path has,
    # the rest of the cycle is cheaper; stored energy is worth a positive, plausible CO2
    assert r["cost_to_go_start_g"] == pytest.approx(r["exact_co2_g"], rel=1e-12)
    assert r["continuation_soc"] > r["soc_on_path_at_step"] and r["continuation_g"] < r["cost_to_go_on_path_at_step_g"]
    assert 300 < r["equivalence_median_g_per_kwh"] < 1500


def test_optimal_operation_notebook_beats_the_conventional_car_on_the_eudc(executed):
    r = executed[0]["04_optimal_operation"]
    # charge-sustaining: the soft end may stop up to its 6 levels (0.0011) below, the charge priced
    assert r["soc_initial"] - 1.2e-3 <= r["soc_final"] <= r["soc_initial"] + 1e-3
    assert r["method"] == "mixed" and r["co2_g_per_km_error_estimate"] is not None
    assert r["paper_grid_co2_g_per_km"] > r["co2_g_per_km"]  # the paper's grid rounds electric driving to levels
    assert r["co2_g_per_km"] < r["conventional_best_gear_co2_g_per_km"] < r["conventional_prescribed_gears_co2_g_per_km"]
    steps = list(r["breakdown"].values())
    assert steps[-1] == pytest.approx(r["co2_g_per_km"])
    # the chattering count reads the same shifts as the result, from result.to_dataframe()
    assert r["chatter"]["gear_shifts"] == r["gear_shifts"] > 0
    assert 0 <= r["chatter"]["shifts_back_within"] < r["gear_shifts"]


def test_sensitivity_notebook_records_sweeps_and_the_undriveable_cycle(executed):
    r = executed[0]["05_sensitivity"]
    assert r["battery"]["co2_g_per_km"][1] <= r["battery"]["co2_g_per_km"][0]
    assert r["recuperation"]["co2_g_per_km"][0] > r["recuperation"]["co2_g_per_km"][1]
    assert r["cycles"]["co2_g_per_km"][1] is None and "battery allows 100 A" in r["cycles"]["error"][1]
    from workbench.solvers.registry import BUILT_IN

    assert set(r["convergence"]["method"]) == set(BUILT_IN)  # the convergence study compares the shipped methods


def test_strategies_notebook_records_the_comparison_and_the_pareto_front(executed):
    r = executed[0]["06_strategies"]
    names = r["comparison"]["strategy"]
    assert any(n.startswith("ECMS") for n in names) and "rule-based" in names and "A-ECMS" in names
    front = r["pareto"]["NEDC, shift penalty"]
    assert front["gear_shifts"][1] < front["gear_shifts"][0]
    assert front["co2_g_per_km"][1] >= front["co2_g_per_km"][0] - 1e-9


def test_preview_notebook_records_the_horizons_against_the_dp(executed):
    r = executed[0]["07_preview"]
    assert r["horizons"] == ["0 s", "10 s", "1000 m", "whole cycle"] and r["horizons_s"] == [0, 10, "whole"]
    g = dict(zip(r["horizons"], r["predictive_g_per_km"]))
    assert g["10 s"] < g["0 s"] and g["1000 m"] < g["10 s"]                        # more preview beats less
    assert abs(g["whole cycle"] - r["dp_g_per_km"]) <= r["dp_error_estimate_g_per_km"]  # the whole cycle: the DP
    assert set(r["previews"]) == {"perfect", "smoothed", "noisy"} and r["previews"]["perfect"] == pytest.approx(g["10 s"], abs=1e-9)
    assert max(r["previews"].values()) < g["0 s"]  # route data and a noisy preview are still worth something
    assert any(k.startswith("ECMS") for k in r["ecms_g_per_km"]) and "A-ECMS" in r["ecms_g_per_km"]


def test_design_study_notebook_reads_the_shipped_table_and_picks_the_best_design_within_the_budget(executed):
    from workbench.studies.design import best_within, by_variant, read_table

    r = executed[0]["08_design_study"]
    assert r["variants"] == 48 and r["cycles"] == ["NEDC", "WLTC_3b"] and r["failed"] == 0
    designs = by_variant(read_table(NOTEBOOK_DIR / "data" / "design_study" / "results.csv"))
    best = best_within(designs, 1500.0)["best"]
    assert r["best_co2_g_per_km_mean"] == pytest.approx(best["co2_g_per_km_mean"], rel=1e-12)
    affordable = designs[designs["added_cost_eur"] <= 1500.0]
    assert best["added_cost_eur"] <= 1500.0 and best["co2_g_per_km_mean"] == affordable["co2_g_per_km_mean"].min()
    assert 1 <= r["pareto_designs"] < r["variants"]


def test_executed_notebooks_render_to_self_contained_offline_html(executed):
    html = (executed[1] / "04_optimal_operation.html").read_text()
    # plotly.js once, inline in the page's head (a page copied alone draws); the figures embed none
    assert html.count("* plotly.js v") == 1 and html.index("* plotly.js v") < html.index("Plotly.newPlot")
    assert not (executed[1].parent / "plotly.min.js").exists()
    assert html.count("<math") > 3 and "\\tau_{dr}" not in html  # equations as MathML, no MathJax needed
    assert not re.search(r'<script[^>]+src=', html)  # nothing loaded: no CDN, no require.js, no shared file
    assert 4_500_000 < len(html) < 7_000_000  # the cost of a self-contained page: plotly.js is 4.8 MB
    assert re.search(r'<link href="data:," rel="icon"/?>', html)  # no favicon request, which fails offline
    assert re.search(r"<title>4 · The optimal operation on a cycle \(notebooks0\)</title>", html)
    # the executed notebook holds no copy of plotly.js (it was 4.8 MB in its first output)
    assert "* plotly.js v" not in (executed[1] / "04_optimal_operation.ipynb").read_text()


def test_report_pages_show_short_tables_and_no_dumps(executed):
    """The record cell shows a short table, not the dict under it; tables name their columns in
    words with units (they wrap), not in snake_case (which runs off the page)."""
    for name in NOTEBOOKS:
        nb = nbformat.read(str(executed[1] / f"{name}.ipynb"), as_version=4)
        last = [c for c in nb.cells if c.cell_type == "code"][-1]
        assert [o.output_type for o in last.outputs] == ["display_data"], (name, last.outputs)
    page = (executed[1] / "05_sensitivity.html").read_text()
    assert "conventional best gear CO2 [g/km]" in page and ">conventional_best_gear_co2_g_per_km<" not in page


def test_batch_runner_expands_a_grid_and_writes_an_index(tmp_path, capfd):
    statuses = run_report({"T_END": 100}, {"CYCLE": ["NEDC", "UDDS"]}, ["01_required_torques"], tmp_path, progress=lambda s: None)
    assert [s["run"] for s in statuses] == ["CYCLE=NEDC", "CYCLE=UDDS"]
    assert all(s["ok"] for s in statuses)
    for run in ("CYCLE=NEDC", "CYCLE=UDDS"):
        d = tmp_path / run
        assert json.loads((d / "parameters.json").read_text())["CYCLE"] == run.split("=")[1]
        assert (d / "01_required_torques.html").exists()
        assert json.loads((d / "results.json").read_text())["01_required_torques"]["steps"] == 200
    index = (tmp_path / "index.html").read_text()
    assert "CYCLE=NEDC" in index and "CYCLE=UDDS" in index
    # the kernels' log ("running over TCP without encryption", once per notebook) stays quiet
    assert "without encryption" not in capfd.readouterr().err


def test_a_failing_notebook_stops_only_its_own_run_and_names_notebook_and_cell(tmp_path):
    # a vehicle every check before the run lets through (it loads), and the model refuses in the
    # notebook: its gearbox map ends at 2000 rpm under the rule 'error'
    import re

    from workbench.shipped import MAPS_DIR

    (tmp_path / "gearbox.csv").write_text("# values: efficiency\nspeed_rpm\\torque_nm,0,300\n0,0.92,0.92\n2000,0.92,0.92\n")
    text = (MAPS_DIR / "hybrid_wagon_cng.toml").read_text()
    for name in re.findall(r'"([a-z0-9_]+\.csv)"', text):
        text = text.replace(f'"{name}"', f'"{MAPS_DIR / name}"')
    text = re.sub(r"(?m)^efficiency = 0\.92.*\n", f'efficiency_map = "{tmp_path / "gearbox.csv"}"\nmap_extrapolation = "error"\n', text)
    (tmp_path / "short_gearbox.toml").write_text(text)
    out = tmp_path / "report"
    statuses = run_report({"T_END": 100}, {"VEHICLE": [str(tmp_path / "short_gearbox.toml"), "hybrid_wagon_cng"]},
                          ["01_required_torques", "02_component_maps"], out, progress=lambda s: None)
    bad, good = statuses
    assert not bad["ok"] and good["ok"]
    assert "01_required_torques.ipynb failed in cell" in bad["error"] and "is beyond the map" in bad["error"]
    assert "02_component_maps" not in bad["notebooks"]
    index = (out / "index.html").read_text()
    run = bad["run"]
    assert run in index
    # the failed notebook's page is written and linked, so one sees what did run and the traceback
    page = (out / run / "01_required_torques.html").read_text()
    assert "is beyond the map" in page
    assert f'{run}/01_required_torques.html" class="bad"' in index


def _shown(area):
    """The traces an explorer's figure area sends to the page (its Output widget's state), their
    arrays decoded (plotly sends numpy arrays as base64 typed arrays)."""
    import base64

    import numpy as np

    def decode(v):
        if isinstance(v, dict) and "bdata" in v:
            return np.frombuffer(base64.b64decode(v["bdata"]), dtype=v["dtype"]).tolist()
        return v

    (out,) = area.widget.outputs
    return [{k: decode(v) for k, v in t.items()} for t in out["data"]["application/vnd.plotly.v1+json"]["data"]]


def test_the_explorer_reoptimises_when_a_control_changes():
    from workbench.viz.explorer import FIGURE_CLASS, Explorer

    e = Explorer(level_current_a=16.0)
    r1 = e.update()
    assert "g CO2/km" in e.status.value
    # the figure reaches the page as a plotly mime bundle in an Output widget (drawn by
    # JupyterLab's plotly extension), with the HTML beside it for exports; no FigureWidget, whose
    # traces anywidget drops when its module takes more than 2 s to load
    assert type(e.figure).__name__ == "Figure" and FIGURE_CLASS in e.area.widget._dom_classes
    assert set(e.area.widget.outputs[0]["data"]) == {"application/vnd.plotly.v1+json", "text/html"}
    assert _shown(e.area)[0]["y"] == list(r1.speed_mps * 3.6)
    e.battery.value = 2.0  # observed: re-runs by itself
    assert e.result is not r1
    # the levels follow the capacity (one level keeps its current), so a bigger battery never
    # looks worse; the title names the battery on screen; the figure on the page is the new one
    assert e.result.settings.soc_levels == 2 * r1.settings.soc_levels
    assert e.result.co2_g_per_km <= r1.co2_g_per_km + r1.error_estimate_g_per_km
    assert "12 Ah NiMH (battery x2)" in e.figure.layout.title.text
    assert _shown(e.area)[0]["y"] == list(e.result.speed_mps * 3.6)
    e.window.value = (0.64, 0.65)
    assert e.result.settings.soc_min == 0.64
    # a cycle the vehicle cannot drive: the error replaces the figure, none is left from before
    e.battery.value = 1.0
    e.window.value = (0.55, 0.65)
    e.cycle.value = "US06"
    assert e.result is None and e.area.widget.outputs == () and e.figure is None and "InfeasibleError" in e.status.value
    e.cycle.value = "UDDS"
    assert len(e.area.widget.outputs) == 1 and "UDDS" in e.figure.layout.title.text


def test_the_preview_explorer_redraws_the_controllers_soc_when_the_preview_changes():
    import workbench as wb
    from workbench.viz.explorer import PreviewExplorer

    vehicle = wb.Vehicle.load("hybrid_wagon_cng")
    cycle = wb.DriveCycle.load("NEDC").part(780, 1000)
    dp = wb.optimize(vehicle, cycle, error_estimate=False, with_reference=False)
    e = PreviewExplorer(vehicle, cycle, dp, price_g_per_soc=1500.0, horizon_s=10)
    r1 = e.update()
    dp_trace, first = _shown(e.area)
    assert dp_trace["y"] == list(dp.soc[:-1]) and first["y"] == list(r1.soc[:-1]) and "g/km" in e.status.value
    e.preview.value = "noisy"
    second = _shown(e.area)[1]
    assert e.result is not r1 and second["y"] == list(e.result.soc[:-1]) and second["y"] != first["y"]


def test_the_batch_runner_accepts_a_relative_output_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (status,) = run_report({"T_END": 50}, {}, ["01_required_torques"], "reports", progress=lambda s: None)
    assert status["ok"], status["error"]
    assert (tmp_path / "reports" / status["run"] / "01_required_torques.results.json").exists()


def test_a_parameter_no_notebook_declares_is_an_error(tmp_path):
    with pytest.raises(ValueError, match=r"\['LEVELZ'\] are declared by none of the notebooks"):
        run_report({"LEVELZ": 3}, {}, ["04_optimal_operation"], tmp_path, progress=lambda s: None)


def test_the_report_command_reads_a_yaml_study_and_prints_where_the_report_is(tmp_path, capsys):
    from workbench.cli import main

    study = tmp_path / "study.yaml"
    study.write_text("parameters:\n  T_END: 60\ngrid:\n  CYCLE: [NEDC, HWFET]\n")
    out = tmp_path / "reports"
    assert main(["report", "--params", str(study), "--notebooks", "01", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == ["CYCLE=HWFET", "CYCLE=NEDC"]
    assert str(out / "index.html") in capsys.readouterr().out
    assert main(["report", "--set", "NOPE=1", "--notebooks", "01", "--out", str(out)]) == 2


def test_markdown_math_becomes_mathml_and_code_spans_stay():
    from workbench.report.runner import markdown_math_to_mathml

    out = markdown_math_to_mathml("power $P = U I$ and `$HOME`\n\n$$I = \\frac{-U + \\sqrt{U^2}}{2R}$$")
    assert out.count("<math") == 2 and 'display="block"' in out and "<mfrac>" in out and "<msqrt>" in out
    assert "`$HOME`" in out


def test_the_committed_notebooks_are_clean_sources():
    import subprocess
    import sys
    from pathlib import Path

    tool = Path(__file__).resolve().parent.parent / "tools" / "clean_notebooks.py"
    out = subprocess.run([sys.executable, str(tool), "--check"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


def test_every_notebook_runs_headless_under_plain_papermill_and_nbconvert(tmp_path):
    # the issue: plain papermill waited forever in notebook 04's explorer cell
    import subprocess
    import sys
    from pathlib import Path

    bin_dir = Path(sys.executable).parent
    # the two runs are independent (own kernels, own output files): side by side, each waited for
    # (their messages go to files: a full pipe of one cannot stall it while the other is waited for)
    runs = []
    for name, cmd, cwd in (("papermill", [str(bin_dir / "papermill"), str(NOTEBOOK_DIR / "04_optimal_operation.ipynb"),
                                          str(tmp_path / "04.ipynb"), "-p", "CYCLE", "UDDS", "-p", "T_END", "300",
                                          "--no-progress-bar"], NOTEBOOK_DIR),
                           ("nbconvert", [str(bin_dir / "jupyter"), "nbconvert", "--to", "notebook", "--execute", "--output-dir",
                                          str(tmp_path), str(NOTEBOOK_DIR / "01_required_torques.ipynb")], None)):
        log = tmp_path / f"{name}.log"
        with open(log, "w") as f:
            runs.append((subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=cwd), log))
    for run, log in runs:
        assert run.wait() == 0, log.read_text()[-2000:]
    assert (tmp_path / "04.ipynb").exists() and (tmp_path / "01_required_torques.ipynb").exists()


def test_the_report_headline_separates_hybridisation_from_the_fuel_switch(tmp_path):
    from workbench.report.runner import headline, write_index

    r4 = {"co2_g_per_km": 80.0, "conventional_best_gear_co2_g_per_km": 130.0, "saving_vs_best_gear": 1 - 80 / 130,
          "breakdown": {"gear choice": 130.0, "natural gas": 100.0, "battery use (optimum)": 80.0}}
    h = headline({"04_optimal_operation": r4})
    assert h["saving_vs_same_engine"] == pytest.approx(0.2) and h["saving_vs_best_gear"] == pytest.approx(0.3846, abs=1e-4)
    assert headline({"01_required_torques": {}})["saving_vs_same_engine"] is None
    run = tmp_path / "r"
    run.mkdir()
    (run / "status.json").write_text(json.dumps({"run": "r", "parameters": {}, "notebooks": {}, "ok": True, "error": None}))
    (run / "results.json").write_text(json.dumps({"04_optimal_operation": r4}))
    write_index(tmp_path)
    page = (tmp_path / "index.html").read_text()
    assert "<td>38.5</td><td>20.0</td>" in page and "against its engine in the conventional car" in page


def test_the_example_study_names_only_parameters_of_notebook_04():
    import yaml
    from workbench.report.runner import expand_grid, notebook_parameters

    from pathlib import Path
    study = yaml.safe_load((Path(__file__).resolve().parent.parent / "examples" / "study.yaml").read_text())
    declared = set(notebook_parameters(NOTEBOOK_DIR / "04_optimal_operation.ipynb"))
    assert set(study["parameters"]) | set(study["grid"]) <= declared
    assert len(expand_grid(study["parameters"], study["grid"])) == 4


def test_a_table_names_columns_in_words_with_units_rounds_and_takes_any_index():
    import numpy as np
    import pandas as pd

    from workbench.viz.plots import column_label, table

    assert column_label("conventional_best_gear_co2_g_per_km") == "conventional best gear CO2 [g/km]"
    assert column_label("gear_shifts_per_min") == "gear shifts [1/min]" and column_label("soc_final") == "SoC final"
    df = pd.DataFrame({"cycle": ["NEDC", "US06"], "co2_g_per_km": [80.2454, np.nan], "soc_levels": [540.0, np.nan],
                       "soc_final": [0.6, 0.59999]}, index=[0, 0])   # a concat's repeated index
    page = table(df).to_html()
    assert ">CO2 [g/km]<" in page and ">80.25<" in page and ">540<" in page and ">0.6000<" in page
    assert "nan" not in page.lower().replace("nan-", "") and "text-align: left" in page


def test_setup_notebook_puts_no_plotly_js_into_a_notebooks_outputs(monkeypatch):
    # plotly's 'notebook' renderer (selected here before) displayed a 4.8 MB inline plotly.js when
    # activated: in JupyterLab its evaluation delayed the 5 MB FigureWidget module past anywidget's
    # 2 s, and the explorer's figure stayed an empty grid
    import plotly.graph_objects as go
    import plotly.io as pio
    from plotly.io import _base_renderers

    from workbench.viz import plots

    shown = []
    monkeypatch.setattr(_base_renderers.ipython_display, "display_html", lambda *a, **k: shown.append(a))
    previous = pio.renderers.default
    try:
        plots.setup_notebook()
        bundle = pio.renderers._build_mime_bundle(go.Figure(go.Scatter(x=[1, 2, 3], y=[3, 1, 2])).to_dict())
    finally:
        pio.renderers.default = previous
    assert not shown and "plotly.js v" not in json.dumps(bundle)
    assert set(bundle) == {"application/vnd.plotly.v1+json", "text/html"}
    # the HTML draws with the page's plotly.js, and says so where the page has none
    assert "Plotly.newPlot" in bundle["text/html"] and "if (!window.Plotly)" in bundle["text/html"]
    assert plots.NO_PLOTLY_JS in bundle["text/html"]
