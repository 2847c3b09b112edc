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
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from hmrc_env.batch import Episodes
from hmrc_env.params import HMRCParams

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

    Same keyword arguments as the ``ParallelEnv`` (``max_cycles``, ``normalize``, ``force_scale``, ``reward_unit``,
    ``optimum_info``, ``observation``, ``agent_obs``, ``memory_budget_gib`` and any ``HMRCParams``
    field), checked alike; no rendering. With ``agent_obs="own"`` the observation is every robot's
    own view, concatenated in robot order (as ``HMRCJointEnv`` gives it). ``info`` can only be
    ``"episode"``, the keys above
    (``HMRCJointEnv(info="episode")`` gives the same ones).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, scenario: str | HMRCParams = "paper", **kwargs: Any) -> None:
        self._episodes = e = Episodes(num_envs, scenario, **kwargs)
        self.params, self.sim, self.num_envs = e.params, e.sim, num_envs
        self.optimum_info, self.scaling = e.optimum_info, e.scaling
        bound, p = e.bound, e.params
        n_obs = self.sim.n_obs if e.view is None else p.n_robots * e.n_agent_obs
        self.single_observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (n_obs,), np.float32)
        self.single_action_space = gymnasium.spaces.Box(-bound, bound, (p.n_robots * p.dim,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.render_mode = None
        self._done = np.zeros(num_envs, dtype=bool)  # episodes that ended on the previous step
        self._started = False

    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None):
        if options:
            raise ValueError(f"options={options!r} is invalid: HMRC takes no reset options")
        self._episodes.seed(seed)
        self._episodes.reset()
        self._done[:] = False
        self._started = True
        return self._observe(), self._infos()

    def step(self, actions: np.ndarray):
        if not self._started:
            raise RuntimeError("step() called before reset()")
        u = self._episodes.forces(actions)
        restart = np.flatnonzero(self._done)
        costs, res = self._episodes.advance(u)
        rewards = self._episodes.rewards(costs)
        truncated = res.truncated.copy()
        if restart.size:  # next-step autoreset: these envs start over and their action is ignored
            self._episodes.reset(restart)
            rewards[restart], truncated[restart] = 0.0, False
        self._done = truncated
        return self._observe(), rewards, np.zeros(self.num_envs, dtype=bool), truncated, self._infos()

    def _observe(self) -> np.ndarray:
        """``(B, n_obs)``: the common vector, or (``agent_obs="own"``) every robot's view, concatenated."""
        e = self._episodes
        return e.observe() if e.view is None else e.observe_agents().reshape(self.num_envs, -1)

    def _infos(self) -> dict[str, np.ndarray]:
        """The core's infos, each with its ``_``-prefixed mask (every env has them)."""
        out: dict[str, np.ndarray] = {}
        for k, v in self._episodes.infos().items():
            out[k], out[f"_{k}"] = v, np.ones(self.num_envs, dtype=bool)
        return out
