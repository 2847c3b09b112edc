"""``hmrc train --resume`` survives damaged checkpoints and a full disk (issue #13): it resumes from
the newest checkpoint that loads, warning about the damaged ones, and rewrites config.yaml only
after a checkpoint has loaded; a replay buffer that cannot be written does not end the run."""

from __future__ import annotations

import errno
import json
import shutil
import signal
import sys
import warnings
import zipfile
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from helpers import start_train, wait_for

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
    from train.cli import main

    hp = [*HP[:-2], "checkpoint_freq=100000000", "checkpoint_minutes=0.01"]
    proc = start_train(tmp_path, "k", hp, capture=False)
    ck = tmp_path / "k" / "checkpoints"
    wait_for(lambda: len(_steps(ck)) >= 2, proc, "its second time-based checkpoint")
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    steps = _steps(ck)
    assert steps and steps[-1] > 0, "no time-based checkpoint before the kill"
    assert main(["train", "--resume", str(tmp_path / "k"), "--allow-pickle", "--timesteps", str(steps[-1] + 200)]) == 0
    meta = json.loads((tmp_path / "k" / "final" / "meta.json").read_text())
    assert meta["env_steps"] >= steps[-1] + 200


@pytest.mark.slow
def test_stale_temporary_checkpoints_are_removed_never_read(run_dir: Path, tmp_path: Path) -> None:
    """What a checkpoint killed mid-write or mid-delete leaves (.step_N.tmpPID, .step_N.delPID, .latest.*.tmp) is
    never taken for a checkpoint, even a complete-looking newer one, and is removed at resume and at
    the next checkpoint."""
    run = Path(shutil.copytree(run_dir, tmp_path / "r"))
    ck = run / "checkpoints"
    newest = ck / f"step_{_steps(ck)[-1]:010d}"
    planted = [ck / ".step_9999999999.tmp4242", ck / ".step_0000000001.del4242", run / ".final.tmp4242"]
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
@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_signal_saves_checkpoint(sig: str, tmp_path: Path) -> None:
    """A real Ctrl-C (or SIGTERM) in the middle of ``hmrc train``: a checkpoint, then one line naming
    it and the --resume command; exit 130, no traceback; the run resumes from that checkpoint. The
    signal goes once the first checkpoint is complete (``latest`` exists), whatever the machine's speed."""
    proc = start_train(tmp_path, "c", HP)
    ck = tmp_path / "c" / "checkpoints"
    try:
        wait_for((ck / "latest").exists, proc, "its first checkpoint")
        proc.send_signal(getattr(signal, sig))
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
    trainer = sb3_trainer.Trainer(json_safe_yaml(tmp_path / "c"), tmp_path / "c", resume=True)
    assert trainer.resumed_from == ck / newest and trainer.env_steps == int(newest[5:])


def _complete(d: Path) -> bool:
    """``d`` is a whole model directory: its meta.json and every model zip it lists read back intact."""
    try:
        for name in json.loads((d / "meta.json").read_text())["models"]:
            with zipfile.ZipFile(d / name) as z:
                if z.testzip() is not None:
                    return False
    except (OSError, ValueError, KeyError, zipfile.BadZipFile):
        return False
    return True


class _SignalAt:
    """Send this process a real SIGINT at the ``k``-th line event (any module) of the block, or
    with ``k=None`` only record the file of every line event (``files``)."""

    def __init__(self, k: int | None = None) -> None:
        self.k, self.files = k, []

    def _trace(self, frame, event, arg):
        if self.k is not None and len(self.files) >= self.k:
            return None
        if event == "line":
            self.files.append(Path(frame.f_code.co_filename).name)
            if len(self.files) == self.k:
                signal.raise_signal(signal.SIGINT)
        return self._trace

    def __enter__(self) -> _SignalAt:
        self.previous = sys.gettrace()  # (a coverage tool's, say: put back after)
        sys.settrace(self._trace)
        return self

    def __exit__(self, *exc) -> None:
        sys.settrace(self.previous)


def _interrupted(call, k: int) -> bool:
    """Whether ``call()`` with a SIGINT at its ``k``-th line event ends in KeyboardInterrupt."""
    try:
        with _SignalAt(k):
            call()
    except KeyboardInterrupt:
        return True
    return False


