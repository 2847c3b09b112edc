"""The exact best J/J* of a policy shared by the robots (parameter sharing), per observation.

Under parameter sharing every robot runs one policy ``a_i = pi(o_i)`` and, with ``normalize=True``,
applies the force ``f_i = s_i a_i`` (``s_i`` its scale, ``env.scaling.force``). What the class can
reach depends on what tells the robots apart:

* **The common observation** (``agent_obs="common"``): every robot sees the same ``o``, so every
  robot's action is the same ``a`` and the joint force is ``u = S a`` with ``S`` the ``(N dim, dim)``
  stack of ``diag(s_i)``. Whatever ``pi`` is (an MLP, any function of the whole state even), the
  episode is then an LQ problem in the shared input ``a``: stages ``(Ad, Bd S, Qd, S' Rd S, Nd S)``.
  Its finite-horizon optimum (:func:`shared_optimum`, the backward Riccati recursion of
  :func:`hmrc_env.lq.riccati_recursion`) is the best any shared policy can reach, given even
  the full state: a lower bound for every learner with parameter sharing and the common vector.
  The team optimum splits force as ``f_i ∝ 1/R_i`` (every robot pushes the same object), so the
  bound is 1 exactly when ``s_i ∝ 1/R_i`` (``force_scale="team_split"``), and above 1 otherwise.
* **Each robot's own view** (``agent_obs="own"``, with its one-hot id): a nonlinear shared policy
  can compute any per-robot function from the id, so the class holds every policy and its bound is
  J* itself. A *linear* shared policy does not: robot i's action is ``k' o_i``, and the id adds
  only a constant per robot (:func:`linear_policy_cost` prices any linear policy exactly).

:func:`linear_policy_cost` is the exact episode cost of a shared linear policy of the env's own
normalised observation, ``a_i = K o_i`` (no saturation), from the augmented linear system
``[z; u_prev; 1]``, and :func:`best_linear_policy` its minimum over ``K`` (a local search from the
least-squares fit of the optimum; non-convex, so a bound for the class it reports, not a proof).

``python -m hmrc_env.shared_policy`` prints the bounds for ``paper`` and ``many_robots``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from hmrc_env import model
from hmrc_env.agent_obs import AgentView
from hmrc_env.lq import dlqr, lq_stages, policy_cost, riccati_recursion
from hmrc_env.optimum import cached_reference
from hmrc_env.params import HMRCParams
from hmrc_env.scaling import Scaling

__all__ = ["SharedBound", "best_linear_policy", "linear_policy_cost", "shared_input", "shared_optimum"]


def shared_input(params: HMRCParams, scales: np.ndarray) -> np.ndarray:
    """``S (N dim, dim)``: the joint force ``u = S a`` of one action ``a`` shared by every robot,
    robot i's block being ``diag(s_i)`` (``scales`` of shape ``(N,)`` or ``(N dim,)``, newtons per unit)."""
    N, d = params.n_robots, params.dim
    s = np.asarray(scales, dtype=float).ravel()
    if s.shape == (N,):
        s = np.repeat(s, d)
    if s.shape != (N * d,):
        raise ValueError(f"scales has shape {np.shape(scales)}: expected ({N},) or ({N * d},)")
    return np.kron(np.ones((N, 1)), np.eye(d)) * s[:, None]


@dataclass(frozen=True)
class SharedBound:
    """The best a shared policy can do on one episode: ``J`` (finite-horizon optimum in the shared
    input, any policy), ``J_stationary`` (the best time-invariant state feedback of the infinite
    horizon, run over the episode), both over ``J_star`` (the team optimum)."""

    J: float
    J_stationary: float
    J_star: float

    @property
    def ratio(self) -> float:
        return self.J / self.J_star

    @property
    def ratio_stationary(self) -> float:
        return self.J_stationary / self.J_star


