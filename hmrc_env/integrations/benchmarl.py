"""BenchMARL tasks for the HMRC scenarios (``pip install -e ".[benchmarl]"``), HMRC's configs, and a runner.

Every scenario is a member of :class:`HMRCTask`; its config holds any ``parallel_env`` keyword
(``max_cycles``, ``normalize``, ``agent_obs``, ...) and ``batched``. By default (``batched=True``)
BenchMARL's ``n_envs_per_worker`` episodes are stepped together by
:class:`~hmrc_env.integrations.torchrl.HMRCTorchRLEnv`, as its VMAS tasks are; ``batched=False`` gives
TorchRL's ``PettingZooWrapper`` over one ``ParallelEnv`` per episode (BenchMARL then runs them in a
``SerialEnv``), which is slower but offers ``info="full"``.

HMRC's configurations, BenchMARL's defaults with HMRC's overrides (Python, so they ship with the
package): :data:`TASK_CONFIG` (the env options a shared policy needs: ``normalize``,
``force_scale="team_split"``, ``agent_obs="own"``, and ``reward_unit="episode"`` for the critic),
:data:`EXPERIMENT_CONFIG` (CSV logging, evaluation every 12,000 frames, 300,000 frames),
:data:`ALGORITHM_CONFIGS` for ``mappo``, ``ippo`` and ``masac`` (the PPOs' entropy bonus),
:data:`SCENARIO_ALGORITHM_CONFIGS` (MAPPO's initial sigma on ``many_robots``),
:data:`SCENARIO_LR_DECAYS` (its learning rate's decay there, :class:`LinearLRDecay`),
:data:`ALGORITHM_EXPERIMENT_CONFIGS` (their learning rates) and :data:`ALGORITHM_TASK_CONFIGS`
(MASAC's reward unit); :func:`experiment` builds a BenchMARL ``Experiment`` from them::

    from hmrc_env.integrations.benchmarl import experiment

    exp = experiment("mappo", "paper", seed=0, max_n_frames=12_000, save_folder="runs")
    exp.run()   # J/J* of the deterministic policy in runs/<name>/<name>/scalars/eval_J_ratio_mean.csv

What is logged about J/J* (:class:`JRatioCallback` and :meth:`HMRCTaskClass.log_info`):

* ``eval/J_ratio_mean`` (and ``_min``, ``_max``): J/J* of the deterministic policy's evaluation
  episodes, at every evaluation; in the marl-eval JSON, ``J_ratio`` per evaluation step (one value
  per episode) and ``absolute_metrics["J_ratio"]``, the best (lowest) mean of any evaluation
  (BenchMARL keeps the highest of its ``return``; J/J* is a cost, so the lowest);
* ``collection/info/J_ratio`` and ``collection/<group>/info/J_ratio``, ``.../J``: of the training
  (stochastic) policy's episodes that ended in the collected batch, NaN when none ended (an 800-step
  episode ends in a 6,000-frame batch of 10 envs at most every other batch). They replace BenchMARL's
  per-step means of the infos, which for ``J`` and ``J_ratio`` average the running cost so far.

``python -m hmrc_env.integrations.benchmarl --algorithm mappo --scenario paper`` trains with these configs
(12,000 frames by default, a few minutes), logs to CSV (``--tensorboard`` adds TensorBoard) in
``--folder`` and prints the deterministic policy's ``J/J*``.

The module is about 560 lines: the task, HMRC's configs, the two callbacks that log J/J* and decay
the learning rate, and the runner that applies them are one integration, read together.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import torch
from benchmarl.environments.common import Task
from benchmarl.environments.pettingzoo.common import PettingZooClass
from benchmarl.experiment.callback import Callback
from tensordict import TensorDictBase
from torchrl.data import Composite
from torchrl.envs import EnvBase, PettingZooWrapper

from hmrc_env.integrations import MARL_ENV_OPTIONS
from hmrc_env.integrations.overrides import parse_overrides
from hmrc_env.integrations.torchrl import HMRCTorchRLEnv
from hmrc_env.options import EnvOptions, env_params
from hmrc_env.parallel import HMRCParallelEnv
from hmrc_env.scenarios import scenario_names

__all__ = [
    "ALGORITHM_CONFIGS",
    "ALGORITHM_EXPERIMENT_CONFIGS",
    "ALGORITHM_TASK_CONFIGS",
    "EXPERIMENT_CONFIG",
    "SCENARIO_ALGORITHM_CONFIGS",
    "SCENARIO_LR_DECAYS",
    "TASK_CONFIG",
    "HMRCTask",
    "HMRCTaskClass",
    "JRatioCallback",
    "LinearLRDecay",
    "algorithm_config",
    "experiment",
    "experiment_config",
    "main",
    "task_config",
]

#: HMRC's task options: :data:`~hmrc_env.integrations.MARL_ENV_OPTIONS` and ``batched``. With them one action shared
#: by the robots can be optimal and each robot sees its own view (``hmrc_env.shared_policy``:
#: BenchMARL's shared policy is capped at 1.1305 J* on ``paper`` with the default force scales, at
#: 1.0000 with ``team_split``), and rewards are in units of J* (``reward_unit="episode"``: the
#: return is -J/J*), so that BenchMARL's critic, which normalises nothing, sees O(1) targets
#: (docs/integrations.md, the MAPPO diagnosis).
TASK_CONFIG: dict[str, Any] = {**MARL_ENV_OPTIONS, "batched": True}

#: HMRC's per-algorithm overrides of :data:`TASK_CONFIG` (:func:`task_config`). SAC's entropy
#: temperature starts at 1 and is learnt at BenchMARL's lr of 5e-5, so in J* units (rewards of
#: ~1e-3 per step) the entropy term swamps the reward and MASAC stays at its maximum-entropy policy
#: (2.2 to 2.4 J* over 96k frames); per-step rewards in J*/n_steps are O(1): 1.047 J* at 252k frames,
#: seed 0 (docs/integrations.md).
ALGORITHM_TASK_CONFIGS: dict[str, dict[str, Any]] = {"masac": {"reward_unit": "step"}}

#: HMRC's overrides of BenchMARL's ``base_experiment.yaml``; every other field keeps its default.
EXPERIMENT_CONFIG: dict[str, Any] = {
    "loggers": ["csv"],  # BenchMARL's default [csv, wandb] needs wandb
    "render": False,  # HMRC's tasks have no render callback
    "max_n_frames": 300_000,  # the learning targets' budget
    "evaluation": True,
    "evaluation_interval": 12_000,  # every 2 on-policy batches of 6,000 frames
    "evaluation_episodes": 10,
    "evaluation_deterministic_actions": True,
    "create_json": True,  # the marl-eval JSON, with J_ratio (JRatioCallback)
}

#: HMRC's overrides of BenchMARL's algorithm configs (docs/integrations.md, "MAPPO's and IPPO's
#: levers": ``paper``, 300k frames, seed 0 unless said). BenchMARL neither normalises advantages nor
#: adds an entropy bonus by default (``entropy_coef: 0.0``); with ``reward_unit="episode"`` the
#: per-step advantages are O(1e-2), so the bonus is sized against that.
ALGORITHM_CONFIGS: dict[str, dict[str, Any]] = {
    # with its lr below: best 1.054 J*, final 1.054; seed 1: 1.064, 1.083 (defaults: 1.211, 1.35; 1.396, 1.42)
    "mappo": {"entropy_coef": 3e-4},
    # with its lr below: best 1.059 J*, final 1.065; seed 1: 1.058, 1.076 (defaults: collapsed, 5.5749)
    "ippo": {"entropy_coef": 3e-4},
    "masac": {},
}

#: HMRC's per-scenario overrides of :data:`ALGORITHM_CONFIGS` (scenario -> algorithm -> fields),
#: as RL Zoo keeps hyperparameters per env. ``many_robots`` (N = 8): with BenchMARL's initial
#: sigma of 1 the exploring team's episodes cost 13 to 25 J* (the optimum's actions stay within
#: +-0.36 there) and MAPPO collapsed to the action bound (46 J* at 84k frames); starting at sigma
#: 0.3 it learns (docs/integrations.md, "MAPPO on many_robots").
SCENARIO_ALGORITHM_CONFIGS: dict[str, dict[str, dict[str, Any]]] = {
    "many_robots": {"mappo": {"scale_mapping": "biased_softplus_0.3"}},
}

#: HMRC's learning-rate decays (scenario -> algorithm -> ``(frames, end_factor)`` of
#: :class:`LinearLRDecay`), applied by :func:`experiment`; elsewhere the rate is fixed.
#: ``many_robots``: at a fixed rate MAPPO's policy steps grow late in the run (approximate KL
#: 0.002 -> 0.03) and it swung from 1.118 J* (360k frames) to 2.097 (444k), seed 0; with the rate
#: falling to a tenth by 600k it reaches 1.064 and 1.032 (seeds 0, 1) and stays within 1.20x of
#: its best (docs/integrations.md, "Runs twice as long").
SCENARIO_LR_DECAYS: dict[str, dict[str, tuple[int, float]]] = {
    "many_robots": {"mappo": (600_000, 0.1)},
}

#: HMRC's per-algorithm overrides of :data:`EXPERIMENT_CONFIG` (the learning rate is an experiment field
#: in BenchMARL, shared by the actor and the critic), applied by :func:`experiment`.
ALGORITHM_EXPERIMENT_CONFIGS: dict[str, dict[str, Any]] = {
    # BenchMARL's 5e-5, tripled (with entropy_coef): MAPPO's 1.22 J* after 48k frames instead of 120k
    "mappo": {"lr": 1.5e-4},
    "ippo": {"lr": 1.5e-4},  # measured only together with IPPO's entropy_coef
}


# Config keys that are not HMRCParams fields: the env's keyword-only arguments, and the task's own.
class _Unbatched:
    """What :class:`PettingZooClass`'s spec methods read of an env, without its batch dimensions."""

    def __init__(self, env: EnvBase) -> None:
        self.observation_spec = env.full_observation_spec_unbatched
        self.group_map = env.group_map


