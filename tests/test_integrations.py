"""HMRC in TorchRL, BenchMARL and RLlib with no glue beyond what the package ships.

These need the optional extras (``pip install -e ".[marl]"``) and skip cleanly without them; CI
runs them in a separate virtualenv (``.ci/run``) because RLlib pins an older Gymnasium, with
``HMRC_REQUIRE_MARL=1``, which turns a missing library into a failure instead of a skip.
"""

import importlib
import os
import sys
from pathlib import Path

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


NATIVE_CASES = [
    ("paper", {}),
    ("individual_costs", {"normalize": True}),
    ("spatial", {"normalize": True}),
    ("randomized_human", {"optimum_info": True}),
    ("noisy", {}),
    ("adaptive_human", {"observation": "state"}),
    ("many_robots", {"n_robots": 5}),
    ("many_robots", {"n_robots": 3, "agent_obs": "own", "normalize": True, "reward_unit": "episode"}),
]


@pytest.mark.parametrize(("scenario", "kwargs"), NATIVE_CASES)
def test_native_torchrl_env_equals_the_parallel_env_episode_by_episode(scenario, kwargs):
    """B = 3 episodes of HMRCTorchRLEnv, seeded with s, against three ParallelEnvs seeded s + b, with
    the same forces (some beyond the box), over two episodes with TorchRL's own partial resets."""
    need("torchrl")
    import torch
    from torchrl.envs.utils import check_env_specs, step_mdp

    from hmrc_env.integrations.torchrl import HMRCTorchRLEnv

    B, T, seed = 3, 7, 11
    native = HMRCTorchRLEnv(scenario, B, max_cycles=T, **kwargs)
    check_env_specs(native, seed=0)
    native.set_seed(seed)
    refs = [parallel_env(scenario, max_cycles=T, info="episode", **kwargs) for _ in range(B)]
    obs = [ref.reset(seed=seed + b)[0] for b, ref in enumerate(refs)]
    td = native.reset()
    agents = refs[0].possible_agents
    bound = float(native.action_spec[("robot", "action")].space.high.max())
    rng = np.random.default_rng(0)
    # env 1 starts one step late: its episodes end at other times than the others'
    late = torch.tensor([False, True, False])
    for k in range(2 * T + 1):
        a = rng.uniform(-1.4 * bound, 1.4 * bound, native.action_spec[("robot", "action")].shape).astype(np.float32)
        for b, ref in enumerate(refs):
            expect_obs = np.stack([obs[b][i] for i in agents])
            assert np.array_equal(td["robot", "observation"][b].numpy(), expect_obs), (k, b)
            assert np.array_equal(td["state"][b].numpy(), ref.state()), (k, b)
        td["robot", "action"] = torch.from_numpy(a)
        td = native.step(td)
        nxt = td["next"]
        for b, ref in enumerate(refs):
            o, r, _, trunc, info = ref.step({i: a[b, j] for j, i in enumerate(agents)})
            assert np.array_equal(nxt["robot", "reward"][b, :, 0].numpy(), np.float32([r[i] for i in agents]))
            assert bool(nxt["done"][b]) == bool(nxt["truncated"][b]) == trunc[agents[0]]
            assert not nxt["terminated"].any() and nxt["robot", "done"][b].eq(nxt["done"][b]).all()
            for key in info[agents[0]]:
                got = nxt["robot", "info", key][b].numpy()
                np.testing.assert_allclose(got, np.float32([info[i][key] for i in agents]), rtol=2e-7, err_msg=key)
            obs[b] = o if not trunc[agents[0]] else ref.reset()[0]
        td = step_mdp(td)
        if k == 0:  # one env restarts by hand: the others must go on untouched
            td["_reset"] = late[:, None]
            td.update(native.reset(td.clone()))
            obs[1] = refs[1].reset()[0]
        elif td["done"].any():
            td["_reset"] = td["done"].clone()
            td.update(native.reset(td.clone()))


