"""The adaptive agent's figures of merit, each against its target (docs/adaptive.md).

    python benchmarks/adaptive_targets.py            # about 3 minutes on 2 cores

First episode, no training, fresh agent for every episode:

* ``randomized_human``: 50 held-out humans (seeds 20000-20049): mean, 95th percentile and maximum of
  J/J*, for the joint and the decentralised form (whose forces must equal the joint form's);
* ``adaptive_human``: 5 seeds;
* fixed humans from a prior twice (and half) the truth on every human parameter: ``paper``,
  ``paper_printed``, ``many_robots``, ``spatial`` and a three-robot set that was never tuned on;
* ``individual_costs``: each robot's cost over its Nash cost;
* ``noisy``: against ``optimum_output`` and the frozen prior (``adapt=False``), 5 seeds.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from agents import make_agent
from agents.base import EnvConfig
from hmrc_env import parallel_env
from hmrc_env.optimum import nash_costs, reference
from train.evaluate import run_episode

X2 = {"m": 2.0, "Kp": 1800.0, "Kd": 120.0, "U1": -2.0}
HALF = {"m": 0.5, "Kp": 450.0, "Kd": 30.0, "U1": -0.5}
# Three robots and a human unlike the paper's; never used while choosing the defaults.
THREE = {"n_robots": 3, "m": 3.5, "Kp": 500.0, "Kd": 45.0, "U1": -0.6, "R": (0.02, 0.005, 0.001), "x_start": 0.35}


def episodes(scenario: str, seeds, name: str = "adaptive", env_kw=None, **agent_kw):
    env = parallel_env(scenario, **(env_kw or {}))
    config = EnvConfig.from_env(env)
    out = []
    for s in seeds:
        r = run_episode(env, make_agent(name, **agent_kw), seed=s, config=config, record=True)
        out.append((r, env.episode_params))
    return out


def ratios(runs) -> np.ndarray:
    return np.array([r["J"] / reference(p).J_star for r, p in runs])


def line(label: str, r: np.ndarray, target: str) -> None:
    print(
        f"{label:<52} mean {r.mean():.5f}  p95 {np.percentile(r, 95):.5f}  max {r.max():.5f}"
        f"  (n={r.size})  target {target}"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--humans", type=int, default=50, help="held-out humans of randomized_human (default 50)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    held = range(20_000, 20_000 + args.humans)
    joint = episodes("randomized_human", held)
    dec = episodes("randomized_human", held, "adaptive_decentralised")
    line("randomized_human, held-out, adaptive", ratios(joint), "mean <= 1.005, p95 <= 1.01, max <= 1.03")
    line("randomized_human, held-out, adaptive_decentralised", ratios(dec), "the same")
    gap = max(
        float(np.max(np.abs(np.asarray(a["trajectory"]["forces"]) - np.asarray(b["trajectory"]["forces"]))))
        for (a, _), (b, _) in zip(joint, dec, strict=True)
    )
    print(f"{'  largest |force difference|, decentralised - joint':<52} {gap:.3g} N  target <= 1e-9")
    line("adaptive_human", ratios(episodes("adaptive_human", range(5))), "<= 1.02")
    for scn, kw in (("paper", {}), ("paper_printed", {}), ("many_robots", {}), ("spatial", {}), ("paper", THREE)):
        label = "three robots (never tuned on)" if kw else scn
        for prior_name, prior in (("x2", X2), ("x0.5", HALF)):
            if kw:  # the prior relative to this set's own human
                f = 2.0 if prior_name == "x2" else 0.5
                prior = {"m": kw["m"] * f, "Kp": kw["Kp"] * f, "Kd": kw["Kd"] * f, "U1": kw["U1"] * f}
            line(f"{label}, prior {prior_name}", ratios(episodes(scn, [0], env_kw=kw, **prior)), "<= 1.005")
    for name in ("adaptive", "adaptive_decentralised"):
        ((r, p),) = episodes("individual_costs", [0], name, **X2)
        rel = np.round(r["costs"] / nash_costs(p), 6).tolist()
        print(f"{'individual_costs, ' + name + ', prior x2':<52} each robot / its Nash cost {rel}  target within 0.005")
    for name, kw in (("adaptive", {}), ("adaptive", {"adapt": False}), ("optimum_output", {})):
        label = "noisy, " + name + (" frozen prior (adapt=False)" if kw else "")
        line(label, ratios(episodes("noisy", range(5), name, **kw)), "adaptive <= frozen prior")
    print(f"wall {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
