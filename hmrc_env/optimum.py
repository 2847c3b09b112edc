"""The benchmark's ground truth and scores: J*, the zero-force cost and the score of an episode.

What a user of the env needs to score a policy, from any training loop::

    from hmrc_env.optimum import reference, score
    ref = reference(env.episode_params)       # J*, J_zero (and per-robot Nash costs)
    J / ref.J_star, score(J, ref)             # normalised cost, and the score

``J*`` of an episode is the **finite-horizon** optimum over all policies, ``z_0' P_0 z_0`` of the
backward Riccati recursion of the exact sampled problem (:func:`hmrc_env.lq.riccati_recursion`).
The episode is finite (``params.n_steps`` periods), so this and not the stationary
(infinite-horizon) solution is the true minimum: ``J / J* >= 1`` for every policy. Under
``cost="individual"`` the reference is the feedback Nash equilibrium of the sampled LQ game
(:func:`hmrc_env.lq.finite_horizon_nash`; docs/design.md, "The optimum"). The force limit is
ignored: where saturation binds (``noisy``: 3 N) ``J*`` is a lower bound that no policy attains.

The solvers are :mod:`hmrc_env.lq`; a problem they cannot pose raises
:class:`~hmrc_env.lq.ModelError`.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hmrc_env import limits, model
from hmrc_env.lq import ModelError, finite_horizon_nash, lq_stages, policy_cost, riccati_recursion
from hmrc_env.model import SampledSystem
from hmrc_env.params import HMRCParams

__all__ = [
    "ZERO_FORCE_SLACK",
    "Reference",
    "cached_reference",
    "nash_costs",
    "reference",
    "reference_cost",
    "score",
    "zero_force_cost",
]


def _check_episode_params(params: HMRCParams) -> None:
    if not isinstance(params, HMRCParams):
        raise TypeError(f"params={params!r} is invalid: expected an HMRCParams (an episode's own parameters)")
    # Before any solve: an (N dim)^2 input weight or a long horizon's values must fit the memory budget.
    limits.check_optimum_memory(params)
    if params.randomization is not None:
        raise ValueError(
            "params.randomization is set: J* depends on the episode's draw; pass the episode's own "
            "parameters (env.episode_params, or model.sample_episode(params, rng)[0])"
        )


def nash_costs(params: HMRCParams, systems: Sequence[SampledSystem] | None = None) -> np.ndarray:
    """Each robot's cost ``z0' P_i,0 z0`` at the finite-horizon feedback Nash equilibrium of one
    episode of ``params`` (its own parameters: no randomisation), from ``model.initial_state``.
    ``systems`` may pass ``model.sampled_systems(params)`` if the caller has them."""
    _check_episode_params(params)
    z0 = model.initial_state(params)
    systems = model.sampled_systems(params) if systems is None else systems
    _, P = finite_horizon_nash(systems, params.n_steps, params)
    return np.einsum("i,rij,j->r", z0, P[0], z0)


# ----------------------------------------------------------------------------------- reference values
def reference_cost(params: HMRCParams, systems: Sequence[SampledSystem] | None = None) -> float:
    """``J*`` of one episode of ``params`` (an episode's own parameters, e.g. ``env.episode_params``)
    from ``model.initial_state(params)``: exact, from the sampled system, over ``params.n_steps``.

    ``cost="team"``: the team optimum ``z0' P_0 z0`` (:func:`finite_horizon_lqr`).
    ``cost="individual"``: the sum of the robots' costs at the finite-horizon feedback Nash
    equilibrium (:func:`nash_costs`); a cooperative policy can beat it.
    ``systems`` may pass ``model.sampled_systems(params)`` (or ``env.sampled_systems()``) when the
    caller has them, to skip recomputing the matrix exponentials.
    """
    _check_episode_params(params)
    systems = model.sampled_systems(params) if systems is None else systems
    if params.cost == "individual":
        return float(np.sum(nash_costs(params, systems)))
    z0 = model.initial_state(params)
    _, P = riccati_recursion(lq_stages(systems, params), params.n_steps, gains=False)  # finite_horizon_lqr's P
    return float(z0 @ P[0] @ z0)


def zero_force_cost(params: HMRCParams, systems: Sequence[SampledSystem] | None = None) -> float:
    """``J_zero``: the episode's exact (team, or summed individual) cost with every force zero,
    from ``model.initial_state(params)``: ``sum_k z_k' Qd z_k`` with ``z_{k+1} = Ad z_k``.
    ``systems`` as for :func:`reference_cost`."""
    _check_episode_params(params)
    stages = lq_stages(model.sampled_systems(params) if systems is None else systems, params)
    n, m = stages[0][1].shape
    return policy_cost(stages, np.zeros((m, n)), model.initial_state(params), params.n_steps)


@dataclass(frozen=True, eq=False)
class Reference:
    """The exact reference values of one episode, from :func:`reference`.

    ``J_star``: the team optimum (``cost="team"``) or the sum of the robots' costs at the feedback
    Nash equilibrium (``cost="individual"``); ``J_zero``: the cost with every force zero (team, or
    summed); ``J_star_robot``: each robot's Nash cost ``(N,)`` under individual costs, else None;
    ``kind``: ``"team optimum"`` or ``"Nash equilibrium"``, for labels.
    """

    J_star: float
    J_zero: float
    J_star_robot: np.ndarray | None
    kind: str

    def ratio(self, J: float) -> float:
        """The normalised cost ``J / J*`` (1 is optimal), NaN when ``J* = 0``."""
        return J / self.J_star if self.J_star > 0 else float("nan")


def reference(params: HMRCParams, systems: Sequence[SampledSystem] | None = None) -> Reference:
    """``J*``, ``J_zero`` and the per-robot Nash costs of one episode of ``params``.

    Parameters
    ----------
    params : the episode's own parameters (``env.episode_params``; no randomisation).
    systems : ``model.sampled_systems(params)`` (or ``env.sampled_systems()``) if the caller has
        them, to skip recomputing the matrix exponentials.

    Returns
    -------
    Reference : exact values from the sampled system, over ``params.n_steps`` periods from
    ``model.initial_state(params)``.
    """
    _check_episode_params(params)
    systems = model.sampled_systems(params) if systems is None else systems
    try:
        J_zero = zero_force_cost(params, systems)
        if params.cost == "individual":
            robots = nash_costs(params, systems)
            return Reference(float(np.sum(robots)), J_zero, robots, "Nash equilibrium")
        return Reference(_at_most_zero_force(reference_cost(params, systems), J_zero), J_zero, None, "team optimum")
    except ModelError as e:
        weights = f"q_pos={params.q_pos!r}, q_vel={params.q_vel!r}, R={params.R_resolved.tolist()!r}, dt={params.dt!r}"
        raise ModelError(f"J* of these parameters cannot be computed in double precision ({weights}): {e}") from e


#: How far (relative to J_zero) rounding may put the team's J* above J_zero before it is an error.
ZERO_FORCE_SLACK = 1e-4


def _at_most_zero_force(J_star: float, J_zero: float) -> float:
    """The team optimum, at most ``J_zero``: zero force is one admissible policy, so ``J* <= J_zero``
    exactly. The two are computed along different paths (a backward Riccati recursion, a forward
    rollout), and on configurations whose cost is nearly zero their rounding was measured to put J*
    above J_zero by up to 7e-6 relative; such a J* is J_zero (the robots cannot improve on zero force,
    and :func:`score` is NaN). An excess beyond ``ZERO_FORCE_SLACK`` is no rounding: ModelError."""
    if J_star <= J_zero:
        return J_star
    if J_star - J_zero > ZERO_FORCE_SLACK * abs(J_zero) + 1e-300:
        raise ModelError(f"J*={J_star!r} exceeds J_zero={J_zero!r} beyond rounding: the optimum's solve failed")
    return J_zero


_REFERENCES: weakref.WeakKeyDictionary[HMRCParams, Reference] = weakref.WeakKeyDictionary()


def cached_reference(params: HMRCParams, systems: Sequence[SampledSystem] | None = None) -> Reference:
    """:func:`reference`, solved once per parameter object and kept while the object lives.

    An episode of a fixed-system scenario reuses its env's parameter object, so every episode of
    such an env shares one solve; a randomised human is a new object (and a new solve) per episode.
    """
    ref = _REFERENCES.get(params)
    if ref is None:
        ref = _REFERENCES[params] = reference(params, systems)
    return ref


def score(J: float, ref: Reference) -> float:
    """The score ``(J_zero - J) / (J_zero - J*)``: 1 is optimal, 0 is no help (zero force), negative
    is worse than no help. NaN when the robots cannot improve on zero force (``J_zero <= J*``)."""
    gap = ref.J_zero - ref.J_star
    return (ref.J_zero - J) / gap if gap > 0 else float("nan")
