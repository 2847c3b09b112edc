"""Frozen, validated parameter sets of the human–multi-robot collaboration model.

Every field is checked on construction: an impossible value raises ``ValueError`` (or ``TypeError``
for a wrong type) that names the field, the value and what was expected. Array fields are stored as
read-only float64 NumPy arrays; scalars are accepted where a block is one-dimensional (a scalar
``Kp`` in 3-D means ``Kp * I``).

Optional fields that default to ``None`` are *derived* (see the ``*_resolved`` properties), so that
``dataclasses.replace(p, x_start=0.3)`` still starts both references at the new start, and
``replace(p, n_robots=4)`` still gets four force weights.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

__all__ = ["MAX_FORCES", "HMRCParams", "HumanProfile", "HumanRandomization"]

#: The most force components (``n_robots * dim``) a parameter set may have (2^24, 16.8 million).
MAX_FORCES = 2**24


def _fail(name: str, value: Any, expected: str, exc: type[Exception] = ValueError) -> None:
    raise exc(f"{name}={value!r} is invalid: expected {expected}")


def _scalar(value: Any) -> Any:
    """A 0-d NumPy array as its Python value (so ``np.array(2.0)`` counts as a number)."""
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "biuf":
        return value.item()
    return value


def _low_precision(value: Any) -> bool:
    """A NumPy float of at most 32 bits (``np.float32(0.01)`` is not 0.01)."""
    return isinstance(value, np.floating | np.ndarray) and value.dtype.kind == "f" and value.dtype.itemsize <= 4


def integer(name: str, value: Any, low: int = 1) -> int:
    """``value`` as an int ``>= low``: Python and NumPy integers; else TypeError/ValueError naming ``name``."""
    value = _scalar(value)
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        _fail(name, value, "an integer", TypeError)
    if value < low:
        _fail(name, value, f"an integer >= {low}")
    return int(value)


def _real(name: str, value: Any) -> float:
    value = _scalar(value)
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        _fail(name, value, "a real number", TypeError)
    v = float(value)
    if math.isnan(v):
        _fail(name, value, "a number, not NaN")
    return v


def _asarray(name: str, value: Any, expected: str) -> np.ndarray:
    """``value`` as a float64 array, or TypeError naming ``name`` (strings, ragged or non-real input)."""
    if isinstance(value, bool | str | bytes) or value is None:
        _fail(name, value, expected, TypeError)
    try:
        arr = np.array(value)
        if arr.dtype.kind not in "iuf" or arr.ndim > 2:
            raise TypeError
        return arr.astype(np.float64)
    except (TypeError, ValueError, OverflowError):
        _fail(name, value, expected + " (real numbers, not ragged)", TypeError)
    raise AssertionError  # unreachable: _fail raises


def _array(name: str, value: Any, shape: tuple[int, ...], *, scalar_eye: bool = False) -> np.ndarray:
    """Convert to a read-only float64 array of ``shape``; a scalar becomes ``s * I`` or a fill."""
    arr = _asarray(name, value, f"a number or an array of shape {shape}")
    if arr.ndim == 0:
        arr = arr * np.eye(shape[0]) if scalar_eye and len(shape) == 2 else np.full(shape, float(arr))
    if arr.shape != shape:
        if arr.size == math.prod(shape) and arr.ndim <= 1 and len(shape) <= 1:
            arr = arr.reshape(shape)
        else:
            _fail(name, value, f"shape {shape}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        _fail(name, value, "finite values")
    arr.setflags(write=False)
    return arr


def _interval(name: str, value: Any, *, positive: bool = True) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        _fail(name, value, "a (low, high) pair", TypeError)
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi or (positive and lo <= 0):
        _fail(name, value, "finite low <= high" + (" with low > 0" if positive else ""))
    return lo, hi


@dataclass(frozen=True, eq=False)
class HumanProfile:
    """A time-varying human: ``Kp(t) = Kp * kp_scale(t)``, ``Kd(t) = Kd * kd_scale(t)``.

    The scales are piecewise-linear through the knots ``(times[j], kp_scale[j], kd_scale[j])`` and
    constant outside them. They are sampled at the start of each control period and held over it
    (zero-order hold on the parameters), so the sampled system stays exact step by step.
    """

    times: tuple[float, ...] = (0.0, 1.0, 2.0, 3.5, 4.5)
    kp_scale: tuple[float, ...] = (1.0, 1.0, 2.5, 2.5, 0.5)
    kd_scale: tuple[float, ...] = (1.0, 1.0, 1.6, 1.6, 0.7)

    def __post_init__(self) -> None:
        for name in ("times", "kp_scale", "kd_scale"):
            raw = _asarray(f"HumanProfile.{name}", getattr(self, name), "a sequence of numbers")
            vals = tuple(_real(f"HumanProfile.{name}[{j}]", v) for j, v in enumerate(np.atleast_1d(raw).tolist()))
            object.__setattr__(self, name, vals)
        n = len(self.times)
        if n == 0 or len(self.kp_scale) != n or len(self.kd_scale) != n:
            _fail("HumanProfile", (self.times, self.kp_scale, self.kd_scale), "three tuples of one length >= 1")
        if not all(math.isfinite(t) for t in self.times + self.kp_scale + self.kd_scale):
            _fail("HumanProfile", (self.times, self.kp_scale, self.kd_scale), "finite times and scales")
        if any(b <= a for a, b in zip(self.times, self.times[1:], strict=False)):
            _fail("HumanProfile.times", self.times, "strictly increasing times")
        if any(s <= 0 for s in self.kp_scale + self.kd_scale):
            _fail("HumanProfile.kp_scale/kd_scale", (self.kp_scale, self.kd_scale), "scales > 0")

    def scales(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """The ``(kp_scale, kd_scale)`` at time(s) ``t`` in seconds."""
        return np.interp(t, self.times, self.kp_scale), np.interp(t, self.times, self.kd_scale)


@dataclass(frozen=True, eq=False)
class HumanRandomization:
    """Per-episode draws, uniform in each ``(low, high)`` range and multiplying the nominal value.

    ``m_scale`` scales the mass, ``Kp_scale``/``Kd_scale`` the human's stiffness and damping,
    ``U1_scale`` the human's reference generator (its speed: ``w_dot = U1 w`` runs that much faster),
    ``x_start_scale`` the start's distance from the target. Draws come from the episode's generator
    in this field order, so a seeded reset gives the same human.
    """

    m_scale: tuple[float, float] = (0.5, 2.0)
    Kp_scale: tuple[float, float] = (0.5, 2.0)
    Kd_scale: tuple[float, float] = (0.5, 2.0)
    U1_scale: tuple[float, float] = (0.5, 2.0)
    x_start_scale: tuple[float, float] = (0.5, 1.5)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, _interval(f"HumanRandomization.{f.name}", getattr(self, f.name)))


Coupling = Literal["physical", "printed"]
CostStructure = Literal["team", "individual"]


@dataclass(frozen=True, eq=False)
class HMRCParams:
    """All parameters of one collaboration task (units SI; positions in metres).

    Model (docs/design.md, "The model"): ``m xdd = l1 + sum_i f_i``, ``l1 = Kp (xd - x) + Kd (xd_dot - xdot)``,
    human reference ``w_dot = U1 w, xd = V1 w``, robots' reference ``w1_dot = U2 w1, xd1 = V2 w1``.
    The state is ``z = [xdot, x, w, w1]`` with positions measured from ``x_target``.

    Fields
    ------
    m : object mass [kg], > 0.
    Kp, Kd : human stiffness [N/m] and damping [N s/m]; scalar or ``dim x dim``.
    U1, V1, w0 : human reference generator (``k1 x k1``, ``dim x k1``) and initial state (``k1``).
        ``w0=None`` starts the human's reference at the object: ``V1 w0 = x_start - x_target``.
    U2, V2, w1_0 : the robots' reference generator, likewise (``w1_0=None``: starts at the object).
    x_start, x_target : start and target positions [m]; scalar or ``dim``-vector.
    q_pos : weight on ``|x - xd1|^2`` [1/(m^2 s)]; q_vel : weight on ``|xdot|^2``. In
        ``cost="individual"`` each may be a tuple with one entry per robot.
    R : force weight per robot [1/(N^2 s)], each > 0. ``None``: ``geomspace(0.01, 0.001, n_robots)``,
        which is the paper's ``(0.01, 0.001)`` for two robots.
    n_robots : number of robots N >= 1.
    dt : control period [s] (zero-order hold), > 0.  horizon : episode length [s], >= dt, a whole
        number of periods (to 1e-9; to float32 precision when dt or horizon is a NumPy float32,
        and dt is then taken as ``horizon / n_steps``).
    force_limit : actuator saturation per force component [N], > 0 and representable in float32
        (1.2e-38 to 3.4e38; the action spaces are float32).
    dim : spatial dimension of the object (1 for the paper, 3 for ``spatial``).
    coupling : ``"physical"`` builds A from (2)-(3); ``"printed"`` keeps the paper's printed
        ``A = m^-1 [..., Kp V2 + Kd V2 U2, ...]`` (errata E2, E3) to reproduce its figures.
    cost : ``"team"`` (one shared cost, every robot gets it) or ``"individual"`` (robot i pays
        ``q_pos[i] |x - xd1|^2 + q_vel[i] |xdot|^2 + R[i] |f_i|^2``: a general-sum game).
    obs_noise_std : standard deviation of additive Gaussian noise on each entry of y; scalar or
        one per entry of y.
    human_profile : a :class:`HumanProfile` (time-varying Kp, Kd) or ``None``.
    randomization : a :class:`HumanRandomization` (drawn per episode) or ``None``.

    Integers and reals may be Python or NumPy scalars (or 0-d arrays); arrays must be real and
    rectangular. Limits that depend on the whole model (motion that must stay within float32's range
    over the horizon, a memory budget) are checked when a simulator is built (``hmrc_env.limits``).
    """

    m: float = 1.0
    Kp: Any = 900.0
    Kd: Any = 60.0
    U1: Any = -1.0
    V1: Any = 1.0
    w0: Any = None
    U2: Any = -0.8
    V2: Any = 1.0
    w1_0: Any = None
    x_start: Any = 0.2
    x_target: Any = 0.0
    q_pos: Any = 1000.0
    q_vel: Any = 1.0
    R: Any = None
    n_robots: int = 2
    dt: float = 0.01
    horizon: float = 8.0
    force_limit: float = 100.0
    dim: int = 1
    coupling: Coupling = "physical"
    cost: CostStructure = "team"
    obs_noise_std: Any = 0.0
    human_profile: HumanProfile | None = None
    randomization: HumanRandomization | None = None
    # Resolved views, filled in __post_init__ (not init arguments).
    k1: int = field(init=False, repr=False)
    k2: int = field(init=False, repr=False)

    def __post_init__(self) -> None:
        s = object.__setattr__
        for name in ("n_robots", "dim"):
            s(self, name, integer(name, getattr(self, name)))
        d, n = self.dim, self.n_robots
        if n * d > MAX_FORCES:  # before any per-robot array exists
            _fail(
                "n_robots",
                n,
                f"n_robots * dim <= {MAX_FORCES} (got {n * d}): beyond it each per-robot array is over 128 MiB and "
                f"the exact optimum alone, with its (N dim)^2 input weights, needs over "
                f"{32 * MAX_FORCES**2 / 2**50:.0f} PiB",
            )
        low32 = any(_low_precision(getattr(self, f)) for f in ("dt", "horizon"))
        for name in ("m", "dt", "horizon", "force_limit"):
            v = _real(name, getattr(self, name))
            if not (v > 0 and math.isfinite(v)):
                _fail(name, v, "a finite value > 0")
            s(self, name, v)
        f32 = np.finfo(np.float32)
        if not (f32.tiny <= self.force_limit <= f32.max):
            _fail(
                "force_limit", self.force_limit, f"a value that fits float32 (between {f32.tiny:.3g} and {f32.max:.3g})"
            )
        if self.horizon < self.dt:
            _fail("horizon", self.horizon, f"at least one control period dt={self.dt}")
        ratio = self.horizon / self.dt
        # A dt or horizon given in float32 (np.float32(0.01)) is whole to float32 precision only; it is
        # then taken as what it rounds: dt = horizon / n_steps.
        tol = 4.0 * float(f32.eps) if low32 else 1e-9
        if abs(ratio - round(ratio)) > tol * max(1.0, ratio):
            _fail(
                "horizon",
                self.horizon,
                f"a whole number of control periods dt={self.dt!r} (horizon/dt = {ratio:.10g}, to within {tol:.2g})",
            )
        if low32:
            s(self, "dt", self.horizon / round(ratio))
        for name in ("Kp", "Kd"):
            K = _array(name, getattr(self, name), (d, d), scalar_eye=True)
            # A human's stiffness and damping are passive: their symmetric parts are PSD.
            if np.linalg.eigvalsh(0.5 * (K + K.T)).min() < -1e-12 * max(1.0, np.abs(K).max()):
                _fail(name, getattr(self, name), "a stiffness/damping whose symmetric part is positive semidefinite")
            s(self, name, K)
        for U, V, w0 in (("U1", "V1", "w0"), ("U2", "V2", "w1_0")):
            u = _asarray(U, getattr(self, U), "a scalar or a square matrix")
            k = d if u.ndim == 0 else (u.shape[0] if u.ndim == 2 else -1)
            if k < 1 or (u.ndim == 2 and u.shape[1] != k):
                _fail(U, getattr(self, U), "a scalar or a square matrix")
            s(self, U, _array(U, getattr(self, U), (k, k), scalar_eye=True))
            s(self, V, _array(V, getattr(self, V), (d, k), scalar_eye=True))
            if getattr(self, w0) is not None:
                s(self, w0, _array(w0, getattr(self, w0), (k,)))
            s(self, "k1" if U == "U1" else "k2", k)
        s(self, "x_start", _array("x_start", self.x_start, (d,)))
        s(self, "x_target", _array("x_target", self.x_target, (d,)))
        # w0=None (w1_0=None) promises a reference that starts at the object, V w0 = x_start - x_target:
        # a V that cannot reach that offset (V1 = 0, or a rank-deficient V) would break it silently.
        dx = self.x_start - self.x_target
        for V, w0, who in (("V1", "w0", "human's"), ("V2", "w1_0", "robots'")):
            Vm = getattr(self, V)
            if getattr(self, w0) is None and np.any(dx != 0):
                miss = np.abs(Vm @ (np.linalg.pinv(Vm) @ dx) - dx).max()
                if not miss <= 1e-9 * max(1.0, float(np.abs(dx).max())):
                    _fail(
                        V,
                        Vm.tolist(),
                        f"a map that can start the {who} reference at the object ({V} {w0} = x_start - x_target = "
                        f"{dx.tolist()} has no solution); pass {w0} explicitly to start it elsewhere",
                    )
        if not isinstance(self.coupling, str):
            _fail("coupling", self.coupling, "a string", TypeError)
        if self.coupling not in ("physical", "printed"):
            _fail("coupling", self.coupling, "'physical' or 'printed'")
        if self.coupling == "printed" and self.k1 != self.k2:
            _fail("coupling", self.coupling, "'physical' when the two references differ in dimension")
        if not isinstance(self.cost, str):
            _fail("cost", self.cost, "a string", TypeError)
        if self.cost not in ("team", "individual"):
            _fail("cost", self.cost, "'team' or 'individual'")
        for name in ("q_pos", "q_vel"):
            raw = getattr(self, name)
            if self.cost == "team" and np.ndim(_asarray(name, raw, "a scalar weight >= 0")) != 0:
                _fail(name, raw, "a scalar (per-robot weights need cost='individual')")
            # A team weight is one number: checked as one, never spread over n_robots entries (an
            # n_robots = 10**9 parameter set must cost nothing until a size check refuses it).
            arr = _array(name, raw, (n,) if self.cost == "individual" else (1,))
            if np.any(arr < 0):
                _fail(name, raw, "weights >= 0")
            s(self, name, float(arr[0]) if self.cost == "team" else arr)
        if self.R is not None:
            if np.ndim(_asarray("R", self.R, f"{n} weights, one per robot")) == 1 and np.size(self.R) != n:
                _fail("R", self.R, f"{n} weights, one per robot (n_robots={n})")
            R = _array("R", self.R, (n,))
            if np.any(R <= 0):
                _fail("R", self.R, "every R_i > 0")
            s(self, "R", R)
        n_y = 2 * d + self.k2
        std = _array("obs_noise_std", self.obs_noise_std, (n_y,))
        if np.any(std < 0):
            _fail("obs_noise_std", self.obs_noise_std, "standard deviations >= 0")
        s(self, "obs_noise_std", std)
        if self.human_profile is not None and not isinstance(self.human_profile, HumanProfile):
            _fail("human_profile", self.human_profile, "a HumanProfile or None", TypeError)
        if self.randomization is not None and not isinstance(self.randomization, HumanRandomization):
            _fail("randomization", self.randomization, "a HumanRandomization or None", TypeError)

    # ----------------------------------------------------------------------------- derived views
    @property
    def n_steps(self) -> int:
        """Control periods per episode: ``round(horizon / dt)``."""
        return max(1, round(self.horizon / self.dt))

    @property
    def R_resolved(self) -> np.ndarray:
        return self.R if self.R is not None else np.geomspace(0.01, 0.001, self.n_robots)

    @property
    def w0_resolved(self) -> np.ndarray:
        return self.w0 if self.w0 is not None else np.linalg.pinv(self.V1) @ (self.x_start - self.x_target)

    @property
    def w1_0_resolved(self) -> np.ndarray:
        return self.w1_0 if self.w1_0 is not None else np.linalg.pinv(self.V2) @ (self.x_start - self.x_target)

    @property
    def q_pos_per_robot(self) -> np.ndarray:
        return np.broadcast_to(self.q_pos, (self.n_robots,))

    @property
    def q_vel_per_robot(self) -> np.ndarray:
        return np.broadcast_to(self.q_vel, (self.n_robots,))

    @property
    def time_varying(self) -> bool:
        return self.human_profile is not None

    def replace(self, **changes: Any) -> HMRCParams:
        """``dataclasses.replace`` that rejects unknown field names with the list of valid ones."""
        check_field_names(changes)
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict of the init fields (for run configs)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            if not f.init:
                continue
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray):
                v = v.tolist()
            elif dataclasses.is_dataclass(v):
                v = {type(v).__name__: dataclasses.asdict(v)}
            out[f.name] = v
        return out


FIELD_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(HMRCParams) if f.init)


def check_field_names(changes: dict[str, Any]) -> None:
    unknown = sorted(set(changes) - set(FIELD_NAMES))
    if unknown:
        raise TypeError(f"unknown parameter(s) {unknown}: valid names are {list(FIELD_NAMES)}")
