"""The LQ solvers behind HMRC's optimum: team Riccati recursions and Nash equilibria of the sampled problem.

Every control period ``k`` of an episode is one linear-quadratic *stage* ``(A, B, Q, R, N)`` of the
exact zero-order-hold system of :mod:`hmrc_env.model`::

    z_{k+1} = A z_k + B u_k,        cost_k = z_k' Q z_k + u_k' R u_k + 2 z_k' N u_k

with ``A, B = Ad, Bd`` and ``Q, R, N = Qd, Rd, Nd`` from ``SampledSystem.team_cost_matrices``
(:func:`lq_stages`). The env's reward is exactly minus ``cost_k``, so an episode's summed cost is a
quadratic form in ``z_0``.

* :func:`riccati_recursion` / :func:`finite_horizon_lqr`: the finite-horizon optimum, the backward
  Riccati difference recursion with cross term and zero terminal cost (the benchmark's J*);
* :func:`dlqr`: the stationary solution by Hewer's policy iteration. It does *not* use
  ``scipy.linalg.solve_discrete_are``, which returns a wrong P here without warning (on ``paper``
  its ``z0' P z0`` is 56, the true cost about 0.26: the reference states are uncontrollable modes);
* :func:`lqr`: the continuous-time counterpart (Kleinman's iteration);
* :func:`policy_cost`: the exact cost of a linear policy;
* :func:`game_stages`, :func:`finite_horizon_nash`, :func:`stationary_nash`,
  :func:`best_response`: the feedback Nash equilibrium of the sampled LQ game (individual costs).

The aggregate-input fast path (every robot pushing the same object) lives in
``hmrc_env.aggregate``. Names follow python-control (``lqr``, ``dlqr``; ``A, B, Q, R, N``;
``u = -K z``), but the solvers return ``(K, P)``. A problem the solvers cannot pose (a singular
input weight, a non-finite gain) raises :class:`ModelError`, a ``ValueError`` that says the model,
not a policy, is at fault. The scoring API over these solvers is :mod:`hmrc_env.optimum`.

The module is about 520 lines: the team and the game solvers share the stage form, the run
splitting and the checks, so they stay in one file.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np
import scipy.linalg
import scipy.linalg.lapack

from hmrc_env import aggregate
from hmrc_env.model import SampledSystem, symmetric_part
from hmrc_env.params import HMRCParams

__all__ = [
    "Gain",
    "GameStage",
    "ModelError",
    "Stage",
    "best_response",
    "coupled_riccati_residual",
    "dare_residual",
    "dlqr",
    "finite_horizon_lqr",
    "finite_horizon_nash",
    "game_stages",
    "lq_stages",
    "lqr",
    "policy_cost",
    "riccati_recursion",
    "spectral_radius",
    "stationary_nash",
]


#: One control period as an LQ problem: ``(A, B, Q, R, N)``, arrays of shapes
#: ``(n, n), (n, m), (n, n), (m, m), (n, m)``.
Stage = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


class ModelError(ValueError):
    """The LQ problem of these parameters cannot be solved (singular input weight, non-finite
    gain or value): a fault of the model or its parameters, never of a policy."""


# ----------------------------------------------------------------------------------- stages
def lq_stages(systems: Sequence[SampledSystem], params: HMRCParams, robot: int | None = None) -> list[Stage]:
    """The LQ stages ``(Ad, Bd, Qd, Rd, Nd)`` of ``systems`` (one per period, or one if constant).

    ``robot=None`` gives the team cost (``team_cost_matrices``; under ``cost="individual"`` the sum
    of the robots' costs), ``robot=i`` robot i's own cost (``robot_cost_matrices``). Periods that
    share a :class:`SampledSystem` object share one stage, so flat segments cost nothing extra.
    """
    cache: dict[int, Stage] = {}
    out = []
    for s in systems:
        if id(s) not in cache:
            Q, R, N = s.team_cost_matrices(params) if robot is None else s.robot_cost_matrices(params, robot)
            cache[id(s)] = (s.Ad, s.Bd, Q, R, N)
        out.append(cache[id(s)])
    return out


# ----------------------------------------------------------------------------------- solvers
def riccati_recursion(
    stages: Sequence[Stage], n_steps: int, P_terminal: np.ndarray | None = None, *, gains: bool = True
) -> tuple[np.ndarray | None, np.ndarray]:
    """Finite-horizon discrete LQR with cross term: the backward Riccati difference equation.

    Stage ``k`` uses ``stages[min(k, len(stages) - 1)]``. From ``P_T = P_terminal`` (default 0),
    for ``k = T-1, ..., 0``::

        K_k = (R + B' P_{k+1} B)^-1 (B' P_{k+1} A + N')
        P_k = Q - N K_k - K_k' N' + K_k' R K_k + (A - B K_k)' P_{k+1} (A - B K_k)

    (the second line is the Joseph form of ``P_k = Q + A'P_{k+1}A - (A'P_{k+1}B + N) K_k``, a sum
    of positive semidefinite terms, so it stays symmetric and PSD at any dt). ``u_k = -K_k z_k`` is
    optimal over all policies and the optimal cost-to-go from period k is ``z_k' P_k z_k``.

    Returns ``K`` of shape ``(T, m, n)`` (None with ``gains=False``, for callers that need only the
    values) and ``P`` of shape ``(T + 1, n, n)``.
    """
    if n_steps < 1 or not stages:
        raise ValueError(f"n_steps={n_steps!r} and {len(stages)} stages: expected n_steps >= 1 and >= 1 stage")
    n, m = stages[0][1].shape
    K = np.empty((n_steps, m, n)) if gains else None
    P = np.empty((n_steps + 1, n, n))
    P[n_steps] = 0.0 if P_terminal is None else P_terminal
    # Where the robots enter alike, solve each period in their aggregate input (same P, gains
    # K_j = L_j K_v; hmrc_env/aggregate.py): O(n^3 + m n) a period instead of O(m^3). The periods
    # are taken in runs that share one stage object (a constant system is a single run), and the
    # full gains K = L K_v of a run are formed after it, in one batched product.
    reduced: dict[int, tuple] = {}
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is reported below, as a ModelError
        for stage, hi, lo in _runs(stages, n_steps):
            if id(stage) not in reduced:
                reduced[id(stage)] = aggregate.aggregate_stage(stage) or (stage, None)
            (A, B, Q, R, N), L = reduced[id(stage)]
            Kv = _riccati_run(A, B, Q, R, N, P, hi, lo)
            if not np.isfinite(Kv).all():  # one check per run; P is checked at the end
                _not_finite(P[lo:], lo, np.isfinite(Kv).all(axis=(1, 2)))
            if gains:
                K[lo : hi + 1] = Kv if L is None else np.matmul(L, Kv)
    if not np.isfinite(P[0]).all():
        _not_finite(P, 0)
    return K, P


def _runs(stages: Sequence, n_steps: int) -> Iterator[tuple[Any, int, int]]:
    """``(stage, hi, lo)`` for each run of periods ``hi, hi-1, ..., lo`` that share one stage object,
    latest first; period ``k`` has ``stages[min(k, len(stages) - 1)]``."""
    last = len(stages) - 1
    hi = n_steps - 1
    while hi >= 0:
        lo = min(hi, last)
        stage = stages[lo]
        while lo > 0 and stages[lo - 1] is stage:
            lo -= 1
        yield stage, hi, lo
        hi = lo - 1


def _riccati_run(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, N: np.ndarray, P: np.ndarray, hi: int, lo: int
) -> np.ndarray:
    """Periods ``hi, hi-1, ..., lo`` of :func:`riccati_recursion` with one stage: writes ``P[lo : hi + 1]``
    from ``P[hi + 1]`` and returns the gains ``K[lo : hi + 1]`` (of this stage's inputs).

    A period is some twenty products and sums of 4 x 4-ish matrices, so the cost is numpy's work
    per call: ``ndarray.dot`` calls the same BLAS kernels as ``@`` (the same numbers, bit for bit)
    with less dispatch, LAPACK's gesv is called directly, and the finiteness check is left to the
    caller (a non-finite gain makes P non-finite from its period on).
    """
    K = np.empty((hi + 1 - lo, *B.T.shape))
    n = A.shape[0]
    BT, NT, BN = B.T, N.T, np.vstack([B, N])  # [B; N] K gives B K and N K in one product
    gesv = scipy.linalg.lapack.dgesv
    Pn = P[hi + 1]
    for k in range(hi, lo - 1, -1):
        BP = BT.dot(Pn)
        _, _, Kk, info = gesv(R + BP.dot(B), BP.dot(A) + NT)
        if info != 0:
            _check_gain(P, info, k)
        BNK = BN.dot(Kk)
        Acl = A - BNK[:n]
        NK = BNK[n:]
        Pk = Q - NK - NK.T + Kk.T.dot(R).dot(Kk) + Acl.T.dot(Pn).dot(Acl)
        Pn = P[k] = 0.5 * (Pk + Pk.T)
        K[k - lo] = Kk
    return K


def _check_gain(P: np.ndarray, info: int, k: int) -> None:
    """:class:`ModelError` for LAPACK's gesv failing (``info`` != 0) on period k's gain from ``P[k + 1]``."""
    if np.isfinite(P[k + 1]).all():
        why = f"pivot {info} of its LU factors is zero" if info > 0 else f"gesv rejected argument {-info}"
        raise ModelError(
            f"Riccati recursion at period {k}: R + B'PB is singular ({why}); the sampled model is ill-posed"
        )
    _not_finite(P[k + 1 :], k + 1)


def _not_finite(P: np.ndarray, first: int, gain_finite: np.ndarray | None = None) -> None:
    """:class:`ModelError` naming the latest period whose value or gain is not finite: ``P[j]`` is
    period ``first + j``'s value, ``gain_finite[j]`` (if given) whether its gain is finite."""
    finite = np.isfinite(P).all(axis=(1, 2))
    if gain_finite is not None:
        finite[: gain_finite.size] &= gain_finite
    bad = first + int(np.flatnonzero(~finite)[-1])
    raise ModelError(
        f"Riccati recursion at period {bad}: the gain or value is not finite (overflow); the sampled model is ill-posed"
    )


def finite_horizon_lqr(
    systems: Sequence[SampledSystem], n_steps: int, params: HMRCParams
) -> tuple[np.ndarray, np.ndarray]:
    """The team optimum of an episode: :func:`riccati_recursion` on ``lq_stages(systems, params)``.

    Parameters
    ----------
    systems : ``env.sampled_systems()`` or ``model.sampled_systems(params)`` (one per period for a
        time-varying human, else one).
    n_steps : periods in the episode (``params.n_steps``).
    params : the episode's parameters (its cost weights).

    Returns
    -------
    K : ``(n_steps, m, n)``, the optimal policy ``u_k = -K[k] z_k``.
    P : ``(n_steps + 1, n, n)``; the episode's optimal cost is ``z_0' P[0] z_0``.
    """
    return riccati_recursion(lq_stages(systems, params), n_steps)


def lqr(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, *, tol: float = 1e-12, max_iter: int = 100
) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time LQR by Kleinman's iteration from ``K = 0`` (``A`` must be Hurwitz).

    Solves ``A'P + PA + Q - P B R^-1 B' P = 0`` through ``(A - BK)' P + P (A - BK) + Q + K'RK = 0``,
    ``K = R^-1 B' P``. The reference for continuous-time learners such as the ADP agent; like the
    sampled solvers it avoids a generic CARE solver, which the uncontrollable reference modes can
    mislead.

    Returns
    -------
    K, P : the gain (``u = -K z``) and the value matrix. Raises ``RuntimeError`` if the CARE
    residual stays above 1e-8.
    """
    K = np.zeros((B.shape[1], A.shape[0]))
    for _ in range(max_iter):
        Acl = A - B @ K
        P = scipy.linalg.solve_continuous_lyapunov(Acl.T, -(Q + K.T @ R @ K))
        P = 0.5 * (P + P.T)
        K_next = np.linalg.solve(R, B.T @ P)
        step = np.linalg.norm(K_next - K)
        K = K_next
        if step <= tol * max(np.linalg.norm(K), 1.0):
            break
    res = A.T @ P + P @ A + Q - P @ B @ np.linalg.solve(R, B.T @ P)
    if np.linalg.norm(res) > 1e-8 * max(np.linalg.norm(Q), 1.0):
        raise RuntimeError(f"Kleinman iteration: CARE residual {np.linalg.norm(res):.3g}")
    return K, P


def dare_residual(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, N: np.ndarray, P: np.ndarray) -> float:
    """Relative residual ``|P - DARE(P)|_F / |P|_F`` of the discrete algebraic Riccati equation
    ``P = Q + A'PA - (A'PB + N)(R + B'PB)^-1 (B'PA + N')``."""
    BP = B.T @ P
    rhs = Q + A.T @ P @ A - (BP @ A + N.T).T @ np.linalg.solve(R + BP @ B, BP @ A + N.T)
    return float(np.linalg.norm(P - rhs) / max(np.linalg.norm(P), np.finfo(float).tiny))


def spectral_radius(M: np.ndarray) -> float:
    """``max |eig(M)|``: a discrete closed loop is stable iff it is below 1."""
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def dlqr(
    A: np.ndarray,
    B: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    N: np.ndarray | None = None,
    *,
    K0: np.ndarray | None = None,
    tol: float = 1e-13,
    max_iter: int = 100,
) -> tuple[np.ndarray, np.ndarray]:
    """Infinite-horizon discrete LQR with cross term by Hewer's policy iteration (Kleinman's
    method in discrete time), then verified.

    From a stabilising ``K_0`` (default 0 when ``A`` is Schur stable, as the human-object loop is;
    otherwise scipy's DARE gain, used only as a starting guess), repeat::

        P_j     solves  P_j = (A - B K_j)' P_j (A - B K_j) + Q - N K_j - K_j' N' + K_j' R K_j
        K_{j+1} = (R + B' P_j B)^-1 (B' P_j A + N')

    Each ``P_j`` is the exact value of ``u = -K_j z`` (a Lyapunov solve), so the iteration cannot
    be fooled by the uncontrollable stable reference modes that break generic DARE solvers; it
    converges quadratically.

    Parameters
    ----------
    A, B, Q, R, N : one stage (``N`` the cross weight, default 0).
    K0 : a stabilising initial gain (default as above).
    tol, max_iter : stop when the gain's relative change is below ``tol``.

    Returns
    -------
    K, P : the stationary gain (``u = -K z``) and value matrix. Raises ``RuntimeError`` if the
    iteration does not converge or the result fails the Riccati residual (1e-9) or closed-loop
    stability check.
    """
    n, m = B.shape
    N = np.zeros((n, m)) if N is None else N
    if K0 is None:
        if spectral_radius(A) < 1.0:
            K0 = np.zeros((m, n))
        else:
            X = scipy.linalg.solve_discrete_are(A, B, Q, R, s=N)
            K0 = np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A + N.T)
    K = np.asarray(K0, dtype=float)
    if spectral_radius(A - B @ K) >= 1.0:
        raise ValueError(f"K0 is not stabilising: spectral radius of A - B K0 is {spectral_radius(A - B @ K):.6g}")
    for _ in range(max_iter):
        Acl = A - B @ K
        NK = N @ K
        P = symmetric_part(scipy.linalg.solve_discrete_lyapunov(Acl.T, Q - NK - NK.T + K.T @ R @ K))
        K_next = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A + N.T)
        step = np.linalg.norm(K_next - K)
        K = K_next
        if step <= tol * max(np.linalg.norm(K), 1.0):
            break
    else:
        raise RuntimeError(f"Hewer iteration did not converge in {max_iter} iterations (last step {step:.3g})")
    Acl = A - B @ K
    NK = N @ K
    P = symmetric_part(scipy.linalg.solve_discrete_lyapunov(Acl.T, Q - NK - NK.T + K.T @ R @ K))
    res, rho = dare_residual(A, B, Q, R, N, P), spectral_radius(Acl)
    if not (res < 1e-9 and rho < 1.0):
        raise RuntimeError(f"stationary LQR failed verification: Riccati residual {res:.3g}, spectral radius {rho:.6g}")
    return K, P


