"""``hmrc train``: Stable-Baselines3 baselines (PPO, SAC, TD3, A2C, DDPG) in three modes, scored against J*.

Modes:

* ``centralised``: one policy picks the joint action (``hmrc_env.integrations.sb3.JointVecEnv``).
* ``shared``: one policy acts for each robot, on its own view with its one-hot id (``SharedVecEnv``).
* ``independent``: one model per robot, trained in **alternating best-response rounds**: in each of
  ``rounds`` rounds, robot 0, then robot 1, ... learns for ``timesteps / (rounds N)`` env steps in
  its own single-agent view (``hmrc_env.integrations.sb3.RobotVecEnv``) while the other robots act through
  frozen snapshots of their current models (deterministic actions, their own observation pipeline).

Example::

    hmrc train --algo sac --mode shared --scenario paper --timesteps 200000 --seed 0 --out runs/
    hmrc train --algo td3 --mode independent --hp rounds=4 --hp hyperparams.learning_rate=3e-4
    hmrc train --algo ppo --set n_robots=4 --set horizon=4.0             # env overrides, as in evaluate
    hmrc train --resume runs/paper_sac_shared_s0 --allow-pickle --timesteps 300000   # continue to 300k

Every mode learns in the env's learner units (``normalize=True``, :mod:`hmrc_env.scaling`), with
the config's ``force_scale`` and ``reward_unit``.

Two kinds of override: ``--hp KEY=VALUE`` sets a learner key of ``train/sb3_config.yaml``
(:func:`train.sb3_config.load_config`; YAML values, as in the file), ``--set KEY=VALUE`` an
``HMRCParams`` field of the scenario (Python literals, as in ``hmrc evaluate`` and ``hmrc benchmark``).

Each run directory holds ``config.yaml`` (the resolved configuration), ``tb/`` (TensorBoard),
``eval.csv`` (step, J, J/J*, score, wall time), ``checkpoints/`` (atomic; ``checkpoints/latest``
names the newest, written once it is whole), ``best/`` (the best evaluation) and ``final/`` (the
last model). Every model directory records the SHA-256 of its files in ``manifest.json``. A model
directory (``final/``, ``best/`` or a checkpoint) loads as an agent: ``SB3Agent(path=run_dir)``.

Checkpoints: the first after the first rollout or minute of a session (FIRST_CHECKPOINT_SECONDS),
then every ``checkpoint_freq`` env steps and ``checkpoint_minutes``, and one at the end; the
``keep_checkpoints`` newest that verify are kept, never the one a session resumed from, and
damaged ones are deleted. ``--resume`` takes the newest checkpoint that verifies against its
manifest and loads, whatever ``latest`` says, and says on stderr which one and why; it then cuts
``eval.csv`` back to that step and removes a ``best/`` saved after it (one line says so), so the
run's history is the resumed state's. A full disk ends the run with one line naming the file, the
newest whole checkpoint and the ``--resume`` command. A budget SB3 rounds up to whole rollouts is
announced in one line.

Sizes are checked before anything is built (:func:`check_sizes`): the simulator of every batch the
run uses and the exact optimum's memory; learner keys are checked for type and range
(:func:`train.sb3_config.load_config`, :func:`train.sb3_config.check_hyperparams`). A refused
command leaves no run directory.
Ctrl-C (SIGINT) or SIGTERM saves a checkpoint before exiting (exit code 130, one line on stderr
naming it and the ``--resume`` command); ``--resume`` continues its step count (with
``--allow-pickle``: a checkpoint holds pickles, so resume only runs you trust). A checkpoint being
written when the signal comes is finished first, and a second signal while the last one is written
is ignored, so a signal at any moment leaves whole checkpoints only. Before the models exist the
line says ``no checkpoint yet`` (a resume: the run is unchanged); a SIGTERM while Python is still
importing torch, before any run directory exists, ends the process at once (exit -15, nothing
written). Loading a model as an agent unpickles nothing (:mod:`agents.sb3_agent`).

The pieces: :mod:`train.sb3_config` (the learner configuration), :mod:`train.sb3_trainer` (the
:class:`~train.sb3_trainer.Trainer` and its callbacks), :mod:`agents.sb3_common` (algorithms,
the controller, safe loading) and :mod:`hmrc_env.integrations.sb3` (the VecEnvs); this module is the
entry point.
"""

