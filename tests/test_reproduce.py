"""``hmrc reproduce``: the f1 < f2 check (decided only for forces that are forces) and the ADP comparison."""

from __future__ import annotations

import numpy as np
import pytest

from agents.adp_q import ADPQAgent
from train import plots
from train.evaluate import evaluate
from train.reproduce import FORCE_RESOLUTION, compare_adp, forces_ordered


def test_f1_lt_f2_is_undetermined_for_round_off_forces() -> None:
    assert forces_ordered(np.array([1e-23, 3e-23])) is None
    assert forces_ordered(np.array([0.0, 0.0])) is None
    assert forces_ordered(np.array([FORCE_RESOLUTION / 10, FORCE_RESOLUTION / 2])) is None
    assert forces_ordered(np.array([1.0])) is None


def test_f1_lt_f2_compares_real_forces() -> None:
    assert forces_ordered(np.array([1.2, 2.5])) is True
    assert forces_ordered(np.array([2.5, 1.2])) is False
    assert forces_ordered(np.array([1e-23, 2 * FORCE_RESOLUTION])) is True  # one robot pushes, the other not


def test_adp_comparison_plots_the_real_per_episode_ratios(tmp_path, monkeypatch) -> None:
    """``hmrc reproduce``'s comparison: the curves are each run's per-episode J/J* (adp_q's equals an
    independent evaluation of the same learner), adp_q ends at the optimum, and the figure plots
    exactly those numbers (PNG and SVG)."""
    budget = {"episodes_per_step": 2, "improvements": 3}  # 6 learning episodes, the 7th plays frozen
    cmp = compare_adp(7, 0, adp_q_kwargs=budget)
    curves, frozen = cmp["episode_J_ratio"], cmp["frozen_J_ratio"]
    assert set(curves) == set(frozen) == {"adp", "adp_tuned", "adp_q"}
    assert all(len(c) == 7 for c in curves.values())
    independent = evaluate(ADPQAgent(**budget), "paper", [0], 7, plot=False).episodes
    assert curves["adp_q"] == pytest.approx([r["J_ratio"] for r in independent], rel=1e-12)
    assert curves["adp_q"][0] > 1.5  # zero policy plus 2 N probing
    assert curves["adp_q"][-1] < 1.001 and frozen["adp_q"] < 1.001
    assert frozen["adp"] > 1.1  # the paper's law does not reach the optimum (docs/adp.md)

    saved = {}
    real_save = plots.save_figure

    def spy(fig, path, **kwargs):
        saved["fig"] = fig
        return real_save(fig, path, **kwargs)

    monkeypatch.setattr(plots, "save_figure", spy)
    paths = plots.plot_adp_comparison(curves, frozen, tmp_path / "cmp.png", seed=0)
    assert sorted(p.suffix for p in paths) == [".png", ".svg"]
    assert all(p.is_file() and p.stat().st_size > 1000 for p in paths)
    ax = saved["fig"].axes[0]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    for name, curve in curves.items():
        assert np.array_equal(lines[name].get_ydata(), curve)
        assert np.array_equal(lines[name].get_xdata(), np.arange(1, 8))
        star = next(ln for label, ln in lines.items() if label.startswith(f"{name} frozen"))
        assert star.get_ydata()[0] == frozen[name] and star.get_xdata()[0] == 8
    assert ax.get_yscale() == "log" and "(log scale)" in ax.get_ylabel()
    assert "one run, seed 0" in ax.get_title()  # one seed, and it says so
    assert any(np.all(np.asarray(ln.get_ydata()) == 1.0) for ln in ax.get_lines())  # the optimum line