Gain = np.ndarray | Callable[[int], np.ndarray]


def policy_cost(stages: Sequence[Stage], gain: Gain, z0: np.ndarray, n_steps: int) -> float | np.ndarray:
    """The exact summed cost ``sum_k z_k'Q z_k + u_k'R u_k + 2 z_k'N u_k`` of the linear policy
    ``u_k = -K_k z_k`` from ``z0``, by forward simulation of the stages (no saturation).

    ``gain`` is an array ``(m, n)`` (constant), ``(n_steps, m, n)`` (time-varying), or a callable
    ``k -> K_k`` returning ``(m, n)`` or a batch ``(b, m, n)`` (with ``z0`` of shape ``(n,)`` or
    ``(b, n)``) to price b policies in one pass. Returns a float, or ``(b,)`` for a batch.
    """
    if callable(gain):
        gain_at = gain
    else:
        G = np.asarray(gain, dtype=float)
        gain_at = (lambda k: G) if G.ndim == 2 else (lambda k: G[k])
    z = np.asarray(z0, dtype=float)
    J = np.zeros(z.shape[:-1])
    last = len(stages) - 1
    for k in range(n_steps):
        A, B, Q, R, N = stages[min(k, last)]
        Kk = gain_at(k)
        u = -(Kk @ z[..., None])[..., 0]
        J = J + ((z @ Q) * z).sum(-1) + ((u @ R) * u).sum(-1) + 2.0 * ((z @ N) * u).sum(-1)
        z = z @ A.T + u @ B.T
    return float(J) if J.ndim == 0 else J


