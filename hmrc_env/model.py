"""The model, pure and stateless: parameters in, matrices out (docs/design.md, "The model" and "Exact discretisation").

One model serves the ParallelEnv, the vectorised simulator, the oracles and the tests; nothing
else writes the physics again. Names follow python-control: ``A, B, C, Q, R, dt``.

State ``z = [xdot (dim), x (dim), w (k1), w1 (k2)]``, positions measured from the target; input
``u = [f_1, ..., f_N]`` (each ``dim``); output ``y = C z = [xdot, x, w1]``.

Continuous cost (6)/(7), with the errata E4/E5 applied::

    c = q_pos |x - V2 w1|^2 + q_vel |xdot|^2 + sum_i R_i |f_i|^2 = z' Q_z z + u' R u,  Q_z = C' Q_y C

Sampled-data system (zero-order hold on u, exact): ``z+ = Ad z + Bd u`` and the exact integral of
c over one period ``= z' Qd z + 2 z' Nd u + u' Rd u`` (Van Loan's integrals, by scaling and squaring
so that they stay exact for stiff systems: :func:`flow_and_grams`). Because u enters the flow only
through ``v = B u``, the state-cost integrals are computed once in ``[z; v]`` coordinates, whose size
does not grow with N, for the position and velocity terms separately; any weights, team or
individual, then combine them linearly (see :class:`SampledSystem`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hmrc_env.params import HMRCParams

__all__ = [
    "ContinuousSystem",
    "Layout",
    "SampledSystem",
    "continuous_system",
    "cost_blocks",
    "discretize",
    "discretize_batch",
    "draw_scales",
    "episode_params",
    "flow_and_grams",
    "initial_state",
    "layout",
    "sample_episode",
    "sampled_system",
    "sampled_systems",
    "state_matrices",
    "symmetric_part",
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
    lay = layout(p)
    d, n = lay.dim, lay.n
    A, B = state_matrices(p, np.array([p.m]), (p.Kp * kp_scale)[None], (p.Kd * kd_scale)[None], p.U1[None])
    C = np.zeros((lay.n_y, n))
    C[np.arange(lay.n_y), lay.y_index] = 1.0
    Q_pos, Q_vel = cost_blocks(p)
    # The team weight; under cost="individual" the team cost is the sum of the robots' costs.
    Q_z = float(np.sum(p.q_pos)) * Q_pos + float(np.sum(p.q_vel)) * Q_vel
    Q_y = C @ Q_z @ C.T  # C C' = I and Q_z is zero outside y's entries, so C' Q_y C = Q_z
    R = np.kron(np.diag(p.R_resolved), np.eye(d))
    return ContinuousSystem(A[0], B[0], C, Q_pos, Q_vel, Q_z, Q_y, R, d)


def state_matrices(
    p: HMRCParams, m: np.ndarray, Kp: np.ndarray, Kd: np.ndarray, U1: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``A (S, n, n)`` and ``B (S, n, n_u)`` of S variants of ``p`` with their own mass ``m (S,)``,
    gains ``Kp, Kd (S, dim, dim)`` and human reference generator ``U1 (S, k1, k1)`` (everything
    else from ``p``). One code path for the nominal system, a time-varying and a randomised human.
    """
    lay = layout(p)
    d, n, S = lay.dim, lay.n, m.shape[0]
    A = np.zeros((S, n, n))
    m_ = m[:, None, None]
    if p.coupling == "physical":
        # m xdd = Kp (V1 w - x) + Kd (V1 U1 w - xdot) + sum f
        A[:, lay.vel, lay.vel] = -Kd / m_
        A[:, lay.vel, lay.pos] = -Kp / m_
        A[:, lay.vel, lay.w] = (Kp @ p.V1 + Kd @ p.V1 @ U1) / m_
        A[:, lay.pos, lay.vel] = np.eye(d)
        A[:, lay.w, lay.w] = U1
        A[:, lay.w1, lay.w1] = p.U2
    else:
        # Exactly as printed in section 3.1: A = m^-1 [[-Kd, -Kp, Kp V2 + Kd V2 U2, 0], [1 0 0 0],
        # [0 0 U1 0], [0 0 0 U2]] (errata E2, E3).
        A[:, lay.vel, lay.vel] = -Kd
        A[:, lay.vel, lay.pos] = -Kp
        A[:, lay.vel, lay.w] = Kp @ p.V2 + Kd @ p.V2 @ p.U2
        A[:, lay.pos, lay.vel] = np.eye(d)
        A[:, lay.w, lay.w] = U1
        A[:, lay.w1, lay.w1] = p.U2
        A = A / m_
    B = np.zeros((S, n, lay.n_u))
    for i in range(p.n_robots):
        B[:, lay.vel, i * d : (i + 1) * d] = np.eye(d) / m_
    return A, B


