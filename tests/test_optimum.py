"""The team optimum is checked by its defining properties, never against another solver:

* its predicted value ``z0' P_0 z0`` equals the summed cost of an env rollout (the env's rewards);
* no perturbed gain does better (priced exactly by forward simulation, batched);
* the stationary solution has a zero Riccati residual, a stable closed loop, and is the limit of
  the finite-horizon recursion.
"""

from __future__ import annotations

import numpy as np
import pytest

from agents.base import EnvConfig
from agents.optimum import OptimumAgent, OutputFeedbackOptimumAgent
from hmrc_env import make_params, model, parallel_env
from hmrc_env.lq import (
    ModelError,
    dare_residual,
    dlqr,
    finite_horizon_lqr,
    lq_stages,
    policy_cost,
    riccati_recursion,
    spectral_radius,
)
from hmrc_env.optimum import reference_cost, zero_force_cost
from train.evaluate import run_episode

CASES = {
    "paper": ("paper", {}),
    "dt=0.001": ("paper", {"dt": 0.001}),
    "dt=0.05": ("paper", {"dt": 0.05}),
    "many_robots N=64": ("many_robots", {"n_robots": 64}),
    "spatial": ("spatial", {}),
    "adaptive_human": ("adaptive_human", {}),
}


def team_cost(costs: np.ndarray) -> float:
    return float(costs[0])  # team scenarios: every robot's return is the team's


def assert_no_perturbation_helps(stages, K: np.ndarray, z0: np.ndarray, J_star: float, rng, n: int = 200) -> None:
    """``n`` random gain perturbations, half constant and half oscillating in time, of relative
    size log-uniform in [1e-4, 0.1], priced in one batched pass: none may beat ``J_star``."""
    T, m, nz = K.shape
    dK = rng.standard_normal((n, m, nz))
    size = np.linalg.norm(K[0]) * 10.0 ** rng.uniform(-4.0, -1.0, n)
    dK *= (size / np.linalg.norm(dK, axis=(1, 2)))[:, None, None]
    wave = np.ones((T, n))  # wave[k, b] scales perturbation b at period k
    half = n // 2
    cycles, phase = rng.uniform(0.5, 20.0, n - half), rng.uniform(0.0, 2 * np.pi, n - half)
    wave[:, half:] = np.cos(2 * np.pi * np.outer(np.arange(T) / T, cycles) + phase)

    with np.errstate(over="ignore", invalid="ignore"):  # a large perturbation may destabilise: J = inf
        J = policy_cost(stages, lambda k: K[k] + wave[k][:, None, None] * dK, np.broadcast_to(z0, (n, nz)), T)
    assert J.shape == (n,)
    assert np.all(J >= J_star * (1 - 1e-12)), f"a perturbed gain did better: min {J.min()!r} < J* {J_star!r}"
    assert J.max() > J_star * (1 + 1e-6)
    # First-order optimality, which random draws alone would hardly detect: along directions D of
    # relative size 1e-3, J(K + D) and J(K - D) rise equally (no slope), to third-order terms.
    D = dK[:20] * (1e-3 * np.linalg.norm(K[0]) / np.linalg.norm(dK[:20], axis=(1, 2)))[:, None, None]
    z = np.broadcast_to(z0, (20, nz))
    J_plus = policy_cost(stages, lambda k: K[k] + wave[k, :20, None, None] * D, z, T)
    J_minus = policy_cost(stages, lambda k: K[k] - wave[k, :20, None, None] * D, z, T)
    assert np.all(np.abs(J_plus - J_minus) < 0.02 * (J_plus + J_minus - 2 * J_star))