class HMRCTaskClass(PettingZooClass):
    """How BenchMARL builds an HMRC scenario: :class:`~hmrc_env.integrations.torchrl.HMRCTorchRLEnv`, or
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
        config = {k: v for k, v in self.config.items() if k not in ("render_mode", "batched")}
        options, overrides = EnvOptions.split(config)
        return env_params(self.name.lower(), options.max_cycles, **overrides).n_steps

    @staticmethod
    def log_info(batch: TensorDictBase) -> dict[str, float]:
        """``J/J*`` and ``J`` of the episodes that ended in ``batch`` (the env's final infos), NaN
        when none ended: ``collection/info/J_ratio``, and per group ``collection/<group>/info/J_ratio``
        and ``.../J``, which replace BenchMARL's per-step means of the running values."""
        nxt = batch.get("next")
        ended = nxt.get("done").squeeze(-1)
        out: dict[str, float] = {}
        ratios = []
        for name in nxt.keys():
            g = nxt.get(name)
            if not isinstance(g, TensorDictBase) or ("info", "J") not in g.keys(True):
                continue
            for key in ("J", "J_ratio"):
                if ("info", key) in g.keys(True):
                    v = g.get(("info", key))[ended].float()  # (episodes ended, agents)
                    out[f"collection/{name}/info/{key}"] = v.mean().item() if v.numel() else math.nan
                    if key == "J_ratio":
                        ratios.append(v.flatten())
        if ratios:
            r = torch.cat(ratios)
            out["collection/info/J_ratio"] = r.mean().item() if r.numel() else math.nan
        return out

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


class JRatioCallback(Callback):
    """Logs J/J* of the evaluation episodes (the deterministic policy's, at every evaluation) as
    ``eval/J_ratio_mean``, ``_min`` and ``_max``, and writes it into BenchMARL's marl-eval JSON:
    ``J_ratio`` (one value per episode) at the evaluation's step and, in ``absolute_metrics``, the
    lowest evaluation mean so far. :func:`experiment` adds it; for an ``Experiment`` built by hand
    pass ``callbacks=[JRatioCallback()]``."""

    def on_evaluation_end(self, rollouts: list[TensorDictBase]) -> None:
        exp = self.experiment
        ratios = []
        for td in rollouts:  # one episode each, cut at its end by BenchMARL's logger
            nxt = td.get("next")
            if not bool(nxt.get("done")[-1].all()):
                continue  # did not end within the evaluation's steps: no J/J*
            for group in exp.group_map:
                if (group, "info", "J_ratio") in nxt.keys(True):
                    ratios.append(nxt.get((group, "info", "J_ratio"))[-1].float().mean().item())
        if not ratios:
            return
        r = torch.tensor(ratios)
        exp.logger.log(
            {
                "eval/J_ratio_mean": r.mean().item(),
                "eval/J_ratio_min": r.min().item(),
                "eval/J_ratio_max": r.max().item(),
            },
            step=exp.n_iters_performed,
        )
        writer = exp.logger.json_writer
        if writer is None:
            return
        # the step BenchMARL's JsonWriter.write used for this evaluation's returns
        step = writer.run_data.setdefault(f"step_{exp.total_frames // exp.config.evaluation_interval}", {})
        step.setdefault("step_count", exp.total_frames)
        step["J_ratio"] = ratios
        best = writer.run_data["absolute_metrics"].get("J_ratio", [math.inf])[0]
        writer.run_data["absolute_metrics"]["J_ratio"] = [min(best, r.mean().item())]
        with open(writer.path, "w") as f:
            json.dump(writer.data, f, indent=4)


class LinearLRDecay(Callback):
    """Scales the learning rate of every optimiser linearly from ``config.lr`` at frame 0 to
    ``end_factor * config.lr`` at ``frames`` collected frames, and holds it there (each batch is
    trained at the rate for the frames collected before it). It depends on the
    frames collected, not on the run's length, so a longer run continues a shorter one, and a
    restored run resumes at the right rate. BenchMARL's optimisers have a fixed rate."""

    def __init__(self, frames: int, end_factor: float) -> None:
        super().__init__()
        if isinstance(frames, bool) or not isinstance(frames, int) or frames < 1:
            raise ValueError(f"frames={frames!r} is invalid: expected a positive integer")
        if not (isinstance(end_factor, (int, float)) and 0.0 <= end_factor <= 1.0):
            raise ValueError(f"end_factor={end_factor!r} is invalid: expected a number in [0, 1]")
        self.frames = frames
        self.end_factor = float(end_factor)

    def factor(self, total_frames: int) -> float:
        """The learning rate's factor after ``total_frames`` collected frames."""
        return 1.0 - (1.0 - self.end_factor) * min(1.0, total_frames / self.frames)

    def on_batch_collected(self, batch: TensorDictBase) -> None:
        exp = self.experiment
        lr = exp.config.lr * self.factor(exp.total_frames - batch.numel())  # the frames before this batch
        for optimizers in exp.optimizers.values():
            for optimizer in optimizers.values():
                for param_group in optimizer.param_groups:
                    param_group["lr"] = lr
        exp.logger.log({"train/lr": lr}, step=exp.n_iters_performed)


def task_config(algorithm: str | None = None) -> dict[str, Any]:
    """HMRC's task config for ``algorithm``: :data:`TASK_CONFIG`, then the algorithm's
    :data:`ALGORITHM_TASK_CONFIGS` (none for ``None``)."""
    return {**TASK_CONFIG, **ALGORITHM_TASK_CONFIGS.get(algorithm or "", {})}


def experiment_config(*, algorithm: str | None = None, **overrides: Any):
    """BenchMARL's default ``ExperimentConfig`` with :data:`EXPERIMENT_CONFIG`, then HMRC's for
    ``algorithm`` (:data:`ALGORITHM_EXPERIMENT_CONFIGS`; none for ``None``), then ``overrides``
    (any of its fields, e.g. ``max_n_frames=12_000``, ``loggers=["csv", "tensorboard"]``)."""
    from benchmarl.experiment import ExperimentConfig

    hmrc = {**EXPERIMENT_CONFIG, **ALGORITHM_EXPERIMENT_CONFIGS.get(algorithm or "", {})}
    return _replace(ExperimentConfig.get_from_yaml(), {**hmrc, **overrides}, "ExperimentConfig")


def algorithm_config(name: str, scenario: str | None = None, **overrides: Any):
    """BenchMARL's default config of algorithm ``name`` with HMRC's (:data:`ALGORITHM_CONFIGS`, for
    ``mappo``, ``ippo`` and ``masac``; none for the others), then the ``scenario``'s
    (:data:`SCENARIO_ALGORITHM_CONFIGS`), then ``overrides``."""
    from benchmarl.algorithms import algorithm_config_registry

    if name not in algorithm_config_registry:
        raise ValueError(f"algorithm={name!r} is invalid: expected one of {sorted(algorithm_config_registry)}")
    cls = algorithm_config_registry[name]
    hmrc = {**ALGORITHM_CONFIGS.get(name, {}), **SCENARIO_ALGORITHM_CONFIGS.get(scenario or "", {}).get(name, {})}
    return _replace(cls.get_from_yaml(), {**hmrc, **overrides}, cls.__name__)


def _replace(config: Any, overrides: dict[str, Any], what: str) -> Any:
    fields = {f.name for f in dataclasses.fields(config)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise TypeError(f"unknown {what} field(s) {unknown}")
    return dataclasses.replace(config, **overrides)


def _cli_overrides(items: list[str], config: Any, option: str) -> dict[str, Any]:
    fields = {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}
    return parse_overrides(items, fields, option, type(config).__name__)


def experiment(
    algorithm: str = "mappo",
    scenario: str = "paper",
    *,
    seed: int = 0,
    task: dict[str, Any] | None = None,
    algorithm_overrides: dict[str, Any] | None = None,
    lr_decay: tuple[int, float] | Literal["hmrc"] | None = "hmrc",
    callbacks: list[Callback] | None = None,
    **experiment_overrides: Any,
):
    """A BenchMARL ``Experiment`` of ``algorithm`` on ``scenario`` with HMRC's configs: the task's
    config ``task`` (default :func:`task_config` of ``algorithm``; ``{}`` for the env's defaults),
    :func:`algorithm_config` of ``algorithm`` on ``scenario`` (``algorithm_overrides``),
    :func:`experiment_config` for ``algorithm``
    (``experiment_overrides``), BenchMARL's default MLP for the policy and the critic, and
    :class:`JRatioCallback`, a :class:`LinearLRDecay` of ``lr_decay`` (``(frames, end_factor)``;
    ``"hmrc"``: :data:`SCENARIO_LR_DECAYS`' for the scenario and algorithm, if any; ``None``: a
    fixed rate), then ``callbacks``."""
    from benchmarl.experiment import Experiment
    from benchmarl.models.mlp import MlpConfig

    if scenario not in scenario_names():
        raise ValueError(f"scenario={scenario!r} is invalid: expected one of {scenario_names()}")
    if lr_decay == "hmrc":
        lr_decay = SCENARIO_LR_DECAYS.get(scenario, {}).get(algorithm)
    if lr_decay is not None and not (isinstance(lr_decay, tuple) and len(lr_decay) == 2):
        raise TypeError(f"lr_decay={lr_decay!r} is invalid: expected (frames, end_factor), 'hmrc' or None")
    decay = [] if lr_decay is None else [LinearLRDecay(*lr_decay)]
    config = experiment_config(algorithm=algorithm, **experiment_overrides)
    if config.save_folder is not None:  # BenchMARL needs it to exist; create it, as `mkdir -p` would
        folder = Path(config.save_folder)
        if folder.exists() and not folder.is_dir():
            raise ValueError(f"save_folder={str(folder)!r} is invalid: it is a file, expected a directory")
        folder.mkdir(parents=True, exist_ok=True)
    return Experiment(
        HMRCTask[scenario.upper()].get_task(task_config(algorithm) if task is None else task),
        algorithm_config(algorithm, scenario, **(algorithm_overrides or {})),
        MlpConfig.get_from_yaml(),
        seed=seed,
        config=config,
        critic_model_config=MlpConfig.get_from_yaml(),
        callbacks=[JRatioCallback(), *decay, *(callbacks or [])],
    )


def main(argv: list[str] | None = None) -> int:
    """Train one BenchMARL algorithm with HMRC's configs on one HMRC scenario and print ``J/J*``."""
    from benchmarl.algorithms import algorithm_config_registry

    ap = argparse.ArgumentParser(prog="python -m hmrc_env.integrations.benchmarl", description=main.__doc__)
    ap.add_argument("--algorithm", default="mappo", choices=sorted(algorithm_config_registry))
    ap.add_argument("--scenario", default="paper", choices=scenario_names())
    ap.add_argument("--frames", type=int, default=12_000, help="training frames (max_n_frames; default 12,000)")
    ap.add_argument("--eval-every", type=int, default=12_000, help="frames between evaluations (default 12,000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--env-defaults",
        action="store_true",
        help="the env's default options (SI units, common observation) instead of HMRC's TASK_CONFIG",
    )
    ap.add_argument("--normalize", action="store_true", help="normalize=True (already in TASK_CONFIG)")
    ap.add_argument("--max-cycles", type=int, default=None, help="episode length in steps")
    ap.add_argument("--reward-unit", choices=["step", "episode"], default=None, help="the env's reward_unit")
    ap.add_argument(
        "--folder", default=".", help="BenchMARL's save folder, created if missing (default: the current directory)"
    )
    ap.add_argument("--tensorboard", action="store_true", help="log to TensorBoard too (beside the CSV)")
    ap.add_argument(
        "--algorithm-option",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a field of the algorithm's config, after HMRC's (e.g. entropy_coef=1e-4); repeatable",
    )
    ap.add_argument(
        "--experiment-option",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a field of BenchMARL's ExperimentConfig (e.g. lr=1e-4); repeatable",
    )
    ap.add_argument(
        "--lr-decay",
        default="hmrc",
        metavar="FRAMES:END_FACTOR",
        help="decay the learning rate linearly to END_FACTOR times its value at FRAMES frames (LinearLRDecay); "
        "'none' for a fixed rate (default: HMRC's, SCENARIO_LR_DECAYS)",
    )
    args = ap.parse_args(argv)
    if args.frames < 1:
        ap.error(f"--frames {args.frames} is invalid: expected a positive number of frames")
    if args.eval_every < 1:
        ap.error(f"--eval-every {args.eval_every} is invalid: expected a positive number of frames")
    if not algorithm_config_registry[args.algorithm].supports_continuous_actions():
        ap.error(f"--algorithm {args.algorithm} needs discrete actions; HMRC's are continuous")
    try:
        algorithm_overrides = _cli_overrides(
            args.algorithm_option, algorithm_config(args.algorithm, args.scenario), "--algorithm-option"
        )
        experiment_options = _cli_overrides(
            args.experiment_option, experiment_config(algorithm=args.algorithm), "--experiment-option"
        )
    except (TypeError, ValueError) as e:
        ap.error(str(e))
    lr_decay: tuple[int, float] | Literal["hmrc"] | None = None if args.lr_decay == "none" else "hmrc"
    if args.lr_decay not in ("hmrc", "none"):
        frames, _, end = args.lr_decay.partition(":")
        try:
            lr_decay = (int(frames), float(end))
            LinearLRDecay(*lr_decay)
        except ValueError:
            ap.error(
                f"--lr-decay {args.lr_decay} is invalid: expected FRAMES:END_FACTOR, a positive integer and a "
                "number in [0, 1], e.g. 600000:0.1"
            )
    frames_per_batch = min(6_000, args.frames)  # BenchMARL's default batch, or the whole run
    overrides: dict[str, Any] = {
        "max_n_frames": args.frames,
        "on_policy_collected_frames_per_batch": frames_per_batch,
        "off_policy_collected_frames_per_batch": frames_per_batch,
        "off_policy_n_optimizer_steps": min(1_000, frames_per_batch),
        # evaluations at every --eval-every frames (a multiple of the batch) and at the end
        "evaluation_interval": max(frames_per_batch, args.eval_every // frames_per_batch * frames_per_batch),
        "loggers": ["csv", "tensorboard"] if args.tensorboard else ["csv"],
        "save_folder": args.folder,
        **experiment_options,
    }
    task: dict[str, Any] = {} if args.env_defaults else task_config(args.algorithm)
    if args.normalize:
        task["normalize"] = True
    if args.max_cycles is not None:
        task["max_cycles"] = args.max_cycles
    if args.reward_unit is not None:
        task["reward_unit"] = args.reward_unit
    try:
        exp = experiment(
            args.algorithm,
            args.scenario,
            seed=args.seed,
            task=task,
            algorithm_overrides=algorithm_overrides,
            lr_decay=lr_decay,
            **overrides,
        )
    except (TypeError, ValueError) as e:
        ap.error(str(e))
    exp.run()
    ratios = evaluate_policy(exp.task, exp.policy, seed=args.seed)
    print(
        f"benchmarl {args.algorithm} on {args.scenario} ({exp.task.config}), {exp.total_frames} frames: "
        f"J/J* = {ratios[0]:.4f}; logs in {exp.folder_name}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
