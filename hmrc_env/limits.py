"""Limits checked before a simulator is built: representable motion, exact costs and a memory budget.

* :func:`check_representable`: every observation must stay within ``OBS_BOUND`` (float32's range
  is 3.4e38) over the horizon for every admissible force sequence. A start state, a reference
  generator (``U1``, ``U2``), a human–object loop (``m``, ``Kp``, ``Kd``) or a noise level that
  would break it raises ``ValueError`` naming the fields and the bound. A reference or loop that
  grows but stays representable is allowed, with a warning.
* :func:`check_precision`: the cost integrals must be exact to ``PRECISION`` relative. Their error
  is estimated by computing them along two rounding paths (over dt, and over dt / 3 composed) and
  comparing the step costs of the free motion from the start (called by :func:`check_representable`,
  at the extreme humans of the randomisation and profile); a human–object loop so
  stiff against its references that float64 cannot resolve the cost (e.g. ``Kp=1e8, m=1e-3``)
  raises ``ValueError`` naming ``m, Kp, Kd, dt`` and the estimate (and so does ``||A||_1 dt`` beyond
  ``MAX_NORM_DT``, where the estimate is not trusted).
* :func:`check_memory`: an estimate of what the simulator would allocate, from ``n_robots``,
  ``horizon / dt`` and the batch size (the observations kept per env included), against a budget
  (``memory_budget_gib``, default ``DEFAULT_MEMORY_BUDGET_GIB``); :func:`check_optimum_memory`
  likewise for the exact optimum J* (``(N dim)^2`` input weights, the Riccati values of every
  period). Both are arithmetic on the sizes: they run before anything that grows with them is
  allocated or looped over.
"""

from __future__ import annotations

import itertools
import warnings
from collections.abc import Iterator

import numpy as np

from hmrc_env import model
from hmrc_env.params import HMRCParams

__all__ = [
    "DEFAULT_MEMORY_BUDGET_GIB",
    "NOISE_SIGMAS",
    "OBS_BOUND",
    "PRECISION",
    "check_memory",
    "check_optimum_memory",
    "check_precision",
    "check_representable",
    "memory_estimate",
    "optimum_memory_estimate",
]

OBS_BOUND = 1e30  # |observation| must stay below this (float32's max is 3.4e38: a margin for the estimate)
NOISE_SIGMAS = 9.0  # a Gaussian sample beyond 9 sigma has probability 2e-19
DEFAULT_MEMORY_BUDGET_GIB = 8.0
NOISE_CHUNK = 64  # noise rows drawn at a time per env (the stream is the same as one row per step)
# Each step's cost must be exact to PRECISION relative, or to the rounding of a float64 state's cost
# (ROUNDING_FLOOR eps dt (sum_i sqrt(Q_ii) |z_i|)^2). The refusal bound is five times tighter than the
# 1e-9 promised: the two-path estimate was measured to undershoot the true error by up to 5x.
PRECISION = 1e-9
ESTIMATE_MARGIN = 5.0
ROUNDING_FLOOR = 16.0
# Beyond this ||A||_1 dt the two-path estimate was seen to miss the error (Kp=1e8, Kd=1e-3, m=1e-3,
# dt=0.5: ||A||_1 dt = 5e10, both paths off by 1.6e-5 alike), so such systems are refused outright.
MAX_NORM_DT = 1e9
PROBE_STEPS = 32  # free-motion steps probed one by one, then at doubling step counts


def _variants(p: HMRCParams) -> tuple[np.ndarray, ...]:
    """``(m, Kp, Kd, U1, x_scale)`` at the corners of the randomisation and of the human profile:
    the extreme humans an episode may draw (the bound is checked at these corners)."""
    r, prof = p.randomization, p.human_profile
    rng = (lambda f: (1.0, 1.0)) if r is None else (lambda f: getattr(r, f))
    kp_t = (1.0, 1.0) if prof is None else (min(prof.kp_scale), max(prof.kp_scale))
    kd_t = (1.0, 1.0) if prof is None else (min(prof.kd_scale), max(prof.kd_scale))
    rows = sorted(
        set(
            itertools.product(
                rng("m_scale"),
                [a * b for a in rng("Kp_scale") for b in kp_t],
                [a * b for a in rng("Kd_scale") for b in kd_t],
                rng("U1_scale"),
            )
        )
    )
    s = np.array(rows)
    x_scale = max(abs(v) for v in rng("x_start_scale"))
    return (
        p.m * s[:, 0],
        p.Kp * s[:, 1, None, None],
        p.Kd * s[:, 2, None, None],
        p.U1 * s[:, 3, None, None],
        np.full(len(s), x_scale),
    )


