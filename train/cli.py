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
    "evaluate": ("train.evaluate_cli", "score agents against the exact optimum"),
    "train": ("train.sb3_train", "train a Stable-Baselines3 baseline"),
    "reproduce": ("train.reproduce", "rerun the paper's ADP simulation and write Figs 3-6"),
    "benchmark": ("train.benchmark", "every agent on every scenario: the results table"),
}


#: The distribution's name on PyPI (``hmrc`` is another project's); the import names and the
#: ``hmrc`` command are the same.
DISTRIBUTION = "hmrc-bench"
#: How to install an optional extra from a checkout (the torch pin keeps pip off the CUDA build).
INSTALL = {
    "sb3": 'pip install torch==2.13.0 && pip install -e ".[sb3]"',
    "cluster": 'pip install -e ".[cluster]"',
    "render": 'pip install -e ".[render]"',
}
#: Which extra provides a missing top-level module.
EXTRAS = {"torch": "sb3", "stable_baselines3": "sb3", "tensorboard": "sb3", "ray": "cluster", "pygame": "render"}


def missing_extra(e: ModuleNotFoundError) -> str | None:
    """One line for a missing optional dependency (``needs torch (the sb3 extra): pip install ...``,
    the command that works from the checkout), or None if ``e`` is not one of the extras' modules."""
    top = (e.name or "").split(".")[0]
    extra = EXTRAS.get(top)
    if extra is None:
        return None
    return f"needs {top} (the {extra} extra), not installed: from the checkout, {INSTALL[extra]}"


def _version() -> str:
    from importlib import metadata

    try:
        return metadata.version(DISTRIBUTION)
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
        # No command is a mistake (exit 2, the help on stderr); asking for help is not (exit 0, stdout).
        out = sys.stdout if argv else sys.stderr
        print("usage: hmrc [--version] [--debug] {" + ",".join(COMMANDS) + "} [options]\n", file=out)
        for name, (_, text) in COMMANDS.items():
            print(f"  {name:<10} {text}", file=out)
        print("\n  --debug    show the traceback of an error (else one line and exit code 2)", file=out)
        if not argv:
            print("hmrc: error: a command is required", file=out)
        return 0 if argv else 2
    cmd, rest = argv[0], argv[1:]
    if cmd not in COMMANDS:
        print(f"hmrc: unknown command {cmd!r}; valid commands are {list(COMMANDS)}", file=sys.stderr)
        return 2
    try:
        module = importlib.import_module(COMMANDS[cmd][0])
    except ModuleNotFoundError as e:
        return _missing(cmd, e, debug)
    except KeyboardInterrupt:  # Ctrl-C while torch & co. load (seconds): nothing started yet
        print(f"hmrc {cmd}: interrupted before it started", file=sys.stderr)
        return 130
    try:
        return int(module.main(rest) or 0)
    except ModuleNotFoundError as e:  # an extra a subcommand imports when it needs it (--agent sb3)
        return _missing(cmd, e, debug)
    except SystemExit as e:  # argparse: it has printed usage and the one-line message
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    except (ValueError, TypeError, OSError) as e:
        if debug:
            raise
        print(f"hmrc {cmd}: error: {_message(e)} (--debug for the traceback)", file=sys.stderr)
        return 2


def _missing(cmd: str, e: ModuleNotFoundError, debug: bool) -> int:
    """An optional extra that is not installed: one line naming the install command, exit 2."""
    line = missing_extra(e)
    if line is None or debug:
        raise e
    print(f"hmrc {cmd}: error: {line}", file=sys.stderr)
    return 2


def _message(e: BaseException) -> str:
    """One line for an exception: ``OSError``'s own text names the file (``[Errno 17] File exists: 'x'``)."""
    if isinstance(e, OSError) and e.strerror:
        return f"{e.filename}: {e.strerror}" if e.filename else e.strerror
    text = str(e) or type(e).__name__
    return " ".join(text.split())


if __name__ == "__main__":
    sys.exit(main())
