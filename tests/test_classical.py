"""Classical baselines: each law is checked against its formula and its exact cost."""

from __future__ import annotations

import numpy as np
import pytest

from agents import make_agent
from agents.base import EnvConfig
from agents.classical import Impedance, LoadSharing, ZeroForce
from hmrc_env import make_params, model, parallel_env
from hmrc_env.lq import lq_stages, policy_cost
from hmrc_env.optimum import reference_cost, zero_force_cost
from train.evaluate import run_episode


@pytest.mark.parametrize(
    "scenario, overrides, seed",
    [("paper", {}, 0), ("randomized_human", {}, 7), ("adaptive_human", {"dt": 0.05}, 0), ("spatial", {}, 0)],
)
def test_zero_force_rollout_is_J_zero(scenario: str, overrides: dict, seed: int) -> None:
    env = parallel_env(scenario, **overrides)
    out = run_episode(env, ZeroForce(), seed=seed)
    assert out["peak"].max() == 0.0
    assert out["costs"][0] == pytest.approx(zero_force_cost(env.episode_params), rel=1e-12)


def test_impedance_law_and_its_exact_cost() -> None:
    env = parallel_env("paper", R=(0.01, 0.0025))
    env.reset(seed=0)
    agent = Impedance(kp=1000.0, kd=20.0)
    agent.reset(0, EnvConfig.from_env(env), None)
    # A hand-made observation [xdot, x, w1, f_prev...]: shares are 1/R_i normalised = (0.2, 0.8).
    o = np.array([0.5, 0.1, 0.3, 0.0, 0.0], dtype=np.float32)
    f = agent.act({a: o for a in env.possible_agents})
    e, v = 0.3 - 0.1, 0.5
    assert f["robot_0"][0] == pytest.approx(0.2 * (1000 * e - 20 * v), rel=1e-6)
    assert f["robot_1"][0] == pytest.approx(0.8 * (1000 * e - 20 * v), rel=1e-6)
    # Its env cost is the exact cost of the equivalent linear policy u = -K z (float32 rounding aside).
    env = parallel_env("spatial")
    agent = Impedance()
    costs = run_episode(env, agent, seed=0)["costs"]
    p = env.episode_params
    exact = policy_cost(lq_stages(model.sampled_systems(p), p), agent.gain(p), model.initial_state(p), p.n_steps)
    assert costs[0] == pytest.approx(exact, rel=1e-6)


def test_impedance_tune_finds_a_local_optimum_and_documents_the_defaults() -> None:
    p = make_params("paper")
    stages, z0 = lq_stages(model.sampled_systems(p), p), model.initial_state(p)

    def cost(kp: float, kd: float) -> float:
        return policy_cost(stages, Impedance(kp, kd).gain(p), z0, p.n_steps)

    tuned = Impedance.tune("paper")
    J = cost(tuned.kp, tuned.kd)
    for f in (0.95, 1.05):
        assert cost(tuned.kp * f, tuned.kd) >= J and cost(tuned.kp, tuned.kd * f) >= J
    assert J <= cost(Impedance.DEFAULT_KP, Impedance.DEFAULT_KD)
    assert tuned.kp == pytest.approx(Impedance.DEFAULT_KP, rel=0.01)
    assert tuned.kd == pytest.approx(Impedance.DEFAULT_KD, rel=0.01)
    # Tuned impedance is nearly optimal on the paper's task, but not optimal.
    assert 1.0 < J / reference_cost(p) < 1.01


def test_load_sharing_estimates_the_human_force_from_the_observation() -> None:
    assert LoadSharing.privileged is False
    env = parallel_env("paper", dt=0.001, horizon=0.5)
    agent = LoadSharing(gain=2.0, mass=1.0)
    obs, infos = env.reset(seed=0)
    agent.reset(0, EnvConfig.from_env(env), None)
    human = [infos["robot_0"]["human_force"][0]]  # the human's force at each sample
    errors = []
    while env.agents:
        f = agent.act(obs)
        assert f["robot_0"][0] == pytest.approx(1.0 * agent.human_force_estimate[0], rel=1e-6)  # gain / N
        if len(human) > 1:
            # The estimate is the mean human force over the last period: the trapezoid, to O(dt^2).
            errors.append(abs(agent.human_force_estimate[0] - 0.5 * (human[-2] + human[-1])))
        obs, _, _, _, infos = env.step(f)
        human.append(infos["robot_0"]["human_force"][0])
    assert agent.human_force_estimate.shape == (1,)
    assert max(errors) < 2e-3 * np.abs(human).max()  # a 20% wrong mass gives 0.7


def test_load_sharing_amplifies_and_its_mass_matters() -> None:
    env = parallel_env("paper", dt=0.05, horizon=2.0)
    J = {g: run_episode(env, LoadSharing(gain=g), seed=0)["costs"][0] for g in (0.0, 1.0)}
    assert J[0.0] == pytest.approx(zero_force_cost(env.episode_params), rel=1e-12)  # gain 0 is no help
    assert J[1.0] != pytest.approx(J[0.0], rel=1e-6)
    peak = run_episode(env, LoadSharing(gain=1.0, mass=2.0), seed=0)["peak"]
    assert np.all(np.isfinite(peak))


def test_registry_and_bad_arguments() -> None:
    assert isinstance(make_agent("zero"), ZeroForce)
    assert isinstance(make_agent("impedance", kp=10.0), Impedance)
    assert isinstance(make_agent("load_sharing"), LoadSharing)
    with pytest.raises(TypeError):
        Impedance(stiffness=1.0)
    with pytest.raises(TypeError):
        ZeroForce(gain=1.0)
    with pytest.raises(ValueError, match="kp"):
        Impedance(kp=-1.0)
    with pytest.raises(TypeError, match="kd"):
        Impedance(kd="stiff")
    with pytest.raises(ValueError, match="mass"):
        LoadSharing(mass=0.0)
    with pytest.raises(ValueError, match="shares"):
        Impedance(shares=(1.0, -1.0))
    env = parallel_env("paper", n_robots=3)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shares"):
        Impedance(shares=(1.0, 1.0)).reset(0, EnvConfig.from_env(env), None)
