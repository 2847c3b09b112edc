"""The ADP agent (agents/adp/agent.py): construction, divergence handling, state across episodes, the
protocol, and the documented learning results of docs/adp.md.

Each test checks a property that a wrong implementation would fail: bad arguments are refused,
divergence is caught and reported with finite forces, a seed reproduces a run, weights persist and
round-trip through save/load, and the two readings agree where they must.
"""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from agents import make_agent
from agents.adp import ADPAgent
from agents.base import EnvConfig, Transition
from hmrc_env import parallel_env
from hmrc_env.rollout import rollout


def run_episode(env, agent, seed, record=None):
    """Drive one episode through the agents/base.py protocol; return J and the actions."""
    forces = []

    def observe(t: Transition) -> None:
        forces.append(np.concatenate([t.actions[a] for a in env.possible_agents]))
        agent.observe(t)

    policy = SimpleNamespace(act=agent.act, observe=observe)
    ep = rollout(env, policy, seed, start=lambda: agent.reset(seed, EnvConfig.from_env(env)))
    return ep["costs"][0], np.array(forces)


# ----------------------------------------------------------------------------------------------- construction
def test_unknown_kwargs_raise_type_error_and_bad_values_value_error():
    with pytest.raises(TypeError, match="unknown argument"):
        ADPAgent(k6=1.0)
    with pytest.raises(ValueError, match="variant"):
        ADPAgent(variant="typo")
    with pytest.raises(ValueError, match="mode"):
        ADPAgent(mode="federated")
    with pytest.raises(ValueError, match="config"):
        ADPAgent(config="nope")
    with pytest.raises(ValueError, match="k5"):
        ADPAgent(k5=-1.0)


def test_registry_names_build_the_three_agents():
    assert make_agent("adp").variant == "corrected"
    assert make_agent("adp_printed").variant == "printed"
    tuned = make_agent("adp_tuned")
    assert tuned.config_name == "tuned" and tuned.config != ADPAgent().config


# ----------------------------------------------------------------------------------------------- divergence
def test_printed_variant_is_reported_diverged_without_nan_actions():
    env = parallel_env("paper", horizon=2.0)
    agent = ADPAgent(variant="printed")
    _, forces = run_episode(env, agent, 0)
    d = agent.diagnostics()
    assert d["diverged"] and d["divergence"]["episode"] == 0 and 0 < d["divergence"]["step"] < 200
    assert np.all(np.isfinite(forces)) and np.all(np.abs(forces) <= env.unwrapped.params.force_limit)
    assert np.all(forces[d["divergence"]["step"] + 1 :] == 0)  # the safe action after divergence
    _, forces2 = run_episode(env, agent, 1)  # stays diverged, learning stopped
    assert np.all(forces2 == 0) and agent.diagnostics()["episodes"] == 2


@pytest.mark.parametrize("bad", [np.nan, np.inf, 1e9])
def test_forced_divergence_gives_finite_forces_and_is_recorded(bad):
    env = parallel_env("paper", horizon=0.5)
    agent = ADPAgent()
    obs, _ = env.reset(seed=0)
    agent.reset(0, EnvConfig.from_env(env))
    step, forces = 0, []
    while env.agents:
        if step == 10:
            W1 = agent.weights["W1"]
            W1[0, 0, 0] = bad
            agent.set_weights(W1=W1)
        act = agent.act(obs)
        forces.append([float(act[a][0]) for a in env.possible_agents])
        nxt, rew, term, trunc, info = env.step(act)  # the env raises on a non-finite force
        agent.observe(Transition(obs, act, rew, nxt, term, trunc, info))
        obs, step = nxt, step + 1
    d = agent.diagnostics()
    assert d["diverged"] and (d["divergence"]["episode"], d["divergence"]["step"]) in {(0, 10), (0, 11)}
    assert np.all(np.isfinite(forces)) and np.all(np.array(forces)[12:] == 0)
    assert np.all(np.isfinite(agent.weights["W2"]))


def test_large_but_finite_forces_are_clipped_not_diverged():
    env = parallel_env("paper", horizon=0.2)
    agent = ADPAgent()
    env.reset(seed=0)
    agent.reset(0, EnvConfig.from_env(env))
    agent.set_weights(W2=np.full(10, 1e5))
    _, forces = run_episode(env, agent, 0)
    assert np.max(np.abs(forces)) == pytest.approx(100.0)
    assert np.all(np.isfinite(forces))


