"""Named scenarios: presets of :class:`~hmrc_env.params.HMRCParams` that accept any override.

``make_params("paper", n_robots=4, dt=0.001)`` builds a validated parameter set. An unknown
scenario or parameter name raises with the list of valid names. A scenario may derive defaults
from the overrides (``individual_costs`` gives every robot its own weights for any ``n_robots``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hmrc_env.params import HMRCParams, HumanProfile, HumanRandomization, check_field_names, integer

__all__ = ["SCENARIOS", "Scenario", "make_params", "scenario_names"]


@dataclass(frozen=True)
class Scenario:
    name: str
    summary: str
    defaults: dict[str, Any] = field(default_factory=dict)
    derive: Callable[[dict[str, Any]], dict[str, Any]] | None = None


def _individual_defaults(kw: dict[str, Any]) -> dict[str, Any]:
    n = integer("n_robots", kw.get("n_robots", 2))
    out: dict[str, Any] = {}
    if "q_pos" not in kw:
        out["q_pos"] = tuple(np.geomspace(1000.0, 500.0, n)) if n > 1 else (1000.0,)
    if "q_vel" not in kw:
        out["q_vel"] = tuple(np.linspace(1.0, 2.0, n)) if n > 1 else (1.0,)
    return out


SPATIAL_KP = ((900.0, 100.0, 0.0), (100.0, 600.0, 50.0), (0.0, 50.0, 1200.0))
SPATIAL_KD = ((60.0, 5.0, 0.0), (5.0, 45.0, 0.0), (0.0, 0.0, 75.0))

SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in [
        Scenario("paper", "The paper's section 5 values, with the physical A (errata E2, E3)."),
        Scenario(
            "paper_printed",
            "The paper's A exactly as printed (A[0,2] = Kp V2 + Kd V2 U2 = 852), to reproduce its figures.",
            {"coupling": "printed"},
        ),
        Scenario(
            "randomized_human",
            "m, Kp, Kd, the human's reference speed U1 and the start distance are each scaled per episode "
            "by a uniform draw from the reset seed: m, Kp, Kd, U1 in [0.5, 2], start in [0.5, 1.5].",
            {"randomization": HumanRandomization()},
        ),
        Scenario(
            "adaptive_human",
            "The human stiffens then relaxes: Kp x1 to x2.5 (Kd x1.6) over t = 1-2 s, held, then down to "
            "x0.5 (Kd x0.7) by t = 4.5 s; piecewise linear, held over each control period.",
            {"human_profile": HumanProfile()},
        ),
        Scenario(
            "many_robots",
            "N = 8 robots by default (any N), with heterogeneous R_i = geomspace(0.01, 0.001, N).",
            {"n_robots": 8},
        ),
        Scenario(
            "noisy",
            "Gaussian sensor noise on y (std 0.01 m/s, 1 mm, 0) and a force limit of 3 N per robot, below "
            "the unconstrained optimum's peak, so saturation binds.",
            {"obs_noise_std": (0.01, 0.001, 0.0), "force_limit": 3.0},
        ),
        Scenario(
            "spatial",
            "The object moves in 3-D: forces are 3-vectors, the human's Kp and Kd are coupled 3x3 matrices, "
            "start (0.2, -0.1, 0.15) m.",
            {"dim": 3, "Kp": SPATIAL_KP, "Kd": SPATIAL_KD, "x_start": (0.2, -0.1, 0.15), "x_target": (0.0, 0.0, 0.0)},
        ),
        Scenario(
            "individual_costs",
            "Each robot pays its own cost q_pos_i |x - xd1|^2 + q_vel_i |xdot|^2 + R_i |f_i|^2 "
            "(q_pos from 1000 to 500, q_vel from 1 to 2) and gets it as its reward: a general-sum game "
            "whose reference is the Nash equilibrium.",
            {"cost": "individual"},
            _individual_defaults,
        ),
    ]
}


def scenario_names() -> list[str]:
    return list(SCENARIOS)


def make_params(scenario: str | HMRCParams = "paper", **overrides: Any) -> HMRCParams:
    """The parameters of ``scenario`` with ``overrides`` applied (any :class:`HMRCParams` field)."""
    check_field_names(overrides)
    if isinstance(scenario, HMRCParams):
        return scenario.replace(**overrides) if overrides else scenario
    if not isinstance(scenario, str) or scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}: valid names are {scenario_names()}")
    sc = SCENARIOS[scenario]
    kw = {**sc.defaults, **overrides}
    if sc.derive is not None:
        kw = {**kw, **sc.derive(kw)}
    return HMRCParams(**kw)
