"""The learner side of the Stable-Baselines3 integration, shared by training (``train.sb3_train``)
and acting (:mod:`agents.sb3_agent`); needs the ``sb3`` extra. The env keeps speaking newtons and SI
units; the VecEnvs themselves are :mod:`hmrc_env.sb3_vec`.

* :data:`ALGOS`: the algorithm map, ``"ppo" -> stable_baselines3.PPO`` and so on;
* the wrappers :class:`ScaleAction`, :class:`ScaleReward`, :class:`Featurize` and the fixed
  observation map :class:`Featurizer` (:func:`make_featurizer`);
* :class:`Controller`, which replays a trained model's pipeline outside SB3's loop, and the frozen
  ``VecNormalize`` helpers :func:`frozen_vecnorm`, :func:`save_obs_norm` / :class:`ObsNorm` (JSON-free
  ``.npz`` statistics) and :func:`load_frozen_vecnorm` (a pickle: opt-in only);
* :func:`load_policy`, which rebuilds a saved model's policy from JSON metadata and reads its
  weights with ``torch.load(..., weights_only=True)``: no pickle of the model is ever executed;
* :func:`write_manifest` / :func:`verify_manifest`: the SHA-256 of every file of a model directory,
  recorded when it is saved and checked before it is loaded (damage that keeps a zip's CRC valid,
  such as zeroed bytes inside ``policy.pth``, is caught).

The training stack, innermost first::

    JointVecEnv | SharedVecEnv | RobotVecEnv     (hmrc_env.sb3_vec: forces [N], SI observations)
    -> ScaleAction      policy acts in [-1, 1]; times ``action_scale`` newtons
    -> ScaleReward      fixed reward multiplier (rewards are ~ -1e-4 per step)
    -> Featurize        fixed observation scale and the tracking-error feature ``x - V2 w1``
    -> VecFrameStack    optional observation history (y hides the human's reference)
    -> VecNormalize     optional running obs / reward normalisation (saved with the model)

VecFrameStack sits *inside* VecNormalize so that off-policy replay buffers, which store
``VecNormalize.get_original_obs()``, see stacked observations of the right shape.

:class:`Controller` replays the same pipeline outside SB3's loop (for a batch of raw observations):
the evaluation callback, the frozen co-players of independent learning and ``agents.sb3_agent``
all act through it, so a trained model is scored exactly as it was trained.
"""

from __future__ import annotations

import copy
import hashlib
import json
import pickle
import re
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from stable_baselines3 import A2C, DDPG, PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecNormalize
from stable_baselines3.common.vec_env.stacked_observations import StackedObservations

from hmrc_env.params import HMRCParams
from hmrc_env.vector import HMRCVectorEnv

__all__ = [
    "ALGOS",
    "CHECKPOINT_NAME",
    "LAYOUTS",
    "MANIFEST",
    "OFF_POLICY",
    "Controller",
    "Featurize",
    "Featurizer",
    "ObsNorm",
    "ScaleAction",
    "ScaleReward",
    "build_policy_kwargs",
    "frozen_vecnorm",
    "load_frozen_vecnorm",
    "load_policy",
    "make_featurizer",
    "save_obs_norm",
    "verify_manifest",
    "write_manifest",
]

#: The algorithms ``hmrc train --algo`` knows, by name.
ALGOS: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC, "td3": TD3, "a2c": A2C, "ddpg": DDPG}
#: The off-policy ones (a replay buffer to checkpoint).
OFF_POLICY = ("sac", "td3", "ddpg")
#: A checkpoint directory's name (``checkpoints/latest`` holds one; nothing else is used as a path).
CHECKPOINT_NAME = re.compile(r"step_\d+")
#: The file of a model directory that records the SHA-256 and size of every other file in it.
MANIFEST = "manifest.json"
#: How each training mode's model acts (:class:`Controller`'s ``layout``).
LAYOUTS = {"centralised": "joint", "shared": "shared", "independent": "robot"}


# ---------------------------------------------------------------------------------------------- actions / rewards
class ScaleAction(VecEnvWrapper):
    """The policy acts in ``Box(-1, 1)``; the env receives ``clip(a, -1, 1) * action_scale`` newtons."""

    def __init__(self, venv: VecEnv, action_scale: float) -> None:
        if not action_scale > 0:
            raise ValueError(f"action_scale={action_scale!r} is invalid: expected newtons > 0")
        self.action_scale = float(action_scale)
        shape = venv.action_space.shape
        super().__init__(venv, action_space=gymnasium.spaces.Box(-1.0, 1.0, shape, np.float32))

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(np.clip(actions, -1.0, 1.0) * self.action_scale)

    def step_wait(self):
        return self.venv.step_wait()

    def reset(self):
        return self.venv.reset()


