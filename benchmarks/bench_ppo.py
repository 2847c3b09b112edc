"""PPO wall-clock-to-quality: J/J* of the evaluated policy against training time, per update schedule.

    python benchmarks/bench_ppo.py                                # the default grid, 60k env steps, seed 0
    python benchmarks/bench_ppo.py --grid 256x10 1024x5 --seeds 0 1 2 --timesteps 100000
    python benchmarks/bench_ppo.py --plot ppo_curves.png          # and the curves as a figure

Each grid entry ``BxE`` trains ``hmrc train``'s PPO (centralised, the defaults of
``train/sb3_config.yaml``) with ``batch_size=B`` and ``n_epochs=E``, every other setting equal, and
reads the run's ``eval.csv``: J/J* of the deterministic policy every ``--eval-freq`` env steps,
with the run's CPU and wall seconds at that point. CPU time is the main axis because it does not
grow when other jobs share the machine; wall time is printed beside it. The table gives, per
schedule, the CPU seconds to first reach 1.5, 1.2 and 1.1 J* and the final J/J* (median over
seeds when several are given).
"""

from __future__ import annotations

import argparse
import csv
import statistics
import sys
import tempfile
from pathlib import Path

THRESHOLDS = (1.5, 1.2, 1.1)


def parse_entry(text: str) -> tuple[int, int]:
    try:
        b, e = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not BATCHxEPOCHS, e.g. 256x10") from None
    if b < 1 or e < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: batch size and epochs must be >= 1")
    return b, e


def run_one(batch: int, epochs: int, seed: int, args: argparse.Namespace, out: Path) -> list[dict[str, float]]:
    """Train one schedule and return its evaluation rows (step, cpu_time, wall_time, J_ratio)."""
    import contextlib
    import io

    from train.sb3_train import train

    hp = [f"hyperparams.batch_size={batch}", f"hyperparams.n_epochs={epochs}", f"eval_freq={args.eval_freq}"]
    with contextlib.redirect_stdout(io.StringIO()):
        run_dir = train(
            "ppo", "centralised", args.scenario, args.timesteps, seed, out, hp=hp, run_name=f"b{batch}e{epochs}s{seed}"
        )
    with (Path(run_dir) / "eval.csv").open() as f:
        return [{k: float(r[k]) for k in ("step", "cpu_time", "wall_time", "J_ratio")} for r in csv.DictReader(f)]


def first_reach(rows: list[dict[str, float]], level: float) -> float:
    return next((r["cpu_time"] for r in rows if r["J_ratio"] <= level), float("nan"))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--grid", nargs="+", type=parse_entry, default=[(64, 10), (256, 10), (256, 3), (1024, 10), (1024, 3)]
    )
    p.add_argument("--seeds", nargs="+", type=int, default=[0])
    p.add_argument("--timesteps", type=int, default=60_000)
    p.add_argument("--eval-freq", type=int, default=5_000)
    p.add_argument("--scenario", default="paper")
    p.add_argument("--csv", type=Path, help="write every evaluation row here")
    p.add_argument("--plot", type=Path, help="write J/J* against CPU seconds here (PNG and SVG)")
    args = p.parse_args(argv)

    curves: dict[str, list[list[dict[str, float]]]] = {}
    with tempfile.TemporaryDirectory(prefix="bench_ppo_") as tmp:
        for seed in args.seeds:  # seeds outermost: every schedule sees a similar machine
            for batch, epochs in args.grid:
                rows = run_one(batch, epochs, seed, args, Path(tmp))
                curves.setdefault(f"{batch}x{epochs}", []).append(rows)
                print(
                    f"  {batch}x{epochs} seed {seed}: J/J* {rows[-1]['J_ratio']:.4f} after "
                    f"{rows[-1]['cpu_time']:.0f} CPU s",
                    file=sys.stderr,
                    flush=True,
                )

    print(
        f"PPO on {args.scenario}, {args.timesteps} env steps, eval every {args.eval_freq}, seeds {args.seeds} (medians)"
    )
    head = "".join(f"  CPU s to {t:<4}" for t in THRESHOLDS)
    print(f"{'batch x epochs':<16}{head}  final J/J*  CPU s   wall s")
    for name, runs in curves.items():
        reach = [statistics.median(first_reach(r, t) for r in runs) for t in THRESHOLDS]
        final = statistics.median(r[-1]["J_ratio"] for r in runs)
        cpu = statistics.median(r[-1]["cpu_time"] for r in runs)
        wall = statistics.median(r[-1]["wall_time"] for r in runs)
        cols = "".join(f"  {v:>13.0f}" if v == v else f"  {'never':>13}" for v in reach)
        print(f"{name:<16}{cols}  {final:>10.4f}  {cpu:>5.0f}  {wall:>7.0f}")

    if args.csv:
        with args.csv.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["schedule", "seed", "step", "cpu_time", "wall_time", "J_ratio"])
            for name, runs in curves.items():
                for seed, rows in zip(args.seeds, runs, strict=True):
                    w.writerows([name, seed, r["step"], r["cpu_time"], r["wall_time"], r["J_ratio"]] for r in rows)
    if args.plot:
        from train.plots import log_ticks, new_figure, save_figure

        fig = new_figure((6.4, 4.0))
        ax = fig.add_subplot()
        lo, hi = 1.0, 1.0
        for name, runs in curves.items():
            for i, rows in enumerate(runs):
                y = [r["J_ratio"] for r in rows]
                lo, hi = min(lo, *y), max(hi, *y)
                ax.plot(
                    [r["cpu_time"] for r in rows],
                    y,
                    marker=".",
                    label=name if i == 0 else None,
                    color=ax.lines[-1].get_color() if i else None,
                )
        ax.axhline(1.0, color="k", lw=0.8, ls="--", label="optimum (J*)")
        ax.set_yscale("log")
        log_ticks(ax, lo, hi)
        ax.set_xlabel("training CPU time [s]")
        ax.set_ylabel("J / J* (deterministic policy)")
        ax.set_title(f"PPO batch size x epochs, {args.scenario}")
        ax.legend(fontsize=8)
        save_figure(fig, args.plot)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
