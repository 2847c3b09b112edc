"""The ParallelEnv against PettingZoo's and Gymnasium's checkers, and by its defining properties."""

import gymnasium
import numpy as np
import pettingzoo
import pytest
import scipy.linalg
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, render_test

import hmrc_env
from hmrc_env import hmrc_v0, parallel_env
from hmrc_env.gym_env import HMRCJointEnv
from hmrc_env.model import initial_state


def test_parallel_api():
    parallel_api_test(parallel_env("paper", horizon=0.5), num_cycles=100)
    parallel_api_test(parallel_env("spatial", horizon=0.3, n_robots=3), num_cycles=40)


def test_parallel_seed():
    parallel_seed_test(lambda: parallel_env("randomized_human", horizon=0.5))
    parallel_seed_test(lambda: parallel_env("noisy", horizon=0.5))


def test_aec_api():
    api_test(hmrc_v0.env("paper", horizon=0.3), num_cycles=40)
    api_test(hmrc_v0.raw_env("individual_costs", horizon=0.3), num_cycles=40)


def test_render():
    pytest.importorskip("pygame")  # the render extra; without it, test_check_env_and_render_test_pass_without_pygame
    render_test(lambda render_mode=None: hmrc_v0.env("paper", horizon=0.2, render_mode=render_mode))
    e = parallel_env("spatial", render_mode="rgb_array", horizon=0.2)
    e.reset(seed=0)
    e.step({a: np.ones(3, np.float32) for a in e.agents})
    frame = e.render()
    assert frame.shape == (320, 640, 3) and frame.dtype == np.uint8 and frame.std() > 0
    e.close()


def test_gymnasium_and_sb3_check_env():
    from gymnasium.utils.env_checker import check_env

    check_env(HMRCJointEnv("paper", horizon=0.5), skip_render_check=True)
    # with the render check: through gymnasium.make every declared render mode is made and rendered
    pytest.importorskip("pygame")
    env = gymnasium.make("hmrc/HMRC-v0", horizon=0.2)
    assert env.metadata["render_modes"] == ["human", "rgb_array"]
    check_env(gymnasium.make("hmrc/HMRC-v0", horizon=0.2, render_mode="rgb_array"))
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    sb3_checker.check_env(HMRCJointEnv("randomized_human", horizon=0.5), warn=True)


def test_registration():
    e = pettingzoo.make("parallel", "hmrc/hmrc-v0", scenario="many_robots", n_robots=3)
    assert e.possible_agents == ["robot_0", "robot_1", "robot_2"]
    g = gymnasium.make("hmrc/HMRC-v0", scenario="paper")
    assert g.action_space.shape == (2,)
    assert hmrc_env.parallel_env is hmrc_v0.parallel_env


def _run(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs["robot_0"]]
    for u in actions:
        obs, rew, _, _, _ = env.step({a: u[i] for i, a in enumerate(env.agents)})
        out.append(obs["robot_0"])
        out.append(np.array([rew[a] for a in rew]))
    return out


@pytest.mark.parametrize("scenario", ["randomized_human", "noisy", "adaptive_human"])
def test_seeded_runs_agree_over_a_whole_episode(scenario):
    e1, e2 = parallel_env(scenario, horizon=2.0), parallel_env(scenario, horizon=2.0)
    n = e1.params.n_steps
    acts = np.random.default_rng(3).uniform(-5, 5, (n, 2, 1)).astype(np.float32)
    a, b = _run(e1, 11, acts), _run(e2, 11, acts)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    c = _run(e1, 12, acts)  # another seed, another episode
    if scenario != "adaptive_human":
        assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))
    assert not e1.agents  # the episode ran to its end


LYAPUNOV_CASES = [
    ("paper", {}),
    ("paper", {"dt": 0.001}),
    ("paper", {"dt": 0.05}),
    ("paper_printed", {}),
    ("spatial", {"dt": 0.02}),
    ("many_robots", {}),
    ("many_robots", {"n_robots": 256, "horizon": 2.0}),
    ("individual_costs", {"n_robots": 3}),
    ("randomized_human", {}),
]


