"""Small I/O helpers shared by the ``hmrc`` subcommands: atomic writes, JSON/CSV, ``KEY=VALUE``."""

from __future__ import annotations

import argparse
import ast
import contextlib
import csv
import io
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["atomic_write", "jsonable", "parse_key_value", "parse_value", "write_csv"]


def atomic_write(path: str | Path, data: bytes | str) -> None:
    """Write ``data`` to ``path`` through a temporary sibling and ``os.replace``: a reader (or a
    resumed run) sees the old file or the new one, never half of one."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def jsonable(x: Any) -> Any:
    """Plain JSON/YAML data: numpy to Python, tuples to lists, non-finite floats to None (strict
    JSON has no NaN), unknown objects to their repr."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, bool | np.bool_):
        return bool(x)
    if isinstance(x, int | np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, str) or x is None:
        return x
    return repr(x)


def write_csv(path: str | Path, rows: list[dict[str, Any]]) -> None:
    """Rows to CSV (atomically); the columns are the union of the rows' keys, in first-seen order."""
    fields = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields)
    w.writeheader()
    w.writerows(rows)
    atomic_write(path, buf.getvalue())


def parse_value(text: str) -> Any:
    """A Python literal if it is one (``64``, ``0.001``, ``(0.01, 0.001)``, ``0.01,0.001``,
    ``True``), else the string itself (``team``)."""
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def parse_key_value(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` for argparse ``type=``; the value goes through :func:`parse_value`."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"{text!r} is not of the form KEY=VALUE")
    return key.strip(), parse_value(value.strip())
