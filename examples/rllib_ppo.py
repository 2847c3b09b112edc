"""Train RLlib's PPO (its defaults) on one HMRC scenario and print the deterministic policy's J/J*.

    pip install -e ".[rllib]"
    python examples/rllib_ppo.py --scenario paper --iterations 10 [--independent] [--normalize]

The configuration is :func:`hmrc_env.integrations.rllib.ppo_config`: one policy shared by the
robots (``--independent``: one per robot), one local env runner, and the deterministic policy's
J/J* in every result.
"""

from __future__ import annotations

import argparse
import sys

from hmrc_env.integrations.rllib import evaluate, ppo_config
from hmrc_env.scenarios import scenario_names


def main(argv: list[str] | None = None) -> int:
    """Train RLlib PPO (defaults) on one HMRC scenario and print the deterministic policy's J/J*."""
    ap = argparse.ArgumentParser(prog="python examples/rllib_ppo.py", description=main.__doc__)
    ap.add_argument("--scenario", default="paper", choices=scenario_names())
    ap.add_argument("--iterations", type=int, default=10, help="algo.train() calls (4000 env steps each)")
    ap.add_argument("--independent", action="store_true", help="one policy per robot (default: shared)")
    ap.add_argument("--normalize", action="store_true", help="the env's learner-friendly units")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.iterations < 1:
        ap.error(f"--iterations {args.iterations} is invalid: expected a positive integer")
    config = ppo_config(args.scenario, shared=not args.independent, normalize=args.normalize).debugging(seed=args.seed)
    algo = config.build_algo()
    for _ in range(args.iterations):
        result = algo.train()
    steps = result["num_env_steps_sampled_lifetime"]
    ratio = evaluate(algo, config, seed=args.seed)
    algo.stop()
    kind = "independent" if args.independent else "shared"
    print(f"rllib ppo ({kind}) on {args.scenario} (normalize={args.normalize}), {steps} env steps: J/J* = {ratio:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
