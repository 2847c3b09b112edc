"""``hmrc reproduce``'s f1 < f2 check: decided only for forces that are forces."""

from __future__ import annotations

import numpy as np

from train.reproduce import FORCE_RESOLUTION, forces_ordered


def test_f1_lt_f2_is_undetermined_for_round_off_forces() -> None:
    assert forces_ordered(np.array([1e-23, 3e-23])) is None
    assert forces_ordered(np.array([0.0, 0.0])) is None
    assert forces_ordered(np.array([FORCE_RESOLUTION / 10, FORCE_RESOLUTION / 2])) is None
    assert forces_ordered(np.array([1.0])) is None


def test_f1_lt_f2_compares_real_forces() -> None:
    assert forces_ordered(np.array([1.2, 2.5])) is True
    assert forces_ordered(np.array([2.5, 1.2])) is False
    assert forces_ordered(np.array([1e-23, 2 * FORCE_RESOLUTION])) is True  # one robot pushes, the other not
