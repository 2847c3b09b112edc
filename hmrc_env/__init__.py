"""HMRC: a benchmark of physical human–multi-robot collaboration with a computable optimum.

``from hmrc_env import parallel_env`` gives the PettingZoo ``ParallelEnv`` (``hmrc_v0``).
"""

from importlib.metadata import PackageNotFoundError, version

from hmrc_env.hmrc_v0 import env, parallel_env, raw_env
from hmrc_env.parallel import HMRCParallelEnv
from hmrc_env.params import HMRCParams, HumanProfile, HumanRandomization
from hmrc_env.scenarios import SCENARIOS, make_params, scenario_names

try:
    __version__ = version("hmrc")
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


def register_envs() -> None:
    """Register ``hmrc/hmrc-v0`` with PettingZoo (aec and parallel) and ``hmrc/HMRC-v0`` with Gymnasium."""
    import gymnasium
    from pettingzoo.env_registry import registration

    if "hmrc/hmrc-v0" not in registration.parallel_registry:
        registration.register("parallel", "hmrc/hmrc-v0", entry_point="hmrc_env.hmrc_v0:parallel_env")
        registration.register("aec", "hmrc/hmrc-v0", entry_point="hmrc_env.hmrc_v0:env")
    if "hmrc/HMRC-v0" not in gymnasium.registry:
        gymnasium.register("hmrc/HMRC-v0", entry_point="hmrc_env.gym_env:HMRCJointEnv")


register_envs()
