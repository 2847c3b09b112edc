"""Model-free ADP that reaches the exact optimum: policy iteration on a quadratic Q-function of the
robots' measured history (docs/adp_q.md).
"""

from agents.adp_q.agent import ADPQAgent
from agents.adp_q.config import ADPQConfig

__all__ = ["ADPQAgent", "ADPQConfig"]
