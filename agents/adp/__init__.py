"""The paper's NN-observer ADP agent (Liu & Ge, eqs (11)-(20)); docs/adp.md describes it.

Modules: :mod:`~agents.adp.laws` (the pure laws), :mod:`~agents.adp.config` (hyperparameters and
named configurations), :mod:`~agents.adp.integrate` (the observer-critic ODE and its integrators),
:mod:`~agents.adp.agent` (the agent: protocol, bookkeeping, divergence). The registry entry
``"agents.adp:ADPAgent"`` and ``from agents.adp import ...`` of every public name work as before.
"""

from agents.adp.agent import ADPAgent
from agents.adp.config import CONFIGS, FIELDS, MODES, TUNED, VARIANTS, ADPConfig
from agents.adp.laws import (
    critic_basis,
    critic_jacobian,
    critic_rate,
    critic_residual,
    default_observer,
    input_jacobian,
    observer_nn,
    value_gradient,
)

__all__ = [
    "CONFIGS",
    "FIELDS",
    "MODES",
    "TUNED",
    "VARIANTS",
    "ADPAgent",
    "ADPConfig",
    "critic_basis",
    "critic_jacobian",
    "critic_rate",
    "critic_residual",
    "default_observer",
    "input_jacobian",
    "observer_nn",
    "value_gradient",
]