class ScaleReward(VecEnvWrapper):
    """Multiply rewards by a fixed ``scale`` (episode infos keep the unscaled return)."""

    def __init__(self, venv: VecEnv, scale: float) -> None:
        self.scale = float(scale)
        super().__init__(venv)

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        return obs, (rewards * self.scale).astype(np.float32), dones, infos

    def reset(self):
        return self.venv.reset()


# ---------------------------------------------------------------------------------------------- observations
@dataclass(frozen=True)
class Featurizer:
    """A fixed, JSON-serialisable observation map: ``[raw / scale, (x - V2 w1) / error_scale]``.

    ``raw`` is the env's observation (``[y, forces]``), optionally followed by ``n_ids`` one-hot id
    entries (parameter sharing) that pass through unscaled. The error block (the position error the
    robots pay for) is appended when ``error_scale`` is not empty.
    """

    scale: tuple[float, ...]  # one per raw entry
    pos: tuple[int, int]  # slice of x in raw
    w1: tuple[int, int]  # slice of w1 in raw
    V2: tuple[tuple[float, ...], ...]  # dim x k2
    error_scale: tuple[float, ...]  # one per dim, or () for no error feature
    n_ids: int = 0

    @property
    def n_raw(self) -> int:
        return len(self.scale)

    @property
    def n_features(self) -> int:
        return self.n_raw + len(self.error_scale) + self.n_ids

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        n = self.n_raw
        parts = [obs[:, :n] / np.asarray(self.scale)]
        if self.error_scale:
            e = obs[:, slice(*self.pos)] - obs[:, slice(*self.w1)] @ np.asarray(self.V2).T
            parts.append(e / np.asarray(self.error_scale))
        if self.n_ids:
            parts.append(obs[:, n : n + self.n_ids])
        return np.concatenate(parts, axis=1).astype(np.float32)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Featurizer:
        return cls(
            scale=tuple(d["scale"]),
            pos=tuple(d["pos"]),
            w1=tuple(d["w1"]),
            V2=tuple(tuple(r) for r in d["V2"]),
            error_scale=tuple(d["error_scale"]),
            n_ids=int(d.get("n_ids", 0)),
        )

    def with_ids(self, n_ids: int) -> Featurizer:
        return Featurizer(self.scale, self.pos, self.w1, self.V2, self.error_scale, n_ids)


def make_featurizer(
    params: HMRCParams,
    action_scale: float,
    *,
    obs_scale: str = "rollout",
    error_feature: bool = True,
    observation: str = "output",
    seed: int = 12345,
) -> Featurizer:
    """Build the observation map of a scenario.

    ``obs_scale="rollout"`` divides each entry of y by its RMS over a zero-force rollout (8 episodes
    from ``seed``; learner-side: it only runs the env) and each force by ``action_scale``;
    ``"none"`` leaves them in SI units. ``error_feature`` appends ``x - V2 w1`` (V2 is the robots'
    own reference map, public in ``EnvConfig``), scaled by its rollout RMS.
    """
    if obs_scale not in ("rollout", "none"):
        raise ValueError(f"obs_scale={obs_scale!r} is invalid: expected 'rollout' or 'none'")
    d, k1, k2, N = params.dim, params.k1, params.k2, params.n_robots
    w1_start = 2 * d if observation == "output" else 2 * d + k1
    pos, w1 = (d, 2 * d), (w1_start, w1_start + k2)
    V2 = np.asarray(params.V2, dtype=float)
    venv = HMRCVectorEnv(params, 8, observation=observation)
    obs = [venv.reset(seed)]
    zero = np.zeros((8, N * d))
    for _ in range(params.n_steps - 1):
        obs.append(venv.step(zero)[0])
    o = np.concatenate(obs).astype(np.float64)
    n_y = o.shape[1] - N * d

    def rms(a: np.ndarray) -> np.ndarray:
        r = np.sqrt(np.mean(a**2, axis=0))
        return np.where(r > 1e-9, r, 1.0)

    scale = np.ones(o.shape[1])
    if obs_scale == "rollout":
        scale[:n_y] = rms(o[:, :n_y])
        scale[n_y:] = action_scale
    err = rms(o[:, slice(*pos)] - o[:, slice(*w1)] @ V2.T) if error_feature else np.zeros(0)
    return Featurizer(
        scale=tuple(float(s) for s in scale),
        pos=pos,
        w1=w1,
        V2=tuple(tuple(float(v) for v in r) for r in V2),
        error_scale=tuple(float(s) for s in err),
    )


