"""Run one cell in a worker: train it if it is a learner, then evaluate it (:func:`run_cell`)."""

from __future__ import annotations

import contextlib
import copy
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

#: The measures a learning-curve point keeps of its episode row.
KEEP = ("J_ratio", "score")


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


def _train_sb3(cell: Cell, models_dir: str | None) -> Path:
    """Train the cell's SB3 model; returns its run directory (its curve: :func:`_sb3_curve`).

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
        if not (Path(run_dir) / "eval.csv").is_file():
            raise FileNotFoundError(f"{run_dir}/eval.csv: the run wrote no evaluation")
    except BaseException:
        shutil.rmtree(parent, ignore_errors=True)
        raise
    if parent != final:
        shutil.rmtree(final, ignore_errors=True)  # an earlier run of this cell whose result was not kept
        os.replace(parent, final)
    return final / Path(run_dir).name


def _prepared(agent: Any, freeze: bool) -> Any:
    """``agent`` made ready for the evaluation the tables report: learning (and probing) off when
    the cell freezes it (``freeze: false`` keeps it learning)."""
    if freeze and hasattr(agent, "learning"):
        agent.learning = False
    return agent


def _train_online(c: Cell, t0: float) -> tuple[Any, list[dict[str, Any]], list[dict[str, Any]], float]:
    """Train the cell's online learner for ``c.train_episodes`` episodes on its training seed; returns
    the agent, the training rows, the learning curve and the wall time spent on the curve.

    The curve has two kinds of point (``phase``): ``"train"``, every training episode as the learner
    played it (learning and probing on), and ``"frozen"``, before training and every ``c.eval_every``
    training episodes (and after the last): one episode on the cell's evaluation seed of a deep copy
    of the agent, prepared as the final evaluation prepares it (:func:`_prepared`). The copy is played
    in its own env, so the agent being trained sees exactly the episodes and random streams it would
    without the curve. The point after the last episode would be the first episode the tables report
    (the same policy on the same seed), so it is not played here: :func:`run_cell` adds it from that
    episode. ``wall_time`` is the training wall clock since ``t0``, the curve's own evaluations excluded.
    """
    from agents import make_agent
    from train.evaluate import evaluate

    agent = make_agent(c.agent, **c.kwargs)
    curve: list[dict[str, Any]] = []
    spent = 0.0  # wall time of the frozen evaluations, not counted as training

    def point(phase: str, steps: int, row: dict[str, Any], wall: float) -> None:
        curve.append({"phase": phase, "env_steps": int(steps), "wall_time": wall, **{k: row[k] for k in KEEP}})

    def frozen(ag: Any, steps: int) -> None:
        nonlocal spent
        t = time.perf_counter()
        ev = evaluate(_prepared(copy.deepcopy(ag), c.freeze), c.scenario, [c.seed], 1, c.overrides, plot=False)
        point("frozen", steps, ev.episodes[0], t - t0 - spent)
        spent += time.perf_counter() - t

    def on_episode(ag: Any, row: dict[str, Any]) -> None:
        point("train", row["total_env_steps"], row, time.perf_counter() - t0 - spent)
        k = row["episode"] + 1
        if c.eval_every and k % c.eval_every == 0 and k < c.train_episodes:
            frozen(ag, row["total_env_steps"])

    if c.eval_every:
        frozen(agent, 0)
    tr = evaluate(
        agent, c.scenario, [int(c.train_seed or 0)], c.train_episodes, c.overrides, plot=False, on_episode=on_episode
    )
    return agent, [{**r, "phase": "train"} for r in tr.episodes], curve, spent


def _sb3_curve(run_dir: Path) -> tuple[list[dict[str, Any]], float]:
    """An SB3 run's learning curve from its ``eval.csv`` (every evaluation of the frozen policy,
    ``phase`` ``"frozen"``, with the training wall clock, evaluations excluded) and the wall time
    its evaluations took."""
    with (Path(run_dir) / "eval.csv").open() as f:
        rows = list(csv.DictReader(f))
    curve = []
    for r in rows:
        p = {"phase": "frozen", "env_steps": int(r["step"]), "J_ratio": float(r["J_ratio"]), "score": float(r["score"])}
        if r.get("train_wall_time"):
            p["wall_time"] = float(r["train_wall_time"])
        curve.append(p)
    last = rows[-1] if rows else {}
    spent = float(last["wall_time"]) - float(last["train_wall_time"]) if last.get("train_wall_time") else 0.0
    return curve, spent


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
    train_steps, diagnostics, curve_time = 0, {}, 0.0
    agent: Any = None
    if c.learner == "online":
        agent, rows, curve, curve_time = _train_online(c, t0)
        train_steps = int(sum(r["env_steps"] for r in rows))
        agent = _prepared(agent, c.freeze)
    elif c.learner == "sb3":
        run_dir = _train_sb3(c, models_dir)
        curve, curve_time = _sb3_curve(run_dir)  # with the training wall clock
        train_steps = curve[-1]["env_steps"] if curve else int((c.sb3 or {})["timesteps"])
        agent = make_agent(c.agent, path=run_dir)  # loads the model into memory
        if not models_dir:
            shutil.rmtree(run_dir.parent, ignore_errors=True)
    t_train = time.perf_counter() - t0 - curve_time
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
    if c.learner == "online" and c.eval_every:  # the curve's last point: the first evaluation episode
        curve.append(
            {"phase": "frozen", "env_steps": train_steps, "wall_time": t_train, **{k: ev.episodes[0][k] for k in KEEP}}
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
        "curve_wall_time": curve_time,
        "wall_time": time.perf_counter() - t0,
        "diagnostics": diagnostics,
        "host": platform.node(),
        "pid": os.getpid(),
        "finished": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "trajectory": ev.trajectory,
    }
