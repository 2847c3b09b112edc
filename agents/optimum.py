"""The exact team optimum of the sampled system, and the oracles that apply it (DESIGN §4).

Every period ``k`` of an episode is one linear-quadratic *stage* ``(A, B, Q, R, N)`` of the exact
zero-order-hold system of :mod:`hmrc_env.model`::

    z_{k+1} = A z_k + B u_k,        cost_k = z_k' Q z_k + u_k' R u_k + 2 z_k' N u_k

with ``A, B = Ad, Bd`` and ``Q, R, N = Qd, Rd, Nd`` from ``SampledSystem.team_cost_matrices``. The
env's reward is exactly minus ``cost_k``, so an episode's summed cost is a quadratic form in ``z_0``.

``J*`` of an episode is the **finite-horizon** optimum over all policies: the backward Riccati
difference recursion with cross term and zero terminal cost (:func:`riccati_recursion`), whose
value is ``z_0' P_0 z_0``. The episode is finite (``params.n_steps`` periods), so this and not the
stationary (infinite-horizon) solution is the true minimum: ``J / J* >= 1`` for every agent.
:func:`stationary_lqr` gives the stationary solution too, by Hewer's policy iteration; it is
*not* computed with ``scipy.linalg.solve_discrete_are``, which returns a wrong P here without
warning (on ``paper`` its ``z0' P z0`` is 56, the true cost about 0.26: the reference states are
uncontrollable modes).

Both oracles are privileged: they read the true model from the env they are handed in ``reset``.
The force limit is ignored by the solution (it is the unconstrained optimum); where saturation
binds (``noisy``: 3 N) ``J*`` is a lower bound that no agent attains.
"""

from __future__ import annotations

import numbers
from collections.abc import Callable, Sequence
from typing import Any, ClassVar, Literal

import numpy as np
import scipy.linalg

from agents.base import Agent, EnvConfig
from hmrc_env import model
from hmrc_env.model import SampledSystem
from hmrc_env.params import HMRCParams

__all__ = [
    "OptimumAgent",
    "OutputFeedbackOptimumAgent",
    "Stage",
    "continuous_lqr",
    "finite_horizon_lqr",
    "lq_stages",
    "policy_cost",
    "reference_cost",
    "riccati_recursion",
    "riccati_residual",
    "spectral_radius",
    "stationary_lqr",
    "zero_force_cost",
]

#: One control period as an LQ problem: ``(A, B, Q, R, N)``, arrays of shapes
#: ``(n, n), (n, m), (n, n), (m, m), (n, m)``.
Stage = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]

Horizon = Literal["finite", "stationary"]
W_INITS = ("object", "robot_reference", "target")


def _sym(M: np.ndarray) -> np.ndarray:
    return 0.5 * (M + np.swapaxes(M, -1, -2))


