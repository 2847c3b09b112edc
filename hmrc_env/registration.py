"""HMRC's ids in the Gymnasium and PettingZoo registries, registered without importing either.

``import hmrc_env`` registers ``hmrc/HMRC-v0`` with Gymnasium and ``hmrc/hmrc-v0`` with PettingZoo
(aec and parallel) as soon as each library is imported, before or after ``hmrc_env``: a registry
already loaded gets the ids at once, one not yet loaded gets them right after its own import (a
post-import hook on ``sys.meta_path``). So ``import hmrc_env.model`` loads neither library, and
``gymnasium.make("hmrc/HMRC-v0")`` works in any import order. Neither registry loads package entry
points (Gymnasium 1.x dropped its plugin loader; PettingZoo has none), so ``import hmrc_env`` first,
or name the module in the id: ``gymnasium.make("hmrc_env:hmrc/HMRC-v0")``.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import sys
from collections.abc import Callable, Sequence
from types import ModuleType

__all__ = ["register_envs", "register_gymnasium", "register_pettingzoo"]


def register_gymnasium() -> None:
    """Register ``hmrc/HMRC-v0`` (``make_vec`` builds the batched ``HMRCGymVectorEnv``)."""
    import gymnasium

    if "hmrc/HMRC-v0" not in gymnasium.registry:
        gymnasium.register(
            "hmrc/HMRC-v0",
            entry_point="hmrc_env.gym_env:HMRCJointEnv",
            vector_entry_point="hmrc_env.integrations.gym_vector:HMRCGymVectorEnv",
        )


def register_pettingzoo() -> None:
    """Register ``hmrc/hmrc-v0`` for ``pettingzoo.make("parallel" | "aec", ...)``."""
    from pettingzoo.env_registry import registration

    if "hmrc/hmrc-v0" not in registration.parallel_registry:
        registration.register("parallel", "hmrc/hmrc-v0", entry_point="hmrc_env.hmrc_v0:parallel_env")
        registration.register("aec", "hmrc/hmrc-v0", entry_point="hmrc_env.hmrc_v0:env")


def register_envs() -> None:
    """Register HMRC with both registries now (importing Gymnasium and PettingZoo)."""
    register_gymnasium()
    register_pettingzoo()


class _AfterImport(importlib.abc.MetaPathFinder):
    """Calls ``hooks[name]()`` once module ``name`` has been executed by its own loader."""

    def __init__(self, hooks: dict[str, Callable[[], None]]) -> None:
        self.hooks = hooks

    def find_spec(
        self, name: str, path: Sequence[str] | None, target: ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        if name not in self.hooks:
            return None
        spec = None
        for finder in sys.meta_path:  # the finder that would have found it without us
            if finder is not self and hasattr(finder, "find_spec"):
                spec = finder.find_spec(name, path, target)
                if spec is not None:
                    break
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        hook, run = self.hooks.pop(name), spec.loader.exec_module

        def exec_module(module: ModuleType) -> None:
            run(module)
            hook()

        spec.loader.exec_module = exec_module  # this module's own loader instance
        if not self.hooks:
            sys.meta_path.remove(self)
        return spec


def register_when_imported() -> None:
    """Register with each registry now if it is loaded, else right after its import."""
    later: dict[str, Callable[[], None]] = {}
    for module, register in (("gymnasium", register_gymnasium), ("pettingzoo.env_registry", register_pettingzoo)):
        if module in sys.modules:
            register()
        else:
            later[module] = register
    if later and not any(isinstance(f, _AfterImport) for f in sys.meta_path):
        sys.meta_path.insert(0, _AfterImport(later))
