"""Classical baselines: no help, impedance control, and load sharing (none reads hidden state).

* :class:`ZeroForce`: every robot applies zero force; the human moves the object alone. Its cost
  is ``J_zero``, the score's zero point.
* :class:`Impedance`: the "traditional" controller the paper contrasts its optimised controller
  with; each robot is a spring-damper toward the robots' reference,
  ``f_i = k_p,i (xd1 - x) - k_d,i xdot`` with ``xd1 = V2 w1``.
* :class:`LoadSharing`: the robots amplify the human's force (Lawitzky et al. 2010), which they
  estimate from the observation.

All three act on the observation ``[y, previous forces]`` with ``y = [xdot, x, w1]`` (positions
from the target) and the public :class:`~agents.base.EnvConfig`.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from agents.base import Agent, EnvConfig

__all__ = ["Impedance", "LoadSharing", "ZeroForce"]


def _positive(name: str, value: Any, *, allow_zero: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name}={value!r} is invalid: expected a real number")
    v = float(value)
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ValueError(f"{name}={value!r} is invalid: expected a finite number {'>=' if allow_zero else '>'} 0")
    return v


class _ObservationAgent(Agent):
    """Shared plumbing: split the common observation, return float32 forces per robot."""

    def reset(self, seed: int | None, config: EnvConfig, env: Any = None) -> None:
        config.require_output(type(self).__name__)
        self.config = config
        d = config.dim
        self._vel, self._pos, self._w1 = slice(0, d), slice(d, 2 * d), slice(2 * d, config.n_y)

    def _split(self, observations: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(xdot, x, w1, previous forces (N, dim))`` from the robots' common observation."""
        c = self.config
        o = np.asarray(observations[c.agents[0]], dtype=np.float64)
        return o[self._vel], o[self._pos], o[self._w1], o[c.n_y :].reshape(c.n_robots, c.dim)

    def _forces(self, f: np.ndarray) -> dict[str, np.ndarray]:
        f32 = np.asarray(f, dtype=np.float32).reshape(self.config.n_robots, self.config.dim)
        return {a: f32[i] for i, a in enumerate(self.config.agents)}


class ZeroForce(_ObservationAgent):
    """Every robot applies zero force: the human carries the object alone (``J = J_zero``)."""

    name: ClassVar[str] = "zero"

    def reset(self, seed: int | None, config: EnvConfig, env: Any = None) -> None:
        self.config = config  # reads nothing, so any observation will do

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return self._forces(np.zeros(self.config.n_robots * self.config.dim))


