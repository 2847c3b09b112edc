"""The results folder's cell files: one JSON per finished cell (its existence marks the cell as
done), the recorded trajectory beside it as ``.npz``, and ``benchmark.log``.

Every file is written atomically (:func:`train.common.atomic_write`), so an interrupted benchmark
leaves finished cells whole and the next run resumes after them.
"""

from __future__ import annotations

import datetime
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from train.benchmark.plan import Cell
from train.common import atomic_write, jsonable

__all__ = ["is_done", "load_result", "log", "save_result"]


def _path(cells_dir: Path, cell: Cell, suffix: str) -> Path:
    return cells_dir / f"{cell.filename}{suffix}"


def is_done(cells_dir: Path, cell: Cell) -> bool:
    """Whether ``cell`` has finished (its JSON exists): what resuming skips."""
    return _path(cells_dir, cell, ".json").exists()


def save_result(cells_dir: Path, cell: Cell, result: dict[str, Any]) -> Path:
    """The trajectory (``.npz``) first, then the JSON, whose existence marks the cell as done."""
    result = dict(result)
    traj = result.pop("trajectory", None)
    if traj is not None:
        buf = io.BytesIO()
        np.savez_compressed(buf, **{k: np.asarray(v) for k, v in traj.items()})
        atomic_write(_path(cells_dir, cell, ".npz"), buf.getvalue())
    path = _path(cells_dir, cell, ".json")
    atomic_write(path, json.dumps(jsonable(result, allow_nan=True), indent=1) + "\n")
    return path


def load_result(cells_dir: Path, cell: Cell) -> dict[str, Any] | None:
    """A finished cell's result (with ``trajectory`` if recorded), or None if it has not run."""
    path = _path(cells_dir, cell, ".json")
    if not path.exists():
        return None
    res = json.loads(path.read_text())
    npz = _path(cells_dir, cell, ".npz")
    if npz.exists():
        with np.load(npz) as z:
            res["trajectory"] = {k: z[k] for k in z.files}
    return res


def log(out: Path, text: str) -> None:
    """Append a time-stamped line to ``out/benchmark.log``."""
    stamp = datetime.datetime.now().isoformat(timespec="seconds")
    with (out / "benchmark.log").open("a") as f:
        f.write(f"{stamp} {text}\n")
