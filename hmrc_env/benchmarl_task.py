"""BenchMARL tasks for the HMRC scenarios (``pip install "hmrc[benchmarl]"``), and a runner.

Every scenario is a member of :class:`HMRCTask`; its config holds any ``parallel_env`` keyword
(``max_cycles``, ``normalize``, ``n_robots``, ...) and ``batched``. By default (``batched=True``)
BenchMARL's ``n_envs_per_worker`` episodes are stepped together by
:class:`~hmrc_env.torchrl_env.HMRCTorchRLEnv`, as its VMAS tasks are; ``batched=False`` gives
TorchRL's ``PettingZooWrapper`` over one ``ParallelEnv`` per episode (BenchMARL then runs them in a
``SerialEnv``), which is slower but offers ``info="full"``::

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig
    from hmrc_env.benchmarl_task import HMRCTask

    task = HMRCTask.PAPER.get_task({"normalize": True})
    Experiment(task, MappoConfig.get_from_yaml(), MlpConfig.get_from_yaml(), seed=0,
               config=ExperimentConfig.get_from_yaml(), critic_model_config=MlpConfig.get_from_yaml()).run()

BenchMARL logs ``collection/info/J_ratio``, the mean ``J/J*`` of the episodes that ended in each
collected batch. ``python -m hmrc_env.benchmarl_task --algorithm mappo --scenario paper`` trains
with BenchMARL's defaults and prints the deterministic policy's ``J/J*``.
"""

from __future__ import annotations

import argparse
import copy
import inspect
import sys
from collections.abc import Callable
from typing import Any

import torch
from benchmarl.environments.common import Task
from benchmarl.environments.pettingzoo.common import PettingZooClass
from tensordict import TensorDictBase
from torchrl.data import Composite
from torchrl.envs import EnvBase, PettingZooWrapper

from hmrc_env.parallel import HMRCParallelEnv, env_params
from hmrc_env.scenarios import scenario_names
from hmrc_env.torchrl_env import HMRCTorchRLEnv

__all__ = ["HMRCTask", "HMRCTaskClass", "main"]

# Config keys that are not HMRCParams fields: the env's keyword-only arguments, and the task's own.
_ENV_OPTIONS = frozenset(
    name for name, q in inspect.signature(HMRCParallelEnv).parameters.items() if q.kind is q.KEYWORD_ONLY
) | {"batched"}


class _Unbatched:
    """What :class:`PettingZooClass`'s spec methods read of an env, without its batch dimensions."""

    def __init__(self, env: EnvBase) -> None:
        self.observation_spec = env.full_observation_spec_unbatched
        self.group_map = env.group_map


class HMRCTaskClass(PettingZooClass):
    """How BenchMARL builds an HMRC scenario: :class:`~hmrc_env.torchrl_env.HMRCTorchRLEnv`, or
    TorchRL's ``PettingZooWrapper`` with ``batched=False``.

    Both have the wrapper's keys (observation, state, info, action), so :class:`PettingZooClass`
    provides the specs; this class says how to make the env and how long an episode is.
    """

    def _make(self, device: Any = "cpu", seed: int | None = None, num_envs: int = 1) -> EnvBase:
        config = copy.deepcopy(self.config)
        batched = config.pop("batched", True)
        if not isinstance(batched, bool):
            raise TypeError(f"batched={batched!r} is invalid: expected True or False")
        if not batched:
            env = HMRCParallelEnv(self.name.lower(), **config)
            return PettingZooWrapper(env, return_state=True, use_mask=False, device=device, seed=seed)
        env = HMRCTorchRLEnv(self.name.lower(), num_envs, device=device, **config)
        if seed is not None:
            env.set_seed(seed)
        return env

    def get_env_fun(
        self, num_envs: int, continuous_actions: bool, seed: int | None, device: Any
    ) -> Callable[[], EnvBase]:
        return lambda: self._make(device, seed, num_envs)

    # BenchMARL wants the specs of one env, as PettingZooClass reads them from an unbatched env.
    def observation_spec(self, env: EnvBase) -> Composite:
        return super().observation_spec(_Unbatched(env))

    def info_spec(self, env: EnvBase) -> Composite | None:
        return super().info_spec(_Unbatched(env))

    def state_spec(self, env: EnvBase) -> Composite | None:
        return super().state_spec(_Unbatched(env))

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return super().action_mask_spec(_Unbatched(env))

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_state(self) -> bool:
        return True

    def has_render(self, env: EnvBase) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        config = dict(self.config)
        overrides = {k: v for k, v in config.items() if k not in _ENV_OPTIONS}
        return env_params(self.name.lower(), config.get("max_cycles"), **overrides).n_steps

    @staticmethod
    def log_info(batch: TensorDictBase) -> dict[str, float]:
        """``J/J*`` of the episodes that ended in ``batch`` (the env's final ``J_ratio`` info)."""
        nxt = batch.get("next")
        ended = nxt.get("done").squeeze(-1)
        groups = [nxt.get(k) for k in nxt.keys() if isinstance(nxt.get(k), TensorDictBase)]
        ratios = [g.get(("info", "J_ratio"))[ended] for g in groups if ("info", "J_ratio") in g.keys(True)]
        if not ended.any() or not ratios:
            return {}
        return {"collection/info/J_ratio": torch.cat([r.flatten() for r in ratios]).float().mean().item()}

    @staticmethod
    def env_name() -> str:
        return "hmrc"