def _check_episode_params(params: HMRCParams) -> None:
    if params.randomization is not None:
        raise ValueError(
            "params.randomization is set: J* depends on the episode's draw; pass the episode's own "
            "parameters (env.episode_params, or model.sample_episode(params, rng)[0])"
        )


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
    stages: Sequence[Stage], n_steps: int, P_terminal: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Finite-horizon discrete LQR with cross term: the backward Riccati difference equation.

    Stage ``k`` uses ``stages[min(k, len(stages) - 1)]``. From ``P_T = P_terminal`` (default 0),
    for ``k = T-1, ..., 0``::

        K_k = (R + B' P_{k+1} B)^-1 (B' P_{k+1} A + N')
        P_k = Q - N K_k - K_k' N' + K_k' R K_k + (A - B K_k)' P_{k+1} (A - B K_k)

    (the second line is the Joseph form of ``P_k = Q + A'P_{k+1}A - (A'P_{k+1}B + N) K_k``, a sum
    of positive semidefinite terms, so it stays symmetric and PSD at any dt). ``u_k = -K_k z_k`` is
    optimal over all policies and the optimal cost-to-go from period k is ``z_k' P_k z_k``.

    Returns ``K`` of shape ``(T, m, n)`` and ``P`` of shape ``(T + 1, n, n)``.
    """
    if n_steps < 1 or not stages:
        raise ValueError(f"n_steps={n_steps!r} and {len(stages)} stages: expected n_steps >= 1 and >= 1 stage")
    n, m = stages[0][1].shape
    K = np.empty((n_steps, m, n))
    P = np.empty((n_steps + 1, n, n))
    P[n_steps] = 0.0 if P_terminal is None else P_terminal
    last = len(stages) - 1
    for k in range(n_steps - 1, -1, -1):
        A, B, Q, R, N = stages[min(k, last)]
        Pn = P[k + 1]
        BP = B.T @ Pn
        K[k] = np.linalg.solve(R + BP @ B, BP @ A + N.T)
        Acl = A - B @ K[k]
        NK = N @ K[k]
        P[k] = _sym(Q - NK - NK.T + K[k].T @ R @ K[k] + Acl.T @ Pn @ Acl)
    return K, P


def finite_horizon_lqr(
    systems: Sequence[SampledSystem], n_steps: int, params: HMRCParams
) -> tuple[np.ndarray, np.ndarray]:
    """The team optimum of an episode: :func:`riccati_recursion` on ``lq_stages(systems, params)``.

    ``systems`` is ``env.sampled_systems()`` or ``model.sampled_systems(params)`` (one per period
    for a time-varying human, else one). Returns ``K (n_steps, m, n)`` with ``u_k = -K[k] z_k`` and
    ``P (n_steps + 1, n, n)``; the episode's optimal cost is ``z_0' P[0] z_0``.
    """
    return riccati_recursion(lq_stages(systems, params), n_steps)


def continuous_lqr(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, *, tol: float = 1e-12, max_iter: int = 100
) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time LQR ``u = -K z`` by Kleinman's iteration from ``K = 0`` (A must be Hurwitz):
    ``(A - BK)' P + P (A - BK) + Q + K'RK = 0``, ``K = R^-1 B' P``. The reference for continuous-time
    learners such as the ADP agent; like the sampled solvers it avoids a generic CARE solver, which
    the uncontrollable reference modes can mislead. Raises if the CARE residual stays above 1e-8."""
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


def riccati_residual(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, N: np.ndarray, P: np.ndarray) -> float:
    """Relative residual ``|P - DARE(P)|_F / |P|_F`` of the discrete algebraic Riccati equation
    ``P = Q + A'PA - (A'PB + N)(R + B'PB)^-1 (B'PA + N')``."""
    BP = B.T @ P
    rhs = Q + A.T @ P @ A - (BP @ A + N.T).T @ np.linalg.solve(R + BP @ B, BP @ A + N.T)
    return float(np.linalg.norm(P - rhs) / max(np.linalg.norm(P), np.finfo(float).tiny))


def spectral_radius(M: np.ndarray) -> float:
    """``max |eig(M)|``: a discrete closed loop is stable iff it is below 1."""
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def stationary_lqr(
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
    converges quadratically. Returns ``(K, P)``; raises ``RuntimeError`` if it does not converge or
    the result fails the Riccati residual (1e-9) or closed-loop stability check.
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
        P = _sym(scipy.linalg.solve_discrete_lyapunov(Acl.T, Q - NK - NK.T + K.T @ R @ K))
        K_next = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A + N.T)
        step = np.linalg.norm(K_next - K)
        K = K_next
        if step <= tol * max(np.linalg.norm(K), 1.0):
            break
    else:
        raise RuntimeError(f"Hewer iteration did not converge in {max_iter} iterations (last step {step:.3g})")
    Acl = A - B @ K
    NK = N @ K
    P = _sym(scipy.linalg.solve_discrete_lyapunov(Acl.T, Q - NK - NK.T + K.T @ R @ K))
    res, rho = riccati_residual(A, B, Q, R, N, P), spectral_radius(Acl)
    if not (res < 1e-9 and rho < 1.0):
        raise RuntimeError(f"stationary LQR failed verification: Riccati residual {res:.3g}, spectral radius {rho:.6g}")
    return K, P


