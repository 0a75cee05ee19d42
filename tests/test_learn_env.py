"""The gymnasium environment where learned controllers meet the DP (issue 24, item 4):
gymnasium's own checker, seeding, the reward as the SoC-corrected CO2, the DP optimum as the
best return, refused requests counted while no limit breaks, and bad input."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from workbench.errors import InputError
from workbench.learn import HybridEnv
from workbench.models.cycle import DriveCycle

PRICE = 2400.0  # g per unit of SoC: about the default wagon's DP marginal cost on the NEDC


@pytest.fixture(scope="module")
def short():
    return DriveCycle.load("NEDC").part(0, 200)  # an urban phase: launches, braking, standstill


@pytest.fixture(scope="module")
def env(short):
    return HybridEnv(cycles=[short], price_g_per_soc=PRICE)


def engine_alone_agent(obs, n_gears: int) -> dict:
    """A simple causal agent on the observation alone: neutral and off at standstill; braking
    (negative required torque) the engine off with full recuperation; else the engine in the
    highest gear that can drive the step with its input above a fifth of the engine's top speed
    (about 1200 rpm), the motor idle (split 0)."""
    torque, speed, ok = (obs[4 + k * n_gears: 4 + (k + 1) * n_gears] for k in range(3))
    if obs[HybridEnv.observation_names(n_gears).index("standstill")] > 0.5:
        return {"gear": 0, "engine_on": 0, "split": np.array([0.0], np.float32)}
    usable = [g for g in range(n_gears) if ok[g] > 0.5] or [0]
    above_idle = [g for g in usable if speed[g] >= 0.2]
    g = max(above_idle) if above_idle else min(usable)
    if torque[g] < 0:
        return {"gear": g + 1, "engine_on": 0, "split": np.array([-1.0], np.float32)}
    return {"gear": g + 1, "engine_on": 1, "split": np.array([0.0], np.float32)}


def run(env, agent, seed=0, **options):
    obs, info = env.reset(seed=seed, options=options or None)
    total, steps, infos = 0.0, 0, []
    while True:
        obs, reward, terminated, truncated, info = env.step(agent(obs))
        assert env.observation_space.contains(obs)
        total += reward
        steps += 1
        infos.append(info)
        if terminated or truncated:
            return total, steps, infos


def test_gymnasiums_checker_passes(env):
    check_env(env, skip_render_check=True)


def test_the_return_is_minus_the_soc_corrected_co2_and_the_dp_is_best(env):
    total, steps, infos = run(env, lambda obs: engine_alone_agent(obs, env.n_gears))
    last = infos[-1]
    sim = env.simulator(0)
    assert steps == sim.req.n_steps
    co2 = sum(i["co2_g"] for i in infos)
    assert last["episode_co2_g"] == pytest.approx(co2)
    assert total == pytest.approx(-(co2 + PRICE * (sim.settings.initial_soc - last["soc_final"])), rel=1e-12)
    assert last["episode_return"] == pytest.approx(total)
    ref = last["dp_reference"]
    # the DP optimum is the best return on the same episode, to its error bar
    assert ref["return"] + ref["error_bar"] >= total
    assert ref["return"] > total + 0.05 * abs(ref["return"])  # an engine-alone agent is far from it
    assert sim.settings.soc_min - 1e-5 <= last["soc_final"] <= sim.settings.soc_max + 1e-5


def test_refused_requests_are_counted_and_no_limit_breaks(env):
    space = env.action_space
    space.seed(3)
    total, steps, infos = run(env, lambda obs: space.sample())
    refused = sum(i["infeasible_request"] for i in infos)
    assert refused == infos[-1]["infeasible_requests"] > 0
    assert np.isfinite(total)
    sim = env.simulator(0)
    assert sim.settings.soc_min - 1e-5 <= infos[-1]["soc_final"] <= sim.settings.soc_max + 1e-5
    assert all(np.isfinite(i["co2_g"]) and i["co2_g"] >= 0 for i in infos)


def test_episodes_are_seeded(short):
    cycles = [short, DriveCycle.load("NEDC").part(200, 400)]
    a, b = (HybridEnv(cycles=cycles, price_g_per_soc=PRICE, reference=False) for _ in range(2))
    picks_a = [a.reset(seed=s)[1]["cycle"] for s in range(6)]
    picks_b = [b.reset(seed=s)[1]["cycle"] for s in range(6)]
    assert picks_a == picks_b and len(set(picks_a)) == 2
    ra = run(a, lambda obs: engine_alone_agent(obs, a.n_gears), seed=4)[0]
    rb = run(b, lambda obs: engine_alone_agent(obs, b.n_gears), seed=4)[0]
    assert ra == rb
    assert a.reset(options={"cycle": short.name})[1]["cycle"] == short.name


def test_bad_input_is_refused_by_name(short, env):
    with pytest.raises(InputError, match="cycles"):
        HybridEnv(cycles=[])
    from workbench.solvers.settings import Settings

    with pytest.raises(InputError, match="charge-depleting"):
        HybridEnv(cycles=[short], settings=Settings(final_soc="free", grid_co2_g_per_kwh=400.0))
    for price in (-1.0, float("nan"), float("inf"), "2400", True):
        with pytest.raises(InputError, match="price_g_per_soc"):
            HybridEnv(cycles=[short], price_g_per_soc=price)
    with pytest.raises(InputError, match="none of the episodes' cycles"):
        env.reset(options={"cycle": "WLTC_3b"})
    with pytest.raises(InputError, match="unknown"):
        env.reset(options={"cycel": 0})
    env.reset(seed=0)
    with pytest.raises(InputError, match="action"):
        env.step({"gear": 1})


def test_the_core_does_not_import_gymnasium():
    code = "import sys, workbench, workbench.learn; print('gymnasium' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_the_split_places_the_motor_torque_across_the_modes_window(env):
    """-1 the window's lower end (the most charging), +1 its upper (the most assisting), 0 the
    torque nearest 0, for the hybrid mode and for recuperation; the engine flag picks the mode,
    and a torque of exactly 0 takes the mode's twin without current (the motor idle draws nothing)."""
    from workbench.learn.features import MOTOR_OFF_TWIN
    from workbench.models.powertrain import Mode

    sim = env.simulator(0)
    win = sim.windows
    seen = set()
    for t in range(sim.req.n_steps):
        for c in range(win.n_gears):
            for mode, on in ((Mode.HYBRID, 1), (Mode.RECUPERATION, 0)):
                if mode in seen or not win.allowed[t, c, mode] or (mode == Mode.RECUPERATION and win.allowed[t, c, Mode.ELECTRIC]):
                    continue
                lo, hi = float(win.motor_lo_nm[t, c, mode]), float(win.motor_hi_nm[t, c, mode])
                if not hi - lo > 1.0:
                    continue
                got = {u: env._command(sim, t, {"gear": c + 1, "engine_on": on, "split": np.array([u], np.float32)})
                       for u in (-1.0, 0.0, 1.0)}
                twin = MOTOR_OFF_TWIN[mode] if win.allowed[t, c, MOTOR_OFF_TWIN[mode]] else mode
                assert all(cmd.mode == (twin if cmd.motor_torque_nm == 0.0 else mode) for cmd in got.values())
                assert got[-1.0].motor_torque_nm == pytest.approx(lo) and got[1.0].motor_torque_nm == pytest.approx(hi)
                assert got[0.0].motor_torque_nm == pytest.approx(min(max(0.0, lo), hi))
                seen.add(mode)
    assert seen == {Mode.HYBRID, Mode.RECUPERATION}
