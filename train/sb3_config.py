"""``hmrc train``'s learner configuration: ``train/sb3_config.yaml`` (``common`` and one section
per algorithm) and ``--hp KEY=VALUE`` overrides, resolved by :func:`load_config`; and the
algorithm's keyword arguments built from it (:func:`policy_kwargs`, :func:`hyperparams`).

The algorithm map is :data:`agents.sb3_common.ALGOS` (shared with :mod:`agents.sb3_agent`); this
module knows only the names, so that ``hmrc train``'s options are checked before torch loads.
Every key is checked on loading: a wrong type or value raises ``ValueError`` naming the key
(``--hp hyperparams.gamma=abc``), before a run directory exists (:func:`check_hyperparams` reads
the algorithm's signature, so it imports Stable-Baselines3).
"""

from __future__ import annotations

import copy
import inspect
import numbers
from pathlib import Path
from typing import Any

import yaml

from hmrc_env.scaling import FORCE_SCALES, OBS_UNITS, check_reward_unit

__all__ = [
    "ALGOS",
    "COMMON_KEYS",
    "DEFAULT_CONFIG",
    "MODES",
    "MODE_ALIASES",
    "OFF_POLICY",
    "REMOVED_KEYS",
    "check_hyperparams",
    "check_learner_keys",
    "hyperparams",
    "load_config",
    "policy_kwargs",
]

#: The algorithms' names (the classes: agents.sb3_common.ALGOS, which imports torch).
ALGOS = ("ppo", "sac", "td3", "a2c", "ddpg")
#: The off-policy ones (a replay buffer to checkpoint).
OFF_POLICY = ("sac", "td3", "ddpg")
MODES = ("centralised", "shared", "independent")
MODE_ALIASES = {"centralized": "centralised", "joint": "centralised"}
DEFAULT_CONFIG = Path(__file__).with_name("sb3_config.yaml")
COMMON_KEYS = (
    "n_envs",
    "force_scale",
    "reward_unit",
    "obs_unit",
    "error_feature",
    "frame_stack",
    "norm_obs",
    "norm_reward",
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

#: Keys of earlier versions, now refused with one line: the learner's own units gave way to the
#: env's (``normalize=True``, whose options are ``force_scale`` and ``reward_unit``).
REMOVED_KEYS = ("action_scale", "obs_scale", "reward_scale")


def check_learner_keys(cfg: dict[str, Any], where: str = "config") -> None:
    """Raise ``ValueError`` naming the first key of ``cfg`` that was removed (:data:`REMOVED_KEYS`)
    or is unknown; ``where`` says whose keys they are (a config file, ``--hp``, a run's config.yaml)."""
    for key in cfg:
        if key in REMOVED_KEYS:
            raise ValueError(
                f"{where} key {key!r} was removed: hmrc train now learns in the env's units (normalize=True, "
                "per-robot force scales, rewards in units of J*/n_steps); their options are force_scale and "
                "reward_unit"
            )
    unknown = set(cfg) - set(COMMON_KEYS) - {"hyperparams", "policy_kwargs"}
    if unknown:
        raise ValueError(f"{where} keys {sorted(unknown)} are unknown: valid keys are {list(COMMON_KEYS)}")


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
    name = f"config {Path(config_path or DEFAULT_CONFIG).name}"
    check_learner_keys(cfg, name)
    check_learner_keys({k: v for k, v in section.items() if k not in ("hyperparams", "policy_kwargs")}, name)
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
        elif key in REMOVED_KEYS:
            check_learner_keys({key: val}, "--hp")
        else:
            raise ValueError(
                f"--hp key {key!r} is unknown: valid keys are {list(COMMON_KEYS)}, hyperparams.NAME, policy_kwargs.NAME"
            )
    cfg = _coerce(cfg)
    check_learner_keys(cfg)
    for key in COMMON_KEYS:
        if key in cfg:
            _check_common(key, cfg[key])
    for head in ("hyperparams", "policy_kwargs"):
        if not isinstance(cfg.get(head), dict):
            raise ValueError(f"{head}={cfg.get(head)!r} is invalid: expected a mapping of NAME: VALUE")
    return cfg


# key -> (kind, lowest value, whether the lowest is allowed); kinds: int, real, bool, or a tuple of choices
_COMMON_TYPES: dict[str, tuple[Any, float | None, bool]] = {
    "n_envs": ("int", 1, True),
    "force_scale": ("force_scale", None, True),
    "reward_unit": ("reward_unit", None, True),
    "obs_unit": (OBS_UNITS, None, True),
    "error_feature": ("bool", None, True),
    "frame_stack": ("int", 1, True),
    "norm_obs": ("bool", None, True),
    "norm_reward": ("bool", None, True),
    "eval_freq": ("int", 1, True),
    "eval_episodes": ("int", 1, True),
    "eval_seed": ("int", 0, True),
    "checkpoint_freq": ("int", 1, True),
    "checkpoint_minutes": ("real", 0.0, True),
    "keep_checkpoints": ("int", 1, True),
    "save_replay_buffer": ("bool", None, True),
    "rounds": ("int", 1, True),
    "torch_threads": ("int", 1, True),
    "action_noise_std": ("real", 0.0, True),
}


def _is_int(v: Any) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)


