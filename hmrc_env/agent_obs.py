"""Per-robot observations (``agent_obs="own"``): what a policy shared by the robots needs.

By default (``agent_obs="common"``) every robot sees the same vector ``[y, f_0, ..., f_{N-1}]``
(``y`` the paper's output, ``f_j`` robot j's previous force), so a policy shared by the robots
(parameter sharing, BenchMARL's default) must give every robot the same action. With
``agent_obs="own"`` robot i sees its own view, as PettingZoo's and BenchMARL's conventions for
parameter sharing have it (SuperSuit's ``agent_indicator_v0`` appends a one-hot agent id)::

    [y, f_i, f_{i+1}, ..., f_{N-1}, f_0, ..., f_{i-1}, onehot(i)]

its own previous force first, the others' in cyclic order after it, then its one-hot id (N
entries). The first ``n_y + N dim`` entries are a permutation of the common vector's (in the same
units, ``normalize`` or not); the id is 0 or 1.
"""

from __future__ import annotations

import numpy as np

__all__ = ["AGENT_OBS", "AgentView"]

#: The ``agent_obs`` choices: one vector for every robot, or each robot's own (above).
AGENT_OBS = ("common", "own")


class AgentView:
    """The ``"own"`` view of ``n_robots`` robots of force dimension ``dim``, from the common
    observation of length ``n_common`` (whose last ``n_robots dim`` entries are the forces)."""

    def __init__(self, n_common: int, n_robots: int, dim: int) -> None:
        N, d = n_robots, dim
        n_head = n_common - N * d  # y (or z with observation="state")
        rows = []
        for i in range(N):
            order = [(i + j) % N for j in range(N)]  # own first, then cyclic
            forces = [n_head + r * d + c for r in order for c in range(d)]
            rows.append(np.r_[np.arange(n_head), forces])
        self.gather = np.array(rows, dtype=np.intp)  # (N, n_common)
        self.n_robots, self.n_common = N, n_common
        self.n_obs = n_common + N
        self._eye = np.eye(N, dtype=np.float32)

    def __call__(self, o: np.ndarray) -> np.ndarray:
        """Each robot's view ``(..., N, n_obs)`` float32 of common observations ``o (..., n_common)``."""
        N = self.n_robots
        out = np.empty((*o.shape[:-1], N, self.n_obs), np.float32)
        out[..., : self.n_common] = o[..., self.gather]
        out[..., self.n_common :] = self._eye
        return out