def _flows(A: np.ndarray, dt: float, T: float) -> Iterator[tuple[float, np.ndarray]]:
    """``(t, e^{A t})`` at times in ``(0, T]``: geometric from dt (fast transients: ``e^{A dt}``
    squared), then 32 even steps (powers of ``e^{A T/32}``); two exact flows, the rest products."""
    E, t = model.flow_and_grams(A, [], dt)[0], dt
    while t < T / 32:
        yield t, E
        E, t = E @ E, 2 * t
    step = model.flow_and_grams(A, [], T / 32)[0]
    E = step
    for j in range(1, 33):
        yield T * j / 32, E
        E = E @ step


def _growth(U: np.ndarray) -> float:
    return float(np.linalg.eigvals(U).real.max()) if U.size else -np.inf


def check_representable(p: HMRCParams) -> None:
    """Raise ``ValueError`` if an observation could leave ``|obs| < OBS_BOUND`` within the horizon.

    The state is ``z(t) = e^{A t} z0 + int_0^t e^{A s} v(t - s) ds`` with ``|v| <= N force_limit / m``
    (the forces' acceleration). The check bounds ``|e^{A t} z0|`` and the forced part with the exact
    flow at times geometric from dt, then 32 even ones (see ``_flows``), at the extreme humans of the
    randomisation and profile; the noise at ``NOISE_SIGMAS`` standard deviations.
    """
    lay = model.layout(p)
    T, B_ = p.horizon, OBS_BOUND
    std = float(np.max(p.obs_noise_std, initial=0.0))
    if NOISE_SIGMAS * std > B_:
        raise ValueError(
            f"obs_noise_std={p.obs_noise_std.tolist()} is invalid: expected noise that stays within the "
            f"observation bound {B_:g} ({NOISE_SIGMAS:g} std = {NOISE_SIGMAS * std:.3g})"
        )
    m, Kp, Kd, U1, x_scale = _variants(p)
    z0 = model.initial_state(p)
    dx = p.x_start - p.x_target
    for name, sl, fields in (
        ("position", lay.pos, "x_start, x_target"),
        ("the human's reference w0", lay.w, "w0 (or x_start and V1)"),
        ("the robots' reference w1_0", lay.w1, "w1_0 (or x_start and V2)"),
    ):
        peak = float(np.abs(z0[sl]).max(initial=0.0)) * float(x_scale.max())
        if peak > B_:
            raise ValueError(
                f"{fields}: the start of {name} is {peak:.3g}, beyond the observation bound {B_:g} "
                f"(x_start={p.x_start.tolist()}, x_target={p.x_target.tolist()})"
            )
    A, _ = model.state_matrices(p, m, Kp, Kd, U1)
    S = A.shape[0]
    z0s = np.tile(z0, (S, 1))
    z0s[:, lay.pos] = dx * x_scale[:, None]
    if p.w0 is None:
        z0s[:, lay.w] = (np.linalg.pinv(p.V1) @ dx) * x_scale[:, None]
    if p.w1_0 is None:
        z0s[:, lay.w1] = (np.linalg.pinv(p.V2) @ dx) * x_scale[:, None]
    v_max = p.n_robots * p.force_limit / m  # (S,) |acceleration| the forces can give
    free, gain = np.abs(z0s).max(axis=1), np.ones(S)  # peak of |e^{At} z0|, of |e^{At}[:, vel]|
    forced, t_prev, g_prev = np.zeros(S), 0.0, np.ones(S)
    ref = {"U1": (lay.w, np.abs(z0s[:, lay.w]).max(axis=1, initial=0.0)), "U2": (lay.w1, None)}
    ref_peak = {
        k: v[1] if v[1] is not None else np.abs(z0s[:, lay.w1]).max(axis=1, initial=0.0) for k, v in ref.items()
    }
    with np.errstate(over="ignore", invalid="ignore"):
        for t, E in _flows(A, p.dt, T):
            zt = np.abs(np.einsum("bij,bj->bi", E, z0s))
            free = np.maximum(free, np.nan_to_num(zt.max(axis=1), nan=np.inf))
            for k, (sl, _) in ref.items():
                ref_peak[k] = np.maximum(ref_peak[k], np.nan_to_num(zt[:, sl].max(axis=1, initial=0.0), nan=np.inf))
            g = np.nan_to_num(np.abs(E[:, :, lay.vel]).sum(axis=2).max(axis=1), nan=np.inf)
            forced += (t - t_prev) * np.maximum(g, g_prev)  # int_0^t |e^{As}[:, vel]| ds, from above
            gain = np.maximum(gain, g)
            t_prev, g_prev = t, g
    for U, k in (("U1", "human's"), ("U2", "robots'")):
        peak, alpha = float(ref_peak[U].max()), _growth(getattr(p, U))
        if U == "U1" and p.randomization is not None:
            alpha *= max(p.randomization.U1_scale) if alpha > 0 else min(p.randomization.U1_scale)
        if not peak <= B_:
            raise ValueError(
                f"{U}={getattr(p, U).tolist()} is invalid: the {k} reference grows like e^({alpha:.3g} t) and "
                f"reaches {peak:.3g} within horizon={T:g}, beyond the observation bound {B_:g}"
            )
        if alpha > 1e-12:
            warnings.warn(
                f"{U}={getattr(p, U).tolist()}: the {k} reference grows like e^({alpha:.3g} t), to {peak:.3g} "
                f"over horizon={T:g} (representable; bound {B_:g})",
                stacklevel=3,
            )
    total = free + v_max * forced
    worst = int(np.argmax(np.nan_to_num(total, nan=np.inf)))
    if not total[worst] <= B_:
        H = A[worst][: 2 * lay.dim, : 2 * lay.dim]
        raise ValueError(
            f"m={p.m:g}, Kp={p.Kp.tolist()}, Kd={p.Kd.tolist()}, force_limit={p.force_limit:g}: the state may "
            f"reach {total[worst]:.3g} within horizon={T:g}, beyond the observation bound {B_:g} (the "
            f"human–object loop's fastest growth rate is {_growth(H):.3g} 1/s; forces up to force_limit "
            f"accelerate the object by up to {v_max[worst]:.3g} m/s^2)"
        )
    # The step cost must stay a float64 too: q (|x - xd1|^2 + |xdot|^2) + sum R |f|^2 over dt.
    q = float(np.sum(p.q_pos) + np.sum(p.q_vel))
    rate = q * 4.0 * float(total.max()) ** 2 + float(np.sum(p.R_resolved)) * p.dim * p.force_limit**2
    if not rate * p.dt < 1e300:
        raise ValueError(
            f"q_pos={np.asarray(p.q_pos).tolist()}, q_vel={np.asarray(p.q_vel).tolist()}, "
            f"R={p.R_resolved.tolist()}, force_limit={p.force_limit:g}: a step's cost may reach "
            f"{rate * p.dt:.3g}, beyond float64's range (bound 1e300)"
        )
    check_precision(p, A, z0s)
    alpha_h = max(_growth(a[: 2 * lay.dim, : 2 * lay.dim]) for a in A)
    if alpha_h > 1e-12:
        warnings.warn(
            f"m={p.m:g}, Kp={p.Kp.tolist()}, Kd={p.Kd.tolist()}: the human–object loop is unstable (growth rate "
            f"{alpha_h:.3g} 1/s); the state stays representable over horizon={T:g} (bound {total.max():.3g})",
            stacklevel=3,
        )


