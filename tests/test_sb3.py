"""Stable-Baselines3 baselines: every mode trains, saves, resumes and acts as an agent, in the env's units."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from helpers import episode_cost

from agents import EnvConfig, make_agent
from agents.sb3_common import write_manifest
from hmrc_env import parallel_env
from train import sb3_train
from train.cli import main as hmrc
from train.sb3_train import train


def main(argv: list[str]) -> int:
    """``hmrc train argv`` through the dispatcher (which turns library errors into one line, exit 2)."""
    return hmrc(["train", *argv])


# Small budgets: rollouts of 8 envs x 32 steps, off-policy updates from step 200.
FAST = {
    "ppo": ["n_envs=8", "hyperparams.n_steps=32", "hyperparams.batch_size=64", "hyperparams.n_epochs=2"],
    "a2c": ["n_envs=8", "hyperparams.n_steps=8"],
    "sac": ["n_envs=4", "hyperparams.learning_starts=200", "hyperparams.train_freq=4", "hyperparams.gradient_steps=2"],
    "td3": ["n_envs=4", "hyperparams.learning_starts=200", "hyperparams.train_freq=4", "hyperparams.gradient_steps=2"],
    "ddpg": ["n_envs=4", "hyperparams.learning_starts=200", "hyperparams.train_freq=4", "hyperparams.gradient_steps=2"],
}
SMALL = ["eval_freq=256", "checkpoint_freq=256", "eval_episodes=2"]


def _rows(run_dir: Path) -> list[dict[str, str]]:
    with (run_dir / "eval.csv").open() as f:
        return list(csv.DictReader(f))


# ------------------------------------------------------------------------------------------------ CLI
@pytest.mark.parametrize(
    "argv",
    [
        ["--algo", "dqn"],
        ["--algo", "ppo", "--mode", "anarchy"],
        ["--algo", "ppo", "--scenario", "nowhere"],
        ["--algo", "ppo", "--bogus-option", "1"],
        ["--algo", "ppo", "--hp", "no_such_key=1"],
        ["--algo", "ppo", "--set", "no_such_field=1"],
        ["--mode", "shared"],  # no --algo
    ],
)
def test_cli_rejects_invalid(argv: list[str], tmp_path: Path, capsys) -> None:
    assert main([*argv, "--out", str(tmp_path), "--timesteps", "10"]) == 2
    assert not any(tmp_path.iterdir())  # nothing is created for a bad command
    err = capsys.readouterr().err
    assert "valid" in err or "invalid choice" in err or "required" in err or "unrecognized" in err


def test_cli_lists_valid_algos(capsys) -> None:
    assert main(["--algo", "dqn"]) == 2
    err = capsys.readouterr().err
    assert all(a in err for a in ("ppo", "sac", "td3", "a2c", "ddpg"))


# ------------------------------------------------------------------------------------------------ modes
@pytest.mark.slow
@pytest.mark.parametrize(
    ("algo", "mode", "extra"),
    [
        ("ppo", "centralised", []),
        ("sac", "shared", ["frame_stack=3", "norm_obs=true", "norm_reward=true"]),
        ("td3", "independent", ["rounds=2", "frame_stack=2", "norm_obs=true"]),
        ("a2c", "shared", []),
        ("ddpg", "centralised", []),
    ],
)
def test_mode_trains_saves_and_acts_as_agent(algo: str, mode: str, extra: list[str], tmp_path: Path) -> None:
    run = train(algo, mode, "paper", 512, seed=1, out=tmp_path, hp=[*FAST[algo], *SMALL, *extra])
    cfg = (run / "config.yaml").read_text()
    assert f"algo: {algo}" in cfg and f"mode: {mode}" in cfg
    meta = json.loads((run / "final" / "meta.json").read_text())
    assert meta["env_steps"] >= 512 and meta["mode"] == mode
    n_models = 2 if mode == "independent" else 1
    assert len(meta["models"]) == n_models
    assert all((run / "final" / m).exists() for m in meta["models"])
    if "norm_obs=true" in extra:
        assert all((run / "final" / v).exists() for v in meta["vecnormalize"])
    assert list((run / "tb").iterdir()), "no TensorBoard logs"
    rows = _rows(run)
    assert rows[0]["step"] == "0" and int(rows[-1]["step"]) == meta["env_steps"]
    assert all(np.isfinite(float(r["J_ratio"])) and float(r["J_ratio"]) >= 1.0 - 1e-9 for r in rows)
    # The evaluator's route: make_agent("sb3", path=run_dir) through the protocol in the ParallelEnv,
    # with the same VecNormalize statistics and frame stack, gives the trainer's own final evaluation.
    agent = make_agent("sb3", path=run)
    J = episode_cost(agent)
    assert J == pytest.approx(float(rows[-1]["J"]), rel=1e-5)


def test_controller_replays_training_pipeline(tmp_path: Path) -> None:
    """What the Controller feeds the model for raw SI observations equals what the training VecEnv
    stack emits (the env's normalize=True units, the tracking error, frame stack with resets at the
    horizon, VecNormalize), and its forces are the env's for the same actions."""
    from hmrc_env.integrations.sb3 import JointVecEnv

    run = {
        "algo": "ppo",
        "mode": "centralised",
        "scenario": "paper",
        "env": {"horizon": 0.5},
        "seed": 0,
        "timesteps": 0,
        "learner": sb3_train.load_config("ppo", hp=[*FAST["ppo"], "frame_stack=3", "norm_obs=true"]),
    }
    tr = sb3_train.Trainer(run, tmp_path)
    stack = tr.envs[0]
    raw = JointVecEnv("paper", 8, horizon=0.5)  # SI units
    force = tr.scaling.force
    assert force.tolist() == pytest.approx([10 * 0.1**0.5, 10.0])  # the env's per-robot scales on paper
    rng = np.random.default_rng(0)
    o_stack, o_raw = stack.reset(), raw.reset()
    for _ in range(120):  # past two horizons: the stack clears at episode starts
        a = rng.uniform(-1.5, 1.5, (8, 2)).astype(np.float32)
        o_stack, _, done, _ = stack.step(a)
        o_raw, _, done_raw, _ = raw.step(force * np.clip(a, -1, 1))
        assert (done == done_raw).all()
    ctrl = tr.controllers()[0]  # frozen copy of the statistics the stack has now
    stack.training = False
    ctrl.reset()
    # Replay an episode from its start through both.
    o_stack, o_raw = stack.reset(), raw.reset()
    f = ctrl.features(o_raw, np.ones(8, bool))
    assert f.shape == (8, 3 * (5 + 1))  # three frames of [y, forces, x - w1]
    np.testing.assert_allclose(f, o_stack, rtol=1e-5, atol=1e-5)
    for _ in range(60):
        a = rng.uniform(-1, 1, (8, 2)).astype(np.float32)
        o_stack, _, done, _ = stack.step(a)
        o_raw, *_ = raw.step(force * a)
        f = ctrl.features(o_raw, done)
        np.testing.assert_allclose(f, o_stack, rtol=1e-5, atol=1e-5)
    u = ctrl(o_raw, np.zeros(8, bool))  # newtons, within the env's scales
    assert u.shape == (8, 2) and (np.abs(u) <= force + 1e-12).all()


