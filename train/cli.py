"""The ``hmrc`` command: ``hmrc {evaluate,train,reproduce,benchmark} --help``.

Each subcommand lives in its own module with its own ``main(argv)``; this file only dispatches,
so a subcommand's heavy imports (torch, SB3, ray) load only when it runs.

A user's mistake is one line, ``hmrc <cmd>: error: <message>``, and exit code 2: argparse's own
errors, and the ``ValueError`` / ``TypeError`` / ``OSError`` a subcommand raises (the library names
the field, the value and what it expected). ``--debug`` (anywhere on the line) shows the traceback.
"""

from __future__ import annotations

import importlib
import sys

COMMANDS = {
    "evaluate": ("train.evaluate", "score agents against the exact optimum"),
    "train": ("train.sb3_train", "train a Stable-Baselines3 baseline"),
    "reproduce": ("train.reproduce", "rerun the paper's ADP simulation and write Figs 3-6"),
    "benchmark": ("train.benchmark", "every agent on every scenario: the results table"),
}


def _version() -> str:
    from importlib import metadata

    try:
        return metadata.version("hmrc")
    except metadata.PackageNotFoundError:  # run from a source tree that is not installed
        return "unknown (not installed)"


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    if argv and argv[0] == "--version":
        print(f"hmrc {_version()}")
        return 0
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: hmrc [--version] [--debug] {" + ",".join(COMMANDS) + "} [options]\n")
        for name, (_, text) in COMMANDS.items():
            print(f"  {name:<10} {text}")
        print("\n  --debug    show the traceback of an error (else one line and exit code 2)")
        return 0
    cmd, rest = argv[0], argv[1:]
    if cmd not in COMMANDS:
        print(f"hmrc: unknown command {cmd!r}; valid commands are {list(COMMANDS)}", file=sys.stderr)
        return 2
    try:
        module = importlib.import_module(COMMANDS[cmd][0])
    except ModuleNotFoundError as e:  # an optional extra that is not installed: say which
        extra = {"torch": "sb3", "stable_baselines3": "sb3", "ray": "cluster"}.get((e.name or "").split(".")[0])
        if extra is None:
            raise
        print(f"hmrc {cmd}: needs {e.name}: pip install 'hmrc[{extra}]'", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C while torch & co. load (seconds): nothing started yet
        print(f"hmrc {cmd}: interrupted before it started", file=sys.stderr)
        return 130
    try:
        return int(module.main(rest) or 0)
    except SystemExit as e:  # argparse: it has printed usage and the one-line message
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    except (ValueError, TypeError, OSError) as e:
        if debug:
            raise
        print(f"hmrc {cmd}: error: {_message(e)} (--debug for the traceback)", file=sys.stderr)
        return 2


def _message(e: BaseException) -> str:
    """One line for an exception: ``OSError``'s own text names the file (``[Errno 17] File exists: 'x'``)."""
    if isinstance(e, OSError) and e.strerror:
        return f"{e.filename}: {e.strerror}" if e.filename else e.strerror
    text = str(e) or type(e).__name__
    return " ".join(text.split())


if __name__ == "__main__":
    sys.exit(main())
