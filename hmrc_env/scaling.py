"""The learner-friendly units of ``hmrc_v0`` (``normalize=True``): the same physics, O(1) numbers.

Off-the-shelf learners start with unit-variance actions and assume O(1) observations. In SI units
the default action box is +-100 N, 13 times the optimum's peak force on ``paper`` (7.8 N), and the
force cost of random unit-scale actions swamps the task. The normalised view changes only units:

* robot i's action ``a_i`` in ``[-1, 1]^dim`` is the force ``f_i = s_i a_i`` [N]. By default every
  robot's action unit costs the same, ``R_i s_i^2 = R_min (10 N)^2``::

      s_i = FORCE_UNIT * sqrt(R_min / R_i),        FORCE_UNIT = 10 N,  R_min = min_j R_j

  (``paper``: 3.16 N for ``robot_0``, R = 0.01, and 10 N for ``robot_1``, R = 0.001). One scale for
  every robot would let unit-scale exploration on the expensive robot cost most of the return.
  The team optimum splits force in inverse proportion to R_i, so the cheapest robot reaches its
  scale first: the scales are above the optimum's peak on every preset (``paper``: 0.25 and 0.78
  action units) except ``noisy``, whose 3 N limit binds anyway, and the larger drawn humans and
  starts of ``randomized_human``. ``force_scale=`` gives one scale [N] for every robot, or one per
  robot, or ``"team_split"``: ``s_i = FORCE_UNIT R_min / R_i``, the ratio in which the team optimum
  splits the force, for policies shared by the robots (``hmrc_env.shared_policy``: with the default
  scales the best shared policy is 1.1305 J* on ``paper``, with these exactly J*). ``a`` beyond
  +-1 is clipped to +-1, then the scenario's ``force_limit`` applies as usual;
* observations are divided entrywise by :attr:`Scaling.obs`: velocities by ``x_scale / (1 s)``,
  positions and reference states by ``x_scale = max |x_start - x_target|`` (the start distance,
  0.2 m on ``paper``), robot i's forces by ``s_i``. ``obs_unit="rms"`` divides each motion entry
  by its RMS along the nominal zero-force episode instead (``paper``: 0.05 m for x, where most of
  an episode is spent near the target), which gives the learner O(1) inputs over the whole
  episode, not only at its start. The centralised state ``[z, u_prev]`` (``state()``, a
  critic's input) is divided by :attr:`Scaling.state`, in the same units;
* rewards are the exact negative cost in units of ``cost_unit = J*_nominal / n_steps``, the
  optimum's mean cost per step of the nominal episode. On a fixed-system scenario an episode's
  mean reward per step is then exactly ``-J/J*``. ``reward_unit="episode"`` takes ``cost_unit =
  J*_nominal`` instead (``n_steps`` times smaller rewards): an episode's return is then ``-J/J*``,
  and discounted returns (a critic's targets) are O(1) instead of O(100). A number ``c > 0`` takes
  ``cost_unit = c J*_nominal`` (an episode's return is ``-J / (c J*)``), for a learner that wants
  rewards of another size (SB3's SAC: ``c = 0.04``, docs/sb3.md).
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hmrc_env import model
from hmrc_env.optimum import cached_reference
from hmrc_env.params import HMRCParams

__all__ = [
    "FORCE_SCALES",
    "FORCE_UNIT",
    "OBS_UNITS",
    "REWARD_UNITS",
    "Scaling",
    "check_reward_unit",
    "default_force_scale",
    "team_split_force_scale",
    "zero_force_rms",
    "zero_force_states",
]

FORCE_UNIT = 10.0  # N per action unit of the robot with the smallest force weight R_i

#: Named choices of ``force_scale`` (besides None, one number, or one per robot).
FORCE_SCALES = ("team_split",)

#: ``reward_unit`` names: the cost of one reward unit is ``J*/n_steps`` ("step", the default: an
#: episode's mean reward per step is -J/J*) or ``J*`` ("episode": its return is -J/J*); a positive
#: number ``c`` is ``c J*``.
REWARD_UNITS = ("step", "episode")


def check_reward_unit(value: object) -> None:
    """``reward_unit``: one of :data:`REWARD_UNITS` or a finite number > 0 (a multiple of J*);
    otherwise a ``TypeError`` (wrong type) or ``ValueError`` naming the value."""
    expected = f"one of {REWARD_UNITS} or a number > 0 (the cost of one reward unit, in J*)"
    if isinstance(value, str):
        if value not in REWARD_UNITS:
            raise ValueError(f"reward_unit={value!r} is invalid: expected {expected}")
    elif not isinstance(value, numbers.Real) or isinstance(value, bool):
        raise TypeError(f"reward_unit={value!r} is invalid: expected {expected}")
    elif not (0 < value < np.inf):
        raise ValueError(f"reward_unit={value!r} is invalid: expected {expected}")


def _cost_unit(J_star: float, n_steps: int, reward_unit: str | float) -> float:
    if reward_unit == "step":
        return J_star / n_steps
    return J_star if reward_unit == "episode" else J_star * float(reward_unit)


#: ``obs_unit`` choices: the motion entries of the observation in units of the start distance
#: ("start", the default) or each over its RMS along the nominal zero-force episode ("rms").
OBS_UNITS = ("start", "rms")


def default_force_scale(params: HMRCParams) -> np.ndarray:
    """``(N,)`` newtons per action unit, ``s_i = FORCE_UNIT sqrt(R_min / R_i)``: ``R_i s_i^2`` is
    the same for every robot (equal force cost per action unit)."""
    R = np.asarray(params.R_resolved, float)
    return FORCE_UNIT * np.sqrt(R.min() / R)


def team_split_force_scale(params: HMRCParams) -> np.ndarray:
    """``(N,)`` newtons per action unit, ``s_i = FORCE_UNIT R_min / R_i`` (``force_scale="team_split"``):
    in the ratio in which the team optimum splits the force (``f_i ∝ 1/R_i``, every robot pushing
    the same object), so one action shared by the robots can be optimal
    (:mod:`hmrc_env.shared_policy`)."""
    R = np.asarray(params.R_resolved, float)
    return FORCE_UNIT * R.min() / R


def _robot_scales(params: HMRCParams, force_scale: float | Sequence[float] | None) -> np.ndarray:
    """The ``(N,)`` scales of ``force_scale``: None (the default), one number, or one per robot."""
    N = params.n_robots
    if force_scale is None:
        return default_force_scale(params)
    if isinstance(force_scale, str) and force_scale == "team_split":
        return team_split_force_scale(params)
    expected = f"a positive finite number of newtons, or {N} of them (one per robot), or one of {FORCE_SCALES}"
    if isinstance(force_scale, bool | np.bool_):
        raise ValueError(f"force_scale={force_scale!r} is invalid: expected {expected}")
    if isinstance(force_scale, numbers.Real):
        s = np.full(N, float(force_scale))
    elif isinstance(force_scale, Sequence | np.ndarray) and not isinstance(force_scale, str):
        try:
            s = np.asarray(force_scale, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"force_scale={force_scale!r} is invalid: expected {expected}") from None
        if s.shape != (N,) or any(isinstance(v, bool | np.bool_) for v in force_scale):
            raise ValueError(f"force_scale={force_scale!r} is invalid: expected {expected}")
    else:
        raise ValueError(f"force_scale={force_scale!r} is invalid: expected {expected}")
    if not (np.isfinite(s).all() and (s > 0).all()):
        raise ValueError(f"force_scale={force_scale!r} is invalid: expected {expected}")
    return s


@dataclass(frozen=True, eq=False)
class Scaling:
    """Unit conversions of the normalised view (see the module docstring).

    ``force``: ``(N dim,)`` newtons per action unit of each entry of the joint action (robot i's
    ``s_i`` repeated ``dim`` times); ``obs``: ``(n_obs,)`` divisors of the SI observation;
    ``state``: ``(n + n_u,)`` divisors of the SI centralised state ``[z, u_prev]`` (the same units:
    a critic given the state sees O(1) inputs too); ``cost_unit``: the cost of one reward unit
    (reward = -cost / cost_unit).
    """

    force: np.ndarray
    obs: np.ndarray
    state: np.ndarray
    cost_unit: float

    @classmethod
    def of(
        cls,
        params: HMRCParams,
        observation: str,
        force_scale: float | Sequence[float] | str | None = None,
        reward_unit: str | float = "step",
        obs_unit: str = "start",
    ) -> Scaling:
        """The scaling of ``params`` for observation kind ``"output"`` or ``"state"``.

        ``force_scale``: None (per robot, :func:`default_force_scale`), one number of newtons per
        action unit for every robot, one per robot, or ``"team_split"``. ``reward_unit``: one of
        :data:`REWARD_UNITS` or a multiple of J* (:func:`check_reward_unit`); ``obs_unit``: one of :data:`OBS_UNITS`."""
        s = np.repeat(_robot_scales(params, force_scale), params.dim)
        s.flags.writeable = False
        nominal = params if params.randomization is None else params.replace(randomization=None)
        state = _state_divisors(nominal, s, obs_unit)
        if observation == "state":
            obs = state
        else:  # y is a selection of z's entries: the same units
            n = len(state) - len(s)
            obs = np.concatenate([state[model.layout(params).y_index], state[n:]])
            obs.flags.writeable = False
        ref = cached_reference(nominal)
        check_reward_unit(reward_unit)
        return cls(s, obs, state, _cost_unit(ref.J_star, params.n_steps, reward_unit))

    def forces(self, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(force * clip(a, -1, 1), |a| > 1)`` elementwise, for joint actions ``a`` of shape
        ``(N dim,)`` or ``(B, N dim)``."""
        return self.force * np.clip(a, -1.0, 1.0), np.abs(a) > 1.0