@pytest.mark.parametrize("case", list(CASES))
def test_optimum_value_equals_rollout_and_no_perturbation_helps(case: str) -> None:
    scenario, overrides = CASES[case]
    env = parallel_env(scenario, **overrides)
    agent = OptimumAgent()
    costs = run_episode(env, agent, seed=0)["costs"]
    p = env.episode_params
    systems = env.sampled_systems()
    K, P = finite_horizon_lqr(systems, p.n_steps, p)
    z0 = model.initial_state(p)
    J_star = float(z0 @ P[0] @ z0)
    assert K.shape == (p.n_steps, p.n_robots * p.dim, z0.size) and P.shape == (p.n_steps + 1, z0.size, z0.size)
    assert team_cost(costs) == pytest.approx(J_star, rel=1e-9)
    assert agent.diagnostics()["predicted_cost"] == pytest.approx(J_star, rel=1e-12)
    assert reference_cost(p) == pytest.approx(J_star, rel=1e-12)
    stages = lq_stages(systems, p)
    assert policy_cost(stages, K, z0, p.n_steps) == pytest.approx(J_star, rel=1e-10)
    assert_no_perturbation_helps(stages, K, z0, J_star, np.random.default_rng(1))
    # The robots help: the optimum is well below the human alone.
    assert J_star < zero_force_cost(p)


def test_randomized_human_20_seeds() -> None:
    env = parallel_env("randomized_human")
    agent = OptimumAgent()
    rng = np.random.default_rng(2)
    J_stars = []
    for seed in range(20):
        costs = run_episode(env, agent, seed=seed)["costs"]
        p = env.episode_params
        assert p.randomization is None and p is not env.params
        systems = env.sampled_systems()
        K, P = finite_horizon_lqr(systems, p.n_steps, p)
        z0 = model.initial_state(p)
        J_star = float(z0 @ P[0] @ z0)
        assert team_cost(costs) == pytest.approx(J_star, rel=1e-9)
        assert reference_cost(p) == pytest.approx(J_star, rel=1e-12)
        assert_no_perturbation_helps(lq_stages(systems, p), K, z0, J_star, rng)
        J_stars.append(J_star)
    assert len(set(np.round(J_stars, 12))) == 20  # every seed draws its own human


@pytest.mark.parametrize("case", ["paper", "dt=0.001", "dt=0.05", "many_robots N=64", "spatial"])
def test_stationary_solution_verified(case: str) -> None:
    scenario, overrides = CASES[case]
    p = make_params(scenario, **overrides)
    stage = lq_stages(model.sampled_systems(p), p)[0]
    K, P = dlqr(*stage)
    A, B = stage[0], stage[1]
    assert dare_residual(*stage, P) < 1e-12
    assert spectral_radius(A - B @ K) < 1.0
    assert np.allclose(P, P.T) and np.linalg.eigvalsh(P).min() > -1e-12 * np.abs(P).max()
    # A finite horizon costs less from every state: P_stationary - P_0 is positive semidefinite.
    _, Pf = finite_horizon_lqr(model.sampled_systems(p), p.n_steps, p)
    assert np.linalg.eigvalsh(P - Pf[0]).min() > -1e-12 * np.abs(P).max()
    # The stationary gain's exact episode cost is above J*, and the horizon matters little.
    z0 = model.initial_state(p)
    J_stat_policy = policy_cost([stage], K, z0, p.n_steps)
    J_star = float(z0 @ Pf[0] @ z0)
    assert J_star * (1 - 1e-12) <= J_stat_policy < J_star * (1 + 1e-3)


def test_stationary_is_the_limit_of_the_recursion_and_the_value_of_its_gain() -> None:
    p = make_params("paper")
    stage = lq_stages(model.sampled_systems(p), p)[0]
    K, P = dlqr(*stage)
    Kf, Pf = riccati_recursion([stage], 5000)  # 50 s: the slowest closed-loop mode has died out
    assert np.abs(Pf[0] - P).max() < 1e-10 * np.abs(P).max()
    assert np.abs(Kf[0] - K).max() < 1e-8 * np.abs(K).max()
    z0 = model.initial_state(p)
    assert policy_cost([stage], K, z0, 5000) == pytest.approx(z0 @ P @ z0, rel=1e-10)
    # The numbers of the design notes: J* = 0.25559 over the 8 s episode, 0.25561 stationary.
    assert z0 @ P @ z0 == pytest.approx(0.2556088, abs=1e-7)
    assert reference_cost(p) == pytest.approx(0.2555897, abs=1e-7)


