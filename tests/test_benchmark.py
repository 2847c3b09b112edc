"""``hmrc benchmark`` (issue #6): the plan, both executors, resumption, determinism, the report.

Small on purpose: half-second episodes (``horizon=0.5``), a stand-in agent and a stand-in online
learner defined here (the workers import this module by the registry's import path), two scenarios.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest
import yaml
from helpers import sigint_default

from agents import Agent, EnvConfig, register_agent
from hmrc_env import scenario_names
from train import benchmark as bm
from train.evaluate import evaluate

FAIL_VAR = "HMRC_TEST_STANDIN_FAIL"  # "interrupt:<seed>" or "error:<seed>": the stand-in fails on that run seed
HORIZON = {"horizon": 0.5}


class StandIn(Agent):
    """A proportional-derivative pull toward the robots' reference, split equally (no hidden state)."""

    name: ClassVar[str] = "standin"

    def __init__(self, gain: float = 200.0) -> None:
        self.gain = float(gain)

    def reset(self, seed: int | None, config: EnvConfig, env: Any = None) -> None:
        self.config = config
        kind, _, s = os.environ.get(FAIL_VAR, "").partition(":")
        if kind and seed == int(s):
            raise (KeyboardInterrupt if kind == "interrupt" else RuntimeError)(f"stand-in told to fail on seed {s}")

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        c, d = self.config, self.config.dim
        o = np.asarray(observations[c.agents[0]], dtype=float)
        f = (self.gain * (c.V2 @ o[2 * d : c.n_y] - o[d : 2 * d]) - np.sqrt(self.gain) * o[:d]) / c.n_robots
        return {a: f.astype(np.float32) for a in c.agents}


class StandInLearner(StandIn):
    """An online "learner": its gain grows by half after every episode while ``learning``."""

    name: ClassVar[str] = "standin_learner"

    def __init__(self, gain: float = 20.0) -> None:
        super().__init__(gain)
        self.learning = True
        self._started = False

    def reset(self, seed: int | None, config: EnvConfig, env: Any = None) -> None:
        super().reset(seed, config, env)
        if self._started and self.learning:
            self.gain *= 1.5
        self._started = True

    def diagnostics(self) -> dict[str, Any]:
        return {"gain": self.gain, "diverged": False}


register_agent("standin", f"{__name__}:StandIn")
register_agent("standin_learner", f"{__name__}:StandInLearner")

PRESETS = {
    "entries": {
        "standin": {"agent": "standin"},
        "standin_learner": {"agent": "standin_learner", "learner": "online"},
        "impedance": {"agent": "impedance"},
        "optimum": {"agent": "optimum"},
        "zero": {"agent": "zero"},
        "sb3_tiny": {
            "agent": "sb3",
            "learner": "sb3",
            "algo": "ppo",
            "mode": "centralised",
            "hp": [
                "n_envs=4",
                "hyperparams.n_steps=32",
                "hyperparams.batch_size=64",
                "hyperparams.n_epochs=1",
                "eval_freq=128",
                "eval_episodes=1",
                "checkpoint_freq=100000",
            ],
        },
    },
    "presets": {
        "short": {
            "agents": ["standin", "standin_learner", "impedance", "optimum"],
            "scenarios": ["paper", "randomized_human"],
            "seeds": 2,
            "episodes": 2,
            "train_episodes": 3,
            "sb3_timesteps": 256,
        },
        "full": {"agents": ["zero"], "scenarios": "all", "seeds": 1, "episodes": 1},
    },
}


