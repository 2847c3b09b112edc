"""The ``hmrc`` command: ``hmrc {evaluate,train,reproduce,benchmark} --help``.

Each subcommand lives in its own module with its own ``main(argv)``; this file only dispatches,
so a subcommand's heavy imports (torch, SB3, ray) load only when it runs.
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


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: hmrc {" + ",".join(COMMANDS) + "} [options]\n")
        for name, (_, text) in COMMANDS.items():
            print(f"  {name:<10} {text}")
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
    return int(module.main(rest) or 0)


if __name__ == "__main__":
    sys.exit(main())
