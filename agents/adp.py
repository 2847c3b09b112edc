"""The paper's NN-observer ADP agent: Liu & Ge, section 3.3, eqs (11)-(20) (after Liu et al., 2013).

The robots do not know ``A`` or ``B`` (the human's ``Kp, Kd``, the mass ``m``). They identify the
dynamics with a neural-network observer and learn the value with a critic network, online:

* observer (11)-(12)::

      zhat_dot = A0 zhat + Ghat(xi) + L (y - C zhat),    Ghat(xi) = W1 S1(V1 xi),   S1 = tanh,
      xi = [zhat, f_1, ..., f_N]

* observer weights (13), corrected (errata E8, E9; Abdollahi et al., 2006)::

      W1_dot = -k1 Ac^-T C' ytilde S1' - k2 |ytilde| W1
      V1_dot = -k3 (ytilde' C Ac^-1 W1 (I - diag(S1 o S1)))' sgn(xi)' - k4 |ytilde| V1
      ytilde = y - C zhat,   Ac = A0 - L C

* critic (16)-(19), corrected (E10, E11)::

      Gamma(zhat) = W2' S2(zhat),  S2 = the n(n+1)/2 quadratic monomials of zhat  (20)
      W2_dot = -k5 sigma / (sigma' sigma + 1)^2 (sigma' W2 + zhat' C'QC zhat + sum_i f_i' R_i f_i)   (17)
      sigma = dS2/dz zhat_dot          (18), so sigma' W2 = d Gamma / dt along the observer

* forces (14)-(15), with the previous control in xi (E12, which breaks the algebraic loop)::

      f_i = -1/2 R_i^-1 (dGhat/df_i)' Gamma_z,   Gamma_z = dS2/dz' W2   (19)
      dGhat/df_i = W1 diag(1 - S1 o S1) V1 [0; e_i]                    (15)

  The 1/2 of (10) is consistent here (E6): the HJB ``0 = min_f [c + Gamma_z' (F(z) + sum B_i f_i)]``
  gives ``f_i = -1/2 R_i^-1 B_i' Gamma_z`` with the *full* gradient ``Gamma_z``, which is what
  ``dS2/dz' W2`` is. With ``Gamma = z' P z`` it is ``2 P z`` and the force ``-R_i^-1 B_i' P z`` of (8)
  once (8)'s spurious 1/2 is dropped.

``variant="printed"`` implements (13), (17), (18) as printed. Where the printed shapes do not
compose, the minimal reading is used: in (13) the scalar ``|ytilde|`` stands where the vector
``ytilde`` must be, so it is broadcast to every output (``ytilde -> |ytilde| 1``), and ``(I -
diag(S1))`` replaces the tanh derivative; in (18) ``sigma = dS2/dz zhat`` (which is ``2 S2``, so the
"residual" is ``2 Gamma + c``); in (17) ``zhat' Q zhat`` with the 3x3 ``Q`` of (7) is read on the
leading ``n_y`` entries of ``zhat`` (``blkdiag(Q, 0)``), i.e. on ``[xdot, x, w]``: it penalises
``x - V2 w`` (the human's reference) where the task wants ``x - V2 w1``. (The other reading,
``(C zhat)' Q (C zhat)``, is the correction E11 itself.) (14)-(15) are printed correctly and shared.
On ``paper`` the printed observer's output error grows to about 10 times the outputs within a
second: the run is reported as diverged (below).

Information. The agent sees only what the paper's robots have: ``y`` (the first ``n_y`` entries of
an observation, ``[xdot, x, w1]``, positions from the target), the robots' forces (the rest of the
observation), the cost weights and its own reference generator ``U2, V2`` (from
:class:`~agents.base.EnvConfig`), and the design matrices ``A0, L``. It never touches the env.

State and generalisation. The observer's state is ``zhat = [xdot, x, w, w1]``. The robots cannot
know the size of the human's hidden reference ``w``; the agent assumes it is that of ``w1`` (one
in the paper), so ``n = 2 dim + 2 k2``, ``V1`` is ``p1 x (n + N dim)``, ``W1`` is ``n x p1`` and
``p2 = n (n + 1) / 2``. The printed (section 5.1)::

    A0 = [[-50, -500, 500, 0], [1, 0, 0, 0], [0, 0, -0.8, 0], [0, 0, 0, -0.8]],  L = [[10, 10, 0], 0, 0, 0]

is generalised blockwise to any ``dim``, ``k2`` and N: ``-50 I, -500 I, 500 V2`` in the velocity
row (the human modelled as a PD on a reference ``V2 w``), ``I`` in the position row, the robots'
own generator ``U2`` for both ``w`` and ``w1`` (the paper's -0.8 is U2 for both), and
``L = [[10 I, 10 I, 0], 0, 0, 0]``. Any ``A0, L`` with ``A0 - L C`` Hurwitz can be passed instead.

Multi-agent readings. ``mode="centralised"``: one observer and one critic (of the team cost; the
sum of the robots' costs under ``cost="individual"``) compute every force. ``"decentralised"``:
robot i runs its own copy (its own initial weights, from an independent stream of the seed), with
its own cost (the team cost in team scenarios; ``q_pos_i |x - xd1|^2 + q_vel_i |xdot|^2 + R_i |f_i|^2``
under ``cost="individual"``), reads the others' forces from the observation and outputs only ``f_i``.

Integration (E13). Between two env samples the laws are integrated with ``substeps`` steps of
size ``h = dt / substeps`` (default: the fewest with ``h <= max_step = 0.01 s``, i.e. one at the
paper's dt), holding the force (it *is* held, zero-order) and the measured ``y`` (``y_hold="zoh"``:
the sample at the start of the period; ``"linear"``: interpolated towards the next sample at each
substep and RK4 stage). ``integrator="exponential"`` (default) is exponential Euler: ``zhat +=
Gamma_h zhat_dot`` with ``Gamma_h = int_0^h e^{Ac s} ds``, exact for the stiff linear part ``Ac``
of (11) (eigenvalues down to -49.7 /s), and Euler for the NN and the weights, whose rates are
slow; one evaluation of the laws per substep. ``"rk4"`` (classical RK4, four evaluations) is the
converged reference: on ``paper`` RK4 at one substep agrees with 20 substeps to 1e-5 in J, and
exponential Euler differs from it by 0.1-1 % in J over the first episodes (``"euler"``: up to 2 %).
The interval ``[t_k, t_k+1]`` is integrated as soon as ``y_k+1`` is known (in
:meth:`ADPAgent.observe`, or in the next :meth:`ADPAgent.act` if ``observe`` was not called, as
under :class:`~agents.base.SB3PredictAdapter`), so the force at ``t_k+1`` uses it.

Initial observer state (E13). ``zhat0="equilibrium"`` (default): the observed entries from
``y(0)`` and ``w = pinv(V2) x(0)``, i.e. the human's reference at the object, the only reference
consistent with an object at rest and a PD human in equilibrium; ``"output"``: ``w = 0``;
``"zero"``: ``zhat = 0``.

Divergence. After every step the weights and ``zhat`` are checked: non-finite values, any entry
beyond ``weight_bound``/``state_bound``, or an output error ``|ytilde|`` above ``output_error_bound``
times the largest ``|y|`` of the episode (the observer no longer explains the measurements) mark
learning as diverged. The state is rolled back to the last good one, learning stops for good
(until :meth:`ADPAgent.load` or :meth:`ADPAgent.set_weights`), and the agent outputs the safe
action, zero force (the human alone then brings the object to their target). Forces are always
finite and clipped to ``force_limit``. :meth:`ADPAgent.diagnostics` reports whether and when
(episode, step) it happened. A closed loop that is merely bad (saturating forces, large J) is not
divergence; it shows in J and in ``clipped_fraction``.

What the defaults do, and tuning (``config="tuned"``). Measured on ``paper`` (seeds 0, 100, 200;
online episodes of 8 s at dt = 0.01; J* the exact finite-horizon optimum, J_zero = 2.27 J*):

* The paper's defaults learn to do nothing: J/J* = 2.36 after 1 episode, 2.270 (= J_zero, score
  0) from episode 10 on. The e-modification terms ``k2 |ytilde| W1``, ``k4 |ytilde| V1`` (k2 = k4 = 10)
  outweigh the gradients and ``W1, V1`` decay to 0 together (``W1 = V1 = 0`` attracts: each
  gradient vanishes with the other factor), so ``dGhat/df -> 0`` and every force vanishes.
* (13) cannot identify the input map B. It is a gradient through the static map ``ytilde = -C Ac^-1
  dG``, and with the printed A0, L row 0 of ``Ac^-T C'`` (the acceleration row, where B and the
  unknown human act) is ``[0, -0.002, 0]``: a 1 m/s^2 model error shows as 2 mm of position error,
  while the x, w, w1 rows get O(1) signals. So the model is learnt in the wrong rows, ``dGhat/df``
  grows x/w/w1 components, and these multiply the large entries of ``Gamma_z`` (P_xx = 45,
  P_w1w1 = 295 against P_xdot,xdot = 0.014): with less leakage (k2 = k4 <= 0.1) the forces are
  harmful or diverge. Raising k1, k3 to 1e4-1e5 to speed up row 0 makes the loop unstable.
* The critic (17) with the actor (14) is itself the bound. Given the true state and the true B
  (an oracle test, not this agent), (17)-(14) reach at best J/J* = 1.40 (k5 = 10, one episode)
  and drift to 1.5; k5 >= 20 destabilises the sampled loop (an overshoot of P_xdot,xdot gives
  velocity gains beyond 2 m / dt), and a per-episode frozen actor (policy iteration with (17) as
  the evaluation) fails the same way: one decaying trajectory does not excite ``dGamma/dxdot``.
  Probing noise (0.2-2 N) does not help: it biases the on-policy residual (17).
* The hidden reference: with ``L`` as printed nothing corrects ``what``, which follows the prior,
  ``what(t) = w1(t)``; even the optimal gain fed ``what = w1`` costs 1.23 J* (``what = 0``: 9.5 J*).
  Observer gains placed for a w correction (poles -10..-60) did not do better.

``TUNED`` keeps (11)-(20) and changes: ``nn_rows="velocity"`` (Ghat only in the acceleration rows,
so ``dGhat/df`` has the structure of B; it then keeps roughly its random initial value, about
0.1 B, the right sign because the paper draws W1, V1 >= 0), ``k2 = k4 = 0.1`` (so the network does
not decay to zero) and ``k5 = 100`` (the critic converges within tens of episodes). Mean over
three seeds: J/J* = 1.90 after 1 episode, 1.38 after 10, 1.58 after 50 (score 0.29, 0.70, 0.55;
the slow decay of ``dGhat/df`` under the leakage costs the late episodes). It does not transfer to
``randomized_human`` (a new human and mass every episode): score 0.15 after 10 and 0.08 after 50
episodes, erratic between episodes (the paper's defaults: 0, as on ``paper``). Observer warm-up (3
episodes), probing, critic delays (0.3-0.5 s), k5 in {5, 20, 200, 300, 1000}, k2 = k4 in {0, 0.01,
1} were tried and were worse or erratic (single seeds up to 40 J*). The goal of 1.05 J* is not
reached, for the reasons above.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import scipy.linalg

from agents.base import Agent, EnvConfig, Transition

__all__ = [
    "CONFIGS",
    "ADPAgent",
    "ADPConfig",
    "critic_basis",
    "critic_jacobian",
    "critic_rate",
    "critic_residual",
    "default_observer",
    "input_jacobian",
    "observer_nn",
    "value_gradient",
]

Variant = Literal["corrected", "printed"]
Mode = Literal["centralised", "decentralised"]
VARIANTS = ("corrected", "printed")
MODES = ("centralised", "decentralised")


# ----------------------------------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class ADPConfig:
    """Hyperparameters of :class:`ADPAgent`; the defaults are the paper's (section 5.1).

    Fields
    ------
    p1 : hidden units of the observer NN (12).  k1, k2, k3, k4 : observer gains of (13).
    k5 : critic gain of (17).  w_init : ``W1, V1 ~ U[w_init]`` at the first reset.  W2 starts at 0.
    A0, L : observer matrices; ``None`` = the printed ones, generalised (module docstring).
    substeps : integration steps per env step (``None``: the fewest with ``h <= max_step``).
    integrator : ``"rk4"``, ``"euler"`` or ``"exponential"``.  y_hold : ``"zoh"`` or ``"linear"``
        (module docstring, "Integration").
    zhat0 : initial observer state, ``"equilibrium"``, ``"output"`` or ``"zero"``.
    nn_rows : ``"all"`` (the paper: Ghat in every row of (11)) or ``"velocity"`` (Ghat only in the
        acceleration rows, the other rows of W1 held at 0: the robots know ``x_dot = xdot`` and their own
        ``w1_dot = U2 w1``, and what they do not know, the human and the mass, acts through the
        acceleration; then ``dGhat/df_i`` has the structure of ``B_i``).
    probing : standard deviation [N] of Gaussian probing noise added to each force component (held
        over the env step) while learning; multiplied by ``probing_decay`` every episode.
    observer_warmup : episodes, from the first, in which only the observer learns (critic frozen).
    critic_delay : seconds at the start of every episode before the critic learns.
    weight_bound, state_bound : divergence thresholds on ``max |W|`` and ``max |zhat|``.
    output_error_bound : divergence threshold on ``|ytilde| / max_t |y|`` over the episode.
    """

    p1: int = 15
    k1: float = 10.0
    k2: float = 10.0
    k3: float = 10.0
    k4: float = 10.0
    k5: float = 1.5
    w_init: tuple[float, float] = (0.0, 0.2)
    A0: Any = None
    L: Any = None
    substeps: int | None = None
    max_step: float = 0.01
    integrator: Literal["rk4", "euler", "exponential"] = "exponential"
    y_hold: Literal["zoh", "linear"] = "zoh"
    zhat0: Literal["equilibrium", "output", "zero"] = "equilibrium"
    probing: float = 0.0
    probing_decay: float = 1.0
    observer_warmup: int = 0
    critic_delay: float = 0.0
    nn_rows: Literal["all", "velocity"] = "all"
    weight_bound: float = 1e6
    state_bound: float = 1e4
    output_error_bound: float = 10.0

    def __post_init__(self) -> None:
        if isinstance(self.p1, bool) or not isinstance(self.p1, int) or self.p1 < 1:
            raise ValueError(f"p1={self.p1!r} is invalid: expected an integer >= 1")
        for name in ("k1", "k2", "k3", "k4", "k5", "probing", "critic_delay"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}={v!r} is invalid: expected a finite number >= 0")
        for name in ("max_step", "weight_bound", "state_bound", "output_error_bound", "probing_decay"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and v > 0):
                raise ValueError(f"{name}={v!r} is invalid: expected a number > 0")
        lo, hi = self.w_init
        if not lo <= hi:
            raise ValueError(f"w_init={self.w_init!r} is invalid: expected (low, high) with low <= high")
        if self.substeps is not None and (
            isinstance(self.substeps, bool) or int(self.substeps) != self.substeps or self.substeps < 1
        ):
            raise ValueError(f"substeps={self.substeps!r} is invalid: expected None or an integer >= 1")
        for name, allowed in (
            ("integrator", ("rk4", "euler", "exponential")),
            ("y_hold", ("zoh", "linear")),
            ("zhat0", ("equilibrium", "output", "zero")),
            ("nn_rows", ("all", "velocity")),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name}={getattr(self, name)!r} is invalid: expected one of {allowed}")
        if (
            isinstance(self.observer_warmup, bool)
            or int(self.observer_warmup) != self.observer_warmup
            or self.observer_warmup < 0
        ):
            raise ValueError(f"observer_warmup={self.observer_warmup!r} is invalid: expected an integer >= 0")


#: The best configuration found by experiment on ``paper`` (module docstring, "... and tuning").
TUNED = ADPConfig(nn_rows="velocity", k2=0.1, k4=0.1, k5=100.0)
#: Named configurations: ``"paper"`` (section 5.1) and ``"tuned"``.
CONFIGS: dict[str, ADPConfig] = {"paper": ADPConfig(), "tuned": TUNED}
FIELDS = tuple(f.name for f in dataclasses.fields(ADPConfig))


# ----------------------------------------------------------------------------------------------- pure laws
def _pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(a, b)``, ``a <= b``, of the monomials ``z_a z_b`` in the order of (20)."""
    return np.triu_indices(n)