def test_native_torchrl_env_is_reproducible_and_checks_its_input():
    need("torchrl")
    import torch

    from hmrc_env.integrations.torchrl import HMRCTorchRLEnv

    def rollout(seed):  # zero forces: only the seeded draws of the human differ
        env = HMRCTorchRLEnv("randomized_human", 4, max_cycles=5, optimum_info=True)
        env.set_seed(seed)
        zero = env.action_spec.zero()
        return env.rollout(12, policy=lambda td: td.update(zero), break_when_any_done=False)

    a, b, c = rollout(3), rollout(3), rollout(4)
    assert a.batch_size == (4, 12)
    assert torch.equal(a["next", "robot", "reward"], b["next", "robot", "reward"])
    assert not torch.equal(a["next", "robot", "reward"], c["next", "robot", "reward"])
    # every episode ended after 5 steps and its J/J* is that episode's
    assert a["next", "done"][:, :, 0].sum(dim=1).tolist() == [2] * 4
    ratio = a["next", "robot", "info", "J_ratio"][:, 4, 0]
    assert torch.isfinite(ratio).all() and (ratio > 0).all()
    env = HMRCTorchRLEnv("paper", 2, max_cycles=1)
    with pytest.raises(RuntimeError, match=r"step\(\) called before reset\(\)"):
        env.step(env.rand_action())
    td = env.step(env.rand_action(env.reset()))
    with pytest.raises(RuntimeError, match=r"env\(s\) \[0, 1\] ended: reset them first"):
        env.step(env.rand_action())
    td = env.reset()
    td["robot", "action"] = torch.full((2, 2, 1), float("nan"))
    with pytest.raises(ValueError, match=r"action 0 \(robot_0\) of env 0 is not finite: nan"):
        env.step(td)
    with pytest.raises(TypeError, match=r"unknown parameter\(s\) \['bogus'\]"):
        HMRCTorchRLEnv("paper", 2, bogus=1)
    with pytest.raises(TypeError, match="normalize='yes' is invalid"):
        HMRCTorchRLEnv("paper", 2, normalize="yes")
    with pytest.raises(ValueError, match=r"info='full' is invalid: .* expected 'episode'"):
        HMRCTorchRLEnv("paper", 2, info="full")


@pytest.mark.parametrize("batched", [True, False])
def test_benchmarl_runs_mappo_on_paper_and_logs_j_ratio(tmp_path, monkeypatch, batched):
    need("benchmarl")
    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    from hmrc_env.integrations.benchmarl import HMRCTask, HMRCTaskClass, evaluate_policy

    task = HMRCTask.PAPER.get_task({"max_cycles": 20, "normalize": True, "batched": batched})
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
    assert exp.test_env.batch_size == ((cfg.evaluation_episodes,) if batched else ())
    exp.run()
    assert exp.total_frames == 200
    assert logged["collection/info/J_ratio"] > 0
    (ratio,) = evaluate_policy(task, exp.policy)
    assert np.isfinite(ratio) and ratio > 0
    ratios = evaluate_policy(task, exp.policy, episodes=3)
    assert len(ratios) == 3 and ratios[0] == ratio and np.isfinite(ratios).all()
    if batched:  # the batched env runs the policy on what the ParallelEnv would show it
        (unbatched,) = evaluate_policy(HMRCTask.PAPER.get_task({**task.config, "batched": False}), exp.policy)
        assert unbatched == pytest.approx(ratio, rel=1e-5)


def _small(tmp_path, **kw):
    """A BenchMARL run of HMRC's configs sized for a test: 2 envs, 20-step episodes, 400 frames."""
    from hmrc_env.integrations.benchmarl import TASK_CONFIG, experiment

    sizes = {
        "max_n_frames": 400,
        "on_policy_collected_frames_per_batch": 200,
        "on_policy_n_envs_per_worker": 2,
        "on_policy_n_minibatch_iters": 1,
        "on_policy_minibatch_size": 100,
        "evaluation_interval": 200,
        "evaluation_episodes": 3,
    }
    algorithm = kw.pop("algorithm", "mappo")
    task = {**TASK_CONFIG, "max_cycles": 20}
    return experiment(algorithm, "paper", seed=0, task=task, save_folder=str(tmp_path), **{**sizes, **kw})


def _csv(folder, name):
    import csv

    (path,) = folder.rglob(f"scalars/{name}.csv")
    with open(path) as f:
        return [(int(r[0]), float(r[1])) for r in csv.reader(f)]


