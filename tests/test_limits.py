"""The numerical limits (hmrc_env.limits): stiff parameters keep an exact discretisation (the return
equals the dt-free Lyapunov value) or are refused naming their fields; motion beyond float32 and
sizes beyond the memory budget are refused at construction."""

import warnings
from types import SimpleNamespace

import gymnasium
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from hmrc_env import make_params, parallel_env
from hmrc_env.batch import Episodes
from hmrc_env.model import continuous_system, discretize, initial_state, sampled_system
from hmrc_env.rollout import rollout


def zero_force_return(env):
    """Summed cost of a zero-force episode and every reward seen."""
    rewards = []
    policy = SimpleNamespace(
        act=lambda obs: {a: np.zeros(env.params.dim, np.float32) for a in obs},
        observe=lambda t: rewards.append(t.rewards["robot_0"]),
    )
    rollout(env, policy, seed=0)
    return -float(np.sum(rewards)), np.array(rewards)


def lyapunov_value(p):
    """``z0' (X - e^{A'T} X e^{AT}) z0`` with ``A'X + XA = -Q_z``: the exact zero-force cost (A Hurwitz)."""
    cs = continuous_system(p)
    # Solved in balanced coordinates A_b = T^-1 A T (stiff A mixes 1 and Kp/m in one matrix).
    A_b, T = scipy.linalg.matrix_balance(cs.A, permute=False)
    X_b = scipy.linalg.solve_continuous_lyapunov(A_b.T, -(T.T @ cs.Q_z @ T))
    Ti = np.linalg.inv(T)
    X = Ti.T @ X_b @ Ti
    eAT = scipy.linalg.expm(cs.A * p.horizon)
    z0 = initial_state(p)
    return float(z0 @ (X - eAT.T @ X @ eAT) @ z0)


STIFF = [
    ("paper", {"m": 0.015}),
    ("paper", {"m": 0.01}),
    ("paper", {"m": 0.1, "dt": 0.1}),
    ("paper", {"m": 0.001}),  # ||A|| dt = 9e3
    ("paper", {"Kd": 1e4}),
    ("spatial", {"m": 0.01}),
    ("many_robots", {"m": 0.005, "n_robots": 5}),
]


@pytest.mark.parametrize(("scenario", "overrides"), STIFF)
def test_stiff_zero_force_return_equals_the_lyapunov_value(scenario, overrides):
    env = parallel_env(scenario, **overrides)
    J, rewards = zero_force_return(env)
    assert np.all(rewards <= 0.0)
    cs = continuous_system(env.params)
    assert np.abs(cs.A).sum(axis=0).max() * env.params.dt > 30  # past where one expm broke down
    assert J == pytest.approx(lyapunov_value(env.params), rel=1e-9)


# A stiff spring against a slow reference: the Gram's fast-mode entries cancel on the tracking states,
# and float64 cannot resolve a step's cost to 1e-9 (measured against mpmath: 7e-10 and 3e-9 for a
# single step). hmrc_env.limits.check_precision estimates that error and refuses, naming the fields.
TOO_STIFF = [
    ("paper", {"Kp": 1e5, "m": 0.01, "dt": 0.001}),  # ||A|| dt = 1e4, estimate 2.5e-10 (> 1e-9 / 5)
    ("paper", {"Kp": 1e6, "m": 1e-3, "dt": 0.5}),  # ||A|| dt = 5e8, first step off by 3e-9
    ("paper", {"Kp": 1e8, "m": 1e-3, "dt": 0.01}),  # off by 2e-5 (the unrefused env's return)
    ("paper", {"Kp": 1e8, "Kd": 1e-3, "m": 1e-3, "dt": 0.5}),  # ||A|| dt = 5e10 > MAX_NORM_DT
]


@pytest.mark.parametrize(("scenario", "overrides"), TOO_STIFF)
def test_too_stiff_for_exact_costs_is_refused_naming_the_fields(scenario, overrides):
    with pytest.raises(ValueError, match=r"m=.*Kp=.*Kd=.*dt=.*too stiff"):
        parallel_env(scenario, **overrides)