def critic_basis(z: np.ndarray) -> np.ndarray:
    """``S2(z)`` of (20): ``[z1^2, z1 z2, ..., z1 zn, z2^2, ..., zn^2]`` (``n(n+1)/2`` entries; batched)."""
    z = np.asarray(z, dtype=float)
    a, b = _pairs(z.shape[-1])
    return z[..., a] * z[..., b]


def critic_jacobian(z: np.ndarray) -> np.ndarray:
    """``dS2/dz``, shape ``(..., p2, n)``: row ``(a, b)`` holds ``z_b`` at column a and ``z_a`` at column b."""
    z = np.asarray(z, dtype=float)
    n = z.shape[-1]
    a, b = _pairs(n)
    J = np.zeros((*z.shape[:-1], a.size, n))
    q = np.arange(a.size)
    J[..., q, a] += z[..., b]
    J[..., q, b] += z[..., a]
    return J


def _pair_tensor(n: int) -> np.ndarray:
    """``T`` of shape ``(p2, n, n)`` with ``W2' S2(z) = z' (sum_q W2_q T_q) z`` and every ``T_q`` symmetric."""
    a, b = _pairs(n)
    T = np.zeros((a.size, n, n))
    q = np.arange(a.size)
    T[q, a, b] += 0.5
    T[q, b, a] += 0.5
    return T