@pytest.mark.parametrize("key", ["action_scale", "reward_scale", "obs_scale"])
def test_removed_units_keys_fail_in_one_line(key: str, tmp_path: Path, capsys) -> None:
    """Configs of the former learner units (--hp, a config file, a run's config.yaml on --resume)
    name the key and what replaced it; nothing is created."""
    assert main(["--algo", "ppo", "--hp", f"{key}=10", "--out", str(tmp_path / "o"), "--timesteps", "10"]) == 2
    err = capsys.readouterr().err
    assert f"{key!r} was removed" in err and "force_scale" in err and "Traceback" not in err
    (tmp_path / "c.yaml").write_text(f"common:\n  {key}: 10\n")
    assert main(["--algo", "ppo", "--config", str(tmp_path / "c.yaml"), "--out", str(tmp_path / "o")]) == 2
    assert f"{key!r} was removed" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    (tmp_path / "old").mkdir()
    learner = sb3_train.load_config("ppo") | {key: 10}
    import yaml

    (tmp_path / "old" / "config.yaml").write_text(yaml.safe_dump({"algo": "ppo", "learner": learner}))
    assert main(["--resume", str(tmp_path / "old"), "--allow-pickle"]) == 2
    assert f"{key!r} was removed" in capsys.readouterr().err


def test_privileged_state_observation(tmp_path: Path) -> None:
    run = train("ppo", "centralised", "paper", 256, out=tmp_path, hp=[*FAST["ppo"], *SMALL], observation="state")
    agent = make_agent("sb3", path=run)
    assert episode_cost(agent, observation="state") == pytest.approx(float(_rows(run)[-1]["J"]), rel=1e-5)
    with pytest.raises(ValueError, match="observation"):
        episode_cost(agent)  # trained on z, handed y


