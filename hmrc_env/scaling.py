"""The learner-friendly units of ``hmrc_v0`` (``normalize=True``): the same physics, O(1) numbers.

Off-the-shelf learners start with unit-variance actions and assume O(1) observations. In SI units
the default action box is +-100 N, 13 times the optimum's peak force on ``paper`` (7.8 N), and the
force cost of random unit-scale actions swamps the task. The normalised view changes only units:

* action ``a`` in ``[-1, 1]^dim`` is the force ``f = force_scale * a`` [N] (``force_scale`` 10 N by
  default, above the optimum's peak on every preset except ``noisy``, whose 3 N limit binds anyway);
  ``a`` beyond +-1 is clipped to +-1, then the scenario's ``force_limit`` applies as usual;
* observations are divided entrywise by :attr:`Scaling.obs`: velocities by ``x_scale / (1 s)``,
  positions and reference states by ``x_scale = max |x_start - x_target|`` (the start distance,
  0.2 m on ``paper``), forces by ``force_scale``;
* rewards are the exact negative cost in units of ``cost_unit = J*_nominal / n_steps``, the
  optimum's mean cost per step of the nominal episode. On a fixed-system scenario an episode's
  mean reward per step is then exactly ``-J/J*``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hmrc_env import model
from hmrc_env.optimum import cached_reference
from hmrc_env.params import HMRCParams

__all__ = ["FORCE_SCALE", "Scaling"]

FORCE_SCALE = 10.0  # N per action unit in the normalised view


@dataclass(frozen=True, eq=False)
class Scaling:
    """Unit conversions of the normalised view (see the module docstring).

    ``force``: newtons per action unit; ``obs``: ``(n_obs,)`` divisors of the SI observation;
    ``cost_unit``: the cost of one reward unit (reward = -cost / cost_unit).
    """

    force: float
    obs: np.ndarray
    cost_unit: float

    @classmethod
    def of(cls, params: HMRCParams, observation: str, force_scale: float = FORCE_SCALE) -> Scaling:
        """The scaling of ``params`` for observation kind ``"output"`` or ``"state"``."""
        if isinstance(force_scale, bool) or not isinstance(force_scale, int | float) or not force_scale > 0:
            raise ValueError(f"force_scale={force_scale!r} is invalid: expected a positive number of newtons")
        if not np.isfinite(force_scale):
            raise ValueError(f"force_scale={force_scale!r} is invalid: expected a finite number of newtons")
        L = model.layout(params)
        x_scale = float(np.max(np.abs(np.asarray(params.x_start - params.x_target, float))))
        if x_scale == 0:
            x_scale = 1.0  # started on the target: keep SI positions
        n_z = L.n if observation == "state" else L.n_y
        obs = np.full(n_z + L.n_u, x_scale)
        obs[L.vel] = x_scale / 1.0  # metres per second over the 1 s time unit
        obs[n_z:] = float(force_scale)
        nominal = params if params.randomization is None else params.replace(randomization=None)
        ref = cached_reference(nominal)
        return cls(float(force_scale), obs.astype(np.float32), ref.J_star / params.n_steps)

    def forces(self, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(force_scale * clip(a, -1, 1), |a| > 1)`` elementwise, for actions ``a`` (any shape)."""
        return self.force * np.clip(a, -1.0, 1.0), np.abs(a) > 1.0
