"""The env options (hmrc_env.options) in every view: reset infos, max_cycles, per-agent infos, J/J*, normalize."""

import re

import gymnasium
import numpy as np
import pytest
from pettingzoo.test import max_cycles_test, parallel_api_test

from hmrc_env import hmrc_v0, parallel_env, scenario_names
from hmrc_env.agent_obs import AGENT_OBS
from hmrc_env.batch import Episodes
from hmrc_env.gym_env import HMRCJointEnv
from hmrc_env.model import initial_state
from hmrc_env.optimum import reference
from hmrc_env.options import INFOS
from hmrc_env.sim import OBSERVATIONS


def _zero(env):
    return {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}


@pytest.mark.parametrize("info", INFOS)
@pytest.mark.parametrize("scenario", scenario_names())
def test_reset_infos_have_the_keys_types_and_shapes_of_step_infos(scenario, info):
    e = parallel_env(scenario, max_cycles=3, info=info)
    _, reset_infos = e.reset(seed=0)
    _, _, _, _, step_infos = e.step(_zero(e))
    assert reset_infos.keys() == step_infos.keys() == set(e.possible_agents)
    for a in e.possible_agents:
        r, s = reset_infos[a], step_infos[a]
        assert list(r) == list(s)  # the same keys in the same order
        for k in r:
            assert type(r[k]) is type(s[k]), k
            assert np.shape(r[k]) == np.shape(s[k]), k
            assert np.asarray(r[k]).dtype == np.asarray(s[k]).dtype, k


def test_each_agent_info_holds_its_own_arrays():
    e = parallel_env("spatial", n_robots=3)
    for infos in (e.reset(seed=0)[1], e.step(_zero(e))[4]):
        arrays = [v for info in infos.values() for v in info.values() if isinstance(v, np.ndarray)]
        assert len({id(v) for v in arrays}) == len(arrays)
        assert not any(np.shares_memory(u, v) for i, u in enumerate(arrays) for v in arrays[i + 1 :])


@pytest.mark.parametrize(
    ("scenario", "kwargs"),
    [
        ("paper", {}),
        ("individual_costs", {}),
        ("randomized_human", {"optimum_info": True}),
        ("spatial", {"normalize": True}),
    ],
)
def test_info_episode_keeps_the_episode_figures_and_the_physics(scenario, kwargs):
    full = parallel_env(scenario, max_cycles=12, **kwargs)
    lean = parallel_env(scenario, max_cycles=12, info="episode", **kwargs)
    keys = ["J", "J_star", "J_ratio"] if full.optimum_info else ["J"]
    rng = np.random.default_rng(1)
    bound = float(full.action_space("robot_0").high[0])
    steps = [full.reset(seed=4)]
    lean_steps = [lean.reset(seed=4)]
    while full.agents:
        # Up to 1.5 times the bound: some forces are clipped.
        act = {a: rng.uniform(-1.5, 1.5, full.action_space(a).shape).astype(np.float32) * bound for a in full.agents}
        steps.append(full.step(act))
        lean_steps.append(lean.step(act))
    assert not lean.agents and any(i["force_clipped"] for i in steps[-1][-1].values())
    for out, lean_out in zip(steps, lean_steps, strict=True):
        *rest, infos = out
        *lean_rest, lean_infos = lean_out
        for a in full.possible_agents:
            assert np.array_equal(rest[0][a], lean_rest[0][a])  # observations
            assert [d[a] for d in rest[1:]] == [d[a] for d in lean_rest[1:]]  # rewards, terminations, truncations
            assert lean_infos[a] == {k: infos[a][k] for k in keys}
        assert len({id(i) for i in lean_infos.values()}) == len(lean_infos)  # a dict of its own per agent
    parallel_api_test(parallel_env(scenario, max_cycles=12, info="episode", **kwargs), num_cycles=20)


