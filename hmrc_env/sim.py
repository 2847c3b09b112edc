"""Batched, exact sampled-data simulation: B episodes of one scenario stepped together in NumPy.

This is the only stepping code in the project. The PettingZoo env runs it with B = 1, the
vectorised simulator and the SB3 ``VecEnv`` adapters with any B; the matrices all come from
:mod:`hmrc_env.model`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hmrc_env import model
from hmrc_env.params import HMRCParams

__all__ = ["Simulator", "StepResult"]

OBSERVATIONS = ("output", "state")


@dataclass
class StepResult:
    """What one step of B envs produced (arrays of the applied, clipped forces' consequences)."""

    costs: np.ndarray  # (B, N) each robot's cost over the step (= -reward)
    cost_position: np.ndarray | None  # (B,) int |x - xd1|^2 dt (unweighted); None without cost_terms
    cost_velocity: np.ndarray | None  # (B,) int |xdot|^2 dt (unweighted)
    cost_force: np.ndarray | None  # (B, N) dt R_i |f_i|^2
    clipped: np.ndarray  # (B, N) bool: robot i's force was saturated
    truncated: np.ndarray  # (B,) bool: the horizon was reached


def _sum0(a: np.ndarray) -> np.ndarray:
    return np.add.reduce(a, axis=0)  # the ufunc itself: no wrapper overhead on the hot path


def step_table(s: model.SampledSystem, p: HMRCParams, cost_terms: bool) -> np.ndarray:
    """The rows ``WT`` with ``WT @ [z; u] = [z+; M_1 X; ...]``, each cost integral being ``X' M_j X``.

    ``cost_terms``: ``M_pos`` and ``M_vel``, the unweighted position and velocity integrals
    (for infos and individual costs; force terms are added exactly outside). Otherwise one
    ``M = [[Qd, Nd], [Nd', Rd]]``, the whole team cost, which saves a third of the arithmetic.
    """
    n, m = s.Bd.shape
    blocks = [np.hstack([s.Ad, s.Bd])]
    if cost_terms:
        T = np.zeros((2 * n, n + m))  # [z; v] = T [z; u], v = B u
        T[:n, :n] = np.eye(n)
        T[n:, n:] = s.B
        blocks += [T.T @ s.G_pos @ T, T.T @ s.G_vel @ T]
    else:
        Qd, Rd, Nd = s.team_cost_matrices(p)
        blocks.append(np.block([[Qd, Nd], [Nd.T, Rd]]))
    return np.vstack(blocks)


class Simulator:
    """B independent episodes of ``params``; ``observation`` is ``"output"`` (y, noisy if the
    scenario says so, plus every robot's previous force) or ``"state"`` (z, privileged, plus forces).

    ``cost_terms=False`` computes only each robot's total cost (faster; team scenarios).

    Each distinct sampled system is stored once as a step table; ``_sys[e, t]`` names the table of
    env e at step t, with ``E = 1`` row when every env shares one human (else B, one per drawn
    human) and ``T = 1`` column unless the human varies in time.
    """

    def __init__(
        self, params: HMRCParams, num_envs: int = 1, observation: str = "output", cost_terms: bool = True
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r} is invalid: expected an integer >= 1")
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation={observation!r} is invalid: expected one of {OBSERVATIONS}")
        self.params = params
        self.num_envs = B = int(num_envs)
        self.observation = observation
        self.layout = L = model.layout(params)
        self.n_obs = (L.n if observation == "state" else L.n_y) + L.n_u
        self.n_steps = params.n_steps
        self._team = params.cost == "team"
        self._terms = cost_terms or not self._team  # individual costs need the separate terms
        self._shared = params.randomization is None
        self._noisy = bool(np.any(params.obs_noise_std > 0))
        n, m = L.n, L.n_u
        # One system table per distinct sampled system; _sys[e, t] picks env e's system at step t.
        E, T = (1 if self._shared else B), (self.n_steps if params.time_varying else 1)
        self._sys = np.zeros((E, T), dtype=np.int64)
        self._WT = np.zeros((0, n + (2 if self._terms else 1) * (n + m), n + m))
        self._INFO = np.zeros((0, 3 * L.dim, n))  # rows: human force, x_d, x_d1 (from the target)
        self._z0 = np.zeros((E, n))
        self.episode_params: list[HMRCParams] = [params] * B
        self._systems: list[list[model.SampledSystem]] = [[] for _ in range(E)]
        if self._shared:
            self._load(0, params)
        self._dtR = params.dt * params.R_resolved  # (N,)
        self._qp = params.q_pos_per_robot.astype(float)
        self._qv = params.q_vel_per_robot.astype(float)
        # XT = [z; u_prev], feature-major (n + n_u, B): the state and the forces last applied, kept
        # together so that one matrix product steps them, and with B contiguous so that every
        # elementwise pass runs over long rows. z and u_prev are (B, .) views of it.
        self.XT = np.zeros((n + m, B))
        self._dtR_col = self._dtR[:, None]
        self.k = np.zeros(B, dtype=np.int64)
        self._noise = np.zeros((B, self.n_steps + 1, L.n_y)) if self._noisy else None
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
    def _load(self, e: int, p: HMRCParams) -> None:
        """Install env e's sampled systems (every env's, when shared) as step tables (``step_table``).

        One matrix product with a table gives the next state and the cost integrals. Env e owns the
        slots ``e S ... e S + S - 1``, S being the number of distinct systems in an episode.
        """
        systems = model.sampled_systems(p)
        self._systems[e] = systems
        distinct = list({id(s): s for s in systems}.values())
        S = len(distinct)
        if self._WT.shape[0] != self._sys.shape[0] * S:
            self._WT = np.zeros((self._sys.shape[0] * S, *self._WT.shape[1:]))
            self._INFO = np.zeros((self._sys.shape[0] * S, *self._INFO.shape[1:]))
        slot = {}
        for j, s in enumerate(distinct):
            slot[id(s)] = e * S + j
            self._WT[e * S + j] = step_table(s, p, self._terms)
            self._INFO[e * S + j] = self._info_rows(s, p)
        self._sys[e] = [slot[id(s)] for s in systems] if self._sys.shape[1] > 1 else slot[id(systems[0])]
        self._z0[e] = model.initial_state(p)

    def _info_rows(self, s: model.SampledSystem, p: HMRCParams) -> np.ndarray:
        """``[m A_vel; V1 on w; V2 on w1]``: z -> (human force, x_d, x_d1), for infos and rendering."""
        L = self.layout
        M = np.zeros((3 * L.dim, L.n))
        M[: L.dim] = p.m * s.A[L.vel]  # m xdd - sum f = l1
        M[L.dim : 2 * L.dim, L.w] = p.V1
        M[2 * L.dim :, L.w1] = p.V2
        return M

    def systems_for(self, b: int) -> list[model.SampledSystem]:
        """Env b's sampled systems, one per control period (or one), for oracles and tests."""
        return self._systems[0 if self._shared else b]

    # ------------------------------------------------------------------------------- episode
    def reset(self, envs: np.ndarray | None = None) -> None:
        """Start new episodes in ``envs`` (default all), drawing from ``self.rngs[b]``."""
        envs = self._all if envs is None else np.asarray(envs)
        if self._shared and not self._noisy:
            self.z[envs] = self._z0[0]
        else:
            for b in envs.tolist():
                rng = self.rngs[b]
                if rng is None:
                    rng = self.rngs[b] = np.random.default_rng()
                ep, noise = model.sample_episode(self.params, rng)
                self.episode_params[b] = ep
                if not self._shared:
                    self._load(b, ep)
                if noise is not None:
                    self._noise[b] = noise
                self.z[b] = self._z0[0 if self._shared else b]
        self.u_prev[envs] = 0.0
        self.k[envs] = 0

    def observe(self, out: np.ndarray | None = None) -> np.ndarray:
        """Observations ``(B, n_obs)``: ``[y (+ noise), u_prev]`` or ``[z, u_prev]``; written into
        ``out`` (any float dtype) when given, else float64."""
        L = self.layout
        out = np.empty((self.num_envs, self.n_obs)) if out is None else out
        if self.observation == "state":
            out[:] = self.XT.T
            return out
        d2, n_y, XT = 2 * L.dim, L.n_y, self.XT
        out[:, :d2] = XT[:d2].T
        out[:, d2:n_y] = XT[L.w1].T
        if self._noisy:
            out[:, :n_y] += self._noise[self._all, self.k]
        out[:, n_y:] = XT[L.n :].T
        return out

    def _select(self, table: np.ndarray) -> np.ndarray:
        """This step's entry of ``table``: one 2-D matrix when every env shares it, else ``(B, r, c)``."""
        if self._sys.size == 1:
            return table[self._sys[0, 0]]
        e = 0 if self._sys.shape[0] == 1 else self._all
        t = 0 if self._sys.shape[1] == 1 else np.minimum(self.k, self._sys.shape[1] - 1)
        return table[self._sys[e, t]]

    def step(self, u: np.ndarray) -> StepResult:
        """Advance every env one control period under forces ``u`` of shape ``(B, n_u)`` [N].

        Finite forces beyond ``force_limit`` are clipped (actuator saturation); the caller rejects
        non-finite ones. Envs that reached the horizon must be reset before they step again.
        """
        p, n, XT = self.params, self.layout.n, self.XT
        uT = u.T
        ucT = XT[n:]
        np.minimum(np.maximum(uT, -p.force_limit), p.force_limit, out=ucT)  # saturation
        clipped = ucT != uT
        if p.dim > 1:
            clipped = clipped.reshape(p.n_robots, p.dim, -1).any(axis=1)
        WT = self._select(self._WT)
        # YT = [z+; M_1 X; ...] (see step_table); each cost integral is X' M_j X.
        YT = WT @ XT if WT.ndim == 2 else np.einsum("bji,ib->jb", WT, XT)
        nx = XT.shape[0]
        c_pos = c_vel = c_force = None
        if not self._terms:
            total = _sum0(YT[n:] * XT)
            costs = np.repeat(total[:, None], p.n_robots, axis=1)
        else:
            c_pos = _sum0(YT[n : n + nx] * XT)
            c_vel = _sum0(YT[n + nx :] * XT)
            sq = ucT * ucT
            if p.dim > 1:
                sq = sq.reshape(p.n_robots, p.dim, -1).sum(axis=1)
            c_force = sq * self._dtR_col  # (N, B)
            if self._team:
                total = p.q_pos * c_pos + p.q_vel * c_vel + _sum0(c_force)
                costs = np.repeat(total[:, None], p.n_robots, axis=1)
            else:
                costs = (self._qp[:, None] * c_pos + self._qv[:, None] * c_vel + c_force).T
            c_force = c_force.T
        XT[:n] = YT[:n]
        self.k += 1
        return StepResult(costs, c_pos, c_vel, c_force, clipped.T, self.k >= self.n_steps)

    def info_quantities(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(human_force, x_d, x_d1)`` at the current sample, each ``(B, dim)``: the human's force
        ``l1`` [N] and the human's and the robots' desired positions [m, absolute]."""
        M = self._select(self._INFO)
        v = self.z @ M.T if M.ndim == 2 else np.einsum("bij,bj->bi", M, self.z)
        d, xt = self.layout.dim, self.params.x_target
        return v[:, :d], v[:, d : 2 * d] + xt, v[:, 2 * d :] + xt
