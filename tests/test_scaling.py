"""The learner-friendly units (hmrc_env.scaling), by their defining properties: the normalised env is
the SI env in other units, every robot's action unit costs the same, the optimum is never clipped."""

import numpy as np
import pytest

from agents.base import EnvConfig
from agents.optimum import OptimumAgent
from hmrc_env import parallel_env, scenario_names
from hmrc_env.integrations.gym_vector import HMRCGymVectorEnv
from hmrc_env.scaling import FORCE_UNIT, Scaling, default_force_scale


def _zero(env):
    return {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}


@pytest.mark.parametrize("scenario", ["paper", "many_robots", "spatial", "individual_costs"])
def test_normalised_env_is_the_si_env_in_the_documented_units(scenario):
    si, nz = parallel_env(scenario, max_cycles=30), parallel_env(scenario, max_cycles=30, normalize=True)
    s, d = nz.scaling, nz.params.dim
    o_si, _ = si.reset(seed=1)
    o_nz, _ = nz.reset(seed=1)
    rng = np.random.default_rng(0)
    while nz.agents:
        a = {ag: rng.uniform(-1.3, 1.3, d).astype(np.float32) for ag in nz.agents}
        f = {ag: s.force[i * d : (i + 1) * d] * np.clip(a[ag], -1, 1) for i, ag in enumerate(nz.agents)}
        o_nz, r_nz, _, _, i_nz = nz.step(a)
        o_si, r_si, _, _, i_si = si.step(f)
        for ag in si.possible_agents:
            np.testing.assert_allclose(o_nz[ag], o_si[ag] / s.obs, rtol=1e-5, atol=1e-7)
            assert r_nz[ag] == pytest.approx(r_si[ag] / s.cost_unit, rel=1e-9)
            assert i_nz[ag]["force_clipped"] == bool(np.abs(a[ag]).max() > 1)
            assert i_nz[ag]["cost"] == pytest.approx(i_si[ag]["cost"], rel=1e-9)  # infos stay in SI units
        np.testing.assert_allclose(nz.state(), si.state() / s.state, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("obs_unit", ["start", "rms"])
def test_the_normalised_state_is_in_the_units_of_the_normalised_full_state_observation(obs_unit):
    """``state()`` under ``normalize`` is ``[z, u_prev]`` in the observation's units: the
    observation of kind ``"state"`` (z, then every robot's previous force) equals it, and it is O(1)
    where the SI state's forces are 40 times its positions."""
    kw = {"normalize": True, "force_scale": "team_split", "obs_unit": obs_unit}
    env, full = parallel_env("paper", **kw), parallel_env("paper", observation="state", **kw)
    si = parallel_env("paper")
    env.reset(seed=0), full.reset(seed=0), si.reset(seed=0)
    agent = OptimumAgent()
    agent.reset(0, EnvConfig.from_env(si), si)
    obs, peak_si, peak = si.reset(seed=0)[0], 0.0, 0.0
    for _ in range(60):
        f = agent.act(obs)
        a = {ag: f[ag] / env.scaling.force[i] for i, ag in enumerate(env.possible_agents)}
        obs = si.step(f)[0]
        env.step(a)
        o = full.step(a)[0]
        np.testing.assert_allclose(env.state(), o["robot_0"], rtol=1e-6, atol=1e-7)
        peak_si, peak = max(peak_si, np.abs(si.state()).max()), max(peak, np.abs(env.state()).max())
    assert peak_si > 5.0 and peak < 5.0, (peak_si, peak)


def test_every_robots_action_unit_costs_the_same():
    e = parallel_env("many_robots", max_cycles=2, normalize=True)  # R_i from 0.01 to 0.001
    e.reset(seed=0)
    _, _, _, _, infos = e.step({a: np.ones(1, np.float32) for a in e.agents})
    cost_force = np.array([infos[a]["cost_force"] for a in e.possible_agents])  # int R_i |f_i|^2 dt, SI
    np.testing.assert_allclose(cost_force, cost_force[0], rtol=1e-9)
    R = e.params.R_resolved
    np.testing.assert_allclose(cost_force, R.min() * FORCE_UNIT**2 * e.params.dt, rtol=1e-9)
    assert e.scaling.force.max() == pytest.approx(FORCE_UNIT)  # the cheapest robot's unit is FORCE_UNIT


@pytest.mark.parametrize("scenario", [s for s in scenario_names() if s != "noisy"])
def test_default_scales_never_clip_the_optimum(scenario):
    """The optimum's peak force of each robot, in its action units, stays below 1 (``randomized_human``:
    the nominal human; ``noisy`` is excluded: its 3 N force limit binds the optimum by design)."""
    kw = {"randomization": None} if scenario == "randomized_human" else {}
    env = parallel_env(scenario, **kw)
    obs, _ = env.reset(seed=0)
    agent = OptimumAgent()
    agent.reset(0, EnvConfig.from_env(env), env)
    scale = Scaling.of(env.params, "output").force.reshape(env.params.n_robots, -1)
    peak = np.zeros_like(scale)
    while env.agents:
        act = agent.act(obs)
        peak = np.maximum(peak, np.abs(np.stack([act[a] for a in env.possible_agents])) / scale)
        obs, *_ = env.step(act)
    assert peak.max() < 1.0, peak
    assert peak.max() > 0.1, peak  # and the unit is not far larger than what the optimum uses


def test_force_scale_number_or_one_per_robot():
    one = parallel_env("spatial", normalize=True, force_scale=5.0)
    np.testing.assert_array_equal(one.scaling.force, 5.0)
    np.testing.assert_array_equal(one.scaling.obs[-6:], 5.0)
    per = parallel_env("spatial", normalize=True, force_scale=(2.0, 8.0))
    np.testing.assert_array_equal(per.scaling.force, [2, 2, 2, 8, 8, 8])
    np.testing.assert_array_equal(per.scaling.obs[-6:], [2, 2, 2, 8, 8, 8])
    default = parallel_env("paper", normalize=True).scaling.force
    np.testing.assert_allclose(default, default_force_scale(parallel_env("paper").params))
    np.testing.assert_allclose(default, [10 * np.sqrt(0.1), 10.0])
    assert not default.flags.writeable
    for bad in (-1.0, 0, np.inf, np.nan, True, "10", (1.0,), (1.0, 2.0, 3.0), (1.0, -2.0), (True, 1.0)):
        with pytest.raises(ValueError, match=r"force_scale=.* is invalid: expected a positive finite number"):
            parallel_env("paper", normalize=True, force_scale=bad)


def test_forces_of_a_batch_are_the_forces_of_each_row():
    s = parallel_env("many_robots", normalize=True).scaling
    a = np.random.default_rng(0).uniform(-1.5, 1.5, (5, s.force.size))
    f, beyond = s.forces(a)
    for b in range(5):
        fb, bb = s.forces(a[b])
        np.testing.assert_array_equal(f[b], fb)
        np.testing.assert_array_equal(beyond[b], bb)
    np.testing.assert_array_equal(beyond, np.abs(a) > 1)
    np.testing.assert_allclose(f, s.force * np.clip(a, -1, 1))


def test_vector_env_uses_the_same_units():
    vec = HMRCGymVectorEnv(2, "paper", max_cycles=10, normalize=True)
    par = parallel_env("paper", max_cycles=10, normalize=True)
    o_vec, _ = vec.reset(seed=3)
    o_par, _ = par.reset(seed=3)
    np.testing.assert_allclose(o_vec[0], o_par["robot_0"], rtol=1e-6, atol=1e-9)
    a = np.array([[0.5, -1.4], [0.0, 0.0]], np.float32)
    o_vec, r_vec, *_ = vec.step(a)
    o_par, r_par, *_ = par.step({"robot_0": a[0, :1], "robot_1": a[0, 1:]})
    np.testing.assert_allclose(o_vec[0], o_par["robot_0"], rtol=1e-6, atol=1e-9)
    assert r_vec[0] == pytest.approx(r_par["robot_0"], rel=1e-9)


@pytest.mark.parametrize("scenario", ["paper", "spatial", "adaptive_human"])
def test_rms_observation_unit_gives_unit_rms_along_the_zero_force_episode(scenario):
    """``obs_unit="rms"``: every moving entry of y has RMS exactly 1 along the nominal zero-force
    episode (its defining property); the physics and the rewards are those of the default unit."""
    env = parallel_env(scenario, normalize=True, obs_unit="rms")
    ref = parallel_env(scenario, normalize=True)
    p = env.params
    n_y = env.simulator.n_obs - p.n_robots * p.dim
    obs, _ = env.reset(seed=0)
    ref.reset(seed=0)
    ys = []
    while env.agents:
        ys.append(obs["robot_0"][:n_y].astype(float))
        zero = {a: np.zeros(p.dim, np.float32) for a in env.agents}
        obs, rewards, *_ = env.step(zero)
        assert rewards == ref.step(zero)[1]
    rms = np.sqrt(np.mean(np.square(ys), axis=0))
    moving = np.asarray(env.scaling.obs[:n_y]) != np.asarray(ref.scaling.obs[:n_y])
    assert moving.any()
    np.testing.assert_allclose(rms[moving], 1.0, rtol=1e-5)  # float32 observations


def test_obs_unit_needs_normalize_and_a_known_name():
    with pytest.raises(ValueError, match="obs_unit='rms' is only meaningful with normalize=True"):
        parallel_env("paper", obs_unit="rms")
    with pytest.raises(ValueError, match=r"obs_unit='median' is invalid: expected one of \('start', 'rms'\)"):
        parallel_env("paper", normalize=True, obs_unit="median")
