"""Hyperparameters of the ADP agent, validated on construction, and its named configurations."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal

__all__ = ["CONFIGS", "FIELDS", "MODES", "TUNED", "VARIANTS", "ADPConfig", "Mode", "Variant"]

Variant = Literal["corrected", "printed"]
Mode = Literal["centralised", "decentralised"]
#: ``"corrected"``: errata E8-E12 applied (default); ``"printed"``: (13), (17), (18) as printed.
VARIANTS = ("corrected", "printed")
#: ``"centralised"``: one observer and critic for the team; ``"decentralised"``: one copy per robot.
MODES = ("centralised", "decentralised")


@dataclass(frozen=True)
class ADPConfig:
    """Hyperparameters of :class:`~agents.adp.ADPAgent`; the defaults are the paper's (section 5.1).

    Fields
    ------
    p1 : hidden units of the observer NN (12).  k1, k2, k3, k4 : observer gains of (13).
    k5 : critic gain of (17).  w_init : ``W1, V1 ~ U[w_init]`` at the first reset.  W2 starts at 0.
    A0, L : observer matrices; ``None`` = the printed ones, generalised
        (:func:`agents.adp.laws.default_observer`). ``A0 - L C`` must be Hurwitz.
    substeps : integration steps per env step (``None``: the fewest with ``h = dt / substeps <= max_step``).
    integrator : ``"exponential"`` (exponential Euler: exact for the linear part ``Ac`` of (11), Euler
        for the rest), ``"euler"`` or ``"rk4"`` (:mod:`agents.adp.integrate`).
    y_hold : the measured ``y`` between two samples: ``"zoh"`` (held) or ``"linear"`` (interpolated
        towards the next sample).
    zhat0 : initial observer state: ``"equilibrium"`` (``y(0)`` and ``w = pinv(V2) x(0)``, the human's
        reference at the object), ``"output"`` (``w = 0``) or ``"zero"``.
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


#: The best configuration found by experiment on ``paper`` (docs/adp.md ("Configurations")).
TUNED = ADPConfig(nn_rows="velocity", k2=0.1, k4=0.1, k5=100.0)
#: Named configurations: ``"paper"`` (section 5.1) and ``"tuned"``.
CONFIGS: dict[str, ADPConfig] = {"paper": ADPConfig(), "tuned": TUNED}
#: The field names, i.e. the keyword overrides :class:`~agents.adp.ADPAgent` accepts.
FIELDS = tuple(f.name for f in dataclasses.fields(ADPConfig))
