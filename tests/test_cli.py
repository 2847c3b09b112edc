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


# ---------------------------------------------------------------------------------------------- the known bad inputs
def test_hmrc_alone_prints_help_and_exits_2(capsys):
    assert main([]) == 2
    err = capsys.readouterr().err
    assert "usage: hmrc" in err and "train" in err and err.strip().endswith("a command is required")
    assert main(["--help"]) == 0  # asked for: exit 0, on stdout
    assert "usage: hmrc" in capsys.readouterr().out


def _run(code: str) -> tuple[int, str]:
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    return p.returncode, p.stdout + p.stderr  # stdout first


def test_train_options_are_checked_before_torch_loads():
    code = (
        "import sys; from train.cli import main; rc = main(['train']); "
        "rc2 = main(['train', '--algo', 'ppo', '--set', 'n_robots=1000000000']); "
        "print('torch loaded' if 'torch' in sys.modules else 'no torch', rc, rc2)"
    )
    rc, out = _run(code)
    assert rc == 0 and out.startswith("no torch 2 2\n"), out
    assert "--algo is required" in out and "n_robots=1000000000" in out and "Traceback" not in out


@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "--agent", "sb3", "--agent-arg", "path=nowhere"],
        ["train", "--algo", "ppo", "--timesteps", "10"],
    ],
)
def test_a_missing_extra_is_one_line_naming_the_install_command(argv, tmp_path):
    """torch and SB3 made unimportable (as in a numpy-only install): one line with the command that
    works from the checkout, the torch pin included; exit 2, no traceback."""
    code = (
        "import sys\n"
        "class Missing:  # what a numpy-only install does: import torch / stable_baselines3 fails\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('torch', 'stable_baselines3'):\n"
        "            raise ModuleNotFoundError(f'No module named {name!r}', name=name)\n"
        "sys.meta_path.insert(0, Missing())\n"
        "from train.cli import main\n"
        f"sys.exit(main({[*argv, *(['--out', str(tmp_path)] if argv[0] == 'train' else [])]!r}))"
    )
    rc, out = _run(code)
    assert rc == 2 and "Traceback" not in out, out
    line = out.strip().splitlines()[-1]
    assert line in [
        f"hmrc {argv[0]}: error: needs {m} (the sb3 extra), not installed: from the checkout, "
        'pip install torch==2.13.0 && pip install -e ".[sb3]"'
        for m in ("torch", "stable_baselines3")
    ], out
    assert not list(tmp_path.iterdir())


def test_install_hints_name_this_project_and_its_extras():
    from pathlib import Path

    import tomllib

    from train.cli import INSTALL

    project = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())["project"]
    assert project["name"] != "hmrc"  # PyPI's hmrc is an HMRC API client
    extras = project["optional-dependencies"]
    for extra, command in INSTALL.items():
        assert extra in extras and f'pip install -e ".[{extra}]"' in command
    assert "torch==2.13.0" in INSTALL["sb3"]
    for name, reqs in extras.items():  # an extra that includes others names this distribution
        for r in reqs:
            if "[" in r and r.split("[")[0].lower().replace("_", "-") in ("hmrc", project["name"]):
                assert r.split("[")[0] == project["name"], (name, r)


SIZES = [["--set", "n_robots=1000000000"], ["--set", "horizon=1e9"], ["--set", "n_robots=100000"]]


@pytest.mark.parametrize("cmd", ["evaluate", "train"])
@pytest.mark.parametrize("size", SIZES, ids=["n_robots=1e9", "horizon=1e9", "n_robots=1e5"])
def test_huge_sizes_are_refused_in_one_line_within_2_s(capsys, tmp_path, cmd, size):
    import time

    head = ["evaluate", "--agent", "zero"] if cmd == "evaluate" else ["train", "--algo", "ppo", "--out", str(tmp_path)]
    t0 = time.perf_counter()
    last = _one_line_error(capsys, [*head, *size], size[1].split("=")[0])
    assert "GiB" in last or "PiB" in last, last  # the estimate, or the bound n_robots * dim <= 2^24 with it
    assert time.perf_counter() - t0 < 2.0, last
    assert not list(tmp_path.iterdir())  # a refused train leaves no run directory


@pytest.fixture(scope="module")
def sb3_model(tmp_path_factory):
    pytest.importorskip("stable_baselines3")
    from train.sb3_train import train

    hp = ["n_envs=4", "hyperparams.n_steps=64", "hyperparams.batch_size=256", "eval_episodes=1", "norm_obs=true"]
    return train("ppo", "centralised", "paper", 256, out=tmp_path_factory.mktemp("m"), hp=hp, run_name="r")


def _rezip(model_zip, fn) -> None:
    import zipfile

    with zipfile.ZipFile(model_zip) as z:
        members = {i: z.read(i.filename) for i in z.infolist()}
    with zipfile.ZipFile(model_zip, "w") as z:
        for info, data in members.items():
            z.writestr(info, fn(info.filename, data))


def _zeroed(name: str, data: bytes) -> bytes:
    mid = len(data) // 2
    return data[:mid] + bytes(200) + data[mid + 200 :] if name == "policy.pth" else data


def _drop_meta_key(d, key: str) -> None:
    import json

    meta = json.loads((d / "meta.json").read_text())
    del meta[key]
    (d / "meta.json").write_text(json.dumps(meta))


