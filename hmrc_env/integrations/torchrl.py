"""A native, batched TorchRL env: B episodes as one multi-agent ``EnvBase`` (``pip install -e ".[torchrl]"``).

``PettingZooWrapper(parallel_env(...))`` steps one episode at a time and converts every agent's
entries at every step; :class:`HMRCTorchRLEnv` steps ``num_envs`` episodes together on the batched
simulator, with the wrapper's keys, so code written for one runs on the other::

    from hmrc_env.integrations.torchrl import HMRCTorchRLEnv

    env = HMRCTorchRLEnv("paper", num_envs=64, normalize=True)
    td = env.rollout(800)                 # batch (64, 800)
    td["next", "robot", "info", "J_ratio"][:, -1]   # each episode's J/J*
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from hmrc_env.batch import Episodes
from hmrc_env.params import HMRCParams

__all__ = ["HMRCTorchRLEnv"]

GROUP = "robot"  # the group PettingZooWrapper puts robot_0 ... robot_{N-1} in


class HMRCTorchRLEnv(EnvBase):
    """``num_envs`` episodes of one scenario, as TorchRL's ``PettingZooWrapper`` lays out one.

    * Batch size ``(num_envs,)``; the robots are the group ``"robot"`` of shape ``(num_envs, N)``.
    * Keys (those of ``PettingZooWrapper(parallel_env(..., info="episode"), return_state=True,
      use_mask=False)``, with a batch dimension in front):
      ``("robot", "observation")`` ``(B, N, n_obs)``, ``("robot", "action")`` ``(B, N, dim)``,
      ``("robot", "reward")`` ``(B, N, 1)``, ``("robot", "info", k)`` ``(B, N)`` for ``k`` in
      ``J`` and, with ``optimum_info``, ``J_star`` and ``J_ratio``; ``done``/``terminated``/
      ``truncated`` at the root ``(B, 1)`` and in the group ``(B, N, 1)``; ``state`` ``(B, n_state)``
      (the ``ParallelEnv``'s ``state()``). All float32 (bool for the done flags).
    * Values: what the ``ParallelEnv`` gives (rounded to float32, as the wrapper does). Env b is
      seeded with ``seed + b`` (:meth:`set_seed`), so it draws what
      ``parallel_env(...).reset(seed=seed + b)`` draws, and with the same forces returns the same
      observations, rewards and J.
    * Episodes end by truncation at the horizon; TorchRL resets them (``"_reset"``, as its
      collectors and ``rollout`` do), others go on. Forces beyond the action box are clipped
      (saturation); NaN or inf raise ``ValueError``.

    Keywords: the ``ParallelEnv``'s (``max_cycles``, ``normalize``, ``force_scale``, ``reward_unit``,
    ``optimum_info``, ``observation``, ``agent_obs``, ``memory_budget_gib`` and any ``HMRCParams`` field), checked
    alike, plus ``device``. The infos are the ``ParallelEnv``'s ``info="episode"`` ones, the only
    level (``info="full"`` is refused).
    """

    batch_locked = True

    def __init__(
        self,
        scenario: str | HMRCParams = "paper",
        num_envs: int = 1,
        *,
        device: torch.device | str = "cpu",
        **kwargs: Any,
    ) -> None:
        self._episodes = e = Episodes(num_envs, scenario, **kwargs)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.params = p = e.params
        self.scenario = scenario if isinstance(scenario, str) else "custom"
        B, N, d = num_envs, p.n_robots, p.dim
        L = e.sim.layout
        self.n_state = L.n + L.n_u
        dev = self.device

        def real(*shape: int) -> Unbounded:
            return Unbounded(shape=(B, *shape), dtype=torch.float32, device=dev)

        def flag(*shape: int) -> Categorical:
            return Categorical(n=2, shape=(B, *shape), dtype=torch.bool, device=dev)

        keys = ("J", "J_star", "J_ratio") if e.optimum_info else ("J",)
        info = Composite({k: real(N) for k in keys}, shape=(B, N), device=dev)
        group = Composite(observation=real(N, e.n_agent_obs), info=info, shape=(B, N))
        self.observation_spec = Composite({GROUP: group, "state": real(self.n_state)}, shape=(B,))
        box = Bounded(-e.bound, e.bound, shape=(B, N, d), dtype=torch.float32, device=dev)
        self.action_spec = Composite({GROUP: Composite(action=box, shape=(B, N))}, shape=(B,))
        self.reward_spec = Composite({GROUP: Composite(reward=real(N, 1), shape=(B, N))}, shape=(B,))
        done = {k: flag(1) for k in ("done", "terminated", "truncated")}
        group_done = Composite({k: flag(N, 1) for k in ("done", "terminated", "truncated")}, shape=(B, N))
        self.done_spec = Composite({**done, GROUP: group_done}, shape=(B,))
        self._group_map = {GROUP: [f"robot_{i}" for i in range(N)]}
        self._started = False

    @property
    def group_map(self) -> dict[str, list[str]]:
        """``{"robot": ["robot_0", ...]}``, as ``PettingZooWrapper`` names the agents."""
        return self._group_map

    # ------------------------------------------------------------------------------ EnvBase
    def _set_seed(self, seed: int | None) -> None:
        self._episodes.seed(seed)  # env b from seed + b; unseeded envs draw fresh entropy at reset

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        if kwargs:
            raise TypeError(f"unknown reset argument(s) {sorted(kwargs)}")
        e, B = self._episodes, self.batch_size[0]
        masks = []  # TorchRL asks for some envs with "_reset", at the root or in the group; else all
        if tensordict is not None:
            masks = [
                m.reshape(B, -1).any(dim=1)
                for k in ("_reset", (GROUP, "_reset"))
                if (m := tensordict.get(k, None)) is not None
            ]
        self._started = True
        e.reset(np.flatnonzero(torch.stack(masks).any(dim=0).cpu().numpy()) if masks else np.arange(B))
        return self._out(None, np.zeros(B, dtype=bool))

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        e, B = self._episodes, self.batch_size[0]
        if not self._started:
            raise RuntimeError("step() called before reset()")
        ended = np.flatnonzero(e.ended)
        if ended.size:
            raise RuntimeError(f"env(s) {ended.tolist()} ended: reset them first (TorchRL's '_reset' key)")
        a = tensordict.get((GROUP, "action")).detach().cpu().numpy().reshape(B, e.n_joint)
        _, res = e.advance(e.forces(a))
        return self._out(e.rewards(res.costs), res.truncated)  # costs (B, N): each robot's (or the team's)

    def _out(self, rewards: np.ndarray | None, truncated: np.ndarray) -> TensorDictBase:
        """The tensordict of every env's current observation, state, infos and done flags (and
        rewards ``(B, N)`` after a step)."""
        e, B, N = self._episodes, self.batch_size[0], self.params.n_robots
        dev = self.device

        def per_robot(x: np.ndarray) -> torch.Tensor:  # (B,) -> (B, N), float32
            return torch.as_tensor(np.asarray(x, np.float32), device=dev)[:, None].expand(B, N).contiguous()

        obs = torch.as_tensor(e.observe_agents(), device=dev)
        state = torch.as_tensor(e.state(), device=dev)
        info = {k: per_robot(v) for k, v in e.infos().items()}
        trunc = torch.as_tensor(truncated, device=dev)[:, None]
        group = {
            "observation": obs,
            "info": TensorDict(info, batch_size=(B, N), device=dev),
            "done": trunc[:, None].expand(B, N, 1).contiguous(),
            "terminated": torch.zeros(B, N, 1, dtype=torch.bool, device=dev),
            "truncated": trunc[:, None].expand(B, N, 1).contiguous(),
        }
        if rewards is not None:
            group["reward"] = torch.as_tensor(np.asarray(rewards, np.float32), device=dev)[..., None]
        out = {
            GROUP: TensorDict(group, batch_size=(B, N), device=dev),
            "state": state,
            "done": trunc,
            "terminated": torch.zeros(B, 1, dtype=torch.bool, device=dev),
            "truncated": trunc.clone(),
        }
        return TensorDict(out, batch_size=(B,), device=dev)