from __future__ import annotations

import argparse
import contextlib
import re
import signal
import sys
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from hmrc_env.scaling import Scaling
from hmrc_env.scenarios import make_params, scenario_names
from train.common import (
    add_env_overrides,
    atomic_write,
    deferred_signals,
    output_dir,
    plain_name,
    positive,
    positive_int,
    remove_dir,
    versions,
)
from train.sb3_config import (
    ALGOS,
    DEFAULT_CONFIG,
    MODE_ALIASES,
    MODES,
    check_hyperparams,
    check_learner_keys,
    load_config,
)

if TYPE_CHECKING:
    from train.sb3_trainer import Trainer

__all__ = ["ALGOS", "MODES", "Trainer", "build_parser", "check_sizes", "load_config", "main", "train"]


def __getattr__(name: str) -> Any:
    """``Trainer`` on first use: it imports torch and SB3 (seconds), which ``hmrc train --help`` and
    the checks of the command line never need."""
    if name == "Trainer":
        from train.sb3_trainer import Trainer

        globals()["Trainer"] = Trainer  # (a test may replace it: _prepare looks it up here)
        return Trainer
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
    hp: list[str] | tuple[str, ...] = (),
    env: dict[str, Any] | None = None,
    run_name: str | None = None,
    resume: str | Path | None = None,
    allow_pickle: bool = False,
    progress: bool = False,
    max_wall_time: float | None = None,
    observation: str = "output",
) -> Path:
    """Train (or resume) one run; returns its directory. Raises KeyboardInterrupt after saving.

    ``hp``: learner overrides, ``KEY=VALUE`` strings (``--hp``); ``env``: ``HMRCParams`` overrides
    of the scenario (``--set``); ``timesteps``: simulator steps in all (on resume: the new total).
    ``resume`` unpickles the checkpoint, so it needs ``allow_pickle=True``: only for runs you trust.

    On ``KeyboardInterrupt`` (Ctrl-C; SIGTERM in :func:`main`) at any moment, one line on stderr
    says what is saved: once the models exist, a checkpoint of the current state (written with
    further signals ignored) and the ``--resume`` command; before that, that there is no checkpoint
    yet (a new run) or that the run is unchanged (a resume).
    """
    trainer = None
    try:
        new = {"config": config, "hp": hp, "env": env, "run_name": run_name, "observation": observation}
        with warnings.catch_warnings(record=True) as caught:  # one line each, not file:line + source
            warnings.simplefilter("default")
            trainer = _prepare(algo, mode, scenario, timesteps, seed, out, resume, allow_pickle, **new)
        for w in caught:
            print(f"[hmrc train] warning: {' '.join(str(w.message).split())}", file=sys.stderr, flush=True)
        run_dir = trainer.run_dir
        for note in (trainer.resume_note, trainer.history_note):
            if note:
                print(f"[hmrc train] {note}", file=sys.stderr, flush=True)
        total = int(trainer.run["timesteps"])
        R, planned = _rollout_steps(trainer), _planned_steps(trainer, total)
        why = f"SB3 stops only at the end of a rollout ({R} env steps each: {_rollout_text(trainer)})"
        if planned is not None and planned != total:
            print(f"[hmrc train] timesteps={total} rounds up to {planned}: {why}", file=sys.stderr, flush=True)
        trainer.learn(total, progress=progress, max_wall_time=max_wall_time)
        trainer.checkpoint()
        res = trainer.evaluate()
        trainer.save(run_dir / "final")
        if trainer.env_steps > total and not trainer.stopped and trainer.env_steps != planned:
            print(
                f"[hmrc train] trained {trainer.env_steps} env steps for timesteps={total}: {why}",
                file=sys.stderr,
                flush=True,
            )
    except KeyboardInterrupt:
        with deferred_signals(reraise=False):  # stopping already: another Ctrl-C does not cut this short
            if trainer is None:
                what = "before training: no checkpoint yet" if resume is None else f"loading {resume}: it is unchanged"
                print(f"\n[hmrc train] interrupted {what}", file=sys.stderr)
                raise
            ck = trainer.checkpoint()
            print(
                f"\n[hmrc train] interrupted at {trainer.env_steps} env steps: checkpoint {ck}; "
                f"continue with: hmrc train --resume {trainer.run_dir} --allow-pickle",
                file=sys.stderr,
            )
        raise
    except OSError as e:  # a full disk mid-run: say what is whole and how to go on (the CLI prints one line)
        if trainer is None:
            raise
        how = f"after freeing space, continue with: hmrc train --resume {trainer.run_dir} --allow-pickle"
        raise OSError(e.errno, f"{e.strerror or e}; {how}", e.filename) from e
    print(
        f"[hmrc train] {run_dir}: {trainer.env_steps} env steps in {trainer.wall_time():.1f} s, "
        f"J/J* = {res['J_ratio']:.4f}, score = {res['score']:.4f}",
        flush=True,
    )
    return run_dir


