"""The exact bounds of policies shared by the robots (hmrc_env.shared_policy), by their defining
properties: rollouts in the env give the predicted costs, and no perturbed gain does better."""

import numpy as np
import pytest

from hmrc_env import parallel_env
from hmrc_env.lq import lq_stages, policy_cost, riccati_recursion
from hmrc_env.model import initial_state, sampled_systems
from hmrc_env.optimum import cached_reference
from hmrc_env.scaling import default_force_scale, team_split_force_scale
from hmrc_env.scenarios import make_params
from hmrc_env.shared_policy import best_linear_policy, linear_policy_cost, shared_input, shared_optimum


def _shared_stages(p, s):
    S = shared_input(p, s)
    return [(A, B @ S, Q, S.T @ R @ S, N @ S) for A, B, Q, R, N in lq_stages(sampled_systems(p), p)], S


@pytest.mark.parametrize("scenario", ["paper", "many_robots", "spatial"])
def test_shared_optimum_is_the_rollout_of_its_gains_and_no_perturbation_beats_it(scenario):
    p = make_params(scenario)
    s = default_force_scale(p)
    bound = shared_optimum(p, s)
    stages, _ = _shared_stages(p, s)
    K, _ = riccati_recursion(stages, p.n_steps)
    z0 = initial_state(p)
    assert policy_cost(stages, K, z0, p.n_steps) == pytest.approx(bound.J, rel=1e-10)
    rng = np.random.default_rng(0)
    for _ in range(5):  # time-varying perturbations of the shared gain
        dK = rng.standard_normal(K.shape) * 1e-3 * np.abs(K).max()
        assert policy_cost(stages, K + dK, z0, p.n_steps) > bound.J
    # a restriction of the robots' inputs cannot beat the team optimum, and the stationary gain is no better
    assert bound.J_star <= bound.J * (1 + 1e-12) and bound.J <= bound.J_stationary * (1 + 1e-12)
    # the env itself: every robot applies the shared action a_k = -K_k z_k, in its own scale
    env = parallel_env(scenario, normalize=True)
    env.reset(seed=0)
    for k in range(p.n_steps):
        a = (-(K[k] @ env.simulator.z[0])).astype(np.float32)
        _, _, _, _, info = env.step(dict.fromkeys(env.agents, a))
    assert not info["robot_0"]["force_clipped"]
    assert info["robot_0"]["J"] == pytest.approx(bound.J, rel=1e-5)  # float32 actions


@pytest.mark.parametrize("scenario", ["paper", "many_robots"])
def test_team_split_scales_make_a_shared_action_optimal(scenario):
    p = make_params(scenario)
    s = team_split_force_scale(p)
    np.testing.assert_allclose(s * p.R_resolved, s[0] * p.R_resolved[0])  # s_i R_i the same
    assert shared_optimum(p, s).ratio == pytest.approx(1.0, abs=1e-9)
    assert shared_optimum(p, default_force_scale(p)).ratio > 1.01
    env = parallel_env(scenario, normalize=True, force_scale="team_split")
    np.testing.assert_allclose(env.scaling.force, s)


@pytest.mark.parametrize("agent_obs", ["common", "own"])
def test_linear_policy_cost_is_the_env_rollout(agent_obs):
    p = make_params("many_robots", n_robots=3)
    env = parallel_env("many_robots", n_robots=3, normalize=True, agent_obs=agent_obs)
    n_obs = env.observation_space("robot_0").shape[0]
    rng = np.random.default_rng(1)
    K = np.zeros((1, n_obs))
    K[0, 1] = -0.5  # push toward the target (x in units of the start distance)
    K += 0.02 * rng.standard_normal(K.shape)
    obs, _ = env.reset(seed=0)
    while env.agents:
        acts = {a: (K @ obs[a].astype(float)).astype(np.float32) for a in env.agents}
        assert max(abs(float(v[0])) for v in acts.values()) < 1.0  # no saturation
        obs, _, _, _, info = env.step(acts)
    assert info["robot_0"]["J"] == pytest.approx(linear_policy_cost(p, K, agent_obs=agent_obs), rel=1e-5)


def test_best_linear_policy_is_a_local_minimum_above_the_shared_bound():
    p = make_params("paper")
    J_star = cached_reference(p).J_star
    K, J = best_linear_policy(p, agent_obs="common")
    rng = np.random.default_rng(2)
    for _ in range(6):
        dK = rng.standard_normal(K.shape) * 1e-3 * np.abs(K).max()
        assert linear_policy_cost(p, K + dK) > J
    # a linear policy of y and the forces is one shared policy: it cannot beat the any-policy bound
    assert J >= shared_optimum(p, default_force_scale(p)).J * (1 - 1e-12)
    assert J / J_star < 1.2
