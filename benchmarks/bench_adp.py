"""Throughput of the learning agents (agents/adp/, agents/adp_q/, agents/adaptive/): env steps/s of the agent
alone and of the closed loop.

    python benchmarks/bench_adp.py                 # dt = 0.01, median of 5 repeats of 4 episodes
    python benchmarks/bench_adp.py --repeats 9 --dt 0.001
    python benchmarks/bench_adp.py --agents adp_q      # only the Q-function learner
    python benchmarks/bench_adp.py --agents adaptive   # only the adaptive agent

Agent alone: one episode of observations is recorded beforehand, then replayed through
``act`` + ``observe`` (each env step: the integration of (11), (13), (17) over the step with its
substeps, the forces (14), the divergence check and the per-step trace), so the env's time is not
counted. Closed loop: the same agent driving ``parallel_env`` through the project's episode runner
(``train.evaluate.run_episode``, which also does the evaluator's per-step bookkeeping).

``adp_q`` (Q-function policy iteration): each repeat is a fresh agent run through its whole default
training (``episodes_per_step x improvements`` = 24 episodes), so its least-squares fits, done at
the end of every sixth episode, are amortised over the steps they use; per step it builds the
history vector, applies ``u = -K s`` plus probing, and books the cost and forces.
``adaptive`` (identification within the episode): its forces shape what it measures, so it is timed
in the closed loop, counting only the time inside its ``act`` (recording, refits, gains, the force):
each episode is a fresh agent from the default prior, as in its first episode on an unknown human.
Reports the median over repeats of env-steps/s and wall time per simulated second.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np

from agents.adaptive import AdaptiveAgent
from agents.adp import ADPAgent
from agents.adp_q import ADPQAgent
from agents.base import Agent, EnvConfig, Transition
from hmrc_env import parallel_env
from train.evaluate import run_episode


class _Recording(Agent):
    """An agent that keeps every transition it observes, acting through ``inner``."""

    def __init__(self, inner: Agent) -> None:
        self.inner = inner
        self.transitions: list[Transition] = []

    def reset(self, seed: int | None, config: EnvConfig, env=None) -> None:
        self.inner.reset(seed, config, env)

    def act(self, observations):
        return self.inner.act(observations)

    def observe(self, transition: Transition) -> None:
        self.transitions.append(transition)
        self.inner.observe(transition)


def _record(
    scenario: str, dt: float, factory: Callable[..., Agent] = ADPAgent, **agent_kwargs
) -> tuple[EnvConfig, list[Transition]]:
    """One episode of transitions, driven by an ADP agent (so the observations are realistic)."""
    env = parallel_env(scenario, dt=dt)
    agent = _Recording(factory(**agent_kwargs))
    run_episode(env, agent, 0)
    return EnvConfig.from_env(env), agent.transitions


def agent_case(
    scenario: str,
    dt: float,
    episodes: int,
    factory: Callable[..., Agent] = ADPAgent,
    fresh: bool = False,
    **agent_kwargs,
) -> tuple[Callable[[], tuple[float, float]], int]:
    """Replay one recorded episode ``episodes`` times through ``act`` + ``observe``; with ``fresh``,
    each repeat starts from a new agent (a learner's whole training, its fits included)."""
    config, transitions = _record(scenario, dt, factory, **agent_kwargs)
    agent = factory(**agent_kwargs)

    def run() -> tuple[float, float]:
        nonlocal agent
        if fresh:
            agent = factory(**agent_kwargs)
        t, c = time.perf_counter(), time.process_time()
        for e in range(episodes):
            agent.reset(e, config)
            for tr in transitions:
                agent.act(tr.observations)
                agent.observe(tr)
        return time.perf_counter() - t, time.process_time() - c

    return run, episodes * len(transitions)


def loop_case(
    scenario: str,
    dt: float,
    episodes: int,
    factory: Callable[..., Agent] = ADPAgent,
    fresh: bool = False,
    **agent_kwargs,
) -> tuple[Callable[[], tuple[float, float]], int]:
    env = parallel_env(scenario, dt=dt)
    config = EnvConfig.from_env(env)
    agent = factory(**agent_kwargs)

    def run() -> tuple[float, float]:
        nonlocal agent
        if fresh:
            agent = factory(**agent_kwargs)
        t, c = time.perf_counter(), time.process_time()
        for e in range(episodes):
            run_episode(env, agent, e, config=config)
        return time.perf_counter() - t, time.process_time() - c

    return run, episodes * config.n_steps


class _Timed(Agent):
    """Drives ``inner`` and adds up the wall and CPU time spent inside its ``act``."""

    def __init__(self, inner: Agent) -> None:
        self.inner, self.wall, self.cpu = inner, 0.0, 0.0
        self.privileged = inner.privileged

    def reset(self, seed: int | None, config: EnvConfig, env=None) -> None:
        self.inner.reset(seed, config, env)

    def act(self, observations):
        t, c = time.perf_counter(), time.process_time()
        out = self.inner.act(observations)
        self.wall += time.perf_counter() - t
        self.cpu += time.process_time() - c
        return out

    def observe(self, transition: Transition) -> None:
        self.inner.observe(transition)


def own_work_case(
    scenario: str, dt: float, episodes: int, factory: Callable[..., Agent], **agent_kwargs
) -> tuple[Callable[[], tuple[float, float]], int]:
    """Closed-loop episodes, each with a fresh agent; only the time inside ``act`` is counted."""
    env = parallel_env(scenario, dt=dt)
    config = EnvConfig.from_env(env)

    def run() -> tuple[float, float]:
        wall = cpu = 0.0
        for e in range(episodes):
            agent = _Timed(factory(**agent_kwargs))
            run_episode(env, agent, e, config=config)
            wall, cpu = wall + agent.wall, cpu + agent.cpu
        return wall, cpu

    return run, episodes * config.n_steps


def _frozen_adp_q() -> ADPQAgent:
    agent = ADPQAgent()
    agent.learning = False
    return agent


def measure(name: str, case: tuple[Callable[[], tuple[float, float]], int], dt: float, repeats: int) -> dict:
    """Median over repeats of wall-clock env-steps/s (and of CPU-time steps/s: on a shared machine the
    process's CPU time is what the code costs, wall time also counts the other processes)."""
    run, steps = case
    run()  # warm-up
    walls, cpus = zip(*(run() for _ in range(repeats)), strict=True)
    med, med_cpu = statistics.median(walls), statistics.median(cpus)
    rate = steps / med
    per_sim_s = med / (steps * dt)
    print(
        f"{name:<44} {rate:>9,.0f} env-steps/s (min {steps / max(walls):>7,.0f}, max {steps / min(walls):>7,.0f})"
        f"  {per_sim_s * 1e3:6.2f} ms wall per simulated s  | CPU time: {steps / med_cpu:>7,.0f} steps/s"
    )
    return {"case": name, "env_steps_per_s": rate, "wall_per_sim_s": per_sim_s, "cpu_steps_per_s": steps / med_cpu}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5, help="timed repeats per case (median reported)")
    ap.add_argument("--episodes", type=int, default=4, help="episodes of 8 s per repeat")
    ap.add_argument("--dt", type=float, default=0.01, help="env control period [s] (default 0.01)")
    ap.add_argument("--agents", choices=("all", "adp", "adp_q", "adaptive"), default="all", help="which agents to time")
    args = ap.parse_args(argv)
    dt, E, r = args.dt, args.episodes, args.repeats
    print(f"median of {r} repeats of {E} episodes, dt = {dt:g} s, numpy {np.__version__}")
    if args.agents in ("all", "adp"):
        measure("agent alone, adp (exponential Euler)", agent_case("paper", dt, E), dt, r)
        measure("agent alone, adp_tuned", agent_case("paper", dt, E, config="tuned"), dt, r)
        measure("agent alone, adp, integrator=rk4", agent_case("paper", dt, E, integrator="rk4"), dt, r)
        measure("agent alone, adp, decentralised (2 copies)", agent_case("paper", dt, E, mode="decentralised"), dt, r)
        measure("closed loop with parallel_env, adp", loop_case("paper", dt, E), dt, r)
    if args.agents in ("all", "adp_q"):
        EQ = 6 * 4  # the centralised default budget (episodes_per_step x improvements), fits included
        measure(f"agent alone, adp_q ({EQ} training episodes)", agent_case("paper", dt, EQ, ADPQAgent, True), dt, r)
        measure("agent alone, adp_q frozen (learning off)", agent_case("paper", dt, E, _frozen_adp_q), dt, r)
        measure(f"closed loop with parallel_env, adp_q ({EQ} ep.)", loop_case("paper", dt, EQ, ADPQAgent, True), dt, r)
    if args.agents in ("all", "adaptive"):
        measure("agent's own work, adaptive (fresh each episode)", own_work_case("paper", dt, E, AdaptiveAgent), dt, r)
        x2 = {"m": 2.0, "Kp": 1800.0, "Kd": 120.0, "U1": -2.0}
        measure("agent's own work, adaptive, prior x2 off", own_work_case("paper", dt, E, AdaptiveAgent, **x2), dt, r)
        measure("closed loop with parallel_env, adaptive", loop_case("paper", dt, E, AdaptiveAgent, True), dt, r)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