def _trainer_class() -> Any:
    return globals().get("Trainer") or __getattr__("Trainer")


def _per_env(trainer: Any) -> tuple[str, int]:
    """What SB3 collects per env between two checks of its budget: ``n_steps`` (on-policy) or
    ``train_freq`` (off-policy; in steps, or None when it counts episodes), with its name."""
    hp = trainer.cfg["hyperparams"]
    if trainer.algo in ("ppo", "a2c"):
        return "n_steps", int(hp.get("n_steps", 2048 if trainer.algo == "ppo" else 5))
    tf = hp.get("train_freq", 1)
    if isinstance(tf, list | tuple):
        return "train_freq", int(tf[0]) if tf[1] == "step" else 0
    return "train_freq", int(tf)


def _rollout_steps(trainer: Any) -> int:
    """Simulator steps of one rollout: ``n_steps`` or ``train_freq`` per env, times ``n_envs`` (in
    shared mode SB3 counts N sub-env steps per simulator step, and its rollout is N times as long)."""
    return max(1, _per_env(trainer)[1] * int(trainer.cfg["n_envs"]))


def _rollout_text(trainer: Any) -> str:
    name, k = _per_env(trainer)
    return f"{name}={k} x n_envs={int(trainer.cfg['n_envs'])}"


def _planned_steps(trainer: Any, total: int) -> int | None:
    """The simulator steps SB3 will have trained when it stops for ``total`` (the budget rounded up to
    whole rollouts from the steps already done), or None where that is not known beforehand
    (independent rounds, episode-counted train_freq)."""
    if trainer.mode == "independent" or _per_env(trainer)[1] < 1:
        return None
    done, R = trainer.env_steps, _rollout_steps(trainer)
    return done if done >= total else done + -(-(total - done) // R) * R


def check_sizes(params: Any, cfg: dict[str, Any], observation: str = "output") -> None:
    """Refuse, before anything is built, sizes the run could not hold within the memory budget: the
    simulator of each batch it runs (``n_envs`` training envs, ``eval_episodes`` evaluation envs) and
    the exact optimum J* its evaluations solve. ``ValueError`` names the sizes and the estimate
    (:mod:`hmrc_env.limits`); nothing here allocates what grows with them."""
    from hmrc_env.limits import check_optimum_memory
    from hmrc_env.sim import Simulator

    check_optimum_memory(params)
    for batch in sorted({int(cfg["n_envs"]), int(cfg["eval_episodes"])}, reverse=True):
        Simulator(params, batch, observation, cost_terms=False)


def _prepare(algo, mode, scenario, timesteps, seed, out, resume, allow_pickle, **new: Any) -> Any:
    """The :class:`Trainer` of :func:`train` (its arguments): a resumed run (its newest checkpoint
    that loads, then its config.yaml rewritten) or a new run directory with its config.yaml. ``new``:
    the keyword arguments of :func:`train` that only a new run reads."""
    if resume is not None:
        run_dir = Path(resume)
        if not run_dir.is_dir() or not (run_dir / "config.yaml").is_file():
            what = "is not a directory" if not run_dir.is_dir() else "has no config.yaml"
            raise ValueError(f"--resume {str(run_dir)!r} {what}: expected a run directory made by hmrc train")
        if not allow_pickle:
            raise ValueError(
                f"--resume {str(run_dir)!r} unpickles the checkpoint (SB3 model, replay buffer, VecNormalize), "
                "which can run any code: add --allow-pickle (allow_pickle=True) if this run directory is yours"
            )
        run = yaml.safe_load((run_dir / "config.yaml").read_text())
        check_learner_keys(run.get("learner") or {}, f"{run_dir / 'config.yaml'}: learner")
        if timesteps is not None:
            if int(timesteps) < 1:
                raise ValueError(f"timesteps={timesteps!r} is invalid: expected an integer >= 1")
            run["timesteps"] = int(timesteps)
        trainer = _trainer_class()(
            run, run_dir, resume=True
        )  # the newest checkpoint that verifies, else FileNotFoundError
        # Only now that a checkpoint has loaded: a failed resume leaves config.yaml as it was.
        atomic_write(run_dir / "config.yaml", yaml.safe_dump(run, sort_keys=False))
        return trainer
    mode = MODE_ALIASES.get(mode, mode)
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}: valid modes are {list(MODES)}")
    if scenario not in scenario_names():
        raise ValueError(f"unknown scenario {scenario!r}: valid names are {scenario_names()}")
    if timesteps is None or int(timesteps) < 1:
        raise ValueError(f"timesteps={timesteps!r} is invalid: expected an integer >= 1")
    if new["run_name"] is not None:
        plain_name(new["run_name"], "run_name")
    if Path(out).exists() and not Path(out).is_dir():
        raise ValueError(f"out={str(out)!r} is a file: expected a directory (or a new name)")
    learner = load_config(algo, new["config"], new["hp"])
    if new["observation"] not in ("output", "state"):
        raise ValueError(f"observation={new['observation']!r} is invalid: expected 'output' or 'state'")
    params = make_params(scenario, **dict(new["env"] or {}))  # validate overrides before creating anything
    check_sizes(params, learner, new["observation"])
    Scaling.of(params, new["observation"], learner["force_scale"], learner["reward_unit"])  # force_scale's count
    check_hyperparams(algo, learner["hyperparams"])  # (imports SB3) names and types of hyperparams.NAME
    run = {
        "algo": algo,
        "mode": mode,
        "scenario": scenario,
        "env": dict(new["env"] or {}),
        "seed": int(seed),
        "timesteps": int(timesteps),
        "observation": new["observation"],
        "learner": learner,
        "versions": versions(("hmrc-bench", "stable-baselines3", "torch", "numpy")),
    }
    trainer_class = _trainer_class()
    run_dir = _run_dir(Path(out), run, new["run_name"])
    run_dir.mkdir(parents=True)
    try:
        atomic_write(run_dir / "config.yaml", yaml.safe_dump(run, sort_keys=False))
        return trainer_class(run, run_dir)
    except BaseException:  # refused (or interrupted) before training: leave no run directory behind
        remove_dir(run_dir)
        raise


