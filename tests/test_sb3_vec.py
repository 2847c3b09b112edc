"""The SB3 VecEnvs (``hmrc_env.integrations.sb3``) on the batched core: their keywords, the env's
learner units (``normalize=True``) and the same-step autoreset."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from hmrc_env import parallel_env
from hmrc_env.integrations.sb3 import JointVecEnv, RobotVecEnv, SharedVecEnv
from hmrc_env.optimum import reference
from hmrc_env.scenarios import make_params

STEPS = 40  # a short paper episode (its own J*), to keep the tests fast


@pytest.mark.parametrize("cls", [JointVecEnv, SharedVecEnv])
def test_n_envs_is_named_in_the_error(cls) -> None:
    with pytest.raises(TypeError, match=r"n_envs=4.*keyword num_envs"):
        cls("paper", n_envs=4)
    assert cls("paper", num_envs=4, horizon=0.05).episodes.num_envs == 4


def test_robot_vec_env_n_envs() -> None:
    with pytest.raises(TypeError, match="keyword num_envs"):
        RobotVecEnv("paper", 2, 0, n_envs=2)


@pytest.mark.parametrize(
    "make",
    [
        lambda **kw: JointVecEnv("paper", 2, **kw),
        lambda **kw: SharedVecEnv("paper", 2, **kw),
        lambda **kw: RobotVecEnv("paper", 2, 0, **kw),
    ],
)
def test_unknown_keyword_is_a_type_error_naming_it(make) -> None:
    with pytest.raises(TypeError, match="normalise"):
        make(normalise=True)
    with pytest.raises(ValueError, match="force_scale"):  # an env option, checked by the core
        make(force_scale=3.0)  # only meaningful with normalize=True


def _episode(env, actions, n_steps: int):
    """Step ``env`` through one episode from reset; the infos of its last step."""
    env.seed(0)
    env.reset()
    for k in range(n_steps):
        _, _, done, infos = env.step(actions[k])
    assert done.all()
    return infos


def test_normalized_rewards_average_to_minus_j_over_j_star() -> None:
    """The env's defining property, through every adapter: with ``normalize=True`` an episode's mean
    reward per step on ``paper`` is -J/J*, where J is the cost the SI adapter charges for the same
    forces and J* the exact optimum of that episode."""
    rng = np.random.default_rng(1)
    B, N = 3, 2
    a = rng.uniform(-1.2, 1.2, (STEPS, B, N)).astype(np.float32)  # beyond the box too: clipped to +-1
    unit = JointVecEnv("paper", B, normalize=True, max_cycles=STEPS, optimum_info=True)
    si = JointVecEnv("paper", B, max_cycles=STEPS)
    forces = unit.scaling.force * np.clip(a.astype(np.float64), -1, 1)
    J = np.array([-i["episode"]["r"] for i in _episode(si, forces, STEPS)])
    J_star = reference(make_params("paper", horizon=STEPS * make_params("paper").dt)).J_star
    assert J.min() > J_star  # random forces are worse than the optimum: the ratio is not trivially 1

    infos = _episode(unit, a, STEPS)
    mean = np.array([i["episode"]["r"] / i["episode"]["l"] for i in infos])
    np.testing.assert_allclose(mean, -J / J_star, rtol=1e-9)
    np.testing.assert_allclose([i["episode"]["J_ratio"] for i in infos], J / J_star, rtol=1e-12)

    shared = SharedVecEnv("paper", B, normalize=True, max_cycles=STEPS)  # team cost: every robot's reward
    infos = _episode(shared, a.reshape(STEPS, B * N, 1), STEPS)
    np.testing.assert_allclose([i["episode"]["r"] / STEPS for i in infos], np.repeat(-J / J_star, N), rtol=1e-9)

    class Fixed:  # robot_1's co-player: a's forces [N], from SI observations
        k = 0

        def reset(self) -> None:
            self.k = 0

        def __call__(self, obs, start):
            assert obs.shape == (B, 5) and (start == (self.k == 0)).all()
            self.k += 1
            return forces[self.k - 1][:, 1:]

    robot = RobotVecEnv("paper", B, 0, [None, Fixed()], normalize=True, max_cycles=STEPS)
    infos = _episode(robot, a[:, :, :1], STEPS)
    np.testing.assert_allclose([i["episode"]["r"] / STEPS for i in infos], -J / J_star, rtol=1e-9)


def test_units_are_the_envs_and_observations_divide_by_its_scales() -> None:
    """Observations are the SI ones over ``Scaling.obs``; the action box is +-1; the co-player of a
    RobotVecEnv sees the SI observation (to float32 rounding)."""
    unit = JointVecEnv("paper", 2, normalize=True, horizon=0.05)
    si = JointVecEnv("paper", 2, horizon=0.05)
    assert unit.action_space.high.tolist() == [1.0, 1.0]
    assert si.action_space.high.tolist() == [100.0, 100.0]
    a = np.array([[0.5, -0.25], [1.0, 0.1]], np.float32)
    unit.reset(), si.reset()
    o_unit, r_unit, *_ = unit.step(a)
    o_si, r_si, *_ = si.step(unit.scaling.force * a)
    np.testing.assert_array_equal(o_unit, o_si / unit.scaling.obs)
    np.testing.assert_allclose(r_unit, r_si / unit.scaling.cost_unit, rtol=1e-6)
    np.testing.assert_array_equal(o_unit[:, 3:], a)  # the previous forces, in force units

    seen = []

    class Spy:
        def reset(self) -> None:
            pass

        def __call__(self, obs, start):
            seen.append(obs.copy())
            return np.zeros((2, 1))

    robot = RobotVecEnv("paper", 2, 1, [Spy(), None], normalize=True, horizon=0.05)
    robot.reset()
    robot.step(a[:, 1:])
    robot.step(a[:, 1:])
    np.testing.assert_allclose(seen[1][:, 4], unit.scaling.force[1] * a[:, 1], rtol=1e-6)  # newtons
    np.testing.assert_allclose(seen[1][:, 3], 0.0, atol=0)  # the co-player's own zero force


def test_shared_view_is_the_envs_own_view() -> None:
    """SharedVecEnv's rows are the env's ``agent_obs="own"`` views: own force first, one-hot id last."""
    env = SharedVecEnv("individual_costs", num_envs=2, n_robots=3)
    obs = env.reset()
    assert env.num_envs == 6 and obs.shape == (6, 3 + 3 + 3)  # y, three forces, one-hot id
    np.testing.assert_array_equal(obs[:3, -3:], np.eye(3))
    act = np.arange(6, dtype=np.float32).reshape(6, 1)
    obs, rew, _done, _ = env.step(act)
    np.testing.assert_array_equal(obs[0, 3:6], [0, 1, 2])  # robot 0 of env 0: its force first
    np.testing.assert_array_equal(obs[1, 3:6], [1, 2, 0])  # robot 1: its own, then cyclic
    np.testing.assert_array_equal(obs[5, 3:6], [5, 3, 4])
    assert rew.shape == (6,) and len(set(rew[:3].tolist())) == 3  # individual rewards per robot
    with pytest.raises(ValueError, match="agent_obs='common'"):
        SharedVecEnv("paper", 2, agent_obs="common")


def test_joint_vec_env_contract():
    sb3 = pytest.importorskip("stable_baselines3")
    from hmrc_env.integrations.sb3 import JointVecEnv

    env = JointVecEnv("paper", num_envs=4, horizon=0.05)
    env.seed(3)
    obs = env.reset()
    assert obs.shape == (4, 5) and obs.dtype == np.float32
    for _k in range(5):
        obs, _rew, done, infos = env.step(np.full((4, 2), 1.0, np.float32))
    assert done.all() and all(i["TimeLimit.truncated"] and "terminal_observation" in i for i in infos)
    assert infos[0]["episode"]["l"] == 5 and infos[0]["episode"]["r"] < 0
    np.testing.assert_array_equal(obs[:, 1], np.float32(0.2))  # auto-reset to the start
    assert sb3.common.vec_env.VecMonitor(env).reset().shape == (4, 5)


def test_sb3_vec_envs_seed_simulated_env_b_with_seed_plus_b():
    pytest.importorskip("stable_baselines3")
    from hmrc_env.integrations.sb3 import JointVecEnv, SharedVecEnv

    starts = [parallel_env("randomized_human").reset(seed=5 + b)[0]["robot_0"][1] for b in range(3)]
    for cls in (JointVecEnv, SharedVecEnv):
        env = cls("randomized_human", num_envs=3)
        env.seed(5)
        x0 = env.reset()[:, 1]
        np.testing.assert_array_equal(x0[:: len(x0) // 3], starts)
