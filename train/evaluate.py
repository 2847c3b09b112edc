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

Its command line is :mod:`train.evaluate_cli`; the intervals are :mod:`train.stats`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents import AGENTS, Agent, EnvConfig, make_agent
from hmrc_env import parallel_env
from hmrc_env.batch import Episodes
from hmrc_env.optimum import Reference, cached_reference, reference, score
from hmrc_env.params import HMRCParams
from hmrc_env.rollout import rollout
from train.common import (
    atomic_write,
    jsonable,
    write_csv,
)
from train.plots import plot_trajectory
from train.stats import bootstrap_ci

__all__ = [
    "EvalResult",
    "episode_reference",
    "evaluate",
    "format_table",
    "learner_entry",
    "run_batch",
    "run_episode",
    "train_and_evaluate",
]

AgentSpec = str | Agent | Callable[[], Agent]

#: Columns that label a row rather than measure it (never aggregated).
LABELS = ("agent", "scenario", "seed", "episode", "total_env_steps")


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