def test_stiff_mass_agrees_across_dt_and_with_an_ode_solve():
    """m = 0.01: the zero-force return at dt = 0.01 equals dt = 1e-3, and one step equals DOP853."""
    J = [zero_force_return(parallel_env("paper", m=0.01, dt=dt))[0] for dt in (0.01, 0.001)]
    assert J[0] == pytest.approx(J[1], rel=1e-9)
    p = make_params("paper", m=0.01)
    cs, s = continuous_system(p), sampled_system(p)
    Qd, Rd, Nd = s.team_cost_matrices(p)
    z0, u = initial_state(p) + np.array([0.3, -0.01, 0.02, 0.0]), np.array([4.0, -2.5])
    n = cs.A.shape[0]

    def rhs(t, x):
        z = x[:n]
        return np.concatenate([cs.A @ z + cs.B @ u, [z @ cs.Q_z @ z + u @ cs.R @ u]])

    sol = scipy.integrate.solve_ivp(rhs, (0, p.dt), np.r_[z0, 0.0], method="DOP853", rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(s.Ad @ z0 + s.Bd @ u, sol.y[:n, -1], rtol=1e-9, atol=1e-13)
    assert z0 @ Qd @ z0 + u @ Rd @ u + 2 * z0 @ Nd @ u == pytest.approx(sol.y[n, -1], rel=1e-9)


def test_the_exact_optimum_is_built_from_exact_matrices():
    """With m = 0.01 (where the printed J/J* of the zero agent was 0.333) the zero-force cost is the
    Lyapunov value and the optimum does better; Kp=1e6, m=1e-3, dt=0.5 no longer gives NaN."""
    from agents.optimum import reference_cost, zero_force_cost

    p = make_params("paper", m=0.01)
    J_zero, J_star = zero_force_cost(p), reference_cost(p)
    assert J_zero == pytest.approx(lyapunov_value(p), rel=1e-9)
    assert 0 < J_star < J_zero
    q = make_params("paper", Kp=1e6, m=1e-3, dt=0.5)
    assert np.isfinite(reference_cost(q)) and 0 < reference_cost(q) <= zero_force_cost(q)


def test_random_forces_never_give_a_positive_reward():
    env = parallel_env("paper", m=0.015, horizon=1.0)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    while env.agents:
        rew = env.step({a: rng.uniform(-150, 150, 1) for a in env.agents})[1]
        assert all(r <= 0.0 for r in rew.values())


def test_discretisation_that_cannot_be_exact_raises_naming_norm_dt():
    with pytest.raises(ValueError, match=r"\|\|A\|\|_1 dt = 800"):
        discretize(np.array([[800.0]]), np.ones((1, 1)), np.eye(1), np.zeros((1, 1)), 1.0, np.ones(1), 1)


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"U1": 100.0}, r"U1=\[\[100.0\]\].*observation bound"),
        ({"U2": 100.0}, r"U2=\[\[100.0\]\].*observation bound"),
        ({"x_start": 1e200}, r"x_start.*1e\+200"),
        ({"V2": 1e-42}, r"w1_0 \(or x_start and V2\)"),
        ({"obs_noise_std": 1e300}, "obs_noise_std="),
        ({"q_pos": 1e305}, "q_pos="),
        ({"m": 1e-300}, "m=1e-300"),
    ],
)
def test_divergent_configurations_are_refused_at_construction(overrides, match):
    with pytest.raises(ValueError, match=match):
        parallel_env("paper", **overrides)
    with pytest.raises(ValueError, match=match):
        Episodes(2, "paper", **overrides)


def test_unstable_human_object_loop_is_refused_naming_kp():
    # A 3-D Kp with a large skew part: its symmetric part is PSD (passive), yet the loop is unstable.
    Kp = [[900.0, 5000.0, 0.0], [-5000.0, 900.0, 0.0], [0.0, 0.0, 900.0]]
    with pytest.raises(ValueError, match=r"Kp=.*human–object loop's fastest growth rate"):
        parallel_env("spatial", Kp=Kp)


