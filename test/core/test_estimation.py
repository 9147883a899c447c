"""Online estimation of K^_r and T^_d: the estimators, their bounds, smoothness and wiring."""

from dataclasses import replace
import math

from hydro_force_control.control_loop import ControlLoop, LoopSettings
from hydro_force_control.controller import ControllerParams, ForceController
from hydro_force_control.estimation import (DeadtimeEstimator, Estimation, LogFilter,
                                            MIN_EXPLAINED, MovingAverage, StiffnessEstimator)
from hydro_force_control.hydraulics import ActuatorParams
from hydro_force_control.ros.parameters import build_controller_config, controller_specs
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

T = 0.01
ESTIMATING = ControllerParams(estimate_stiffness=True, estimate_deadtime=True)


# ---------------------------------------------------------------- building blocks
@given(st.floats(1e-3, 1e3), st.lists(st.floats(1e-6, 1e9), min_size=1, max_size=50))
def test_log_filter_stays_in_bounds_and_moves_a_fixed_share_of_the_log_distance(x0, targets):
    lo, hi = x0 / 5.0, x0 * 5.0
    alpha = 1.0 - math.exp(-T / 0.3)
    filt = LogFilter(x0, lo, hi, T, 0.3)
    assert filt.value == x0
    for target in targets:
        before = filt.value
        after = filt.update(target)
        assert lo <= after <= hi
        clipped = min(max(target, lo), hi)
        expected = math.exp(math.log(before) + alpha * (math.log(clipped) - math.log(before)))
        assert after == pytest.approx(expected, rel=1e-12)
        # No jump: one cycle moves at most alpha of the log range.
        assert abs(math.log(after / before)) <= alpha * math.log(hi / lo) + 1e-12


def test_moving_average_is_the_mean_of_the_last_n_values():
    avg = MovingAverage(4)
    values = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]
    out = [avg.update(v) for v in values]
    assert out[:3] == [0.25, 0.75, 1.5]
    for k in range(3, len(values)):
        assert out[k] == pytest.approx(sum(values[k - 3:k + 1]) / 4.0)


def _contact_data(k_true, n=400, seed=1, noise=2.0, resolution=5e-6):
    # A ramp into a spring and back, with friction c v, force noise and encoder quantisation.
    rng = np.random.default_rng(seed)
    t = np.arange(n) * T
    p = 0.1 + 4e-4 * np.sin(np.pi * t / t[-1])       # in and out again
    v = np.gradient(p, T)
    f = k_true * (p - 0.1) + 2.0e4 * v + rng.normal(0.0, noise, n) + 65.0
    return f, np.round(p / resolution) * resolution, v


@pytest.mark.parametrize('k_true', [5.0e5, 1.0e6, 3.0e6])
def test_stiffness_regression_finds_the_spring_despite_friction_noise_and_quantisation(k_true):
    est = StiffnessEstimator(T, threshold=60.0, min_force_std=10.0)
    for f, p, _ in zip(*_contact_data(k_true)):
        est.update(f, p)
    assert est.raw == pytest.approx(k_true, rel=0.03)


def test_stiffness_ignores_free_motion_below_the_threshold_and_holds_without_excitation():
    est = StiffnessEstimator(T, threshold=60.0, min_force_std=10.0)
    # Free motion: 50 N of friction while the rod travels 5 mm; none of it is contact.
    for k in range(300):
        assert math.isnan(est.update(50.0 + np.sin(k), 0.095 + 1.7e-5 * k))
    assert est.samples == 0 and math.isnan(est.raw)
    for f, p, _ in zip(*_contact_data(5.0e5)):
        est.update(f, p)
    assert est.raw == pytest.approx(5.0e5, rel=0.03)
    # At rest in contact (constant force, noise only): once the ramp is forgotten no new slope
    # is accepted, and the estimate holds.
    rng = np.random.default_rng(2)
    for _ in range(600):
        est.update(200.0 + rng.normal(0.0, 2.0), 0.1003)
    learned = est.raw
    for _ in range(1000):
        assert math.isnan(est.update(200.0 + rng.normal(0.0, 2.0), 0.1003))
    assert est.raw == learned and math.isfinite(learned)


