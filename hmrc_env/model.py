"""The model, pure and stateless: parameters in, matrices out (DESIGN §2–§3).

One model serves the ParallelEnv, the vectorised simulator, the oracles and the tests; nothing
else writes the physics again. Names follow python-control: ``A, B, C, Q, R, dt``.

State ``z = [xdot (dim), x (dim), w (k1), w1 (k2)]``, positions measured from the target; input
``u = [f_1, ..., f_N]`` (each ``dim``); output ``y = C z = [xdot, x, w1]``.

Continuous cost (6)/(7), with the errata E4/E5 applied::

    c = q_pos |x - V2 w1|^2 + q_vel |xdot|^2 + sum_i R_i |f_i|^2 = z' Q_z z + u' R u,  Q_z = C' Q_y C

Sampled-data system (zero-order hold on u, exact): ``z+ = Ad z + Bd u`` and the exact integral of
c over one period ``= z' Qd z + 2 z' Nd u + u' Rd u`` (Van Loan). Because u enters the flow only
through ``v = B u``, the state-cost integrals are computed once in ``[z; v]`` coordinates, whose size
does not grow with N, for the position and velocity terms separately; any weights, team or
individual, then combine them linearly (see :class:`SampledSystem`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from hmrc_env.params import HMRCParams

__all__ = [
    "ContinuousSystem",
    "Layout",
    "SampledSystem",
    "continuous_system",
    "discretize",
    "initial_state",
    "layout",
    "sample_episode",
    "sampled_system",
    "sampled_systems",
]


@dataclass(frozen=True)
class Layout:
    """Sizes and index slices of the state, input and output vectors."""

    dim: int
    k1: int
    k2: int
    n_robots: int

    @property
    def n(self) -> int:
        """State size ``2 dim + k1 + k2``."""
        return 2 * self.dim + self.k1 + self.k2

    @property
    def n_u(self) -> int:
        return self.n_robots * self.dim

    @property
    def n_y(self) -> int:
        return 2 * self.dim + self.k2

    @property
    def vel(self) -> slice:
        return slice(0, self.dim)

    @property
    def pos(self) -> slice:
        return slice(self.dim, 2 * self.dim)

    @property
    def w(self) -> slice:
        return slice(2 * self.dim, 2 * self.dim + self.k1)

    @property
    def w1(self) -> slice:
        return slice(2 * self.dim + self.k1, self.n)

    @property
    def y_index(self) -> np.ndarray:
        """Indices of z that make up y (C selects them)."""
        return np.r_[0 : 2 * self.dim, self.w1.start : self.n]


def layout(p: HMRCParams) -> Layout:
    return Layout(p.dim, p.k1, p.k2, p.n_robots)


@dataclass(frozen=True, eq=False)
class ContinuousSystem:
    """``z_dot = A z + B u``, ``y = C z``; unit-weight cost blocks on z; team ``Q_z`` and ``R``."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    Q_pos: np.ndarray  # z' Q_pos z = |x - V2 w1|^2
    Q_vel: np.ndarray  # z' Q_vel z = |xdot|^2
    Q_z: np.ndarray  # team state weight q_pos Q_pos + q_vel Q_vel
    Q_y: np.ndarray  # the same weight on y: Q_z = C' Q_y C
    R: np.ndarray  # team input weight, blockdiag(R_i I_dim)

    dim: int

    @property
    def B_i(self) -> list[np.ndarray]:
        """Each robot's input matrix (its ``dim`` columns of B)."""
        d = self.dim
        return [self.B[:, j : j + d] for j in range(0, self.B.shape[1], d)]


