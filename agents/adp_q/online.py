"""``adp_q_online``: the Q-function learner adapting within each episode, from a prior learned on ``paper``.

For a human who changes (``randomized_human``: a new human every episode; ``adaptive_human``: one who
stiffens and relaxes during the episode), one fixed gain cannot be optimal. :class:`ADPQOnline`
starts every episode from a prior policy (by default the one :class:`~agents.adp_q.ADPQAgent` learns
offline on ``paper`` in its default 24 episodes, shipped as ``prior_paper.json`` and rebuilt by
:func:`learn_paper_prior`) and, every ``update_every`` steps, refits the Q-function on a sliding
window of the episode's last ``window`` steps (forgetting by truncation), regularised towards the
prior's Q-function::

    min_theta |Psi theta - c|^2 + prior_weight |theta - theta_prior|^2      (unit-norm columns, as fit_q)

then takes the greedy policy if the update passes the same checks as offline (excitation, positive
definite ``H_uu``, stable identified closed loop); a rejected update keeps the current policy and is
logged. Probing (``probing``, default 0.1 N) keeps the input identifiable within the episode and costs
J. Measured (docs/adp_q.md): it does not beat the fixed prior. On ``randomized_human`` the prior alone
scores 1.038 J* (mean of 25 episodes, max 1.110) and this form 1.047 (max 1.121); on
``adaptive_human`` 1.0995 against 1.102. With more probing (0.2-0.5 N) it is worse, and one
0.2 N run had an episode at 444 J*: short windows of one decaying transient identify the loop too
poorly for the closed-loop check to catch every bad update.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from agents.adp_q import qfit
from agents.adp_q.agent import ADPQAgent
from agents.adp_q.config import ADPQConfig
from agents.base import EnvConfig, Transition
from hmrc_env.rollout import rollout

__all__ = ["PRIOR_FILE", "ADPQOnline", "learn_paper_prior"]

PRIOR_FILE = Path(__file__).with_name("prior_paper.json")
ONLINE_FIELDS = ("prior", "update_every", "window", "prior_weight")


def learn_paper_prior(seed: int = 10_000, path: str | Path | None = PRIOR_FILE) -> dict[str, Any]:
    """Train :class:`ADPQAgent` (defaults) on ``paper`` for its 24 episodes from ``seed`` and return
    (and, with ``path``, write as JSON) its policy ``{"K", "K0", "H", "K_fit"}`` (copy axis dropped)."""
    from hmrc_env import parallel_env

    env = parallel_env("paper")
    config = EnvConfig.from_env(env)
    agent = ADPQAgent()
    s: int | None = seed
    while agent.active:
        rollout(env, agent, s, start=functools.partial(agent.reset, s, config))
        s = None
    prior: dict[str, Any] = agent.policy_arrays()
    prior["meta"] = {"scenario": "paper", "seed": seed, "episodes": agent.diagnostics()["episodes"]}
    if path is not None:
        Path(path).write_text(json.dumps(prior) + "\n")
    return prior


class ADPQOnline(ADPQAgent):
    """Within-episode adaptation of the Q-function policy from a prior (module docstring).

    Parameters
    ----------
    prior : a JSON file from :func:`learn_paper_prior` (default: the shipped ``paper`` prior).
    update_every : steps between two refits (>= 1, default 100).  window : steps of the sliding
        window (>= 10, default 300).
    prior_weight : weight of the pull towards the prior's Q-function (>= 0, default 10; in units of
        unit-norm feature columns).
    **overrides : :class:`~agents.adp_q.config.ADPQConfig` fields (``probing``, ``ridge``, ``history``
        and ``lagged`` must match the prior's, ``min_excitation``, ``max_radius``).

    Only the centralised form; the first step of each episode uses the prior's first-step gain.
    """

    name: ClassVar[str] = "adp_q_online"

    def __init__(
        self,
        prior: str | Path | None = None,
        *,
        update_every: int = 100,
        window: int = 300,
        prior_weight: float = 10.0,
        **overrides: Any,
    ) -> None:
        overrides.setdefault("probing", 0.1)
        super().__init__(ADPQConfig(), **overrides)
        for name, v, low in (("update_every", update_every, 1), ("window", window, 10)):
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ValueError(f"{name}={v!r} is invalid: expected an integer >= {low}")
        if isinstance(prior_weight, bool) or not isinstance(prior_weight, int | float) or not prior_weight >= 0:
            raise ValueError(f"prior_weight={prior_weight!r} is invalid: expected a number >= 0")
        self.update_every, self.window, self.prior_weight = update_every, window, float(prior_weight)
        path = Path(prior) if prior is not None else PRIOR_FILE
        data = json.loads(path.read_text())
        self._prior = {k: np.asarray(data[k], dtype=float)[None] for k in ("K", "K0", "H", "K_fit")}
        self.improvements = None  # adapts in every episode while learning

    def reset(self, seed: int | None, config: EnvConfig, env: Any = None) -> None:
        """Start an episode from the prior policy."""
        super().reset(seed, config, env)
        if self._prior["K"].shape != self._K.shape:
            raise ValueError(
                f"the prior's gain has shape {self._prior['K'].shape[1:]}, this task needs "
                f"{self._K.shape[1:]}: the prior is for paper's sizes (N = 2, dim = 1)"
            )
        self._K, self._K0, self._H, self._K_fit = (self._prior[k].copy() for k in ("K", "K0", "H", "K_fit"))
        self._Kown = self._own_gains()
        self._theta_prior_H = self._prior["H"][0]

    def observe(self, transition: Transition) -> None:
        """Book the step; every ``update_every`` steps refit on the window and improve if safe."""
        if self._env is None or not transition.rewards:
            return
        k = self._k - 1
        super().observe(transition)
        if not self._recording or not 0 <= k < self._env.n_steps - 1:
            return
        L = self.config.history
        if (k + 1) % self.update_every == 0 and k + 1 - L >= 20:
            self._adapt(max(L, k + 1 - self.window), k + 1)

    def _store_episode(self) -> None:  # no batches: the online form learns within the episode only
        self._recording = False

    def _adapt(self, a: int, b: int) -> None:
        """Refit on rows ``a..b-1`` of the current episode, pulled towards the prior, and improve."""
        S, U, c, Sn = self._S[0, a:b], self._U[0, a:b], self._C[0, a:b], self._S[0, a + 1 : b + 1]
        cfg = self.config
        H = _fit_towards(S, U, c, Sn, self._K[0], self._theta_prior_H, self.prior_weight, cfg.ridge)
        try:
            K_new = qfit.greedy_gain(H, self.n_s)
        except np.linalg.LinAlgError:
            K_new = np.full_like(self._K[0], np.nan)
        excite = qfit.excitation(S, U)
        rho = qfit.identify_closed_loop(S, U, Sn, K_new) if np.isfinite(K_new).all() else math.nan
        reason = qfit.check_update(H, K_new, rho, excite, min_excitation=cfg.min_excitation, max_radius=cfg.max_radius)
        self._updates.append(
            {
                "step": b,
                "episode": self._episode,
                "rows": b - a,
                "accepted": reason is None,
                "reason": reason,
                "excitation": excite,
                "radius": rho,
                "residual": math.nan,
                "sweep": 0,
                "copy": 0,
                "gain_change": float(np.linalg.norm(K_new - self._K[0]) / np.linalg.norm(self._K[0]))
                if np.isfinite(K_new).all()
                else math.nan,
            }
        )
        if reason is None:
            self._K_fit[0], self._K[0], self._H[0] = self._K[0], K_new, H
            self._Kown = self._own_gains()


def _fit_towards(
    S: np.ndarray,
    U: np.ndarray,
    c: np.ndarray,
    Sn: np.ndarray,
    K: np.ndarray,
    H_prior: np.ndarray,
    weight: float,
    ridge: float,
) -> np.ndarray:
    """:func:`agents.adp_q.qfit.fit_q` with the Tikhonov term centred on the prior's ``H``."""
    X = np.hstack((S, U))
    Xn = np.hstack((Sn, -Sn @ K.T))
    d = np.sqrt(np.mean(X * X, axis=0))
    d = np.where(d > 0, d, 1.0)
    cs = float(np.sqrt(np.mean(c * c))) or 1.0
    Psi = qfit.quadratic_features(X / d, minus=Xn / d)
    g = np.linalg.norm(Psi, axis=0)
    g = np.where(g > 0, g, 1.0)
    Psi /= g
    n = X.shape[1]
    ia, ib = np.triu_indices(n)
    Hs = H_prior * np.outer(d, d) / cs  # the prior in the scaled coordinates of this fit
    theta_p = Hs[ia, ib] * np.where(ia == ib, 1.0, 2.0) * g
    A = Psi.T @ Psi
    A[np.diag_indices(A.shape[0])] += ridge + weight
    theta = np.linalg.solve(A, Psi.T @ (c / cs) + weight * theta_p)
    return qfit.theta_to_H(theta / g, n) * cs / np.outer(d, d)


# keep the field list importable for the registry's error messages
FIELDS = (*ONLINE_FIELDS, *(f.name for f in dataclasses.fields(ADPQConfig)))
