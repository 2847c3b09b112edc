"""Pure numerics of the Q-function policy iteration of :mod:`agents.adp_q` (no agent state, float64).

A linear policy ``u = -K s`` on a history vector ``s`` is evaluated by fitting its quadratic
Q-function ``Q_K(s, u) = [s; u]' H [s; u]`` to measured steps ``(s_k, u_k, c_k, s_k+1)`` by least
squares on the Bellman equation (Bradtke, Ydstie & Barto 1994)::

    Q_K(s_k, u_k) - Q_K(s_k+1, -K s_k+1) = c_k

and improved greedily, ``K <- H_uu^-1 H_us`` (the minimiser of ``Q_K(s, .)``). The fit is off-policy:
any data whose inputs are excited evaluate any policy. :func:`fit_q` returns the fit and the reasons,
if any, why it must not be used (:func:`check_update`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "QFit",
    "check_update",
    "excitation",
    "fit_q",
    "greedy_gain",
    "identify_closed_loop",
    "quadratic_features",
    "start_gain",
    "theta_to_H",
]


#: Rows per block of :func:`quadratic_features` (a block's gathers stay in cache: ~4x faster than whole columns).
_ROWS = 512


def quadratic_features(X: np.ndarray, minus: np.ndarray | None = None) -> np.ndarray:
    """``phi(x) = [x_a x_b]_{a <= b}`` (row-wise, in ``np.triu_indices`` order), so that
    ``x' H x = phi(x) . theta`` with ``theta_aa = H_aa`` and ``theta_ab = 2 H_ab`` (:func:`theta_to_H`).
    With ``minus`` (same shape), ``phi(X) - phi(minus)``, the Bellman difference of :func:`fit_q`.

    Computed in blocks of :data:`_ROWS` rows: the same products and differences, bit for bit, and
    for a 2-D ``X`` in the same column-major layout as ``X[:, a] * X[:, b]`` (the layout decides the
    summation order of the column norms in :func:`fit_q`, so it is kept)."""
    n = X.shape[-1]
    a, b = np.triu_indices(n)
    X2 = X.reshape(-1, n)
    Y2 = minus.reshape(-1, n) if minus is not None else None
    out = np.empty((X2.shape[0], a.size), order="F" if X.ndim == 2 else "C")
    for r in range(0, X2.shape[0], _ROWS):
        x = X2[r : r + _ROWS]
        if Y2 is None:
            out[r : r + _ROWS] = x[:, a] * x[:, b]
        else:
            y = Y2[r : r + _ROWS]
            out[r : r + _ROWS] = x[:, a] * x[:, b] - y[:, a] * y[:, b]
    return out.reshape(*X.shape[:-1], a.size)


def theta_to_H(theta: np.ndarray, n: int) -> np.ndarray:
    """The symmetric ``H (n, n)`` of the parameters ``theta`` of :func:`quadratic_features`."""
    a, b = np.triu_indices(n)
    H = np.zeros((n, n))
    H[a, b] = theta
    H = 0.5 * (H + H.T)
    H[np.diag_indices(n)] = theta[a == b]
    return H


@dataclass
class QFit:
    """One policy evaluation: ``H`` (float64, ``(n_s + n_u)^2``), the relative Bellman residual
    ``|Psi theta - c| / |c|`` of the fit, and the rows used."""

    H: np.ndarray
    residual: float
    rows: int
    scale: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))


def fit_q(
    S: np.ndarray,
    U: np.ndarray,
    c: np.ndarray,
    S_next: np.ndarray,
    K_target: np.ndarray,
    ridge: float,
) -> QFit:
    """Least-squares Q-function of the policy ``u = -K_target s`` from the steps ``(S, U, c, S_next)``.

    Solves ``min_theta |Psi theta - c|^2 + ridge |theta|^2`` with
    ``Psi = phi([S U] / d) - phi([S_next, -S_next K'] / d)``: every column of ``[S U]`` scaled by its
    RMS ``d``, the cost by its RMS and every column of ``Psi`` to unit norm (conditioning; the ridge
    is then scale-free), then maps back: ``H = D^-1 H_scaled D^-1``.
    """
    X = np.hstack((S, U))
    Xn = np.hstack((S_next, -S_next @ K_target.T))
    d = np.sqrt(np.mean(X * X, axis=0))
    d = np.where(d > 0, d, 1.0)
    cs = float(np.sqrt(np.mean(c * c))) or 1.0
    Psi = quadratic_features(X / d, minus=Xn / d)
    # Unit columns: the slow reference modes give tiny differences phi(x) - phi(x'), so the ridge
    # must be relative to each column, not to the whole matrix.
    g = np.linalg.norm(Psi, axis=0)
    g = np.where(g > 0, g, 1.0)
    Psi /= g
    A = Psi.T @ Psi
    A[np.diag_indices(A.shape[0])] += ridge
    theta = np.linalg.solve(A, Psi.T @ (c / cs))
    res = float(np.linalg.norm(Psi @ theta - c / cs) / max(np.linalg.norm(c / cs), 1e-300))
    H = theta_to_H(theta / g, X.shape[1]) * cs / np.outer(d, d)
    return QFit(H=H, residual=res, rows=X.shape[0], scale=d)


def start_gain(Y0: np.ndarray, U0: np.ndarray, target: np.ndarray, Huu: np.ndarray) -> np.ndarray | None:
    """The gain of the first step of an episode, ``u_0 = -K_0 y_0``, from its measured outcomes.

    At ``k = 0`` no past is measured, so the history of ``y_0`` is padded and ``-K s_0`` is not the
    greedy action. But the episode starts at rest with both references at the object, so ``z_0`` is
    linear in ``y_0`` and ``Q_0(y_0, u_0) = c_0 + V(s_1)`` is quadratic in ``(y_0, u_0)`` with the same
    input block ``H_uu`` as the stationary Q-function (the input enters ``s_1`` through the same map).
    With ``target = c_0 + V(s_1)`` per episode, fit ``target - u_0' H_uu u_0 = phi(y_0) a + 2 u_0' G y_0``
    (least squares, minimum norm: the starts may all be alike) and return ``K_0 = H_uu^-1 G``. None when
    there are too few episodes (fewer than ``n_u + 2``).
    """
    n, n_u = U0.shape
    if n < n_u + 2:
        return None
    r = target - np.einsum("ei,ij,ej->e", U0, Huu, U0)
    F = np.hstack((quadratic_features(Y0), 2.0 * (U0[:, :, None] * Y0[:, None, :]).reshape(n, -1)))
    theta, *_ = np.linalg.lstsq(F, r, rcond=1e-10)
    G = theta[F.shape[1] - n_u * Y0.shape[1] :].reshape(n_u, Y0.shape[1])
    return np.linalg.solve(Huu, G)


def greedy_gain(H: np.ndarray, n_s: int) -> np.ndarray:
    """``K = H_uu^-1 H_us``: ``u = -K s`` minimises ``[s; u]' H [s; u]`` over the whole input."""
    return np.linalg.solve(H[n_s:, n_s:], H[n_s:, :n_s])


def excitation(S: np.ndarray, U: np.ndarray) -> float:
    """How much of the input is not a linear function of the history: ``|U - S G| / |U|`` with ``G``
    the least-squares fit (0 for a deterministic linear policy without probing, or ``U = 0``)."""
    nu = float(np.linalg.norm(U))
    if nu == 0.0 or not np.isfinite(nu):
        return 0.0
    d = np.sqrt(np.mean(S * S, axis=0))
    d = np.where(d > 0, d, 1.0)
    Sd = S / d
    G = _regress(Sd, U)
    return float(np.linalg.norm(U - Sd @ G) / nu)


def _regress(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Least squares ``X G = Y`` by the normal equations with a 1e-10 relative ridge (``X`` has RMS-scaled
    columns, so this is well conditioned; a redundant history direction gets the minimum-norm answer)."""
    A = X.T @ X
    A[np.diag_indices(A.shape[0])] += 1e-10 * max(float(np.trace(A)) / A.shape[0], 1e-300)
    return np.linalg.solve(A, X.T @ Y)


def identify_map(S: np.ndarray, U: np.ndarray, S_next: np.ndarray) -> np.ndarray:
    """The least-squares one-step map ``[F_s, F_u]`` with ``s_k+1 = F_s s_k + F_u u_k``."""
    X = np.hstack((S, U))
    d = np.sqrt(np.mean(X * X, axis=0))
    d = np.where(d > 0, d, 1.0)
    return (_regress(X / d, S_next) / d[:, None]).T


def map_spread(S: np.ndarray, U: np.ndarray, S_next: np.ndarray, segment: int) -> float:
    """Whether one linear system explains all of the data (a Chow test): the residual of the one-step
    map fitted to all of it over the sum of the residuals of maps fitted to each ``segment`` rows.
    Near 1 for one system (also under noise, and whatever redundancy the history has); large when
    the human changes between episodes or within one."""

    def rss(a: slice) -> float:
        F = identify_map(S[a], U[a], S_next[a])
        e = S_next[a] - np.hstack((S[a], U[a])) @ F.T
        return float(np.sum(e * e))

    parts = [slice(j, j + segment) for j in range(0, S.shape[0] - segment + 1, segment)]
    pieces = sum(rss(a) for a in parts)
    return rss(slice(0, parts[-1].stop)) / max(pieces, 1e-300)


def identify_closed_loop(S: np.ndarray, U: np.ndarray, S_next: np.ndarray, K: np.ndarray) -> float:
    """Spectral radius of ``F_s - F_u K`` for the least-squares one-step map ``s_k+1 = F_s s_k + F_u u_k``
    identified from the same data (used only to check an update, never to design one)."""
    F = identify_map(S, U, S_next)
    n_s = S.shape[1]
    return float(np.max(np.abs(np.linalg.eigvals(F[:, :n_s] - F[:, n_s:] @ K))))


def check_update(
    H: np.ndarray, K_new: np.ndarray, rho: float, excite: float, *, min_excitation: float, max_radius: float
) -> str | None:
    """Why an update must be rejected, or None: too little excitation in the data, non-finite, an input
    block ``H_uu`` that is not positive definite (the Q-function would have no minimum in u), or a new
    policy whose closed loop on the identified one-step map is not stable (``rho >= max_radius``)."""
    n_s = K_new.shape[1]
    if not excite >= min_excitation:
        return f"insufficient excitation: input residual ratio {excite:.3g} < min_excitation={min_excitation:g}"
    if not (np.isfinite(H).all() and np.isfinite(K_new).all()):
        return "non-finite Q-function or gain"
    eig = np.linalg.eigvalsh(H[n_s:, n_s:])
    if eig.min() <= 1e-12 * max(abs(eig).max(), 1e-300):
        return f"input block H_uu is not positive definite (smallest eigenvalue {eig.min():.3g})"
    if not rho < max_radius:
        return f"new policy destabilises the identified loop: spectral radius {rho:.6g} >= {max_radius:g}"
    return None
