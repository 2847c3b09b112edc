"""The ``hmrc`` command line: user mistakes give one line on stderr and exit code 2, never a
traceback; result files respect the umask."""

from __future__ import annotations

import os
import stat

import pytest

from train.cli import main
from train.common import atomic_write


def test_atomic_write_respects_umask(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write(tmp_path / "a.txt", "x")
        os.umask(0o077)
        atomic_write(tmp_path / "b.txt", "x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o644
    assert stat.S_IMODE((tmp_path / "b.txt").stat().st_mode) == 0o600
