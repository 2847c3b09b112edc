"""Time of the exact reference ``J*``: medians of repeats of wall and CPU time, and peak memory,
optionally against older solvers measured in the same rounds.

    python benchmarks/bench_optimum.py                            # this tree's hmrc_env.optimum
    python benchmarks/bench_optimum.py --baseline main            # and main's, interleaved, same run
    python benchmarks/bench_optimum.py --original /work/baseline  # and an older checkout's
    python benchmarks/bench_optimum.py --n 2 8 --dt 0.01 --nash

Times ``reference_cost(params)`` (the sampled system, then the backward recursion) of
``many_robots`` with N robots at each dt (team optimum), and with ``--nash`` of
``individual_costs`` (the Nash recursion). Every solver runs once per round, in alternating order,
so all see the same machine load. ``--baseline REV`` loads ``hmrc_env/optimum.py`` (and
``hmrc_env/aggregate.py``) of the git revision REV beside this tree's (same model, same inputs).
``--original PATH`` runs the code of another checkout (its own model too; ``reference_cost`` from
``hmrc_env.optimum``, or from ``agents.optimum`` where the original code kept it) in a child process
per round, timed inside the child around the call alone. CPU time is the process's
(``time.process_time``), which a loaded machine disturbs less than wall time; peak memory is
tracemalloc's peak over one further, untimed call. Each other solver's speed-up is its median CPU
time over this tree's, and ``|dJ*|/J*`` the relative difference of their values.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

from hmrc_env import make_params
from hmrc_env import optimum as current

# The child of --original: prints {"wall", "cpu", "J", "peak"} of one call (peak only with "peak" in argv).
CHILD = """
import json, os, sys, time, tracemalloc
from hmrc_env import make_params
# The checkout's own solver (an editable install of another tree could otherwise fill a missing module).
if os.path.exists(os.path.join("hmrc_env", "optimum.py")):
    from hmrc_env.optimum import reference_cost
else:
    from agents.optimum import reference_cost
assert os.path.realpath(reference_cost.__code__.co_filename).startswith(os.path.realpath(os.getcwd()))
scenario, n, dt = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
p = make_params(scenario, n_robots=n, dt=dt)
out = {}
if "peak" in sys.argv:
    tracemalloc.start()
    reference_cost(p)
    out["peak"] = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
else:
    w, c = time.perf_counter(), time.process_time()
    out["J"] = reference_cost(p)
    out["wall"], out["cpu"] = time.perf_counter() - w, time.process_time() - c
