"""The adaptive agent (agents/adaptive/): identification, its optimum, guard rails, forms, errors."""

from __future__ import annotations

import numpy as np
import pytest

from agents import make_agent
from agents.adaptive import AdaptiveAgent, AdaptiveConfig
from agents.adaptive.control import exogenous_dlqr
from agents.adaptive.identify import HumanIdentifier, HumanModel, physical, theta_of
from agents.base import EnvConfig
from hmrc_env import model, parallel_env
from hmrc_env.lq import dlqr
from hmrc_env.optimum import nash_costs, reference
from hmrc_env.scenarios import make_params
from train.evaluate import run_episode

PRIOR_X2 = {"m": 2.0, "Kp": 1800.0, "Kd": 120.0, "U1": -2.0}  # every human parameter twice the truth


def first_episode(scenario: str, seed: int, name: str = "adaptive", env_kw=None, **agent_kw):
    env = parallel_env(scenario, **(env_kw or {}))
    agent = make_agent(name, **agent_kw)
    out = run_episode(env, agent, seed=seed, config=EnvConfig.from_env(env), record=True)
    return out, reference(env.episode_params), agent, env


# ----------------------------------------------------------------------------------------------- identification
def _exact_data(p, steps: int, seed: int = 0):
    """Noise-free float64 samples of the true sampled system of ``p`` under random forces."""
    s = model.sampled_system(p)
    z = model.initial_state(p)
    rng = np.random.default_rng(seed)
    ys, Fs = [z[:2].copy()], [np.zeros(1)]
    for _ in range(steps):
        u = rng.normal(0.0, 2.0, p.n_robots)
        z = s.Ad @ z + s.Bd @ u
        ys.append(z[:2].copy())
        Fs.append(np.array([u.sum()]))
    return ys, Fs


def test_exact_data_recovers_the_human_within_20_steps():
    p = make_params("paper")
    ys, Fs = _exact_data(p, 20)
    ident = HumanIdentifier(1, p.dt, np.zeros(2), p.n_steps, 1e-12)
    for y, F in zip(ys, Fs, strict=True):
        ident.record(y, F)
    prior = theta_of(HumanModel(2.0, np.eye(1) * 1800, np.eye(1) * 120, np.eye(1) * 1560, -2.0, np.array([0.2])))
    sigma = np.abs(prior)
    sigma[-1] = 1e-9
    fit = ident.fit(prior, prior, sigma, max_iter=100)
    h = physical(fit.theta, 1)
    truth = {"m": 1.0, "Kp": 900.0, "Kd": 60.0, "Kff": 840.0, "U1": -1.0}
    got = {"m": h.m, "Kp": h.Kp[0, 0], "Kd": h.Kd[0, 0], "Kff": h.Kff[0, 0], "U1": h.U1}
    for k, v in truth.items():
        assert got[k] == pytest.approx(v, rel=1e-6), (k, got[k])
    assert fit.data_rank >= 5  # every gain is determined by the data, not the prior


def test_degenerate_data_is_reported_not_a_crash():
    # The object starts at the target: every measurement is zero, nothing can be learned.
    out, _, agent, _ = first_episode("paper", 0, env_kw={"x_start": 0.0})
    diag = agent.diagnostics()
    assert diag["uninformative_fits"] > 0
    assert diag["nonfinite_forces"] == 0
    assert np.all(np.isfinite(np.asarray(out["trajectory"]["forces"])))
    assert agent.estimate()["m"] == pytest.approx(1.0)  # still the prior


def test_the_gain_is_the_stationary_optimum_of_the_estimate():
    p = make_params("paper")
    s = model.sampled_system(p)
    Q, R, N = s.team_cost_matrices(p)
    K_full, _ = dlqr(s.Ad, s.Bd, Q, R, N)
    K = exogenous_dlqr(s.Ad, s.Bd, Q, R, N, 2)
    np.testing.assert_allclose(K, K_full, rtol=1e-8, atol=1e-8 * np.abs(K_full).max())


# ----------------------------------------------------------------------------------------------- first episode
@pytest.mark.parametrize("seed", [30000, 30001, 30002])
def test_an_unknown_human_is_met_optimally_in_the_first_episode(seed):
    out, ref, agent, _ = first_episode("randomized_human", seed)
    assert out["J"] / ref.J_star <= 1.01  # the 95th percentile's bound (docs/adaptive.md)
    assert agent.diagnostics()["rejections"].get("gain_failed", 0) == 0


@pytest.mark.parametrize("scenario", ["paper", "paper_printed", "many_robots"])
def test_a_prior_twice_off_costs_under_half_a_percent(scenario):
    out, ref, _, _ = first_episode(scenario, 0, **PRIOR_X2)
    assert out["J"] / ref.J_star <= 1.005


