"""``hmrc benchmark``: every agent on every scenario, scored against the exact optimum; the results table.

Usage::

    hmrc benchmark                                   # the short preset: < 5 min on 2 cores
    hmrc benchmark --full                            # the published table (hours; see --executor ray)
    hmrc benchmark --agents optimum,adp --scenarios paper,noisy --seeds 5 --out results/mine
    hmrc benchmark --full --executor ray --address ray://head:10001
    hmrc benchmark --list                            # entries, scenarios and presets

The benchmark is a grid of independent **cells**, one per (agent entry, scenario, seed). A cell is
a fully resolved configuration (:class:`~train.benchmark.plan.Cell`); its key is a hash of that configuration and of the
source code it runs (so an edited agent or env is never served from an old result). A cell runs in
a worker (a local process pool by default, or a Ray task) and does:

1. *training*, for learners: an online learner (ADP) runs ``train_episodes`` episodes through the
   evaluator (:func:`train.evaluate.evaluate`, the agent kept across episodes); an SB3 entry trains
   a model with :func:`train.sb3_train.train` for ``sb3_timesteps`` env steps. Training episodes are
   seeded from ``TRAIN_SEED_OFFSET + seed``, so they never replay the evaluation episodes. The
   learning curve is the frozen policy's J/J* along training, about ``curve_points`` times (a preset
   setting): a deep copy of the online learner, frozen, plays one episode on the evaluation seed
   before training and every ``eval_every`` episodes (the agent being trained is untouched, so the
   numbers are those without a curve); an SB3 run evaluates every ``eval_freq`` steps (its
   ``eval.csv``). Each point has the env steps and the training wall clock so far (evaluations
   excluded).
2. *evaluation*: :func:`train.evaluate.evaluate` on run seed ``seed`` for ``episodes`` episodes
   (a learner with learning frozen), which gives per-episode J, J*, J/J*, score, peak forces,
   env steps and wall time.

The driver writes each finished cell at once and atomically (``cells/<...>__<key>.json``, tmp file +
``os.replace``), so an interrupted benchmark resumes where it stopped: a cell whose file exists is
not run again (``--fresh`` starts over). Then it writes, into ``--out`` (default ``results/``)::

    episodes.csv         every episode (training and evaluation rows), labelled by cell
    learning_curves.csv  every learner cell's curve: env_steps, wall_time, J_ratio, score and phase
                         (frozen: the frozen policy; train: an online learner's own training episode)
    summary.csv          one row per scenario x agent (the numbers behind the tables)
    tables/<scenario>.md the Markdown table of one scenario
    README_table.md      all tables, under a header line: exact command, date, machine
    plots/learning_<scenario>.png, plots/trajectory_<scenario>.png   (matplotlib, Agg)
    config.yaml          the resolved configuration: options, entries and every cell with its key
    versions.json        package versions (importlib.metadata), Python, platform, CPU count, and the
                         code's git commit and whether its tracked files were modified ("dirty")
    benchmark.log        one line per cell execution (ran / failed / interrupted)
    models/<key>/        the SB3 run directories (on the node that ran the cell)

The benchmark owns its ``--out``: it holds a lock on it (``.hmrc_benchmark.lock``) for the whole run,
so a second ``hmrc benchmark`` on the same folder refuses with one line naming the pid that holds it,
or with ``--wait [SECONDS]`` waits for it and then resumes after its cells (no cell runs twice). An
SB3 cell trains in ``models/.tmp-<key>-<pid>``, renamed to ``models/<key>`` once it finished. The
pool's workers exit when the driver dies (even by ``kill -9``); Ctrl-C stops them and keeps every
finished cell. On Ray, a cell whose worker crashed is retried once (an exception raised by the cell
is its failure, not retried), and a local Ray instance listens on 127.0.0.1 only.

Table columns, per scenario and agent: ``J/J*`` is the mean over every evaluation episode of every
seed; ``score`` is the mean with its 95% Student-t interval over seeds (each seed's mean over its
episodes: seeds are the independent replications; no interval with one seed); ``train steps`` and
``wall [s]`` are means per cell (a cell's wall time covers training and evaluation, J* included).
Everything but the wall time is deterministic: seeds are fixed per cell.

The package, one job per module: :mod:`~train.benchmark.plan` (presets, cells, keys),
:mod:`~train.benchmark.cell` (run one cell), :mod:`~train.benchmark.store` (cell files, resume),
:mod:`~train.benchmark.executors` (serial, process pool, Ray: one signature),
:mod:`~train.benchmark.run` (run the cells not yet done), :mod:`~train.benchmark.report`
(statistics, tables, the results folder), :mod:`~train.benchmark.plots` (its figures, drawn by
:mod:`train.plots`) and :mod:`~train.benchmark.cli` (the command). This package re-exports their
public names.
"""

from train.benchmark.cell import run_cell
from train.benchmark.cli import build_parser, main
from train.benchmark.executors import EXECUTORS
from train.benchmark.plan import PRESETS_FILE, TRAIN_SEED_OFFSET, Cell, code_fingerprint, load_presets, plan_cells
from train.benchmark.report import render_tables, summarise, write_report
from train.benchmark.run import BenchmarkRun, run_benchmark
from train.benchmark.store import load_result

__all__ = [
    "EXECUTORS",
    "PRESETS_FILE",
    "TRAIN_SEED_OFFSET",
    "BenchmarkRun",
    "Cell",
    "build_parser",
    "code_fingerprint",
    "load_presets",
    "load_result",
    "main",
    "plan_cells",
    "render_tables",
    "run_benchmark",
    "run_cell",
    "summarise",
    "write_report",
]
