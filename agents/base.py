"""The one small protocol every HMRC agent implements, so one evaluator runs them all.

An episode calls the protocol in this order (``hmrc_env.rollout.rollout`` is the project's one
implementation of the loop, ``train.evaluate.run_episode`` runs an agent through it; write your own
only to drive an agent from another framework)::

    obs, infos = env.reset(seed=seed)
    agent.reset(seed, EnvConfig.from_env(env), env=env if agent.privileged else None)
    while env.agents:
        actions = agent.act(obs)
        next_obs, rewards, terms, truncs, infos = env.step(actions)
        agent.observe(Transition(obs, actions, rewards, next_obs, terms, truncs, infos))
        obs = next_obs

``reset`` starts an episode; a learner keeps what it learned across resets. Only agents that set
``privileged = True`` (oracles) are handed the env, to read the true model; every other agent sees
only :class:`EnvConfig`, the observations and its rewards.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from hmrc_env.rollout import Transition

if TYPE_CHECKING:
    import gymnasium

    from hmrc_env.parallel import HMRCParallelEnv

__all__ = ["Agent", "EnvConfig", "SB3PredictAdapter", "Transition", "save_npz_atomic", "unwrap_parallel"]


def unwrap_parallel(env: Any) -> Any:
    """The ``HMRCParallelEnv`` behind ``env``: itself, a wrapper's ``unwrapped``, or the one the
    single-agent view ``HMRCJointEnv`` wraps (its ``par``). Anything else is returned as it is."""
    base = getattr(env, "unwrapped", env)
    return getattr(base, "par", base)


@dataclass(frozen=True)
class EnvConfig:
    """What every robot may know about the task: the public configuration of the env.

    It holds the cost weights, the robots' own reference generator (they designed it), sizes,
    spaces and timing, never the human or the object (m, Kp, Kd, U1, V1 stay hidden): see
    docs/design.md ("Information structure").
    """

    scenario: str
    agents: tuple[str, ...]
    n_robots: int
    dim: int
    dt: float
    n_steps: int
    force_limit: float
    cost: str  # "team" or "individual"
    q_pos: np.ndarray  # (N,) each robot's weight on |x - xd1|^2 (all equal in team scenarios)
    q_vel: np.ndarray  # (N,)
    R: np.ndarray  # (N,) force weights
    U2: np.ndarray  # robots' reference generator
    V2: np.ndarray
    observation: str  # "output" ([y, forces]) or "state" ([z, forces])
    n_y: int  # length of the y (or z) block at the front of each observation
    obs_noise_std: np.ndarray  # per entry of y
    observation_space: gymnasium.spaces.Box
    action_space: gymnasium.spaces.Box

    def require_output(self, agent: str) -> None:
        """Raise unless the observation is the robots' output y (``observation="output"``)."""
        if self.observation != "output":
            raise ValueError(
                f"observation={self.observation!r} is invalid for {agent}: it reads y, expected observation='output'"
            )

    @classmethod
    def from_env(cls, env: Any) -> EnvConfig:
        """Build from any HMRC env or a wrapper around one (looked through by :func:`unwrap_parallel`)."""
        base = unwrap_parallel(env)
        p = base.params
        a0 = base.possible_agents[0]
        return cls(
            scenario=base.scenario,
            agents=tuple(base.possible_agents),
            n_robots=p.n_robots,
            dim=p.dim,
            dt=p.dt,
            n_steps=p.n_steps,
            force_limit=p.force_limit,
            cost=p.cost,
            q_pos=np.array(p.q_pos_per_robot, dtype=float),
            q_vel=np.array(p.q_vel_per_robot, dtype=float),
            R=np.array(p.R_resolved, dtype=float),
            U2=p.U2,
            V2=p.V2,
            observation=base.observation,
            n_y=base.simulator.n_obs - p.n_robots * p.dim,
            obs_noise_std=p.obs_noise_std,
            observation_space=base.observation_space(a0),
            action_space=base.action_space(a0),
        )


class Agent:
    """Base class of the protocol. Subclasses implement :meth:`reset` and :meth:`act`; online
    learners also :meth:`observe`, :meth:`save` and :meth:`load`."""

    #: Registry name, used in result tables.
    name: ClassVar[str] = "agent"
    #: Oracles set this: the evaluator then passes the env to :meth:`reset`.
    privileged: ClassVar[bool] = False

    def reset(self, seed: int | None, config: EnvConfig, env: HMRCParallelEnv | None = None) -> None:
        """Start an episode. ``env`` is given only to privileged agents."""
        raise NotImplementedError

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Forces [N] for every agent in ``observations`` (float32 arrays of shape ``(dim,)``)."""
        raise NotImplementedError

    def observe(self, transition: Transition) -> None:
        """Online-learning hook, called after every step. Default: nothing to learn."""

    def save(self, path: str | Path) -> None:
        raise NotImplementedError(f"{type(self).__name__} has no learned state to save")

    def load(self, path: str | Path) -> None:
        raise NotImplementedError(f"{type(self).__name__} has no learned state to load")

    def diagnostics(self) -> dict[str, Any]:
        """Per-run diagnostics for the evaluator's report (e.g. divergence). Default: none."""
        return {}


class SB3PredictAdapter:
    """Wraps an :class:`Agent` in SB3's ``predict`` signature for the single-agent (joint) view.

    ``predict(obs)`` takes the joint observation of ``hmrc_env.gym_env.HMRCJointEnv`` (every robot
    sees the same vector) and returns the concatenated forces. The agent keeps per-episode state,
    so one adapter serves one env: pass a single observation or a batch of one;
    ``episode_start`` (as SB3 passes it) resets the agent.
    """

    def __init__(self, agent: Agent, env: Any, seed: int | None = None) -> None:
        self.agent, self.env, self.seed = agent, env, seed
        self.config = EnvConfig.from_env(env)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation, dtype=np.float32)
        batched = obs.ndim == 2
        if batched and obs.shape[0] != 1:
            raise ValueError(f"observation has batch size {obs.shape[0]}: this adapter drives one env (batch of 1)")
        row = obs[0] if batched else obs
        if episode_start is not None and bool(np.asarray(episode_start).reshape(-1)[0]):
            self.agent.reset(self.seed, self.config, unwrap_parallel(self.env) if self.agent.privileged else None)
        acts = self.agent.act({a: row for a in self.config.agents})
        joint = np.concatenate([np.asarray(acts[a], dtype=np.float32).reshape(-1) for a in self.config.agents])
        return (joint[None] if batched else joint), state


def save_npz_atomic(path: str | Path, **arrays: np.ndarray) -> None:
    """``np.savez`` to ``path`` through a temporary file in the same folder, renamed into place, so a
    crash never leaves a half-written file (learners' ``save``; no pickles)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