def test_agent_rejects_mismatched_env(tmp_path: Path) -> None:
    run = train("ppo", "centralised", "paper", 256, out=tmp_path, hp=[*FAST["ppo"], *SMALL])
    agent = make_agent("sb3", path=run)
    env = parallel_env("paper", n_robots=3)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="n_robots"):
        agent.reset(0, EnvConfig.from_env(env))
    # A model's units are rebuilt from meta.json and checked against the arrays recorded there;
    # a model saved with the former learner units (no scaling entry) is refused in one line.
    final = run / "final"
    meta = json.loads((final / "meta.json").read_text())
    assert meta["scaling"]["force_scale"] is None and meta["scaling"]["reward_unit"] == "step"
    for bad, match in [
        ({**meta, "scaling": {**meta["scaling"], "force": [10.0, 10.0]}}, r"scaling\.force=\[10\.0, 10\.0\] differs"),
        ({k: v for k, v in meta.items() if k != "scaling"} | {"action_scale": 10.0}, r"former units \(action_scale"),
    ]:
        (final / "meta.json").write_text(json.dumps(bad))
        write_manifest(final)
        with pytest.raises(ValueError, match=match):
            make_agent("sb3", path=final)


@pytest.mark.slow
# ------------------------------------------------------------------------------------------------ runs
def test_same_seed_same_result(tmp_path: Path) -> None:
    runs = [train("ppo", "shared", "paper", 512, seed=3, out=tmp_path, hp=[*FAST["ppo"], *SMALL]) for _ in range(2)]
    a, b = (_rows(r) for r in runs)
    assert [r["J"] for r in a] == [r["J"] for r in b]
    other = train("ppo", "shared", "paper", 512, seed=4, out=tmp_path, hp=[*FAST["ppo"], *SMALL])
    assert [r["J"] for r in _rows(other)] != [r["J"] for r in a]


@pytest.mark.slow
@pytest.mark.parametrize(("algo", "mode"), [("td3", "centralised"), ("ppo", "independent")])
def test_interrupt_checkpoints_and_resume_continues(algo: str, mode: str, tmp_path: Path, monkeypatch) -> None:
    # Ctrl-C arrives in the middle of training (at the third evaluation).
    calls = {"n": 0}
    original = sb3_train.Trainer.evaluate

    def interrupting(self):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return original(self)

    monkeypatch.setattr(sb3_train.Trainer, "evaluate", interrupting)
    hp = [*FAST[algo], *SMALL, "rounds=2"]
    with pytest.raises(KeyboardInterrupt):
        train(algo, mode, "paper", 2048, seed=0, out=tmp_path, hp=hp, run_name="r")
    monkeypatch.setattr(sb3_train.Trainer, "evaluate", original)
    run = tmp_path / "r"
    latest = run / "checkpoints" / (run / "checkpoints" / "latest").read_text().strip()
    done = json.loads((latest / "meta.json").read_text())["env_steps"]
    assert 0 < done < 2048
    assert not (run / "final").exists()
    if algo == "td3":
        assert (latest / "replay_buffer_0.pkl").exists()
    assert not list(run.glob("**/.*tmp*")), "temporary files left behind"

    assert main(["--resume", str(run), "--allow-pickle", "--timesteps", "2560", "--no-progress"]) == 0
    meta = json.loads((run / "final" / "meta.json").read_text())
    assert 2560 <= meta["env_steps"] < 2560 + 512
    steps = [int(r["step"]) for r in _rows(run)]
    assert steps == sorted(steps) and steps[0] == 0 and steps.count(0) == 1  # no restart from zero
    if algo == "td3":
        from stable_baselines3 import TD3

        m = TD3.load(run / "final" / "model_0.zip")
        assert m.num_timesteps == meta["env_steps"]


def test_eval_csv_times_and_old_columns_on_resume(tmp_path: Path) -> None:
    """eval.csv carries cumulative CPU and wall seconds; a resumed run whose file predates a column
    keeps the columns it started with, so every row still lines up with its header."""
    hp = [*FAST["ppo"], *SMALL]
    run = train("ppo", "centralised", "paper", 768, seed=0, out=tmp_path, hp=hp, run_name="t")
    rows = _rows(run)
    cpu = [float(r["cpu_time"]) for r in rows]
    assert cpu == sorted(cpu) and cpu[-1] > 0
    lines = (run / "eval.csv").read_text().splitlines()
    head = lines[0].split(",")
    i = head.index("cpu_time")
    old = [",".join(c for j, c in enumerate(line.split(",")) if j != i) for line in lines]
    (run / "eval.csv").write_text("\n".join(old) + "\n")  # a file written before cpu_time existed
    assert main(["--resume", str(run), "--allow-pickle", "--timesteps", "1280", "--no-progress"]) == 0
    with (run / "eval.csv").open() as f:
        table = list(csv.reader(f))
    assert "cpu_time" not in table[0] and len(table) > len(lines)
    assert all(len(r) == len(table[0]) for r in table)
    steps = [int(r[table[0].index("step")]) for r in table[1:]]
    assert steps == sorted(steps) and steps[-1] >= 1280


