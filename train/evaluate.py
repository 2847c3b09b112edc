"""Score any agent on any scenario against the exact optimum: ``hmrc evaluate`` (docs/design.md ("Scores")).

Python API::

    from train.evaluate import evaluate
    res = evaluate("optimum", "paper", seeds=5, episodes=1, out_dir="runs/eval/optimum")
    res.summary["J_ratio_mean"], res.episodes[0]["J"]

Command line::

    hmrc evaluate --agent optimum --agent impedance --scenario paper --seeds 5 --out runs/eval
    hmrc evaluate --agent nash --scenario individual_costs --set n_robots=4 --set dt=0.001

A learner entry of the benchmark (``train/benchmark/presets.yaml``: ``adp``, ``adp_q``, ``sb3_ppo``,
...) is trained before it is scored, by the benchmark's own cells (:func:`train_and_evaluate`): the
same numbers as ``hmrc benchmark`` for the same entry, scenario, seeds and budget
(``--train-episodes``, ``--sb3-timesteps``; default the short preset's). ``--train-episodes 0``
scores an online learner from scratch while it learns.

Per episode, with the episode's own parameters ``p = env.episode_params``:

* ``J``: the episode's summed cost, minus the return (team scenarios: the team cost; individual
  costs: the sum of the robots' costs, with ``J_robot_i`` per robot).
* ``J_star``: :func:`hmrc_env.optimum.reference` ``(p)``, the exact finite-horizon team optimum
  (individual costs: the sum of the robots' Nash costs, ``J_star_robot_i`` per robot; a cooperative
  policy can beat it, so ``J/J*`` may be below 1 there). With saturation binding it is a lower bound.
* ``J_ratio = J / J*`` (1 is optimal) and ``score = (J_zero - J) / (J_zero - J*)`` (1 optimal, 0 no
  help, < 0 worse than no help; :func:`hmrc_env.optimum.score`), with ``J_zero`` the zero-force cost.
* ``peak_force_robot_i``: the largest applied (clipped) ``|f_i|`` [N]; ``clipped_fraction``: the
  fraction of robot-steps that saturated; ``env_steps``, ``total_env_steps`` (cumulative over the
  run, for learning curves), ``wall_time`` [s] (agent resets and acts, env steps; not the oracle's
  J* and J_zero); and the agent's scalar ``diagnostics()`` as ``diag_<key>``.

Runs and seeding: each seed is one run of ``episodes`` episodes. Run ``s`` resets the env with
``seed=s`` at its first episode and with ``seed=None`` afterwards (the env's generator continues,
so the whole run is reproducible from ``s``); the agent is reset likewise. An agent given by
registry name or as a factory is built afresh for each run; an :class:`~agents.base.Agent` object
is reused for every run and episode (learners keep their weights). The summary aggregates every
episode row: mean and a 95% bootstrap percentile interval (:func:`bootstrap_ci`), which stays
within the values' range (a score is at most 1).

The module is about 720 lines, more than it should be: it runs, scores, tabulates and has the
``hmrc evaluate`` command line; splitting it (statistics, tables, CLI) is left to do.
"""

from __future__ import annotations

import argparse
import functools
import itertools
import json
import math
import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents import AGENTS, Agent, EnvConfig, make_agent
from hmrc_env import parallel_env, scenario_names
from hmrc_env.batch import Episodes
from hmrc_env.limits import check_optimum_memory
from hmrc_env.optimum import Reference, cached_reference, reference, score
from hmrc_env.params import HMRCParams
from hmrc_env.rollout import rollout
from train.common import (
    add_env_overrides,
    atomic_write,
    jsonable,
    output_dir,
    parse_key_value,
    positive_int,
    write_csv,
)
from train.plots import plot_trajectory

__all__ = [
    "EvalResult",
    "bootstrap_ci",
    "episode_reference",
    "evaluate",
    "format_table",
    "learner_entry",
    "main",
    "mean_ci",
    "run_batch",
    "run_episode",
    "train_and_evaluate",
]

AgentSpec = str | Agent | Callable[[], Agent]

#: Columns that label a row rather than measure it (never aggregated).
LABELS = ("agent", "scenario", "seed", "episode", "total_env_steps")


