"""Configuration of :class:`agents.adaptive.AdaptiveAgent` (validated on construction)."""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["FIELDS", "AdaptiveConfig"]


def _real(name: str, v: Any, *, low: float = -math.inf, high: float = math.inf, open_low: bool = True) -> float:
    ok = isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)
    ok = ok and (v > low if open_low else v >= low) and v <= high
    if not ok:
        parts = [] if low == -math.inf else [f"{'>' if open_low else '>='} {low:g}"]
        parts += [] if high == math.inf else [f"<= {high:g}"]
        raise ValueError(f"{name}={v!r} is invalid: expected a finite number {' and '.join(parts)}".rstrip())
    return float(v)


def _int(name: str, v: Any, low: int, *, none: bool = False) -> None:
    if none and v is None:
        return
    if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < low:
        raise ValueError(f"{name}={v!r} is invalid: expected an integer >= {low}{' or None' if none else ''}")


def _gain_matrix(name: str, v: Any) -> None:
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name}={v!r} is invalid: expected a number or a square matrix") from None
    if not (a.ndim == 0 or (a.ndim == 2 and a.shape[0] == a.shape[1])) or not np.isfinite(a).all():
        raise ValueError(f"{name}={v!r} is invalid: expected a finite number or a square matrix")
    sym = a if a.ndim == 0 else 0.5 * (a + a.T)
    if np.linalg.eigvalsh(np.atleast_2d(sym)).min() <= 0:
        raise ValueError(f"{name}={v!r} is invalid: expected a value (or symmetric part) that is positive definite")


@dataclass(frozen=True)
class AdaptiveConfig:
    """What the adaptive agent assumes before the episode, and how it identifies the human.

    Fields
    ------
    m, Kp, Kd, U1 : the prior belief about the human and the object: mass [kg], stiffness [N/m] and
        damping [N s/m] (numbers, or ``dim x dim`` matrices), and the rate of the human's reference
        [1/s] (< 0: it converges). Default: the paper's values, which are wrong for every human of
        ``randomized_human`` and for most of ``adaptive_human``.
    prior_std : the prior's standard deviation, relative to each prior value (> 0; default 1: the
        true value may well be half or twice the prior).
    coupling_std : how firmly the estimate holds to a PD human, ``Kff = Kp + U1 Kd``: the prior
        standard deviation of ``Kff - Kp - U1 Kd``, relative to the prior's ``|Kp + U1 Kd|`` (> 0, or
        ``None`` for a free ``Kff``; default 0.01). The data override it where they show a different
        coupling (``paper_printed``: ``Kp + U2 Kd``); until then it removes one unknown.
    window : forgetting, for a human who changes: each fit uses every transition since the last
        detected change, and a change is detected when even a refit leaves the newest transition's
        prediction error above ``innovation``; the data then restart ``window`` transitions back
        (>= 1).
    significance : replace the estimate in use by a new fit only when the data prefer the fit at
        this significance: its misfit must be lower by more than the ``1 - significance`` quantile of
        a chi-square law with one degree per unknown (a likelihood-ratio test; in (0, 1), default
        1e-3). On exact data the prior's misfit is enormous from the first transition on; under
        sensor noise a refit always fits the noise a little better, and this keeps the estimate.
    zero_first : apply no force in the first period (default True). Nothing of the human has been
        measured then, and since the human's reference starts at the object the optimal first force
        is small for every human, while a force from a wrong prior is not (docs/adaptive.md). A
        carried-over estimate (``carry_over``) is used from the first period on.
    refit_every : once the estimate has settled (the last fit moved it by less than ``gain_tol``),
        refit at least every ``refit_every`` steps, and at once when the newest
        transition's prediction error exceeds ``innovation`` standard deviations. Before that,
        refit at every step.
    innovation : the refit trigger, in standard deviations of the measurement (> 0).
    gain_tol : recompute the gain only when the estimate moved by more than this fraction of the
        prior's scale (>= 0).
    max_iter : Gauss-Newton iterations per fit (>= 1).
    min_noise_std : an absolute floor on the standard deviation of every measurement [m/s, m]
        (> 0). The fit adds float32's rounding of each observation (``2^-24`` of it, relative) and
        the scenario's sensor noise, which :class:`~agents.base.EnvConfig` publishes.
    bound : plausibility bound: an estimate of ``m``, ``|Kp|``, ``|Kd|`` or ``|U1|`` more than ``bound``
        times above or below its prior is rejected (> 1).
    carry_over : start each episode from the previous episode's estimate instead of the prior (for a
        human who repeats).
    adapt : ``False`` never refits: the agent plays the optimum of its prior throughout (the frozen
        prior, the baseline that adaptation must beat).
    """

    m: float = 1.0
    Kp: Any = 900.0
    Kd: Any = 60.0
    U1: float = -1.0
    prior_std: float = 1.0
    coupling_std: float | None = 0.01
    window: int = 40
    significance: float = 1e-3
    zero_first: bool = True
    refit_every: int = 50
    innovation: float = 5.0
    gain_tol: float = 1e-4
    max_iter: int = 8
    min_noise_std: float = 1e-12
    bound: float = 50.0
    carry_over: bool = False
    adapt: bool = True

    def __post_init__(self) -> None:
        _real("m", self.m, low=0.0)
        _gain_matrix("Kp", self.Kp)
        _gain_matrix("Kd", self.Kd)
        _real("U1", self.U1, high=-1e-12)
        _real("prior_std", self.prior_std, low=0.0)
        if self.coupling_std is not None:
            _real("coupling_std", self.coupling_std, low=0.0)
        _int("window", self.window, 1)
        _real("significance", self.significance, low=0.0, high=1.0)
        _int("refit_every", self.refit_every, 1)
        _real("innovation", self.innovation, low=0.0)
        _real("gain_tol", self.gain_tol, low=0.0, open_low=False)
        _int("max_iter", self.max_iter, 1)
        _real("min_noise_std", self.min_noise_std, low=0.0)
        _real("bound", self.bound, low=1.0)
        for name in ("zero_first", "carry_over", "adapt"):
            if not isinstance(getattr(self, name), bool):
                raise TypeError(f"{name}={getattr(self, name)!r} is invalid: expected True or False")


FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(AdaptiveConfig))
