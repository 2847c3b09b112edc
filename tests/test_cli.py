"""The ``hmrc`` command line: user mistakes give one line on stderr and exit code 2, never a
traceback; result files respect the umask."""

from __future__ import annotations

import os
import stat

import pytest

from train.cli import main
from train.common import atomic_dir, atomic_write, remove_stale_temps


def test_atomic_write_respects_umask(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write(tmp_path / "a.txt", "x")
        os.umask(0o077)
        atomic_write(tmp_path / "b.txt", "x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o644
    assert stat.S_IMODE((tmp_path / "b.txt").stat().st_mode) == 0o600


def test_remove_stale_temps_removes_only_what_atomic_writes_leave(tmp_path):
    """What a killed atomic_dir / atomic_write leaves is removed; a checkpoint and other names stay."""
    keep = ["step_0000000400", ".hidden", "latest", ".step_1.tmpx", "a.tmp"]
    for name in keep:
        (tmp_path / name).mkdir() if name.startswith("step") else (tmp_path / name).write_text("x")
    with pytest.raises(RuntimeError), atomic_dir(tmp_path / "step_0000000800") as d:
        (d / "meta.json").write_text("{}")
        raise RuntimeError  # an exception: atomic_dir removes its own copy; a kill -9 leaves these:
    stale = [".step_0000000800.tmp4242", ".step_0000000400.old4242", ".step_0000000200.del4242", ".latest.abc123.tmp"]
    for name in stale:
        (tmp_path / name).mkdir() if name.startswith(".step") else (tmp_path / name).write_text("step_0000000800")
    # The old copy of an existing target goes too, and so does a deletion's leftover (remove_dir).
    assert sorted(remove_stale_temps(tmp_path)) == sorted(stale)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(keep)


def test_remove_stale_temps_moves_back_a_directory_killed_between_the_renames(tmp_path):
    """A kill -9 between atomic_dir's two renames leaves the previous copy aside and no target: it
    is whole, so it comes back (a run's best/ model is never lost); the new, unfinished copy goes."""
    (tmp_path / "best").mkdir()
    (tmp_path / "best" / "model_0.zip").write_text("the previous best")
    os.replace(tmp_path / "best", tmp_path / ".best.old4242")  # atomic_dir's first rename, then the kill
    (tmp_path / ".best.tmp4242").mkdir()
    (tmp_path / ".best.tmp4242" / "model_0.zip").write_text("half writ")
    assert remove_stale_temps(tmp_path) == [".best.tmp4242"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["best"]
    assert (tmp_path / "best" / "model_0.zip").read_text() == "the previous best"


@pytest.fixture
def afile(tmp_path):
    f = tmp_path / "afile"
    f.write_text("not a directory")
    return f


def _one_line_error(capsys, argv: list[str], *needles: str) -> str:
    """Run ``hmrc argv``; assert exit code 2 and a last stderr line ``hmrc <cmd>: error: ...`` holding
    every needle, with no traceback."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"hmrc {argv[0]}: error: "), err
    for n in needles:
        assert n in last, last
    return last


@pytest.mark.parametrize(
    "argv, needles",
    [
        (["train", "--algo", "ppo", "--timesteps", "-5"], ["--timesteps", "-5", ">= 1"]),
        (["train", "--algo", "ppo", "--timesteps", "0"], ["--timesteps", ">= 1"]),
        (["train", "--algo", "ppo", "--run-name", "../../x"], ["--run-name", "'../../x'", "plain"]),
        (["train", "--algo", "ppo", "--run-name", "a/b"], ["--run-name", "plain"]),
        (["train", "--algo", "ppo", "--max-minutes", "0"], ["--max-minutes", "> 0"]),
        (["evaluate", "--agent", "sb3"], ["--agent sb3 needs --agent-arg path="]),
        (["evaluate", "--agent", "zero", "--seeds", "0"], ["--seeds", ">= 1"]),
        (["evaluate", "--agent", "zero", "--agent-arg", "foo=1"], ["foo", "valid arguments are none"]),
        (["evaluate", "--agent", "impedance", "--agent-arg", "foo=1"], ["foo", "valid arguments are ["]),
        (["benchmark", "--sb3-timesteps", "-5"], ["--sb3-timesteps", ">= 1"]),
        (["benchmark", "--episodes", "0"], ["--episodes", ">= 1"]),
        (["reproduce", "--episodes", "0"], ["--episodes", ">= 1"]),
    ],
)
def test_user_mistakes_are_one_line(capsys, argv, needles):
    _one_line_error(capsys, argv, *needles)


def test_sb3_missing_path_is_one_line(capsys, tmp_path):
    _one_line_error(capsys, ["evaluate", "--agent", "sb3", "--agent-arg", f"path={tmp_path / 'nope'}"], "nope")


@pytest.mark.parametrize("cmd", ["train", "evaluate", "benchmark", "reproduce"])
def test_out_is_a_file(capsys, afile, cmd):
    extra = {"train": ["--algo", "ppo"], "evaluate": ["--agent", "zero"], "benchmark": ["--agents", "zero"]}
    extra["reproduce"] = ["--episodes", "1"]
    _one_line_error(capsys, [cmd, *extra[cmd], "--out", str(afile)], str(afile))


def test_resume_given_a_file(capsys, afile, tmp_path):
    _one_line_error(capsys, ["train", "--resume", str(afile)], "--resume", "not a directory")
    _one_line_error(capsys, ["train", "--resume", str(tmp_path)], "--resume", "no config.yaml")


def test_debug_shows_the_traceback(afile):
    with pytest.raises(ValueError, match="--resume"):
        main(["--debug", "train", "--resume", str(afile)])


def test_version_and_train_help(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("hmrc ")
    assert main(["train", "--help"]) == 0
    out = capsys.readouterr().out
    import yaml

    from train.sb3_config import DEFAULT_CONFIG

    raw = yaml.safe_load(DEFAULT_CONFIG.read_text())
    for key, value in raw["common"].items():  # every common learner key with its default
        assert f"{key}={value}" in out
    assert f"hyperparams.learning_rate={raw['sac']['hyperparams']['learning_rate']}" in out


def test_resume_needs_allow_pickle_and_keeps_config(capsys, tmp_path):
    pytest.importorskip("stable_baselines3")
    run = tmp_path / "r"
    run.mkdir()
    text = "algo: ppo\nmode: centralised\ntimesteps: 200000\n"
    (run / "config.yaml").write_text(text)
    _one_line_error(capsys, ["train", "--resume", str(run), "--timesteps", "4000"], "--allow-pickle")
    assert (run / "config.yaml").read_text() == text


def test_benchmark_refuses_an_out_in_use(capsys, tmp_path):
    from train.benchmark.cli import _lock_out

    out = tmp_path / "results"
    argv = ["benchmark", "--agents", "zero", "--scenarios", "paper", "--seeds", "1", "--episodes", "1"]
    argv += ["--no-plots", "--workers", "1", "--out", str(out)]
    with _lock_out(out):  # another benchmark holds --out
        _one_line_error(capsys, argv, f"another hmrc benchmark (pid {os.getpid()})", str(out), "--wait")
        _one_line_error(capsys, [*argv, "--wait", "0.3"], f"(pid {os.getpid()})", "did not finish within --wait 0.3 s")
    assert not (out / "cells").exists(), "the refused run wrote nothing"
    assert main(argv) == 0  # free again: it runs, and releases the lock when done
    with _lock_out(out):
        pass


def test_benchmark_waits_for_an_out_in_use(tmp_path):
    """--wait: says once whom it waits for, starts only when the lock is free, then runs."""
    import subprocess
    import sys
    import time

    from train.benchmark.cli import _lock_out

    out, log = tmp_path / "results", tmp_path / "stderr.txt"
    argv = ["benchmark", "--agents", "zero", "--scenarios", "paper", "--seeds", "1", "--episodes", "1"]
    argv += ["--no-plots", "--executor", "serial", "--out", str(out), "--wait"]
    with _lock_out(out), log.open("w") as err:
        p = subprocess.Popen([sys.executable, "-m", "train.cli", *argv], stdout=subprocess.DEVNULL, stderr=err)
        try:
            deadline = time.monotonic() + 120
            while "waiting for" not in log.read_text() and p.poll() is None and time.monotonic() < deadline:
                time.sleep(0.2)
            time.sleep(1.0)  # still waiting a while later, having written nothing
            assert p.poll() is None and not (out / "cells").exists(), log.read_text()
        except BaseException:
            p.kill()
            raise
    assert p.wait(timeout=120) == 0, log.read_text()
    text = log.read_text()
    assert text.count(f"[hmrc benchmark] waiting for the benchmark running in {out} (pid {os.getpid()}) to finish") == 1
    assert "ran 1, skipped 0" in text and (out / "README_table.md").is_file()
