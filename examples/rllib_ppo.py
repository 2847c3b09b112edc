"""Train RLlib's PPO on one HMRC scenario and print the deterministic policy's J/J*.

    pip install -e ".[rllib]"
    python examples/rllib_ppo.py --scenario paper --iterations 10 [--independent] [--normalize | --marl-options]
        [--csv curve.csv] [--rllib-defaults] [--train-option num_epochs=10 ...]

The configuration is :func:`hmrc_env.integrations.rllib.ppo_config`: HMRC's training keywords
(``TRAINING_CONFIG``; ``--rllib-defaults``: RLlib's own), one policy shared by the robots
(``--independent``: one per robot), one local env runner, and the deterministic policy's J/J* in
every result. ``--marl-options`` runs the env with
:data:`hmrc_env.integrations.MARL_ENV_OPTIONS` (those of HMRC's BenchMARL task). Each iteration prints
one line (env steps, the deterministic and the training policy's J/J*), also written to ``--csv``.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time

from hmrc_env.integrations import MARL_ENV_OPTIONS
from hmrc_env.integrations.overrides import parse_overrides
from hmrc_env.integrations.rllib import evaluate, ppo_config, training_fields
from hmrc_env.scenarios import scenario_names

FIELDS = ("iteration", "env_steps", "eval_J_ratio", "train_J_ratio", "wall_s")


def main(argv: list[str] | None = None) -> int:
    """Train RLlib PPO on one HMRC scenario and print the deterministic policy's J/J*."""
    ap = argparse.ArgumentParser(prog="python examples/rllib_ppo.py", description=main.__doc__)
    ap.add_argument("--scenario", default="paper", choices=scenario_names())
    ap.add_argument("--iterations", type=int, default=10, help="algo.train() calls (4000 env steps each)")
    ap.add_argument("--independent", action="store_true", help="one policy per robot (default: shared)")
    units = ap.add_mutually_exclusive_group()
    units.add_argument("--normalize", action="store_true", help="the env's learner-friendly units")
    units.add_argument(
        "--marl-options", action="store_true", help="the env options of HMRC's BenchMARL task (MARL_ENV_OPTIONS)"
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--csv", default=None, metavar="PATH", help="write the per-iteration curve to this CSV")
    ap.add_argument(
        "--rllib-defaults", action="store_true", help="RLlib's PPO training defaults instead of HMRC's TRAINING_CONFIG"
    )
    ap.add_argument(
        "--train-option",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a PPOConfig.training keyword, after HMRC's (e.g. num_epochs=5); repeatable",
    )
    args = ap.parse_args(argv)
    if args.iterations < 1:
        ap.error(f"--iterations {args.iterations} is invalid: expected a positive integer")
    try:
        training = parse_overrides(args.train_option, training_fields(), "--train-option", "PPOConfig.training")
    except ValueError as e:
        ap.error(str(e))
    env_options = dict(MARL_ENV_OPTIONS) if args.marl_options else {"normalize": args.normalize}
    config = ppo_config(
        args.scenario,
        shared=not args.independent,
        training=training,
        rllib_defaults=args.rllib_defaults,
        **env_options,
    )
    config = config.debugging(seed=args.seed)
    algo = config.build_algo()
    rows, start = [], time.perf_counter()
    for it in range(1, args.iterations + 1):
        result = algo.train()
        row = {
            "iteration": it,
            "env_steps": result["num_env_steps_sampled_lifetime"],
            "eval_J_ratio": result.get("evaluation", {}).get("env_runners", {}).get("J_ratio", math.nan),
            "train_J_ratio": result["env_runners"].get("J_ratio", math.nan),
            "wall_s": round(time.perf_counter() - start, 1),
        }
        rows.append(row)
        print(
            f"iteration {it}, {row['env_steps']} env steps: J/J* {row['eval_J_ratio']:.4f} (deterministic), "
            f"{row['train_J_ratio']:.4f} (training episodes), {row['wall_s']} s",
            flush=True,
        )
        if args.csv:
            with open(args.csv, "w", newline="") as f:
                writer = csv.DictWriter(f, FIELDS)
                writer.writeheader()
                writer.writerows(rows)
    ratio = evaluate(algo, config, seed=args.seed)
    algo.stop()
    kind = "independent" if args.independent else "shared"
    steps = rows[-1]["env_steps"]
    what = f"{kind}, {'RLlib defaults' if args.rllib_defaults else 'HMRC TRAINING_CONFIG'}"
    print(f"rllib ppo ({what}) on {args.scenario} ({env_options}), {steps} env steps: J/J* = {ratio:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
