"""Identify the human within an episode from the robots' own observations.

Every HMRC preset shares one structure, which the robots may assume (docs/adaptive.md)::

    m xdd = Kp (xd - x) + Kd (xd_dot - xdot) + F,      xd(t) = e^{u1 t} c,

with ``F`` the sum of the robots' forces (every observation carries each robot's previous force),
``c`` the human's reference at ``t = 0`` and ``u1`` its decay rate. Two assumptions make the
hidden reference a function of a few numbers:

* **A1** the human's reference starts at the object: ``c`` is the first measured position (the
  prior of ``c``; it is estimated with the rest, so sensor noise on the first sample is allowed for);
* **A2** the reference converges along a straight line at one rate: ``U1 = u1 I`` (``V1 = I`` up to a
  change of coordinates of ``w``).

The unknowns are ``theta = [1/m, vec(Kp/m), vec(Kd/m), u1, c]`` (``2 + 2 d^2 + d`` numbers; row-major
``vec``). Over one period the force is held, so with ``s = [xdot, x, xd]`` the exact sampled model is
``s+ = Phi s + Gamma F``, ``[Phi, Gamma]`` from the exponential of ``[[A_s, B_s], [0, 0]] dt``
(:func:`hmrc_env.model.flow_and_grams`). The estimate is the maximum a posteriori fit of the
one-step prediction errors over a window of transitions::

    min_theta  sum_k |(y_k+1 - Phi_y(theta) [y_k; xd_k(theta)] - Gamma_y(theta) F_k) / sigma|^2
               + |(theta - theta_prior) / sigma_theta|^2

with ``y = [xdot, x]`` and ``sigma`` the sensor noise plus float32 rounding. It is solved by
Gauss-Newton with exact derivatives (complex step: one batched exponential gives every column of
the Jacobian to machine precision) and step halving. On noise-free data the prediction errors of
the true parameters are rounding, so the estimate is exact to rounding once the data determine
``theta``; the prior only fills the directions the data have not excited yet.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hmrc_env.model import flow_and_grams

__all__ = ["Fit", "HumanIdentifier", "n_params", "physical", "theta_of"]

_H = 1e-30  # complex-step size: the derivative is exact for any tiny h (no subtraction)
ROUNDING = 2.0**-24  # float32's unit roundoff: the observations are float32


def n_params(d: int) -> int:
    """Length of ``theta`` for a ``d``-dimensional object."""
    return 2 + 2 * d * d + d


def theta_of(m: float, Kp: np.ndarray, Kd: np.ndarray, u1: float, c: np.ndarray) -> np.ndarray:
    """``theta`` of physical values (``Kp``, ``Kd``: ``d x d``; ``c``: ``d``)."""
    return np.concatenate([[1.0 / m], (Kp / m).ravel(), (Kd / m).ravel(), [u1], c])


def physical(theta: np.ndarray, d: int) -> tuple[float, np.ndarray, np.ndarray, float, np.ndarray]:
    """``(m, Kp, Kd, u1, c)`` of ``theta``."""
    beta = float(theta[0])
    m = 1.0 / beta
    kp = theta[1 : 1 + d * d].reshape(d, d) * m
    kd = theta[1 + d * d : 1 + 2 * d * d].reshape(d, d) * m
    return m, kp, kd, float(theta[1 + 2 * d * d]), np.array(theta[2 + 2 * d * d :])


def _flows(theta: np.ndarray, d: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``Phi (B, 3d, 3d)`` and ``Gamma (B, 3d, d)`` of a batch ``theta (B, P)`` (real or complex)."""
    B = theta.shape[0]
    beta = theta[:, 0]
    kp = theta[:, 1 : 1 + d * d].reshape(B, d, d)
    kd = theta[:, 1 + d * d : 1 + 2 * d * d].reshape(B, d, d)
    u1 = theta[:, 1 + 2 * d * d][:, None, None]
    eye = np.eye(d)
    A = np.zeros((B, 3 * d, 3 * d), dtype=theta.dtype)
    A[:, :d, :d] = -kd
    A[:, :d, d : 2 * d] = -kp
    A[:, :d, 2 * d :] = kp + u1 * kd  # Kp xd + Kd xd_dot, xd_dot = u1 xd
    A[:, d : 2 * d, :d] = eye
    A[:, 2 * d :, 2 * d :] = u1 * eye
    Phi, Gam, _, _ = flow_and_grams(A, [], dt)
    return Phi, Gam[:, :, :d] * beta[:, None, None]  # B_s = [I / m; 0; 0]


