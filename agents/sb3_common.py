"""The learner side of the Stable-Baselines3 integration, shared by training (``train.sb3_train``)
and acting (:mod:`agents.sb3_agent`); needs the ``sb3`` extra. The learner works in the env's own
learner units (``normalize=True``, :mod:`hmrc_env.scaling`); the VecEnvs are
:mod:`hmrc_env.integrations.sb3`.

* :data:`ALGOS`: the algorithm map, ``"ppo" -> stable_baselines3.PPO`` and so on;
* :class:`Controller`, which replays a trained model's pipeline outside SB3's loop, and the frozen
  ``VecNormalize`` helpers :func:`frozen_vecnorm`, :func:`save_obs_norm` / :class:`ObsNorm` (JSON-free
  ``.npz`` statistics) and :func:`load_frozen_vecnorm` (a pickle: opt-in only);
* :func:`load_policy`, which rebuilds a saved model's policy from JSON metadata and reads its
  weights with ``torch.load(..., weights_only=True)``: no pickle of the model is ever executed;
* :func:`write_manifest` / :func:`verify_manifest`: the SHA-256 of every file of a model directory,
  recorded when it is saved and checked before it is loaded (damage that keeps a zip's CRC valid,
  such as zeroed bytes inside ``policy.pth``, is caught).

The training stack, innermost first::

    JointVecEnv | SharedVecEnv | RobotVecEnv     (hmrc_env.integrations.sb3, normalize=True: actions
                                                  in [-1, 1] force units, observations / Scaling.obs,
                                                  rewards in units of J*/n_steps)
    -> AppendTrackingError   optional feature x - V2 w1 (in the env's position unit)
    -> VecFrameStack    optional observation history (y hides the human's reference)
    -> VecNormalize     optional running obs / reward normalisation (saved with the model)

VecFrameStack sits *inside* VecNormalize so that off-policy replay buffers, which store
``VecNormalize.get_original_obs()``, see stacked observations of the right shape.

:class:`Controller` replays the same pipeline outside SB3's loop (for a batch of raw SI
observations, with the env's :class:`~hmrc_env.scaling.Scaling`): the evaluation callback, the
frozen co-players of independent learning and ``agents.sb3_agent`` all act through it, so a
trained model is scored exactly as it was trained.
"""

from __future__ import annotations

import copy
import hashlib
import json
import pickle
import re
import zipfile
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from stable_baselines3 import A2C, DDPG, PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecNormalize
from stable_baselines3.common.vec_env.stacked_observations import StackedObservations

from hmrc_env import model
from hmrc_env.agent_obs import AgentView
from hmrc_env.params import HMRCParams
from hmrc_env.scaling import Scaling, zero_force_states

