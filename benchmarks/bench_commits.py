"""ParallelEnv steps/s of this source tree beside other ones (older commits), in one run.

    git worktree add /tmp/hmrc-old <commit>
    python benchmarks/bench_commits.py /tmp/hmrc-old              # N = 2, 64, 256; both info levels here
    python benchmarks/bench_commits.py /tmp/hmrc-old --robots 64 --rounds 9

Absolute steps/s drift with the machine's load, so a speed-up is only meaningful when both trees are
timed together. Every member (a tree and an info level) is its own Python process, with the tree
first on its path; it builds its env, warms it up, then times ``--steps`` steps whenever asked. The
members take turns, in alternating order, within each of ``--rounds`` rounds; the medians are
printed with each member's ratio to the first one (the first tree given). The trees given are
timed at their default info level, since older code may not have the ``info`` option; this tree is
timed at ``info="full"`` and ``info="episode"``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]


def member(n_robots: int, info: str) -> None:
    """Serve timed runs: print the tree imported, then answer each step count on stdin with the seconds
    those steps took."""
    import numpy as np

    import hmrc_env
    from hmrc_env import parallel_env

    kwargs = {} if info == "default" else {"info": info}
    env = parallel_env("many_robots" if n_robots > 2 else "paper", n_robots=n_robots, horizon=1e6, **kwargs)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = [{a: rng.uniform(-1, 1, 1).astype(np.float32) for a in env.agents} for _ in range(64)]
    for k in range(200):  # warm-up
        env.step(actions[k % 64])
    print(Path(hmrc_env.__file__).resolve().parents[1], flush=True)  # ready, and the tree imported
    for line in sys.stdin:
        env.reset(seed=0)
        t = time.perf_counter()
        for k in range(int(line)):
            env.step(actions[k % 64])
        print(time.perf_counter() - t, flush=True)


def _commit(tree: Path) -> str:
    """The tree's short commit id, or "not a git checkout"."""
    try:
        out = subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    except OSError:
        return "git not found"
    return out.stdout.strip() if out.returncode == 0 else "not a git checkout"


def compare(trees: list[Path], robots: list[int], rounds: int, steps: int) -> int:
    members = [(f"{t} ({_commit(t)})", t, "default") for t in trees]
    members += [(f"this tree ({_commit(HERE)}), info={i}", HERE, i) for i in ("full", "episode")]
    print(f"median of {rounds} interleaved rounds; the ratio is to the first member")
    for n in robots:
        n_steps = max(1, steps * 8 // n) if n > 2 else steps
        procs = []
        for _, tree, info in members:
            env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1"}
            cmd = [sys.executable, __file__, "--member", str(n), info]
            p = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
            imported = p.stdout.readline().strip()
            if imported != str(tree):
                p.kill()
                why = f"imported hmrc_env from {imported}" if imported else "could not build the env (see above)"
                sys.exit(f"bench_commits: the member for {tree} {why}")
            procs.append(p)
        times: list[list[float]] = [[] for _ in members]
        for k in range(rounds):
            for i in range(len(members)) if k % 2 == 0 else reversed(range(len(members))):
                procs[i].stdin.write(f"{n_steps}\n")
                procs[i].stdin.flush()
                times[i].append(float(procs[i].stdout.readline()))
        for p in procs:
            p.stdin.close()
            p.wait()
        rates = [n_steps / statistics.median(ts) for ts in times]
        for (name, _, _), rate in zip(members, rates, strict=True):
            print(f"N={n:<4} {name:<40} {rate:>10,.0f} steps/s  {rate / rates[0]:5.2f}x", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("trees", nargs="*", type=Path, help="source trees to time beside this one (e.g. git worktrees)")
    ap.add_argument("--robots", type=int, nargs="+", default=[2, 64, 256], help="numbers of robots")
    ap.add_argument("--rounds", type=int, default=9, help="interleaved rounds (median reported)")
    ap.add_argument("--steps", type=int, default=10000, help="steps per run at N = 2 (8 / N of it for N > 2)")
    ap.add_argument("--member", nargs=2, metavar=("N", "INFO"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.member:
        member(int(args.member[0]), args.member[1])
        return 0
    for t in args.trees:
        if not (t / "hmrc_env" / "__init__.py").is_file():
            ap.error(f"{t} is not an HMRC source tree: it has no hmrc_env/__init__.py")
    if min(args.robots) < 1 or args.rounds < 1 or args.steps < 1:
        ap.error("--robots, --rounds and --steps must be positive")
    return compare([t.resolve() for t in args.trees], args.robots, args.rounds, args.steps)


if __name__ == "__main__":
    raise SystemExit(main())