# ----------------------------------------------------------------------------------------------- learning, state
def test_same_seed_same_weights_and_forces_and_weights_persist_across_episodes():
    env_a, env_b = parallel_env("paper", horizon=1.0), parallel_env("paper", horizon=1.0)
    a, b = ADPAgent(probing=0.5), ADPAgent(probing=0.5)
    for seed in (7, 8):
        Ja, fa = run_episode(env_a, a, seed)
        Jb, fb = run_episode(env_b, b, seed)
        np.testing.assert_array_equal(fa, fb)
        assert Ja == Jb
    for k in ("W1", "V1", "W2"):
        np.testing.assert_array_equal(a.weights[k], b.weights[k])
    c = ADPAgent(probing=0.5)
    run_episode(parallel_env("paper", horizon=1.0), c, 99)
    assert not np.array_equal(c.weights["W1"], a.weights["W1"])
    # Weights persist: a new episode starts from the learned weights, not from a fresh draw.
    w_end = a.weights
    env_a.reset(seed=0)
    a.reset(0, EnvConfig.from_env(env_a))
    for k in ("W1", "V1", "W2"):
        np.testing.assert_array_equal(a.weights[k], w_end[k])
    summary = a.diagnostics()["episodes_summary"]
    assert [s["episode"] for s in summary[:2]] == [0, 1] and summary[1]["J"] == pytest.approx(Ja)


def test_save_load_round_trip_is_atomic(tmp_path):
    env = parallel_env("paper", horizon=0.5)
    a = ADPAgent()
    run_episode(env, a, 3)
    path = tmp_path / "adp.npz"
    a.save(path)
    assert [p.name for p in tmp_path.iterdir()] == ["adp.npz"]  # no tmp file left behind
    b = ADPAgent()
    b.load(path)  # before the first reset: applied then
    _, fa = run_episode(env, a, 4)
    _, fb = run_episode(env, b, 4)
    np.testing.assert_array_equal(fa, fb)


def test_trace_records_every_step():
    env = parallel_env("paper", horizon=0.5)
    agent = ADPAgent()
    _, forces = run_episode(env, agent, 0)
    tr = agent.trace()
    T = env.unwrapped.params.n_steps
    assert tr["W1"].shape == (T + 1, 1, 4, 15) and tr["zhat"].shape == (T + 1, 1, 4)
    np.testing.assert_allclose(tr["force"][:T], forces, atol=1e-6)
    assert np.all(np.isfinite(tr["ytilde_norm"])) and np.all(np.isfinite(tr["zhat"]))


# ----------------------------------------------------------------------------------------------- readings, protocol
def test_decentralised_equals_centralised_when_the_copies_start_equal_in_a_team_task():
    env_c, env_d = parallel_env("paper", horizon=1.0), parallel_env("paper", horizon=1.0)
    cen, dec = ADPAgent(), ADPAgent(mode="decentralised")
    for env, agent in ((env_c, cen), (env_d, dec)):
        env.reset(seed=0)
        agent.reset(0, EnvConfig.from_env(env))
    dec.set_weights(**{k: v[0] for k, v in cen.weights.items()})  # both copies = the centralised weights
    _, fc = run_episode(env_c, cen, 0)
    _, fd = run_episode(env_d, dec, 0)
    np.testing.assert_allclose(fd, fc, rtol=1e-6, atol=1e-9)
    assert np.abs(fc).max() > 1e-3  # not trivially zero
    np.testing.assert_allclose(dec.weights["W2"][0], dec.weights["W2"][1], rtol=1e-12)


def test_act_alone_learns_like_act_and_observe():
    """Without observe() (SB3PredictAdapter calls act only) the next act integrates the step itself."""
    env_a, env_b = parallel_env("paper", horizon=1.0), parallel_env("paper", horizon=1.0)
    a, b = ADPAgent(), ADPAgent()
    _, fa = run_episode(env_a, a, 0)
    obs, _ = env_b.reset(seed=0)
    b.reset(0, EnvConfig.from_env(env_b))
    fb = []
    while env_b.agents:
        act = b.act(obs)
        fb.append(np.concatenate([act[x] for x in env_b.possible_agents]))
        obs, *_ = env_b.step(act)
    np.testing.assert_array_equal(np.array(fb), fa)


