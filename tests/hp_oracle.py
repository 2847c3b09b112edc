"""The tests' exact zero-force cost, in higher precision than the env's float64 arithmetic.

``J = z0' W(T) z0`` with ``W(T) = int_0^T e^{A't} Q_z e^{At} dt``, over the whole horizon in one
scaling and squaring (independent of the env's step size, summation, float64 rounding and factored
costs). A float64 closed form is no oracle: ``z0'(X - e^{A'T} X e^{AT}) z0`` cancels when T is short
or A stiff, and a float64 ``W(T)`` loses digits when z0 spans many magnitudes (w1_0 = 2e9 with
V2 = 1e-10).

Computed first in 80-bit long double along two rounding paths (over T, and over T / 3 composed three
times); when they agree to LD_AGREE and W passes its Lyapunov self-check, that value is used. Otherwise
(stiff or cancelling cases) the value is computed again in mpmath at MP_DPS digits, whose W must pass
the self-check to MP_RESIDUAL.
"""

import math

import numpy as np
import pytest

from hmrc_env.model import continuous_system, initial_state

mpmath = pytest.importorskip("mpmath")

HP_THETA = 1.0 / 8.0  # ||A h||_1 <= HP_THETA over the finest interval h = T / 2^s
HP_TERMS = 26  # Taylor terms: (2 HP_THETA)^j / (j + 1)! < 1e-36 at j = 26, beyond either precision
MP_DPS = 34
# |A'W + WA - (E'QE - Q)| relative to the same sum of absolute values (measured in mpmath: 1e-32 for
# the paper's values, 4e-21 at Kp/m = 1e14; a wrong W gives O(1))
MP_RESIDUAL = 1e-18
LD_RESIDUAL = 1e-13
LD_AGREE = 1e-13  # the two long-double paths' relative difference (1e-9 is what the tests resolve)
_mpf = np.vectorize(lambda v: mpmath.mpf(float(v)), otypes=[object])  # exact: float64 -> mpf


def _ld(a):
    return np.asarray(a, np.longdouble)


def _gram(A: np.ndarray, Q: np.ndarray, T: float, conv):
    """``(e^{AT}, W(T), residual ratio)`` in the number type of ``conv`` (Taylor series over
    ``h = T / 2^s``: ``E = sum (Ah)^k / k!``, ``W_h = sum_j h^{j+1}/(j+1)! L^j(Q)``, ``L(X) = A'X + XA``;
    then ``s`` doublings ``W <- W + E'WE``, ``E <- E^2``, PSD terms: no cancellation)."""
    n = A.shape[0]
    s = max(0, math.ceil(math.log2(max(np.abs(A).sum(axis=0).max() * T, T) / HP_THETA)))
    Am, Qm = conv(A), conv(Q)
    h = conv(np.array(T))[()] / 2**s  # T / 2^s exactly, T being a float64
    Ah = Am * h
    E, P, X = conv(np.eye(n)) + Ah, Ah, Qm * h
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
    res = Am.T.dot(W) + W.dot(Am) - (E.T.dot(Qm).dot(E) - Qm)
    aA, aW, aE, aQ = (abs(M) for M in (Am, W, E, Qm))
    scale = max((aA.T.dot(aW) + aW.dot(aA) + aE.T.dot(aQ).dot(aE) + aQ).ravel())
    return E, W, (max(abs(res).ravel()) / scale if scale else 0.0)


def hp_zero_force_cost(p) -> float:
    """``z0' W(T) z0`` in higher precision (see the module docstring), its ``W`` checked to solve the
    Lyapunov equation ``A'W + WA = e^{A'T} Q_z e^{AT} - Q_z``."""
    cs = continuous_system(p)
    T = p.horizon
    z0 = _ld(initial_state(p))
    _, W, r1 = _gram(cs.A, cs.Q_z, T, _ld)
    E3, V, r3 = _gram(cs.A, cs.Q_z, T / 3, _ld)
    W3 = V + E3.T @ (V + E3.T @ V @ E3) @ E3  # V + E3' V E3 + E3'^2 V E3^2
    J1, J3 = z0 @ W @ z0, z0 @ W3 @ z0
    if max(r1, r3) <= LD_RESIDUAL and abs(J1 - J3) <= LD_AGREE * abs(J1):
        return float(J1)
    with mpmath.workdps(MP_DPS):
        _, W, r = _gram(cs.A, cs.Q_z, T, _mpf)
        assert r <= MP_RESIDUAL, f"the oracle's W does not solve its Lyapunov equation (residual {float(r):.2g})"
        z = _mpf(initial_state(p))
        return float(z.dot(W).dot(z))