def test_individual_costs_each_robot_near_its_nash_cost():
    out, _, _, env = first_episode("individual_costs", 0, **PRIOR_X2)
    np.testing.assert_allclose(out["costs"] / nash_costs(env.episode_params), 1.0, atol=5e-3)


def test_under_sensor_noise_it_is_not_worse_than_its_frozen_prior():
    # noisy's human is the paper's: the default prior is the truth, and adapting must not cost.
    # (Per episode they differ by about 1e-5 either way: the first period's zero force.)
    J = sum(first_episode("noisy", s)[0]["J"] for s in (0, 1, 2))
    J_frozen = sum(first_episode("noisy", s, adapt=False)[0]["J"] for s in (0, 1, 2))
    assert J <= J_frozen * (1 + 1e-4)
    # From a wrong prior, output-error fits recover most of the gap.
    wrong, _, _, _ = first_episode("noisy", 0, **PRIOR_X2)
    frozen_wrong, _, _, _ = first_episode("noisy", 0, adapt=False, **PRIOR_X2)
    assert wrong["J"] < frozen_wrong["J"]


@pytest.mark.slow
def test_a_human_who_changes_is_tracked():
    out, ref, agent, _ = first_episode("adaptive_human", 0)
    assert out["J"] / ref.J_star <= 1.02
    assert agent.diagnostics()["changes_detected"] > 0


@pytest.mark.slow
def test_spatial_coupled_gains_from_a_wrong_prior():
    out, ref, _, _ = first_episode("spatial", 0, **PRIOR_X2)
    assert out["J"] / ref.J_star <= 1.005


# ----------------------------------------------------------------------------------------------- guard rails
def test_a_rejected_update_keeps_the_previous_gain():
    env = parallel_env("paper", max_cycles=60)
    config = EnvConfig.from_env(env)
    agent = AdaptiveAgent(bound=1.0 + 1e-9, **PRIOR_X2)  # every estimate off the prior is implausible
    obs, _ = env.reset(seed=0)
    agent.reset(0, config)
    K_prior = None
    while env.agents:
        act = agent.act(obs)
        assert all(np.isfinite(a).all() for a in act.values())
        L = agent._learners[0]
        K_prior = L.K.copy() if K_prior is None else K_prior
        np.testing.assert_array_equal(L.K, K_prior)
        obs, *_ = env.step(act)
    assert agent.diagnostics()["rejections"]["out_of_bounds"] > 0
    assert agent.estimate()["m"] == pytest.approx(2.0)


def test_same_seed_same_run_and_decentralised_agrees():
    a, _, _, _ = first_episode("randomized_human", 30003)
    b, _, _, _ = first_episode("randomized_human", 30003)
    c, _, agent, _ = first_episode("randomized_human", 30003, name="adaptive_decentralised")
    fa, fb, fc = (np.asarray(x["trajectory"]["forces"]) for x in (a, b, c))
    np.testing.assert_array_equal(fa, fb)
    np.testing.assert_allclose(fc, fa, rtol=0, atol=1e-9)
    assert len(agent._learners) == 2  # one estimator per robot


def test_carry_over_starts_from_the_last_estimate():
    env = parallel_env("randomized_human")
    config = EnvConfig.from_env(env)
    agent = AdaptiveAgent(carry_over=True)
    run_episode(env, agent, seed=5, config=config)
    learned = agent.estimate()
    agent.reset(6, config)
    assert agent._learners[0].prior[0] == pytest.approx(1.0 / learned["m"])


# ----------------------------------------------------------------------------------------------- configuration
@pytest.mark.parametrize(
    ("kwargs", "exc", "needle"),
    [
        ({"m": -1.0}, ValueError, "m=-1.0"),
        ({"Kp": [[1.0, 0.0], [0.0, -1.0]]}, ValueError, "Kp="),
        ({"U1": 0.5}, ValueError, "U1=0.5"),
        ({"window": 0}, ValueError, "window=0"),
        ({"significance": 2.0}, ValueError, "significance=2.0"),
        ({"carry_over": "yes"}, TypeError, "carry_over='yes'"),
        ({"probing": 1.0}, TypeError, "unknown argument(s) ['probing']"),
        ({"mode": "joint"}, ValueError, "mode='joint'"),
    ],
)
def test_bad_configuration_is_a_named_error(kwargs, exc, needle):
    with pytest.raises(exc) as err:
        AdaptiveAgent(**kwargs)
    assert needle in str(err.value)


def test_a_prior_of_the_wrong_shape_is_refused_at_reset():
    env = parallel_env("paper")
    with pytest.raises(ValueError, match=r"Kp has shape \(3, 3\)"):
        AdaptiveAgent(Kp=np.eye(3) * 900).reset(0, EnvConfig.from_env(env))


def test_config_is_frozen_and_validated():
    c = AdaptiveConfig()
    with pytest.raises(AttributeError):
        c.m = 2.0  # type: ignore[misc]
