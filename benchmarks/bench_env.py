"""Environment throughput: steps/s (median of repeats), wall time and peak memory.

    python benchmarks/bench_env.py            # the issue's cases
    python benchmarks/bench_env.py --repeats 7 --steps 20000

ParallelEnv at N = 2 and N = 64 (one ``step`` per env step, random forces prepared beforehand);
the vectorised simulator ``HMRCVectorEnv`` at B = 1, 1024 and 16384 with N = 2 (env-steps/s =
B x steps/s). Peak memory is measured in a separate pass under tracemalloc (which slows code),
so it does not distort the timings; the process's max RSS is printed at the end.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import time
import tracemalloc
from collections.abc import Callable
from typing import Any

import numpy as np

from hmrc_env import parallel_env
from hmrc_env.vector import HMRCVectorEnv


def _timer(
    reset: Callable[[], object], step: Callable[[Any], object], actions: list, steps: int
) -> Callable[[], float]:
    """A repeatable timed run: reset, then ``steps`` steps cycling through the prepared ``actions``."""

    def run() -> float:
        reset()
        n = len(actions)
        t = time.perf_counter()
        for k in range(steps):
            step(actions[k % n])
        return time.perf_counter() - t

    return run


def parallel_case(n_robots: int, steps: int) -> Callable[[], float]:
    env = parallel_env("many_robots" if n_robots > 2 else "paper", n_robots=n_robots, horizon=1e6)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = [{a: rng.uniform(-1, 1, 1).astype(np.float32) for a in env.agents} for _ in range(64)]
    return _timer(lambda: env.reset(seed=0), env.step, acts, steps)


def vector_case(num_envs: int, steps: int) -> Callable[[], float]:
    venv = HMRCVectorEnv("paper", num_envs)
    u = list(np.random.default_rng(0).uniform(-1, 1, (4, num_envs, 2)))
    return _timer(lambda: venv.reset(seed=0), venv.step, u, steps)


def measure(name: str, run: Callable[[], float], env_steps_per_step: int, steps: int, repeats: int) -> dict:
    run()  # warm-up
    times = [run() for _ in range(repeats)]
    tracemalloc.start()
    run()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    med = statistics.median(times)
    rate = env_steps_per_step * steps / med
    print(f"{name:<34} {rate:>14,.0f} env-steps/s   wall {med:7.3f} s   peak {peak / 2**20:8.2f} MiB")
    return {"case": name, "env_steps_per_s": rate, "wall_s": med, "peak_mib": peak / 2**20}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5, help="timed repeats per case (median reported)")
    ap.add_argument("--steps", type=int, default=10000, help="ParallelEnv steps per repeat")
    ap.add_argument("--vector-steps", type=int, default=200, help="vectorised steps per repeat at B >= 1024")
    args = ap.parse_args(argv)
    print(f"median of {args.repeats} repeats")
    measure("ParallelEnv N=2", parallel_case(2, args.steps), 1, args.steps, args.repeats)
    measure("ParallelEnv N=64", parallel_case(64, args.steps // 10), 1, args.steps // 10, args.repeats)
    measure("HMRCVectorEnv B=1 N=2", vector_case(1, args.steps), 1, args.steps, args.repeats)
    for b in (1024, 16384):
        measure(f"HMRCVectorEnv B={b} N=2", vector_case(b, args.vector_steps), b, args.vector_steps, args.repeats)
    print(f"max RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