# ----------------------------------------------------------------------------------- Nash equilibrium
#: One period of the game: ``(A, B, Qs, Rs, Ns, owner)`` with ``Qs (N, n, n)``, ``Rs (N, m, m)``,
#: ``Ns (N, n, m)`` the robots' cost matrices and ``owner (m,)`` the robot of each input entry.
GameStage = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def game_stages(systems: Sequence[SampledSystem], params: HMRCParams) -> list[GameStage]:
    """Every robot's cost matrices per period (team cost for each robot when ``cost="team"``)."""
    N, d = params.n_robots, params.dim
    owner = np.repeat(np.arange(N), d)
    cache: dict[int, GameStage] = {}
    out = []
    for s in systems:
        if id(s) not in cache:
            if params.cost == "team":
                costs = [s.team_cost_matrices(params)] * N
            else:
                costs = [s.robot_cost_matrices(params, i) for i in range(N)]
            Qs, Rs, Ns = (np.stack(c) for c in zip(*costs, strict=True))
            cache[id(s)] = (s.Ad, s.Bd, Qs, Rs, Ns, owner)
        out.append(cache[id(s)])
    return out


def _nash_gain(stage: GameStage, P: np.ndarray) -> np.ndarray:
    """The joint gain solving the stacked first-order conditions for value matrices ``P (N, n, n)``."""
    A, B, _, Rs, Ns, owner = stage
    BP = B.T @ P  # (N, m, n)
    rows = np.arange(B.shape[1])
    M = (Rs + BP @ B)[owner, rows]  # row r of robot owner[r]'s condition
    rhs = (BP @ A + np.swapaxes(Ns, 1, 2))[owner, rows]
    return np.linalg.solve(M, rhs)