__all__ = [
    "ALGOS",
    "CHECKPOINT_NAME",
    "LAYOUTS",
    "MANIFEST",
    "OFF_POLICY",
    "AppendTrackingError",
    "Controller",
    "ObsNorm",
    "TrackingError",
    "build_policy_kwargs",
    "frozen_vecnorm",
    "load_frozen_vecnorm",
    "load_policy",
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


# ---------------------------------------------------------------------------------------------- features
class TrackingError:
    """Append the tracking error ``x - V2 w1`` (the position error the robots pay for) to each row of
    the env's observations (``normalize=True``, in the units of ``scaling``), computed from them, in
    units of its RMS along the nominal zero-force episode (:func:`hmrc_env.scaling.zero_force_states`),
    so that it is O(1) like the rest of the input. ``V2`` is the robots' own reference map (public in
    ``EnvConfig``). Rows are the common vector or a robot's own view: both start with y (or z), so
    the slices are the same."""

    def __init__(self, params: HMRCParams, observation: str, scaling: Scaling) -> None:
        L = model.layout(params)
        w1 = L.w1 if observation == "state" else slice(2 * L.dim, L.n_y)
        self.pos, self.w1 = L.pos, w1
        V2T = np.asarray(params.V2, dtype=np.float64).T
        nominal = params if params.randomization is None else params.replace(randomization=None)
        z = zero_force_states(nominal)
        rms = np.sqrt(np.mean(np.square(z[:, L.pos] - z[:, L.w1] @ V2T), axis=0))
        unit = np.where(rms > 0, rms, 1.0)
        # x - V2 w1 = x_n s_x - w1_n diag(s_w1) V2', with x_n, w1_n the observation's entries
        s = np.asarray(scaling.obs, dtype=np.float64)
        self.x_gain = (s[L.pos] / unit).astype(np.float32)
        self.w1_gain = (s[w1][:, None] * V2T / unit[None, :]).astype(np.float32)
        self.n = L.dim

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        e = obs[..., self.pos] * self.x_gain - obs[..., self.w1] @ self.w1_gain
        return np.concatenate([obs, e], axis=-1)


class AppendTrackingError(VecEnvWrapper):
    """:class:`TrackingError` on every observation (and ``terminal_observation``)."""

    def __init__(self, venv: VecEnv, feature: TrackingError) -> None:
        self.feature = feature
        n = venv.observation_space.shape[0] + feature.n
        super().__init__(venv, observation_space=gymnasium.spaces.Box(-np.inf, np.inf, (n,), np.float32))

    def reset(self):
        return self.feature(self.venv.reset())

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        for info in infos:
            if "terminal_observation" in info:
                info["terminal_observation"] = self.feature(info["terminal_observation"])
        return self.feature(obs), rewards, dones, infos


# ---------------------------------------------------------------------------------------------- acting
class Controller:
    """Batched acting through a trained model's pipeline: raw SI observations ``(B, n_obs)`` ->
    forces [N].

    ``scaling`` is the env's :class:`~hmrc_env.scaling.Scaling` the model was trained in:
    observations are divided by ``scaling.obs`` and actions, clipped to ``[-1, 1]``, multiplied
    by ``scaling.force``, as ``normalize=True`` does. ``layout`` is ``"joint"`` (one model, forces
    ``(B, N dim)``), ``"shared"`` (one model applied to each robot's ``agent_obs="own"`` view,
    forces ``(B, N dim)``) or ``"robot"`` (robot ``robot``'s model, forces ``(B, dim)``).
    ``error_feature``: the :class:`TrackingError` the model was trained with, or None.
    ``vecnorm`` is a frozen copy of the training ``VecNormalize`` (or None); frame stacking follows
    ``VecFrameStack`` exactly (zeros before the first frame).
    """

    def __init__(
        self,
        model: BaseAlgorithm,
        scaling: Scaling,
        *,
        layout: str,
        n_robots: int,
        robot: int | None = None,
        error_feature: TrackingError | None = None,
        frame_stack: int = 1,
        vecnorm: VecNormalize | None = None,
        deterministic: bool = True,
    ) -> None:
        if layout not in ("joint", "shared", "robot"):
            raise ValueError(f"layout={layout!r} is invalid: expected 'joint', 'shared' or 'robot'")
        dim = len(scaling.force) // n_robots
        if layout == "robot" and not (isinstance(robot, int) and 0 <= robot < n_robots):
            raise ValueError(f"robot={robot!r} is invalid: layout 'robot' needs 0 <= robot < n_robots={n_robots}")
        self.model, self.layout, self.n_robots, self.robot = model, layout, n_robots, robot
        self.scaling, self.frame_stack = scaling, int(frame_stack)
        self.force = scaling.force if layout != "robot" else scaling.force[robot * dim : (robot + 1) * dim]
        self.view = AgentView(len(scaling.obs), n_robots, dim) if layout == "shared" else None
        self.error_feature = error_feature
        self.vecnorm = vecnorm
        self.deterministic = deterministic
        self._stack: StackedObservations | None = None

    def reset(self) -> None:
        """Forget the observation history (call at the start of every episode batch)."""
        self._stack = None

    def features(self, obs: np.ndarray, episode_start: np.ndarray | None = None) -> np.ndarray:
        """What the model sees for raw observations ``obs`` ``(B, n_obs)`` (rows ``(B N, .)`` when
        shared); ``episode_start`` ``(B,)`` marks rows whose episode just began (history cleared)."""
        obs = np.asarray(obs, dtype=np.float32)
        B = obs.shape[0]
        feats = obs / self.scaling.obs  # the env's normalize=True observation
        if self.view is not None:
            feats = self.view(feats).reshape(B * self.n_robots, -1)
        if self.error_feature is not None:
            feats = self.error_feature(feats)
        if self.frame_stack > 1:
            rows = feats.shape[0]
            if self._stack is None or self._stack.stacked_obs.shape[0] != rows:
                space = gymnasium.spaces.Box(-np.inf, np.inf, (feats.shape[1],), np.float32)
                self._stack = StackedObservations(rows, self.frame_stack, space)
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
        return self.force * np.clip(act.reshape(B, -1).astype(np.float64), -1.0, 1.0)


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
    """The observation statistics of ``vn`` as an ``.npz`` (plain arrays; :class:`ObsNorm` reads it).
    Without ``norm_obs`` (only rewards normalised) ``vn`` has no statistics: empty arrays, unused."""
    rms = vn.obs_rms if vn.norm_obs else None
    with open(path, "wb") as f:
        np.savez(
            f,
            mean=rms.mean if rms is not None else np.zeros(0),
            var=rms.var if rms is not None else np.ones(0),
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
