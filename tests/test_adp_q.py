"""adp_q: model-free Q-function policy iteration on the measured history (agents/adp_q)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from agents import EnvConfig, Transition, make_agent
from agents.adp_q import ADPQAgent, ADPQConfig, qfit
from hmrc_env import parallel_env
from train.evaluate import evaluate

SHORT = {"horizon": 2.0}  # 200 steps: enough for the protocol tests, which do not score the optimum


def _train_and_freeze(
    agent: ADPQAgent, scenario: str, episodes: int, overrides: dict | None = None, seed: int = 10_000
) -> ADPQAgent:
    evaluate(agent, scenario, [seed], episodes, overrides, plot=False)
    agent.learning = False
    return agent


# ----------------------------------------------------------------------------------------------- numerics
def _random_lq(rng: np.random.Generator, n: int = 3, m: int = 2):
    A = rng.standard_normal((n, n))
    A *= 0.9 / max(abs(np.linalg.eigvals(A)))  # Schur stable: K = 0 is a stabilising first policy
    B = rng.standard_normal((n, m))
    return A, B, np.eye(n), 0.1 * np.eye(m)


def test_fit_q_is_the_exact_q_function_of_the_policy():
    """On noise-free data the fitted H is the policy's Q-function: H = [Q 0; 0 R] + [A B]' P [A B]
    with P the Lyapunov value of u = -K s, and the greedy gain is Hewer's step."""
    rng = np.random.default_rng(0)
    A, B, Q, R = _random_lq(rng)
    K = 0.1 * rng.standard_normal((2, 3))
    Acl = A - B @ K
    P = scipy.linalg.solve_discrete_lyapunov(Acl.T, Q + K.T @ R @ K)
    AB = np.hstack((A, B))
    H_true = scipy.linalg.block_diag(Q, R) + AB.T @ P @ AB
    S = rng.standard_normal((400, 3))
    U = rng.standard_normal((400, 2))
    c = np.einsum("ki,ij,kj->k", S, Q, S) + np.einsum("ki,ij,kj->k", U, R, U)
    fit = qfit.fit_q(S, U, c, S @ A.T + U @ B.T, K, ridge=0.0)
    assert np.allclose(fit.H, H_true, rtol=1e-8, atol=1e-10)
    assert fit.residual < 1e-10
    K_next = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    assert np.allclose(qfit.greedy_gain(fit.H, 3), K_next)


def test_check_update_rejects_non_positive_input_block_and_unstable_loop():
    H = np.eye(4)
    K = np.zeros((1, 3))
    assert qfit.check_update(H, K, 0.5, 1.0, min_excitation=1e-3, max_radius=1.0) is None
    H_bad = H.copy()
    H_bad[3, 3] = -1.0
    assert "not positive definite" in qfit.check_update(H_bad, K, 0.5, 1.0, min_excitation=1e-3, max_radius=1.0)
    assert "destabilises" in qfit.check_update(H, K, 1.2, 1.0, min_excitation=1e-3, max_radius=1.0)
    assert "excitation" in qfit.check_update(H, K, 0.5, 0.0, min_excitation=1e-3, max_radius=1.0)
    assert "non-finite" in qfit.check_update(H * np.nan, K, 0.5, 1.0, min_excitation=1e-3, max_radius=1.0)


# ----------------------------------------------------------------------------------------------- learning
def test_reaches_the_optimum_on_paper_within_a_ci_budget():
    agent = _train_and_freeze(ADPQAgent(episodes_per_step=2, improvements=3), "paper", 6)
    d = agent.diagnostics()
    assert d["accepted"] == 3 and d["rejected"] == 0
    res = evaluate(agent, "paper", [0], 1, plot=False)
    assert res.episodes[0]["J_ratio"] <= 1.001
    # Frozen: no probing, so evaluation is deterministic and the policy does not move.
    K = agent.gain
    assert res.episodes[0]["J"] == pytest.approx(evaluate(agent, "paper", [1], 1, plot=False).episodes[0]["J"])
    assert np.array_equal(K, agent.gain)


def test_decentralised_approaches_the_nash_costs():
    agent = make_agent("adp_q_decentralised", episodes_per_step=2, improvements=6)  # 3 turns per robot
    _train_and_freeze(agent, "individual_costs", 12, {"horizon": 4.0})
    row = evaluate(agent, "individual_costs", [0], 1, {"horizon": 4.0}, plot=False).episodes[0]
    for i in range(2):
        assert abs(row[f"J_robot_{i}"] / row[f"J_star_robot_{i}"] - 1.0) < 0.01


def test_rejected_update_keeps_the_old_policy_and_is_reported():
    agent = ADPQAgent(episodes_per_step=2, improvements=2, max_radius=1e-3)  # no policy passes this check
    res = evaluate(agent, "paper", [3], 4, SHORT, plot=False)
    d = agent.diagnostics()
    assert d["rejected"] == 2 and d["accepted"] == 0
    assert all("destabilises" in r["reason"] for r in d["rejections"])
    assert np.array_equal(agent.gain, np.zeros_like(agent.gain))  # still the first policy: zero force
    assert all(np.isfinite(r["J"]) for r in res.episodes)


def test_bad_data_without_probing_is_reported_not_a_crash():
    agent = ADPQAgent(probing=0.0, episodes_per_step=1, improvements=2)
    res = evaluate(agent, "paper", [0], 2, SHORT, plot=False)
    d = agent.diagnostics()
    assert d["rejected"] == 2 and all("excitation" in r["reason"] for r in d["rejections"])
    assert np.array_equal(agent.gain, np.zeros_like(agent.gain))
    assert res.episodes[-1]["J_ratio"] == pytest.approx(res.episodes[-1]["J_zero"] / res.episodes[-1]["J_star"])
    assert d["nonfinite_forces"] == 0