def test_growing_but_representable_reference_runs_with_a_warning():
    with pytest.warns(UserWarning, match=r"U1=\[\[0.5\]\].*grows like e\^\(0.5 t\)"):
        env = parallel_env("paper", U1=0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        J, rewards = zero_force_return(env)
    assert np.isfinite(J) and np.all(rewards <= 0)


def test_a_nonfinite_state_during_a_step_names_the_step():
    from hmrc_env.sim import SimulationError

    env = parallel_env("paper", horizon=0.1)
    env.reset(seed=0)
    env.step({a: np.zeros(1, np.float32) for a in env.agents})
    env.simulator.XT[1, 0] = np.inf  # what the construction-time bound exists to prevent
    with pytest.raises(SimulationError, match=r"step 1 of env 0.*Likely cause: m=1"):
        env.step({a: np.zeros(1, np.float32) for a in env.agents})


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda b: parallel_env("paper", n_robots=10**6, memory_budget_gib=b), r"n_robots=1000000.*GiB"),
        (lambda b: Episodes(2**31, "paper", memory_budget_gib=b), r"num_envs=2147483648.*GiB"),
        (lambda b: gymnasium.make_vec("hmrc/HMRC-v0", 2**31, memory_budget_gib=b), r"num_envs=2147483648.*GiB"),
        (lambda b: parallel_env("adaptive_human", horizon=1e7, memory_budget_gib=b), r"horizon/dt=1000000000.*GiB"),
    ],
)
def test_sizes_beyond_the_memory_budget_are_refused_with_the_estimate(make, match):
    with pytest.raises(ValueError, match=match + ".*memory_budget_gib=8"):
        make(8.0)
    with pytest.raises(ValueError, match=r"memory_budget_gib=0\.001"):
        make(0.001)


def test_the_memory_budget_option_raises_the_limit():
    with pytest.raises(ValueError, match="memory_budget_gib"):
        Episodes(4096, "paper", memory_budget_gib=1e-4)
    assert Episodes(4096, "paper", memory_budget_gib=1.0).num_envs == 4096


def test_long_horizons_allocate_nothing_per_step():
    env = parallel_env("noisy", horizon=1e7)  # 1e9 steps: noise is drawn 64 steps at a time
    assert env.simulator._noise.shape == (1, 64, 3)
    env.reset(seed=0)
    env.step({a: np.zeros(1, np.float32) for a in env.agents})


def test_a_state_entry_that_costs_nothing_costs_no_digits():
    """Without a human (Kp = Kd = 0) and forces, x stays at the start: J = q_pos x0^2 int (1 - e^{U2 t})^2,
    whatever the cost-free reference entry w0 = x0 / V1 = -2e5 (the env was 1 % off)."""
    env = parallel_env("paper", Kp=0.0, Kd=0.0, horizon=0.5, V1=-1e-6)
    J, _ = zero_force_return(env)
    p, a, T = env.params, -float(env.params.U2[0, 0]), env.params.horizon
    x0 = float(p.x_start[0])
    exact = p.q_pos * x0**2 * (T + 2 * np.expm1(-a * T) / a - np.expm1(-2 * a * T) / (2 * a))
    assert J == pytest.approx(exact, rel=1e-11, abs=0.0)


def test_a_tiny_robot_reference_gain_costs_no_digits():
    """V2 = -1e-10 gives w1_0 = -2e9, which the velocity cost never sees (3e-9 relative off before)."""
    pytest.importorskip("mpmath")
    from hp_oracle import hp_zero_force_cost

    env = parallel_env("paper", V2=-1e-10, horizon=0.01)
    assert zero_force_return(env)[0] == pytest.approx(hp_zero_force_cost(env.params), rel=1e-10, abs=0.0)
