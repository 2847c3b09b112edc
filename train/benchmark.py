"""``hmrc benchmark``: every agent on every scenario, scored against the exact optimum; the results table.

Usage::

    hmrc benchmark                                   # the short preset: < 5 min on 2 cores
    hmrc benchmark --full                            # the published table (hours; see --executor ray)
    hmrc benchmark --agents optimum,adp --scenarios paper,noisy --seeds 5 --out results/mine
    hmrc benchmark --full --executor ray --address ray://head:10001
    hmrc benchmark --list                            # entries, scenarios and presets

The benchmark is a grid of independent **cells**, one per (agent entry, scenario, seed). A cell is
a fully resolved configuration (:class:`Cell`); its key is a hash of that configuration and of the
source code it runs (so an edited agent or env is never served from an old result). A cell runs in
a worker (a local process pool by default, or a Ray task) and does:

1. *training*, for learners: an online learner (ADP) runs ``train_episodes`` episodes through the
   evaluator (:func:`train.evaluate.evaluate`, the agent kept across episodes: its learning curve);
   an SB3 entry trains a model with :func:`train.sb3_train.train` for ``sb3_timesteps`` env steps
   (its ``eval.csv`` is the learning curve). Training episodes are seeded from
   ``TRAIN_SEED_OFFSET + seed``, so they never replay the evaluation episodes.
2. *evaluation*: :func:`train.evaluate.evaluate` on run seed ``seed`` for ``episodes`` episodes
   (a learner with learning frozen), which gives per-episode J, J*, J/J*, score, peak forces,
   env steps and wall time.

The driver writes each finished cell at once and atomically (``cells/<...>__<key>.json``, tmp file +
``os.replace``), so an interrupted benchmark resumes where it stopped: a cell whose file exists is
not run again (``--fresh`` starts over). Then it writes, into ``--out`` (default ``results/``)::

    episodes.csv         every episode (training and evaluation rows), labelled by cell
    learning_curves.csv  J/J* against training env steps, every learner cell
    summary.csv          one row per scenario x agent (the numbers behind the tables)
    tables/<scenario>.md the Markdown table of one scenario
    README_table.md      all tables, under a header line: exact command, date, machine
    plots/learning_<scenario>.png, plots/trajectory_<scenario>.png   (matplotlib, Agg)
    config.yaml          the resolved configuration: options, entries and every cell with its key
    versions.json        package versions (importlib.metadata), Python, platform, CPU count
    benchmark.log        one line per cell execution (ran / failed / interrupted)
    models/<key>/        the SB3 run directories (on the node that ran the cell)

Table columns, per scenario and agent: ``J/J*`` is the mean over every evaluation episode of every
seed; ``score`` is the mean with its 95% Student-t interval over seeds (each seed's mean over its
episodes: seeds are the independent replications; no interval with one seed); ``train steps`` and
``wall [s]`` are means per cell (a cell's wall time covers training and evaluation, J* included).
Everything but the wall time is deterministic: seeds are fixed per cell.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import datetime
import functools
import hashlib
import importlib.util
import io
import json
import math
import os
import platform
import shlex
import shutil
import signal
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from train.common import atomic_write, jsonable, parse_key_value, write_csv

__all__ = [
    "EXECUTORS",
    "PRESETS_FILE",
    "BenchmarkRun",
    "Cell",
    "build_parser",
    "code_fingerprint",
    "load_presets",
    "main",
    "plan_cells",
    "render_tables",
    "run_benchmark",
    "run_cell",
    "summarise",
    "write_report",
]

PRESETS_FILE = Path(__file__).with_name("benchmark_presets.yaml")
EXECUTORS = ("process", "ray", "serial")
LEARNERS = ("none", "online", "sb3")
#: Training episodes / SB3 runs of seed s are seeded from TRAIN_SEED_OFFSET + s (evaluation uses s).
TRAIN_SEED_OFFSET = 10_000
#: Packages whose versions go into versions.json.
PACKAGES = (
    "hmrc",
    "numpy",
    "scipy",
    "gymnasium",
    "pettingzoo",
    "matplotlib",
    "tqdm",
    "pyyaml",
    "torch",
    "stable-baselines3",
    "ray",
)
_COST = {"none": 1, "online": 10, "sb3": 100}  # rough relative cost: long cells are submitted first


# ================================================================================================ configuration
def load_presets(path: str | Path | None = None) -> dict[str, Any]:
    """The ``entries`` and ``presets`` of a presets YAML (default :data:`PRESETS_FILE`)."""
    raw = yaml.safe_load(Path(path or PRESETS_FILE).read_text())
    if not (isinstance(raw, dict) and isinstance(raw.get("entries"), dict) and isinstance(raw.get("presets"), dict)):
        raise ValueError(f"{path or PRESETS_FILE}: expected a mapping with 'entries' and 'presets'")
    return raw


@dataclass(frozen=True)
class Cell:
    """One independent unit of work: an agent entry on one scenario with one seed, fully resolved.

    ``target`` and ``defaults`` are the registry's (``agents.AGENTS[agent]``), so a worker in a fresh
    process can rebuild an agent registered at run time. ``code`` fingerprints the source the cell's
    numbers depend on (:func:`code_fingerprint`). ``key`` hashes every field, so a finished cell is
    reused only for the same configuration *and* the same code.
    """

    entry: str
    agent: str
    target: str
    defaults: dict[str, Any]
    kwargs: dict[str, Any]
    learner: str
    scenario: str
    overrides: dict[str, Any]
    seed: int
    episodes: int
    train_episodes: int = 0
    train_seed: int | None = None
    freeze: bool = True
    sb3: dict[str, Any] | None = None
    record: bool = False
    version: str = ""
    code: str = ""

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @property
    def key(self) -> str:
        blob = json.dumps(self.to_dict(), sort_keys=True, default=repr)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    @property
    def filename(self) -> str:
        return f"{self.scenario}__{self.entry}__s{self.seed}__{self.key}"

    def label(self) -> str:
        return f"{self.entry} @ {self.scenario} s{self.seed}"


def _names(items: str | Iterable[str] | None) -> list[str]:
    """``"a,b"`` or ``["a", "b,c"]`` -> ``["a", "b", "c"]``."""
    if items is None:
        return []
    if isinstance(items, str):
        items = [items]
    return [n.strip() for s in items for n in s.split(",") if n.strip()]


#: Source every cell's numbers depend on: the env, the protocol, the optimum (J*, J_zero), the evaluator.
CODE_COMMON = ("hmrc_env", "agents.base", "agents.optimum", "agents.nash", "train.evaluate")
CODE_SB3 = ("agents.sb3_agent", "train.sb3_train", "train.sb3_wrappers")


@functools.cache
def _source_digest(module: str) -> bytes:
    """sha256 of a module's source (every ``.py`` of a package; sb3_train with its sb3_config.yaml)."""
    spec = importlib.util.find_spec(module)
    if spec is None or spec.origin is None:
        raise ValueError(f"cannot fingerprint module {module!r}: not importable")
    origin = Path(spec.origin)
    files = sorted(origin.parent.rglob("*.py")) if spec.submodule_search_locations else [origin]
    if module == "train.sb3_train":
        files.append(origin.with_name("sb3_config.yaml"))
    h = hashlib.sha256()
    for f in files:
        if f.exists():
            h.update(f.name.encode() + b"\0" + f.read_bytes())
    return h.digest()


