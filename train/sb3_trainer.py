"""One ``hmrc train`` run: :class:`Trainer` builds a mode's env stacks and models, trains them,
evaluates against J* and checkpoints; the callbacks (module-level classes) schedule evaluation,
checkpoints and the progress bar in simulator steps. Needs the ``sb3`` extra.

Its ~700 lines are one job, a run's life: most of them make checkpoints and resumes survive
signals, kill -9, damaged files and a full disk (atomic saves, manifests, history rewrites), which
only make sense together with the state they save.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import io
import json
import random
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

from agents.sb3_common import (
    ALGOS,
    CHECKPOINT_NAME,
    LAYOUTS,
    OFF_POLICY,
    AppendTrackingError,
    Controller,
    TrackingError,
    frozen_vecnorm,
    save_obs_norm,
    verify_manifest,
    write_manifest,
)
from hmrc_env.batch import Episodes
from hmrc_env.optimum import reference
from hmrc_env.scaling import Scaling
from hmrc_env.scenarios import make_params
from train.common import atomic_dir, atomic_write, deferred_signals, remove_dir, remove_stale_temps
from train.evaluate import run_batch
from train.sb3_config import hyperparams, policy_kwargs

__all__ = ["EVAL_FIELDS", "EveryCallback", "FirstCheckpointCallback", "ProgressCallback", "Trainer", "make_callbacks"]

#: The columns of a run's ``eval.csv``: ``wall_time`` is the run's wall clock after the evaluation,
#: ``train_wall_time`` before it, less the time of this session's earlier evaluations (learning curves).
EVAL_FIELDS = (
    "step",
    "J",
    "J_ratio",
    "score",
    "wall_time",
    "J_star",
    "J_zero",
    "sb3_timesteps",
    "cpu_time",
    "train_wall_time",
)


class Trainer:
    """One run: builds the env stacks and models of a mode, trains, evaluates, checkpoints."""

    #: Wall time [s] this session has spent in :meth:`evaluate`.
    eval_wall_time: float = 0.0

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

        obs_kind = run.get("observation", "output")
        self.error_feature = None
        if self.cfg["error_feature"]:
            units = Scaling.of(
                self.params, obs_kind, self.cfg["force_scale"], self.cfg["reward_unit"], self.cfg["obs_unit"]
            )
            self.error_feature = TrackingError(self.params, obs_kind, units)
        n_models = self.N if self.mode == "independent" else 1
        self.envs = [self._make_env(i) for i in range(n_models)]
        #: The env's learner units every model acts in (the Controllers convert with them).
        self.scaling = self._base(0).scaling
        #: Checkpoint name -> whether it verified (True), is damaged (False) or predates manifests (None).
        self._verified: dict[str, bool | None] = {}
        #: What the resume chose and why, one line (None for a new run); printed by hmrc train.
        self.resume_note: str | None = None
        ckpt = self._resume(n_models) if resume else None
        if ckpt is None:
            self.models = [self._make_model(i) for i in range(n_models)]
        self.resumed_from = ckpt
        #: The checkpoint this session last wrote or loaded (its name), see :meth:`checkpoint`.
        self._checkpointed: str | None = ckpt.name if ckpt else None
        self._eval_refs: list[tuple[float, float]] | None = None
        self.start_wall, self.start_cpu = time.perf_counter(), time.process_time()
        self.wall_offset = float(self._read_state(ckpt).get("wall_time", 0.0)) if ckpt else 0.0
        self.cpu_offset = float(self._read_state(ckpt).get("cpu_time", 0.0)) if ckpt else 0.0
        self.best = float(self._read_state(ckpt).get("best_J_ratio") or np.inf) if ckpt else np.inf
        self.max_wall_time: float | None = None
        self.stopped = False
        #: One line on what a resume did to eval.csv and best/ (None if nothing), see _rewrite_history.
        self.history_note = self._rewrite_history(ckpt) if ckpt else None

    # ------------------------------------------------------------------------------ env stacks
    def _make_env(self, index: int, seed_offset: int = 0):
        from stable_baselines3.common.vec_env import VecFrameStack, VecNormalize

        from hmrc_env.integrations.sb3 import JointVecEnv, RobotVecEnv, SharedVecEnv

        cfg, n = self.cfg, int(self.cfg["n_envs"])
        kw = {
            "observation": self.run.get("observation", "output"),
            "normalize": True,
            "force_scale": cfg["force_scale"],
            "reward_unit": cfg["reward_unit"],
            "obs_unit": cfg["obs_unit"],
            **self.run["env"],
        }
        if self.mode == "centralised":
            env = JointVecEnv(self.run["scenario"], n, **kw)
        elif self.mode == "shared":
            env = SharedVecEnv(self.run["scenario"], n, **kw)
        else:
            env = RobotVecEnv(self.run["scenario"], n, index, **kw)
        if self.error_feature is not None:
            env = AppendTrackingError(env, self.error_feature)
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
        from stable_baselines3.common.noise import NormalActionNoise

        cls = ALGOS[self.algo]
        kw: dict[str, Any] = hyperparams(self.cfg)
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
            policy_kwargs=policy_kwargs(self.cfg),
            **kw,
        )

    def _load_model(self, index: int, ckpt: Path):
        from stable_baselines3.common.vec_env import VecNormalize

        cls = ALGOS[self.algo]
        vn_path = ckpt / f"vecnormalize_{index}.pkl"
        env = self.envs[index]
        if isinstance(env, VecNormalize) and vn_path.exists():
            env = VecNormalize.load(str(vn_path), env.venv)
        # Fresh (deterministic) env draws after a resume: offset the seed by the steps done.
        steps = int(self._read_state(ckpt)["sb3_timesteps"][index])
        env.seed(self.seed + 1000 * (index + 1) + steps)
        self.envs[index] = env
        if not (ckpt / f"model_{index}.zip").is_file():  # SB3 would look for (and name) model_N.zip.zip
            raise FileNotFoundError(f"{ckpt / f'model_{index}.zip'}: no such file")
        m = cls.load(str(ckpt / f"model_{index}.zip"), env=env, device="cpu", tensorboard_log=str(self.run_dir / "tb"))
        rb = ckpt / f"replay_buffer_{index}.pkl"
        if self.algo in OFF_POLICY and rb.exists():
            m.load_replay_buffer(str(rb))
        elif self.algo in OFF_POLICY and self.cfg["save_replay_buffer"]:
            warnings.warn(f"{ckpt.name} has no {rb.name}: resuming with an empty replay buffer", stacklevel=3)
        return m

    # ------------------------------------------------------------------------------ acting
    def controllers(self) -> list[Any]:
        """Frozen acting pipelines of the current models (one, or one per robot)."""
        return [
            Controller(
                m,
                self.scaling,
                layout=LAYOUTS[self.mode],
                n_robots=self.N,
                robot=i if self.mode == "independent" else None,
                error_feature=self.error_feature,
                frame_stack=int(self.cfg["frame_stack"]),
                vecnorm=frozen_vecnorm(self.envs[i]),
            )
            for i, m in enumerate(self.models)
        ]

    def policy(self):
        """``policy(raw_obs, episode_start) -> forces (B, N dim)`` of the whole team."""
        ctrls = self.controllers()
        return ctrls[0] if self.mode != "independent" else _Team(ctrls)

    # ------------------------------------------------------------------------------ bookkeeping
    @property
    def env_steps(self) -> int:
        """Simulator steps so far (in ``shared`` mode SB3 counts N sub-env steps per simulator step)."""
        if self.mode == "shared":
            return self.models[0].num_timesteps // self.N
        return int(sum(m.num_timesteps for m in self.models))

    def wall_time(self) -> float:
        return self.wall_offset + time.perf_counter() - self.start_wall

    def cpu_time(self) -> float:
        """CPU seconds of this process's training so far (earlier sessions included): unlike the
        wall time, it does not grow when other jobs share the machine."""
        return self.cpu_offset + time.process_time() - self.start_cpu

    def evaluate(self) -> dict[str, float]:
        t0 = time.perf_counter()
        train_wall = self.wall_time() - self.eval_wall_time
        if self._eval_refs is None:  # the evaluation episodes' optima, solved once per run
            n = int(self.cfg["eval_episodes"])
            e = Episodes(n, self.params, optimum_info=False)
            e.seed(int(self.cfg["eval_seed"]))
            e.reset()  # the draws run_batch's episodes make from the same seed
            self._eval_refs = [reference(p) for p in e.sim.episode_params]
        pol = self.policy()
        n, seed = int(self.cfg["eval_episodes"]), int(self.cfg["eval_seed"])
        res = run_batch(pol, self.params, n, seed, self._eval_refs, self.run.get("observation", "output"))
        res.update(step=self.env_steps, wall_time=round(self.wall_time(), 3), cpu_time=round(self.cpu_time(), 3))
        res["sb3_timesteps"] = int(sum(m.num_timesteps for m in self.models))
        res["train_wall_time"] = round(train_wall, 3)
        path = self.run_dir / "eval.csv"
        fields = list(EVAL_FIELDS)
        if path.exists():  # a resumed run keeps the columns its file started with
            with path.open(newline="") as f:
                fields = next(csv.reader(f), None) or fields
        with path.open("a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
            if f.tell() == 0:
                w.writeheader()
            w.writerow({k: res.get(k, "") for k in fields})
        if res["J_ratio"] < self.best:
            self.best = res["J_ratio"]
            self.save(self.run_dir / "best", replay=False)
        self.eval_wall_time += time.perf_counter() - t0
        return res

    def _read_state(self, ckpt: Path | None) -> dict[str, Any]:
        return json.loads((ckpt / "meta.json").read_text()) if ckpt else {}

    def _latest_checkpoint(self) -> Path | None:
        """The checkpoint ``checkpoints/latest`` names, if it is a plain ``step_N`` name that exists.
        Only a hint for people and for the shortcut in :meth:`_checkpoint`: a resume never trusts it."""
        latest = self.run_dir / "checkpoints" / "latest"
        with contextlib.suppress(OSError, UnicodeDecodeError):
            name = latest.read_text().strip()
            if CHECKPOINT_NAME.fullmatch(name) and (self.run_dir / "checkpoints" / name).is_dir():
                return self.run_dir / "checkpoints" / name
        return None

    def _checkpoints(self) -> list[Path]:
        """Every checkpoint directory (``step_N``), newest (largest N) first."""
        ck = self.run_dir / "checkpoints"
        found = [p for p in ck.glob("step_*") if p.is_dir() and CHECKPOINT_NAME.fullmatch(p.name)]
        return sorted(found, key=lambda p: int(p.name[5:]), reverse=True)

    def _verify(self, ckpt: Path) -> bool | None:
        """True if ``ckpt`` matches its manifest, None if it has none (saved before manifests), else
        False; remembered per name (this session's own checkpoints are True when written)."""
        if ckpt.name not in self._verified:
            try:
                self._verified[ckpt.name] = None if verify_manifest(ckpt) else True
            except ValueError:
                self._verified[ckpt.name] = False
        return self._verified[ckpt.name]

    def _resume(self, n_models: int) -> Path:
        """Load the newest checkpoint that verifies (the SHA-256 of every file against its manifest,
        then meta.json, every model and replay buffer load), whatever ``latest`` says: ``latest`` is
        written after a checkpoint, so a full disk or a kill can leave it naming an older one. Warns
        naming each damaged one skipped; :attr:`resume_note` says which one was taken and why.
        Raises FileNotFoundError if none loads."""
        skipped: list[str] = []
        for folder in (self.run_dir, self.run_dir / "checkpoints"):  # a killed save's half-written copies
            if folder.is_dir():
                remove_stale_temps(folder)
        latest = self._latest_checkpoint()
        hint = (self.run_dir / "checkpoints" / "latest").is_file()
        for ckpt in self._checkpoints():
            try:
                verify_manifest(ckpt)  # raises ValueError naming the damaged file
                state = self._read_state(ckpt)
                if len(state["sb3_timesteps"]) != n_models or int(state["env_steps"]) < 0:
                    raise ValueError("meta.json does not match this run")
                self.models = [self._load_model(i, ckpt) for i in range(n_models)]
            except Exception as e:  # a damaged checkpoint fails in many ways (zip, pickle, JSON, torch)
                self._verified[ckpt.name] = False
                skipped.append(f"{ckpt.name} ({type(e).__name__}: {' '.join(str(e).split())[:160]})")
                self.envs = [self._make_env(i) for i in range(n_models)]  # undo a half-done load
                continue
            self._verify(ckpt)
            if skipped:
                warnings.warn(
                    f"{self.run_dir}: resuming from {ckpt.name}; skipped damaged checkpoint(s): {'; '.join(skipped)}",
                    stacklevel=3,
                )
            why = "the newest checkpoint" if not skipped else f"the newest that verifies, after {len(skipped)} damaged"
            if self._verified.get(ckpt.name) is None:
                why += " (saved before checkpoints recorded their SHA-256: loaded, not verified)"
            if latest is None:
                why += "; checkpoints/latest " + ("names no checkpoint that exists" if hint else "is missing")
            elif latest != ckpt:
                why += f"; checkpoints/latest named {latest.name}, which is not it"
            self.resume_note = f"resuming from {ckpt} ({int(state['env_steps'])} env steps): {why}"
            return ckpt
        what = f"none of them loads: {'; '.join(skipped)}" if skipped else "there is none"
        raise FileNotFoundError(f"{self.run_dir / 'checkpoints'}: no checkpoint to resume from ({what})")

    def _rewrite_history(self, ckpt: Path) -> str | None:
        """Make the run's history match the state resumed from ``ckpt`` (step S): rows of ``eval.csv``
        after S belong to models that no longer exist, so they are dropped (the file stays monotone
        in steps), and a ``best/`` saved after S is removed (the best of the kept rows has no model
        left unless it is ``best/`` itself), so the next evaluation writes ``best/`` anew. Returns one
        line saying what changed, or None."""
        S = int(self._read_state(ckpt)["env_steps"])
        notes = []
        path = self.run_dir / "eval.csv"
        if path.is_file():
            with path.open(newline="") as f:
                reader = csv.DictReader(f)
                fields, rows = list(reader.fieldnames or EVAL_FIELDS), list(reader)

            def step(r: dict[str, str]) -> float:
                with contextlib.suppress(TypeError, ValueError):
                    return float(r.get("step") or "nan")
                return float("nan")

            kept = [r for r in rows if step(r) <= S]
            if len(kept) != len(rows):
                buf = io.StringIO()
                w = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore")
                w.writeheader()
                w.writerows(kept)
                atomic_write(path, buf.getvalue())
                notes.append(f"eval.csv truncated to step {S} ({len(rows) - len(kept)} later row(s) dropped)")
        best = self.run_dir / "best"
        if best.is_dir():
            try:
                best_step = int(json.loads((best / "meta.json").read_text())["env_steps"])
            except (OSError, ValueError, KeyError, TypeError):
                best_step = None
            if best_step is None or best_step > S:
                remove_dir(best)
                self.best = np.inf
                what = "of unknown step" if best_step is None else f"from step {best_step}"
                notes.append(f"best/ ({what}) removed: the next evaluation writes it")
        return f"{self.run_dir}: resumed at step {S}: " + "; ".join(notes) if notes else None

    def meta(self) -> dict[str, Any]:
        return {
            "algo": self.algo,
            "mode": self.mode,
            "scenario": self.run["scenario"],
            "env": self.run["env"],
            "observation": self.run.get("observation", "output"),
            "n_robots": self.N,
            "dim": self.dim,
            "n_obs": len(self.scaling.obs),
            # The env's learner units, rebuilt on loading (agents.sb3_agent) and checked against these arrays.
            "scaling": {
                "force_scale": self.cfg["force_scale"],
                "reward_unit": self.cfg["reward_unit"],
                "obs_unit": self.cfg["obs_unit"],
                "force": self.scaling.force.tolist(),
                "obs": self.scaling.obs.astype(float).tolist(),
            },
            "error_feature": self.error_feature is not None,
            "frame_stack": int(self.cfg["frame_stack"]),
            "env_steps": self.env_steps,
            "sb3_timesteps": [int(m.num_timesteps) for m in self.models],
            "wall_time": round(self.wall_time(), 3),
            "cpu_time": round(self.cpu_time(), 3),
            "best_J_ratio": None if not np.isfinite(self.best) else self.best,
            "models": [f"model_{i}.zip" for i in range(len(self.models))],
            "vecnormalize": [
                f"vecnormalize_{i}.pkl" if self._vecnorm(i) is not None else None for i in range(len(self.models))
            ],
            # What agents.sb3_agent needs to load without pickle (agents.sb3_common.load_policy):
            # the policy's architecture in JSON, and the normalisation statistics as .npz.
            "obs_norm": [
                f"vecnormalize_{i}.npz" if self._vecnorm(i) is not None else None for i in range(len(self.models))
            ],
            "policy": {
                "n_obs": [int(m.observation_space.shape[0]) for m in self.models],
                "n_act": [int(m.action_space.shape[0]) for m in self.models],
                "policy_kwargs": self.cfg["policy_kwargs"],
                "use_sde": bool(self.cfg["hyperparams"].get("use_sde", False)),
            },
        }

    def _vecnorm(self, index: int):
        from stable_baselines3.common.vec_env import VecNormalize

        env = self.envs[index]
        return env if isinstance(env, VecNormalize) else None

    def save(self, target: Path, replay: bool = False) -> Path:
        """Write a model directory atomically (a temporary directory, then ``os.replace``), with
        SIGINT/SIGTERM held until it is done: a KeyboardInterrupt inside ``torch.save`` comes out as
        ``RuntimeError: ... unexpected pos`` (its zip writer's ``__exit__`` fails on the half-written
        file), which would end the run with a traceback instead of a checkpoint."""
        with deferred_signals(), atomic_dir(target) as tmp:
            for i, m in enumerate(self.models):
                with _naming(target / f"model_{i}.zip"):
                    m.save(str(tmp / f"model_{i}.zip"))
                vn = self._vecnorm(i)
                if vn is not None:
                    with _naming(target / f"vecnormalize_{i}.pkl"):
                        vn.save(str(tmp / f"vecnormalize_{i}.pkl"))  # for resume (a pickle)
                    with _naming(target / f"vecnormalize_{i}.npz"):
                        save_obs_norm(vn, tmp / f"vecnormalize_{i}.npz")  # for acting (plain arrays)
                if replay and self.algo in OFF_POLICY and self.cfg["save_replay_buffer"]:
                    self._save_replay_buffer(m, tmp / f"replay_buffer_{i}.pkl")
            with _naming(target / "meta.json"):
                (tmp / "meta.json").write_text(json.dumps(self.meta(), indent=1))
            with _naming(target / "manifest.json"):
                write_manifest(tmp)  # last: the SHA-256 of every file, checked before a resume or a load
        return target

    def _save_replay_buffer(self, model: Any, path: Path) -> None:
        """Save the replay buffer; if the disk is full (ENOSPC, or EFBIG past a file-size limit),
        warn and keep the checkpoint without it: a resume then refills the buffer, the run goes on."""
        try:
            model.save_replay_buffer(str(path))
        except OSError as e:
            if e.errno not in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT):
                raise
            with contextlib.suppress(OSError):
                path.unlink()
            warnings.warn(
                f"{path.name} not written ({e.strerror}): the checkpoint keeps the model without its replay "
                "buffer; a resume refills it",
                stacklevel=3,
            )

    def checkpoint(self) -> Path:
        """Save ``checkpoints/step_N`` (N = :attr:`env_steps`), point ``latest`` at it, delete the
        oldest beyond ``keep_checkpoints``. SIGINT/SIGTERM are held until all that is done (then
        raise KeyboardInterrupt as usual), and the copy is filled aside and renamed in
        (:func:`train.common.atomic_dir`): a signal, or a crash, at any moment leaves the previous
        checkpoint or this one, whole."""
        with deferred_signals():
            return self._checkpoint()

    def _checkpoint(self) -> Path:
        ck = self.run_dir / "checkpoints"
        ck.mkdir(exist_ok=True)
        remove_stale_temps(ck)  # left by a checkpoint that was interrupted (never read as one)
        name = f"step_{self.env_steps:010d}"
        if self._checkpointed == name and (ck / name).is_dir() and self._verified.get(name):
            # This session saved (or resumed from) this very state (the models only change with new env
            # steps): writing it again would only open a window, renaming a same-named directory, to lose it.
            return ck / name
        try:
            self.save(ck / name, replay=True)
        except OSError as e:
            whole = [p.name for p in self._checkpoints() if p.name != name and self._verify(p) is not False]
            newest = whole[0] if whole else None
            keep = f"the newest whole checkpoint is {newest}" if newest else "no whole checkpoint exists yet"
            raise OSError(
                e.errno, f"{e.strerror or e}: checkpoint {name} not written; {keep}", e.filename or str(ck / name)
            ) from e
        self._verified[name] = True
        self._checkpointed = name
        # latest is written only now that the checkpoint is whole; a resume does not depend on it.
        atomic_write(ck / "latest", name + "\n")
        self._rotate(ck, name)
        return ck / name

    def _rotate(self, ck: Path, name: str) -> None:
        """Keep the ``keep_checkpoints`` newest checkpoints that verify (``name``, just written, is one);
        never delete ``name`` or the one this session resumed from; delete damaged ones (a resume skips
        them anyway, and they hold disk space a full disk needs)."""
        keep = max(1, int(self.cfg["keep_checkpoints"]))
        protected = {name} | ({self.resumed_from.name} if self.resumed_from is not None else set())
        kept = 1
        for p in self._checkpoints():
            if p.name in protected:
                continue
            if self._verify(p) is not False and kept < keep:
                kept += 1
                continue
            remove_dir(p)  # a kill -9 while deleting leaves a temporary name, never a half checkpoint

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


