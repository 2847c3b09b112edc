"""``hmrc train --resume`` survives damaged checkpoints and a full disk (issue #13): it resumes from
the newest checkpoint that loads, warning about the damaged ones, and rewrites config.yaml only
after a checkpoint has loaded; a replay buffer that cannot be written does not end the run."""

from __future__ import annotations

import errno
import json
import shutil
import warnings
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from helpers import sigint_default

from train import sb3_trainer
from train.sb3_train import train

HP = [
    "n_envs=4",
    "hyperparams.learning_starts=100",
    "hyperparams.train_freq=4",
    "hyperparams.gradient_steps=1",
    "hyperparams.buffer_size=2000",
    "eval_freq=100000",
    "eval_episodes=1",
    "checkpoint_freq=200",
    "keep_checkpoints=3",
]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs")
    return train("td3", "centralised", "paper", 600, out=out, hp=HP, run_name="r")


def _steps(ck: Path) -> list[int]:
    return sorted(int(p.name[5:]) for p in ck.glob("step_*"))


def _truncate(p: Path) -> None:
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])


def _flip(p: Path) -> None:
    b = bytearray(p.read_bytes())
    b[len(b) // 2] ^= 0xFF
    p.write_bytes(bytes(b))


DAMAGE = {
    "truncated_model": lambda ck: _truncate(ck / "model_0.zip"),
    "empty_model": lambda ck: (ck / "model_0.zip").write_bytes(b""),
    "bit_flipped_model": lambda ck: _flip(ck / "model_0.zip"),
    "truncated_meta": lambda ck: _truncate(ck / "meta.json"),
    "truncated_replay_buffer": lambda ck: _truncate(ck / "replay_buffer_0.pkl"),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", [*DAMAGE, "deleted_latest", "garbage_latest"])
def test_resume_skips_a_damaged_checkpoint(run_dir: Path, tmp_path: Path, case: str) -> None:
    run = Path(shutil.copytree(run_dir, tmp_path / "r"))
    ck = run / "checkpoints"
    steps = _steps(ck)
    assert len(steps) >= 2, steps
    newest = ck / f"step_{steps[-1]:010d}"
    config = (run / "config.yaml").read_text()
    if case in DAMAGE:
        DAMAGE[case](newest)
    elif case == "deleted_latest":
        (ck / "latest").unlink()
    else:
        (ck / "latest").write_bytes(b"\x00../../etc\xff")
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        trainer = sb3_trainer.Trainer(json_safe_yaml(run), run, resume=True)
    skipped = [str(x.message) for x in w if "skipped damaged" in str(x.message)]
    if case in DAMAGE:
        assert trainer.resumed_from.name == f"step_{steps[-2]:010d}"  # the previous intact one
        assert skipped and newest.name in skipped[0]
    else:  # latest is only a hint: the newest intact checkpoint is found without it
        assert trainer.resumed_from == newest and not skipped
    assert trainer.env_steps == json.loads((trainer.resumed_from / "meta.json").read_text())["env_steps"]
    assert (run / "config.yaml").read_text() == config


def json_safe_yaml(run: Path) -> dict:
    import yaml

    return yaml.safe_load((run / "config.yaml").read_text())


def test_failed_resume_keeps_config(tmp_path: Path) -> None:
    run = train("td3", "centralised", "paper", 200, out=tmp_path, hp=HP, run_name="r")
    for p in (run / "checkpoints").glob("step_*"):
        (p / "model_0.zip").write_bytes(b"")  # every checkpoint damaged
    before = (run / "config.yaml").read_text()
    with pytest.raises(FileNotFoundError, match="none of them loads"):
        train("td3", "centralised", timesteps=400, resume=run, allow_pickle=True)
    assert (run / "config.yaml").read_text() == before


def test_full_disk_while_writing_replay_buffer_keeps_going(tmp_path: Path, monkeypatch) -> None:
    from stable_baselines3 import TD3

    def full(self, path):
        Path(path).write_bytes(b"partial")
        raise OSError(errno.ENOSPC, "No space left on device", path)

    monkeypatch.setattr(TD3, "save_replay_buffer", full)
    with pytest.warns(UserWarning, match="No space left"):
        run = train("td3", "centralised", "paper", 400, out=tmp_path, hp=HP, run_name="r")
    assert (run / "final" / "model_0.zip").exists()
    ck = run / "checkpoints"
    newest = ck / (ck / "latest").read_text().strip()
    assert (newest / "model_0.zip").exists() and not (newest / "replay_buffer_0.pkl").exists()
    assert json.loads((newest / "meta.json").read_text())["env_steps"] >= 400


@pytest.mark.slow
def test_kill_9_then_resume_from_a_time_based_checkpoint(tmp_path: Path) -> None:
    """checkpoint_freq far beyond the run: only the wall-clock checkpoints (every 0.6 s here) exist
    when the process is killed with SIGKILL; the resume continues from one of them."""
    import signal
    import subprocess
    import sys
    import time

    from train.cli import main

    hp = [*HP[:-2], "checkpoint_freq=100000000", "checkpoint_minutes=0.01"]
    argv = ["train", "--algo", "td3", "--timesteps", "100000000", "--out", str(tmp_path), "--run-name", "k"]
    cmd = [sys.executable, "-m", "train.cli", *argv, "--no-progress", *[x for h in hp for x in ("--hp", h)]]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ck = tmp_path / "k" / "checkpoints"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(ck.glob("step_*"))) < 2:
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    steps = _steps(ck)
    assert steps and steps[-1] > 0, "no time-based checkpoint before the kill"
    assert main(["train", "--resume", str(tmp_path / "k"), "--allow-pickle", "--timesteps", str(steps[-1] + 200)]) == 0
    meta = json.loads((tmp_path / "k" / "final" / "meta.json").read_text())
    assert meta["env_steps"] >= steps[-1] + 200


@pytest.mark.slow
def test_stale_temporary_checkpoints_are_removed_never_read(run_dir: Path, tmp_path: Path) -> None:
    """What a checkpoint killed mid-write leaves (.step_N.tmpPID, .step_N.oldPID, .latest.*.tmp) is
    never taken for a checkpoint, even a complete-looking newer one, and is removed at resume and at
    the next checkpoint."""
    run = Path(shutil.copytree(run_dir, tmp_path / "r"))
    ck = run / "checkpoints"
    newest = ck / f"step_{_steps(ck)[-1]:010d}"
    planted = [ck / ".step_9999999999.tmp4242", ck / ".step_0000000001.old4242", run / ".final.tmp4242"]
    for p in planted:
        shutil.copytree(newest, p)  # complete and loadable: only the name says it is not a checkpoint
    meta = json.loads((planted[0] / "meta.json").read_text())
    (planted[0] / "meta.json").write_text(json.dumps({**meta, "env_steps": 9999999999}))
    planted.append(ck / ".latest.x1y2z3.tmp")
    planted[-1].write_text("step_9999999999\n")
    trainer = sb3_trainer.Trainer(json_safe_yaml(run), run, resume=True)
    assert trainer.resumed_from == newest
    assert not [p for p in planted if p.exists()]
    shutil.copytree(newest, planted[0])
    trainer.checkpoint()
    assert not planted[0].exists() and [p.name for p in ck.iterdir() if p.name.startswith(".")] == []


@pytest.mark.slow
def test_ctrl_c_of_train_says_how_to_resume(tmp_path: Path) -> None:
    """SIGINT mid-training: a checkpoint, then one line naming it and the --resume command; exit 130,
    no traceback."""
    import signal
    import subprocess
    import sys
    import time

    argv = ["train", "--algo", "td3", "--timesteps", "100000000", "--out", str(tmp_path), "--run-name", "c"]
    cmd = [sys.executable, "-m", "train.cli", *argv, "--no-progress", *[x for h in HP for x in ("--hp", h)]]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=sigint_default)
    try:
        ck = tmp_path / "c" / "checkpoints"
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not list(ck.glob("step_*")):  # well into training
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    newest = (ck / "latest").read_text().strip()
    assert lines[-1].startswith("[hmrc train] interrupted at "), err
    assert f"checkpoint {ck / newest}" in lines[-1]
    assert lines[-1].endswith(f"continue with: hmrc train --resume {tmp_path / 'c'} --allow-pickle"), err
