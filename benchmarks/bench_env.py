"""Environment throughput: steps/s (median of repeats), wall time and peak memory.

    python benchmarks/bench_env.py            # the issue's cases
    python benchmarks/bench_env.py --repeats 7 --steps 20000
    python benchmarks/bench_env.py --peers    # HMRC / MPE, multiwalker, VMAS, interleaved, with the ratios

ParallelEnv at N = 2, 64 and 256 (one ``step`` per env step, random forces prepared beforehand),
and at N = 64 and 256 with ``info="episode"`` (only J, J*, J/J* in the infos);
the batched core :class:`~hmrc_env.batch.Episodes` stepped as the SB3 ``VecEnv``s step it, at
B = 1, 1024, 16384 and 65536 with N = 2 (env-steps/s = B x steps/s). Each case but B = 1 is timed
in alternation with its floor, the same step's math in bare NumPy (:func:`parallel_floor_runner`,
:func:`vector_floor_runner`), round by round so that both see the same load, and the case's ratio
to it is printed. Peak
memory is measured in a separate pass under tracemalloc (which slows code), so it does not
distort the timings; the process's max RSS is printed at the end.

``--peers`` times HMRC beside the peers that are installed (``pip install -e ".[peers]"``): MPE's
``simple_spread_v4`` (mpe2, or ``simple_spread_v3`` of ``pettingzoo.mpe``) with as many agents
as HMRC has robots, ``multiwalker_v10`` (pettingzoo[sisl], 3 walkers, reset when it falls) and
VMAS ``transport`` on the CPU (4 agents) against the batched core. Every timed run lasts about
``--seconds`` (its step count is calibrated once), and the members of a row run in alternating
order within each of ``--repeats`` rounds, so they see the same machine load; medians are printed
with the HMRC / peer ratios, the date, the machine, the BLAS kernel and the library versions.
"""

from __future__ import annotations

import argparse
import datetime
import importlib
import os
import platform
import resource
import statistics
import sys
import time
import tracemalloc
from collections.abc import Callable
from typing import Any

import numpy as np

from hmrc_env import parallel_env
from hmrc_env.batch import Episodes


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


#: ``steps -> run``: a case whose length is chosen later (the peer comparison calibrates it).
Runner = Callable[[int], Callable[[], float]]


def parallel_runner(n_robots: int, info: str = "full") -> Runner:
    env = parallel_env("many_robots" if n_robots > 2 else "paper", n_robots=n_robots, horizon=1e6, info=info)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = [{a: rng.uniform(-1, 1, 1).astype(np.float32) for a in env.agents} for _ in range(64)]
    return lambda steps: _timer(lambda: env.reset(seed=0), env.step, acts, steps)


