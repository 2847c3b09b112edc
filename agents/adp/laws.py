"""The pure laws of the NN-observer ADP agent (Liu & Ge, eqs (12), (15)-(20)), batched over leading axes.

Nothing here holds state: weights and states in, rates, values and gradients out. The equations are
those of docs/adp.md ("The laws"), with the corrections of docs/design.md ("Errata"), E8-E12.

* critic basis (20): ``S2(z)`` = the ``n(n+1)/2`` quadratic monomials ``z_a z_b``, ``a <= b``, so
  ``Gamma(z) = W2' S2(z)`` and ``Gamma_z = dS2/dz' W2`` (19);
* critic law (17): ``W2_dot = -k5 sigma / (sigma' sigma + 1)^2 e`` with the Hamiltonian residual
  ``e = sigma' W2 + c``;
* observer network (12): ``Ghat(xi) = W1 tanh(V1 xi)`` and its input Jacobian (15).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "critic_basis",
    "critic_jacobian",
    "critic_rate",
    "critic_residual",
    "default_observer",
    "input_jacobian",
    "monomial_pairs",
    "observer_nn",
    "pair_tensor",
    "value_gradient",
]


def monomial_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(a, b)``, ``a <= b``, of the monomials ``z_a z_b`` in the order of (20)."""
    return np.triu_indices(n)


def critic_basis(z: np.ndarray) -> np.ndarray:
    """``S2(z)`` of (20): ``[z1^2, z1 z2, ..., z1 zn, z2^2, ..., zn^2]`` (``n(n+1)/2`` entries; batched)."""
    z = np.asarray(z, dtype=float)
    a, b = monomial_pairs(z.shape[-1])
    return z[..., a] * z[..., b]


def critic_jacobian(z: np.ndarray) -> np.ndarray:
    """``dS2/dz``, shape ``(..., p2, n)``: row ``(a, b)`` holds ``z_b`` at column a and ``z_a`` at column b."""
    z = np.asarray(z, dtype=float)
    n = z.shape[-1]
    a, b = monomial_pairs(n)
    J = np.zeros((*z.shape[:-1], a.size, n))
    q = np.arange(a.size)
    J[..., q, a] += z[..., b]
    J[..., q, b] += z[..., a]
    return J


def pair_tensor(n: int) -> np.ndarray:
    """``T`` of shape ``(p2, n, n)`` with ``W2' S2(z) = z' (sum_q W2_q T_q) z`` and every ``T_q`` symmetric."""
    a, b = monomial_pairs(n)
    T = np.zeros((a.size, n, n))
    q = np.arange(a.size)
    T[q, a, b] += 0.5
    T[q, b, a] += 0.5
    return T


def value_gradient(W2: np.ndarray, z: np.ndarray) -> np.ndarray:
    """``Gamma_z = dS2/dz' W2`` of (19) (batched over leading axes)."""
    return np.einsum("...qn,...q->...n", critic_jacobian(z), W2)


def critic_residual(W2: np.ndarray, sigma: np.ndarray, cost: np.ndarray | float) -> np.ndarray:
    """The Hamiltonian residual of (17): ``e = sigma' W2 + c`` (``c = zhat'Q zhat + sum f'Rf``)."""
    return np.einsum("...q,...q->...", sigma, W2) + cost


def critic_rate(W2: np.ndarray, sigma: np.ndarray, cost: np.ndarray | float, k5: float) -> np.ndarray:
    """``W2_dot`` of (17): ``-k5 sigma / (sigma'sigma + 1)^2 e`` (normalised gradient descent on ``e^2/2``)."""
    e = critic_residual(W2, sigma, cost)
    ss = np.einsum("...q,...q->...", sigma, sigma)
    return (-k5 * e / (ss + 1.0) ** 2)[..., None] * sigma


def observer_nn(W1: np.ndarray, V1: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """``Ghat(xi) = W1 tanh(V1 xi)`` of (12) (batched)."""
    return np.einsum("...ip,...p->...i", W1, np.tanh(np.einsum("...pj,...j->...p", V1, xi)))


def input_jacobian(W1: np.ndarray, V1: np.ndarray, xi: np.ndarray, n: int) -> np.ndarray:
    """``dGhat/du = W1 diag(1 - S1 o S1) V1[:, n:]`` of (15), shape ``(..., n, n_u)``; column block i is
    ``dGhat/df_i``."""
    S = np.tanh(np.einsum("...pj,...j->...p", V1, xi))
    return np.einsum("...ip,...pj->...ij", W1, (1.0 - S * S)[..., None] * V1[..., n:])


def default_observer(dim: int, U2: np.ndarray, V2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The printed observer matrices ``A0, L`` (section 5.1), generalised blockwise to any ``dim`` and reference size.

    For ``zhat = [xdot, x, w, w1]`` (blocks of sizes ``dim, dim, k, k``, ``k`` the size of ``U2``): the
    velocity row is ``[-50 I, -500 I, 500 V2, 0]`` (the human modelled as a PD on the reference ``V2 w``),
    the position row ``[I, 0, 0, 0]``, and both references follow the robots' own generator ``U2``;
    ``L = [[10 I, 10 I, 0], 0, 0, 0]``. On the paper's scalars this is exactly the printed::

        A0 = [[-50, -500, 500, 0], [1, 0, 0, 0], [0, 0, -0.8, 0], [0, 0, 0, -0.8]],  L = [[10, 10, 0], 0, 0, 0]

    Returns
    -------
    A0 : (n, n) array, ``n = 2 dim + 2 k``.
    L : (n, 2 dim + k) array.
    """
    U2 = np.atleast_2d(np.asarray(U2, dtype=float))
    V2 = np.atleast_2d(np.asarray(V2, dtype=float)).reshape(dim, -1)
    k = U2.shape[0]
    d, n = dim, 2 * dim + 2 * k
    I = np.eye(d)
    vel, pos, w, w1 = slice(0, d), slice(d, 2 * d), slice(2 * d, 2 * d + k), slice(2 * d + k, n)
    A0 = np.zeros((n, n))
    A0[vel, vel] = -50.0 * I
    A0[vel, pos] = -500.0 * I
    A0[vel, w] = 500.0 * V2
    A0[pos, vel] = I
    A0[w, w] = U2
    A0[w1, w1] = U2
    L = np.zeros((n, 2 * d + k))
    L[vel, 0:d] = 10.0 * I
    L[vel, d : 2 * d] = 10.0 * I
    return A0, L