@pytest.mark.parametrize(
    "make",
    [
        parallel_env,
        hmrc_v0.raw_env,
        lambda **kw: gymnasium.make("hmrc/HMRC-v0", **kw),
        lambda **kw: gymnasium.make_vec("hmrc/HMRC-v0", num_envs=2, **kw),
    ],
    ids=["parallel_env", "raw_env", "make", "make_vec"],
)
def test_every_view_checks_the_options_alike(make):
    for error, option, bad in [
        (ValueError, "info", "none"),
        (TypeError, "info", None),
        (TypeError, "info", ["episode"]),
        (ValueError, "observation", "pixels"),
        (TypeError, "observation", 3),
        (ValueError, "agent_obs", "mine"),
        (TypeError, "agent_obs", True),
    ]:
        valid = {"info": INFOS, "observation": OBSERVATIONS, "agent_obs": AGENT_OBS}[option]
        with pytest.raises(error, match=re.escape(f"{option}={bad!r} is invalid: expected one of {valid}")):
            make(**{option: bad})
    with pytest.raises(TypeError, match=re.escape("normalize='yes' is invalid: expected True or False")):
        make(normalize="yes")
    with pytest.raises(ValueError, match=re.escape("force_scale=2.0 is only meaningful with normalize=True")):
        make(force_scale=2.0)


def test_the_batched_simulator_checks_the_observation_alike():
    with pytest.raises(TypeError, match=re.escape(f"observation=3 is invalid: expected one of {OBSERVATIONS}")):
        Episodes(2, "paper", observation=3)
    with pytest.raises(ValueError, match=re.escape(f"observation='pixels' is invalid: expected one of {OBSERVATIONS}")):
        Episodes(2, "paper", observation="pixels")


def test_info_level_reaches_every_view():
    aec = hmrc_v0.env(max_cycles=2, info="episode")
    aec.reset(seed=0)
    info = aec.infos["robot_0"]
    assert sorted(info) == ["J", "J_ratio", "J_star"] and info["J"] == info["J_ratio"] == 0.0
    assert info["J_star"] == pytest.approx(reference(aec.unwrapped.episode_params).J_star, rel=1e-12)
    joint = HMRCJointEnv("paper", max_cycles=2, info="episode")
    joint.reset(seed=0)
    _, reward, _, _, info = joint.step(np.zeros(joint.action_space.shape, np.float32))
    assert sorted(info) == ["J", "J_ratio", "J_star"] and info["J"] == pytest.approx(-reward, rel=1e-15)


def test_max_cycles():
    max_cycles_test(hmrc_v0)
    e = parallel_env("paper", max_cycles=7, dt=0.02)
    assert e.params.n_steps == e.max_cycles == 7 and e.params.horizon == pytest.approx(0.14)
    with pytest.raises(ValueError, match=r"max_cycles=5 and horizon=1\.0 both given"):
        parallel_env("paper", max_cycles=5, horizon=1.0)
    for bad in (0, 2.5, True):
        with pytest.raises(ValueError, match=f"max_cycles={bad!r}"):
            hmrc_v0.env(max_cycles=bad)


@pytest.mark.parametrize("scenario", ["paper", "individual_costs", "randomized_human"])
def test_final_info_is_the_episode_cost_and_its_optimum(scenario):
    e = parallel_env(scenario, max_cycles=50, optimum_info=True)
    e.reset(seed=3)
    ref = reference(e.episode_params)
    total = 0.0
    while e.agents:
        _, rew, _, trunc, infos = e.step({a: np.full(e.action_space(a).shape, 1.5, np.float32) for a in e.agents})
        total -= rew["robot_0"] if e.params.cost == "team" else sum(rew.values())
    for info in infos.values():
        assert info["J"] == pytest.approx(total, rel=1e-12)
        assert info["J_star"] == pytest.approx(ref.J_star, rel=1e-12)
        assert info["J_ratio"] == pytest.approx(total / ref.J_star, rel=1e-12)
    assert all(trunc.values())


def _run_to_truncation(e, seed):
    e.reset(seed=seed)
    while e.agents:
        _, _, _, _, infos = e.step(_zero(e))
    return infos


