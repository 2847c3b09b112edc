"""What a benchmark runs: the presets (``presets.yaml``, package data), the cells and their keys.

A cell is one agent entry on one scenario with one seed, fully resolved (:class:`Cell`). Its key
hashes that configuration and the source code it runs (:func:`code_fingerprint`), so a finished
cell is reused (resumed) only for the same configuration and the same code.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.util
import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

__all__ = [
    "CODE_COMMON",
    "CODE_SB3",
    "DEFAULT_CURVE_POINTS",
    "LEARNERS",
    "PRESETS_FILE",
    "SB3_STEPS_PER_EPISODE",
    "TRAIN_SEED_OFFSET",
    "Cell",
    "code_fingerprint",
    "curve_evaluations",
    "entry_notes",
    "expected_cost",
    "load_presets",
    "plan_cells",
]

PRESETS_FILE = Path(__file__).with_name("presets.yaml")
LEARNERS = ("none", "online", "sb3")
#: Training episodes / SB3 runs of seed s are seeded from TRAIN_SEED_OFFSET + s (evaluation uses s).
TRAIN_SEED_OFFSET = 10_000

#: SB3 training env steps that cost about as much wall time as one evaluation episode (measured on
#: 2 shared cores: ~1 s per 800-step episode, ~3 ms per PPO training step; see expected_cost).
SB3_STEPS_PER_EPISODE = 300

#: Frozen evaluations along a learner's training (its learning curve) when the preset does not say.
DEFAULT_CURVE_POINTS = 10


def entry_notes(path: str | Path | None = None) -> dict[str, str]:
    """Each entry's ``above_zero`` text: why it may score worse than no robot force."""
    entries = load_presets(path)["entries"]
    return {name: str(e["above_zero"]) for name, e in entries.items() if isinstance(e, dict) and e.get("above_zero")}


def load_presets(path: str | Path | None = None) -> dict[str, Any]:
    """The ``entries`` and ``presets`` of a presets YAML (default :data:`PRESETS_FILE`)."""
    raw = yaml.safe_load(Path(path or PRESETS_FILE).read_text())
    if not (isinstance(raw, dict) and isinstance(raw.get("entries"), dict) and isinstance(raw.get("presets"), dict)):
        raise ValueError(f"{path or PRESETS_FILE}: expected a mapping with 'entries' and 'presets'")
    return raw


@dataclass(frozen=True)
class Cell:
    """One independent unit of work: an agent entry on one scenario with one seed, fully resolved.

    An online learner's learning curve evaluates a frozen copy of it every ``eval_every`` training
    episodes (0: never); an SB3 learner's is its trainer's ``eval_freq`` (in ``sb3["hp"]``).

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
    eval_every: int = 0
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


def expected_cost(cell: Cell) -> float:
    """A cell's expected wall time in evaluation-episode units: its evaluation and online-training
    episodes and its learning curve's frozen evaluations, plus its SB3 budget over
    :data:`SB3_STEPS_PER_EPISODE`. Only orders the cells (long ones first) and weighs the progress
    bar, so that its ETA is sensible from the first cell on."""
    sb3 = int((cell.sb3 or {}).get("timesteps", 0)) / SB3_STEPS_PER_EPISODE
    return float(cell.episodes + cell.train_episodes + curve_evaluations(cell) + sb3)


def curve_evaluations(cell: Cell) -> int:
    """The frozen evaluations of a learner's learning curve: online, one episode before training and
    one every ``eval_every`` training episodes before the last (the point after the last is the first
    evaluation episode, not played again); SB3, with ``eval_freq`` in its
    ``hp``, one before, about one per ``eval_freq`` steps and one at the end (each a batch of a few
    episodes, costing about one ParallelEnv episode). 0 without a curve."""
    if cell.learner == "online" and cell.eval_every:
        k, every = cell.train_episodes, cell.eval_every
        return 1 + (k - 1) // every
    hp = dict(h.split("=", 1) for h in (cell.sb3 or {}).get("hp", []) if "=" in h)
    if cell.learner == "sb3" and "eval_freq" in hp:
        return 2 + int(cell.sb3["timesteps"]) // max(1, int(hp["eval_freq"]))
    return 0


def _curve_spacing(budget: int, points: int) -> int:
    """Training between two points of a learning curve of about ``points`` evaluations (0: none)."""
    return 0 if points < 1 else max(1, -(-budget // points))


def _names(items: str | Iterable[str] | None) -> list[str]:
    """``"a,b"`` or ``["a", "b,c"]`` -> ``["a", "b", "c"]``."""
    if items is None:
        return []
    if isinstance(items, str):
        items = [items]
    return [n.strip() for s in items for n in s.split(",") if n.strip()]


#: Source every cell's numbers depend on: the env, the protocol, the optimum (J*, J_zero), the evaluator.
CODE_COMMON = ("hmrc_env", "agents.base", "agents.optimum", "agents.nash", "train.evaluate", "train.stats")
CODE_SB3 = ("agents.sb3_agent", "agents.sb3_common", "train.sb3_config", "train.sb3_trainer", "train.sb3_train")


@functools.cache
def _source_digest(module: str) -> bytes:
    """sha256 of a module's source (every ``.py`` of a package; sb3_config with its sb3_config.yaml)."""
    spec = importlib.util.find_spec(module)
    if spec is None or spec.origin is None:
        raise ValueError(f"cannot fingerprint module {module!r}: not importable")
    origin = Path(spec.origin)
    files = sorted(origin.parent.rglob("*.py")) if spec.submodule_search_locations else [origin]
    if module == "train.sb3_config":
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


