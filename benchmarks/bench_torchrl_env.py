"""The batched TorchRL env's cost per frame, as BenchMARL's collector steps it: medians of repeats.

    python benchmarks/bench_torchrl_env.py                        # paper and many_robots, B = 10
    python benchmarks/bench_torchrl_env.py --scenario many_robots --num-envs 10 --repeats 7

:class:`~hmrc_env.integrations.torchrl.HMRCTorchRLEnv` with BenchMARL's task options
(``hmrc_env.integrations.benchmarl.TASK_CONFIG`` without ``batched``), ``B = --num-envs`` episodes
(BenchMARL's ``n_envs_per_worker`` is 10), stepped by TorchRL's ``rollout`` with random actions for
``--steps`` steps. A frame is one env's step, as BenchMARL counts them, so frames/s = B x steps/s;
the µs per frame times a run's frames, over its wall time, is the env's share of that run (the
policy's forward passes are not in it). Prints medians, wall time and peak RSS. Needs
``pip install -e ".[torchrl]"``.
"""

from __future__ import annotations

import argparse
import datetime
import platform
import resource
import statistics
import sys
import time


def measure(scenario: str, num_envs: int, steps: int, repeats: int) -> list[float]:
    """Seconds per frame of ``repeats`` rollouts of ``steps`` steps of ``num_envs`` envs."""
    import torch

    from hmrc_env.integrations import MARL_ENV_OPTIONS
    from hmrc_env.integrations.torchrl import HMRCTorchRLEnv

    env = HMRCTorchRLEnv(scenario, num_envs, **MARL_ENV_OPTIONS)
    env.set_seed(0)
    torch.manual_seed(0)
    env.rollout(10, break_when_any_done=False)  # warm-up
    per_frame = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        env.rollout(steps, break_when_any_done=False)
        per_frame.append((time.perf_counter() - t0) / (steps * num_envs))
    return per_frame


def main(argv: list[str] | None = None) -> int:
    """Print the batched TorchRL env's µs per frame and frames/s (medians) per scenario."""
    ap = argparse.ArgumentParser(prog="python benchmarks/bench_torchrl_env.py", description=main.__doc__)
    ap.add_argument("--scenario", action="append", help="scenario (repeatable; default paper and many_robots)")
    ap.add_argument("--num-envs", type=int, default=10, help="B, episodes stepped together (default 10)")
    ap.add_argument("--steps", type=int, default=2_000, help="steps per repeat (default 2,000)")
    ap.add_argument("--repeats", type=int, default=5, help="repeats; the median is printed (default 5)")
    args = ap.parse_args(argv)
    for name, value in (("--num-envs", args.num_envs), ("--steps", args.steps), ("--repeats", args.repeats)):
        if value < 1:
            ap.error(f"{name} {value} is invalid: expected a positive integer")
    try:
        import torch
        import torchrl
    except ImportError as e:
        ap.error(f"{e}; install the extra: pip install -e '.[torchrl]'")
    from hmrc_env import scenario_names

    scenarios = args.scenario or ["paper", "many_robots"]
    for s in scenarios:
        if s not in scenario_names():
            ap.error(f"--scenario {s!r} is invalid: expected one of {scenario_names()}")
    print(
        f"{datetime.date.today()}, {platform.processor() or platform.machine()}, torch {torch.__version__} "
        f"({torch.get_num_threads()} threads), torchrl {torchrl.__version__}"
    )
    print("| scenario | B | µs per frame (median) | frames/s | wall (s) |")
    print("|---|---:|---:|---:|---:|")
    for s in scenarios:
        t0 = time.perf_counter()
        per_frame = statistics.median(measure(s, args.num_envs, args.steps, args.repeats))
        print(
            f"| {s} | {args.num_envs} | {1e6 * per_frame:.1f} | {1 / per_frame:,.0f} | {time.perf_counter() - t0:.1f} |"
        )
    print(f"peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
