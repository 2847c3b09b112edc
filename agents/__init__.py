"""HMRC agents: one module per agent, all behind the protocol of :mod:`agents.base`.

``make_agent(name, **kwargs)`` builds an agent by its registry name; ``AGENTS`` lists them. The
registry stores import paths, so torch-based agents load only when asked for.
"""

from __future__ import annotations

import importlib
from typing import Any

from agents.base import Agent, EnvConfig, SB3PredictAdapter, Transition

__all__ = ["AGENTS", "Agent", "EnvConfig", "SB3PredictAdapter", "Transition", "make_agent"]

#: name -> ("module:Class", default keyword arguments)
AGENTS: dict[str, tuple[str, dict[str, Any]]] = {}


def register_agent(name: str, target: str, **defaults: Any) -> None:
    AGENTS[name] = (target, defaults)


def make_agent(name: str, **kwargs: Any) -> Agent:
    """Build the agent registered as ``name``; ``kwargs`` override its defaults."""
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r}: valid names are {sorted(AGENTS)}")
    target, defaults = AGENTS[name]
    module, cls = target.split(":")
    return getattr(importlib.import_module(module), cls)(**{**defaults, **kwargs})


register_agent("zero", "agents.classical:ZeroForce")
register_agent("impedance", "agents.classical:Impedance")
register_agent("load_sharing", "agents.classical:LoadSharing")
register_agent("optimum", "agents.optimum:OptimumAgent")
register_agent("optimum_output", "agents.optimum:OutputFeedbackOptimumAgent")
# The same observer without the prior that the human's reference starts at the object: what
# hiding the reference costs when the robots know nothing of it.
register_agent("optimum_output_blind", "agents.optimum:OutputFeedbackOptimumAgent", w_init="target")
register_agent("nash", "agents.nash:NashAgent")
register_agent("adp", "agents.adp:ADPAgent")
register_agent("adp_tuned", "agents.adp:ADPAgent", config="tuned")
register_agent("adp_printed", "agents.adp:ADPAgent", variant="printed")
register_agent("sb3", "agents.sb3_agent:SB3Agent")
# Model-free Q-function policy iteration on the measured history (docs/adp_q.md).
register_agent("adp_q", "agents.adp_q:ADPQAgent")
register_agent("adp_q_decentralised", "agents.adp_q:ADPQAgent", mode="decentralised")
# Within-episode adaptation for a changing human, from a prior learned on paper (agents/adp_q/online.py).
register_agent("adp_q_online", "agents.adp_q.online:ADPQOnline")
# Certainty-equivalent adaptive control: identify the human within the episode (docs/adaptive.md).
register_agent("adaptive", "agents.adaptive:AdaptiveAgent")
register_agent("adaptive_decentralised", "agents.adaptive:AdaptiveAgent", mode="decentralised")
