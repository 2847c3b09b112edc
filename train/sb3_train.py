"""``hmrc train``: Stable-Baselines3 baselines (PPO, SAC, TD3, A2C, DDPG) in three modes, scored against J*.

Modes:

* ``centralised``: one policy picks the joint action (``hmrc_env.sb3_vec.JointVecEnv``).
* ``shared``: one policy acts for each robot, its one-hot id in the observation (``SharedVecEnv``).
* ``independent``: one model per robot, trained in **alternating best-response rounds**: in each of
  ``rounds`` rounds, robot 0, then robot 1, ... learns for ``timesteps / (rounds N)`` env steps in
  its own single-agent view (``train.sb3_wrappers.RobotVecEnv``) while the other robots act through
  frozen snapshots of their current models (deterministic actions, their own observation pipeline).

Example::

    hmrc train --algo sac --mode shared --scenario paper --timesteps 200000 --seed 0 --out runs/
    hmrc train --resume runs/paper_sac_shared_s0 --timesteps 300000   # continue to 300k env steps

Each run directory holds ``config.yaml`` (the resolved configuration), ``tb/`` (TensorBoard),
``eval.csv`` (step, J, J/J*, score, wall time), ``checkpoints/`` (atomic, the newest named in
``checkpoints/latest``), ``best/`` (the best evaluation) and ``final/`` (the last model). A model
directory (``final/``, ``best/`` or a checkpoint) loads as an agent: ``SB3Agent(path=run_dir)``.
Ctrl-C (SIGINT) or SIGTERM saves a checkpoint before exiting; ``--resume`` continues its step count.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import csv
import json
import os
import random
import shutil
import signal
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from hmrc_env.optimum import Reference, reference, score
from hmrc_env.params import HMRCParams
from hmrc_env.scenarios import make_params, scenario_names
from train.common import atomic_write

__all__ = ["ALGOS", "MODES", "Trainer", "evaluate", "load_config", "main", "train"]

ALGOS = ("ppo", "sac", "td3", "a2c", "ddpg")
MODES = ("centralised", "shared", "independent")
MODE_ALIASES = {"centralized": "centralised", "joint": "centralised"}
OFF_POLICY = ("sac", "td3", "ddpg")
DEFAULT_CONFIG = Path(__file__).with_name("sb3_config.yaml")
COMMON_KEYS = (
    "n_envs",
    "action_scale",
    "obs_scale",
    "error_feature",
    "frame_stack",
    "norm_obs",
    "norm_reward",
    "reward_scale",
    "eval_freq",
    "eval_episodes",
    "eval_seed",
    "checkpoint_freq",
    "keep_checkpoints",
    "save_replay_buffer",
    "rounds",
    "torch_threads",
    "action_noise_std",
)
EVAL_FIELDS = ("step", "J", "J_ratio", "score", "wall_time", "J_star", "J_zero", "sb3_timesteps")


# ================================================================================================ configuration
def load_config(
    algo: str, config_path: str | Path | None = None, sets: list[str] | tuple[str, ...] = ()
) -> dict[str, Any]:
    """The resolved learner configuration of ``algo``: ``common``, then the algorithm's section, then
    ``--set key=value`` overrides (values parsed as YAML; ``hyperparams.x`` / ``policy_kwargs.x``)."""
    if algo not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}: valid algos are {list(ALGOS)}")
    raw = yaml.safe_load(Path(config_path or DEFAULT_CONFIG).read_text())
    cfg: dict[str, Any] = dict(raw.get("common", {}))
    section = dict(raw.get(algo, {}) or {})
    cfg["hyperparams"] = dict(section.pop("hyperparams", {}) or {})
    cfg["policy_kwargs"] = dict(section.pop("policy_kwargs", {}) or {})
    cfg.update(section)
    for item in sets:
        if "=" not in item:
            raise ValueError(f"--set {item!r} is invalid: expected KEY=VALUE")
        key, value = item.split("=", 1)
        val = _coerce(yaml.safe_load(value))
        if key.startswith(("hyperparams.", "policy_kwargs.")):
            head, sub = key.split(".", 1)
            cfg[head][sub] = val
        elif key in COMMON_KEYS:
            cfg[key] = val
        else:
            raise ValueError(
                f"--set key {key!r} is unknown: valid keys are {list(COMMON_KEYS)}, "
                "hyperparams.NAME, policy_kwargs.NAME"
            )
    cfg = _coerce(cfg)
    unknown = set(cfg) - set(COMMON_KEYS) - {"hyperparams", "policy_kwargs"}
    if unknown:
        raise ValueError(f"config keys {sorted(unknown)} are unknown: valid keys are {list(COMMON_KEYS)}")
    return cfg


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


def _parse_env_overrides(items: list[str]) -> dict[str, Any]:
    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--env {item!r} is invalid: expected FIELD=VALUE (an HMRCParams field)")
        k, v = item.split("=", 1)
        out[k] = _coerce(yaml.safe_load(v))
    return out


def evaluate(
    policy: Any,
    scenario: str | HMRCParams,
    n_episodes: int,
    seed: int,
    refs: list[Reference] | None = None,
    observation: str = "output",
) -> dict[str, float]:
    """Run ``n_episodes`` episodes (batched) of ``policy(raw_obs, episode_start) -> forces (B, N dim)``.

    Returns the means of J (the team cost, summed over robots under individual costs), J/J* and the
    score (:func:`hmrc_env.optimum.score`), each episode against its own reference (``refs``, one
    :class:`~hmrc_env.optimum.Reference` per episode, computed here if not given).
    """
    from hmrc_env.vector import HMRCVectorEnv

    venv = HMRCVectorEnv(scenario, n_episodes, observation=observation)
    obs = venv.reset(seed)
    eps = list(venv.sim.episode_params)
    refs = refs if refs is not None else [reference(p) for p in eps]
    team = venv.params.cost == "team"
    J = np.zeros(n_episodes)
    start = np.ones(n_episodes, bool)
    if hasattr(policy, "reset"):
        policy.reset()
    for _ in range(venv.params.n_steps):
        u = policy(obs, start)
        obs, rewards, _, _, _ = venv.step(u)
        J -= rewards[:, 0] if team else rewards.sum(axis=1)
        start[:] = False
    return {
        "J": float(J.mean()),
        "J_ratio": float(np.mean([r.ratio(j) for j, r in zip(J, refs, strict=True)])),
        "score": float(np.mean([score(j, r) for j, r in zip(J, refs, strict=True)])),
        "J_star": float(np.mean([r.J_star for r in refs])),
        "J_zero": float(np.mean([r.J_zero for r in refs])),
    }


# ================================================================================================ atomic saving
@contextlib.contextmanager
def atomic_dir(target: Path) -> Iterator[Path]:
    """Yield a temporary sibling directory; on success it replaces ``target`` (``os.replace``)."""
    target = Path(target)
    tmp = target.with_name(f".{target.name}.tmp{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = target.with_name(f".{target.name}.old{os.getpid()}")
    if target.exists():
        os.replace(target, old)
    os.replace(tmp, target)
    shutil.rmtree(old, ignore_errors=True)


# ================================================================================================ trainer
def _policy_kwargs(cfg: dict[str, Any]) -> dict[str, Any]:
    import torch.nn as nn

    acts = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU, "silu": nn.SiLU}
    pk = copy.deepcopy(cfg["policy_kwargs"])
    if "activation_fn" in pk:
        name = pk["activation_fn"]
        if name not in acts:
            raise ValueError(f"policy_kwargs.activation_fn={name!r} is invalid: expected one of {list(acts)}")
        pk["activation_fn"] = acts[name]
    return pk


def _hyperparams(cfg: dict[str, Any]) -> dict[str, Any]:
    from stable_baselines3.common.utils import get_linear_fn

    hp = copy.deepcopy(cfg["hyperparams"])
    for k in ("learning_rate", "clip_range"):
        v = hp.get(k)
        if isinstance(v, str) and v.startswith("linear:"):  # "linear:3e-4": decays to 0
            hp[k] = get_linear_fn(float(v.split(":", 1)[1]), 0.0, 1.0)
    return hp


class Trainer:
    """One run: builds the env stacks and models of a mode, trains, evaluates, checkpoints."""

    def __init__(self, run: dict[str, Any], run_dir: Path, resume: bool = False) -> None:
        import torch
        from stable_baselines3.common.utils import set_random_seed

        self.run, self.cfg, self.run_dir = run, run["learner"], Path(run_dir)
        self.algo, self.mode, self.seed = run["algo"], run["mode"], int(run["seed"])
        self.params = make_params(run["scenario"], **run["env"])
        self.N, self.dim = self.params.n_robots, self.params.dim

        # ---- seeding (CleanRL style): every source of randomness, top to bottom --------------------
        # Python, NumPy and torch global generators; then each model gets seed + i (SB3 seeds its
        # policy and action space), each training env stack seed + 1000 (i + 1) (env b of it draws
        # from that + b), and evaluation always draws from cfg.eval_seed, so runs compare.
        random.seed(self.seed)
        np.random.seed(self.seed)
        torch.manual_seed(self.seed)
        set_random_seed(self.seed)
        torch.set_num_threads(int(self.cfg["torch_threads"]))
        torch.use_deterministic_algorithms(True, warn_only=True)

        from train.sb3_wrappers import make_featurizer

        self.featurizer = make_featurizer(
            self.params,
            float(self.cfg["action_scale"]),
            obs_scale=self.cfg["obs_scale"],
            error_feature=bool(self.cfg["error_feature"]),
            observation=run.get("observation", "output"),
        )
        n_models = self.N if self.mode == "independent" else 1
        self.envs = [self._make_env(i) for i in range(n_models)]
        ckpt = self._latest_checkpoint() if resume else None
        if ckpt is None:
            self.models = [self._make_model(i) for i in range(n_models)]
        else:
            self.models = [self._load_model(i, ckpt) for i in range(n_models)]
        self._eval_refs: list[tuple[float, float]] | None = None
        self.start_wall = time.perf_counter()
        self.wall_offset = float(self._read_state(ckpt).get("wall_time", 0.0)) if ckpt else 0.0
        self.best = float(self._read_state(ckpt).get("best_J_ratio") or np.inf) if ckpt else np.inf
        self.max_wall_time: float | None = None
        self.stopped = False

    # ------------------------------------------------------------------------------ env stacks
    def _make_env(self, index: int, seed_offset: int = 0):
        from stable_baselines3.common.vec_env import VecFrameStack, VecNormalize

        from hmrc_env.sb3_vec import JointVecEnv, SharedVecEnv
        from train.sb3_wrappers import Featurize, RobotVecEnv, ScaleAction, ScaleReward

        cfg, n = self.cfg, int(self.cfg["n_envs"])
        kw = {"observation": self.run.get("observation", "output"), **self.run["env"]}
        if self.mode == "centralised":
            env = JointVecEnv(self.run["scenario"], n, **kw)
            feat = self.featurizer
        elif self.mode == "shared":
            env = SharedVecEnv(self.run["scenario"], n, **kw)
            feat = self.featurizer.with_ids(self.N)
        else:
            env = RobotVecEnv(self.run["scenario"], n, index, **kw)
            feat = self.featurizer
        env = ScaleAction(env, float(cfg["action_scale"]))
        env = ScaleReward(env, float(cfg["reward_scale"]))
        env = Featurize(env, feat)
        if int(cfg["frame_stack"]) > 1:
            env = VecFrameStack(env, int(cfg["frame_stack"]))
        if cfg["norm_obs"] or cfg["norm_reward"]:
            gamma = float(cfg["hyperparams"].get("gamma", 0.99))
            env = VecNormalize(env, norm_obs=bool(cfg["norm_obs"]), norm_reward=bool(cfg["norm_reward"]), gamma=gamma)
        env.seed(self.seed + 1000 * (index + 1) + seed_offset)
        return env

    def _base(self, index: int):
        from stable_baselines3.common.vec_env import VecEnvWrapper

        env = self.envs[index]
        while isinstance(env, VecEnvWrapper):
            env = env.venv
        return env

    def _make_model(self, index: int):
        from stable_baselines3 import A2C, DDPG, PPO, SAC, TD3
        from stable_baselines3.common.noise import NormalActionNoise

        cls = {"ppo": PPO, "sac": SAC, "td3": TD3, "a2c": A2C, "ddpg": DDPG}[self.algo]
        kw: dict[str, Any] = _hyperparams(self.cfg)
        if self.algo in ("td3", "ddpg") and float(self.cfg["action_noise_std"]) > 0:
            d = self.envs[index].action_space.shape[0]
            kw["action_noise"] = NormalActionNoise(np.zeros(d), float(self.cfg["action_noise_std"]) * np.ones(d))
        return cls(
            "MlpPolicy",
            self.envs[index],
            seed=self.seed + index,
            device="cpu",
            verbose=0,
            tensorboard_log=str(self.run_dir / "tb"),
            policy_kwargs=_policy_kwargs(self.cfg),
            **kw,
        )

    def _load_model(self, index: int, ckpt: Path):
        from stable_baselines3 import A2C, DDPG, PPO, SAC, TD3
        from stable_baselines3.common.vec_env import VecNormalize

        cls = {"ppo": PPO, "sac": SAC, "td3": TD3, "a2c": A2C, "ddpg": DDPG}[self.algo]
        vn_path = ckpt / f"vecnormalize_{index}.pkl"
        env = self.envs[index]
        if isinstance(env, VecNormalize) and vn_path.exists():
            env = VecNormalize.load(str(vn_path), env.venv)
        # Fresh (deterministic) env draws after a resume: offset the seed by the steps done.
        steps = int(self._read_state(ckpt)["sb3_timesteps"][index])
        env.seed(self.seed + 1000 * (index + 1) + steps)
        self.envs[index] = env
        m = cls.load(str(ckpt / f"model_{index}.zip"), env=env, device="cpu", tensorboard_log=str(self.run_dir / "tb"))
        rb = ckpt / f"replay_buffer_{index}.pkl"
        if self.algo in OFF_POLICY and rb.exists():
            m.load_replay_buffer(str(rb))
        return m

    # ------------------------------------------------------------------------------ acting
    def controllers(self) -> list[Any]:
        """Frozen acting pipelines of the current models (one, or one per robot)."""
        from train.sb3_wrappers import Controller, frozen_vecnorm

        layout = {"centralised": "joint", "shared": "shared", "independent": "robot"}[self.mode]
        return [
            Controller(
                m,
                self.featurizer,
                layout=layout,
                n_robots=self.N,
                action_scale=float(self.cfg["action_scale"]),
                frame_stack=int(self.cfg["frame_stack"]),
                vecnorm=frozen_vecnorm(self.envs[i]),
            )
            for i, m in enumerate(self.models)
        ]

    def policy(self):
        """``policy(raw_obs, episode_start) -> forces (B, N dim)`` of the whole team."""
        ctrls = self.controllers()
        if self.mode != "independent":
            return ctrls[0]

        class Team:
            def reset(self) -> None:
                for c in ctrls:
                    c.reset()

            def __call__(self, obs: np.ndarray, start: np.ndarray) -> np.ndarray:
                return np.concatenate([c(obs, start) for c in ctrls], axis=1)

        return Team()

    # ------------------------------------------------------------------------------ bookkeeping
    @property
    def env_steps(self) -> int:
        """Simulator steps so far (in ``shared`` mode SB3 counts N sub-env steps per simulator step)."""
        if self.mode == "shared":
            return self.models[0].num_timesteps // self.N
        return int(sum(m.num_timesteps for m in self.models))

    def wall_time(self) -> float:
        return self.wall_offset + time.perf_counter() - self.start_wall

    def evaluate(self) -> dict[str, float]:
        if self._eval_refs is None:
            from hmrc_env.vector import HMRCVectorEnv

            v = HMRCVectorEnv(self.run["scenario"], int(self.cfg["eval_episodes"]), **self.run["env"])
            v.reset(int(self.cfg["eval_seed"]))
            self._eval_refs = [reference(p) for p in v.sim.episode_params]
        pol = self.policy()
        n, seed = int(self.cfg["eval_episodes"]), int(self.cfg["eval_seed"])
        res = evaluate(pol, self.params, n, seed, self._eval_refs, self.run.get("observation", "output"))
        res.update(step=self.env_steps, wall_time=round(self.wall_time(), 3))
        res["sb3_timesteps"] = int(sum(m.num_timesteps for m in self.models))
        path = self.run_dir / "eval.csv"
        new = not path.exists()
        with path.open("a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=EVAL_FIELDS)
            if new:
                w.writeheader()
            w.writerow({k: res[k] for k in EVAL_FIELDS})
        if res["J_ratio"] < self.best:
            self.best = res["J_ratio"]
            self.save(self.run_dir / "best", replay=False)
        return res

    def _read_state(self, ckpt: Path | None) -> dict[str, Any]:
        return json.loads((ckpt / "meta.json").read_text()) if ckpt else {}

    def _latest_checkpoint(self) -> Path | None:
        latest = self.run_dir / "checkpoints" / "latest"
        if latest.exists():
            p = self.run_dir / "checkpoints" / latest.read_text().strip()
            if p.exists():
                return p
        return None

    def meta(self) -> dict[str, Any]:
        return {
            "algo": self.algo,
            "mode": self.mode,
            "scenario": self.run["scenario"],
            "env": self.run["env"],
            "observation": self.run.get("observation", "output"),
            "n_robots": self.N,
            "dim": self.dim,
            "n_obs": self.featurizer.n_raw,
            "action_scale": float(self.cfg["action_scale"]),
            "frame_stack": int(self.cfg["frame_stack"]),
            "featurizer": self.featurizer.to_dict(),
            "env_steps": self.env_steps,
            "sb3_timesteps": [int(m.num_timesteps) for m in self.models],
            "wall_time": round(self.wall_time(), 3),
            "best_J_ratio": None if not np.isfinite(self.best) else self.best,
            "models": [f"model_{i}.zip" for i in range(len(self.models))],
            "vecnormalize": [
                f"vecnormalize_{i}.pkl" if self._vecnorm(i) is not None else None for i in range(len(self.models))
            ],
        }

    def _vecnorm(self, index: int):
        from stable_baselines3.common.vec_env import VecNormalize

        env = self.envs[index]
        return env if isinstance(env, VecNormalize) else None

    def save(self, target: Path, replay: bool = False) -> Path:
        """Write a model directory atomically (a temporary directory, then ``os.replace``)."""
        with atomic_dir(target) as tmp:
            for i, m in enumerate(self.models):
                m.save(str(tmp / f"model_{i}.zip"))
                vn = self._vecnorm(i)
                if vn is not None:
                    vn.save(str(tmp / f"vecnormalize_{i}.pkl"))
                if replay and self.algo in OFF_POLICY and self.cfg["save_replay_buffer"]:
                    m.save_replay_buffer(str(tmp / f"replay_buffer_{i}.pkl"))
            (tmp / "meta.json").write_text(json.dumps(self.meta(), indent=1))
        return target

    def checkpoint(self) -> Path:
        ck = self.run_dir / "checkpoints"
        ck.mkdir(exist_ok=True)
        name = f"step_{self.env_steps:010d}"
        self.save(ck / name, replay=True)
        atomic_write(ck / "latest", name + "\n")
        keep = int(self.cfg["keep_checkpoints"])
        old = sorted(p for p in ck.glob("step_*") if p.is_dir() and p.name != name)
        for p in old[: max(0, len(old) - max(keep - 1, 0))]:
            shutil.rmtree(p, ignore_errors=True)
        return ck / name

    # ------------------------------------------------------------------------------ training
    def learn(self, total_env_steps: int, progress: bool = True, max_wall_time: float | None = None) -> None:
        """Train until ``total_env_steps`` simulator steps (counting those already done) or until the
        run's wall time (including earlier sessions of a resumed run) exceeds ``max_wall_time`` s."""
        self.max_wall_time, self.stopped = max_wall_time, False
        cb = make_callbacks(self, total_env_steps, progress)
        try:
            if self.env_steps == 0:
                res = self.evaluate()
                print(f"[hmrc train] step 0: J/J* = {res['J_ratio']:.4f}", flush=True)
            if self.mode == "independent":
                rounds = max(1, int(self.cfg["rounds"]))
                chunk = total_env_steps / (rounds * self.N)
                for r in range(rounds):
                    for i, m in enumerate(self.models):
                        target = round(chunk * (r + 1))
                        if m.num_timesteps >= target or self.stopped:
                            continue
                        ctrls = self.controllers()
                        self._base(i).set_others([None if j == i else c for j, c in enumerate(ctrls)])
                        m._last_obs = None  # a round starts on fresh episodes (co-players changed)
                        m.learn(
                            target - m.num_timesteps,
                            callback=cb,
                            reset_num_timesteps=False,
                            tb_log_name=f"{self.algo}_robot{i}",
                        )
            else:
                m = self.models[0]
                per = self.N if self.mode == "shared" else 1
                remaining = total_env_steps * per - m.num_timesteps
                if remaining > 0:
                    m.learn(remaining, callback=cb, reset_num_timesteps=False, tb_log_name=self.algo)
        finally:
            for c in cb.callbacks:
                if hasattr(c, "close"):
                    c.close()


