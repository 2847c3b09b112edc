"""Configuration of :class:`agents.adp_q.ADPQAgent` (validated on construction)."""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from typing import Any, Literal

__all__ = ["FIELDS", "ADPQConfig"]

LAGGED = ("velocity", "motion", "output")
IMPROVEMENTS = ("auto", "joint", "best_response")


def _int(name: str, v: Any, low: int) -> None:
    if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < low:
        raise ValueError(f"{name}={v!r} is invalid: expected an integer >= {low}")


def _real(name: str, v: Any, low: float, high: float = math.inf, *, open_low: bool = False) -> None:
    ok = isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)
    ok = ok and (v > low if open_low else v >= low) and v <= high
    if not ok:
        rng = f"{'>' if open_low else '>='} {low:g}" + (f" and <= {high:g}" if high < math.inf else "")
        raise ValueError(f"{name}={v!r} is invalid: expected a finite number {rng}")


@dataclass(frozen=True)
class ADPQConfig:
    """Hyperparameters of the Q-function policy iteration (module docstring of :mod:`agents.adp_q`).

    Fields
    ------
    history : lags L of the history ``s_k = [y_k, ybar_k-1 .. ybar_k-L, u_k-1 .. u_k-L]`` (>= 0).
    lagged : which entries of y are lagged (``ybar``): ``"velocity"`` (``xdot``, the default: with one
        lag, the least history from which the hidden reference is a linear function), ``"motion"``
        (``xdot, x``) or ``"output"`` (all of y; ``w1``'s lags are redundant, its generator is known).
    force_history : ``"sum"`` (default: the lagged force is the sum of the robots' forces, which is
        all the object feels, ``m xdd = l1 + sum_i f_i``) or ``"each"`` (every robot's force).
    probing : std [N] of the Gaussian probing noise added to every force component while learning.
    episodes_per_step : episodes of data collected between two policy improvements (``None``: 6 for
        the joint Q-function, 3 for round-robin best responses).
    improvements : policy-improvement steps; after the last one learning stops (no probing)
        (``None``: 4 for the joint Q-function, 4 N turns for best responses: 24 episodes with N = 2).
    sweeps : evaluate/improve iterations per step on the stored data (1: classic policy iteration;
        more re-use the off-policy data, as LSPI does).
    memory : batches of data kept for the fits (``None``: all).
    ridge : Tikhonov weight of the least-squares fit, relative to the mean squared feature.
    min_excitation : reject a fit whose inputs are this close to a linear function of the history
        (:func:`agents.adp_q.qfit.excitation`).
    max_radius : reject a policy whose closed loop on the identified one-step map has a spectral
        radius at or above this (<= 1).
    max_spread : give up the fixed-gain premise when one linear system no longer explains the data:
        the residual of one one-step map over all of them, over the residuals of maps fitted to each
        quarter-episode (a Chow test), above this (>= 1; default 3). Measured: 0.84-1.42 on fixed
        humans (``noisy`` included), 7.7-10.5 on ``adaptive_human``, 18-214 on ``randomized_human``.
    improvement : decentralised form only: ``"joint"`` (minimise the own Q over every robot's force
        and apply one's own part), ``"best_response"`` (round-robin: in turn, one robot probes and
        learns a Q-function over its own force while the others hold theirs, then takes its greedy
        policy; Gauss-Seidel best-response iteration), ``"auto"`` (joint in team scenarios, best
        response under ``cost="individual"``).
    """

    history: int = 1
    lagged: Literal["velocity", "motion", "output"] = "velocity"
    force_history: Literal["sum", "each"] = "sum"
    probing: float = 2.0
    episodes_per_step: int | None = None
    improvements: int | None = None
    sweeps: int = 1
    memory: int | None = None
    ridge: float = 1e-12
    min_excitation: float = 1e-3
    max_radius: float = 1.0
    max_spread: float = 3.0
    improvement: Literal["auto", "joint", "best_response"] = "auto"

    def __post_init__(self) -> None:
        _int("history", self.history, 0)
        if self.episodes_per_step is not None:
            _int("episodes_per_step", self.episodes_per_step, 1)
        if self.improvements is not None:
            _int("improvements", self.improvements, 0)
        _int("sweeps", self.sweeps, 1)
        if self.memory is not None:
            _int("memory", self.memory, 1)
        _real("probing", self.probing, 0.0)
        _real("ridge", self.ridge, 0.0)
        _real("min_excitation", self.min_excitation, 0.0)
        _real("max_radius", self.max_radius, 0.0, 1.0, open_low=True)
        _real("max_spread", self.max_spread, 1.0)
        if self.lagged not in LAGGED:
            raise ValueError(f"lagged={self.lagged!r} is invalid: expected one of {LAGGED}")
        if self.force_history not in ("sum", "each"):
            raise ValueError(f"force_history={self.force_history!r} is invalid: expected 'sum' or 'each'")
        if self.improvement not in IMPROVEMENTS:
            raise ValueError(f"improvement={self.improvement!r} is invalid: expected one of {IMPROVEMENTS}")


FIELDS = tuple(f.name for f in dataclasses.fields(ADPQConfig))
