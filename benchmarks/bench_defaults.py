"""Library defaults on the learner-friendly option: J/J* of an untuned SB3 learner against training time.

    python benchmarks/bench_defaults.py                          # PPO, 300k env steps, seed 0 (about 15 CPU-min)
    python benchmarks/bench_defaults.py --seeds 0 1 --timesteps 150000
    python benchmarks/bench_defaults.py --si                     # the same learner in SI units (the "before")
    python benchmarks/bench_defaults.py --algo sac --timesteps 20000

Each run is ``ALGO("MlpPolicy", gymnasium.make("hmrc/HMRC-v0", normalize=True), seed=s)`` and
``learn``: Stable-Baselines3's default hyperparameters, one env, the joint action (one policy for
every robot's force), nothing set but the env's ``normalize=True`` (``--si``: not even that). Every
``--eval-every`` env steps the deterministic policy runs one episode on a separate env (reset with
seed ``--eval-seed``), and its final info's ``J_ratio`` (the evaluator's J*) is printed with the
training process's CPU and wall seconds at that point (evaluation excluded from neither; it is one
episode). The summary gives, per run, the env steps and CPU seconds to first reach 1.5, 1.2 and
1.1 J* and the final J/J*. This is the evidence for "an off-the-shelf algorithm reaches 1.10 J*
with only the learner-friendly option"; docs/integrations.md quotes its runs.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from bench_ppo import THRESHOLDS

ALGOS = ("ppo", "a2c", "sac", "td3")


def deterministic_ratio(model, env, seed: int) -> float:
    """J/J* of one deterministic episode of ``model`` on ``env`` (the final info's ``J_ratio``)."""
    obs, _ = env.reset(seed=seed)
    while True:
        action, _ = model.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return float(info["J_ratio"])


def run_one(algo: str, seed: int, args: argparse.Namespace) -> list[dict[str, float]]:
    """Train one learner with SB3's defaults; its evaluation rows (step, cpu_time, wall_time, J_ratio)."""
    import gymnasium
    import stable_baselines3
    from stable_baselines3.common.callbacks import BaseCallback

    import hmrc_env  # noqa: F401  (registers hmrc/HMRC-v0)

    kwargs = {"scenario": args.scenario, "normalize": not args.si}
    env, eval_env = gymnasium.make("hmrc/HMRC-v0", **kwargs), gymnasium.make("hmrc/HMRC-v0", **kwargs)
    rows: list[dict[str, float]] = []
    t0, c0 = time.perf_counter(), time.process_time()

    class Evaluate(BaseCallback):
        def _on_step(self) -> bool:
            n = self.num_timesteps
            if n % args.eval_every == 0:
                row = {"step": n, "cpu_time": time.process_time() - c0, "wall_time": time.perf_counter() - t0}
                row["J_ratio"] = deterministic_ratio(self.model, eval_env, args.eval_seed)
                rows.append(row)
                print(json.dumps({"algo": algo, "seed": seed, **{k: round(v, 4) for k, v in row.items()}}), flush=True)
            return n < args.timesteps

    cls = getattr(stable_baselines3, algo.upper())
    model = cls("MlpPolicy", env, seed=seed)
    model.learn(total_timesteps=args.timesteps, callback=Evaluate())
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algo", choices=ALGOS, default="ppo")
    p.add_argument("--scenario", default="paper")
    p.add_argument("--timesteps", type=int, default=300_000, help="env steps per run")
    p.add_argument("--eval-every", type=int, default=10_240, help="env steps between evaluations")
    p.add_argument("--eval-seed", type=int, default=12345)
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--si", action="store_true", help="SI units (normalize=False): the learner without the option")
    args = p.parse_args(argv)
    if args.timesteps < 1 or args.eval_every < 1:
        p.error(f"--timesteps {args.timesteps} and --eval-every {args.eval_every} must be >= 1")
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        print("bench_defaults: needs Stable-Baselines3: pip install torch==2.13.0 && pip install -e '.[sb3]'")
        return 2
    header = " | ".join(f"steps, CPU s to {t}" for t in THRESHOLDS)
    summary = [f"| run | {header} | final J/J* | CPU s |", "|---" * (len(THRESHOLDS) + 3) + "|"]
    for seed in args.seeds:
        rows = run_one(args.algo, seed, args)
        cells = []
        for level in THRESHOLDS:
            hit = next((r for r in rows if r["J_ratio"] <= level), None)
            cells.append("never" if hit is None else f"{hit['step']:,.0f}, {hit['cpu_time']:.0f}")
        last = rows[-1] if rows else {"J_ratio": float("nan"), "cpu_time": float("nan")}
        name = f"{args.algo} seed {seed}{' (SI)' if args.si else ''}"
        summary.append(f"| {name} | {' | '.join(cells)} | {last['J_ratio']:.3f} | {last['cpu_time']:.0f} |")
    print("\n".join(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