def _state_divisors(nominal: HMRCParams, s: np.ndarray, obs_unit: str) -> np.ndarray:
    """The read-only float32 divisors of the SI centralised state ``[z, u_prev]`` for the robots'
    scales ``s`` (an observation's are a selection of them)."""
    L = model.layout(nominal)
    x_scale = float(np.max(np.abs(np.asarray(nominal.x_start - nominal.x_target, float))))
    if x_scale == 0:
        x_scale = 1.0  # started on the target: keep SI positions
    out = np.full(L.n + L.n_u, x_scale)
    out[L.vel] = x_scale / 1.0  # metres per second over the 1 s time unit
    out[L.n :] = s
    if obs_unit == "rms":
        rms = zero_force_rms(nominal)
        out[: L.n] = np.where(rms > 0, rms, out[: L.n])  # an entry that never moves keeps its unit
    out = out.astype(np.float32)
    out.flags.writeable = False
    return out


def zero_force_states(params: HMRCParams) -> np.ndarray:
    """``(n_steps, n)``: the states ``z_0 .. z_{n_steps - 1}`` of one episode of ``params`` (no
    randomisation) with every force zero, ``z_{k+1} = Ad_k z_k`` from
    :func:`~hmrc_env.model.initial_state`."""
    systems = model.sampled_systems(params)
    z = model.initial_state(params)
    out = np.empty((params.n_steps, z.size))
    for k in range(params.n_steps):
        out[k] = z
        z = systems[min(k, len(systems) - 1)].Ad @ z
    return out


def zero_force_rms(params: HMRCParams) -> np.ndarray:
    """``(n,)`` the RMS of each state entry along :func:`zero_force_states`."""
    return np.sqrt(np.mean(np.square(zero_force_states(params)), axis=0))