def test_benchmarl_logs_the_evaluation_policys_j_ratio_to_csv_and_marl_eval_json(tmp_path):
    """eval/J_ratio_mean at every evaluation, J_ratio in the marl-eval JSON, both equal to J/J* of
    the evaluation episodes: with HMRC's task config on a fixed system, -(episode return)."""
    need("benchmarl")
    import json

    exp = _small(tmp_path)
    exp.run()
    assert exp.total_frames == 400
    evals = _csv(tmp_path, "eval_J_ratio_mean")
    assert [step for step, _ in evals] == [0, 1]  # after each of the 2 iterations
    returns = _csv(tmp_path, "eval_reward_episode_reward_mean")
    for (_, ratio), (_, ret) in zip(evals, returns, strict=True):
        assert ratio == pytest.approx(-ret, rel=1e-5)  # reward_unit="episode": the return is -J/J*
    (path,) = tmp_path.glob("*/*.json")
    run = json.loads(path.read_text())["hmrc"]["paper"]["mappo"]["seed_0"]
    steps = [run[k] for k in sorted(k for k in run if k.startswith("step_"))]
    assert [len(st["J_ratio"]) for st in steps] == [3, 3]  # one per evaluation episode
    for st, (_, ratio) in zip(steps, evals, strict=True):
        assert np.mean(st["J_ratio"]) == pytest.approx(ratio, rel=1e-6)
        np.testing.assert_allclose(st["J_ratio"], -np.asarray(st["return"]), rtol=1e-5)
    assert run["absolute_metrics"]["J_ratio"] == [pytest.approx(min(r for _, r in evals), rel=1e-6)]
    # collection: J/J* of the training episodes that ended (every 20-step episode ends in a batch)
    collected = _csv(tmp_path, "collection_robot_info_J_ratio")
    assert len(collected) == 2 and all(np.isfinite(r) and r > 0 for _, r in collected)
    assert collected == _csv(tmp_path, "collection_info_J_ratio")
    # benchmarks/benchmarl_runs.py reads the same logs: frames of each evaluation, best, final
    sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
    import benchmarl_runs

    (row,) = [benchmarl_runs.summarise(p.parent) for p in tmp_path.glob("**/scalars/eval_J_ratio_mean.csv")]
    assert row["curve"] == [(200, evals[0][1]), (400, evals[1][1])] and row["seed"] == "0"
    assert row["best"][1] == min(r for _, r in evals) and row["final"] == evals[-1][1] and row["frames"] == 400
    wall = max(t for _, t in _csv(tmp_path, "timers_total_time"))
    assert row["wall"] == wall and 0.5 < sum(row["shares"].values()) <= 1 + 1e-9
    assert row["shares"]["training"] == pytest.approx(sum(t for _, t in _csv(tmp_path, "timers_training_time")) / wall)
    # --upto: the same run read as if it had stopped after its first batch
    (first,) = [benchmarl_runs.summarise(p.parent, upto=200) for p in tmp_path.glob("**/scalars/eval_J_ratio_mean.csv")]
    assert first["curve"] == [(200, evals[0][1])] and first["frames"] == 200
    assert first["wall"] == _csv(tmp_path, "timers_total_time")[0][1] < wall


def test_benchmarl_collection_j_ratio_is_nan_without_an_ended_episode():
    need("benchmarl")
    import torch
    from tensordict import TensorDict

    from hmrc_env.integrations.benchmarl import HMRCTaskClass

    def batch(done):
        info = TensorDict({"J": torch.full((3, 2), 5.0), "J_ratio": torch.tensor([[2.0] * 2, [4.0] * 2, [9.0] * 2])})
        robot = TensorDict({"info": info}, batch_size=(3, 2))
        return TensorDict({"next": TensorDict({"robot": robot, "done": done}, batch_size=(3,))}, batch_size=(3,))

    logged = HMRCTaskClass.log_info(batch(torch.tensor([[False], [True], [False]])))
    assert logged == {
        "collection/robot/info/J": 5.0,
        "collection/robot/info/J_ratio": 4.0,
        "collection/info/J_ratio": 4.0,
    }
    none = HMRCTaskClass.log_info(batch(torch.zeros(3, 1, dtype=torch.bool)))
    assert sorted(none) == sorted(logged) and all(np.isnan(v) for v in none.values())


