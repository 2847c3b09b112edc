"""The pure laws of the ADP agent (agents/adp/laws.py) against finite differences and the order of (20)."""

from __future__ import annotations

import numpy as np
import pytest

from agents.adp import critic_basis, critic_jacobian, input_jacobian, observer_nn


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


def test_critic_jacobian_is_the_derivative_of_the_basis():
    z = np.array([0.3, -1.2, 0.5, 2.0])
    eps = 1e-6
    fd = np.stack([(critic_basis(z + eps * e) - critic_basis(z - eps * e)) / (2 * eps) for e in np.eye(4)], axis=1)
    np.testing.assert_allclose(critic_jacobian(z), fd, atol=1e-9)
    assert critic_basis(z)[:4] == pytest.approx([0.09, -0.36, 0.15, 0.6])  # order of (20)
