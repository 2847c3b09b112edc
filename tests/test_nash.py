"""The Nash equilibrium is checked by its definition: no robot gains by a unilateral change."""

from __future__ import annotations

import numpy as np
import pytest

from agents.nash import NashAgent
from hmrc_env import make_params, model, parallel_env
from hmrc_env.lq import (
    best_response,
    coupled_riccati_residual,
    finite_horizon_lqr,
    finite_horizon_nash,
    game_stages,
    lq_stages,
    policy_cost,
    spectral_radius,
    stationary_nash,
)
from hmrc_env.optimum import nash_costs, reference_cost
from train.evaluate import run_episode

GAMES = {
    "individual_costs": ("individual_costs", {}),
    "individual N=4 dt=0.05": ("individual_costs", {"n_robots": 4, "dt": 0.05}),
    "individual spatial": ("individual_costs", {"dim": 3, "Kp": 900.0, "Kd": 60.0, "x_start": (0.2, -0.1, 0.1)}),
    "individual adaptive human": (
        "adaptive_human",
        {"cost": "individual", "q_pos": (1000.0, 500.0), "q_vel": (1.0, 2.0), "dt": 0.05},
    ),
}


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


@pytest.mark.parametrize("game", list(GAMES))
def test_finite_horizon_best_response_is_the_equilibrium(game: str) -> None:
    p = make_params(GAMES[game][0], **GAMES[game][1])
    systems = model.sampled_systems(p)
    K, _ = finite_horizon_nash(systems, p.n_steps, p)
    stages = game_stages(systems, p)
    d = p.dim
    for i in range(p.n_robots):
        K_i = K[:, i * d : (i + 1) * d]
        assert rel_err(best_response(stages, K, i, d), K_i) < 1e-8


@pytest.mark.parametrize("game", ["individual_costs", "individual N=4 dt=0.05", "individual spatial"])
def test_stationary_equilibrium_verified(game: str) -> None:
    p = make_params(GAMES[game][0], **GAMES[game][1])
    system = model.sampled_system(p)
    K, P = stationary_nash(system, p)
    (stage,) = game_stages([system], p)
    assert coupled_riccati_residual(stage, K, P) < 1e-10
    assert spectral_radius(system.Ad - system.Bd @ K) < 1.0
    d = p.dim
    for i in range(p.n_robots):
        assert rel_err(best_response([stage], K, i, d), K[i * d : (i + 1) * d]) < 1e-8
    # The finite-horizon recursion run long converges to it.
    K_long, P_long = finite_horizon_nash([system], 4000 if p.dt < 0.05 else 800, p)
    assert rel_err(K_long[0], K) < 1e-7 and rel_err(P_long[0], P) < 1e-7


def test_no_unilateral_deviation_helps() -> None:
    """Robot i's own cost, priced exactly, never drops when only its gain is perturbed."""
    p = make_params("individual_costs", n_robots=3, dt=0.05)
    systems = model.sampled_systems(p)
    K, P = finite_horizon_nash(systems, p.n_steps, p)
    z0 = model.initial_state(p)
    rng = np.random.default_rng(0)
    n = 100
    for i in range(p.n_robots):
        own = lq_stages(systems, p, robot=i)
        J_i = float(z0 @ P[0, i] @ z0)
        assert policy_cost(own, K, z0, p.n_steps) == pytest.approx(J_i, rel=1e-10)
        dK = np.zeros((n, *K.shape[1:]))
        dK[:, i] = rng.standard_normal((n, K.shape[2])) * np.abs(K[0, i]).max() * 10.0 ** rng.uniform(-4, -1, (n, 1))
        J = policy_cost(own, lambda k, dK=dK: K[k] + dK, np.broadcast_to(z0, (n, z0.size)), p.n_steps)
        assert np.all(J >= J_i * (1 - 1e-12))
    # ... but a cooperative policy beats the equilibrium on the summed cost (Nash is not Pareto).
    assert reference_cost(p.replace(cost="team", q_pos=float(np.sum(p.q_pos)), q_vel=float(np.sum(p.q_vel)))) < (
        np.einsum("i,rij,j->", z0, P[0], z0)
    )


def test_team_game_equilibrium_is_the_team_optimum() -> None:
    p = make_params("paper")
    systems = model.sampled_systems(p)
    K_nash, P_nash = finite_horizon_nash(systems, p.n_steps, p)
    K_team, P_team = finite_horizon_lqr(systems, p.n_steps, p)
    assert rel_err(K_nash, K_team) < 1e-10
    assert rel_err(P_nash[:, 0], P_team) < 1e-10 and rel_err(P_nash[:, 1], P_team) < 1e-10