# ----------------------------------------------------------------------------------- values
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


def reference_cost(params: HMRCParams, systems: Sequence[SampledSystem] | None = None) -> float:
    """``J*`` of one episode of ``params`` (an episode's own parameters, e.g. ``env.episode_params``)
    from ``model.initial_state(params)``: exact, from the sampled system, over ``params.n_steps``.

    ``cost="team"``: the team optimum ``z0' P_0 z0`` (:func:`finite_horizon_lqr`).
    ``cost="individual"``: the sum of the robots' costs at the finite-horizon feedback Nash
    equilibrium (:func:`agents.nash.nash_costs`); a cooperative policy can beat it.
    ``systems`` may pass ``model.sampled_systems(params)`` (or ``env.sampled_systems()``) when the
    caller has them, to skip recomputing the matrix exponentials.
    """
    _check_episode_params(params)
    systems = model.sampled_systems(params) if systems is None else systems
    if params.cost == "individual":
        from agents.nash import nash_costs  # nash builds on this module

        return float(np.sum(nash_costs(params, systems)))
    z0 = model.initial_state(params)
    _, P = finite_horizon_lqr(systems, params.n_steps, params)
    return float(z0 @ P[0] @ z0)


def zero_force_cost(params: HMRCParams, systems: Sequence[SampledSystem] | None = None) -> float:
    """``J_zero``: the episode's exact (team, or summed individual) cost with every force zero,
    from ``model.initial_state(params)``: ``sum_k z_k' Qd z_k`` with ``z_{k+1} = Ad z_k``.
    ``systems`` as for :func:`reference_cost`."""
    _check_episode_params(params)
    stages = lq_stages(model.sampled_systems(params) if systems is None else systems, params)
    n, m = stages[0][1].shape
    return policy_cost(stages, np.zeros((m, n)), model.initial_state(params), params.n_steps)


# ----------------------------------------------------------------------------------- agents
def _model_env(env: Any) -> Any:
    """The ``HMRCParallelEnv`` behind ``env`` (itself, a wrapper's ``unwrapped``, or the joint
    Gymnasium view's ``par``), which exposes ``episode_params``, ``sampled_systems()``,
    ``simulator`` and ``step_count``."""
    if env is None:
        raise ValueError("this agent is privileged: reset(seed, config, env) needs the env (got env=None)")
    base = getattr(env, "unwrapped", env)
    base = getattr(base, "par", base)
    if not hasattr(base, "sampled_systems"):
        raise TypeError(f"env of type {type(env).__name__} exposes no sampled_systems(): pass an HMRC env")
    return base


