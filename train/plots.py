"""Every figure the ``hmrc`` subcommands draw, on Agg canvases (no global pyplot state, no display).

* :func:`plot_trajectory`: one recorded episode (``hmrc evaluate``'s ``trajectory.png``);
* :func:`plot_learning_curves`, :func:`plot_trajectories`: the benchmark's ``plots/`` (every agent
  on one scenario);
* :func:`paper_figures`: Figs 3-6 of the paper (``hmrc reproduce``);
* :func:`plot_adp_comparison`: J/J* per episode of ``adp``, ``adp_tuned`` and ``adp_q`` (``hmrc reproduce``).

A recorded trajectory is the dict of :func:`train.evaluate.run_episode` (``record=True``): ``t``,
``x``, ``x_d``, ``x_d1`` ``(T+1, dim)``, ``forces (T, N, dim)``, ``human_force (T+1, dim)``,
``running_cost (T+1,)``, plus ``J_star``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "log_ticks",
    "new_figure",
    "paper_figures",
    "plot_adp_comparison",
    "plot_learning_curves",
    "plot_trajectories",
    "plot_trajectory",
    "reference_label",
    "save_figure",
]


def new_figure(figsize: tuple[float, float], layout: str | None = "constrained") -> Any:
    """A matplotlib ``Figure`` on its own Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout=layout)
    FigureCanvasAgg(fig)
    return fig


def _stacked(rows: int, height: float) -> tuple[Any, tuple[Any, ...]]:
    """A figure of ``rows`` stacked axes sharing x."""
    fig = new_figure((9, height))
    axes = fig.subplots(rows, 1, sharex=rows > 1, squeeze=False)[:, 0]
    return fig, tuple(axes)


def _magnitude(d: int) -> Any:
    """Scalars as they are, vectors by their norm (over the last axis)."""
    return (lambda v: v[..., 0]) if d == 1 else (lambda v: np.linalg.norm(v, axis=-1))


# ----------------------------------------------------------------------------------------------- one episode
def plot_trajectory(traj: dict[str, Any], path: str | Path, title: str = "") -> None:
    """Three panels over time: position with both references, each robot's force (and the
    human's, dashed), and the running cost against ``J*``."""
    t = traj["t"]
    x, xd, xd1, fh = traj["x"], traj["x_d"], traj["x_d1"], traj["human_force"]
    forces = traj["forces"]  # (T, N, dim)
    _, N, d = forces.shape
    fig = new_figure((8, 8))
    ax_x, ax_f, ax_c = fig.subplots(3, 1, sharex=True)
    for j in range(d):
        tag = f"[{j}]" if d > 1 else ""
        c = f"C{j}"
        ax_x.plot(t, x[:, j], color=c, label=f"x{tag}")
        ax_x.plot(t, xd[:, j], color=c, ls="--", label=f"x_d{tag} (human)")
        ax_x.plot(t, xd1[:, j], color=c, ls=":", label=f"x_d1{tag} (robots)")
    ax_x.set_ylabel("position [m]")
    ax_x.legend(fontsize="small", ncol=min(3, 3 * d))
    # Forces are held over each period: draw them as steps. Vectors are shown by their norm.
    tf = t[:-1]
    mag = _magnitude(d)
    for i in range(N):
        ax_f.step(
            tf, mag(forces[:, i]), where="post", lw=1.0 if N <= 8 else 0.5, label=f"robot {i}" if N <= 8 else None
        )
    ax_f.plot(t, mag(fh), color="k", ls="--", lw=1.0, label="human")
    ax_f.set_ylabel("force [N]" if d == 1 else "|force| [N]")
    ax_f.legend(fontsize="small", ncol=4)
    ax_c.plot(t, traj["running_cost"], label="cumulative cost")
    ax_c.axhline(traj["J_star"], color="k", ls=":", label="J* (episode reference)")
    ax_c.set_ylabel("cumulative cost [cost units]")
    ax_c.set_xlabel("time [s]")
    ax_c.legend(fontsize="small")
    J = traj["running_cost"][-1]
    fig.suptitle(f"{title}: seed {traj.get('seed')}, J = {J:.6g}, J/J* = {J / traj['J_star']:.6f}")
    save_figure(fig, path)


