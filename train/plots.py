"""Every figure the ``hmrc`` subcommands draw, on Agg canvases (no global pyplot state, no display).

* :func:`plot_trajectory`: one recorded episode (``hmrc evaluate``'s ``trajectory.png``);
* :func:`plot_learning_curves`, :func:`plot_trajectories`: the benchmark's ``plots/`` (every agent
  on one scenario);
* :func:`paper_figures`: Figs 3-6 of the paper (``hmrc reproduce``).

A recorded trajectory is the dict of :func:`train.evaluate.run_episode` (``record=True``): ``t``,
``x``, ``x_d``, ``x_d1`` ``(T+1, dim)``, ``forces (T, N, dim)``, ``human_force (T+1, dim)``,
``running_cost (T+1,)``, plus ``J_star``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["new_figure", "paper_figures", "plot_learning_curves", "plot_trajectories", "plot_trajectory"]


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
    ax_c.plot(t, traj["running_cost"], label="running cost")
    ax_c.axhline(traj["J_star"], color="k", ls=":", label="J* (episode optimum)")
    ax_c.set_ylabel("cost")
    ax_c.set_xlabel("time [s]")
    ax_c.legend(fontsize="small")
    J = traj["running_cost"][-1]
    fig.suptitle(f"{title}: seed {traj.get('seed')}, J = {J:.6g}, J/J* = {J / traj['J_star']:.6f}")
    fig.savefig(path, dpi=100)


# ----------------------------------------------------------------------------------------------- benchmark
def plot_learning_curves(path: str | Path, scenario: str, curves: dict[str, list[list[dict[str, float]]]]) -> None:
    """J/J* against training env steps: ``curves[label]`` holds one curve per seed (a list of
    ``{"env_steps", "J_ratio"}`` points), drawn thin; the mean over seeds bold."""
    fig, (ax,) = _stacked(1, 4.5)
    for k, (label, seeds) in enumerate(curves.items()):
        color = f"C{k}"
        for cv in seeds:
            ax.plot([p["env_steps"] for p in cv], [p["J_ratio"] for p in cv], color=color, lw=0.6, alpha=0.4)
        n = min(len(cv) for cv in seeds)
        steps = [seeds[0][i]["env_steps"] for i in range(n)]
        mean = [float(np.nanmean([cv[i]["J_ratio"] for cv in seeds])) for i in range(n)]
        ax.plot(steps, mean, color=color, lw=2, marker="o", ms=3, label=f"{label} (mean of {len(seeds)} seeds)")
    ax.axhline(1.0, color="k", ls=":", lw=1, label="optimum")
    ax.set_yscale("log")
    ax.set_xlabel("training env steps")
    ax.set_ylabel("J / J*")
    ax.set_title(f"Learning curves on {scenario}")
    ax.legend(fontsize="small")
    fig.savefig(path, dpi=100)


def plot_trajectories(path: str | Path, scenario: str, trajectories: dict[str, dict[str, Any]], seed: int) -> None:
    """Every agent's recorded episode (``trajectories[label]``, all of run seed ``seed``): position
    with both references (of the first), the robots' total force, the running cost against J*."""
    fig, (ax_x, ax_f, ax_c) = _stacked(3, 9)
    ref = next(iter(trajectories.values()))
    t = ref["t"]
    mag = _magnitude(ref["x"].shape[1])
    d = ref["x"].shape[1]
    ax_x.plot(t, mag(ref["x_d"]), color="k", ls="--", lw=1, label="x_d (human)")
    ax_x.plot(t, mag(ref["x_d1"]), color="k", ls=":", lw=1, label="x_d1 (robots)")
    for k, (label, tr) in enumerate(trajectories.items()):
        color = f"C{k % 10}"
        ax_x.plot(tr["t"], mag(tr["x"]), color=color, lw=1.2, label=label)
        ax_f.step(tr["t"][:-1], mag(tr["forces"].sum(axis=1)), where="post", color=color, lw=1)
        ax_c.plot(tr["t"], tr["running_cost"], color=color, lw=1.2)
    ax_c.axhline(float(ref["J_star"]), color="k", ls=":", lw=1, label="J* (optimum)")
    ax_x.set_ylabel("position [m]" if d == 1 else "|position| [m]")
    ax_f.set_ylabel("total robot force [N]" if d == 1 else "|total robot force| [N]")
    ax_c.set_ylabel("running cost")
    ax_c.set_xlabel("time [s]")
    ax_x.legend(fontsize="small", ncol=3)
    ax_c.legend(fontsize="small")
    ax_x.set_title(f"{scenario}: the last evaluation episode of seed {seed}, every agent")
    fig.savefig(path, dpi=100)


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
    names: Sequence[tuple[str, int, int]] = [
        (r"$\dot x$ [m/s]", 0, 0),
        (r"$x$ [m]", d, d),
        (r"$w$ (human's reference, hidden) [m]", 2 * d, 2 * d),
        (r"$w_1$ ($x_{d1}$ with $V_2 = 1$) [m]", 2 * d + k, z.shape[1] - k),
    ]
    fig = new_figure((8, 8), layout=None)
    axes = fig.subplots(4, 1, sharex=True)
    for ax, (label, i_hat, i_true) in zip(axes, names, strict=True):
        ax.plot(t, z[:, i_true], label="true", lw=1.2)
        ax.plot(t, zh[:, i_hat], "--", label="estimate", lw=1.2)
        ax.set_ylabel(label)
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
    fig.savefig(path, dpi=110)
    return path
