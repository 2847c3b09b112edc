"""The one episode loop: :func:`rollout` runs a policy through one episode of the ``ParallelEnv``.

Agents (learning within or across episodes), the evaluator, the framework helpers (RLlib's
deterministic evaluation) and the tests all run episodes through it, so an episode's cost is
computed in one place. A policy is anything with ``act(observations) -> actions`` (dicts keyed by
agent id), or a plain callable doing that; if it has ``observe``, that is called with the
:class:`Transition` of every step (online learners)::

    from hmrc_env import parallel_env
    from hmrc_env.rollout import rollout

    env = parallel_env("paper")
    ep = rollout(env, lambda obs: {a: np.zeros(1) for a in obs}, seed=0)
    ep["J"], ep["infos"]["robot_0"]["J_ratio"]     # the episode's cost, and its J/J*
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from hmrc_env.parallel import HMRCParallelEnv

__all__ = ["Transition", "rollout"]


@dataclass(frozen=True)
class Transition:
    """One parallel step, as the env returned it (dicts keyed by agent id)."""

    observations: dict[str, np.ndarray]
    actions: dict[str, np.ndarray]
    rewards: dict[str, float]
    next_observations: dict[str, np.ndarray]
    terminations: dict[str, bool]
    truncations: dict[str, bool]
    infos: dict[str, dict[str, Any]]


def rollout(
    env: HMRCParallelEnv,
    policy: Any,
    seed: int | None = None,
    *,
    start: Callable[[], None] | None = None,
    record: bool = False,
) -> dict[str, Any]:
    """Run one episode of ``env`` (an ``HMRCParallelEnv``): ``env.reset(seed=seed)``, then
    ``start()`` if given (e.g. an agent's own reset, which may read the new episode), then act /
    step / observe to the horizon.

    Returns ``J`` (minus the return: the team's, or under individual costs the sum of the
    robots'; the cost in SI units unless ``normalize``), ``costs`` (each robot's summed cost,
    minus its return, ``(N,)``), ``peak`` (largest applied ``|f_i|`` [N], ``(N,)``) and ``clipped``
    (saturated robot-steps), both from the infos of ``info="full"`` (zero with ``info="episode"``),
    ``steps``, ``wall`` [s], ``infos`` (the last step's) and, with ``record`` (``info="full"``
    only), ``trajectory``: ``x``, ``x_d``, ``x_d1``, ``human_force``, ``forces``,
    ``running_cost``, ``t`` and ``z`` ``(T+1, n)``, the model state (privileged; for figures).
    """
    if record and env.info != "full":
        raise ValueError(f"record=True needs the env's per-step infos: info={env.info!r}, expected 'full'")
    act = policy.act if hasattr(policy, "act") else policy
    observe = getattr(policy, "observe", None)
    p = env.params
    N, d = p.n_robots, p.dim
    sim = env.simulator
    t0 = time.perf_counter()
    obs, infos = env.reset(seed=seed)
    if start is not None:
        start()
    costs = np.zeros(N)
    peak = np.zeros(N)
    clipped = 0
    steps = 0
    traj: dict[str, list[Any]] = {"x": [], "x_d": [], "x_d1": [], "human_force": [], "forces": [], "cost": [0.0]}
    traj["z"] = []

    def snap(info: dict[str, Any]) -> None:
        traj["x"].append(sim.z[0, sim.layout.pos] + p.x_target)
        traj["x_d"].append(np.asarray(info["x_d"], dtype=float))
        traj["x_d1"].append(np.asarray(info["x_d1"], dtype=float))
        traj["human_force"].append(np.asarray(info["human_force"], dtype=float))
        traj["z"].append(np.array(sim.z[0, : sim.layout.n], dtype=float))

    if record:
        snap(infos[env.possible_agents[0]])
    while env.agents:
        actions = act(obs)
        next_obs, rewards, terms, truncs, infos = env.step(actions)
        if observe is not None:
            observe(Transition(obs, actions, rewards, next_obs, terms, truncs, infos))
        obs = next_obs
        step_cost = np.array([-rewards[a] for a in env.possible_agents])
        costs += step_cost
        if "force" in infos[env.possible_agents[0]]:  # info="full"
            f = np.stack([infos[a]["force"] for a in env.possible_agents]).astype(float)
            peak = np.maximum(peak, np.linalg.norm(f, axis=1))
            clipped += sum(bool(infos[a]["force_clipped"]) for a in env.possible_agents)
        steps += 1
        if record:
            snap(infos[env.possible_agents[0]])
            traj["forces"].append(f.reshape(N, d))
            traj["cost"].append(traj["cost"][-1] + (step_cost[0] if p.cost == "team" else step_cost.sum()))
    wall = time.perf_counter() - t0
    J = float(costs[0] if p.cost == "team" else costs.sum())
    out = {"J": J, "costs": costs, "peak": peak, "clipped": clipped, "steps": steps, "wall": wall, "infos": infos}
    if record:
        arrays = {k: np.asarray(v, dtype=float) for k, v in traj.items()}
        arrays["running_cost"] = arrays.pop("cost")
        arrays["t"] = np.arange(steps + 1) * p.dt
        out["trajectory"] = arrays
    return out
