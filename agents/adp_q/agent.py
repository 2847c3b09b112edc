"""The model-free Q-function ADP agent (:mod:`agents.adp_q`): protocol, data and policy iteration.

The module is about 520 lines: the protocol, the data buffers and the policy iteration share the
agent's state, and splitting them would pass that state across modules.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from agents.adp_q import qfit
from agents.adp_q.config import FIELDS, ADPQConfig
from agents.base import Agent, EnvConfig, Transition, save_npz_atomic

__all__ = ["ADPQAgent"]

MODES = ("centralised", "decentralised")


class ADPQAgent(Agent):
    """Policy iteration on a quadratic Q-function of the measured history (module docstring).

    Parameters
    ----------
    config : an :class:`~agents.adp_q.config.ADPQConfig` (default: its defaults).
    mode : ``"centralised"`` (one learner, the joint force, the team cost or the sum of the robots'
        costs) or ``"decentralised"`` (robot i learns from its own observation and reward and applies
        only its own force).
    **overrides : any :class:`ADPQConfig` field; unknown names raise ``TypeError``.

    Set :attr:`learning` to False to act frozen (no probing, no data, no updates).
    """

    name: ClassVar[str] = "adp_q"
    privileged: ClassVar[bool] = False

    def __init__(self, config: ADPQConfig | None = None, *, mode: str = "centralised", **overrides: Any) -> None:
        unknown = sorted(set(overrides) - set(FIELDS))
        if unknown:
            raise TypeError(
                f"{type(self).__name__} got unknown argument(s) {unknown}: valid names are config, mode, {list(FIELDS)}"
            )
        if config is not None and not isinstance(config, ADPQConfig):
            raise TypeError(f"config must be an ADPQConfig or None, got {type(config).__name__}")
        if mode not in MODES:
            raise ValueError(f"mode={mode!r} is invalid: expected one of {MODES}")
        base = config if config is not None else ADPQConfig()
        self.config = dataclasses.replace(base, **overrides) if overrides else base
        self.mode = mode
        #: The budget, resolved at the first reset when the config leaves it None.
        self.episodes_per_step: int | None = self.config.episodes_per_step
        self.improvements: int | None = self.config.improvements
        #: Online-learning switch: False acts frozen (no probing, nothing recorded).
        self.learning = True
        self._env: EnvConfig | None = None
        self._K: np.ndarray | None = None  # (M, n_u, n_s): copy m's belief of the joint policy u = -K s
        self._H: np.ndarray | None = None  # (M, n_x, n_x): last accepted Q-function
        self._K0: np.ndarray | None = None  # (M, n_u, n_y): first-step gain u_0 = -K_0 y_0 (NaN: none yet)
        self._starts: list[tuple[np.ndarray, ...]] = []  # per episode: y_0, u_0, c_0, s_1 of every copy
        self._pending: dict[str, Any] | None = None  # weights loaded before the first reset
        self._rng: list[np.random.Generator] = []
        self._episode = -1
        self._k = 0
        self._recording = False
        self._batches: list[list[np.ndarray]] = []  # each: per copy [S, U, c, S_next] stacked arrays
        self._batch_eps: list[tuple[np.ndarray, ...]] = []
        self._done = 0  # improvement steps attempted
        self._updates: list[dict[str, Any]] = []
        self._J: list[float] = []
        self._nonfinite = 0
        #: Why the fixed-gain premise was given up (None while one system explains the data).
        self.premise: str | None = None

    # ------------------------------------------------------------------------------------------- set-up
    def _setup(self, env: EnvConfig) -> None:
        """Sizes and the index maps of the history vector, from the public config only."""
        env.require_output(type(self).__name__)
        c = self.config
        d, N, n_y = env.dim, env.n_robots, env.n_y
        self.dim, self.N, self.n_y, self.n_u = d, N, n_y, N * d
        self.M = 1 if self.mode == "centralised" else N
        lag_idx = {"velocity": np.arange(d), "motion": np.arange(2 * d), "output": np.arange(n_y)}[c.lagged]
        # Forces add on the one rigid object (m xdd = l1 + sum_i f_i), so "sum" keeps only their sum
        self._sum_forces = c.force_history == "sum"
        L, nl, nu = c.history, lag_idx.size, (d if self._sum_forces else self.n_u)
        self.n_s = n_y + L * (nl + nu)
        self.n_x = self.n_s + self.n_u
        ylag = [n_y + j * nl + np.arange(nl) for j in range(L)]
        ulag = [n_y + L * nl + j * nu + np.arange(nu) for j in range(L)]
        # The history is linear in the observation o_k = [y_k, forces_k-1] and s_k-1:
        #   s_k = Ao o_k + As s_k-1,  and before the episode s_-1 = Pad o_0 (at rest, no force)
        n_obs = n_y + self.n_u
        Ao, As, Pad = np.zeros((self.n_s, n_obs)), np.zeros((self.n_s, self.n_s)), np.zeros((self.n_s, n_obs))
        Ao[np.arange(n_y), np.arange(n_y)] = 1.0
        Pad[np.arange(n_y), np.arange(n_y)] = 1.0
        if L:
            dst = np.concatenate([*ylag, *ulag[1:]]).astype(int)  # newest y lag from y_k-1, older ones shifted
            src = np.concatenate([lag_idx, *ylag[:-1], *ulag[:-1]]).astype(int)
            As[dst, src] = 1.0
            for i in range(N):  # the newest force lag: the sum of the robots' forces, or every force
                cols = n_y + i * d + np.arange(d)
                Ao[ulag[0], cols if self._sum_forces else ulag[0] - ulag[0][0] + n_y] = 1.0
            for yl in ylag:
                Pad[yl, lag_idx] = 1.0
        self._Ao, self._As, self._A0 = Ao, As, Ao + As @ Pad
        # The same map as index lists for the per-step path (_act_hot): s_k = [y_k, lags of s_k-1
        # (ylag_0 from lag_idx, older ones shifted), the newest force lag from o_k, older ones shifted]
        self._hot_y = n_y
        self._hot_ylag = [int(j) for j in np.concatenate([lag_idx, *ylag[:-1]])] if L else []
        self._hot_u = [[n_y + i * d + j for i in range(N)] for j in range(d)] if L and self._sum_forces else []
        self._hot_ueach = list(range(n_y, n_obs)) if L and not self._sum_forces else []
        self._hot_ulag = [int(j) for j in np.concatenate(ulag[:-1])] if L > 1 else []
        self._slices = [slice(i * d, (i + 1) * d) for i in range(N)]
        self._own = [np.arange(i * d, (i + 1) * d) for i in range(N)]
        self._team = env.cost == "team"
        imp = c.improvement if c.improvement != "auto" else ("joint" if self._team else "best_response")
        self._improvement = "joint" if self.M == 1 else imp
        # Budget (None: 6 episodes x 4 steps for the joint Q; 3 x 4N round-robin turns for best responses)
        br = self._improvement == "best_response"
        self.episodes_per_step = c.episodes_per_step or (3 if br else 6)
        self.improvements = c.improvements if c.improvements is not None else (4 * N if br else 4)
        # Best response: copy i's Q-function is over (s, u_i) only; the others, who hold their policy
        # and do not probe while robot i learns (round-robin turns), are part of its world
        self._n_q = self.n_s + (self.n_u if self._improvement == "joint" else d)
        self._env = env

    def _sizes(self) -> tuple[int, int, int]:
        return (self.M, self.n_u, self.n_s)

    # ------------------------------------------------------------------------------------------- protocol
    def reset(self, seed: int | None, config: EnvConfig, env: Any = None) -> None:
        """Start an episode; the learned policy and the stored data persist. A given ``seed`` reseeds
        the probing noise (one stream per robot in decentralised mode)."""
        old = None if self._env is None else self._sizes()
        self._setup(config)
        if old is not None and old != self._sizes():
            raise ValueError(f"{type(self).__name__}.reset: the env's sizes changed; use a new agent for a new task")
        if self._K is None:
            self._K = np.zeros(self._sizes())
            self._H = np.full((self.M, self._n_q, self._n_q), np.nan)
            self._K0 = np.full((self.M, self.n_u, self.n_y), np.nan)
            self._K_fit = np.zeros(self._sizes())
            if self._pending is not None:
                self._apply_weights(self._pending)
                self._pending = None
        if seed is not None or not self._rng:
            root = np.random.SeedSequence(seed)
            self._rng = [np.random.default_rng(s) for s in root.spawn(self.M)]
        self._finish_episode()
        self._episode += 1
        self._k = 0
        T, M = config.n_steps, self.M
        self._recording = self.active
        self._S = np.zeros((M, T + 1, self.n_s))
        self._U = np.zeros((M, T, self.n_u))
        self._C = np.zeros((M, T))
        self._noise = np.zeros((M, T, self.n_u // M if M > 1 else self.n_u))
        if self._recording and self.config.probing > 0:
            self._noise = np.stack([g.standard_normal(self._noise.shape[1:]) * self.config.probing for g in self._rng])
            if self._improvement == "best_response":  # only the robot whose turn it is probes
                self._noise[np.arange(M) != self._turn] = 0.0
        self._Kown = self._own_gains()
        self._cost_ep = 0.0
        self._S0, self._U0, self._C0 = self._S[0], self._U[0], self._C[0]
        self._noise0 = self._noise[0].tolist() if self.M == 1 else None
        self._T = T
        self._a0 = config.agents[0]
        self._out = list(zip(config.agents, self._slices, strict=True))
        self._sp: list[float] | None = None  # s_k-1 as Python floats (centralised hot path)

    @property
    def _turn(self) -> int:
        """Best response: the robot that learns in the current batch (round-robin over improvement steps)."""
        return self._done % self.M

    @property
    def active(self) -> bool:
        """Whether the agent is still learning (``learning`` and improvement steps left)."""
        return bool(self.learning) and (self.improvements is None or self._done < self.improvements)

    def _own_gains(self) -> np.ndarray:
        """``(M, m, n_s)``: the gain each copy applies (the joint gain when centralised, its rows else);
        also sets the first-step gains ``_K0own`` and whether they are used."""
        if self.M == 1:
            self._K0own = self._K0.copy()
        else:
            self._K0own = np.stack([self._K0[i, self._own[i]] for i in range(self.M)])
        self._use_K0 = self.config.history > 0 and bool(np.isfinite(self._K0own).all())
        if self.M == 1:
            return self._K.copy()
        return np.stack([self._K[i, self._own[i]] for i in range(self.M)])

    def _history(self, o: np.ndarray, k: int) -> None:
        """Write ``s_k`` of every copy from its observations ``o (M, n_obs)`` into ``self._S[:, k]``
        (rows k < L hold padded lags and are never fitted)."""
        if k == 0:
            self._S[:, 0] = o @ self._A0.T
        else:
            self._S[:, k] = o @ self._Ao.T + self._S[:, k - 1] @ self._As.T

    def _obs(self, observations: dict[str, np.ndarray]) -> np.ndarray:
        agents = self._env.agents
        if self.M == 1:
            return np.asarray(observations[agents[0]], dtype=float)[None]
        return np.stack([np.asarray(observations[a], dtype=float) for a in agents])

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Every robot's force ``-K s_k`` (plus probing while learning), float32, finite, clipped."""
        if self._env is None:
            raise RuntimeError(f"{type(self).__name__}.act() called before reset()")
        k = self._k
        if self.M == 1 and k > 0:
            f = self._act_hot(observations, k)
            if f is not None:
                return self._emit(f, observations)
        T = self._T
        kk = min(k, T)  # past the horizon (the env would have raised): reuse the last row
        self._history(self._obs(observations), kk)
        s = self._S[:, kk]
        if self.M == 1:  # what the hot path continues from (None: not finite, stay on this path)
            sp = s[0].tolist()
            self._sp = [v + 0.0 for v in sp] if math.isfinite(sum(sp)) else None
        if k == 0 and self._use_K0:  # the padded history is not a state: the first-step gain on y_0
            f = -np.einsum("miy,my->mi", self._K0own, s[:, : self.n_y]).reshape(-1)
            if self._recording:
                f += self._noise[:, 0].reshape(-1)
        elif self.M == 1:
            f = -(self._Kown[0] @ s[0])
            if self._recording and k < T:
                f += self._noise[0, k]
        else:
            f = -np.einsum("mis,ms->mi", self._Kown, s)
            if self._recording and k < T:
                f += self._noise[:, k]
            f = f.reshape(-1)
        return self._emit(f.tolist(), observations)

    def _act_hot(self, observations: dict[str, np.ndarray], k: int) -> list[float] | None:
        """The centralised per-step path, ``k >= 1``: ``s_k`` built from Python floats by the index
        lists of :meth:`_setup` (the same numbers as ``Ao o_k + As s_k-1``: copies and the sum of
        the forces; ``+ 0.0`` writes zeros as ``+0`` as the matrix product does), then
        ``f = -K s_k`` by the same matrix-vector product as the general path. Returns None (the
        general path then runs) past the horizon or for a non-finite observation."""
        T, sp = self._T, self._sp
        if k > T or sp is None:
            return None
        o = np.asarray(observations[self._a0]).tolist()
        if not math.isfinite(sum(o)):
            return None
        s = [v + 0.0 for v in o[: self._hot_y]]
        if self._hot_ylag:
            s += [sp[j] for j in self._hot_ylag]
            for cols in self._hot_u:  # the forces add on the one object (m xdd = l1 + sum_i f_i)
                acc = 0.0
                for c in cols:
                    acc += o[c]
                s.append(acc)
            s += [o[c] + 0.0 for c in self._hot_ueach]
            s += [sp[j] for j in self._hot_ulag]
        self._sp = s
        row = self._S0[k]
        row[:] = s
        Ks = (self._Kown[0] @ row).tolist()
        if self._recording and k < T:
            return [-x + n for x, n in zip(Ks, self._noise0[k], strict=True)]
        return [-x for x in Ks]

    def _emit(self, f: list[float], observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Finite (zero if not), clipped to ``force_limit``, float32 forces per robot; advances the step."""
        ss = 0.0
        for x in f:
            ss += x * x
        if not math.isfinite(ss):
            self._nonfinite += 1
            f = [0.0] * self.n_u
        lim = self._env.force_limit
        f32 = np.array([min(max(x, -lim), lim) for x in f], dtype=np.float32)
        if self.M == 1 and self._recording and self._k < self._T:
            self._U0[self._k] = f32
        self._k += 1
        return {a: f32[sl] for a, sl in self._out if a in observations}

    def observe(self, transition: Transition) -> None:
        """Book the step's cost and applied forces; at the episode's end store it and, after every
        ``episodes_per_step`` episodes, run a policy-improvement step."""
        rew = transition.rewards
        if self._env is None or not rew:
            return
        k = self._k - 1
        team_cost = -float(rew[self._a0]) if self._team else -float(sum(rew.values()))
        self._cost_ep += team_cost
        if not self._recording or not 0 <= k < self._env.n_steps:
            return
        if self.M == 1:  # the forces were booked by act (as applied: clipped, float32)
            self._C0[k] = team_cost
            if k + 1 == self._env.n_steps and transition.next_observations:
                self._history(self._obs(transition.next_observations), k + 1)
                self._store_episode()
            return
        agents = self._env.agents
        self._C[:, k] = [-float(rew[a]) for a in agents]
        nxt = transition.next_observations
        o = self._obs(nxt) if nxt else None
        self._U[:, k] = o[:, self.n_y :] if o is not None else self._U[:, k]
        if k + 1 == self._env.n_steps and o is not None:
            self._history(o, k + 1)
            self._store_episode()

    # ------------------------------------------------------------------------------------------- learning
    def _store_episode(self) -> None:
        """Keep the rows whose history is measured (k >= L) and improve when a batch is complete."""
        L, T = self.config.history, self._env.n_steps
        self._recording = False
        ep = (self._S[:, L:T].copy(), self._U[:, L:T].copy(), self._C[:, L:T].copy(), self._S[:, L + 1 :].copy())
        self._batch_eps.append(ep)
        start = (self._S[:, 0, : self.n_y].copy(), self._U[:, 0].copy(), self._C[:, 0].copy(), self._S[:, 1].copy())
        self._starts.append(start)
        if self.config.memory is not None:
            self._starts = self._starts[-self.config.memory * self.episodes_per_step :]
        if len(self._batch_eps) >= self.episodes_per_step:
            batch = [np.concatenate(parts, axis=1) for parts in zip(*self._batch_eps, strict=True)]
            self._batch_eps = []
            self._batches.append(batch)
            if self.config.memory is not None:
                self._batches = self._batches[-self.config.memory :]
            self._improve()

    def _improve(self) -> None:
        """One policy-improvement step (``sweeps`` evaluate/improve iterations), each checked; under
        best response only the robot whose turn it was (Gauss-Seidel)."""
        br = self._improvement == "best_response"
        # Off-policy data stay valid for the joint Q, not for a best response: the others' policy,
        # part of robot i's world, changed since the older batches
        used = self._batches[-1:] if br else self._batches
        S, U, c, Sn = (np.concatenate(parts, axis=1) for parts in zip(*used, strict=True))
        last = self._batches[-1]
        copies = [self._turn] if br else range(self.M)
        self._done += 1
        if self._one_system_broken(S[0], U[0], Sn[0]):
            return
        for sweep in range(self.config.sweeps):
            for m in copies:
                K_target = self._K[m].copy()
                if self._improvement == "joint" and self.M > 1:  # the others' policy, from the latest batch
                    others = np.setdiff1d(np.arange(self.n_u), self._own[m])
                    G, *_ = np.linalg.lstsq(last[0][m], last[1][m][:, others], rcond=None)
                    K_target[others] = -G.T
                self._update_copy(m, S[m], U[m], c[m], Sn[m], K_target, sweep)
            if self._updates and not self._updates[-1]["accepted"]:
                break
        self._update_start_gains(copies)
        self._Kown = self._own_gains()

    def _one_system_broken(self, S: np.ndarray, U: np.ndarray, Sn: np.ndarray) -> bool:
        """A fixed gain is this learner's premise: one linear system behind all of its data. When the
        data refute it (the human changes between episodes or within one: Chow ratio of the one-step
        maps of quarter-episodes above ``max_spread``), the learner goes back to its first policy
        (zero force: the human-object loop is stable), stops learning and says why, instead of
        freezing a gain fitted to one human or to their average, which may destabilise the next."""
        spread = qfit.map_spread(S, U, Sn, max(1, (self._env.n_steps - self.config.history) // 4))
        if not spread > self.config.max_spread:
            return False
        self._K[:] = 0.0
        self._K0[:] = np.nan
        self._K_fit[:] = 0.0
        self.improvements = self._done
        self.premise = f"the human changes (Chow ratio {spread:.3g} > max_spread={self.config.max_spread:g})"
        self._updates.append({"step": self._done, "accepted": False, "reason": self.premise, "spread": spread})
        self._Kown = self._own_gains()
        return True

    def _update_start_gains(self, copies: Iterable[int]) -> None:
        """Refit every copy's first-step gain (:func:`agents.adp_q.qfit.start_gain`) on the stored
        starts, with ``V(s_1)`` from the last accepted Q-function; a non-finite result is discarded."""
        starts = self._starts
        if self._improvement == "best_response":  # the others' start policy changes between batches
            starts = starts[-self.episodes_per_step :]
        Y0, U0, c0, S1 = (np.stack(parts, axis=1) for parts in zip(*starts, strict=True))
        for m in copies:
            H = self._H[m]
            if not np.isfinite(H).all():
                continue
            rows = slice(None) if self._improvement == "joint" else self._own[m]
            K_t = self._K_fit[m][rows]
            X1 = np.hstack((S1[m], -S1[m] @ K_t.T))
            target = c0[m] + np.einsum("ei,ij,ej->e", X1, H, X1)
            try:
                K0 = qfit.start_gain(Y0[m], U0[m][:, rows], target, H[self.n_s :, self.n_s :])
            except np.linalg.LinAlgError:
                K0 = None
            if K0 is not None and np.isfinite(K0).all():
                self._K0[m][rows] = K0

    def _update_copy(
        self, m: int, S: np.ndarray, U: np.ndarray, c: np.ndarray, Sn: np.ndarray, K_target: np.ndarray, sweep: int
    ) -> None:
        cfg = self.config
        n_s = self.n_s
        K_new = K_target.copy()
        if self._improvement == "joint":
            rows, U_q = slice(None), U
        else:  # best response: Q over (s, u_own); the others' policy is part of the dynamics
            rows, U_q = self._own[m], U[:, self._own[m]]
        fit = qfit.fit_q(S, U_q, c, Sn, K_target[rows], cfg.ridge)
        try:
            K_new[rows] = qfit.greedy_gain(fit.H, n_s)
        except np.linalg.LinAlgError:
            K_new[rows] = np.nan
        excite = qfit.excitation(S, U_q)
        ok = bool(np.isfinite(K_new).all())
        rho = qfit.identify_closed_loop(S, U_q, Sn, K_new[rows]) if ok else math.nan
        reason = qfit.check_update(
            fit.H, K_new[rows], rho, excite, min_excitation=cfg.min_excitation, max_radius=cfg.max_radius
        )
        rec = {
            "step": self._done,
            "sweep": sweep,
            "copy": m,
            "episode": self._episode,
            "rows": fit.rows,
            "accepted": reason is None,
            "reason": reason,
            "residual": fit.residual,
            "excitation": excite,
            "radius": rho,
            "gain_change": float(np.linalg.norm(K_new - self._K[m]) / max(np.linalg.norm(self._K[m]), 1e-12))
            if np.isfinite(K_new).all()
            else math.nan,
        }
        self._updates.append(rec)
        if reason is None:
            self._K[m] = K_new
            self._H[m] = fit.H
            self._K_fit[m] = K_target  # the policy whose Q-function H is

    def _finish_episode(self) -> None:
        if self._episode >= 0 and self._k > 0:
            self._J.append(self._cost_ep)

    # ------------------------------------------------------------------------------------------- extras
    @property
    def gain(self) -> np.ndarray:
        """The joint gain applied, ``u = -K s`` (``(n_u, n_s)``; row block i from copy i when decentralised)."""
        if self._K is None:
            raise RuntimeError("no gain before the first reset()")
        if self.M == 1:
            return self._K[0].copy()
        return np.vstack([self._K[i, self._own[i]] for i in range(self.M)])

    def policy_arrays(self) -> dict[str, list]:
        """Copy 0's learned policy as lists: the gains ``K`` and ``K0``, the Q-function ``H`` and the
        fitted gain ``K_fit`` (what :func:`agents.adp_q.online.learn_paper_prior` saves)."""
        if self._K is None:
            raise RuntimeError("policy_arrays() before the first episode: the agent has learned nothing")
        return {k: getattr(self, f"_{k}")[0].tolist() for k in ("K", "K0", "H", "K_fit")}

    def diagnostics(self) -> dict[str, Any]:
        """JSON-friendly: scalars (``episodes``, ``improvements``, ``accepted``, ``rejected``,
        ``nonfinite_forces``, ``gain_norm``, ``last_residual``, ``last_radius``, ``last_excitation``,
        ``premise``: why learning was given up, or None),
        ``rejections`` (every rejected update with its reason), ``updates`` (every fit) and
        ``episode_costs`` (J of every episode seen, the current one included)."""
        ups = self._updates
        rej = [u for u in ups if not u["accepted"]]
        last = ups[-1] if ups else {}
        J = [*self._J, self._cost_ep] if self._k > 0 else list(self._J)
        return {
            "agent": self.name,
            "mode": self.mode,
            "episodes": self._episode + 1,
            "improvements": self._done,
            "accepted": len(ups) - len(rej),
            "rejected": len(rej),
            "nonfinite_forces": self._nonfinite,
            "gain_norm": float(np.linalg.norm(self.gain)) if self._K is not None else math.nan,
            "last_residual": last.get("residual", math.nan),
            "last_radius": last.get("radius", math.nan),
            "last_excitation": last.get("excitation", math.nan),
            "learning_finished": not self.active,
            "premise": self.premise,
            "rejections": [dict(u) for u in rej],
            "updates": [dict(u) for u in ups],
            "episode_costs": J,
        }

    def save(self, path: str | Path) -> None:
        """Write the policy (``K``, ``H``) and its metadata to ``path`` (``.npz``, no pickle), atomically."""
        if self._K is None:
            raise RuntimeError("nothing to save before the first reset()")
        path = Path(path)
        meta = {
            "agent": self.name,
            "mode": self.mode,
            "config": dataclasses.asdict(self.config),
            "improvements": self._done,
            "episodes": self._episode + 1,
        }
        save_npz_atomic(path, K=self._K, H=self._H, K0=self._K0, K_fit=self._K_fit, meta=np.array(json.dumps(meta)))

    def load(self, path: str | Path) -> None:
        """Load a policy written by :meth:`save` (applied at the first reset if none yet). The number
        of improvement steps already done comes with it, so a finished learner stays frozen."""
        with np.load(Path(path), allow_pickle=False) as data:
            w = {k: np.array(data[k]) for k in ("K", "H", "K0", "K_fit")}
            w["meta"] = json.loads(str(data["meta"]))
        if w["meta"].get("mode") != self.mode:
            raise ValueError(f"{path}: saved in mode {w['meta'].get('mode')!r}, this agent is {self.mode!r}")
        if self._K is None:
            self._pending = w
        else:
            self._apply_weights(w)

    def _apply_weights(self, w: dict[str, Any]) -> None:
        if w["K"].shape != self._K.shape:
            raise ValueError(f"saved gain has shape {w['K'].shape}, this task needs {self._K.shape}")
        self._K, self._H = w["K"].astype(float), w["H"].astype(float)
        self._K0, self._K_fit = w["K0"].astype(float), w["K_fit"].astype(float)
        self._done = int(w["meta"].get("improvements", 0))
        self._Kown = self._own_gains()