class Featurize(VecEnvWrapper):
    """Apply a :class:`Featurizer` to every observation (and to ``terminal_observation``)."""

    def __init__(self, venv: VecEnv, featurizer: Featurizer) -> None:
        self.featurizer = featurizer
        space = gymnasium.spaces.Box(-np.inf, np.inf, (featurizer.n_features,), np.float32)
        super().__init__(venv, observation_space=space)

    def reset(self):
        return self.featurizer(self.venv.reset())

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        for info in infos:
            if "terminal_observation" in info:
                info["terminal_observation"] = self.featurizer(info["terminal_observation"][None])[0]
        return self.featurizer(obs), rewards, dones, infos


# ---------------------------------------------------------------------------------------------- acting
class Controller:
    """Batched acting through a trained model's pipeline: raw observations ``(B, n_obs)`` -> forces.

    ``layout`` is ``"joint"`` (one model, forces ``(B, N dim)``), ``"shared"`` (one model applied to
    each robot with its one-hot id appended, forces ``(B, N dim)``) or ``"robot"`` (one robot's
    model, forces ``(B, dim)``). ``vecnorm`` is a frozen copy of the training ``VecNormalize`` (or
    None); frame stacking follows ``VecFrameStack`` exactly (zeros before the first frame).
    """

    def __init__(
        self,
        model: BaseAlgorithm,
        featurizer: Featurizer,
        *,
        layout: str,
        n_robots: int,
        action_scale: float,
        frame_stack: int = 1,
        vecnorm: VecNormalize | None = None,
        deterministic: bool = True,
    ) -> None:
        if layout not in ("joint", "shared", "robot"):
            raise ValueError(f"layout={layout!r} is invalid: expected 'joint', 'shared' or 'robot'")
        self.model, self.layout, self.n_robots = model, layout, n_robots
        self.featurizer = featurizer.with_ids(n_robots) if layout == "shared" else featurizer
        self.action_scale, self.frame_stack = float(action_scale), int(frame_stack)
        self.vecnorm = vecnorm
        self.deterministic = deterministic
        self._stack: StackedObservations | None = None
        self._space = gymnasium.spaces.Box(-np.inf, np.inf, (self.featurizer.n_features,), np.float32)

    def reset(self) -> None:
        """Forget the observation history (call at the start of every episode batch)."""
        self._stack = None

    def _rows(self, obs: np.ndarray) -> np.ndarray:
        if self.layout != "shared":
            return obs
        B, N = obs.shape[0], self.n_robots
        ids = np.broadcast_to(np.eye(N, dtype=obs.dtype), (B, N, N))
        return np.concatenate([np.repeat(obs[:, None, :], N, axis=1), ids], axis=2).reshape(B * N, -1)

    def features(self, obs: np.ndarray, episode_start: np.ndarray | None = None) -> np.ndarray:
        """What the model sees for raw observations ``obs`` ``(B, n_obs)`` (rows ``(B N, .)`` when
        shared); ``episode_start`` ``(B,)`` marks rows whose episode just began (history cleared)."""
        obs = np.asarray(obs, dtype=np.float32)
        B = obs.shape[0]
        feats = self.featurizer(self._rows(obs))
        if self.frame_stack > 1:
            rows = feats.shape[0]
            if self._stack is None or self._stack.stacked_obs.shape[0] != rows:
                self._stack = StackedObservations(rows, self.frame_stack, self._space)
                feats = self._stack.reset(feats)
            else:
                starts = np.zeros(B, bool) if episode_start is None else np.asarray(episode_start, bool).reshape(B)
                if self.layout == "shared":
                    starts = np.repeat(starts, self.n_robots)
                infos = [{"terminal_observation": feats[j]} if s else {} for j, s in enumerate(starts)]
                feats, _ = self._stack.update(feats, starts, infos)
                feats = feats.copy()
        if self.vecnorm is not None:
            feats = self.vecnorm.normalize_obs(feats)
        return feats

    def __call__(self, obs: np.ndarray, episode_start: np.ndarray | None = None) -> np.ndarray:
        """Forces [N] ``(B, N dim)`` (``(B, dim)`` for layout ``"robot"``) for raw observations."""
        B = np.shape(obs)[0]
        act = _predict(self.model, self.features(obs, episode_start), self.deterministic)
        forces = np.clip(act, -1.0, 1.0).astype(np.float64) * self.action_scale
        return forces.reshape(B, -1)