def continuous_system(p: HMRCParams, kp_scale: float = 1.0, kd_scale: float = 1.0) -> ContinuousSystem:
    """Build ``A, B, C`` and the cost weights of (5)–(7) for any N, dim and reference dimension.

    ``kp_scale``/``kd_scale`` multiply the human's gains (the time-varying human).
    """
    L = layout(p)
    d, n = L.dim, L.n
    Kp, Kd = p.Kp * kp_scale, p.Kd * kd_scale
    A = np.zeros((n, n))
    if p.coupling == "physical":
        # m xdd = Kp (V1 w - x) + Kd (V1 U1 w - xdot) + sum f
        A[L.vel, L.vel] = -Kd / p.m
        A[L.vel, L.pos] = -Kp / p.m
        A[L.vel, L.w] = (Kp @ p.V1 + Kd @ p.V1 @ p.U1) / p.m
        A[L.pos, L.vel] = np.eye(d)
        A[L.w, L.w] = p.U1
        A[L.w1, L.w1] = p.U2
    else:
        # Exactly as printed in section 3.1: A = m^-1 [[-Kd, -Kp, Kp V2 + Kd V2 U2, 0], [1 0 0 0],
        # [0 0 U1 0], [0 0 0 U2]] (errata E2, E3).
        A[L.vel, L.vel] = -Kd
        A[L.vel, L.pos] = -Kp
        A[L.vel, L.w] = Kp @ p.V2 + Kd @ p.V2 @ p.U2
        A[L.pos, L.vel] = np.eye(d)
        A[L.w, L.w] = p.U1
        A[L.w1, L.w1] = p.U2
        A = A / p.m
    B = np.zeros((n, L.n_u))
    for i in range(p.n_robots):
        B[L.vel, i * d : (i + 1) * d] = np.eye(d) / p.m
    C = np.zeros((L.n_y, n))
    C[np.arange(L.n_y), L.y_index] = 1.0
    # Position error e = x - V2 w1 = E z
    E = np.zeros((d, n))
    E[:, L.pos] = np.eye(d)
    E[:, L.w1] = -p.V2
    Q_pos = E.T @ E
    Q_vel = np.zeros((n, n))
    Q_vel[L.vel, L.vel] = np.eye(d)
    # The team weight; under cost="individual" the team cost is the sum of the robots' costs.
    Q_z = float(np.sum(p.q_pos)) * Q_pos + float(np.sum(p.q_vel)) * Q_vel
    Q_y = C @ Q_z @ C.T  # C C' = I and Q_z is zero outside y's entries, so C' Q_y C = Q_z
    R = np.kron(np.diag(p.R_resolved), np.eye(d))
    return ContinuousSystem(A, B, C, Q_pos, Q_vel, Q_z, Q_y, R, d)