@pytest.mark.parametrize(("scenario", "overrides"), LYAPUNOV_CASES)
def test_return_equals_minus_lyapunov_value_for_a_fixed_gain(scenario, overrides):
    """Summed reward = -(z0' P z0 - zN' P zN), P from the discrete Lyapunov equation of the closed loop."""
    env = parallel_env(scenario, observation="state", **overrides)
    env.reset(seed=5)
    p = env.episode_params
    (s,) = env.sampled_systems()
    n, m = s.Bd.shape
    K = np.zeros((m, n))
    d = p.dim
    g = 40.0 / p.n_robots  # a mild team PD on x - V2 w1, shared out: stable, never saturates
    for i in range(p.n_robots):
        K[i * d : (i + 1) * d, d : 2 * d] = g * np.eye(d)
        K[i * d : (i + 1) * d, 2 * d + p.k1 :] = -g * p.V2
        K[i * d : (i + 1) * d, :d] = 0.1 * g * np.eye(d)
    A_cl = s.Ad - s.Bd @ K
    z0 = initial_state(p)
    A_N = np.linalg.matrix_power(A_cl, p.n_steps)
    mats = [s.team_cost_matrices(p)] + (
        [s.robot_cost_matrices(p, i) for i in range(p.n_robots)] if p.cost == "individual" else []
    )
    values = []
    for Qd, Rd, Nd in mats:
        Q_cl = Qd - Nd @ K - K.T @ Nd.T + K.T @ Rd @ K
        P = scipy.linalg.solve_discrete_lyapunov(A_cl.T, Q_cl)
        values.append(z0 @ P @ z0 - (A_N @ z0) @ P @ (A_N @ z0))
    returns = np.zeros(p.n_robots)
    while env.agents:
        u = -K @ env.simulator.z[0]
        _, rew, _, _, infos = env.step({a: u[i * d : (i + 1) * d] for i, a in enumerate(env.agents)})
        returns += [rew[a] for a in sorted(rew, key=lambda a: int(a.split("_")[1]))]
        assert not any(info["force_clipped"] for info in infos.values())
    team_return = returns[0] if p.cost == "team" else returns.sum()
    assert -team_return == pytest.approx(values[0], rel=1e-9)
    for i, v in enumerate(values[1:]):
        assert -returns[i] == pytest.approx(v, rel=1e-9)


def test_zero_force_return_is_exact_for_any_dt():
    """The return does not depend on dt (no Euler error): the cost integral of the same flow."""
    js = []
    for dt in (0.002, 0.01, 0.04):
        e = parallel_env("paper", dt=dt)
        e.reset(seed=0)
        total = 0.0
        while e.agents:
            total -= e.step({a: np.zeros(1, np.float32) for a in e.agents})[1]["robot_0"]
        js.append(total)
    np.testing.assert_allclose(js, js[0], rtol=1e-10)


def test_observation_layout_and_infos():
    e = parallel_env("paper")
    obs, _ = e.reset(seed=0)
    np.testing.assert_array_equal(obs["robot_0"], np.array([0, 0.2, 0.2, 0, 0], np.float32))
    obs, rew, term, trunc, infos = e.step(
        {"robot_0": np.array([1.0], np.float32), "robot_1": np.array([500.0], np.float32)}
    )
    assert obs["robot_0"][3] == 1.0 and obs["robot_0"][4] == e.params.force_limit  # forces communicated, clipped
    assert infos["robot_1"]["force_clipped"] and not infos["robot_0"]["force_clipped"]
    i0 = infos["robot_0"]
    assert rew["robot_0"] == rew["robot_1"] == -i0["cost"]
    q = e.params
    total = (
        q.q_pos * i0["cost_position"]
        + q.q_vel * i0["cost_velocity"]
        + i0["cost_force"]
        + infos["robot_1"]["cost_force"]
    )
    assert i0["cost"] == pytest.approx(total, rel=1e-12)
    assert i0["cost_force"] == pytest.approx(q.dt * 0.01 * 1.0**2)
    z = e.simulator.z[0]
    assert i0["human_force"][0] == pytest.approx(900 * (z[2] - z[1]) + 60 * (-z[2] - z[0]))
    assert i0["x_d"][0] == pytest.approx(z[2]) and i0["x_d1"][0] == pytest.approx(z[3])
    assert not any(term.values()) and not any(trunc.values())
    assert e.state().shape == e.state_space.shape and e.state().dtype == np.float32
    assert e.observation_space("robot_0") is e.observation_space("robot_0")


def test_individual_costs_give_each_robot_its_own_reward():
    e = parallel_env("individual_costs")
    e.reset(seed=0)
    _, rew, _, _, infos = e.step({"robot_0": np.array([2.0], np.float32), "robot_1": np.array([2.0], np.float32)})
    assert rew["robot_0"] != rew["robot_1"]
    for i, a in enumerate(e.possible_agents):
        p = e.params
        c = p.q_pos[i] * infos[a]["cost_position"] + p.q_vel[i] * infos[a]["cost_velocity"] + infos[a]["cost_force"]
        assert -rew[a] == pytest.approx(c, rel=1e-12)


def test_truncation_at_the_horizon():
    e = parallel_env("paper", horizon=0.05)
    e.reset(seed=0)
    for k in range(5):
        assert e.agents
        _, _, term, trunc, _ = e.step({a: np.zeros(1, np.float32) for a in e.agents})
        assert not any(term.values()) and all(trunc.values()) == (k == 4)
    assert e.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        e.step({"robot_0": np.zeros(1, np.float32), "robot_1": np.zeros(1, np.float32)})


