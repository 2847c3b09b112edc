"""Run a benchmark: every cell not yet done, through an executor, each result saved as it finishes."""

from __future__ import annotations

import os
import shutil
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from train.benchmark import store
from train.benchmark.executors import EXECUTORS
from train.benchmark.plan import Cell, expected_cost

__all__ = ["BenchmarkRun", "run_benchmark"]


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
        raise ValueError(f"executor={executor!r} is invalid: expected one of {tuple(EXECUTORS)}")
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
        if store.is_done(cells_dir, c):
            run.skipped.append(c.key)
        else:
            todo.append(c)
    todo.sort(key=lambda c: -expected_cost(c))  # long cells first (stable: plan order among equals)
    if run.skipped:
        store.log(out, f"resume: {len(run.skipped)} cell(s) already done, {len(todo)} to run")
    t0 = time.perf_counter()
    # The bar advances by each cell's expected cost, not by 1: the long (SB3) cells run first, and
    # counting cells would make the first estimate of the time left many times too long.
    weights = {c.key: expected_cost(c) for c in todo}
    total = sum(weights.values())
    fmt = "{l_bar}{bar}| {postfix} [{elapsed}<{remaining}]"
    bar = tqdm(total=total, desc="hmrc benchmark", bar_format=fmt, disable=not progress)
    bar.set_postfix_str(f"0/{len(todo)} cells")

    def on_done(cell: Cell, result: dict[str, Any] | None, err: BaseException | None) -> None:
        if err is not None:
            run.failed[cell.key] = f"{type(err).__name__}: {err}"
            store.log(out, f"FAILED {cell.key} {cell.label()}: {type(err).__name__}: {err}")
            bar.write(f"[hmrc benchmark] cell {cell.label()} failed: {type(err).__name__}: {err}", file=sys.stderr)
        else:
            store.save_result(cells_dir, cell, result)
            run.ran.append(cell.key)
            where = f"{result['host']}:{result['pid']}"
            store.log(out, f"ran {cell.key} {cell.label()} {result['wall_time']:.2f}s on {where}")
        bar.update(weights[cell.key])
        bar.set_postfix_str(f"{len(run.ran) + len(run.failed)}/{len(todo)} cells")

    try:
        if todo:
            workers = int(workers or os.cpu_count() or 1)
            EXECUTORS[executor](todo, str(models_dir.resolve()), on_done, workers=workers, address=address)
    except KeyboardInterrupt:
        run.interrupted = True
        store.log(out, f"interrupted: {len(run.ran)} cell(s) finished in this session, {len(todo) - len(run.ran)} left")
    finally:
        bar.close()
        run.wall_time = time.perf_counter() - t0
    return run