def _run_name(text: str) -> str:
    try:
        return plain_name(text, "--run-name")
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def learner_options_help(config: str | Path = DEFAULT_CONFIG) -> str:
    """The ``--hp`` keys and their defaults, read from the config file (so the help cannot go stale):
    the ``common`` keys with their comments, then each algorithm's own keys."""
    text = Path(config).read_text()
    raw = yaml.safe_load(text)
    block = re.search(r"^common:\n((?:[ \t]+.*\n|[ \t]*\n)*)", text, flags=re.M)
    notes = dict(re.findall(r"^  (\w+):[^#\n]*#\s*(.*)$", block.group(1) if block else "", flags=re.M))
    lines = [f"learner options (--hp KEY=VALUE; defaults from {Path(config).name}):", "  common (every algo):"]
    for key, value in (raw.get("common") or {}).items():
        lines.append(f"    {key}={value}".ljust(34) + notes.get(key, ""))
    for algo in ALGOS:
        section = dict(raw.get(algo) or {})
        flat = [f"{k}={v}" for k, v in section.items() if k not in ("hyperparams", "policy_kwargs")]
        for head in ("hyperparams", "policy_kwargs"):
            flat += [f"{head}.{k}={v}" for k, v in (section.get(head) or {}).items()]
        lines.append(f"  {algo}: " + ", ".join(flat))
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="hmrc train",
        description="Train a Stable-Baselines3 baseline on an HMRC scenario; scores J/J* against the exact optimum.",
        epilog=learner_options_help(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--algo", choices=list(ALGOS), help="learning algorithm")
    ap.add_argument("--mode", choices=(*MODES, *MODE_ALIASES), default="centralised", help="multi-robot mode")
    ap.add_argument("--scenario", default="paper", help=f"one of {scenario_names()}")
    ap.add_argument(
        "--timesteps",
        type=positive_int,
        default=None,
        help="total simulator steps (default 100000; on resume the new total)",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=output_dir, default=Path("runs"), help="parent directory of run directories")
    ap.add_argument(
        "--run-name",
        type=_run_name,
        default=None,
        help="run directory name, a plain name inside --out (default SCENARIO_ALGO_MODE_sSEED)",
    )
    ap.add_argument("--config", default=None, help=f"YAML config (default {DEFAULT_CONFIG.name})")
    ap.add_argument(
        "--hp",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="learner override of the config (YAML value): a common key (n_envs, force_scale, frame_stack, "
        "eval_freq, rounds, ...) or hyperparams.NAME / policy_kwargs.NAME (e.g. --hp hyperparams.gamma=0.995); "
        "repeatable",
    )
    add_env_overrides(ap, " of the scenario, as in hmrc evaluate / benchmark", "--set n_robots=4 --set horizon=4.0")
    ap.add_argument(
        "--observation", choices=("output", "state"), default="output", help="what the robots see (state: privileged)"
    )
    ap.add_argument("--resume", default=None, metavar="RUN_DIR", help="continue a run from its latest checkpoint")
    ap.add_argument(
        "--allow-pickle",
        action="store_true",
        help="needed by --resume: a checkpoint is unpickled, which can run any code; only for run directories "
        "you trust (yours)",
    )
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument(
        "--max-minutes",
        type=positive("minutes"),
        default=None,
        help="wall-clock budget: stop (and save) after this many minutes",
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
        print(f"hmrc train: error: --algo is required (one of {list(ALGOS)})", file=sys.stderr)
        return 2
    if args.scenario not in scenario_names():
        print(
            f"hmrc train: error: unknown scenario {args.scenario!r}; valid names are {scenario_names()}",
            file=sys.stderr,
        )
        return 2

    def _term(signum, frame):  # SIGTERM behaves like Ctrl-C: checkpoint, then exit
        raise KeyboardInterrupt

    previous = signal.getsignal(signal.SIGTERM)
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
            hp=args.hp,
            env=dict(args.set),
            run_name=args.run_name,
            resume=args.resume,
            allow_pickle=args.allow_pickle,
            progress=not args.no_progress,
            max_wall_time=None if args.max_minutes is None else 60.0 * args.max_minutes,
            observation=args.observation,
        )
    except KeyboardInterrupt:
        return 130
    finally:  # a caller (a test, a notebook) keeps its own SIGTERM handling
        with contextlib.suppress(ValueError, TypeError):
            signal.signal(signal.SIGTERM, previous)
    return 0


if __name__ == "__main__":  # through the dispatcher: one-line errors, --debug
    from train.cli import main as hmrc

    sys.exit(hmrc(["train", *sys.argv[1:]]))
