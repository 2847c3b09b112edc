"""The benchmark's ``plots/``: which figures a results folder gets; the drawing is :mod:`train.plots`,
shared with ``hmrc evaluate`` and ``hmrc reproduce``."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from train.benchmark.plan import Cell
from train.plots import plot_learning_curves, plot_trajectories

__all__ = ["plot_all", "reference_kind"]


def reference_kind(cell: Cell) -> str:
    """``"Nash equilibrium"`` when the cell's scenario scores individual costs, else ``"team optimum"``
    (the ``kind`` of :func:`hmrc_env.optimum.reference`, read from the parameters, no solve)."""
    from hmrc_env import make_params

    params = make_params(cell.scenario, **{k: v for k, v in cell.overrides.items() if k != "observation"})
    return "Nash equilibrium" if params.cost == "individual" else "team optimum"


def plot_all(
    plots: Path, cells: Sequence[Cell], results: dict[str, dict[str, Any]], *, workers: int | None = None
) -> None:
    """Per scenario: ``learning_<scenario>.png/.svg`` (every learner: its frozen evaluations along
    training against env steps and wall clock, mean over seeds (the tables' statistic) and the
    lowest-to-highest band, the online learners'
    training episodes faintly, and the frozen evaluation the tables report) and
    ``trajectory_<scenario>.png/.svg`` (every agent's recorded episode of the first seed, one row per agent),
    drawn on ``workers`` processes (default ``os.cpu_count()``)."""
    plots.mkdir(parents=True, exist_ok=True)
    jobs: list[tuple[Callable[..., Any], tuple[Any, ...], dict[str, Any]]] = []
    for sc in dict.fromkeys(c.scenario for c in cells):
        sc_cells = [c for c in cells if c.scenario == sc and c.key in results]
        if not sc_cells:
            continue
        kind = reference_kind(sc_cells[0])
        curves: dict[str, list[Any]] = {}
        learning: dict[str, list[Any]] = {}
        final: dict[str, list[tuple[float, float]]] = {}
        for c in sc_cells:
            res = results[c.key]
            if not res["learning_curve"]:
                continue
            # A point's phase: "frozen" (the policy evaluated as the tables evaluate it) or "train"
            # (an online learner's own training episode, played while learning).
            frozen = [p for p in res["learning_curve"] if p["phase"] == "frozen"]
            train = [p for p in res["learning_curve"] if p["phase"] == "train"]
            if frozen:
                curves.setdefault(c.entry, []).append(frozen)
            if train:
                learning.setdefault(c.entry, []).append(train)
            evals = [r["J_ratio"] for r in res["rows"] if r["phase"] == "eval"]
            final.setdefault(c.entry, []).extend((res["train_env_steps"], j) for j in evals)
        if curves or learning:
            args = (plots / f"learning_{sc}.png", sc, curves)
            jobs.append((plot_learning_curves, args, {"reference_kind": kind, "learning": learning, "final": final}))
        recorded = [c for c in sc_cells if "trajectory" in results[c.key]]
        if recorded:
            trajectories = {c.entry: results[c.key]["trajectory"] for c in recorded}
            args = (plots / f"trajectory_{sc}.png", sc, trajectories, recorded[0].seed)
            jobs.append((plot_trajectories, args, {"reference_kind": kind}))
    _run_jobs(jobs, workers)


def _call(job: tuple[Callable[..., Any], tuple[Any, ...], dict[str, Any]]) -> Any:
    fn, args, kwargs = job
    return fn(*args, **kwargs)


def _run_jobs(jobs: list[tuple[Callable[..., Any], tuple[Any, ...], dict[str, Any]]], workers: int | None) -> None:
    """Draw the figures, on ``workers`` processes (default ``os.cpu_count()``; 1: in this process).
    A many-panel figure takes seconds of matplotlib, so the report's figures are drawn side by side."""
    workers = min(len(jobs), int(workers or os.cpu_count() or 1))
    if workers <= 1:
        for job in jobs:
            _call(job)
        return
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
        list(pool.map(_call, jobs))  # re-raises a figure's error here