def test_stationary_agent_prices_its_own_policy() -> None:
    env = parallel_env("paper", dt=0.05)
    agent = OptimumAgent(horizon="stationary")
    J = team_cost(run_episode(env, agent, seed=0)["costs"])
    J_star = reference_cost(env.episode_params)
    assert J == pytest.approx(agent.diagnostics()["predicted_cost"], rel=1e-9)
    assert J > J_star


def test_noisy_saturation_makes_J_star_a_lower_bound() -> None:
    env = parallel_env("noisy", dt=0.05)
    out = run_episode(env, OptimumAgent(), seed=0)
    J_star = reference_cost(env.episode_params)
    assert out["clipped"] > 0 and out["peak"].max() <= 3.0 + 1e-6
    assert team_cost(out["costs"]) > J_star * 1.01


def test_reference_cost_requires_episode_params() -> None:
    p = make_params("randomized_human")
    with pytest.raises(ValueError, match="episode_params"):
        reference_cost(p)
    with pytest.raises(ValueError, match="episode_params"):
        zero_force_cost(p)
    ep, _ = model.sample_episode(p, np.random.default_rng(0))
    assert 0 < reference_cost(ep) < zero_force_cost(ep)


def test_reference_and_score_are_the_definitions() -> None:
    from hmrc_env.optimum import reference, score

    p = make_params("paper")
    ref = reference(p)
    assert ref.J_star == pytest.approx(reference_cost(p), rel=1e-15)
    assert ref.J_zero == pytest.approx(zero_force_cost(p), rel=1e-15)
    assert ref.J_star_robot is None and ref.kind == "team optimum"
    assert score(ref.J_star, ref) == pytest.approx(1.0) and score(ref.J_zero, ref) == pytest.approx(0.0)
    assert ref.ratio(2 * ref.J_star) == pytest.approx(2.0)
    ind = reference(make_params("individual_costs"))
    assert ind.kind == "Nash equilibrium" and ind.J_star == pytest.approx(ind.J_star_robot.sum(), rel=1e-15)


def test_an_ill_posed_stage_is_a_model_error_not_a_policy_error() -> None:
    n, m = 2, 1
    singular = (np.eye(n), np.zeros((n, m)), np.eye(n), np.zeros((m, m)), np.zeros((n, m)))
    with pytest.raises(ModelError, match="period 1: R \\+ B'PB is singular"):
        riccati_recursion([singular], 2)
    overflowing = (np.eye(n) * 1e200, np.ones((n, m)), np.eye(n) * 1e200, np.eye(m), np.zeros((n, m)))
    # P_2 = Q is finite, period 1's gain is not; the error names the period where it went wrong,
    # whichever the stage order and whether the gains are kept.
    with pytest.raises(ModelError, match="period 1: the gain or value is not finite"):
        riccati_recursion([overflowing], 3)
    good = (0.5 * np.eye(n), np.ones((n, m)), np.eye(n), np.eye(m), np.zeros((n, m)))
    for gains in (True, False):
        with pytest.raises(ModelError, match="period 1: the gain or value is not finite"):
            riccati_recursion([good, overflowing, good], 6, gains=gains)  # P_1 overflows, gain 0 then too
        with pytest.raises(ModelError, match="period 4: the gain or value is not finite"):
            riccati_recursion([good, good, good, overflowing], 6, gains=gains)