def _probe_states(E: np.ndarray, z0s: np.ndarray, n_steps: int) -> Iterator[np.ndarray]:
    """The free motion ``z_k = E^k z0`` (S, n) at k = 0 .. PROBE_STEPS - 1, then at doubling k."""
    z, k = z0s, 0
    while k < min(n_steps, PROBE_STEPS):
        yield z
        z, k = np.einsum("bij,bj->bi", E, z), k + 1
    P = np.linalg.matrix_power(E, k) if k < n_steps else None
    while P is not None and k < n_steps:
        yield np.einsum("bij,bj->bi", P, z0s)
        P, k = P @ P, 2 * k


def check_precision(p: HMRCParams, A: np.ndarray, z0s: np.ndarray) -> None:
    """Raise ``ValueError`` unless the step costs of the systems ``A (S, n, n)`` are exact to ``PRECISION``.

    The unit-weight Gram integrals (:func:`hmrc_env.model.flow_and_grams`) are computed twice, over
    dt and over dt / 3 composed three times (no shared level: another rounding path), and the
    team's step cost ``z' (q_pos W_pos + q_vel W_vel) z`` is compared on the free motion from the
    start states ``z0s (S, n)``. A stiff human–object loop tracking a slow reference is where this
    bites: the Gram's large fast-mode entries cancel on the tracking states, so their rounding,
    amplified over the doublings, exceeds 1e-9 of the cost (``Kp=1e6, m=1e-3, dt=0.01``: 2e-8;
    ``Kp=1e8, m=1e-3``: 2e-5). A difference above ``PRECISION / ESTIMATE_MARGIN`` of the cost plus
    the rounding floor of a float64 state's cost is refused.
    """
    norm_dt = float(np.abs(A).sum(axis=1).max()) * p.dt
    if not norm_dt <= MAX_NORM_DT:
        raise ValueError(
            f"m={p.m:g}, Kp={p.Kp.tolist()}, Kd={p.Kd.tolist()}, dt={p.dt:g}: ||A||_1 dt = {norm_dt:.3g} is beyond "
            f"{MAX_NORM_DT:g}, where the exactness of the cost integrals is not established (too stiff for float64); "
            "use a smaller dt, a larger m or smaller Kp, Kd"
        )
    Q_pos, Q_vel = model.cost_blocks(p)
    q_pos, q_vel = float(np.sum(p.q_pos)), float(np.sum(p.q_vel))
    with np.errstate(over="ignore", invalid="ignore"):
        E, _, (W_pos, W_vel), _ = model.flow_and_grams(A, [Q_pos, Q_vel], p.dt)
        # another rounding path: the integrals over dt / 3 (no level shared with dt's), composed
        E3, _, (V_pos, V_vel), _ = model.flow_and_grams(A, [Q_pos, Q_vel], p.dt / 3)
        W = q_pos * W_pos[0] + q_vel * W_vel[0]
        V3 = q_pos * V_pos[0] + q_vel * V_vel[0]
        E3T = np.swapaxes(E3, 1, 2)
        V = V3 + E3T @ V3 @ E3
        V = V3 + E3T @ V @ E3  # int over [0, dt] = W3 + E3' W3 E3 + E3'^2 W3 E3^2
        qd = np.sqrt(np.diag(q_pos * Q_pos + q_vel * Q_vel))  # sqrt(Q_ii) of the team's weight
        eps = float(np.finfo(float).eps)
        for k, z in enumerate(_probe_states(E, z0s, p.n_steps)):
            c = np.einsum("bi,bij,bj->b", z, W, z)
            d = np.abs(c - np.einsum("bi,bij,bj->b", z, V, z))
            floor = ROUNDING_FLOOR * eps * p.dt * (np.abs(z) @ qd) ** 2
            bad = d > PRECISION / ESTIMATE_MARGIN * np.abs(c) + floor  # NaN (overflow) is the other checks' business
            if bad.any():
                b = int(np.flatnonzero(bad)[0])
                H = A[b][: 2 * p.dim, : 2 * p.dim]
                raise ValueError(
                    f"m={p.m:g}, Kp={p.Kp.tolist()}, Kd={p.Kd.tolist()}, dt={p.dt:g}: the step costs cannot be "
                    f"computed to {PRECISION:g} relative in float64 (two rounding paths differ by "
                    f"{d[b] / max(abs(c[b]), 1e-300):.2g} of the cost on the free motion from the start, probe {k}); "
                    f"the human–object loop (fastest rate {np.abs(np.linalg.eigvals(H)).max():.3g} 1/s) is too stiff "
                    "against its references; use a larger m, a smaller Kp or a larger Kd"
                )


