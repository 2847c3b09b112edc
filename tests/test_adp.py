"""The NN-observer ADP agent (agents/adp.py): the defining properties of eqs (11)-(20).

Each test checks a property that a wrong implementation would fail: the observer is the linear
system ``A0 - L C`` when it does not learn (against scipy's expm), the critic law descends the
Hamiltonian residual, the forces are the input-gradient of Ghat against finite differences, the
shapes are the paper's for any N, divergence is caught and reported, and a seed reproduces a run.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import scipy.linalg

from agents import make_agent
from agents.adp import (
    ADPAgent,
    critic_basis,
    critic_jacobian,
    critic_rate,
    critic_residual,
    input_jacobian,
    observer_nn,
    value_gradient,
)
from agents.base import EnvConfig, Transition
from hmrc_env import parallel_env

A0_PRINTED = np.array([[-50.0, -500, 500, 0], [1, 0, 0, 0], [0, 0, -0.8, 0], [0, 0, 0, -0.8]])
L_PRINTED = np.array([[10.0, 10, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]])


def run_episode(env, agent, seed, record=None):
    """Drive one episode through the agents/base.py protocol; return J and the actions."""
    obs, _ = env.reset(seed=seed)
    agent.reset(seed, EnvConfig.from_env(env))
    J, forces = 0.0, []
    while env.agents:
        act = agent.act(obs)
        forces.append(np.concatenate([act[a] for a in env.possible_agents]))
        nxt, rew, term, trunc, info = env.step(act)
        agent.observe(Transition(obs, act, rew, nxt, term, trunc, info))
        J -= rew[env.possible_agents[0]]
        obs = nxt
    return J, np.array(forces)


def started_agent(scenario="paper", **kw):
    """An agent reset on ``scenario`` and given its first observation."""
    env = parallel_env(scenario, **{k: kw.pop(k) for k in list(kw) if k in ("n_robots", "horizon", "dim")})
    agent = ADPAgent(**kw)
    obs, _ = env.reset(seed=0)
    agent.reset(0, EnvConfig.from_env(env))
    agent.act(obs)
    return env, agent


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


@pytest.mark.parametrize("n_robots", [1, 2, 5])
@pytest.mark.parametrize("mode", ["centralised", "decentralised"])
def test_shapes_are_the_papers_for_any_N(n_robots, mode):
    _, agent = started_agent(n_robots=n_robots, mode=mode)
    n, p1, M = 4, 15, 1 if mode == "centralised" else n_robots
    w = agent.weights
    assert w["V1"].shape == (M, p1, n + n_robots)  # p1 x (n + N)
    assert w["W1"].shape == (M, n, p1)  # n x p1
    assert w["W2"].shape == (M, n * (n + 1) // 2)  # p2 = n(n+1)/2 = 10
    assert np.all((w["W1"] >= 0) & (w["W1"] <= 0.2)) and np.all(w["W2"] == 0)


def test_spatial_generalisation_has_full_quadratic_basis():
    _, agent = started_agent("spatial", horizon=0.05)
    n = 2 * 3 + 2 * 3  # [xdot, x, w, w1] in 3-D
    assert agent.weights["W2"].shape == (1, n * (n + 1) // 2)
    assert np.all(np.linalg.eigvals(agent.Ac).real < 0)


def test_default_observer_is_the_printed_A0_and_L():
    _, agent = started_agent()
    np.testing.assert_array_equal(agent.A0, A0_PRINTED)
    np.testing.assert_array_equal(agent.L, L_PRINTED)
    eig = np.sort(np.linalg.eigvals(agent.Ac).real)
    np.testing.assert_allclose(eig, np.sort([-30 - math.sqrt(390), -30 + math.sqrt(390), -0.8, -0.8]), rtol=1e-12)


# ----------------------------------------------------------------------------------------------- observer
@pytest.mark.parametrize(("integrator", "substeps", "atol"), [("exponential", None, 1e-13), ("rk4", 10, 1e-7)])
def test_observer_without_learning_is_the_linear_system_Ac(integrator, substeps, atol):
    """W1 = 0 and learning off: zhat_dot = (A0 - L C) zhat + L y. With y held, the exact solution is
    zhat(t) = expm(Ac t) (zhat0 - zss) + zss, zss = -Ac^-1 L y (so zhat - zss decays at eig(Ac)).
    Exponential Euler is exact here; RK4 at h = 1 ms is O(h^4)."""
    env = parallel_env("paper")
    agent = ADPAgent(integrator=integrator, substeps=substeps)
    env.reset(seed=0)
    agent.reset(0, EnvConfig.from_env(env))
    agent.learning = False
    agent.set_weights(W1=np.zeros((4, 15)))
    y = np.array([0.3, -0.1, 0.2])
    obs = {a: np.r_[y, 0.0, 0.0].astype(np.float32) for a in env.possible_agents}
    y = obs["robot_0"][:3].astype(float)
    agent.act(obs)
    zhat0 = agent.zhat[0]
    np.testing.assert_allclose(zhat0, [y[0], y[1], y[1], y[2]])  # equilibrium prior: w = x
    Ac, L = A0_PRINTED - L_PRINTED @ agent.C, L_PRINTED
    zss = -np.linalg.solve(Ac, L @ y)
    for k in range(1, 60):
        agent.act(obs)
        exact = scipy.linalg.expm(Ac * 0.01 * k) @ (zhat0 - zss) + zss
        np.testing.assert_allclose(agent.zhat[0], exact, rtol=0, atol=atol)
    assert np.all(agent.weights["W2"] == 0) and np.all(agent.weights["W1"] == 0)


def test_observer_nn_and_its_input_jacobian_match_finite_differences():
    rng = np.random.default_rng(1)
    W1, V1, xi = rng.normal(size=(4, 15)), rng.normal(size=(15, 6)) * 0.5, rng.normal(size=6)
    J = input_jacobian(W1, V1, xi, 4)
    eps = 1e-6
    for j in range(2):
        dxi = np.zeros(6)
        dxi[4 + j] = eps
        fd = (observer_nn(W1, V1, xi + dxi) - observer_nn(W1, V1, xi - dxi)) / (2 * eps)
        np.testing.assert_allclose(J[:, j], fd, rtol=1e-6, atol=1e-9)


def test_forces_are_eq_14_against_finite_differences_of_ghat_and_gamma():
    """f_i = -1/2 R_i^-1 (dGhat/df_i)' Gamma_z, each factor by central differences of (12) and (16)."""
    _, agent = started_agent()
    rng = np.random.default_rng(2)
    W1, V1, W2 = rng.normal(size=(4, 15)), rng.normal(size=(15, 6)) * 0.3, rng.normal(size=10)
    agent.set_weights(W1=W1, V1=V1, W2=W2)
    zhat, u_prev = rng.normal(size=4) * 0.2, rng.normal(size=2)
    x = agent._X[0].copy()
    x[:4] = zhat
    f = agent._copy_forces(x, u_prev)
    eps = 1e-6
    xi = np.r_[zhat, u_prev]
    gamma = lambda z: W2 @ critic_basis(z)  # noqa: E731  (16)
    gz = np.array([(gamma(zhat + eps * e) - gamma(zhat - eps * e)) / (2 * eps) for e in np.eye(4)])
    np.testing.assert_allclose(value_gradient(W2, zhat), gz, rtol=1e-7, atol=1e-10)
    R = np.array([0.01, 0.001])
    for i in range(2):
        d = np.zeros(6)
        d[4 + i] = eps
        dG = (observer_nn(W1, V1, xi + d) - observer_nn(W1, V1, xi - d)) / (2 * eps)
        assert f[i] == pytest.approx(-0.5 / R[i] * dG @ gz, rel=1e-6)