def _is_real(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and v == v and abs(v) != float("inf")


def _check_common(key: str, value: Any) -> None:
    kind, low, inclusive = _COMMON_TYPES[key]
    if kind == "force_scale":  # the form here; the count (one per robot) is checked by the env
        one = lambda v: _is_real(v) and v > 0  # noqa: E731
        if not (
            value is None
            or value in FORCE_SCALES
            or one(value)
            or (isinstance(value, list) and value and all(map(one, value)))
        ):
            raise ValueError(
                f"force_scale={value!r} is invalid: expected null (the env's per-robot default), newtons per "
                f"action unit > 0 (one for every robot, or a list of one per robot), or one of {list(FORCE_SCALES)}"
            )
        return
    if kind == "reward_unit":
        check_reward_unit(value)  # one of the env's names or a multiple of J*
        return
    if isinstance(kind, tuple):
        if value not in kind:
            raise ValueError(f"{key}={value!r} is invalid: expected one of {list(kind)}")
        return
    ok = {"int": _is_int, "real": _is_real, "bool": lambda v: isinstance(v, bool)}[kind](value)
    if not ok:
        raise ValueError(f"{key}={value!r} is invalid: expected {'an integer' if kind == 'int' else 'a ' + kind}")
    if low is not None and (value < low or (value == low and not inclusive)):
        raise ValueError(f"{key}={value!r} is invalid: expected a value {'>=' if inclusive else '>'} {low:g}")


#: hyperparams whose value must lie in [0, 1]; and those that must be integers >= 1.
_UNIT = ("gamma", "gae_lambda", "tau")
_COUNTS = ("n_steps", "batch_size", "n_epochs", "buffer_size")
#: hyperparams that also take a string: schedules ("linear:3e-4"), SAC's "auto" entropy.
_STRINGS = {"learning_rate": "linear:", "clip_range": "linear:", "ent_coef": "auto", "target_entropy": "auto"}


def check_hyperparams(algo: str, hp: dict[str, Any]) -> None:
    """Raise ``ValueError`` naming ``hyperparams.NAME`` if a key is not an argument of the algorithm's
    constructor, or its value does not have the type of the constructor's default (a number where
    the default is a number, an integer where it is one, a bool where it is one). Imports SB3."""
    from agents.sb3_common import ALGOS as CLASSES

    if algo not in CLASSES:
        raise ValueError(f"unknown algo {algo!r}: valid algos are {list(ALGOS)}")
    sig = inspect.signature(CLASSES[algo].__init__).parameters
    own = ("self", "policy", "env", "policy_kwargs", "seed", "device", "verbose", "tensorboard_log")
    own += ("_init_setup_model",)
    valid = [k for k in sig if k not in own]
    for key, value in hp.items():
        name = f"hyperparams.{key}"
        if key not in valid:
            raise ValueError(f"{name} is unknown for {algo}: valid names are {valid}")
        default = sig[key].default
        if isinstance(value, str) and key in _STRINGS:
            prefix = _STRINGS[key]
            rest = value[len(prefix) :].lstrip("_:") if value.startswith(prefix) else None
            if rest is None or (rest and not _is_real(_coerce(rest))):
                raise ValueError(f"{name}={value!r} is invalid: expected a number or '{prefix}...' with a number")
            continue
        if key == "train_freq" and isinstance(value, list | tuple):
            if len(value) != 2 or not _is_int(value[0]) or value[1] not in ("step", "episode"):
                raise ValueError(f"{name}={value!r} is invalid: expected an integer or [N, 'step' | 'episode']")
            continue
        if isinstance(default, bool):
            ok, what = isinstance(value, bool), "true or false"
        elif isinstance(default, int) or key in _COUNTS:
            ok, what = _is_int(value), "an integer"
        elif isinstance(default, float):
            ok, what = _is_real(value), "a number"
        else:
            ok, what = True, ""
        if not ok:
            raise ValueError(f"{name}={value!r} is invalid: expected {what} (the default is {default!r})")
        if key in _UNIT and not 0.0 <= value <= 1.0:
            raise ValueError(f"{name}={value!r} is invalid: expected a number in [0, 1]")
        if key in _COUNTS and value < 1:
            raise ValueError(f"{name}={value!r} is invalid: expected an integer >= 1")
        if key == "learning_rate" and not value > 0:
            raise ValueError(f"{name}={value!r} is invalid: expected a number > 0")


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
    from agents.sb3_common import build_policy_kwargs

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