def hmrc_version() -> str:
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
    curve_points: int | None = None,
    overrides: dict[str, Any] | None = None,
    preset: str = "short",
    presets_file: str | Path | None = None,
) -> list[Cell]:
    """Every cell of a benchmark: the ``preset``'s values, each replaced by the argument when given.

    ``agents``: entry labels of the presets file or any registry name (``agents.AGENTS``, except
    ``sb3``, which needs a model: use an ``sb3_*`` entry); ``scenarios``: names or ``"all"``;
    ``seeds``: a count n (seeds 0..n-1) or a sequence of seeds; ``sb3_timesteps``: the training
    budget of every SB3 entry (a preset may give ``{entry: steps, default: steps}``); ``curve_points``:
    about how many frozen evaluations each learner's learning curve has along its training (every
    ``ceil(train_episodes / curve_points)`` episodes, or SB3's ``eval_freq = ceil(timesteps /
    curve_points)`` unless the entry's ``hp`` sets it; 0: online learners get none). Every name,
    override and agent argument is checked here, before any work: an invalid one raises
    ``ValueError`` (or ``TypeError``) listing the valid values.
    """
    from agents import AGENTS
    from hmrc_env import make_params, scenario_names
    from hmrc_env.limits import check_optimum_memory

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
    points = pre.get("curve_points", DEFAULT_CURVE_POINTS) if curve_points is None else curve_points
    if isinstance(points, bool) or not isinstance(points, int | np.integer) or points < 0:
        raise ValueError(f"curve_points={points!r} is invalid: expected an integer >= 0")
    if not isinstance(budgets, dict):  # one budget for every SB3 entry, or {entry: steps, default: steps}
        budgets = {"default": budgets}
    if not seed_list or episodes < 1:
        raise ValueError(f"seeds={seeds!r}, episodes={episodes!r}: expected at least one seed and episodes >= 1")
    overrides = dict(overrides or {})
    for s in scen:  # validates override names and values per scenario, and sizes before any work
        check_optimum_memory(make_params(s, **{k: v for k, v in overrides.items() if k != "observation"}))
    version = hmrc_version()
    cells: list[Cell] = []
    for name in dict.fromkeys(agent_names):  # de-duplicated, in order
        e = _resolve_entry(name, entries.get(name) or {"agent": name}, budgets, train_episodes, int(points))
        for sc in scen:
            for k, seed in enumerate(seed_list):
                cells.append(
                    Cell(
                        entry=name,
                        agent=e["agent"],
                        target=e["target"],
                        defaults=dict(e["defaults"]),
                        kwargs=e["kwargs"],
                        learner=e["learner"],
                        scenario=sc,
                        overrides=overrides,
                        seed=int(seed),
                        episodes=episodes,
                        train_episodes=train_episodes if e["learner"] == "online" else 0,
                        train_seed=TRAIN_SEED_OFFSET + int(seed) if e["learner"] != "none" else None,
                        eval_every=_curve_spacing(train_episodes, int(points)) if e["learner"] == "online" else 0,
                        freeze=e["freeze"],
                        sb3=e["sb3"],
                        record=k == 0,
                        version=version,
                        code=e["code"],
                    )
                )
    return cells


