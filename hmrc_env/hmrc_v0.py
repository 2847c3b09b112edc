"""PettingZoo-style module of the environment: ``parallel_env``, ``env`` and ``raw_env``.

``parallel_env(...)`` is the native ``ParallelEnv``; ``env(...)`` its AEC view with PettingZoo's
order enforcement; ``raw_env(...)`` the AEC view without it. All take the arguments of
:class:`~hmrc_env.parallel.HMRCParallelEnv`, whose docstring is the environment's documentation.
"""

from __future__ import annotations

import functools
from typing import Any

from pettingzoo.utils.conversions import parallel_to_aec, parallel_to_aec_wrapper

from hmrc_env.parallel import HMRCParallelEnv

__all__ = ["env", "parallel_env", "raw_env"]


def _documented(factory):  # help(parallel_env) shows the env's page and its arguments
    return functools.wraps(HMRCParallelEnv, assigned=("__doc__",), updated=())(factory)


@_documented
def parallel_env(*args: Any, **kwargs: Any) -> HMRCParallelEnv:
    return HMRCParallelEnv(*args, **kwargs)


@_documented
def raw_env(*args: Any, **kwargs: Any):
    return parallel_to_aec_wrapper(HMRCParallelEnv(*args, **kwargs))


@_documented
def env(*args: Any, **kwargs: Any):
    return parallel_to_aec(HMRCParallelEnv(*args, **kwargs))