def code_fingerprint(modules: Iterable[str]) -> str:
    """A short hash of the source of ``modules`` (sorted, de-duplicated)."""
    h = hashlib.sha256()
    for m in sorted(set(modules)):
        h.update(m.encode() + _source_digest(m))
    return h.hexdigest()[:12]


def _version() -> str:
    import hmrc_env

    return str(hmrc_env.__version__)


def plan_cells(
    agents: str | Sequence[str] | None = None,
    scenarios: str | Sequence[str] | None = None,
    seeds: int | Sequence[int] | None = None,
    episodes: int | None = None,
    *,
    train_episodes: int | None = None,
    sb3_timesteps: int | dict[str, int] | None = None,
    overrides: dict[str, Any] | None = None,
    preset: str = "short",
    presets_file: str | Path | None = None,
) -> list[Cell]:
    """Every cell of a benchmark: the ``preset``'s values, each replaced by the argument when given.

    ``agents``: entry labels of the presets file or any registry name (``agents.AGENTS``, except
    ``sb3``, which needs a model: use an ``sb3_*`` entry); ``scenarios``: names or ``"all"``;
    ``seeds``: a count n (seeds 0..n-1) or a sequence of seeds; ``sb3_timesteps``: the training
    budget of every SB3 entry (a preset may give ``{entry: steps, default: steps}``). Every name,
    override and agent argument is checked here, before any work: an invalid one raises
    ``ValueError`` (or ``TypeError``) listing the valid values.
    """
    from agents import AGENTS, make_agent
    from hmrc_env import make_params, scenario_names

    raw = load_presets(presets_file)
    if preset not in raw["presets"]:
        raise ValueError(f"unknown preset {preset!r}: valid presets are {sorted(raw['presets'])}")
    pre, entries = raw["presets"][preset], raw["entries"]
    valid_agents = sorted(set(entries) | (set(AGENTS) - {"sb3"}))
    agent_names = _names(agents) or _names(pre["agents"])
    bad = [a for a in agent_names if a not in valid_agents]
    if bad:
        raise ValueError(f"unknown agent(s) {bad}: valid names are {valid_agents}")
    scen = _names(scenarios) or _names(pre["scenarios"])
    scen = scenario_names() if scen == ["all"] else scen
    bad = [s for s in scen if s not in scenario_names()]
    if bad:
        raise ValueError(f"unknown scenario(s) {bad}: valid names are {scenario_names()} (or 'all')")
    seeds = pre["seeds"] if seeds is None else seeds
    seed_list = list(range(int(seeds))) if isinstance(seeds, int | np.integer) else [int(s) for s in seeds]
    episodes = int(pre["episodes"] if episodes is None else episodes)
    train_episodes = int(pre.get("train_episodes", 0) if train_episodes is None else train_episodes)
    budgets = pre.get("sb3_timesteps", 0) if sb3_timesteps is None else sb3_timesteps
    if not isinstance(budgets, dict):  # one budget for every SB3 entry, or {entry: steps, default: steps}
        budgets = {"default": budgets}
    if not seed_list or episodes < 1:
        raise ValueError(f"seeds={seeds!r}, episodes={episodes!r}: expected at least one seed and episodes >= 1")
    overrides = dict(overrides or {})
    for s in scen:  # validates override names and values per scenario
        make_params(s, **{k: v for k, v in overrides.items() if k != "observation"})
    version = _version()
    cells: list[Cell] = []
    for name in dict.fromkeys(agent_names):  # de-duplicated, in order
        spec = dict(entries.get(name) or {"agent": name})
        reg = spec.pop("agent", name)
        learner = str(spec.pop("learner", "none"))
        if learner not in LEARNERS:
            raise ValueError(f"entry {name!r}: learner={learner!r} is invalid: expected one of {LEARNERS}")
        if reg not in AGENTS:
            raise ValueError(f"entry {name!r} names agent {reg!r}: valid registry names are {sorted(AGENTS)}")
        target, defaults = AGENTS[reg]
        freeze = bool(spec.pop("freeze", True))
        sb3 = None
        if learner == "sb3":
            sb3 = _sb3_spec(name, spec, int(budgets.get(name, budgets.get("default", 0))))
            spec = {}
        kwargs = dict(spec.pop("kwargs", {}) or {})
        if spec:
            valid = "agent, learner, kwargs, freeze"
            raise ValueError(f"entry {name!r}: unknown key(s) {sorted(spec)}: valid keys are {valid}")
        if learner == "online" and train_episodes < 1:
            raise ValueError(f"entry {name!r} learns online: train_episodes must be >= 1, got {train_episodes}")
        if learner != "sb3":
            make_agent(reg, **kwargs)  # a bad argument fails now, not in a worker
        code = code_fingerprint((*CODE_COMMON, target.split(":")[0], *(CODE_SB3 if learner == "sb3" else ())))
        for sc in scen:
            for k, seed in enumerate(seed_list):
                cells.append(
                    Cell(
                        entry=name,
                        agent=reg,
                        target=target,
                        defaults=dict(defaults),
                        kwargs=kwargs,
                        learner=learner,
                        scenario=sc,
                        overrides=overrides,
                        seed=int(seed),
                        episodes=episodes,
                        train_episodes=train_episodes if learner == "online" else 0,
                        train_seed=TRAIN_SEED_OFFSET + int(seed) if learner != "none" else None,
                        freeze=freeze,
                        sb3=sb3,
                        record=k == 0,
                        version=version,
                        code=code,
                    )
                )
    return cells


