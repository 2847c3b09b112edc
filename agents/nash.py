"""The feedback Nash equilibrium of ``individual_costs`` as an agent (privileged oracle).

The equilibrium itself (finite-horizon coupled recursion, stationary Lyapunov iteration, best
responses, the robots' Nash costs) is computed in :mod:`hmrc_env.optimum`, the benchmark's ground
truth; :class:`NashAgent` applies its gains. In team scenarios every robot's cost is the team cost
and the equilibrium is the team optimum.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from agents.base import EnvConfig
from agents.optimum import OptimumAgent
from hmrc_env.lq import finite_horizon_nash, stationary_nash
from hmrc_env.model import SampledSystem
from hmrc_env.optimum import nash_costs
from hmrc_env.params import HMRCParams

__all__ = ["NashAgent", "nash_costs"]


class NashAgent(OptimumAgent):
    """Every robot plays its feedback Nash equilibrium gain, ``u_k = -K_k z_k`` (privileged oracle).

    Like :class:`~agents.optimum.OptimumAgent` (full state from the env, the current period's
    gain), with the gains of :func:`finite_horizon_nash` (``horizon="finite"``, default) or of
    :func:`stationary_nash` of the current period's system (``"stationary"``). Under
    ``cost="individual"`` robot i's episode cost equals ``z0' P_i,0 z0``; in team scenarios the
    equilibrium is the team optimum. ``diagnostics()["predicted_costs"]`` holds the robots'
    predicted costs (finite horizon only).
    """

    name: ClassVar[str] = "nash"

    def _solve(self, params: HMRCParams, systems: list[SampledSystem]) -> np.ndarray:
        self._params_cost = params.cost
        if self.horizon == "finite":
            K, P = finite_horizon_nash(systems, params.n_steps, params)
            self._P0_robots: np.ndarray | None = P[0]
            return K
        self._P0_robots = None
        cache: dict[int, np.ndarray] = {}
        for s in systems:
            if id(s) not in cache:
                cache[id(s)] = stationary_nash(s, params)[0]
        return np.stack([cache[id(systems[min(k, len(systems) - 1)])] for k in range(params.n_steps)])

    def reset(self, seed: int | None, config: EnvConfig, env: Any = None) -> None:
        self.predicted_costs = np.full(config.n_robots, np.nan)  # set by _predict at a fresh episode
        super().reset(seed, config, env)

    def _predict(self, z0: np.ndarray) -> float:
        if self._P0_robots is None:
            return float("nan")
        self.predicted_costs = np.einsum("i,rij,j->r", z0, self._P0_robots, z0)
        # The evaluator's J: the team cost, or the sum of the robots' costs.
        return float(self.predicted_costs[0] if self._params_cost == "team" else self.predicted_costs.sum())

    def diagnostics(self) -> dict[str, Any]:
        return {"predicted_cost": self.predicted_cost, "predicted_costs": self.predicted_costs.tolist()}
