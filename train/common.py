"""Small helpers shared by the ``hmrc`` subcommands: atomic writes (files and directories),
JSON/CSV, ``KEY=VALUE`` options and the package versions a result records."""

from __future__ import annotations

import argparse
import ast
import contextlib
import csv
import io
import math
import os
import platform
import re
import shutil
import signal
import tempfile
import threading
from collections.abc import Callable, Iterable, Iterator
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "PACKAGES",
    "add_env_overrides",
    "atomic_dir",
    "atomic_write",
    "deferred_signals",
    "jsonable",
    "output_dir",
    "parse_key_value",
    "parse_value",
    "plain_name",
    "positive",
    "positive_int",
    "remove_dir",
    "remove_stale_temps",
    "versions",
    "write_csv",
]

#: Packages whose versions a result records (:func:`versions`).
PACKAGES = (
    "hmrc-bench",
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


def atomic_write(path: str | Path, data: bytes | str) -> None:
    """Write ``data`` to ``path`` through a temporary sibling and ``os.replace``: a reader (or a
    resumed run) sees the old file or the new one, never half of one."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; a result file gets the usual mode
        os.replace(tmp, path)
    except BaseException as e:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(e, OSError) and not e.filename:  # a failed write() names no file: name the target
            raise OSError(e.errno, e.strerror or str(e), str(path)) from e
        raise


def _umask() -> int:
    """The process umask: from /proc on Linux, else by setting it and setting it straight back
    (which is not thread-safe, hence /proc first)."""
    with contextlib.suppress(OSError, ValueError, StopIteration):
        with open("/proc/self/status") as f:
            return int(next(line for line in f if line.startswith("Umask:")).split()[1], 8)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_dir(target: str | Path) -> Iterator[Path]:
    """Yield a temporary sibling directory to fill; on success it replaces ``target``
    (``os.replace``), so a reader sees the old directory or the new one, never a partial one."""
    target = Path(target)
    tmp = target.with_name(f".{target.name}.tmp{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = target.with_name(f".{target.name}.old{os.getpid()}")
    with deferred_signals():  # a Ctrl-C between the renames would leave neither target nor its new copy
        if target.exists():
            os.replace(target, old)
        os.replace(tmp, target)
        shutil.rmtree(old, ignore_errors=True)


#: The signals that stop a run: Ctrl-C, and SIGTERM (kill, a batch scheduler, ``docker stop``).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_held: list[int] | None = None  # the signals held by the running deferred_signals block, if any


@contextlib.contextmanager
def deferred_signals(reraise: bool = True) -> Iterator[list[int]]:
    """Hold SIGINT and SIGTERM during the block: one that arrives meanwhile is only recorded, and
    after the block, once the usual handlers are back, the first one goes to its usual handler
    (``KeyboardInterrupt``, or the default action). File operations that belong together (the
    renames of :func:`atomic_dir`, a checkpoint and its ``latest``) are never split by Ctrl-C.

    ``reraise=False`` drops the held signals instead: for the last checkpoint of a process that is
    already stopping. Yields the list of held signal numbers. Inside another such block, or outside
    the main thread (where Python runs no signal handler), it holds nothing itself.
    """
    global _held
    if _held is not None or threading.current_thread() is not threading.main_thread():
        yield _held if _held is not None else []
        return
    held: list[int] = []
    # A handler set outside Python (getsignal None) cannot be put back: leave that signal alone.
    previous = {s: h for s in STOP_SIGNALS if (h := signal.getsignal(s)) is not None}
    try:
        _held = held  # (inside the try: a signal just before it leaves nothing changed)
        for s in previous:
            signal.signal(s, lambda signum, frame: held.append(signum))
        yield held
    finally:
        # Bookkeeping first: until a usual handler is back, a signal is only recorded (no exception).
        _held = None
        try:
            for s, h in previous.items():
                signal.signal(s, h)
        finally:  # a restored handler raised (a new signal) before the loop was done: finish it
            for s, h in previous.items():
                if signal.getsignal(s) is not h:
                    signal.signal(s, h)
        if held and reraise:
            handler = previous[held[0]]
            if callable(handler):
                handler(held[0], None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(held[0])  # the default action (the process ends), now that it is back


#: What an interrupted :func:`atomic_dir` (``.<name>.tmp<pid>``, ``.<name>.old<pid>``),
#: :func:`atomic_write` (``.<name>.<random>.tmp``) or :func:`remove_dir` (``.<name>.del<pid>``)
#: leaves behind.
_STALE_TEMP = re.compile(r"\.(?P<name>.+)\.(?P<kind>tmp|old|del)\d+|\..+\.tmp")


def remove_dir(path: str | Path) -> None:
    """Delete a directory under a temporary name first: a kill -9 midway leaves ``.<name>.del<pid>``
    (removed by :func:`remove_stale_temps`), never a half-deleted ``<name>``."""
    path = Path(path)
    gone = path.with_name(f".{path.name}.del{os.getpid()}")
    os.replace(path, gone)
    shutil.rmtree(gone, ignore_errors=True)


def remove_stale_temps(folder: str | Path) -> list[str]:
    """Delete the temporary siblings that interrupted :func:`atomic_write` / :func:`atomic_dir`
    calls left in ``folder`` (a kill -9 mid-write); returns their names. A kill between
    :func:`atomic_dir`'s two renames leaves ``<name>`` moved aside as ``.<name>.old<pid>`` and
    no ``<name>``: that copy is whole (it was the target), so it is moved back, not deleted.
    Only for a folder no other process is writing to at the time (a run directory is written by
    its one training process)."""
    removed = []
    for p in sorted(Path(folder).glob(".*")):
        m = _STALE_TEMP.fullmatch(p.name)
        if m is None:
            continue
        target = p.with_name(m["name"]) if m["kind"] == "old" else None
        if target is not None and not target.exists() and not target.is_symlink():
            os.replace(p, target)
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
        removed.append(p.name)
    return removed


def versions(packages: Iterable[str] = PACKAGES) -> dict[str, Any]:
    """The installed version of each package (None if absent, from ``importlib.metadata``),
    Python, the platform and the CPU count: what a result records of the machine that made it."""
    pkgs: dict[str, str | None] = {}
    for name in packages:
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


def jsonable(x: Any, *, allow_nan: bool = False) -> Any:
    """Plain JSON/YAML data: numpy to Python, tuples to lists, paths to strings, non-finite floats
    to None (strict JSON has no NaN; ``allow_nan`` keeps them, for Python's ``json``), unknown
    objects to their repr."""
    if isinstance(x, dict):
        return {str(k): jsonable(v, allow_nan=allow_nan) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v, allow_nan=allow_nan) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist(), allow_nan=allow_nan)
    if isinstance(x, bool | np.bool_):
        return bool(x)
    if isinstance(x, int | np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        return float(x) if allow_nan or math.isfinite(x) else None
    if isinstance(x, str) or x is None:
        return x
    if isinstance(x, os.PathLike):
        return os.fspath(x)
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


def positive_int(text: str) -> int:
    """A count or budget for argparse ``type=``: an integer >= 1 (``--timesteps 0`` is a mistake)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is not positive: expected an integer >= 1")
    return value


def positive(unit: str) -> Callable[[str], float]:
    """An argparse ``type=`` for a number of ``unit`` (seconds, minutes) that must be > 0."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number of {unit}") from None
        if not value > 0:
            raise argparse.ArgumentTypeError(f"{value} is not positive: expected {unit} > 0")
        return value

    return parse


def output_dir(text: str) -> Path:
    """An output folder for argparse ``type=``: it may not exist yet, but may not be a file."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a file, expected a directory (or a new name)")
    return path


def plain_name(name: str, field: str = "name") -> str:
    """``name`` if it is a plain file name (no separator, not ``.``/``..``, not empty), else ValueError:
    names read from a run's metadata, or given as ``--run-name``, must not point outside their folder."""
    if (
        not isinstance(name, str)
        or name in ("", ".", "..")
        or "/" in name
        or "\\" in name
        or (os.altsep and os.altsep in name)
        or "\0" in name
    ):
        raise ValueError(f"{field}={name!r} is invalid: expected a plain file name (no path separator, not '..')")
    return name


def add_env_overrides(ap: argparse.ArgumentParser, scope: str = "", example: str = "--set n_robots=4") -> None:
    """The env-override option of every subcommand, ``--set KEY=VALUE`` (repeatable; into
    ``args.set``, a list of ``(key, value)``): an ``HMRCParams`` field, the value a Python literal."""
    ap.add_argument(
        "--set",
        type=parse_key_value,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"env override{scope}: any HMRCParams field, the value parsed as a Python literal (e.g. {example}); "
        "repeatable",
    )
