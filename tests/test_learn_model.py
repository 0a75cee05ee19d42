"""The learned model (issue 24, item 2): backpropagation against finite differences, seeded
training, the network learning more than the linear baseline, the model file and its refusals;
the learned strategies in the loop: never a broken limit, refusals counted, noise, and an
imitation that follows the DP where it was trained."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from workbench.control.compare import soc_correction_factor, soc_corrected_g_per_km
from workbench.control.simulator import simulate
from workbench.errors import InputError
from workbench.learn.dataset import dataset
from workbench.learn.features import PREVIEW_FEATURES
from workbench.learn.model import MODEL_FORMAT, Model, _gradients, load, train
from workbench.learn.policies import Imitation, LearnedPriceECMS
from workbench.models.cycle import DriveCycle
from workbench.models.vehicle import Vehicle
from workbench.solvers.optimize import optimize
from workbench.solvers.settings import Settings


@pytest.fixture(scope="module")
def wagon():
    return Vehicle.load("hybrid_wagon_cng")


@pytest.fixture(scope="module")
def city():
    return DriveCycle.load("NEDC").part(0, 200)


@pytest.fixture(scope="module")
def data(wagon, city):
    held = dataclasses.replace(DriveCycle.load("WLTC_3b").part(0, 250), name="WLTC 250 s")
    return dataset(wagon, cycles=[city], held_out=[held], synthetic=0, validation=0, scheduler="synchronous", progress=False)


@pytest.fixture(scope="module")
def models(data):
    return {kind: train(data, kind=kind, epochs=150, seed=1, progress=False) for kind in ("network", "linear")}


def test_backpropagation_is_the_losss_gradient():
    rng = np.random.default_rng(0)
    C, F, N = 6, 5, 9
    w = [rng.normal(size=(F, 7)), rng.normal(size=7), rng.normal(size=(7, C + 2)), rng.normal(size=C + 2)]
    x = rng.normal(size=(N, F))
    y = rng.integers(0, C, N)
    split, has_split = np.tanh(rng.normal(size=N)), rng.random(N) < 0.6
    lam, has_lam = rng.normal(size=N), rng.random(N) < 0.5
    grads, loss = _gradients(w, x, y, split, has_split, lam, has_lam, C)
    h = 1e-6
    for j in range(len(w)):
        for idx in [tuple(rng.integers(0, s) for s in w[j].shape) for _ in range(4)]:
            wp = [a.copy() for a in w]
            wp[j][idx] += h
            wm = [a.copy() for a in w]
            wm[j][idx] -= h
            numeric = (_gradients(wp, x, y, split, has_split, lam, has_lam, C)[1]
                       - _gradients(wm, x, y, split, has_split, lam, has_lam, C)[1]) / (2 * h)
            assert grads[j][idx] == pytest.approx(numeric, rel=1e-5, abs=1e-8)


def test_training_is_seeded_and_the_network_learns_more_than_the_line(data, models):
    again = train(data, kind="network", epochs=150, seed=1, progress=False)
    for a, b in zip(again.weights, models["network"].weights):
        np.testing.assert_array_equal(a, b)
    net, line = models["network"].header, models["linear"].header
    # the city part is flat: its grade never varies, and a feature that never varies is not read
    assert "grade x 10" in net["constant_in_training"] and "grade x 10" not in net["inputs"]
    assert "engine ran the step before" not in net["inputs"] and "soc" in net["inputs"]
    assert net["training_accuracy_slot"] > 0.9
    assert net["training_accuracy_slot"] > line["training_accuracy_slot"]
    assert net["loss_history"][-1] < 0.5 * net["loss_history"][0]
    with pytest.raises(InputError, match="not a model kind"):
        train(data, kind="forest")


def test_one_rows_inference_is_the_batchs(data, models):
    """The loop's one-row inference (the normalisation folded into the first layer) gives what the
    batch gives, for the network and the linear model."""
    x = data.features[::41]
    for m in models.values():
        batch = m.predict(x)
        for k in range(len(x)):
            logits, split, price = m.predict_row(x[k])
            np.testing.assert_allclose(logits, batch["logits"][k], rtol=1e-10, atol=1e-10)
            assert split == pytest.approx(batch["split"][k], abs=1e-10)
            assert price == pytest.approx(batch["costate_g_per_soc"][k], rel=1e-10)


def test_a_model_that_reads_the_route_ahead_declares_a_preview_of_it(wagon, city, models):
    """Trained on a hilly road, the model reads the route's grade ahead and its strategies declare a
    preview (the simulator gives them the route); trained on a flat one, it reads neither, and its
    strategies stay causal (the simulator refuses them the route)."""
    held = dataclasses.replace(DriveCycle.load("WLTC_3b").part(0, 250), name="WLTC 250 s")
    d = city.cumulative_distance_m
    hilly = DriveCycle(city.time_s, city.speed_mps, elevation_m=8.0 * np.sin(d / 300.0), name="hilly city")
    data = dataset(wagon, cycles=[hilly], held_out=[held], synthetic=0, validation=0, soc_offsets=(0.0,),
                   scheduler="synchronous", progress=False)
    m = train(data, kind="linear", epochs=3, progress=False, choose=False)
    assert m.reads_route_ahead and Imitation(m).sees_route_ahead
    assert set(m.header["inputs"]) >= set(PREVIEW_FEATURES)
    got = simulate(wagon, hilly, Imitation(m), with_reference=False)  # raises if it read the route undeclared
    s = Settings()
    assert s.soc_min - 1e-6 <= got.soc.min() and got.soc.max() <= s.soc_max + 1e-6
    flat = models["network"]
    assert not flat.reads_route_ahead and not Imitation(flat).sees_route_ahead
    assert not set(flat.header["inputs"]) & set(PREVIEW_FEATURES)


def test_the_model_file_round_trips_and_refuses_what_it_was_not_made_for(wagon, data, models, tmp_path):
    m = models["network"]
    path = m.save(tmp_path / "net.npz")
    back = load(path)
    np.testing.assert_array_equal(back.predict(data.features[:50])["logits"], m.predict(data.features[:50])["logits"])
    assert back.split == data.cycles and back.header["features"]["names"] == data.feature_names
    with pytest.raises(InputError, match="never overwritten"):
        m.save(path)
    back.check_vehicle(wagon, 0.5)
    with pytest.raises(InputError, match="trained for"):
        back.check_vehicle(Vehicle.load("plugin_wagon_cng"), 0.5)
    with pytest.raises(InputError, match="step_s"):
        back.check_vehicle(wagon, 1.0)
    for change, words in (({"format": MODEL_FORMAT + 1}, "model format"),
                          ({"features": dict(m.header["features"], version=99)}, "feature version")):
        header = dict(m.header, **change)
        odd = Model(m.weights, m.mean, m.scale, header)
        odd.header = header
        p = tmp_path / f"odd{len(words)}.npz"
        np.savez(p, header=np.array(json.dumps(header)), mean=m.mean, scale=m.scale,
                 **{f"w{k}": w for k, w in enumerate(m.weights)})
        with pytest.raises(InputError, match=words):
            load(p)
    (tmp_path / "junk.npz").write_text("junk")
    np.save(tmp_path / "array.npy", np.zeros(3))
    (tmp_path / "cut.npz").write_bytes(path.read_bytes()[:300])
    for bad in ("junk.npz", "array.npy", "cut.npz"):
        with pytest.raises(InputError, match="not a workbench model file"):
            load(tmp_path / bad)
    with pytest.raises(InputError, match="epochs"):
        train(data, epochs=0)
    with pytest.raises(InputError, match="trained for"):
        simulate(Vehicle.load("plugin_wagon_cng"), DriveCycle.load("NEDC").part(0, 60), Imitation(m), with_reference=False)


def test_an_imitation_follows_the_dp_where_it_was_trained(wagon, city, models):
    """Trained on the cycle's own optimum, the imitation of the gear, the engine and the split
    comes within 5 % of the DP there (3.2 % measured: the SoC it reaches drifts from the DP's, and
    the network meets states it never saw), far closer than a model that learned nothing (26 %;
    a flipped split or a skipped class would not)."""
    s = Settings()
    dp = optimize(wagon, city, s, with_reference=False)
    lam = soc_correction_factor(wagon, city, s)
    best = soc_corrected_g_per_km(dp, lam)
    m = models["network"]
    got = simulate(wagon, city, Imitation(m, imitate="all"), s, with_reference=False)
    assert soc_corrected_g_per_km(got, lam) < 1.05 * best
    blank = Model([np.zeros_like(w) for w in m.weights], m.mean, m.scale, m.header)  # every slot alike, price 0
    worse = simulate(wagon, city, Imitation(blank, imitate="all"), s, with_reference=False)
    assert soc_corrected_g_per_km(worse, lam) > soc_corrected_g_per_km(got, lam) + 0.05 * best


def test_no_learned_strategy_breaks_a_limit_and_refusals_are_counted(wagon, city, models):
    """A model with random weights asks for what the power train cannot do: each request is
    counted, replaced within the limits, and the drive stays in the SoC window; noisy sensors too."""
    s = Settings()
    m = models["network"]
    rng = np.random.default_rng(3)
    wild = Model([w + rng.normal(0, 3, w.shape) for w in m.weights], m.mean, m.scale, m.header)
    for strategy in (Imitation(wild, imitate="all"), Imitation(wild, imitate="slot"), Imitation(wild, imitate="engine"),
                     Imitation(wild, imitate="prior", prior_g=0.3), LearnedPriceECMS(wild),
                     Imitation(m, imitate="slot", speed_noise_mps=1.0, soc_noise=0.01, seed=2)):
        r = simulate(wagon, city, strategy, s, with_reference=False)
        assert s.soc_min - 1e-5 <= r.soc.min() and r.soc.max() <= s.soc_max + 1e-5
        assert strategy.decisions == len(r.soc) - 1 and strategy.decisions_per_s() > 0
    # a model that always asks for the most assisting torque drains the pack: at the window's
    # bottom its requests are refused, counted, and replaced
    greedy = [w.copy() for w in m.weights]
    greedy[-1][m.n_classes] = 20.0   # the split head's bias: tanh -> +1
    refused = Imitation(Model(greedy, m.mean, m.scale, m.header), imitate="all")
    r = simulate(wagon, city, refused, s, with_reference=False)
    assert refused.infeasible_requests > 0 and r.soc.min() >= s.soc_min - 1e-5
    with pytest.raises(InputError, match="none of"):
        Imitation(m, imitate="everything")


def test_the_priors_weight_is_chosen_on_validation_cycles_and_a_weight_that_fails_is_never_chosen(wagon, data, models,
                                                                                                monkeypatch):
    """choose_prior drives each weight over the validation cycles against their DP optimum; one
    that leaves the SoC window there scores inf and is not chosen."""
    from workbench.errors import InfeasibleError
    from workbench.learn.policies import choose_prior

    city = DriveCycle.load("NEDC").part(0, 200)
    with_val = dataset(wagon, cycles=[city], held_out=[DriveCycle.load("HWFET")], synthetic=0, validation=1,
                       synthetic_duration_s=200, soc_offsets=(0.0,), scheduler="synchronous", progress=False)
    m = models["network"]
    best, gaps = choose_prior(m, with_val, candidates=(0.1, 0.5))
    assert set(gaps) == {0.1, 0.5} and best == min(gaps, key=gaps.get)
    from workbench.control import simulator

    original = simulator.simulate

    def failing(vehicle, cycle, strategy, *a, **k):
        if strategy.prior_g == 0.1:
            raise InfeasibleError("left the window")
        return original(vehicle, cycle, strategy, *a, **k)

    monkeypatch.setattr(simulator, "simulate", failing)
    best, gaps = choose_prior(m, with_val, candidates=(0.1, 0.5))
    assert gaps[0.1] is None and best == 0.5
