"""Stable-Baselines3 ``VecEnv`` adapters over the vectorised simulator (needs the ``sb3`` extra).

* :class:`JointVecEnv`: B sub-envs, each one whole task; the action is every robot's force
  (centralised control). Reward: the team reward (the sum of the robots' under individual costs).
* :class:`SharedVecEnv`: B x N sub-envs, one per (env, robot) pair, for parameter sharing. Each
  observation ends with the robot's one-hot id, so a shared policy can still give robots with
  different R_i different forces; the action is that robot's force; the reward is that robot's.
  Sub-env ``b * N + i`` is robot i of env b.

* :class:`RobotVecEnv`: B sub-envs seen by one robot (independent learners); the other robots act
  through frozen co-players (:class:`CoPlayer`, e.g. ``agents.sb3_common.Controller``).

All are same-step auto-resetting, set ``TimeLimit.truncated`` and ``terminal_observation`` at the
horizon (so SB3 bootstraps through truncation), report ``episode`` (return, length, time) as
``VecMonitor`` would, and honour ``VecEnv.seed`` (env b is seeded with ``seed + b``).
"""

from __future__ import annotations

import time
from typing import Any, Protocol

import gymnasium
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from hmrc_env.params import HMRCParams
from hmrc_env.vector import HMRCVectorEnv

__all__ = ["CoPlayer", "JointVecEnv", "RobotVecEnv", "SharedVecEnv", "SimulatorVecEnvBase"]


class CoPlayer(Protocol):
    """A frozen policy of one robot for :class:`RobotVecEnv`: raw observations ``(B, n_obs)`` and
    episode starts ``(B,)`` -> that robot's forces ``(B, dim)`` [N]; ``reset`` forgets history."""

    def reset(self) -> None: ...

    def __call__(self, obs: np.ndarray, episode_start: np.ndarray) -> np.ndarray: ...


class SimulatorVecEnvBase(VecEnv):
    """The ``VecEnv`` plumbing shared by every adapter whose sub-envs live in one ``self.venv``
    (an :class:`HMRCVectorEnv`): attributes are the adapter's own, there are no per-env methods."""

    render_mode = None
    venv: HMRCVectorEnv

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise AttributeError(f"{type(self).__name__} sub-envs share one simulator: cannot set {attr_name!r} per env")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        raise AttributeError(f"{type(self).__name__} has no per-env methods (asked for {method_name!r})")

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


def _check_count_keyword(cls: str, kwargs: dict[str, Any]) -> None:
    """``n_envs`` is the config key (and SB3's ``make_vec_env`` argument); the adapters take the
    gymnasium / ``VecEnv.num_envs`` name. Say so instead of failing later as an unknown physics field."""
    if "n_envs" in kwargs:
        raise TypeError(
            f"{cls}(..., n_envs={kwargs['n_envs']!r}): the number of copies is the keyword num_envs "
            "(n_envs is the name of the config key and of SB3's make_vec_env argument)"
        )


