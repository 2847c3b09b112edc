"""``benchmarks/bench_commits.py`` times the tree it is given, not whichever hmrc_env is installed."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "bench_commits.py"


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=120)


def test_each_member_runs_the_tree_it_names(tmp_path: Path) -> None:
    # A copy of the package outside the installed (editable) one: its member must import the copy.
    tree = tmp_path / "other"
    shutil.copytree(ROOT / "hmrc_env", tree / "hmrc_env", ignore=shutil.ignore_patterns("__pycache__"))
    out = _run(str(tree), "--robots", "2", "--rounds", "1", "--steps", "20")
    assert out.returncode == 0, out.stderr
    rows = re.findall(r"^N=2\s+(.+?)\s+([\d,]+) steps/s\s+([\d.]+)x$", out.stdout, flags=re.M)
    assert [name.split(" (")[0] for name, _, _ in rows] == [str(tree), "this tree", "this tree"]
    assert rows[0][2] == "1.00" and all(int(rate.replace(",", "")) > 0 for _, rate, _ in rows)
    assert [name.rsplit("info=", 1)[-1] for name, _, _ in rows[1:]] == ["full", "episode"]


def test_a_tree_whose_import_resolves_elsewhere_is_refused(tmp_path: Path) -> None:
    # The package's __init__ re-exports from the installed tree: the member imports hmrc_env from
    # there, not from the tree named, and the run stops instead of timing the wrong code.
    tree = tmp_path / "shadowed" / "hmrc_env"
    tree.mkdir(parents=True)
    (tree / "__init__.py").write_text(
        f"import sys\nsys.path.insert(0, {str(ROOT)!r})\ndel sys.modules['hmrc_env']\n"
        "import hmrc_env\nsys.modules[__name__] = hmrc_env\n"
    )
    out = _run(str(tree.parent), "--robots", "2", "--rounds", "1", "--steps", "5")
    assert out.returncode == 1
    assert out.stderr.strip().splitlines()[-1] == (
        f"bench_commits: the member for {tree.parent} imported hmrc_env from {ROOT}"
    )


def test_bad_arguments_are_one_line_and_exit_2(tmp_path: Path) -> None:
    out = _run(str(tmp_path))
    assert out.returncode == 2
    assert out.stderr.splitlines()[-1].endswith(
        f"{tmp_path} is not an HMRC source tree: it has no hmrc_env/__init__.py"
    )
    out = _run("--rounds", "0")
    assert out.returncode == 2 and "must be positive" in out.stderr.splitlines()[-1]