class OptimumAgent(Agent):
    """The exact team optimum with full state: ``u_k = -K_k z_k`` (privileged oracle).

    At ``reset`` it reads the episode's true model (``env.episode_params``, ``env.sampled_systems()``)
    and solves :func:`finite_horizon_lqr`; at each step it reads the true state
    ``env.simulator.z[0]`` and applies the gain of the current period ``env.step_count``. Its
    episode cost equals ``J*`` to rounding (the actions are float32: the error is second order).
    Gains are cached while the episode parameters stay the same object (every scenario without
    randomisation).

    Parameters
    ----------
    horizon : ``"finite"`` (default) applies the time-varying finite-horizon gains, the optimum
        of the episode. ``"stationary"`` applies the infinite-horizon gain of the current period's
        system (:func:`stationary_lqr`; frozen-time for a time-varying human), to show what
        ignoring the horizon costs.
    """

    name: ClassVar[str] = "optimum"
    privileged: ClassVar[bool] = True

    def __init__(self, horizon: Horizon = "finite") -> None:
        if horizon not in ("finite", "stationary"):
            raise ValueError(f"horizon={horizon!r} is invalid: expected 'finite' or 'stationary'")
        self.horizon = horizon
        self._params: HMRCParams | None = None
        self._K = np.zeros((0, 0, 0))
        self._env: Any = None
        self._k0 = 0
        self.predicted_cost = float("nan")

    def _solve(self, params: HMRCParams, systems: list[SampledSystem]) -> np.ndarray:
        """The gains ``K (n_steps, m, n)``; also keeps what :meth:`_predict` needs."""
        self._stages = stages = lq_stages(systems, params)
        if self.horizon == "finite":
            K, P = riccati_recursion(stages, params.n_steps)
            self._P0: np.ndarray | None = P[0]
            return K
        cache: dict[int, np.ndarray] = {}
        for st in stages:
            if id(st) not in cache:
                cache[id(st)] = stationary_lqr(*st)[0]
        self._P0 = None
        return np.stack([cache[id(stages[min(k, len(stages) - 1)])] for k in range(params.n_steps)])

    def _predict(self, z0: np.ndarray) -> float:
        """The exact team cost of applying the gains from period 0 at ``z0``."""
        if self._P0 is not None:
            return float(z0 @ self._P0 @ z0)
        return policy_cost(self._stages, self._K, z0, len(self._K))

    def reset(self, seed: int | None, config: EnvConfig, env: Any = None) -> None:
        base = _model_env(env)
        self._agents, self._dim = config.agents, config.dim
        params = base.episode_params
        if params is not self._params:
            self._K = self._solve(params, base.sampled_systems())
            self._params = params
        self._env = base
        self._k0 = base.step_count
        z0 = base.simulator.z[0]
        self.predicted_cost = self._predict(z0) if self._k0 == 0 else float("nan")

    def _force(self, u: np.ndarray) -> dict[str, np.ndarray]:
        d = self._dim
        u32 = u.astype(np.float32)
        return {a: u32[i * d : (i + 1) * d] for i, a in enumerate(self._agents)}

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        k = self._env.step_count
        return self._force(-self._K[min(k, len(self._K) - 1)] @ self._env.simulator.z[0])

    def diagnostics(self) -> dict[str, Any]:
        return {"predicted_cost": self.predicted_cost}