def memory_estimate(p: HMRCParams, num_envs: int, rows: int, obs_copies: int) -> dict[str, float]:
    """Bytes the simulator would allocate, by item (what grows with ``horizon / dt`` is the time-varying
    human's per-step index and systems; sensor noise is drawn NOISE_CHUNK steps at a time).

    ``rows`` is the step table's row count, ``obs_copies`` the observation vectors kept per env.
    """
    lay = model.layout(p)
    n, nu, B = lay.n, lay.n_u, num_envs
    n_obs = max(lay.n, lay.n_y) + nu
    E = B if p.randomization is not None else 1
    T = p.n_steps if p.time_varying else 1
    S = min(T, 4096) if p.time_varying else 1  # distinct systems per episode (a profile's values)
    f = 8.0
    return {
        "state and forces": f * (n + nu) * B,
        "step tables": f * E * S * (rows + 3 * lay.dim) * (n + nu),
        "step temporaries": 3 * f * (n + rows) * B,
        "observations": 4.0 * B * n_obs * obs_copies,
        "sensor noise": f * B * NOISE_CHUNK * lay.n_y if np.any(p.obs_noise_std > 0) else 0.0,
        "system index": 8.0 * E * T + (4 * f * p.n_steps if p.time_varying else 0.0),
        "sampled systems": f * S * (3 * n * n + 2 * n * nu + 8 * n * n),
    }