def test_nash_agent_rollout_equals_predicted_costs() -> None:
    env = parallel_env("individual_costs")
    agent = NashAgent()
    costs = run_episode(env, agent, seed=0)["costs"]
    predicted = nash_costs(env.episode_params)
    assert np.allclose(agent.diagnostics()["predicted_costs"], predicted, rtol=1e-12)
    # float32 actions: the error is first order in the rounding for a general-sum game (not
    # second order as at a team optimum), about 1e-9 here.
    assert np.allclose(costs, predicted, rtol=1e-8, atol=0)
    assert reference_cost(env.episode_params) == pytest.approx(predicted.sum(), rel=1e-12)
    # The robot with the larger position weight pays more.
    assert predicted[0] > predicted[1]


def test_stationary_nash_agent_runs_its_policy() -> None:
    env = parallel_env("individual_costs", dt=0.05)
    agent = NashAgent(horizon="stationary")
    costs = run_episode(env, agent, seed=0)["costs"]
    p = env.episode_params
    K, _ = stationary_nash(model.sampled_system(p), p)
    z0 = model.initial_state(p)
    for i in range(p.n_robots):
        own = lq_stages(model.sampled_systems(p), p, robot=i)
        assert costs[i] == pytest.approx(policy_cost(own, K, z0, p.n_steps), rel=1e-6)


def test_bad_arguments() -> None:
    with pytest.raises(TypeError):
        NashAgent(players=3)
    with pytest.raises(ValueError, match="horizon"):
        NashAgent(horizon="eventually")
    with pytest.raises(ValueError, match="episode_params"):
        nash_costs(make_params("randomized_human", cost="individual", q_pos=(1.0, 2.0), q_vel=(1.0, 1.0)))


AGGREGATE_GAMES = {
    **GAMES,
    "individual N=8": ("individual_costs", {"n_robots": 8}),
    "individual N=64, 40 periods": ("individual_costs", {"n_robots": 64, "n_steps_override": 40}),
    "team game N=4 (every robot charged every force)": ("many_robots", {"n_robots": 4}),
}


@pytest.mark.parametrize("game", list(AGGREGATE_GAMES))
def test_the_aggregate_nash_recursion_equals_the_general_one(game: str, monkeypatch) -> None:
    """The Nash recursion in the robots' aggregate input gives the stacked solve's gains and values
    to 1e-12 relative (team games exercise the branch where every robot pays every force)."""
    from hmrc_env import aggregate

    scenario, overrides = AGGREGATE_GAMES[game]
    overrides = dict(overrides)
    p = make_params(scenario, **{k: v for k, v in overrides.items() if k != "n_steps_override"})
    steps = overrides.get("n_steps_override", p.n_steps)
    systems = model.sampled_systems(p)
    gs = aggregate.game_structure(game_stages(systems, p)[0])
    assert gs is not None and (gs.D is None) == (p.cost == "individual")  # the fast path is taken
    K, P = finite_horizon_nash(systems, steps, p)
    monkeypatch.setattr(aggregate, "game_structure", lambda stage: None)
    K_gen, P_gen = finite_horizon_nash(systems, steps, p)
    assert np.linalg.norm(K - K_gen) < 1e-12 * np.linalg.norm(K_gen)
    for i in range(p.n_robots):
        assert np.linalg.norm(P[:, i] - P_gen[:, i]) < 1e-12 * np.linalg.norm(P_gen[:, i])


def test_the_aggregate_nash_recursion_with_a_full_own_force_weight(monkeypatch) -> None:
    """Where a robot's weight on its own force is not diagonal (HMRC's never is), the aggregate
    recursion takes its matrix products instead of row scalings and still gives the stacked
    solve's gains and values, and the gains are still best responses."""
    from hmrc_env import aggregate, lq

    p = make_params("spatial", cost="individual", n_robots=3, q_pos=(1000.0, 700.0, 500.0), q_vel=(1.0, 1.5, 2.0))
    systems = model.sampled_systems(p)
    (A, B, Qs, Rs, Ns, owner), d = game_stages(systems, p)[0], p.dim
    Rs = Rs.copy()
    for i in range(p.n_robots):  # a symmetric, positive definite coupling of robot i's own force components
        own = slice(i * d, (i + 1) * d)
        Rs[i, own, own] += 0.3 * Rs[i, 0, 0] * (np.ones((d, d)) - np.eye(d)) / d
    stages = [(A, B, Qs, Rs, Ns, owner)]
    gs = aggregate.game_structure(stages[0])
    assert gs is not None and gs.E.shape == (p.n_robots, d, d) and gs.D is None  # the full-E path is taken
    monkeypatch.setattr(lq, "game_stages", lambda systems, params: stages)
    steps = 200
    K, P = finite_horizon_nash(systems, steps, p)
    for i in range(p.n_robots):
        assert rel_err(best_response(stages, K, i, d), K[:, i * d : (i + 1) * d]) < 1e-8
    monkeypatch.setattr(aggregate, "game_structure", lambda stage: None)
    K_gen, P_gen = finite_horizon_nash(systems, steps, p)
    assert np.linalg.norm(K - K_gen) < 1e-12 * np.linalg.norm(K_gen)
    for i in range(p.n_robots):
        assert np.linalg.norm(P[:, i] - P_gen[:, i]) < 1e-12 * np.linalg.norm(P_gen[:, i])