class OutputFeedbackOptimumAgent(OptimumAgent):
    """The team optimum acting on the robots' observation: a known-model Kalman filter estimates
    the hidden human reference ``w`` and ``u_k = -K_k zhat_k`` (certainty equivalence).

    Privileged only for the *model*: at ``reset`` it reads ``env.episode_params`` and
    ``env.sampled_systems()`` (the human's true parameters), never the state. At each step it uses
    the observation the learners get, ``[y_k (+ noise), u_{k-1}]`` with ``y = C z = [xdot, x, w1]``,
    and runs the time-varying Kalman filter of the sampled system (no process noise, the
    dynamics are exact)::

        predict  zhat = Ad zhat + Bd u_{k-1},      S = Ad S Ad'        (u_{k-1}: the applied force)
        update   L = S C' (C S C' + V)^-1,  zhat += L (y_k - C zhat),  S = (I - L C) S (I - L C)' + L V L'

    ``V = diag(max(obs_noise_std, min_noise_std)^2)``: the scenario's sensor noise, floored so that
    the filter stays well posed when y is exact. The initial estimate is the first measurement for
    the measured entries (with covariance V) and ``w_init`` for the hidden reference, with standard
    deviation ``w_prior_std`` per entry. For a Gaussian ``w_0`` with that prior and Gaussian sensor
    noise this controller is the exact finite-horizon LQG optimum over output-feedback policies
    (separation principle); the gap to :class:`OptimumAgent` is what hiding ``w`` costs.

    Parameters
    ----------
    w_init : the prior mean of ``w_0``, the one thing the first observation cannot tell (the object
        is at rest). ``"object"`` (default): ``V1 w_0 = x_0``, the measured start, i.e. the task's
        documented start convention (both references start at the object; true in every preset
        unless ``w0`` is overridden). ``"robot_reference"``: ``V1 w_0 = V2 w1_0``, the human shares the
        robots' reference. ``"target"``: ``w_0 = 0``, the human aims at the target, the least
        informed guess; on ``paper`` it costs about 17% at the first step alone.
    w_prior_std : prior standard deviation of each entry of ``w_0`` [m], > 0 (default 0.2, the
        paper's start distance).
    min_noise_std : floor on the assumed sensor noise std [m, m/s], > 0 (default 1e-6).
    horizon : as for :class:`OptimumAgent`.
    """

    name: ClassVar[str] = "optimum_output"

    def __init__(
        self,
        w_init: Literal["object", "robot_reference", "target"] = "object",
        w_prior_std: float = 0.2,
        min_noise_std: float = 1e-6,
        horizon: Horizon = "finite",
    ) -> None:
        super().__init__(horizon=horizon)
        if w_init not in W_INITS:
            raise ValueError(f"w_init={w_init!r} is invalid: expected one of {W_INITS}")
        for name, v in (("w_prior_std", w_prior_std), ("min_noise_std", min_noise_std)):
            if isinstance(v, bool) or not isinstance(v, numbers.Real):
                raise TypeError(f"{name}={v!r} is invalid: expected a real number")
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name}={v!r} is invalid: expected a finite number > 0")
        self.w_init, self.w_prior_std, self.min_noise_std = w_init, float(w_prior_std), float(min_noise_std)
        self.w_hat = np.zeros(0)

    def reset(self, seed: int | None, config: EnvConfig, env: Any = None) -> None:
        config.require_output(type(self).__name__)
        base = _model_env(env)
        params = base.episode_params
        if params is not self._params:
            self._systems = base.sampled_systems()
            self._K = self._solve(params, self._systems)
            self._params = params
        L = model.layout(params)
        self._layout = L
        self._C = np.eye(L.n)[L.y_index]
        self._V = np.diag(np.maximum(params.obs_noise_std, self.min_noise_std) ** 2)
        self._V1_pinv = np.linalg.pinv(params.V1)
        self._V2 = params.V2
        self._agents, self._dim, self._n_y = config.agents, config.dim, config.n_y
        self._k0 = base.step_count
        self._k = 0
        self._z_hat = np.zeros(L.n)
        self._S = np.zeros((L.n, L.n))
        self.w_hat = np.zeros(L.k1)
        self.predicted_cost = float("nan")  # depends on the hidden state; see OptimumAgent

    def _update(self, y: np.ndarray, u_prev: np.ndarray) -> None:
        L, C, V = self._layout, self._C, self._V
        if self._k == 0:
            xd_guess = {"object": y[L.pos], "robot_reference": self._V2 @ y[2 * L.dim :], "target": 0.0 * y[L.pos]}
            w0 = self._V1_pinv @ xd_guess[self.w_init]
            self._z_hat = C.T @ y
            self._z_hat[L.w] = w0
            self._S = C.T @ V @ C
            self._S[L.w, L.w] = self.w_prior_std**2 * np.eye(L.k1)
            return
        s = self._systems[min(self._k0 + self._k - 1, len(self._systems) - 1)]
        self._z_hat = s.Ad @ self._z_hat + s.Bd @ u_prev
        S = s.Ad @ self._S @ s.Ad.T
        gain = np.linalg.solve(C @ S @ C.T + V, C @ S).T
        self._z_hat = self._z_hat + gain @ (y - C @ self._z_hat)
        IKC = np.eye(L.n) - gain @ C
        self._S = _sym(IKC @ S @ IKC.T + gain @ V @ gain.T)

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        o = np.asarray(observations[self._agents[0]], dtype=np.float64)
        self._update(o[: self._n_y], o[self._n_y :])
        self.w_hat = self._z_hat[self._layout.w].copy()
        k = min(self._k0 + self._k, len(self._K) - 1)
        self._k += 1
        return self._force(-self._K[k] @ self._z_hat)
