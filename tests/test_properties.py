"""Property-based tests (hypothesis): random parameters either run exactly or are refused naming a
field; random actions are accepted or rejected as documented; the vector env agrees with the
ParallelEnv.

CI-sized by default (seconds). ``HMRC_HYPOTHESIS=large`` runs the large profile (10,000
configurations for the parameter property): ``HMRC_HYPOTHESIS=large PYTHONPATH=$PWD python -m
pytest -q tests/test_properties.py``.
"""

import math
import os
import re
import warnings

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from helpers import batch_start as start  # noqa: E402
from helpers import batch_step as step  # noqa: E402
from hp_oracle import hp_zero_force_cost  # noqa: E402
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from hmrc_env import parallel_env, scenario_names  # noqa: E402
from hmrc_env.batch import Episodes  # noqa: E402
from hmrc_env.model import continuous_system  # noqa: E402
from hmrc_env.params import FIELD_NAMES  # noqa: E402

LARGE = os.environ.get("HMRC_HYPOTHESIS") == "large"
# CI: a fixed set of examples (derandomized), so a run is reproducible; the large profile explores.
settings.register_profile(
    "ci", max_examples=25, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck)
)
LARGE_N = int(os.environ.get("HMRC_HYPOTHESIS_EXAMPLES", "10000"))  # to split a large run into shards
settings.register_profile("large", max_examples=LARGE_N, deadline=None, suppress_health_check=list(HealthCheck))
PROFILE = "large" if LARGE else "ci"
SMALL = settings(
    max_examples=1000 if LARGE else 12, deadline=None, derandomize=not LARGE, suppress_health_check=list(HealthCheck)
)

NAMED = re.compile(r"\b(" + "|".join(map(re.escape, FIELD_NAMES)) + r")\b|HumanProfile\.|HumanRandomization\.")


def log_uniform(lo: float, hi: float):
    return st.floats(math.log10(lo), math.log10(hi)).map(lambda e: 10.0**e)


def signed(lo: float, hi: float):
    return st.tuples(st.sampled_from([-1.0, 1.0]), log_uniform(lo, hi)).map(lambda t: t[0] * t[1])


BAD = st.sampled_from(["", "1", None, [[0.0, 1.0], [1.0]], np.array([-9.1]), float("nan"), -1.0, True, [1, "a"]])
FIELD_VALUES = {
    "m": st.one_of(log_uniform(1e-6, 1e4), BAD),
    "Kp": st.one_of(log_uniform(1e-3, 1e8), st.just(0.0), BAD),
    "Kd": st.one_of(log_uniform(1e-3, 1e6), st.just(0.0), BAD),
    "U1": st.one_of(signed(1e-3, 1e3), BAD),
    "U2": st.one_of(signed(1e-3, 1e3), BAD),
    "V1": st.one_of(signed(1e-45, 1e3), BAD),
    "V2": st.one_of(signed(1e-45, 1e3), BAD),
    "x_start": st.one_of(signed(1e-6, 1e40), BAD),
    "q_pos": st.one_of(log_uniform(1e-3, 1e306), st.just(0.0), BAD),
    "q_vel": st.one_of(log_uniform(1e-3, 1e306), st.just(0.0), BAD),
    "force_limit": st.one_of(log_uniform(1e-40, 1e40), BAD),
    "obs_noise_std": st.one_of(log_uniform(1e-6, 1e40), st.just(0.0), BAD),
    "n_robots": st.one_of(st.integers(1, 5), st.integers(-3, 0), BAD),
    "dt": st.one_of(st.sampled_from([1e-3, 0.01, 0.02, 0.05, 0.1, 0.5]), BAD),
}


@st.composite
def configs(draw):
    scenario = draw(st.sampled_from(scenario_names()))
    fields = draw(st.lists(st.sampled_from(sorted(FIELD_VALUES)), max_size=4, unique=True))
    over = {f: draw(FIELD_VALUES[f]) for f in fields}
    if scenario in ("spatial",) and "x_start" in over and isinstance(over["x_start"], float):
        over["x_start"] = (over["x_start"], 0.0, 0.0)
    dt = over.get("dt", 0.01)
    n_steps = draw(st.integers(1, 40))
    over["horizon"] = n_steps * dt if isinstance(dt, float) and dt > 0 else 0.2
    if scenario == "individual_costs":
        over.pop("q_pos", None)
        over.pop("q_vel", None)
    return scenario, over


