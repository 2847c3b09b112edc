"""Time of the exact reference ``J*`` (median of repeats), optionally against an older solver.

    python benchmarks/bench_optimum.py                      # this tree's hmrc_env.optimum
    python benchmarks/bench_optimum.py --baseline main      # and main's, interleaved, same run
    python benchmarks/bench_optimum.py --n 2 8 --dt 0.01 --nash

Times ``reference_cost(params)`` (the sampled system, then the backward recursion) of
``many_robots`` with N robots at each dt (team optimum), and with ``--nash`` of
``individual_costs`` (the Nash recursion). ``--baseline REV`` loads ``hmrc_env/optimum.py`` of the
git revision REV beside this tree's (same model, same inputs) and times both in alternating order
within each round, so both see the same machine load; it also prints the relative difference of
the two values of ``J*``.
"""

from __future__ import annotations

import argparse
import importlib.util
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType

from hmrc_env import make_params
from hmrc_env import optimum as current


def load_baseline(rev: str) -> ModuleType:
    """``hmrc_env/optimum.py`` at git revision ``rev``, imported as module ``optimum_<rev>``."""
    root = Path(__file__).resolve().parents[1]
    src = subprocess.run(
        ["git", "-C", str(root), "show", f"{rev}:hmrc_env/optimum.py"], capture_output=True, text=True, check=True
    ).stdout
    path = Path(tempfile.mkdtemp()) / "optimum_baseline.py"
    path.write_text(src)
    name = f"optimum_{rev}".replace("/", "_").replace("-", "_")
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up here
    spec.loader.exec_module(module)
    return module


def timed(fn, *args) -> tuple[float, float]:
    t = time.perf_counter()
    value = fn(*args)
    return time.perf_counter() - t, value


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, nargs="+", default=[2, 8, 64, 256], help="numbers of robots")
    ap.add_argument("--dt", type=float, nargs="+", default=[0.01, 0.001], help="control periods")
    ap.add_argument("--repeats", type=int, default=3, help="timed rounds (median reported)")
    ap.add_argument("--baseline", metavar="REV", help="also time hmrc_env/optimum.py of this git revision")
    ap.add_argument("--nash", action="store_true", help="also time the Nash recursion (individual_costs)")
    args = ap.parse_args(argv)
    solvers = {"this tree": current}
    if args.baseline:
        solvers = {args.baseline: load_baseline(args.baseline), **solvers}
    cases = [("many_robots", n, dt) for n in args.n for dt in args.dt]
    if args.nash:
        cases += [("individual_costs", n, dt) for n in args.n for dt in args.dt]
    print(f"J* time, median of {args.repeats} rounds; {platform.node()}, {platform.processor() or platform.machine()}")
    print(f"{'scenario':<17} {'N':>4} {'dt':>6} {'steps':>6}" + "".join(f" {name:>12}" for name in solvers), end="")
    print("   speed-up   |dJ*|/J*" if args.baseline else "")
    for scenario, n, dt in cases:
        p = make_params(scenario, n_robots=n, dt=dt)
        times: dict[str, list[float]] = {name: [] for name in solvers}
        values: dict[str, float] = {}
        for r in range(args.repeats):
            order = list(solvers) if r % 2 == 0 else list(reversed(solvers))
            for name in order:
                t, values[name] = timed(solvers[name].reference_cost, p)
                times[name].append(t)
        med = {name: statistics.median(ts) for name, ts in times.items()}
        line = f"{scenario:<17} {n:>4} {dt:>6g} {p.n_steps:>6}" + "".join(f" {med[k]:>10.4f} s" for k in solvers)
        if args.baseline:
            J0, J1 = values[args.baseline], values["this tree"]
            line += f"   {med[args.baseline] / med['this tree']:>7.1f}x   {abs(J1 - J0) / abs(J0):.1e}"
        print(line, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
