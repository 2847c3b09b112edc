"""Stable-Baselines3 ``VecEnv`` adapters over the batched core :class:`~hmrc_env.batch.Episodes`
(needs the ``sb3`` extra).

* :class:`JointVecEnv`: B sub-envs, each one whole task; the action is every robot's force
  (centralised control). Reward: the team reward (the sum of the robots' under individual costs).
* :class:`SharedVecEnv`: B x N sub-envs, one per (env, robot) pair, for parameter sharing. Each
  robot sees the env's ``agent_obs="own"`` view (its own force first, its one-hot id last), so a
  shared policy can still give robots with different R_i different forces; the action is that
  robot's force; the reward is that robot's. Sub-env ``b * N + i`` is robot i of env b.
* :class:`RobotVecEnv`: B sub-envs seen by one robot (independent learners); the other robots act
  through frozen co-players (:class:`CoPlayer`, e.g. ``agents.sb3_common.Controller``).

Every adapter takes the env's options as keywords (``observation``, ``agent_obs``, ``max_cycles``,
``normalize``, ``force_scale``, ``reward_unit``, ``optimum_info``, ``memory_budget_gib`` and any
``HMRCParams`` field), checked by the core; an unknown keyword is a ``TypeError`` naming it. With
``normalize=True`` actions, observations and rewards are in the env's learner units
(:mod:`hmrc_env.scaling`): an episode's mean reward per step is then -J/J* on a fixed-system scenario.

All are same-step auto-resetting, set ``TimeLimit.truncated`` and ``terminal_observation`` at the
horizon (so SB3 bootstraps through truncation), report ``episode`` (return, length, time; and
``J_ratio`` with ``optimum_info=True``) as ``VecMonitor`` would, and honour ``VecEnv.seed`` (env b
is seeded with ``seed + b``).
"""

from __future__ import annotations

import time
from typing import Any, Protocol

import gymnasium
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from hmrc_env.batch import Episodes
from hmrc_env.params import HMRCParams

__all__ = ["CoPlayer", "JointVecEnv", "RobotVecEnv", "SharedVecEnv", "SimulatorVecEnvBase"]

#: The adapters' defaults that differ from the env's (``hmrc_env.options.EnvOptions``): the SB3
#: infos hold no J*, so it is solved only when asked for (``optimum_info=True``).
_OPTIONS: dict[str, Any] = {"optimum_info": False}


class CoPlayer(Protocol):
    """A frozen policy of one robot for :class:`RobotVecEnv`: raw SI observations ``(B, n_obs)`` and
    episode starts ``(B,)`` -> that robot's forces ``(B, dim)`` [N]; ``reset`` forgets history."""

    def reset(self) -> None: ...

    def __call__(self, obs: np.ndarray, episode_start: np.ndarray) -> np.ndarray: ...


def _episodes(cls: str, scenario: str | HMRCParams, num_envs: int, kwargs: dict[str, Any]) -> Episodes:
    """The core of an adapter: ``Episodes`` with the adapter's defaults and ``kwargs`` over them.
    ``n_envs`` is the config key (and SB3's ``make_vec_env`` argument); the adapters take the
    gymnasium / ``VecEnv.num_envs`` name: say so instead of failing as an unknown physics field."""
    if "n_envs" in kwargs:
        raise TypeError(
            f"{cls}(..., n_envs={kwargs['n_envs']!r}): the number of copies is the keyword num_envs "
            "(n_envs is the name of the config key and of SB3's make_vec_env argument)"
        )
    if "info" in kwargs:
        raise TypeError(f"{cls}(..., info={kwargs['info']!r}): the SB3 adapters' infos are fixed (no info option)")
    return Episodes(num_envs, scenario, **{**_OPTIONS, **kwargs})