# ------------------------------------------------------------------------------------------------ learning
@pytest.mark.slow
def test_learning_improves_on_paper(tmp_path: Path) -> None:
    """The documented best configuration (SAC, centralised, defaults of sb3_config.yaml), on a CI budget
    of 24k env steps (~30 s of CPU), must clearly beat its initial policy (measured: 2.23 -> 1.48
    at 16k -> 1.09 at 24k)."""
    run = train("sac", "centralised", "paper", 24_000, seed=0, out=tmp_path, hp=["eval_freq=4000"])
    rows = _rows(run)
    first, last = float(rows[0]["J_ratio"]), float(rows[-1]["J_ratio"])
    assert first > 2.0  # the untrained policy is about as bad as no help at all (J_zero/J* = 2.27)
    assert last < 1.3 and last < first - 0.7, rows
    assert float(rows[-1]["score"]) > 0.5


def test_cli_set_is_an_env_override_and_hp_a_learner_key(tmp_path: Path) -> None:
    """``hmrc train --set`` sets an HMRCParams field (a Python literal, as in evaluate); ``--hp`` a
    learner key of sb3_config.yaml (YAML)."""
    argv = ["--algo", "ppo", "--timesteps", "64", "--out", str(tmp_path), "--run-name", "o", "--no-progress"]
    hp = [x for s in [*FAST["ppo"], *SMALL, "norm_obs=true"] for x in ("--hp", s)]
    assert main([*argv, "--set", "horizon=0.5", "--set", "R=(0.02, 0.002)", *hp]) == 0
    import yaml

    run = yaml.safe_load((tmp_path / "o" / "config.yaml").read_text())
    assert run["env"] == {"horizon": 0.5, "R": [0.02, 0.002]}
    assert run["learner"]["norm_obs"] is True and run["learner"]["n_envs"] == 8
    meta = json.loads((tmp_path / "o" / "final" / "meta.json").read_text())
    assert meta["env"]["horizon"] == 0.5


def test_wall_clock_budget_stops_and_saves(tmp_path: Path) -> None:
    argv = ["--algo", "ppo", "--timesteps", "1000000", "--out", str(tmp_path), "--run-name", "w", "--no-progress"]
    assert main([*argv, "--max-minutes", "0.02", *[x for s in [*FAST["ppo"], *SMALL] for x in ("--hp", s)]]) == 0
    meta = json.loads((tmp_path / "w" / "final" / "meta.json").read_text())
    assert 0 < meta["env_steps"] < 1_000_000 and meta["wall_time"] < 30


@pytest.mark.parametrize("obs_unit", ["start", "rms"])
def test_the_tracking_error_feature_is_x_minus_v2_w1_in_units_of_its_zero_force_rms(obs_unit) -> None:
    from agents.sb3_common import TrackingError
    from hmrc_env import parallel_env

    env = parallel_env("paper", normalize=True, obs_unit=obs_unit)
    si = parallel_env("paper")
    feature = TrackingError(env.params, "output", env.scaling)
    obs, _ = env.reset(seed=0)
    raw, _ = si.reset(seed=0)
    e, e_si = [], []
    while env.agents:
        e.append(float(feature(obs["robot_0"][None])[0, -1]))
        y = raw["robot_0"].astype(float)
        e_si.append(y[1] - float(np.asarray(env.params.V2).ravel()[0]) * y[2])  # x - V2 w1 [m]
        zero = {a: np.zeros(1, np.float32) for a in env.agents}
        obs, raw = env.step(zero)[0], si.step(zero)[0]
    assert np.sqrt(np.mean(np.square(e))) == pytest.approx(1.0, rel=1e-5)
    unit = np.sqrt(np.mean(np.square(e_si)))
    np.testing.assert_allclose(np.array(e) * unit, e_si, rtol=1e-5, atol=1e-7)  # float32 inputs of ~0.2 m
