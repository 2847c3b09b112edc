"""A fingerprint of everything the env's views return, to check that a refactoring changes no number.

    python benchmarks/record_outputs.py --out before.json
    python benchmarks/record_outputs.py --out after.json --compare before.json

Runs every scenario through the ``ParallelEnv`` (SI and learner units, common and own observations,
both info levels, the state observation), the Gymnasium vector env, SB3's ``JointVecEnv`` (if SB3
is installed) and TorchRL's batched env (if TorchRL is installed), with seeded random actions that
also go beyond the action box, and records J, J* and the zero-force cost of every scenario. Every
leaf (each array, number and flag returned) is hashed bit for bit, per case; ``--compare`` prints
the cases whose hashes differ and exits 1 if any does.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from collections.abc import Iterator
from typing import Any

import numpy as np

from hmrc_env import parallel_env
from hmrc_env.optimum import reference
from hmrc_env.scenarios import make_params, scenario_names

#: The ParallelEnv's option sets that are recorded for every scenario.
PARALLEL_CASES: dict[str, dict[str, Any]] = {
    "si": {},
    "normalized": {"normalize": True},
    "own": {"normalize": True, "agent_obs": "own", "force_scale": "team_split"},
    "episode_info": {"info": "episode", "normalize": True, "reward_unit": "episode"},
    "state": {"observation": "state"},
}


def leaves(x: Any, path: str = "") -> Iterator[tuple[str, bytes]]:
    """``(path, bytes)`` of every leaf of nested dicts, lists and tuples, in a fixed order."""
    if isinstance(x, dict):
        for k in sorted(x, key=str):
            yield from leaves(x[k], f"{path}/{k}")
    elif isinstance(x, list | tuple):
        for i, v in enumerate(x):
            yield from leaves(v, f"{path}/{i}")
    else:
        a = np.asarray(x)
        if a.dtype == object:  # a tensor: its values
            a = np.asarray(x.numpy())
        yield path, f"{a.dtype.str}{a.shape}".encode() + np.ascontiguousarray(a).tobytes()


class Record:
    """Running SHA-256 and leaf count of one case."""

    def __init__(self) -> None:
        self.h = hashlib.sha256()
        self.n = 0

    def add(self, x: Any) -> None:
        for path, b in leaves(x):
            self.h.update(path.encode())
            self.h.update(b)
            self.n += 1


def actions(rng: np.random.Generator, shape: tuple[int, ...], bound: float) -> np.ndarray:
    return (rng.uniform(-1.3, 1.3, shape) * bound).astype(np.float32)


def record_parallel(scenario: str, options: dict[str, Any], steps: int, seed: int) -> Record:
    rec = Record()
    env = parallel_env(scenario, **options)
    rng = np.random.default_rng(seed)
    for episode in range(2):
        obs, infos = env.reset(seed=seed + episode)
        rec.add([obs, infos, env.state()])
        for _ in range(steps):
            if not env.agents:
                break
            a = {ag: actions(rng, env.action_space(ag).shape, float(env.action_space(ag).high[0])) for ag in env.agents}
            rec.add([*env.step(a), env.state()])
    return rec


def record_gym_vector(scenario: str, steps: int, seed: int) -> Record:
    from hmrc_env.integrations.gym_vector import HMRCGymVectorEnv

    rec = Record()
    for options in ({}, {"normalize": True, "agent_obs": "own"}):
        env = HMRCGymVectorEnv(3, scenario, max_cycles=steps // 2, **options)
        rng = np.random.default_rng(seed)
        rec.add(list(env.reset(seed=seed)))
        for _ in range(steps):
            rec.add(list(env.step(actions(rng, env.action_space.shape, float(env.single_action_space.high[0])))))
    return rec


def record_sb3(scenario: str, steps: int, seed: int) -> Record:
    from hmrc_env.integrations.sb3 import JointVecEnv

    rec = Record()
    env = JointVecEnv(scenario, 3, horizon=make_params(scenario).dt * (steps // 2))
    env.seed(seed)
    rng = np.random.default_rng(seed)
    rec.add(env.reset())
    for _ in range(steps):
        obs, r, d, infos = env.step(actions(rng, (3, *env.action_space.shape), float(env.action_space.high[0])))
        for i in infos:  # the wall-clock time of the episode info is not an output
            i.get("episode", {}).pop("t", None)
        rec.add([obs, r, d, infos])
    return rec


def record_torchrl(scenario: str, steps: int, seed: int) -> Record:
    import torch

    from hmrc_env.integrations.torchrl import HMRCTorchRLEnv

    rec = Record()
    env = HMRCTorchRLEnv(scenario, 3, max_cycles=steps // 2, normalize=True)
    env.set_seed(seed)
    torch.manual_seed(seed)
    td = env.rollout(steps // 2)
    rec.add({"/".join(k) if isinstance(k, tuple) else k: v for k, v in td.items(True, True)})
    return rec


def record_optimum(scenario: str, seed: int) -> Record:
    """J* and the zero-force cost of three episodes (their drawn humans in ``randomized_human``)."""
    rec = Record()
    env = parallel_env(scenario)
    for episode in range(3):
        env.reset(seed=seed + episode)
        ref = reference(env.episode_params, env.sampled_systems())
        rec.add([ref.J_star, ref.J_zero])
    return rec


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, help="JSON file of the cases' hashes and leaf counts")
    ap.add_argument("--compare", help="an earlier --out file: exit 1 if any case differs")
    ap.add_argument("--steps", type=int, default=800, help="steps per episode recorded")
    args = ap.parse_args(argv)
    cases: dict[str, Record] = {}
    for s in scenario_names():
        for name, options in PARALLEL_CASES.items():
            cases[f"{s}/parallel/{name}"] = record_parallel(s, options, args.steps, 7)
        cases[f"{s}/gym_vector"] = record_gym_vector(s, args.steps // 4, 7)
        cases[f"{s}/optimum"] = record_optimum(s, 7)
        try:
            cases[f"{s}/sb3"] = record_sb3(s, args.steps // 4, 7)
        except ImportError:
            pass
        try:
            cases[f"{s}/torchrl"] = record_torchrl(s, args.steps // 4, 7)
        except ImportError:
            pass
    out = {k: {"sha256": r.h.hexdigest(), "leaves": r.n} for k, r in cases.items()}
    with open(args.out, "w") as f:
        json.dump(out, f, indent=1, sort_keys=True)
    print(f"{len(out)} cases, {sum(r.n for r in cases.values()):,} leaves -> {args.out}")
    if args.compare:
        with open(args.compare) as f:
            before = json.load(f)
        differ = sorted(k for k in before.keys() | out.keys() if before.get(k) != out.get(k))
        for k in differ:
            print(f"differs: {k}: {before.get(k)} -> {out.get(k)}")
        print(f"{len(differ)} of {len(before.keys() | out.keys())} cases differ")
        return 1 if differ else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
