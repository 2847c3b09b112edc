"""Parameter validation and scenario presets: every bad value names the field."""

import math

import numpy as np
import pytest

from hmrc_env import HMRCParams, make_params, scenario_names
from hmrc_env.lq import ModelError
from hmrc_env.model import initial_state


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"m": 0.0}, "m="),
        ({"m": -1.0}, "m="),
        ({"m": math.nan}, "m="),
        ({"R": (0.01, 0.0)}, "R="),
        ({"R": (0.01, 0.001, 0.002)}, "R="),
        ({"n_robots": 3, "R": (0.01, 0.001)}, "R="),
        ({"n_robots": 0}, "n_robots="),
        ({"dt": 0.0}, "dt="),
        ({"dt": -0.01}, "dt="),
        ({"horizon": 0.005, "dt": 0.01}, "horizon="),
        ({"force_limit": 0.0}, "force_limit="),
        ({"Kp": np.eye(2)}, "Kp="),
        ({"V1": np.ones((1, 2))}, "V1="),
        ({"U1": np.ones((2, 3))}, "U1="),
        ({"w0": (0.1, 0.2)}, "w0="),
        ({"x_start": (0.1, 0.2)}, "x_start="),
        ({"q_pos": -1.0}, "q_pos="),
        ({"q_pos": (1.0, 2.0)}, "q_pos="),
        ({"coupling": "sloppy"}, "coupling="),
        ({"cost": "selfish"}, "cost="),
        ({"obs_noise_std": (0.1, 0.1)}, "obs_noise_std="),
        ({"obs_noise_std": -0.1}, "obs_noise_std="),
        ({"Kd": np.inf}, "Kd="),
        ({"Kp": -900.0}, "Kp="),
        ({"Kd": [[60.0, 0.0], [0.0, -1.0]], "dim": 2, "Kp": 900.0, "x_start": (0.2, 0.1)}, "Kd="),
        ({"horizon": 0.015, "dt": 0.01}, "horizon="),
    ],
)
def test_impossible_values_raise_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        HMRCParams(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "field"), [({"n_robots": 2.0}, "n_robots="), ({"m": "1"}, "m="), ({"dim": True}, "dim=")]
)
def test_wrong_types_raise_type_error(kwargs, field):
    with pytest.raises(TypeError, match=field):
        HMRCParams(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"U1": [[0.0, 1.0], [1.0]]}, "U1="),
        ({"Kp": [[900.0], [1.0, 2.0]]}, "Kp="),
        ({"x_start": "0.2"}, "x_start="),
        ({"U2": "fast"}, "U2="),
        ({"n_robots": ""}, "n_robots="),
        ({"n_robots": np.array([-9.1])}, "n_robots="),
        ({"n_robots": np.array([2])}, "n_robots="),
        ({"dt": np.array([0.01])}, "dt="),
        ({"R": [0.01, "a"]}, "R="),
        ({"q_pos": [[1.0], [2.0, 3.0]]}, "q_pos="),
        ({"coupling": ["physical"]}, "coupling="),
        ({"m": 1 + 1j}, "m="),
    ],
)
def test_odd_inputs_raise_type_error_naming_the_field(kwargs, field):
    with pytest.raises(TypeError, match=field):
        HMRCParams(**kwargs)


def test_numpy_scalars_and_zero_d_arrays_are_numbers():
    p = HMRCParams(
        m=np.float32(2.0), n_robots=np.int64(3), dim=np.array(1), Kp=np.array(800.0), horizon=np.float64(2.0)
    )
    assert (p.m, p.n_robots, p.dim, p.horizon) == (2.0, 3, 1, 2.0) and type(p.n_robots) is int
    with pytest.raises(ValueError, match=r"n_robots=np.int64\(-2\) is invalid"):
        make_params("individual_costs", n_robots=np.int64(-2))
    with pytest.raises(TypeError, match="n_robots=''"):
        make_params("individual_costs", n_robots="")


def test_float32_dt_is_accepted_when_the_horizon_is_whole_to_float32_precision():
    p = HMRCParams(dt=np.float32(0.01))
    assert p.n_steps == 800 and p.dt == 0.01  # taken as horizon / n_steps
    assert HMRCParams(dt=np.float32(0.001), horizon=np.float32(2.0)).n_steps == 2000
    with pytest.raises(ValueError, match=r"horizon=8\.0 .*dt=0\.01049"):
        HMRCParams(dt=np.float32(0.0105))
    with pytest.raises(ValueError, match="horizon="):
        HMRCParams(dt=0.01 * (1 + 1e-7))  # a float64 dt must be whole to 1e-9


@pytest.mark.parametrize("limit", [1e300, 1e39, 1e-40])
def test_force_limit_must_fit_float32(limit):
    with pytest.raises(ValueError, match=r"force_limit=.*float32"):
        HMRCParams(force_limit=limit)


def test_unknown_scenario_and_parameter_list_the_valid_names():
    with pytest.raises(ValueError, match=r"valid names.*paper"):
        make_params("papr")
    with pytest.raises(TypeError, match=r"unknown parameter.*\['n_robot'\].*n_robots"):
        make_params("paper", n_robot=3)


def test_references_start_at_the_object_also_when_the_start_is_overridden():
    p = make_params("paper", x_start=0.35, x_target=0.05)
    z0 = initial_state(p)
    np.testing.assert_allclose(z0, [0.0, 0.3, 0.3, 0.3])
    # a 2-D reference generator (damped oscillator) still starts at the object: V1 w0 = x - x_target
    q = make_params("paper", U1=[[0.0, 1.0], [-4.0, -2.0]], V1=[[1.0, 0.0]], coupling="physical")
    np.testing.assert_allclose(q.V1 @ q.w0_resolved, q.x_start - q.x_target)


