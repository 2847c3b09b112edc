"""PettingZoo-style module of the environment: ``parallel_env``, ``env`` and ``raw_env``.

``parallel_env(...)`` is the native ``ParallelEnv``; ``env(...)`` its AEC view with PettingZoo's
order enforcement; ``raw_env(...)`` the AEC view without it. All take the arguments of
:class:`~hmrc_env.env.HMRCParallelEnv`.
"""

from __future__ import annotations

from typing import Any

from pettingzoo.utils.conversions import parallel_to_aec, parallel_to_aec_wrapper

from hmrc_env.env import HMRCParallelEnv

__all__ = ["env", "parallel_env", "raw_env"]


def parallel_env(*args: Any, **kwargs: Any) -> HMRCParallelEnv:
    return HMRCParallelEnv(*args, **kwargs)


def raw_env(*args: Any, **kwargs: Any):
    return parallel_to_aec_wrapper(HMRCParallelEnv(*args, **kwargs))


def env(*args: Any, **kwargs: Any):
    return parallel_to_aec(HMRCParallelEnv(*args, **kwargs))
