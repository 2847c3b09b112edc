"""The vectorised simulator: B episodes of one scenario stepped at once in NumPy, auto-resetting.

It runs :class:`~hmrc_env.sim.Simulator`, the same code the ``ParallelEnv`` runs with B = 1, so
given the same seeds and forces the two agree to rounding. Env b is seeded with ``seed + b`` and
draws exactly what ``parallel_env(...).reset(seed=seed + b)`` would.

For Stable-Baselines3, :mod:`hmrc_env.sb3_vec` wraps it as a ``VecEnv`` in two forms (joint
action, or one sub-env per robot with its id in the observation).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np

from hmrc_env.limits import DEFAULT_MEMORY_BUDGET_GIB
from hmrc_env.params import HMRCParams
from hmrc_env.scenarios import make_params
from hmrc_env.sim import Simulator

__all__ = ["HMRCVectorEnv"]


class HMRCVectorEnv:
    """``num_envs`` copies of a scenario; same-step auto-reset (the SB3 convention).

    ``step(u)`` takes forces ``(B, N * dim)`` or ``(B, N, dim)`` [N] and returns
    ``(obs, rewards, terminated, truncated, final_obs)``: ``obs`` ``(B, n_obs)`` float32, already
    reset where an episode ended, ``rewards`` ``(B, N)`` per robot, ``terminated``/``truncated``
    ``(B,)`` and ``final_obs`` ``(B, n_obs)``, the last observation of each ended episode (rows of
    envs still running are stale). There is no termination; truncation is at the horizon.

    ``memory_budget_gib`` (default 8): the estimated allocation, from ``num_envs``, ``n_robots``
    and ``horizon / dt``, above which construction raises ``ValueError`` with the estimate.
    """

    def __init__(
        self,
        scenario: str | HMRCParams = "paper",
        num_envs: int = 1,
        *,
        observation: str = "output",
        memory_budget_gib: float = DEFAULT_MEMORY_BUDGET_GIB,
        **overrides: Any,
    ) -> None:
        self.params = p = make_params(scenario, **overrides)
        self.scenario = scenario if isinstance(scenario, str) else "custom"
        self.sim = Simulator(p, num_envs, observation, cost_terms=False, memory_budget_gib=memory_budget_gib)
        self.num_envs = num_envs = self.sim.num_envs
        self.n_robots, self.dim = p.n_robots, p.dim
        self.n_obs = self.sim.n_obs
        self.single_observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (self.n_obs,), np.float32)
        self.single_action_space = gymnasium.spaces.Box(
            -p.force_limit, p.force_limit, (p.n_robots * p.dim,), np.float32
        )
        self._obs = np.empty((num_envs, self.n_obs), np.float32)
        self._started = False

    def reset(self, seed: int | Sequence[int] | np.ndarray | None = None) -> np.ndarray:
        """Reset every env; ``seed`` a Python or NumPy int >= 0 (env b gets ``seed + b``), one seed
        per env (a sequence or 1-D array of ints >= 0, or None entries), or None."""
        self.sim.seed(seed)
        self.sim.reset()
        self._started = True
        return self.sim.observe(self._obs).copy()

    def step(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        if not self._started:
            raise RuntimeError("step() called before reset()")
        B, m = self.num_envs, self.n_robots * self.dim
        u = np.asarray(u)
        if u.dtype.kind not in "iuf":
            raise ValueError(f"forces have dtype {u.dtype}: expected real numbers")
        u = u.astype(np.float64, copy=False)
        if u.shape not in ((B, m), (B, self.n_robots, self.dim)):
            raise ValueError(f"forces have shape {u.shape}: expected ({B}, {m}) or ({B}, {self.n_robots}, {self.dim})")
        u = u.reshape(B, m)
        # A finite sum means every force is finite (NaN and inf propagate): one read, no mask.
        if not math.isfinite(np.add.reduce(u, axis=None)) and not np.isfinite(u).all():
            b, j = np.argwhere(~np.isfinite(u))[0]
            raise ValueError(f"force of robot_{j // self.dim} in env {b} is not finite: {u[b, j]}")
        res = self.sim.step(u, clipped=False)
        obs = self.sim.observe(np.empty((B, self.n_obs), np.float32))
        done = res.truncated
        final_obs = obs
        if done.any():
            final_obs = obs.copy()
            self.sim.reset(np.flatnonzero(done))
            self.sim.observe(obs)
        if res.team_cost is None:
            rewards = -res.robot_costs
        else:  # negate the (B,) team cost, then one pass to give it to every robot
            rewards = np.repeat(-res.team_cost[:, None], self.n_robots, axis=1)
        return obs, rewards, np.zeros(B, dtype=bool), done, final_obs

    def close(self) -> None:
        pass