@pytest.mark.parametrize(
    ("actions", "match"),
    [
        ({"robot_0": [np.nan], "robot_1": [0.0]}, "robot_0.*not finite"),
        ({"robot_0": [0.0], "robot_1": [np.inf]}, "robot_1.*not finite"),
        ({"robot_0": [0.0, 1.0], "robot_1": [0.0]}, r"robot_0.*shape \(2,\)"),
        ({"robot_0": 0.0, "robot_1": [0.0]}, r"robot_0.*shape \(\)"),
        ({"robot_0": [0.0]}, r"missing agent\(s\) \['robot_1'\]"),
        ({"robot_0": [0.0], "robot_1": [0.0], "robot_7": [0.0]}, r"unknown agent\(s\) \['robot_7'\]"),
        ({"robot_0": ["a"], "robot_1": [0.0]}, "robot_0"),
        ({"robot_0": np.array(["1"]), "robot_1": [0.0]}, "robot_0.*real numeric"),
        ({"robot_0": [0.0], "robot_1": np.array([1 + 1j])}, "robot_1.*real numeric"),
        ({"robot_0": [True], "robot_1": [0.0]}, "robot_0.*real numeric"),
    ],
)
def test_bad_actions_raise_naming_the_agent(actions, match):
    e = parallel_env("paper")
    e.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        e.step({k: np.asarray(v) if not isinstance(v, float) else v for k, v in actions.items()})


def test_bad_constructor_and_reset_arguments():
    with pytest.raises(TypeError, match="unknown parameter"):
        parallel_env("paper", masss=2.0)
    with pytest.raises(ValueError, match="render_mode"):
        parallel_env("paper", render_mode="ascii")
    with pytest.raises(ValueError, match="observation"):
        parallel_env("paper", observation="pixels")
    with pytest.warns(UserWarning, match="x_start"):
        parallel_env("paper").reset(seed=0, options={"x_start": 1.0})
    with pytest.raises(ValueError, match="scenario"):
        parallel_env("nope")


def test_noise_is_the_episode_generators_stream_drawn_step_by_step():
    """The noisy env draws its sensor noise in chunks, yet every observation gets exactly the row of
    ``model.sample_episode``'s whole-episode draw (the seed contract), also after a mid-episode reset."""
    from gymnasium.utils import seeding

    from hmrc_env.model import sample_episode

    e = parallel_env("noisy", horizon=1.5)  # 150 steps: more than two 64-row chunks
    p, lay = e.params, e.simulator.layout
    rng = seeding.np_random(4)[0]
    blocks = [sample_episode(p, rng)[1] for _ in range(2)]
    for episode, steps in ((0, 20), (1, p.n_steps)):  # the first is cut short by reset()
        obs, _ = e.reset(seed=4) if episode == 0 else e.reset()
        for k in range(steps + 1):
            y = e.simulator.z[0, lay.y_index].astype(np.float32).astype(np.float64)
            np.testing.assert_array_equal(obs["robot_0"][: lay.n_y], (y + blocks[episode][k]).astype(np.float32))
            if k < steps:
                obs = e.step({a: np.full(1, 2.0, np.float32) for a in e.agents})[0]


def test_reset_seeds_accept_numpy_integers_and_reject_negative_or_non_integers():
    e = parallel_env("randomized_human")
    a = e.reset(seed=np.int64(3))[0]["robot_0"]
    np.testing.assert_array_equal(a, e.reset(seed=3)[0]["robot_0"])
    with pytest.raises(ValueError, match=r"seed=-1 is invalid"):
        e.reset(seed=-1)
    for bad in (1.5, "3", np.array([3]), True):
        with pytest.raises(TypeError, match="seed="):
            e.reset(seed=bad)


# The base install has no pygame: check_env must pass there too, and asking for a render mode is one
# clear error at construction (PettingZoo's render_test constructs with "human" first, so it needs
# pygame). A subprocess blocks the import.
_NO_PYGAME = """
import sys
sys.modules["pygame"] = None  # import pygame now raises ImportError
import gymnasium
from gymnasium.utils.env_checker import check_env
import hmrc_env
from hmrc_env import parallel_env

env = gymnasium.make("hmrc/HMRC-v0", horizon=0.2)
assert env.metadata["render_modes"] == [], env.metadata
check_env(env.unwrapped)  # has the spec: would make and render every declared render mode
for mode in ("rgb_array", "human"):
    try:
        parallel_env("paper", render_mode=mode)
    except ImportError as e:
        assert str(e).endswith('rendering needs pygame: pip install -e ".[render]" (from the checkout)'), e
    else:
        raise AssertionError("no error")
print("ok")
"""


def test_check_env_and_render_test_pass_without_pygame():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _NO_PYGAME], capture_output=True, text=True, check=False)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]
