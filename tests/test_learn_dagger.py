"""DAgger (issue 24): the learner's states labelled by the optimum. The optimum, asked along its
own path, gives its own decisions (the teacher is the DP, not an approximation of it); asked off
its path, it answers for the state the drive is in; a round adds rows of the training cycles only,
with no price of charge, and the model trained on them says what each round added."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from workbench.control.simulator import Simulator, simulate
from workbench.control.strategies import Recorded
from workbench.errors import InputError
from workbench.learn.dagger import Labelled, dagger_rows, train_with_dagger
from workbench.learn.dataset import dataset, decisions_of, load_dataset
from workbench.learn.features import N_STATE, road_table, route_profile, slot_class, state_row
from workbench.learn.policies import Imitation
from workbench.models.cycle import DriveCycle
from workbench.models.powertrain import ENGINE_FUELLED
from workbench.solvers.optimize import optimize
from workbench.solvers.settings import Settings


@pytest.fixture(scope="module")
def wagon(hybrid):
    return hybrid


@pytest.fixture(scope="module")
def data(wagon, city):  # city: the NEDC's first urban part (conftest)
    held = dataclasses.replace(DriveCycle.load("WLTC_3b").part(0, 250), name="WLTC 250 s")
    return dataset(wagon, cycles=[city], held_out=[held], synthetic=0, validation=0, soc_offsets=(0.0,),
                   scheduler="synchronous", progress=False)


class _Replay(Recorded):
    """A learner that drives given decisions (its feature row a placeholder)."""

    x = np.zeros(1)


def test_the_optimum_labels_its_own_path_with_its_own_decisions(wagon, city):
    """Driven along the DP's own decisions, the teacher (the whole cycle's DP applied step by
    step) asks for the DP's slot in nearly every step (97 % measured on the NEDC's first urban part:
    the rest are near-ties, electric driving in the next gear, between the DP's torques and the
    teacher's 41 a window); driven by another strategy, it answers for that drive's states
    (where the SoC differs, its decisions differ)."""
    s = Settings()
    dp = optimize(wagon, city, dataclasses.replace(s, error_estimate=False), with_reference=False)
    cmds = decisions_of(dp)
    G = wagon.n_gears
    own = [slot_class(c.gear, bool(ENGINE_FUELLED[int(c.mode)]), G) for c in cmds]
    run = Labelled(_Replay([c.gear for c in cmds], [c.motor_torque_nm for c in cmds], [c.engine_on for c in cmds],
                           mode=[int(c.mode) for c in cmds]))
    simulate(wagon, city, run, s, with_reference=False)
    agree = np.mean(np.array(run.slot_class) == np.array(own))
    assert agree > 0.95, agree
    # the same decisions from a lower SoC are other states: the teacher, asked there, charges more
    low = Labelled(_Replay([c.gear for c in cmds], [c.motor_torque_nm for c in cmds], [c.engine_on for c in cmds],
                           mode=[int(c.mode) for c in cmds]))
    simulate(wagon, city, low, dataclasses.replace(s, soc_initial=0.57, final_soc=0.6), with_reference=False)
    differ = np.array(low.slot_class) != np.array(own)
    assert differ.mean() > 2 * (1 - agree)


def test_a_round_adds_the_learners_states_of_the_training_cycles_only(wagon, data, tmp_path):
    from workbench.learn.model import train

    model = train(data, kind="linear", epochs=20, seed=0, progress=False, choose=False)
    rows = dagger_rows(model, data, scheduler="synchronous", progress=False)
    n = len(rows["slot_class"])
    assert n == len(data) and set(rows["cycle"]) == {c.name for c in data.training_cycles}
    assert rows["features"].shape == (n, len(data.feature_names)) and np.isfinite(rows["features"]).all()
    # each row is its step's: the road features are the cycle's table (they do not depend on the
    # drive), the state features those of the learner's own drive (its SoC, what its step before did)
    cycle = data.training_cycles[0]
    sim = Simulator(wagon, cycle, data.settings)
    np.testing.assert_allclose(rows["features"][:, :-N_STATE], road_table(sim.req, sim.driveable, wagon, route_profile(cycle)),
                               rtol=0, atol=1e-9)
    drive = simulate(wagon, cycle, Imitation(model, imitate="prior"), data.settings, with_reference=False)
    slots = np.array([slot_class(g, on, wagon.n_gears) for g, on in zip(drive.gear, drive.engine_on)])
    state = state_row(drive.soc[:-1], data.settings.initial_soc, np.concatenate([[sim.transitions.initial_slot], slots[:-1]]),
                      np.concatenate([[0], drive.gear[:-1]]), wagon.n_gears)
    np.testing.assert_allclose(rows["features"][:, -N_STATE:], state, rtol=0, atol=1e-12)
    split = rows["split"][np.isfinite(rows["split"])]
    assert split.size > 0.1 * n and (np.abs(split) <= 1.0).all()
    more = data.extended(rows, 1)
    assert len(more) == 2 * len(data) and (more.origin[len(data):] == 1).all() and (more.origin[:len(data)] == 0).all()
    assert np.isnan(more.costate_g_per_soc[len(data):]).all()   # the optimum shows its price on its own path only
    # the file keeps the rows' origin and the training cycles
    back = load_dataset(more.save(tmp_path / "more.npz"))
    np.testing.assert_array_equal(back.origin, more.origin)
    assert [c.name for c in back.training_cycles] == [c.name for c in data.training_cycles]
    np.testing.assert_array_equal(back.training_cycles[0].speed_mps, data.training_cycles[0].speed_mps)
    # rows of a cycle the split does not list are refused
    stray = dict(rows, cycle=np.full(n, "WLTC 250 s", dtype=object))
    with pytest.raises(InputError, match="does not list as training cycles"):
        data.extended(stray, 1)
    with pytest.raises(InputError, match="no training cycles"):
        dagger_rows(model, dataclasses.replace(data, training_cycles=[]), progress=False)


def test_training_with_dagger_records_its_rounds(data):
    model, grown = train_with_dagger(data, 1, scheduler="synchronous", progress=False, kind="linear", epochs=20, seed=0)
    (r,) = model.header["dagger"]
    assert r["round"] == 1 and r["rows"] == len(data) and 0.0 <= r["learner_agrees"] <= 1.0
    assert len(grown) == 2 * len(data) and model.header["rows"] == len(grown)
    # without a round it is the plain training, which does not read the step before
    plain, same = train_with_dagger(data, 0, progress=False, kind="linear", epochs=5, seed=0)
    assert same is data and "engine ran the step before" not in plain.header["inputs"]
    assert "engine ran the step before" in model.header["inputs"]
    with pytest.raises(InputError, match="rounds"):
        train_with_dagger(data, -1, progress=False)
