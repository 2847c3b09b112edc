"""The README is a front page whose examples run as written, whose links and pictures exist, and
whose quick start prints what it says; the agent example of docs/usage.md is a working agent."""

import re
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
USAGE = (ROOT / "docs" / "usage.md").read_text()


def _block(marker: str, text: str = README) -> str:
    (code,) = [b for b in re.findall(r"```python\n(.*?)```", text, flags=re.S) if marker in b]
    return "\n".join(line[3:] if line.startswith("   ") else line for line in code.splitlines())


def test_quick_start_prints_the_numbers_it_shows(capsys):
    """Seeded: the printed J, J* and J/J* are the ones in the block's last comment."""
    code = _block('parallel_env("paper"')
    ns: dict = {}
    exec(code, ns)
    printed = capsys.readouterr().out.strip()
    shown = re.search(r"^# (J = .*?J/J\* = [\d.]+)", code, flags=re.M).group(1)
    assert printed == shown
    assert ns["info"]["J_ratio"] > 1.0 and ns["info"]["J_star"] > 0


def test_readme_is_a_front_page_whose_links_and_pictures_exist():
    assert len(README.splitlines()) <= 200
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", README)
    local = [t for t in targets if not t.startswith("http")]
    assert "docs/img/scene.png" in local and "docs/img/results.png" in local
    for page in ("results", "performance", "design", "integrations", "adp", "adp_q", "sb3"):
        assert f"docs/{page}.md" in local, page
    for t in local:
        assert (ROOT / t).exists(), t
    # the set-up commands keep the CPU torch pin first
    for cmd in re.findall(r"```bash\n(.*?)```", README, flags=re.S):
        assert cmd.index("pip install torch==2.13.0") < cmd.index('pip install -e ".[all]"')


def test_how_to_add_an_agent_example_is_a_working_agent():
    from train.evaluate import evaluate

    ns: dict = {}
    exec(_block("class MyAgent(Agent)", USAGE), ns)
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