# ================================================================================================ callbacks
def make_callbacks(trainer: Trainer, total_env_steps: int, progress: bool):
    """Evaluation against J*, atomic checkpoints and a tqdm bar, all counted in simulator steps
    (one set serves every model of a run, so independent learners share one schedule)."""
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList

    class Every(BaseCallback):
        def __init__(self, freq: int, fn) -> None:
            super().__init__()
            self.freq, self.fn = max(1, int(freq)), fn
            self.next = (trainer.env_steps // self.freq + 1) * self.freq

        def _on_rollout_start(self) -> None:
            # Rollout start follows the previous update: the policy evaluated/saved is post-update.
            if trainer.env_steps >= self.next:
                self.fn(self)
                self.next = (trainer.env_steps // self.freq + 1) * self.freq

        def _on_step(self) -> bool:
            return True

    def do_eval(cb: BaseCallback) -> None:
        res = trainer.evaluate()
        for k in ("J", "J_ratio", "score"):
            cb.logger.record(f"eval/{k}", res[k])
        cb.logger.record("eval/env_steps", res["step"])
        if bar is not None:
            bar.set_postfix(J_ratio=f"{res['J_ratio']:.3f}")

    def do_ckpt(cb: BaseCallback) -> None:
        trainer.checkpoint()

    class Progress(BaseCallback):
        def _on_step(self) -> bool:
            if bar is not None:
                bar.update(min(trainer.env_steps, total_env_steps) - bar.n)
            if trainer.max_wall_time is not None and trainer.wall_time() >= trainer.max_wall_time:
                trainer.stopped = True
                return False  # SB3 ends learn() when a callback returns False
            return True

        def close(self) -> None:
            if bar is not None:
                bar.close()

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=total_env_steps,
            initial=min(trainer.env_steps, total_env_steps),
            unit="step",
            desc=f"{trainer.algo}/{trainer.mode}",
            dynamic_ncols=True,
        )
    return CallbackList(
        [Every(trainer.cfg["eval_freq"], do_eval), Every(trainer.cfg["checkpoint_freq"], do_ckpt), Progress()]
    )


# ================================================================================================ entry points
def _run_dir(out: Path, run: dict[str, Any], name: str | None) -> Path:
    base = name or f"{run['scenario']}_{run['algo']}_{run['mode']}_s{run['seed']}"
    d = out / base
    k = 1
    while d.exists():
        d = out / f"{base}_{k}"
        k += 1
    return d


def train(
    algo: str,
    mode: str,
    scenario: str = "paper",
    timesteps: int | None = 100_000,
    seed: int = 0,
    out: str | Path = "runs",
    *,
    config: str | Path | None = None,
    sets: list[str] | tuple[str, ...] = (),
    env: dict[str, Any] | None = None,
    run_name: str | None = None,
    resume: str | Path | None = None,
    progress: bool = False,
    max_wall_time: float | None = None,
    observation: str = "output",
) -> Path:
    """Train (or resume) one run; returns its directory. Raises KeyboardInterrupt after saving."""
    if resume is not None:
        run_dir = Path(resume)
        run = yaml.safe_load((run_dir / "config.yaml").read_text())
        if timesteps is not None:
            run["timesteps"] = int(timesteps)
        atomic_write(run_dir / "config.yaml", yaml.safe_dump(run, sort_keys=False))
        trainer = Trainer(run, run_dir, resume=True)
        if trainer._latest_checkpoint() is None:
            raise FileNotFoundError(f"--resume {run_dir}: no checkpoint in {run_dir / 'checkpoints'}")
    else:
        mode = MODE_ALIASES.get(mode, mode)
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}: valid modes are {list(MODES)}")
        if scenario not in scenario_names():
            raise ValueError(f"unknown scenario {scenario!r}: valid names are {scenario_names()}")
        learner = load_config(algo, config, sets)
        run = {
            "algo": algo,
            "mode": mode,
            "scenario": scenario,
            "env": dict(env or {}),
            "seed": int(seed),
            "timesteps": int(timesteps),
            "observation": observation,
            "learner": learner,
            "versions": _versions(),
        }
        make_params(scenario, **run["env"])  # validate overrides before creating anything
        run_dir = _run_dir(Path(out), run, run_name)
        run_dir.mkdir(parents=True)
        atomic_write(run_dir / "config.yaml", yaml.safe_dump(run, sort_keys=False))
        trainer = Trainer(run, run_dir)
    try:
        trainer.learn(int(run["timesteps"]), progress=progress, max_wall_time=max_wall_time)
    except KeyboardInterrupt:
        ck = trainer.checkpoint()
        print(f"\n[hmrc train] interrupted at {trainer.env_steps} env steps: checkpoint {ck}", file=sys.stderr)
        raise
    trainer.checkpoint()
    res = trainer.evaluate()
    trainer.save(run_dir / "final")
    print(
        f"[hmrc train] {run_dir}: {trainer.env_steps} env steps in {trainer.wall_time():.1f} s, "
        f"J/J* = {res['J_ratio']:.4f}, score = {res['score']:.4f}",
        flush=True,
    )
    return run_dir