# ------------------------------------------------------------------------------ output feedback
def test_output_feedback_does_not_read_the_hidden_reference() -> None:
    """Two envs that differ only in the hidden w0 give identical observations at reset, so the
    output-feedback agent's first forces must be equal; the full-state optimum's are not."""
    first = {}
    for w0 in (0.2, 0.05):
        env = parallel_env("paper", w0=w0)
        obs, _ = env.reset(seed=0)
        cfg = EnvConfig.from_env(env)
        of, full = OutputFeedbackOptimumAgent(), OptimumAgent()
        of.reset(0, cfg, env)
        full.reset(0, cfg, env)
        first[w0] = (of.act(obs)["robot_1"].copy(), full.act(obs)["robot_1"].copy())
    assert np.array_equal(first[0.2][0], first[0.05][0])
    assert not np.allclose(first[0.2][1], first[0.05][1])


@pytest.mark.parametrize("w_init, lo, hi", [("object", 1 - 1e-12, 1 + 1e-9), ("target", 1.1, 1.3)])
def test_output_feedback_estimates_w_and_what_the_prior_costs(w_init: str, lo: float, hi: float) -> None:
    env = parallel_env("paper")
    agent = OutputFeedbackOptimumAgent(w_init=w_init)
    obs, _ = env.reset(seed=0)
    agent.reset(0, EnvConfig.from_env(env), env)
    J = 0.0
    w_err = []
    while env.agents:
        actions = agent.act(obs)
        w_err.append(abs(agent.w_hat[0] - env.simulator.z[0, 2]))
        obs, rewards, *_ = env.step(actions)
        J -= rewards["robot_0"]
    assert max(w_err[1:]) < 1e-6  # one noise-free measurement of the velocity reveals w
    assert lo <= J / reference_cost(env.episode_params) <= hi


def test_output_feedback_on_noisy_is_close_to_the_full_state_optimum() -> None:
    env = parallel_env("noisy", dt=0.05)
    J_full = team_cost(run_episode(env, OptimumAgent(), seed=3)["costs"])
    J_out = team_cost(run_episode(env, OutputFeedbackOptimumAgent(), seed=3)["costs"])
    assert J_full * 0.999 < J_out < J_full * 1.05


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="horizon"):
        OptimumAgent(horizon="forever")
    with pytest.raises(TypeError):
        OptimumAgent(gamma=0.9)
    with pytest.raises(ValueError, match="w_init"):
        OutputFeedbackOptimumAgent(w_init="oracle")
    with pytest.raises(ValueError, match="w_prior_std"):
        OutputFeedbackOptimumAgent(w_prior_std=0.0)
    env = parallel_env("paper")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="privileged"):
        OptimumAgent().reset(0, EnvConfig.from_env(env), None)
    with pytest.raises(ValueError, match="n_steps"):
        riccati_recursion([], 10)


def test_output_feedback_agents_reject_the_state_observation_and_bad_numbers():
    from agents import make_agent
    from train.evaluate import evaluate

    for name in ("optimum_output", "impedance"):
        with pytest.raises(ValueError, match="observation='output'"):
            evaluate(name, "paper", overrides={"observation": "state"}, plot=False)
    assert make_agent("optimum_output", w_prior_std=np.float32(0.2)).w_prior_std == pytest.approx(0.2)
    with pytest.raises(TypeError, match="w_prior_std"):
        make_agent("optimum_output", w_prior_std=True)


# ------------------------------------------------------------------------------ aggregate input
AGGREGATE_CASES = {
    "paper": ("paper", {}, None),
    "many_robots N=8": ("many_robots", {"n_robots": 8}, None),
    "many_robots N=64": ("many_robots", {"n_robots": 64}, None),
    "many_robots N=256, 60 periods": ("many_robots", {"n_robots": 256}, 60),
    "many_robots N=8 dt=0.001": ("many_robots", {"n_robots": 8, "dt": 0.001}, None),
    "spatial N=3": ("spatial", {"n_robots": 3}, None),
    "adaptive_human N=4": ("adaptive_human", {"n_robots": 4, "R": (0.01, 0.004, 0.002, 0.001)}, None),
    "individual_costs (team total)": ("individual_costs", {"n_robots": 3}, None),
}


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


