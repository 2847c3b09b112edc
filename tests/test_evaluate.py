"""The evaluator: scores, intervals, ranking, seeding and reuse of agents, files, CLI, bad input."""

from __future__ import annotations

import csv
import json
import math
from typing import Any, ClassVar

import numpy as np
import pytest

from agents.base import Agent, EnvConfig, Transition
from hmrc_env import make_params
from hmrc_env.optimum import reference_cost
from train.common import parse_value
from train.evaluate import evaluate, format_table
from train.evaluate_cli import main
from train.stats import bootstrap_ci, mean_ci

SHORT = {"dt": 0.05, "horizon": 2.0}  # 40 steps: the evaluator's logic, cheaply


def test_mean_ci_against_hand_computed_t_interval() -> None:
    # n = 4, mean 2.5, s = sqrt(5/3); t_{0.975, 3} = 3.182446 (tables): half-width 3.182446 * s / 2.
    m, lo, hi = mean_ci([1.0, 2.0, 3.0, 4.0])
    half = 3.182446305 * math.sqrt(5.0 / 3.0) / 2.0
    assert m == 2.5
    assert lo == pytest.approx(2.5 - half, abs=1e-8) and hi == pytest.approx(2.5 + half, abs=1e-8)
    # 90%: t_{0.95, 3} = 2.353363
    _, lo90, _ = mean_ci([1.0, 2.0, 3.0, 4.0], confidence=0.90)
    assert lo90 == pytest.approx(2.5 - 2.353363435 * math.sqrt(5.0 / 3.0) / 2.0, abs=1e-8)
    # NaNs are dropped; one value has no interval; identical values a zero-width one.
    assert mean_ci([1.0, float("nan"), 2.0, 3.0, 4.0]) == pytest.approx((m, lo, hi))
    m1, lo1, hi1 = mean_ci([0.7])
    assert m1 == 0.7 and math.isnan(lo1) and math.isnan(hi1)
    assert mean_ci([3.0, 3.0, 3.0]) == (3.0, 3.0, 3.0)
    assert all(math.isnan(v) for v in mean_ci([]))


def test_bootstrap_ci_is_the_exact_percentile_interval_and_stays_in_range() -> None:
    # [0, 1]: resampled means 0, 0.5, 1 with probabilities 1/4, 1/2, 1/4 -> 2.5% at 0, 97.5% at 1.
    assert bootstrap_ci([0.0, 1.0]) == (0.5, 0.0, 1.0)
    # [0, 0, 1]: means 0, 1/3, 2/3, 1 with probabilities 8, 12, 6, 1 (/27); the CDF reaches 0.975 only at 1,
    # and at 90% (5%, 95%) the upper end is 2/3 (CDF 26/27 >= 0.95).
    assert bootstrap_ci([0.0, 0.0, 1.0]) == pytest.approx((1 / 3, 0.0, 1.0), abs=1e-15)
    assert bootstrap_ci([0.0, 0.0, 1.0], confidence=0.90)[2] == pytest.approx(2 / 3, abs=1e-15)
    # The issue's three seed scores: a t-interval leaves [.., 1]; the bootstrap stays inside the seeds' range.
    seeds = [1.0, 1.0, 0.787]
    m, lo, hi = bootstrap_ci(seeds)
    assert mean_ci(seeds)[2] > 1.0 and min(seeds) <= lo <= m <= hi <= max(seeds) == 1.0
    # Large samples: a seeded Monte Carlo, reproducible and close to the normal interval's width.
    x = np.random.default_rng(1).normal(size=50)
    b, t = bootstrap_ci(x), mean_ci(x)
    assert b == bootstrap_ci(x) and b[0] == t[0]
    assert (b[2] - b[1]) == pytest.approx(t[2] - t[1], rel=0.15)
    assert bootstrap_ci([2.0, 2.0]) == (2.0, 2.0, 2.0)
    assert math.isnan(bootstrap_ci([0.7])[1]) and all(math.isnan(v) for v in bootstrap_ci([]))


