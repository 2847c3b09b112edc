"""The model by its defining properties: printed matrices, exact sampling, exact cost integrals."""

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from hmrc_env import make_params
from hmrc_env.model import continuous_system, initial_state, sampled_system, sampled_systems


def test_paper_matrices():
    printed = continuous_system(make_params("paper_printed"))
    np.testing.assert_allclose(printed.A, [[-60, -900, 852, 0], [1, 0, 0, 0], [0, 0, -1, 0], [0, 0, 0, -0.8]])
    phys = continuous_system(make_params("paper"))
    assert phys.A[0, 2] == pytest.approx(900 * 1 + 60 * 1 * -1)  # (Kp V1 + Kd V1 U1) / m = 840, erratum E2
    np.testing.assert_allclose(phys.C, [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1]])
    np.testing.assert_allclose(phys.B_i[1], [[1], [0], [0], [0]])
    # Q of (7) on y = [xdot, x, w1] with errata E4: q_vel on xdot, q_pos on x - V2 w1
    np.testing.assert_allclose(phys.Q_y, [[1, 0, 0], [0, 1000, -1000], [0, -1000, 1000]])
    np.testing.assert_allclose(phys.C.T @ phys.Q_y @ phys.C, phys.Q_z)


def test_mass_divides_only_the_acceleration_row():
    cs = continuous_system(make_params("paper", m=2.0))
    assert cs.A[1, 0] == 1.0 and cs.A[0, 1] == -450.0 and cs.B[0, 0] == 0.5


@pytest.mark.parametrize(
    ("scenario", "dt"), [("paper", 0.01), ("paper", 0.05), ("spatial", 0.02), ("many_robots", 0.01)]
)
def test_zoh_and_cost_integral_match_fine_quadrature(scenario, dt):
    """Ad, Bd and z'Qd z + 2 z'Nd u + u'Rd u equal an ODE solve of the trajectory and its cost."""
    p = make_params(scenario, dt=dt)
    cs = continuous_system(p)
    s = sampled_system(p)
    Qd, Rd, Nd = s.team_cost_matrices(p)
    rng = np.random.default_rng(0)
    z0 = initial_state(p) + 0.05 * rng.standard_normal(cs.A.shape[0])
    u = rng.uniform(-5, 5, cs.B.shape[1])
    n = cs.A.shape[0]

    def rhs(t, x):
        z = x[:n]
        return np.concatenate([cs.A @ z + cs.B @ u, [z @ cs.Q_z @ z + u @ cs.R @ u]])

    sol = scipy.integrate.solve_ivp(rhs, (0, dt), np.concatenate([z0, [0.0]]), method="DOP853", rtol=1e-12, atol=1e-15)
    z1, cost = sol.y[:n, -1], sol.y[n, -1]
    np.testing.assert_allclose(s.Ad @ z0 + s.Bd @ u, z1, rtol=1e-9, atol=1e-13)
    np.testing.assert_allclose(s.Ad, scipy.linalg.expm(cs.A * dt), rtol=1e-12, atol=1e-14)
    assert z0 @ Qd @ z0 + u @ Rd @ u + 2 * z0 @ Nd @ u == pytest.approx(cost, rel=1e-9)


def test_individual_cost_matrices_sum_to_the_team_cost():
    p = make_params("individual_costs", n_robots=3)
    s = sampled_system(p)
    parts = [s.robot_cost_matrices(p, i) for i in range(3)]
    team = s.team_cost_matrices(p)
    for j in range(3):
        np.testing.assert_allclose(sum(m[j] for m in parts), team[j], rtol=1e-12, atol=1e-15)


def test_time_varying_human_follows_its_profile():
    p = make_params("adaptive_human")
    systems = sampled_systems(p)
    assert len(systems) == p.n_steps
    kp, _ = p.human_profile.scales(np.arange(p.n_steps) * p.dt)
    np.testing.assert_allclose([-s.A[0, 1] for s in systems], 900 * kp)
    assert len({id(s) for s in systems}) < p.n_steps  # flat segments share one discretisation