def _versions() -> dict[str, str]:
    import stable_baselines3
    import torch

    import hmrc_env

    return {
        "hmrc": hmrc_env.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": str(torch.__version__),
    }


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="hmrc train",
        description="Train a Stable-Baselines3 baseline on an HMRC scenario; scores J/J* against the exact optimum.",
    )
    ap.add_argument("--algo", choices=ALGOS, help="learning algorithm")
    ap.add_argument("--mode", choices=(*MODES, *MODE_ALIASES), default="centralised", help="multi-robot mode")
    ap.add_argument("--scenario", default="paper", help=f"one of {scenario_names()}")
    ap.add_argument("--timesteps", type=int, default=None, help="total simulator steps (default 100000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs", help="parent directory of run directories")
    ap.add_argument("--run-name", default=None, help="run directory name (default SCENARIO_ALGO_MODE_sSEED)")
    ap.add_argument("--config", default=None, help=f"YAML config (default {DEFAULT_CONFIG.name})")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key")
    ap.add_argument("--env", action="append", default=[], metavar="FIELD=VALUE", help="override an HMRCParams field")
    ap.add_argument(
        "--observation", choices=("output", "state"), default="output", help="what the robots see (state: privileged)"
    )
    ap.add_argument("--resume", default=None, metavar="RUN_DIR", help="continue a run from its latest checkpoint")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument(
        "--max-minutes", type=float, default=None, help="wall-clock budget: stop (and save) after this many minutes"
    )
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    try:
        args = ap.parse_args(argv)
    except SystemExit as e:
        return int(e.code or 0)
    if args.resume is None and args.algo is None:
        ap.print_usage(sys.stderr)
        print(f"hmrc train: --algo is required (one of {list(ALGOS)})", file=sys.stderr)
        return 2
    if args.scenario not in scenario_names():
        print(f"hmrc train: unknown scenario {args.scenario!r}; valid names are {scenario_names()}", file=sys.stderr)
        return 2

    def _term(signum, frame):  # SIGTERM behaves like Ctrl-C: checkpoint, then exit
        raise KeyboardInterrupt

    with contextlib.suppress(ValueError):  # not in the main thread
        signal.signal(signal.SIGTERM, _term)
    try:
        train(
            args.algo,
            args.mode,
            args.scenario,
            args.timesteps if args.timesteps is not None or args.resume else 100_000,
            args.seed,
            args.out,
            config=args.config,
            sets=args.set,
            env=_parse_env_overrides(args.env),
            run_name=args.run_name,
            resume=args.resume,
            progress=not args.no_progress,
            max_wall_time=None if args.max_minutes is None else 60.0 * args.max_minutes,
            observation=args.observation,
        )
    except (ValueError, TypeError, FileNotFoundError) as e:
        print(f"hmrc train: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
