"""``hmrc train``'s learner configuration: ``train/sb3_config.yaml`` (``common`` and one section
per algorithm) and ``--hp KEY=VALUE`` overrides, resolved by :func:`load_config`; and the
algorithm's keyword arguments built from it (:func:`policy_kwargs`, :func:`hyperparams`).

The algorithm map is :data:`agents.sb3_common.ALGOS` (shared with :mod:`agents.sb3_agent`).
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import yaml

from agents.sb3_common import ALGOS, OFF_POLICY, build_policy_kwargs

__all__ = [
    "ALGOS",
    "COMMON_KEYS",
    "DEFAULT_CONFIG",
    "MODES",
    "MODE_ALIASES",
    "OFF_POLICY",
    "hyperparams",
    "load_config",
    "policy_kwargs",
]

MODES = ("centralised", "shared", "independent")
MODE_ALIASES = {"centralized": "centralised", "joint": "centralised"}
DEFAULT_CONFIG = Path(__file__).with_name("sb3_config.yaml")
COMMON_KEYS = (
    "n_envs",
    "action_scale",
    "obs_scale",
    "error_feature",
    "frame_stack",
    "norm_obs",
    "norm_reward",
    "reward_scale",
    "eval_freq",
    "eval_episodes",
    "eval_seed",
    "checkpoint_freq",
    "checkpoint_minutes",
    "keep_checkpoints",
    "save_replay_buffer",
    "rounds",
    "torch_threads",
    "action_noise_std",
)


def load_config(
    algo: str, config_path: str | Path | None = None, hp: list[str] | tuple[str, ...] = ()
) -> dict[str, Any]:
    """The resolved learner configuration of ``algo``: ``common``, then the algorithm's section, then
    the ``hp`` overrides, ``KEY=VALUE`` strings (``hmrc train --hp``; values parsed as YAML, as in
    the file; ``hyperparams.NAME`` / ``policy_kwargs.NAME`` reach into those sections)."""
    if algo not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}: valid algos are {list(ALGOS)}")
    raw = yaml.safe_load(Path(config_path or DEFAULT_CONFIG).read_text())
    cfg: dict[str, Any] = dict(raw.get("common", {}))
    section = dict(raw.get(algo, {}) or {})
    cfg["hyperparams"] = dict(section.pop("hyperparams", {}) or {})
    cfg["policy_kwargs"] = dict(section.pop("policy_kwargs", {}) or {})
    cfg.update(section)
    for item in hp:
        if "=" not in item:
            raise ValueError(f"--hp {item!r} is invalid: expected KEY=VALUE")
        key, value = item.split("=", 1)
        val = _coerce(yaml.safe_load(value))
        if key.startswith(("hyperparams.", "policy_kwargs.")):
            head, sub = key.split(".", 1)
            cfg[head][sub] = val
        elif key in COMMON_KEYS:
            cfg[key] = val
        else:
            raise ValueError(
                f"--hp key {key!r} is unknown: valid keys are {list(COMMON_KEYS)}, hyperparams.NAME, policy_kwargs.NAME"
            )
    cfg = _coerce(cfg)
    unknown = set(cfg) - set(COMMON_KEYS) - {"hyperparams", "policy_kwargs"}
    if unknown:
        raise ValueError(f"config keys {sorted(unknown)} are unknown: valid keys are {list(COMMON_KEYS)}")
    return cfg


def _coerce(v: Any) -> Any:
    """YAML 1.1 reads ``3e-4`` (no dot) as a string: turn numeric-looking strings into floats."""
    if isinstance(v, dict):
        return {k: _coerce(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_coerce(x) for x in v]
    if isinstance(v, str):
        try:
            return float(v)
        except ValueError:
            return v
    return v


def policy_kwargs(cfg: dict[str, Any]) -> dict[str, Any]:
    """``policy_kwargs`` of the config for SB3 (``activation_fn`` by name: tanh, relu, ...)."""
    return build_policy_kwargs(cfg["policy_kwargs"])


def hyperparams(cfg: dict[str, Any]) -> dict[str, Any]:
    """The algorithm's keyword arguments (``"linear:3e-4"`` schedules become SB3 functions)."""
    from stable_baselines3.common.utils import get_linear_fn

    hp = copy.deepcopy(cfg["hyperparams"])
    for k in ("learning_rate", "clip_range"):
        v = hp.get(k)
        if isinstance(v, str) and v.startswith("linear:"):  # "linear:3e-4": decays to 0
            hp[k] = get_linear_fn(float(v.split(":", 1)[1]), 0.0, 1.0)
    return hp