def test_ranking_on_paper() -> None:
    """Full-state optimum (J/J* = 1) <= output-feedback optimum <= every classical baseline."""
    res = {
        a: evaluate(a, "paper", seeds=1, plot=False)
        for a in ("optimum", "optimum_output", "zero", "impedance", "load_sharing")
    }
    ratio = {a: r.summary["J_ratio_mean"] for a, r in res.items()}
    assert ratio["optimum"] == pytest.approx(1.0, abs=1e-9)
    assert res["optimum"].summary["score_mean"] == pytest.approx(1.0, abs=1e-9)
    assert res["zero"].summary["score_mean"] == pytest.approx(0.0, abs=1e-9)  # 0 up to rounding: absolute
    assert ratio["optimum"] <= ratio["optimum_output"] + 1e-9
    for baseline in ("zero", "impedance", "load_sharing"):
        assert ratio["optimum_output"] <= ratio[baseline]
    assert ratio["impedance"] < ratio["zero"]
    row = res["optimum"].episodes[0]
    assert row["J_star"] == pytest.approx(reference_cost(make_params("paper")), rel=1e-12)
    assert row["env_steps"] == 800 and row["peak_force_robot_1"] > row["peak_force_robot_0"] > 0
    table = format_table([r.summary for r in res.values()])
    lines = table.splitlines()
    assert len(lines) == 2 + len(res) and len({len(line) for line in lines}) == 1  # aligned
    assert "optimum_output" in table and "1.000000" in table


class Counter(Agent):
    """A stand-in learner: zero force, counts its resets and transitions."""

    name: ClassVar[str] = "counter"

    def __init__(self) -> None:
        self.resets: list[Any] = []
        self.transitions = 0

    def reset(self, seed: int | None, config: EnvConfig, env: Any = None) -> None:
        assert env is None  # not privileged: never handed the env
        self.resets.append(seed)
        self.config = config

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {a: np.zeros(self.config.dim, np.float32) for a in observations}

    def observe(self, transition: Transition) -> None:
        self.transitions += 1

    def diagnostics(self) -> dict[str, Any]:
        return {"transitions": self.transitions, "note": "ignored: not a number"}


def test_agent_object_is_reused_and_episodes_are_indexed() -> None:
    agent = Counter()
    res = evaluate(agent, "randomized_human", seeds=[3, 4], episodes=2, overrides=SHORT, plot=False)
    assert agent.resets == [3, None, 4, None]
    assert agent.transitions == 4 * 40
    assert [(r["seed"], r["episode"]) for r in res.episodes] == [(3, 0), (3, 1), (4, 0), (4, 1)]
    assert [r["total_env_steps"] for r in res.episodes] == [40, 80, 40, 80]
    assert [r["diag_transitions"] for r in res.episodes] == [40.0, 80.0, 120.0, 160.0]
    assert "diag_note" not in res.episodes[0]
    # Each episode of the randomised human is scored against its own optimum.
    assert len({r["J_star"] for r in res.episodes}) == 4
    assert all(r["score"] == pytest.approx(0.0, abs=1e-9) for r in res.episodes)
    # The same seeds replay the same humans.
    again = evaluate(Counter, "randomized_human", seeds=[3, 4], episodes=2, overrides=SHORT, plot=False)
    assert [r["J_star"] for r in again.episodes] == [r["J_star"] for r in res.episodes]
    s = res.summary
    assert s["n_episodes"] == 4 and s["total_env_steps"] == 160
    assert s["J_mean"] == pytest.approx(np.mean([r["J"] for r in res.episodes]))
    J = [r["J"] for r in res.episodes]  # the interval: the bootstrap's, inside the values' range
    assert (s["J_ci_low"], s["J_ci_high"]) == pytest.approx(bootstrap_ci(J)[1:], rel=1e-12)
    assert min(J) <= s["J_ci_low"] <= s["J_mean"] <= s["J_ci_high"] <= max(J)


def test_factory_and_name_build_a_fresh_agent_per_seed() -> None:
    built: list[Counter] = []

    def factory() -> Counter:
        built.append(Counter())
        return built[-1]

    evaluate(factory, "paper", seeds=3, episodes=2, overrides=SHORT, plot=False)
    assert [a.resets for a in built] == [[0, None], [1, None], [2, None]]


