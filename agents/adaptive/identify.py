"""Identify the human within an episode from the robots' own observations.

Every HMRC preset shares one structure, which the robots may assume (docs/adaptive.md)::

    m xdd = -Kp x - Kd xdot + Kff xd + F,      xd(t) = e^{u1 t} c,

with ``F`` the sum of the robots' forces (every observation carries each robot's previous force),
``xd`` the human's hidden reference, ``c`` its value at ``t = 0`` and ``u1`` its rate. A PD human
``Kp (xd - x) + Kd (xd_dot - xdot)`` has ``Kff = Kp + u1 Kd``; ``Kff`` is estimated as a gain of its
own, so the paper's printed coupling (``Kp + U2 Kd``, ``paper_printed``) fits the same structure.
Two assumptions make the hidden reference a function of a few numbers:

* **A1** the human's reference starts at the object: ``c`` is the first measured position (the
  prior of ``c``; it is estimated with the rest, so sensor noise on the first sample is allowed for);
* **A2** the reference converges along a straight line at one rate: ``U1 = u1 I`` (``V1 = I`` up to a
  change of coordinates of ``w``).

The unknowns are ``theta = [1/m, vec(Kp/m), vec(Kd/m), vec(Kff/m), u1, c]`` (``2 + 3 d^2 + d``
numbers; row-major ``vec``; :class:`ThetaLayout`). Over one period the force is held, so with
``s = [xdot, x, xd]`` the exact sampled model is ``s+ = Phi s + Gamma F``, ``[Phi, Gamma]`` from the
exponential of ``[[A_s, B_s], [0, 0]] dt`` (:func:`hmrc_env.model.flow_and_grams`). The estimate is
the maximum a posteriori fit of the one-step prediction errors over the data in use::

    min_theta  sum_k |(y_k+1 - Phi_y(theta) [y_k; xd_k(theta)] - Gamma_y(theta) F_k) / sigma_k|^2
               + |(theta - theta_prior) / sigma_theta|^2

with ``y = [xdot, x]``. ``sigma_k`` is the error's standard deviation when ``theta`` is right: the
sensor noise and float32 rounding of ``y_k+1``, and those of ``y_k`` carried through ``Phi``. It is
solved by Gauss-Newton with exact derivatives (complex step: one batched exponential gives every
column of the Jacobian to machine precision) and step halving. On noise-free data the prediction
errors of the true parameters are rounding, so the estimate is exact to rounding once the data
determine ``theta``; the prior only fills the directions the data have not excited yet.

Under sensor noise the regressors ``y_k`` are noisy too, which biases one-step fits (errors in
variables); ``fit(output_error=True)`` then fits the simulated outputs instead, the model run from
rest through the recorded forces (:meth:`HumanIdentifier._output_errors`), which is the
maximum-likelihood fit for white sensor noise.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from hmrc_env.model import flow_and_grams

__all__ = ["Fit", "HumanIdentifier", "HumanModel", "ThetaLayout", "physical", "theta_of"]

_H = 1e-30  # complex-step size: the derivative is exact for any tiny h (no subtraction)
ROUNDING = 2.0**-24  # float32's unit roundoff: the observations are float32


class ThetaLayout:
    """Where each unknown sits in ``theta`` for a ``d``-dimensional object."""

    def __init__(self, d: int) -> None:
        q = d * d
        self.d = d
        self.beta = 0
        self.kp = slice(1, 1 + q)
        self.kd = slice(1 + q, 1 + 2 * q)
        self.g = slice(1 + 2 * q, 1 + 3 * q)
        self.u1 = 1 + 3 * q
        self.c = slice(2 + 3 * q, 2 + 3 * q + d)
        self.size = 2 + 3 * q + d
        self.gains = slice(0, 2 + 3 * q)  # everything the optimal gain depends on (all but c)


class HumanModel(NamedTuple):
    """An estimate in physical units: ``m xdd = -Kp x - Kd xdot + Kff xd + F``, ``xd = e^{U1 t} x_ref0``."""

    m: float
    Kp: np.ndarray
    Kd: np.ndarray
    Kff: np.ndarray
    U1: float
    x_ref0: np.ndarray


def theta_of(h: HumanModel) -> np.ndarray:
    """``theta`` of a model in physical units."""
    gains = [(K / h.m).ravel() for K in (h.Kp, h.Kd, h.Kff)]
    return np.concatenate([[1.0 / h.m], *gains, [h.U1], h.x_ref0])


def physical(theta: np.ndarray, d: int) -> HumanModel:
    """The model ``theta`` stands for, in physical units."""
    t = ThetaLayout(d)
    m = 1.0 / float(theta[t.beta])
    return HumanModel(
        m,
        theta[t.kp].reshape(d, d) * m,
        theta[t.kd].reshape(d, d) * m,
        theta[t.g].reshape(d, d) * m,
        float(theta[t.u1]),
        np.array(theta[t.c]),
    )


def _flows(theta: np.ndarray, d: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``Phi (B, 3d, 3d)`` and ``Gamma (B, 3d, d)`` of a batch ``theta (B, P)`` (real or complex)."""
    t, B = ThetaLayout(d), theta.shape[0]
    u1 = theta[:, t.u1][:, None, None]
    eye = np.eye(d)
    A = np.zeros((B, 3 * d, 3 * d), dtype=theta.dtype)
    A[:, :d, :d] = -theta[:, t.kd].reshape(B, d, d)
    A[:, :d, d : 2 * d] = -theta[:, t.kp].reshape(B, d, d)
    A[:, :d, 2 * d :] = theta[:, t.g].reshape(B, d, d)
    A[:, d : 2 * d, :d] = eye
    A[:, 2 * d :, 2 * d :] = u1 * eye
    Phi, Gam, _, _ = flow_and_grams(A, [], dt)
    return Phi, Gam[:, :, :d] * theta[:, t.beta][:, None, None]  # B_s = [I / m; 0; 0]


