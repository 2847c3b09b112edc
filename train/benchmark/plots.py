"""The benchmark's ``plots/``: which figures a results folder gets; the drawing is :mod:`train.plots`,
shared with ``hmrc evaluate`` and ``hmrc reproduce``."""

from __future__ import annotations

from collections.abc import Sequence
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


def plot_all(plots: Path, cells: Sequence[Cell], results: dict[str, dict[str, Any]]) -> None:
    """Per scenario: ``learning_<scenario>.png/.svg`` (every learner: its curve, median and IQR
    over seeds, and the frozen evaluation the tables report) and ``trajectory_<scenario>.png/.svg``
    (every agent's recorded episode of the first seed, one row per agent)."""
    plots.mkdir(parents=True, exist_ok=True)
    for sc in dict.fromkeys(c.scenario for c in cells):
        sc_cells = [c for c in cells if c.scenario == sc and c.key in results]
        if not sc_cells:
            continue
        kind = reference_kind(sc_cells[0])
        curves: dict[str, list[Any]] = {}
        sources: dict[str, str] = {}
        final: dict[str, list[tuple[float, float]]] = {}
        for c in sc_cells:
            res = results[c.key]
            if not res["learning_curve"]:
                continue
            curves.setdefault(c.entry, []).append(res["learning_curve"])
            # Online learners' curves are their training episodes; SB3's are its frozen evaluations.
            sources[c.entry] = "online training episodes" if c.learner == "online" else "frozen evaluation"
            evals = [r["J_ratio"] for r in res["rows"] if r["phase"] == "eval"]
            final.setdefault(c.entry, []).extend((res["train_env_steps"], j) for j in evals)
        if curves:
            plot_learning_curves(
                plots / f"learning_{sc}.png", sc, curves, reference_kind=kind, sources=sources, final=final
            )
        recorded = [c for c in sc_cells if "trajectory" in results[c.key]]
        if recorded:
            trajectories = {c.entry: results[c.key]["trajectory"] for c in recorded}
            plot_trajectories(plots / f"trajectory_{sc}.png", sc, trajectories, recorded[0].seed, reference_kind=kind)
