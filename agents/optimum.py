"""The oracles that apply the exact team optimum (privileged: they read the true model).

The solvers and the reference values live in :mod:`hmrc_env.optimum`, the benchmark's ground
truth; these agents only apply them. :class:`OptimumAgent` plays the finite-horizon optimum with
the full state; :class:`OutputFeedbackOptimumAgent` plays it on the robots' observation through a
known-model Kalman filter, which shows what hiding the human's reference costs.

Both read the true model from the env they are handed in ``reset``. The force limit is ignored by
the solution (it is the unconstrained optimum); where saturation binds (``noisy``: 3 N) ``J*`` is a
lower bound that no agent attains. Why J* is the finite-horizon optimum and how it is verified:
docs/design.md ("The optimum").
"""

from __future__ import annotations

import numbers
from typing import Any, ClassVar, Literal

import numpy as np

from agents.base import Agent, EnvConfig, unwrap_parallel
from hmrc_env import model
from hmrc_env.lq import dlqr, lq_stages, policy_cost, riccati_recursion
from hmrc_env.model import SampledSystem, symmetric_part
from hmrc_env.optimum import reference_cost, zero_force_cost
from hmrc_env.params import HMRCParams

__all__ = ["OptimumAgent", "OutputFeedbackOptimumAgent", "reference_cost", "zero_force_cost"]

Horizon = Literal["finite", "stationary"]
W_INITS = ("object", "robot_reference", "target")


# ----------------------------------------------------------------------------------- agents
def _model_env(env: Any) -> Any:
    """The ``HMRCParallelEnv`` behind ``env`` (:func:`~agents.base.unwrap_parallel`), which exposes
    ``episode_params``, ``sampled_systems()``, ``simulator`` and ``step_count``."""
    if env is None:
        raise ValueError("this agent is privileged: reset(seed, config, env) needs the env (got env=None)")
    base = unwrap_parallel(env)
    if not hasattr(base, "sampled_systems"):
        raise TypeError(f"env of type {type(env).__name__} exposes no sampled_systems(): pass an HMRC env")
    return base


class OptimumAgent(Agent):
    """The exact team optimum with full state: ``u_k = -K_k z_k`` (privileged oracle).

    At ``reset`` it reads the episode's true model (``env.episode_params``, ``env.sampled_systems()``)
    and solves :func:`hmrc_env.lq.finite_horizon_lqr`; at each step it reads the true state
    ``env.simulator.z[0]`` and applies the gain of the current period ``env.step_count``. Its
    episode cost equals ``J*`` to rounding (the actions are float32: the error is second order).
    Gains are cached while the episode parameters stay the same object (every scenario without
    randomisation).

    Parameters
    ----------
    horizon : ``"finite"`` (default) applies the time-varying finite-horizon gains, the optimum
        of the episode. ``"stationary"`` applies the infinite-horizon gain of the current period's
        system (:func:`dlqr`; frozen-time for a time-varying human), to show what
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
                cache[id(st)] = dlqr(*st)[0]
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
        self._S = symmetric_part(IKC @ S @ IKC.T + gain @ V @ gain.T)

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        o = np.asarray(observations[self._agents[0]], dtype=np.float64)
        self._update(o[: self._n_y], o[self._n_y :])
        self.w_hat = self._z_hat[self._layout.w].copy()
        k = min(self._k0 + self._k, len(self._K) - 1)
        self._k += 1
        return self._force(-self._K[k] @ self._z_hat)