# ----------------------------------------------------------------------------------------------- benchmark
def reference_label(kind: str) -> str:
    """The legend label of the line J/J* = 1 for a :class:`hmrc_env.optimum.Reference` ``kind``."""
    return "Nash equilibrium (J/J* = 1)" if kind == "Nash equilibrium" else "optimum (J/J* = 1)"


def log_ticks(ax: Any, lo: float, hi: float, axis: str = "y") -> None:
    """Readable ticks on a log axis spanning ``[lo, hi]``: the coarsest of the mantissa sets below
    giving at least four ticks (so 1, the reference, is one whenever it is in range) or, within a
    narrow range, evenly spaced "nice" values (1, 1.2, 1.4, ...), labelled as plain numbers."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, MaxNLocator, NullFormatter, NullLocator

    lo, hi = max(lo, 1e-12), max(hi, lo * 1.0001)
    decades = range(int(np.floor(np.log10(lo))), int(np.ceil(np.log10(hi))) + 1)
    ticks: list[float] = []
    for subs in ((1,), (1, 3), (1, 2, 5), (1, 1.5, 2, 3, 5, 7)):
        ticks = [v for v in (m * 10.0**e for e in decades for m in subs) if lo <= v <= hi]
        if len(ticks) >= 4:
            break
    else:  # less than about a decade: linear nice ticks read better
        ticks = [float(v) for v in MaxNLocator(nbins=6, steps=[1, 2, 2.5, 5, 10]).tick_values(lo, hi) if lo <= v <= hi]
    if len(ticks) > 10:  # many decades
        ticks = ticks[:: int(np.ceil(len(ticks) / 8))]
    a = ax.yaxis if axis == "y" else ax.xaxis
    a.set_major_locator(FixedLocator(ticks))
    a.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.4g}"))
    a.set_minor_locator(NullLocator())
    a.set_minor_formatter(NullFormatter())


def save_figure(fig: Any, path: str | Path, dpi: int = 100, formats: Sequence[str] = ("png", "svg")) -> list[Path]:
    """Write ``fig`` as ``path`` with each suffix of ``formats`` (PNG for screens, SVG for papers)."""
    path = Path(path)
    out = []
    for fmt in formats:
        p = path.with_suffix("." + fmt)
        fig.savefig(p, dpi=dpi, metadata={"Date": None} if fmt == "svg" else None)
        out.append(p)
    return out


def _spread(seeds: list[list[dict[str, float]]], key: str) -> tuple[np.ndarray, ...]:
    """``x`` (mean over seeds of ``key``) and the minimum, mean and maximum of J/J* over the seeds
    per point index, over the seeds that have that point (the mean: the statistic of the tables)."""
    n = max(len(cv) for cv in seeds)
    x, q = [], []
    for i in range(n):
        pts = [cv[i] for cv in seeds if i < len(cv) and key in cv[i]]
        if not pts:
            continue
        x.append(float(np.mean([p[key] for p in pts])))
        j = np.asarray([p["J_ratio"] for p in pts], dtype=float)
        q.append([np.nanmin(j), np.nanmean(j), np.nanmax(j)])
    qa = np.asarray(q).reshape(-1, 3)
    return np.asarray(x), qa[:, 0], qa[:, 1], qa[:, 2]


def plot_learning_curves(
    path: str | Path,
    scenario: str,
    curves: dict[str, list[list[dict[str, float]]]],
    *,
    reference_kind: str = "team optimum",
    learning: dict[str, list[list[dict[str, float]]]] | None = None,
    final: dict[str, list[tuple[float, float]]] | None = None,
) -> list[Path]:
    """The frozen-evaluation J/J* of every learner against training env steps and, when the points
    carry ``wall_time``, against training wall clock (a second panel): per learner one colour, the
    mean over seeds (every point marked; the tables' statistic) and the band from the lowest to the
    highest seed; J/J* = 1 is the reference
    (optimum, or Nash equilibrium as ``reference_kind`` says), on a log axis with plain-number ticks.

    ``curves[label]``: one curve per seed, a list of ``{"env_steps", "J_ratio"[, "wall_time"]}``
    points of the frozen policy. ``learning[label]``: the same for the episodes the learner played
    while learning (probing on), drawn as a faint dashed mean. ``final[label]``: each seed's frozen
    evaluation after training, ``(env_steps, J_ratio)``, drawn as hollow diamonds, and their mean as a
    filled one (the tables' J/J*).
    Written as PNG and SVG; returns the paths.
    """
    learning, final = learning or {}, final or {}
    points = [p for group in (curves, learning) for seeds in group.values() for cv in seeds for p in cv]
    clock = any("wall_time" in p for p in points)
    fig = new_figure((13 if clock else 8, 5.6))
    axes = fig.subplots(1, 2 if clock else 1, sharey=True, squeeze=False)[0]
    colors = {label: f"C{k % 10}" for k, label in enumerate(dict.fromkeys([*curves, *learning]))}
    values = [1.0]
    for ax, key, xlabel in zip(
        axes,
        ("env_steps", "wall_time"),
        ("training env steps", "training wall clock [s] (evaluations excluded)"),
        strict=False,
    ):
        for label, color in colors.items():  # per learner: frozen curve, training episodes, the tables' episodes
            seeds = curves.get(label, [])
            x, q_lo, q_mean, q_hi = _spread(seeds, key) if seeds else (np.zeros(0),) * 4
            if x.size:
                n = f"{len(seeds)} seed{'s' if len(seeds) > 1 else ''}"
                ax.fill_between(x, q_lo, q_hi, color=color, alpha=0.2, lw=0)
                ax.plot(
                    x,
                    q_mean,
                    color=color,
                    lw=1.8,
                    marker="o",
                    ms=4,
                    label=f"{label}: frozen policy, mean of {n} (band: lowest to highest)",
                )
                values += [*q_lo, *q_hi]
            lx, _, l_mean, _ = _spread(learning[label], key) if learning.get(label) else (np.zeros(0),) * 4
            if lx.size:
                lab = f"{label}: its episodes while learning (probing on), mean"
                ax.plot(lx, l_mean, color=color, ls="--", lw=0.9, alpha=0.5, marker=".", ms=3, label=lab)
                values += list(l_mean)
            if key == "env_steps" and final.get(label):
                fx, fy = np.asarray(final[label], dtype=float).T
                ax.plot(fx, fy, ls="none", marker="D", ms=5, mfc="none", color=color)
                lab = f"{label}: the tables' evaluation episodes (each hollow, their mean filled: the tables' J/J*)"
                ax.plot([np.mean(fx)], [np.mean(fy)], ls="none", marker="D", ms=8, color=color, mec="k", label=lab)
                values += list(fy)
        ax.axhline(1.0, color="k", ls=":", lw=1.2, label=reference_label(reference_kind), zorder=5)
        ax.set_xlabel(xlabel)
        ax.set_xlim(left=0)
        ax.grid(True, which="major", color="0.9", lw=0.6)
    v = np.asarray([y for y in values if np.isfinite(y) and y > 0])
    lo, hi = float(v.min()) / 1.05, float(v.max()) * 1.05
    axes[0].set_yscale("log")
    axes[0].set_ylim(lo, hi)
    log_ticks(axes[0], lo, hi)
    axes[0].set_ylabel("J / J*  (log scale; 1 is the reference)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=2 if clock else 1, fontsize="small")
    fig.suptitle(f"Learning curves on {scenario}: the frozen policy's J/J* along training")
    return save_figure(fig, path)


def _robust_limits(
    per_agent: Sequence[np.ndarray], include: Sequence[float] = (), q: float = 0.0
) -> tuple[float, float]:
    """Shared y-limits for one column of small multiples, robust to outliers and to an outlying
    agent: each agent's ``q``-th to ``(100-q)``-th percentile range, the column's range their union, but no wider
    than twice the median agent's extent (an agent beyond is clipped, and its panel says so).
    ``include`` values are always inside; 8% padding."""
    rng = []
    for a in per_agent:
        v = np.ravel(a)[np.isfinite(np.ravel(a))]
        if v.size:
            rng.append(np.percentile(v, [q, 100 - q]))
    r = np.asarray(rng).reshape(-1, 2) if rng else np.zeros((1, 2))
    cap = 2 * max(float(np.median(np.abs(r).max(axis=1))), 1e-12)
    lo, hi = max(float(r[:, 0].min()), -cap), min(float(r[:, 1].max()), cap)
    lo, hi = min([lo, *include]), max([hi, *include])
    pad = 0.08 * (hi - lo or abs(hi) or 1.0)
    return lo - pad, hi + pad


def _mark_clipped(ax: Any, y: np.ndarray, lim: tuple[float, float], unit: str) -> None:
    """Say in the panel when its data leave the (robust) limits, and by how much."""
    y = y[np.isfinite(y)]
    if y.size and (y.max() > lim[1] or y.min() < lim[0]):
        ax.text(
            0.99,
            0.95,
            f"clipped: range [{y.min():.3g}, {y.max():.3g}] {unit}",
            transform=ax.transAxes,
            ha="right",
            va="top",
            fontsize=7,
            color="C3",
        )


def plot_trajectories(
    path: str | Path,
    scenario: str,
    trajectories: dict[str, dict[str, Any]],
    seed: int,
    *,
    reference_kind: str = "team optimum",
) -> list[Path]:
    """Small multiples of every agent's recorded episode (``trajectories[label]``, all of run seed
    ``seed``): one row per agent, three columns sharing their axes: the position with the human's
    reference ``x_d`` and the robots' ``x_d1`` drawn on top; the robots' total force and the human's;
    the cumulative cost over the episode's ``J*`` (ending at J/J*). Axis limits are shared and robust
    to an outlying agent (:func:`_robust_limits`); clipped panels say so. Written as PNG and SVG."""
    labels = list(trajectories)
    ref = trajectories[labels[0]]
    d = ref["x"].shape[1]
    mag = _magnitude(d)
    bar = "" if d == 1 else "|"
    height = 0.3 + 1.45 * len(labels)
    fig = new_figure((11, height), layout=None)  # a regular grid: fixed margins, no layout solve
    axes = fig.subplots(len(labels), 3, sharex=True, squeeze=False)
    fig.subplots_adjust(left=0.08, right=0.99, top=1 - 0.6 / height, bottom=0.45 / height, wspace=0.28, hspace=0.12)
    trs = list(trajectories.values())
    pos = [np.concatenate([mag(tr[k]) for k in ("x", "x_d", "x_d1")]) for tr in trs]
    frc = [np.concatenate([mag(tr["human_force"]), mag(tr["forces"].sum(axis=1))]) for tr in trs]
    cost = [tr["running_cost"] / float(tr["J_star"]) for tr in trs]
    lims = (_robust_limits(pos), _robust_limits(frc, (0.0,)), _robust_limits(cost, (0.0, 1.0)))
    for r, (label, tr) in enumerate(trajectories.items()):
        t = tr["t"]
        ax_x, ax_f, ax_c = axes[r]
        ax_x.plot(t, mag(tr["x"]), color="C0", lw=1.4, label=f"{bar}x{bar} (object)")
        ax_x.plot(t, mag(tr["x_d"]), color="k", ls="--", lw=1.1, label=f"{bar}x_d{bar} (human's reference)", zorder=4)
        ax_x.plot(t, mag(tr["x_d1"]), color="C3", ls=":", lw=1.6, label=f"{bar}x_d1{bar} (robots' reference)", zorder=5)
        f = mag(tr["forces"].sum(axis=1))
        ax_f.step(t[:-1], f, where="post", color="C1", lw=1.1, label="robots' total force")
        ax_f.plot(t, mag(tr["human_force"]), color="0.25", ls="--", lw=0.9, label="human's force")
        c = tr["running_cost"] / float(tr["J_star"])
        ax_c.plot(t, c, color="C2", lw=1.4, label="cumulative cost / J*")
        ax_c.axhline(1.0, color="k", ls=":", lw=1, label=reference_label(reference_kind))
        for ax, y, lim, unit in ((ax_x, pos[r], lims[0], "m"), (ax_f, frc[r], lims[1], "N"), (ax_c, c, lims[2], "")):
            ax.set_ylim(*lim)
            _mark_clipped(ax, y, lim, unit)
            ax.grid(True, color="0.92", lw=0.5)
        ax_x.set_ylabel(f"{label}\n{bar}x{bar} [m]", fontsize=8)
        ax_f.set_ylabel(f"{bar}force{bar} [N]", fontsize=8)
        ax_c.set_ylabel("cum. cost / J* [1]", fontsize=8)
        ax_c.text(0.02, 0.9, f"J/J* = {c[-1]:.4g}", transform=ax_c.transAxes, fontsize=8, va="top")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    for ax, loc in zip(axes[0], ("upper right", "upper right", "lower right"), strict=True):
        ax.legend(fontsize=6.5, loc=loc, ncol=1)
    fig.suptitle(f"{scenario}: the last evaluation episode of seed {seed}, one row per agent (shared axes)")
    return save_figure(fig, path)


# ----------------------------------------------------------------------------------------------- the paper
def paper_figures(
    res: dict[str, Any], scenario: str, out: str | Path, optimum: dict[str, np.ndarray] | None = None
) -> list[Path]:
    """Figs 3-6 of the paper for one ADP run (:func:`train.reproduce.run_scenario`'s result), as
    PNGs in ``out``; ``optimum`` adds the optimum's forces (Fig. 6) and value levels (Fig. 4)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    horizon = res["n_steps"] * res["dt"]
    traces = res["traces"]
    t_run = np.concatenate([e * horizon + tr["t"] for e, tr in enumerate(traces)])
    bounds = [e * horizon for e in range(1, len(traces))]

    def marks(ax: Any) -> None:  # episode boundaries, dotted
        for b in bounds if len(bounds) <= 60 else []:
            ax.axvline(b, color="0.85", lw=0.5, ls=":")

    run = (t_run, traces, horizon, marks)
    return [
        _save(_fig3(run, scenario), out / "fig3_W1_V1.png"),
        _save(_fig4(run, scenario, res["agent"].n, optimum), out / "fig4_W2.png"),
        _save(_fig5(res, scenario), out / "fig5_states.png"),
        _save(_fig6(res, scenario, optimum), out / "fig6_forces.png"),
    ]


def _fig3(run: tuple[Any, ...], scenario: str) -> Any:
    """W1 and V1 (copy 0) over the run."""
    t_run, traces, horizon, marks = run
    W1 = np.concatenate([tr["W1"][:, 0] for tr in traces])
    V1 = np.concatenate([tr["V1"][:, 0] for tr in traces])
    fig = new_figure((8, 6), layout=None)
    axes = fig.subplots(2, 1, sharex=True)
    axes[0].plot(t_run, W1.reshape(len(t_run), -1), lw=0.6)
    axes[0].set_ylabel(r"$\hat W_1$ entries")
    axes[1].plot(t_run, V1.reshape(len(t_run), -1), lw=0.6)
    axes[1].set_ylabel(r"$\hat V_1$ entries")
    axes[1].set_xlabel(f"time over the run [s] ({len(traces)} episodes of {horizon:g} s)")
    for ax in axes:
        marks(ax)
    fig.suptitle(f"Fig. 3: observer NN weights, {scenario}")
    return fig


def _fig4(run: tuple[Any, ...], scenario: str, n: int, optimum: dict[str, np.ndarray] | None) -> Any:
    """W2 (copy 0), with the optimum's P in the basis (20) as dashed levels when known."""
    t_run, traces, _, marks = run
    W2 = np.concatenate([tr["W2"][:, 0] for tr in traces])
    fig = new_figure((8, 4), layout=None)
    ax = fig.subplots()
    a, b = np.triu_indices(n)
    labels = [f"$z_{i + 1}^2$" if i == j else f"$z_{i + 1} z_{j + 1}$" for i, j in zip(a, b, strict=True)]
    lines = ax.plot(t_run, W2, lw=0.8, label=labels)
    if len(lines) <= 10:
        ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8, title="basis (20)")
    if optimum is not None and "W2_star" in optimum:
        for ln, w in zip(lines, optimum["W2_star"], strict=True):
            ax.axhline(w, color=ln.get_color(), lw=0.6, ls="--")
    marks(ax)
    ax.set_xlabel(f"time over the run [s] ({len(traces)} episodes)")
    ax.set_ylabel(r"$\hat W_2$ entries")
    ax.set_yscale("symlog", linthresh=1e-2)
    ax.set_title(f"Fig. 4: critic weights, {scenario} (dashed: the optimum's P in the basis (20))")
    return fig


def _fig5(res: dict[str, Any], scenario: str) -> Any:
    """The states and the observer's estimates in the last episode."""
    tr, z = res["trace"], res["states"]
    t = tr["t"]
    zh = tr["zhat"][:, 0]
    n, d = res["agent"].n, res["agent"].dim
    k = (n - 2 * d) // 2
    # Short y-labels (symbol and unit) so the four stacked labels do not overlap; what each state
    # is goes in a small title above the panel.
    names: Sequence[tuple[str, str, int, int]] = [
        (r"$\dot x$ [m/s]", "object velocity", 0, 0),
        (r"$x$ [m]", "object position", d, d),
        (r"$w$ [m]", "human's reference (hidden)", 2 * d, 2 * d),
        (r"$w_1$ [m]", r"$x_{d1}$ with $V_2 = 1$", 2 * d + k, z.shape[1] - k),
    ]
    fig = new_figure((8, 8), layout=None)
    axes = fig.subplots(4, 1, sharex=True)
    for ax, (label, what, i_hat, i_true) in zip(axes, names, strict=True):
        ax.plot(t, z[:, i_true], label="true", lw=1.2)
        ax.plot(t, zh[:, i_hat], "--", label="estimate", lw=1.2)
        ax.set_ylabel(label)
        ax.set_title(what, loc="left", fontsize=8, color="0.3", pad=2)
    fig.align_ylabels(axes)
    axes[0].legend(loc="upper right")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"Fig. 5: states and observer estimates, last episode, {scenario}")
    return fig