def value_gradient(W2: np.ndarray, z: np.ndarray) -> np.ndarray:
    """``Gamma_z = dS2/dz' W2`` of (19) (batched over leading axes)."""
    return np.einsum("...qn,...q->...n", critic_jacobian(z), W2)


def critic_residual(W2: np.ndarray, sigma: np.ndarray, cost: np.ndarray | float) -> np.ndarray:
    """The Hamiltonian residual of (17): ``e = sigma' W2 + c`` (``c = zhat'Q zhat + sum f'Rf``)."""
    return np.einsum("...q,...q->...", sigma, W2) + cost


def critic_rate(W2: np.ndarray, sigma: np.ndarray, cost: np.ndarray | float, k5: float) -> np.ndarray:
    """``W2_dot`` of (17): ``-k5 sigma / (sigma'sigma + 1)^2 e`` (normalised gradient descent on ``e^2/2``)."""
    e = critic_residual(W2, sigma, cost)
    ss = np.einsum("...q,...q->...", sigma, sigma)
    return (-k5 * e / (ss + 1.0) ** 2)[..., None] * sigma


def observer_nn(W1: np.ndarray, V1: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """``Ghat(xi) = W1 tanh(V1 xi)`` of (12) (batched)."""
    return np.einsum("...ip,...p->...i", W1, np.tanh(np.einsum("...pj,...j->...p", V1, xi)))


def input_jacobian(W1: np.ndarray, V1: np.ndarray, xi: np.ndarray, n: int) -> np.ndarray:
    """``dGhat/du = W1 diag(1 - S1 o S1) V1[:, n:]`` of (15), shape ``(..., n, n_u)``; column block i is
    ``dGhat/df_i``."""
    S = np.tanh(np.einsum("...pj,...j->...p", V1, xi))
    return np.einsum("...ip,...pj->...ij", W1, (1.0 - S * S)[..., None] * V1[..., n:])


def default_observer(dim: int, U2: np.ndarray, V2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The printed ``A0`` and ``L`` (section 5.1), generalised blockwise to ``dim`` and ``k2`` (module docstring)."""
    U2 = np.atleast_2d(np.asarray(U2, dtype=float))
    V2 = np.atleast_2d(np.asarray(V2, dtype=float)).reshape(dim, -1)
    k = U2.shape[0]
    d, n = dim, 2 * dim + 2 * k
    I = np.eye(d)
    vel, pos, w, w1 = slice(0, d), slice(d, 2 * d), slice(2 * d, 2 * d + k), slice(2 * d + k, n)
    A0 = np.zeros((n, n))
    A0[vel, vel] = -50.0 * I
    A0[vel, pos] = -500.0 * I
    A0[vel, w] = 500.0 * V2
    A0[pos, vel] = I
    A0[w, w] = U2
    A0[w1, w1] = U2
    L = np.zeros((n, 2 * d + k))
    L[vel, 0:d] = 10.0 * I
    L[vel, d : 2 * d] = 10.0 * I
    return A0, L


# ----------------------------------------------------------------------------------------------- the agent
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
        self._env: EnvConfig | None = None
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
    def _setup(self, env: EnvConfig) -> None:
        """Sizes, design matrices and the per-copy cost weights, from the public config only."""
        if env.observation != "output":
            raise ValueError(
                f"ADPAgent is an output-feedback agent: it needs observation='output', got {env.observation!r}"
            )
        c = self.config
        d, N = env.dim, env.n_robots
        k = np.atleast_2d(env.U2).shape[0]
        n_y = env.n_y
        if n_y != 2 * d + k:
            raise ValueError(f"EnvConfig.n_y={n_y} is inconsistent with dim={d} and the size {k} of U2")
        n, n_u = 2 * d + 2 * k, N * d
        self.n, self.n_y, self.n_u, self.nx, self.p2 = n, n_y, n_u, n + n_u, n * (n + 1) // 2
        self.dim, self.N, self.k_ref = d, N, k
        self.M = 1 if self.mode == "centralised" else N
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
        # Cost weights per copy: zhat' Q_z zhat + sum_j Rw_j |f_j|^2
        V2 = np.atleast_2d(np.asarray(env.V2, dtype=float)).reshape(d, k)
        self._V2_pinv = np.linalg.pinv(V2)
        E = np.zeros((d, n))
        E[:, d : 2 * d] = np.eye(d)
        E[:, 2 * d + k :] = -V2
        Ev = np.zeros((d, n))
        Ev[:, :d] = np.eye(d)
        Qpos, Qvel = E.T @ E, Ev.T @ Ev
        R = np.asarray(env.R, dtype=float)
        qp, qv = np.asarray(env.q_pos, dtype=float), np.asarray(env.q_vel, dtype=float)
        team = env.cost == "team"
        if self.mode == "centralised":  # one critic of the team cost (the sum of the robots' costs if individual)
            qps = np.array([qp[0] if team else qp.sum()])
            qvs = np.array([qv[0] if team else qv.sum()])
            Rw = R[None, :]
        else:  # copy i: the team cost, or robot i's own cost under cost="individual"
            qps = np.full(N, qp[0]) if team else qp
            qvs = np.full(N, qv[0]) if team else qv
            Rw = np.tile(R, (N, 1)) if team else np.diag(R)
        Qz = qps[:, None, None] * Qpos + qvs[:, None, None] * Qvel  # E11: C' Q C
        if self.variant == "printed":
            # (17) as printed: zhat' Q zhat with the n_y x n_y Q of (7), on the leading n_y entries of zhat.
            Qy = C @ Qz @ C.T
            Qz = np.zeros((self.M, n, n))
            Qz[:, :n_y, :n_y] = Qy
        self._Qz = Qz
        self._Rw = np.repeat(Rw, d, axis=1)  # (M, n_u): weight of each force component in copy m's cost
        self._Rinv = 1.0 / np.repeat(R, d)  # (n_u,)
        self.R = R
        self._pa, self._pb = _pairs(n)
        self._pab = self._pa * n + self._pb  # flat index of (a, b) in an n x n matrix
        self._T = _pair_tensor(n).reshape(self.p2, n * n)
        # Flat layout of one copy: [zhat (n), W1 (n p1), V1 (p1 nx), W2 (p2)]
        p1 = c.p1
        o = np.cumsum([0, n, n * p1, p1 * self.nx, self.p2])
        self._sl = [slice(int(o[i]), int(o[i + 1])) for i in range(4)]
        self.D = int(o[-1])
        self._printed = self.variant == "printed"
        self._zeros_WV, self._zeros_W2 = np.zeros(n * p1 + p1 * self.nx), np.zeros(self.p2)
        self._leak_cache: tuple[float, float, np.ndarray] | None = None
        self._row_mask = None
        if c.nn_rows == "velocity":  # Ghat only in the acceleration rows: the robots know x_dot = xdot and U2
            self._row_mask = np.zeros(n)
            self._row_mask[:d] = 1.0
        self.dt = env.dt
        self.substeps = c.substeps if c.substeps is not None else max(1, math.ceil(env.dt / c.max_step - 1e-9))
        self.h = env.dt / self.substeps
        # Exponential Euler: zhat += Gamma_h zhat_dot with Gamma_h = int_0^h e^{Ac s} ds = Ac^-1 (e^{Ac h} - I)
        F = np.zeros((2 * n, 2 * n))
        F[:n, :n], F[:n, n:] = Ac, np.eye(n)
        self._Gamma_h = scipy.linalg.expm(F * self.h)[:n, n:]
        self._env = env

    def _init_weights(self, seed: int | None) -> None:
        """First reset: ``W1, V1 ~ U[w_init]`` (one independent stream per copy), ``W2 = 0``."""
        c, n, p1 = self.config, self.n, self.config.p1
        X = np.zeros((self.M, self.D))
        root = np.random.SeedSequence(seed)
        streams = root.spawn(self.M) if self.M > 1 else [root]
        for m, ss in enumerate(streams):
            g = np.random.default_rng(ss)
            W1 = g.uniform(*c.w_init, (n, p1))
            X[m, self._sl[1]] = (W1 if self._row_mask is None else self._row_mask[:, None] * W1).ravel()
            X[m, self._sl[2]] = g.uniform(*c.w_init, p1 * self.nx)
        self._X = X
        if self._pending_weights is not None:
            w, self._pending_weights = self._pending_weights, None
            self.set_weights(**w)

    def _views(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        M, n, p1 = X.shape[0], self.n, self.config.p1
        s = self._sl
        return X[:, s[0]], X[:, s[1]].reshape(M, n, p1), X[:, s[2]].reshape(M, p1, self.nx), X[:, s[3]]

    # ------------------------------------------------------------------------------------------- dynamics
    def _rhs(
        self,
        x: np.ndarray,
        m: int,
        y: np.ndarray,
        Ly: np.ndarray,
        u: np.ndarray,
        fRf: float,
        gains: tuple[float, float, float, float, float],
    ) -> np.ndarray:
        """Time derivative of copy m's flat state ``x = [zhat, W1, V1, W2]``: (11)-(12) for zhat, (13)
        for W1 and V1, (17)-(18) for W2 (corrected or printed). ``Ly = L y``; u, y held by the caller."""
        k1, k2, k3, k4, k5 = gains
        n, s = self.n, self._sl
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
            gW = -k1 * g if self._row_mask is None else (-k1 * self._row_mask) * g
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
            e = sigma @ x[s[3]] + (self._Qz[m] @ zh) @ zh + fRf  # (17): the Hamiltonian residual
            dW2 = (-k5 * e / (sigma @ sigma + 1.0) ** 2) * sigma
        else:
            dW2 = self._zeros_W2
        return np.concatenate((zd, dWV, dW2))

    def _leak(self, k2: float, k4: float) -> np.ndarray:
        """``[k2 (masked rows), k4]`` per entry of ``[W1, V1]`` (the e-modification gains of (13)), cached."""
        if self._leak_cache is None or self._leak_cache[:2] != (k2, k4):
            n, p1 = self.n, self.config.p1
            kW = np.full((n, p1), k2) if self._row_mask is None else k2 * self._row_mask[:, None] * np.ones(p1)
            self._leak_cache = (k2, k4, np.concatenate((kW.ravel(), np.full(p1 * self.nx, k4))))
        return self._leak_cache[2]

    def _gains(self) -> tuple[float, float, float, float, float]:
        c = self.config
        if not self.learning or self._divergence is not None:
            return (0.0, 0.0, 0.0, 0.0, 0.0)
        critic = self._episode >= c.observer_warmup and self._k * self.dt >= c.critic_delay - 1e-12
        return (c.k1, c.k2, c.k3, c.k4, c.k5 if critic else 0.0)

    def _integrate(self, y0: np.ndarray, y1: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Integrate every copy over one env step (u held; y held or interpolated): ``substeps`` steps of
        exponential Euler, Euler or RK4 (module docstring, "Integration")."""
        gains = self._gains()
        h, ns, n = self.h, self.substeps, self.n
        rk4, expo = self.config.integrator == "rk4", self.config.integrator == "exponential"
        Ly0 = self.L @ y0
        linear = self.config.y_hold == "linear"
        if linear:
            dy, dLy = y1 - y0, self.L @ (y1 - y0)
        held = [(y0, Ly0)] * 3
        out = np.empty_like(self._X)
        for m in range(self.M):
            x = self._X[m]
            fRf = float(self._Rw[m] @ (u * u))
            for j in range(ns):
                ys = held
                if linear:  # y and L y at the substep's start, middle and end
                    ys = [(y0 + t * dy, Ly0 + t * dLy) for t in (j / ns, (j + 0.5) / ns, (j + 1.0) / ns)]
                d1 = self._rhs(x, m, *ys[0], u, fRf, gains)
                if not rk4:
                    dx = h * d1
                    if expo:  # exponential Euler: exact for the linear part Ac of (11)
                        dx[:n] = self._Gamma_h @ d1[:n]
                    x = x + dx
                    continue
                d2 = self._rhs(x + (0.5 * h) * d1, m, *ys[1], u, fRf, gains)
                d3 = self._rhs(x + (0.5 * h) * d2, m, *ys[1], u, fRf, gains)
                d4 = self._rhs(x + h * d3, m, *ys[2], u, fRf, gains)
                x = x + (h / 6.0) * (d1 + 2.0 * (d2 + d3) + d4)
            out[m] = x
        return out

    # ------------------------------------------------------------------------------------------- forces
    def _copy_forces(self, x: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """(14)-(15) for one copy: every robot's ``f_i = -1/2 R_i^-1 (dGhat/df_i)' Gamma_z`` at
        ``xi = [zhat, u_prev]`` (E12). Evaluated as ``V1_u' ((1 - S o S) o (W1' Gamma_z))``."""
        n, s = self.n, self._sl
        zh = x[s[0]]
        W1 = x[s[1]].reshape(n, self.config.p1)
        V1 = x[s[2]].reshape(self.config.p1, self.nx)
        S = np.tanh(V1 @ np.concatenate((zh, u_prev)))
        gz = 2.0 * ((x[s[3]] @ self._T).reshape(n, n) @ zh)  # (19): Gamma_z = dS2/dz' W2 = 2 P zhat
        return (-0.5 * self._Rinv) * (((1.0 - S * S) * (gz @ W1)) @ V1[:, n:])

    def _forces(self, X: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """The joint force: copy 0's in centralised mode; robot i's own block from copy i in decentralised."""
        if self.M == 1:
            return self._copy_forces(X[0], u_prev)
        d = self.dim
        f = np.empty(self.n_u)
        for m in range(self.M):
            f[m * d : (m + 1) * d] = self._copy_forces(X[m], u_prev)[m * d : (m + 1) * d]
        return f

    # ------------------------------------------------------------------------------------------- protocol
    def reset(self, seed: int | None, config: EnvConfig, env: Any = None) -> None:
        """Start an episode: the weights persist; only ``zhat`` restarts (at the episode's first observation).

        The first reset draws the initial weights from ``seed``; a later one re-reads the config
        (a new dt or new cost weights keep the weights) and reseeds the probing noise if ``seed`` is given.
        """
        config.require_output("ADPAgent")
        first = self._X is None
        if not first and (config.n_robots, config.dim, config.n_y) != (
            self._env.n_robots,
            self._env.dim,
            self._env.n_y,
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
            "X": np.full((T, M, self.D), np.nan),  # flat [zhat, W1, V1, W2]; split by trace()
            "y": np.full((T, self.n_y), np.nan),
            "ytilde_norm": np.full((T, M), np.nan),
            "force": np.full((T, self.n_u), np.nan),
        }

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Every robot's force (14) at the current ``zhat`` (float32, clipped to ``force_limit``; zero
        after a divergence), plus probing noise while learning. If :meth:`observe` did not integrate
        the step just taken, this observation does it first."""
        if self._env is None or self._trace is None:
            raise RuntimeError("ADPAgent.act() called before reset()")
        o = np.asarray(observations[self._env.agents[0]], dtype=float)
        y, u_prev = o[: self.n_y], o[self.n_y :]
        if not self._started:
            self._start(y)
        elif self._pending:
            self._advance(y, u_prev)
        f = np.zeros(self.n_u)
        if self._divergence is None:
            f = self._forces(self._X, u_prev)
            if not np.isfinite(f).all():
                self._diverge("non-finite force")
                f = np.zeros(self.n_u)
            elif self.learning and self.config.probing > 0:
                amp = self.config.probing * self.config.probing_decay**self._episode
                f = f + amp * self._rng_probe.standard_normal(self.n_u)
        lim = self._env.force_limit
        if np.abs(f).max() > lim:
            self._n_clipped += 1
            f = np.clip(f, -lim, lim)
        self._record(y, f)
        self._y_prev = y
        self._pending = True
        d = self.dim
        f32 = f.astype(np.float32)
        return {a: f32[i * d : (i + 1) * d].copy() for i, a in enumerate(self._env.agents) if a in observations}

    def observe(self, transition: Transition) -> None:
        """Integrate the step just taken (so its last step is learned too) and book the episode's cost."""
        if self._env is None:
            return
        agents = self._env.agents
        rew = transition.rewards
        if rew:
            self._J -= float(rew[agents[0]]) if self._env.cost == "team" else float(sum(rew.values()))
            self._have_rewards = True
        if self._pending and transition.next_observations:
            o = np.asarray(transition.next_observations[agents[0]], dtype=float)
            self._advance(o[: self.n_y], o[self.n_y :])

    # ------------------------------------------------------------------------------------------- internals
    def _start(self, y: np.ndarray) -> None:
        X = self._X
        zh = np.zeros(self.n)
        if self.config.zhat0 != "zero":
            zh[self.y_index] = y
        if self.config.zhat0 == "equilibrium":  # the human's reference at the object: V2 w = x
            d, k = self.dim, self.k_ref
            zh[2 * d : 2 * d + k] = self._V2_pinv @ y[d : 2 * d]
        X[:, self._sl[0]] = zh
        self._y_scale = math.sqrt(y @ y)
        self._started = True

    def _advance(self, y1: np.ndarray, u: np.ndarray) -> None:
        """Integrate [t_k, t_k+1] under the applied forces ``u``, then check for divergence."""
        self._pending = False
        self._k += 1
        if self._divergence is None:
            X = self._integrate(self._y_prev, y1, u)
            reason = self._check(X, y1)
            if reason is None:
                self._X = X
            else:
                self._diverge(reason)  # keep the last good state; learning stops
        self._y_prev = y1
        if self._k == self._env.n_steps:  # the episode's final state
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
        yt = y - zh[:, self.y_index]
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
        yt = y - X[:, self.y_index]
        tr["ytilde_norm"][k] = np.sqrt((yt * yt).sum(axis=1))
        if f is not None:
            tr["force"][k] = f

    def _summary(self) -> dict[str, Any]:
        """The current episode in a few numbers (J from the rewards seen by :meth:`observe`, else None)."""
        yn = self._trace["ytilde_norm"][: self._k + 1]
        yn = yn[np.isfinite(yn[:, 0])]  # the rows recorded so far
        _, W1, V1, W2 = self._views(self._X)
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
        _, W1, V1, W2 = self._views(self._X)
        return {"W1": W1.copy(), "V1": V1.copy(), "W2": W2.copy()}

    def implied_gain(self) -> np.ndarray:
        """The linear gain the current weights imply at the origin, ``u = -K_hat z`` (``(n_u, n)``).

        Linearising (12) at ``xi = 0`` gives ``B_hat = dGhat/du``; the critic is ``z' P_hat z`` with
        ``P_hat = sum_q W2_q T_q``, so (14) with ``Gamma_z = 2 P_hat z`` is ``K_hat = R^-1 B_hat' P_hat``.
        In decentralised mode robot i's rows come from its own copy. Compare with the continuous-time
        optimum ``hmrc_env.optimum.lqr`` (DESIGN §5: ``||K_hat - K*|| / ||K*||``).
        """
        w = self.weights
        n, d = self.n, self.dim
        K = np.empty((self.n_u, n))
        for m in range(self.M):
            B_hat = input_jacobian(w["W1"][m], w["V1"][m], np.zeros(n + self.n_u), n)
            P_hat = (w["W2"][m] @ self._T).reshape(n, n)
            Km = self._Rinv[:, None] * (B_hat.T @ P_hat)
            rows = slice(None) if self.M == 1 else slice(m * d, (m + 1) * d)
            K[rows] = Km[rows]
        return K

    @property
    def zhat(self) -> np.ndarray:
        """The observer state, ``(M, n)``."""
        if self._X is None:
            raise RuntimeError("ADPAgent has no observer state before its first reset()")
        return self._X[:, self._sl[0]].copy()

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
        _, W1c, V1c, W2c = self._views(self._X)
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
        T, M, n, p1, s = X.shape[0], self.M, self.n, self.config.p1, self._sl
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
        fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent if str(path.parent) else ".")
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez(fh, **w, meta=np.array(repr(meta)), diverged=np.array(self._divergence is not None))
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise

    def load(self, path: str | Path) -> None:
        """Load weights written by :meth:`save` (applied at the first reset if the agent has none yet)."""
        with np.load(Path(path), allow_pickle=False) as data:
            w = {k: np.array(data[k]) for k in ("W1", "V1", "W2")}
        self.set_weights(**w)
