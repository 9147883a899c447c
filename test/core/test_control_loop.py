"""The control loop: plausibility, joint by name, fail-closed cycles, and no input can raise."""

import math

from hydro_force_control.algorithms import ALGORITHMS
from hydro_force_control.control_loop import (ControlLoop, JOINT_NAME, LoopSettings,
                                              WAITING_FOR_TARGET)
from hydro_force_control.controller import ControllerParams
from hydro_force_control.hydraulics import ActuatorParams, QuasiStaticModel
from hydro_force_control.sensing import gauge_to_absolute
from hypothesis import given, settings, strategies as st
import pytest

T = 0.01
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)
FINITE = st.floats(allow_nan=False, allow_infinity=False)


def feed(loop, k, p_head=1.0e6, p_rod=0.8e6, position=0.1, f_d=300.0, names=(JOINT_NAME,)):
    """Give ``loop`` one sensor set at ``t = k T`` (gauge pressures in Pa) and run a cycle."""
    t = k * T
    loop.target(f_d)
    loop.pressure('head_pressure', gauge_to_absolute(p_head), t)
    loop.pressure('rod_pressure', gauge_to_absolute(p_rod), t)
    loop.joint(names, (position,), (), t)
    return loop.cycle(t)


def running_loop(**settings_changes):
    loop = ControlLoop(ControllerParams(), ActuatorParams(), LoopSettings(**settings_changes))
    for k in range(20):
        c = feed(loop, k, position=0.1 + 1e-5 * k)
    assert c.active
    return loop


# ---------------------------------------------------------------- plausibility
@pytest.mark.parametrize('p_head, why', [
    (-ActuatorParams().P_M - 101325.0, 'below the plausible minimum'),   # 0 Pa absolute
    (-1.0e6 - 101325.0 + 1.0e5, 'below the plausible minimum'),          # -1e6 Pa gauge
    (1.0e12, 'above the plausible maximum'),
    (2.9e6, 'jumps'),                                                    # +1.9 MPa in 10 ms
])
def test_an_implausible_pressure_touches_nothing_and_is_counted(p_head, why):
    loop = running_loop()
    before = (loop.algorithm.proxy_velocity, loop.algorithm.stored_energy(), loop.v,
              loop.pressures['head_pressure'], loop.velocity.velocity)
    msg = loop.pressure('head_pressure', gauge_to_absolute(p_head), 20 * T)
    assert why in msg and 'head_pressure' in msg
    assert loop.counts['implausible_samples'] == 1
    after = (loop.algorithm.proxy_velocity, loop.algorithm.stored_energy(), loop.v,
             loop.pressures['head_pressure'], loop.velocity.velocity)
    assert after == before


def test_a_broken_wire_closes_the_valve_after_the_timeout_naming_sensor_and_value():
    loop = running_loop()
    t0 = 19 * T
    k = 20
    while True:
        t = k * T
        loop.pressure('head_pressure', 0.0, t)     # a broken wire: 0 Pa absolute
        loop.pressure('rod_pressure', gauge_to_absolute(0.8e6), t)
        loop.joint((JOINT_NAME,), (0.1002,), (), t)
        c = loop.cycle(t)
        if not c.active:
            break
        k += 1
    assert c.u == 0.0 and t - t0 > loop.settings.sensor_timeout - 1e-9
    assert 'head_pressure' in c.reason and '0 Pa below the plausible minimum' in c.reason


def test_one_glitch_does_not_move_the_command():
    # The fault campaign: one 1e12 Pa sample drove V*_RE to -2e5 J for 30 cycles.
    clean, glitched = running_loop(), running_loop()
    for k in range(20, 60):
        a = feed(clean, k, position=0.1002)
        p = 1e12 if k == 30 else 1.0e6
        b = feed(glitched, k, p_head=p, position=0.1002)
        assert b.u == a.u and b.state.V_RE == a.state.V_RE


def test_an_impossible_reported_velocity_is_rejected():
    loop = running_loop()
    msg = loop.joint((JOINT_NAME,), (0.1002,), (1e300,), 20 * T)
    assert 'velocity 1e+300 m/s beyond' in msg and loop.v != 1e300


def test_a_rate_limit_does_not_hold_after_an_outage():
    loop = running_loop()
    # The sensor is silent past the timeout, then returns at a very different level.
    t = 19 * T + 2 * loop.settings.sensor_timeout
    assert loop.pressure('head_pressure', gauge_to_absolute(1.9e6), t) == ''


@pytest.mark.parametrize('changes, match', [
    ({'pressure_min': 5e6}, 'pressure_min'), ({'position_min': 1.0}, 'position_min'),
    ({'algorithm': 'lqr'}, 'algorithm must be one of'), ({'joint_name': ''}, 'joint_name'),
    ({'max_pressure_change': 0.0}, 'max_pressure_change must be > 0')])
def test_settings_are_validated(changes, match):
    with pytest.raises(ValueError, match=match):
        LoopSettings(**changes)