def test_optimum_info_is_optional_and_solved_once_per_system(monkeypatch):
    calls = []
    import hmrc_env.optimum

    real = hmrc_env.optimum.reference
    monkeypatch.setattr(hmrc_env.optimum, "reference", lambda *a, **k: calls.append(1) or real(*a, **k))
    e = parallel_env("paper", max_cycles=2)
    assert e.optimum_info  # the default on a fixed system
    for seed in range(3):
        assert np.isfinite(_run_to_truncation(e, seed)["robot_0"]["J_ratio"])
    assert not parallel_env("paper", horizon=1e4).optimum_info  # 10^6 steps: too long to solve by default
    assert len(calls) == 1  # a fixed system: one solve for every episode
    r = parallel_env("randomized_human", max_cycles=2, optimum_info=True)
    _run_to_truncation(r, 0), _run_to_truncation(r, 1)
    assert len(calls) == 3  # one per drawn human
    default = parallel_env("randomized_human", max_cycles=2)  # a new human each episode: off by default
    infos = _run_to_truncation(default, 0)
    assert "J" in infos["robot_0"] and "J_star" not in infos["robot_0"] and len(calls) == 3
    with pytest.raises(TypeError, match="optimum_info"):
        parallel_env("paper", optimum_info="yes")


def test_normalize_keeps_the_physics_in_other_units():
    si, nz = parallel_env("paper", max_cycles=40), parallel_env("paper", max_cycles=40, normalize=True)
    s = nz.scaling
    assert nz.action_space("robot_0").high[0] == 1.0
    R = nz.params.R_resolved
    np.testing.assert_allclose(R * s.force**2, R.min() * 10.0**2)  # equal force cost per action unit
    o_si, _ = si.reset(seed=0)
    o_nz, _ = nz.reset(seed=0)
    np.testing.assert_allclose(o_nz["robot_0"], o_si["robot_0"] / s.obs, rtol=1e-6, atol=1e-9)  # xdot starts at 0
    assert np.abs(o_nz["robot_0"]).max() == pytest.approx(1.0)  # the start distance is the unit
    rng = np.random.default_rng(0)
    for _ in range(40):
        a = {ag: rng.uniform(-1.2, 1.2, 1).astype(np.float32) for ag in nz.agents}
        o_nz, r_nz, _, _, i_nz = nz.step(a)
        f = {ag: s.force[i] * np.clip(v.astype(float), -1, 1) for i, (ag, v) in enumerate(a.items())}
        o_si, r_si, _, _, i_si = si.step(f)
        np.testing.assert_allclose(o_nz["robot_0"], o_si["robot_0"] / s.obs, rtol=1e-5, atol=1e-7)
        assert r_nz["robot_0"] == pytest.approx(r_si["robot_0"] / s.cost_unit, rel=1e-9)
        for ag, v in a.items():
            assert i_nz[ag]["force_clipped"] == bool(abs(v[0]) > 1)
            assert i_nz[ag]["cost"] == pytest.approx(i_si[ag]["cost"], rel=1e-9)  # infos stay in SI units
    # mean reward per step = -J/J* on a fixed system
    ret = 0.0
    nz.reset(seed=0)
    while nz.agents:
        _, r, _, _, infos = nz.step(_zero(nz))
        ret += r["robot_0"]
    assert -ret / nz.params.n_steps == pytest.approx(infos["robot_0"]["J_ratio"], rel=1e-9)
    parallel_api_test(parallel_env("spatial", max_cycles=30, normalize=True), num_cycles=40)


def test_normalize_units_are_documented_constants():
    e = parallel_env("spatial", normalize=True, force_scale=5.0, observation="state")
    p = e.params
    x_scale = np.abs(p.x_start - p.x_target).max()
    n = initial_state(p).size
    np.testing.assert_allclose(e.scaling.obs[:n], x_scale)
    np.testing.assert_allclose(e.scaling.obs[n:], 5.0)
    assert e.scaling.cost_unit == pytest.approx(reference(p).J_star / p.n_steps)
    assert HMRCJointEnv("paper", normalize=True).action_space.high.tolist() == [1.0, 1.0]
    with pytest.raises(ValueError, match=r"force_scale=5\.0 is only meaningful with normalize=True"):
        parallel_env("paper", force_scale=5.0)
    with pytest.raises(ValueError, match="force_scale=-1"):
        parallel_env("paper", normalize=True, force_scale=-1)
    with pytest.raises(TypeError, match="normalize=1"):
        parallel_env("paper", normalize=1)


