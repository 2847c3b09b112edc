"""``hmrc benchmark`` / ``python -m train.benchmark``: the command line (see :mod:`train.benchmark`)."""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import json
import os
import shlex
import signal
import sys
import time
from pathlib import Path
from typing import Any

from train.benchmark.executors import EXECUTORS
from train.benchmark.plan import PRESETS_FILE, load_presets, plan_cells
from train.benchmark.report import write_report
from train.benchmark.run import run_benchmark
from train.common import add_env_overrides, output_dir, positive, positive_int

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="hmrc benchmark",
        description="Benchmark every agent on every scenario against the exact optimum: runs agents x scenarios "
        "x seeds as independent, resumable cells in parallel and writes the results table (Markdown), a CSV of "
        "every episode, learning-curve and trajectory plots, the resolved configuration and package versions.",
        epilog="Unset options come from the preset (short, or --full); see train/benchmark/presets.yaml or --list.",
    )
    ap.add_argument(
        "--agents",
        nargs="+",
        metavar="NAME",
        help="agent entries, space- or comma-separated (entries of the presets file or registry names)",
    )
    ap.add_argument("--scenarios", nargs="+", metavar="NAME", help="scenarios, space- or comma-separated, or 'all'")
    ap.add_argument("--seeds", type=positive_int, metavar="N", help="number of seeds per agent and scenario: S..S+N-1")
    ap.add_argument("--seed-start", type=int, default=0, metavar="S", help="first seed (default 0)")
    ap.add_argument("--episodes", type=positive_int, metavar="E", help="evaluation episodes per cell (seed)")
    ap.add_argument(
        "--train-episodes", type=positive_int, metavar="K", help="online-learning episodes before evaluation (ADP)"
    )
    ap.add_argument("--sb3-timesteps", type=positive_int, metavar="T", help="training env steps of every SB3 cell")
    ap.add_argument(
        "--curve-points",
        type=int,
        metavar="P",
        help="about P frozen evaluations along each learner's training, its learning curve (0: ADP none)",
    )
    add_env_overrides(ap, " for every scenario", "--set horizon=2.0")
    ap.add_argument(
        "--out", type=output_dir, default=Path("results"), metavar="DIR", help="results folder (default results)"
    )
    ap.add_argument(
        "--workers", type=positive_int, default=None, metavar="W", help="parallel workers (default os.cpu_count())"
    )
    ap.add_argument("--full", action="store_true", help="the published preset: more seeds and episodes, larger budgets")
    ap.add_argument(
        "--config", type=Path, default=None, metavar="YAML", help=f"presets file (default {PRESETS_FILE.name})"
    )
    ap.add_argument(
        "--executor",
        choices=list(EXECUTORS),
        default="process",
        help="process: local process pool (default); ray: Ray tasks (pip install -e '.[cluster]'); serial: this "
        "process, in order (debugging)",
    )
    ap.add_argument(
        "--address",
        default=None,
        metavar="ADDR",
        help="Ray cluster address for --executor ray (e.g. auto or ray://head:10001); default: start a local Ray",
    )
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument(
        "--resume", dest="resume", action="store_true", default=True, help="skip finished cells (default)"
    )
    mode.add_argument("--fresh", dest="resume", action="store_false", help="delete finished cells and run all again")
    ap.add_argument(
        "--wait",
        nargs="?",
        type=positive("seconds"),
        const=float("inf"),
        default=None,
        metavar="SECONDS",
        help="if another hmrc benchmark is writing to --out, wait for it to finish (at most SECONDS; default "
        "without a number: as long as it takes), then resume after its cells; without --wait: refuse (exit 2)",
    )
    ap.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="tqdm progress bar over cells (default: on when stderr is a terminal)",
    )
    ap.add_argument("--no-plots", action="store_true", help="write no plots")
    ap.add_argument("--list", action="store_true", help="list the entries, scenarios and presets, then exit")
    return ap