def test_force_with_a_quadratic_critic_is_minus_R_inv_B_P_z():
    """E6: with Gamma = z'Pz the 1/2 of (10) cancels the 2 of Gamma_z = 2Pz: f = -R^-1 Bhat' P z."""
    _, agent = started_agent()
    rng = np.random.default_rng(3)
    M = rng.normal(size=(4, 4))
    P = M @ M.T
    a, b = np.triu_indices(4)
    W2 = np.where(a == b, 1.0, 2.0) * P[a, b]  # W2' S2(z) = z'Pz
    z = rng.normal(size=4)
    assert W2 @ critic_basis(z) == pytest.approx(z @ P @ z)
    x = agent._X[0].copy()
    x[:4], x[-10:] = z, W2
    u_prev = np.array([0.5, -0.2])
    Bhat = input_jacobian(x[4:64].reshape(4, 15), x[64:154].reshape(15, 6), np.r_[z, u_prev], 4)
    np.testing.assert_allclose(agent._copy_forces(x, u_prev), -(Bhat.T @ P @ z) / np.array([0.01, 0.001]), rtol=1e-10)


# ----------------------------------------------------------------------------------------------- critic
def test_critic_jacobian_is_the_derivative_of_the_basis():
    z = np.array([0.3, -1.2, 0.5, 2.0])
    eps = 1e-6
    fd = np.stack([(critic_basis(z + eps * e) - critic_basis(z - eps * e)) / (2 * eps) for e in np.eye(4)], axis=1)
    np.testing.assert_allclose(critic_jacobian(z), fd, atol=1e-9)
    assert critic_basis(z)[:4] == pytest.approx([0.09, -0.36, 0.15, 0.6])  # order of (20)