class SimulatorVecEnvBase(VecEnv):
    """The ``VecEnv`` plumbing of every adapter whose sub-envs live in one batched core
    (``self.episodes``): same-step auto-reset, episode statistics; attributes are the adapter's
    own, there are no per-env methods. Subclasses give the views (``_obs``, ``_forces``,
    ``_rewards``) and ``_per_env``, the sub-envs per simulated env."""

    render_mode = None
    _per_env = 1

    def __init__(self, episodes: Episodes, observation_space, action_space) -> None:
        self.episodes = e = episodes
        self.params, self.scaling = e.params, e.scaling
        super().__init__(e.num_envs * self._per_env, observation_space, action_space)
        self._ret = np.zeros(self.num_envs)
        self._len = np.zeros(self.num_envs, dtype=np.int64)
        self._t0 = time.perf_counter()
        self._actions: np.ndarray | None = None

    # -------------------------------------------------------------------------- the views
    def _obs(self) -> np.ndarray:
        raise NotImplementedError

    def _forces(self, actions: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _rewards(self, cost: np.ndarray, res: Any) -> np.ndarray:
        raise NotImplementedError

    def _robot_rewards(self, cost: np.ndarray, res: Any) -> np.ndarray:
        """``(B, N)`` every robot's reward: the team's (every robot's), or each robot's own."""
        if res.team_cost is not None:
            return np.repeat(self.episodes.rewards(cost)[:, None], self.params.n_robots, axis=1)
        return self.episodes.rewards(res.robot_costs)

    # -------------------------------------------------------------------------- VecEnv
    def _seed(self) -> int | list[int] | None:
        """The simulated envs' base seed: ``VecEnv.seed(s)`` sets sub-env j to ``s + j``, so sub-env 0
        holds ``s``; simulated env b then gets ``s + b`` (also when it has N robot sub-envs)."""
        return None if self._seeds[0] is None else int(self._seeds[0])

    def reset(self):
        e = self.episodes
        e.seed(self._seed())
        self._reset_seeds()
        e.reset()
        self._ret[:] = 0.0
        self._len[:] = 0
        self._on_reset()
        return self._obs()

    def _on_reset(self) -> None:
        pass

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        e = self.episodes
        cost, res = e.advance(self._forces(self._actions))
        r = self._rewards(cost, res)
        done = res.truncated
        d = np.repeat(done, self._per_env)
        self._ret += r
        self._len += 1
        obs = self._obs()
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if d.any():
            ratio = e.J / e.J_star if e.optimum_info else None
            t = round(time.perf_counter() - self._t0, 6)
            for j in np.flatnonzero(d).tolist():
                infos[j]["TimeLimit.truncated"] = True
                infos[j]["terminal_observation"] = obs[j]
                infos[j]["episode"] = {"r": float(self._ret[j]), "l": int(self._len[j]), "t": t}
                if ratio is not None:
                    infos[j]["episode"]["J_ratio"] = float(ratio[j // self._per_env])
            self._ret[d] = 0.0
            self._len[d] = 0
            e.reset(np.flatnonzero(done))
            obs = self._obs()
        self._after_step(done)
        return obs, r.astype(np.float32), d, infos

    def _after_step(self, done: np.ndarray) -> None:
        pass

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise AttributeError(f"{type(self).__name__} sub-envs share one simulator: cannot set {attr_name!r} per env")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        raise AttributeError(f"{type(self).__name__} has no per-env methods (asked for {method_name!r})")

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


def _box(n: int) -> gymnasium.spaces.Box:
    return gymnasium.spaces.Box(-np.inf, np.inf, (n,), np.float32)


class JointVecEnv(SimulatorVecEnvBase):
    """B whole tasks; action ``(B, N dim)``: forces [N], or force units with ``normalize``;
    observation ``(B, n_obs)`` (``agent_obs="own"``: every robot's view, in robot order)."""

    def __init__(self, scenario: str | HMRCParams = "paper", num_envs: int = 8, **kwargs: Any) -> None:
        e = _episodes("JointVecEnv", scenario, num_envs, kwargs)
        n_obs = e.sim.n_obs if e.view is None else e.params.n_robots * e.n_agent_obs
        act = gymnasium.spaces.Box(-e.bound, e.bound, (e.n_joint,), np.float32)
        super().__init__(e, _box(n_obs), act)

    def _obs(self) -> np.ndarray:
        e = self.episodes
        return e.observe() if e.view is None else e.observe_agents().reshape(e.num_envs, -1)

    def _forces(self, actions: np.ndarray) -> np.ndarray:
        return self.episodes.forces(actions)

    def _rewards(self, cost: np.ndarray, res: Any) -> np.ndarray:
        return self.episodes.rewards(cost)


class SharedVecEnv(SimulatorVecEnvBase):
    """B x N robot sub-envs; observation: the robot's ``agent_obs="own"`` view ``[y, f_i, ...,
    onehot(i)]``; action ``(B N, dim)``; reward the robot's. ``agent_obs`` can only be ``"own"``."""

    def __init__(self, scenario: str | HMRCParams = "paper", num_envs: int = 8, **kwargs: Any) -> None:
        if kwargs.get("agent_obs", "own") != "own":
            raise ValueError(
                f"SharedVecEnv(agent_obs={kwargs['agent_obs']!r}) is invalid: expected 'own' (a policy shared "
                "by the robots needs each robot's own view and id)"
            )
        e = _episodes("SharedVecEnv", scenario, num_envs, {**kwargs, "agent_obs": "own"})
        self._per_env = e.params.n_robots
        act = gymnasium.spaces.Box(-e.bound, e.bound, (e.params.dim,), np.float32)
        super().__init__(e, _box(e.n_agent_obs), act)

    def _obs(self) -> np.ndarray:
        e = self.episodes
        return e.observe_agents().reshape(e.num_envs * self._per_env, -1)

    def _forces(self, actions: np.ndarray) -> np.ndarray:
        e = self.episodes
        return e.forces(np.asarray(actions).reshape(e.num_envs, e.n_joint))

    def _rewards(self, cost: np.ndarray, res: Any) -> np.ndarray:
        return self._robot_rewards(cost, res).reshape(-1)


class RobotVecEnv(SimulatorVecEnvBase):
    """Robot ``robot``'s single-agent view of B envs, for independent learners: the other robots
    act through frozen co-players (``others[j]`` for robot j, a :class:`CoPlayer` such as
    ``agents.sb3_common.Controller``, which sees raw SI observations and gives forces [N];
    ``None`` applies zero force).

    Observation: the common observation (``agent_obs="own"``: this robot's own view); action: this
    robot's force ``(B, dim)`` (force units with ``normalize``); reward: this robot's (the team
    reward in team scenarios). Same-step auto-reset and infos, as the other adapters.
    """

    def __init__(
        self,
        scenario: str | HMRCParams,
        num_envs: int,
        robot: int,
        others: list[CoPlayer | None] | None = None,
        **kwargs: Any,
    ) -> None:
        e = _episodes("RobotVecEnv", scenario, num_envs, kwargs)
        p = e.params
        if not 0 <= robot < p.n_robots:
            raise ValueError(f"robot={robot} is invalid: expected 0 <= robot < n_robots={p.n_robots}")
        self.robot, self.dim = robot, p.dim
        self.others: list[CoPlayer | None] = list(others) if others is not None else [None] * p.n_robots
        act = gymnasium.spaces.Box(-e.bound, e.bound, (p.dim,), np.float32)
        super().__init__(e, _box(e.n_agent_obs), act)
        self._common = np.zeros((num_envs, e.sim.n_obs), np.float32)  # the env's observation, its units
        self._start = np.ones(num_envs, bool)

    def set_others(self, others: list[CoPlayer | None]) -> None:
        self.others = list(others)

    def _seed(self) -> list[int] | None:
        seeds = self._seeds
        return None if all(s is None for s in seeds) else [int(s) for s in seeds]

    def _on_reset(self) -> None:
        for c in self.others:
            if c is not None:
                c.reset()
        self._start[:] = True

    def _obs(self) -> np.ndarray:
        e = self.episodes
        self._common = e.observe()
        return self._common if e.view is None else e.view(self._common)[:, self.robot]

    def _forces(self, actions: np.ndarray) -> np.ndarray:
        e, B, d = self.episodes, self.episodes.num_envs, self.dim
        a = np.zeros((B, e.n_joint))
        sl = slice(self.robot * d, (self.robot + 1) * d)
        a[:, sl] = np.asarray(actions, dtype=np.float64).reshape(B, d)
        u = e.forces(a)  # this robot's action checked and in newtons; the others' are added as forces
        raw = self._common if self.scaling is None else self._common * self.scaling.obs  # SI, for co-players
        for j, c in enumerate(self.others):
            if j != self.robot and c is not None:
                f = np.asarray(c(raw, self._start), dtype=np.float64).reshape(B, d)
                if not np.isfinite(f).all():
                    raise ValueError(f"co-player of robot_{j} gave a force that is not finite: {f[~np.isfinite(f)][0]}")
                u[:, j * d : (j + 1) * d] = f
        return u

    def _rewards(self, cost: np.ndarray, res: Any) -> np.ndarray:
        return self._robot_rewards(cost, res)[:, self.robot]

    def _after_step(self, done: np.ndarray) -> None:
        self._start = done.copy()
