"""Run one cell in a worker: train it if it is a learner, then evaluate it (:func:`run_cell`)."""

from __future__ import annotations

import contextlib
import csv
import datetime
import io
import os
import platform
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from train.benchmark.plan import Cell

__all__ = ["run_cell"]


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
    """Train the cell's SB3 model; returns its run directory, learning curve and env steps trained.

    Under ``models_dir`` it trains in ``.tmp-<key>-<pid>`` and renames that to ``<key>`` only once
    training and the final save succeeded, so a crashed attempt never leaves a half folder under the
    real name. A cell runs in one worker at a time (the benchmark locks its ``--out``), so any other
    ``.tmp-<key>-*`` is a dead attempt's and is removed first.
    """
    from train.sb3_train import train

    sb3 = cell.sb3 or {}
    if models_dir:
        final = Path(models_dir) / cell.key
        final.parent.mkdir(parents=True, exist_ok=True)
        for old in final.parent.glob(f".tmp-{cell.key}-*"):
            shutil.rmtree(old, ignore_errors=True)
        parent = final.parent / f".tmp-{cell.key}-{os.getpid()}"
        parent.mkdir()
    else:
        final = parent = Path(tempfile.mkdtemp(prefix="hmrc_sb3_"))
    env = {k: v for k, v in cell.overrides.items() if k != "observation"}
    log = io.StringIO()
    try:
        with contextlib.redirect_stdout(log):  # keep the driver's output for the tables
            run_dir = train(
                sb3["algo"],
                sb3["mode"],
                cell.scenario,
                int(sb3["timesteps"]),
                int(cell.train_seed or 0),
                parent,
                hp=list(sb3.get("hp", [])),
                env=env,
                run_name="run",
                progress=False,
            )
        (parent / "train.log").write_text(log.getvalue())
        with (Path(run_dir) / "eval.csv").open() as f:
            rows = list(csv.DictReader(f))
    except BaseException:
        shutil.rmtree(parent, ignore_errors=True)
        raise
    if parent != final:
        shutil.rmtree(final, ignore_errors=True)  # an earlier run of this cell whose result was not kept
        os.replace(parent, final)
    curve = [{"env_steps": int(r["step"]), "J_ratio": float(r["J_ratio"]), "score": float(r["score"])} for r in rows]
    return final / Path(run_dir).name, curve, curve[-1]["env_steps"] if curve else int(sb3["timesteps"])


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
