"""Confidence intervals of the evaluator's means: Student-t (:func:`mean_ci`) and bootstrap
percentile (:func:`bootstrap_ci`, the one the tables print: it stays within the values' range)."""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Iterable

import numpy as np

__all__ = ["BOOTSTRAP_EXACT_MAX", "BOOTSTRAP_RESAMPLES", "bootstrap_ci", "mean_ci"]


def _sample(values: Iterable[float]) -> tuple[np.ndarray, float]:
    """The finite values (None and NaN dropped) and their mean (NaN when there are none)."""
    x = np.asarray([v for v in values if v is not None], dtype=float)
    x = x[np.isfinite(x)]
    return x, (float(x.mean()) if x.size else math.nan)


def mean_ci(values: Iterable[float], confidence: float = 0.95) -> tuple[float, float, float]:
    """``(mean, low, high)``: the mean of the finite values and its two-sided Student-t interval
    ``mean -/+ t_{(1+confidence)/2, n-1} s / sqrt(n)`` (s the sample standard deviation).

    NaNs are dropped; with no finite value all three are NaN, with one the interval is NaN.
    """
    x, m = _sample(values)
    if x.size < 2:
        return m, math.nan, math.nan
    import scipy.stats  # here: its import takes seconds, which a refused command never needs

    half = float(scipy.stats.t.ppf(0.5 + confidence / 2.0, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    return m, m - half, m + half


#: Samples up to this size get the exact bootstrap distribution (every distinct resample, weighted);
#: larger ones a seeded Monte Carlo of BOOTSTRAP_RESAMPLES resamples.
BOOTSTRAP_EXACT_MAX = 8
BOOTSTRAP_RESAMPLES = 4000


@functools.cache
def _resamples(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(index (M, n), weight (M,))``: the bootstrap resamples of n values and their probabilities."""
    if n <= BOOTSTRAP_EXACT_MAX:  # each multiset once, with its multinomial probability
        idx = np.array(list(itertools.combinations_with_replacement(range(n), n)), dtype=np.intp)
        counts = np.stack([(idx == i).sum(axis=1) for i in range(n)], axis=1)
        log_factorial = np.array([math.lgamma(k + 1) for k in range(n + 1)])
        log_w = math.lgamma(n + 1) - log_factorial[counts].sum(axis=1) - n * math.log(n)
        return idx, np.exp(log_w)
    rng = np.random.default_rng(0)  # fixed: the same values give the same interval
    return rng.integers(0, n, (BOOTSTRAP_RESAMPLES, n)), np.full(BOOTSTRAP_RESAMPLES, 1.0 / BOOTSTRAP_RESAMPLES)


def bootstrap_ci(values: Iterable[float], confidence: float = 0.95) -> tuple[float, float, float]:
    """``(mean, low, high)``: the mean of the finite values and its bootstrap percentile interval,
    the ``(1 -/+ confidence)/2`` quantiles of the resampled means (exact for up to
    :data:`BOOTSTRAP_EXACT_MAX` values, a seeded Monte Carlo beyond). The interval lies within the
    values' range, so within the quantity's possible range (a score <= 1, say), unlike a t-interval
    on a few seeds.

    NaNs are dropped; with no finite value all three are NaN, with one the interval is NaN.
    """
    x, m = _sample(values)
    if x.size < 2:
        return m, math.nan, math.nan
    idx, w = _resamples(x.size)
    means = x[idx].mean(axis=1)
    order = np.argsort(means, kind="stable")
    cdf = np.cumsum(w[order]) / w.sum()
    alpha = (1.0 - confidence) / 2.0

    def quantile(q: float) -> float:  # the smallest resampled mean whose CDF reaches q
        k = min(int(np.searchsorted(cdf, q - 1e-12)), cdf.size - 1)
        return float(means[order][k])

    lo, hi = quantile(alpha), quantile(1.0 - alpha)
    return m, min(lo, m), max(hi, m)