def _predict(model: BaseAlgorithm | BasePolicy, obs: np.ndarray, deterministic: bool) -> np.ndarray:
    """``model.predict(obs, deterministic)[0]`` (an algorithm or its policy) for a batch of Box
    observations and a Box action
    space, the same operations in the same order, but switching the policy to evaluation mode only
    when it is not in it already: ``predict`` walks every module to do that at each call, a third of
    an evaluation step's time."""
    import torch

    policy = model if isinstance(model, BasePolicy) else model.policy
    if policy.training:
        policy.set_training_mode(False)
    obs_tensor, _ = policy.obs_to_tensor(obs)
    with torch.no_grad():
        actions = policy._predict(obs_tensor, deterministic=deterministic)
    actions = actions.cpu().numpy().reshape((-1, *policy.action_space.shape))
    if policy.squash_output:
        return policy.unscale_action(actions)
    return np.clip(actions, policy.action_space.low, policy.action_space.high)


def frozen_vecnorm(venv: VecEnv | None) -> VecNormalize | None:
    """A detached, non-updating copy of the ``VecNormalize`` in ``venv``'s stack (or None)."""
    while venv is not None and not isinstance(venv, VecNormalize):
        venv = getattr(venv, "venv", None)
    if venv is None:
        return None
    inner = venv.venv
    venv.venv = None  # do not deep-copy the simulator
    try:
        vn = copy.deepcopy(venv)
    finally:
        venv.venv = inner
    vn.training = False
    return vn


def load_frozen_vecnorm(path: str | Path) -> VecNormalize:
    """A saved ``VecNormalize`` (``VecNormalize.save``), frozen, without its venv: only its
    statistics are used. It is a pickle, which can run any code: load only files you trust
    (``SB3Agent(allow_pickle=True)``); new runs also save :func:`save_obs_norm`'s ``.npz``."""
    with open(path, "rb") as f:
        vn = pickle.load(f)
    vn.training = False
    return vn


# ---------------------------------------------------------------------------------------------- safe loading
class ObsNorm:
    """Frozen observation normalisation read from an ``.npz`` (:func:`save_obs_norm`):
    ``clip((obs - mean) / sqrt(var + epsilon), -clip_obs, clip_obs)``, as ``VecNormalize.normalize_obs``."""

    def __init__(self, mean: np.ndarray, var: np.ndarray, epsilon: float, clip_obs: float, norm_obs: bool) -> None:
        self.mean, self.var = np.asarray(mean, np.float64), np.asarray(var, np.float64)
        self.epsilon, self.clip_obs, self.norm_obs = float(epsilon), float(clip_obs), bool(norm_obs)

    @classmethod
    def load(cls, path: str | Path) -> ObsNorm:
        try:
            with np.load(path, allow_pickle=False) as z:
                return cls(z["mean"], z["var"], float(z["epsilon"]), float(z["clip_obs"]), bool(z["norm_obs"]))
        except FileNotFoundError:
            raise
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:  # damaged or not an .npz
            raise ValueError(f"{path}: not a readable normalisation file ({_why(e)})") from e

    def normalize_obs(self, obs: np.ndarray) -> np.ndarray:
        if not self.norm_obs:
            return obs
        return np.clip((obs - self.mean) / np.sqrt(self.var + self.epsilon), -self.clip_obs, self.clip_obs).astype(
            np.float32
        )


def save_obs_norm(vn: VecNormalize, path: str | Path) -> None:
    """The observation statistics of ``vn`` as an ``.npz`` (plain arrays; :class:`ObsNorm` reads it)."""
    with open(path, "wb") as f:
        np.savez(
            f,
            mean=vn.obs_rms.mean,
            var=vn.obs_rms.var,
            epsilon=vn.epsilon,
            clip_obs=vn.clip_obs,
            norm_obs=vn.norm_obs,
        )


def build_policy_kwargs(pk: dict[str, Any]) -> dict[str, Any]:
    """``policy_kwargs`` of a config for SB3, ``activation_fn`` given by name (tanh, relu, ...)."""
    import torch.nn as nn

    acts = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU, "silu": nn.SiLU}
    pk = copy.deepcopy(dict(pk))
    if "activation_fn" in pk:
        name = pk["activation_fn"]
        if name not in acts:
            raise ValueError(f"policy_kwargs.activation_fn={name!r} is invalid: expected one of {list(acts)}")
        pk["activation_fn"] = acts[name]
    return pk


