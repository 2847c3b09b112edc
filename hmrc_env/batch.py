"""B episodes of one scenario with the env's options: the one core of every batched view.

:class:`Episodes` is what the Gymnasium vector env, the TorchRL env, the SB3 ``VecEnv``s and the
evaluator's batched runs share: the :class:`~hmrc_env.sim.Simulator` (env b seeded with
``seed + b``, so that it draws what ``parallel_env(...).reset(seed=seed + b)`` draws), the
:class:`~hmrc_env.options.EnvOptions`, the check and the units of the actions, the observations
(common or each robot's own) and each episode's J and J*. It runs the same code as the
``ParallelEnv``, so given the same seeds and forces the two agree to rounding. Each view adds only
its API and its reset rule (same-step, next-step or on request).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from hmrc_env.optimum import cached_reference
from hmrc_env.options import EnvOptions
from hmrc_env.params import HMRCParams
from hmrc_env.sim import Simulator, StepResult

__all__ = ["Episodes"]


class Episodes:
    """``num_envs`` episodes of ``scenario``.

    ``**kwargs``: any :class:`~hmrc_env.options.EnvOptions` field (``info`` can only be
    ``"episode"``, its default here) and any ``HMRCParams`` field.

    ``J`` is each episode's cost so far (the team's, or the robots' summed individual costs) and
    ``J_star`` its optimum's (NaN without ``optimum_info``). Episodes end by truncation at the
    horizon (:attr:`ended`); the view resets them.
    """

    def __init__(self, num_envs: int, scenario: str | HMRCParams = "paper", **kwargs: Any) -> None:
        options, overrides = EnvOptions.split(kwargs, info="episode")
        if options.info != "episode":
            raise ValueError(
                f"info={options.info!r} is invalid: the batched views' infos hold only J, J_star, J_ratio; "
                "expected 'episode' (parallel_env(..., info='full') has the per-step quantities)"
            )
        self.options = options
        self.setup = setup = options.resolve(scenario, **overrides)
        self.params = p = setup.params
        self.scenario = scenario if isinstance(scenario, str) else "custom"
        self.sim = Simulator(
            p, num_envs, options.observation, cost_terms=False, memory_budget_gib=options.memory_budget_gib
        )
        self.num_envs = self.sim.num_envs
        self.n_joint = p.n_robots * p.dim
        self.optimum_info = setup.optimum_info
        self.scaling = setup.scaling
        self.bound = setup.bound  # the action box, in the action's units
        # Each robot's own view (agent_obs="own"), or None: every robot sees the common vector.
        self.view = setup.agent_view(self.sim.n_obs)
        self.n_agent_obs = self.sim.n_obs if self.view is None else self.view.n_obs
        self.J = np.zeros(self.num_envs)
        self.J_star = np.full(self.num_envs, np.nan)

    def seed(self, seed: int | Sequence[int | None] | np.ndarray | None) -> None:
        """Seed the next resets: env b from ``seed + b``, or one seed per env, or fresh entropy (None)."""
        self.sim.seed(seed)

    def reset(self, envs: np.ndarray | None = None) -> None:
        """Start new episodes in ``envs`` (indices; None: all): new draws, J = 0 and their J*."""
        envs = np.arange(self.num_envs) if envs is None else envs
        self.sim.reset(envs)
        self.J[envs] = 0.0
        if self.optimum_info:
            for b in envs.tolist():
                self.J_star[b] = cached_reference(self.sim.episode_params[b], self.sim.systems_for(b)).J_star

    @property
    def ended(self) -> np.ndarray:
        """``(B,)`` True where the episode reached its horizon (it must be reset before it steps)."""
        return self.sim.k >= self.params.n_steps

    def forces(self, actions: np.ndarray) -> np.ndarray:
        """The forces ``(B, N dim)`` float64 [N] of ``actions`` ``(B, N dim)`` or ``(B, N, dim)`` in
        the env's units (newtons, or learner units with ``normalize``), checked: real and finite."""
        B, m = self.num_envs, self.n_joint
        u = np.asarray(actions)
        shapes = ((B, m), (B, self.params.n_robots, self.params.dim))
        if u.dtype.kind not in "iuf" or u.shape not in shapes:
            raise ValueError(
                f"actions: dtype {u.dtype}, shape {u.shape}; expected real numbers of shape {shapes[0]} or {shapes[1]}"
            )
        u = u.astype(np.float64, copy=False).reshape(B, m)
        # NaN and inf propagate through a sum, so a finite sum means finite forces: one pass, no mask.
        if not math.isfinite(np.add.reduce(u, axis=None)) and not np.isfinite(u).all():
            b, j = np.argwhere(~np.isfinite(u))[0]
            raise ValueError(f"action {j} (robot_{j // self.params.dim}) of env {b} is not finite: {u[b, j]}")
        return u if self.scaling is None else self.scaling.forces(u)[0]

    def advance(self, forces: np.ndarray) -> tuple[np.ndarray, StepResult]:
        """One step of every env under ``forces`` ``(B, N dim)`` [N] (from :meth:`forces`): each
        episode's cost over it ``(B,)`` (the team's, or the robots' summed), which J grows by, and
        the simulator's result."""
        res = self.sim.step(forces, clipped=False)
        cost = res.team_cost if res.team_cost is not None else res.robot_costs.sum(axis=1)
        self.J += cost
        return cost, res

    def rewards(self, costs: np.ndarray) -> np.ndarray:
        """Rewards of ``costs``: their negatives, in the env's reward unit."""
        return self.setup.rewards(costs)

    def observe(self) -> np.ndarray:
        """Every env's observation ``(B, n_obs)`` float32, in the env's units."""
        obs = self.sim.observe(np.empty((self.num_envs, self.sim.n_obs), np.float32))
        return obs if self.scaling is None else obs / self.scaling.obs

    def state(self) -> np.ndarray:
        """Every env's centralised state ``[z, u_prev]``, ``(B, n + n_u)`` float32, in the env's units
        (divided by ``scaling.state`` with ``normalize``)."""
        state = self.sim.state()
        return state if self.scaling is None else state / self.scaling.state

    def observe_agents(self) -> np.ndarray:
        """Every robot's observation ``(B, N, n_agent_obs)`` float32: the ``ParallelEnv``'s, robot by
        robot (the common vector repeated, or each robot's own view with ``agent_obs="own"``)."""
        obs = self.observe()
        if self.view is not None:
            return self.view(obs)
        return np.repeat(obs[:, None], self.params.n_robots, axis=1)

    def infos(self) -> dict[str, np.ndarray]:
        """``J`` and, with ``optimum_info``, ``J_star`` and ``J_ratio``, each ``(B,)`` (new arrays)."""
        out = {"J": self.J.copy()}
        if self.optimum_info:
            out["J_star"], out["J_ratio"] = self.J_star.copy(), self.J / self.J_star
        return out
