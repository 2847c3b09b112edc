"""The adaptive agent: identify the human within the episode, act with the optimum of the estimate."""

from __future__ import annotations

import dataclasses
from collections import Counter
from typing import Any, ClassVar

import numpy as np
import scipy.stats

from agents.adaptive.config import FIELDS, AdaptiveConfig
from agents.adaptive.control import exogenous_dlqr
from agents.adaptive.identify import HumanIdentifier, HumanModel, ThetaLayout, physical, theta_of
from agents.base import Agent, EnvConfig
from hmrc_env import model
from hmrc_env.lq import spectral_radius, stationary_nash
from hmrc_env.params import HMRCParams

__all__ = ["AdaptiveAgent"]

MODES = ("centralised", "decentralised")


class _Learner:
    """One robot's (or the team's) estimator and gain: the state of one copy of the agent."""

    def __init__(self, ident: HumanIdentifier) -> None:
        self.ident = ident
        self.theta = np.zeros(0)  # the estimate the gain is computed from (accepted)
        self.fit = np.zeros(0)  # the latest fit (accepted or not): where the next fit starts
        self.prior = np.zeros(0)  # the episode's prior
        self.K = np.zeros((0, 0))  # gain of the model estimated as theta_gain
        self.theta_gain = np.zeros(0)
        self.last_fit = 0
        self.lo = 0  # the first transition of the data in use (moved on when the human changes)
        self.settled = False  # the last fit barely moved the estimate: refit only when surprised
        self.history: list[tuple[int, np.ndarray]] = []  # (step, accepted estimate)
        self.sigma = np.zeros(0)  # the prior's standard deviation
        self.std = np.zeros(0)  # the estimate's posterior standard deviation