def test_forces_stay_finite_with_a_non_finite_policy():
    env = parallel_env("paper")
    agent = ADPQAgent()
    obs, _ = env.reset(seed=0)
    agent.reset(0, EnvConfig.from_env(env))
    agent._K[:] = np.nan
    agent._Kown = agent._own_gains()
    for _ in range(3):
        act = agent.act(obs)
        assert all(np.isfinite(a).all() and a.dtype == np.float32 for a in act.values())
        nxt, rew, term, trunc, info = env.step(act)
        agent.observe(Transition(obs, act, rew, nxt, term, trunc, info))
        obs = nxt
    assert agent.diagnostics()["nonfinite_forces"] >= 2


# ----------------------------------------------------------------------------------------------- protocol
def test_save_load_round_trip(tmp_path):
    agent = _train_and_freeze(ADPQAgent(episodes_per_step=2, improvements=1), "paper", 2, SHORT)
    path = tmp_path / "adp_q.npz"
    agent.save(path)
    other = ADPQAgent()
    other.load(path)
    other.learning = False
    a = evaluate(agent, "paper", [5], 1, SHORT, plot=False).episodes[0]["J"]
    b = evaluate(other, "paper", [5], 1, SHORT, plot=False).episodes[0]["J"]  # loaded: improvements done, acts frozen
    assert np.array_equal(agent.gain, other.gain)
    assert a == b
    with np.load(path, allow_pickle=False) as data:  # no pickled objects
        assert set(data.files) >= {"K", "H", "K0", "meta"}


def test_same_seed_same_run():
    runs = []
    for _ in range(2):
        agent = ADPQAgent(episodes_per_step=1, improvements=2)
        res = evaluate(agent, "paper", [7], 3, SHORT, plot=False)
        runs.append(([r["J"] for r in res.episodes], agent.gain))
    assert runs[0][0] == runs[1][0]
    assert np.array_equal(runs[0][1], runs[1][1])


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"history": -1}, "history"),
        ({"probing": -0.5}, "probing"),
        ({"probing": float("nan")}, "probing"),
        ({"episodes_per_step": 0}, "episodes_per_step"),
        ({"improvements": 1.5}, "improvements"),
        ({"ridge": -1.0}, "ridge"),
        ({"max_radius": 1.5}, "max_radius"),
        ({"lagged": "position"}, "lagged"),
        ({"mode": "swarm"}, "mode"),
        ({"improvement": "greedy"}, "improvement"),
    ],
)
def test_bad_configuration_raises_value_error_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        ADPQAgent(**kwargs)


def test_unknown_argument_is_a_type_error():
    with pytest.raises(TypeError, match="probe"):
        ADPQAgent(probe=1.0)
    with pytest.raises(TypeError):
        ADPQAgent(config="fast")
    assert ADPQAgent(ADPQConfig(history=2)).config.history == 2


def test_state_observation_is_rejected():
    env = parallel_env("paper", observation="state")
    with pytest.raises(ValueError, match="observation"):
        ADPQAgent().reset(0, EnvConfig.from_env(env))


def test_online_form_adapts_within_episodes_and_stays_finite():
    agent = make_agent("adp_q_online", update_every=50)
    res = evaluate(agent, "paper", [0], 1, {"horizon": 3.0}, plot=False)  # (adaptive_human: see docs)
    d = agent.diagnostics()
    assert d["accepted"] + d["rejected"] >= 4  # it refits every 50 steps
    assert res.episodes[0]["J_ratio"] < 3.0 and d["nonfinite_forces"] == 0
    with pytest.raises(ValueError, match="window"):
        make_agent("adp_q_online", window=3)
    with pytest.raises(ValueError, match="sizes"):
        agent.reset(0, EnvConfig.from_env(parallel_env("many_robots")))


def test_a_changing_human_makes_it_give_up_the_fixed_gain_not_blow_up():
    # Each training episode is a new human: one system no longer explains the data (Chow ratio), so
    # the learner returns to zero force instead of freezing a gain fitted to one of them.
    agent = make_agent("adp_q", episodes_per_step=1, improvements=4)
    evaluate(agent, "randomized_human", [10_000], 3, {}, plot=False)
    assert agent.premise is not None and "human changes" in agent.premise
    assert not agent.active and np.all(agent.gain == 0.0)
    agent.learning = False
    frozen = evaluate(agent, "randomized_human", [1], 1, {}, plot=False).episodes[0]["J"]
    zero = evaluate(make_agent("zero"), "randomized_human", [1], 1, {}, plot=False).episodes[0]["J"]
    assert frozen == pytest.approx(zero, rel=1e-12)


def test_one_fixed_human_keeps_the_premise():
    S = np.random.default_rng(0).normal(size=(400, 3))
    U = np.random.default_rng(1).normal(size=(400, 1))
    F = np.array([[0.9, 0.1, 0.0, 0.5], [0.0, 0.8, 0.1, 0.2], [0.1, 0.0, 0.7, 0.0]])
    noise = 1e-3 * np.random.default_rng(2).normal(size=(400, 3))
    Sn = np.hstack((S, U)) @ F.T + noise
    assert qfit.map_spread(S, U, Sn, 100) < 1.5  # one system, noisy
    Sn[200:] = np.hstack((S[200:], 2.0 * U[200:])) @ F.T + noise[200:]  # the input gain doubles halfway
    assert qfit.map_spread(S, U, Sn, 100) > 10.0
