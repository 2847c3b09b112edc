"""The adaptive agent on humans it has never seen: docs/img/adaptive.png and its numbers.

    python benchmarks/adaptive_figure.py                   # 50 held-out humans, seeds 20000-20049
    python benchmarks/adaptive_figure.py --humans 10 --out /tmp/adaptive.png

Left: J/J* of the first episode on each held-out human of ``randomized_human`` for ``adaptive`` (and
``adaptive_decentralised``, whose forces are the same), ``impedance``, ``adp_q_online`` and ``adp_q``
trained as the short benchmark trains it (5 episodes on seeds from 10000, then frozen). Right: the
relative error of the adaptive agent's estimate of each human parameter over one episode (seed
20000), from a prior that is twice the truth on every parameter. Prints every agent's mean, median,
95th percentile and maximum, and writes them beside the figure as JSON.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from agents import make_agent
from agents.base import EnvConfig
from hmrc_env import parallel_env
from hmrc_env.optimum import reference
from train.evaluate import evaluate, run_episode

HELD_OUT = 20_000


def first_episodes(name: str, seeds: list[int], **kwargs) -> np.ndarray:
    """J/J* of a fresh agent's first episode on each seed's human (``adp_q``: trained, then frozen)."""
    env = parallel_env("randomized_human")
    config = EnvConfig.from_env(env)
    trained = None
    if name == "adp_q":
        trained = make_agent("adp_q", episodes_per_step=1, improvements=5)
        evaluate(trained, "randomized_human", [10_000], 5, {}, plot=False)
        trained.learning = False
    out = []
    for s in seeds:
        agent = trained if trained is not None else make_agent(name, **kwargs)
        J = run_episode(env, agent, seed=s, config=config)["J"]
        out.append(J / reference(env.episode_params).J_star)
    return np.array(out)


def convergence(seed: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Relative error of each estimated parameter against the step it was accepted at."""
    env = parallel_env("randomized_human")
    agent = make_agent("adaptive", m=2.0, Kp=1800.0, Kd=120.0, U1=-2.0)
    run_episode(env, agent, seed=seed, config=EnvConfig.from_env(env))
    p = env.episode_params
    truth = {"m": p.m, "Kp": float(p.Kp[0, 0]), "Kd": float(p.Kd[0, 0]), "U1": float(p.U1[0, 0])}
    hist = agent.history()
    steps = np.array([h["step"] for h in hist], dtype=float)
    err = {}
    for k, v in truth.items():
        est = np.array([h[k] if np.ndim(h[k]) == 0 else h[k][0][0] for h in hist])
        err[k] = np.abs(est - v) / abs(v)
    return steps * p.dt, err


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--humans", type=int, default=50, help="held-out humans, seeds from 20000 (default 50)")
    ap.add_argument("--out", type=Path, default=Path("docs/img/adaptive.png"), help="the figure (PNG)")
    args = ap.parse_args(argv)
    if args.humans < 1:
        ap.error(f"--humans {args.humans}: expected at least 1")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seeds = list(range(HELD_OUT, HELD_OUT + args.humans))
    names = ["adaptive", "adaptive_decentralised", "impedance", "adp_q_online", "adp_q"]
    ratios, stats = {}, {}
    for name in names:
        t = time.perf_counter()
        r = ratios[name] = first_episodes(name, seeds)
        stats[name] = {
            "mean": float(r.mean()),
            "median": float(np.median(r)),
            "p95": float(np.percentile(r, 95)),
            "max": float(r.max()),
            "wall_s": time.perf_counter() - t,
        }
        s = stats[name]
        print(
            f"{name:<24} mean {s['mean']:.5f}  median {s['median']:.5f}  p95 {s['p95']:.5f}  max {s['max']:.5f}"
            f"  ({len(seeds)} humans, {s['wall_s']:.1f} s)"
        )
    t, err = convergence(HELD_OUT)

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.2))
    order = np.argsort(ratios["impedance"])
    x = np.arange(len(seeds))
    for name, style in (
        ("adp_q", "v"),
        ("adp_q_online", "s"),
        ("impedance", "o"),
        ("adaptive", "*"),
    ):
        ax.semilogy(x, ratios[name][order] - 1.0, style, ms=4, label=f"{name} (mean {stats[name]['mean']:.4f})")
    ax.set_xlabel(f"held-out human of randomized_human (seeds {seeds[0]}-{seeds[-1]}, sorted by impedance)")
    ax.set_ylabel("J/J* - 1, first episode (log scale)")
    ax.set_title("Unknown human, first episode, no training")
    ax.legend(fontsize=8)
    for k, e in err.items():
        bx.semilogy(t, np.maximum(e, 1e-12), ".-", ms=3, label=k)
    bx.set_xlabel(f"time of the accepted estimate [s] (seed {HELD_OUT}, prior twice the truth)")
    bx.set_ylabel("relative error of the estimate (log scale)")
    bx.set_title("The estimate over one episode")
    bx.legend(fontsize=8)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    args.out.with_suffix(".json").write_text(json.dumps({"seeds": seeds, "stats": stats}, indent=1) + "\n")
    print(f"wrote {args.out} and {args.out.with_suffix('.json')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