@contextlib.contextmanager
def _naming(path: Path):
    """Re-raise a failed write (torch and pickle raise OSError without a file name, or RuntimeError for
    torch's zip writer) as an OSError that names ``path``, the file being written."""
    try:
        yield
    except OSError as e:
        if e.filename:
            raise
        raise OSError(e.errno, e.strerror or str(e), str(path)) from e
    except RuntimeError as e:
        if "write" not in str(e).lower():
            raise
        raise OSError(errno.EIO, f"write failed ({' '.join(str(e).split())[:120]})", str(path)) from e


class _Team:
    """Independent learners acting together: each robot's controller gives its own forces."""

    def __init__(self, ctrls: list[Controller]) -> None:
        self.ctrls = ctrls

    def reset(self) -> None:
        for c in self.ctrls:
            c.reset()

    def __call__(self, obs: np.ndarray, start: np.ndarray) -> np.ndarray:
        return np.concatenate([c(obs, start) for c in self.ctrls], axis=1)


# ================================================================================================ callbacks
class EveryCallback(BaseCallback):
    """Call ``fn(self)`` every ``freq`` simulator steps of ``trainer`` (checked at rollout start,
    which follows the previous update: the policy evaluated or saved is the post-update one)."""

    def __init__(self, trainer: Trainer, freq: int, fn: Any) -> None:
        super().__init__()
        self.trainer, self.freq, self.fn = trainer, max(1, int(freq)), fn
        self.next = (trainer.env_steps // self.freq + 1) * self.freq

    def _on_rollout_start(self) -> None:
        if self.trainer.env_steps >= self.next:
            self.fn(self)
            self.next = (self.trainer.env_steps // self.freq + 1) * self.freq

    def _on_step(self) -> bool:
        return True


class TimedCallback(BaseCallback):
    """Call ``fn(self)`` every ``seconds`` of wall time (checked at rollout start, like
    :class:`EveryCallback`; ``seconds <= 0``: never). Checkpoints on time as well as on steps bound
    what a crash (kill -9) loses on a slow machine, whatever ``checkpoint_freq`` is."""

    def __init__(self, seconds: float, fn: Any) -> None:
        super().__init__()
        self.seconds, self.fn = float(seconds), fn
        self.last = time.monotonic()

    def _on_rollout_start(self) -> None:
        if self.seconds > 0 and time.monotonic() - self.last >= self.seconds:
            self.fn(self)
            self.last = time.monotonic()

    def _on_step(self) -> bool:
        return True


#: A session's first checkpoint comes after its first rollout or this many seconds, whichever is first.
FIRST_CHECKPOINT_SECONDS = 60.0


class FirstCheckpointCallback(BaseCallback):
    """Call ``fn(self)`` once, early: after the first rollout (and its update) of this session, or
    ``seconds`` into it (checked every step), whichever comes first. Until then a kill -9 would
    lose the whole session; with it, at most one rollout or ``seconds`` of work."""

    def __init__(self, trainer: Trainer, fn: Any, seconds: float | None = None) -> None:
        super().__init__()
        self.trainer, self.fn = trainer, fn
        self.seconds = FIRST_CHECKPOINT_SECONDS if seconds is None else float(seconds)
        self.start_steps, self.t0, self.done = trainer.env_steps, time.monotonic(), False

    def _fire(self) -> None:
        if not self.done and self.trainer.env_steps > self.start_steps:
            self.done = True
            self.fn(self)

    def _on_rollout_start(self) -> None:
        self._fire()

    def _on_step(self) -> bool:
        if not self.done and time.monotonic() - self.t0 >= self.seconds:
            self._fire()
        return True


class ProgressCallback(BaseCallback):
    """Advance the progress bar (or None) to ``trainer``'s simulator steps; end ``learn()`` once
    the run's wall time reaches ``trainer.max_wall_time``."""

    def __init__(self, trainer: Trainer, total_env_steps: int, bar: Any = None) -> None:
        super().__init__()
        self.trainer, self.total, self.bar = trainer, int(total_env_steps), bar

    def _on_step(self) -> bool:
        tr = self.trainer
        if self.bar is not None:
            self.bar.update(min(tr.env_steps, self.total) - self.bar.n)
        if tr.max_wall_time is not None and tr.wall_time() >= tr.max_wall_time:
            tr.stopped = True
            return False  # SB3 ends learn() when a callback returns False
        return True

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def make_callbacks(trainer: Trainer, total_env_steps: int, progress: bool) -> CallbackList:
    """Evaluation against J*, atomic checkpoints and a tqdm bar, all counted in simulator steps
    (one set serves every model of a run, so independent learners share one schedule)."""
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

    def do_eval(cb: BaseCallback) -> None:
        res = trainer.evaluate()
        for k in ("J", "J_ratio", "score"):
            cb.logger.record(f"eval/{k}", res[k])
        cb.logger.record("eval/env_steps", res["step"])
        if bar is not None:
            bar.set_postfix(J_ratio=f"{res['J_ratio']:.3f}")

    def do_ckpt(cb: BaseCallback) -> None:
        trainer.checkpoint()

    return CallbackList(
        [
            EveryCallback(trainer, trainer.cfg["eval_freq"], do_eval),
            EveryCallback(trainer, trainer.cfg["checkpoint_freq"], do_ckpt),
            FirstCheckpointCallback(trainer, do_ckpt),
            TimedCallback(60.0 * float(trainer.cfg.get("checkpoint_minutes", 0) or 0), do_ckpt),
            ProgressCallback(trainer, total_env_steps, bar),
        ]
    )