def cost_blocks(p: HMRCParams) -> tuple[np.ndarray, np.ndarray]:
    """Unit-weight state cost blocks: ``z' Q_pos z = |x - V2 w1|^2``, ``z' Q_vel z = |xdot|^2``."""
    lay = layout(p)
    d, n = lay.dim, lay.n
    E = np.zeros((d, n))  # position error e = x - V2 w1 = E z
    E[:, lay.pos] = np.eye(d)
    E[:, lay.w1] = -p.V2
    Q_vel = np.zeros((n, n))
    Q_vel[lay.vel, lay.vel] = np.eye(d)
    return E.T @ E, Q_vel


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
        return symmetric_part(Qd), symmetric_part(Rd), Nd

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


def symmetric_part(M: np.ndarray) -> np.ndarray:
    """``(M + M') / 2`` over the last two axes: removes the asymmetry rounding leaves in a symmetric matrix."""
    return 0.5 * (M + np.swapaxes(M, -1, -2))


# Scaling and squaring (docs/design.md, "Exact discretisation"): the series are evaluated over
# h = dt / 2^s with ||F||_1 h <= THETA, where TAYLOR terms are exact to rounding, then doubled s times.
THETA = 1.0 / 16.0
TAYLOR = 10
PSD_TOL = 1e-10  # a Gram matrix may have eigenvalues down to -PSD_TOL * its largest one (rounding)


def _T(X: np.ndarray) -> np.ndarray:
    return np.swapaxes(X, -1, -2)


def flow_and_grams(
    A: np.ndarray, Qs: list[np.ndarray], dt: float
) -> tuple[np.ndarray, np.ndarray, list[tuple[np.ndarray, np.ndarray, np.ndarray]], np.ndarray]:
    """Exact ZOH flow and Van Loan Gram integrals of S systems at once, by scaling and squaring.

    With ``F = [[A, I], [0, 0]]`` acting on ``[z; v]`` (``v = B u`` held), ``e^{F t} = [[E, Gam],
    [0, I]]`` with ``E = e^{A t}``, ``Gam = int_0^t e^{A r} dr``, and for each ``Q`` in ``Qs`` the
    Gram matrix ``W = int_0^dt e^{F' t} [[Q, 0], [0, 0]] e^{F t} dt = [[W11, W12], [W12', W22]]``.

    Each system gets its own ``s_b``, the least with ``||F||_1 dt / 2^s <= THETA``; over
    ``h = dt / 2^s_b`` the Taylor series ``E = sum (A h)^k / k!`` and ``W = sum_j h^{j+1}/(j+1)!
    L^j(M)``, ``L(X) = F' X + X F``, are exact to rounding. Then ``s_b`` doublings
    ``W <- W + Phi' W Phi``, ``Phi <- Phi^2`` reach dt. Both terms are PSD, so nothing cancels (one
    exponential of the whole Van Loan block loses every digit once ``||A|| dt`` passes ~30).

    Parameters
    ----------
    A : (S, n, n) state matrices.
    Qs : state weights, each (n, n) or (S, n, n), PSD.
    dt : the period [s].

    Returns
    -------
    E, Gam : (S, n, n) each; Ws : one ``(W11, W12, W22)`` per Q; norm_dt : (S,) ``||A||_1 dt``.
    """
    n = A.shape[1]
    norm_dt = np.abs(A).sum(axis=1).max(axis=1) * dt  # ||A||_1 dt (||F||_1 = max(that, dt) / dt)
    with np.errstate(divide="ignore"):
        s_b = np.maximum(0, np.ceil(np.log2(np.maximum(norm_dt, dt) / THETA))).astype(np.int64)
    s_b = np.where(np.isfinite(norm_dt), s_b, 0)
    h = (dt / 2.0**s_b)[:, None, None]
    Ah = A * h
    # X = e^{A h} - I, kept apart from I: doubling I + X by (I + X)^2 = I + (2 X + X^2) keeps X's
    # relative accuracy, where squaring I + X itself would multiply the rounding of I + X by 2^s.
    I = np.broadcast_to(np.eye(n), A.shape)
    P, X, Gam = Ah, Ah.copy(), I * h + Ah * (h / 2)
    for k in range(2, TAYLOR + 1):
        P = P @ Ah / k  # (A h)^k / k!
        X = X + P
        Gam = Gam + P * (h / (k + 1))
    Ws = []
    AhT = _T(Ah)
    for Q in Qs:
        X11, X12 = np.broadcast_to(Q, A.shape) * h, np.zeros_like(A)
        W11, W12, W22 = X11.copy(), X12.copy(), X12.copy()
        for j in range(1, TAYLOR + 1):
            # the next term (h L)(X) / (j + 1), blockwise with F h = [[A h, h I], [0, 0]]
            X22 = (X12 + _T(X12)) * (h / (j + 1))
            X11, X12 = (AhT @ X11 + X11 @ Ah) / (j + 1), (AhT @ X12 + X11 * h) / (j + 1)
            W11, W12, W22 = W11 + X11, W12 + X12, W22 + X22
        Ws.append([W11, W12, W22])
    for level in range(int(s_b.max(initial=0))):
        go = (level < s_b)[:, None, None]
        every = bool(go.all())

        def pick(new: np.ndarray, old: np.ndarray, go: np.ndarray = go, every: bool = every) -> np.ndarray:
            return new if every else np.where(go, new, old)

        E = I + X
        for W in Ws:
            W11, W12, W22 = W
            P1 = W11 @ Gam + W12
            W[0] = pick(W11 + _T(E) @ (W11 @ E), W11)
            W[1] = pick(W12 + _T(E) @ P1, W12)
            W[2] = pick(2.0 * W22 + _T(Gam) @ P1 + _T(W12) @ Gam, W22)
        X, Gam = pick(2.0 * X + X @ X, X), pick(2.0 * Gam + X @ Gam, Gam)
    return I + X, Gam, [(symmetric_part(W11), W12, symmetric_part(W22)) for W11, W12, W22 in Ws], norm_dt


