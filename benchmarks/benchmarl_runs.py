"""Summarise BenchMARL runs on HMRC: one markdown row per run folder, from BenchMARL's CSV logs.

    python benchmarks/benchmarl_runs.py runs/mappo_paper_s0 runs/ippo_paper_s1 [--curves]

Each folder is a ``--folder`` of ``python -m hmrc_env.integrations.benchmarl`` (or any folder holding
BenchMARL experiment folders). A row gives the deterministic policy's J/J* (``eval/J_ratio_mean``,
logged by ``JRatioCallback``): the best and its frame, the final, the worst evaluation at or after
the best (the no-collapse check: at most 1.5 times the best), the frames, the run's wall time, its
frames per second of wall, and the shares of the wall spent training, collecting (the env and the
policy's forward passes) and evaluating (BenchMARL's ``timers/*``). ``--curves`` adds each run's
evaluations as ``frames: J/J*``. ``--upto FRAMES`` reads only a run's iterations up to that many
frames, so a run twice as long also gives the row of the shorter run it began with (nothing in a
BenchMARL run's first iterations depends on ``max_n_frames``).
Needs only the standard library.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path


def _series(scalars: Path, name: str, iterations: int | None = None) -> dict[int, float]:
    """BenchMARL's ``scalars/<name>.csv``: ``{iteration: value}``, the first ``iterations`` only if
    given (empty if the file is missing)."""
    path = scalars / f"{name}.csv"
    if not path.exists():
        return {}
    with path.open() as f:
        series = {int(float(row[0])): float(row[1]) for row in csv.reader(f) if row}
    return {i: v for i, v in series.items() if iterations is None or i < iterations}


_PHASES = ("training", "collection", "evaluation")


def summarise(scalars: Path, upto: int | None = None) -> dict:
    """The run whose CSV logs are in ``scalars``: its name, seed, evaluations and timings, over its
    iterations up to ``upto`` frames (all if None)."""
    exp = scalars.parent
    seeds = []
    for path in exp.parent.glob("*.json"):  # BenchMARL's marl-eval JSON: {env: {task: {algorithm: {seed_s: ...}}}}
        (env,) = json.loads(path.read_text()).values()
        (task,) = env.values()
        (algorithm,) = task.values()
        seeds += [k.removeprefix("seed_") for k in algorithm]
    frames = _series(scalars, "counters_total_frames")
    n = sum(1 for f in frames.values() if upto is None or f <= upto)  # iterations 0 .. n-1
    frames = {i: f for i, f in frames.items() if i < n}
    evals = _series(scalars, "eval_J_ratio_mean", n)
    curve = [(int(frames[i]), j) for i, j in sorted(evals.items()) if i in frames]
    wall = max(_series(scalars, "timers_total_time", n).values(), default=float("nan"))
    shares = {k: sum(_series(scalars, f"timers_{k}_time", n).values()) / wall for k in _PHASES}
    total = max(frames.values(), default=0)
    row = {
        "run": exp.name.split("__")[0],
        "seed": ",".join(seeds) or "?",
        "frames": int(total),
        "wall": wall,
        "shares": shares,
        "curve": curve,
    }
    if curve:
        best_at = min(range(len(curve)), key=lambda k: curve[k][1])
        row.update(best=curve[best_at], final=curve[-1][1], worst_after=max(j for _, j in curve[best_at:]))
    return row


def main(argv: list[str] | None = None) -> int:
    """Print one markdown row per BenchMARL run found under the given folders."""
    ap = argparse.ArgumentParser(prog="python benchmarks/benchmarl_runs.py", description=main.__doc__)
    ap.add_argument("folders", nargs="+", type=Path)
    ap.add_argument("--curves", action="store_true", help="also print every evaluation as frames: J/J*")
    ap.add_argument("--upto", type=int, default=None, metavar="FRAMES", help="read each run up to this many frames")
    args = ap.parse_args(argv)
    if args.upto is not None and args.upto <= 0:
        ap.error(f"--upto {args.upto} is invalid: expected a positive number of frames")
    runs = []
    for folder in args.folders:
        if not folder.is_dir():
            ap.error(f"{folder} is not a folder")
        runs += [summarise(p.parent, args.upto) for p in sorted(folder.glob("**/scalars/eval_J_ratio_mean.csv"))]
    if not runs:
        ap.error(f"no BenchMARL run with eval/J_ratio_mean under {', '.join(map(str, args.folders))}")
    print(
        "| run | seed | frames | best J/J* (frame) | final | worst after best | wall (s) | frames/s "
        "| training / collection / evaluation (% of wall) |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for r in runs:
        if "best" not in r:
            print(f"| {r['run']} | {r['seed']} | {r['frames']:,} | no evaluation | | | | | |")
            continue
        (f_best, j_best), fps = r["best"], r["frames"] / r["wall"]
        ratio = r["worst_after"] / j_best
        shares = " / ".join(f"{100 * r['shares'][k]:.0f}" for k in _PHASES)
        print(
            f"| {r['run']} | {r['seed']} | {r['frames']:,} | {j_best:.4f} ({f_best // 1000}k) | {r['final']:.4f} "
            f"| {r['worst_after']:.4f} ({ratio:.2f}x) | {r['wall']:,.0f} | {fps:.0f} | {shares} |"
        )
    if args.curves:
        for r in runs:
            points = ", ".join(f"{f // 1000}k: {j:.3f}" for f, j in r["curve"])
            print(f"\n{r['run']} (seed {r['seed']}): {points}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
