"""The batched core (hmrc_env.batch) agrees with the ParallelEnv across resets and checks its input."""

import numpy as np
import pytest
from helpers import batch_start as start
from helpers import batch_step as step

from hmrc_env import parallel_env
from hmrc_env.batch import Episodes


@pytest.mark.parametrize(
    "scenario", ["paper", "randomized_human", "noisy", "adaptive_human", "individual_costs", "spatial"]
)
def test_episodes_match_parallel_env_across_resets(scenario):
    B, seed, horizon = 3, 7, 0.3
    venv = Episodes(B, scenario, horizon=horizon)
    envs = [parallel_env(scenario, horizon=horizon) for _ in range(B)]
    n, N, d = venv.params.n_steps, venv.params.n_robots, venv.params.dim
    rng = np.random.default_rng(0)
    obs_v = start(venv, seed)
    obs_p = [e.reset(seed=seed + b)[0] for b, e in enumerate(envs)]
    for _k in range(2 * n + 3):  # more than two episodes: auto-reset continues each env's generator
        for b in range(B):
            np.testing.assert_array_equal(obs_v[b], obs_p[b]["robot_0"])
            np.testing.assert_allclose(venv.sim.z[b], envs[b].simulator.z[0], rtol=1e-12, atol=1e-14)
        u = rng.uniform(-8, 8, (B, N, d))
        obs_v, rew_v, trunc, final = step(venv, u)
        for b, e in enumerate(envs):
            obs, rew, _, tr, _ = e.step({f"robot_{i}": u[b, i].astype(np.float64) for i in range(N)})
            # The two compute the cost from different factorisations of the same PSD table (the vector
            # env's one team factor, the ParallelEnv's separate position/velocity factors): equal to
            # rounding of ||M|| |X|^2, which is 1e-12 of a small step cost.
            np.testing.assert_allclose(rew_v[b], [rew[f"robot_{i}"] for i in range(N)], rtol=1e-9, atol=0)
            assert trunc[b] == tr["robot_0"]
            if tr["robot_0"]:
                np.testing.assert_array_equal(final[b], obs["robot_0"])
                obs = e.reset()[0]
            obs_p[b] = obs


def test_episodes_reject_bad_forces_and_seeds():
    v = Episodes(4, "paper")
    start(v, 0)
    with pytest.raises(ValueError, match=r"shape \(4, 3\)"):
        v.forces(np.zeros((4, 3)))
    bad = np.zeros((4, 2))
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"action 1 \(robot_1\) of env 2 is not finite"):
        v.forces(bad)
    with pytest.raises(ValueError, match="one per env"):
        v.seed([1, 2])
    with pytest.raises(TypeError, match=r"seed=1\.5"):
        v.seed(1.5)
    with pytest.raises(ValueError, match="real numbers"):
        v.forces(np.full((4, 2), "1"))
    np.testing.assert_array_equal(v.forces(np.ones((4, 2, 1))), np.ones((4, 2)))  # (B, N, dim) too


def test_episodes_take_the_env_options_and_refuse_unknown_ones():
    e = Episodes(2, "paper", normalize=True, reward_unit="episode", max_cycles=5)
    assert e.params.n_steps == 5 and e.bound == 1.0 and e.scaling is not None
    with pytest.raises(TypeError, match="bogus"):
        Episodes(2, "paper", bogus=1)
    with pytest.raises(ValueError, match="info='full' is invalid"):
        Episodes(2, "paper", info="full")


def test_episodes_seeds_accept_numpy_integers_and_arrays():
    v = Episodes(3, "randomized_human")
    a = start(v, np.int64(5))
    np.testing.assert_array_equal(a, start(v, 5))
    np.testing.assert_array_equal(a, start(v, np.array([5, 6, 7])))
    np.testing.assert_array_equal(a, start(v, [np.int32(5), 6, np.uint8(7)]))
    with pytest.raises(ValueError, match=r"seed=-2 is invalid"):
        v.seed(-2)
    with pytest.raises(ValueError, match=r"seed\[1\]=-1 is invalid"):
        v.seed([1, -1, 2])
    with pytest.raises(TypeError, match=r"seed\[0\]=1\.5"):
        v.seed([1.5, 2, 3])
    with pytest.raises(TypeError, match="seed="):
        v.seed(np.zeros((1, 3), int))


def test_randomized_reset_draws_every_env_as_its_parallel_env_would():
    """The batched per-episode systems equal each drawn human's own discretisation."""
    from hmrc_env.model import sampled_systems

    v = Episodes(5, "randomized_human")
    start(v, 11)
    for b in range(5):
        e = parallel_env("randomized_human")
        e.reset(seed=11 + b)
        assert e.episode_params.to_dict() == v.sim.episode_params[b].to_dict()
        (s,) = sampled_systems(v.sim.episode_params[b])
        np.testing.assert_allclose(v.sim._WT[b, :4, :4], s.Ad, rtol=1e-13, atol=1e-16)
        np.testing.assert_allclose(v.sim._WT[b, :4, 4:], s.Bd, rtol=1e-13, atol=1e-16)
