"""The feedback Nash equilibrium of the sampled LQ game of ``individual_costs`` (DESIGN §4, E7).

Robot i chooses its force ``u_i`` (its ``dim`` rows of u) to minimise its own summed cost
``sum_k z_k' Q_i z_k + u_k' R_i u_k + 2 z_k' N_i u_k`` with ``(Q_i, R_i, N_i)`` from
``SampledSystem.robot_cost_matrices(params, i)``: ``R_i`` charges every force through the object's
motion within the period (``B' G B``) but only robot i's own force through ``dt R_i``. In team
scenarios every robot's cost is the team cost and the equilibrium is the team optimum.

With linear feedback ``u = -K z`` (robot i's block ``K_i``), robot i's first-order condition at
period k, given value matrices ``P_i`` of period k+1, is (rows ``i`` of)::

    [R_i + B' P_i B]_i. K = [B' P_i A + N_i']_i.

Stacking the N block rows gives one ``n_u x n_u`` linear system for the joint gain K.
:func:`finite_horizon_nash` solves it backward from ``P_i = 0`` (the feedback Nash equilibrium of
the finite game: at every period, no robot gains by deviating, given the continuation);
:func:`stationary_nash` finds the stationary equilibrium by Lyapunov iteration (Li & Gajic):
``P_i`` = value of the current K (a Lyapunov solve per robot), then K from the stacked system.
Both are verified by :func:`best_response`: each robot's optimal reply to the others'
equilibrium gains (a single-agent LQR) is its equilibrium gain.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
import scipy.linalg

from agents.base import EnvConfig
from agents.optimum import (
    OptimumAgent,
    Stage,
    _check_episode_params,
    _sym,
    riccati_recursion,
    spectral_radius,
    stationary_lqr,
)
from hmrc_env import model
from hmrc_env.model import SampledSystem
from hmrc_env.params import HMRCParams

__all__ = [
    "GameStage",
    "NashAgent",
    "best_response",
    "coupled_riccati_residual",
    "finite_horizon_nash",
    "game_stages",
    "nash_costs",
    "stationary_nash",
]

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
    return _sym(Qs - NK - np.swapaxes(NK, 1, 2) + K.T @ Rs @ K + Acl.T @ P_next @ Acl)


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
    last = len(stages) - 1
    for k in range(n_steps - 1, -1, -1):
        st = stages[min(k, last)]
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
        return np.stack([_sym(scipy.linalg.solve_discrete_lyapunov(Acl.T, Qi)) for Qi in Qcl])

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
    ``(T, m, n)`` gives the finite-horizon reply (:func:`~agents.optimum.riccati_recursion`, shape
    ``(T, dim, n)``); ``(m, n)`` the stationary one (:func:`~agents.optimum.stationary_lqr`, from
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
            _sym(Q - NKo - NKo.T + Ko.T @ R[np.ix_(~own, ~own)] @ Ko),
            R[np.ix_(own, own)],
            N[:, own] - Ko.T @ R[np.ix_(~own, own)],
        )

    if K.ndim == 2:
        return stationary_lqr(*reply_stage(stages[0], K), K0=K[own])[0]
    last = len(stages) - 1
    reply = [reply_stage(stages[min(k, last)], K[k]) for k in range(K.shape[0])]
    return riccati_recursion(reply, K.shape[0])[0]


def nash_costs(params: HMRCParams, systems: Sequence[SampledSystem] | None = None) -> np.ndarray:
    """Each robot's cost ``z0' P_i,0 z0`` at the finite-horizon feedback Nash equilibrium of one
    episode of ``params`` (its own parameters: no randomisation), from ``model.initial_state``.
    ``systems`` may pass ``model.sampled_systems(params)`` if the caller has them."""
    _check_episode_params(params)
    z0 = model.initial_state(params)
    systems = model.sampled_systems(params) if systems is None else systems
    _, P = finite_horizon_nash(systems, params.n_steps, params)
    return np.einsum("i,rij,j->r", z0, P[0], z0)


class NashAgent(OptimumAgent):
    """Every robot plays its feedback Nash equilibrium gain, ``u_k = -K_k z_k`` (privileged oracle).

    Like :class:`~agents.optimum.OptimumAgent` (full state from the env, the current period's
    gain), with the gains of :func:`finite_horizon_nash` (``horizon="finite"``, default) or of
    :func:`stationary_nash` of the current period's system (``"stationary"``). Under
    ``cost="individual"`` robot i's episode cost equals ``z0' P_i,0 z0``; in team scenarios the
    equilibrium is the team optimum. ``diagnostics()["predicted_costs"]`` holds the robots'
    predicted costs (finite horizon only).
    """

    name: ClassVar[str] = "nash"

    def _solve(self, params: HMRCParams, systems: list[SampledSystem]) -> np.ndarray:
        self._params_cost = params.cost
        if self.horizon == "finite":
            K, P = finite_horizon_nash(systems, params.n_steps, params)
            self._P0_robots: np.ndarray | None = P[0]
            return K
        self._P0_robots = None
        cache: dict[int, np.ndarray] = {}
        for s in systems:
            if id(s) not in cache:
                cache[id(s)] = stationary_nash(s, params)[0]
        return np.stack([cache[id(systems[min(k, len(systems) - 1)])] for k in range(params.n_steps)])

    def reset(self, seed: int | None, config: EnvConfig, env: Any = None) -> None:
        self.predicted_costs = np.full(config.n_robots, np.nan)  # set by _predict at a fresh episode
        super().reset(seed, config, env)

    def _predict(self, z0: np.ndarray) -> float:
        if self._P0_robots is None:
            return float("nan")
        self.predicted_costs = np.einsum("i,rij,j->r", z0, self._P0_robots, z0)
        # The evaluator's J: the team cost, or the sum of the robots' costs.
        return float(self.predicted_costs[0] if self._params_cost == "team" else self.predicted_costs.sum())

    def diagnostics(self) -> dict[str, Any]:
        return {"predicted_cost": self.predicted_cost, "predicted_costs": self.predicted_costs.tolist()}