def test_force_weights_follow_n_robots():
    assert np.allclose(make_params("paper").R_resolved, [0.01, 0.001])
    r = make_params("paper", n_robots=4, dt=0.001).R_resolved
    assert r.shape == (4,) and r[0] == pytest.approx(0.01) and r[-1] == pytest.approx(0.001)
    assert len(set(np.round(make_params("many_robots", n_robots=256).R_resolved, 12))) == 256


def test_every_scenario_builds_and_accepts_overrides():
    for name in scenario_names():
        p = make_params(name, dt=0.02)
        assert p.dt == 0.02 and p.n_steps == round(p.horizon / 0.02)
    ind = make_params("individual_costs", n_robots=5)
    assert ind.q_pos.shape == (5,) and ind.cost == "individual"
    assert make_params("spatial").dim == 3


def test_params_are_frozen_and_arrays_read_only():
    p = make_params("paper")
    with pytest.raises(AttributeError):
        p.m = 2.0
    with pytest.raises(ValueError):
        p.Kp[0, 0] = 1.0


def test_profile_times_must_be_finite():
    from hmrc_env import HumanProfile

    with pytest.raises(ValueError, match="finite"):
        HumanProfile(times=(0.0, np.inf), kp_scale=(1.0, 2.0), kd_scale=(1.0, 1.0))


# ---------------------------------------------------------------------------------------------- sizes, small items
@pytest.mark.parametrize("V, w0", [("V1", "w0"), ("V2", "w1_0")])
def test_a_reference_map_that_cannot_start_at_the_object_is_refused(V, w0):
    """w0=None promises V1 w0 = x_start - x_target; V1 = 0 cannot keep it (it used to give w0 = 0)."""
    with pytest.raises(ValueError, match=rf"{V}=.*start the .* reference at the object.*pass {w0}"):
        HMRCParams(**{V: 0.0})
    p = HMRCParams(**{V: 0.0, w0: 0.0})  # explicit: a reference that starts (and stays) at the target
    assert p.replace(x_start=0.0).x_start[0] == 0.0  # no offset: nothing to reach, accepted
    lay_V = getattr(HMRCParams(x_start=0.3, dim=2, **{V: np.diag([1.0, 2.0])}), V)
    assert lay_V.shape == (2, 2)  # a full-rank map reaches any start


def test_team_parameters_cost_nothing_that_grows_with_n_robots():
    """A team parameter set with 2^24 robots is built in milliseconds, so that the size checks that
    refuse it (the simulator's and the optimum's memory budgets) run before anything is allocated."""
    import time

    from hmrc_env.limits import check_optimum_memory
    from hmrc_env.params import MAX_FORCES

    t0 = time.perf_counter()
    p = HMRCParams(n_robots=MAX_FORCES)
    with pytest.raises(ValueError, match=rf"n_robots={MAX_FORCES}, dim=1, horizon/dt=800: the exact optimum.*GiB"):
        check_optimum_memory(p)
    assert time.perf_counter() - t0 < 0.5
    with pytest.raises(ValueError, match=r"horizon/dt=100000000000: the exact optimum J\* would need about"):
        check_optimum_memory(HMRCParams(horizon=1e9))
    check_optimum_memory(HMRCParams(n_robots=64))  # the sizes the benchmark uses pass


@pytest.mark.parametrize("cost", ["team", "individual"])
def test_more_force_components_than_any_use_can_hold_are_refused_before_allocating(cost):
    """Individual costs spread a scalar weight over n_robots entries: 10**9 robots would be 8 GB per
    array before any memory check. MAX_FORCES (2^24) refuses that first, naming the field."""
    import time

    from hmrc_env.params import MAX_FORCES

    t0 = time.perf_counter()
    for n, dim in ((10**9, 1), (MAX_FORCES // 2 + 1, 2)):
        with pytest.raises(ValueError, match=rf"n_robots={n} is invalid: expected n_robots \* dim <= {MAX_FORCES}"):
            HMRCParams(n_robots=n, dim=dim, cost=cost)
    assert time.perf_counter() - t0 < 0.1


def test_the_optimum_refuses_what_is_not_a_parameter_set_or_too_large():
    from hmrc_env import optimum

    for f in (optimum.reference, optimum.reference_cost, optimum.zero_force_cost, optimum.nash_costs):
        with pytest.raises(TypeError, match="params=None is invalid: expected an HMRCParams"):
            f(None)
    with pytest.raises(ValueError, match=r"n_robots=100000.*exact optimum"):
        optimum.reference(HMRCParams(n_robots=100_000))  # was a 74.5 GiB MemoryError


@pytest.mark.parametrize("R, q_pos", [(1e9, 1e-6), (1e9, 1e-3), (1e12, 1e3)])
def test_the_team_optimum_never_exceeds_zero_force(R, q_pos):
    """Expensive forces: J* and J_zero agree to rounding, which put J* above J_zero (by ~1e-13 here,
    up to 7e-6 elsewhere). Zero force is admissible, so J* <= J_zero exactly, and the score is NaN."""
    from hmrc_env import optimum

    p = HMRCParams(R=(R, R), q_pos=q_pos)
    ref = optimum.reference(p)
    raw = optimum.reference_cost(p)
    assert raw == pytest.approx(ref.J_zero, rel=1e-9)  # the unclamped value: the same up to rounding
    assert ref.J_star <= ref.J_zero
    if raw > ref.J_zero:
        assert ref.J_star == ref.J_zero and math.isnan(optimum.score(ref.J_zero, ref))
    with pytest.raises(ModelError, match="exceeds J_zero"):
        optimum._at_most_zero_force(1.01, 1.0)
