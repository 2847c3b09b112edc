"""The Gymnasium VectorEnv over the batched simulator, against Gymnasium's own SyncVectorEnv."""

import gymnasium
import numpy as np
import pytest

import hmrc_env  # noqa: F401  (registers hmrc/HMRC-v0)
from hmrc_env.gym_env import HMRCJointEnv
from hmrc_env.integrations.gym_vector import HMRCGymVectorEnv


@pytest.mark.parametrize(
    ("scenario", "kwargs"),
    [
        ("randomized_human", {"optimum_info": True}),
        ("noisy", {"normalize": True}),
        ("individual_costs", {}),
        ("spatial", {}),
        ("paper", {"info": "episode"}),
        ("many_robots", {"agent_obs": "own", "n_robots": 3, "normalize": True, "reward_unit": "episode"}),
    ],
)
def test_matches_sync_vector_env_through_autoresets(scenario, kwargs):
    B, n = 3, 5
    vec = HMRCGymVectorEnv(B, scenario, max_cycles=n, **kwargs)
    sync = gymnasium.vector.SyncVectorEnv([lambda: HMRCJointEnv(scenario, max_cycles=n, **kwargs)] * B)
    assert vec.metadata["autoreset_mode"] == sync.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.NEXT_STEP
    assert vec.single_action_space == sync.single_action_space
    o1, i1 = vec.reset(seed=3)
    o2, i2 = sync.reset(seed=3)
    np.testing.assert_allclose(o1, o2, rtol=1e-6, atol=1e-9)  # xdot, forces start at 0
    same_keys = kwargs.get("info") == "episode"  # else HMRCJointEnv's infos hold every quantity of the step
    assert not same_keys or list(i1) == list(i2)
    rng = np.random.default_rng(0)
    truncations = 0
    for _ in range(3 * n + 2):  # three episodes and the reset steps between them
        a = rng.uniform(-2.0, 2.0, vec.action_space.shape).astype(np.float32)
        r1, r2 = vec.step(a), sync.step(a)
        for x, y in zip(r1[:4], r2[:4], strict=True):
            np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-8)
        for key in ("J", "J_star", "J_ratio"):
            np.testing.assert_allclose(r1[4][key], r2[4][key], rtol=1e-9, atol=1e-12)  # J is 0 at a reset
        assert not same_keys or list(r1[4]) == list(r2[4])
        truncations += int(r1[3].sum())
    assert truncations == 3 * B


def test_make_vec_uses_the_vector_entry_point():
    v = gymnasium.make_vec("hmrc/HMRC-v0", num_envs=4, vectorization_mode="vector_entry_point", max_cycles=3)
    assert isinstance(v.unwrapped, HMRCGymVectorEnv) and v.num_envs == 4
    obs, _ = v.reset(seed=0)
    assert obs.shape == (4, 5) and obs.dtype == np.float32
    for _ in range(3):
        _, rew, term, trunc, info = v.step(np.zeros((4, 2), np.float32))
    assert trunc.all() and not term.any() and rew.shape == (4,)
    np.testing.assert_allclose(info["J_ratio"], info["J"] / info["J_star"])
    assert gymnasium.make_vec("hmrc/HMRC-v0", num_envs=2).unwrapped.__class__ is HMRCGymVectorEnv


def test_gymnasium_finds_hmrc_by_module_prefix():
    env = gymnasium.make("hmrc_env:hmrc/HMRC-v0", max_cycles=2)
    assert env.action_space.shape == (2,)


def test_bad_arguments():
    v = HMRCGymVectorEnv(2, max_cycles=3)
    with pytest.raises(RuntimeError, match="reset"):
        v.step(np.zeros((2, 2)))
    v.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2, 3\)"):
        v.step(np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"action 1 \(robot_1\) of env 0 is not finite"):
        v.step(np.array([[0.0, np.nan], [0.0, 0.0]]))
    with pytest.raises(ValueError, match="one per env"):
        v.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="options"):
        v.reset(options={"x": 1})
    with pytest.raises(ValueError, match="max_cycles"):
        HMRCGymVectorEnv(2, max_cycles=3, horizon=1.0)
    with pytest.raises(ValueError, match=r"info='full' is invalid: .* expected 'episode'"):
        HMRCGymVectorEnv(2, info="full")