def _list(presets_file: Path | None) -> str:
    from agents import AGENTS
    from hmrc_env import SCENARIOS

    raw = load_presets(presets_file)
    lines = ["entries (--agents):"]
    lines += [f"  {k:<16} {json.dumps(v)}" for k, v in raw["entries"].items()]
    extra = sorted(set(AGENTS) - set(raw["entries"]) - {"sb3"})
    if extra:
        lines.append(f"  other registry agents: {', '.join(extra)}")
    lines.append("scenarios (--scenarios):")
    lines += [f"  {k:<16} {s.summary}" for k, s in SCENARIOS.items()]
    lines.append("presets (default short; --full):")
    lines += [f"  {k:<6} {json.dumps(v)}" for k, v in raw["presets"].items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``hmrc benchmark``: plan, run (resuming), write the results folder and print the tables."""
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.list:
        print(_list(args.config))
        return 0
    if args.executor == "ray" and importlib.util.find_spec("ray") is None:
        ap.error("--executor ray needs Ray: pip install -e '.[cluster]' (from the checkout)")
    if args.address is not None and args.executor != "ray":
        ap.error("--address is for --executor ray")
    preset = "full" if args.full else "short"
    seeds = None if args.seeds is None else list(range(args.seed_start, args.seed_start + args.seeds))
    try:  # every name and value is checked before any work starts
        cells = plan_cells(
            args.agents,
            args.scenarios,
            seeds,
            args.episodes,
            train_episodes=args.train_episodes,
            sb3_timesteps=args.sb3_timesteps,
            curve_points=args.curve_points,
            overrides=dict(args.set),
            preset=preset,
            presets_file=args.config,
        )
    except (ValueError, TypeError) as e:
        ap.error(str(e))
    command = shlex.join(["hmrc", "benchmark", *argv])
    progress = sys.stderr.isatty() if args.progress is None else args.progress

    def _term(signum: int, frame: Any) -> None:  # SIGTERM stops like Ctrl-C: finished cells are kept
        raise KeyboardInterrupt

    with contextlib.suppress(ValueError):  # not in the main thread
        signal.signal(signal.SIGTERM, _term)
    lock = _lock_out(args.out, args.wait)  # one benchmark per --out: a second one would run every cell twice
    if isinstance(lock, str):
        ap.error(lock)
    with lock:
        return _run(args, argv, cells, preset, command, progress)


def _lock_out(out: Path, wait: float | None = None) -> contextlib.AbstractContextManager[Any] | str:
    """An exclusive lock on ``out`` (``out/.hmrc_benchmark.lock``, released when this process ends,
    however it ends), or the message naming the process that holds it. With ``wait`` (seconds, may be
    ``inf``) it waits that long for the lock, saying once on stderr whom it waits for. No-op where
    ``fcntl`` is absent."""
    try:
        import fcntl
    except ImportError:  # Windows
        return contextlib.nullcontext()
    out.mkdir(parents=True, exist_ok=True)
    f = open(out / ".hmrc_benchmark.lock", "a+")  # held open (and locked) for the whole run
    deadline, said = time.monotonic() + (wait or 0.0), False
    while True:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            break
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip()
            pid = f" (pid {holder})" if holder.isdigit() else ""
            if wait is None or time.monotonic() >= deadline:
                f.close()
                if wait is not None:
                    return f"--out {out}: the hmrc benchmark{pid} writing there did not finish within --wait {wait:g} s"
                return (
                    f"--out {out}: another hmrc benchmark{pid} is writing there; "
                    "wait for it (--wait), or choose another --out"
                )
            if not said:
                print(
                    f"[hmrc benchmark] waiting for the benchmark running in {out}{pid} to finish",
                    file=sys.stderr,
                    flush=True,
                )
                said = True
            time.sleep(0.5)
    f.seek(0)
    f.truncate()
    f.write(f"{os.getpid()}\n")
    f.flush()
    return contextlib.closing(f)


def _run(args: argparse.Namespace, argv: list[str], cells: list[Any], preset: str, command: str, progress: bool) -> int:
    print(
        f"[hmrc benchmark] {len(cells)} cells ({preset} preset) -> {args.out}, executor {args.executor}",
        file=sys.stderr,
        flush=True,
    )
    run = run_benchmark(
        cells,
        args.out,
        executor=args.executor,
        workers=args.workers,
        address=args.address,
        resume=args.resume,
        progress=progress,
    )
    if run.interrupted:
        print(
            f"[hmrc benchmark] interrupted: {len(run.ran)} cell(s) finished now, {len(run.skipped)} before; "
            f"rerun the same command to resume",
            file=sys.stderr,
        )
        return 130
    options = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
    options["preset"] = preset
    readme = write_report(args.out, cells, command=command, options=options, plots=not args.no_plots)
    print(readme)
    print(
        f"[hmrc benchmark] ran {len(run.ran)}, skipped {len(run.skipped)} (done before), failed {len(run.failed)} "
        f"cell(s) in {run.wall_time:.1f} s; results in {args.out}/ (README_table.md, episodes.csv, plots/)",
        file=sys.stderr,
    )
    for key, err in run.failed.items():
        print(f"[hmrc benchmark] FAILED {key}: {err}", file=sys.stderr)
    return 1 if run.failed else 0


if __name__ == "__main__":
    sys.exit(main())
