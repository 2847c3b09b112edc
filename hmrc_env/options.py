"""The options every view of the env takes, declared and checked once: :class:`EnvOptions`.

Every view (the ``ParallelEnv``, the Gymnasium views, the batched core and the adapters over it)
takes a scenario and keyword arguments. :meth:`EnvOptions.split` separates them: the names of
:class:`EnvOptions` fields are options, the rest are :class:`~hmrc_env.params.HMRCParams`
overrides (an unknown name is then a ``TypeError`` from :func:`~hmrc_env.scenarios.make_params`).
:meth:`EnvOptions.resolve` turns the options and the scenario into what the views need:
:class:`Setup`.
"""

from __future__ import annotations

import dataclasses
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hmrc_env.agent_obs import AGENT_OBS, AgentView
from hmrc_env.limits import DEFAULT_MEMORY_BUDGET_GIB
from hmrc_env.params import HMRCParams
from hmrc_env.scaling import OBS_UNITS, Scaling, check_reward_unit
from hmrc_env.scenarios import make_params
from hmrc_env.sim import OBSERVATIONS, check_choice

__all__ = ["INFOS", "OPTIMUM_INFO_MAX_STEPS", "EnvOptions", "Setup", "env_params"]

#: The ``info`` levels: every quantity of the step, or only the episode's figures (J, J*, J/J*).
INFOS = ("full", "episode")

#: The default ``optimum_info`` is off for episodes longer than this (J* costs O(steps) to solve).
OPTIMUM_INFO_MAX_STEPS = 100_000


def env_params(scenario: str | HMRCParams, max_cycles: int | None = None, **overrides: Any) -> HMRCParams:
    """``make_params(scenario, **overrides)``, with ``max_cycles`` (steps) setting ``horizon = max_cycles dt``."""
    if max_cycles is None:
        return make_params(scenario, **overrides)
    if "horizon" in overrides:
        raise ValueError(
            f"max_cycles={max_cycles!r} and horizon={overrides['horizon']!r} both given: "
            "expected one of them (max_cycles is the horizon in steps)"
        )
    p = make_params(scenario, **overrides)
    return p.replace(horizon=int(max_cycles) * p.dt)


@dataclass(frozen=True)
class EnvOptions:
    """How a view presents the task; none of them changes the physics (those are ``HMRCParams``).

    * ``observation``: ``"output"`` (the robots' output y and the previous forces) or ``"state"``
      (the full state z, privileged);
    * ``agent_obs``: ``"common"`` (every robot sees the same vector) or ``"own"`` (each robot its
      own view, for a policy shared by the robots: :mod:`hmrc_env.agent_obs`);
    * ``max_cycles``: the horizon in steps (``horizon = max_cycles dt``), or None (the scenario's);
    * ``normalize``: learner-friendly units (:mod:`hmrc_env.scaling`), with ``force_scale``,
      ``reward_unit`` and ``obs_unit``, which need it;
    * ``optimum_info``: J* and J/J* in the infos (None: on unless costly, :meth:`resolve`);
    * ``info``: ``"full"`` (every quantity of the step) or ``"episode"`` (J, J*, J/J* only);
    * ``memory_budget_gib``: the estimated allocation above which construction is refused.

    Checked on construction: a wrong type is a ``TypeError``, an impossible value a ``ValueError``,
    each naming the option, its value and what is valid.
    """

    observation: str = "output"
    agent_obs: str = "common"
    max_cycles: int | None = None
    normalize: bool = False
    force_scale: float | Sequence[float] | str | None = None
    reward_unit: str | float = "step"
    obs_unit: str = "start"
    optimum_info: bool | None = None
    info: str = "full"
    memory_budget_gib: float = DEFAULT_MEMORY_BUDGET_GIB

    def __post_init__(self) -> None:
        check_choice("observation", self.observation, OBSERVATIONS)
        check_choice("agent_obs", self.agent_obs, AGENT_OBS)
        check_reward_unit(self.reward_unit)
        if self.reward_unit != "step" and not self.normalize:
            raise ValueError(f"reward_unit={self.reward_unit!r} is only meaningful with normalize=True")
        check_choice("obs_unit", self.obs_unit, OBS_UNITS)
        if self.obs_unit != "start" and not self.normalize:
            raise ValueError(f"obs_unit={self.obs_unit!r} is only meaningful with normalize=True")
        check_choice("info", self.info, INFOS)
        if not isinstance(self.normalize, bool):
            raise TypeError(f"normalize={self.normalize!r} is invalid: expected True or False")
        if self.force_scale is not None and not self.normalize:
            raise ValueError(f"force_scale={self.force_scale!r} is only meaningful with normalize=True")
        if self.optimum_info is not None and not isinstance(self.optimum_info, bool):
            raise TypeError(f"optimum_info={self.optimum_info!r} is invalid: expected None, True or False")
        m = self.max_cycles
        if m is not None and (isinstance(m, bool) or not isinstance(m, numbers.Integral) or m < 1):
            raise ValueError(f"max_cycles={m!r} is invalid: expected an integer >= 1 (steps per episode)")

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The options' names, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def split(cls, kwargs: Mapping[str, Any], **defaults: Any) -> tuple[EnvOptions, dict[str, Any]]:
        """``(options, overrides)`` of a view's keyword arguments: the options' names (with
        ``defaults`` for those not given) and the rest, ``HMRCParams`` overrides."""
        names = set(cls.names())
        given = {k: v for k, v in kwargs.items() if k in names}
        overrides = {k: v for k, v in kwargs.items() if k not in names}
        return cls(**{**defaults, **given}), overrides

    def resolve(self, scenario: str | HMRCParams, **overrides: Any) -> Setup:
        """The parameters of ``scenario`` with ``overrides`` and what follows from them and the options."""
        p = env_params(scenario, self.max_cycles, **overrides)
        if self.optimum_info is None:
            optimum_info = p.randomization is None and p.n_steps <= OPTIMUM_INFO_MAX_STEPS
        else:
            optimum_info = self.optimum_info
        scaling = None
        if self.normalize:
            scaling = Scaling.of(p, self.observation, self.force_scale, self.reward_unit, self.obs_unit)
        return Setup(self, p, optimum_info, scaling)


@dataclass(frozen=True, eq=False)
class Setup:
    """A view's resolved configuration: its options, its parameters, whether the infos carry J*
    (``optimum_info``), the learner units (``scaling``, None in SI units) and the action box's
    bound (``bound``: 1 in learner units, else ``force_limit`` newtons)."""

    options: EnvOptions
    params: HMRCParams
    optimum_info: bool
    scaling: Scaling | None

    @property
    def bound(self) -> float:
        return 1.0 if self.scaling is not None else self.params.force_limit

    def agent_view(self, n_obs: int) -> AgentView | None:
        """Each robot's own view of the common observation of length ``n_obs`` (``agent_obs="own"``),
        or None: every robot sees the common vector."""
        if self.options.agent_obs != "own":
            return None
        return AgentView(n_obs, self.params.n_robots, self.params.dim)

    def rewards(self, costs: np.ndarray) -> np.ndarray:
        """Rewards of ``costs`` [cost units]: their negatives, in the view's reward unit."""
        return -costs if self.scaling is None else -costs / self.scaling.cost_unit