def test_benchmarl_configs_refuse_unknown_fields_and_the_cli_refuses_bad_budgets(capsys):
    need("benchmarl")
    from hmrc_env.integrations.benchmarl import algorithm_config, experiment_config, main

    assert experiment_config().loggers == ["csv"] and experiment_config(max_n_frames=7).max_n_frames == 7
    with pytest.raises(TypeError, match=r"unknown ExperimentConfig field\(s\) \['bogus'\]"):
        experiment_config(bogus=1)
    with pytest.raises(ValueError, match="algorithm='nope' is invalid"):
        algorithm_config("nope")
    with pytest.raises(SystemExit) as e:
        main(["--frames", "0"])
    assert e.value.code == 2 and "--frames 0 is invalid" in capsys.readouterr().err


def test_benchmarl_creates_a_missing_save_folder_and_refuses_a_file(tmp_path, capsys):
    need("benchmarl")
    from hmrc_env.integrations.benchmarl import experiment, main

    folder = tmp_path / "runs" / "mappo"
    exp = experiment("mappo", "paper", max_n_frames=200, loggers=[], save_folder=str(folder))
    assert exp.folder_name.parent == folder and exp.folder_name.is_dir()
    afile = tmp_path / "notes.txt"
    afile.write_text("kept")
    with pytest.raises(ValueError, match=r"save_folder='.*notes.txt' is invalid: it is a file"):
        experiment("mappo", "paper", save_folder=str(afile))
    with pytest.raises(SystemExit) as e:
        main(["--folder", str(afile)])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "it is a file, expected a directory" in err and "Traceback" not in err
    assert afile.read_text() == "kept"


def test_benchmarl_hmrc_algorithm_configs_reach_the_experiments_loss_and_optimizers(tmp_path):
    """HMRC's MAPPO and IPPO entropy bonus and learning rate replace BenchMARL's defaults (0 and 5e-5)
    in the built Experiment's PPO loss and Adam optimizers; a caller's overrides still win."""
    need("benchmarl")
    from benchmarl.algorithms import algorithm_config_registry
    from benchmarl.experiment import ExperimentConfig

    import hmrc_env.integrations.benchmarl as hb

    default_lr = ExperimentConfig.get_from_yaml().lr
    assert hb.experiment_config().lr == default_lr  # no algorithm: BenchMARL's
    for name in ("mappo", "ippo"):
        ours, lr = hb.ALGORITHM_CONFIGS[name], hb.ALGORITHM_EXPERIMENT_CONFIGS[name]["lr"]
        assert ours["entropy_coef"] != algorithm_config_registry[name].get_from_yaml().entropy_coef == 0
        assert lr != default_lr and hb.experiment_config(algorithm=name).lr == lr
        assert hb.experiment_config(algorithm=name, lr=1.0).lr == 1.0
        assert hb.algorithm_config(name, entropy_coef=0.5).entropy_coef == 0.5
        (tmp_path / name).mkdir()
        exp = _small(tmp_path / name, algorithm=name)  # built, not run
        loss, optimizers = exp.losses["robot"], exp.optimizers["robot"]
        assert float(loss.entropy_coeff) == pytest.approx(ours["entropy_coef"], rel=1e-6)  # a float32 buffer
        assert {g["lr"] for opt in optimizers.values() for g in opt.param_groups} == {lr}
    # a scenario's overrides apply on that scenario only, under the caller's
    assert hb.SCENARIO_ALGORITHM_CONFIGS["many_robots"]["mappo"] == {"scale_mapping": "biased_softplus_0.3"}
    assert hb.algorithm_config("mappo", "many_robots").scale_mapping == "biased_softplus_0.3"
    assert hb.algorithm_config("mappo", "paper").scale_mapping == hb.algorithm_config("mappo").scale_mapping
    assert hb.algorithm_config("mappo").scale_mapping == "biased_softplus_1.0"  # BenchMARL's
    assert hb.algorithm_config("mappo", "many_robots", scale_mapping="exp").scale_mapping == "exp"
    assert hb.algorithm_config("ippo", "many_robots").scale_mapping == "biased_softplus_1.0"
    many = hb.experiment("mappo", "many_robots", max_n_frames=200, loggers=[], save_folder=str(tmp_path))
    assert many.algorithm_config.scale_mapping == "biased_softplus_0.3"
    # MASAC's task: per-step rewards (the J*/n_steps unit), every other option TASK_CONFIG's
    assert hb.task_config("masac") == {**hb.TASK_CONFIG, "reward_unit": "step"} != hb.task_config("mappo")
    assert hb.task_config("mappo") == hb.TASK_CONFIG == hb.task_config()
    exp = hb.experiment("masac", "paper", max_n_frames=200, loggers=[], save_folder=str(tmp_path))
    env = exp.task._make(num_envs=1)
    td = env.rand_step(env.reset())
    n_steps = exp.task.max_steps(env)
    J_star = float(td["next", "robot", "info", "J_star"][0, 0])
    cost = float(td["next", "robot", "info", "J"][0, 0])
    assert float(td["next", "robot", "reward"][0, 0, 0]) == pytest.approx(-cost / (J_star / n_steps), rel=1e-4)