class HMRCTask(Task):
    """The HMRC scenarios as BenchMARL tasks; ``get_task(config)`` takes ``parallel_env`` keywords."""

    PAPER = None
    PAPER_PRINTED = None
    RANDOMIZED_HUMAN = None
    ADAPTIVE_HUMAN = None
    MANY_ROBOTS = None
    NOISY = None
    SPATIAL = None
    INDIVIDUAL_COSTS = None

    @staticmethod
    def associated_class():
        return HMRCTaskClass

    def get_task(self, config: dict[str, Any] | None = None) -> HMRCTaskClass:
        """The task with ``config`` (``parallel_env`` keywords; none: the scenario's defaults)."""
        return HMRCTaskClass(name=self.name, config={} if config is None else dict(config))


assert sorted(t.name.lower() for t in HMRCTask) == sorted(scenario_names()), "HMRCTask must list every scenario"


def evaluate_policy(task: HMRCTaskClass, policy: Any, seed: int = 0, episodes: int = 1) -> list[float]:
    """``J/J*`` of ``episodes`` deterministic episodes of ``policy`` (a BenchMARL experiment's); with
    ``batched`` (the default) episode b is seeded ``seed + b`` and all are run together."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    batched = task.config.get("batched", True)
    env, out = task._make(seed=seed, num_envs=episodes if batched else 1), []
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(1 if batched else episodes):
            td = env.rollout(task.max_steps(env), policy=policy, break_when_any_done=True)
            group = next(iter(env.group_map))
            ratio = td.get(("next", group, "info", "J_ratio"))[..., -1, :]  # each episode's last step
            out += ratio.mean(dim=-1).reshape(-1).tolist()
    env.close()
    return out


def main(argv: list[str] | None = None) -> int:
    """Train one BenchMARL algorithm (its default config) on one HMRC scenario and print ``J/J*``."""
    from benchmarl.algorithms import algorithm_config_registry
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    ap = argparse.ArgumentParser(prog="python -m hmrc_env.benchmarl_task", description=main.__doc__)
    ap.add_argument("--algorithm", default="mappo", choices=sorted(algorithm_config_registry))
    ap.add_argument("--scenario", default="paper", choices=scenario_names())
    ap.add_argument("--frames", type=int, default=120_000, help="training frames (max_n_frames)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--normalize", action="store_true", help="the env's learner-friendly units")
    ap.add_argument("--max-cycles", type=int, default=None, help="episode length in steps")
    ap.add_argument("--folder", default=None, help="BenchMARL's save folder (default: a temporary one)")
    args = ap.parse_args(argv)
    if args.frames < 1:
        ap.error(f"--frames {args.frames} is invalid: expected a positive number of frames")
    if not algorithm_config_registry[args.algorithm].supports_continuous_actions():
        ap.error(f"--algorithm {args.algorithm} needs discrete actions; HMRC's are continuous")
    import tempfile

    config: dict[str, Any] = {"normalize": args.normalize}
    if args.max_cycles is not None:
        config["max_cycles"] = args.max_cycles
    task = HMRCTask[args.scenario.upper()].get_task(config)
    exp_config = ExperimentConfig.get_from_yaml()
    frames_per_batch = min(exp_config.on_policy_collected_frames_per_batch, args.frames)
    exp_config.max_n_frames = args.frames
    exp_config.on_policy_collected_frames_per_batch = frames_per_batch
    exp_config.off_policy_collected_frames_per_batch = frames_per_batch
    exp_config.off_policy_n_optimizer_steps = min(exp_config.off_policy_n_optimizer_steps, frames_per_batch)
    exp_config.loggers, exp_config.create_json, exp_config.render, exp_config.evaluation = [], False, False, False
    with tempfile.TemporaryDirectory() as tmp:
        exp_config.save_folder = args.folder or tmp
        algorithm = algorithm_config_registry[args.algorithm].get_from_yaml()
        experiment = Experiment(
            task,
            algorithm,
            MlpConfig.get_from_yaml(),
            seed=args.seed,
            config=exp_config,
            critic_model_config=MlpConfig.get_from_yaml(),
        )
        experiment.run()
        ratios = evaluate_policy(task, experiment.policy, seed=args.seed)
    print(
        f"benchmarl {args.algorithm} on {args.scenario} (normalize={args.normalize}), "
        f"{experiment.total_frames} frames: J/J* = {ratios[0]:.4f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