# damage -> (what it does to a copy of final/, whether the manifest is removed first, a needle of the message)
DAMAGED = {
    "zeroed_policy": (lambda d: _rezip(d / "model_0.zip", _zeroed), False, "model_0.zip: "),
    "truncated_zip": (lambda d: (d / "model_0.zip").write_bytes(b"PK\x03\x04" + bytes(100)), True, "BadZipFile"),
    "pickle_garbage": (
        lambda d: _rezip(d / "model_0.zip", lambda n, b: b"\x80\x04garbage" * 9 if n == "policy.pth" else b),
        True,
        "UnpicklingError",
    ),
    "zeroed_pth": (
        lambda d: _rezip(d / "model_0.zip", lambda n, b: bytes(len(b)) if n == "policy.pth" else b),
        True,
        "model_0.zip: not a loadable SB3 model",
    ),
    "meta_json": (lambda d: (d / "meta.json").write_text("{not json"), True, "meta.json: not valid JSON"),
    "meta_key": (lambda d: _drop_meta_key(d, "models"), True, "meta.json has no 'models' entry"),
    "npz": (lambda d: (d / "vecnormalize_0.npz").write_bytes(b"PK\x03\x04junk"), True, "vecnormalize_0.npz"),
    "no_model": (lambda d: (d / "model_0.zip").unlink(), True, "model_0.zip: no such model file"),
}


@pytest.mark.slow
@pytest.mark.parametrize("allow_pickle", [False, True])
@pytest.mark.parametrize("case", list(DAMAGED))
def test_a_damaged_model_is_one_line_naming_the_file(capsys, sb3_model, tmp_path, case, allow_pickle):
    import shutil

    # SB3's own loader (allow_pickle) reads data and the .pkl, not policy.pth alone or the .npz
    on_pickle_path = {"zeroed_policy": "model_0.zip", "truncated_zip": "model_0.zip", "meta_json": "meta.json"}
    on_pickle_path["no_model"] = "model_0.zip"
    if allow_pickle and case not in on_pickle_path:
        pytest.skip("SB3's loader does not read what this case damages")
    d = shutil.copytree(sb3_model / "final", tmp_path / "m")
    damage, legacy, needle = DAMAGED[case]
    if legacy:
        (d / "manifest.json").unlink()  # as saved before manifests: the loaders themselves must refuse it
    damage(d)
    argv = ["evaluate", "--agent", "sb3", "--agent-arg", f"path={d}", "--episodes", "1", "--seeds", "1"]
    if allow_pickle:
        argv += ["--agent-arg", "allow_pickle=True"]
        needle = on_pickle_path[case]
    _one_line_error(capsys, argv, needle)


BAD_TRAIN = [
    (["--set", "foo=1"], ["foo"]),
    (["--set", "n_robots=-1"], ["n_robots=-1"]),
    (["--set", "V1=0.0"], ["V1=", "w0"]),
    (["--hp", "hyperparams.gamma=abc"], ["hyperparams.gamma='abc'", "a number"]),
    (["--hp", "hyperparams.gamma=1.5"], ["hyperparams.gamma=1.5", "[0, 1]"]),
    (["--hp", "hyperparams.foo=1"], ["hyperparams.foo", "unknown"]),
    (["--hp", "n_envs=abc"], ["n_envs='abc'", "integer"]),
    (["--hp", "keep_checkpoints=0"], ["keep_checkpoints=0", ">= 1"]),
    (["--hp", "nonsense=1"], ["nonsense", "unknown"]),
    (["--hp", "reward_unit=0"], ["reward_unit=0 is invalid", "a number > 0"]),
    (["--hp", "reward_unit=true"], ["reward_unit=True is invalid", "a number > 0"]),
    (["--hp", "novalue"], ["novalue", "KEY=VALUE"]),
    (["--resume", "/nonexistent/run"], ["--resume", "not a directory"]),
]


@pytest.mark.parametrize("extra, needles", BAD_TRAIN, ids=[" ".join(x) for x, _ in BAD_TRAIN])
def test_bad_train_inputs_are_one_line_and_leave_no_run_directory(capsys, tmp_path, extra, needles):
    if extra[0] == "--hp" and "=" in extra[1] and "hyperparams." in extra[1]:
        pytest.importorskip("stable_baselines3")
    _one_line_error(capsys, ["train", "--algo", "ppo", "--out", str(tmp_path / "runs"), *extra], *needles)
    assert not (tmp_path / "runs").exists() or not list((tmp_path / "runs").iterdir())


@pytest.mark.slow
def test_a_resume_whose_checkpoints_are_all_damaged_is_one_line(capsys, sb3_model, tmp_path):
    import shutil

    run = shutil.copytree(sb3_model, tmp_path / "r")
    for ck in (run / "checkpoints").glob("step_*"):
        (ck / "model_0.zip").write_bytes(b"")
    _one_line_error(capsys, ["train", "--resume", str(run), "--allow-pickle"], "no checkpoint to resume from")


@pytest.mark.slow
def test_a_rounded_budget_says_so_in_one_line(capsys, tmp_path):
    pytest.importorskip("stable_baselines3")
    hp = ["n_envs=4", "hyperparams.n_steps=64", "hyperparams.batch_size=256", "eval_episodes=1"]
    argv = ["train", "--algo", "ppo", "--timesteps", "300", "--out", str(tmp_path), "--no-progress"]
    assert main([*argv, *[x for h in hp for x in ("--hp", h)]]) == 0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if "rollout" in ln]
    assert lines == [
        "[hmrc train] timesteps=300 rounds up to 512: SB3 stops only at the end of a rollout "
        "(256 env steps each: n_steps=64 x n_envs=4)"
    ], err
    meta = __import__("json").loads((tmp_path / "paper_ppo_centralised_s0" / "final" / "meta.json").read_text())
    assert meta["env_steps"] == 512  # as announced