def _sb3_spec(name: str, spec: dict[str, Any], timesteps: int) -> dict[str, Any]:
    from train.sb3_train import ALGOS, MODES, load_config

    if importlib.util.find_spec("stable_baselines3") is None:
        raise ValueError(f"entry {name!r} needs Stable-Baselines3: pip install 'hmrc[sb3]' (or leave {name} out)")
    algo, mode = spec.pop("algo", "ppo"), spec.pop("mode", "centralised")
    sets = [str(s) for s in spec.pop("sets", []) or []]
    if algo not in ALGOS or mode not in MODES:
        raise ValueError(f"entry {name!r}: algo={algo!r}, mode={mode!r}: expected algo in {ALGOS}, mode in {MODES}")
    if timesteps < 1:
        raise ValueError(f"entry {name!r} trains SB3: sb3_timesteps must be >= 1, got {timesteps}")
    if spec:
        valid = "agent, learner, algo, mode, sets"
        raise ValueError(f"entry {name!r}: unknown key(s) {sorted(spec)}: valid keys are {valid}")
    load_config(algo, None, sets)  # validates the --set overrides
    return {"algo": algo, "mode": mode, "timesteps": int(timesteps), "sets": sets}


# ================================================================================================ one cell
def _scalars(d: dict[str, Any]) -> dict[str, Any]:
    """The JSON-friendly scalar entries of a diagnostics dict (plus a small ``divergence`` dict)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, bool | int | float | str) or v is None:
            out[k] = v
        elif isinstance(v, np.integer | np.floating | np.bool_):
            out[k] = v.item()
        elif k == "divergence" and isinstance(v, dict):
            out[k] = {kk: vv for kk, vv in v.items() if isinstance(vv, bool | int | float | str)}
    return out


def _ensure_registered(cell: Cell) -> None:
    """Register the cell's agent in this process if the driver registered it at run time (plugins, tests)."""
    from agents import AGENTS, register_agent

    if AGENTS.get(cell.agent, (None,))[0] != cell.target:
        register_agent(cell.agent, cell.target, **cell.defaults)


def _train_sb3(cell: Cell, models_dir: str | None) -> tuple[Path, list[dict[str, float]], int]:
    """Train the cell's SB3 model; returns its run directory, learning curve and env steps trained."""
    from train.sb3_train import train

    sb3 = cell.sb3 or {}
    parent = Path(models_dir) / cell.key if models_dir else Path(tempfile.mkdtemp(prefix="hmrc_sb3_"))
    shutil.rmtree(parent, ignore_errors=True)  # a previous, interrupted attempt
    parent.mkdir(parents=True)
    env = {k: v for k, v in cell.overrides.items() if k != "observation"}
    log = io.StringIO()
    with contextlib.redirect_stdout(log):  # keep the driver's output for the tables
        run_dir = train(
            sb3["algo"],
            sb3["mode"],
            cell.scenario,
            int(sb3["timesteps"]),
            int(cell.train_seed or 0),
            parent,
            sets=list(sb3.get("sets", [])),
            env=env,
            run_name="run",
            progress=False,
        )
    (parent / "train.log").write_text(log.getvalue())
    with (Path(run_dir) / "eval.csv").open() as f:
        rows = list(csv.DictReader(f))
    curve = [{"env_steps": int(r["step"]), "J_ratio": float(r["J_ratio"]), "score": float(r["score"])} for r in rows]
    return Path(run_dir), curve, curve[-1]["env_steps"] if curve else int(sb3["timesteps"])