def check_gram(G: np.ndarray, what: str, norm_dt: np.ndarray) -> None:
    """Raise ``ValueError`` unless every ``G (S, k, k)`` is finite and PSD to rounding."""
    ok = np.isfinite(G).all(axis=(1, 2))
    if ok.all():
        ev = np.linalg.eigvalsh(G)
        ok = ev[:, 0] >= -PSD_TOL * np.maximum(np.abs(ev).max(axis=1), np.finfo(float).tiny)
    if not ok.all():
        b = int(np.flatnonzero(~ok)[0])
        raise ValueError(
            f"{what}: the exact discretisation failed (||A||_1 dt = {norm_dt[b]:.3g}): its cost integrals are "
            "not finite and positive semidefinite; use a smaller dt or less extreme m, Kp, Kd, U1, U2"
        )


def discretize(
    A: np.ndarray,
    B: np.ndarray,
    Q_pos: np.ndarray,
    Q_vel: np.ndarray,
    dt: float,
    R_robot: np.ndarray,
    dim: int,
    what: str = "discretize",
) -> SampledSystem:
    """Exact ZOH discretisation and Van Loan cost integrals of one system (see :func:`flow_and_grams`).

    Raises ``ValueError`` (prefixed with ``what``) if the result is not finite and PSD to rounding.
    """
    return discretize_batch(A[None], B[None], Q_pos, Q_vel, dt, R_robot, dim, what)[0]


def discretize_batch(
    A: np.ndarray,
    B: np.ndarray,
    Q_pos: np.ndarray,
    Q_vel: np.ndarray,
    dt: float,
    R_robot: np.ndarray,
    dim: int,
    what: str = "discretize",
) -> list[SampledSystem]:
    """:func:`discretize` of S systems ``A (S, n, n)``, ``B (S, n, n_u)`` at once."""
    if not np.isfinite(A).all():
        raise ValueError(f"{what}: A is not finite (m too small or Kp, Kd, U1, U2 too large for float64)")
    with np.errstate(over="ignore", invalid="ignore"):  # checked just below
        E, Gam, Ws, norm_dt = flow_and_grams(A, [Q_pos, Q_vel], dt)
    Gs = [np.block([[W11, W12], [_T(W12), W22]]) for W11, W12, W22 in Ws]
    for G in Gs:
        check_gram(G, what, norm_dt)
    if not (np.isfinite(E).all() and np.isfinite(Gam).all()):
        b = int(np.flatnonzero(~(np.isfinite(E).all(axis=(1, 2)) & np.isfinite(Gam).all(axis=(1, 2))))[0])
        raise ValueError(f"{what}: e^(A dt) overflows (||A||_1 dt = {norm_dt[b]:.3g}); use a smaller dt")
    Bd = Gam @ B
    R = np.asarray(R_robot, float)
    return [SampledSystem(A[b], B[b], E[b], Bd[b], Gs[0][b], Gs[1][b], float(dt), R, dim) for b in range(A.shape[0])]