def _stage_values(stage: GameStage, K: np.ndarray, P_next: np.ndarray) -> np.ndarray:
    """``P_i = Q_i - N_i K - K' N_i' + K' R_i K + (A - BK)' P_next_i (A - BK)`` for every robot."""
    A, B, Qs, Rs, Ns, _ = stage
    Acl = A - B @ K
    NK = Ns @ K
    return symmetric_part(Qs - NK - np.swapaxes(NK, 1, 2) + K.T @ Rs @ K + Acl.T @ P_next @ Acl)


def finite_horizon_nash(
    systems: Sequence[SampledSystem], n_steps: int, params: HMRCParams
) -> tuple[np.ndarray, np.ndarray]:
    """Feedback Nash equilibrium of the finite game by backward recursion from ``P_i,T = 0``.

    At each period ``k = T-1, ..., 0`` it solves the stacked conditions for ``K_k`` and updates
    ``P_i,k = Q_i - N_i K_k - K_k' N_i' + K_k' R_i K_k + (A - B K_k)' P_i,k+1 (A - B K_k)``.
    Returns ``K (n_steps, m, n)`` (robot i's rows ``i dim : (i+1) dim``; ``u_k = -K[k] z_k``) and
    ``P (n_steps + 1, N, n, n)``: robot i's equilibrium cost from period k is ``z_k' P[k, i] z_k``.
    """
    stages = game_stages(systems, params)
    n, m = stages[0][1].shape
    K = np.empty((n_steps, m, n))
    P = np.empty((n_steps + 1, params.n_robots, n, n))
    P[n_steps] = 0.0
    structures: dict[int, aggregate.GameStructure | None] = {}  # the stages' aggregate form, where it exists
    for st, hi, lo in _runs(stages, n_steps):
        if id(st) not in structures:
            structures[id(st)] = aggregate.game_structure(st)
        if structures[id(st)] is not None:  # the same equations in the robots' aggregate input: O(N n^3)
            aggregate.nash_run(structures[id(st)], P, K, hi, lo)
        else:
            for k in range(hi, lo - 1, -1):
                K[k] = _nash_gain(st, P[k + 1])
                P[k] = _stage_values(st, K[k], P[k + 1])
    return K, P


