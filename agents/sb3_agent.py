"""A trained Stable-Baselines3 baseline (``hmrc train``) as an agent of the common protocol.

``SB3Agent(path=...)`` takes a run directory (it loads ``final/``, else ``best/``, else the newest
checkpoint), a model directory (one holding ``meta.json``) or a ``model_0.zip`` inside one. The
model's whole observation pipeline is replayed: the env's learner units (``normalize=True``,
rebuilt from the scaling options in ``meta.json`` and checked against the unit arrays recorded
there), the frame stack (``VecFrameStack`` semantics) and the frozen ``VecNormalize`` statistics,
then ``[-1, 1]`` actions are mapped back to newtons. Every mode loads: centralised (one model,
joint force), shared (one model per robot, on its ``agent_obs="own"`` view) and independent (one
model per robot).

Loading is safe by default: nothing in the directory is unpickled (an SB3 zip's ``data`` holds
cloudpickle entries and ``vecnormalize_*.pkl`` is a pickle; either can run code). The policy is
rebuilt from ``meta.json`` and its weights read with ``torch.load(weights_only=True)``; file names
in ``meta.json`` and ``checkpoints/latest`` must be plain names. ``allow_pickle=True`` opts in to
SB3's own loader, for runs saved before this metadata, and only for directories you trust.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from agents.base import Agent, EnvConfig

__all__ = ["SB3Agent", "resolve_model_dir"]


def resolve_model_dir(path: str | Path, which: str = "final") -> Path:
    """The model directory that ``path`` names (see the module docstring)."""
    from agents.sb3_common import CHECKPOINT_NAME

    p = Path(path)
    if p.is_file() and p.suffix == ".zip":
        p = p.parent
    if (p / "meta.json").exists():
        return p
    if which not in ("final", "best"):
        raise ValueError(f"which={which!r} is invalid: expected 'final' or 'best'")
    candidates = [p / which, p / "final", p / "best"]
    latest = p / "checkpoints" / "latest"
    if latest.exists():
        name = latest.read_text().strip()
        if CHECKPOINT_NAME.fullmatch(name):  # anything else is not used as a path
            candidates.append(p / "checkpoints" / name)
    for c in candidates:
        if (c / "meta.json").exists():
            return c
    raise FileNotFoundError(f"{path}: no SB3 model here (expected meta.json in it, or a run dir with final/)")


def _plain(name: Any, field: str) -> str:
    """A file name from ``meta.json``, checked to be a plain name inside the model directory."""
    if not isinstance(name, str) or not _PLAIN.fullmatch(name) or name in (".", ".."):
        raise ValueError(f"meta.json {field}={name!r} is invalid: expected a plain file name (letters, digits, ._-)")
    return name


_PLAIN = re.compile(r"[A-Za-z0-9._-]+")


def _scaling(d: Path, meta: dict[str, Any]) -> Any:
    """The env's learner units the model in ``d`` was trained in: ``Scaling.of`` its scenario, env
    overrides, observation and the scaling options of ``meta.json``, checked against the unit
    arrays recorded there (a model never acts in units other than its own)."""
    from hmrc_env.scaling import Scaling
    from hmrc_env.scenarios import make_params

    if "scaling" not in meta:
        old = [k for k in ("action_scale", "featurizer") if k in meta]
        raise ValueError(
            f"{d}: saved with the SB3 stack's former units ({', '.join(old) or 'no scaling entry'} in meta.json), "
            "which hmrc no longer has: retrain it (hmrc train now learns in the env's normalize=True units)"
        )
    sc = meta["scaling"]
    params = make_params(meta["scenario"], **meta["env"])
    scaling = Scaling.of(
        params, meta.get("observation", "output"), sc["force_scale"], sc["reward_unit"], sc.get("obs_unit", "start")
    )
    for name in ("force", "obs"):
        if np.asarray(sc[name], float).tolist() != np.asarray(getattr(scaling, name), float).tolist():
            raise ValueError(
                f"{d}: meta.json scaling.{name}={sc[name]} differs from the env's units now "
                f"({np.asarray(getattr(scaling, name)).tolist()}): the model was trained in other units"
            )
    return scaling


class SB3Agent(Agent):
    """Acts with a model trained by ``hmrc train`` (any algorithm, any mode). Not an online learner:
    ``observe`` does nothing; ``save`` copies the model directory."""

    name: ClassVar[str] = "sb3"

    def __init__(
        self,
        path: str | Path | None = None,
        *,
        which: str = "final",
        deterministic: bool = True,
        allow_pickle: bool = False,
    ) -> None:
        self.which, self.deterministic, self.allow_pickle = which, deterministic, bool(allow_pickle)
        self.meta: dict[str, Any] = {}
        self.model_dir: Path | None = None
        self._ctrls: list[Any] = []
        self._config: EnvConfig | None = None
        self._start = True
        if path is not None:
            self.load(path)

    # ------------------------------------------------------------------------------ persistence
    def load(self, path: str | Path) -> None:
        """Load a model directory. By default nothing in it is unpickled: the policy is rebuilt from
        ``meta.json`` and its weights read as tensors (:func:`agents.sb3_common.load_policy`), the
        normalisation statistics from ``.npz``. ``allow_pickle=True`` (only for a directory you
        trust: a pickle can run any code) also loads runs saved before that metadata existed."""
        try:
            self._load(path)
        except KeyError as e:  # meta.json without a field it needs (hand-edited, or not hmrc's)
            raise ValueError(f"{path}: meta.json has no {e} entry: expected a model directory of hmrc train") from e

    def _load(self, path: str | Path) -> None:
        from agents.sb3_common import (
            ALGOS,
            LAYOUTS,
            Controller,
            ObsNorm,
            TrackingError,
            load_frozen_vecnorm,
            load_policy,
            verify_manifest,
        )

        d = resolve_model_dir(path, self.which)
        try:
            meta = json.loads((d / "meta.json").read_text())
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise ValueError(f"{d / 'meta.json'}: not valid JSON ({' '.join(str(e).split())})") from e
        if not isinstance(meta, dict):
            raise ValueError(f"{d / 'meta.json'}: expected a JSON object, got {type(meta).__name__}")
        verify_manifest(d)  # every file as it was saved (a directory without a manifest predates them)
        if meta.get("algo") not in ALGOS:
            raise ValueError(f"{d / 'meta.json'}: algo={meta.get('algo')!r} is invalid: expected one of {list(ALGOS)}")
        safe = "policy" in meta and "obs_norm" in meta
        if not safe and not self.allow_pickle:
            raise ValueError(
                f"{d}: this model can only be loaded by unpickling it (saved before hmrc stored its policy as "
                "JSON + tensors); pass allow_pickle=True (--agent-arg allow_pickle=True) only if you trust it"
            )
        scaling = _scaling(d, meta)
        feature = None
        if meta["error_feature"]:
            from hmrc_env.scenarios import make_params

            params = make_params(meta["scenario"], **meta["env"])
            feature = TrackingError(params, meta.get("observation", "output"), scaling)
        ctrls = []
        for i, name in enumerate(meta["models"]):
            zip_path = d / _plain(name, f"models[{i}]")
            if safe and not self.allow_pickle:
                pol = meta["policy"]
                model = load_policy(
                    zip_path, meta["algo"], pol["n_obs"][i], pol["n_act"][i], pol["policy_kwargs"], pol["use_sde"]
                )
                norm = meta["obs_norm"][i]
                vn = ObsNorm.load(d / _plain(norm, f"obs_norm[{i}]")) if norm else None
            else:  # the opt-in pickle path: SB3's own loader and the pickled VecNormalize
                if not zip_path.is_file():  # (SB3 would look for model_0.zip.zip and warn about that name)
                    raise FileNotFoundError(f"{zip_path}: no such model file")
                norm = meta["vecnormalize"][i]
                try:
                    model = ALGOS[meta["algo"]].load(str(zip_path), device="cpu")
                    vn = load_frozen_vecnorm(d / _plain(norm, f"vecnormalize[{i}]")) if norm else None
                except (ValueError, FileNotFoundError):
                    raise
                except Exception as e:  # a damaged pickle or zip fails in many ways (UnpicklingError, BadZipFile, ...)
                    raise ValueError(f"{zip_path.parent}: a model file does not load ({type(e).__name__}: {e})") from e
            ctrls.append(
                Controller(
                    model,
                    scaling,
                    layout=LAYOUTS[meta["mode"]],
                    n_robots=int(meta["n_robots"]),
                    robot=i if meta["mode"] == "independent" else None,
                    error_feature=feature,
                    frame_stack=int(meta["frame_stack"]),
                    vecnorm=vn,
                    deterministic=self.deterministic,
                )
            )
        self.meta, self.model_dir, self._ctrls = meta, d, ctrls

    def save(self, path: str | Path) -> None:
        if self.model_dir is None:
            raise RuntimeError("SB3Agent has no model: pass path= or call load() first")
        shutil.copytree(self.model_dir, Path(path), dirs_exist_ok=True)

    # ------------------------------------------------------------------------------ protocol
    def reset(self, seed: int | None, config: EnvConfig, env: Any = None) -> None:
        if not self._ctrls:
            raise RuntimeError("SB3Agent has no model: pass path= or call load() first")
        m = self.meta
        n_obs = int(config.observation_space.shape[0])
        got = (config.n_robots, config.dim, n_obs, config.observation)
        want = (m["n_robots"], m["dim"], m["n_obs"], m.get("observation", "output"))
        if got != want:
            raise ValueError(
                f"SB3 model {self.model_dir} was trained for (n_robots, dim, n_obs, observation) = {want}, "
                f"the env has {got}"
            )
        if config.scenario != m["scenario"]:
            import warnings

            warnings.warn(f"SB3 model trained on {m['scenario']!r} now acts in {config.scenario!r}", stacklevel=2)
        self._config = config
        for c in self._ctrls:
            c.reset()
        self._start = True

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        cfg = self._config
        if cfg is None:
            raise RuntimeError("call reset() before act()")
        d = cfg.dim
        start = np.array([self._start])
        self._start = False
        if self.meta["mode"] == "independent":
            rows = [np.asarray(observations[a], np.float32)[None] for a in cfg.agents]
            u = np.concatenate([c(o, start) for o, c in zip(rows, self._ctrls, strict=True)], axis=1)[0]
        else:
            row = np.asarray(observations[next(iter(observations))], np.float32)[None]
            u = self._ctrls[0](row, start)[0]
        return {a: u[i * d : (i + 1) * d].astype(np.float32) for i, a in enumerate(cfg.agents) if a in observations}
