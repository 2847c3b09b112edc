"""``adp_q``: model-free ADP that reaches the exact optimum from the robots' own measurements.

Policy iteration on a quadratic Q-function of a measured input-output history (Bradtke, Ydstie &
Barto 1994; Lewis & Vamvoudakis 2011, for measured outputs). The agent uses only
:class:`~agents.base.EnvConfig`, its observations ``[y, every robot's previous force]`` and its
rewards; it reads no model parameter (m, Kp, Kd, U1, V1 stay hidden).

* History (:class:`~agents.adp_q.config.ADPQConfig` ``history = L``, ``lagged``, ``force_history``)::

      s_k = [y_k, xdot_k-1 .. xdot_k-L, F_k-1 .. F_k-L],   F = sum_i f_i   (defaults: L = 1)

  With one lag the hidden state is a linear function of it: ``w_k`` follows from the velocity change
  over the last period and the total force (the object obeys ``m xdd = l1 + sum_i f_i``), ``w1`` is
  measured. So ``s`` is a (non-minimal) state with linear dynamics and the cost is quadratic in
  ``(s, u)``: the LQ theory holds exactly in ``s``.
* Evaluation (:func:`agents.adp_q.qfit.fit_q`): for the current ``u = -K s``, least squares on
  ``Q(s_k, u_k) - Q(s_k+1, -K s_k+1) = c_k`` over every stored step (off-policy), float64, columns
  scaled, ridge ``ridge``. Improvement: ``K <- H_uu^-1 H_us``. Every ``episodes_per_step`` episodes one
  step; after ``improvements`` steps learning stops and the agent acts frozen (no probing).
* Exploration: Gaussian probing ``probing`` [N] (default 2) on every force while learning. Smaller
  probing lets the float32 rounding of y dominate the fit.
* First step: at k = 0 no past is measured; a separate first-step gain ``u_0 = -K_0 y_0`` is fitted
  from the episodes' first transitions (:func:`agents.adp_q.qfit.start_gain`).
* Start: zero force. The human-object loop is stable (a PD human holding a mass), so zero force is a
  stabilising first policy, as policy iteration requires.
* Safety: a fit with too little excitation, a non-finite result, an input block ``H_uu`` that is not
  positive definite, or a new policy whose closed loop on the one-step map identified from the same
  data has a spectral radius >= ``max_radius`` is rejected; the previous policy is kept and the
  rejection and its reason are in :meth:`ADPQAgent.diagnostics` (``rejections``). Forces are always
  finite (a non-finite force is replaced by zero and counted) and clipped to ``force_limit``.
* Forms: ``mode="centralised"`` (registry ``adp_q``: one learner, the joint force; the team cost, or
  the sum of the robots' costs); ``mode="decentralised"`` (``adp_q_decentralised``: robot i learns
  from its own observation and reward and applies only its own force; team scenarios: each minimises
  its Q over the joint force and applies its part; ``cost="individual"``: round-robin best responses,
  converging to the feedback Nash equilibrium); :class:`~agents.adp_q.online.ADPQOnline`
  (``adp_q_online``) adapts within each episode from a prior learned on ``paper``.

Method, defaults and measured results: docs/adp_q.md.
"""

from agents.adp_q.agent import ADPQAgent
from agents.adp_q.config import ADPQConfig

__all__ = ["ADPQAgent", "ADPQConfig"]