def vector_runner(num_envs: int) -> Runner:
    """The batched core's step as the SB3 ``VecEnv``s take it: checked forces, one step of every
    env, the observations, same-step reset of the ended episodes and the ``(B, N)`` rewards."""
    e = Episodes(num_envs, "paper")
    N = e.params.n_robots
    u = list(np.random.default_rng(0).uniform(-1, 1, (4, num_envs, 2)))

    def reset() -> None:
        e.seed(0)
        e.reset()

    def step(actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        costs, res = e.advance(e.forces(actions))
        obs = e.observe()
        if res.truncated.any():
            e.reset(np.flatnonzero(res.truncated))
            obs = e.observe()
        return obs, np.repeat(e.rewards(costs)[:, None], N, axis=1)

    return lambda steps: _timer(reset, step, u, steps)


# ----------------------------------------------------------------------------------- floors
def _floor_table(rows: int, n: int, m: int) -> np.ndarray:
    """A step table ``(rows, n + m)`` of the simulator's shape: ``[z+; cost rows] = W [z; u]``, with a
    contracting state block so that a long run stays in range (the values do not matter for speed)."""
    W = np.random.default_rng(1).uniform(-0.1, 0.1, (rows, n + m)) / (n + m)
    W[:n, :n] += 0.5 * np.eye(n)
    return W


def parallel_floor_runner(n_robots: int) -> Runner:
    """The ParallelEnv step's math in bare NumPy, the floor of its cost: clip the joint force, one
    product of the step table (n + 4 n rows, as the env's cost terms), the state update, the cost
    (state rows and forces) and the float32 observation, on arrays prepared beforehand; no dicts."""
    env = parallel_env("many_robots" if n_robots > 2 else "paper", n_robots=n_robots, horizon=1e6)
    lay, limit = env.simulator.layout, env.params.force_limit
    n, m = lay.n, lay.n_u
    W = _floor_table(5 * n, n, m)
    dtR = (env.params.dt * env.params.R_resolved)[:, None]
    rows = np.r_[np.arange(2 * lay.dim), np.arange(n - lay.k2, n + m)]  # [xdot, x, w1, forces]
    X = np.zeros((n + m, 1))
    rng = np.random.default_rng(0)
    acts = [rng.uniform(-1, 1, (m, 1)) for _ in range(64)]

    def step(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        uc = X[n:]
        np.clip(u, -limit, limit, out=uc)
        Y = W @ X
        F = Y[n:]
        cost = np.add.reduce(F * F, axis=0) + np.add.reduce(uc * uc * dtR, axis=0)
        X[:n] = Y[:n]
        return X[rows, 0].astype(np.float32), cost

    return lambda steps: _timer(lambda: X.fill(0.0), step, acts, steps)


def vector_floor_runner(num_envs: int) -> Runner:
    """The vector step's math in bare NumPy for B = ``num_envs`` envs of ``paper``: clip, one product
    of the (n + n + m)-row table, the state update, the team cost, the ``(B, N)`` rewards and the
    ``(B, n_obs)`` float32 observations; no checks, no auto-reset."""
    e = Episodes(num_envs, "paper")
    lay, limit, N = e.sim.layout, e.params.force_limit, e.params.n_robots
    n, m = lay.n, lay.n_u
    W = _floor_table(2 * n + m, n, m)
    rows = np.r_[np.arange(2 * lay.dim), np.arange(n - lay.k2, n + m)]  # [xdot, x, w1, forces]
    X = np.zeros((n + m, num_envs))
    u = list(np.random.default_rng(0).uniform(-1, 1, (4, num_envs, m)))

    def step(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        np.clip(u.T, -limit, limit, out=X[n:])
        Y = W @ X
        F = Y[n:]
        cost = np.add.reduce(F * F, axis=0)
        X[:n] = Y[:n]
        obs = np.empty((num_envs, rows.size), np.float32)
        obs[:] = X[rows].T
        return obs, np.repeat(-cost[:, None], N, axis=1)

    return lambda steps: _timer(lambda: X.fill(0.0), step, u, steps)


def parallel_case(n_robots: int, steps: int) -> Callable[[], float]:
    return parallel_runner(n_robots)(steps)


def vector_case(num_envs: int, steps: int) -> Callable[[], float]:
    return vector_runner(num_envs)(steps)


def measure(
    names: list[str], runs: list[Callable[[], float]], env_steps_per_step: int, steps: int, repeats: int
) -> list[float]:
    """Time ``runs`` (a case and its floor) in alternating order within each of ``repeats`` rounds,
    so that both see the same machine load; print and return their median env-steps/s."""
    for run in runs:
        run()  # warm-up
    times: list[list[float]] = [[] for _ in runs]
    for k in range(repeats):
        order = range(len(runs)) if k % 2 == 0 else reversed(range(len(runs)))
        for i in order:
            times[i].append(runs[i]())
    rates = []
    for name, run, ts in zip(names, runs, times, strict=True):
        tracemalloc.start()
        run()
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        med = statistics.median(ts)
        rates.append(env_steps_per_step * steps / med)
        print(f"{name:<34} {rates[-1]:>14,.0f} env-steps/s   wall {med:7.3f} s   peak {peak / 2**20:8.2f} MiB")
    return rates


# ----------------------------------------------------------------------------------- peers
def _mpe_runner(n_agents: int) -> Runner | None:
    spread = None
    for module in ("mpe2.simple_spread_v4", "pettingzoo.mpe.simple_spread_v3"):
        try:
            spread = importlib.import_module(module)
            break
        except ImportError:
            continue
    if spread is None:
        return None
    env = spread.parallel_env(N=n_agents, max_cycles=10**9, continuous_actions=True)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    box = {a: env.action_space(a) for a in env.agents}
    acts = [{a: rng.uniform(b.low, b.high).astype(np.float32) for a, b in box.items()} for _ in range(64)]
    return lambda steps: _timer(lambda: env.reset(seed=0), env.step, acts, steps)


def _multiwalker_runner() -> Runner | None:
    try:
        from pettingzoo.sisl import multiwalker_v10
    except ImportError:
        return None
    env = multiwalker_v10.parallel_env()
    env.reset(seed=0)
    agents = list(env.agents)
    rng = np.random.default_rng(0)
    acts = [{a: rng.uniform(-1, 1, 4).astype(np.float32) for a in agents} for _ in range(64)]

    def step(action: dict) -> None:
        if not env.agents:  # a walker fell or the package dropped: a new episode (counted in the time)
            env.reset()
        env.step(action)

    return lambda steps: _timer(lambda: env.reset(seed=0), step, acts, steps)


def _vmas_runner(num_envs: int) -> Runner | None:
    try:
        import torch
        import vmas
    except ImportError:
        return None
    env = vmas.make_env("transport", num_envs=num_envs, device="cpu", continuous_actions=True, seed=0)
    env.reset()
    gen = torch.Generator().manual_seed(0)
    acts = [[torch.rand(num_envs, 2, generator=gen) * 2 - 1 for _ in env.agents] for _ in range(4)]
    return lambda steps: _timer(env.reset, env.step, acts, steps)


def _calibrated(runner: Runner, seconds: float) -> tuple[Callable[[], float], int]:
    """A run of ``runner`` lasting about ``seconds``, and its step count (grown from 1 step)."""
    steps = 1
    while (t := runner(steps)()) < 0.1 * seconds and steps < 10**7:
        steps *= 4
    steps = max(1, round(steps * seconds / max(t, 1e-9)))
    return runner(steps), steps


def _machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    try:
        from threadpoolctl import threadpool_info

        blas = ", ".join(
            f"{os.path.basename(os.path.dirname(i['filepath']))}: {i['internal_api']} {i['version']} "
            f"{i.get('architecture', '')} ({i['num_threads']} threads)"
            for i in threadpool_info()
            if i["user_api"] == "blas"
        )
    except ImportError:
        blas = "unknown (threadpoolctl not installed)"
    versions = []
    for name in ("numpy", "pettingzoo", "mpe2", "vmas", "torch"):
        try:
            versions.append(f"{name} {importlib.import_module(name).__version__}")
        except ImportError:
            pass
    if "torch" in sys.modules:
        versions.append(f"torch threads {sys.modules['torch'].get_num_threads()}")
    date = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return f"{date}; {cpu}, {os.cpu_count()} cores; BLAS {blas}; {', '.join(versions)}"


def compare_peers(repeats: int, seconds: float) -> int:
    rows: list[tuple[str, int, list[tuple[str, Runner | None]]]] = [
        (f"ParallelEnv N={n}", 1, [("HMRC", parallel_runner(n)), (f"MPE simple_spread N={n}", _mpe_runner(n))])
        for n in (2, 64, 256)
    ]
    rows[0][2].append(("multiwalker_v10 (3 walkers)", _multiwalker_runner()))
    rows += [
        (f"batched core B={b}", b, [("HMRC", vector_runner(b)), ("VMAS transport (CPU)", _vmas_runner(b))])
        for b in (1024, 16384, 65536)
    ]
    print(_machine())
    print(f"median of {repeats} interleaved rounds, runs of about {seconds:g} s; env-steps/s")
    print(f"{'case':<22} {'HMRC':>12}  {'peer':<28} {'peer':>12} {'HMRC / peer':>12}")
    for case, per_step, members in rows:
        members = [(name, r) for name, r in members if r is not None]
        runs = {name: _calibrated(r, seconds) for name, r in members}
        times: dict[str, list[float]] = {name: [] for name in runs}
        for k in range(repeats):
            for name in runs if k % 2 == 0 else reversed(runs):
                times[name].append(runs[name][0]())
        rate = {name: per_step * runs[name][1] / statistics.median(ts) for name, ts in times.items()}
        peers = [name for name in rate if name != "HMRC"] or ["(no peer installed)"]
        for name in peers:
            ratio = f"{rate['HMRC'] / rate[name]:>11,.1f}x" if name in rate else ""
            peer = f"{rate[name]:>12,.{0 if rate[name] >= 100 else 2}f}" if name in rate else ""
            print(f"{case:<22} {rate['HMRC']:>12,.0f}  {name:<28} {peer:>12} {ratio:>12}", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5, help="timed repeats per case (median reported)")
    ap.add_argument("--steps", type=int, default=10000, help="ParallelEnv steps per repeat")
    ap.add_argument("--vector-steps", type=int, default=200, help="vectorised steps per repeat at B >= 1024")
    ap.add_argument(
        "--peers",
        action="store_true",
        help="instead: HMRC beside MPE, multiwalker and VMAS (those installed; the 'peers' extra), interleaved",
    )
    ap.add_argument("--seconds", type=float, default=1.0, help="with --peers: the length of each timed run")
    args = ap.parse_args(argv)
    if args.peers:
        return compare_peers(args.repeats, args.seconds)
    print(
        f"median of {args.repeats} rounds, each case alternating with its 'floor' (the same step's math in "
        "bare NumPy: no API, no checks)"
    )
    cases = [
        (f"ParallelEnv N={n}", parallel_runner(n), parallel_floor_runner(n), 1, s)
        for n, s in ((2, args.steps), (64, args.steps // 10), (256, args.steps // 40))
    ]
    cases += [
        (f"ParallelEnv N={n} info=episode", parallel_runner(n, "episode"), parallel_floor_runner(n), 1, s)
        for n, s in ((64, args.steps // 4), (256, args.steps // 16))
    ]
    cases.append(("batched core B=1 N=2", vector_runner(1), None, 1, args.steps))
    cases += [
        (f"batched core B={b} N=2", vector_runner(b), vector_floor_runner(b), b, args.vector_steps)
        for b in (1024, 16384, 65536)
    ]
    for name, runner, floor, per_step, steps in cases:
        if floor is None:
            measure([name], [runner(steps)], per_step, steps, args.repeats)
            continue
        names = [name, f"  floor ({next(t for t in name.split() if '=' in t)})"]
        case, base = measure(names, [runner(steps), floor(steps)], per_step, steps, args.repeats)
        print(f"  {name} / floor: {case / base:.3f}")
    print(f"max RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