def run_or_refuse(scenario, over):
    """One config: refused naming a field, or a whole zero-force episode checked against the exact value."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # growing references warn; they must still be exact
            env = parallel_env(scenario, **over)
    except (ValueError, TypeError) as e:
        assert NAMED.search(str(e)), f"error names no field: {e!r}"
        stiff = "too stiff" in str(e)  # hmrc_env.limits.check_precision
        hypothesis.event(f"refused: {type(e).__name__}" + (" (too stiff for exact float64 costs)" if stiff else ""))
        return "refused"
    obs, _ = env.reset(seed=0)
    p = env.episode_params
    rewards = []
    assert all(np.isfinite(o).all() for o in obs.values())
    z_max = np.abs(env.simulator.z[0]).copy()
    while env.agents:
        obs, rew, _, _, _ = env.step({a: np.zeros(p.dim, np.float32) for a in env.agents})
        assert all(np.isfinite(o).all() for o in obs.values()), "observation left float32"
        rewards.append([rew[a] for a in rew])
        z_max = np.maximum(z_max, np.abs(env.simulator.z[0]))
    r = np.array(rewards)
    assert np.all(r <= 0.0), f"positive reward {r.max()}"
    # The closed forms hold for a constant human (a time-varying one is checked in test_model/test_env).
    team = r[:, 0].sum() if p.cost == "team" and not p.time_varying else None
    if team is not None:
        J = -team
        # Rounding of a quadratic form: eps (sum_i sqrt(Q_ii) |z_i|)^2 per unit time (a cost that is
        # small by cancellation, e.g. x - w1 = 0 at the start, is only that exact).
        Qz = continuous_system(p).Q_z
        floor = 16 * np.finfo(float).eps * p.horizon * float(np.sqrt(np.diag(Qz)) @ z_max) ** 2
        ref = hp_zero_force_cost(p)
        assert J == pytest.approx(ref, rel=1e-9, abs=floor), f"return {J!r}, exact {ref!r} (floor {floor:.3g})"
        hypothesis.event("ran: return checked against the high-precision Lyapunov value")
    hypothesis.event("ran")
    return "ran"


@settings.get_profile(PROFILE)
@given(configs())
def test_random_parameters_run_exactly_or_are_refused_naming_a_field(cfg):
    run_or_refuse(*cfg)


ACTION_VALUES = st.one_of(
    st.floats(-1e6, 1e6).map(lambda v: np.array([v])),
    st.sampled_from([np.array([np.nan]), np.array([np.inf]), np.array([1.0, 2.0]), np.array(1.0)]),
    st.sampled_from([np.array(["1"]), np.array([True]), np.array([1 + 1j]), "a", None, [0.5]]),
    st.floats(-10, 10).map(lambda v: np.array([v], np.float32)),
    st.integers(-200, 200).map(lambda v: np.array([v])),
)


def documented_ok(actions, agents):
    """The env's documented contract for one actions dict (a real numeric array of shape (dim,),
    finite, for exactly the live agents)."""
    if set(actions) != set(agents):
        return False
    for v in actions.values():
        a = np.asarray(v) if not isinstance(v, str) else np.array(v)
        if a.dtype.kind not in "iuf" or a.shape != (1,) or not np.isfinite(a.astype(float)).all():
            return False
    return True


@SMALL
@given(st.dictionaries(st.sampled_from(["robot_0", "robot_1", "robot_2", 0]), ACTION_VALUES, max_size=3))
def test_random_action_dicts_are_accepted_or_rejected_as_documented(actions):
    env = parallel_env("paper", horizon=0.05)
    env.reset(seed=0)
    if documented_ok(actions, env.agents):
        _, rew, _, _, infos = env.step(actions)
        for a in env.possible_agents:
            f = float(np.asarray(actions[a]).ravel()[0])
            assert infos[a]["force_clipped"] == (abs(f) > env.params.force_limit)
            assert rew[a] <= 0.0
    else:
        with pytest.raises(ValueError, match=r"action|agent"):
            env.step(actions)


@SMALL
@given(
    st.sampled_from(["paper", "randomized_human", "noisy", "adaptive_human", "spatial", "many_robots"]),
    log_uniform(0.01, 10.0),
    log_uniform(100.0, 1e5),
    st.sampled_from([0.005, 0.01, 0.05]),
    st.integers(0, 2**32),
)
def test_batched_core_agrees_with_the_parallel_env(scenario, m, Kp, dt, seed):
    B, horizon = 2, 8 * dt
    try:
        venv = Episodes(B, scenario, m=m, Kp=Kp, dt=dt, horizon=horizon)
    except ValueError as e:  # e.g. too stiff for exact costs: then the ParallelEnv refuses it too
        assert NAMED.search(str(e)), f"error names no field: {e!r}"
        with pytest.raises(ValueError):
            parallel_env(scenario, m=m, Kp=Kp, dt=dt, horizon=horizon)
        hypothesis.event("refused by both")
        return
    envs = [parallel_env(scenario, m=m, Kp=Kp, dt=dt, horizon=horizon) for _ in range(B)]
    N, d = venv.params.n_robots, venv.params.dim
    obs_v = start(venv, seed)
    obs_p = [e.reset(seed=seed + b)[0] for b, e in enumerate(envs)]
    rng = np.random.default_rng(seed)
    for _ in range(8):
        for b in range(B):
            np.testing.assert_allclose(obs_v[b], obs_p[b]["robot_0"], rtol=1e-6, atol=1e-9)
        u = rng.uniform(-5, 5, (B, N, d))
        obs_v, rew_v, _, _ = step(venv, u)
        for b, e in enumerate(envs):
            obs_p[b], rew, _, _, _ = e.step({f"robot_{i}": u[b, i] for i in range(N)})
            np.testing.assert_allclose(rew_v[b], [rew[f"robot_{i}"] for i in range(N)], rtol=1e-8, atol=1e-300)