def test_the_pressure_ceiling_must_lie_above_the_reliefs():
    with pytest.raises(ValueError, match='above the highest relief'):
        ControlLoop(ControllerParams(), ActuatorParams(P_M=5e6), LoopSettings())


# ---------------------------------------------------------------- joint by name
def test_joint_states_without_the_joint_are_dropped():
    loop = running_loop()
    msg = loop.joint(('boom_swing', 'stick'), (0.5, 0.1), (), 20 * T)
    assert "without joint 'cylinder'" in msg and loop.counts['wrong_joint_messages'] == 1
    assert loop.position == pytest.approx(0.1 + 19e-5)


def test_the_named_joint_is_used_wherever_it_is():
    loop = ControlLoop(settings=LoopSettings(lockstep=True))
    assert loop.joint(('boom_swing', 'cylinder'), (0.7, 0.1), (), 0.0) == ''
    assert loop.position == 0.1


# ---------------------------------------------------------------- fail closed
class Exploding:
    """An algorithm whose step raises something other than ValueError."""

    uses_position = False
    state = None

    def reset(self):
        self.resets = getattr(self, 'resets', 0) + 1

    def step(self, f, f_d, v):
        raise ZeroDivisionError('boom')


def test_an_exception_in_a_cycle_closes_the_valve_and_restarts_the_proxy():
    loop = running_loop()
    good = loop.algorithm
    loop.algorithm = Exploding()
    c = feed(loop, 20)
    assert c.u == 0.0 and not c.active and 'ZeroDivisionError: boom' in c.fault
    assert loop.counts['faults'] == 1
    loop.algorithm = good
    c = feed(loop, 21)
    assert c.active and c.fault == ''
    assert good.proxy_velocity == c.state.v_x     # restarted from rest: one step of eq. (13)


def test_an_interlock_closes_the_valve_and_resets_on_release():
    loop = running_loop()
    loop.supervisor.interlock = 'another publisher on valve_command: /x'
    c = feed(loop, 20)
    assert c.u == 0.0 and c.reason.startswith('another publisher')
    loop.supervisor.interlock = ''
    assert feed(loop, 21).active


@pytest.mark.parametrize('name', sorted(ALGORITHMS))
def test_every_registered_algorithm_runs_in_the_loop(name):
    loop = ControlLoop(settings=LoopSettings(algorithm=name))
    # An excitation (the identification run) first holds the valve closed to settle (0.5 s).
    cycles = 5 if ALGORITHMS[name].kind == 'force control' else 60
    for k in range(cycles):
        c = feed(loop, k)
    assert c.active and -1.0 <= c.u <= 1.0 and c.u != 0.0


# ---------------------------------------------------------------- properties
@settings(max_examples=300, deadline=None)
@given(v=FINITE, f=FINITE)
def test_theta_s_answers_every_finite_input_within_the_valve_range(v, f):
    u = QuasiStaticModel().theta_s(v, f)
    assert -1.0 <= u <= 1.0 and (u == 0.0 or math.copysign(1.0, u) == math.copysign(1.0, v))


@settings(max_examples=300, deadline=None)
@given(f=ANY_FLOAT, f_d=ANY_FLOAT, v=ANY_FLOAT, stabilizer=st.booleans())
def test_the_controller_step_returns_a_command_or_refuses_non_finite(f, f_d, v, stabilizer):
    from hydro_force_control.controller import ForceController
    ctrl = ForceController(ControllerParams(stabilizer_enabled=stabilizer))
    finite = all(math.isfinite(x) for x in (f, f_d, v))
    try:
        u = ctrl.step(f, f_d, v)
    except ValueError:
        assert not finite
    else:
        assert finite and -1.0 <= u <= 1.0


SAMPLE = st.tuples(ANY_FLOAT, ANY_FLOAT, ANY_FLOAT, ANY_FLOAT, ANY_FLOAT)


@settings(max_examples=200, deadline=None)
@given(samples=st.lists(SAMPLE, min_size=1, max_size=30),
       algorithm=st.sampled_from(sorted(ALGORITHMS)))
def test_no_input_raises_out_of_a_control_cycle(samples, algorithm):
    loop = running_loop(algorithm=algorithm)
    for k, (p_h, p_r, x, v, f_d) in enumerate(samples, start=20):
        t = k * T
        loop.target(f_d)
        loop.pressure('head_pressure', p_h, t)
        loop.pressure('rod_pressure', p_r, t)
        loop.joint((JOINT_NAME,), (x,), (v,), t)
        c = loop.cycle(t)
        assert -1.0 <= c.u <= 1.0 and math.isfinite(c.f_d)
        if c.active:
            assert math.isfinite(c.f) and math.isfinite(c.v)


# ---------------------------------------------------------------- targets (issue 20)
def sensors(loop, k, position=0.1):
    """Give ``loop`` one plausible sensor set at ``t = k T`` and no target; run a cycle."""
    t = k * T
    loop.pressure('head_pressure', gauge_to_absolute(1.0e6), t)
    loop.pressure('rod_pressure', gauge_to_absolute(0.8e6), t)
    loop.joint((JOINT_NAME,), (position + 1e-5 * k,), (), t)
    return loop.cycle(t)