class AdaptiveAgent(Agent):
    """Certainty-equivalent adaptive control: identify the human, play the optimum of the estimate.

    At every step the agent records the measured ``[xdot, x]`` and the total force, refits the
    human's model (:mod:`agents.adaptive.identify`) when its schedule or a surprising measurement
    asks for it, and plays ``u = -K(theta) zhat`` with ``zhat = [xdot, x, c e^{u1 k dt}, w1]``
    (the hidden reference from the estimate) and ``K`` the stationary team optimum of the estimated
    sampled model (:func:`agents.adaptive.control.exogenous_dlqr`), or its feedback Nash equilibrium
    under ``cost="individual"`` (:func:`hmrc_env.lq.stationary_nash`). It reads only
    :class:`~agents.base.EnvConfig` and its observations; it needs no training and no probing.

    An update is rejected, and the previous estimate and gain kept, when the estimate is outside
    physical bounds (``m > 0``, ``Kp`` and ``Kd`` with positive semidefinite symmetric parts, a
    converging reference, within ``bound`` of the prior), the fit is numerically ill-conditioned,
    or the gain cannot be computed or does not stabilise the estimated loop. Each rejection is
    counted with its reason in :meth:`diagnostics`. Forces are always finite.

    Parameters
    ----------
    config : an :class:`~agents.adaptive.config.AdaptiveConfig` (default: its defaults).
    mode : ``"centralised"`` (one estimator, the joint force) or ``"decentralised"`` (each robot runs
        its own estimator on its own observation and applies only its own force; the robots see the
        same measurements, so they agree without communicating).
    **overrides : any :class:`AdaptiveConfig` field; unknown names raise ``TypeError``.
    """

    name: ClassVar[str] = "adaptive"
    privileged: ClassVar[bool] = False

    def __init__(self, config: AdaptiveConfig | None = None, *, mode: str = "centralised", **overrides: Any) -> None:
        unknown = sorted(set(overrides) - set(FIELDS))
        if unknown:
            raise TypeError(
                f"{type(self).__name__} got unknown argument(s) {unknown}: valid names are config, mode, {list(FIELDS)}"
            )
        if config is not None and not isinstance(config, AdaptiveConfig):
            raise TypeError(f"config must be an AdaptiveConfig or None, got {type(config).__name__}")
        if not isinstance(mode, str) or mode not in MODES:
            raise ValueError(f"mode={mode!r} is invalid: expected one of {MODES}")
        base = config if config is not None else AdaptiveConfig()
        self.config = dataclasses.replace(base, **overrides) if overrides else base
        self.mode = mode
        self._env: EnvConfig | None = None
        self._learners: list[_Learner] = []
        self._carried: np.ndarray | None = None
        self.rejections: Counter[str] = Counter()
        self.counts: Counter[str] = Counter()

    # ------------------------------------------------------------------------------------------- set-up
    def _setup(self, env: EnvConfig) -> None:
        env.require_output(type(self).__name__)
        c, d = self.config, env.dim
        self.d, self.N, self.n_y, self.dt = d, env.n_robots, env.n_y, env.dt
        for name in ("Kp", "Kd"):
            if np.ndim(getattr(c, name)) == 2 and np.shape(getattr(c, name)) != (d, d):
                raise ValueError(f"{name} has shape {np.shape(getattr(c, name))}: expected a number or ({d}, {d})")
        team = env.cost == "team"
        # The model the gains are computed for: the estimate in coordinates where w = xd (V1 = I).
        self._template = HMRCParams(
            m=c.m,
            Kp=c.Kp,
            Kd=c.Kd,
            U1=c.U1,
            V1=1.0,
            U2=env.U2,
            V2=env.V2,
            q_pos=float(env.q_pos[0]) if team else tuple(env.q_pos),
            q_vel=float(env.q_vel[0]) if team else tuple(env.q_vel),
            R=tuple(env.R),
            n_robots=env.n_robots,
            dt=env.dt,
            horizon=env.n_steps * env.dt,
            dim=d,
            cost=env.cost,
            force_limit=env.force_limit,
        )
        self._team = team
        self._Q_pos, self._Q_vel = model.cost_blocks(self._template)
        self._lay = model.layout(self._template)
        noise = np.asarray(env.obs_noise_std, float)[: 2 * d]
        self._noisy = bool(np.any(noise > 0))  # then fit output errors (identify.HumanIdentifier.fit)
        p = self._template
        t = self._t = ThetaLayout(d)
        u1 = float(p.U1[0, 0])
        prior = theta_of(HumanModel(p.m, p.Kp, p.Kd, p.Kp + u1 * p.Kd, u1, np.zeros(d)))
        scale = np.abs(prior)
        # Off-diagonal entries of the gains (zero in the prior) get the scale of their diagonal.
        for sl in (t.kp, t.kd, t.g):
            block = scale[sl].reshape(d, d)
            block[block == 0] = np.max(np.diag(block))
        scale[t.c] = 1.0  # its prior is the first measured position, with its noise (set at k = 0)
        self._prior0, self._scale0 = prior, scale
        self._evidence = float(scipy.stats.chi2.isf(c.significance, t.size))
        self._tie = (
            None if c.coupling_std is None else c.coupling_std * np.abs(p.Kp + u1 * p.Kd).max() * np.ones((d, d))
        )
        self._agents = env.agents
        n_copies = 1 if self.mode == "centralised" else env.n_robots
        self._learners = [
            _Learner(HumanIdentifier(d, env.dt, noise, env.n_steps, c.min_noise_std)) for _ in range(n_copies)
        ]
        self._env = env

    def reset(self, seed: int | None, config: EnvConfig, env: Any = None) -> None:
        if self._env is None or config != self._env:
            self._setup(config)
        carried = self.config.carry_over and self._carried is not None
        start = self._carried if carried else self._prior0
        for L in self._learners:
            L.ident.clear()
            L.prior = start.copy()
            L.theta = start.copy()
            L.fit = start.copy()
            L.last_fit = L.lo = 0
            L.settled = carried and not self.config.zero_first
            L.history = []
            L.sigma = self._scale0 * self.config.prior_std
            L.std = L.sigma.copy()
        self._k = 0

    # ------------------------------------------------------------------------------------------- checks
    def _valid(self, theta: np.ndarray) -> bool:
        """Where the model is defined: a positive mass and a converging reference, not too fast."""
        u1 = theta[self._t.u1]
        return bool(np.isfinite(theta).all() and theta[self._t.beta] > 0 and u1 < 0 and -u1 * self.dt < 20.0)

    def _implausible(self, theta: np.ndarray) -> str | None:
        """The reason an estimate is not physical, or ``None``."""
        if not self._valid(theta):
            return "not_physical"
        b, h, h0 = self.config.bound, physical(theta, self.d), physical(self._prior0, self.d)
        for K in (h.Kp, h.Kd):
            if np.linalg.eigvalsh(0.5 * (K + K.T)).min() < -1e-9 * max(1.0, np.abs(K).max()):
                return "not_physical"
        pairs = [(h.m, h0.m), (abs(h.U1), abs(h0.U1))]
        pairs += [(np.linalg.norm(getattr(h, f)), np.linalg.norm(getattr(h0, f))) for f in ("Kp", "Kd", "Kff")]
        if any(not (ref / b <= v <= ref * b) for v, ref in pairs):
            return "out_of_bounds"
        return None

    # ------------------------------------------------------------------------------------------- gains
    def _gain(self, theta: np.ndarray, K_prev: np.ndarray) -> np.ndarray:
        """The stationary optimum (team) or Nash gain of the model ``theta`` (``u = -K zhat``)."""
        d, p, h = self.d, self._template, physical(theta, self.d)
        A, B = model.state_matrices(p, np.array([h.m]), h.Kp[None], h.Kd[None], (h.U1 * np.eye(d))[None])
        A[0, self._lay.vel, self._lay.w] = h.Kff / h.m  # w = xd here (V1 = I); Kff as estimated
        s = model.discretize(A[0], B[0], self._Q_pos, self._Q_vel, p.dt, p.R_resolved, d, "adaptive estimate")
        if self._team:
            Q, R, N = s.team_cost_matrices(p)
            K1_0 = K_prev[:, : 2 * d] if K_prev.size else None
            return exogenous_dlqr(s.Ad, s.Bd, Q, R, N, 2 * d, K1_0)
        K0 = K_prev if K_prev.size and spectral_radius(s.Ad - s.Bd @ K_prev) < 1.0 else None
        return stationary_nash(s, p, K0=K0)[0]

    def _moved(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether the gain-relevant part of two estimates differs by more than ``gain_tol``."""
        if not b.size:
            return True
        g = self._t.gains
        return bool(np.max(np.abs(a[g] - b[g]) / self._scale0[g]) > self.config.gain_tol)

    def _accept(self, L: _Learner, theta: np.ndarray) -> bool:
        """Take ``theta`` if it passes the guard rails (else keep the previous estimate and gain)."""
        reason = self._implausible(theta)
        if reason is None and self._moved(theta, L.theta_gain):
            try:
                K = self._gain(theta, L.K)
            except (RuntimeError, ValueError, np.linalg.LinAlgError):
                reason = "gain_failed"
            else:
                L.K, L.theta_gain = K, theta.copy()
                self.counts["gain_updates"] += 1
        if reason is not None:
            self.rejections[reason] += 1
            return False
        L.theta = theta
        L.history.append((self._k, theta.copy()))
        return True

    # ------------------------------------------------------------------------------------------- steps
    def _refit(self, L: _Learner) -> None:
        c, g = self.config, self._t.gains
        fit = L.ident.fit(
            L.fit,
            L.prior,
            L.sigma,
            lo=L.lo,
            tie=self._tie,
            compare=L.theta,
            output_error=self._noisy,
            max_iter=c.max_iter,
            valid=self._valid,
        )
        self.counts["fits"] += 1
        L.last_fit = self._k
        if fit.data_rank == 0:
            self.counts["uninformative"] += 1
        if not np.isfinite(fit.theta).all() or not np.isfinite(fit.cond) or fit.cond > 1e14:
            self.rejections["ill_conditioned"] += 1
            L.settled = False
            return
        moved = bool(np.max(np.abs(fit.theta[g] - L.fit[g]) / self._scale0[g]) > c.gain_tol)
        L.fit, L.std = fit.theta, fit.std
        # A likelihood-ratio test: leave the estimate in use only for one that the data prefer
        # significantly (under sensor noise a refit always fits the noise a little better).
        better = fit.misfit_compare - fit.misfit > self._evidence
        if better:  # and over the whole window, not only one step at a time (see simulation_misfit)
            sim = L.ident.simulation_misfit
            better = sim(L.theta, L.lo) - sim(fit.theta, L.lo) > self._evidence
            if not better:
                self.rejections["worse_simulation"] += 1
        if not better:
            L.settled = L.settled or not moved
            return
        if not self._accept(L, fit.theta):
            L.settled = False
            return
        L.settled = self._k >= 2 and not moved

    def _step_learner(self, L: _Learner, o: np.ndarray) -> np.ndarray:
        d, k, c = self.d, self._k, self.config
        y = o[: 2 * d]
        force = o[self.n_y :].reshape(self.N, d).sum(axis=0)
        L.ident.record(y, force)
        if k == 0:
            # A1: the human's reference starts at the object, measured now.
            L.prior[self._t.c] = L.theta[self._t.c] = L.fit[self._t.c] = y[d : 2 * d]
            L.sigma[self._t.c] = L.ident.sigma(y)[d : 2 * d]
            if not L.theta_gain.size or self._moved(L.theta, L.theta_gain):
                self._accept(L, L.theta.copy())
                if not L.theta_gain.size:  # even the prior has no gain: play zero force
                    L.K = np.zeros((self.N * d, self._template_n))
        elif c.adapt:
            surprised = L.ident.surprised(L.theta, c.innovation)
            unsettled = not L.settled and (k <= c.window or not self._noisy)
            if surprised or unsettled or k - L.last_fit >= c.refit_every:
                self._refit(L)
            if surprised and k - L.lo > c.window and L.ident.surprised(L.theta, c.innovation):
                # No constant human explains the newest transition: the human has changed. Keep
                # only the last `window` transitions and refit on them.
                L.lo = k - c.window
                self.counts["changes"] += 1
                self._refit(L)
        xd = L.theta[self._t.c] * np.exp(L.theta[self._t.u1] * self.dt * k)
        z_hat = np.concatenate([y, xd, o[2 * d : self.n_y]])
        u = -(L.K @ z_hat)
        if k == 0 and c.zero_first and c.adapt and not L.settled:
            u[:] = 0.0  # nothing of this human is measured yet (AdaptiveConfig.zero_first)
        if not np.isfinite(u).all():
            self.counts["nonfinite_force"] += 1
            u = np.zeros_like(u)
        return u

    @property
    def _template_n(self) -> int:
        return 3 * self.d + self._template.k2

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if self._env is None:
            raise RuntimeError("act() before reset(): call reset(seed, config) first")
        d, out = self.d, {}
        if self.mode == "centralised":
            o = np.asarray(observations[self._agents[0]], dtype=np.float64)
            u = self._step_learner(self._learners[0], o).astype(np.float32)
            out = {a: u[i * d : (i + 1) * d] for i, a in enumerate(self._agents) if a in observations}
        else:
            for i, (a, L) in enumerate(zip(self._agents, self._learners, strict=True)):
                if a in observations:
                    o = np.asarray(observations[a], dtype=np.float64)
                    out[a] = self._step_learner(L, o)[i * d : (i + 1) * d].astype(np.float32)
        self._k += 1
        if self.config.carry_over:
            self._carried = self._learners[0].theta.copy()
        return out

    # ------------------------------------------------------------------------------------------- report
    def _report(self, theta: np.ndarray) -> dict[str, Any]:
        h = physical(theta, self.d)
        return {f: (v.tolist() if isinstance(v, np.ndarray) else v) for f, v in h._asdict().items()}

    def estimate(self, robot: int = 0) -> dict[str, Any]:
        """The current estimate of copy ``robot`` (0 in the centralised form), in physical units:
        ``m, Kp, Kd, Kff, U1, x_ref0`` (:class:`~agents.adaptive.identify.HumanModel`)."""
        return self._report(self._learners[robot].theta)

    def history(self, robot: int = 0) -> list[dict[str, Any]]:
        """Every accepted estimate of this episode, as :meth:`estimate` plus its ``step``."""
        return [{"step": k, **self._report(th)} for k, th in self._learners[robot].history]

    def diagnostics(self) -> dict[str, Any]:
        if not self._learners:
            return {}
        return {
            "estimate": self.estimate(),
            "fits": self.counts["fits"],
            "gain_updates": self.counts["gain_updates"],
            "uninformative_fits": self.counts["uninformative"],
            "changes_detected": self.counts["changes"],
            "nonfinite_forces": self.counts["nonfinite_force"],
            "rejections": dict(self.rejections),
            "diverged": False,
        }
