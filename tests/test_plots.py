"""The figures' guarantees: readable log ticks, the reference labelled by its kind, robust shared
limits that keep the typical agents readable, and every figure as PNG and SVG."""

from __future__ import annotations

import numpy as np
import pytest

from train.plots import (
    _robust_limits,
    log_ticks,
    new_figure,
    plot_learning_curves,
    plot_trajectories,
    reference_label,
)


@pytest.mark.parametrize(("lo", "hi"), [(0.95, 1.3), (0.9, 2.3), (0.5, 80.0), (1.0, 1e5), (0.75, 6.8), (0.3, 2.0)])
def test_log_ticks_are_readable(lo: float, hi: float) -> None:
    ax = new_figure((4, 3)).subplots()
    ax.set_yscale("log")
    ax.set_ylim(lo, hi)
    log_ticks(ax, lo, hi)
    ticks = [v for v in ax.get_yticks() if lo <= v <= hi]
    assert 3 <= len(ticks) <= 10, ticks
    labels = [ax.yaxis.get_major_formatter()(v, i) for i, v in enumerate(ticks)]
    assert all(len(s) <= 6 for s in labels), labels  # plain numbers, not 1.2e+00 or 10^0
    assert hi < 3 * lo or 1.0 in ticks or not lo <= 1 <= hi, ticks  # the reference, when the range is wide


def test_reference_label_follows_the_kind() -> None:
    assert "Nash" in reference_label("Nash equilibrium")
    assert "optimum" in reference_label("team optimum") and "Nash" not in reference_label("team optimum")


def test_robust_limits_ignore_an_outlying_agent() -> None:
    typical = [np.linspace(0, 10, 100) for _ in range(4)]
    chatter = np.full(100, 200.0)
    lo, hi = _robust_limits([*typical, chatter], (0.0,))
    assert 10 <= hi < 40 and lo <= 0
    _, hi2 = _robust_limits(typical, (0.0,))
    assert hi2 >= 10 and hi2 <= 11  # without the outlier: the data's range, padded


def _traj(rng: np.random.Generator, T: int = 50, N: int = 2) -> dict[str, np.ndarray | float]:
    t = np.linspace(0, 5, T + 1)
    x = 0.2 * np.exp(-t)[:, None]
    return {
        "t": t,
        "x": x,
        "x_d": 0.9 * x,
        "x_d1": 1.1 * x,
        "forces": rng.normal(size=(T, N, 1)),
        "human_force": rng.normal(size=(T + 1, 1)),
        "running_cost": np.cumsum(rng.random(T + 1)),
        "J_star": 10.0,
    }


def test_figures_written_as_png_and_svg(tmp_path) -> None:
    rng = np.random.default_rng(0)
    curves = {"a": [[{"env_steps": 100 * i, "J_ratio": 3.0 / (i + 1) + s} for i in range(6)] for s in range(3)]}
    paths = plot_learning_curves(
        tmp_path / "learning_x.png", "x", curves, reference_kind="Nash equilibrium", final={"a": [(500, 1.2)]}
    )
    assert [p.name for p in paths] == ["learning_x.png", "learning_x.svg"]
    paths += plot_trajectories(tmp_path / "trajectory_x.png", "x", {"p": _traj(rng), "q": _traj(rng)}, 0)
    assert sorted(p.name for p in paths) == sorted(
        ["learning_x.png", "learning_x.svg", "trajectory_x.png", "trajectory_x.svg"]
    )
    for p in paths:
        head = p.read_bytes()[:200]
        assert head.startswith(b"\x89PNG") if p.suffix == ".png" else b"<svg" in p.read_bytes()[:2000]


def test_learning_curves_against_steps_and_wall_clock(tmp_path, monkeypatch) -> None:
    """With wall_time on the points: two panels (env steps, wall clock) sharing a log J/J* axis with
    readable ticks, each with every learner's frozen mean over seeds (every point marked; the tables'
    statistic), its lowest-to-highest band, the
    faint while-learning trace and the reference line labelled by its kind."""
    import train.plots as tp

    figs = []
    monkeypatch.setattr(tp, "save_figure", lambda fig, path: figs.append(fig) or [])
    pt = lambda i, s: {"env_steps": 800 * i, "wall_time": 2.0 * i + s, "J_ratio": 1 + 2 / (i + 1 + s)}  # noqa: E731
    frozen = {"adp": [[pt(i, s) for i in range(6)] for s in range(3)]}
    train = {"adp": [[{"env_steps": 800 * i, "wall_time": 2.0 * i, "J_ratio": 2.5} for i in range(1, 6)]] * 3}
    tp.plot_learning_curves(tmp_path / "l.png", "x", frozen, reference_kind="Nash equilibrium", learning=train)
    (fig,) = figs
    axes = fig.get_axes()
    assert [ax.get_xlabel().split(" [")[0] for ax in axes] == ["training env steps", "training wall clock"]
    for ax in axes:
        assert ax.get_yscale() == "log"
        lines = {ln.get_label(): ln for ln in ax.get_lines()}
        label = "adp: frozen policy, mean of 3 seeds (band: lowest to highest)"
        mean = next(ln for lab, ln in lines.items() if lab == label)
        assert len(mean.get_xdata()) == 6 and mean.get_marker() == "o"
        expected = [np.mean([pt(i, s)["J_ratio"] for s in range(3)]) for i in range(6)]
        np.testing.assert_allclose(mean.get_ydata(), expected, rtol=1e-12)  # the mean, not the median
        assert any("while learning (probing on)" in lab for lab in lines)
        assert list(lines[reference_label("Nash equilibrium")].get_ydata()) == [1.0, 1.0]
        assert len(ax.collections) == 1  # the lowest-to-highest band
    assert len([t for t in axes[0].get_yticks() if axes[0].get_ylim()[0] <= t <= axes[0].get_ylim()[1]]) >= 3


def _make_figures():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[1] / "benchmarks" / "make_figures.py"
    spec = importlib.util.spec_from_file_location("make_figures", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _summary(tmp_path):
    summary = tmp_path / "summary.csv"
    rows = ["agent,scenario,seeds,episodes,J_ratio_mean", "zero,paper,3,6,2.27", "optimum,paper,3,6,1.0"]
    rows += ["zero,individual_costs,3,6,2.1", "adp,paper,3,6,83.7", "optimum,individual_costs,3,6,"]
    summary.write_text("\n".join(rows) + "\n")
    return summary


def test_results_picture_states_its_samples(tmp_path) -> None:
    mf = _make_figures()
    data, samples = mf._read_summary(_summary(tmp_path))
    assert samples == "3 seeds x 2 episodes" and data[("adp", "paper")] == 83.7
    assert mf.main(["--summary", str(_summary(tmp_path)), "--out", str(tmp_path / "img"), "--only", "results"]) == 0
    assert (tmp_path / "img" / "results.png").read_bytes()[:4] == b"\x89PNG"


def test_readme_pictures_are_small_pngs(tmp_path) -> None:
    pytest.importorskip("pygame")
    summary = _summary(tmp_path)
    assert _make_figures().main(["--summary", str(summary), "--out", str(tmp_path / "img")]) == 0
    for name in ("scene.png", "results.png"):
        p = tmp_path / "img" / name
        assert p.read_bytes()[:4] == b"\x89PNG" and p.stat().st_size <= 300 * 1024
    assert _make_figures().main(["--summary", str(tmp_path / "none.csv"), "--only", "results"]) == 2
