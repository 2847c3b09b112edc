"""The one episode loop (hmrc_env.rollout): its cost is the env's, every step reaches the policy."""

from types import SimpleNamespace

import numpy as np
import pytest

from hmrc_env import parallel_env
from hmrc_env.optimum import reference
from hmrc_env.rollout import Transition, rollout


def zeros(obs):
    return {a: np.zeros(1, np.float32) for a in obs}


@pytest.mark.parametrize("scenario", ["paper", "individual_costs"])
def test_the_episode_cost_is_the_envs_j_and_the_zero_force_cost(scenario):
    env = parallel_env(scenario)
    ep = rollout(env, zeros, seed=0)
    assert ep["steps"] == env.params.n_steps
    assert ep["J"] == pytest.approx(ep["infos"]["robot_0"]["J"], rel=1e-12)
    assert ep["J"] == pytest.approx(reference(env.episode_params).J_zero, rel=1e-9)
    assert ep["costs"].shape == (env.params.n_robots,) and np.all(ep["peak"] == 0) and ep["clipped"] == 0


def test_an_online_learner_sees_every_transition_after_its_start():
    env = parallel_env("paper", max_cycles=7)
    seen: list[Transition] = []
    started = []
    policy = SimpleNamespace(act=zeros, observe=seen.append)
    ep = rollout(env, policy, seed=3, start=lambda: started.append(env.step_count))
    assert started == [0] and len(seen) == ep["steps"] == 7
    assert all(isinstance(t, Transition) for t in seen) and seen[-1].truncations["robot_0"]
    np.testing.assert_array_equal(seen[1].observations["robot_0"], seen[0].next_observations["robot_0"])


def test_a_trajectory_needs_the_full_infos():
    ep = rollout(parallel_env("paper", max_cycles=5), zeros, seed=0, record=True)
    assert ep["trajectory"]["x"].shape == (6, 1) and ep["trajectory"]["forces"].shape == (5, 2, 1)
    with pytest.raises(ValueError, match="record=True needs the env's per-step infos: info='episode'"):
        rollout(parallel_env("paper", max_cycles=5, info="episode"), zeros, seed=0, record=True)