@pytest.mark.parametrize("case", list(AGGREGATE_CASES))
def test_the_aggregate_input_recursion_equals_the_general_one(case: str, monkeypatch) -> None:
    """The recursion in the robots' aggregate input (the model's stages have that structure) gives
    the gains, values and J* of the general m x m recursion, to 1e-12 relative."""
    from hmrc_env import aggregate

    scenario, overrides, steps = AGGREGATE_CASES[case]
    p = make_params(scenario, **overrides)
    stages = lq_stages(model.sampled_systems(p), p)
    steps = steps or p.n_steps
    reduced = aggregate.aggregate_stage(stages[0])
    assert reduced is not None and reduced[0][1].shape == (stages[0][0].shape[0], p.dim)  # the fast path is taken
    K, P = riccati_recursion(stages, steps)
    monkeypatch.setattr(aggregate, "aggregate_stage", lambda stage: None)
    K_gen, P_gen = riccati_recursion(stages, steps)
    z0 = model.initial_state(p)
    assert _rel(K, K_gen) < 1e-12 and _rel(P, P_gen) < 1e-12
    # J* = z0' P_0 z0 cancels up to ~200-fold (z0 is nearly in P_0's null space): at dt = 1e-3 both
    # recursions are 2-3e-12 from a 30-digit evaluation of J*, so J* is compared to the precision
    # that P_0 fixes it.
    assert abs(z0 @ P[0] @ z0 - z0 @ P_gen[0] @ z0) < 1e-12 * (z0 @ z0) * np.linalg.norm(P_gen[0])


def test_stages_without_the_aggregate_structure_take_the_general_path() -> None:
    from hmrc_env import aggregate

    p = make_params("many_robots", n_robots=4)
    A, B, Q, R, N = lq_stages(model.sampled_systems(p), p)[0]
    assert aggregate.aggregate_stage((A, B, Q, R, N)) is not None
    B2 = B.copy()
    B2[0, 2] *= 1 + 1e-12  # robot 2 pushes slightly differently
    R2 = R.copy()
    R2[0, 3] = R2[3, 0] = R[0, 3] * (1 + 1e-9)  # the forces meet the cost other than through their sum
    R3 = R - np.diag(np.diag(R)) + np.diag(np.r_[np.diag(R)[:3], R[0, 1] * 0.5])  # D_4 < 0
    for stage in [(A, B2, Q, R, N), (A, B, Q, R2, N), (A, B, Q, R3, N), (A, B[:, :1], Q, R[:1, :1], N[:, :1])]:
        assert aggregate.aggregate_stage(stage) is None
    # Each robot entering alike is found whatever the width of its block (spatial: 3 columns).
    ps = make_params("spatial", n_robots=4)
    stage = lq_stages(model.sampled_systems(ps), ps)[0]
    (_, b, _, R_v, _), L = aggregate.aggregate_stage(stage)
    assert b.shape == (stage[0].shape[0], 3) and R_v.shape == (3, 3) and L.shape == (12, 3)
    assert np.allclose(L.reshape(4, 3, 3).sum(axis=0), np.eye(3), rtol=0, atol=1e-14)  # the split sums to v


def test_the_values_without_gains_are_the_values_with_them() -> None:
    """``gains=False`` (what ``reference_cost`` uses) skips only the gain array: the same P, bit for
    bit, on time-varying stages (the stage changes between runs of periods)."""
    p = make_params("adaptive_human", dt=0.02)
    stages = lq_stages(model.sampled_systems(p), p)
    K, P = riccati_recursion(stages, p.n_steps)
    K_none, P_only = riccati_recursion(stages, p.n_steps, gains=False)
    assert K_none is None and K.shape[0] == p.n_steps and len({id(st) for st in stages}) > 1
    assert np.array_equal(P, P_only)
    z0 = model.initial_state(p)
    assert reference_cost(p) == float(z0 @ P[0] @ z0)
