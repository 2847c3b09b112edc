"""RLlib PPO on HMRC, shared or independent policies (``pip install -e ".[rllib]"`` from the checkout).

RLlib's own ``ParallelPettingZooEnv`` wraps the env; no other glue::

    from hmrc_env.integrations.rllib import ppo_config
    algo = ppo_config("paper", shared=True, normalize=True).build_algo()
    for _ in range(10):
        result = algo.train()
    print(result["evaluation"]["env_runners"]["J_ratio"])  # the deterministic policy's J/J*
    print(result["env_runners"]["J_ratio"])  # the training (exploring) policy's episodes that ended

``ppo_config`` adds RLlib's evaluation (``evaluation_interval`` iterations, one episode, ``explore=False``:
the mean action), so every result holds the deterministic policy's J/J* under
``result["evaluation"]["env_runners"]["J_ratio"]``, beside the training episodes' under
``result["env_runners"]["J_ratio"]`` (a smoothed mean over the episodes that ended).

``python examples/rllib_ppo.py --scenario paper --iterations 10 [--independent] [--marl-options]``
trains with HMRC's PPO config (:data:`TRAINING_CONFIG`; ``--rllib-defaults``: RLlib's; one local env
runner) and prints the deterministic policy's J/J*.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import numpy as np
from ray.rllib.algorithms.algorithm_config import AlgorithmConfig
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
from ray.tune.registry import register_env

from hmrc_env.parallel import HMRCParallelEnv
from hmrc_env.rollout import rollout

__all__ = ["TRAINING_CONFIG", "JRatioCallback", "evaluate", "make_env", "ppo_config", "training_fields"]

ENV_NAME = "hmrc_v0"

#: HMRC's PPO training keywords over RLlib's defaults (30 epochs of minibatches of 128 at lr 5e-5:
#: about 1,900 gradient steps per 4,000-step iteration, 17 CPU-ms per env step here). A tenth of the
#: gradient steps at a larger learning rate learns as fast per env step and costs a fraction of the
#: time (docs/integrations.md, "MASAC and RLlib PPO").
TRAINING_CONFIG = MappingProxyType({"num_epochs": 10, "minibatch_size": 512, "lr": 3e-4})


def make_env(env_config: dict[str, Any]) -> ParallelPettingZooEnv:
    """RLlib's env creator: ``env_config`` holds the ``parallel_env`` arguments (``scenario`` and keywords)."""
    return ParallelPettingZooEnv(HMRCParallelEnv(**dict(env_config)))


class JRatioCallback(RLlibCallback):
    """Logs ``J_ratio`` (the final info's ``J/J*``) of each ended episode as an env-runner metric:
    each result holds the mean over the episodes that ended in its iteration (RLlib's default
    reduction, an exponential moving average with coefficient 0.01, would hold the first
    iterations' value for a hundred iterations)."""

    def on_episode_end(self, *, episode, metrics_logger=None, **kwargs) -> None:
        infos = episode.get_infos(-1)
        ratios = [i["J_ratio"] for i in infos.values() if isinstance(i, dict) and "J_ratio" in i]
        if ratios and metrics_logger is not None:
            metrics_logger.log_value("J_ratio", float(np.mean(ratios)), reduce="mean")


def training_fields() -> dict[str, Any]:
    """The ``PPOConfig.training`` keywords (PPO's and every algorithm's) with RLlib's defaults."""
    default = PPOConfig()
    names = [n for k in (PPOConfig, AlgorithmConfig) for n in inspect.signature(k.training).parameters]
    return {n: getattr(default, n) for n in names if hasattr(default, n) and n != "self"}


def ppo_config(
    scenario: str = "paper",
    *,
    shared: bool = True,
    evaluation_interval: int | None = 1,
    training: Mapping[str, Any] | None = None,
    rllib_defaults: bool = False,
    **env_kwargs: Any,
) -> PPOConfig:
    """RLlib's PPO on ``scenario`` with HMRC's :data:`TRAINING_CONFIG` (``rllib_defaults``: RLlib's
    own), then ``training``'s ``PPOConfig.training`` keywords (:func:`training_fields`; an unknown one
    is a TypeError): one policy for every robot (``shared``) or one per robot, with
    :class:`JRatioCallback`, and every ``evaluation_interval`` iterations (None: never) one
    evaluation episode of the deterministic policy (``explore=False``) in the local env runner."""
    unknown = sorted(set(training or {}) - set(training_fields()))
    if unknown:
        raise TypeError(f"training={dict(training or {})!r} is invalid: PPOConfig.training has no {unknown}")
    training = {**({} if rllib_defaults else TRAINING_CONFIG), **(training or {})}
    register_env(ENV_NAME, make_env)
    agents = HMRCParallelEnv(scenario, optimum_info=False, **env_kwargs).possible_agents
    policies = {"shared"} if shared else set(agents)
    config = (
        PPOConfig()
        .environment(ENV_NAME, env_config={"scenario": scenario, **env_kwargs})
        .env_runners(num_env_runners=0)
        .multi_agent(
            policies=policies,
            policy_mapping_fn=(lambda aid, *a, **k: "shared") if shared else (lambda aid, *a, **k: aid),
        )
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={p: RLModuleSpec() for p in policies}))
        .callbacks(JRatioCallback)
        .training(**training)
    )
    if evaluation_interval is not None:
        config = config.evaluation(
            evaluation_interval=evaluation_interval,
            evaluation_duration=1,
            evaluation_duration_unit="episodes",
            evaluation_num_env_runners=0,
            evaluation_config=PPOConfig.overrides(explore=False),
        )
    return config


def evaluate(algo: Any, config: PPOConfig, seed: int = 0) -> float:
    """``J/J*`` of one episode of the deterministic (mean-action) policies of ``algo``, run by
    :func:`hmrc_env.rollout.rollout` on the env of ``config.env_config``."""
    import torch

    env = HMRCParallelEnv(**dict(config.env_config))
    mapping = config.policy_mapping_fn

    def act(obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        actions = {}
        for aid, o in obs.items():
            m = algo.get_module(mapping(aid, None))
            out = m.forward_inference({"obs": torch.as_tensor(np.array(o)[None])})  # obs are read-only
            dist = m.get_inference_action_dist_cls().from_logits(out["action_dist_inputs"])
            a = dist.to_deterministic().sample()[0].numpy()
            space = env.action_space(aid)
            actions[aid] = np.clip(space.low + (a + 1.0) * (space.high - space.low) / 2.0, space.low, space.high)
        return actions

    infos = rollout(env, act, seed)["infos"]
    return float(np.mean([i["J_ratio"] for i in infos.values()]))
