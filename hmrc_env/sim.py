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
    cost_position: np.ndarray  # (B,) int |x - xd1|^2 dt (unweighted)
    cost_velocity: np.ndarray  # (B,) int |xdot|^2 dt (unweighted)
    cost_force: np.ndarray  # (B, N) dt R_i |f_i|^2
    clipped: np.ndarray  # (B, N) bool: robot i's force was saturated
    truncated: np.ndarray  # (B,) bool: the horizon was reached


class Simulator:
    """B independent episodes of ``params``; ``observation`` is ``"output"`` (y, noisy if the
    scenario says so, plus every robot's previous force) or ``"state"`` (z, privileged, plus forces).

    Tables of sampled systems have shape ``(E, T, ...)``: ``E = 1`` when every env shares one human
    (else B, when the human is drawn per episode), ``T = 1`` unless the human varies in time.
    """

    def __init__(self, params: HMRCParams, num_envs: int = 1, observation: str = "output") -> None:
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
        self._shared = params.randomization is None
        self._noisy = bool(np.any(params.obs_noise_std > 0))
        E, T = (1 if self._shared else B), (self.n_steps if params.time_varying else 1)
        n, m = L.n, L.n_u
        self._Ad = np.zeros((E, T, n, n))
        self._Bd = np.zeros((E, T, n, m))
        self._G = np.zeros((E, T, 2, 2 * n, 2 * n))  # [G_pos, G_vel]
        self._B = np.zeros((E, n, m))
        self._A_vel = np.zeros((E, T, L.dim, n))
        self._z0 = np.zeros((E, n))
        self.episode_params: list[HMRCParams] = [params] * B
        if self._shared:
            self._load(0, params)
        self._dtR = params.dt * params.R_resolved  # (N,)
        self._qp = params.q_pos_per_robot.astype(float)
        self._qv = params.q_vel_per_robot.astype(float)
        self.z = np.zeros((B, n))
        self.u_prev = np.zeros((B, m))
        self.k = np.zeros(B, dtype=np.int64)
        self._noise = np.zeros((B, self.n_steps + 1, L.n_y)) if self._noisy else None
        self.rngs: list[np.random.Generator | None] = [None] * B
        self._all = np.arange(B)

    # ------------------------------------------------------------------------------- tables
    def _load(self, e: int, p: HMRCParams) -> None:
        systems = model.sampled_systems(p)
        for t, s in enumerate(systems):
            self._Ad[e, t], self._Bd[e, t] = s.Ad, s.Bd
            self._G[e, t, 0], self._G[e, t, 1] = s.G_pos, s.G_vel
            self._A_vel[e, t] = s.A[self.layout.vel]
        self._B[e] = systems[0].B
        self._z0[e] = model.initial_state(p)

    def systems_for(self, b: int) -> list[model.SampledSystem]:
        """Env b's sampled systems, one per control period (or one), for oracles and tests."""
        return model.sampled_systems(self.episode_params[b])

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
        """Observations ``(B, n_obs)`` as float64: ``[y (+ noise), u_prev]`` or ``[z, u_prev]``."""
        L = self.layout
        out = np.empty((self.num_envs, self.n_obs)) if out is None else out
        if self.observation == "state":
            out[:, : L.n] = self.z
            out[:, L.n :] = self.u_prev
        else:
            out[:, : L.n_y] = self.z[:, L.y_index]
            if self._noisy:
                out[:, : L.n_y] += self._noise[self._all, self.k]
            out[:, L.n_y :] = self.u_prev
        return out

    def _select(self, table: np.ndarray) -> np.ndarray:
        """This step's matrices: ``(r, c)`` when shared and constant, else ``(B, r, c)``."""
        if table.shape[0] == 1 and table.shape[1] == 1:
            return table[0, 0]
        e = 0 if table.shape[0] == 1 else self._all
        t = 0 if table.shape[1] == 1 else np.minimum(self.k, table.shape[1] - 1)
        return table[e, t]

    def step(self, u: np.ndarray) -> StepResult:
        """Advance every env one control period under forces ``u`` of shape ``(B, n_u)`` [N].

        Finite forces beyond ``force_limit`` are clipped (actuator saturation); the caller rejects
        non-finite ones. Envs that reached the horizon must be reset before they step again.
        """
        p, L, B = self.params, self.layout, self.num_envs
        lim = p.force_limit
        uc = np.clip(u, -lim, lim)
        clipped = (uc != u).reshape(B, p.n_robots, L.dim).any(axis=2)
        z = self.z
        Ad, Bd, G = self._select(self._Ad), self._select(self._Bd), self._select(self._G)
        Bc = self._B[0] if self._B.shape[0] == 1 else self._B
        if Ad.ndim == 2:
            zv = np.concatenate([z, uc @ Bc.T], axis=1)
            zG = zv @ G.reshape(-1, 2 * L.n).T  # rows: [G_pos zv, G_vel zv]... stacked
            c = (zG.reshape(B, 2, 2 * L.n) * zv[:, None, :]).sum(axis=2)
            self.z = z @ Ad.T + uc @ Bd.T
        else:
            v = uc @ Bc.T if Bc.ndim == 2 else np.einsum("bij,bj->bi", Bc, uc)
            zv = np.concatenate([z, v], axis=1)
            c = np.einsum("bi,bgij,bj->bg", zv, G, zv)
            self.z = np.einsum("bij,bj->bi", Ad, z) + np.einsum("bij,bj->bi", Bd, uc)
        c_pos, c_vel = c[:, 0], c[:, 1]
        c_force = (uc.reshape(B, p.n_robots, L.dim) ** 2).sum(axis=2) * self._dtR
        if self._team:
            total = p.q_pos * c_pos + p.q_vel * c_vel + c_force.sum(axis=1)
            costs = np.broadcast_to(total[:, None], (B, p.n_robots))
        else:
            costs = self._qp * c_pos[:, None] + self._qv * c_vel[:, None] + c_force
        self.u_prev = uc
        self.k = self.k + 1
        return StepResult(costs, c_pos, c_vel, c_force, clipped, self.k >= self.n_steps)

    def human_force(self) -> np.ndarray:
        """The human's force ``l1`` at the current sample, ``(B, dim)`` [N]."""
        A_vel = self._select(self._A_vel)
        m = np.array([ep.m for ep in self.episode_params]) if not self._shared else self.params.m
        l1 = self.z @ A_vel.T if A_vel.ndim == 2 else np.einsum("bij,bj->bi", A_vel, self.z)
        return l1 * np.reshape(m, (-1, 1))

    def references(self) -> tuple[np.ndarray, np.ndarray]:
        """The human's and the robots' desired positions ``(x_d, x_d1)``, each ``(B, dim)``, in the
        frame of the env (absolute, target added back)."""
        L = self.layout
        if self._shared:
            V1, V2 = self.params.V1, self.params.V2
            xd = self.z[:, L.w] @ V1.T
        else:
            V2 = self.params.V2
            xd = np.stack([ep.V1 @ self.z[b, L.w] for b, ep in enumerate(self.episode_params)])
        xd1 = self.z[:, L.w1] @ V2.T
        return xd + self.params.x_target, xd1 + self.params.x_target