def test_a_rod_held_by_friction_teaches_no_stiffness():
    est = StiffnessEstimator(T, threshold=60.0, min_force_std=10.0)
    f, pos, _ = _contact_data(5.0e5)
    for a, b in zip(f, pos):
        est.update(a, b)
    # Stuck in contact: the force swings by +-40 N (seal friction) while the encoder stays, or
    # dithers by one count; a slope from these samples would be far too low. (The first
    # half second still holds the end of the motion.)
    stuck = [(f[-1] + 40.0 * math.sin(0.05 * k), pos[-1] + 5e-6 * (k % 7 == 0))
             for k in range(1000)]
    for a, b in stuck[:60]:
        est.update(a, b)
    learned = est.raw
    for a, b in stuck[60:]:
        assert math.isnan(est.update(a, b))
    assert est.raw == learned and est.count == pytest.approx(5e-6)


def _encoder_velocity(y, resolution=5e-6):
    # The loop's velocity: backward difference of the quantised position of a rod moving at y.
    p = np.round(np.cumsum(y) * T / resolution) * resolution
    return np.diff(p, prepend=0.0) / T


def _delayed(x, delay_samples, ratio):
    # ratio * x_(k - d), d possibly fractional (linear interpolation).
    k = np.arange(len(x)) - delay_samples
    return ratio * np.interp(k, np.arange(len(x)), x, left=0.0)


@pytest.mark.parametrize('delay, ratio', [(0.33, 0.3), (0.637, 1.0), (1.234, 0.25)])
def test_deadtime_is_the_lag_that_explains_the_velocity_with_its_ratio(delay, ratio):
    rng = np.random.default_rng(3)
    # A commanded velocity that steps now and then; the measured one from a 5 um encoder.
    x = np.repeat(rng.uniform(-2e-3, 4e-3, 40), 50)
    y = _encoder_velocity(_delayed(x, delay / T, ratio))
    est = DeadtimeEstimator(T, 0.05, 3.0)
    for a, b in zip(x, y):
        est.update(a, b)
    assert est.raw == pytest.approx(delay, abs=0.4 * T)
    assert est.ratio == pytest.approx(ratio, rel=0.05)
    assert est.explained >= MIN_EXPLAINED


def test_deadtime_holds_when_the_data_carry_no_delay_information():
    est = DeadtimeEstimator(T, 0.05, 3.0)
    # A constant command answered by a constant velocity: once the start is forgotten every
    # lag fits equally well and nothing is accepted.
    for _ in range(3000):
        est.update(1e-3, 3e-4)
    held = est.raw
    for _ in range(500):
        assert math.isnan(est.update(1e-3, 3e-4))
    assert est.raw == held or (math.isnan(est.raw) and math.isnan(held))
    # A rod that does not answer (stuck) and inactive cycles (valve closed) teach nothing.
    stuck = DeadtimeEstimator(T, 0.05, 3.0)
    for k in range(1000):
        assert math.isnan(stuck.update(1e-3 * (k % 200 < 100), 0.0))
    for _ in range(100):
        assert math.isnan(stuck.update(5e-3, 1e-3, measured=False))
    assert math.isnan(stuck.raw)


# ---------------------------------------------------------------- Estimation
def test_estimation_starts_from_the_configured_values_and_stays_within_the_range():
    p = replace(ESTIMATING, estimated_stiffness=2.0e5, estimated_deadtime=0.4, estimate_range=4.0)
    est = Estimation(p)
    assert (est.stiffness, est.deadtime, est.velocity_ratio) == (2.0e5, 0.4, 1.0)
    # Contact data of a spring 50x stiffer than the prior: clipped at prior * range.
    for f, pos, v in zip(*_contact_data(1.0e7)):
        est.update(f, pos, v, 0.0, True)
    for _ in range(500):
        est.update(200.0, 0.1, 0.0, 0.0, True)
    lo, hi = p.estimate_bounds('stiffness')
    assert (lo, hi) == (5.0e4, 8.0e5)
    assert est.stiffness == pytest.approx(hi)
    assert p.estimate_bounds('deadtime') == (0.1, 1.6)


