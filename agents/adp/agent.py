"""The paper's NN-observer ADP controller (Liu & Ge, section 3.3, eqs (11)-(20)) as an HMRC agent.

:class:`ADPAgent` runs the observer and critic of :mod:`agents.adp.integrate` online, one copy for
the team or one per robot, and does the agent's bookkeeping: the first observation starts the
observer, every step is integrated as soon as the next sample is known, forces are clipped to
``force_limit``, divergence is caught and answered with zero force, and each episode is recorded.

Information. The agent sees only what the paper's robots have: ``y`` (the first ``n_y`` entries of
an observation, ``[xdot, x, w1]``, positions from the target), the robots' forces (the rest of the
observation), the cost weights and its own reference generator ``U2, V2`` (from
:class:`~agents.base.EnvConfig`), and the design matrices ``A0, L``. It never touches the env.

Timing. The interval ``[t_k, t_k+1]`` is integrated as soon as ``y_k+1`` is known: in
:meth:`ADPAgent.observe`, or in the next :meth:`ADPAgent.act` if ``observe`` was not called (as
under :class:`~agents.base.SB3PredictAdapter`), so the force at ``t_k+1`` uses it.

Divergence. After every step the weights and ``zhat`` are checked: non-finite values, any entry
beyond ``weight_bound``/``state_bound``, or an output error ``|ytilde|`` above ``output_error_bound``
times the largest ``|y|`` of the episode (the observer no longer explains the measurements) mark
learning as diverged. The state is rolled back to the last good one, learning stops for good
(until :meth:`ADPAgent.load` or :meth:`ADPAgent.set_weights`), and the agent outputs the safe
action, zero force (the human alone then brings the object to their target). Forces are always
finite and clipped to ``force_limit``. :meth:`ADPAgent.diagnostics` reports whether and when
(episode, step) it happened. A closed loop that is merely bad (saturating forces, large J) is not
divergence; it shows in J and in ``clipped_fraction``.

What the laws are, the errata as implemented, the configurations and what they achieve:
docs/adp.md.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, Literal

import numpy as np

from agents.adp.config import CONFIGS, FIELDS, MODES, VARIANTS, ADPConfig, Mode, Variant
from agents.adp.integrate import Gains, ObserverCritic
from agents.adp.laws import input_jacobian
from agents.base import Agent, EnvConfig, Transition, save_npz_atomic

__all__ = ["ADPAgent"]

#: What the agent exposes of its :class:`~agents.adp.integrate.ObserverCritic` after a reset.
_SIZES_AND_MATRICES = ("n", "n_y", "n_u", "nx", "p2", "dim", "N", "k_ref", "M", "A0", "L", "C", "Ac", "R")
_SIZES_AND_MATRICES += ("y_index", "dt", "substeps", "h")


class ADPAgent(Agent):
    """The paper's NN-observer ADP controller (eqs (11)-(20)), online, as an HMRC agent.

    Parameters
    ----------
    config : ``"paper"`` (default: section 5.1), ``"tuned"`` or an :class:`ADPConfig`.
    variant : ``"corrected"`` (errata E8-E12, default) or ``"printed"`` ((13), (17), (18) as printed).
    mode : ``"centralised"`` (one observer and critic compute every robot's force) or
        ``"decentralised"`` (robot i runs its own copy, with its own cost: the team cost in team
        scenarios, its own ``q_pos_i, q_vel_i, R_i`` under ``cost="individual"``, and outputs only ``f_i``).
    **overrides : any :class:`ADPConfig` field, e.g. ``k5=3.0``; unknown names raise ``TypeError``.

    Learning is online and persists across episodes: :meth:`reset` restarts only the observer
    state ``zhat`` (the weights are drawn once, at the first reset, from its seed). Set
    :attr:`learning` to False to freeze the weights (and stop probing), e.g. to evaluate.

    Protocol (:mod:`agents.base`): :meth:`reset`, :meth:`act`, :meth:`observe`, :meth:`save`,
    :meth:`load`, :meth:`diagnostics`. Also: :meth:`trace` (per-step arrays of an episode),
    :attr:`weights` / :meth:`set_weights`, :attr:`zhat`, and after the first reset the sizes ``n, n_y,
    n_u, p2, M`` (copies: 1 centralised, N decentralised) and the matrices ``A0, L, C, Ac`` and ``R``.
    """

    name = "adp"
    privileged = False

    def __init__(
        self,
        config: str | ADPConfig = "paper",
        *,
        variant: Variant = "corrected",
        mode: Mode = "centralised",
        **overrides: Any,
    ) -> None:
        unknown = sorted(set(overrides) - set(FIELDS))
        if unknown:
            raise TypeError(
                f"ADPAgent got unknown argument(s) {unknown}: valid names are config, variant, mode, {list(FIELDS)}"
            )
        if isinstance(config, str):
            if config not in CONFIGS:
                raise ValueError(f"config={config!r} is invalid: expected one of {list(CONFIGS)} or an ADPConfig")
            base = CONFIGS[config]
        elif isinstance(config, ADPConfig):
            base = config
        else:
            raise TypeError(f"config must be a name or an ADPConfig, got {type(config).__name__}")
        if variant not in VARIANTS:
            raise ValueError(f"variant={variant!r} is invalid: expected one of {VARIANTS}")
        if mode not in MODES:
            raise ValueError(f"mode={mode!r} is invalid: expected one of {MODES}")
        self.config: ADPConfig = dataclasses.replace(base, **overrides) if overrides else base
        self.config_name = config if isinstance(config, str) else "custom"
        self.variant: Variant = variant
        self.mode: Mode = mode
        #: Online learning switch (weights frozen and no probing when False).
        self.learning = True
        self._config: EnvConfig | None = None  # the public config of the current episode
        self._dyn: ObserverCritic | None = None  # the laws of the current config (built at reset)
        self._X: np.ndarray | None = None  # (M, D) flat [zhat, W1, V1, W2] per copy
        self._pending_weights: dict[str, np.ndarray] | None = None
        self._episode = -1
        self._k = 0
        self._pending = False
        self._started = False
        self._divergence: dict[str, Any] | None = None
        self._divergence_log: list[dict[str, Any]] = []
        self._summaries: list[dict[str, Any]] = []
        self._trace: dict[str, np.ndarray] | None = None
        self._last_trace: dict[str, np.ndarray] | None = None
        self._J = 0.0
        self._have_rewards = False
        self._rng_probe = np.random.default_rng()

    # ------------------------------------------------------------------------------------------- set-up
    def _setup(self, config: EnvConfig) -> None:
        """Sizes, design matrices and the per-copy cost weights, from the public config only."""
        self._dyn = dyn = ObserverCritic(config, self.config, self.variant, self.mode)
        for name in _SIZES_AND_MATRICES:
            setattr(self, name, getattr(dyn, name))
        self._config = config

    def _init_weights(self, seed: int | None) -> None:
        """First reset: ``W1, V1 ~ U[w_init]`` (one independent stream per copy), ``W2 = 0``."""
        c, n, p1, sl, mask = self.config, self.n, self.config.p1, self._dyn.sl, self._dyn.row_mask
        X = np.zeros((self.M, self._dyn.D))
        root = np.random.SeedSequence(seed)
        streams = root.spawn(self.M) if self.M > 1 else [root]
        for m, ss in enumerate(streams):
            g = np.random.default_rng(ss)
            W1 = g.uniform(*c.w_init, (n, p1))
            X[m, sl[1]] = (W1 if mask is None else mask[:, None] * W1).ravel()
            X[m, sl[2]] = g.uniform(*c.w_init, p1 * self.nx)
        self._X = X
        if self._pending_weights is not None:
            w, self._pending_weights = self._pending_weights, None
            self.set_weights(**w)

    def _gains(self) -> Gains:
        """The gains of the next integration: zero when not learning or diverged; k5 = 0 while the
        critic waits (``observer_warmup`` episodes, ``critic_delay`` seconds into each episode)."""
        c = self.config
        if not self.learning or self._divergence is not None:
            return (0.0, 0.0, 0.0, 0.0, 0.0)
        critic = self._episode >= c.observer_warmup and self._k * self.dt >= c.critic_delay - 1e-12
        return (c.k1, c.k2, c.k3, c.k4, c.k5 if critic else 0.0)

    # ------------------------------------------------------------------------------------------- protocol
    def reset(self, seed: int | None, config: EnvConfig, env: Any = None) -> None:
        """Start an episode: the weights persist; only ``zhat`` restarts (at the episode's first observation).

        The first reset draws the initial weights from ``seed``; a later one re-reads the config
        (a new dt or new cost weights keep the weights) and reseeds the probing noise if ``seed`` is given.
        """
        config.require_output("ADPAgent")
        first = self._X is None
        if not first and (config.n_robots, config.dim, config.n_y) != (
            self._config.n_robots,
            self._config.dim,
            self._config.n_y,
        ):
            raise ValueError("ADPAgent.reset: the env's sizes changed; use a new agent for a different task")
        self._setup(config)
        if first:
            self._init_weights(seed)
        self._finish_episode()
        self._episode += 1
        self._k = 0
        self._pending = False
        self._started = False
        self._J, self._have_rewards = 0.0, False
        self._n_clipped = 0
        if seed is not None:
            self._rng_probe = np.random.default_rng([int(seed), self._episode, 0xADB])
        T = config.n_steps + 1
        M = self.M
        self._trace = {
            "t": np.arange(T) * config.dt,
            "X": np.full((T, M, self._dyn.D), np.nan),  # flat [zhat, W1, V1, W2]; split by trace()
            "y": np.full((T, self.n_y), np.nan),
            "ytilde_norm": np.full((T, M), np.nan),
            "force": np.full((T, self.n_u), np.nan),
        }

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Every robot's force (14) at the current ``zhat`` (float32, clipped to ``force_limit``; zero
        after a divergence), plus probing noise while learning. If :meth:`observe` did not integrate
        the step just taken, this observation does it first."""
        if self._config is None or self._trace is None:
            raise RuntimeError("ADPAgent.act() called before reset()")
        o = np.asarray(observations[self._config.agents[0]], dtype=float)
        y, u_prev = o[: self.n_y], o[self.n_y :]
        if not self._started:
            self._start(y)
        elif self._pending:
            self._advance(y, u_prev)
        f = np.zeros(self.n_u)
        if self._divergence is None:
            f = self._dyn.forces(self._X, u_prev)
            if not np.isfinite(f).all():
                self._diverge("non-finite force")
                f = np.zeros(self.n_u)
            elif self.learning and self.config.probing > 0:
                amp = self.config.probing * self.config.probing_decay**self._episode
                f = f + amp * self._rng_probe.standard_normal(self.n_u)
        lim = self._config.force_limit
        if np.abs(f).max() > lim:
            self._n_clipped += 1
            f = np.clip(f, -lim, lim)
        self._record(y, f)
        self._y_prev = y
        self._pending = True
        d = self.dim
        f32 = f.astype(np.float32)
        return {a: f32[i * d : (i + 1) * d].copy() for i, a in enumerate(self._config.agents) if a in observations}

    def observe(self, transition: Transition) -> None:
        """Integrate the step just taken (so its last step is learned too) and book the episode's cost."""
        if self._config is None:
            return
        agents = self._config.agents
        rew = transition.rewards
        if rew:
            self._J -= float(rew[agents[0]]) if self._config.cost == "team" else float(sum(rew.values()))
            self._have_rewards = True
        if self._pending and transition.next_observations:
            o = np.asarray(transition.next_observations[agents[0]], dtype=float)
            self._advance(o[: self.n_y], o[self.n_y :])

    # ------------------------------------------------------------------------------------------- internals
    def _start(self, y: np.ndarray) -> None:
        X = self._X
        zh = np.zeros(self.n)
        if self.config.zhat0 != "zero":
            zh[self._dyn.y_index] = y
        if self.config.zhat0 == "equilibrium":  # the human's reference at the object: V2 w = x
            d, k = self.dim, self.k_ref
            zh[2 * d : 2 * d + k] = self._dyn.V2_pinv @ y[d : 2 * d]
        X[:, self._dyn.sl[0]] = zh
        self._y_scale = math.sqrt(y @ y)
        self._started = True

    def _advance(self, y1: np.ndarray, u: np.ndarray) -> None:
        """Integrate [t_k, t_k+1] under the applied forces ``u``, then check for divergence."""
        self._pending = False
        self._k += 1
        if self._divergence is None:
            X = self._dyn.integrate(self._X, self._y_prev, y1, u, self._gains())
            reason = self._check(X, y1)
            if reason is None:
                self._X = X
            else:
                self._diverge(reason)  # keep the last good state; learning stops
        self._y_prev = y1
        if self._k == self._config.n_steps:  # the episode's final state
            self._record(y1, None)

    def _check(self, X: np.ndarray, y: np.ndarray) -> str | None:
        """Why ``X`` counts as diverged, or None: non-finite, a weight or estimate beyond its bound, or
        an output error larger than ``output_error_bound`` times the largest output of the episode."""
        c, n = self.config, self.n
        aX = np.abs(X)
        w_max = float(aX[:, n:].max())  # NaN and inf propagate
        zh_max = float(aX[:, :n].max())
        zh = X[:, :n]
        if not (math.isfinite(w_max) and math.isfinite(zh_max)):
            return "non-finite weights or state estimate"
        if w_max > c.weight_bound:
            return f"weight beyond weight_bound={c.weight_bound:g} (max |W| = {w_max:.3g})"
        if zh_max > c.state_bound:
            return f"state estimate beyond state_bound={c.state_bound:g} (max |zhat| = {zh_max:.3g})"
        self._y_scale = max(self._y_scale, math.sqrt(y @ y))
        yt = y - zh[:, self._dyn.y_index]
        err = math.sqrt(float((yt * yt).sum(axis=1).max()))
        if err > c.output_error_bound * max(self._y_scale, 1e-9):
            return (
                f"output error |ytilde| = {err:.3g} beyond output_error_bound={c.output_error_bound:g} "
                f"x max |y| = {self._y_scale:.3g}"
            )
        return None

    def _diverge(self, reason: str) -> None:
        self._divergence = {"episode": self._episode, "step": self._k, "reason": reason}
        self._divergence_log.append(dict(self._divergence))

    def _record(self, y: np.ndarray, f: np.ndarray | None) -> None:
        k, tr = self._k, self._trace
        if k >= tr["y"].shape[0]:  # past the horizon (the env would have raised)
            return
        X = self._X
        tr["X"][k] = X
        tr["y"][k] = y
        yt = y - X[:, self._dyn.y_index]
        tr["ytilde_norm"][k] = np.sqrt((yt * yt).sum(axis=1))
        if f is not None:
            tr["force"][k] = f

    def _summary(self) -> dict[str, Any]:
        """The current episode in a few numbers (J from the rewards seen by :meth:`observe`, else None)."""
        yn = self._trace["ytilde_norm"][: self._k + 1]
        yn = yn[np.isfinite(yn[:, 0])]  # the rows recorded so far
        _, W1, V1, W2 = self._dyn.views(self._X)
        return {
            "episode": self._episode,
            "steps": int(self._k),
            "J": self._J if self._have_rewards else None,
            "mean_output_error": float(np.mean(yn)) if yn.size else math.nan,
            "final_output_error": float(np.max(yn[-1])) if yn.size else math.nan,
            "W1_norm": float(np.linalg.norm(W1)),
            "V1_norm": float(np.linalg.norm(V1)),
            "W2_norm": float(np.linalg.norm(W2)),
            "clipped_fraction": self._n_clipped / max(1, self._k),
            "diverged": self._divergence is not None,
        }

    def _finish_episode(self) -> None:
        if self._trace is not None and self._started:
            self._summaries.append(self._summary())
            self._last_trace = self._trace
        self._trace = None

    # ------------------------------------------------------------------------------------------- public extras
    @property
    def weights(self) -> dict[str, np.ndarray]:
        """Copies of ``W1 (M, n, p1)``, ``V1 (M, p1, n + n_u)``, ``W2 (M, p2)`` (M = 1 centralised, N decentralised)."""
        if self._X is None:
            raise RuntimeError("ADPAgent has no weights before its first reset()")
        _, W1, V1, W2 = self._dyn.views(self._X)
        return {"W1": W1.copy(), "V1": V1.copy(), "W2": W2.copy()}

    def implied_gain(self) -> np.ndarray:
        """The linear gain the current weights imply at the origin, ``u = -K_hat z`` (``(n_u, n)``).

        Linearising (12) at ``xi = 0`` gives ``B_hat = dGhat/du``; the critic is ``z' P_hat z`` with
        ``P_hat = sum_q W2_q T_q``, so (14) with ``Gamma_z = 2 P_hat z`` is ``K_hat = R^-1 B_hat' P_hat``.
        In decentralised mode robot i's rows come from its own copy. Compare with the continuous-time
        optimum ``hmrc_env.lq.lqr`` with ``||K_hat - K*|| / ||K*||`` (docs/design.md ("Scores")).
        """
        w = self.weights
        n, d = self.n, self.dim
        K = np.empty((self.n_u, n))
        for m in range(self.M):
            B_hat = input_jacobian(w["W1"][m], w["V1"][m], np.zeros(n + self.n_u), n)
            P_hat = (w["W2"][m] @ self._dyn.T).reshape(n, n)
            Km = self._dyn.Rinv[:, None] * (B_hat.T @ P_hat)
            rows = slice(None) if self.M == 1 else slice(m * d, (m + 1) * d)
            K[rows] = Km[rows]
        return K

    @property
    def zhat(self) -> np.ndarray:
        """The observer state, ``(M, n)``."""
        if self._X is None:
            raise RuntimeError("ADPAgent has no observer state before its first reset()")
        return self._X[:, self._dyn.sl[0]].copy()

    def set_weights(
        self, W1: np.ndarray | None = None, V1: np.ndarray | None = None, W2: np.ndarray | None = None
    ) -> None:
        """Set some or all weights (shapes as :attr:`weights`, or without the copy axis when M = 1).

        Setting weights clears a divergence (the history stays in :meth:`diagnostics`). Non-finite
        weights are accepted here (to test divergence handling) and caught at the next step.
        """
        if self._X is None:
            self._pending_weights = {k: v for k, v in (("W1", W1), ("V1", V1), ("W2", W2)) if v is not None}
            return
        _, W1c, V1c, W2c = self._dyn.views(self._X)
        for name, new, cur in (("W1", W1, W1c), ("V1", V1, V1c), ("W2", W2, W2c)):
            if new is None:
                continue
            a = np.asarray(new, dtype=float)
            if a.shape == cur.shape[1:]:
                a = np.broadcast_to(a, cur.shape)
            if a.shape != cur.shape:
                raise ValueError(f"{name} has shape {a.shape}, expected {cur.shape} (or {cur.shape[1:]})")
            cur[...] = a
        self._divergence = None

    def trace(self, which: Literal["current", "previous"] = "current") -> dict[str, np.ndarray]:
        """Per-step arrays of an episode: ``t``, ``zhat (T+1, M, n)``, ``y``, ``ytilde_norm (T+1, M)``,
        ``W1``, ``V1``, ``W2``, ``force (T+1, n_u)``. Row k is the state when the force of step k was
        chosen (and that force); the last row is the episode's end (no force). ``"current"`` is the
        episode in progress, or just finished (until the next :meth:`reset`); ``"previous"`` the one before."""
        tr = self._trace if which == "current" else self._last_trace
        if tr is None:
            raise RuntimeError(f"no {which} episode recorded")
        X = tr["X"]
        T, M, n, p1, s = X.shape[0], self.M, self.n, self.config.p1, self._dyn.sl
        return {
            "t": tr["t"].copy(),
            "zhat": X[:, :, s[0]].copy(),
            "y": tr["y"].copy(),
            "ytilde_norm": tr["ytilde_norm"].copy(),
            "W1": X[:, :, s[1]].reshape(T, M, n, p1).copy(),
            "V1": X[:, :, s[2]].reshape(T, M, p1, self.nx).copy(),
            "W2": X[:, :, s[3]].copy(),
            "force": tr["force"].copy(),
        }

    def diagnostics(self) -> dict[str, Any]:
        """JSON-friendly run diagnostics.

        ``diverged`` and ``divergence`` (``{"episode", "step", "reason"}``, episodes counted from 0,
        step = env steps into it) say whether and when learning diverged; ``divergence_history``
        lists every divergence (after :meth:`set_weights` or :meth:`load` the agent may learn again).
        ``episodes_summary`` has one entry per episode (J, mean and final output error ``|ytilde|``,
        weight norms, the fraction of steps whose force was clipped to ``force_limit``), the current one
        included; ``episode_costs`` its J column. Scalars for tables:
        ``episodes``, ``divergence_episode``/``divergence_step`` (-1: none), ``output_error`` (final
        ``|ytilde|`` of the current episode), ``W2_norm``.
        """
        summaries = list(self._summaries)
        if self._trace is not None and self._started:
            summaries.append(self._summary())
        div = self._divergence
        last = summaries[-1] if summaries else {}
        return {
            "agent": self.name,
            "config": self.config_name,
            "variant": self.variant,
            "mode": self.mode,
            "episodes": self._episode + 1,
            "diverged": div is not None,
            "divergence": dict(div) if div else None,
            "divergence_episode": div["episode"] if div else -1,
            "divergence_step": div["step"] if div else -1,
            "divergence_history": [dict(d) for d in self._divergence_log],
            "output_error": last.get("final_output_error", math.nan),
            "W2_norm": last.get("W2_norm", math.nan),
            "episode_costs": [s["J"] for s in summaries],
            "episodes_summary": summaries,
        }

    def save(self, path: str | Path) -> None:
        """Write the weights and their metadata to ``path`` (``.npz``), atomically (tmp file + os.replace)."""
        w = self.weights
        path = Path(path)
        meta = {"variant": self.variant, "mode": self.mode, "config": self.config_name, "episodes": self._episode + 1}
        save_npz_atomic(path, **w, meta=np.array(repr(meta)), diverged=np.array(self._divergence is not None))

    def load(self, path: str | Path) -> None:
        """Load weights written by :meth:`save` (applied at the first reset if the agent has none yet)."""
        with np.load(Path(path), allow_pickle=False) as data:
            w = {k: np.array(data[k]) for k in ("W1", "V1", "W2")}
        self.set_weights(**w)