def _sample(values: Iterable[float]) -> tuple[np.ndarray, float]:
    """The finite values (None and NaN dropped) and their mean (NaN when there are none)."""
    x = np.asarray([v for v in values if v is not None], dtype=float)
    x = x[np.isfinite(x)]
    return x, (float(x.mean()) if x.size else math.nan)


def mean_ci(values: Iterable[float], confidence: float = 0.95) -> tuple[float, float, float]:
    """``(mean, low, high)``: the mean of the finite values and its two-sided Student-t interval
    ``mean -/+ t_{(1+confidence)/2, n-1} s / sqrt(n)`` (s the sample standard deviation).

    NaNs are dropped; with no finite value all three are NaN, with one the interval is NaN.
    """
    x, m = _sample(values)
    if x.size < 2:
        return m, math.nan, math.nan
    import scipy.stats  # here: its import takes seconds, which a refused command never needs

    half = float(scipy.stats.t.ppf(0.5 + confidence / 2.0, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    return m, m - half, m + half


#: Samples up to this size get the exact bootstrap distribution (every distinct resample, weighted);
#: larger ones a seeded Monte Carlo of BOOTSTRAP_RESAMPLES resamples.
BOOTSTRAP_EXACT_MAX = 8
BOOTSTRAP_RESAMPLES = 4000


@functools.cache
def _resamples(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(index (M, n), weight (M,))``: the bootstrap resamples of n values and their probabilities."""
    if n <= BOOTSTRAP_EXACT_MAX:  # each multiset once, with its multinomial probability
        idx = np.array(list(itertools.combinations_with_replacement(range(n), n)), dtype=np.intp)
        counts = np.stack([(idx == i).sum(axis=1) for i in range(n)], axis=1)
        log_factorial = np.array([math.lgamma(k + 1) for k in range(n + 1)])
        log_w = math.lgamma(n + 1) - log_factorial[counts].sum(axis=1) - n * math.log(n)
        return idx, np.exp(log_w)
    rng = np.random.default_rng(0)  # fixed: the same values give the same interval
    return rng.integers(0, n, (BOOTSTRAP_RESAMPLES, n)), np.full(BOOTSTRAP_RESAMPLES, 1.0 / BOOTSTRAP_RESAMPLES)


def bootstrap_ci(values: Iterable[float], confidence: float = 0.95) -> tuple[float, float, float]:
    """``(mean, low, high)``: the mean of the finite values and its bootstrap percentile interval,
    the ``(1 -/+ confidence)/2`` quantiles of the resampled means (exact for up to
    :data:`BOOTSTRAP_EXACT_MAX` values, a seeded Monte Carlo beyond). The interval lies within the
    values' range, so within the quantity's possible range (a score <= 1, say), unlike a t-interval
    on a few seeds.

    NaNs are dropped; with no finite value all three are NaN, with one the interval is NaN.
    """
    x, m = _sample(values)
    if x.size < 2:
        return m, math.nan, math.nan
    idx, w = _resamples(x.size)
    means = x[idx].mean(axis=1)
    order = np.argsort(means, kind="stable")
    cdf = np.cumsum(w[order]) / w.sum()
    alpha = (1.0 - confidence) / 2.0

    def quantile(q: float) -> float:  # the smallest resampled mean whose CDF reaches q
        k = min(int(np.searchsorted(cdf, q - 1e-12)), cdf.size - 1)
        return float(means[order][k])

    lo, hi = quantile(alpha), quantile(1.0 - alpha)
    return m, min(lo, m), max(hi, m)


@dataclass
class EvalResult:
    """What :func:`evaluate` measured.

    ``episodes``: one dict per episode (columns in the module docstring), in run order, with its
    ``seed`` and ``episode`` index. ``summary``: ``agent``, ``scenario``, ``overrides``, counts
    and totals, and for every numeric column ``c`` of the rows ``c_mean``, ``c_ci_low``,
    ``c_ci_high`` (95% bootstrap percentile interval over all episodes, :func:`bootstrap_ci`).
    ``trajectory``: arrays of the first run's last episode (``t``, ``x``, ``x_d``, ``x_d1`` of shape
    ``(T+1, dim)``, ``forces (T, N, dim)``,
    ``human_force (T+1, dim)``, ``running_cost (T+1,)``, ``J_star``), or None.
    """

    agent: str
    scenario: str
    overrides: dict[str, Any]
    episodes: list[dict[str, Any]]
    summary: dict[str, Any]
    trajectory: dict[str, Any] | None = None
    files: dict[str, Path] = field(default_factory=dict)

    def save(self, out_dir: str | Path, *, plot: bool = True) -> dict[str, Path]:
        """Write ``episodes.csv``, ``summary.json`` (summary, run config, every row) and, with
        ``plot``, ``trajectory.png`` into ``out_dir`` (created). Returns the paths."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        files = {"episodes": out / "episodes.csv", "summary": out / "summary.json"}
        write_csv(files["episodes"], self.episodes)
        data = jsonable({"summary": self.summary, "episodes": self.episodes})
        atomic_write(files["summary"], json.dumps(data, indent=2) + "\n")
        if plot and self.trajectory is not None:
            files["trajectory"] = out / "trajectory.png"
            plot_trajectory(self.trajectory, files["trajectory"], title=f"{self.agent} on {self.scenario}")
        self.files = files
        return files


# ----------------------------------------------------------------------------------- running
def _agent_factory(agent: AgentSpec, agent_kwargs: dict[str, Any] | None) -> tuple[str, Callable[[], Agent]]:
    """``(label, build)``: ``build()`` returns the agent of a run (fresh, or the one given)."""
    kwargs = dict(agent_kwargs or {})
    if isinstance(agent, str):
        make_agent(agent, **kwargs)  # fail now, with the registry's message, not mid-run
        return agent, lambda: make_agent(agent, **kwargs)
    if isinstance(agent, Agent):
        if kwargs:
            raise TypeError("agent_kwargs is only for an agent given by registry name or factory, not an Agent object")
        return type(agent).name, lambda: agent
    if callable(agent):
        first = agent(**kwargs)
        if not isinstance(first, Agent):
            raise TypeError(f"agent factory returned {type(first).__name__}: expected an agents.base.Agent")
        pending = [first]
        return type(first).name, lambda: pending.pop() if pending else agent(**kwargs)
    raise TypeError(f"agent={agent!r} is invalid: expected a registry name {sorted(AGENTS)}, an Agent or a factory")


def run_episode(
    env: Any, agent: Agent, seed: int | None = None, *, config: EnvConfig | None = None, record: bool = False
) -> dict[str, Any]:
    """Run one episode of ``env`` (an ``HMRCParallelEnv``) with ``agent``, the protocol of
    :mod:`agents.base`: :func:`hmrc_env.rollout.rollout` with ``agent.reset(seed, config, env if
    privileged)`` after the env's reset. The evaluator, ``hmrc reproduce`` and the benchmark
    scripts all run episodes through it; it returns what ``rollout`` returns."""
    config = EnvConfig.from_env(env) if config is None else config
    return rollout(
        env, agent, seed, start=lambda: agent.reset(seed, config, env if agent.privileged else None), record=record
    )


def episode_reference(env: Any) -> Reference:
    """:func:`hmrc_env.optimum.reference` of the episode ``env`` last ran (``env.episode_params``),
    solved once per distinct parameters (:func:`hmrc_env.optimum.cached_reference`, the cache the
    env's own J/J* info uses: every episode when the human is randomised)."""
    return cached_reference(env.episode_params, env.sampled_systems())


def run_batch(
    policy: Callable[[np.ndarray, np.ndarray], np.ndarray],
    scenario: str | HMRCParams,
    n_episodes: int,
    seed: int,
    refs: list[Reference] | None = None,
    observation: str = "output",
) -> dict[str, float]:
    """Score ``n_episodes`` episodes of ``policy(raw_obs (B, n_obs), episode_start (B,)) -> forces
    (B, N dim)``, run together in one :class:`~hmrc_env.batch.Episodes` seeded with ``seed``.

    The batched form of :func:`run_episode`, for a policy that acts on a batch (an SB3 model through
    :class:`agents.sb3_common.Controller`: ``hmrc train``'s evaluation): one NumPy step for all B
    episodes instead of B ParallelEnv loops, which is what makes evaluating every few thousand
    training steps affordable. It has no agent protocol (no reset/observe, no trajectory), but the
    cost ``J`` is the same (the team cost; the sum of the robots' under individual costs) and it is
    scored the same way, through :func:`hmrc_env.optimum.reference` and :func:`hmrc_env.optimum.score`,
    each episode against its own reference (``refs``, one per episode, computed here if not given).

    Returns the means over episodes of ``J``, ``J_ratio``, ``score``, ``J_star`` and ``J_zero``.
    """
    episodes = Episodes(n_episodes, scenario, observation=observation, optimum_info=False)
    episodes.seed(seed)
    episodes.reset()
    refs = refs if refs is not None else [reference(p) for p in episodes.sim.episode_params]
    start = np.ones(n_episodes, bool)
    if hasattr(policy, "reset"):
        policy.reset()
    for _ in range(episodes.params.n_steps):
        episodes.advance(episodes.forces(policy(episodes.observe(), start)))
        start[:] = False
    J = episodes.J
    return {
        "J": float(J.mean()),
        "J_ratio": float(np.mean([r.ratio(j) for j, r in zip(J, refs, strict=True)])),
        "score": float(np.mean([score(j, r) for j, r in zip(J, refs, strict=True)])),
        "J_star": float(np.mean([r.J_star for r in refs])),
        "J_zero": float(np.mean([r.J_zero for r in refs])),
    }


def evaluate(
    agent: AgentSpec,
    scenario: str | HMRCParams = "paper",
    seeds: int | Sequence[int] = 1,
    episodes: int = 1,
    overrides: dict[str, Any] | None = None,
    out_dir: str | Path | None = None,
    progress: bool = False,
    *,
    agent_kwargs: dict[str, Any] | None = None,
    plot: bool = True,
    on_episode: Callable[[Agent, dict[str, Any]], None] | None = None,
) -> EvalResult:
    """Run ``agent`` on ``scenario`` for every seed x episode and score it against the optimum.

    Parameters
    ----------
    agent : a registry name (``agents.make_agent(agent, **agent_kwargs)``, one fresh agent per
        seed), a factory called as ``agent(**agent_kwargs)`` per seed (e.g. a class), or an
        :class:`~agents.base.Agent` object reused for all seeds and episodes.
    scenario : a scenario name (``hmrc_env.scenario_names()``) or an ``HMRCParams``.
    seeds : the run seeds: an int n means ``range(n)``, or a sequence of ints.
    episodes : episodes per run (>= 1), the agent kept across them.
    overrides : keyword arguments of ``hmrc_env.parallel_env`` (any ``HMRCParams`` field, or
        ``observation``); unknown names raise ``TypeError`` listing the valid ones.
    out_dir : if given, :meth:`EvalResult.save` writes the CSV, JSON and trajectory PNG there.
    progress : show a tqdm bar over the episodes.
    plot : record the first run's last episode and (with ``out_dir``) plot it.
    on_episode : called as ``on_episode(agent, row)`` after every episode, with the run's agent and
        the episode's row (e.g. to evaluate a frozen copy of a learner: ``hmrc benchmark``'s learning
        curves). It must leave the agent alone for the run to be unchanged.

    Returns an :class:`EvalResult`. Invalid input raises ``ValueError``/``TypeError`` naming the
    field and the valid values.
    """
    overrides = dict(overrides or {})
    if isinstance(seeds, bool) or not isinstance(seeds, int | np.integer | Sequence):
        raise TypeError(f"seeds={seeds!r} is invalid: expected an int (number of seeds) or a sequence of ints")
    seed_list = list(range(int(seeds))) if isinstance(seeds, int | np.integer) else list(seeds)
    if not seed_list or not all(isinstance(s, int | np.integer) and not isinstance(s, bool) for s in seed_list):
        raise ValueError(f"seeds={seeds!r} is invalid: expected at least one seed, all integers")
    if isinstance(episodes, bool) or not isinstance(episodes, int | np.integer) or episodes < 1:
        raise ValueError(f"episodes={episodes!r} is invalid: expected an integer >= 1")
    env = parallel_env(scenario, **overrides)
    label, build = _agent_factory(agent, agent_kwargs)
    config = EnvConfig.from_env(env)
    p = env.params
    scen = env.scenario
    rows: list[dict[str, Any]] = []
    trajectory = None
    from tqdm.auto import tqdm

    bar = tqdm(total=len(seed_list) * episodes, desc=f"{label} @ {scen}", disable=not progress, leave=False)
    try:
        for run, seed in enumerate(seed_list):
            ag = build()
            total_steps = 0
            for e in range(episodes):
                record = plot and run == 0 and e == episodes - 1
                ep = run_episode(env, ag, int(seed) if e == 0 else None, config=config, record=record)
                total_steps += ep["steps"]
                ref = episode_reference(env)
                row = {"agent": label, "scenario": scen, "seed": int(seed), "episode": e, **_measures(ep, ref, p)}
                row["total_env_steps"] = total_steps
                row["wall_time"] = ep["wall"]
                for k, v in ag.diagnostics().items():
                    if isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool):
                        row[f"diag_{k}"] = float(v)
                rows.append(row)
                if on_episode is not None:
                    on_episode(ag, row)
                if record:
                    trajectory = {**ep["trajectory"], "J_star": ref.J_star, "seed": int(seed), "episode": e}
                bar.update()
    finally:
        bar.close()
    summary = _summarise(rows, label, scen, overrides, seed_list, episodes)
    summary["agent_kwargs"] = dict(agent_kwargs or {})
    result = EvalResult(label, scen, overrides, rows, summary, trajectory)
    if out_dir is not None:
        result.save(out_dir, plot=plot)
    return result


def _measures(ep: dict[str, Any], ref: Reference, p: HMRCParams) -> dict[str, Any]:
    """The measured columns of one episode (see the module docstring), in column order."""
    N, J = p.n_robots, ep["J"]
    row: dict[str, Any] = {"J": J, "J_star": ref.J_star, "J_ratio": ref.ratio(J), "score": score(J, ref)}
    row["J_zero"] = ref.J_zero
    if p.cost == "individual":
        for i in range(N):
            row[f"J_robot_{i}"] = float(ep["costs"][i])
            row[f"J_star_robot_{i}"] = float(ref.J_star_robot[i])
    for i in range(N):
        row[f"peak_force_robot_{i}"] = float(ep["peak"][i])
    row["clipped_fraction"] = ep["clipped"] / max(1, ep["steps"] * N)
    row["env_steps"] = ep["steps"]
    return row


def _summarise(
    rows: list[dict[str, Any]], agent: str, scenario: str, overrides: dict[str, Any], seeds: list[int], episodes: int
) -> dict[str, Any]:
    s: dict[str, Any] = {
        "agent": agent,
        "scenario": scenario,
        "overrides": overrides,
        "seeds": [int(x) for x in seeds],
        "episodes_per_seed": episodes,
        "n_episodes": len(rows),
        "total_env_steps": int(sum(r["env_steps"] for r in rows)),
        "total_wall_time": float(sum(r["wall_time"] for r in rows)),
    }
    peaks = [max(v for k, v in r.items() if k.startswith("peak_force_robot_")) for r in rows]
    columns = [k for k in rows[0] if k not in LABELS and isinstance(rows[0][k], int | float)]
    for c, values in [*((c, [r.get(c) for r in rows]) for c in columns), ("peak_force", peaks)]:
        s[f"{c}_mean"], s[f"{c}_ci_low"], s[f"{c}_ci_high"] = bootstrap_ci(values)
    return s


# ----------------------------------------------------------------------------------- learners
def learner_entry(name: str) -> dict[str, Any] | None:
    """The benchmark's entry for ``name`` (``train/benchmark/presets.yaml``) if it is a learner
    (``learner: online`` or ``sb3``), else None: what :func:`train_and_evaluate` trains."""
    from train.benchmark.plan import load_presets

    spec = load_presets()["entries"].get(name)
    return spec if spec and spec.get("learner", "none") != "none" else None


def train_and_evaluate(
    entry: str,
    scenario: str = "paper",
    seeds: int | Sequence[int] = 1,
    episodes: int = 1,
    overrides: dict[str, Any] | None = None,
    *,
    train_episodes: int | None = None,
    sb3_timesteps: int | None = None,
    agent_kwargs: dict[str, Any] | None = None,
    plot: bool = True,
) -> EvalResult:
    """Train a learner as ``hmrc benchmark`` does, then score it: the benchmark's own cells
    (:func:`train.benchmark.plan.plan_cells`, :func:`train.benchmark.cell.run_cell`), one per seed,
    with no learning curve. Seed ``s`` trains on seed ``TRAIN_SEED_OFFSET + s`` (an online learner
    for ``train_episodes`` episodes, an SB3 entry for ``sb3_timesteps`` env steps; default: the
    short preset's budgets), then is scored frozen for ``episodes`` episodes from seed ``s``, so
    the numbers are the benchmark's for the same entry, scenario, seeds and budget.

    ``entry`` is a learner entry of the presets file (:func:`learner_entry`); ``agent_kwargs``
    update an online entry's keyword arguments. The rows are the evaluation episodes only; the
    summary adds ``phase`` ("frozen after training"), ``train_episodes`` / ``sb3_timesteps`` and
    ``train_env_steps`` (mean per seed).
    """
    import dataclasses

    from train.benchmark.cell import run_cell
    from train.benchmark.plan import plan_cells

    if learner_entry(entry) is None:
        raise ValueError(f"agent {entry!r} is not a learner entry of the benchmark's presets.yaml")
    overrides = dict(overrides or {})
    seed_list = list(range(int(seeds))) if isinstance(seeds, int | np.integer) else [int(s) for s in seeds]
    cells = plan_cells(
        [entry],
        [scenario],
        seed_list,
        episodes,
        train_episodes=train_episodes,
        sb3_timesteps=sb3_timesteps,
        curve_points=0,
        overrides=overrides,
    )
    if agent_kwargs:
        if cells[0].learner != "online":
            raise ValueError(f"--agent-arg is not for {entry!r}: an SB3 entry's learner is set by its presets entry")
        cells = [dataclasses.replace(c, kwargs={**c.kwargs, **agent_kwargs}) for c in cells]
    if not plot:
        cells = [dataclasses.replace(c, record=False) for c in cells]
    results = [run_cell(c) for c in cells]
    rows = [{k: v for k, v in r.items() if k != "registry"} for res in results for r in res["rows"]]
    rows = [r for r in rows if r.pop("phase") == "eval"]
    summary = _summarise(rows, entry, scenario, overrides, seed_list, episodes)
    c0 = cells[0]
    summary["agent_kwargs"] = dict(c0.kwargs)
    summary["phase"] = "frozen after training" if c0.freeze else "learning on after training"
    if c0.learner == "online":
        summary["train_episodes"] = c0.train_episodes
    else:
        summary["sb3_timesteps"] = int((c0.sb3 or {})["timesteps"])
    summary["train_env_steps"] = float(np.mean([res["train_env_steps"] for res in results]))
    trajectory = results[0]["trajectory"]
    return EvalResult(entry, scenario, overrides, rows, summary, trajectory)


# ----------------------------------------------------------------------------------- output
def _fmt_ci(mean: float, lo: float, hi: float, spec: str) -> str:
    def f(x: float) -> str:
        text = format(x, spec)  # a rounding-level -1e-13 prints as 0, not -0
        return text[1:] if text.startswith("-") and float(text) == 0.0 else text

    if math.isnan(lo):
        return f(mean)
    return f"{f(mean)} [{f(lo)}, {f(hi)}]"


def format_table(summaries: Sequence[dict[str, Any]]) -> str:
    """An aligned text table of summaries (one row each): mean [95% bootstrap interval] where n > 1."""
    head = ["scenario", "agent", "episodes", "J", "J*", "J/J*", "score", "peak |f| [N]", "env steps", "wall [s]"]
    body = []
    for s in summaries:
        body.append(
            [
                s["scenario"],
                s["agent"],
                str(s["n_episodes"]),
                _fmt_ci(s["J_mean"], s["J_ci_low"], s["J_ci_high"], ".6g"),
                format(s["J_star_mean"], ".6g"),
                _fmt_ci(s["J_ratio_mean"], s["J_ratio_ci_low"], s["J_ratio_ci_high"], ".6f"),
                _fmt_ci(s["score_mean"], s["score_ci_low"], s["score_ci_high"], ".4f"),
                format(s["peak_force_mean"], ".4g"),
                str(s["total_env_steps"]),
                format(s["total_wall_time"], ".2f"),
            ]
        )
    widths = [max(len(r[j]) for r in [head, *body]) for j in range(len(head))]
    left = {0, 1}

    def line(r: list[str]) -> str:
        return "  ".join(
            c.ljust(w) if j in left else c.rjust(w) for j, (c, w) in enumerate(zip(r, widths, strict=True))
        )

    return "\n".join([line(head), "  ".join("-" * w for w in widths), *map(line, body)])


# ----------------------------------------------------------------------------------- CLI
def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="hmrc evaluate",
        description="Score agents against the exact optimum of each episode: J, J*, J/J*, the score "
        "(J_zero - J)/(J_zero - J*), peak forces, wall time and env steps; mean and 95% bootstrap percentile "
        "interval over "
        "all seeds x episodes.",
        epilog="example: hmrc evaluate --agent optimum --agent impedance --scenario paper --seeds 5 --out runs/eval",
    )
    from train.benchmark.plan import load_presets

    presets = load_presets()
    short = presets["presets"]["short"]
    learners = sorted(n for n in presets["entries"] if learner_entry(n))
    ap.add_argument(
        "--agent",
        action="append",
        required=True,
        metavar="NAME",
        help=f"agent registry name or benchmark learner entry; repeat for several (registered: "
        f"{', '.join(sorted(AGENTS))}; learner entries, trained before they are scored: {', '.join(learners)})",
    )
    ap.add_argument(
        "--scenario",
        action="append",
        metavar="NAME",
        help=f"scenario; repeat for several (default paper; one of: {', '.join(scenario_names())})",
    )
    ap.add_argument(
        "--seeds", type=positive_int, default=1, metavar="N", help="number of runs, seeds S..S+N-1 (default 1)"
    )
    ap.add_argument("--seed-start", type=int, default=0, metavar="S", help="first seed (default 0)")
    ap.add_argument(
        "--episodes", type=positive_int, default=1, metavar="E", help="episodes per run, agent kept (default 1)"
    )
    sb3_default = short.get("sb3_timesteps", 0)
    sb3_default = sb3_default.get("default", 0) if isinstance(sb3_default, dict) else sb3_default
    ap.add_argument(
        "--train-episodes",
        type=int,
        default=None,
        metavar="K",
        help="a learner entry (e.g. adp_q) first learns online for K episodes per seed, on seed 10000+s, then is "
        f"scored frozen, as in hmrc benchmark (default: the benchmark's short preset, {short['train_episodes']}); "
        "0: no training, scored from scratch while it learns",
    )
    ap.add_argument(
        "--sb3-timesteps",
        type=positive_int,
        default=None,
        metavar="T",
        help=f"an SB3 entry (e.g. sb3_ppo) first trains for T env steps per seed (default: the benchmark's short "
        f"preset, {sb3_default:,})",
    )
    add_env_overrides(ap, example="--set n_robots=64 --set dt=0.001 --set R=0.01,0.001")
    ap.add_argument(
        "--agent-arg",
        type=parse_key_value,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="keyword argument for every --agent's constructor (e.g. --agent-arg horizon=stationary); repeatable",
    )
    ap.add_argument(
        "--out",
        type=output_dir,
        default=None,
        metavar="DIR",
        help="write DIR/<scenario>/<agent>/{episodes.csv,summary.json,trajectory.png} and DIR/summary.csv "
        "(default: print the table only)",
    )
    ap.add_argument("--no-plot", action="store_true", help="do not record or plot a trajectory")
    ap.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="tqdm progress bar (default: on when stderr is a terminal)",
    )
    return ap


