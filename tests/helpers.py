"""Helpers shared by several test modules."""

from __future__ import annotations

import signal

import numpy as np

from hmrc_env.batch import Episodes


def sigint_default() -> None:
    """``preexec_fn`` for a child that must get Ctrl-C: a shell without job control (CI running in the
    background, ``cmd &``) starts its children with SIGINT ignored, an ignored signal stays ignored
    across exec, and Python then installs no KeyboardInterrupt handler. Reset it to the default."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def episode_cost(agent, scenario: str = "paper", seed: int = 0, observation: str = "output") -> float:
    """The cost J of one episode of ``agent`` on ``scenario`` (the negated sum of robot_0's team rewards)."""
    from agents import EnvConfig
    from hmrc_env import parallel_env
    from hmrc_env.rollout import rollout

    env = parallel_env(scenario, observation=observation)
    return rollout(env, agent.act, seed, start=lambda: agent.reset(seed, EnvConfig.from_env(env)))["J"]


def start_train(out, name: str, hp: list[str], *argv: str, capture: bool = True):
    """``hmrc train --algo td3 --timesteps 1e8 --out OUT --run-name NAME --hp ...`` in a child process
    (its Ctrl-C at the default, see :func:`sigint_default`; stdout and stderr piped unless not ``capture``)."""
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "train.cli", "train", "--algo", "td3", "--timesteps", "100000000", "--out", str(out)]
    cmd += ["--run-name", name, "--no-progress", *[x for h in hp for x in ("--hp", h)], *argv]
    pipe = subprocess.PIPE if capture else subprocess.DEVNULL
    return subprocess.Popen(cmd, stdout=pipe, stderr=pipe, text=True, preexec_fn=sigint_default)


def wait_for(condition, proc, what: str, timeout: float = 300.0) -> None:
    """Poll ``condition()`` until true; fail (after killing ``proc``) if ``proc`` ends or ``timeout`` s pass
    first, so that a slow machine makes a clear failure, never a signal sent at the wrong moment."""
    import time

    import pytest

    deadline = time.monotonic() + timeout
    while not condition():
        ended = proc.poll()
        if ended is not None or time.monotonic() > deadline:
            if ended is None:
                proc.kill()
            _, err = proc.communicate()
            state = f"exited with {ended}" if ended is not None else f"was still running after {timeout} s"
            pytest.fail(f"hmrc train {state}, before {what}:\n{err or ''}")
        time.sleep(0.1)


def batch_start(e: Episodes, seed) -> np.ndarray:
    e.seed(seed)
    e.reset()
    return e.observe()


def batch_step(e: Episodes, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One step with same-step reset: ``(obs, rewards (B, N), truncated, final_obs)``."""
    _, res = e.advance(e.forces(u))
    final = e.observe()
    obs = final
    if res.truncated.any():
        e.reset(np.flatnonzero(res.truncated))
        obs = e.observe()
    return obs, e.rewards(res.costs), res.truncated, final
