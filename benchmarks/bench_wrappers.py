"""The ParallelEnv's step beside the step of the MARL libraries that wrap it: µs per env step.

    python benchmarks/bench_wrappers.py              # N = 64 and 256, both info levels
    python benchmarks/bench_wrappers.py --robots 2 64 --repeats 7

Run it in the MARL virtualenv (the ``marl`` extra; docs/integrations.md). For each N and each
``info`` level (``"full"``, ``"episode"``) it times, in alternating order within each of
``--repeats`` rounds (medians):

* ``env``: ``HMRCParallelEnv.step`` alone, with a fixed joint action;
* ``TorchRL``: ``PettingZooWrapper(env).step`` (what BenchMARL runs), with a fixed action tensordict;
* ``RLlib``: the local env runner's ``sample`` of RLlib's default PPO with one shared policy
  (``hmrc_env.integrations.rllib.ppo_config``), per env step; it includes the policy's forward pass.

Then, with TorchRL, µs per env step (frame) of the batched :class:`~hmrc_env.integrations.torchrl.HMRCTorchRLEnv`
at ``--batch`` sizes B (one ``step`` moves B episodes), beside ``PettingZooWrapper`` at
``info="episode"``, in the same alternating rounds.

Libraries that are not installed are skipped. Peak memory is not measured (the libraries dominate it).
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from hmrc_env import parallel_env
from hmrc_env.options import INFOS


def _env(n_robots: int, info: str):
    if n_robots == 2:
        return parallel_env("paper", horizon=1e6, info=info)
    return parallel_env("many_robots", n_robots=n_robots, horizon=1e6, info=info)


def _repeat(step: Callable[[Any], object], action: Any) -> Callable[[int], None]:
    """``steps -> None``: ``steps`` calls of ``step(action)``."""

    def run(steps: int) -> None:
        for _ in range(steps):
            step(action)

    return run


def env_run(n_robots: int, info: str) -> Callable[[int], None]:
    env = _env(n_robots, info)
    env.reset(seed=0)
    return _repeat(env.step, {a: np.full(env.action_space(a).shape, 0.1, np.float32) for a in env.agents})


def torchrl_run(n_robots: int, info: str) -> Callable[[int], None] | None:
    try:
        from torchrl.envs import PettingZooWrapper
    except ImportError:
        return None
    env = PettingZooWrapper(_env(n_robots, info), return_state=True, use_mask=False)
    return _repeat(env.step, env.rand_action(env.reset()))


def native_run(n_robots: int, num_envs: int) -> Callable[[int], None]:
    """``HMRCTorchRLEnv.step``: one call steps ``num_envs`` episodes."""
    from hmrc_env.integrations.torchrl import HMRCTorchRLEnv

    scenario = {"scenario": "paper"} if n_robots == 2 else {"scenario": "many_robots", "n_robots": n_robots}
    env = HMRCTorchRLEnv(**scenario, num_envs=num_envs, horizon=1e6)
    env.set_seed(0)
    return _repeat(env.step, env.rand_action(env.reset()))


def rllib_run(n_robots: int, info: str) -> Callable[[int], None] | None:
    try:
        from hmrc_env.integrations.rllib import ppo_config
    except ImportError:
        return None
    scenario = {"scenario": "paper"} if n_robots == 2 else {"scenario": "many_robots", "n_robots": n_robots}
    algo = ppo_config(**scenario, horizon=1e6, info=info).build_algo()
    runner = algo.env_runner
    runner.sample(num_timesteps=10)
    return lambda steps: runner.sample(num_timesteps=steps)


def _time(run: Callable[[int], None], steps: int) -> float:
    t = time.perf_counter()
    run(steps)
    return (time.perf_counter() - t) / steps


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", type=int, nargs="+", default=[64, 256], help="values of N")
    ap.add_argument("--repeats", type=int, default=5, help="timed rounds (median reported)")
    ap.add_argument("--steps", type=int, default=4000, help="steps per round of the bare env, divided by N")
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 8, 64, 512], help="B of the batched TorchRL env")
    args = ap.parse_args(argv)
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    # Every member is built before any is timed: Ray keeps starting up for a while after RLlib's first build.
    cases = {}
    for n in args.robots:
        for info in INFOS:
            runs = {"env": env_run(n, info), "TorchRL": torchrl_run(n, info), "RLlib": rllib_run(n, info)}
            cases[n, info] = {k: r for k, r in runs.items() if r is not None}
    print(f"µs per env step, median of {args.repeats} alternating rounds")
    print(f"{'N':>4} {'info':<8} {'env':>9} {'TorchRL':>10} {'RLlib':>10} {'TorchRL / env':>14} {'RLlib / env':>12}")
    for (n, info), runs in cases.items():
        # Rounds of a similar length for every member: the libraries' steps are far dearer.
        steps = {"env": max(20, args.steps // n), "TorchRL": max(5, 200 // n), "RLlib": max(5, 200 // n)}
        times: dict[str, list[float]] = {k: [] for k in runs}
        for k in range(args.repeats + 1):  # the first round warms up and is not counted
            for name in runs if k % 2 == 0 else reversed(runs):
                t = _time(runs[name], steps[name])
                if k:
                    times[name].append(t)
        us = {k: 1e6 * statistics.median(v) for k, v in times.items()}
        libs = [f"{us[k]:,.0f}" if k in us else "-" for k in ("TorchRL", "RLlib")]
        ratios = [f"{us[k] / us['env']:,.0f}x" if k in us else "-" for k in ("TorchRL", "RLlib")]
        print(f"{n:>4} {info:<8} {us['env']:>9,.0f} {libs[0]:>10} {libs[1]:>10} {ratios[0]:>14} {ratios[1]:>12}")
    if torchrl_run(2, "episode") is not None:
        batched(args.robots, args.batch, args.repeats)
    return 0


def batched(robots: list[int], batch: list[int], repeats: int) -> None:
    """µs per frame: PettingZooWrapper (info="episode") against HMRCTorchRLEnv at each B."""
    print(f"\nµs per frame (env step), median of {repeats} alternating rounds")
    print(f"{'N':>4} {'PettingZooWrapper':>18} " + " ".join(f"{f'B={b}':>10}" for b in batch) + "   wrapper / B=max")
    for n in robots:
        runs = {"wrapper": (torchrl_run(n, "episode"), 1)} | {b: (native_run(n, b), b) for b in batch}
        steps = {k: max(3, 200 // n) for k in runs}
        times: dict[Any, list[float]] = {k: [] for k in runs}
        for k in range(repeats + 1):  # the first round warms up
            for name in runs if k % 2 == 0 else reversed(runs):
                run, frames = runs[name]
                t = _time(run, steps[name]) / frames
                if k:
                    times[name].append(t)
        us = {k: 1e6 * statistics.median(v) for k, v in times.items()}
        cells = " ".join(f"{us[b]:>10,.2f}" for b in batch)
        print(f"{n:>4} {us['wrapper']:>18,.0f} {cells}   {us['wrapper'] / us[batch[-1]]:,.0f}x")


if __name__ == "__main__":
    raise SystemExit(main())
