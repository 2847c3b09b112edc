"""The PettingZoo ``ParallelEnv`` of human–multi-robot collaboration (``hmrc_v0``)."""

from __future__ import annotations

import math
import operator
import warnings
from typing import Any

import gymnasium
import numpy as np
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from hmrc_env import model
from hmrc_env.optimum import cached_reference
from hmrc_env.options import EnvOptions
from hmrc_env.params import HMRCParams
from hmrc_env.rendering import check_render_mode, render_modes
from hmrc_env.sim import Simulator, check_seed

__all__ = ["HMRCParallelEnv"]

_DTYPE = operator.attrgetter("dtype")
_NDIM = operator.attrgetter("ndim")
#: Real dtypes: a joint action of these is converted in one go (others go through the checked loop).
_REAL = frozenset(map(np.dtype, np.typecodes["AllInteger"] + np.typecodes["Float"]))
#: Every agent's info keys, in order (J_star and J_ratio only with optimum_info).
_INFO_KEYS = ("human_force", "x_d", "x_d1", "cost_position", "cost_velocity", "cost_force", "cost")
_INFO_KEYS += ("force_clipped", "force", "J")


class HMRCParallelEnv(ParallelEnv):
    """A human and N robots carry one rigid object to a target (Liu & Ge).

    ## Description

    The object (mass ``m``) moves under the human's force and the robots' forces,
    ``m xdd = l1 + sum_i f_i``. The human is an impedance (PD) controller tracking a reference
    the robots cannot see, ``l1 = Kp (xd - x) + Kd (xd_dot - xdot)`` with ``xd = V1 w``,
    ``w_dot = U1 w``. The robots want the object on *their* reference ``xd1 = V2 w1``,
    ``w1_dot = U2 w1``, at the least force. Both references start at the object and decay to the
    target, the human's faster. Each robot holds its force for one control period ``dt``
    (zero-order hold); in between the linear dynamics are integrated exactly.

    The dynamics are linear and the cost quadratic, so the optimum of every scenario is
    computable (``hmrc_env.optimum``): scores are ratios to it.

    | | |
    |---|---|
    | Agents | ``robot_0 ... robot_{N-1}`` |
    | Action space | ``Box(-force_limit, force_limit, (dim,), float32)`` per robot (``normalize``: ``Box(-1, 1)``) |
    | Observation space | ``Box(-inf, inf, (n_y + N dim,), float32)`` per robot (``agent_obs="own"``: ``+ N``) |
    | State space | ``Box(-inf, inf, (n + N dim,), float32)`` |
    | Import | ``from hmrc_env import parallel_env`` |

    ## Action space

    Robot i's force ``f_i`` in newtons (a ``dim``-vector). A finite value beyond ``force_limit``
    is clipped per component (actuator saturation) and ``infos[agent]["force_clipped"]`` is
    True. NaN or inf, a wrong shape, or a missing or unknown agent raise ``ValueError`` naming
    the agent. With ``normalize=True`` (below) robot i's action is ``a_i = f_i / s_i`` instead.

    ## Observation space

    By default (``agent_obs="common"``) every robot sees the same vector, in SI units (``normalize``:
    below):

    | index | entry | unit |
    |---|---|---|
    | ``0 : dim`` | object velocity ``xdot`` | m/s |
    | ``dim : 2 dim`` | object position from the target ``x - x_target`` | m |
    | ``2 dim : n_y`` | the robots' reference state ``w1`` (their reference position when ``V2 = 1``) | m |
    | ``n_y : n_y + N dim`` | every robot's force of the previous step (0 at reset) | N |

    This is the paper's output ``y = C z`` (5) plus the communicated forces. The human's
    reference ``w`` is hidden. As every robot sees the same vector, ``reset`` and ``step`` return
    one new array per call, shared by all agents and read-only (``flags.writeable`` is False):
    copy it (``np.array(obs[agent])``) to modify it in place. In ``noisy``, Gaussian noise is added to y. With
    ``observation="state"`` the first block is the full state ``z = [xdot, x, w, w1]``
    (privileged, meant for oracles; no noise).

    ``agent_obs="own"`` gives each robot a view of its own instead, for a policy shared by the
    robots (parameter sharing), which sees the same input on every robot and so must act alike:

    | index | entry | unit |
    |---|---|---|
    | ``0 : n_y`` | ``[xdot, x - x_target, w1]``, as above (``z`` with ``observation="state"``) | m/s, m |
    | ``n_y : n_y + dim`` | this robot's own force of the previous step | N |
    | ``n_y + dim : n_y + N dim`` | the other robots' previous forces, in the order ``i+1, ..., N-1, 0, ..., i-1`` | N |
    | ``n_y + N dim : n_y + N dim + N`` | the robot's one-hot id (``robot_i``: 1 at entry i) | 1 |

    The first ``n_y + N dim`` entries are the common vector's, permuted (so in the same units,
    with ``normalize`` too); the id is SuperSuit's ``agent_indicator_v0`` convention. Each robot
    then gets its own read-only row of one new array. A nonlinear shared policy (an MLP) can
    compute a different gain for each robot from the id; a linear one cannot, its robots' actions
    differ only by a signal that does not depend on the state (``hmrc_env.shared_policy`` prices
    both).

    ## Learner-friendly units (``normalize=True``)

    The same physics in O(1) numbers, for off-the-shelf learners (``hmrc_env.scaling``):

    * robot i's action ``a_i`` in ``[-1, 1]^dim`` is the force ``s_i a_i``, by default
      ``s_i = 10 N sqrt(R_min / R_i)`` (``env.scaling.force``): every robot's action unit costs
      the same, ``R_i s_i^2 = R_min (10 N)^2`` (``paper``: 3.16 N and 10 N, above the optimum's
      0.78 N and 7.8 N peaks). ``force_scale`` gives one scale [N] for every robot, or one per
      robot, or ``"team_split"``: ``s_i = 10 N R_min / R_i``, the team optimum's split of the force
      (``paper``: 1 N and 10 N, both optimum peaks at 0.78 units), with which one action shared by
      the robots can be optimal (``hmrc_env.shared_policy``; the default scales cap a shared policy
      at 1.1305 J* on ``paper``, 1.094 on ``many_robots``). ``|a| > 1`` is clipped to 1 and
      reported as ``force_clipped``; ``force_limit`` still applies;
    * observations are divided entrywise by ``env.scaling.obs``: velocities by ``x_scale`` per
      second, positions and reference states by ``x_scale = max |x_start - x_target|`` (0.2 m on
      ``paper``), robot i's forces by ``s_i``. ``obs_unit="rms"``: each motion entry by its RMS
      along the nominal zero-force episode instead (``paper``: about 0.05), O(1) over the whole
      episode rather than at its start (the SB3 baselines' choice). ``state()`` is divided by
      ``env.scaling.state``, the same units for ``z`` and the forces (a centralised critic's input);
    * rewards are the exact negative cost in units of ``env.scaling.cost_unit = J* / n_steps``
      (the nominal episode's optimum's mean cost per step), so on a fixed-system scenario an
      episode's mean reward per step is exactly ``-J/J*``. ``reward_unit="episode"``: in units of
      ``J*`` instead, so an episode's return is exactly ``-J/J*`` and discounted returns (a
      critic's targets) are O(1), not O(100) (``docs/integrations.md``, the MAPPO diagnosis); a
      number ``c > 0``: in units of ``c J*``.

    Infos stay in SI units.

    ## Rewards

    Minus the exact integral of the paper's cost (6) over the step (errata E4: ``q_pos`` weighs
    position, ``q_vel`` velocity)::

        r = -int_t^{t+dt} [ q_pos |x - xd1|^2 + q_vel |xdot|^2 + sum_i R_i |f_i|^2 ] dt

    so an episode's return is exactly minus the cost ``Gamma`` over the horizon, for any dt. In
    team scenarios every robot receives this reward. With ``cost="individual"`` robot i receives
    ``-int [ q_pos_i |x - xd1|^2 + q_vel_i |xdot|^2 + R_i |f_i|^2 ] dt``.

    ## Starting state

    The object at rest at ``x_start`` (0.2 m from the target in ``paper``); both references start
    at the object. ``randomized_human`` draws the human and the start from the reset seed.

    ## Episode end

    No termination: the task has no failure state. Truncation after ``horizon`` seconds
    (``n_steps = round(horizon / dt)`` steps); ``agents`` is then empty and ``step`` raises
    until ``reset``. ``max_cycles`` gives the horizon in steps instead (``horizon = max_cycles dt``).

    ## Info

    Each agent's info holds ``human_force`` (the human's force at the new sample, i.e. at the end of
    the step just taken, N), ``x_d`` and ``x_d1`` (the human's and the robots' desired positions at
    that sample, m, absolute), the
    unweighted integrals ``cost_position`` and ``cost_velocity``, this robot's ``cost_force``
    (``dt R_i |f_i|^2``), its total ``cost`` (= -reward in SI units), ``force_clipped`` and the
    applied ``force`` (N). ``J`` is the episode's cost so far (the team cost, or the sum of the
    robots' costs under ``cost="individual"``), and with ``optimum_info`` ``J_star``, the episode's
    exact optimum (``hmrc_env.optimum.reference``, the evaluator's J*), and ``J_ratio = J / J_star``.
    At truncation they are the episode's J, J* and J/J*, so any library's info logger reports the
    distance to the optimum. J* is solved once per distinct episode system
    (``hmrc_env.optimum.cached_reference``): when the env is built on a fixed-system scenario (so
    parameters whose J* cannot be computed are refused there), else at each reset.
    ``optimum_info=None`` (default) turns it on except where that is costly: when every episode draws
    a new human (``randomized_human``: one solve per episode, about as costly as the episode itself)
    or an episode is longer than ``OPTIMUM_INFO_MAX_STEPS`` (100,000) steps; ``True`` or ``False``
    force it on or off.

    ``reset`` returns infos with the same keys, types and shapes (zero costs, zero forces), as
    TorchRL builds its info spec from them. Every agent's info holds its own arrays.

    ``info="episode"`` keeps only ``J`` (and, with ``optimum_info``, ``J_star`` and ``J_ratio``),
    the keys of ``HMRCGymVectorEnv``'s infos; everything else about the env is unchanged (the same
    observations and rewards, bit for bit). It is meant for training with many robots, where the
    per-agent infos are most of the cost: at N = 256 a step is 2.5 times cheaper, and
    TorchRL's ``PettingZooWrapper``, which turns every info entry of every agent into a tensor at
    each step, runs 1.7 (N = 64) to 2.1 (N = 256) times as fast.

    ## Arguments

    ``parallel_env(scenario="paper", *, observation="output", agent_obs="common", render_mode=None,
    max_cycles=None, normalize=False, force_scale=None, reward_unit="step", obs_unit="start",
    optimum_info=None, info="full", memory_budget_gib=8.0, **overrides)``: the keywords but
    ``render_mode`` are :class:`hmrc_env.options.EnvOptions`, which every view takes;
    ``scenario`` names a preset (see ``hmrc_env.SCENARIOS``) or is an ``HMRCParams``;
    ``overrides`` are any ``HMRCParams`` fields, e.g. ``n_robots=4, dt=0.001``. Unknown names
    and values of the wrong type (``normalize="yes"``, ``info=None``) raise ``TypeError`` naming
    what is valid; impossible values raise ``ValueError`` (the
    horizon must be a whole number of control periods), and so do parameters whose motion would
    leave the float32 range of the observations within the horizon (``hmrc_env.limits``).
    ``max_cycles`` (steps) and ``horizon`` together are an error; ``force_scale`` (N: one number,
    or one per robot, or ``"team_split"``; default per robot, above) needs ``normalize=True``. ``memory_budget_gib``:
    the estimated memory of the simulator and the observations (from ``n_robots``,
    ``horizon / dt``) above which construction raises ``ValueError`` with the estimate.
    ``render_mode``: ``"human"`` or ``"rgb_array"``, drawn with pygame (the ``render`` extra); without
    pygame ``metadata["render_modes"]`` is empty (so Gymnasium's ``check_env`` tests only what can be
    served) and asking for a render mode raises ``ImportError`` naming the install.
    ``reset(seed=None, options=None)``: ``seed`` is None or a Python or NumPy integer >= 0 (else
    ``TypeError``/``ValueError`` naming ``seed``). The env takes no reset options; any given are
    reported with a warning (PettingZoo's API test passes a dummy one, so they are not an error).
    A state that stops being finite during a step raises ``hmrc_env.sim.SimulationError``
    naming the step.

    ## Version history

    * v0: initial release.
    """

    metadata = {"name": "hmrc_v0", "render_modes": ["human", "rgb_array"], "render_fps": 30, "is_parallelizable": True}

    def __init__(self, scenario: str | HMRCParams = "paper", *, render_mode: str | None = None, **kwargs: Any) -> None:
        check_render_mode(render_mode)
        # the modes this install can serve (none without pygame), for the upstream checkers
        self.metadata = {**type(self).metadata, "render_modes": render_modes()}
        options, overrides = EnvOptions.split(kwargs)
        setup = options.resolve(scenario, **overrides)
        self.params = p = setup.params
        self.max_cycles = p.n_steps
        self.optimum_info = setup.optimum_info
        self.info = options.info
        # The learner-friendly units (hmrc_env.scaling); None in SI units.
        self.scaling = setup.scaling
        self.scenario = scenario if isinstance(scenario, str) else "custom"
        self.observation = observation = options.observation
        self.agent_obs = options.agent_obs
        self.render_mode = render_mode
        # One observation copy per agent, plus the buffer.
        self.simulator = Simulator(
            p, 1, observation, obs_copies=p.n_robots + 1, info_rows=True, memory_budget_gib=options.memory_budget_gib
        )
        self.possible_agents = [f"robot_{i}" for i in range(p.n_robots)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        # The joint action's values in robot order, as a tuple (itemgetter of one key returns the value).
        getter = operator.itemgetter(*self.possible_agents)
        self._in_order = getter if p.n_robots > 1 else (lambda actions: (getter(actions),))
        self._team = p.cost == "team"
        d = p.dim
        # Each robot's own view (agent_obs="own"), or None: the common vector.
        self._view = setup.agent_view(self.simulator.n_obs)
        n_obs = self.simulator.n_obs if self._view is None else self._view.n_obs
        self.observation_spaces = {
            a: gymnasium.spaces.Box(-np.inf, np.inf, (n_obs,), np.float32) for a in self.possible_agents
        }
        bound = setup.bound
        self.action_spaces = {a: gymnasium.spaces.Box(-bound, bound, (d,), np.float32) for a in self.possible_agents}
        L = self.simulator.layout
        self.state_space = gymnasium.spaces.Box(-np.inf, np.inf, (L.n + L.n_u,), np.float32)
        self._np_random: np.random.Generator | None = None
        self._renderer = None
        self._J = 0.0  # the episode's cost so far (team, or summed individual costs)
        self._info_template = dict.fromkeys(_INFO_KEYS)
        self._info_template["force_clipped"] = False
        self._all_false = dict.fromkeys(self.possible_agents, False)
        self._all_true = dict.fromkeys(self.possible_agents, True)
        self._ref = None  # this episode's hmrc_env.optimum.Reference, with optimum_info
        if self.optimum_info and p.randomization is None:  # one solve for every episode: refuse now if it fails
            cached_reference(self.episode_params, self.sampled_systems())

    # ------------------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        return self.action_spaces[agent]

    # ------------------------------------------------------------------------------ model views
    @property
    def episode_params(self) -> HMRCParams:
        """This episode's parameters (the drawn human in ``randomized_human``). Privileged."""
        return self.simulator.episode_params[0]

    @property
    def step_count(self) -> int:
        return int(self.simulator.k[0])

    def sampled_systems(self) -> list[model.SampledSystem]:
        """This episode's exact sampled systems, one per step or one if constant. Privileged."""
        return self.simulator.systems_for(0)

    # ------------------------------------------------------------------------------ API
    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        if options:
            # Not an error: PettingZoo's parallel_api_test passes a dummy option. Never silent, though.
            warnings.warn(f"hmrc_v0 takes no reset options; ignoring {sorted(options)}", stacklevel=2)
        seed = check_seed(seed)
        if seed is not None or self._np_random is None:
            self._np_random, _ = seeding.np_random(seed)
        sim = self.simulator
        sim.rngs[0] = self._np_random
        sim.reset()
        self.agents = list(self.possible_agents)
        obs = self._observations()
        self._J = 0.0
        self._ref = cached_reference(self.episode_params, self.sampled_systems()) if self.optimum_info else None
        zeros = [0.0] * self.params.n_robots
        quantities = np.concatenate(sim.info_quantities(), axis=1)[0]
        infos = self._infos(quantities, 0.0, 0.0, 0.0, zeros, [False] * len(zeros))
        if self.render_mode == "human":
            self.render()
        return obs, infos

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError("step() called after the episode ended (or before reset): call reset() first")
        u = self._joint_action(actions)
        scaling = self.scaling
        if scaling is not None:  # action units -> newtons (hmrc_env.scaling)
            u, beyond = scaling.forces(u)
        res = self.simulator.step_one(u)
        obs = self._observations()
        truncated = res.truncated
        self._J += res.total
        cost = res.robot_costs  # each robot's; None in team scenarios
        clipped = res.clipped
        if scaling is not None:
            beyond = beyond.reshape(self.params.n_robots, -1).any(axis=1).tolist()
            clipped = [a or b for a, b in zip(beyond, clipped, strict=True)]
        if cost is None:  # team: every robot's cost is the team's
            cost = res.total
            r = -res.total if scaling is None else -res.total / scaling.cost_unit
            rewards = dict.fromkeys(self._all_false, r)  # from a dict: presized, no hashing
        elif scaling is None:
            rewards = {a: -c for a, c in zip(self.agents, cost, strict=True)}
        else:
            unit = scaling.cost_unit
            rewards = {a: -c / unit for a, c in zip(self.agents, cost, strict=True)}
        infos = self._infos(res.info, cost, res.cost_position, res.cost_velocity, res.cost_force, clipped)
        # No robot terminates, so every live step's agents are possible_agents: copy prebuilt dicts.
        terminations = self._all_false.copy()
        truncations = (self._all_true if truncated else self._all_false).copy()
        if truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The centralised view: ``[z, every robot's previous force]`` (float32; with ``normalize``
        divided by ``scaling.state``, in the units of the observation)."""
        state = self.simulator.state()[0]
        return state if self.scaling is None else state / self.scaling.state

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self._renderer is None:
            from hmrc_env.rendering import Renderer

            self._renderer = Renderer(self.params, self.render_mode, self.metadata["render_fps"])
        sim = self.simulator
        l1, xd, xd1 = sim.info_quantities()
        return self._renderer.draw(
            x=sim.z[0, sim.layout.pos] + self.params.x_target,
            x_d=xd[0],
            x_d1=xd1[0],
            human_force=l1[0],
            forces=sim.u_prev[0].reshape(self.params.n_robots, self.params.dim),
            t=self.step_count * self.params.dt,
        )

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------------------ helpers
    def _observations(self) -> dict[str, np.ndarray]:
        """One new read-only observation array, shared by every agent (they all see the same vector);
        with ``agent_obs="own"`` each agent's own row of one new read-only array."""
        o = self.simulator.observe_one()
        if self.scaling is not None:
            o = o / self.scaling.obs
        if self._view is not None:
            own = self._view(o)
            own.flags.writeable = False
            return dict(zip(self.possible_agents, own, strict=True))
        o.flags.writeable = False
        return dict.fromkeys(self._all_false, o)  # every agent is live when this is called

    def _infos(
        self,
        quantities: np.ndarray,
        cost: float | list[float],
        c_pos: float,
        c_vel: float,
        c_force: list[float],
        clipped: list[bool],
    ) -> dict[str, dict[str, Any]]:
        """Every agent's info, with its own arrays (``info="full"``); reset passes zero costs (same keys
        and types).

        ``quantities`` is ``[human force, x_d, x_d1]`` ``(3 dim,)``; ``cost`` is the team's cost, or
        each robot's. The arrays are built for all agents at once: agent i's are rows i of ``(N, dim)``
        arrays, views that share no memory with another agent's. Values common to every agent are set
        once in a template that each agent's info copies."""
        episode = {"J": self._J}
        if self._ref is not None:
            episode["J_star"], episode["J_ratio"] = self._ref.J_star, self._ref.ratio(self._J)
        if self.info == "episode":  # the episode's figures only, still in a dict of its own per agent
            return {a: episode.copy() for a in self.agents}
        sim, N, d = self.simulator, self.params.n_robots, self.params.dim
        l1, xd, xd1 = quantities.reshape(3, 1, d).repeat(N, axis=1)
        forces = sim.u_prev_one.astype(np.float32).reshape(N, d)
        base = self._info_template.copy()  # force_clipped is False in it
        base["cost_position"], base["cost_velocity"] = c_pos, c_vel
        team = not isinstance(cost, list)
        if team:
            base["cost"] = cost
        base.update(episode)  # J in its place (last of the template), then J_star and J_ratio
        infos = self._all_false.copy()  # presized, in agent order: each store below replaces a value
        # Every column has N entries; the agents come first so that zip stops at them (strict would
        # ask each array's iterator for one row more).
        for a, h, x, x1, cf, f in zip(self.agents, l1, xd, xd1, c_force, forces, strict=False):
            info = base.copy()
            info["human_force"] = h
            info["x_d"] = x
            info["x_d1"] = x1
            info["cost_force"] = cf
            info["force"] = f
            infos[a] = info
        # Per-robot costs, and the clip flags once any robot was clipped: the loop above stays short.
        if not team:
            for info, c in zip(infos.values(), cost, strict=True):
                info["cost"] = c
        if True in clipped:
            for info, cl in zip(infos.values(), clipped, strict=True):
                info["force_clipped"] = cl
        return infos

    def _joint_action(self, actions: dict[str, Any]) -> np.ndarray:
        """The forces ``(N dim,)`` float64 of a joint action: when every robot gives a C-contiguous
        ``(dim,)`` NumPy array of one real dtype, their bytes are joined and converted in one go;
        the per-robot loop only for other inputs and to name the robot at fault."""
        if not isinstance(actions, dict):
            raise TypeError(f"actions must be a dict from agent id to force, got {type(actions).__name__}")
        if actions.keys() != self._index.keys():
            unknown = sorted(set(actions) - set(self.agents), key=str)
            missing = sorted(set(self.agents) - set(actions))
            raise ValueError(f"actions: unknown agent(s) {unknown}, missing agent(s) {missing}; expected {self.agents}")
        values = self._in_order(actions)
        n = len(values)
        # Every value an ndarray of one real dtype and shape (dim,): their bytes, joined, are the joint
        # action. Each check counts matches in a list (equality tests identity first: no hashing).
        if list(map(type, values)).count(np.ndarray) == n:
            dtypes = list(map(_DTYPE, values))
            dt = dtypes[0]
            one_shape = list(map(_NDIM, values)).count(1) == n and list(map(len, values)).count(self.params.dim) == n
            if dtypes.count(dt) == n and dt in _REAL and one_shape:
                try:
                    raw = b"".join(values)  # the buffer protocol, without a copy per array
                except (BufferError, TypeError, ValueError):  # a strided array exports no bytes
                    raw = None
                if raw is not None:
                    u = np.frombuffer(raw, dt).astype(np.float64)
                    # A finite sum means every force is finite (NaN and inf propagate); else the loop decides.
                    if math.isfinite(np.add.reduce(u)):
                        return u
        return self._joint_action_checked(actions)

    def _joint_action_checked(self, actions: dict[str, Any]) -> np.ndarray:
        """:meth:`_joint_action` one robot at a time: any array-like, and the error naming the robot."""
        d = self.params.dim
        u = np.empty(len(self.agents) * d)
        for i, a in enumerate(self.possible_agents):
            f = np.asarray(actions[a])
            if f.dtype.kind not in "iuf":
                raise ValueError(f"action of {a}: {actions[a]!r} is not a real numeric array of shape ({d},)")
            if f.shape != (d,):
                raise ValueError(f"action of {a}: shape {f.shape} is invalid, expected ({d},)")
            u[i * d : (i + 1) * d] = f
        if not np.isfinite(u).all():
            bad = [a for i, a in enumerate(self.possible_agents) if not np.isfinite(u[i * d : (i + 1) * d]).all()]
            raise ValueError(f"action of {bad[0]} is not finite (NaN or inf): {actions[bad[0]]!r}")
        return u