def run_cell(cell: Cell | dict[str, Any], models_dir: str | None = None) -> dict[str, Any]:
    """Run one cell (train if a learner, then evaluate) and return its result (JSON-friendly, plus
    the recorded trajectory as arrays under ``"trajectory"`` when ``cell.record``).

    This is what a worker process or Ray task executes; it writes nothing but SB3 run directories
    (under ``models_dir/<key>`` when given).
    """
    from agents import make_agent
    from train.evaluate import evaluate

    c = cell if isinstance(cell, Cell) else Cell(**cell)
    _ensure_registered(c)
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    curve: list[dict[str, float]] = []
    train_steps, diagnostics = 0, {}
    agent: Any = None
    if c.learner == "online":
        agent = make_agent(c.agent, **c.kwargs)
        tr = evaluate(agent, c.scenario, [int(c.train_seed or 0)], c.train_episodes, c.overrides, plot=False)
        rows += [{**r, "phase": "train"} for r in tr.episodes]
        curve = [{"env_steps": r["total_env_steps"], "J_ratio": r["J_ratio"], "score": r["score"]} for r in tr.episodes]
        train_steps = int(tr.summary["total_env_steps"])
        if c.freeze and hasattr(agent, "learning"):
            agent.learning = False
    elif c.learner == "sb3":
        run_dir, curve, train_steps = _train_sb3(c, models_dir)
        agent = make_agent(c.agent, path=run_dir)  # loads the model into memory
        if not models_dir:
            shutil.rmtree(run_dir.parent, ignore_errors=True)
    t_train = time.perf_counter() - t0
    spec = agent if agent is not None else c.agent
    ev = evaluate(
        spec,
        c.scenario,
        [c.seed],
        c.episodes,
        c.overrides,
        agent_kwargs=None if agent is not None else c.kwargs,
        plot=c.record,
    )
    rows += [{**r, "phase": "eval"} for r in ev.episodes]
    if agent is not None:
        diagnostics = _scalars(agent.diagnostics())
    for r in rows:
        r["agent"], r["registry"] = c.entry, c.agent
    return {
        "key": c.key,
        "cell": c.to_dict(),
        "rows": rows,
        "learning_curve": curve,
        "train_env_steps": int(train_steps),
        "train_wall_time": t_train,
        "wall_time": time.perf_counter() - t0,
        "diagnostics": diagnostics,
        "host": platform.node(),
        "pid": os.getpid(),
        "finished": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "trajectory": ev.trajectory,
    }


# ================================================================================================ cell files
def _save_result(cells_dir: Path, cell: Cell, result: dict[str, Any]) -> Path:
    """The trajectory (``.npz``) first, then the JSON, whose existence marks the cell as done."""
    result = dict(result)
    traj = result.pop("trajectory", None)
    if traj is not None:
        buf = io.BytesIO()
        np.savez_compressed(buf, **{k: np.asarray(v) for k, v in traj.items()})
        atomic_write(cells_dir / f"{cell.filename}.npz", buf.getvalue())
    path = cells_dir / f"{cell.filename}.json"
    atomic_write(path, (json.dumps(result, indent=1, default=_json_default) + "\n").encode())
    return path