def stationary_nash(
    system: SampledSystem,
    params: HMRCParams,
    *,
    K0: np.ndarray | None = None,
    tol: float = 1e-13,
    max_iter: int = 500,
) -> tuple[np.ndarray, np.ndarray]:
    """Stationary feedback Nash equilibrium (coupled discrete AREs) by Lyapunov iteration.

    From a stabilising ``K_0`` (default 0: the human-object loop is stable), repeat: every robot's
    value of the current joint gain, ``P_i = (A - BK)' P_i (A - BK) + Q_i - N_i K - K' N_i' + K' R_i K``
    (one Lyapunov solve each), then the joint gain of the stacked conditions. Returns ``K (m, n)``
    and ``P (N, n, n)``; raises ``RuntimeError`` if it fails to converge, leaves the stable set, or
    the result fails :func:`coupled_riccati_residual` (1e-9).
    """
    (st,) = game_stages([system], params)
    A, B, Qs, Rs, Ns, _ = st
    n, m = B.shape
    K = np.zeros((m, n)) if K0 is None else np.asarray(K0, dtype=float)

    def values(K: np.ndarray) -> np.ndarray:
        Acl = A - B @ K
        if spectral_radius(Acl) >= 1.0:
            raise RuntimeError(
                f"Lyapunov iteration left the stabilising set (spectral radius {spectral_radius(Acl):.6g})"
            )
        NK = Ns @ K
        Qcl = Qs - NK - np.swapaxes(NK, 1, 2) + K.T @ Rs @ K
        return np.stack([symmetric_part(scipy.linalg.solve_discrete_lyapunov(Acl.T, Qi)) for Qi in Qcl])

    for _ in range(max_iter):
        K_next = _nash_gain(st, values(K))
        step = np.linalg.norm(K_next - K)
        K = K_next
        if step <= tol * max(np.linalg.norm(K), 1.0):
            break
    else:
        raise RuntimeError(f"Nash Lyapunov iteration did not converge in {max_iter} iterations (last step {step:.3g})")
    P = values(K)
    res = coupled_riccati_residual(st, K, P)
    if not res < 1e-9:
        raise RuntimeError(f"stationary Nash failed verification: coupled Riccati residual {res:.3g}")
    return K, P


