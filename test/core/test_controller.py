"""Force controller: eq. (13) and the stabilizer of eq. (36), corrected (docs/paper-notes.md)."""

import dataclasses
import math

from hydro_force_control.controller import (BRANCH_OFF, BRANCH_PUSH, BRANCH_RETREAT,
                                            ControllerParams, energy_window_length,
                                            ForceController)
from hydro_force_control.hydraulics import QuasiStaticModel
import pytest

MODEL = QuasiStaticModel()
# Paper Sec. 5.1: T = 0.01 s, M_x = 8 kg, B_x = 1e4 N s/m, so M_x + B_x T = 108 kg.
DEN = 8.0 + 1.0e4 * 0.01


def plain(**kw):
    return ForceController(ControllerParams(stabilizer_enabled=False, **kw), MODEL)


def stabilized(**kw):
    return ForceController(ControllerParams(stabilizer_enabled=True, **kw), MODEL)


# ---------------------------------------------------------------- parameters
def test_defaults_are_the_papers():
    p = ControllerParams()
    assert (p.period, p.proxy_mass, p.proxy_viscosity) == (0.01, 8.0, 1.0e4)
    assert (p.estimated_stiffness, p.estimated_mass, p.estimated_deadtime) == (5.0e5, 6.0, 0.3)
    assert (p.velocity_bound_min, p.velocity_creep_min) == (-2.5e-2, -1.0e-4)
    assert (p.velocity_creep_max, p.velocity_bound_max) == (5.0e-4, 2.0e-2)
    assert p.stabilizer_enabled is True


@pytest.mark.parametrize('field, value', [
    ('period', 0.0), ('proxy_mass', -1.0), ('proxy_viscosity', 0.0),
    ('estimated_stiffness', 0.0), ('estimated_mass', -0.1), ('estimated_deadtime', -0.01),
    ('proxy_mass', float('nan')), ('stabilizer_enabled', 1), ('period', 'fast')])
def test_invalid_params_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        ControllerParams(**{field: value})


def test_zero_mass_and_zero_deadtime_estimates_are_allowed():
    p = ControllerParams(estimated_mass=0.0, estimated_deadtime=0.0)
    assert p.window_length == 0


@pytest.mark.parametrize('bounds', [
    (-2.5e-2, -1e-4, 5e-4, 1e-4),      # v_P < v_p
    (-1e-5, -1e-4, 5e-4, 2e-2),        # v_N > v_n
    (-2.5e-2, 1e-5, 5e-4, 2e-2),       # v_n > 0
    (-2.5e-2, -1e-4, 0.0, 2e-2)])      # v_p = 0
def test_velocity_bound_ordering_is_enforced(bounds):
    names = ('velocity_bound_min', 'velocity_creep_min', 'velocity_creep_max',
             'velocity_bound_max')
    with pytest.raises(ValueError, match='v_N < v_n < 0 < v_p < v_P'):
        ControllerParams(**dict(zip(names, bounds)))


@pytest.mark.parametrize('deadtime, period, n', [
    (0.0, 0.01, 0), (0.005, 0.01, 0), (0.01, 0.01, 1), (0.03, 0.01, 3), (0.07, 0.01, 7),
    (0.3, 0.01, 30), (0.305, 0.01, 30), (0.3099, 0.01, 30), (0.6, 0.01, 60), (1.2, 0.01, 120),
    (0.01, 0.003, 3), (0.25, 0.1, 2)])
def test_window_length_is_floor_of_estimated_deadtime_over_period(deadtime, period, n):
    # 0.3 / 0.01 and 0.07 / 0.01 are not exact in binary; an exact multiple must still count.
    assert energy_window_length(deadtime, period) == n
    assert ControllerParams(estimated_deadtime=deadtime, period=period).window_length == n


# ---------------------------------------------------------------- eq. (13)
def test_eq13_by_hand_without_stabilizer():
    c = plain()
    u1 = c.step(0.0, 500.0, 0.0)
    v1 = (500.0 * 0.01) / DEN                                  # 0.046296 m/s
    assert c.proxy_velocity == pytest.approx(v1, rel=1e-15)
    assert u1 == pytest.approx(MODEL.theta_s(v1, 0.0), rel=1e-15)
    u2 = c.step(100.0, 500.0, 0.02)
    v2 = (8.0 * v1 + 400.0 * 0.01) / DEN
    assert c.proxy_velocity == pytest.approx(v2, rel=1e-15)
    assert u2 == pytest.approx(MODEL.theta_s(v2, 100.0), rel=1e-15)
    u3 = c.step(700.0, 500.0, 0.0)
    v3 = (8.0 * v2 - 200.0 * 0.01) / DEN
    assert c.proxy_velocity == pytest.approx(v3, rel=1e-14)
    assert u3 == pytest.approx(MODEL.theta_s(v3, 700.0), rel=1e-14)
    s = c.state
    assert s.branch == BRANCH_OFF and s.limited == 0 and s.v_x == s.v_x_raw
    assert s.bound_min == -math.inf and s.bound_max == math.inf


