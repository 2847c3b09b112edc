"""``adaptive``: identify the human within the episode and act with the optimum of the estimate.

Certainty-equivalent adaptive control on the task's known structure (a PD human on a hidden,
exponentially converging reference that starts at the object; a rigid object of unknown mass):

* :mod:`agents.adaptive.identify` fits ``m, Kp, Kd`` and the reference's rate (and start) to the
  measured one-step transitions of the exact sampled model, a MAP fit by Gauss-Newton;
* :mod:`agents.adaptive.control` gives the stationary team LQR gain of the estimate (the Nash gain
  under individual costs comes from :func:`hmrc_env.lq.stationary_nash`);
* :class:`AdaptiveAgent` schedules the fits, guards every update and plays ``u = -K zhat``.

Registered as ``adaptive`` (one estimator, the joint force) and ``adaptive_decentralised`` (one per
robot, each applying its own force). Method, assumptions and measurements: docs/adaptive.md.
"""

from agents.adaptive.agent import AdaptiveAgent
from agents.adaptive.config import AdaptiveConfig

__all__ = ["AdaptiveAgent", "AdaptiveConfig"]