@dataclass(frozen=True)
class Fit:
    """The outcome of :meth:`HumanIdentifier.fit`."""

    theta: np.ndarray
    cost: float  # the objective at theta (data + prior), in units of sigma^2
    rows: int  # prediction errors in the data term
    iterations: int
    cond: float  # condition number of the scaled Gauss-Newton matrix at theta
    std: np.ndarray  # posterior standard deviation of each entry of theta (Gauss-Newton approximation)
    data_rank: int  # directions of theta in which the data outweigh the prior (<= P)
    converged: bool


class HumanIdentifier:
    """The data of one episode and the MAP fit of :mod:`agents.adaptive.identify`'s model.

    Parameters
    ----------
    dim, dt : the object's dimension and the control period [s].
    noise_std : ``(2 dim,)`` standard deviation of the sensor noise on ``[xdot, x]``.
    n_steps : the most samples an episode records.
    floor : an absolute floor on every standard deviation (> 0).

    Each prediction error is weighted by ``1 / sigma``, with ``sigma^2`` the noise variance plus the
    float32 rounding of both measurements of the transition (``2^-24`` of each, relative).
    """

    def __init__(self, dim: int, dt: float, noise_std: np.ndarray, n_steps: int, floor: float) -> None:
        self.d, self.dt = dim, float(dt)
        self.noise_var = np.asarray(noise_std, dtype=float) ** 2 + floor**2
        self.Y = np.zeros((n_steps + 1, 2 * dim))  # measured [xdot, x] at k
        self.F = np.zeros((n_steps + 1, dim))  # total force held over period k
        self.W = np.zeros((n_steps + 1, 2 * dim))  # 1 / sigma of transition k's prediction error
        self.n = 0  # samples recorded
        self._flow: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # (theta, Phi_y, Gamma_y)

    def clear(self) -> None:
        self.n = 0

    def sigma(self, y: np.ndarray) -> np.ndarray:
        """Standard deviation of a measurement ``y = [xdot, x]``: the sensor noise and float32 rounding."""
        return np.sqrt(self.noise_var + (ROUNDING * y) ** 2)

    def record(self, y: np.ndarray, force_prev: np.ndarray) -> None:
        """Add sample ``k = n``: ``y = [xdot, x]`` and the total force held over period ``k - 1``."""
        k = self.n
        self.Y[k] = y
        if k:
            self.F[k - 1] = force_prev
            # both ends of the transition are measured (and rounded)
            self.W[k - 1] = 1.0 / np.sqrt(self.noise_var + (ROUNDING * (np.abs(y) + np.abs(self.Y[k - 1]))) ** 2)
        self.n = k + 1

    @property
    def transitions(self) -> int:
        return max(0, self.n - 1)

    def _residuals(self, theta: np.ndarray, lo: int) -> np.ndarray:
        """Scaled prediction errors ``(B, rows)`` of transitions ``lo .. n-2`` for ``theta (B, P)``."""
        d, hi = self.d, self.n - 1
        Phi, Gam = _flows(theta, d, self.dt)
        k = np.arange(lo, hi)
        u1 = theta[:, 1 + 2 * d * d]
        c = theta[:, 2 + 2 * d * d :]
        xd = c[:, None, :] * np.exp(u1[:, None] * (self.dt * k))[:, :, None]  # (B, T, d)
        Yk, Yn, F = self.Y[lo:hi], self.Y[lo + 1 : hi + 1], self.F[lo:hi]
        pred = (
            np.einsum("bij,tj->bti", Phi[:, : 2 * d, : 2 * d], Yk)
            + np.einsum("bij,btj->bti", Phi[:, : 2 * d, 2 * d :], xd)
            + np.einsum("bij,tj->bti", Gam[:, : 2 * d], F)
        )
        return ((Yn - pred) * self.W[lo:hi]).reshape(theta.shape[0], -1)

    def prediction_error(self, theta: np.ndarray) -> float:
        """The largest scaled error of the newest transition under ``theta`` (``inf`` if none)."""
        if self.n < 2:
            return float("inf")
        d, k = self.d, self.n - 2
        if self._flow is None or not np.array_equal(self._flow[0], theta):
            Phi, Gam = _flows(theta[None], d, self.dt)
            self._flow = (theta.copy(), Phi[0, : 2 * d], Gam[0, : 2 * d])
        _, Phi_y, Gam_y = self._flow
        xd = theta[2 + 2 * d * d :] * np.exp(theta[1 + 2 * d * d] * self.dt * k)
        pred = Phi_y[:, : 2 * d] @ self.Y[k] + Phi_y[:, 2 * d :] @ xd + Gam_y @ self.F[k]
        return float(np.abs((self.Y[k + 1] - pred) * self.W[k]).max())

    def fit(
        self,
        theta0: np.ndarray,
        prior: np.ndarray,
        sigma_theta: np.ndarray,
        *,
        lo: int = 0,
        max_iter: int = 8,
        tol: float = 1e-9,
        valid: object = None,
    ) -> Fit:
        """Gauss-Newton from ``theta0`` on the transitions from ``lo`` on.

        ``valid(theta) -> bool`` keeps every step inside the region where the model is defined
        (a step that leaves it is halved). Never raises on degenerate data: with no information
        the estimate stays at the prior, and ``data_rank`` says how much the data determined.
        """
        P = theta0.size
        lo = min(max(0, lo), max(0, self.n - 1))
        theta = np.asarray(theta0, dtype=float).copy()
        E = np.eye(P) * (_H * sigma_theta)[:, None]
        scale = sigma_theta
        rows = 2 * self.d * (self.n - 1 - lo)

        def evaluate(th: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
            """Residuals, their Jacobian (scaled columns) and the objective at ``th``."""
            rc = self._residuals(th[None] + 1j * E, lo) if rows else np.zeros((P, 0), complex)
            r = rc[0].real
            pr = (th - prior) / sigma_theta
            return r, (rc.imag / _H).T, float(r @ r + pr @ pr)

        def objective(th: np.ndarray) -> float:
            r = self._residuals(th[None], lo)[0] if rows else np.zeros(0)
            pr = (th - prior) / sigma_theta
            return float(r @ r + pr @ pr)

        r, J, cost = evaluate(theta)
        it, converged = 0, False
        while it < max_iter:
            it += 1
            pr = (theta - prior) / sigma_theta
            eta = np.linalg.lstsq(np.vstack([J, np.eye(P)]), -np.concatenate([r, pr]), rcond=None)[0]
            if np.linalg.norm(eta) <= tol * (1.0 + np.linalg.norm(theta / scale)):
                converged = True
                break
            t = 1.0
            for _ in range(12):
                cand = theta + t * eta * scale
                if (valid is None or valid(cand)) and objective(cand) < cost:
                    break
                t /= 2.0
            else:
                converged = True  # no descent along the Gauss-Newton direction: at the minimum to rounding
                break
            theta = cand
            r, J, cost = evaluate(theta)
        M = np.vstack([J, np.eye(P)])
        _, sv, Vt = np.linalg.svd(M, full_matrices=False)
        std = np.sqrt(((Vt.T / sv) ** 2).sum(axis=1)) * scale  # diag((M'M)^-1) in theta's units
        sv_data = np.linalg.svd(J, compute_uv=False) if rows else np.zeros(0)
        rank = int(np.sum(sv_data > 1.0))  # directions in which the data outweigh the prior
        return Fit(theta, cost, rows, it, float(sv[0] / sv[-1]), std, rank, converged)