def _normal_solver(G: np.ndarray) -> tuple[Callable[[np.ndarray], np.ndarray], np.ndarray, float]:
    """A solver of ``G x = g`` for a symmetric positive definite ``G``, its inverse and the condition
    number of the equilibrated ``G``. An eigen-decomposition of ``D G D`` (``D`` makes its diagonal 1),
    with eigenvalues floored at 1e-15 of the largest: directions below that are numerically null
    and get no step."""
    s = 1.0 / np.sqrt(np.diag(G))
    w, V = np.linalg.eigh(G * s[:, None] * s[None, :])
    w = np.maximum(w, 1e-15 * w[-1])
    SV = V * s[:, None]

    def solve(g: np.ndarray) -> np.ndarray:
        return SV @ ((SV.T @ g) / w)

    inv = (SV / w) @ SV.T
    return solve, 0.5 * (inv + inv.T), float(w[-1] / w[0])


def _damped_step(J: np.ndarray, r: np.ndarray, pr: np.ndarray, lam: float) -> np.ndarray:
    """The Levenberg-Marquardt step ``eta = argmin |r + J eta|^2 + |pr + eta|^2 + lam |eta|^2``.

    Corrected semi-normal equations: the equilibrated normal equations (BLAS-3 products only; a
    Householder QR of thousands of rows is orders of magnitude slower on this LAPACK), then one step
    of refinement on the least-squares residual itself, which restores the accuracy that squaring
    the condition number costs.
    """
    solve, _, _ = _normal_solver(J.T @ J + (1.0 + lam) * np.eye(J.shape[1]))
    eta = solve(-(J.T @ r + pr))
    return eta + solve(-(J.T @ (r + J @ eta) + pr + (1.0 + lam) * eta))


def _posterior(J: np.ndarray) -> tuple[np.ndarray, float]:
    """``(M'M)^-1`` for ``M = [J; I]``, and the condition number of ``M`` (equilibrated)."""
    _, inv, cond = _normal_solver(J.T @ J + np.eye(J.shape[1]))
    return inv, float(np.sqrt(cond))


@dataclass(frozen=True)
class Fit:
    """The outcome of :meth:`HumanIdentifier.fit`."""

    theta: np.ndarray
    cost: float  # the objective at theta (data + prior), in units of sigma^2
    misfit: float  # its data part (and the coupling prior's): -2 log-likelihood, up to a constant
    misfit_compare: float  # the same for fit(compare=...) (nan without)
    rows: int  # prediction errors in the data term
    iterations: int
    cond: float  # condition number of the equilibrated Gauss-Newton normal matrix at theta
    std: np.ndarray  # posterior standard deviation of each entry of theta (Gauss-Newton approximation)
    data_rank: int  # directions of the gains (all but c) in which the data outweigh the prior
    converged: bool