def test_one_critic_update_reduces_the_hamiltonian_residual_on_a_fixed_sample():
    """The agent's W2 rate on a fixed (zhat, f) is (17)-(18); one small step shrinks |e| by the
    predicted factor 1 - h k5 |sigma|^2 / (|sigma|^2 + 1)^2."""
    _, agent = started_agent()
    rng = np.random.default_rng(4)
    x = agent._X[0].copy()
    x[:4] = rng.normal(size=4) * 0.2
    x[-10:] = rng.normal(size=10)
    y, u = rng.normal(size=3) * 0.2, rng.normal(size=2)
    k5, h = 1.5, 0.01
    d = agent._rhs(x, 0, y, agent.L @ y, u, float(agent._Rw[0] @ (u * u)), (0.0, 0.0, 0.0, 0.0, k5))
    zh, zd, W2 = x[:4], d[:4], x[-10:]
    assert np.all(d[4:-10] == 0)  # observer weights frozen
    sigma = critic_jacobian(zh) @ zd  # E10: sigma = dS2/dz zhat_dot
    cost = zh @ agent._Qz[0] @ zh + 0.01 * u[0] ** 2 + 0.001 * u[1] ** 2
    np.testing.assert_allclose(d[-10:], critic_rate(W2, sigma, cost, k5), rtol=1e-12)
    e0 = critic_residual(W2, sigma, cost)
    e1 = critic_residual(W2 + h * d[-10:], sigma, cost)
    ss = sigma @ sigma
    assert abs(e1) < abs(e0)
    assert e1 == pytest.approx(e0 * (1 - h * k5 * ss / (ss + 1) ** 2), rel=1e-10)


def test_corrected_cost_is_C_QC_and_printed_cost_reads_Q_on_leading_entries():
    _, corrected = started_agent()
    _, printed = started_agent(variant="printed")
    Qy = np.array([[1.0, 0, 0], [0, 1000, -1000], [0, -1000, 1000]])  # (7) with q_vel=1, q_pos=1000
    C = corrected.C
    np.testing.assert_allclose(corrected._Qz[0], C.T @ Qy @ C)
    np.testing.assert_allclose(printed._Qz[0], scipy.linalg.block_diag(Qy, 0.0))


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


def test_decentralised_copies_use_their_own_cost_and_output_their_own_force():
    env = parallel_env("individual_costs", horizon=0.5)
    agent = ADPAgent(mode="decentralised")
    env.reset(seed=0)
    agent.reset(0, EnvConfig.from_env(env))
    p = env.unwrapped.params
    np.testing.assert_allclose(agent._Rw, np.diag(p.R_resolved))  # copy i pays only R_i |f_i|^2
    np.testing.assert_allclose(agent._Qz[:, 1, 1], p.q_pos)  # and its own q_pos_i
    rng = np.random.default_rng(5)
    agent.set_weights(W1=rng.normal(size=(2, 4, 15)), V1=rng.normal(size=(2, 15, 6)) * 0.3, W2=rng.normal(size=(2, 10)))
    u = np.array([0.1, 0.2])
    f = agent._forces(agent._X, u)
    assert f[0] == agent._copy_forces(agent._X[0], u)[0] and f[1] == agent._copy_forces(agent._X[1], u)[1]


# ----------------------------------------------------------------------------------------------- reproduce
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


def test_implied_gain_is_the_linearisation_of_the_force_law():
    """u = -K_hat z to first order: (14) with the pure laws, at a small zhat and zero previous force."""
    from agents.adp import ADPAgent, input_jacobian, value_gradient
    from agents.base import EnvConfig
    from hmrc_env import parallel_env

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


def test_continuous_lqr_solves_the_care_and_matches_the_fast_sampled_gain():
    from hmrc_env import make_params
    from hmrc_env.model import continuous_system, sampled_systems
    from hmrc_env.optimum import dlqr, lq_stages, lqr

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