def test_optimum_is_exact_on_every_randomised_episode() -> None:
    res = evaluate("optimum", "randomized_human", seeds=2, episodes=2, overrides=SHORT, plot=False)
    for r in res.episodes:
        assert r["J_ratio"] == pytest.approx(1.0, abs=1e-9)
        assert r["diag_predicted_cost"] == pytest.approx(r["J"], rel=1e-9)


def test_individual_costs_columns() -> None:
    res = evaluate("nash", "individual_costs", seeds=1, overrides=SHORT, plot=False)
    r = res.episodes[0]
    assert r["J"] == pytest.approx(r["J_robot_0"] + r["J_robot_1"], rel=1e-14)
    assert r["J_star"] == pytest.approx(r["J_star_robot_0"] + r["J_star_robot_1"], rel=1e-14)
    assert r["J_robot_0"] == pytest.approx(r["J_star_robot_0"], rel=1e-8)
    assert r["J_ratio"] == pytest.approx(1.0, abs=1e-8)
    # Cooperation beats the Nash reference on the summed cost.
    assert evaluate("optimum", "individual_costs", seeds=1, overrides=SHORT, plot=False).episodes[0]["J_ratio"] < 1.0


def test_files_written(tmp_path) -> None:
    res = evaluate("impedance", "spatial", seeds=2, overrides=SHORT, out_dir=tmp_path / "run")
    rows = list(csv.DictReader((tmp_path / "run" / "episodes.csv").open()))
    assert [int(r["seed"]) for r in rows] == [0, 1] and float(rows[0]["J"]) == res.episodes[0]["J"]
    data = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert data["summary"]["J_ratio_mean"] == pytest.approx(res.summary["J_ratio_mean"])
    assert len(data["episodes"]) == 2
    assert (tmp_path / "run" / "trajectory.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    traj = res.trajectory
    assert traj["x"].shape == (41, 3) and traj["forces"].shape == (40, 2, 3)
    assert traj["running_cost"][-1] == pytest.approx(res.episodes[0]["J"], rel=1e-12)


def test_cli_end_to_end(tmp_path, capsys) -> None:
    argv = ["--agent", "zero", "--agent", "optimum", "--set", "dt=0.05", "--set", "horizon=2", "--seeds", "2"]
    assert main([*argv, "--out", str(tmp_path), "--no-progress", "--no-plot"]) == 0
    out = capsys.readouterr().out
    table = [line for line in out.splitlines() if line.startswith("paper")]
    assert len(table) == 2 and "1.000000" in table[1]
    rows = list(csv.DictReader((tmp_path / "summary.csv").open()))
    assert [r["agent"] for r in rows] == ["zero", "optimum"]
    assert (tmp_path / "paper" / "optimum" / "episodes.csv").exists()
    assert not (tmp_path / "paper" / "optimum" / "trajectory.png").exists()


def test_cli_help_documents_every_option(capsys) -> None:
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    for option in ("--agent", "--scenario", "--seeds", "--seed-start", "--episodes", "--set", "--agent-arg", "--out"):
        assert option in text
    assert "--train-episodes" in text and "--sb3-timesteps" in text and "sb3_ppo" in text  # learners train first
    assert "--no-plot" in text and "--progress" in text and "optimum_output" in text and "randomized_human" in text


def test_parse_values() -> None:
    assert parse_value("64") == 64 and isinstance(parse_value("64"), int)
    assert parse_value("0.001") == 0.001
    assert parse_value("0.01,0.001") == (0.01, 0.001)
    assert parse_value("(1, 2)") == (1, 2)
    assert parse_value("individual") == "individual"
    assert parse_value("True") is True


def test_bad_input_names_the_field_and_the_valid_values(capsys) -> None:
    with pytest.raises(ValueError, match=r"unknown agent 'optimun'.*valid names.*optimum"):
        evaluate("optimun", "paper")
    with pytest.raises(ValueError, match=r"unknown scenario 'papr'.*valid names"):
        evaluate("zero", "papr")
    with pytest.raises(TypeError, match=r"unknown parameter.*n_robot.*valid names.*n_robots"):
        evaluate("zero", "paper", overrides={"n_robot": 4})
    with pytest.raises(TypeError, match="tempo"):
        evaluate("impedance", "paper", agent_kwargs={"tempo": 1})
    with pytest.raises(TypeError, match="agent_kwargs"):
        evaluate(Counter(), "paper", agent_kwargs={"x": 1})
    with pytest.raises(ValueError, match="episodes"):
        evaluate("zero", "paper", episodes=0)
    with pytest.raises(ValueError, match="seeds"):
        evaluate("zero", "paper", seeds=[])
    with pytest.raises(ValueError, match="dt"):
        evaluate("zero", "paper", overrides={"dt": -1.0})
    for argv, message in [
        (["--agent", "optimun"], "valid names"),
        (["--agent", "zero", "--set", "n_robot=4"], "n_robots"),
        (["--agent", "zero", "--set", "dt"], "KEY=VALUE"),
        (["--agent", "zero", "--bogus"], "unrecognized arguments"),
    ]:
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2
        assert message in capsys.readouterr().err


@pytest.mark.parametrize("scenario", ["randomized_human", "individual_costs"])
def test_batched_runner_scores_as_the_episode_runner(scenario: str) -> None:
    """run_batch (the SB3 evaluator) on B episodes from seed s scores as the evaluator does on run
    seeds s..s+B-1: the same episodes (env b of the batch is seeded s + b), the same J, J* and score."""
    from train.evaluate import run_batch

    zero = lambda obs, start: np.zeros((obs.shape[0], 2))  # noqa: E731
    batch = run_batch(zero, scenario, 3, 5)
    ev = evaluate("zero", scenario, [5, 6, 7], plot=False).summary
    for key in ("J", "J_ratio", "J_star", "J_zero"):  # costs and their ratio: positive, so relative
        assert batch[key] == pytest.approx(ev[f"{key}_mean"], rel=1e-12), key
    # The zero agent's score is 0 up to rounding, which differs between CPUs: an absolute tolerance
    # (the score is of order 1; its rounding here is ~1e-12).
    assert batch["score"] == pytest.approx(ev["score_mean"], abs=1e-9)
    assert batch["J_ratio"] > 1.2  # no help is clearly worse than the optimum (a test that can fail)


def test_evaluate_trains_a_learner_as_the_benchmark_does(tmp_path, capsys) -> None:
    """`hmrc evaluate --agent adp_q` runs the benchmark's cells: it trains (K episodes on seed
    10000 + s), then scores frozen, and prints the same J/J* and score as `hmrc benchmark` for the
    same entry, scenario, seeds and budget; with --train-episodes 0 it scores the learner from
    scratch instead, which is far worse."""
    from train.benchmark import plan_cells, run_benchmark, summarise
    from train.benchmark.store import load_result

    cells = plan_cells(["adp_q"], ["paper"], [0, 1], 1, train_episodes=3, curve_points=3)
    run = run_benchmark(cells, tmp_path / "bench", executor="serial")
    assert len(run.ran) == 2 and not run.failed
    bench = summarise(cells, {c.key: load_result(tmp_path / "bench" / "cells", c) for c in cells})[0]
    argv = ["--agent", "adp_q", "--scenario", "paper", "--seeds", "2", "--no-plot", "--no-progress"]
    assert main([*argv, "--train-episodes", "3", "--out", str(tmp_path / "ev")]) == 0
    out = capsys.readouterr().out
    assert "adp_q @ paper: trained online for 3 episodes per seed (on seed 10000 + s)" in out and "frozen" in out
    ev = json.loads((tmp_path / "ev" / "paper" / "adp_q" / "summary.json").read_text())["summary"]
    assert ev["J_ratio_mean"] == pytest.approx(bench["J_ratio_mean"], rel=1e-12)
    assert ev["score_mean"] == pytest.approx(bench["score_mean"], abs=1e-12)
    assert ev["train_episodes"] == 3 and ev["phase"] == "frozen after training"
    assert ev["J_ratio_mean"] < 1.01  # trained: at the optimum (a test that can fail)
    assert main([*argv, "--train-episodes", "0", "--out", str(tmp_path / "scratch")]) == 0
    assert "while it learns from scratch" in capsys.readouterr().out
    scratch = json.loads((tmp_path / "scratch" / "paper" / "adp_q" / "summary.json").read_text())["summary"]
    assert scratch["J_ratio_mean"] > 1.5