def optimum_memory_estimate(p: HMRCParams) -> dict[str, float]:
    """Bytes the exact optimum of one episode (:func:`hmrc_env.optimum.reference`) would allocate:
    the team input weight and its sampled copies, ``(N dim) x (N dim)`` each (``R``, ``Rd`` and the
    per-stage ``R + B'PB``: four such matrices counted), and the Riccati values of every period,
    ``(horizon/dt + 1) n x n`` (one set per robot for the Nash equilibrium of individual costs),
    with the gains ``(horizon/dt) (N dim) x n`` of a Nash solve or a best response. Every score is a
    ratio to J*: :func:`hmrc_env.optimum.reference` checks it before solving, and ``hmrc evaluate`` /
    ``hmrc train`` before they start. (The simulator alone needs none of it: an env with a long
    horizon allocates nothing per step, see :func:`memory_estimate`.)"""
    lay = model.layout(p)
    n, nu, T = lay.n, lay.n_u, p.n_steps
    f = 8.0
    sets = p.n_robots + 1 if p.cost == "individual" else 1
    return {
        "optimum input weights": 4 * f * float(nu) ** 2,
        "optimum values and gains": f * (T + 1) * n * n * sets + (f * T * nu * n if p.cost == "individual" else 0.0),
    }


def check_optimum_memory(p: HMRCParams, budget_gib: float = DEFAULT_MEMORY_BUDGET_GIB) -> None:
    """Raise ``ValueError`` naming the sizes and the estimate if the optimum's solve
    (:func:`optimum_memory_estimate`) exceeds ``budget_gib``; it allocates nothing itself."""
    est = optimum_memory_estimate(p)
    total = sum(est.values()) / 2**30
    if total > budget_gib:
        raise ValueError(
            f"n_robots={p.n_robots}, dim={p.dim}, horizon/dt={p.n_steps}: the exact optimum J* would need about "
            f"{total:.3g} GiB ({', '.join(f'{k} {v / 2**30:.3g} GiB' for k, v in est.items())}), above the memory "
            f"budget of {budget_gib:g} GiB"
        )


def check_memory(p: HMRCParams, num_envs: int, rows: int, obs_copies: int, budget_gib: float) -> None:
    """Raise ``ValueError`` with the estimate if :func:`memory_estimate` exceeds ``budget_gib``."""
    est = memory_estimate(p, num_envs, rows, obs_copies)
    total = sum(est.values()) / 2**30
    if total > budget_gib:
        top = ", ".join(f"{k} {v / 2**30:.3g}" for k, v in sorted(est.items(), key=lambda kv: -kv[1])[:3])
        raise ValueError(
            f"n_robots={p.n_robots}, horizon/dt={p.n_steps}, num_envs={num_envs}: would need about {total:.3g} GiB "
            f"({top} GiB), above memory_budget_gib={budget_gib:g}; pass a larger memory_budget_gib to allow it"
        )
