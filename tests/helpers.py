"""Helpers shared by several test modules."""

from __future__ import annotations

import signal


def sigint_default() -> None:
    """``preexec_fn`` for a child that must get Ctrl-C: a shell without job control (CI running in the
    background, ``cmd &``) starts its children with SIGINT ignored, an ignored signal stays ignored
    across exec, and Python then installs no KeyboardInterrupt handler. Reset it to the default."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def episode_cost(agent, scenario: str = "paper", seed: int = 0, observation: str = "output") -> float:
    """The cost J of one episode of ``agent`` on ``scenario`` (the negated sum of robot_0's team rewards)."""
    from agents import EnvConfig
    from hmrc_env import parallel_env

    env = parallel_env(scenario, observation=observation)
    obs, _ = env.reset(seed=seed)
    agent.reset(seed, EnvConfig.from_env(env))
    J = 0.0
    while env.agents:
        obs, rewards, _, _, _ = env.step(agent.act(obs))
        J -= rewards["robot_0"]
    return J
