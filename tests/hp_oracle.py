"""The tests' exact zero-force cost, computed in mpmath (independent of the env's float64 arithmetic)."""

import math

import numpy as np
import pytest

from hmrc_env.model import continuous_system, initial_state

mpmath = pytest.importorskip("mpmath")

# The oracle: the zero-force cost ``z0' W(T) z0``, ``W(T) = int_0^T e^{A't} Q_z e^{At} dt``, computed
# again here in higher precision (mpmath at MP_DPS digits), over the whole horizon in one scaling and squaring
# (independent of the env's step size, summation, float64 rounding and factored costs). A float64
# closed form is no oracle: z0'(X - e^{A'T} X e^{AT}) z0 cancels when T is short or A stiff, and
# a float64 W(T) loses digits when z0 spans many magnitudes (w1_0 = 2e9 with V2 = 1e-10).
HP_THETA = 1.0 / 8.0  # ||A h||_1 <= HP_THETA over the finest interval h = T / 2^s
HP_TERMS = 26  # Taylor terms: (2 HP_THETA)^j / (j + 1)! < 1e-36 at j = 26, beyond either precision
MP_DPS = 34
# |A'W + WA - (E'QE - Q)| relative to the same sum of absolute values, the oracle's self-check (measured:
# 1e-32 for the paper's values, 4e-21 at Kp/m = 1e14; a wrong W gives O(1))
HP_RESIDUAL = 1e-18
_mpf = np.vectorize(lambda v: mpmath.mpf(float(v)), otypes=[object])  # exact: float64 -> mpf


def hp_zero_force_cost(p) -> float:
    """``z0' W(T) z0`` in higher precision, after checking that ``W`` solves the Lyapunov equation
    ``A'W + WA = e^{A'T} Q_z e^{AT} - Q_z`` to that precision.

    ``E = e^{Ah}`` and ``W_h = sum_j h^{j+1}/(j+1)! L^j(Q_z)``, ``L(X) = A'X + XA``, by Taylor series
    over ``h = T / 2^s``; then ``s`` doublings ``W <- W + E'WE``, ``E <- E^2`` (PSD terms: no
    cancellation).
    """
    cs = continuous_system(p)
    n = cs.A.shape[0]
    conv = _mpf
    with mpmath.workdps(MP_DPS):
        s = max(0, math.ceil(math.log2(max(np.abs(cs.A).sum(axis=0).max() * p.horizon, p.horizon) / HP_THETA)))
        A, Q, z0 = conv(cs.A), conv(cs.Q_z), conv(initial_state(p))
        h = conv(np.array(p.horizon))[()] / 2**s  # exact: a power of two times a float64
        Ah = A * h
        E, P, X = conv(np.eye(n)) + Ah, Ah, Q * h
        W = X.copy()
        for k in range(2, HP_TERMS + 2):
            P = P.dot(Ah) / k
            E = E + P
        for j in range(1, HP_TERMS + 1):
            X = (Ah.T.dot(X) + X.dot(Ah)) / (j + 1)
            W = W + X
        for _ in range(s):
            W = W + E.T.dot(W).dot(E)
            E = E.dot(E)
        res = A.T.dot(W) + W.dot(A) - (E.T.dot(Q).dot(E) - Q)
        aA, aW, aE, aQ = (abs(M) for M in (A, W, E, Q))
        scale = max((aA.T.dot(aW) + aW.dot(aA) + aE.T.dot(aQ).dot(aE) + aQ).ravel())
        assert max(abs(res).ravel()) <= HP_RESIDUAL * scale, "the oracle's W does not solve its Lyapunov equation"
        return float(z0.dot(W).dot(z0))
