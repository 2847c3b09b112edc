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
solve. The solvers and their equations are in :mod:`hmrc_env.lq`.
"""

from __future__ import annotations

from typing import NamedTuple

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


class GameStructure(NamedTuple):
    """A game stage in aggregate form (see :func:`game_structure`); ``g`` robots of ``d`` inputs."""

    A: np.ndarray  # (n, n)
    b: np.ndarray  # (n, d): every robot's input column block
    Qs: np.ndarray  # (g, n, n): each robot's state weight
    W: np.ndarray  # (g, d, d): the common block of each robot's input weight R_i
    c: np.ndarray  # (g, n, d): each robot's cross block
    E: np.ndarray  # (g, d, d): each robot's weight on its own force beyond W; (g, d, 1): its diagonal
    E_inv: np.ndarray  # E^-1, in the same form as E
    D: np.ndarray | None  # (g, g, d, d): every robot's weights on every force; None: only its own


def game_structure(stage: tuple) -> GameStructure | None:
    """The aggregate form of a game stage, or None.

    ``stage = (A, B, Qs, Rs, Ns, owner)`` as from ``game_stages``, with ``owner`` giving each input
    entry's robot (robots of equal width, contiguous). ``E`` and ``E^-1`` are kept as their diagonals
    when every ``E_i`` is diagonal (HMRC's ``dt R_i I``), so that ``E X`` is a row scaling, equal bit
    for bit to the product; ``D`` is None when each robot is charged only its own force.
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
    E_inv = np.linalg.inv(E)
    off = ~np.eye(d, dtype=bool)
    if not (E[:, off].any() or E_inv[:, off].any()):  # every E_i diagonal: keep the diagonals
        E, E_inv = (np.einsum("iaa->ia", M)[..., None].copy() for M in (E, E_inv))
    return GameStructure(A, b, Qs, W, np.ascontiguousarray(c), E, E_inv, D if others.any() else None)


def nash_run(gs: GameStructure, P: np.ndarray, K: np.ndarray, hi: int, lo: int) -> None:
    """Periods ``hi, ..., lo`` of the feedback Nash recursion in aggregate form, one stage: writes
    ``P[lo : hi + 1]`` (``(g, n, n)`` each) from ``P[hi + 1]`` and the gains ``K[lo : hi + 1]``.

    The same equations as ``optimum._nash_gain`` and ``optimum._stage_values``, with
    ``K_i = E_i^-1 (g_i - C_i V)`` and ``K' R_i K = V' W_i V + sum_j K_j' D^(i)_j K_j``. Every
    product with a matrix common to the robots (``b, A, V, A - bV``) is one BLAS call for all of
    them: the robots' matrices are stacked as rows (``(g n, n)``) or side by side (``(n, g n)``),
    using the symmetry of ``P_i`` (``b'P_i = (P_i b)'``, ``(A - bV)' P_i = (P_i (A - bV))'``). So a
    period is some thirty numpy calls whatever ``g``, and O(g n^3) arithmetic.
    """
    A, b, Qs, W, c, E, E_inv, D = gs
    g, d = W.shape[:2]
    n = A.shape[0]
    bT, cT, I_d = b.T, c.transpose(0, 2, 1), np.eye(d)
    scale = np.multiply if E.shape[-1] == 1 else np.matmul  # E X: a row scaling where E is diagonal
    # Products over d = 1 inner entries are outer products: the same numbers, without a BLAS call per robot.
    prod = np.multiply if d == 1 else np.matmul
    c_rows = c.reshape(g * n, d)
    P_next = P[hi + 1]
    for k in range(hi, lo - 1, -1):
        side = P_next.transpose(1, 0, 2).reshape(n, g * n)  # [P_1 ... P_g]
        bP = bT.dot(side).reshape(d, g, n).transpose(1, 0, 2)  # b'P_i (g, d, n)
        EC = scale(E_inv, W + bP @ b)  # E_i^-1 C_i
        EG = scale(E_inv, bP @ A + cT)  # E_i^-1 g_i
        _, _, V, info = dgesv(I_d + np.add.reduce(EC, 0), np.add.reduce(EG, 0))  # the aggregate gain (d, n)
        if info != 0:  # as np.linalg.solve in the general path
            raise np.linalg.LinAlgError(f"the aggregate Nash conditions are singular (LAPACK gesv info {info})")
        Kb = EG - EC.reshape(g * d, d).dot(V).reshape(g, d, n)  # robot i's gain (g, d, n)
        if D is None:  # each robot pays only its own force: K' R_i K = V'W_i V + K_i' E_i K_i
            KE = scale(E, Kb).transpose(0, 2, 1)  # K_i' E_i
            KRK = prod(KE, Kb)
        else:
            outer = np.einsum("jan,jbm->jabnm", Kb, Kb).reshape(g * d * d, n * n)
            KRK = (D.reshape(g, g * d * d) @ outer).reshape(g, n, n)
        VWV = prod(V.T, W).reshape(g * n, d).dot(V).reshape(g, n, n)
        Acl = A - b.dot(V)
        cV = c_rows.dot(V).reshape(g, n, n)
        PA = P_next.reshape(g * n, n).dot(Acl).reshape(g, n, n)  # P_i Acl, so PA_i' = Acl' P_i
        AclPAcl = PA.transpose(0, 2, 1).reshape(g * n, n).dot(Acl).reshape(g, n, n)
        Pk = Qs - cV - cV.transpose(0, 2, 1) + VWV + KRK + AclPAcl
        P_next = P[k]
        np.multiply(Pk + Pk.transpose(0, 2, 1), 0.5, out=P_next)
        K[k] = Kb.reshape(g * d, n)
