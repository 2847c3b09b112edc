"""Rerun the paper's simulation (section 5) with the NN-observer ADP agent: ``hmrc reproduce``.

Command line::

    hmrc reproduce                                   # paper_printed and paper, 50 episodes, 1-4 min
    hmrc reproduce --episodes 1 --out runs/repro-1   # the paper's single run
    hmrc reproduce --config tuned --scenario paper   # the tuned configuration only on paper
    hmrc reproduce --variant printed                 # eqs (13), (17), (18) exactly as printed

For each scenario (default ``paper_printed``, the paper's A as printed, and ``paper``, the
physical A; docs/design.md ("Errata")) one :class:`agents.adp.ADPAgent` learns online over ``--episodes``
episodes (the env resets, the agent keeps its weights), then the script writes, into
``OUT/<scenario>/``:

* ``fig3_W1_V1.png``: W1 and V1 over the whole run (Fig. 3), episode boundaries dotted;
* ``fig4_W2.png``: the critic weights W2 (Fig. 4), with the optimum's ``P`` read in the basis (20);
* ``fig5_states.png``: the states and the observer's estimates in the last episode (Fig. 5),
  including the human's hidden reference ``w``;
* ``fig6_forces.png``: the two robots' forces in the last episode (Fig. 6), with the optimum's;

then, on ``paper`` (:func:`compare_adp`; skipped with ``--no-compare``), ``OUT/adp_comparison.png``
and ``.svg``: J/J* per episode of ``adp``, ``adp_tuned`` and ``adp_q``, each run online for
``--episodes`` episodes (``adp`` is the run above when it used the default configuration;
``adp_q`` has its default budget, 24 episodes, and plays frozen after it), the optimum line at 1
and each agent's frozen J/J* after the run as a star; and ``OUT/metrics.json``: per scenario
``J`` (last episode), ``J_star``, ``J_zero``, ``J_ratio = J / J*``,
``score = (J_zero - J) / (J_zero - J*)``, the per-episode ``J`` and ``J_ratio`` over the
training episodes, the final observer output error, the forces' RMS and peak
and whether ``f1 < f2`` as the paper claims for ``R1 > R2`` (by RMS over the last episode;
``None``, printed "undetermined", when both RMS are below :data:`FORCE_RESOLUTION` newtons, where
the comparison would only compare round-off),
divergence, and wall time; under ``adp_comparison`` the curves and frozen J/J* of the figure.
``J*`` and ``J_zero`` come from :func:`hmrc_env.optimum.reference`; episodes run through
:func:`train.evaluate.run_episode` and the figures are drawn by :func:`train.plots.paper_figures`
and :func:`train.plots.plot_adp_comparison`.

Seeding: the env and the agent are reset with ``--seed`` at the first episode and ``None``
afterwards (the env's generator continues), so a run is reproducible from ``--seed``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.adp import CONFIGS, MODES, VARIANTS, ADPAgent
from agents.base import EnvConfig
from hmrc_env import parallel_env, scenario_names
from hmrc_env.optimum import score
from train.common import atomic_write, jsonable
from train.evaluate import episode_reference, run_episode
from train.plots import paper_figures, plot_adp_comparison

DEFAULT_SCENARIOS = ("paper_printed", "paper")
#: The ADP agent's keyword arguments by default (the paper's configuration and equations, one learner).
DEFAULT_AGENT = {"config": "paper", "variant": "corrected", "mode": "centralised"}
#: [N] Forces whose RMS are both below this are too small to compare (f1 < f2 is then undetermined):
#: a robot pushing 1e-23 N is not pushing; the paper's forces are of order 1-10 N.
FORCE_RESOLUTION = 1e-6


def forces_ordered(rms: np.ndarray, resolution: float = FORCE_RESOLUTION) -> bool | None:
    """Whether ``f1 < f2`` by RMS: ``None`` (undetermined) with fewer than two forces or when both
    RMS are below ``resolution`` newtons."""
    if rms.size < 2 or max(rms[0], rms[1]) < resolution:
        return None
    return bool(rms[0] < rms[1])


def _optimal_rollout(scenario: str, seed: int) -> dict[str, np.ndarray]:
    """The optimum's (applied) forces ``(T, N dim)`` and states on the same episode, for the figures
    (privileged oracle)."""
    from agents.optimum import OptimumAgent

    env = parallel_env(scenario)
    tr = run_episode(env, OptimumAgent(), seed, record=True)["trajectory"]
    return {"force": tr["forces"].reshape(len(tr["forces"]), -1), "z": tr["z"]}


def run_scenario(scenario: str, episodes: int, seed: int, agent_kwargs: dict[str, Any]) -> dict[str, Any]:
    """Train one ADP agent online on ``scenario``; return the metrics and what the figures need."""
    env = parallel_env(scenario)
    config = EnvConfig.from_env(env)
    agent = ADPAgent(**agent_kwargs)
    J_ep, ratio_ep, score_ep, traces = [], [], [], []
    wall = 0.0
    states = np.zeros((0, 0))
    for e in range(episodes):
        last = e == episodes - 1
        ep = run_episode(env, agent, seed if e == 0 else None, config=config, record=last)
        J = ep["J"]
        wall += ep["wall"]
        if last:
            states = ep["trajectory"]["z"]
        ref = episode_reference(env)
        J_ep.append(J)
        ratio_ep.append(ref.ratio(J))
        score_ep.append(score(J, ref))
        tr = agent.trace()
        stride = max(1, len(tr["t"]) // 200)  # keep ~200 points per episode for Figs 3-4
        traces.append({k: tr[k][::stride] for k in ("t", "W1", "V1", "W2")})
    tr = agent.trace()
    diag = agent.diagnostics()
    f = tr["force"][:-1]
    rms = np.sqrt(np.mean(f * f, axis=0))
    peak = np.max(np.abs(f), axis=0)
    steps = episodes * config.n_steps
    metrics = {
        "scenario": scenario,
        "episodes": episodes,
        "J": J_ep[-1],
        "J_star": ref.J_star,
        "J_zero": ref.J_zero,
        "J_ratio": ratio_ep[-1],
        "score": score_ep[-1],
        "episode_J": J_ep,
        "episode_J_ratio": ratio_ep,
        "episode_score": score_ep,
        "final_output_error": float(np.max(tr["ytilde_norm"][-1])),
        "mean_output_error_last_episode": float(np.nanmean(tr["ytilde_norm"])),
        "force_rms": rms.tolist(),
        "force_peak": peak.tolist(),
        "f1_lt_f2": forces_ordered(rms),
        "force_rms_ratio_f2_f1": float(rms[1] / rms[0]) if forces_ordered(rms) is not None and rms[0] > 0 else None,
        "diverged": diag["diverged"],
        "divergence": diag["divergence"],
        "wall_time_s": wall,
        "env_steps_per_s": steps / wall,
        "wall_s_per_simulated_s": wall / (steps * config.dt),
        "final_W2": tr["W2"][-1].tolist(),
        "gain_error": _gain_error(agent, env.episode_params),
    }
    return {
        "metrics": metrics,
        "trace": tr,
        "traces": traces,
        "states": np.array(states),
        "agent": agent,
        "dt": config.dt,
        "n_steps": config.n_steps,
    }


# ------------------------------------------------------------------------------------------------ ADP agents
#: The scenario of the comparison figure, and its file (PNG and SVG) under ``OUT``.
COMPARE_SCENARIO = "paper"
COMPARE_FIGURE = "adp_comparison.png"


def online_ratios(
    agent: Any, scenario: str, episodes: int, seed: int, overrides: dict[str, Any] | None = None
) -> list[float]:
    """J/J* of every episode of one online run: the env and ``agent`` reset with ``seed`` at the first
    episode and ``None`` afterwards, the agent keeping what it learned (as :func:`run_scenario`)."""
    env = parallel_env(scenario, **(overrides or {}))
    config = EnvConfig.from_env(env)
    ratios = []
    for e in range(episodes):
        J = run_episode(env, agent, seed if e == 0 else None, config=config)["J"]
        ratios.append(episode_reference(env).ratio(J))
    return ratios


def frozen_ratio(agent: Any, scenario: str, seed: int, overrides: dict[str, Any] | None = None) -> float:
    """J/J* of one episode with learning off (``agent.learning = False``: no probing, no update) on a
    fresh env reset with ``seed``."""
    agent.learning = False
    env = parallel_env(scenario, **(overrides or {}))
    J = run_episode(env, agent, seed)["J"]
    return episode_reference(env).ratio(J)


def compare_adp(
    episodes: int,
    seed: int,
    *,
    adp_run: tuple[list[float], ADPAgent] | None = None,
    adp_q_kwargs: dict[str, Any] | None = None,
    overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """``adp``, ``adp_tuned`` and ``adp_q`` on :data:`COMPARE_SCENARIO`: J/J* of every episode of an
    online run of ``episodes`` episodes each, then frozen (:func:`frozen_ratio`).

    ``adp_run`` (the per-episode J/J* and the agent of a :func:`run_scenario` run of the paper's
    configuration on that scenario) is reused instead of running ``adp`` again. ``adp_q`` gets its
    default budget (``episodes_per_step x improvements`` = 6 x 4 = 24 episodes), or ``adp_q_kwargs``;
    after its last improvement it stops learning by itself and plays frozen for the rest of the run.
    """
    from agents.adp_q import ADPQAgent

    sc = COMPARE_SCENARIO
    agents: dict[str, Any] = {}
    curves: dict[str, list[float]] = {}
    if adp_run is not None:
        curves["adp"], agents["adp"] = list(adp_run[0]), adp_run[1]
    for name, make in (
        ("adp", lambda: ADPAgent(config="paper")),
        ("adp_tuned", lambda: ADPAgent(config="tuned")),
        ("adp_q", lambda: ADPQAgent(**(adp_q_kwargs or {}))),
    ):
        if name not in curves:
            agents[name] = make()
            curves[name] = online_ratios(agents[name], sc, episodes, seed, overrides)
    q = agents["adp_q"]
    frozen = {name: frozen_ratio(agent, sc, seed, overrides) for name, agent in agents.items()}
    return {
        "scenario": sc,
        "episodes": episodes,
        "seed": seed,
        "episode_J_ratio": curves,
        "frozen_J_ratio": frozen,
        "adp_q_training_episodes": q.episodes_per_step * q.improvements,
    }


# ----------------------------------------------------------------------------------------------- figures
def _optimum_W2(scenario: str, n: int) -> np.ndarray | None:
    """The optimum's value ``z0' P0 z0`` written in the basis (20): ``W2* = [P_aa or 2 P_ab]``."""
    try:
        from hmrc_env import model
        from hmrc_env.lq import finite_horizon_lqr

        p = parallel_env(scenario).params
        P0 = finite_horizon_lqr(model.sampled_systems(p), p.n_steps, p)[1][0]
    except Exception:  # the figure is still drawn without the reference levels
        return None
    if P0.shape != (n, n):  # the agent's state has another size than the model's (k1 != k2)
        return None
    a, b = np.triu_indices(n)
    return np.where(a == b, 1.0, 2.0) * P0[a, b]


# ----------------------------------------------------------------------------------------------- command line
def _gain_error(agent: ADPAgent, p: Any) -> float:
    """``||K_hat - K*|| / ||K*||``: the gain the final weights imply against the continuous-time
    optimum of the true model (docs/design.md ("Scores"))."""
    from hmrc_env.lq import lqr
    from hmrc_env.model import continuous_system

    cs = continuous_system(p)
    K_star, _ = lqr(cs.A, cs.B, cs.Q_z, cs.R)
    return float(np.linalg.norm(agent.implied_gain() - K_star) / np.linalg.norm(K_star))


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="hmrc reproduce",
        description="Rerun the paper's ADP simulation (section 5): Figs 3-6 as PNGs and a JSON of J, J/J*, the "
        "score, per-episode J, the final observer error and the f1 < f2 check, per scenario.",
    )
    ap.add_argument(
        "--scenario",
        action="append",
        metavar="NAME",
        help=f"scenario; repeat for several (default: {' and '.join(DEFAULT_SCENARIOS)}; one of: "
        f"{', '.join(scenario_names())})",
    )
    ap.add_argument(
        "--episodes",
        type=int,
        default=50,
        metavar="E",
        help="online training episodes, the agent kept across them (default 50: both scenarios took 33 s on "
        "2 idle cores, 116 s on 2 shared ones; the ADP comparison on paper, 2 x 50 more episodes, about "
        "doubles that: 80 s -> 147 s of CPU time measured on shared cores)",
    )
    ap.add_argument("--seed", type=int, default=0, help="seed of the first reset of env and agent (default 0)")
    ap.add_argument("--config", default="paper", choices=sorted(CONFIGS), help="ADP configuration (default paper)")
    ap.add_argument("--variant", default="corrected", choices=VARIANTS, help="equations (default corrected)")
    ap.add_argument("--mode", default="centralised", choices=MODES, help="multi-agent reading (default centralised)")
    ap.add_argument(
        "--out",
        type=Path,
        default=Path("runs/reproduce"),
        metavar="DIR",
        help="output directory (default runs/reproduce)",
    )
    ap.add_argument("--no-plot", action="store_true", help="write the metrics only")
    ap.add_argument(
        "--no-compare",
        action="store_true",
        help=f"skip the comparison of adp, adp_tuned and adp_q on {COMPARE_SCENARIO} ({COMPARE_FIGURE})",
    )
    return ap


def main(argv: list[str] | None = None) -> int:
    """``hmrc reproduce``: train, score, plot; print a one-line summary per scenario."""
    ap = _parser()
    args = ap.parse_args(argv)
    scenarios = args.scenario or list(DEFAULT_SCENARIOS)
    if args.episodes < 1:
        ap.error("--episodes must be >= 1")
    for sc in scenarios:
        if sc not in scenario_names():
            ap.error(f"unknown scenario {sc!r}: valid names are {scenario_names()}")
    agent_kwargs = {"config": args.config, "variant": args.variant, "mode": args.mode}
    args.out.mkdir(parents=True, exist_ok=True)
    report: dict[str, Any] = {"agent": agent_kwargs, "seed": args.seed, "episodes": args.episodes, "scenarios": {}}
    t0 = time.perf_counter()
    adp_run = None
    for sc in scenarios:
        res = run_scenario(sc, args.episodes, args.seed, agent_kwargs)
        m = res["metrics"]
        if not args.no_plot:
            opt = None
            try:
                opt = _optimal_rollout(sc, args.seed)
                w2 = _optimum_W2(sc, res["agent"].n)
                if w2 is not None:
                    opt["W2_star"] = w2
            except ImportError:
                pass
            m["figures"] = [str(p) for p in paper_figures(res, sc, args.out / sc, opt)]
        report["scenarios"][sc] = m
        r = m["episode_J_ratio"]
        div = m["divergence"]
        div_text = f"episode {div['episode']}, step {div['step']} ({div['reason']})" if div else "no"
        picks = ", ".join(f"{i}: {r[i - 1]:.3f}" for i in (1, 10, 50) if i <= len(r))
        print(
            f"{sc:14s} J/J* by episode ({picks}); last {m['J_ratio']:.4f}, score {m['score']:+.3f}, "
            f"observer error {m['final_output_error']:.2e}, gain error {m['gain_error']:.3f}, "
            f"f1 < f2: {'undetermined (forces < 1e-6 N)' if m['f1_lt_f2'] is None else m['f1_lt_f2']}, "
            f"diverged: {div_text}"
        )
        if sc == COMPARE_SCENARIO and agent_kwargs == DEFAULT_AGENT:
            adp_run = (m["episode_J_ratio"], res["agent"])
    if not args.no_compare:
        report["adp_comparison"] = cmp = compare_adp(args.episodes, args.seed, adp_run=adp_run)
        if not args.no_plot:
            n_q = cmp["adp_q_training_episodes"]
            notes = {"adp_q": f"learns for {n_q} episodes, then plays frozen"}
            paths = plot_adp_comparison(
                cmp["episode_J_ratio"],
                cmp["frozen_J_ratio"],
                args.out / COMPARE_FIGURE,
                COMPARE_SCENARIO,
                notes,
                seed=args.seed,
            )
            cmp["figures"] = [str(p) for p in paths]
        frozen = ", ".join(f"{k} {v:.5g}" for k, v in cmp["frozen_J_ratio"].items())
        print(f"{COMPARE_SCENARIO:14s} ADP agents compared, {args.episodes} episodes each, then frozen J/J*: {frozen}")
    report["wall_time_s"] = time.perf_counter() - t0
    path = args.out / "metrics.json"
    atomic_write(path, json.dumps(jsonable(report), indent=2, allow_nan=False))
    figs = "" if args.no_plot else f" and Figs 3-6 under {args.out}/<scenario>/"
    print(f"wrote {path}{figs} in {report['wall_time_s']:.1f} s")
    return 0
