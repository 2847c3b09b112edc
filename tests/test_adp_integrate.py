"""The observer and critic ODE of the ADP agent (agents/adp/integrate.py): the defining properties.

The observer is the linear system ``A0 - L C`` when it does not learn (against scipy's expm), the
critic law descends the Hamiltonian residual, the forces are the input-gradient of Ghat against
finite differences, the shapes are the paper's for any N, and the cost weights are (7)'s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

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
from agents.base import EnvConfig
from hmrc_env import parallel_env

A0_PRINTED = np.array([[-50.0, -500, 500, 0], [1, 0, 0, 0], [0, 0, -0.8, 0], [0, 0, 0, -0.8]])
L_PRINTED = np.array([[10.0, 10, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]])


def started_agent(scenario="paper", **kw):
    """An agent reset on ``scenario`` and given its first observation."""
    env = parallel_env(scenario, **{k: kw.pop(k) for k in list(kw) if k in ("n_robots", "horizon", "dim")})
    agent = ADPAgent(**kw)
    obs, _ = env.reset(seed=0)
    agent.reset(0, EnvConfig.from_env(env))
    agent.act(obs)
    return env, agent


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


def test_forces_are_eq_14_against_finite_differences_of_ghat_and_gamma():
    """f_i = -1/2 R_i^-1 (dGhat/df_i)' Gamma_z, each factor by central differences of (12) and (16)."""
    _, agent = started_agent()
    rng = np.random.default_rng(2)
    W1, V1, W2 = rng.normal(size=(4, 15)), rng.normal(size=(15, 6)) * 0.3, rng.normal(size=10)
    agent.set_weights(W1=W1, V1=V1, W2=W2)
    zhat, u_prev = rng.normal(size=4) * 0.2, rng.normal(size=2)
    x = agent._X[0].copy()
    x[:4] = zhat
    f = agent._dyn.copy_forces(x, u_prev)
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
    np.testing.assert_allclose(
        agent._dyn.copy_forces(x, u_prev), -(Bhat.T @ P @ z) / np.array([0.01, 0.001]), rtol=1e-10
    )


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
    d = agent._dyn.rhs(x, 0, y, agent.L @ y, u, float(agent._dyn.Rw[0] @ (u * u)), (0.0, 0.0, 0.0, 0.0, k5))
    zh, zd, W2 = x[:4], d[:4], x[-10:]
    assert np.all(d[4:-10] == 0)  # observer weights frozen
    sigma = critic_jacobian(zh) @ zd  # E10: sigma = dS2/dz zhat_dot
    cost = zh @ agent._dyn.Qz[0] @ zh + 0.01 * u[0] ** 2 + 0.001 * u[1] ** 2
    expected = critic_rate(W2, sigma, cost, k5)  # a component may be ~0: atol on the rate's scale
    np.testing.assert_allclose(d[-10:], expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())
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
    np.testing.assert_allclose(corrected._dyn.Qz[0], C.T @ Qy @ C)
    np.testing.assert_allclose(printed._dyn.Qz[0], scipy.linalg.block_diag(Qy, 0.0))


def test_decentralised_copies_use_their_own_cost_and_output_their_own_force():
    env = parallel_env("individual_costs", horizon=0.5)
    agent = ADPAgent(mode="decentralised")
    env.reset(seed=0)
    agent.reset(0, EnvConfig.from_env(env))
    p = env.unwrapped.params
    np.testing.assert_allclose(agent._dyn.Rw, np.diag(p.R_resolved))  # copy i pays only R_i |f_i|^2
    np.testing.assert_allclose(agent._dyn.Qz[:, 1, 1], p.q_pos)  # and its own q_pos_i
    rng = np.random.default_rng(5)
    agent.set_weights(W1=rng.normal(size=(2, 4, 15)), V1=rng.normal(size=(2, 15, 6)) * 0.3, W2=rng.normal(size=(2, 10)))
    u = np.array([0.1, 0.2])
    f = agent._dyn.forces(agent._X, u)
    assert f[0] == agent._dyn.copy_forces(agent._X[0], u)[0] and f[1] == agent._dyn.copy_forces(agent._X[1], u)[1]