def _resolve_entry(
    name: str, spec: dict[str, Any], budgets: dict[str, int], train_episodes: int, curve_points: int
) -> dict[str, Any]:
    """An entry of the presets file, checked and resolved: the registry agent (``agent``,
    ``target``, ``defaults``), its ``kwargs``, ``learner``, ``freeze``, ``sb3`` spec and ``code``."""
    from agents import AGENTS, make_agent

    spec = dict(spec)
    spec.pop("above_zero", None)  # read by the report (entry_notes), not part of the cell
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
        sb3 = _sb3_spec(name, spec, int(budgets.get(name, budgets.get("default", 0))), curve_points)
        spec = {}
    kwargs = dict(spec.pop("kwargs", {}) or {})
    if spec:
        valid = "agent, learner, kwargs, freeze, above_zero"
        raise ValueError(f"entry {name!r}: unknown key(s) {sorted(spec)}: valid keys are {valid}")
    if learner == "online" and train_episodes < 1:
        raise ValueError(f"entry {name!r} learns online: train_episodes must be >= 1, got {train_episodes}")
    if learner != "sb3":
        make_agent(reg, **kwargs)  # a bad argument fails now, not in a worker
    code = code_fingerprint((*CODE_COMMON, target.split(":")[0], *(CODE_SB3 if learner == "sb3" else ())))
    return {
        "agent": reg,
        "target": target,
        "defaults": defaults,
        "kwargs": kwargs,
        "learner": learner,
        "freeze": freeze,
        "sb3": sb3,
        "code": code,
    }


def _sb3_spec(name: str, spec: dict[str, Any], timesteps: int, curve_points: int = 0) -> dict[str, Any]:
    """An SB3 entry's training spec: ``algo``, ``mode``, ``timesteps`` and ``hp``, the learner
    overrides (``hmrc train --hp KEY=VALUE``) of ``train/sb3_config.yaml``, with ``eval_freq`` set
    for ``curve_points`` evaluations along the budget unless ``hp`` sets it."""
    if importlib.util.find_spec("stable_baselines3") is None:
        raise ValueError(
            f"entry {name!r} needs Stable-Baselines3: pip install torch==2.13.0 && pip install -e '.[sb3]' "
            f"(or leave {name} out)"
        )
    from train.sb3_config import ALGOS, MODES, load_config

    algo, mode = spec.pop("algo", "ppo"), spec.pop("mode", "centralised")
    hp = [str(s) for s in spec.pop("hp", []) or []]
    if algo not in ALGOS or mode not in MODES:
        raise ValueError(
            f"entry {name!r}: algo={algo!r}, mode={mode!r}: expected algo in {list(ALGOS)}, mode in {list(MODES)}"
        )
    if timesteps < 1:
        raise ValueError(f"entry {name!r} trains SB3: sb3_timesteps must be >= 1, got {timesteps}")
    if spec:
        valid = "agent, learner, algo, mode, hp"
        raise ValueError(f"entry {name!r}: unknown key(s) {sorted(spec)}: valid keys are {valid}")
    if curve_points > 0 and not any(h.split("=", 1)[0].strip() == "eval_freq" for h in hp):
        hp.append(f"eval_freq={_curve_spacing(timesteps, curve_points)}")
    load_config(algo, None, hp)  # validates the learner overrides
    return {"algo": algo, "mode": mode, "timesteps": int(timesteps), "hp": hp}
