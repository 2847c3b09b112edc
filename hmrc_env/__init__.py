"""HMRC: a benchmark of physical human–multi-robot collaboration with a computable optimum.

``from hmrc_env import parallel_env`` gives the PettingZoo ``ParallelEnv`` (``hmrc_v0``). The views
are imported when first used, so ``import hmrc_env.model`` (the pure physics) loads neither
PettingZoo nor Gymnasium; ``hmrc_env.registration`` registers the env ids with both.
"""

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version
from typing import Any

from hmrc_env.params import HMRCParams, HumanProfile, HumanRandomization
from hmrc_env.registration import register_envs, register_when_imported
from hmrc_env.scenarios import SCENARIOS, make_params, scenario_names

try:
    __version__ = version("hmrc-bench")
except PackageNotFoundError:  # run from a source tree that was never installed
    __version__ = "0+unknown"

__all__ = [
    "SCENARIOS",
    "HMRCParallelEnv",
    "HMRCParams",
    "HumanProfile",
    "HumanRandomization",
    "env",
    "make_params",
    "parallel_env",
    "raw_env",
    "register_envs",
    "scenario_names",
]

#: The names imported on first use, and their modules.
_LAZY = {"env": "hmrc_v0", "parallel_env": "hmrc_v0", "raw_env": "hmrc_v0", "HMRCParallelEnv": "parallel"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(import_module(f"hmrc_env.{_LAZY[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'hmrc_env' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


register_when_imported()
