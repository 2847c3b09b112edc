"""The SB3 adapters take ``num_envs``; ``n_envs`` (the config key's name) gets an error naming it."""

from __future__ import annotations

import pytest

pytest.importorskip("stable_baselines3")

from hmrc_env.sb3_vec import JointVecEnv, RobotVecEnv, SharedVecEnv


@pytest.mark.parametrize("cls", [JointVecEnv, SharedVecEnv])
def test_n_envs_is_named_in_the_error(cls) -> None:
    with pytest.raises(TypeError, match=r"n_envs=4.*keyword num_envs"):
        cls("paper", n_envs=4)
    assert cls("paper", num_envs=4, horizon=0.05).venv.num_envs == 4


def test_robot_vec_env_n_envs() -> None:
    with pytest.raises(TypeError, match="keyword num_envs"):
        RobotVecEnv("paper", 2, 0, n_envs=2)
