"""Exact reduction of HMRC's LQ problems to the robots' aggregate input (private to the solvers).

Every robot pushes the object through the same input matrix (``B_i = e_vel / m`` in
:mod:`hmrc_env.model`), so the sampled input matrix and cross weight are ``Bd = 1' ⊗ b`` and
``Nd = 1' ⊗ c``, and the input weight is "block diagonal plus rank d"::

    Rd = 1 1' ⊗ W + blockdiag(D_1, ..., D_N)     (W = b_v' G_vv b_v, D_j = dt R_j I)

because the forces meet the state cost only through their sum ``v = sum_j f_j``. A stage with this
structure is solved in the aggregate input ``v`` (``d`` entries instead of ``N d``):

* team problem: for a given ``v`` the cheapest split minimises ``sum_j f_j' D_j f_j`` subject to
  ``sum_j f_j = v``, giving ``f_j = L_j v`` with ``L_j = D_j^-1 S^-1``, ``S = sum_j D_j^-1``, at the
  cost ``v' S^-1 v``. So the stage is the LQ stage ``(A, b, Q, S^-1 + W, c)`` in ``v``, with the
  same value matrices ``P_k`` and the gains ``K_j = L_j K_v`` (the matrix inversion lemma applied to
  ``R + B'PB``, written as a reduced problem);
* game: robot i's first-order condition is ``C_i V + E_i K_i = g_i`` (``V = sum_j K_j``,
  ``C_i = W_i + b'P_i b``, ``E_i = D^(i)_i``, ``g_i = b'P_i A + c_i'``), so
  ``(I + sum_i E_i^-1 C_i) V = sum_i E_i^-1 g_i`` (d x d) and ``K_i = E_i^-1 (g_i - C_i V)``.

Each period then costs O(n^3 + N n^2) (team) or O(N n^3) (game) instead of O((N d)^3). The
structure is detected in the numbers, never assumed: equal blocks must agree to a few rounding
errors, and the ``D`` blocks must be positive definite; otherwise the callers use the general
solve. The solvers and their equations are in :mod:`hmrc_env.optimum`.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg.lapack import dgesv

#: Equal blocks may differ by this many rounding errors of their size (BLAS may sum in any order).
_ULPS = 8.0


def _swap(M: np.ndarray) -> np.ndarray:
    return np.swapaxes(M, -1, -2)


def _close(X: np.ndarray, ref: np.ndarray) -> bool:
    """``X`` equals ``ref`` (broadcast) to ``_ULPS`` rounding errors of their largest entry."""
    scale = max(float(np.abs(X).max(initial=0.0)), float(np.abs(ref).max(initial=0.0)))
    return float(np.abs(X - ref).max(initial=0.0)) <= _ULPS * np.finfo(float).eps * scale


def _common_block(X: np.ndarray, g: int, d: int) -> np.ndarray | None:
    """The block ``x`` if ``X (..., g d) = 1' ⊗ x`` (g equal column blocks of width d), else None."""
    Xb = X.reshape(*X.shape[:-1], g, d)
    return Xb[..., 0, :] if _close(Xb, Xb[..., :1, :]) else None


def _split_weight(R: np.ndarray, g: int, d: int) -> tuple[np.ndarray, np.ndarray] | None:
    """``(W, D)`` if ``R (g d, g d) = 1 1' ⊗ W + blockdiag(D_1..D_g)``, else None (``D`` is (g, d, d)).

    The off-diagonal blocks must equal ``W`` to ``_ULPS`` rounding errors of their size; entries of
    ``D`` that small are rounding errors of ``R_jj - W`` and are set to zero.
    """
    Rb = R.reshape(g, d, g, d)
    W = Rb[0, :, 1, :]
    diag = np.arange(g)
    off = Rb - W[None, :, None, :]
    off[diag, :, diag, :] = 0.0
    size = np.abs(Rb)
    size[diag, :, diag, :] = 0.0
    tol = _ULPS * np.finfo(float).eps * float(size.max())
    if float(np.abs(off).max()) > tol:
        return None
    D = np.einsum("iaib->iab", Rb) - W
    D[np.abs(D) <= tol] = 0.0
    return W, D


def _is_pd(D: np.ndarray) -> bool:
    try:
        np.linalg.cholesky(D)
    except np.linalg.LinAlgError:
        return False
    return True