def _fig6(res: dict[str, Any], scenario: str, optimum: dict[str, np.ndarray] | None) -> Any:
    """The robots' forces in the last episode, with the optimum's."""
    tr, agent = res["trace"], res["agent"]
    t, f, d = tr["t"], tr["force"][:-1], agent.dim
    fig = new_figure((8, 4), layout=None)
    ax = fig.subplots()
    for i in range(f.shape[1]):
        (ln,) = ax.plot(t[:-1], f[:, i], label=f"$f_{i + 1}$ (ADP, $R_{i + 1}$ = {agent.R[i // d]:g})", lw=1.2)
        if optimum is not None:
            ax.plot(t[:-1], optimum["force"][:, i], ls=":", color=ln.get_color(), label=f"$f_{i + 1}^*$ (optimum)")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("force [N]")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"Fig. 6: the robots' forces, last episode, {scenario}")
    return fig


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)[0]


def plot_adp_comparison(
    curves: dict[str, Sequence[float]],
    frozen: dict[str, float],
    path: str | Path,
    scenario: str = "paper",
    notes: dict[str, str] | None = None,
    *,
    seed: int | None = None,
) -> list[Path]:
    """J/J* per episode of each ADP agent's online run (one line per agent, log y, the optimum line
    at 1), and each agent's frozen J/J* after the run as a star one episode to the right of its
    curve. It plots one run per agent, of ``seed``, and says so in its title (a table of means over
    seeds is a different statistic). ``notes`` adds a few words per agent to its legend entry (its
    budget, say). Writes PNG and SVG (:func:`save_figure`)."""
    fig = new_figure((8, 5.5))
    ax = fig.subplots()
    values = [v for c in curves.values() for v in c] + list(frozen.values())
    finite = [v for v in values if np.isfinite(v) and v > 0]
    lo, hi = min([*finite, 1.0]), max([*finite, 1.0])
    notes = notes or {}
    for i, (name, curve) in enumerate(curves.items()):
        c = f"C{i}"
        x = np.arange(1, len(curve) + 1)
        note = f", {notes[name]}" if name in notes else ""
        ax.plot(x, curve, color=c, lw=1.2, marker="o", ms=2.5, label=f"{name}{note}")
        if name in frozen:
            ax.plot(
                [len(curve) + 1],
                [frozen[name]],
                color=c,
                marker="*",
                ms=12,
                ls="none",
                label=f"{name} frozen after the run: {frozen[name]:.7g}",
            )
    ax.axhline(1.0, color="k", ls=":", lw=1.0, label=reference_label("optimum"))
    ax.set_yscale("log")
    ax.set_ylim(lo / 1.05, hi * 1.05)
    log_ticks(ax, lo / 1.05, hi * 1.05)
    ax.set_xlabel("episode of the online run (the agent keeps what it learned across episodes)")
    ax.set_ylabel("J / J* per episode [1] (log scale)")
    ax.grid(True, which="major", axis="y", color="0.9", lw=0.6)
    fig.legend(fontsize=7.5, loc="outside lower center", ncol=2)
    run = "one run" if seed is None else f"one run, seed {seed}"
    ax.set_title(f"The ADP agents learning on {scenario} ({run})\nJ/J* per episode; stars: frozen, after the run")
    return save_figure(fig, path, dpi=110)
