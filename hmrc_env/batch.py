"""B episodes of one scenario with the env's options: the core of the batched learner views.

:class:`Episodes` is what :class:`~hmrc_env.integrations.gym_vector.HMRCGymVectorEnv` and
:class:`~hmrc_env.integrations.torchrl.HMRCTorchRLEnv` share: the :class:`~hmrc_env.sim.Simulator` (seeded
by :meth:`~hmrc_env.sim.Simulator.seed`), the check and the units of the actions (``normalize``),
and each episode's J and J*. Each view adds only its API and its reset rule.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from hmrc_env.agent_obs import AgentView
from hmrc_env.limits import DEFAULT_MEMORY_BUDGET_GIB
from hmrc_env.optimum import cached_reference
from hmrc_env.parallel import check_env_options, env_params, resolve_optimum_info
from hmrc_env.params import HMRCParams
from hmrc_env.scaling import Scaling
from hmrc_env.sim import Simulator, StepResult

__all__ = ["Episodes"]


class Episodes:
    """``num_envs`` episodes of ``scenario``, with the ``ParallelEnv``'s options (checked alike;
    ``info`` can only be ``"episode"``), ``agent_obs`` included (:meth:`observe_agents`).

    ``J`` is each episode's cost so far (the team's, or the robots' summed individual costs) and
    ``J_star`` its optimum's (NaN without ``optimum_info``).
    """

    def __init__(
        self,
        num_envs: int,
        scenario: str | HMRCParams,
        *,
        observation: str,
        agent_obs: str = "common",
        max_cycles: int | None,
        normalize: bool,
        force_scale: float | Sequence[float] | str | None,
        optimum_info: bool | None,
        info: str,
        reward_unit: str = "step",
        memory_budget_gib: float = DEFAULT_MEMORY_BUDGET_GIB,
        **overrides: Any,
    ) -> None:
        check_env_options(observation, info, normalize, force_scale, agent_obs, reward_unit)
        if info != "episode":
            raise ValueError(
                f"info={info!r} is invalid: the batched views' infos hold only J, J_star, J_ratio; expected "
                "'episode' (parallel_env(..., info='full') has the per-step quantities)"
            )
        self.params = p = env_params(scenario, max_cycles, **overrides)
        self.sim = Simulator(p, num_envs, observation, cost_terms=False, memory_budget_gib=memory_budget_gib)
        self.num_envs = num_envs
        self.n_joint = p.n_robots * p.dim
        self.optimum_info = resolve_optimum_info(optimum_info, p)
        self.scaling = Scaling.of(p, observation, force_scale, reward_unit) if normalize else None
        self.bound = 1.0 if normalize else p.force_limit  # the action box, in the action's units
        # Each robot's own view (agent_obs="own"), or None: every robot sees the common vector.
        self.view = AgentView(self.sim.n_obs, p.n_robots, p.dim) if agent_obs == "own" else None
        self.n_agent_obs = self.sim.n_obs if self.view is None else self.view.n_obs
        self.J = np.zeros(num_envs)
        self.J_star = np.full(num_envs, np.nan)

    def reset(self, envs: np.ndarray) -> None:
        """Start new episodes in ``envs`` (indices): new draws, J = 0 and their J*."""
        self.sim.reset(envs)
        self.J[envs] = 0.0
        if self.optimum_info:
            for b in envs.tolist():
                self.J_star[b] = cached_reference(self.sim.episode_params[b], self.sim.systems_for(b)).J_star

    def forces(self, actions: np.ndarray) -> np.ndarray:
        """The forces ``(B, N dim)`` float64 of ``actions`` in the env's units, checked: real, of
        that shape, finite."""
        B, m = self.num_envs, self.n_joint
        u = np.asarray(actions)
        if u.dtype.kind not in "iuf" or u.shape != (B, m):
            raise ValueError(f"actions: dtype {u.dtype}, shape {u.shape}; expected real numbers of shape ({B}, {m})")
        u = u.astype(np.float64)
        if not np.isfinite(u).all():
            b, j = np.argwhere(~np.isfinite(u))[0]
            raise ValueError(f"action {j} of env {b} is not finite: {u[b, j]}")
        return u if self.scaling is None else self.scaling.forces(u)[0]

    def step(self, forces: np.ndarray) -> tuple[np.ndarray, StepResult]:
        """One step of every env: each episode's cost over it ``(B,)`` (the team's, or the robots'
        summed), which J grows by, and the simulator's result."""
        res = self.sim.step(forces, clipped=False)
        cost = res.team_cost if res.team_cost is not None else res.robot_costs.sum(axis=1)
        self.J += cost
        return cost, res

    def observe(self) -> np.ndarray:
        """Every env's observation ``(B, n_obs)`` float32, in the env's units."""
        obs = self.sim.observe(np.empty((self.num_envs, self.sim.n_obs), np.float32))
        return obs if self.scaling is None else obs / self.scaling.obs

    def observe_agents(self) -> np.ndarray:
        """Every robot's observation ``(B, N, n_agent_obs)`` float32: the ``ParallelEnv``'s, robot by
        robot (the common vector repeated, or each robot's own view with ``agent_obs="own"``)."""
        obs = self.observe()
        if self.view is not None:
            return self.view(obs)
        return np.repeat(obs[:, None], self.params.n_robots, axis=1)