def aggregate_stage(stage: tuple) -> tuple[tuple, np.ndarray] | None:
    """The stage in the aggregate input and the split ``L (g d, d)`` (``K = L K_v``: ``K_j = L_j K_v``), or None.

    ``stage = (A, B, Q, R, N)`` with ``m`` inputs; tries every group width ``d`` dividing ``m``
    with at least two groups, narrowest first. Returns ``((A, b, Q, S^-1 + W, c), L)``.
    """
    A, B, Q, R, N = stage
    m = B.shape[1]
    for d in range(1, m // 2 + 1):
        if m % d:
            continue
        g = m // d
        b = _common_block(B, g, d)
        c = None if b is None else _common_block(N, g, d)
        split = None if c is None else _split_weight(R, g, d)
        if split is None or not _is_pd(split[1]):
            continue
        W, D = split
        Dinv = np.linalg.inv(D)
        S_inv = np.linalg.inv(Dinv.sum(axis=0))
        R_v = S_inv + W
        return (A, b, Q, 0.5 * (R_v + R_v.T), c), (Dinv @ S_inv).reshape(m, d)
    return None


def game_structure(stage: tuple) -> tuple | None:
    """The aggregate form ``(A, b, Qs, W, c, E, E_inv, D)`` of a game stage, or None.

    ``stage = (A, B, Qs, Rs, Ns, owner)`` as from ``game_stages``, with ``owner`` giving each input
    entry's robot (robots of equal width, contiguous). ``W (g, d, d)``: the common block of each
    robot's ``R_i``; ``c (g, n, d)``: each robot's cross block; ``E (g, d, d)``: each robot's weight
    on its own force (``E_inv`` its inverse); ``D``: every robot's weights on every robot's force
    ``(g, g, d, d)``, or None when each robot is charged only its own force.
    """
    A, B, Qs, Rs, Ns, owner = stage
    m = B.shape[1]
    g = int(owner.max()) + 1 if owner.size else 0
    if g < 2 or m % g or not np.array_equal(owner, np.repeat(np.arange(g), m // g)):
        return None
    d = m // g
    b = _common_block(B, g, d)
    c = None if b is None else _common_block(Ns, g, d)
    if c is None:
        return None
    W = np.empty((g, d, d))
    D = np.empty((g, g, d, d))
    for i in range(g):  # one robot at a time: a (g d)^2 temporary, not (g d)^3
        split = _split_weight(Rs[i], g, d)
        if split is None:
            return None
        W[i], D[i] = split
    E = D[np.arange(g), np.arange(g)]
    if not _is_pd(E):
        return None
    others = D.copy()
    others[np.arange(g), np.arange(g)] = 0.0
    return A, b, Qs, W, c, E, np.linalg.inv(E), (D if others.any() else None)


def nash_period(gs: tuple, P_next: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One backward period of the feedback Nash recursion in aggregate form: ``(K (m, n), P (g, n, n))``.

    The same equations as ``optimum._nash_gain`` and ``optimum._stage_values``, with
    ``K_i = E_i^-1 (g_i - C_i V)`` and ``K' R_i K = V' W_i V + sum_j K_j' D^(i)_j K_j``.
    """
    A, b, Qs, W, c, E, E_inv, D = gs
    g, d = E_inv.shape[:2]
    n = A.shape[0]
    bP = b.T @ P_next  # (g, d, n)
    EC = E_inv @ (W + bP @ b)
    EG = E_inv @ (bP @ A + _swap(c))
    _, _, V, info = dgesv(np.eye(d) + EC.sum(axis=0), EG.sum(axis=0))  # the aggregate gain (d, n)
    if info != 0:  # as np.linalg.solve in the general path
        raise np.linalg.LinAlgError(f"the aggregate Nash conditions are singular (LAPACK gesv info {info})")
    Kb = EG - EC @ V  # robot i's gain (g, d, n)
    if D is None:  # each robot pays only its own force: K' R_i K = V'W_i V + K_i' E_i K_i
        KRK = _swap(Kb) @ E @ Kb
    else:
        outer = np.einsum("jan,jbm->jabnm", Kb, Kb).reshape(g * d * d, n * n)
        KRK = (D.reshape(g, g * d * d) @ outer).reshape(g, n, n)
    Acl = A - b @ V
    cV = c @ V
    P = Qs - cV - _swap(cV) + V.T @ W @ V + KRK + Acl.T @ P_next @ Acl
    return Kb.reshape(g * d, n), 0.5 * (P + _swap(P))