def test_without_a_target_since_start_the_valve_stays_closed_not_towards_0_n():
    # The old loop started at f_d = 0 and drove a held contact towards 0 N (issue 20, 4).
    loop = ControlLoop()
    assert loop.f_d is None
    for k in range(50):
        c = sensors(loop, k)
        assert c.u == 0.0 and not c.active and c.reason == WAITING_FOR_TARGET
        assert math.isnan(c.f_d)        # the record says "no target", not 0 N
    assert loop.target(700.0) == ''
    c = sensors(loop, 50)
    assert c.active and c.f_d == 700.0 and c.u > 0.0
    assert c.state.v_x_raw == pytest.approx(
        (700.0 - c.f) * T / (loop.controller_params.proxy_mass
                             + loop.controller_params.proxy_viscosity * T), rel=1e-12)


def test_targets_of_0_n_given_explicitly_are_followed():
    loop = ControlLoop()
    assert loop.target(0.0) == ''
    c = sensors(loop, 0)
    assert c.active and c.f_d == 0.0


@pytest.mark.parametrize('f_d, why', [
    (1e9, 'outside the target range [0, 1500] N'),
    (1500.001, 'outside the target range'),
    (-1e9, 'negative: the contact force only pushes'),
    (-1.0, 'negative'),
    (math.inf, 'non-finite'), (math.nan, 'non-finite')])
def test_targets_outside_the_range_are_refused_and_the_last_valid_one_kept(f_d, why):
    loop = running_loop()
    assert loop.f_d == 300.0
    msg = loop.target(f_d)
    assert why in msg and 'holding the last valid target 300 N' in msg
    assert loop.f_d == 300.0 and loop.target_refusal == msg
    c = sensors(loop, 20)
    assert c.active and c.f_d == 300.0
    assert loop.target(400.0) == '' and loop.target_refusal == ''


def test_targets_refused_before_any_valid_one_keep_the_loop_waiting():
    loop = ControlLoop()
    assert 'no valid target yet, valve closed' in loop.target(-5.0)
    assert loop.counts['refused_targets'] == 1
    c = sensors(loop, 0)
    assert c.u == 0.0 and c.reason == WAITING_FOR_TARGET


def test_targets_on_the_range_bounds_are_accepted_and_the_range_configurable():
    loop = ControlLoop(settings=LoopSettings(target_force_min=100.0, target_force_max=900.0))
    assert loop.target(100.0) == '' and loop.target(900.0) == ''
    assert 'outside the target range [100, 900] N' in loop.target(50.0)
    assert loop.f_d == 900.0


@pytest.mark.parametrize('changes, match', [
    ({'target_force_min': -1.0}, 'target_force_min must be >= 0'),
    ({'target_force_max': 0.0}, 'target_force_max must be > 0'),
    ({'target_force_max': math.inf}, 'target_force_max must be a finite number'),
    ({'target_force_min': 800.0, 'target_force_max': 700.0}, 'target_force_min .* must be <')])
def test_target_range_is_validated(changes, match):
    with pytest.raises(ValueError, match=match):
        LoopSettings(**changes)


def test_target_range_must_lie_inside_the_force_limits():
    hi = QuasiStaticModel(ActuatorParams()).force_limits()[1]
    ControlLoop(settings=LoopSettings(target_force_max=hi))
    with pytest.raises(ValueError, match=r'inside the force limits \[-1100, 1608\] N'):
        ControlLoop(settings=LoopSettings(target_force_max=hi + 1.0))
    with pytest.raises(ValueError, match='inside the force limits'):
        # A smaller head relief: the default 1500 N lies beyond it.
        ControlLoop(actuator=ActuatorParams(P_hM=1.0e6))


def test_target_range_change_drops_a_held_target_outside_it():
    loop = running_loop()
    loop.reconfigure(target_range=(0.0, 1000.0))
    assert loop.f_d == 300.0 and loop.target_refusal == ''
    loop.reconfigure(target_range=(0.0, 200.0))
    assert loop.f_d is None and 'held target 300 N outside the new target range' in \
        loop.target_refusal
    assert sensors(loop, 20).reason == WAITING_FOR_TARGET
    assert loop.settings.target_range == (0.0, 200.0)
    assert 'outside' in loop.target(300.0)


def test_targets_of_a_profile_inside_the_range_are_followed_as_before_outside_refused():
    levels = {0.0: 200.0, 0.1: 2000.0, 0.2: -50.0, 0.3: 700.0}

    def profile(t):
        return [v for t0, v in sorted(levels.items()) if t >= t0 - 1e-12][-1]

    loop = ControlLoop(profile=profile)
    seen = [sensors(loop, k).f_d for k in range(40)]
    assert seen[:10] == [200.0] * 10
    assert seen[10:30] == [200.0] * 20        # 2000 N and -50 N refused, 200 N held
    assert seen[30:] == [700.0] * 10
    assert loop.counts['refused_targets'] == 20
