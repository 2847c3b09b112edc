"""HMRC: a benchmark of physical human–multi-robot collaboration with a computable optimum.

``from hmrc_env import parallel_env`` gives the PettingZoo ``ParallelEnv`` (``hmrc_v0``).
"""

from importlib.metadata import PackageNotFoundError, version

from hmrc_env.hmrc_v0 import env, parallel_env, raw_env
from hmrc_env.parallel import HMRCParallelEnv
from hmrc_env.params import HMRCParams, HumanProfile, HumanRandomization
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


def register_envs() -> None:
    """Register ``hmrc/hmrc-v0`` with PettingZoo (aec and parallel) and ``hmrc/HMRC-v0`` with Gymnasium
    (``make_vec`` builds :class:`~hmrc_env.integrations.gym_vector.HMRCGymVectorEnv`).

    Neither registry loads package entry points (Gymnasium 1.x dropped its plugin loader; PettingZoo
    has none), so ``import hmrc_env`` first, or name the module in the id:
    ``gymnasium.make("hmrc_env:hmrc/HMRC-v0")``.
    """
    import gymnasium
    from pettingzoo.env_registry import registration

    if "hmrc/hmrc-v0" not in registration.parallel_registry:
        registration.register("parallel", "hmrc/hmrc-v0", entry_point="hmrc_env.hmrc_v0:parallel_env")
        registration.register("aec", "hmrc/hmrc-v0", entry_point="hmrc_env.hmrc_v0:env")
    if "hmrc/HMRC-v0" not in gymnasium.registry:
        gymnasium.register(
            "hmrc/HMRC-v0",
            entry_point="hmrc_env.gym_env:HMRCJointEnv",
            vector_entry_point="hmrc_env.integrations.gym_vector:HMRCGymVectorEnv",
        )


register_envs()