class Impedance(_ObservationAgent):
    """Per-robot impedance control toward the robots' reference (the paper's "traditional" law)::

        f_i = k_p,i (V2 w1 - x) - k_d,i xdot

    It is a linear output feedback ``u = -K z`` (:meth:`gain`), so its cost is exact to price.

    Parameters
    ----------
    kp, kd : total stiffness [N/m] and damping [N s/m] of the robots, >= 0. Defaults: the
        :meth:`tune` optimum on ``paper`` (kp = 1122, kd = 11.23, rounded to 1120, 11.2), where it
        is within 0.02% of the team optimum: on the paper's task the optimal law is nearly an
        impedance toward ``xd1``. It is tuned for one human; on others it loses more
        (``randomized_human``: about 2.6%, ``many_robots``: 29%).
    shares : how the totals are split among robots (non-negative, normalised to sum 1); a sequence
        of N weights, or ``None`` (default) for ``1/R_i`` (the split of the optimal law, whose
        robot gains are proportional to ``R_i^-1`` since every robot pushes the same object).
    """

    name: ClassVar[str] = "impedance"

    #: :meth:`tune` on ``paper`` (dt = 0.01), rounded to 3 figures.
    DEFAULT_KP: ClassVar[float] = 1120.0
    DEFAULT_KD: ClassVar[float] = 11.2

    def __init__(self, kp: float = DEFAULT_KP, kd: float = DEFAULT_KD, shares: Sequence[float] | None = None) -> None:
        self.kp, self.kd = _positive("kp", kp), _positive("kd", kd)
        if shares is not None:
            s = np.asarray(shares, dtype=float)
            if s.ndim != 1 or not np.all(np.isfinite(s)) or np.any(s < 0) or s.sum() <= 0:
                raise ValueError(f"shares={shares!r} is invalid: expected finite weights >= 0 with a positive sum")
            shares = s / s.sum()
        self.shares = shares

    def _robot_shares(self, R: np.ndarray) -> np.ndarray:
        """Each robot's share of the totals, for force weights ``R`` (N,)."""
        if self.shares is None:
            inv = 1.0 / np.asarray(R, dtype=float)
            return inv / inv.sum()
        if len(self.shares) != len(R):
            raise ValueError(f"shares has {len(self.shares)} weights: expected one per robot ({len(R)})")
        return self.shares

    def reset(self, seed: int | None, config: EnvConfig, env: Any = None) -> None:
        super().reset(seed, config, env)
        s = self._robot_shares(config.R)
        self._kp, self._kd = self.kp * s, self.kd * s  # (N,)

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        xdot, x, w1, _ = self._split(observations)
        e = self.config.V2 @ w1 - x
        return self._forces(self._kp[:, None] * e - self._kd[:, None] * xdot)

    def gain(self, params: Any) -> np.ndarray:
        """The equivalent state feedback ``K`` (``u = -K z``, shape ``(n_u, n)``) on ``params``."""
        from hmrc_env import model

        L = model.layout(params)
        s = self._robot_shares(params.R_resolved)
        K = np.zeros((L.n_u, L.n))
        eye = np.eye(L.dim)
        for i in range(params.n_robots):
            rows = slice(i * L.dim, (i + 1) * L.dim)
            K[rows, L.vel] = self.kd * s[i] * eye
            K[rows, L.pos] = self.kp * s[i] * eye
            K[rows, L.w1] = -self.kp * s[i] * params.V2
        return K

    @classmethod
    def tune(cls, scenario: Any = "paper", *, shares: Sequence[float] | None = None, **overrides: Any) -> Impedance:
        """The ``(kp, kd)`` of least team cost on one episode of ``scenario`` (its nominal human).

        A 9 x 9 log-grid over kp in [10, 1e5] N/m and kd in [0.1, 1e3] N s/m (one batched pass),
        then Nelder-Mead in ``(log10 kp, log10 kd)`` from the best grid point (the cost has a long
        curved valley, which a zooming grid follows poorly). Each candidate is priced exactly by
        :func:`hmrc_env.lq.policy_cost`: the sampled system, unconstrained (saturation is
        ignored). About a second on ``paper``.
        """
        import scipy.optimize

        from hmrc_env import make_params, model
        from hmrc_env.lq import lq_stages, policy_cost

        p = make_params(scenario, **overrides)
        p = p.replace(randomization=None) if p.randomization is not None else p
        stages = lq_stages(model.sampled_systems(p), p)
        z0 = model.initial_state(p)
        unit_p, unit_d = cls(1.0, 0.0, shares).gain(p), cls(0.0, 1.0, shares).gain(p)

        def cost(log_kp: np.ndarray, log_kd: np.ndarray) -> np.ndarray:
            Ks = 10.0 ** log_kp[:, None, None] * unit_p + 10.0 ** log_kd[:, None, None] * unit_d
            with np.errstate(over="ignore", invalid="ignore"):  # unstable candidates diverge to inf/nan
                J = policy_cost(stages, lambda k: Ks, np.broadcast_to(z0, (len(Ks), z0.size)), p.n_steps)
            return np.where(np.isfinite(J), J, np.inf)

        lp, ld = (g.ravel() for g in np.meshgrid(np.linspace(1.0, 5.0, 9), np.linspace(-1.0, 3.0, 9)))
        best = int(np.argmin(cost(lp, ld)))
        res = scipy.optimize.minimize(
            lambda x: float(cost(x[:1], x[1:])[0]),
            [lp[best], ld[best]],
            method="Nelder-Mead",
            options={"xatol": 1e-4, "fatol": 1e-12, "maxfev": 400},
        )
        return cls(float(10.0 ** res.x[0]), float(10.0 ** res.x[1]), shares)


class LoadSharing(_ObservationAgent):
    """The robots amplify the human's force: together they apply ``gain`` times the human's
    estimated force, split equally, ``f_i = (gain / N) l1_hat``.

    The human's force is estimated from the observation alone, by the object's equation of motion
    ``m xdd = l1 + sum_i f_i`` with a finite difference of the observed velocity and a *nominal*
    mass (the true m is hidden)::

        l1_hat_k = mass (xdot_k - xdot_{k-1}) / dt - sum_i f_i,k-1

    which is exactly the human's force averaged over the last period when ``mass`` is the true
    mass and y is noise-free. ``l1_hat_0 = 0`` (no velocity history at the first step). With a
    wrong mass the estimate feeds back the robots' own forces by ``(mass/m - 1)``; the loop stays
    stable while ``|gain (mass/m - 1)| < 1``.

    Parameters
    ----------
    gain : total robot force per unit human force, >= 0 (default 1: the robots together carry as
        much as the human).
    mass : the nominal object mass the estimate uses [kg], > 0 (default 1, the paper's m).
    """

    name: ClassVar[str] = "load_sharing"

    def __init__(self, gain: float = 1.0, mass: float = 1.0) -> None:
        self.gain = _positive("gain", gain)
        self.mass = _positive("mass", mass, allow_zero=False)
        self.human_force_estimate = np.zeros(0)

    def reset(self, seed: int | None, config: EnvConfig, env: Any = None) -> None:
        super().reset(seed, config, env)
        self._xdot_prev: np.ndarray | None = None
        self.human_force_estimate = np.zeros(config.dim)

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        xdot, _, _, f_prev = self._split(observations)
        if self._xdot_prev is None:
            l1 = np.zeros(self.config.dim)
        else:
            l1 = self.mass * (xdot - self._xdot_prev) / self.config.dt - f_prev.sum(axis=0)
        self._xdot_prev = xdot
        self.human_force_estimate = l1
        share = self.gain / self.config.n_robots
        return self._forces(np.tile(share * l1, self.config.n_robots))