def test_eq13_matches_a_plain_reference_over_many_steps():
    c = plain(proxy_viscosity=3.0e4, proxy_mass=5.0)
    v_ref = 0.0
    for k in range(300):
        f = 400.0 + 300.0 * math.sin(0.05 * k)
        f_d = 600.0 if k < 150 else 200.0
        u = c.step(f, f_d, 0.0)
        v_ref = (5.0 * v_ref + (f_d - f) * 0.01) / (5.0 + 3.0e4 * 0.01)
        assert c.proxy_velocity == pytest.approx(v_ref, rel=1e-12, abs=1e-15)
        assert u == pytest.approx(MODEL.theta_s(v_ref, f), rel=1e-12, abs=1e-15)
        assert -1.0 <= u <= 1.0


# ---------------------------------------------------------------- eq. (36)
def test_energy_terms_by_hand():
    # T^_d = 0.03 s: the window holds the last floor(0.03 / 0.01) = 3 products T f v_x.
    c = stabilized(estimated_deadtime=0.03)
    inputs = [(200.0, 300.0, 0.0), (250.0, 300.0, 0.001), (280.0, 300.0, 0.002),
              (290.0, 300.0, 0.001), (295.0, 300.0, 0.0)]
    products = []
    for f, f_d, v in inputs:
        c.step(f, f_d, v)
        s = c.state
        expected_v_re = f * f / 1.0e6 + 3.0 * v * v + sum(products[-3:])
        assert s.V_RE == pytest.approx(expected_v_re, rel=1e-13)
        assert s.V_D == pytest.approx(f_d * f_d / 1.0e6, rel=1e-15)
        products.append(0.01 * f * s.v_x)
    assert c.stored_energy() == pytest.approx(sum(products[-3:]), rel=1e-13)


def test_push_branch_clips_to_upper_bound_v_P():
    # f = 100, f_d = 1500: V_D = 2.25 J > V*_RE = 0.01 J and f > 0, so X = [v_n, v_P].
    c = stabilized()
    u = c.step(100.0, 1500.0, 0.0)
    s = c.state
    assert s.v_x_raw == pytest.approx(1400.0 * 0.01 / DEN)   # 0.13 m/s
    assert s.branch == BRANCH_PUSH
    assert (s.bound_min, s.bound_max) == (-1.0e-4, 2.0e-2)
    assert s.v_x == 2.0e-2 and s.limited == 1
    assert u == pytest.approx(MODEL.theta_s(2.0e-2, 100.0), rel=1e-15)


def test_retreat_branch_clips_to_lower_bound_v_N():
    # f = 1000, f_d = 200: V_D = 0.04 J < V*_RE = 1 J and f > 0, so X = [v_N, v_p].
    c = stabilized()
    c.step(1000.0, 200.0, 0.0)
    s = c.state
    assert s.branch == BRANCH_RETREAT
    assert (s.bound_min, s.bound_max) == (-2.5e-2, 5.0e-4)
    assert s.v_x_raw == pytest.approx(-800.0 * 0.01 / DEN)   # -0.074 m/s
    assert s.v_x == -2.5e-2 and s.limited == -1


def test_retreat_branch_allows_only_creep_forward():
    # A fast-moving rod carries kinetic energy M^ v^2 / 2 = 3 J > V_D: pushing further is
    # limited to the creep v_p although the force is still below the target.
    c = stabilized()
    c.step(500.0, 600.0, 1.0)
    s = c.state
    assert s.branch == BRANCH_RETREAT
    assert s.v_x_raw == pytest.approx(100.0 * 0.01 / DEN)
    assert s.v_x == 5.0e-4 and s.limited == 1


def test_push_branch_limits_retreat_to_creep_v_n():
    # Negative energy in flight (the rod was commanded away) makes V*_RE < V_D; then the
    # proxy may only creep backwards at v_n even though f > f_d asks for a retreat.
    c = stabilized(estimated_deadtime=0.03)
    for _ in range(3):
        c.step(500.0, 0.0, 0.0)            # retreat branch, v_x -> v_N, T f v_x < 0
    assert c.stored_energy() < -0.25
    c.step(500.0, 400.0, 0.0)
    s = c.state
    assert s.branch == BRANCH_PUSH
    assert s.v_x_raw < -1.0e-4
    assert s.v_x == -1.0e-4 and s.limited == -1


def test_negative_force_mirrors_the_branch_rule():
    # (V_D - V*_RE) f >= 0 with f < 0 holds when V_D <= V*_RE.
    c = stabilized()
    c.step(-100.0, -50.0, 0.0)
    assert c.state.branch == BRANCH_PUSH
    c = stabilized()
    c.step(-100.0, -500.0, 0.0)
    assert c.state.branch == BRANCH_RETREAT and c.state.v_x == -2.5e-2