def coupled_riccati_residual(stage: GameStage, K: np.ndarray, P: np.ndarray) -> float:
    """Largest relative residual over the robots of the coupled AREs
    ``P_i = Q_i - N_i K - K' N_i' + K' R_i K + (A - BK)' P_i (A - BK)`` with ``K = K(P)`` from the
    stacked conditions, plus the gap ``|K - K(P)| / |K|``."""
    K_of_P = _nash_gain(stage, P)
    res = np.linalg.norm(P - _stage_values(stage, K_of_P, P), axis=(1, 2)) / np.linalg.norm(P, axis=(1, 2))
    return float(max(res.max(), np.linalg.norm(K - K_of_P) / np.linalg.norm(K)))


def best_response(stages: Sequence[GameStage], K: np.ndarray, i: int, dim: int) -> np.ndarray:
    """Robot i's optimal reply to the others playing ``u_o = -K_o z`` (a single-agent LQR).

    Substituting the others' policy into robot i's cost and dynamics gives the LQ stage
    ``A_i = A - B_o K_o``, ``B_i``, ``Q_i' = Q_i - N_o K_o - K_o' N_o' + K_o' R_oo K_o``,
    ``R_i' = R_ii``, ``N_i' = N_i,i - K_o' R_oi`` (blocks of robot i's matrices). ``K`` of shape
    ``(T, m, n)`` gives the finite-horizon reply (:func:`riccati_recursion`, shape
    ``(T, dim, n)``); ``(m, n)`` the stationary one (:func:`dlqr`, from
    the equilibrium gain, which stabilises ``A_i``; shape ``(dim, n)``).
    """
    m = K.shape[-2]
    own = np.zeros(m, dtype=bool)
    own[i * dim : (i + 1) * dim] = True

    def reply_stage(st: GameStage, Kk: np.ndarray) -> Stage:
        A, B, Qs, Rs, Ns, _ = st
        Q, R, N = Qs[i], Rs[i], Ns[i]
        Ko = Kk[~own]
        NKo = N[:, ~own] @ Ko
        return (
            A - B[:, ~own] @ Ko,
            B[:, own],
            symmetric_part(Q - NKo - NKo.T + Ko.T @ R[np.ix_(~own, ~own)] @ Ko),
            R[np.ix_(own, own)],
            N[:, own] - Ko.T @ R[np.ix_(~own, own)],
        )

    if K.ndim == 2:
        return dlqr(*reply_stage(stages[0], K), K0=K[own])[0]
    last = len(stages) - 1
    reply = [reply_stage(stages[min(k, last)], K[k]) for k in range(K.shape[0])]
    return riccati_recursion(reply, K.shape[0])[0]
