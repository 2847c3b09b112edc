"""The results folder's report: statistics per scenario and agent, the Markdown tables, the CSVs,
``README_table.md``, ``index.html`` (:mod:`train.benchmark.page`), ``config.yaml`` and
``versions.json`` (see :mod:`train.benchmark`)."""

from __future__ import annotations

import datetime
import json
import math
import os
import platform
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from train.benchmark.page import write_page
from train.benchmark.plan import TRAIN_SEED_OFFSET, Cell, hmrc_version
from train.benchmark.plots import plot_all
from train.benchmark.store import load_result
from train.common import atomic_write, jsonable, versions, write_csv

__all__ = ["git_state", "render_overview", "render_tables", "summarise", "write_report"]


def summarise(cells: Sequence[Cell], results: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """One dict per (scenario, entry), in plan order: the numbers of the tables (see the module
    docstring). ``results`` maps cell keys to results; missing cells are counted, not guessed."""
    from train.stats import bootstrap_ci

    groups: dict[tuple[str, str], list[Cell]] = {}
    for c in cells:
        groups.setdefault((c.scenario, c.entry), []).append(c)
    out = []
    for (sc, entry), cs in groups.items():
        done = [results[c.key] for c in cs if c.key in results]
        evals = [[r for r in res["rows"] if r["phase"] == "eval"] for res in done]
        ratios = [r["J_ratio"] for rows in evals for r in rows]
        seed_scores = [float(np.mean([r["score"] for r in rows])) for rows in evals if rows]
        # A seed's episodes all equal (deterministic scenario and agent): they are one sample, not several.
        same = all(len({r["J"] for r in rows}) == 1 for rows in evals if rows) and any(len(rows) > 1 for rows in evals)
        s_mean, s_lo, s_hi = bootstrap_ci(seed_scores)
        j_mean = float(np.mean(ratios)) if ratios else math.nan
        c0 = cs[0]
        out.append(
            {
                "scenario": sc,
                "agent": entry,
                "learner": c0.learner,
                "seeds": len(done),
                "missing": len(cs) - len(done),
                "episodes": len(ratios),
                "J_ratio_mean": j_mean,
                "score_mean": s_mean,
                "score_ci_low": s_lo,
                "score_ci_high": s_hi,
                "train_env_steps": float(np.mean([d["train_env_steps"] for d in done])) if done else math.nan,
                "wall_time": float(np.mean([d["wall_time"] for d in done])) if done else math.nan,
                "train_wall_time": float(np.mean([d["train_wall_time"] for d in done])) if done else math.nan,
                "diverged": sum(bool(d.get("diagnostics", {}).get("diverged")) for d in done),
                "premise": sorted({str(p) for d in done if (p := d.get("diagnostics", {}).get("premise"))}),
                "identical_episodes": bool(same),
            }
        )
    return out


def _num(x: float, digits: int) -> str:
    if x is None or not math.isfinite(x):
        return "—"
    if abs(x) >= 1e4:
        return f"{x:.3g}"
    return f"{round(x, digits) + 0.0:.{digits}f}"  # + 0.0: a rounding-level -1e-14 prints as 0.000, not -0.000


def _budget(c: Cell) -> str:
    if c.learner == "online":
        frozen = "then evaluated frozen" if c.freeze else "learning on during evaluation"
        return f"{c.train_episodes} online-learning episodes, {frozen}"
    if c.learner == "sb3" and c.sb3:
        return f"{c.sb3['algo'].upper()} ({c.sb3['mode']}), a budget of {c.sb3['timesteps']:,} env steps"
    return ""


def render_tables(
    cells: Sequence[Cell], results: dict[str, dict[str, Any]], *, wall_time: bool = True
) -> dict[str, str]:
    """The Markdown table of each scenario (``wall_time=False`` leaves out the one column that is
    not deterministic)."""
    rows = summarise(cells, results)
    by_cell = {(c.scenario, c.entry): c for c in cells}
    tables: dict[str, str] = {}
    for sc in dict.fromkeys(r["scenario"] for r in rows):
        sub = [r for r in rows if r["scenario"] == sc]
        c0 = by_cell[(sc, sub[0]["agent"])]
        head = ["agent", "J/J* (mean)", "score [95% bootstrap CI]", "train steps", "seeds x episodes"]
        if wall_time:
            head.insert(4, "wall [s]")
        lines = [f"### {sc}", ""]
        if c0.overrides:
            lines += [f"Overrides: `{json.dumps(c0.overrides, default=repr)}`", ""]
        lines += ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|"]
        notes, budgets = [], []
        for r in sub:
            score = _num(r["score_mean"], 3)
            if math.isfinite(r["score_ci_low"]):
                score += f" [{_num(r['score_ci_low'], 3)}, {_num(r['score_ci_high'], 3)}]"
            steps = f"{int(r['train_env_steps']):,}" if r["learner"] != "none" and r["seeds"] else "—"
            n = r["episodes"] // max(1, r["seeds"])
            samples = f"{r['seeds']} seeds (deterministic)" if r["identical_episodes"] else f"{r['seeds']} x {n}"
            cols = [f"`{r['agent']}`", _num(r["J_ratio_mean"], 4), score, steps, samples]
            if wall_time:
                cols.insert(4, _num(r["wall_time"], 2))
            lines.append("| " + " | ".join(cols) + " |")
            budget = _budget(by_cell[(sc, r["agent"])])
            if budget:
                budgets.append(f"`{r['agent']}` {budget}")
            if r["diverged"]:
                notes.append(f"`{r['agent']}`: learning diverged in {r['diverged']} of {r['seeds']} seeds.")
            if r["missing"]:
                notes.append(f"`{r['agent']}`: {r['missing']} cell(s) missing (failed or not run).")
        if budgets:
            notes.insert(0, "Budgets: " + "; ".join(budgets) + ".")
        if notes:
            lines += [""] + [f"- {n}" for n in notes]
        tables[sc] = "\n".join(lines) + "\n"
    return tables


def render_overview(cells: Sequence[Cell], results: dict[str, dict[str, Any]]) -> str:
    """The "J/J* on every scenario" table: one row per agent, one column per scenario (the same
    means as the per-scenario tables; columns scored against the Nash equilibrium say so)."""
    from train.benchmark.plots import reference_kind

    rows = summarise(cells, results)
    scen = list(dict.fromkeys(r["scenario"] for r in rows))
    first = {c.scenario: c for c in reversed(cells)}
    head = [s + (" (vs Nash)" if reference_kind(first[s]) == "Nash equilibrium" else "") for s in scen]
    J = {(r["agent"], r["scenario"]): r["J_ratio_mean"] for r in rows}
    seeds = sorted({c.seed for c in cells})
    span = f"seeds {seeds[0]}–{seeds[-1]}" if len(seeds) > 1 else f"seed {seeds[0]}"
    lines = [
        "### J/J* on every scenario",
        "",
        f"Mean J/J* over {len(seeds)} seeds ({span}) x {cells[0].episodes} evaluation episodes per agent and "
        "scenario (1 is optimal).",
        "",
        "| agent | " + " | ".join(head) + " |",
        "|---|" + "---:|" * len(scen),
    ]
    for a in dict.fromkeys(r["agent"] for r in rows):
        lines.append(f"| `{a}` | " + " | ".join(_num(J.get((a, s), math.nan), 4) for s in scen) + " |")
    lines += _above_zero(rows)
    return "\n".join(lines) + "\n"


def _above_zero(rows: list[dict[str, Any]]) -> list[str]:
    """Why each agent that scores worse than ``zero`` (no robot force) on a scenario does: what the
    run recorded (diverged seeds, a learner's premise given up) and the entry's ``above_zero`` note."""
    from train.benchmark.plan import entry_notes

    zero = {r["scenario"]: r["J_ratio_mean"] for r in rows if r["agent"] == "zero"}
    notes, out = entry_notes(), []
    for a in dict.fromkeys(r["agent"] for r in rows):
        worse = [r for r in rows if r["agent"] == a and r["J_ratio_mean"] > zero.get(r["scenario"], math.inf)]
        if a == "zero" or not worse:
            continue
        where = ", ".join(f"`{r['scenario']}` ({_num(r['J_ratio_mean'], 4)})" for r in worse)
        why = [f"diverged in {r['diverged']} seed(s) on `{r['scenario']}`" for r in worse if r["diverged"]]
        why += [p for r in worse for p in r["premise"]]
        why += [notes[a]] if a in notes else []
        out.append(f"- `{a}` is above `zero` on {where}: {'; '.join(why) if why else 'no reason recorded'}.")
    return ["", "Worse than no robot force, and why:", "", *out] if out else []


def git_state(path: str | Path | None = None) -> dict[str, Any]:
    """The code's git state for ``versions.json``: ``commit`` (HEAD's hash) and ``dirty`` (tracked
    files differ from it), of the checkout holding ``path`` (default: this package's); both None
    outside a git checkout or without git."""
    import subprocess

    where = Path(path) if path is not None else Path(__file__).resolve().parent
    try:

        def git(*args: str) -> str:
            return subprocess.run(
                ["git", "-C", str(where), *args], capture_output=True, text=True, check=True, timeout=30
            ).stdout.strip()

        commit = git("rev-parse", "HEAD")
        dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    return {"commit": commit, "dirty": dirty}


def _machine() -> str:
    return f"{platform.platform()} ({platform.machine()}), {os.cpu_count()} CPUs, Python {platform.python_version()}"


def write_report(
    out: str | Path,
    cells: Sequence[Cell],
    *,
    command: str = "hmrc benchmark",
    options: dict[str, Any] | None = None,
    plots: bool = True,
) -> str:
    """Write the results folder from the finished cells of ``cells`` (see the module docstring);
    returns the text of ``README_table.md``."""
    out = Path(out)
    results = {c.key: r for c in cells if (r := load_result(out / "cells", c)) is not None}
    episodes, curves = [], []
    for c in cells:
        if c.key not in results:
            continue
        res = results[c.key]
        lab = {"cell": c.key, "cell_seed": c.seed}
        episodes += [{**lab, **r} for r in res["rows"]]
        curves += [{**lab, **p} for p in res["learning_curve"]]
    if episodes:
        write_csv(out / "episodes.csv", episodes)
    if curves:
        write_csv(out / "learning_curves.csv", curves)
    summary = summarise(cells, results)
    if summary:
        write_csv(out / "summary.csv", summary)
    tables = render_tables(cells, results)
    (out / "tables").mkdir(exist_ok=True)
    for sc, text in tables.items():
        atomic_write(out / "tables" / f"{sc}.md", text)
    date = datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    header = f"Generated by `{command}` on {date}, machine: {_machine()}, hmrc {hmrc_version()}."
    legend = (
        "J/J*: mean over every evaluation episode of its cost over the episode's optimum (1 is optimal). "
        "Score: (J_zero - J)/(J_zero - J*) (1 optimal, 0 no help; at most 1), the mean of the seeds' mean "
        "scores and its 95% bootstrap percentile interval over seeds (inside the seeds' range, so never "
        "above 1). Train steps, wall: means per cell. Plots show the same means. "
        "'N seeds (deterministic)': each seed's evaluation episodes were identical, so N samples."
    )
    overview = [render_overview(cells, results)] if results else []
    readme = "\n".join([header, "", legend, "", *overview, *tables.values()])
    atomic_write(out / "README_table.md", readme)
    config = {
        "command": command,
        "options": options or {},
        "resolved": _resolved(cells),
        "cells": [{"key": c.key, **c.to_dict()} for c in cells],
    }
    atomic_write(out / "config.yaml", yaml.safe_dump(jsonable(config), sort_keys=False))
    atomic_write(out / "versions.json", json.dumps({**versions(), "git": git_state()}, indent=2) + "\n")
    if plots:
        plot_all(out / "plots", cells, results)
    write_page(out, readme, list(tables))
    return readme


def _resolved(cells: Sequence[Cell]) -> dict[str, Any]:
    """The plan in a few lines: what the preset and the options resolved to."""
    if not cells:
        return {}
    return {
        "agents": {c.entry: {"agent": c.agent, "learner": c.learner, "kwargs": c.kwargs, "sb3": c.sb3} for c in cells},
        "scenarios": list(dict.fromkeys(c.scenario for c in cells)),
        "seeds": sorted({c.seed for c in cells}),
        "episodes": cells[0].episodes,
        "train_episodes": max(c.train_episodes for c in cells),
        "train_seed_offset": TRAIN_SEED_OFFSET,
        "overrides": cells[0].overrides,
        "n_cells": len(cells),
    }
