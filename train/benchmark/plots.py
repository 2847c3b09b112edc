"""The benchmark's ``plots/``: which figures a results folder gets; the drawing is :mod:`train.plots`,
shared with ``hmrc evaluate`` and ``hmrc reproduce``."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from train.benchmark.plan import Cell
from train.plots import plot_learning_curves, plot_trajectories

__all__ = ["plot_all"]


def plot_all(plots: Path, cells: Sequence[Cell], results: dict[str, dict[str, Any]]) -> None:
    """Per scenario: ``learning_<scenario>.png`` (every learner's curve per seed) and
    ``trajectory_<scenario>.png`` (every agent's recorded episode, of the first seed)."""
    plots.mkdir(parents=True, exist_ok=True)
    for sc in dict.fromkeys(c.scenario for c in cells):
        sc_cells = [c for c in cells if c.scenario == sc and c.key in results]
        curves: dict[str, list[Any]] = {}
        for c in sc_cells:
            if results[c.key]["learning_curve"]:
                curves.setdefault(c.entry, []).append(results[c.key]["learning_curve"])
        if curves:
            plot_learning_curves(plots / f"learning_{sc}.png", sc, curves)
        recorded = [c for c in sc_cells if "trajectory" in results[c.key]]
        if recorded:
            trajectories = {c.entry: results[c.key]["trajectory"] for c in recorded}
            plot_trajectories(plots / f"trajectory_{sc}.png", sc, trajectories, recorded[0].seed)