def test_estimation_off_leaves_the_configured_values():
    loop = ControlLoop(ControllerParams())
    assert loop.estimation is None
    est = Estimation(replace(ESTIMATING, estimate_deadtime=False))
    for f, pos, v in zip(*_contact_data(1.0e6)):
        est.update(f, pos, v, 1e-3, True)
    assert est.deadtime == ESTIMATING.estimated_deadtime and est.velocity_ratio == 1.0
    assert est.stiffness != ESTIMATING.estimated_stiffness


# ---------------------------------------------------------------- the controller's side
def test_extensions_are_off_by_default():
    p = ControllerParams()
    assert not (p.first_contact_guard or p.estimate_stiffness or p.estimate_deadtime)
    assert not p.estimates


def test_the_energy_window_is_continuous_in_an_estimated_deadtime():
    # With T^_d estimated the window counts the next older sample with the fraction of
    # T^_d / T, so a small change of the estimate changes V*_RE a little; the paper's floor()
    # (estimation off) adds or drops whole samples.
    def energy(estimating, deadtime):
        c = ForceController(replace(ControllerParams(), estimate_deadtime=estimating))
        for k in range(100):
            c.step(100.0 + k, 300.0, 0.0)
        c.set_estimates(deadtime=deadtime)
        return c.stored_energy()

    step = 1e-4 * T
    for base in (0.2995, 0.3, 0.30049):
        smooth = abs(energy(True, base + step) - energy(True, base))
        assert smooth < 1e-3 * abs(energy(True, base))
    assert energy(False, 0.3) != energy(False, 0.3 - step)


@pytest.mark.parametrize('bad', [{'stiffness': math.nan}, {'stiffness': 0.0},
                                 {'deadtime': -0.1}, {'deadtime': math.inf},
                                 {'velocity_ratio': 0.0}, {'velocity_ratio': math.nan}])
def test_set_estimates_refuses_nonsense_and_changes_nothing(bad):
    c = ForceController(ESTIMATING)
    before = (c.stiffness, c.deadtime, c.velocity_ratio)
    with pytest.raises(ValueError, match='invalid estimates'):
        c.set_estimates(**bad)
    assert (c.stiffness, c.deadtime, c.velocity_ratio) == before


def test_set_params_keeps_an_estimate_unless_its_prior_changed():
    c = ForceController(ESTIMATING)
    c.set_estimates(stiffness=7.0e5, deadtime=0.35)
    c.set_params(replace(ESTIMATING, proxy_viscosity=2.0e4))
    assert (c.stiffness, c.deadtime) == (7.0e5, 0.35)
    c.set_params(replace(ESTIMATING, estimated_stiffness=3.0e5))
    assert (c.stiffness, c.deadtime) == (3.0e5, 0.35)


@pytest.mark.parametrize('changes, match', [
    ({'estimate_deadtime': True, 'estimated_deadtime': 0.0}, 'estimate_deadtime needs'),
    ({'estimate_range': 0.5}, 'estimate_range'),
    ({'force_deadband': -1.0}, 'force_deadband'),
    ({'estimate_time_constant': 0.0}, 'estimate_time_constant'),
    ({'contact_force_threshold': math.nan}, 'contact_force_threshold'),
    ({'first_contact_guard': 1}, 'first_contact_guard must be a bool'),
])
def test_extension_parameters_are_validated(changes, match):
    with pytest.raises(ValueError, match=match):
        ControllerParams(**changes)


@pytest.mark.parametrize('name', ['first_contact_guard', 'estimate_stiffness',
                                  'estimate_deadtime'])