def load_policy(
    model_zip: str | Path, algo: str, n_obs: int, n_act: int, policy_kwargs: dict[str, Any], use_sde: bool = False
) -> Any:
    """The policy of an SB3 model zip, without unpickling anything.

    The zip's ``data`` entry (whose ``:serialized:`` values are cloudpickle) is never read: the
    policy is rebuilt from the run's JSON metadata (``algo``, observation and action sizes, the
    config's ``policy_kwargs``) and ``policy.pth`` is read with ``torch.load(weights_only=True)``
    (tensors only) and loaded strictly, so an architecture that differs from the metadata is an error.
    Acts like the model (``policy.predict``); actions are in ``[-1, 1]``.
    """
    import io
    import zipfile

    import torch

    if algo not in ALGOS:
        raise ValueError(f"algo={algo!r} is invalid: expected one of {list(ALGOS)}")
    kw = build_policy_kwargs(policy_kwargs)
    if algo == "ddpg":
        kw.setdefault("n_critics", 1)  # as stable_baselines3.DDPG does
    if algo in ("ppo", "a2c", "sac"):
        kw["use_sde"] = bool(use_sde)
    obs_space = gymnasium.spaces.Box(-np.inf, np.inf, (int(n_obs),), np.float32)
    act_space = gymnasium.spaces.Box(-1.0, 1.0, (int(n_act),), np.float32)
    policy = ALGOS[algo].policy_aliases["MlpPolicy"](obs_space, act_space, lambda _: 0.0, **kw)
    if not Path(model_zip).is_file():
        raise FileNotFoundError(f"{model_zip}: no such model file")
    try:
        with zipfile.ZipFile(model_zip) as z:
            state = torch.load(io.BytesIO(z.read("policy.pth")), map_location="cpu", weights_only=True)
        policy.load_state_dict(state)
    except (zipfile.BadZipFile, KeyError, pickle.UnpicklingError, RuntimeError, EOFError, OSError, ValueError) as e:
        # A damaged zip (BadZipFile, a CRC error), a damaged or foreign policy.pth (UnpicklingError, or
        # RuntimeError from torch), weights of another architecture (load_state_dict's RuntimeError).
        raise ValueError(f"{model_zip}: not a loadable SB3 model of this run's metadata ({_why(e)})") from e
    policy.set_training_mode(False)
    return policy


def _why(e: BaseException) -> str:
    """One line for an exception inside a loader: its type and the start of its message."""
    text = " ".join(str(e).split())
    return f"{type(e).__name__}: {text[:200]}" if text else type(e).__name__


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_manifest(model_dir: str | Path) -> Path:
    """Record the SHA-256 and size of every file of ``model_dir`` in its :data:`MANIFEST` (written
    last, once the other files are complete: a directory with a manifest is a finished one)."""
    d = Path(model_dir)
    files = {p.name: {"sha256": _sha256(p), "bytes": p.stat().st_size} for p in sorted(d.iterdir()) if p.is_file()}
    files.pop(MANIFEST, None)
    path = d / MANIFEST
    with open(path, "w") as f:
        json.dump({"algorithm": "sha256", "files": files}, f, indent=1)
    return path


def verify_manifest(model_dir: str | Path) -> str | None:
    """Check ``model_dir`` against its :data:`MANIFEST`: None if every listed file is present with its
    recorded size and SHA-256, ``"no manifest"`` if there is none (a directory saved before hmrc
    recorded one: only loading it can tell), else raises ``ValueError`` naming the first bad file."""
    d = Path(model_dir)
    path = d / MANIFEST
    if not path.exists():
        return "no manifest"
    try:
        files = json.loads(path.read_text())["files"]
        items = [(str(k), str(v["sha256"]), int(v["bytes"])) for k, v in files.items()]
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        raise ValueError(f"{path}: not a readable manifest ({_why(e)})") from e
    for name, digest, size in items:
        f = d / name
        if not _PLAIN_NAME.fullmatch(name) or name in (".", ".."):
            raise ValueError(f"{path}: file name {name!r} is invalid: expected a plain file name")
        if not f.is_file():
            raise ValueError(f"{f}: missing (listed in {MANIFEST})")
        if f.stat().st_size != size:
            raise ValueError(f"{f}: {f.stat().st_size} bytes, {MANIFEST} recorded {size} (truncated or overwritten)")
        if _sha256(f) != digest:
            raise ValueError(f"{f}: SHA-256 differs from the one {MANIFEST} recorded (the file is damaged)")
    return None


_PLAIN_NAME = re.compile(r"[A-Za-z0-9._-]+")
