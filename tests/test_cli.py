"""The command line as a user meets it: help for everything, a version, the shipped vehicles."""

import argparse

import pytest

from workbench.cli import build_parser, main


def test_every_subcommand_has_a_description_and_every_option_a_help_text():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, p in sub.choices.items():
        assert p.description, f"'{name}' has no description"
        for action in p._actions:
            if action.option_strings and action.dest != "help":
                assert action.help, f"'{name} {action.option_strings[0]}' has no help"


def test_report_help_lists_the_notebook_parameters(capsys):
    with pytest.raises(SystemExit):
        main(["report", "--help"])
    out = capsys.readouterr().out
    assert "04_optimal_operation: VEHICLE, CYCLE" in out and "BATTERY_FACTOR" in out


def test_version_and_the_shipped_vehicles(capsys):
    with pytest.raises(SystemExit):
        main(["--version"])
    assert "hev-workbench" in capsys.readouterr().out
    assert main(["vehicles"]) == 0
    out = capsys.readouterr().out
    assert "hybrid_wagon_cng" in out and "conventional_wagon_gasoline" in out and "hybrid" in out


def test_optimize_prints_the_saving_decomposition_so_the_fuel_switch_is_not_taken_for_hybridisation(tmp_path, capsys):
    from workbench import DriveCycle

    path = tmp_path / "ece.csv"
    DriveCycle.load("NEDC").slice(0, 195).to_dataframe()[["time_s", "speed_mps"]].to_csv(path, index=False)
    assert main(["optimize", "--cycle", str(path), "--quiet", "--no-paper-grid"]) == 0
    out = capsys.readouterr().out
    assert "Where the saving comes from" in out and "natural gas" in out and "battery use (optimum)" in out