def test_unclipped_stabilized_step_equals_eq13():
    c = stabilized()
    r = plain()
    for f in (300.0, 310.0, 320.0):       # V*_RE stays below V_D, v_x stays below v_P
        assert c.step(f, 500.0, 0.0) == r.step(f, 500.0, 0.0)
        assert c.state.limited == 0


def test_window_sums_exactly_the_last_n_products():
    for deadtime, n in ((0.0, 0), (0.035, 3), (0.3, 30), (0.6, 60)):
        c = stabilized(estimated_deadtime=deadtime)
        products = []
        for k in range(n + 25):
            c.step(300.0 + 2.0 * k, 700.0, 0.0)
            products.append(0.01 * (300.0 + 2.0 * k) * c.proxy_velocity)
        expected = math.fsum(products[-n:]) if n else 0.0
        assert c.stored_energy() == pytest.approx(expected, rel=1e-13, abs=1e-18)


def test_changing_estimated_deadtime_resizes_the_window_without_a_jump():
    c = stabilized(estimated_deadtime=0.3)
    products = []
    for k in range(100):
        f = 400.0 + k
        c.step(f, 700.0, 0.0)
        products.append(0.01 * f * c.proxy_velocity)
    v_x = c.proxy_velocity
    c.set_params(dataclasses.replace(c.params, estimated_deadtime=0.6))
    # Growing the window sums 60 samples that were already stored; the proxy is untouched.
    assert c.stored_energy() == pytest.approx(math.fsum(products[-60:]), rel=1e-13)
    assert c.proxy_velocity == v_x
    c.set_params(dataclasses.replace(c.params, estimated_deadtime=0.1))
    assert c.stored_energy() == pytest.approx(math.fsum(products[-10:]), rel=1e-13)


def test_rejected_input_leaves_the_state_unchanged():
    c = stabilized()
    for k in range(40):
        c.step(300.0 + k, 500.0, 0.001)
    before = (c.state, c.proxy_velocity, c.stored_energy())
    for bad in ((math.nan, 500.0, 0.0), (300.0, math.inf, 0.0), (300.0, 500.0, -math.inf)):
        with pytest.raises(ValueError, match='non-finite'):
            c.step(*bad)
        assert (c.state, c.proxy_velocity, c.stored_energy()) == before


def test_reset_clears_proxy_and_energy_window():
    c = stabilized()
    for _ in range(50):
        c.step(300.0, 900.0, 0.0)
    assert c.proxy_velocity != 0.0 and c.stored_energy() != 0.0
    c.reset()
    assert c.proxy_velocity == 0.0 and c.stored_energy() == 0.0
    c.reset(v_x=0.001)
    u = c.step(500.0, 500.0, 0.0)
    assert c.proxy_velocity == pytest.approx(8.0 * 0.001 / DEN)
    assert u > 0.0


# ---------------------------------------------------------------- closed loop (toy plant)
def run_toy_loop(controller, f_d, seconds, W=6.6e6, K_r=5.0e5, M=6.0, B=550.0):
    """
    Model-matched toy plant: f' = W (Lambda(u, f) - v), M v' = f - K_r x - B v.

    The rod starts in contact (x = 0) with no force; substeps of 1 ms, semi-implicit.
    """
    h, sub = 1e-3, 10
    f = x = v = 0.0
    forces = []
    for _ in range(int(round(seconds / 0.01))):
        u = controller.step(f, f_d, v)
        for _ in range(sub):
            v_lo, v_hi = MODEL.lam(u, min(max(f, -1099.0), 1607.0))
            v_a = 0.5 * (v_lo + v_hi)
            f += h * W * (v_a - v)
            v += h * (f - K_r * x - B * v) / M
            x += h * v
        forces.append(f)
    return forces


def test_closed_loop_settles_at_target_on_a_model_matched_plant():
    forces = run_toy_loop(plain(), 700.0, 2.0)
    tail = forces[-50:]
    assert max(abs(f - 700.0) for f in tail) < 7.0      # within 1 % over the last 0.5 s
    assert max(forces) < 800.0


def test_closed_loop_with_stabilizer_settles_too():
    forces = run_toy_loop(stabilized(estimated_deadtime=0.03), 700.0, 3.0)
    assert max(abs(f - 700.0) for f in forces[-50:]) < 14.0   # within 2 %


def test_command_is_always_within_the_unit_ball():
    c = plain(proxy_viscosity=10.0)
    for f_d in (1.0e5, -1.0e5):
        for f in (-1100.0, 0.0, 1608.0):
            assert -1.0 <= c.step(f, f_d, 0.0) <= 1.0