def test_benchmarl_linear_lr_decay_sets_every_optimisers_rate_from_the_frames_collected(tmp_path, capsys):
    need("benchmarl")
    from hmrc_env.integrations.benchmarl import ALGORITHM_EXPERIMENT_CONFIGS, LinearLRDecay, main

    decay = LinearLRDecay(600_000, 0.1)
    assert (decay.factor(0), decay.factor(300_000), decay.factor(600_000), decay.factor(10**7)) == pytest.approx(
        (1.0, 0.55, 0.1, 0.1), abs=1e-12
    )
    for kw, message in [
        ({"frames": 0, "end_factor": 0.1}, "frames=0 is invalid"),
        ({"frames": 1.5, "end_factor": 0.1}, "frames=1.5 is invalid"),
        ({"frames": 10, "end_factor": 1.5}, "end_factor=1.5 is invalid: expected a number in"),
        ({"frames": 10, "end_factor": float("nan")}, "end_factor=nan is invalid"),
    ]:
        with pytest.raises(ValueError, match=message):
            LinearLRDecay(**kw)
    # 2 batches of 200 frames: the first at the full rate, the second at 0.25x (200 frames before it)
    exp = _small(tmp_path, callbacks=[LinearLRDecay(200, 0.25)])
    exp.run()
    lr = ALGORITHM_EXPERIMENT_CONFIGS["mappo"]["lr"]
    assert [r for _, r in _csv(tmp_path, "train_lr")] == pytest.approx([lr, 0.25 * lr], rel=1e-12)
    rates = [g["lr"] for opts in exp.optimizers.values() for opt in opts.values() for g in opt.param_groups]
    assert rates == pytest.approx([0.25 * lr] * 2, rel=1e-12) and len(exp.optimizers["robot"]) == 2  # actor, critic
    # a run restored from its checkpoint after the first batch trains the second at the decayed rate
    from benchmarl.experiment import Experiment

    (tmp_path / "restored").mkdir()
    first = _small(
        tmp_path / "restored", callbacks=[LinearLRDecay(200, 0.25)], max_n_frames=200, checkpoint_interval=200
    )
    first.run()
    (checkpoint,) = (tmp_path / "restored").rglob("checkpoint_200.pt")
    restored = Experiment.reload_from_file(str(checkpoint), experiment_patch={"max_n_frames": 400})
    assert restored.total_frames == 200 and isinstance(restored.callbacks[-1], LinearLRDecay)
    restored.run()
    rates = [g["lr"] for opts in restored.optimizers.values() for opt in opts.values() for g in opt.param_groups]
    assert restored.total_frames == 400 and rates == pytest.approx([0.25 * lr] * 2, rel=1e-12)
    for bad in ["600000", "x:0.1", "600000:2"]:
        with pytest.raises(SystemExit) as e:
            main(["--lr-decay", bad, "--folder", str(tmp_path)])
        err = capsys.readouterr().err
        assert e.value.code == 2 and f"--lr-decay {bad} is invalid" in err and "Traceback" not in err


def test_benchmarl_hmrc_decays_the_rate_of_mappo_on_many_robots_only(tmp_path):
    need("benchmarl")
    from hmrc_env.integrations.benchmarl import SCENARIO_LR_DECAYS, LinearLRDecay, experiment

    def decays(*args, **kw):
        exp = experiment(*args, max_n_frames=200, loggers=[], save_folder=str(tmp_path), **kw)
        return [(c.frames, c.end_factor) for c in exp.callbacks if isinstance(c, LinearLRDecay)]

    assert SCENARIO_LR_DECAYS == {"many_robots": {"mappo": (600_000, 0.1)}}
    assert decays("mappo", "many_robots") == [(600_000, 0.1)]
    assert (
        decays("mappo", "paper") == decays("ippo", "many_robots") == decays("mappo", "many_robots", lr_decay=None) == []
    )
    assert decays("mappo", "paper", lr_decay=(1000, 0.5)) == [(1000, 0.5)]
    with pytest.raises(TypeError, match=r"lr_decay=0.1 is invalid: expected \(frames, end_factor\)"):
        experiment("mappo", "paper", lr_decay=0.1)