def test_observations_are_one_new_read_only_array_per_call_shared_by_the_agents():
    e = parallel_env("paper", max_cycles=3)
    seen = []
    for obs in (e.reset(seed=0)[0], e.step(_zero(e))[0], e.step(_zero(e))[0]):
        (o,) = {id(v): v for v in obs.values()}.values()  # every agent holds the same array
        assert not o.flags.writeable
        with pytest.raises(ValueError, match="read-only"):
            o[0] = 1.0
        seen.append(o)
    assert not any(np.shares_memory(u, v) for i, u in enumerate(seen) for v in seen[i + 1 :])
    assert seen[1][3] == 0.0 and not np.array_equal(seen[1], seen[2])  # a new array each step


def test_joint_action_from_any_real_layout_is_the_checked_conversion():
    # The one-go path joins the arrays' bytes: byte order, integer dtypes, mixed dtypes and strided
    # arrays (which export no bytes) must give what the per-robot loop gives, bit for bit.
    env = parallel_env("spatial")  # dim 3
    env.reset(seed=0)
    base = np.array([0.1, -2.5, 7.0])
    layouts = {
        "float32": lambda i: (base * (i + 1)).astype(np.float32),
        "big-endian": lambda i: (base * (i + 1)).astype(">f8"),
        "int": lambda i: np.array([1, -2, 3 + i]),
        "mixed": lambda i: (base * (i + 1)).astype(np.float32 if i else np.float64),
        "strided": lambda i: np.repeat(base * (i + 1), 2)[::2],
    }
    for name, make in layouts.items():
        actions = {a: make(i) for i, a in enumerate(env.agents)}
        expected = env._joint_action_checked(actions)
        np.testing.assert_array_equal(env._joint_action(actions), expected, err_msg=name)
        assert np.array_equal(expected, np.concatenate([np.asarray(v, np.float64) for v in actions.values()]))
    for bad, match in [(np.zeros((3, 1)), r"shape \(3, 1\)"), (np.zeros((1, 3)), r"shape \(1, 3\)")]:
        with pytest.raises(ValueError, match=match):
            env._joint_action({"robot_0": np.zeros(3), "robot_1": bad})


def test_joint_action_fast_path_and_checked_path_agree():
    # NumPy arrays take the one-go conversion, lists the per-robot loop: the same forces either way.
    a, b = parallel_env("many_robots", n_robots=5, max_cycles=4), parallel_env("many_robots", n_robots=5, max_cycles=4)
    a.reset(seed=1), b.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(3):
        f = {r: rng.uniform(-20, 20, 1) for r in a.agents}
        oa, ra, *_ = a.step({r: v.astype(np.float32) for r, v in f.items()})
        ob, rb, *_ = b.step({r: v.astype(np.float32).tolist() for r, v in f.items()})
        assert ra == rb and all(np.array_equal(oa[r], ob[r]) for r in oa)
    a.reset(seed=1)
    bad = {r: np.zeros(1, np.float32) for r in a.agents}
    for value, match in [
        (np.array([np.nan], np.float32), r"action of robot_3 is not finite"),
        (np.zeros(2, np.float32), r"action of robot_3: shape \(2,\) is invalid"),
        (np.array([True]), r"action of robot_3: .* is not a real numeric array"),
    ]:
        with pytest.raises(ValueError, match=match):
            a.step({**bad, "robot_3": value})


