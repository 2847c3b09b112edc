"""The ADP agent's observer and critic as one ODE on a flat state, and its integration over an env step.

Each copy of the learner (one centralised, N decentralised) has the flat state
``x = [zhat (n), W1 (n p1), V1 (p1 nx), W2 (p2)]``, ``nx = n + n_u``. :class:`ObserverCritic` holds
what the laws need (sizes, design matrices, cost weights) and evaluates

* the observer (11)-(12): ``zhat_dot = Ac zhat + L y + W1 tanh(V1 xi)``, ``Ac = A0 - L C``,
  ``xi = [zhat, u]``;
* the observer weights (13): ``W1_dot = -k1 g S1' - k2 |ytilde| W1``,
  ``V1_dot = -k3 ((g' W1) o S1')' sgn(xi)' - k4 |ytilde| V1``, with ``g = Ac^-T C' ytilde`` and
  ``S1' = 1 - S1 o S1`` (corrected, E8, E9) or ``g = Ac^-T C' |ytilde| 1`` and ``S1' = 1 - S1`` (printed);
* the critic (17)-(18): ``W2_dot = -k5 sigma / (sigma' sigma + 1)^2 (sigma' W2 + zhat' Q_z zhat + f'Rf)``
  with ``sigma = dS2/dz zhat_dot`` (corrected, E10) or ``dS2/dz zhat`` (printed);
* the forces (14)-(15): ``f_i = -1/2 R_i^-1 (dGhat/df_i)' Gamma_z`` at ``xi = [zhat, u_prev]`` (E12).

Between two env samples the force is held (zero-order, as the env holds it) and so is ``y``, or ``y`` is
interpolated linearly towards the next sample (``y_hold``). :meth:`ObserverCritic.integrate` takes
``substeps`` steps of size ``h = dt / substeps`` with one of three integrators:

* ``"exponential"`` (default), exponential Euler: ``zhat += Gamma_h zhat_dot``,
  ``Gamma_h = int_0^h e^{Ac s} ds``, exact for the stiff linear part ``Ac`` (eigenvalues down to
  -49.7 /s on ``paper``) and Euler for the network and the weights, whose rates are slow; one
  evaluation of the laws per substep;
* ``"euler"``: explicit Euler for everything;
* ``"rk4"``: classical Runge-Kutta (four evaluations), the converged reference (docs/adp.md ("Integration")).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from agents.adp.config import ADPConfig, Mode, Variant
from agents.adp.laws import default_observer, monomial_pairs, pair_tensor
from agents.base import EnvConfig

__all__ = ["Gains", "ObserverCritic", "copy_costs"]

#: ``(k1, k2, k3, k4, k5)`` in force for one integration (zeros: learning off).
Gains = tuple[float, float, float, float, float]


def copy_costs(env: EnvConfig, C: np.ndarray, mode: Mode, variant: Variant) -> tuple[np.ndarray, np.ndarray]:
    """Each copy's cost weights, ``c_m = zhat' Q_z[m] zhat + sum_j Rw[m, j] u_j^2``.

    Centralised (one copy): the team cost, or the sum of the robots' costs under ``cost="individual"``.
    Decentralised (copy i): the team cost, or robot i's own ``q_pos_i, q_vel_i, R_i`` under
    ``cost="individual"``. ``Q_z = C' Q C`` (E11); ``variant="printed"`` reads the ``n_y x n_y`` Q of (7)
    on the leading ``n_y`` entries of ``zhat`` instead, i.e. ``blkdiag(Q, 0)``.

    Returns
    -------
    Qz : (M, n, n) array.
    Rw : (M, n_u) array, the weight of each force component in copy m's cost.
    """
    d, N = env.dim, env.n_robots
    k = np.atleast_2d(env.U2).shape[0]
    n, n_y = 2 * d + 2 * k, env.n_y
    V2 = np.atleast_2d(np.asarray(env.V2, dtype=float)).reshape(d, k)
    E = np.zeros((d, n))  # x - V2 w1
    E[:, d : 2 * d] = np.eye(d)
    E[:, 2 * d + k :] = -V2
    Ev = np.zeros((d, n))  # xdot
    Ev[:, :d] = np.eye(d)
    Qpos, Qvel = E.T @ E, Ev.T @ Ev
    R = np.asarray(env.R, dtype=float)
    qp, qv = np.asarray(env.q_pos, dtype=float), np.asarray(env.q_vel, dtype=float)
    team = env.cost == "team"
    if mode == "centralised":
        qps = np.array([qp[0] if team else qp.sum()])
        qvs = np.array([qv[0] if team else qv.sum()])
        Rw = R[None, :]
    else:
        qps = np.full(N, qp[0]) if team else qp
        qvs = np.full(N, qv[0]) if team else qv
        Rw = np.tile(R, (N, 1)) if team else np.diag(R)
    Qz = qps[:, None, None] * Qpos + qvs[:, None, None] * Qvel  # E11: C' Q C
    if variant == "printed":
        Qy = C @ Qz @ C.T
        Qz = np.zeros((Qz.shape[0], n, n))
        Qz[:, :n_y, :n_y] = Qy
    return Qz, np.repeat(Rw, d, axis=1)


class ObserverCritic:
    """The laws (11)-(19) of every copy on its flat state ``[zhat, W1, V1, W2]``, and their integration.

    Built from the public :class:`~agents.base.EnvConfig` only. Raises ``ValueError`` if the
    observation is not the output y, if the sizes disagree, if ``A0, L`` have the wrong shapes or if
    ``Ac = A0 - L C`` is not Hurwitz.

    Attributes: the sizes ``n`` (observer state), ``n_y``, ``n_u``, ``nx = n + n_u``, ``p2``, ``dim``,
    ``N``, ``k_ref`` (size of a reference state), ``M`` (copies), ``D`` (length of a flat state); the
    matrices ``A0, L, C, Ac``, ``R`` (per robot), ``Qz, Rw`` (:func:`copy_costs`); ``y_index`` (where
    y sits in zhat); ``dt, substeps, h``.
    """

    def __init__(self, env: EnvConfig, config: ADPConfig, variant: Variant, mode: Mode) -> None:
        if env.observation != "output":
            raise ValueError(
                f"ADPAgent is an output-feedback agent: it needs observation='output', got {env.observation!r}"
            )
        c = self.config = config
        d, N = env.dim, env.n_robots
        k = np.atleast_2d(env.U2).shape[0]
        n_y = env.n_y
        if n_y != 2 * d + k:
            raise ValueError(f"EnvConfig.n_y={n_y} is inconsistent with dim={d} and the size {k} of U2")
        n, n_u = 2 * d + 2 * k, N * d
        self.n, self.n_y, self.n_u, self.nx, self.p2 = n, n_y, n_u, n + n_u, n * (n + 1) // 2
        self.dim, self.N, self.k_ref = d, N, k
        self.M = 1 if mode == "centralised" else N
        self._observer(env)
        V2 = np.atleast_2d(np.asarray(env.V2, dtype=float)).reshape(d, k)
        self.V2_pinv = np.linalg.pinv(V2)
        self.Qz, self.Rw = copy_costs(env, self.C, mode, variant)
        self.R = np.asarray(env.R, dtype=float)
        self.Rinv = 1.0 / np.repeat(self.R, d)  # (n_u,)
        self._pa, self._pb = monomial_pairs(n)
        self._pab = self._pa * n + self._pb  # flat index of (a, b) in an n x n matrix
        self.T = pair_tensor(n).reshape(self.p2, n * n)
        # Flat layout of one copy: [zhat (n), W1 (n p1), V1 (p1 nx), W2 (p2)]
        p1 = c.p1
        o = np.cumsum([0, n, n * p1, p1 * self.nx, self.p2])
        self.sl = [slice(int(o[i]), int(o[i + 1])) for i in range(4)]
        self.D = int(o[-1])
        self._printed = variant == "printed"
        self._zeros_WV, self._zeros_W2 = np.zeros(n * p1 + p1 * self.nx), np.zeros(self.p2)
        self._leak_cache: tuple[float, float, np.ndarray] | None = None
        self.row_mask = None
        if c.nn_rows == "velocity":  # Ghat only in the acceleration rows: the robots know x_dot = xdot and U2
            self.row_mask = np.zeros(n)
            self.row_mask[:d] = 1.0
        self.dt = env.dt
        self.substeps = c.substeps if c.substeps is not None else max(1, math.ceil(env.dt / c.max_step - 1e-9))
        self.h = env.dt / self.substeps
        # Exponential Euler: zhat += Gamma_h zhat_dot with Gamma_h = int_0^h e^{Ac s} ds = Ac^-1 (e^{Ac h} - I)
        F = np.zeros((2 * n, 2 * n))
        F[:n, :n], F[:n, n:] = self.Ac, np.eye(n)
        self._Gamma_h = scipy.linalg.expm(F * self.h)[:n, n:]

    def _observer(self, env: EnvConfig) -> None:
        """``A0, L`` (the config's or the printed ones), ``C`` (y = C zhat) and ``Ac = A0 - L C``, checked."""
        c, d, n, n_y, k = self.config, self.dim, self.n, self.n_y, self.k_ref
        A0d, Ld = default_observer(d, env.U2, env.V2)
        A0 = A0d if c.A0 is None else np.asarray(c.A0, dtype=float)
        L = Ld if c.L is None else np.asarray(c.L, dtype=float)
        if A0.shape != (n, n) or L.shape != (n, n_y):
            raise ValueError(f"A0 must be {n}x{n} and L {n}x{n_y}, got {A0.shape} and {L.shape}")
        C = np.zeros((n_y, n))
        self.y_index = np.r_[0 : 2 * d, 2 * d + k : n]
        C[np.arange(n_y), self.y_index] = 1.0
        Ac = A0 - L @ C
        eig = np.linalg.eigvals(Ac)
        if not np.all(eig.real < 0):
            raise ValueError(f"A0 - L C must be Hurwitz; its eigenvalues are {np.round(eig, 4).tolist()}")
        self.A0, self.L, self.C, self.Ac = A0, L, C, Ac
        self._K1 = np.linalg.inv(Ac).T @ C.T  # (n, n_y): Ac^-T C'
        self._K1_ones = self._K1 @ np.ones(n_y)  # printed (13): Ac^-T C' |ytilde| 1

    def views(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``zhat (M, n), W1 (M, n, p1), V1 (M, p1, nx), W2 (M, p2)``: views into the flat states ``X (M, D)``."""
        M, n, p1 = X.shape[0], self.n, self.config.p1
        s = self.sl
        return X[:, s[0]], X[:, s[1]].reshape(M, n, p1), X[:, s[2]].reshape(M, p1, self.nx), X[:, s[3]]

    # ------------------------------------------------------------------------------------------- the ODE
    def rhs(
        self, x: np.ndarray, m: int, y: np.ndarray, Ly: np.ndarray, u: np.ndarray, fRf: float, gains: Gains
    ) -> np.ndarray:
        """Time derivative of copy m's flat state ``x = [zhat, W1, V1, W2]``: (11)-(12) for zhat, (13)
        for W1 and V1, (17)-(18) for W2 (corrected or printed). ``Ly = L y``, ``fRf = sum_j Rw[m, j] u_j^2``."""
        k1, k2, k3, k4, k5 = gains
        n, s = self.n, self.sl
        zh = x[:n]
        W1 = x[s[1]].reshape(n, -1)
        V1 = x[s[2]].reshape(-1, self.nx)
        xi = np.concatenate((zh, u))
        S = np.tanh(V1 @ xi)
        zd = self.Ac @ zh + Ly + W1 @ S  # (11): A0 zh + Ghat + L (y - C zh)
        if k1 or k2 or k3 or k4:
            yt = y - zh[self.y_index]
            nrm = math.sqrt(yt @ yt)
            if self._printed:
                g = nrm * self._K1_ones  # Ac^-T C' |ytilde| 1
                dS = 1.0 - S  # (I - diag(S)) as printed
            else:
                g = self._K1 @ yt  # Ac^-T C' ytilde        (E8)
                dS = 1.0 - S * S  # tanh' = 1 - S o S         (E9)
            hV = (g @ W1) * dS  # (ytilde' C Ac^-1 W1 (I - diag(.)))'
            gW = -k1 * g if self.row_mask is None else (-k1 * self.row_mask) * g
            # [dW1, dV1] = [-k1 g S', -k3 hV sgn(xi)'] - |ytilde| [k2 W1, k4 V1]
            dWV = np.concatenate(((gW[:, None] * S).ravel(), ((-k3 * hV)[:, None] * np.sign(xi)).ravel()))
            dWV -= (nrm * self._leak(k2, k4)) * x[s[1].start : s[2].stop]
        else:
            dWV = self._zeros_WV
        if k5:
            if self._printed:
                sigma = 2.0 * zh[self._pa] * zh[self._pb]  # (18) as printed: dS2/dz zhat = 2 S2
            else:
                Z = zh[:, None] * zd
                sigma = (Z + Z.T).ravel()[self._pab]  # (18) with E10: dS2/dz zhat_dot
            e = sigma @ x[s[3]] + (self.Qz[m] @ zh) @ zh + fRf  # (17): the Hamiltonian residual
            dW2 = (-k5 * e / (sigma @ sigma + 1.0) ** 2) * sigma
        else:
            dW2 = self._zeros_W2
        return np.concatenate((zd, dWV, dW2))

    def _leak(self, k2: float, k4: float) -> np.ndarray:
        """``[k2 (masked rows), k4]`` per entry of ``[W1, V1]`` (the e-modification gains of (13)), cached."""
        if self._leak_cache is None or self._leak_cache[:2] != (k2, k4):
            n, p1 = self.n, self.config.p1
            kW = np.full((n, p1), k2) if self.row_mask is None else k2 * self.row_mask[:, None] * np.ones(p1)
            self._leak_cache = (k2, k4, np.concatenate((kW.ravel(), np.full(p1 * self.nx, k4))))
        return self._leak_cache[2]

    def integrate(self, X: np.ndarray, y0: np.ndarray, y1: np.ndarray, u: np.ndarray, gains: Gains) -> np.ndarray:
        """Every copy's flat state after one env step from ``X (M, D)``: u held, y held at ``y0`` or
        interpolated towards ``y1``; ``substeps`` steps of exponential Euler, Euler or RK4. Returns a new array."""
        h, ns, n = self.h, self.substeps, self.n
        rk4, expo = self.config.integrator == "rk4", self.config.integrator == "exponential"
        Ly0 = self.L @ y0
        linear = self.config.y_hold == "linear"
        if linear:
            dy, dLy = y1 - y0, self.L @ (y1 - y0)
        held = [(y0, Ly0)] * 3
        out = np.empty_like(X)
        for m in range(self.M):
            x = X[m]
            fRf = float(self.Rw[m] @ (u * u))
            for j in range(ns):
                ys = held
                if linear:  # y and L y at the substep's start, middle and end
                    ys = [(y0 + t * dy, Ly0 + t * dLy) for t in (j / ns, (j + 0.5) / ns, (j + 1.0) / ns)]
                d1 = self.rhs(x, m, *ys[0], u, fRf, gains)
                if not rk4:
                    dx = h * d1
                    if expo:  # exponential Euler: exact for the linear part Ac of (11)
                        dx[:n] = self._Gamma_h @ d1[:n]
                    x = x + dx
                    continue
                d2 = self.rhs(x + (0.5 * h) * d1, m, *ys[1], u, fRf, gains)
                d3 = self.rhs(x + (0.5 * h) * d2, m, *ys[1], u, fRf, gains)
                d4 = self.rhs(x + h * d3, m, *ys[2], u, fRf, gains)
                x = x + (h / 6.0) * (d1 + 2.0 * (d2 + d3) + d4)
            out[m] = x
        return out

    # ------------------------------------------------------------------------------------------- forces
    def copy_forces(self, x: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """(14)-(15) for one copy: every robot's ``f_i = -1/2 R_i^-1 (dGhat/df_i)' Gamma_z`` at
        ``xi = [zhat, u_prev]`` (E12). Evaluated as ``V1_u' ((1 - S o S) o (W1' Gamma_z))``."""
        n, s = self.n, self.sl
        zh = x[s[0]]
        W1 = x[s[1]].reshape(n, self.config.p1)
        V1 = x[s[2]].reshape(self.config.p1, self.nx)
        S = np.tanh(V1 @ np.concatenate((zh, u_prev)))
        gz = 2.0 * ((x[s[3]] @ self.T).reshape(n, n) @ zh)  # (19): Gamma_z = dS2/dz' W2 = 2 P zhat
        return (-0.5 * self.Rinv) * (((1.0 - S * S) * (gz @ W1)) @ V1[:, n:])

    def forces(self, X: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """The joint force: copy 0's in centralised mode; robot i's own block from copy i in decentralised."""
        if self.M == 1:
            return self.copy_forces(X[0], u_prev)
        d = self.dim
        f = np.empty(self.n_u)
        for m in range(self.M):
            f[m * d : (m + 1) * d] = self.copy_forces(X[m], u_prev)[m * d : (m + 1) * d]
        return f