def test_benchmarl_cli_passes_algorithm_and_experiment_options_and_refuses_bad_ones(capsys, monkeypatch):
    need("benchmarl")
    import hmrc_env.integrations.benchmarl as hb

    built = {}

    class BuiltError(Exception):
        pass

    def capture(algorithm, scenario, **kw):  # stops main before training
        built.update(kw, algorithm=algorithm)
        raise BuiltError

    monkeypatch.setattr(hb, "experiment", capture)
    argv = ["--algorithm", "ippo", "--algorithm-option", "entropy_coef=3e-4", "--algorithm-option",
            "use_tanh_normal=False", "--experiment-option", "lr=2", "--experiment-option", "gamma=0.95"]  # fmt: skip
    with pytest.raises(BuiltError):
        hb.main(argv)
    assert built["algorithm"] == "ippo"
    assert built["algorithm_overrides"] == {"entropy_coef": 3e-4, "use_tanh_normal": False}
    assert built["lr"] == 2.0 and isinstance(built["lr"], float) and built["gamma"] == 0.95
    cfg = hb.algorithm_config("ippo", **built["algorithm_overrides"])
    assert (cfg.entropy_coef, cfg.use_tanh_normal) == (3e-4, False)
    assert built["lr_decay"] == "hmrc"  # HMRC's decay, if the scenario has one
    for value, expected in [("none", None), ("1000:0.5", (1000, 0.5))]:
        with pytest.raises(BuiltError):
            hb.main(["--lr-decay", value])
        assert built["lr_decay"] == expected
    for option, message in [
        ("--algorithm-option=entropy_coef", "'entropy_coef' is invalid: expected FIELD=VALUE"),
        ("--algorithm-option=lr=1e-4", "'lr=1e-4' is invalid: MappoConfig has no field 'lr'"),
        ("--algorithm-option=use_tanh_normal=1", "expected type bool, like True"),
        ("--experiment-option=lr=fast", "'lr=fast' is invalid: expected type float, like 0.00015"),
        ("--experiment-option=on_policy_minibatch_size=1.5", "expected type int, like 400"),
    ]:
        with pytest.raises(SystemExit) as e:
            hb.main([option])
        err = capsys.readouterr().err
        assert e.value.code == 2 and message in err and "Traceback" not in err


def test_the_docs_benchmarl_python_example_runs_without_wandb(tmp_path, monkeypatch):
    """docs/integrations.md's BenchMARL example, as written but for a smaller budget."""
    need("benchmarl")
    import re
    import sys
    from pathlib import Path

    monkeypatch.setitem(sys.modules, "wandb", None)  # not installed in CI's MARL virtualenv either
    text = (Path(__file__).parents[1] / "docs" / "integrations.md").read_text()
    (code,) = re.findall(r"```python\n(# BenchMARL.*?)```", text, flags=re.S)
    assert "max_n_frames=12_000" in code
    code = code.replace("max_n_frames=12_000", "max_n_frames=200, on_policy_collected_frames_per_batch=200, "
                        "on_policy_n_envs_per_worker=2, on_policy_n_minibatch_iters=1, evaluation_interval=200, "
                        "evaluation_episodes=2, task={**TASK_CONFIG, 'max_cycles': 20}")  # fmt: skip
    code = code.replace('save_folder="runs"', f"save_folder={str(tmp_path)!r}")
    monkeypatch.chdir(tmp_path)
    exec(compile("from hmrc_env.integrations.benchmarl import TASK_CONFIG\n" + code, "integrations.md", "exec"), {})
    assert _csv(tmp_path, "eval_J_ratio_mean")


def test_benchmarl_lists_every_scenario():
    need("benchmarl")
    from hmrc_env import scenario_names
    from hmrc_env.integrations.benchmarl import HMRCTask

    assert [t.name.lower() for t in HMRCTask] == scenario_names()
    assert HMRCTask.MANY_ROBOTS.get_task({"max_cycles": 9}).max_steps(None) == 9
    options = {"max_cycles": 9, "info": "episode", "memory_budget_gib": 4.0, "optimum_info": False}
    assert HMRCTask.MANY_ROBOTS.get_task(options).max_steps(None) == 9


