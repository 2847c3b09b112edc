"""Helpers for tests that signal a child process."""

from __future__ import annotations

import signal


def sigint_default() -> None:
    """``preexec_fn`` for a child that must get Ctrl-C: a shell without job control (CI running in the
    background, ``cmd &``) starts its children with SIGINT ignored, an ignored signal stays ignored
    across exec, and Python then installs no KeyboardInterrupt handler. Reset it to the default."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
