"""`workbench learn` (issue 24, item 5): dataset, train and evaluate from the command line on
small cycle files, the evaluation table against the DP and the shipped strategies, and the
refusals (a training cycle evaluated, a file overwritten, an option of another action)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from workbench.cli import main
from workbench.models.cycle import DriveCycle


def write_cycle(path, cycle: DriveCycle):
    pd.DataFrame({"time_s": cycle.time_s, "speed_mps": cycle.speed_mps}).to_csv(path, index=False)
    return str(path)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("learn")
    train_a = write_cycle(d / "urban.csv", DriveCycle.load("NEDC").part(0, 200))
    train_b = write_cycle(d / "udds.csv", DriveCycle.load("UDDS").part(0, 300))
    held = write_cycle(d / "held.csv", DriveCycle.load("WLTC_3b").part(0, 250))
    data, model = d / "data.npz", d / "net.npz"
    assert main(["learn", "dataset", "--cycle", train_a, "--cycle", train_b, "--held-out", held, "--synthetic", "1",
                 "--synthetic-duration", "300", "--out", str(data), "--scheduler", "synchronous", "--quiet"]) == 0
    assert main(["learn", "train", "--data", str(data), "--epochs", "40", "--out", str(model), "--quiet"]) == 0
    return {"dir": d, "train": [train_a, train_b], "held": held, "data": data, "model": model}


def test_dataset_train_and_evaluate_from_the_command_line(files, capsys):
    csv = files["dir"] / "table.csv"
    assert main(["learn", "evaluate", "--model", str(files["model"]), "--no-predictive", "--no-noise", "--csv", str(csv),
                 "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "held (the DP's error bar" in out and "better than A-ECMS:" in out
    assert "learned prior" in out.split("named in advance")[0].splitlines()[-1]   # the goal's strategy, named before
    table = pd.read_csv(csv)
    assert set(table.cycle) == {"held"}
    names = list(table.strategy)
    assert names[0] == "DP optimum" and "A-ECMS" in names and any(n.startswith("ECMS (tuned") for n in names)
    assert sum("(net)" in n for n in names) == 5                        # the five learned strategies of the model
    assert table.loc[0, "gap_to_dp_percent"] == 0.0
    assert table.loc[0, "gear_shifts"] >= 5 and (table.gear_shifts == table.gear_shifts.round()).all()  # counts
    # no strategy beats the optimum by more than its error bar, and every row keeps the SoC window
    bar = table.loc[0, "dp_error_bar_percent"]
    assert (table.gap_to_dp_percent >= -bar - 1e-9).all()
    assert table.soc_final.between(0.55 - 1e-5, 0.65 + 1e-5).all()
    assert (table.loc[table.strategy.str.contains("net"), "decisions_per_s"] > 0).all()
    # the learned prior's weight was chosen on the validation cycles, which are not trained on
    from workbench.learn.model import load
    from workbench.learn.policies import PRIOR_CANDIDATES_G

    h = load(files["model"]).header
    assert h["validation_cycles"] == ["validation-1", "validation-2"] and h["prior_g"] in PRIOR_CANDIDATES_G
    assert set(map(float, h["validation_gap_percent"])) == set(PRIOR_CANDIDATES_G)
    scored = {float(g): v for g, v in h["validation_gap_percent"].items() if v is not None}   # JSON keys are text
    assert h["prior_g"] == min(scored, key=scored.get)
    assert not {n for n, _ in h["split"]["training"]} & set(h["validation_cycles"])
    # the synthetic cycle has hills: the model reads the route's grade ahead; --no-route-ahead, not
    from workbench.learn.features import PREVIEW_FEATURES

    assert load(files["model"]).reads_route_ahead
    blind = files["dir"] / "blind.npz"
    assert main(["learn", "train", "--data", str(files["data"]), "--epochs", "2", "--no-route-ahead", "--out", str(blind),
                 "--quiet"]) == 0
    assert "it does not read the route ahead" in capsys.readouterr().out
    assert not load(blind).reads_route_ahead and not set(load(blind).header["inputs"]) & set(PREVIEW_FEATURES)


def test_learn_refuses_leaks_overwrites_and_stray_options(files, capsys):
    # a training cycle given to evaluate
    assert main(["learn", "evaluate", "--model", str(files["model"]), "--cycle", files["train"][0], "--quiet"]) == 2
    assert "was trained on it" in capsys.readouterr().err
    # a held-out cycle among the training cycles
    assert main(["learn", "dataset", "--cycle", files["held"], "--held-out", files["held"], "--synthetic", "0",
                 "--out", str(files["dir"] / "leak.npz"), "--quiet"]) == 2
    assert "both trained on and held out" in capsys.readouterr().err
    # an existing file is never overwritten
    before = files["model"].read_bytes()
    assert main(["learn", "train", "--data", str(files["data"]), "--out", str(files["model"]), "--quiet"]) == 2
    assert "never overwritten" in capsys.readouterr().err and files["model"].read_bytes() == before
    # what an action needs, and what is not its option
    assert main(["learn", "train", "--out", str(files["dir"] / "x.npz")]) == 2
    assert "needs --data and --out" in capsys.readouterr().err
    assert main(["learn", "evaluate", "--model", str(files["model"]), "--data", str(files["data"])]) == 2
    assert "not an option of 'learn evaluate'" in capsys.readouterr().err
    assert main(["learn", "train", "--data", str(files["data"]), "--out", str(files["dir"] / "y.npz"), "--step", "1"]) == 2
    assert "an option of 'learn dataset'" in capsys.readouterr().err
    assert main(["learn", "evaluate", "--model", str(files["model"]), "--no-route-ahead"]) == 2
    assert "an option of 'learn train'" in capsys.readouterr().err
    for bad in (["learn", "evaluate", "--model", str(files["model"]), "--dagger", "2"],
                ["learn", "dataset", "--out", str(files["dir"] / "d.npz"), "--dagger", "1"]):
        assert main(bad) == 2
        assert "--dagger" in capsys.readouterr().err
    assert main(["learn", "train", "--data", str(files["data"]), "--out", str(files["dir"] / "n.npz"), "--dagger", "-1"]) == 2
    assert ">= 0" in capsys.readouterr().err
    assert main(["learn", "dataset", "--out", str(files["dir"] / "z.np")]) == 2
    assert "ends in .npz" in capsys.readouterr().err
    assert main(["learn", "dataset", "--out", str(files["dir"] / "z.npz"), "--seed", "-1"]) == 2
    assert "--seed" in capsys.readouterr().err
    assert main(["learn", "evaluate", "--model", str(files["model"]), "--model", str(files["model"])]) == 2
    assert "two model files of one name" in capsys.readouterr().err
    # the evaluation's settings are the model's: another window is refused
    from workbench.errors import InputError
    from workbench.learn.evaluate import evaluate
    from workbench.solvers.settings import Settings

    with pytest.raises(InputError, match="trained on optima with"):
        evaluate({"net": files["model"]}, [files["held"]], settings=Settings(soc_min=0.5, soc_max=0.7), progress=False)
    # a model trained for another vehicle
    assert main(["learn", "evaluate", "--model", str(files["model"]), "--vehicle", "plugin_wagon_cng",
                 "--no-predictive", "--quiet"]) == 2
    assert "trained for" in capsys.readouterr().err
    assert np.isfinite(pd.read_csv(files["dir"] / "table.csv").soc_corrected_co2_g_per_km).all()


def test_the_goal_is_judged_on_the_strategy_named_in_advance():
    """Not the best row of a held-out cycle: the first model's learned prior; an A-ECMS that
    cannot drive the cycle is beaten by a strategy that can."""
    from workbench.learn.evaluate import goal

    rows = [("a", "DP optimum", 100.0, 0.0), ("a", "A-ECMS", 104.0, 4.0), ("a", "learned prior, 0.3 g (net)", 101.2, 1.2),
            ("a", "imitation (net)", 100.5, 0.5), ("b", "DP optimum", 100.0, 0.0), ("b", "A-ECMS", np.nan, np.nan),
            ("b", "learned prior, 0.3 g (net)", 102.0, 2.0)]
    table = pd.DataFrame(rows, columns=["cycle", "strategy", "soc_corrected_co2_g_per_km", "gap_to_dp_percent"])
    g = goal(table)
    assert g["a"]["strategy"] == "learned prior, 0.3 g (net)" and g["a"]["gap_to_dp_percent"] == 1.2
    assert g["a"]["within_1_5_percent"] and g["a"]["better_than_a_ecms"]
    assert not g["b"]["within_1_5_percent"] and g["b"]["better_than_a_ecms"] and g["b"]["a_ecms_failed"]
