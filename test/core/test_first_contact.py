"""The first-contact guard: its bound, the (36c) sign hysteresis, and eq. (36) left unchanged."""

from dataclasses import replace
import math

from hydro_force_control.controller import (BRANCH_PUSH, BRANCH_RETREAT, ControllerParams,
                                            ForceController)
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

T = 0.01
GUARD = ControllerParams(first_contact_guard=True)


def test_before_contact_the_guard_allows_the_approach_speed_f_d_over_k_t_d():
    c = ForceController(GUARD)
    k, td = GUARD.estimated_stiffness, GUARD.estimated_deadtime
    speeds = [c.step(0.0, 200.0, 0.0) and c.proxy_velocity for _ in range(300)]
    # The proxy alone would ask for (f_d - f) / B_x = 20 mm/s; the guard holds the speed at which
    # an impact anywhere ends at f_d once the n = T^_d / T commands in flight and this one
    # have arrived: a constant speed.
    speed = 200.0 / (k * (td + T))
    np.testing.assert_allclose(speeds, speed, rtol=1e-9)
    assert c.state.limited == 1 and c.state.bound_max == pytest.approx(speed)
    # The displacement in flight (the last n commands) and the next command fill the budget
    # f_d / K^_r exactly.
    assert c.displacement_in_flight() + T * speed == pytest.approx(200.0 / k, rel=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-80.0, 1200.0), st.sampled_from([0.0, 200.0, 500.0, 700.0])),
                min_size=1, max_size=200),
       st.floats(1e5, 5e6), st.floats(0.0, 1.5), st.floats(0.1, 1.0))
def test_the_commands_in_flight_never_predict_a_force_beyond_the_target(inputs, k, td, rho):
    # The guard's invariant: a new command adds displacement only while
    # f + K^_r rho (D + T v_x) <= f_d, and never at a rate above f_d / (K rho (T^_d + T)).
    c = ForceController(replace(GUARD, estimated_stiffness=k, estimated_deadtime=td))
    c.set_estimates(velocity_ratio=rho)
    for f, f_d in inputs:
        budget = (f_d - f) / (k * rho) - c.displacement_in_flight()
        c.step(f, f_d, 0.0)
        v_x = c.proxy_velocity
        if v_x > 0.0:
            assert T * v_x <= budget * (1 + 1e-9) + 1e-15
            assert v_x <= max(f_d - f, 0.0) / (k * rho * (td + T)) * (1 + 1e-9)


def test_the_branch_test_ignores_noise_around_zero_force_with_the_guard():
    rng = np.random.default_rng(0)
    noise = rng.normal(0.0, 2.0, 2000)          # ~the force noise of 2 kPa sensors
    plain = ForceController(ControllerParams())
    guarded = ForceController(GUARD)
    branches = {BRANCH_PUSH: 0, BRANCH_RETREAT: 0}
    for f in noise:
        plain.step(f, 200.0, 0.0)
        guarded.step(f, 200.0, 0.0)
        branches[plain.state.branch] += 1
        assert guarded.state.branch == BRANCH_PUSH
    # Eq. (36) takes the sign of f as it comes: about half the approach in the retreat branch.
    assert branches[BRANCH_RETREAT] > 0.3 * len(noise)


def test_the_sign_hysteresis_switches_beyond_the_deadband_only():
    c = ForceController(replace(GUARD, force_deadband=10.0))
    c.step(5.0, 200.0, 0.0)
    assert c.state.branch == BRANCH_PUSH             # V_D > V*_RE, sign held at +1
    c.step(-15.0, 200.0, 0.0)                        # clearly pulling: sign -1
    assert c.state.branch == BRANCH_RETREAT
    c.step(-3.0, 200.0, 0.0)                         # inside the band: keeps -1
    assert c.state.branch == BRANCH_RETREAT
    c.step(12.0, 200.0, 0.0)                         # clearly pushing again
    assert c.state.branch == BRANCH_PUSH
    c.reset()
    c.step(-3.0, 200.0, 0.0)                         # a reset starts from +1
    assert c.state.branch == BRANCH_PUSH


def test_with_the_extensions_off_their_parameters_change_nothing():
    # Eq. (36) stays the default and bit for bit the same whatever the extensions' settings.
    rng = np.random.default_rng(1)
    a = ForceController(ControllerParams())
    b = ForceController(ControllerParams(force_deadband=50.0, estimate_range=2.0,
                                         estimate_time_constant=3.0,
                                         contact_force_threshold=5.0))
    for k in range(500):
        f, f_d, v = rng.normal(300.0, 150.0), 200.0 + 500.0 * (k > 250), rng.normal(0, 1e-3)
        assert a.step(f, f_d, v) == b.step(f, f_d, v)
        assert a.state == b.state


def test_the_guard_also_bounds_eq_13_without_the_stabilizer():
    c = ForceController(replace(GUARD, stabilizer_enabled=False))
    c.step(0.0, 200.0, 0.0)
    bound = 200.0 / (GUARD.estimated_stiffness * (GUARD.estimated_deadtime + T))
    assert c.proxy_velocity == pytest.approx(bound) and c.state.bound_max == pytest.approx(bound)
    assert c.state.bound_min == -math.inf
    # Above the target the guard allows no push at all; the retreat is the proxy's.
    c.step(400.0, 200.0, 0.0)
    assert c.proxy_velocity <= 0.0 and c.state.bound_max == 0.0
