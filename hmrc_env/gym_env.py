"""A single-agent Gymnasium view: one controller picks every robot's force (``HMRC-v0``)."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from hmrc_env.parallel import HMRCParallelEnv
from hmrc_env.params import HMRCParams

__all__ = ["HMRCJointEnv"]


class HMRCJointEnv(gymnasium.Env):
    """The centralised view of :class:`~hmrc_env.parallel.HMRCParallelEnv` as a ``gymnasium.Env``.

    * Observation: the robots' common observation ``[y, previous forces]`` (float32); with
      ``agent_obs="own"`` every robot's own view (see the ``ParallelEnv``), concatenated in robot order.
    * Action: the joint force ``[f_1, ..., f_N]`` in newtons, ``Box(-force_limit, force_limit,
      (N dim,), float32)`` (``normalize=True``: in units of each robot's force scale ``s_i``, ``Box(-1, 1)``).
    * Reward: the team reward; with ``cost="individual"`` the sum of the robots' rewards.
    * ``truncated`` at the horizon, never ``terminated``. ``info`` holds the team ``cost``, the
      human's force, both references, the cost terms, ``force_clipped`` (any robot) and the
      episode's ``J`` so far, ``J_star`` and ``J_ratio`` (see the ``ParallelEnv``); with
      ``info="episode"`` only the last three.

    Same arguments as the ``ParallelEnv``; registered with Gymnasium as ``hmrc/HMRC-v0``. Its
    ``metadata["render_modes"]`` are those this install can serve (none without pygame).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 30}

    def __init__(self, scenario: str | HMRCParams = "paper", *, render_mode: str | None = None, **kwargs: Any) -> None:
        self.par = HMRCParallelEnv(scenario, render_mode=render_mode, **kwargs)
        self.metadata = {**type(self).metadata, "render_modes": self.par.metadata["render_modes"]}
        self.render_mode = render_mode
        p = self.par.params
        one = self.par.observation_space(self.par.possible_agents[0])
        # agent_obs="own": every robot's view, concatenated in robot order
        n_obs = one.shape[0] * (p.n_robots if self.par.agent_obs == "own" else 1)
        joint = gymnasium.spaces.Box(-np.inf, np.inf, (n_obs,), np.float32)
        self.observation_space = one if n_obs == one.shape[0] else joint
        bound = float(self.par.action_space(self.par.possible_agents[0]).high[0])  # force_limit, or 1 normalised
        self.action_space = gymnasium.spaces.Box(-bound, bound, (p.n_robots * p.dim,), np.float32)
        self._d = p.dim

    @property
    def params(self) -> HMRCParams:
        return self.par.params

    @property
    def possible_agents(self) -> list[str]:
        return self.par.possible_agents

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        obs, infos = self.par.reset(seed=seed, options=options)
        return self._obs(obs), self._info(infos)

    def step(self, action: np.ndarray):
        a = np.asarray(action, dtype=np.float64)
        n = self.action_space.shape[0]
        if a.shape != (n,):
            raise ValueError(f"action has shape {a.shape}: expected ({n},)")
        d = self._d
        obs, rewards, _, truncs, infos = self.par.step(
            {ag: a[i * d : (i + 1) * d] for i, ag in enumerate(self.par.possible_agents)}
        )
        a0 = self.par.possible_agents[0]
        reward = rewards[a0] if self.par.params.cost == "team" else sum(rewards.values())
        return self._obs(obs), float(reward), False, bool(truncs[a0]), self._info(infos)

    def _obs(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        if self.par.agent_obs == "own":
            return np.concatenate([obs[a] for a in self.par.possible_agents])
        return obs[self.par.possible_agents[0]]

    def _info(self, infos: dict[str, dict[str, Any]]) -> dict[str, Any]:
        a0 = self.par.possible_agents[0]
        out = {k: v for k, v in infos[a0].items() if k not in ("force", "cost_force", "cost", "force_clipped")}
        if "cost" in infos[a0]:
            out["cost"] = (
                infos[a0]["cost"] if self.par.params.cost == "team" else sum(i["cost"] for i in infos.values())
            )
            out["force_clipped"] = any(i["force_clipped"] for i in infos.values())
        return out

    def render(self):
        return self.par.render()

    def close(self) -> None:
        self.par.close()