class HumanIdentifier:
    """The data of one episode and the MAP fit of :mod:`agents.adaptive.identify`'s model.

    Parameters
    ----------
    dim, dt : the object's dimension and the control period [s].
    noise_std : ``(2 dim,)`` standard deviation of the sensor noise on ``[xdot, x]``.
    n_steps : the most samples an episode records.
    floor : an absolute floor on every standard deviation (> 0).
    """

    def __init__(self, dim: int, dt: float, noise_std: np.ndarray, n_steps: int, floor: float) -> None:
        self.d, self.dt, self.layout = dim, float(dt), ThetaLayout(dim)
        self.noise_var = np.asarray(noise_std, dtype=float) ** 2 + floor**2
        self.Y = np.zeros((n_steps + 1, 2 * dim))  # measured [xdot, x] at k
        self.V = np.zeros((n_steps + 1, 2 * dim))  # their variances (noise and rounding)
        self.F = np.zeros((n_steps + 1, dim))  # total force held over period k
        self.n = 0  # samples recorded
        # The last fit's (theta, sigma_theta, posterior covariance in units of sigma_theta), and the
        # flows of theta perturbed along each entry (complex step), for the innovation test.
        self._posterior: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._lin: tuple | None = None

    def clear(self) -> None:
        self.n = 0

    def sigma(self, y: np.ndarray) -> np.ndarray:
        """Standard deviation of a measurement ``y = [xdot, x]``: the sensor noise and float32 rounding."""
        return np.sqrt(self.noise_var + (ROUNDING * y) ** 2)

    def record(self, y: np.ndarray, force_prev: np.ndarray) -> None:
        """Add sample ``k = n``: ``y = [xdot, x]`` and the total force held over period ``k - 1``."""
        k = self.n
        self.Y[k] = y
        self.V[k] = self.noise_var + (ROUNDING * y) ** 2
        if k:
            self.F[k - 1] = force_prev
        self.n = k + 1

    def _weights(self, Phi_yy: np.ndarray, lo: int, hi: int) -> np.ndarray:
        """``1 / sigma`` of the prediction errors of transitions ``lo .. hi-1`` under a flow whose
        ``[xdot, x]`` block is ``Phi_yy``: both ends of each transition are measured."""
        return 1.0 / np.sqrt(self.V[lo + 1 : hi + 1] + self.V[lo:hi] @ (Phi_yy**2).T)

    def _residuals(self, theta: np.ndarray, lo: int, W: np.ndarray) -> np.ndarray:
        """Scaled prediction errors ``(B, rows)`` of transitions ``lo .. n-2`` for ``theta (B, P)``."""
        d, t, hi = self.d, self.layout, self.n - 1
        Phi, Gam = _flows(theta, d, self.dt)
        k = np.arange(lo, hi)
        xd = theta[:, None, t.c] * np.exp(theta[:, t.u1, None] * (self.dt * k))[:, :, None]  # (B, T, d)
        Yk, Yn, F = self.Y[lo:hi], self.Y[lo + 1 : hi + 1], self.F[lo:hi]
        pred = (
            np.einsum("bij,tj->bti", Phi[:, : 2 * d, : 2 * d], Yk)
            + np.einsum("bij,btj->bti", Phi[:, : 2 * d, 2 * d :], xd)
            + np.einsum("bij,tj->bti", Gam[:, : 2 * d], F)
        )
        return ((Yn - pred) * W).reshape(theta.shape[0], -1)

    def surprised(self, theta: np.ndarray, threshold: float) -> bool:
        """Whether :meth:`prediction_error` exceeds ``threshold``; cheap when it clearly does not
        (the measurements' variance alone is a lower bound of ``S``)."""
        return self.prediction_error(theta, threshold) > threshold

    def prediction_error(self, theta: np.ndarray, bound: float = np.inf) -> float:
        """How surprising the newest transition is under ``theta``: ``sqrt(e' S^-1 e)`` for its
        prediction error ``e``, with ``S`` the measurements' covariance plus, when ``theta`` is the
        last fit, the error that fit's posterior uncertainty allows (``inf`` before any transition).
        Where the measurements alone already keep it below ``bound``, that smaller bound of it is
        returned instead."""
        if self.n < 2:
            return float("inf")
        d, t, k = self.d, self.layout, self.n - 2
        if self._lin is None or not np.array_equal(self._lin[0], theta):
            self._lin = self._linearise(theta)
        _, Phi_y, Gam_y, dM, C, sig = self._lin
        lam = np.exp(theta[t.u1] * self.dt * k)
        xd = theta[t.c] * lam
        v = np.concatenate([self.Y[k], xd, self.F[k]])
        e = self.Y[k + 1] - (np.concatenate([Phi_y, Gam_y], axis=1) @ v)
        Phi_yy = Phi_y[:, : 2 * d]
        s_meas = self.V[k + 1] + self.V[k] @ (Phi_yy**2).T
        upper = float(np.sqrt(np.sum(e * e / s_meas)))  # e' S^-1 e without the parameters' share
        if C is None or upper <= bound:
            return upper
        S = np.diag(s_meas)
        if C is not None:
            J = dM @ v  # (P, 2d): d pred / d (theta / sigma_theta), but for the reference's own terms
            Phi_yw = Phi_y[:, 2 * d :]
            J[t.u1] += (Phi_yw @ xd) * (sig[t.u1] * self.dt * k)
            J[t.c] += (Phi_yw * (sig[t.c] * lam)).T
            S = S + J.T @ C @ J
        return float(np.sqrt(e @ np.linalg.solve(S, e)))

    def _linearise(self, theta: np.ndarray) -> tuple:
        """The flow of ``theta`` and, if it is the last fit, its derivatives and posterior."""
        d = self.d
        post = self._posterior
        fitted = post is not None and np.array_equal(post[0], theta)
        if not fitted:
            Phi, Gam = _flows(theta[None], d, self.dt)
            return theta.copy(), Phi[0, : 2 * d], Gam[0, : 2 * d], None, None, None
        sig = post[1]
        batch = theta[None] + 1j * np.eye(theta.size) * (_H * sig)[:, None]
        Phi, Gam = _flows(batch, d, self.dt)
        dM = np.concatenate([Phi[:, : 2 * d].imag, Gam[:, : 2 * d].imag], axis=2) / _H  # (P, 2d, 4d)
        return theta.copy(), Phi[0, : 2 * d].real, Gam[0, : 2 * d].real, dM, post[2], sig

    def simulation_misfit(self, theta: np.ndarray, lo: int = 0) -> float:
        """The output error of ``theta`` from transition ``lo`` on: the model simulated from the
        measured ``y_lo`` through the recorded forces, against every later measurement, in units of
        the sensor noise. Unlike the one-step errors it does not reward fitting the noise of the
        regressors (errors in variables), so it arbitrates between estimates under sensor noise."""
        d, t, hi = self.d, self.layout, self.n - 1
        if hi <= lo:
            return 0.0
        Phi, Gam = _flows(theta[None], d, self.dt)
        Phi, Gam = Phi[0], Gam[0]
        s = np.concatenate([self.Y[lo], theta[t.c] * np.exp(theta[t.u1] * self.dt * lo)])
        out = np.empty((hi - lo, 2 * d))
        for j, k in enumerate(range(lo, hi)):
            s = Phi @ s + Gam @ self.F[k]
            out[j] = s[: 2 * d]
        e = (self.Y[lo + 1 : hi + 1] - out) / np.sqrt(self.V[lo + 1 : hi + 1])
        return float(np.sum(e * e))

    def _output_errors(self, theta: np.ndarray, lo: int) -> np.ndarray:
        """Scaled output errors ``(B, rows)`` of ``theta (B, P)`` from sample ``lo`` on: the model
        simulated through the recorded forces against every measurement. From ``lo = 0`` it starts
        at rest at ``c`` with the reference there (A1), and the first sample is a residual too; from
        a later ``lo``, at the measured ``y_lo``."""
        d, t, hi = self.d, self.layout, self.n - 1
        Phi, Gam = _flows(theta, d, self.dt)
        B = theta.shape[0]
        c = theta[:, t.c]
        if lo == 0:
            s = np.concatenate([np.zeros((B, d), theta.dtype), c, c], axis=1)
            first = [(self.Y[0] - s[:, : 2 * d]) / np.sqrt(self.V[0])]
        else:
            xd = c * np.exp(theta[:, t.u1, None] * (self.dt * lo))
            s = np.concatenate([np.broadcast_to(self.Y[lo], (B, 2 * d)), xd], axis=1)
            first = []
        out = np.empty((B, hi - lo, 2 * d), dtype=s.dtype)
        for j, k in enumerate(range(lo, hi)):
            s = np.einsum("bij,bj->bi", Phi, s) + Gam @ self.F[k]
            out[:, j] = s[:, : 2 * d]
        e = (self.Y[lo + 1 : hi + 1] - out) / np.sqrt(self.V[lo + 1 : hi + 1])
        return np.concatenate([*(f[:, None] for f in first), e], axis=1).reshape(B, -1)

    def fit(
        self,
        theta0: np.ndarray,
        prior: np.ndarray,
        sigma_theta: np.ndarray,
        *,
        lo: int = 0,
        tie: np.ndarray | None = None,
        compare: np.ndarray | None = None,
        output_error: bool = False,
        max_iter: int = 30,
        tol: float = 1e-12,
        valid: Callable[[np.ndarray], bool] | None = None,
    ) -> Fit:
        """Levenberg-Marquardt from ``theta0`` on the transitions from ``lo`` on, until a step would
        lower the objective by less than ``tol`` of it.

        ``tie`` (``d x d``, or ``None``) adds the prior that the human is a PD controller on its
        reference, ``Kff = Kp + u1 Kd``: the residuals ``(Kff - Kp - u1 Kd) / (m tie)``. The data
        override it where they show otherwise (the paper's printed coupling).

        ``compare`` (a ``theta``): also report its misfit on the same data, for a likelihood-ratio
        test between the two.

        ``output_error``: fit the simulated outputs (:meth:`_output_errors`) instead of the one-step
        predictions. Under sensor noise one-step fits are biased, since their regressors are
        measured too (errors in variables); output errors are not.

        The weights are those of ``theta0``'s flow, held during the fit. ``valid(theta)`` keeps
        every step inside the region where the model is defined (a step that leaves it is halved).
        Never raises on degenerate data: with no information the estimate stays at the prior, and
        ``data_rank`` says how much the data determined.
        """
        P, d = theta0.size, self.d
        hi = self.n - 1
        lo = min(max(0, lo), max(0, hi))
        theta = np.asarray(theta0, dtype=float).copy()
        E = np.eye(P) * (_H * sigma_theta)[:, None]
        scale = sigma_theta
        rows = 2 * d * (hi - lo)
        W = self._weights(_flows(theta[None], d, self.dt)[0][0, : 2 * d, : 2 * d], lo, hi) if rows else None
        if output_error and rows:
            rows += 2 * d if lo == 0 else 0

        t = self.layout

        def residuals(th: np.ndarray) -> np.ndarray:
            if not rows:
                r = np.zeros((th.shape[0], 0), th.dtype)
            else:
                r = self._output_errors(th, lo) if output_error else self._residuals(th, lo, W)
            if tie is None:
                return r
            gap = th[:, t.g] - th[:, t.kp] - th[:, t.u1, None] * th[:, t.kd]
            return np.concatenate([r, gap / (th[:, t.beta, None] * tie.ravel())], axis=1)

        def evaluate(th: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
            """Residuals, their Jacobian (scaled columns) and the objective at ``th``."""
            rc = residuals(th[None] + 1j * E)
            r = rc[0].real
            pr = (th - prior) / sigma_theta
            return r, (rc.imag / _H).T, float(r @ r + pr @ pr)

        def objective(th: np.ndarray) -> float:
            r = residuals(th[None])[0]
            pr = (th - prior) / sigma_theta
            return float(r @ r + pr @ pr)

        r, J, cost = evaluate(theta)
        it, converged, lam = 0, False, 0.0
        while it < max_iter:
            it += 1
            # Levenberg-Marquardt: the Gauss-Newton step of the regularised problem, damped by lam
            pr = (theta - prior) / sigma_theta
            eta = _damped_step(J, r, pr, lam)
            rl, pl = r + J @ eta, pr + eta
            gain = cost - float(rl @ rl + pl @ pl)  # the decrease the linear model predicts
            if gain <= tol * max(cost, 1.0):
                converged = True
                break
            cand = theta + eta * scale
            if (valid is None or valid(cand)) and objective(cand) < cost:
                theta = cand
                r, J, cost = evaluate(theta)
                lam = lam / 10.0 if lam > 1e-3 else 0.0
            else:
                # start from a hundredth of the largest curvature of the data, per unknown
                lam = max(10.0 * lam, 1e-2 * float(np.linalg.eigvalsh(J.T @ J)[-1]) / P if J.size else 1.0)
                if lam > 1e16:
                    converged = True  # no step decreases the objective: at its minimum to rounding
                    break
        cov, cond = _posterior(J)
        std = np.sqrt(np.diag(cov)) * scale
        # directions of the gains in which the data outweigh the prior: eigenvalues of J'J above 1
        Jg = J[:rows, self.layout.gains]  # the measurements' rows only (not the coupling prior's)
        rank = int(np.sum(np.linalg.eigvalsh(Jg.T @ Jg) > 1.0)) if rows else 0
        self._posterior = (theta.copy(), np.asarray(sigma_theta, float).copy(), cov)
        misfit = float(r @ r)
        other = np.nan
        if compare is not None:
            rc = residuals(np.asarray(compare, float)[None])[0]
            other = float(rc @ rc)
        return Fit(theta, cost, misfit, other, rows, it, cond, std, rank, converged)
