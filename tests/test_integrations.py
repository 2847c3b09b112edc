"""HMRC in TorchRL, BenchMARL and RLlib with no glue beyond what the package ships.

These need the optional extras (``pip install -e ".[marl]"``) and skip cleanly without them; CI
runs them in a separate virtualenv (``.ci/run``) because RLlib pins an older Gymnasium, with
``HMRC_REQUIRE_MARL=1``, which turns a missing library into a failure instead of a skip.
"""

import importlib
import os

import numpy as np
import pytest

from hmrc_env import parallel_env


def need(module: str) -> None:
    """Skip without ``module``, or fail under ``HMRC_REQUIRE_MARL=1`` (CI's MARL virtualenv)."""
    if os.environ.get("HMRC_REQUIRE_MARL") == "1":
        importlib.import_module(module)
    else:
        pytest.importorskip(module)


@pytest.mark.parametrize(
    ("scenario", "info"),
    [
        *[(s, "full") for s in ("paper", "spatial", "individual_costs", "randomized_human")],
        *[(s, "episode") for s in ("paper", "individual_costs")],
    ],
)
@pytest.mark.parametrize("normalize", [False, True])
def test_torchrl_check_env_specs_and_rollout(scenario, info, normalize):
    need("torchrl")
    from torchrl.envs import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    env = PettingZooWrapper(
        parallel_env(scenario, max_cycles=6, normalize=normalize, optimum_info=True, info=info),
        return_state=True,
        use_mask=False,
    )
    check_env_specs(env, seed=0)
    td = env.rollout(10, break_when_any_done=False)  # crosses an episode end and the auto-reset
    group = next(iter(env.group_map))
    infos = td.get(("next", group, "info"))
    assert td.batch_size == (10,)
    done = td.get(("next", "done")).squeeze(-1)
    assert done.sum() == 1 and bool(done[5])
    ratio = infos.get("J_ratio")[5]
    assert np.isfinite(ratio.numpy()).all() and (ratio > 0).all()


def test_benchmarl_runs_mappo_on_paper_and_logs_j_ratio(tmp_path, monkeypatch):
    need("benchmarl")
    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    from hmrc_env.benchmarl_task import HMRCTask, HMRCTaskClass, evaluate_policy

    task = HMRCTask.PAPER.get_task({"max_cycles": 20, "normalize": True})
    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_frames = cfg.on_policy_collected_frames_per_batch = 200
    cfg.on_policy_n_envs_per_worker, cfg.on_policy_n_minibatch_iters, cfg.on_policy_minibatch_size = 2, 1, 100
    cfg.loggers, cfg.create_json, cfg.render, cfg.evaluation = [], False, False, False
    cfg.save_folder = str(tmp_path)
    logged = {}
    log_info = HMRCTaskClass.log_info

    def capture(batch):  # records what BenchMARL's logger receives
        logged.update(log_info(batch))
        return logged

    monkeypatch.setattr(HMRCTaskClass, "log_info", staticmethod(capture))
    exp = Experiment(
        task, MappoConfig.get_from_yaml(), MlpConfig.get_from_yaml(), seed=0, config=cfg,
        critic_model_config=MlpConfig.get_from_yaml(),
    )  # fmt: skip
    assert exp.max_steps == 20
    exp.run()
    assert exp.total_frames == 200
    assert logged["collection/info/J_ratio"] > 0
    (ratio,) = evaluate_policy(task, exp.policy)
    assert np.isfinite(ratio) and ratio > 0


def test_benchmarl_lists_every_scenario():
    need("benchmarl")
    from hmrc_env import scenario_names
    from hmrc_env.benchmarl_task import HMRCTask

    assert [t.name.lower() for t in HMRCTask] == scenario_names()
    assert HMRCTask.MANY_ROBOTS.get_task({"max_cycles": 9}).max_steps(None) == 9
    options = {"max_cycles": 9, "info": "episode", "memory_budget_gib": 4.0, "optimum_info": False}
    assert HMRCTask.MANY_ROBOTS.get_task(options).max_steps(None) == 9


def test_rllib_multi_agent_env_check_and_ppo_iteration():
    need("ray.rllib")
    from ray.rllib.utils.pre_checks.env import check_multiagent_environments

    from hmrc_env.rllib_example import evaluate, make_env, ppo_config

    check_multiagent_environments(make_env({"scenario": "paper", "max_cycles": 30}))
    check_multiagent_environments(make_env({"scenario": "spatial", "max_cycles": 30, "normalize": True}))
    for shared in (True, False):
        config = ppo_config("paper", shared=shared, max_cycles=30, normalize=True).training(
            train_batch_size_per_learner=60, minibatch_size=30, num_epochs=1
        )
        algo = config.build_algo()
        try:
            result = algo.train()
            assert result["num_env_steps_sampled_lifetime"] >= 60
            assert result["env_runners"]["J_ratio"] > 0
            assert sorted(algo.config.policies) == (["shared"] if shared else ["robot_0", "robot_1"])
            assert evaluate(algo, config) > 0
        finally:
            algo.stop()