print(json.dumps(out))
"""

#: One solver: (scenario, N, dt) -> (wall s, CPU s, J*), and the same -> peak bytes.
Timer = Callable[[str, int, float], tuple[float, float, float]]


def load_source(rev: str, path: str, name: str) -> ModuleType:
    """The file ``path`` at git revision ``rev``, imported as module ``name``."""
    root = Path(__file__).resolve().parents[1]
    src = subprocess.run(
        ["git", "-C", str(root), "show", f"{rev}:{path}"], capture_output=True, text=True, check=True
    ).stdout
    file = Path(tempfile.mkdtemp()) / Path(path).name
    file.write_text(src)
    spec = importlib.util.spec_from_file_location(name, file)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up here
    spec.loader.exec_module(module)
    return module


def load_baseline(rev: str) -> ModuleType:
    """``hmrc_env/optimum.py`` at git revision ``rev`` (module ``optimum_<rev>``), with that
    revision's ``hmrc_env/aggregate.py`` where it has one (this tree's model otherwise)."""
    tag = rev.replace("/", "_").replace("-", "_").replace("~", "_").replace("^", "_")
    module = load_source(rev, "hmrc_env/optimum.py", f"optimum_{tag}")
    if hasattr(module, "_aggregate"):
        module._aggregate = load_source(rev, "hmrc_env/aggregate.py", f"aggregate_{tag}")
    return module


def in_process(module: ModuleType) -> tuple[Timer, Callable[[str, int, float], int]]:
    """Timers of ``module.reference_cost`` in this process."""

    def run(scenario: str, n: int, dt: float) -> tuple[float, float, float]:
        p = make_params(scenario, n_robots=n, dt=dt)
        w, c = time.perf_counter(), time.process_time()
        J = module.reference_cost(p)
        return time.perf_counter() - w, time.process_time() - c, J

    def peak(scenario: str, n: int, dt: float) -> int:
        p = make_params(scenario, n_robots=n, dt=dt)
        tracemalloc.start()
        try:
            module.reference_cost(p)
            return tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()

    return run, peak


def in_child(path: str) -> tuple[Timer, Callable[[str, int, float], int]]:
    """Timers of the ``reference_cost`` of the checkout at ``path``, one child process per call."""
    env = {**os.environ, "PYTHONPATH": path}

    def call(*args: str) -> dict:
        out = subprocess.run(
            [sys.executable, "-c", CHILD, *args], cwd=path, env=env, capture_output=True, text=True, check=True
        )
        return json.loads(out.stdout.strip().splitlines()[-1])

    def run(scenario: str, n: int, dt: float) -> tuple[float, float, float]:
        out = call(scenario, str(n), repr(dt))
        return out["wall"], out["cpu"], out["J"]

    return run, lambda scenario, n, dt: call(scenario, str(n), repr(dt), "peak")["peak"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, nargs="+", default=[2, 8, 64, 256], help="numbers of robots")
    ap.add_argument("--dt", type=float, nargs="+", default=[0.01, 0.001], help="control periods")
    ap.add_argument("--repeats", type=int, default=3, help="timed rounds (median reported)")
    ap.add_argument("--baseline", metavar="REV", help="also time hmrc_env/optimum.py of this git revision")
    ap.add_argument("--original", metavar="PATH", help="also time the code of this checkout (child processes)")
    ap.add_argument("--nash", action="store_true", help="also time the Nash recursion (individual_costs)")
    ap.add_argument("--team", action=argparse.BooleanOptionalAction, default=True, help="time the team optimum")
    args = ap.parse_args(argv)
    solvers = {}
    if args.original:
        solvers["original"] = in_child(args.original)
    if args.baseline:
        solvers[args.baseline] = in_process(load_baseline(args.baseline))
    solvers["this tree"] = in_process(current)
    others = [name for name in solvers if name != "this tree"]
    scenarios = (["many_robots"] if args.team else []) + (["individual_costs"] if args.nash else [])
    cases = [(s, n, dt) for s in scenarios for n in args.n for dt in args.dt]
    node = f"{platform.node()}, {platform.processor() or platform.machine()}"
    print(f"J* time, median of {args.repeats} rounds: wall s / CPU s / peak MB (tracemalloc); {node}")
    head = f"{'scenario':<17} {'N':>4} {'dt':>6} {'steps':>6}" + "".join(f" {name:>28}" for name in solvers)
    print(head + "".join(f"  vs {name}: CPU speed-up, |dJ*|/J*" for name in others))
    for scenario, n, dt in cases:
        times: dict[str, list[tuple[float, float]]] = {name: [] for name in solvers}
        values: dict[str, float] = {}
        for r in range(args.repeats):
            order = list(solvers) if r % 2 == 0 else list(reversed(solvers))
            for name in order:
                wall, cpu, values[name] = solvers[name][0](scenario, n, dt)
                times[name].append((wall, cpu))
        wall = {k: statistics.median(t[0] for t in ts) for k, ts in times.items()}
        cpu = {k: statistics.median(t[1] for t in ts) for k, ts in times.items()}
        peak = {k: solvers[k][1](scenario, n, dt) / 2**20 for k in solvers}
        steps = make_params(scenario, n_robots=n, dt=dt).n_steps
        line = f"{scenario:<17} {n:>4} {dt:>6g} {steps:>6}"
        line += "".join(f" {wall[k]:>8.3f} /{cpu[k]:>8.3f} /{peak[k]:>7.1f}" for k in solvers)
        for k in others:
            dJ = abs(values["this tree"] - values[k]) / abs(values[k])
            line += f"  {cpu[k] / cpu['this tree']:>{len(k) + 17}.1f}x, {dJ:>8.1e}"
        print(line, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