def test_a_baseline_refuses_the_extensions_in_the_loop_and_as_node_parameters(name):
    params = replace(ControllerParams(), **{name: True})
    with pytest.raises(ValueError, match=f"{name} extend.* 'paper' only"):
        ControlLoop(params, ActuatorParams(), LoopSettings(algorithm='smith'))
    values = {s.name: s.default for s in controller_specs()}
    values.update({'algorithm': 'smith', name: True})
    with pytest.raises(ValueError, match=f"{name} extend.* 'paper' only"):
        build_controller_config(values)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.floats(-100.0, 900.0), st.floats(0.095, 0.105),
                          st.floats(-0.02, 0.02)), min_size=50, max_size=300))
def test_the_loop_estimates_change_gradually_whatever_the_data(rows):
    p = replace(ESTIMATING, estimated_deadtime=0.2, first_contact_guard=True)
    loop = ControlLoop(p)
    alpha = 1.0 - math.exp(-T / p.estimate_time_constant)
    limit = alpha * math.log(p.estimate_range ** 2) + 1e-9
    last = None
    for k, (f, pos, v) in enumerate(rows):
        c = loop.replay_cycle(k * T, f, 300.0, v, True, pos)
        k_hat, td_hat = c.stiffness_estimate, c.deadtime_estimate
        lo, hi = p.estimate_bounds('stiffness')
        assert lo <= k_hat <= hi
        lo, hi = p.estimate_bounds('deadtime')
        assert lo <= td_hat <= hi
        if last is not None:
            assert abs(math.log(k_hat / last[0])) <= limit
            assert abs(math.log(td_hat / last[1])) <= limit
        last = (k_hat, td_hat)
        assert -1.0 <= c.u <= 1.0


def test_a_runtime_parameter_change_continues_the_estimates_or_restarts_from_a_new_prior():
    p = replace(ESTIMATING, estimated_deadtime=0.2, first_contact_guard=True)
    loop = ControlLoop(p)
    rng = np.random.default_rng(4)
    f, pos, v = _contact_data(2.0e6)
    for k in range(len(f)):
        loop.replay_cycle(k * T, f[k], 300.0, v[k] + rng.normal(0, 1e-4), True, pos[k])
    learned = loop.algorithm.stiffness
    assert learned > 1.2 * p.estimated_stiffness
    # Another estimator setting: the next cycle uses the learned value, no jump.
    loop.reconfigure(replace(p, estimate_time_constant=0.5))
    c = loop.replay_cycle(len(f) * T, 300.0, 300.0, 0.0, True, pos[-1])
    assert c.stiffness_estimate == learned
    assert loop.estimation.stiffness == pytest.approx(learned, rel=0.05)
    # A new prior: both the controller and the estimators restart from it.
    loop.reconfigure(replace(p, estimate_time_constant=0.5, estimated_stiffness=4.0e5))
    c = loop.replay_cycle(len(f) * T + T, 300.0, 300.0, 0.0, True, pos[-1])
    assert c.stiffness_estimate == 4.0e5 and loop.estimation.stiffness == 4.0e5
    # Estimation off: the configured values, and the guard's rho back to 1.
    loop.reconfigure(replace(p, estimate_stiffness=False, estimate_deadtime=False))
    c = loop.replay_cycle(len(f) * T + 2 * T, 300.0, 300.0, 0.0, True, pos[-1])
    assert loop.estimation is None and loop.algorithm.velocity_ratio == 1.0
    assert (c.stiffness_estimate, c.deadtime_estimate) == (p.estimated_stiffness, 0.2)


def test_a_rod_crawling_a_count_at_a_time_teaches_no_deadtime():
    # 0.04 mm/s commanded, a quarter delivered: one 5 um count every half second, so the start
    # of the motion shows up to half a second late; the estimate must hold.
    x = np.r_[np.zeros(100), np.full(1500, 4e-5)]
    y = _encoder_velocity(_delayed(x, 123, 0.25))
    est = DeadtimeEstimator(T, 0.24, 6.0)
    for a, b in zip(x, y):
        assert math.isnan(est.update(a, b))
    # The same motion 30 times faster is measured.
    fast = DeadtimeEstimator(T, 0.24, 6.0)
    for a, b in zip(30 * x, _encoder_velocity(_delayed(30 * x, 123, 0.25))):
        fast.update(a, b)
    assert fast.raw == pytest.approx(1.23, abs=0.05)