def _moments(call, files: tuple[str, ...], stride: int, others: int) -> list[int]:
    """Line events of ``call()`` to send a signal at: every ``stride``-th one in ``files`` (the code
    that writes, renames and deletes), and ``others`` spread over all the rest (torch, zipfile, json)."""
    call()  # the first call imports modules: the ones after it run the same lines
    with _SignalAt() as rec:
        call()
    ours = [k for k, f in enumerate(rec.files, 1) if f in files][::stride]
    return sorted({*ours, *range(1, len(rec.files), max(1, len(rec.files) // others))})


@pytest.mark.slow
def test_a_signal_at_any_moment_of_a_checkpoint_leaves_a_whole_one(run_dir: Path, tmp_path: Path) -> None:
    """Ctrl-C at any line of ``checkpoint()`` (filling the copy, renaming it in, ``latest``, deleting the
    oldest) or of ``save(best)``: KeyboardInterrupt comes out (at once, or once the renames are done),
    ``latest`` names a whole checkpoint, the previous one or the new one, every ``step_*`` is whole, and
    ``best/`` is the old or the new one, never missing. The next checkpoint (what ``hmrc train`` writes on
    Ctrl-C) is the new one."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # Python's, whatever pytest set
    try:
        run = Path(shutil.copytree(run_dir, tmp_path / "r"))
        ck = run / "checkpoints"
        trainer = sb3_trainer.Trainer(json_safe_yaml(run), run, resume=True)
        m = trainer.models[0]

        def bumped_checkpoint():
            m.num_timesteps += 4  # a new step: a new checkpoint name, and the oldest one deleted
            return trainer.checkpoint()

        for k in _moments(bumped_checkpoint, ("common.py", "sb3_trainer.py", "shutil.py"), 6, 10):
            before = (ck / "latest").read_text().strip()
            assert _interrupted(bumped_checkpoint, k), f"the signal at line event {k} was lost"
            name = f"step_{trainer.env_steps:010d}"
            latest = (ck / "latest").read_text().strip()
            assert latest in (before, name) and _complete(ck / latest), (k, latest)
            assert all(_complete(p) for p in ck.glob("step_*")), (k, sorted(p.name for p in ck.iterdir()))
            assert trainer.checkpoint() == ck / name and (ck / "latest").read_text().strip() == name
            assert _complete(ck / name)
        for k in _moments(lambda: trainer.save(run / "best"), ("common.py",), 2, 5):
            assert _interrupted(lambda: trainer.save(run / "best"), k), f"the signal at line event {k} was lost"
            assert _complete(run / "best"), (k, sorted(p.name for p in run.iterdir()))
    finally:
        signal.signal(signal.SIGINT, previous)


@pytest.fixture
def python_sigint():
    """Python's own Ctrl-C handler (KeyboardInterrupt) for the test, whatever the runner set."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def test_deferred_signals_hold_a_signal_at_any_moment_and_deliver_it_once(python_sigint) -> None:
    """A SIGINT at any line event of two nested blocks (and of their own set-up and clean-up) ends in
    exactly one KeyboardInterrupt, with the handlers and the module state as before; inside, the
    body runs to its end."""
    from train import common

    done = []

    def call():
        with common.deferred_signals():
            with common.deferred_signals():
                done.append(1)
            done.append(2)

    call()
    with _SignalAt() as rec:
        call()
    handlers = [signal.getsignal(s) for s in common.STOP_SIGNALS]
    for k in range(1, len(rec.files) + 1):
        assert _interrupted(call, k), f"the signal at line event {k} ({rec.files[k - 1]}) was lost"
        assert [signal.getsignal(s) for s in common.STOP_SIGNALS] == handlers and common._held is None, k
    with pytest.raises(KeyboardInterrupt):
        with common.deferred_signals():
            signal.raise_signal(signal.SIGINT)
            done.append("after the signal")
    assert done[-1] == "after the signal"
    with common.deferred_signals(reraise=False) as held:
        signal.raise_signal(signal.SIGINT)
    assert held == [signal.SIGINT]


def test_interrupt_before_training_says_there_is_no_checkpoint(tmp_path: Path, monkeypatch, capsys) -> None:
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("train.sb3_train.Trainer", interrupted)
    with pytest.raises(KeyboardInterrupt):
        train("td3", "centralised", "paper", 200, out=tmp_path, hp=HP, run_name="r")
    assert capsys.readouterr().err.strip() == "[hmrc train] interrupted before training: no checkpoint yet"


def test_a_second_signal_while_the_last_checkpoint_is_written_is_ignored(
    tmp_path: Path, monkeypatch, capsys, python_sigint
) -> None:
    """Ctrl-C, then Ctrl-C again while ``hmrc train`` writes its last checkpoint: it is written whole,
    and the one line says where; one KeyboardInterrupt comes out."""
    save = sb3_trainer.Trainer.save

    def learn(self, *args, **kwargs):
        raise KeyboardInterrupt

    def save_interrupted(self, *args, **kwargs):
        signal.raise_signal(signal.SIGINT)  # the second Ctrl-C, before the copy is written
        return save(self, *args, **kwargs)

    monkeypatch.setattr(sb3_trainer.Trainer, "learn", learn)
    monkeypatch.setattr(sb3_trainer.Trainer, "save", save_interrupted)
    with pytest.raises(KeyboardInterrupt):
        train("td3", "centralised", "paper", 200, out=tmp_path, hp=HP, run_name="r")
    ck = tmp_path / "r" / "checkpoints"
    assert (ck / "latest").read_text().strip() == "step_0000000000" and _complete(ck / "step_0000000000")
    lines = [ln for ln in capsys.readouterr().err.strip().splitlines() if ln.strip()]
    assert lines[-1].startswith("[hmrc train] interrupted at 0 env steps: checkpoint "), lines
    assert sum("interrupted" in ln for ln in lines) == 1, lines  # (before it: the rounded budget's line)


# ---------------------------------------------------------------------------------------------- faults (issue 28)
def _zero_inside_policy(model_zip: Path, n: int = 200) -> None:
    """Zero ``n`` bytes in the middle of ``policy.pth`` and re-zip: every CRC stays valid, so only the
    checkpoint's manifest (its SHA-256) can tell."""
    with zipfile.ZipFile(model_zip) as z:
        members = {i: z.read(i.filename) for i in z.infolist()}
    with zipfile.ZipFile(model_zip, "w") as z:
        for info, data in members.items():
            if info.filename == "policy.pth":
                mid = len(data) // 2
                data = data[:mid] + bytes(n) + data[mid + n :]
            z.writestr(info, data)
    with zipfile.ZipFile(model_zip) as z:
        assert z.testzip() is None  # the zip itself is sound


def _newest_verified(ck: Path) -> str:
    from agents.sb3_common import verify_manifest

    for s in reversed(_steps(ck)):
        with __import__("contextlib").suppress(ValueError):
            if verify_manifest(ck / f"step_{s:010d}") is None:
                return f"step_{s:010d}"
    raise AssertionError("no checkpoint verifies")


@pytest.mark.slow
@pytest.mark.parametrize("where", ["manifest", "latest"])
def test_a_full_disk_during_a_checkpoint_then_resume_takes_the_newest_whole_one(
    tmp_path: Path, monkeypatch, where: str
) -> None:
    """ENOSPC part-way through the third checkpoint (its files written, the manifest not: no
    checkpoint; or the checkpoint whole, ``latest`` not updated): the run stops with one OSError
    naming the file and the newest whole checkpoint, and --resume takes that one, not ``latest``."""
    calls = {"n": 0}
    real = sb3_trainer.write_manifest if where == "manifest" else sb3_trainer.atomic_write

    class _Unwritable(str):
        def encode(self, *a):  # inside atomic_write's write: what a full disk raises there, no file name
            raise OSError(errno.ENOSPC, "No space left on device")

    def full(path, *a):
        if where == "latest" and Path(path).name != "latest":
            return real(path, *a)
        calls["n"] += 1
        if calls["n"] == 3:
            if where == "latest":
                return real(path, _Unwritable(a[0]))
            raise OSError(errno.ENOSPC, "No space left on device")  # as torch / json raise it: no file name
        return real(path, *a)

    monkeypatch.setattr(sb3_trainer, "write_manifest" if where == "manifest" else "atomic_write", full)
    with pytest.raises(OSError, match="No space left on device") as info:
        train("td3", "centralised", "paper", 2000, out=tmp_path, hp=HP, run_name="r")
    monkeypatch.undo()
    run, ck = tmp_path / "r", tmp_path / "r" / "checkpoints"
    newest = _newest_verified(ck)
    named = "manifest.json" if where == "manifest" else "latest"
    assert info.value.filename and Path(info.value.filename).name == named, info.value
    if where == "manifest":
        assert f"the newest whole checkpoint is {newest}" in info.value.strerror
        assert not any(p.name.startswith(".") for p in ck.iterdir())  # the half checkpoint is gone
    else:
        assert (ck / "latest").read_text().strip() != newest  # latest is stale: it names an older one
    trainer = sb3_trainer.Trainer(json_safe_yaml(run), run, resume=True)
    assert trainer.resumed_from.name == newest
    assert newest in trainer.resume_note
    if where == "latest":
        assert "checkpoints/latest named step_" in trainer.resume_note


@pytest.mark.slow
@pytest.mark.parametrize("latest", ["older", "missing_step", "absent"])
def test_a_stale_latest_is_not_trusted(run_dir: Path, tmp_path: Path, latest: str) -> None:
    run = Path(shutil.copytree(run_dir, tmp_path / "r"))
    ck = run / "checkpoints"
    steps = _steps(ck)
    if latest == "older":
        (ck / "latest").write_text(f"step_{steps[0]:010d}\n")
    elif latest == "missing_step":
        (ck / "latest").write_text("step_9999999999\n")
    else:
        (ck / "latest").unlink()
    trainer = sb3_trainer.Trainer(json_safe_yaml(run), run, resume=True)
    assert trainer.resumed_from.name == f"step_{steps[-1]:010d}"
    why = {"older": f"latest named step_{steps[0]:010d}", "missing_step": "names no checkpoint that exists"}
    assert why.get(latest, "latest is missing") in trainer.resume_note, trainer.resume_note


@pytest.mark.slow
def test_zeroed_bytes_in_a_valid_zip_are_refused_and_rotation_keeps_the_resumed_checkpoint(
    run_dir: Path, tmp_path: Path
) -> None:
    run = Path(shutil.copytree(run_dir, tmp_path / "r"))
    ck = run / "checkpoints"
    steps = _steps(ck)
    damaged, good = ck / f"step_{steps[-1]:010d}", ck / f"step_{steps[-2]:010d}"
    _zero_inside_policy(damaged / "model_0.zip")
    cfg = json_safe_yaml(run)
    cfg["learner"]["keep_checkpoints"] = 2
    pattern = rf"resuming from {good.name}; skipped damaged.*{damaged.name}.*model_0.zip: .*manifest.json recorded"
    with pytest.warns(UserWarning, match=pattern):  # (re-zipped: the size differs; the same size: the SHA-256)
        trainer = sb3_trainer.Trainer(cfg, run, resume=True)
    assert trainer.resumed_from == good
    trainer.learn(trainer.env_steps + 200, progress=False)
    new = trainer.checkpoint()
    left = sorted(p.name for p in ck.glob("step_*"))
    assert good.name in left and new.name in left, left  # the resumed one and the newest: kept
    assert damaged.name not in left or damaged == new, left  # the damaged one did not keep a slot
    from agents.sb3_common import verify_manifest

    assert all(verify_manifest(ck / n) is None for n in left)


@pytest.mark.slow
def test_eval_csv_after_a_resume_is_monotone_and_best_is_rederived(tmp_path: Path) -> None:
    """Resuming from an older checkpoint drops eval.csv's later rows (their models are gone) and a
    best/ saved after it, saying so; the resumed run's file is monotone in steps."""
    import csv

    hp = [*HP[:5], "eval_freq=100", "eval_episodes=1", "checkpoint_freq=200", "keep_checkpoints=5"]
    run = train("td3", "centralised", "paper", 600, out=tmp_path, hp=hp, run_name="r")
    ck = run / "checkpoints"
    steps = _steps(ck)
    _zero_inside_policy(ck / f"step_{steps[-1]:010d}" / "model_0.zip")  # the newest: damaged
    S = steps[-2]
    best_before = json.loads((run / "best" / "meta.json").read_text())["env_steps"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trainer = sb3_trainer.Trainer(json_safe_yaml(run), run, resume=True)
    rows = list(csv.DictReader((run / "eval.csv").open()))
    assert rows and max(int(r["step"]) for r in rows) <= S
    assert f"eval.csv truncated to step {S}" in trainer.history_note
    assert (run / "best").exists() == (best_before <= S)
    if best_before > S:
        assert "best/ (from step" in trainer.history_note
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        train("td3", "centralised", timesteps=S + 400, resume=run, allow_pickle=True)
    steps_after = [int(r["step"]) for r in csv.DictReader((run / "eval.csv").open())]
    assert steps_after == sorted(steps_after) and steps_after[-1] >= S + 400, steps_after
    best = json.loads((run / "best" / "meta.json").read_text())["env_steps"]
    assert best in steps_after  # best/ is a model of the kept history


@pytest.mark.slow
def test_sigkill_before_any_scheduled_checkpoint_loses_at_most_one_rollout(tmp_path: Path) -> None:
    """checkpoint_freq and checkpoint_minutes far beyond the run: the first checkpoint still comes
    after the first rollout (n_envs x train_freq = 16 env steps here), so a kill -9 then loses at most
    that; the resume continues from it."""
    from train.cli import main

    hp = [*HP[:-2], "checkpoint_freq=100000000", "checkpoint_minutes=0"]
    proc = start_train(tmp_path, "k", hp, capture=False)
    ck = tmp_path / "k" / "checkpoints"
    wait_for(lambda: (ck / "latest").exists(), proc, "its first checkpoint")
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    steps = _steps(ck)
    assert steps and 0 < steps[0] <= 16, steps  # one rollout of TD3: 4 envs x train_freq 4
    assert main(["train", "--resume", str(tmp_path / "k"), "--allow-pickle", "--timesteps", str(steps[-1] + 100)]) == 0


@pytest.mark.slow
def test_a_long_rollout_still_checkpoints_within_the_first_minute(tmp_path: Path, monkeypatch) -> None:
    """PPO collects 8192 env steps before its first update here; the first checkpoint comes after
    FIRST_CHECKPOINT_SECONDS (60 s; 0.2 s in this test) instead, in the middle of that rollout."""
    seen: list[int] = []
    real = sb3_trainer.Trainer.checkpoint

    def record(self):
        seen.append(self.env_steps)
        return real(self)

    monkeypatch.setattr(sb3_trainer, "FIRST_CHECKPOINT_SECONDS", 0.2)
    monkeypatch.setattr(sb3_trainer.Trainer, "checkpoint", record)
    hp = ["n_envs=4", "hyperparams.n_steps=2048", "hyperparams.batch_size=512", "hyperparams.n_epochs=1"]
    hp += ["eval_freq=100000", "eval_episodes=1", "checkpoint_freq=100000000", "checkpoint_minutes=0"]
    train("ppo", "centralised", "paper", 8192, out=tmp_path, hp=hp, run_name="p")
    assert seen and 0 < seen[0] < 8192, seen


def test_the_manifest_catches_damage_that_keeps_a_file_s_size(tmp_path: Path) -> None:
    from agents.sb3_common import verify_manifest, write_manifest

    d = tmp_path / "m"
    d.mkdir()
    (d / "policy.pth").write_bytes(bytes(range(256)) * 8)
    (d / "meta.json").write_text("{}")
    write_manifest(d)
    assert verify_manifest(d) is None
    b = bytearray((d / "policy.pth").read_bytes())
    b[1000:1200] = bytes(200)  # 200 zeroed bytes, same size
    (d / "policy.pth").write_bytes(bytes(b))
    with pytest.raises(ValueError, match=r"policy\.pth: SHA-256 differs from the one manifest\.json recorded"):
        verify_manifest(d)
    (d / "policy.pth").unlink()
    with pytest.raises(ValueError, match=r"policy\.pth: missing"):
        verify_manifest(d)
    (d / "manifest.json").unlink()
    assert verify_manifest(d) == "no manifest"  # saved before manifests: only loading it can tell
