"""``hmrc evaluate``: the command line of :mod:`train.evaluate` (``hmrc evaluate --help``)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from agents import AGENTS, make_agent
from hmrc_env import parallel_env, scenario_names
from hmrc_env.limits import check_optimum_memory
from train.common import add_env_overrides, output_dir, parse_key_value, positive_int, write_csv
from train.evaluate import evaluate, format_table, learner_entry, train_and_evaluate

__all__ = ["main"]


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