class _HMRCVecEnv(SimulatorVecEnvBase):
    _per_env = 1  # sub-envs per simulated env

    def __init__(self, scenario: str | HMRCParams, num_envs: int, observation_space, action_space, **kwargs: Any):
        self.venv = HMRCVectorEnv(scenario, num_envs, **kwargs)
        self.params = self.venv.params
        super().__init__(num_envs * self._per_env, observation_space, action_space)
        self._ret = np.zeros(self.num_envs)
        self._len = np.zeros(self.num_envs, dtype=np.int64)
        self._t0 = time.perf_counter()
        self._actions: np.ndarray | None = None

    def _seed_list(self) -> int | None:
        """The simulated envs' base seed: ``VecEnv.seed(s)`` sets sub-env j to ``s + j``, so sub-env 0
        holds ``s``; simulated env b then gets ``s + b`` (also when it has N robot sub-envs)."""
        return None if self._seeds[0] is None else int(self._seeds[0])

    def reset(self):
        obs = self.venv.reset(self._seed_list())
        self._reset_seeds()
        self._ret[:] = 0.0
        self._len[:] = 0
        return self._obs(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        obs, rewards, _, done, final = self.venv.step(self._forces(self._actions))
        r = self._rewards(rewards)
        d = np.repeat(done, self._per_env)
        self._ret += r
        self._len += 1
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if d.any():
            final_obs = self._obs(final)
            t = round(time.perf_counter() - self._t0, 6)
            for j in np.flatnonzero(d).tolist():
                infos[j]["TimeLimit.truncated"] = True
                infos[j]["terminal_observation"] = final_obs[j]
                infos[j]["episode"] = {"r": float(self._ret[j]), "l": int(self._len[j]), "t": t}
            self._ret[d] = 0.0
            self._len[d] = 0
        return self._obs(obs), r.astype(np.float32), d, infos


class JointVecEnv(_HMRCVecEnv):
    """B whole tasks; action ``(B, N dim)`` forces [N]; ``HMRCVectorEnv`` keyword arguments."""

    def __init__(self, scenario: str | HMRCParams = "paper", num_envs: int = 8, **kwargs: Any) -> None:
        _check_count_keyword("JointVecEnv", kwargs)
        v = HMRCVectorEnv(scenario, 1, **kwargs)
        super().__init__(scenario, num_envs, v.single_observation_space, v.single_action_space, **kwargs)

    def _obs(self, obs: np.ndarray) -> np.ndarray:
        return obs

    def _forces(self, actions: np.ndarray) -> np.ndarray:
        return actions

    def _rewards(self, rewards: np.ndarray) -> np.ndarray:
        return rewards[:, 0] if self.params.cost == "team" else rewards.sum(axis=1)


class SharedVecEnv(_HMRCVecEnv):
    """B x N robot sub-envs; observation ``[common obs, one-hot robot id]``; action ``(B N, dim)``."""

    def __init__(self, scenario: str | HMRCParams = "paper", num_envs: int = 8, **kwargs: Any) -> None:
        _check_count_keyword("SharedVecEnv", kwargs)
        v = HMRCVectorEnv(scenario, 1, **kwargs)
        self._per_env = N = v.n_robots
        obs_space = gymnasium.spaces.Box(-np.inf, np.inf, (v.n_obs + N,), np.float32)
        lim = v.params.force_limit
        act_space = gymnasium.spaces.Box(-lim, lim, (v.dim,), np.float32)
        self._eye = np.eye(N, dtype=np.float32)
        super().__init__(scenario, num_envs, obs_space, act_space, **kwargs)

    def _obs(self, obs: np.ndarray) -> np.ndarray:
        B, N = obs.shape[0], self._per_env
        out = np.empty((B, N, obs.shape[1] + N), dtype=np.float32)
        out[:, :, : obs.shape[1]] = obs[:, None, :]
        out[:, :, obs.shape[1] :] = self._eye
        return out.reshape(B * N, -1)

    def _forces(self, actions: np.ndarray) -> np.ndarray:
        return np.asarray(actions).reshape(self.venv.num_envs, -1)

    def _rewards(self, rewards: np.ndarray) -> np.ndarray:
        return rewards.reshape(-1)


class RobotVecEnv(SimulatorVecEnvBase):
    """Robot ``robot``'s single-agent view of B envs, for independent learners: the other robots
    act through frozen co-players (``others[j]`` for robot j, a :class:`CoPlayer` such as
    ``agents.sb3_common.Controller``; ``None`` applies zero force).

    Observation: the common raw observation; action: this robot's force ``(B, dim)`` [N]; reward:
    this robot's (the team reward in team scenarios). Same-step auto-reset, ``TimeLimit.truncated``,
    ``terminal_observation`` and ``episode`` infos, as the other adapters.
    """

    def __init__(
        self,
        scenario: str | HMRCParams,
        num_envs: int,
        robot: int,
        others: list[CoPlayer | None] | None = None,
        **kwargs: Any,
    ) -> None:
        _check_count_keyword("RobotVecEnv", kwargs)
        self.venv = HMRCVectorEnv(scenario, num_envs, **kwargs)
        self.params = p = self.venv.params
        if not 0 <= robot < p.n_robots:
            raise ValueError(f"robot={robot} is invalid: expected 0 <= robot < n_robots={p.n_robots}")
        self.robot, self.dim = robot, p.dim
        self.others: list[CoPlayer | None] = list(others) if others is not None else [None] * p.n_robots
        obs_space = gymnasium.spaces.Box(-np.inf, np.inf, (self.venv.n_obs,), np.float32)
        act_space = gymnasium.spaces.Box(-p.force_limit, p.force_limit, (p.dim,), np.float32)
        super().__init__(num_envs, obs_space, act_space)
        self._obs = np.zeros((num_envs, self.venv.n_obs), np.float32)
        self._start = np.ones(num_envs, bool)
        self._ret = np.zeros(num_envs)
        self._len = np.zeros(num_envs, dtype=np.int64)
        self._actions: np.ndarray | None = None
        self._t0 = time.perf_counter()

    def set_others(self, others: list[CoPlayer | None]) -> None:
        self.others = list(others)

    def reset(self):
        seeds = self._seeds
        seed = None if all(s is None for s in seeds) else [int(s) for s in seeds]
        self._reset_seeds()
        self._obs = self.venv.reset(seed)
        for c in self.others:
            if c is not None:
                c.reset()
        self._start[:] = True
        self._ret[:] = 0.0
        self._len[:] = 0
        return self._obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        B, d = self.num_envs, self.dim
        u = np.zeros((B, self.params.n_robots * d))
        for j in range(self.params.n_robots):
            sl = slice(j * d, (j + 1) * d)
            if j == self.robot:
                u[:, sl] = np.asarray(self._actions, dtype=np.float64).reshape(B, d)
            elif self.others[j] is not None:
                u[:, sl] = self.others[j](self._obs, self._start)
        obs, rewards, _, done, final = self.venv.step(u)
        r = rewards[:, self.robot]
        self._ret += r
        self._len += 1
        infos: list[dict[str, Any]] = [{} for _ in range(B)]
        for b in np.flatnonzero(done).tolist():
            infos[b] = {
                "TimeLimit.truncated": True,
                "terminal_observation": final[b],
                "episode": {
                    "r": float(self._ret[b]),
                    "l": int(self._len[b]),
                    "t": round(time.perf_counter() - self._t0, 6),
                },
            }
        self._ret[done] = 0.0
        self._len[done] = 0
        self._obs, self._start = obs, done.copy()
        return obs, r.astype(np.float32), done.copy(), infos