@dataclass(frozen=True, eq=False)
class SampledSystem:
    """The exact zero-order-hold discretisation of one parameter set over one period ``dt``.

    ``Ad = e^{A dt}``, ``Bd = (int_0^dt e^{A s} ds) B``. ``G_pos``/``G_vel`` are ``2n x 2n`` Gram
    matrices in ``[z; v]`` with ``v = B u``: ``int_0^dt |x - V2 w1|^2 dt = [z;v]' G_pos [z;v]``, and
    likewise for ``|xdot|^2``. Force terms are exact without integration: u is held, so
    ``int R_i |f_i|^2 = dt R_i |f_i|^2``.
    """

    A: np.ndarray
    B: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    G_pos: np.ndarray
    G_vel: np.ndarray
    dt: float
    R_robot: np.ndarray  # (N,) force weights
    dim: int

    def cost_matrices(
        self, q_pos: float, q_vel: float, R: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(Qd, Rd, Nd)`` with ``int c dt = z' Qd z + u' Rd u + 2 z' Nd u`` for weights
        ``q_pos, q_vel`` and input weight ``R`` (``n_u x n_u``; default the team's)."""
        n = self.A.shape[0]
        G = q_pos * self.G_pos + q_vel * self.G_vel
        if R is None:
            R = np.kron(np.diag(self.R_robot), np.eye(self.dim))
        Qd = G[:n, :n]
        Nd = G[:n, n:] @ self.B
        Rd = self.B.T @ G[n:, n:] @ self.B + self.dt * R
        return _sym(Qd), _sym(Rd), Nd

    def robot_cost_matrices(self, p: HMRCParams, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Robot i's ``(Qd, Rd, Nd)`` under ``cost="individual"`` (only its own force is charged)."""
        R = np.zeros((self.B.shape[1],) * 2)
        sl = slice(i * self.dim, (i + 1) * self.dim)
        R[sl, sl] = self.R_robot[i] * np.eye(self.dim)
        return self.cost_matrices(float(p.q_pos_per_robot[i]), float(p.q_vel_per_robot[i]), R)

    def team_cost_matrices(self, p: HMRCParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(Qd, Rd, Nd)`` of the team cost (the sum of the robots' costs under ``individual``:
        state weights summed, each force charged once)."""
        if p.cost == "team":
            return self.cost_matrices(p.q_pos, p.q_vel)
        return self.cost_matrices(float(np.sum(p.q_pos)), float(np.sum(p.q_vel)))


def _sym(M: np.ndarray) -> np.ndarray:
    return 0.5 * (M + M.T)


def discretize(
    A: np.ndarray, B: np.ndarray, Q_pos: np.ndarray, Q_vel: np.ndarray, dt: float, R_robot: np.ndarray, dim: int
) -> SampledSystem:
    """Exact ZOH discretisation and Van Loan cost integrals, in one matrix exponential.

    With ``F = [[A, I], [0, 0]]`` acting on ``[z; v]`` and ``H = [[-F', 0, M1], [0, -F', M2],
    [0, 0, F]] dt``, ``expm(H)`` holds ``e^{F dt}`` bottom-right and, with it, the Gram integrals
    ``int_0^dt e^{F' s} M_j e^{F s} ds = e^{F' dt} E_j`` (Van Loan, 1978).
    """
    n = A.shape[0]
    F = np.zeros((2 * n, 2 * n))
    F[:n, :n] = A
    F[:n, n:] = np.eye(n)
    M1 = np.zeros((2 * n, 2 * n))
    M1[:n, :n] = Q_pos
    M2 = np.zeros((2 * n, 2 * n))
    M2[:n, :n] = Q_vel
    k = 2 * n
    H = np.zeros((3 * k, 3 * k))
    H[:k, :k] = -F.T
    H[k : 2 * k, k : 2 * k] = -F.T
    H[:k, 2 * k :] = M1
    H[k : 2 * k, 2 * k :] = M2
    H[2 * k :, 2 * k :] = F
    E = scipy.linalg.expm(H * dt)
    Phi = E[2 * k :, 2 * k :]
    G_pos = _sym(Phi.T @ E[:k, 2 * k :])
    G_vel = _sym(Phi.T @ E[k : 2 * k, 2 * k :])
    Ad = Phi[:n, :n].copy()
    Bd = Phi[:n, n:] @ B
    return SampledSystem(A, B, Ad, Bd, G_pos, G_vel, float(dt), np.asarray(R_robot, float), dim)


def sampled_system(p: HMRCParams, step: int = 0) -> SampledSystem:
    """The sampled system over control period ``step`` (the human's gains held at ``t = step dt``)."""
    kp_s, kd_s = (1.0, 1.0) if p.human_profile is None else p.human_profile.scales(step * p.dt)
    cs = continuous_system(p, float(kp_s), float(kd_s))
    return discretize(cs.A, cs.B, cs.Q_pos, cs.Q_vel, p.dt, p.R_resolved, p.dim)


def sampled_systems(p: HMRCParams) -> list[SampledSystem]:
    """One :class:`SampledSystem` per control period (a list of one when the human is constant).

    Periods with equal human gains share one object, so a profile with flat segments costs only
    as many matrix exponentials as it has distinct values.
    """
    if p.human_profile is None:
        return [sampled_system(p)]
    kp, kd = p.human_profile.scales(np.arange(p.n_steps) * p.dt)
    cache: dict[tuple[float, float], SampledSystem] = {}
    out = []
    for step, key in enumerate(zip(kp.tolist(), kd.tolist(), strict=True)):
        if key not in cache:
            cache[key] = sampled_system(p, step)
        out.append(cache[key])
    return out


def initial_state(p: HMRCParams) -> np.ndarray:
    """``z0 = [0, x_start - x_target, w0, w1_0]`` (the object at rest)."""
    return np.concatenate([np.zeros(p.dim), p.x_start - p.x_target, p.w0_resolved, p.w1_0_resolved])


def sample_episode(p: HMRCParams, rng: np.random.Generator) -> tuple[HMRCParams, np.ndarray | None]:
    """Draw one episode's parameters and sensor noise from ``rng`` (the order is part of the seed
    contract: randomisation draws first, in :class:`HumanRandomization` field order, then noise).

    Returns the episode's own parameters (``randomization=None``: what an oracle may read) and the
    noise added to y at each of the ``n_steps + 1`` observations, or ``None`` without noise.
    """
    ep = p
    r = p.randomization
    if r is not None:
        s = {f: rng.uniform(*getattr(r, f)) for f in ("m_scale", "Kp_scale", "Kd_scale", "U1_scale", "x_start_scale")}
        ep = p.replace(
            m=p.m * s["m_scale"],
            Kp=p.Kp * s["Kp_scale"],
            Kd=p.Kd * s["Kd_scale"],
            U1=p.U1 * s["U1_scale"],
            x_start=p.x_target + (p.x_start - p.x_target) * s["x_start_scale"],
            randomization=None,
        )
    noise = None
    if np.any(p.obs_noise_std > 0):
        noise = rng.standard_normal((p.n_steps + 1, p.obs_noise_std.size)) * p.obs_noise_std
    return ep, noise