def _describe(p: HMRCParams) -> str:
    return f"m={p.m:g}, Kp={p.Kp.tolist()}, Kd={p.Kd.tolist()}, dt={p.dt:g}"


def sampled_system(p: HMRCParams, step: int = 0) -> SampledSystem:
    """The sampled system over control period ``step`` (the human's gains held at ``t = step dt``)."""
    kp_s, kd_s = (1.0, 1.0) if p.human_profile is None else p.human_profile.scales(step * p.dt)
    A, B = state_matrices(p, np.array([p.m]), (p.Kp * kp_s)[None], (p.Kd * kd_s)[None], p.U1[None])
    Q_pos, Q_vel = cost_blocks(p)
    return discretize(A[0], B[0], Q_pos, Q_vel, p.dt, p.R_resolved, p.dim, _describe(p))


def sampled_systems(p: HMRCParams) -> list[SampledSystem]:
    """One :class:`SampledSystem` per control period (a list of one when the human is constant).

    Periods with equal human gains share one object, so a profile with flat segments costs only
    as many discretisations as it has distinct values (computed together, in one batch).
    """
    if p.human_profile is None:
        return [sampled_system(p)]
    kp, kd = p.human_profile.scales(np.arange(p.n_steps) * p.dt)
    keys, index = np.unique(np.stack([kp, kd], axis=1), axis=0, return_inverse=True)
    S = keys.shape[0]
    A, B = state_matrices(
        p,
        np.full(S, p.m),
        p.Kp * keys[:, 0, None, None],
        p.Kd * keys[:, 1, None, None],
        np.broadcast_to(p.U1, (S, *p.U1.shape)),
    )
    Q_pos, Q_vel = cost_blocks(p)
    distinct = discretize_batch(A, B, Q_pos, Q_vel, p.dt, p.R_resolved, p.dim, _describe(p))
    return [distinct[j] for j in np.ravel(index).tolist()]


def initial_state(p: HMRCParams) -> np.ndarray:
    """``z0 = [0, x_start - x_target, w0, w1_0]`` (the object at rest)."""
    return np.concatenate([np.zeros(p.dim), p.x_start - p.x_target, p.w0_resolved, p.w1_0_resolved])


SCALE_FIELDS = ("m_scale", "Kp_scale", "Kd_scale", "U1_scale", "x_start_scale")


def draw_scales(p: HMRCParams, rng: np.random.Generator) -> np.ndarray:
    """One episode's randomisation draws ``(5,)``, in :class:`HumanRandomization` field order."""
    return scales_from_uniform(p, rng.random(len(SCALE_FIELDS)))


def scales_from_uniform(p: HMRCParams, u: np.ndarray) -> np.ndarray:
    """``low + (high - low) u`` per field for uniforms ``u (..., 5)`` in [0, 1): bit for bit what
    ``rng.uniform(low, high)`` gives, field by field (so a batch of envs is drawn at once)."""
    lo, hi = np.array([getattr(p.randomization, f) for f in SCALE_FIELDS]).T
    return lo + (hi - lo) * u


def episode_params(p: HMRCParams, scales: np.ndarray) -> HMRCParams:
    """The episode's own parameters for the draws ``scales`` (``randomization=None``)."""
    s_m, s_kp, s_kd, s_u1, s_x = scales.tolist()
    return p.replace(
        m=p.m * s_m,
        Kp=p.Kp * s_kp,
        Kd=p.Kd * s_kd,
        U1=p.U1 * s_u1,
        x_start=p.x_target + (p.x_start - p.x_target) * s_x,
        randomization=None,
    )


def sample_episode(p: HMRCParams, rng: np.random.Generator) -> tuple[HMRCParams, np.ndarray | None]:
    """Draw one episode's parameters and sensor noise from ``rng`` (the order is part of the seed
    contract: randomisation draws first, in :class:`HumanRandomization` field order, then noise,
    one row per observation; the simulator draws the same rows step by step).

    Returns the episode's own parameters (``randomization=None``: what an oracle may read) and the
    noise added to y at each of the ``n_steps + 1`` observations, or ``None`` without noise.
    """
    ep = p if p.randomization is None else episode_params(p, draw_scales(p, rng))
    noise = None
    if np.any(p.obs_noise_std > 0):
        noise = rng.standard_normal((p.n_steps + 1, p.obs_noise_std.size)) * p.obs_noise_std
    return ep, noise