@pytest.mark.parametrize(
    ("scenario", "kwargs"),
    [
        ("paper", {}),
        ("paper", {"normalize": True}),
        ("many_robots", {"n_robots": 4}),
        ("spatial", {"normalize": True}),
        ("noisy", {"observation": "state"}),
    ],
)
def test_agent_obs_own_is_each_robots_view_of_the_same_episode(scenario, kwargs):
    """Robot i's own view: the common vector with its forces reordered (own first, then cyclic) and
    its one-hot id; the physics (rewards, infos, states) bit for bit the common env's."""
    common = parallel_env(scenario, max_cycles=4, **kwargs)
    own = parallel_env(scenario, max_cycles=4, agent_obs="own", **kwargs)
    parallel_api_test(parallel_env(scenario, max_cycles=4, agent_obs="own", **kwargs), num_cycles=6)
    N, d = common.params.n_robots, common.params.dim
    n_c = common.observation_space("robot_0").shape[0]
    n_head = n_c - N * d
    assert own.observation_space("robot_0").shape == (n_c + N,)
    oc, _ = common.reset(seed=5)
    oo, _ = own.reset(seed=5)
    rng = np.random.default_rng(1)
    for _ in range(4):
        for i, a in enumerate(common.possible_agents):
            c, o = oc[a], oo[a]
            assert o.dtype == np.float32 and not o.flags.writeable
            np.testing.assert_array_equal(o[:n_head], c[:n_head])
            for j in range(N):  # slot j holds robot (i + j) mod N's force
                r = (i + j) % N
                np.testing.assert_array_equal(
                    o[n_head + j * d : n_head + (j + 1) * d], c[n_head + r * d : n_head + (r + 1) * d]
                )
            np.testing.assert_array_equal(o[n_c:], np.eye(N)[i])
        act = {a: rng.uniform(-1, 1, d).astype(np.float32) for a in common.possible_agents}
        oc, rc, _, tc, ic = common.step(act)
        oo, ro, _, to, io = own.step(act)
        assert rc == ro and tc == to and common.state().tobytes() == own.state().tobytes()
        assert [i["J"] for i in ic.values()] == [i["J"] for i in io.values()]
    # the robots' views differ once their forces do
    assert not np.array_equal(oo["robot_0"], oo["robot_1"])


def test_agent_obs_reaches_the_batched_views():
    from hmrc_env.integrations.gym_vector import HMRCGymVectorEnv

    vec = HMRCGymVectorEnv(2, "many_robots", n_robots=3, max_cycles=3, agent_obs="own", normalize=True)
    obs, _ = vec.reset(seed=2)
    refs = [parallel_env("many_robots", n_robots=3, max_cycles=3, agent_obs="own", normalize=True) for _ in range(2)]
    for b, ref in enumerate(refs):
        o, _ = ref.reset(seed=2 + b)
        np.testing.assert_array_equal(obs[b], np.concatenate([o[a] for a in ref.possible_agents]))
    assert vec.single_observation_space.shape == (3 * (3 + 3 + 3),)  # N (n_y + N dim + N)


@pytest.mark.parametrize(("unit", "per_jstar"), [("episode", 1.0), (0.04, 0.04), (2, 2.0)])
def test_reward_unit_episode_or_a_multiple_of_j_star_makes_the_return_minus_j_over_that(unit, per_jstar):
    step = parallel_env("paper", max_cycles=50, normalize=True)
    episode = parallel_env("paper", max_cycles=50, normalize=True, reward_unit=unit)
    assert episode.scaling.cost_unit == pytest.approx(step.scaling.cost_unit * 50 * per_jstar, rel=1e-15)
    step.reset(seed=0)
    episode.reset(seed=0)
    rng = np.random.default_rng(0)
    total = 0.0
    while episode.agents:
        act = {a: rng.uniform(-1, 1, 1).astype(np.float32) for a in episode.agents}
        _, r1, *_ = step.step(act)
        _, r2, _, _, info = episode.step(act)
        assert r2["robot_0"] == pytest.approx(r1["robot_0"] / (50 * per_jstar), rel=1e-14)
        total += r2["robot_0"]
    assert total * per_jstar == pytest.approx(-info["robot_0"]["J_ratio"], rel=1e-12)


@pytest.mark.parametrize(
    ("unit", "error"),
    [(0, ValueError), (-0.5, ValueError), (float("nan"), ValueError), (True, TypeError), (None, TypeError)],
)
def test_a_reward_unit_that_is_not_a_name_or_a_positive_number_is_refused(unit, error):
    with pytest.raises(
        error, match=re.escape(f"reward_unit={unit!r} is invalid: expected one of ('step', 'episode') or a number > 0")
    ):
        parallel_env("paper", normalize=True, reward_unit=unit)


def test_reward_unit_names_are_checked():
    with pytest.raises(ValueError, match=re.escape("reward_unit='episode' is only meaningful with normalize=True")):
        parallel_env("paper", reward_unit="episode")
    with pytest.raises(
        ValueError, match=re.escape("reward_unit='run' is invalid: expected one of ('step', 'episode')")
    ):
        parallel_env("paper", normalize=True, reward_unit="run")
