"""Batched, exact sampled-data simulation: B episodes of one scenario stepped together in NumPy.

This is the only stepping code in the project. The PettingZoo env runs it with B = 1, the
vectorised simulator and the SB3 ``VecEnv`` adapters with any B; the matrices all come from
:mod:`hmrc_env.model`.

The module is about 560 lines on purpose: the batched step and its single-env fast path
(:meth:`Simulator.step_one`) sit side by side, so that their being the same operations stays visible.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from hmrc_env import limits, model
from hmrc_env.params import HMRCParams, integer

__all__ = ["SimulationError", "Simulator", "StepResult", "check_seed"]

OBSERVATIONS = ("output", "state")
BUILD_CHUNK = 16384  # systems discretised per batch (bounds the temporaries of a large reset)


class SimulationError(FloatingPointError):
    """The state left the float64 range during a step (the construction-time bound was exceeded)."""


def check_seed(seed: object, name: str = "seed") -> int | None:
    """``seed`` as a Python int (or None): Python and NumPy integers >= 0; else TypeError/ValueError."""
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
        raise TypeError(f"{name}={seed!r} is invalid: expected None or an integer >= 0")
    if seed < 0:
        raise ValueError(f"{name}={seed!r} is invalid: expected an integer >= 0")
    return int(seed)


def check_choice(name: str, value: object, valid: tuple[str, ...]) -> None:
    """A string option: ``TypeError`` unless a string, ``ValueError`` unless one of ``valid``."""
    if not isinstance(value, str):
        raise TypeError(f"{name}={value!r} is invalid: expected one of {valid}")
    if value not in valid:
        raise ValueError(f"{name}={value!r} is invalid: expected one of {valid}")


@dataclass
class StepResult:
    """What one step of B envs produced (arrays of the applied, clipped forces' consequences)."""

    team_cost: np.ndarray | None  # (B,) the team's cost over the step (every robot's cost); None if individual
    robot_costs: np.ndarray | None  # (B, N) each robot's cost under individual costs, else None
    n_robots: int
    cost_position: np.ndarray | None  # (B,) int |x - xd1|^2 dt (unweighted); None without cost_terms
    cost_velocity: np.ndarray | None  # (B,) int |xdot|^2 dt (unweighted)
    cost_force: np.ndarray | None  # (B, N) dt R_i |f_i|^2
    clipped: np.ndarray | None  # (B, N) bool: robot i's force was saturated; None if not asked for
    truncated: np.ndarray  # (B,) bool: the horizon was reached

    @property
    def costs(self) -> np.ndarray:
        """``(B, N)`` each robot's cost over the step (= -reward); a new array."""
        if self.robot_costs is not None:
            return self.robot_costs
        return np.repeat(self.team_cost[:, None], self.n_robots, axis=1)


def _sum0(a: np.ndarray) -> np.ndarray:
    return np.add.reduce(a, axis=0)  # the ufunc itself: no wrapper overhead on the hot path


class OneStep(NamedTuple):
    """What :meth:`Simulator.step_one` produced, as Python numbers (see :class:`StepResult`)."""

    total: float  # the team's cost, or the sum of the robots' individual costs
    robot_costs: list[float] | None  # each robot's cost under individual costs, else None
    cost_position: float
    cost_velocity: float
    cost_force: list[float]
    clipped: list[bool]
    truncated: bool
    info: np.ndarray  # (3 dim,) [human force, x_d, x_d1] at the new sample (absolute positions)


def psd_factor(M: np.ndarray, what: str) -> np.ndarray:
    """``F (S, k, k)`` with ``F' F = M`` for PSD ``M (S, k, k)`` (eigh; rounding-level negative
    eigenvalues set to 0), so that a cost ``X' M X = |F X|^2`` is never negative."""
    if not np.isfinite(M).all():
        raise ValueError(f"{what}: the exact cost integrals are not finite")
    # Jacobi scaling M = D Ms D, D = diag(sqrt(M_ii)), F = sqrt(L) V' D: the factor of Ms is accurate
    # componentwise, so a large state entry with a small weight (V1 = 1e-6 gives w0 = 2e5) costs no digits.
    dg = np.sqrt(np.maximum(np.diagonal(M, axis1=1, axis2=2), 0.0))
    # A zero diagonal entry of a PSD M means a zero row and column: that entry of X costs nothing, so F's
    # column is exactly 0 (scaling it by 1 left eigh's rounding there, times a state entry like w1_0 = 2e9).
    safe = np.where(dg > 0, dg, 1.0)
    M = M / safe[:, :, None] / safe[:, None, :]
    ev, V = np.linalg.eigh(M)
    top = np.maximum(np.abs(ev).max(axis=1), np.finfo(float).tiny)
    bad = ev[:, 0] < -model.PSD_TOL * top
    if bad.any():
        b = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{what}: the exact cost integrals are not positive semidefinite (eigenvalue {ev[b, 0]:.3g})")
    return np.sqrt(np.maximum(ev, 0.0))[:, :, None] * np.swapaxes(V, 1, 2) * dg[:, None, :]


class Tables:
    """How costs are computed: ``"terms"`` (factored position and velocity integrals, forces added
    exactly outside), ``"full"`` (one factor of the team's ``[[Qd, Nd], [Nd', Rd]]``, few robots) or
    ``"split"`` (one factor of the team's state integral, forces outside, many robots)."""

    def __init__(self, p: HMRCParams, terms: bool) -> None:
        lay = model.layout(p)
        n, m = lay.n, lay.n_u
        self.mode = "terms" if terms else ("full" if m <= 2 * n else "split")
        self.rows = n + {"terms": 4 * n, "full": n + m, "split": 2 * n}[self.mode]
        self.p, self.n, self.m = p, n, m
        Q_pos, Q_vel = model.cost_blocks(p)
        self.Qs = [Q_pos, Q_vel] if terms else [p.q_pos * Q_pos + p.q_vel * Q_vel]

    def build(self, A: np.ndarray, B: np.ndarray, what: str) -> np.ndarray:
        """The step tables ``WT (S, rows, n + m)`` of S systems: ``WT @ [z; u] = [z+; F_1 X; ...]``, each
        cost integral being ``|F_j X|^2`` (see :class:`Tables`)."""
        n, m, p = self.n, self.m, self.p
        if not np.isfinite(A).all():
            raise ValueError(f"{what}: A is not finite (m too small or Kp, Kd, U1, U2 too large for float64)")
        with np.errstate(over="ignore", invalid="ignore"):  # checked below
            E, Gam, Ws, norm_dt = model.flow_and_grams(A, self.Qs, p.dt)
        S = A.shape[0]
        T = np.zeros((S, 2 * n, n + m))  # [z; v] = T [z; u], v = B u
        T[:, :n, :n] = np.eye(n)
        T[:, n:, n:] = B
        blocks = [E, Gam @ B]
        if not (np.isfinite(E).all() and np.isfinite(blocks[1]).all()):
            raise ValueError(f"{what}: e^(A dt) overflows (||A||_1 dt = {norm_dt.max():.3g}); use a smaller dt")
        for W11, W12, W22 in Ws:
            G = np.concatenate([np.concatenate([W11, W12], 2), np.concatenate([np.swapaxes(W12, 1, 2), W22], 2)], 1)
            if self.mode == "full":
                M = np.swapaxes(T, 1, 2) @ G @ T
                M[:, n:, n:] += np.kron(np.diag(p.dt * p.R_resolved), np.eye(p.dim))
                blocks.append(psd_factor(model.symmetric_part(M), f"{what} (||A||_1 dt = {norm_dt.max():.3g})"))
            else:
                blocks.append(psd_factor(G, f"{what} (||A||_1 dt = {norm_dt.max():.3g})") @ T)
        return np.concatenate([np.concatenate(blocks[:2], 2), *blocks[2:]], 1)


def _describe(p: HMRCParams, what: str = "") -> str:
    return f"{what}m={p.m:g}, Kp={p.Kp.tolist()}, Kd={p.Kd.tolist()}, U1={p.U1.tolist()}, dt={p.dt:g}"


class _EpisodeParams(Sequence):
    """``episode_params[b]``: env b's parameters, built on first access from its draws."""

    def __init__(self, sim: Simulator) -> None:
        self._sim = sim
        self._cache: dict[int, HMRCParams] = {}

    def __len__(self) -> int:
        return self._sim.num_envs

    def __getitem__(self, b):  # type: ignore[override]
        if isinstance(b, slice):
            return [self[i] for i in range(*b.indices(len(self)))]
        b = range(len(self))[b]
        sim = self._sim
        if sim._shared:
            return sim.params
        if b not in self._cache:
            self._cache[b] = model.episode_params(sim.params, sim._scales[b])
        return self._cache[b]

    def __iter__(self) -> Iterator[HMRCParams]:
        return (self[b] for b in range(len(self)))

    def forget(self, envs: np.ndarray) -> None:
        for b in envs.tolist():
            self._cache.pop(b, None)


class Simulator:
    """B independent episodes of ``params``; ``observation`` is ``"output"`` (y, noisy if the
    scenario says so, plus every robot's previous force) or ``"state"`` (z, privileged, plus forces).

    ``cost_terms=False`` computes only each robot's total cost (faster; team scenarios).
    ``obs_copies``: observation vectors the caller keeps per env (for the memory estimate).
    ``info_rows``: the step table also gives the info quantities of the new sample, for
    :meth:`step_one` (the ``ParallelEnv``'s step).
    ``memory_budget_gib``: the estimated allocation above which construction raises ``ValueError``
    (see :mod:`hmrc_env.limits`). Construction also rejects motion that would leave the float32
    range of the observations (:func:`hmrc_env.limits.check_representable`).

    Each distinct sampled system is stored once as a step table; ``_sys[e, t]`` names the table of
    env e at step t, with ``E = 1`` row when every env shares one human (else B, one per drawn
    human) and ``T = 1`` column unless the human varies in time.
    """

    def __init__(
        self,
        params: HMRCParams,
        num_envs: int = 1,
        observation: str = "output",
        cost_terms: bool = True,
        *,
        obs_copies: int = 3,
        info_rows: bool = False,
        memory_budget_gib: float = limits.DEFAULT_MEMORY_BUDGET_GIB,
    ) -> None:
        num_envs = integer("num_envs", num_envs)
        check_choice("observation", observation, OBSERVATIONS)
        if isinstance(memory_budget_gib, bool) or not isinstance(memory_budget_gib, numbers.Real):
            raise TypeError(f"memory_budget_gib={memory_budget_gib!r} is invalid: expected a number of GiB")
        if not memory_budget_gib > 0:
            raise ValueError(f"memory_budget_gib={memory_budget_gib!r} is invalid: expected a number of GiB > 0")
        self.params = params
        self.num_envs = B = num_envs
        self.observation = observation
        self.layout = lay = model.layout(params)
        self._team = params.cost == "team"
        self._tables = Tables(params, cost_terms or not self._team)  # individual costs need the terms
        self._mode = self._tables.mode
        # With info_rows the table also gives (human force, x_d, x_d1) at the new sample (3 dim rows
        # after the cost rows): one product steps the state, the cost and the infos. Not for a human
        # varying in time: the new sample's human force is then the next step's system's.
        self._cost_end = self._tables.rows
        self._info_folded = info_rows and not params.time_varying
        rows = self._cost_end + (3 * lay.dim if self._info_folded else 0)
        limits.check_memory(params, B, rows, obs_copies, float(memory_budget_gib))
        limits.check_representable(params)
        self.n_obs = (lay.n if observation == "state" else lay.n_y) + lay.n_u
        self.n_steps = params.n_steps
        self._shared = params.randomization is None
        self._noisy = bool(np.any(params.obs_noise_std > 0))
        n, m = lay.n, lay.n_u
        # One system table per distinct sampled system; _sys[e, t] picks env e's system at step t.
        E = 1 if self._shared else B
        self._profile = self._profile_keys(params)
        S, T = self._profile[0].shape[0], (self.n_steps if params.time_varying else 1)
        self._S = S
        self._sys = np.zeros((E, T), dtype=np.int64) + np.arange(E)[:, None] * S + self._profile[1][None, :T]
        self._WT = np.zeros((E * S, rows, n + m))
        self._INFO = np.zeros((E * S, 3 * lay.dim, n))  # rows: human force, x_d, x_d1 (from the target)
        self._z0 = np.zeros((E, n))
        self._scales = np.ones((E, len(model.SCALE_FIELDS)))
        self.episode_params = _EpisodeParams(self)
        self._systems: list[model.SampledSystem] | None = None
        if self._shared:
            self._load(np.zeros(1, np.int64), self._scales[:1])
        self._dtR = params.dt * params.R_resolved  # (N,)
        self._qp = params.q_pos_per_robot.astype(float)
        self._qv = params.q_vel_per_robot.astype(float)
        # XT = [z; u_prev], feature-major (n + n_u, B): the state and the forces last applied, kept
        # together so that one matrix product steps them, and with B contiguous so that every
        # elementwise pass runs over long rows. z and u_prev are (B, .) views of it.
        self.XT = np.zeros((n + m, B))
        self._dtR_col = self._dtR[:, None]
        self._n, self._ucT = n, self.XT[n:]
        # With one system for the whole run, its tables are fixed views (reloads write into them).
        one = self._sys.size == 1
        self._WT_one = self._WT[self._sys[0, 0]] if one else None
        self._INFO_one = self._INFO[self._sys[0, 0]] if one else None
        self._xt2 = np.tile(params.x_target, 2)
        self._info_off = np.r_[np.zeros(lay.dim), self._xt2]  # info rows are from the target
        # step_one's 1-D views of env 0's [z; u_prev] and z (fixed: XT is never reallocated)
        self._x1, self._z1 = self.XT[:, 0], self.XT[:n, 0]
        #: Env 0's forces of the last step ``(n_u,)`` [N], a fixed view (``u_prev[0]``; not to be written
        #: to), without building the transposed view at each read: the ``ParallelEnv``'s infos read it.
        self.u_prev_one = self.XT[n:, 0]
        self._obs_rows = np.r_[np.arange(2 * lay.dim), np.arange(n)[lay.w1], np.arange(n, n + m)]
        self.k = np.zeros(B, dtype=np.int64)
        # Sensor noise, drawn NOISE_CHUNK rows at a time from each env's generator (the same stream
        # as one row per observation); row k - _chunk0[b] of _noise[b] is observation k's.
        C = min(limits.NOISE_CHUNK, self.n_steps + 1)
        self._noise = np.zeros((B, C, lay.n_y)) if self._noisy else None
        self._chunk0 = np.zeros(B, dtype=np.int64)
        self._drawn = np.zeros(B, dtype=np.int64)  # noise rows drawn in env b's episode so far
        self._noise_rng: list[np.random.Generator | None] = [None] * B
        self.rngs: list[np.random.Generator | None] = [None] * B
        self._all = np.arange(B)

    @property
    def z(self) -> np.ndarray:
        """The states ``(B, n)`` (a view)."""
        return self.XT[: self.layout.n].T

    @property
    def u_prev(self) -> np.ndarray:
        """The forces applied in the last step ``(B, n_u)`` [N] (a view; 0 after reset)."""
        return self.XT[self.layout.n :].T

    # ------------------------------------------------------------------------------- tables
    @staticmethod
    def _profile_keys(p: HMRCParams) -> tuple[np.ndarray, np.ndarray]:
        """The distinct ``(kp_scale, kd_scale)`` of an episode ``(S, 2)`` and each step's index ``(T,)``."""
        if p.human_profile is None:
            return np.ones((1, 2)), np.zeros(1, dtype=np.int64)
        kp, kd = p.human_profile.scales(np.arange(p.n_steps) * p.dt)
        keys, index = np.unique(np.stack([kp, kd], axis=1), axis=0, return_inverse=True)
        return keys, np.ravel(index)

    def _load(self, envs: np.ndarray, scales: np.ndarray) -> None:
        """Install the step tables (:class:`Tables`) of ``envs`` whose humans have the draws ``scales``
        ``(len(envs), 5)``, in one batch per BUILD_CHUNK systems. Env e owns the slots ``e S ... e S + S - 1``,
        S being the number of distinct systems in an episode."""
        p, lay, keys = self.params, self.layout, self._profile[0]
        S = keys.shape[0]
        self._scales[envs] = scales
        per = max(1, BUILD_CHUNK // S)
        for c in range(0, len(envs), per):
            e, sc = envs[c : c + per], scales[c : c + per]
            m = np.repeat(p.m * sc[:, 0], S)
            kp = (sc[:, 1, None] * keys[None, :, 0]).ravel()[:, None, None]
            kd = (sc[:, 2, None] * keys[None, :, 1]).ravel()[:, None, None]
            U1 = p.U1 * np.repeat(sc[:, 3], S)[:, None, None]
            A, Bm = model.state_matrices(p, m, p.Kp * kp, p.Kd * kd, U1)
            what = _describe(p) if self._shared else _describe(model.episode_params(p, sc[0]), "a drawn human: ")
            slots = (e[:, None] * S + np.arange(S)).ravel()
            R = self._cost_end
            self._WT[slots, :R] = self._tables.build(A, Bm, what)
            self._INFO[slots, : lay.dim] = m[:, None, None] * A[:, lay.vel]  # m xdd - sum f = l1
            self._INFO[slots, lay.dim : 2 * lay.dim, lay.w] = p.V1
            self._INFO[slots, 2 * lay.dim :, lay.w1] = p.V2
            if self._info_folded:  # INFO z+ = (INFO WT_z) [z; u]
                self._WT[slots, R:] = self._INFO[slots] @ self._WT[slots, : lay.n]
            if self._shared:
                self._z0[e] = model.initial_state(p)
                continue
            # model.initial_state of each drawn episode (its x_start computed as episode_params does)
            dx = (p.x_target + (p.x_start - p.x_target) * sc[:, 4, None]) - p.x_target
            z0 = np.zeros((len(e), lay.n))
            z0[:, lay.pos] = dx
            z0[:, lay.w] = dx @ np.linalg.pinv(p.V1).T if p.w0 is None else p.w0
            z0[:, lay.w1] = dx @ np.linalg.pinv(p.V2).T if p.w1_0 is None else p.w1_0
            self._z0[e] = z0

    def systems_for(self, b: int) -> list[model.SampledSystem]:
        """Env b's sampled systems, one per control period (or one), for oracles and tests."""
        if self._shared:
            if self._systems is None:
                self._systems = model.sampled_systems(self.params)
            return self._systems
        return model.sampled_systems(self.episode_params[b])

    # ------------------------------------------------------------------------------- episode
    def seed(self, seed: int | Sequence[int | None] | np.ndarray | None) -> None:
        """Seed the generators the next :meth:`reset` draws from: env b from ``seed + b`` (a Python
        or NumPy int >= 0), from ``seed[b]`` (a sequence or 1-D array, one int >= 0 or None per env),
        or kept (None; fresh entropy where an env has no generator yet). Env b then draws what
        ``parallel_env(...).reset(seed=seed + b)`` draws."""
        B = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * B
        elif isinstance(seed, numbers.Integral) and not isinstance(seed, bool):
            base = check_seed(seed)
            seeds = [base + b for b in range(B)]
        else:
            if isinstance(seed, str | bytes) or not hasattr(seed, "__len__") or np.ndim(seed) != 1:
                raise TypeError(f"seed={seed!r} is invalid: expected None, an int or a sequence of ints")
            seeds = [check_seed(s, f"seed[{b}]") for b, s in enumerate(seed)]
            if len(seeds) != B:
                raise ValueError(f"seed has {len(seeds)} entries: expected one per env ({B})")
        for b, s in enumerate(seeds):
            if s is not None or self.rngs[b] is None:
                self.rngs[b] = np.random.default_rng(s)  # = gymnasium.utils.seeding.np_random(s)

    def reset(self, envs: np.ndarray | None = None) -> None:
        """Start new episodes in ``envs`` (default all), drawing from ``self.rngs[b]``: first the
        human (randomisation, in field order), then the noise, step by step."""
        envs = self._all if envs is None else np.asarray(envs, dtype=np.int64)
        if not self._shared or self._noisy:
            for b in envs.tolist():
                if self.rngs[b] is None:
                    self.rngs[b] = np.random.default_rng()
                self._skip_noise(b)
        if not self._shared:
            k = len(model.SCALE_FIELDS)
            scales = model.scales_from_uniform(self.params, np.stack([self.rngs[b].random(k) for b in envs.tolist()]))
            self.episode_params.forget(envs)
            self._load(envs, scales)
        self.z[envs] = self._z0[0 if self._shared else envs]
        self.u_prev[envs] = 0.0
        self.k[envs] = 0
        if self._noisy:
            self._drawn[envs] = 0
            for b in envs.tolist():
                self._noise_rng[b] = self.rngs[b]
            self._draw_noise(envs)

    def _skip_noise(self, b: int) -> None:
        """Before a new episode from the same generator, draw what the unfinished one would have (the
        stream of an episode does not depend on when the previous one was reset)."""
        if not self._noisy or self._noise_rng[b] is not self.rngs[b]:
            return
        left, C, n_y = self.n_steps + 1 - int(self._drawn[b]), self._noise.shape[1], self.layout.n_y
        for j in range(0, left, C):
            self.rngs[b].standard_normal((min(C, left - j), n_y))
        self._drawn[b] = self.n_steps + 1

    def _draw_noise(self, envs: np.ndarray) -> None:
        """Refill the noise chunks of ``envs`` from their current step."""
        C, std = self._noise.shape[1], self.params.obs_noise_std
        for b in envs.tolist():
            k = int(self.k[b])
            rows = min(C, self.n_steps + 1 - k)
            if rows > 0:
                self._noise[b, :rows] = self.rngs[b].standard_normal((rows, std.size)) * std
                self._drawn[b] = k + rows
            self._chunk0[b] = k

    def observe(self, out: np.ndarray | None = None) -> np.ndarray:
        """Observations ``(B, n_obs)``: ``[y (+ noise), u_prev]`` or ``[z, u_prev]``; written into
        ``out`` (any float dtype) when given, else float64."""
        lay = self.layout
        out = np.empty((self.num_envs, self.n_obs)) if out is None else out
        if self.observation == "state":
            out[:] = self.XT.T
            return out
        out[:] = self.XT[self._obs_rows].T  # [xdot, x, w1, u_prev]: one gather, one transposed write
        if self._noisy:
            out[:, : lay.n_y] += self._noise[self._all, self.k - self._chunk0]
        return out

    def state(self) -> np.ndarray:
        """Every env's centralised state ``[z, u_prev]`` ``(B, n + n_u)`` as a new float32 array."""
        return self.XT.T.astype(np.float32)

    def observe_one(self) -> np.ndarray:
        """:meth:`observe` of a single env (B = 1) as a new float32 ``(n_obs,)`` array."""
        if self.observation == "output" and not self._noisy:
            return self._x1.take(self._obs_rows).astype(np.float32)  # observe's gather, in one call
        return self.observe(np.empty((1, self.n_obs), np.float32))[0]

    def _select(self, table: np.ndarray) -> np.ndarray:
        """This step's entry of ``table``: one 2-D matrix when every env shares it, else ``(B, r, c)``."""
        if self._sys.size == 1:
            return table[self._sys[0, 0]]
        e = 0 if self._sys.shape[0] == 1 else self._all
        t = 0 if self._sys.shape[1] == 1 else np.minimum(self.k, self._sys.shape[1] - 1)
        return table[self._sys[e, t]]

    def step(self, u: np.ndarray, clipped: bool = True) -> StepResult:
        """Advance every env one control period under forces ``u`` of shape ``(B, n_u)`` [N].

        Finite forces beyond ``force_limit`` are clipped (actuator saturation); the caller rejects
        non-finite ones. Envs that reached the horizon must be reset before they step again. Every
        cost is a sum of squares (``|F X|^2``, see :class:`Tables`), so no reward is positive.
        ``clipped=False`` skips the saturation flags (``StepResult.clipped`` is then None).
        Raises :class:`SimulationError` if a state stops being finite.
        """
        p, n, XT, ucT = self.params, self._n, self.XT, self._ucT
        uT = u.T
        np.clip(uT, -p.force_limit, p.force_limit, out=ucT)  # saturation
        flags = None
        if clipped:
            flags = ucT != uT
            if p.dim > 1:
                flags = flags.reshape(p.n_robots, p.dim, -1).any(axis=1)
            flags = flags.T
        WT = self._WT_one if self._WT_one is not None else self._select(self._WT)
        # YT = [z+; F_1 X; ...] (see Tables); each cost integral is |F_j X|^2.
        YT = WT @ XT if WT.ndim == 2 else np.einsum("bji,ib->jb", WT, XT)
        c_pos = c_vel = c_force = robot_costs = None
        FX = YT[n : self._cost_end]
        FX2 = FX * FX
        if self._mode == "full":
            total = _sum0(FX2)
        else:
            sq = ucT * ucT
            if p.dim > 1:
                sq = sq.reshape(p.n_robots, p.dim, -1).sum(axis=1)
            c_force = sq * self._dtR_col  # (N, B)
            if self._mode == "split":
                total = _sum0(FX2) + _sum0(c_force)
                c_force = None
            else:
                k2 = 2 * n
                c_pos = _sum0(FX2[:k2])
                c_vel = _sum0(FX2[k2:])
                if self._team:
                    total = p.q_pos * c_pos + p.q_vel * c_vel + _sum0(c_force)
                else:
                    total = c_pos + c_vel
                    robot_costs = (self._qp[:, None] * c_pos + self._qv[:, None] * c_vel + c_force).T
                c_force = c_force.T
        # One cheap test of the (B,) cost vector: a non-finite state makes its cost non-finite.
        if not math.isfinite(total[0] if total.shape[0] == 1 else total.sum()):
            self._diverged(total)
        XT[:n] = YT[:n]
        k = self.k
        k += 1
        if self._noisy:
            refill = np.flatnonzero(k - self._chunk0 >= self._noise.shape[1])
            if refill.size:
                self._draw_noise(refill)
        team = total if self._team else None
        return StepResult(team, robot_costs, p.n_robots, c_pos, c_vel, c_force, flags, k >= self.n_steps)

    def step_one(self, u: np.ndarray) -> OneStep:
        """:meth:`step` of a single env (B = 1, built with ``info_rows``), for the ``ParallelEnv``:
        forces ``u`` ``(n_u,)`` float64 [N], results as Python numbers and the info rows. The same
        operations on the same tables as :meth:`step`, in fewer NumPy calls (each one costs more than
        its arithmetic at this size): the outputs are bit-identical to :meth:`step`'s."""
        p, n, R, k = self.params, self._n, self._cost_end, self.k
        uc = self.u_prev_one
        # Saturation as np.clip computes it (max, then min); np.clip's Python wrapper would cost more
        # than the arithmetic on these few entries.
        np.minimum(np.maximum(u, -p.force_limit, out=uc), p.force_limit, out=uc)
        flags = uc != u
        if p.dim > 1:
            flags = flags.reshape(p.n_robots, p.dim).any(axis=1)
        # y = [z+; F_1 X; F_2 X; info] (see Tables)
        if self._WT_one is not None:
            y = self._WT_one @ self._x1
        else:  # the time-varying human's system of this step, in step's einsum (the same rounding)
            y = np.einsum("bji,ib->jb", self._select(self._WT), self.XT)[:, 0]
        F = y[n:R]
        F2 = F * F
        c_pos, c_vel = np.add.reduce(F2.reshape(2, -1), axis=1).tolist()  # position, velocity: 2 n rows each
        sq = uc * uc
        if p.dim > 1:
            sq = sq.reshape(p.n_robots, p.dim).sum(axis=1)
        c_force = sq * self._dtR
        if self._team:
            total = p.q_pos * c_pos + p.q_vel * c_vel + float(np.add.reduce(c_force))
            costs = None
        else:
            rc = self._qp * c_pos + self._qv * c_vel + c_force  # step's expression
            total, costs = float(np.add.reduce(rc)), rc.tolist()
        if not math.isfinite(c_pos + c_vel + total):
            self._diverged(np.array([total]))
        self._z1[:] = y[:n]
        k[0] += 1
        if self._noisy and k[0] - self._chunk0[0] >= self._noise.shape[1]:
            self._draw_noise(self._all)
        if self._info_folded:
            info = y[R:] + self._info_off
        else:
            info = np.concatenate(self.info_quantities(), axis=1)[0]
        return OneStep(total, costs, c_pos, c_vel, c_force.tolist(), flags.tolist(), bool(k[0] >= self.n_steps), info)

    def _diverged(self, total: np.ndarray) -> None:
        bad = np.flatnonzero(~np.isfinite(total))
        if bad.size == 0:  # the sum overflowed, not a cost: costs above 1e308 / B are still an error
            bad = np.array([int(np.argmax(total))])
        b = int(bad[0])
        raise SimulationError(
            f"step {int(self.k[b])} of env {b}: the state is no longer finite (cost {total[b]!r}). Likely cause: "
            f"{_describe(self.episode_params[b])}, force_limit={self.params.force_limit:g} give motion beyond "
            "float64 that the construction-time bound (hmrc_env.limits) did not foresee"
        )

    def info_quantities(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(human_force, x_d, x_d1)`` at the current sample, each ``(B, dim)``: the human's force
        ``l1`` [N] and the human's and the robots' desired positions [m, absolute]."""
        M = self._INFO_one if self._INFO_one is not None else self._select(self._INFO)
        z = self.XT[: self._n].T
        v = z @ M.T if M.ndim == 2 else np.einsum("bij,bj->bi", M, z)
        d = self.layout.dim
        v[:, d:] += self._xt2
        return v[:, :d], v[:, d : 2 * d], v[:, 2 * d :]
