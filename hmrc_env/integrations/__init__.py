"""Adapters of HMRC to learning frameworks, each over the public core of :mod:`hmrc_env`.

* :mod:`~hmrc_env.integrations.gym_vector`: a ``gymnasium.vector.VectorEnv`` of the joint view;
* :mod:`~hmrc_env.integrations.sb3`: Stable-Baselines3 ``VecEnv``s (joint, shared, per robot);
* :mod:`~hmrc_env.integrations.torchrl`: a native batched TorchRL env;
* :mod:`~hmrc_env.integrations.benchmarl`: a BenchMARL task, HMRC's algorithm configs and a CLI;
* :mod:`~hmrc_env.integrations.rllib`: RLlib's env creator, a J/J* callback and a PPO config.

Each needs its framework (an extra of the package); importing this package loads none of them.
"""

from types import MappingProxyType

#: The env options for multi-agent learners whose robots share one policy (any ``parallel_env``
#: keyword): learner units, forces scaled as the team optimum splits them (so one shared action can
#: be optimal), each robot's own view, and rewards in units of J* per episode (a critic's targets of
#: order one). BenchMARL's ``TASK_CONFIG`` and the RLlib example's ``--marl-options`` use them.
MARL_ENV_OPTIONS = MappingProxyType(
    {"normalize": True, "force_scale": "team_split", "agent_obs": "own", "reward_unit": "episode"}
)