def shared_optimum(params: HMRCParams, scales: np.ndarray) -> SharedBound:
    """The exact best J/J* of any policy that gives every robot the same action ``a`` (forces
    ``f_i = s_i a``), given the full state: the LQ optimum in the shared input (module docstring).
    Team cost, fixed system (no randomisation)."""
    if params.cost != "team":
        raise ValueError(f"cost={params.cost!r}: the shared-policy bound is of the team cost (cost='team')")
    systems = model.sampled_systems(params)
    S = shared_input(params, scales)
    stages = [(A, B @ S, Q, S.T @ R @ S, N @ S) for A, B, Q, R, N in lq_stages(systems, params)]
    z0 = model.initial_state(params)
    _, P = riccati_recursion(stages, params.n_steps, gains=False)
    J = float(z0 @ P[0] @ z0)
    A, B, Q, R, N = stages[0]
    K, _ = dlqr(A, B, Q, R, N)
    J_stat = policy_cost(stages, K, z0, params.n_steps)
    return SharedBound(J, J_stat, cached_reference(params, systems).J_star)


def _closed_loop(
    params: HMRCParams, scaling: Scaling, K: np.ndarray, agent_obs: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(M, W, X0)``: the closed loop ``X+ = M X`` of ``a_i = K o_i`` on ``X = [z; u_prev; 1]``,
    the step cost ``X' W X`` and the start. The env's normalised output observation, no noise."""
    L = model.layout(params)
    n, m, N, d = L.n, L.n_u, params.n_robots, params.dim
    (Ad, Bd, Qd, Rd, Nd) = lq_stages(model.sampled_systems(params), params)[0]
    # common observation o = D [z; u_prev] (output rows y and the forces, divided by scaling.obs)
    C = np.zeros((L.n_y + m, n + m))
    C[np.arange(L.n_y), L.y_index] = 1.0
    C[L.n_y :, n:] = np.eye(m)
    C = C / scaling.obs.astype(float)[:, None]
    rows = []  # robot i's action rows: a_i = K (its view) -> force block of u
    view = AgentView(L.n_y + m, N, d) if agent_obs == "own" else None
    for i in range(N):
        if view is None:
            Oi, bias = C, np.zeros(K.shape[0])
        else:
            Oi, bias = C[view.gather[i]], K[:, L.n_y + m + i]
        Ki = K[:, : Oi.shape[0]]
        rows.append(np.c_[Ki @ Oi, bias[:, None]])  # (d, n + m + 1)
    G = np.concatenate(rows) * scaling.force[:, None]  # u = G X (newtons)
    M = np.zeros((n + m + 1, n + m + 1))
    M[:n, : n + m + 1] = Bd @ G
    M[:n, :n] += Ad
    M[n : n + m] = G
    M[-1, -1] = 1.0
    # cost of the step from X under u = G X: z'Qz + u'Ru + 2 z'N u
    E = np.zeros((n, n + m + 1))
    E[:, :n] = np.eye(n)
    W = E.T @ Qd @ E + G.T @ Rd @ G + E.T @ Nd @ G + G.T @ Nd.T @ E
    X0 = np.r_[model.initial_state(params), np.zeros(m), 1.0]
    return M, W, X0


def linear_policy_cost(params: HMRCParams, K: np.ndarray, *, agent_obs: str = "common", force_scale=None) -> float:
    """The exact episode cost (team, SI) of the shared linear policy ``a_i = K o_i`` on the env's
    normalised observation (``parallel_env(params, normalize=True, force_scale=..., agent_obs=...)``),
    without saturation: ``K`` of shape ``(dim, n_obs)``."""
    scaling = Scaling.of(params, "output", force_scale)
    M, W, X = _closed_loop(params, scaling, np.asarray(K, float), agent_obs)
    J = 0.0
    for _ in range(params.n_steps):
        J += float(X @ W @ X)
        X = M @ X
    return J


def best_linear_policy(
    params: HMRCParams, *, agent_obs: str = "common", force_scale=None, K0: np.ndarray | None = None
) -> tuple[np.ndarray, float]:
    """``(K, J)``: a minimiser of :func:`linear_policy_cost` over ``K`` (BFGS from ``K0``, by
    default the least-squares fit of the optimum's actions along its own trajectory)."""
    scaling = Scaling.of(params, "output", force_scale)
    n_obs = _n_obs(params, agent_obs)
    # starts: K0, or zero force (stable: the human-object loop is) and the fit of the optimum
    starts = [np.zeros((params.dim, n_obs)), _fit_optimum(params, scaling, agent_obs, n_obs)] if K0 is None else [K0]
    J_star = cached_reference(params).J_star

    def f(k: np.ndarray) -> float:
        with np.errstate(over="ignore", invalid="ignore"):
            J = linear_policy_cost(params, k.reshape(params.dim, n_obs), agent_obs=agent_obs, force_scale=force_scale)
        return J / J_star if np.isfinite(J) else 1e12

    best = None
    for k0 in starts:
        if not f(np.ravel(k0)) < 1e12:  # an unstable start: BFGS would see a flat 1e12
            continue
        res = scipy.optimize.minimize(f, np.ravel(k0), method="BFGS", options={"gtol": 1e-10, "maxiter": 4000})
        res = scipy.optimize.minimize(f, res.x, method="Nelder-Mead", options={"xatol": 1e-10, "fatol": 1e-13})
        if best is None or res.fun < best.fun:
            best = res
    K = best.x.reshape(params.dim, n_obs)
    return K, linear_policy_cost(params, K, agent_obs=agent_obs, force_scale=force_scale)


def _n_obs(params: HMRCParams, agent_obs: str) -> int:
    L = model.layout(params)
    return L.n_y + L.n_u + (params.n_robots if agent_obs == "own" else 0)


def _fit_optimum(params: HMRCParams, scaling: Scaling, agent_obs: str, n_obs: int) -> np.ndarray:
    """Least squares of the optimum's actions (action units, every robot) on the observations."""
    from hmrc_env.parallel import HMRCParallelEnv

    systems = model.sampled_systems(params)
    Kopt, _ = riccati_recursion(lq_stages(systems, params), params.n_steps)
    env = HMRCParallelEnv(params, normalize=True, force_scale=_as_scale(scaling, params), agent_obs=agent_obs)
    obs, _ = env.reset(seed=0)
    O, Y = [], []
    d = params.dim
    for k in range(params.n_steps):
        z = env.simulator.z[0].copy()
        u = -(Kopt[k] @ z) / scaling.force
        for i, a in enumerate(env.possible_agents):
            O.append(obs[a])
            Y.append(u[i * d : (i + 1) * d])
        acts = {a: np.float32(u[i * d : (i + 1) * d]) for i, a in enumerate(env.possible_agents)}
        obs, *_ = env.step(acts)
    K, *_ = np.linalg.lstsq(np.asarray(O, float), np.asarray(Y, float), rcond=None)
    return K.T.reshape(d, n_obs)


def _as_scale(scaling: Scaling, params: HMRCParams) -> list[float]:
    return scaling.force.reshape(params.n_robots, params.dim)[:, 0].tolist()


def main(argv: Sequence[str] | None = None) -> int:
    """Print the best J/J* of a policy shared by the robots, for each force scaling."""
    from hmrc_env.scaling import default_force_scale
    from hmrc_env.scenarios import make_params

    ap = argparse.ArgumentParser(prog="python -m hmrc_env.shared_policy", description=main.__doc__)
    ap.add_argument("--scenarios", nargs="+", default=["paper", "many_robots"])
    ap.add_argument("--linear", action="store_true", help="also the best linear policy of the observation (slow)")
    args = ap.parse_args(argv)
    for name in args.scenarios:
        p = make_params(name)
        R = np.asarray(p.R_resolved, float)
        for label, s in [
            ("per robot, 10 N sqrt(R_min/R_i) (default)", default_force_scale(p)),
            ("one 10 N scale", np.full(p.n_robots, 10.0)),
            ("team split, 10 N R_min/R_i", 10.0 * R.min() / R),
        ]:
            b = shared_optimum(p, s)
            print(f"{name:12s} {label:42s} any shared policy: {b.ratio:.4f} J* (stationary {b.ratio_stationary:.4f})")
        if args.linear:
            for agent_obs in ("common", "own"):
                _, J = best_linear_policy(p, agent_obs=agent_obs)
                ratio = J / cached_reference(p).J_star
                print(f"{name:12s} linear shared policy of agent_obs={agent_obs!r}: {ratio:.4f} J*")
    return 0


if __name__ == "__main__":
    sys.exit(main())
