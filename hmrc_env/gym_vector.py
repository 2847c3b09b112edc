"""A ``gymnasium.vector.VectorEnv`` of the joint view, over the batched simulator.

``gymnasium.make_vec("hmrc/HMRC-v0", num_envs=B)`` builds :class:`HMRCGymVectorEnv` (it is the
registered ``vector_entry_point``): B episodes of :class:`~hmrc_env.gym_env.HMRCJointEnv` stepped
together by :class:`~hmrc_env.sim.Simulator`, with Gymnasium 1.x's default next-step autoreset.
Given the same seeds and actions it returns what ``SyncVectorEnv`` over ``HMRCJointEnv`` returns,
without a Python loop over envs.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from hmrc_env.limits import DEFAULT_MEMORY_BUDGET_GIB
from hmrc_env.optimum import cached_reference
from hmrc_env.parallel import check_env_options, env_params, resolve_optimum_info
from hmrc_env.params import HMRCParams
from hmrc_env.scaling import Scaling
from hmrc_env.sim import Simulator

__all__ = ["HMRCGymVectorEnv"]


class HMRCGymVectorEnv(gymnasium.vector.VectorEnv):
    """``num_envs`` copies of the joint view (one controller, every robot's force).

    * ``reset(seed=s)`` seeds env b with ``s + b`` (a list gives one seed per env), as
      ``SyncVectorEnv`` does; env b then draws what ``HMRCJointEnv(...).reset(seed=s + b)`` draws.
    * ``step(actions)``: actions ``(B, N dim)`` (newtons, or force units with ``normalize``);
      rewards ``(B,)`` float64, the team reward (the robots' summed reward under individual costs).
    * Autoreset (``metadata["autoreset_mode"]`` is ``NEXT_STEP``): the step that ends an episode
      returns its last observation with ``truncated`` True; the next ``step`` resets that env,
      ignores its action and returns the reset observation, reward 0 and no termination.
    * ``infos``: ``J`` (each episode's cost so far) and, with ``optimum_info``, ``J_star`` and
      ``J_ratio``, each ``(B,)`` with its ``_``-prefixed mask; on the step that truncates an
      episode they are its J, J* and J/J* (``optimum_info`` as in the ``ParallelEnv``: by default
      on unless every episode draws a new human or is very long).

    Same keyword arguments as the ``ParallelEnv`` (``max_cycles``, ``normalize``, ``force_scale``,
    ``optimum_info``, ``observation``, ``memory_budget_gib`` and any ``HMRCParams`` field), checked
    alike; no rendering. ``info`` can only be ``"episode"``, the keys above
    (``HMRCJointEnv(info="episode")`` gives the same ones).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        scenario: str | HMRCParams = "paper",
        *,
        observation: str = "output",
        max_cycles: int | None = None,
        normalize: bool = False,
        force_scale: float | Sequence[float] | None = None,
        optimum_info: bool | None = None,
        info: str = "episode",
        memory_budget_gib: float = DEFAULT_MEMORY_BUDGET_GIB,
        **overrides: Any,
    ) -> None:
        check_env_options(observation, info, normalize, force_scale)
        if info != "episode":
            raise ValueError(
                f"info={info!r} is invalid: the vector env's infos hold only J, J_star, J_ratio; expected 'episode'"
            )
        self.params = p = env_params(scenario, max_cycles, **overrides)
        self.sim = Simulator(p, num_envs, observation, cost_terms=False, memory_budget_gib=memory_budget_gib)
        self.num_envs = num_envs
        self.optimum_info = resolve_optimum_info(optimum_info, p)
        self.scaling = Scaling.of(p, observation, force_scale) if normalize else None
        bound = 1.0 if normalize else p.force_limit
        self.single_observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (self.sim.n_obs,), np.float32)
        self.single_action_space = gymnasium.spaces.Box(-bound, bound, (p.n_robots * p.dim,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.render_mode = None
        self._done = np.zeros(num_envs, dtype=bool)  # episodes that ended on the previous step
        self._J = np.zeros(num_envs)
        self._J_star = np.full(num_envs, np.nan)
        self._started = False

    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None):
        if options:
            raise ValueError(f"options={options!r} is invalid: HMRC takes no reset options")
        B = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * B
        elif isinstance(seed, int | np.integer):
            seeds = [int(seed) + b for b in range(B)]
        else:
            seeds = list(seed)
            if len(seeds) != B:
                raise ValueError(f"seed has {len(seeds)} entries: expected one per env ({B})")
        for b, s in enumerate(seeds):
            if s is not None or self.sim.rngs[b] is None:
                self.sim.rngs[b] = seeding.np_random(s)[0]
        self._reset_envs(np.arange(B))
        self._done[:] = False
        self._started = True
        return self._observe(), self._infos()

    def step(self, actions: np.ndarray):
        if not self._started:
            raise RuntimeError("step() called before reset()")
        B, m = self.num_envs, self.single_action_space.shape[0]
        u = np.asarray(actions)
        if u.dtype.kind not in "iuf" or u.shape != (B, m):
            raise ValueError(f"actions: dtype {u.dtype}, shape {u.shape}; expected real numbers of shape ({B}, {m})")
        u = u.astype(np.float64)
        if not np.isfinite(u).all():
            b, j = np.argwhere(~np.isfinite(u))[0]
            raise ValueError(f"action {j} of env {b} is not finite: {u[b, j]}")
        if self.scaling is not None:
            u, _ = self.scaling.forces(u)
        restart = np.flatnonzero(self._done)
        res = self.sim.step(u, clipped=False)
        costs = res.team_cost if self.params.cost == "team" else res.costs.sum(axis=1)
        self._J += costs
        rewards = -costs if self.scaling is None else -costs / self.scaling.cost_unit
        truncated = res.truncated.copy()
        if restart.size:  # next-step autoreset: these envs start over and their action is ignored
            self._reset_envs(restart)
            rewards[restart], truncated[restart] = 0.0, False
        self._done = truncated
        return self._observe(), rewards, np.zeros(B, dtype=bool), truncated, self._infos()

    def _reset_envs(self, envs: np.ndarray) -> None:
        self.sim.reset(envs)
        self._J[envs] = 0.0
        if self.optimum_info:
            for b in envs.tolist():
                self._J_star[b] = cached_reference(self.sim.episode_params[b], self.sim.systems_for(b)).J_star

    def _observe(self) -> np.ndarray:
        obs = self.sim.observe(np.empty((self.num_envs, self.sim.n_obs), np.float32))
        return obs if self.scaling is None else obs / self.scaling.obs

    def _infos(self) -> dict[str, np.ndarray]:
        every = np.ones(self.num_envs, dtype=bool)
        out = {"J": self._J.copy(), "_J": every}
        if self.optimum_info:
            out |= {"J_star": self._J_star.copy(), "_J_star": every, "J_ratio": self._J / self._J_star}
            out["_J_ratio"] = every.copy()
        return out