def _json_default(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    return repr(x)


def load_result(cells_dir: Path, cell: Cell) -> dict[str, Any] | None:
    """A finished cell's result (with ``trajectory`` if recorded), or None if it has not run."""
    path = cells_dir / f"{cell.filename}.json"
    if not path.exists():
        return None
    res = json.loads(path.read_text())
    npz = cells_dir / f"{cell.filename}.npz"
    if npz.exists():
        with np.load(npz) as z:
            res["trajectory"] = {k: z[k] for k in z.files}
    return res


# ================================================================================================ executors
@contextlib.contextmanager
def _single_threaded_env() -> Iterator[None]:
    """Workers inherit one BLAS/OpenMP thread each: W workers on W cores, no oversubscription."""
    names = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    old = {n: os.environ.get(n) for n in names}
    for n in names:
        os.environ.setdefault(n, "1")
    try:
        yield
    finally:
        for n, v in old.items():
            if v is None:
                os.environ.pop(n, None)
            else:
                os.environ[n] = v


OnDone = Callable[[Cell, dict[str, Any] | None, BaseException | None], None]


def _run_serial(cells: list[Cell], models_dir: str, on_done: OnDone, **_: Any) -> None:
    for c in cells:
        try:
            res = run_cell(c, models_dir)
        except Exception as e:
            on_done(c, None, e)
        else:
            on_done(c, res, None)


def _run_process(cells: list[Cell], models_dir: str, on_done: OnDone, workers: int, **_: Any) -> None:
    import multiprocessing

    # spawn: a clean interpreter per worker (no forked threads, locks or torch state)
    ctx = multiprocessing.get_context("spawn")
    ex = ProcessPoolExecutor(max_workers=max(1, min(workers, len(cells))), mp_context=ctx)
    try:
        with _single_threaded_env():  # workers start at submit and inherit the environment
            futures: dict[Future, Cell] = {ex.submit(run_cell, c.to_dict(), models_dir): c for c in cells}
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                err = f.exception()
                if isinstance(err, KeyboardInterrupt):
                    raise err
                on_done(futures[f], None if err else f.result(), err)
    except BaseException:
        procs = list((getattr(ex, "_processes", None) or {}).values())  # shutdown() forgets them
        ex.shutdown(wait=False, cancel_futures=True)
        for p in procs:  # stop the running cells now rather than wait for them
            p.terminate()
        raise
    ex.shutdown(wait=True)


def _run_ray(cells: list[Cell], models_dir: str, on_done: OnDone, workers: int, address: str | None, **_: Any) -> None:
    if importlib.util.find_spec("ray") is None:
        raise RuntimeError("--executor ray needs Ray: pip install 'hmrc[cluster]'")
    import ray

    started = not ray.is_initialized()
    if started:
        kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address is None:
            kw["num_cpus"] = workers  # a local instance on this machine
        else:  # a cluster: ship this checkout's packages (the nodes need the dependencies only)
            import agents
            import hmrc_env
            import train

            mods = [str(Path(m.__file__).parent) for m in (hmrc_env, agents, train)]
            kw["runtime_env"] = {"py_modules": mods}
        ray.init(address=address, **kw)
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(run_cell)
        refs = {task.remote(c.to_dict(), models_dir): c for c in cells}
        pending = list(refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for r in done:
                    try:
                        res = ray.get(r)
                    except ray.exceptions.RayError as e:  # the task raised, or its worker died
                        on_done(refs[r], None, e)
                    else:
                        on_done(refs[r], res, None)
        except BaseException:
            for r in pending:
                ray.cancel(r, force=True)
            raise
    finally:
        if started:
            ray.shutdown()


_EXECUTORS = {"serial": _run_serial, "process": _run_process, "ray": _run_ray}


# ================================================================================================ the run
@dataclass
class BenchmarkRun:
    """What :func:`run_benchmark` did: cell keys run now, skipped (already done) and failed."""

    out: Path
    cells: list[Cell]
    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    interrupted: bool = False
    wall_time: float = 0.0


def _log(out: Path, text: str) -> None:
    stamp = datetime.datetime.now().isoformat(timespec="seconds")
    with (out / "benchmark.log").open("a") as f:
        f.write(f"{stamp} {text}\n")


def run_benchmark(
    cells: Sequence[Cell],
    out: str | Path = "results",
    *,
    executor: str = "process",
    workers: int | None = None,
    address: str | None = None,
    resume: bool = True,
    progress: bool = False,
) -> BenchmarkRun:
    """Run every cell not yet done in ``out/cells`` (all of them with ``resume=False``, which
    first deletes ``out/cells`` and ``out/models``) and save each result as it finishes.

    ``executor``: ``"process"`` (a local ``ProcessPoolExecutor`` of ``workers`` processes, default
    ``os.cpu_count()``), ``"ray"`` (Ray tasks: on the cluster at ``address``, or on a local Ray
    instance of ``workers`` CPUs started here when ``address`` is None and Ray is not initialised)
    or ``"serial"`` (this process, in order; for debugging). A failing cell is recorded and the
    others go on; Ctrl-C (KeyboardInterrupt) stops the run, keeping every finished cell. The
    process pool spawns its workers, so a calling script needs the ``if __name__ == "__main__":``
    guard (and cannot be read from stdin).
    """
    from tqdm.auto import tqdm

    if executor not in EXECUTORS:
        raise ValueError(f"executor={executor!r} is invalid: expected one of {EXECUTORS}")
    out = Path(out)
    cells_dir, models_dir = out / "cells", out / "models"
    if not resume:
        shutil.rmtree(cells_dir, ignore_errors=True)
        shutil.rmtree(models_dir, ignore_errors=True)
    cells_dir.mkdir(parents=True, exist_ok=True)
    cells = list(cells)
    run = BenchmarkRun(out, cells)
    todo = []
    for c in cells:
        if (cells_dir / f"{c.filename}.json").exists():
            run.skipped.append(c.key)
        else:
            todo.append(c)
    todo.sort(key=lambda c: -_COST[c.learner])  # stable: plan order within a cost class
    if run.skipped:
        _log(out, f"resume: {len(run.skipped)} cell(s) already done, {len(todo)} to run")
    t0 = time.perf_counter()
    bar = tqdm(total=len(todo), desc="hmrc benchmark", unit="cell", disable=not progress)

    def on_done(cell: Cell, result: dict[str, Any] | None, err: BaseException | None) -> None:
        if err is not None:
            run.failed[cell.key] = f"{type(err).__name__}: {err}"
            _log(out, f"FAILED {cell.key} {cell.label()}: {type(err).__name__}: {err}")
            bar.write(f"[hmrc benchmark] cell {cell.label()} failed: {type(err).__name__}: {err}", file=sys.stderr)
        else:
            _save_result(cells_dir, cell, result)
            run.ran.append(cell.key)
            _log(out, f"ran {cell.key} {cell.label()} {result['wall_time']:.2f}s on {result['host']}:{result['pid']}")
        bar.update()

    try:
        if todo:
            workers = int(workers or os.cpu_count() or 1)
            _EXECUTORS[executor](todo, str(models_dir.resolve()), on_done, workers=workers, address=address)
    except KeyboardInterrupt:
        run.interrupted = True
        _log(out, f"interrupted: {len(run.ran)} cell(s) finished in this session, {len(todo) - len(run.ran)} left")
    finally:
        bar.close()
        run.wall_time = time.perf_counter() - t0
    return run


# ================================================================================================ tables
def summarise(cells: Sequence[Cell], results: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """One dict per (scenario, entry), in plan order: the numbers of the tables (see the module
    docstring). ``results`` maps cell keys to results; missing cells are counted, not guessed."""
    from train.evaluate import mean_ci

    groups: dict[tuple[str, str], list[Cell]] = {}
    for c in cells:
        groups.setdefault((c.scenario, c.entry), []).append(c)
    out = []
    for (sc, entry), cs in groups.items():
        done = [results[c.key] for c in cs if c.key in results]
        evals = [[r for r in res["rows"] if r["phase"] == "eval"] for res in done]
        ratios = [r["J_ratio"] for rows in evals for r in rows]
        seed_scores = [float(np.mean([r["score"] for r in rows])) for rows in evals if rows]
        s_mean, s_lo, s_hi = mean_ci(seed_scores)
        j_mean = mean_ci(ratios)[0]
        c0 = cs[0]
        out.append(
            {
                "scenario": sc,
                "agent": entry,
                "learner": c0.learner,
                "seeds": len(done),
                "missing": len(cs) - len(done),
                "episodes": len(ratios),
                "J_ratio_mean": j_mean,
                "score_mean": s_mean,
                "score_ci_low": s_lo,
                "score_ci_high": s_hi,
                "train_env_steps": float(np.mean([d["train_env_steps"] for d in done])) if done else math.nan,
                "wall_time": float(np.mean([d["wall_time"] for d in done])) if done else math.nan,
                "train_wall_time": float(np.mean([d["train_wall_time"] for d in done])) if done else math.nan,
                "diverged": sum(bool(d.get("diagnostics", {}).get("diverged")) for d in done),
            }
        )
    return out


def _num(x: float, digits: int) -> str:
    if x is None or not math.isfinite(x):
        return "—"
    return f"{x:.{digits}f}" if abs(x) < 1e4 else f"{x:.3g}"


def _budget(c: Cell) -> str:
    if c.learner == "online":
        frozen = "then evaluated frozen" if c.freeze else "learning on during evaluation"
        return f"{c.train_episodes} online-learning episodes, {frozen}"
    if c.learner == "sb3" and c.sb3:
        return f"{c.sb3['algo'].upper()} ({c.sb3['mode']}), a budget of {c.sb3['timesteps']:,} env steps"
    return ""


def render_tables(
    cells: Sequence[Cell], results: dict[str, dict[str, Any]], *, wall_time: bool = True
) -> dict[str, str]:
    """The Markdown table of each scenario (``wall_time=False`` leaves out the one column that is
    not deterministic)."""
    rows = summarise(cells, results)
    by_cell = {(c.scenario, c.entry): c for c in cells}
    tables: dict[str, str] = {}
    for sc in dict.fromkeys(r["scenario"] for r in rows):
        sub = [r for r in rows if r["scenario"] == sc]
        c0 = by_cell[(sc, sub[0]["agent"])]
        head = ["agent", "J/J*", "score [95% CI]", "train steps", "seeds x episodes"]
        if wall_time:
            head.insert(4, "wall [s]")
        lines = [f"### {sc}", ""]
        if c0.overrides:
            lines += [f"Overrides: `{json.dumps(c0.overrides, default=repr)}`", ""]
        lines += ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|"]
        notes, budgets = [], []
        for r in sub:
            score = _num(r["score_mean"], 3)
            if math.isfinite(r["score_ci_low"]):
                score += f" [{_num(r['score_ci_low'], 3)}, {_num(r['score_ci_high'], 3)}]"
            steps = f"{int(r['train_env_steps']):,}" if r["learner"] != "none" and r["seeds"] else "—"
            n = r["episodes"] // max(1, r["seeds"])
            cols = [f"`{r['agent']}`", _num(r["J_ratio_mean"], 4), score, steps, f"{r['seeds']} x {n}"]
            if wall_time:
                cols.insert(4, _num(r["wall_time"], 2))
            lines.append("| " + " | ".join(cols) + " |")
            budget = _budget(by_cell[(sc, r["agent"])])
            if budget:
                budgets.append(f"`{r['agent']}` {budget}")
            if r["diverged"]:
                notes.append(f"`{r['agent']}`: learning diverged in {r['diverged']} of {r['seeds']} seeds.")
            if r["missing"]:
                notes.append(f"`{r['agent']}`: {r['missing']} cell(s) missing (failed or not run).")
        if budgets:
            notes.insert(0, "Budgets: " + "; ".join(budgets) + ".")
        if notes:
            lines += [""] + [f"- {n}" for n in notes]
        tables[sc] = "\n".join(lines) + "\n"
    return tables


# ================================================================================================ report
def _versions() -> dict[str, Any]:
    pkgs = {}
    for name in PACKAGES:
        try:
            pkgs[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pkgs[name] = None
    return {
        "packages": pkgs,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "processor": platform.processor(),
        "cpu_count": os.cpu_count(),
    }


def _machine() -> str:
    return f"{platform.platform()} ({platform.machine()}), {os.cpu_count()} CPUs, Python {platform.python_version()}"


def write_report(
    out: str | Path,
    cells: Sequence[Cell],
    *,
    command: str = "hmrc benchmark",
    options: dict[str, Any] | None = None,
    plots: bool = True,
) -> str:
    """Write the results folder from the finished cells of ``cells`` (see the module docstring);
    returns the text of ``README_table.md``."""
    out = Path(out)
    results = {c.key: r for c in cells if (r := load_result(out / "cells", c)) is not None}
    episodes, curves = [], []
    for c in cells:
        if c.key not in results:
            continue
        res = results[c.key]
        lab = {"cell": c.key, "cell_seed": c.seed}
        episodes += [{**lab, **r} for r in res["rows"]]
        curves += [{**lab, **p} for p in res["learning_curve"]]
    if episodes:
        write_csv(out / "episodes.csv", episodes)
    if curves:
        write_csv(out / "learning_curves.csv", curves)
    summary = summarise(cells, results)
    if summary:
        write_csv(out / "summary.csv", summary)
    tables = render_tables(cells, results)
    (out / "tables").mkdir(exist_ok=True)
    for sc, text in tables.items():
        atomic_write(out / "tables" / f"{sc}.md", text.encode())
    date = datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    header = f"Generated by `{command}` on {date}, machine: {_machine()}, hmrc {_version()}."
    legend = (
        "J/J*: mean cost over the episode optimum (1 is optimal). Score: (J_zero - J)/(J_zero - J*), "
        "mean and 95% t-interval over seeds (1 optimal, 0 no help). Train steps, wall: means per cell."
    )
    readme = "\n".join([header, "", legend, "", *tables.values()])
    atomic_write(out / "README_table.md", readme.encode())
    config = {
        "command": command,
        "options": options or {},
        "resolved": _resolved(cells),
        "cells": [{"key": c.key, **c.to_dict()} for c in cells],
    }
    atomic_write(out / "config.yaml", yaml.safe_dump(jsonable(config), sort_keys=False).encode())
    atomic_write(out / "versions.json", (json.dumps(_versions(), indent=2) + "\n").encode())
    if plots:
        _plot_all(out / "plots", cells, results)
    return readme


def _resolved(cells: Sequence[Cell]) -> dict[str, Any]:
    """The plan in a few lines: what the preset and the options resolved to."""
    if not cells:
        return {}
    return {
        "agents": {c.entry: {"agent": c.agent, "learner": c.learner, "kwargs": c.kwargs, "sb3": c.sb3} for c in cells},
        "scenarios": list(dict.fromkeys(c.scenario for c in cells)),
        "seeds": sorted({c.seed for c in cells}),
        "episodes": cells[0].episodes,
        "train_episodes": max(c.train_episodes for c in cells),
        "train_seed_offset": TRAIN_SEED_OFFSET,
        "overrides": cells[0].overrides,
        "n_cells": len(cells),
    }


def _plot_all(plots: Path, cells: Sequence[Cell], results: dict[str, dict[str, Any]]) -> None:
    plots.mkdir(parents=True, exist_ok=True)
    for sc in dict.fromkeys(c.scenario for c in cells):
        sc_cells = [c for c in cells if c.scenario == sc and c.key in results]
        learners = [c for c in sc_cells if results[c.key]["learning_curve"]]
        if learners:
            _plot_learning(plots / f"learning_{sc}.png", sc, learners, results)
        recorded = [c for c in sc_cells if "trajectory" in results[c.key]]
        if recorded:
            _plot_trajectories(plots / f"trajectory_{sc}.png", sc, recorded, results)


def _figure(rows: int, height: float) -> tuple[Any, tuple[Any, ...]]:
    """A figure of ``rows`` stacked axes on an Agg canvas (no global pyplot state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, height), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 1, sharex=rows > 1, squeeze=False)[:, 0]
    return fig, tuple(axes)


def _plot_learning(path: Path, scenario: str, cells: list[Cell], results: dict[str, dict[str, Any]]) -> None:
    """J/J* against training env steps: one thin line per seed, the mean over seeds bold."""
    fig, (ax,) = _figure(1, 4.5)
    for k, entry in enumerate(dict.fromkeys(c.entry for c in cells)):
        color = f"C{k}"
        curves = [results[c.key]["learning_curve"] for c in cells if c.entry == entry]
        for cv in curves:
            ax.plot([p["env_steps"] for p in cv], [p["J_ratio"] for p in cv], color=color, lw=0.6, alpha=0.4)
        n = min(len(cv) for cv in curves)
        steps = [curves[0][i]["env_steps"] for i in range(n)]
        mean = [float(np.nanmean([cv[i]["J_ratio"] for cv in curves])) for i in range(n)]
        ax.plot(steps, mean, color=color, lw=2, marker="o", ms=3, label=f"{entry} (mean of {len(curves)} seeds)")
    ax.axhline(1.0, color="k", ls=":", lw=1, label="optimum")
    ax.set_yscale("log")
    ax.set_xlabel("training env steps")
    ax.set_ylabel("J / J*")
    ax.set_title(f"Learning curves on {scenario}")
    ax.legend(fontsize="small")
    fig.savefig(path, dpi=100)


def _plot_trajectories(path: Path, scenario: str, cells: list[Cell], results: dict[str, dict[str, Any]]) -> None:
    """Every agent's recorded evaluation episode (the first seed): position with both references,
    the robots' total force, the running cost against J*."""
    fig, (ax_x, ax_f, ax_c) = _figure(3, 9)
    ref = results[cells[0].key]["trajectory"]
    t = ref["t"]
    d = ref["x"].shape[1]
    mag = (lambda v: v[..., 0]) if d == 1 else (lambda v: np.linalg.norm(v, axis=-1))
    ax_x.plot(t, mag(ref["x_d"]), color="k", ls="--", lw=1, label="x_d (human)")
    ax_x.plot(t, mag(ref["x_d1"]), color="k", ls=":", lw=1, label="x_d1 (robots)")
    for k, c in enumerate(cells):
        tr = results[c.key]["trajectory"]
        color = f"C{k % 10}"
        ax_x.plot(tr["t"], mag(tr["x"]), color=color, lw=1.2, label=c.entry)
        ax_f.step(tr["t"][:-1], mag(tr["forces"].sum(axis=1)), where="post", color=color, lw=1)
        ax_c.plot(tr["t"], tr["running_cost"], color=color, lw=1.2)
    ax_c.axhline(float(ref["J_star"]), color="k", ls=":", lw=1, label="J* (optimum)")
    ax_x.set_ylabel("position [m]" if d == 1 else "|position| [m]")
    ax_f.set_ylabel("total robot force [N]" if d == 1 else "|total robot force| [N]")
    ax_c.set_ylabel("running cost")
    ax_c.set_xlabel("time [s]")
    ax_x.legend(fontsize="small", ncol=3)
    ax_c.legend(fontsize="small")
    seed = cells[0].seed
    ax_x.set_title(f"{scenario}: the last evaluation episode of seed {seed}, every agent")
    fig.savefig(path, dpi=100)


# ================================================================================================ CLI
def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="hmrc benchmark",
        description="Benchmark every agent on every scenario against the exact optimum: runs agents x scenarios "
        "x seeds as independent, resumable cells in parallel and writes the results table (Markdown), a CSV of "
        "every episode, learning-curve and trajectory plots, the resolved configuration and package versions.",
        epilog="Unset options come from the preset (short, or --full); see train/benchmark_presets.yaml or --list.",
    )
    ap.add_argument(
        "--agents",
        nargs="+",
        metavar="NAME",
        help="agent entries, space- or comma-separated (entries of the presets file or registry names)",
    )
    ap.add_argument("--scenarios", nargs="+", metavar="NAME", help="scenarios, space- or comma-separated, or 'all'")
    ap.add_argument("--seeds", type=int, metavar="N", help="number of seeds per agent and scenario: S..S+N-1")
    ap.add_argument("--seed-start", type=int, default=0, metavar="S", help="first seed (default 0)")
    ap.add_argument("--episodes", type=int, metavar="E", help="evaluation episodes per cell (seed)")
    ap.add_argument("--train-episodes", type=int, metavar="K", help="online-learning episodes before evaluation (ADP)")
    ap.add_argument("--sb3-timesteps", type=int, metavar="T", help="training env steps of every SB3 cell")
    ap.add_argument(
        "--set",
        type=parse_key_value,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="env override for every scenario (any HMRCParams field, value parsed as a Python literal, e.g. "
        "--set horizon=2.0); repeatable",
    )
    ap.add_argument("--out", type=Path, default=Path("results"), metavar="DIR", help="results folder (default results)")
    ap.add_argument("--workers", type=int, default=None, metavar="W", help="parallel workers (default os.cpu_count())")
    ap.add_argument("--full", action="store_true", help="the published preset: more seeds and episodes, larger budgets")
    ap.add_argument(
        "--config", type=Path, default=None, metavar="YAML", help=f"presets file (default {PRESETS_FILE.name})"
    )
    ap.add_argument(
        "--executor",
        choices=EXECUTORS,
        default="process",
        help="process: local process pool (default); ray: Ray tasks (pip install 'hmrc[cluster]'); serial: this "
        "process, in order (debugging)",
    )
    ap.add_argument(
        "--address",
        default=None,
        metavar="ADDR",
        help="Ray cluster address for --executor ray (e.g. auto or ray://head:10001); default: start a local Ray",
    )
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument(
        "--resume", dest="resume", action="store_true", default=True, help="skip finished cells (default)"
    )
    mode.add_argument("--fresh", dest="resume", action="store_false", help="delete finished cells and run all again")
    ap.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="tqdm progress bar over cells (default: on when stderr is a terminal)",
    )
    ap.add_argument("--no-plots", action="store_true", help="write no plots")
    ap.add_argument("--list", action="store_true", help="list the entries, scenarios and presets, then exit")
    return ap


def _list(presets_file: Path | None) -> str:
    from agents import AGENTS
    from hmrc_env import SCENARIOS

    raw = load_presets(presets_file)
    lines = ["entries (--agents):"]
    lines += [f"  {k:<16} {json.dumps(v)}" for k, v in raw["entries"].items()]
    extra = sorted(set(AGENTS) - set(raw["entries"]) - {"sb3"})
    if extra:
        lines.append(f"  other registry agents: {', '.join(extra)}")
    lines.append("scenarios (--scenarios):")
    lines += [f"  {k:<16} {s.summary}" for k, s in SCENARIOS.items()]
    lines.append("presets (default short; --full):")
    lines += [f"  {k:<6} {json.dumps(v)}" for k, v in raw["presets"].items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``hmrc benchmark``: plan, run (resuming), write the results folder and print the tables."""
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.list:
        print(_list(args.config))
        return 0
    if args.workers is not None and args.workers < 1:
        ap.error(f"--workers must be >= 1, got {args.workers}")
    if args.seeds is not None and args.seeds < 1:
        ap.error(f"--seeds must be >= 1, got {args.seeds}")
    if args.executor == "ray" and importlib.util.find_spec("ray") is None:
        ap.error("--executor ray needs Ray: pip install 'hmrc[cluster]'")
    if args.address is not None and args.executor != "ray":
        ap.error("--address is for --executor ray")
    preset = "full" if args.full else "short"
    seeds = None if args.seeds is None else list(range(args.seed_start, args.seed_start + args.seeds))
    try:  # every name and value is checked before any work starts
        cells = plan_cells(
            args.agents,
            args.scenarios,
            seeds,
            args.episodes,
            train_episodes=args.train_episodes,
            sb3_timesteps=args.sb3_timesteps,
            overrides=dict(args.set),
            preset=preset,
            presets_file=args.config,
        )
    except (ValueError, TypeError) as e:
        ap.error(str(e))
    command = shlex.join(["hmrc", "benchmark", *argv])
    progress = sys.stderr.isatty() if args.progress is None else args.progress

    def _term(signum: int, frame: Any) -> None:  # SIGTERM stops like Ctrl-C: finished cells are kept
        raise KeyboardInterrupt

    with contextlib.suppress(ValueError):  # not in the main thread
        signal.signal(signal.SIGTERM, _term)
    print(
        f"[hmrc benchmark] {len(cells)} cells ({preset} preset) -> {args.out}, executor {args.executor}",
        file=sys.stderr,
        flush=True,
    )
    run = run_benchmark(
        cells,
        args.out,
        executor=args.executor,
        workers=args.workers,
        address=args.address,
        resume=args.resume,
        progress=progress,
    )
    if run.interrupted:
        print(
            f"[hmrc benchmark] interrupted: {len(run.ran)} cell(s) finished now, {len(run.skipped)} before; "
            f"rerun the same command to resume",
            file=sys.stderr,
        )
        return 130
    options = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
    options["preset"] = preset
    readme = write_report(args.out, cells, command=command, options=options, plots=not args.no_plots)
    print(readme)
    print(
        f"[hmrc benchmark] ran {len(run.ran)}, skipped {len(run.skipped)} (done before), failed {len(run.failed)} "
        f"cell(s) in {run.wall_time:.1f} s; results in {args.out}/ (README_table.md, episodes.csv, plots/)",
        file=sys.stderr,
    )
    for key, err in run.failed.items():
        print(f"[hmrc benchmark] FAILED {key}: {err}", file=sys.stderr)
    return 1 if run.failed else 0


if __name__ == "__main__":
    sys.exit(main())