def _check_agent_args(name: str, kwargs: dict[str, Any]) -> None:
    """ValueError naming the valid ``--agent-arg`` keys of ``name`` if ``kwargs`` has others, or
    if ``sb3`` has no ``path`` (an SB3 agent acts only with a trained model)."""
    import importlib
    import inspect

    if name not in AGENTS:
        return  # make_agent names the valid agents
    module, cls = AGENTS[name][0].split(":")
    params = inspect.signature(getattr(importlib.import_module(module), cls)).parameters.values()
    if any(p.kind is p.VAR_KEYWORD for p in params):
        return
    valid = [p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
    unknown = sorted(set(kwargs) - set(valid))
    if unknown:
        raise ValueError(
            f"--agent-arg {', '.join(unknown)} is not an argument of agent {name!r}: "
            f"valid arguments are {valid or 'none'}"
        )
    if name == "sb3" and kwargs.get("path") is None:
        raise ValueError("--agent sb3 needs --agent-arg path=DIR: a run or model directory made by hmrc train")


def _phase(summary: dict[str, Any]) -> str:
    """What an evaluated row scores, in one line: built, trained then frozen, or learning."""
    seeds = summary["seeds"]
    scored = f"scored on seeds {seeds[0]}..{seeds[-1]}" if len(seeds) > 1 else f"scored on seed {seeds[0]}"
    scored += f", {summary['episodes_per_seed']} episode(s) each"
    from train.benchmark.plan import TRAIN_SEED_OFFSET

    phase = summary.get("phase")
    if phase is None:
        return f"{scored}, as built"
    if phase == "while learning, from scratch":
        return f"{scored}, while it learns from scratch (--train-episodes 0)"
    if "train_episodes" in summary:
        budget = f"trained online for {summary['train_episodes']} episodes"
    else:  # SB3 rounds the budget up to whole rollouts
        budget = f"trained for {int(summary['train_env_steps']):,} env steps (budget {summary['sb3_timesteps']:,})"
    return f"{budget} per seed (on seed {TRAIN_SEED_OFFSET} + s), then {scored}, {phase.split(' after')[0]}"


def main(argv: list[str] | None = None) -> int:
    """``hmrc evaluate``: run every --agent on every --scenario, print the table, write files."""
    ap = _parser()
    args = ap.parse_args(argv)
    scenarios = args.scenario or ["paper"]
    overrides = dict(args.set)
    agent_kwargs = dict(args.agent_arg)
    seeds = list(range(args.seed_start, args.seed_start + args.seeds))
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    # Validate names and options before running anything: a clear message, exit status 2.
    if args.train_episodes is not None and args.train_episodes < 0:
        ap.error(f"argument --train-episodes: {args.train_episodes} is invalid: expected an integer >= 0")
    trained = {}  # agent -> its benchmark entry, if it is trained before it is scored
    try:
        for sc in scenarios:
            check_optimum_memory(parallel_env(sc, **overrides).params)  # every score needs J*: sizes first
        for name in args.agent:
            entry = learner_entry(name)
            if entry is not None and not (entry["learner"] == "online" and args.train_episodes == 0):
                trained[name] = entry
                if entry["learner"] == "online":
                    _check_agent_args(entry.get("agent", name), agent_kwargs)
                elif agent_kwargs:
                    raise ValueError(f"--agent-arg is not for {name!r}: its learner is set by its presets entry")
                continue
            if entry is not None and entry["learner"] == "sb3":
                raise ValueError(f"--agent {name} trains an SB3 model; to score a saved one use --agent sb3")
            _check_agent_args(name, agent_kwargs)
            make_agent(name, **agent_kwargs)
    except (ValueError, TypeError, FileNotFoundError) as e:
        ap.error(str(e))
    summaries = []
    for sc in scenarios:
        for name in args.agent:
            out = None if args.out is None else args.out / sc / name
            if name in trained:
                res = train_and_evaluate(
                    name,
                    sc,
                    seeds,
                    args.episodes,
                    overrides,
                    train_episodes=args.train_episodes,
                    sb3_timesteps=args.sb3_timesteps,
                    agent_kwargs=agent_kwargs,
                    plot=not args.no_plot,
                )
                if out is not None:
                    res.save(out, plot=not args.no_plot)
            else:
                res = evaluate(
                    name,
                    sc,
                    seeds,
                    args.episodes,
                    overrides,
                    out,
                    progress,
                    agent_kwargs=agent_kwargs,
                    plot=not args.no_plot,
                )
                if learner_entry(name) is not None:
                    res.summary["phase"] = "while learning, from scratch"
            summaries.append(res.summary)
            print(f"{name} @ {sc}: {_phase(res.summary)}", flush=True)
    print(format_table(summaries))
    if args.out is not None:
        rows = [{k: v for k, v in s.items() if not isinstance(v, dict | list)} for s in summaries]
        args.out.mkdir(parents=True, exist_ok=True)
        write_csv(args.out / "summary.csv", rows)
        print(f"\nwrote {args.out}/summary.csv and one directory per scenario/agent")
    return 0


if __name__ == "__main__":  # through the dispatcher: one-line errors, --debug
    from train.cli import main as hmrc

    sys.exit(hmrc(["evaluate", *sys.argv[1:]]))