@pytest.fixture(scope="module")
def presets(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("presets") / "presets.yaml"
    path.write_text(yaml.safe_dump(PRESETS))
    return path


@pytest.fixture(scope="module")
def cells(presets: Path) -> list[bm.Cell]:
    return bm.plan_cells(overrides=HORIZON, presets_file=presets)


@pytest.fixture(scope="module")
def process_run(cells: list[bm.Cell], tmp_path_factory: pytest.TempPathFactory) -> bm.BenchmarkRun:
    """The default (test) preset, run once by the local process pool."""
    out = tmp_path_factory.mktemp("process")
    run = bm.run_benchmark(cells, out, executor="process", workers=2)
    assert not run.failed and not run.interrupted
    bm.write_report(out, cells, command="hmrc benchmark (test)")
    return run


def _results(out: Path, cells: list[bm.Cell]) -> dict[str, dict[str, Any]]:
    return {c.key: r for c in cells if (r := bm.load_result(out / "cells", c)) is not None}


def _cell(cells: list[bm.Cell], entry: str, scenario: str, seed: int) -> bm.Cell:
    return next(c for c in cells if (c.entry, c.scenario, c.seed) == (entry, scenario, seed))


# ------------------------------------------------------------------------------------------------ the plan
def test_plan_of_the_real_presets() -> None:
    short = bm.plan_cells()
    assert {c.entry for c in short} >= {"zero", "impedance", "load_sharing", "optimum", "optimum_output", "adp"}
    assert {c.entry for c in short} >= {"adp_tuned", "sb3_ppo"}
    assert len(short) == len({c.key for c in short}), "cell keys must be unique"
    assert [c.key for c in bm.plan_cells()] == [c.key for c in short], "keys must be stable"
    full = bm.plan_cells(preset="full")
    n_seeds = lambda cs: len({c.seed for c in cs})  # noqa: E731
    assert n_seeds(full) > n_seeds(short) and full[0].episodes > short[0].episodes
    assert {c.scenario for c in full} == {c.scenario for c in short} == set(scenario_names())
    assert max(c.sb3["timesteps"] for c in full if c.sb3) > max(c.sb3["timesteps"] for c in short if c.sb3)


def test_learning_curve_spacing_follows_curve_points() -> None:
    """About `curve_points` frozen evaluations along training: online learners every
    ceil(train_episodes / points) episodes, SB3 an eval_freq of ceil(timesteps / points)."""
    from train.benchmark.plan import curve_evaluations

    short = {c.entry: c for c in bm.plan_cells(["adp", "sb3_ppo"], ["paper"], [0])}  # 2 points, 5 episodes
    # before training and after episode 3 (after 5, the last, the point is the first evaluation episode)
    assert short["adp"].eval_every == 3 and curve_evaluations(short["adp"]) == 2
    steps = short["sb3_ppo"].sb3["timesteps"]
    assert f"eval_freq={-(-steps // 2)}" in short["sb3_ppo"].sb3["hp"] and short["sb3_ppo"].eval_every == 0
    assert curve_evaluations(short["sb3_ppo"]) == 2 + 2  # before, every 12,500 steps of 25,000, and at the end
    cs = {c.entry: c for c in bm.plan_cells(["adp", "sb3_ppo"], ["paper"], [0], train_episodes=7, curve_points=3)}
    assert cs["adp"].eval_every == 3 and curve_evaluations(cs["adp"]) == 1 + 2  # before, after 3 and 6 (7: the eval)
    assert f"eval_freq={-(-steps // 3)}" in cs["sb3_ppo"].sb3["hp"]
    none = bm.plan_cells(["adp", "sb3_ppo"], ["paper"], [0], curve_points=0)
    assert [c.eval_every for c in none] == [0, 0] and not any("eval_freq" in h for h in none[1].sb3["hp"])
    with pytest.raises(ValueError, match="curve_points=-1 is invalid"):
        bm.plan_cells(["adp"], ["paper"], [0], curve_points=-1)


def test_keys_follow_configuration_and_code(presets: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A finished cell is reused only for the same resolved configuration and the same source code."""
    base = bm.plan_cells(["standin"], ["paper"], [0], 1, presets_file=presets)[0]
    assert bm.plan_cells(["standin"], ["paper"], [0], 2, presets_file=presets)[0].key != base.key
    assert bm.plan_cells(["standin"], ["paper"], [0], 1, overrides=HORIZON, presets_file=presets)[0].key != base.key
    monkeypatch.setattr(bm.plan, "code_fingerprint", lambda modules: "edited")
    assert bm.plan_cells(["standin"], ["paper"], [0], 1, presets_file=presets)[0].key != base.key


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"agents": ["optimum", "no_such_agent"]}, "valid names are"),
        ({"scenarios": "paper,atlantis"}, "valid names are"),
        ({"overrides": {"no_such_field": 1}}, "valid names are"),
        ({"preset": "medium"}, "valid presets are"),
    ],
)
def test_bad_names_are_rejected_with_the_valid_ones(kwargs: dict[str, Any], message: str) -> None:
    with pytest.raises((ValueError, TypeError), match=message) as e:
        bm.plan_cells(**kwargs)
    if "agents" in kwargs:
        assert "optimum" in str(e.value) and "adp_tuned" in str(e.value) and "sb3_ppo" in str(e.value)
    if "scenarios" in kwargs:
        assert "randomized_human" in str(e.value)


def test_cli_rejects_bad_names_before_any_work(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["--agents", "optimum,nope"], ["--scenarios", "nowhere"], ["--executor", "dask"]):
        with pytest.raises(SystemExit) as e:
            bm.main([*argv, "--out", str(tmp_path / "out")])
        assert e.value.code == 2
        err = capsys.readouterr().err
        assert "valid names are" in err or "invalid choice" in err
    assert not (tmp_path / "out").exists(), "nothing may run or be written"


def test_help_documents_every_option() -> None:
    text = bm.build_parser().format_help()
    for opt in ("--agents", "--scenarios", "--seeds", "--episodes", "--out", "--workers", "--full", "--executor"):
        assert opt in text
    for opt in ("--address", "--resume", "--fresh", "--train-episodes", "--sb3-timesteps", "--curve-points", "--set"):
        assert opt in text


# ------------------------------------------------------------------------------------------------ running
def test_table_matches_the_evaluator(process_run: bm.BenchmarkRun, cells: list[bm.Cell]) -> None:
    out = process_run.out
    assert len(process_run.ran) == len(cells) and not process_run.skipped
    res = _results(out, cells)
    # a fixed agent: the evaluator on the same seeds, directly
    direct = evaluate("impedance", "randomized_human", [0, 1], 2, HORIZON, plot=False)
    rows = [r for s in (0, 1) for r in res[_cell(cells, "impedance", "randomized_human", s).key]["rows"]]
    assert [r["J"] for r in rows] == [r["J"] for r in direct.episodes]
    summary = {(s["scenario"], s["agent"]): s for s in bm.summarise(cells, res)}
    row = summary[("randomized_human", "impedance")]
    assert row["J_ratio_mean"] == pytest.approx(direct.summary["J_ratio_mean"], rel=1e-12)
    table = (out / "tables" / "randomized_human.md").read_text()
    line = next(ln for ln in table.splitlines() if ln.startswith("| `impedance`"))
    assert f"| {direct.summary['J_ratio_mean']:.4f} |" in line
    # an online learner: train on the training seed, freeze, evaluate on the cell's seed
    c = _cell(cells, "standin_learner", "paper", 1)
    agent = StandInLearner()
    train = evaluate(agent, "paper", [bm.TRAIN_SEED_OFFSET + 1], c.train_episodes, HORIZON, plot=False)
    agent.learning = False
    ev = evaluate(agent, "paper", [1], c.episodes, HORIZON, plot=False)
    got = res[c.key]
    assert [r["J"] for r in got["rows"] if r["phase"] == "train"] == [r["J"] for r in train.episodes]
    assert [r["J"] for r in got["rows"] if r["phase"] == "eval"] == [r["J"] for r in ev.episodes]
    assert got["train_env_steps"] == train.summary["total_env_steps"] == 3 * 50
    curve = got["learning_curve"]
    assert [p["J_ratio"] for p in curve if p["phase"] == "train"] == [r["J_ratio"] for r in train.episodes]
    frozen = [p for p in curve if p["phase"] == "frozen"]
    assert [p["env_steps"] for p in frozen] == [0, 50, 100, 150]  # before training and after every episode
    first_eval = next(r for r in got["rows"] if r["phase"] == "eval")
    assert frozen[-1]["J_ratio"] == first_eval["J_ratio"]  # the same seed and policy: the same number
    wall = [p["wall_time"] for p in curve]
    assert np.all(np.diff(wall) > 0) and wall[-1] <= got["train_wall_time"]
    assert got["diagnostics"]["gain"] == pytest.approx(20.0 * 1.5**2)  # grown at the 2nd and 3rd training reset


@pytest.mark.parametrize("entry", ["adp", "adp_q"])
def test_learning_curve_leaves_training_unchanged(entry: str) -> None:
    """The frozen evaluations play deep copies: with or without them the learner trains on the same
    episodes and random streams (probing included), so every training and evaluation episode is
    bit-identical, and the curve's last frozen point is the tables' first evaluation episode."""
    from train.benchmark.cell import run_cell

    cell = bm.plan_cells([entry], ["randomized_human"], [1], 2, train_episodes=3, curve_points=3, overrides=HORIZON)[0]
    assert cell.eval_every == 1
    with_curve = run_cell(cell)
    without = run_cell(dataclasses.replace(cell, eval_every=0))
    assert [(r["phase"], r["J"]) for r in with_curve["rows"]] == [(r["phase"], r["J"]) for r in without["rows"]]
    assert with_curve["diagnostics"] == without["diagnostics"]
    frozen = [p for p in with_curve["learning_curve"] if p["phase"] == "frozen"]
    assert len(frozen) == 4 and [p for p in without["learning_curve"] if p["phase"] == "frozen"] == []
    assert frozen[-1]["J_ratio"] == next(r["J_ratio"] for r in with_curve["rows"] if r["phase"] == "eval")
    assert with_curve["curve_wall_time"] > 0 and without["curve_wall_time"] == 0
    # That last point is taken from the evaluation, not played: it equals the point a deep copy played
    # after as many training episodes in a longer run (the same training episodes, the same policy).
    shorter = run_cell(dataclasses.replace(cell, train_episodes=2))
    assert [p for p in shorter["learning_curve"] if p["phase"] == "frozen"][-1]["J_ratio"] == frozen[2]["J_ratio"]


def test_results_folder(process_run: bm.BenchmarkRun, cells: list[bm.Cell]) -> None:
    out = process_run.out
    for name in ("episodes.csv", "learning_curves.csv", "summary.csv", "README_table.md", "config.yaml"):
        assert (out / name).stat().st_size > 0, name
    with (out / "learning_curves.csv").open() as f:
        points = list(csv.DictReader(f))
    assert {"cell", "phase", "env_steps", "wall_time", "J_ratio"} <= set(points[0])
    assert {p["phase"] for p in points} == {"frozen", "train"}
    for sc in ("paper", "randomized_human"):
        assert (out / "tables" / f"{sc}.md").exists()
        assert (out / "plots" / f"learning_{sc}.png").stat().st_size > 1000
        assert (out / "plots" / f"trajectory_{sc}.png").stat().st_size > 1000
    with (out / "episodes.csv").open() as f:
        rows = list(csv.DictReader(f))
    n_eval = sum(c.episodes for c in cells)
    n_train = sum(c.train_episodes for c in cells)
    assert sum(r["phase"] == "eval" for r in rows) == n_eval and sum(r["phase"] == "train" for r in rows) == n_train
    assert {"J", "J_star", "J_ratio", "score", "peak_force_robot_0", "wall_time", "env_steps"} <= set(rows[0])
    config = yaml.safe_load((out / "config.yaml").read_text())
    assert [c["key"] for c in config["cells"]] == [c.key for c in cells]
    versions = json.loads((out / "versions.json").read_text())
    assert versions["packages"]["numpy"] == np.__version__ and versions["cpu_count"] == os.cpu_count()
    assert versions["git"] == bm.report.git_state()  # this checkout's commit and dirty flag
    readme = (out / "README_table.md").read_text()
    assert readme.startswith("Generated by `hmrc benchmark (test)` on ") and f"{os.cpu_count()} CPUs" in readme

    for sc in ("paper", "randomized_human"):  # every figure also as SVG, for papers
        assert (out / "plots" / f"learning_{sc}.svg").stat().st_size > 1000
        assert (out / "plots" / f"trajectory_{sc}.svg").stat().st_size > 1000


def test_readme_table_overview_and_deterministic_label(process_run: bm.BenchmarkRun, cells: list[bm.Cell]) -> None:
    """README_table.md opens with the J/J* of every agent on every scenario (the summary's means),
    and a row says "(deterministic)" exactly when each seed's evaluation episodes were identical."""
    out = process_run.out
    readme = (out / "README_table.md").read_text()
    overview = readme.split("### J/J* on every scenario", 1)[1].split("\n### ", 1)[0]
    with (out / "summary.csv").open() as f:
        summary = list(csv.DictReader(f))
    with (out / "episodes.csv").open() as f:
        episodes = [r for r in csv.DictReader(f) if r["phase"] == "eval"]
    for r in summary:
        line = next(ln for ln in overview.splitlines() if ln.startswith(f"| `{r['agent']}` |"))
        assert f"{float(r['J_ratio_mean']):.4f}" in line
        table = (out / "tables" / f"{r['scenario']}.md").read_text()
        row = next(ln for ln in table.splitlines() if ln.startswith(f"| `{r['agent']}` |"))
        per_seed: dict[str, set[str]] = {}
        for e in episodes:
            if e["agent"] == r["agent"] and e["scenario"] == r["scenario"]:
                per_seed.setdefault(e["cell_seed"], set()).add(e["J"])
        identical = all(len(v) == 1 for v in per_seed.values())
        assert row.endswith("seeds (deterministic) |") == identical, (row, per_seed)


def test_deterministic_tables(process_run: bm.BenchmarkRun, cells: list[bm.Cell], tmp_path: Path) -> None:
    """A second run (another executor, another folder) gives the same tables but for wall time."""
    run = bm.run_benchmark(cells, tmp_path, executor="serial")
    assert len(run.ran) == len(cells)
    a = bm.render_tables(cells, _results(process_run.out, cells), wall_time=False)
    b = bm.render_tables(cells, _results(tmp_path, cells), wall_time=False)
    assert a == b and set(a) == {"paper", "randomized_human"}


def test_resume_runs_only_missing_cells(process_run: bm.BenchmarkRun, cells: list[bm.Cell], tmp_path: Path) -> None:
    out = tmp_path / "r"
    shutil.copytree(process_run.out, out)
    victim = _cell(cells, "standin", "randomized_human", 1)
    (out / "cells" / f"{victim.filename}.json").unlink()
    mtimes = {p.name: p.stat().st_mtime_ns for p in (out / "cells").glob("*.json")}
    run = bm.run_benchmark(cells, out, executor="process", workers=2)
    assert run.ran == [victim.key] and len(run.skipped) == len(cells) - 1
    assert {p.name: p.stat().st_mtime_ns for p in (out / "cells").glob("*.json") if p.name in mtimes} == mtimes
    log = (out / "benchmark.log").read_text().splitlines()
    assert sum(" ran " in ln for ln in log) == len(cells) + 1  # the first run's cells, then the victim only
    # --fresh starts over
    assert len(bm.run_benchmark(cells, out, executor="serial", resume=False).ran) == len(cells)


def test_interrupted_benchmark_resumes(cells: list[bm.Cell], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Ctrl-C in a cell (a KeyboardInterrupt raised in the worker) stops the run; the rerun continues."""
    sub = [c for c in cells if c.entry == "standin"]
    monkeypatch.setenv(FAIL_VAR, "interrupt:1")
    first = bm.run_benchmark(sub, tmp_path, executor="process", workers=1)
    assert first.interrupted
    done = set(first.ran)
    assert done and len(done) < len(sub)
    assert all(c.key not in done for c in sub if c.seed == 1)
    monkeypatch.delenv(FAIL_VAR)
    second = bm.run_benchmark(sub, tmp_path, executor="process", workers=1)
    assert not second.interrupted and not second.failed
    assert set(second.ran).isdisjoint(done) and set(second.ran) | done == {c.key for c in sub}
    assert set(second.skipped) == done


def test_failed_cell_is_reported_and_rerun(
    cells: list[bm.Cell], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    sub = [c for c in cells if c.entry == "standin" and c.scenario == "paper"]
    monkeypatch.setenv(FAIL_VAR, "error:0")
    run = bm.run_benchmark(sub, tmp_path, executor="process", workers=2)
    bad = _cell(sub, "standin", "paper", 0).key
    assert list(run.failed) == [bad] and "stand-in told to fail" in run.failed[bad]
    assert run.ran == [_cell(sub, "standin", "paper", 1).key]
    table = bm.render_tables(sub, _results(tmp_path, sub))["paper"]
    assert "1 cell(s) missing" in table
    monkeypatch.delenv(FAIL_VAR)
    assert bm.run_benchmark(sub, tmp_path, executor="serial").ran == [bad]


@pytest.mark.slow
def test_ray_executor_matches_process(process_run: bm.BenchmarkRun, cells: list[bm.Cell], tmp_path: Path) -> None:
    ray = pytest.importorskip("ray")
    # Ray workers import agents by module path, so registry agents only (this test module is not on their path)
    sub = [c for c in cells if c.entry in ("impedance", "optimum")]
    run = bm.run_benchmark(sub, tmp_path, executor="ray", workers=2)  # starts and stops a local Ray instance
    assert not ray.is_initialized(), "the executor must shut down the Ray instance it started"
    assert len(run.ran) == len(sub) and not run.failed
    a = bm.render_tables(sub, _results(process_run.out, sub), wall_time=False)
    b = bm.render_tables(sub, _results(tmp_path, sub), wall_time=False)
    assert a == b
    assert any(r["pid"] != os.getpid() for r in _results(tmp_path, sub).values())


@pytest.mark.slow
def test_ray_cluster_address(tmp_path: Path) -> None:
    """``--address``: the command joins a running Ray cluster (here a local instance started by the test)
    and ships this checkout's packages to it; a driver already connected is reused and left running."""
    ray = pytest.importorskip("ray")
    from train.benchmark.executors import _loopback_only

    with _loopback_only():  # as the benchmark's own local instance: every Ray server on 127.0.0.1 only
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, _node_ip_address="127.0.0.1")
    try:
        address = ray.get_runtime_context().gcs_address
        assert address.startswith("127.0.0.1:"), address
        argv = ["--executor", "ray", "--address", address, "--agents", "optimum", "--scenarios", "paper"]
        argv += ["--seeds", "2", "--set", "horizon=0.5", "--out", str(tmp_path / "cli"), "--no-plots"]
        env = {**os.environ, "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}  # its driver on 127.0.0.1 too
        cmd = [sys.executable, "-m", "train.cli", "benchmark", *argv]
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=180, env=env)
        assert p.returncode == 0, p.stderr
        assert "| `optimum` | 1.0000 | 1.000 [1.000, 1.000] |" in p.stdout
        cells = bm.plan_cells(["zero"], ["paper"], [0], 1, overrides=HORIZON)
        run = bm.run_benchmark(cells, tmp_path / "connected", executor="ray")
        assert run.ran == [cells[0].key] and ray.is_initialized()
    finally:
        ray.shutdown()


def test_cli_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["--agents", "zero", "optimum", "--scenarios", "paper", "--seeds", "2", "--set", "horizon=0.5"]
    argv += ["--out", str(tmp_path), "--executor", "serial", "--no-progress"]
    assert bm.main(argv) == 0
    printed = capsys.readouterr()
    readme = (tmp_path / "README_table.md").read_text()
    assert printed.out.strip() == readme.strip()
    assert f"`hmrc benchmark {' '.join(argv)}`" in readme
    assert "| `optimum` | 1.0000 | 1.000 [1.000, 1.000] |" in readme
    assert "| `zero` |" in readme and "0.000 [" in readme
    assert bm.main(argv) == 0
    assert "ran 0, skipped 4" in capsys.readouterr().err  # 2 agents x 2 seeds, all done


@pytest.mark.slow
def test_sb3_cell_trains_in_a_temporary_folder(presets: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A failure mid-training leaves neither models/<key> nor its temporary folder; the rerun trains in
    .tmp-<key>-<pid>, removes a dead attempt's leftovers and renames its folder into place."""
    pytest.importorskip("stable_baselines3")
    from train import sb3_trainer

    sb3 = bm.plan_cells(["sb3_tiny"], ["paper"], [0], 1, overrides=HORIZON, presets_file=presets)
    key, models = sb3[0].key, tmp_path / "models"
    real_evaluate, seen = sb3_trainer.Trainer.evaluate, []

    def evaluate_then_crash(self: Any) -> Any:  # the second evaluation (step 128 of 256) fails
        if self.env_steps > 0:
            seen.extend(p.name for p in models.iterdir())
            raise RuntimeError("injected failure mid-training")
        return real_evaluate(self)

    monkeypatch.setattr(sb3_trainer.Trainer, "evaluate", evaluate_then_crash)
    run = bm.run_benchmark(sb3, tmp_path, executor="serial")
    assert "injected failure" in run.failed[key]
    assert seen == [f".tmp-{key}-{os.getpid()}"], "training ran in the temporary folder"
    assert list(models.iterdir()) == [], "a crashed attempt leaves nothing behind"
    monkeypatch.setattr(sb3_trainer.Trainer, "evaluate", real_evaluate)
    dead = models / f".tmp-{key}-999999999"  # a killed attempt's leftovers, and a half folder of older code
    (dead / "run").mkdir(parents=True)
    (models / key / "run").mkdir(parents=True)
    run = bm.run_benchmark(sb3, tmp_path, executor="serial")
    assert run.ran == [key] and not run.failed
    assert [p.name for p in models.iterdir()] == [key]
    assert (models / key / "run" / "final" / "meta.json").is_file() and (models / key / "train.log").is_file()


@pytest.mark.slow
def test_sb3_cell(cells: list[bm.Cell], presets: Path, tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3")
    sb3 = bm.plan_cells(["sb3_tiny"], ["paper"], [0], 1, overrides=HORIZON, presets_file=presets)
    run = bm.run_benchmark(sb3, tmp_path, executor="serial")
    assert not run.failed, run.failed
    res = _results(tmp_path, sb3)[sb3[0].key]
    assert res["train_env_steps"] >= 256 and len(res["learning_curve"]) >= 2
    curve = res["learning_curve"]
    assert {p["phase"] for p in curve} == {"frozen"} and curve[0]["env_steps"] == 0
    wall = [p["wall_time"] for p in curve]
    assert np.all(np.diff(wall) > 0) and wall[-1] <= res["train_wall_time"]
    assert (tmp_path / "models" / sb3[0].key / "run" / "final").is_dir()
    with (tmp_path / "models" / sb3[0].key / "run" / "eval.csv").open() as f:
        rows = list(csv.DictReader(f))
    # the training clock stops during evaluations: after n of them it trails the run's clock by their time
    lag = [float(r["wall_time"]) - float(r["train_wall_time"]) for r in rows]
    assert np.all(np.diff(lag) > 0) and [p["wall_time"] for p in curve] == [float(r["train_wall_time"]) for r in rows]
    assert res["curve_wall_time"] == pytest.approx(lag[-1])  # not counted in train_wall_time
    table = bm.render_tables(sb3, {sb3[0].key: res})["paper"]
    assert "| `sb3_tiny` |" in table and "PPO (centralised), a budget of 256 env steps" in table


def test_git_state_names_the_commit_and_whether_tracked_files_changed(tmp_path: Path) -> None:
    from train.benchmark.report import git_state

    if shutil.which("git") is None:
        pytest.skip("no git on this machine")
    assert git_state(tmp_path) == {"commit": None, "dirty": None}  # not a checkout
    run = lambda *a: subprocess.run(["git", "-C", str(tmp_path), *a], check=True, capture_output=True, text=True)  # noqa: E731
    run("init", "-q")
    (tmp_path / "f.txt").write_text("1\n")
    run("add", "f.txt")
    run("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "one")
    head = run("rev-parse", "HEAD").stdout.strip()
    (tmp_path / "untracked.txt").write_text("not part of the code\n")
    assert git_state(tmp_path) == {"commit": head, "dirty": False}
    (tmp_path / "f.txt").write_text("2\n")
    assert git_state(tmp_path) == {"commit": head, "dirty": True}


def test_expected_cost_orders_cells_and_weighs_the_progress_bar(tmp_path: Path, capsys) -> None:
    """Cells run longest first, and the bar advances by expected cost (its postfix counts cells)."""
    from train.benchmark.plan import SB3_STEPS_PER_EPISODE, expected_cost

    base = bm.plan_cells("zero", "paper", 1, 2, overrides=HORIZON)[0]
    online = dataclasses.replace(base, learner="online", train_episodes=5)
    sb3 = dataclasses.replace(base, learner="sb3", sb3={"timesteps": 25_000})
    assert expected_cost(base) == 2 and expected_cost(online) == 7
    # frozen at 0, 2 and 4 episodes (at 5, the end, the curve takes the first evaluation episode)
    assert expected_cost(dataclasses.replace(online, eval_every=2)) == 7 + 3
    assert expected_cost(dataclasses.replace(online, eval_every=1)) == 7 + 5
    assert expected_cost(sb3) == pytest.approx(2 + 25_000 / SB3_STEPS_PER_EPISODE)
    cells = bm.plan_cells("zero,impedance", "paper", 1, 1, overrides=HORIZON)
    run = bm.run_benchmark(cells, tmp_path, executor="serial", progress=True)
    assert sorted(run.ran) == sorted(c.key for c in cells)
    assert "2/2 cells" in capsys.readouterr().err


def test_results_page_references_existing_images_and_renders(process_run: bm.BenchmarkRun, tmp_path: Path) -> None:
    """index.html: self-contained (no network, no other file: images embedded as PNG data URIs),
    a table of contents whose every link has its target, and headless Chromium renders it."""
    import base64
    import re

    page = (process_run.out / "index.html").read_text()
    assert "J/J* on every scenario" in page and "<table>" in page
    assert "http://" not in page and "https://" not in page and "<script" not in page
    images = re.findall(r'src="([^"]+)"', page)
    assert images and all(src.startswith("data:image/png;base64,") for src in images)
    for src in images:
        assert base64.b64decode(src.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    links = re.findall(r'href="([^"]+)"', page)
    ids = set(re.findall(r'id="([^"]+)"', page))
    assert links and all(h.startswith("#") and h[1:] in ids for h in links)  # the contents, all internal
    assert "#j-j-on-every-scenario" in links and "#figures-paper" in links
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("no chromium on this machine")
    shot = tmp_path / "page.png"
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking"]
    url = (process_run.out / "index.html").resolve().as_uri()
    subprocess.run(
        [browser, *flags, f"--screenshot={shot}", "--window-size=1200,2000", url],
        timeout=120,
        check=True,
        capture_output=True,
    )
    assert shot.read_bytes()[:4] == b"\x89PNG" and shot.stat().st_size > 20_000


# ------------------------------------------------------------------------------------------------ the driver's life
FAULTS = """
import os, time
from pathlib import Path
import numpy as np
from agents import Agent

MARKS = Path(os.environ["HMRC_TEST_MARKS"])

class Sleeper(Agent):
    name = "sleeper"
    def reset(self, seed, config, env=None):
        (MARKS / f"sleeping-{os.getpid()}").touch()
        time.sleep(600)
    def act(self, observations):
        raise AssertionError("never reached")

class Crasher(Agent):
    name = "crasher"
    def reset(self, seed, config, env=None):
        self.config = config
        with (MARKS / "attempts").open("a") as f:
            f.write(f"{os.getpid()}\\n")
        if not (MARKS / "crashed").exists():
            (MARKS / "crashed").touch()
            os._exit(3)  # the worker process dies, as if killed: no Python exception
    def act(self, observations):
        return {a: np.zeros(self.config.dim, np.float32) for a in self.config.agents}

class Napper(Crasher):
    name = "napper"
    def reset(self, seed, config, env=None):
        self.config = config
        time.sleep(5.0)  # long enough for a second benchmark to start meanwhile

class Raiser(Crasher):
    name = "raiser"
    def reset(self, seed, config, env=None):
        with (MARKS / "raised").open("a") as f:
            f.write(f"{os.getpid()}\\n")
        raise RuntimeError("raiser raised")
"""
DRIVER = """
import sys
from agents import register_agent
for name in ("sleeper", "crasher", "raiser", "napper"):
    register_agent(name, f"hmrc_test_faults:{name.capitalize()}")
from train.cli import main
if __name__ == "__main__":
    sys.exit(main(["benchmark", *sys.argv[1:]]))
"""


@pytest.fixture
def faults(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A module of misbehaving agents (importable by spawned and Ray workers through PYTHONPATH), a
    driver script that registers them, and ``marks/`` where they leave traces; returns ``marks/``."""
    mod = tmp_path / "mod"
    mod.mkdir()
    (mod / "hmrc_test_faults.py").write_text(FAULTS)
    (mod / "drive.py").write_text(DRIVER)
    marks = tmp_path / "marks"
    marks.mkdir()
    monkeypatch.setenv("HMRC_TEST_MARKS", str(marks))
    repo = str(Path(__file__).resolve().parents[1])
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(mod), repo, os.environ.get("PYTHONPATH", "")]))
    monkeypatch.syspath_prepend(str(mod))
    return marks


def _start_benchmark(marks: Path, out: Path, *argv: str) -> subprocess.Popen:
    cmd = [sys.executable, str(marks.parent / "mod" / "drive.py"), "--scenarios", "paper", "--episodes", "1"]
    cmd += ["--set", "horizon=0.5", "--out", str(out), "--no-plots", "--no-progress", *argv]
    # its own session: a signal to its process group reaches it and its workers, as Ctrl-C in a terminal does
    return subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=sigint_default,
    )


def _wait_for(cond: Any, what: str, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.2)


def _descendants(pid: int) -> set[int]:
    """Every live descendant of ``pid`` (from /proc)."""
    children: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            with contextlib.suppress(OSError):
                ppid = int(Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()[1])
                children.setdefault(ppid, []).append(int(d))
    out, todo = set(), [pid]
    while todo:
        kids = children.get(todo.pop(), [])
        out.update(kids)
        todo += kids
    return out


def _alive(pid: int) -> bool:
    """Running (not gone, not a zombie waiting for its reaper)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process tree from /proc")
def test_no_process_outlives_a_killed_driver(faults: Path, tmp_path: Path) -> None:
    """kill -9 of the driver while its workers run cells: every worker, and the multiprocessing
    resource tracker, exits within seconds."""
    p = _start_benchmark(faults, tmp_path / "out", "--agents", "sleeper", "--seeds", "2", "--workers", "2")
    try:
        _wait_for(lambda: len(list(faults.glob("sleeping-*"))) == 2, "both workers in their cell")
        family = _descendants(p.pid)
        assert len(family) >= 3, family  # two workers and the resource tracker
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=30)
        deadline = time.monotonic() + 10
        while any(map(_alive, family)) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not [q for q in family if _alive(q)], "processes outlived the killed driver"
    finally:
        for q in _descendants(p.pid) | {p.pid}:
            with contextlib.suppress(OSError):
                os.kill(q, signal.SIGKILL)
        p.communicate(timeout=30)


@pytest.mark.slow
def test_ctrl_c_of_the_benchmark_is_one_clean_line(faults: Path, tmp_path: Path) -> None:
    """SIGINT to the whole process group (Ctrl-C in a terminal) while one worker runs a cell and the
    other is idle: one line saying what finished and how to resume; no traceback, no resource
    tracker warning; the rerun of the same command skips the finished cell."""
    out = tmp_path / "out"
    argv = ("--agents", "sleeper", "zero", "--seeds", "1", "--workers", "2")
    p = _start_benchmark(faults, out, *argv)
    try:
        _wait_for(lambda: list(faults.glob("sleeping-*")), "the sleeper in its cell")
        _wait_for(
            lambda: " ran " in ((out / "benchmark.log").read_text() if (out / "benchmark.log").exists() else ""),
            "the zero cell to finish",
        )
        os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=60)
    finally:
        with contextlib.suppress(OSError):
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert lines[-1] == (
        "[hmrc benchmark] interrupted: 1 cell(s) finished now, 0 before; rerun the same command to resume"
    ), err
    assert len(lines) == 2, err  # the start line and that one
    for bad in ("Traceback", "leaked", "resource_tracker", "KeyboardInterrupt", "Warning"):
        assert bad not in err, err


@pytest.mark.slow
def test_two_benchmarks_on_one_out(faults: Path, tmp_path: Path) -> None:
    """A second benchmark started while the first writes to the same --out: without --wait it refuses
    (exit 2, naming the pid); with --wait it waits, then finds every cell done. Each cell ran once,
    nothing is missing, and the one report is whole."""
    out = tmp_path / "out"
    argv = ("--agents", "napper", "zero", "--seeds", "2", "--workers", "2", "--wait")
    first = _start_benchmark(faults, out, *argv)
    try:
        lock = out / ".hmrc_benchmark.lock"
        _wait_for(lambda: lock.exists() and lock.read_text().strip() == str(first.pid), "the first to take the lock")
        refused = _start_benchmark(faults, out, *argv[:-1])
        second = _start_benchmark(faults, out, *argv)
        _, err_refused = refused.communicate(timeout=120)
        _, err1 = first.communicate(timeout=300)
        readme, err2 = second.communicate(timeout=300)
    finally:
        for p in (first, locals().get("refused"), locals().get("second")):
            if p is not None and p.poll() is None:
                p.kill()
    assert refused.returncode == 2 and f"another hmrc benchmark (pid {first.pid})" in err_refused, err_refused
    assert "Traceback" not in err_refused
    assert first.returncode == 0 and second.returncode == 0, err1 + err2
    assert f"waiting for the benchmark running in {out} (pid {first.pid}) to finish" in err2
    assert "ran 4, skipped 0" in err1 and "ran 0, skipped 4" in err2
    log = (out / "benchmark.log").read_text().splitlines()
    ran = [ln.split()[2] for ln in log if " ran " in ln]
    assert len(ran) == 4 == len(set(ran)), log  # every cell once
    assert readme.strip() == (out / "README_table.md").read_text().strip()
    assert "| `napper` |" in readme and "| `zero` |" in readme and "missing" not in readme


def _listening(pids: set[int]) -> list[Any]:
    """The addresses (``ipaddress`` objects) on which the processes ``pids`` listen for TCP (from /proc)."""
    import ipaddress

    inodes = set()
    for pid in pids:
        with contextlib.suppress(OSError):
            for fd in os.listdir(f"/proc/{pid}/fd"):
                with contextlib.suppress(OSError):
                    link = os.readlink(f"/proc/{pid}/fd/{fd}")
                    if link.startswith("socket:["):
                        inodes.add(link[8:-1])
    found = []
    for table in ("tcp", "tcp6"):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            f = line.split()
            if f[3] == "0A" and f[9] in inodes:  # state LISTEN
                raw = bytes.fromhex(f[1].split(":")[0])
                raw = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))  # little-endian words
                found.append(ipaddress.ip_address(raw))
    return found


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="reads the sockets from /proc")
def test_ray_retries_a_crashed_worker_once_and_listens_on_loopback(faults: Path, tmp_path: Path) -> None:
    """On a local Ray instance: a cell whose worker process dies (os._exit) on its first attempt runs
    again and gives its result; a cell that raises is reported failed after one attempt; and every
    Ray process listens on the loopback interface only."""
    ray = pytest.importorskip("ray")
    from train.benchmark.executors import run_ray

    register_agent("crasher", "hmrc_test_faults:Crasher")
    register_agent("raiser", "hmrc_test_faults:Raiser")
    cells = bm.plan_cells(["crasher", "raiser"], ["paper"], [0], 1, overrides=HORIZON)
    done: dict[str, Any] = {}
    addresses: list[Any] = []

    def on_done(cell: bm.Cell, result: Any, err: BaseException | None) -> None:
        addresses.extend(_listening(_descendants(os.getpid())))  # while the instance still runs
        done[cell.entry] = (result, err)

    run_ray(cells, str(tmp_path / "models"), on_done, workers=1)
    assert not ray.is_initialized()
    result, err = done["crasher"]
    assert err is None and result["key"] == _cell(cells, "crasher", "paper", 0).key
    attempts = (faults / "attempts").read_text().split()
    assert len(attempts) == 2 and len(set(attempts)) == 2, attempts  # retried once, in a new worker
    result, err = done["raiser"]
    assert result is None and "raiser raised" in str(err)
    assert len((faults / "raised").read_text().split()) == 1, "an exception is not retried"
    loopback = [(getattr(a, "ipv4_mapped", None) or a).is_loopback for a in addresses]
    assert addresses and all(loopback), addresses