def test_rllib_multi_agent_env_check_and_ppo_iteration():
    need("ray.rllib")
    from ray.rllib.utils.pre_checks.env import check_multiagent_environments

    from hmrc_env.integrations.rllib import evaluate, make_env, ppo_config

    check_multiagent_environments(make_env({"scenario": "paper", "max_cycles": 30}))
    check_multiagent_environments(make_env({"scenario": "spatial", "max_cycles": 30, "normalize": True}))
    for shared in (True, False):
        training = {"train_batch_size_per_learner": 60, "minibatch_size": 30, "num_epochs": 4, "lr": 3e-4}
        config = ppo_config("paper", shared=shared, max_cycles=30, normalize=True, training=training)
        assert (config.num_epochs, config.lr) == (4, 3e-4)
        algo = config.build_algo()
        try:
            dets = []
            for _ in range(3):
                result = algo.train()
                assert result["env_runners"]["J_ratio"] > 0
                # RLlib's own evaluation is the deterministic policy of this iteration (not a moving
                # average of earlier ones): the same J/J* as evaluate()'s episode
                dets.append(result["evaluation"]["env_runners"]["J_ratio"])
                assert dets[-1] == pytest.approx(evaluate(algo, config), rel=1e-4)
            assert result["num_env_steps_sampled_lifetime"] >= 180
            assert max(dets) - min(dets) > 1e-3  # the policy moved, so the check above could fail
            assert sorted(algo.config.policies) == (["shared"] if shared else ["robot_0", "robot_1"])
        finally:
            algo.stop()


def test_rllib_ppo_config_takes_hmrcs_training_keywords_then_the_callers():
    need("ray.rllib")
    from ray.rllib.algorithms.ppo import PPOConfig

    from hmrc_env.integrations.rllib import TRAINING_CONFIG, ppo_config

    def keywords(config):
        return {k: getattr(config, k) for k in TRAINING_CONFIG}

    assert keywords(ppo_config("paper")) == dict(TRAINING_CONFIG) != keywords(PPOConfig())
    assert keywords(ppo_config("paper", rllib_defaults=True)) == keywords(PPOConfig())
    assert keywords(ppo_config("paper", training={"lr": 1e-3})) == {**TRAINING_CONFIG, "lr": 1e-3}
    with pytest.raises(TypeError, match=r"PPOConfig.training has no \['num_epoch'\]"):
        ppo_config("paper", training={"num_epoch": 3})


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--iterations", "0"], "--iterations 0 is invalid"),
        (["--train-option", "num_epoch=3"], "'num_epoch=3' is invalid: PPOConfig.training has no field 'num_epoch'"),
        (["--train-option", "num_epochs=x"], "'num_epochs=x' is invalid: expected type int, like 30"),
    ],
)
def test_the_rllib_example_script_refuses_a_bad_option_in_one_line(argv, message):
    need("ray.rllib")
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).parents[1]
    env = {**os.environ, "PYTHONPATH": str(root)}  # this checkout's hmrc_env, whatever is installed
    out = subprocess.run(
        [sys.executable, str(root / "examples" / "rllib_ppo.py"), *argv], capture_output=True, text=True, env=env
    )
    assert out.returncode == 2 and message in out.stderr
    assert "Traceback" not in out.stderr


def test_check_env_passes_in_the_marl_install():
    """Gymnasium's check_env (render modes included, through gymnasium.make) with the MARL extras'
    pinned Gymnasium, and SB3's checker, which the docs' SB3 section relies on."""
    need("stable_baselines3")
    import gymnasium
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    import hmrc_env  # noqa: F401  (registers hmrc/HMRC-v0)
    from hmrc_env.gym_env import HMRCJointEnv

    env = gymnasium.make("hmrc/HMRC-v0", horizon=0.2, normalize=True)
    need("pygame")  # the [marl] extra brings it: every declared render mode is then made and rendered
    assert env.metadata["render_modes"] == ["human", "rgb_array"]
    check_env(env.unwrapped)
    sb3_check_env(HMRCJointEnv("paper", horizon=0.2, normalize=True))