def test_implied_gain_is_the_linearisation_of_the_force_law():
    """u = -K_hat z to first order: (14) with the pure laws, at a small zhat and zero previous force."""
    from agents.adp import input_jacobian, value_gradient

    env = parallel_env("paper")
    env.reset(seed=0)
    agent = ADPAgent()
    agent.reset(0, EnvConfig.from_env(env))
    rng = np.random.default_rng(1)
    agent.set_weights(W2=rng.uniform(-1, 1, agent.weights["W2"].shape))
    w = agent.weights
    K = agent.implied_gain()
    n, n_u = agent.n, agent.n_u
    v = rng.standard_normal(n)
    eps = 1e-6
    xi = np.concatenate([eps * v, np.zeros(n_u)])
    B = input_jacobian(w["W1"][0], w["V1"][0], xi, n)
    f = -0.5 * (1.0 / np.repeat(env.params.R_resolved, 1)) * (B.T @ value_gradient(w["W2"][0], eps * v))
    np.testing.assert_allclose(f / eps, -K @ v, rtol=1e-5)


# ----------------------------------------------------------------------------------------------- longer runs (slow)
@pytest.mark.slow
def test_paper_defaults_learn_zero_force_and_tuned_beats_zero_force():
    """The documented finding: with k2 = k4 = 10 the observer NN decays and the forces vanish
    (J -> J_zero); the tuned configuration recovers most of the gap to the optimum within 10 episodes."""
    from hmrc_env.optimum import reference, score

    p = parallel_env("paper").params
    ref = reference(p)
    scores = {}
    for name, kw in (("paper", {}), ("tuned", {"config": "tuned"})):
        env, agent = parallel_env("paper"), ADPAgent(**kw)
        for e in range(10):
            J, forces = run_episode(env, agent, e)
        scores[name] = score(J, ref)
        if name == "paper":
            assert np.abs(forces).max() < 1e-3
    assert abs(scores["paper"]) < 1e-3
    assert scores["tuned"] > 0.5


@pytest.mark.slow
def test_reproduce_writes_consistent_metrics_and_the_four_figures(tmp_path):
    from train.reproduce import main

    assert main(["--scenario", "paper", "--episodes", "2", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "metrics.json").read_text())
    m = report["scenarios"]["paper"]
    assert m["J_star"] == pytest.approx(0.2556, rel=1e-3) and m["J_zero"] == pytest.approx(0.5803, rel=1e-3)
    assert m["J"] == m["episode_J"][-1] and len(m["episode_J"]) == 2
    assert m["J_ratio"] == pytest.approx(m["J"] / m["J_star"])
    assert m["score"] == pytest.approx((m["J_zero"] - m["J"]) / (m["J_zero"] - m["J_star"]))
    assert m["f1_lt_f2"] == (m["force_rms"][0] < m["force_rms"][1])
    assert m["diverged"] is False and m["final_output_error"] >= 0
    for name in ("fig3_W1_V1.png", "fig4_W2.png", "fig5_states.png", "fig6_forces.png"):
        assert (tmp_path / "paper" / name).stat().st_size > 10_000


# ----------------------------------------------------------------------- lqr, the optimum implied_gain is compared with
def test_continuous_lqr_solves_the_care_and_matches_the_fast_sampled_gain():
    from hmrc_env import make_params
    from hmrc_env.lq import dlqr, lq_stages, lqr
    from hmrc_env.model import continuous_system, sampled_systems

    cs = continuous_system(make_params("paper"))
    K, P = lqr(cs.A, cs.B, cs.Q_z, cs.R)
    res = cs.A.T @ P + P @ cs.A + cs.Q_z - P @ cs.B @ np.linalg.solve(cs.R, cs.B.T @ P)
    assert np.linalg.norm(res) < 1e-8 * np.linalg.norm(cs.Q_z)
    assert np.linalg.eigvals(cs.A - cs.B @ K).real.max() < 0
    errs = []
    for dt in (0.002, 0.001, 0.0005):  # the sampled optimum's gain tends to K at first order in dt
        p = make_params("paper", dt=dt)
        ((A, B, Q, R, N),) = lq_stages(sampled_systems(p), p)
        K_d, _ = dlqr(A, B, Q, R, N)
        errs.append(np.linalg.norm(K_d - K) / np.linalg.norm(K))
    assert errs[-1] < 1e-2
    np.testing.assert_allclose([errs[0] / errs[1], errs[1] / errs[2]], 2.0, rtol=0.05)
