"""The optimum of an estimated human: the stationary team LQR or Nash gain of its sampled model.

The reference states (``xd`` of the human, ``w1`` of the robots) are exogenous: they evolve on
their own (``z2+ = A22 z2``) and no force reaches them. With ``z = [z1; z2]``, ``z1 = [xdot, x]``,
the stationary team LQR splits exactly into the Riccati equation of the controllable part and one
linear (Stein) equation for the coupling block of the value matrix::

    P11 = DARE(A11, B1, Q11, R, N1),   K1 = S^-1 (B1' P11 A11 + N1'),   S = R + B1' P11 B1
    P12 - Acl' P12 A22 = Q12 - K1' N2' + Acl' P11 A12,                  Acl = A11 - B1 K1
    K2 = S^-1 (B1' P11 A12 + B1' P12 A22 + N2')

``P11`` comes from :func:`hmrc_env.lq.dlqr` (Hewer's iteration, verified by its Riccati
residual and closed-loop stability), warm-started from the previous gain. This costs a few
``2 dim``-sized Lyapunov solves instead of ones of the full state, and it never meets the
uncontrollable modes that mislead generic DARE solvers. The full gain is the stationary optimum
``K = [K1, K2]`` of :func:`hmrc_env.lq.dlqr` (the tests compare the two).
"""

from __future__ import annotations

import numpy as np

from hmrc_env.lq import dlqr, spectral_radius

__all__ = ["exogenous_dlqr"]


def exogenous_dlqr(
    A: np.ndarray,
    B: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    N: np.ndarray,
    n_c: int,
    K1_0: np.ndarray | None = None,
) -> np.ndarray:
    """Stationary LQR gain ``K (m, n)`` of ``(A, B, Q, R, N)`` whose states ``n_c:`` are exogenous.

    Requires ``A[n_c:, :n_c] = 0`` and ``B[n_c:] = 0`` and a Schur-stable ``A22``. ``K1_0`` is a
    stabilising gain of the controllable part to start Hewer's iteration from (default: zero when
    ``A11`` is stable). Raises ``RuntimeError`` or ``ValueError`` if the problem cannot be solved
    or the closed loop is not stable.
    """
    if np.any(A[n_c:, :n_c]) or np.any(B[n_c:]):
        raise ValueError("exogenous_dlqr: the states after n_c must be unreachable by the input and the rest")
    A11, A12, A22 = A[:n_c, :n_c], A[:n_c, n_c:], A[n_c:, n_c:]
    B1, N1, N2 = B[:n_c], N[:n_c], N[n_c:]
    if spectral_radius(A22) >= 1.0:
        raise RuntimeError(f"exogenous_dlqr: the exogenous states are not stable (radius {spectral_radius(A22):.6g})")
    if K1_0 is not None and spectral_radius(A11 - B1 @ K1_0) >= 1.0:
        K1_0 = None
    K1, P11 = dlqr(A11, B1, Q[:n_c, :n_c], R, N1, K0=K1_0)
    Acl = A11 - B1 @ K1
    rhs = Q[:n_c, n_c:] - K1.T @ N2.T + Acl.T @ P11 @ A12
    n2 = A22.shape[0]
    # vec(Acl' X A22) = (A22' kron Acl') vec(X), column-major vec
    lhs = np.eye(n_c * n2) - np.kron(A22.T, Acl.T)
    P12 = np.linalg.solve(lhs, rhs.reshape(-1, order="F")).reshape((n_c, n2), order="F")
    S = R + B1.T @ P11 @ B1
    K2 = np.linalg.solve(S, B1.T @ P11 @ A12 + B1.T @ P12 @ A22 + N2.T)
    return np.hstack([K1, K2])
