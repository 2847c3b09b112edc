"""The README's Python examples run as written."""

import re
from pathlib import Path

import numpy as np

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()
BLOCKS = re.findall(r"```python\n(.*?)```", README, flags=re.S)


def _block(marker: str) -> str:
    (code,) = [b for b in BLOCKS if marker in b]
    return "\n".join(line[3:] if line.startswith("   ") else line for line in code.splitlines())


def test_usage_example_runs_and_returns_a_cost(capsys):
    ns: dict = {}
    exec(_block('parallel_env("paper"'), ns)
    assert ns["J"] > 0 and "J = " in capsys.readouterr().out


def test_how_to_add_an_agent_example_is_a_working_agent():
    from train.evaluate import evaluate

    ns: dict = {}
    exec(_block("class MyAgent(Agent)"), ns)
    res = evaluate(ns["MyAgent"](), "paper", seeds=1, plot=False)
    ratio = res.episodes[0]["J_ratio"]
    assert np.isfinite(ratio) and 1.0 <= ratio < 2.27  # it helps, and cannot beat the optimum


def test_documentation_command_shows_the_env_page():
    import os
    import subprocess
    import sys

    (cmd,) = re.findall(r'`python -c "(import hmrc_env; help\(.*?\))"`', README)
    out = subprocess.run(
        [sys.executable, "-c", cmd], capture_output=True, text=True, check=True, env={**os.environ, "PAGER": "cat"}
    ).stdout
    for section in ("## Action space", "## Observation space", "## Rewards", "## Version history"):
        assert section in out


def test_factories_carry_the_env_page():
    import hmrc_env

    for factory in (hmrc_env.parallel_env, hmrc_env.env, hmrc_env.raw_env):
        assert factory.__doc__ == hmrc_env.HMRCParallelEnv.__doc__
