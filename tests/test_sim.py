"""The simulator (hmrc_env.sim): its single-env fast path is its batched step, bit for bit."""

import numpy as np
import pytest


@pytest.mark.parametrize(
    "scenario, overrides",
    [
        ("paper", {}),
        ("spatial", {}),
        ("individual_costs", {"n_robots": 9}),
        ("adaptive_human", {}),
        ("noisy", {}),
        ("many_robots", {"n_robots": 11, "force_limit": 3.0}),
    ],
)
def test_step_one_is_the_batched_step_bit_for_bit(scenario, overrides):
    """The ParallelEnv's single-env step gives exactly what the batched step gives at B = 1, and its
    folded info rows equal the info quantities of the new state to rounding."""
    from hmrc_env.scenarios import make_params
    from hmrc_env.sim import Simulator

    p = make_params(scenario, **overrides)
    one, batched = (Simulator(p, 1, info_rows=True) for _ in range(2))
    for s in (one, batched):
        s.rngs[0] = np.random.default_rng(3)
        s.reset()
    rng = np.random.default_rng(0)
    for _ in range(min(p.n_steps, 300)):
        u = rng.uniform(-1.5, 1.5, one.layout.n_u) * p.force_limit
        r1, rb = one.step_one(u), batched.step(u[None])
        np.testing.assert_array_equal(one.XT, batched.XT)
        np.testing.assert_array_equal(one.k, batched.k)
        assert r1.clipped == rb.clipped[0].tolist() and r1.truncated == bool(rb.truncated[0])
        assert r1.cost_position == rb.cost_position[0] and r1.cost_velocity == rb.cost_velocity[0]
        assert r1.cost_force == rb.cost_force[0].tolist()
        assert r1.robot_costs == rb.costs[0].tolist() or (r1.robot_costs is None and p.cost == "team")
        assert r1.total == (rb.team_cost[0] if p.cost == "team" else rb.costs[0].sum())
        np.testing.assert_array_equal(one.observe(), batched.observe())
        expected = np.concatenate(batched.info_quantities(), axis=1)[0]
        scale = np.abs(one._INFO[one._sys[0, 0]]).max() * np.abs(one.z).max() + np.abs(p.x_target).max()
        np.testing.assert_allclose(r1.info, expected, rtol=0, atol=1e-13 * scale)
