"""The ROS-free fail-closed supervisor and the declarative parameter tables."""

from dataclasses import fields
import math

from hydro_force_control.controller import ControllerParams
from hydro_force_control.hydraulics import ActuatorParams
from hydro_force_control.ros.parameters import (controller_specs, dataclass_from_values,
                                                dataclass_specs, plant_specs, relay_specs)
from hydro_force_control.sensing import (ATMOSPHERIC_PRESSURE, force_from_pressures,
                                         through_fluid_pressure, VelocityEstimator)
from hydro_force_control.supervisor import clamp, Supervisor, Throttle
import pytest


def test_inactive_until_every_stream_is_fresh_then_reset_once():
    s = Supervisor(0.1)
    assert not s.decide(0.0).active
    s.received('head_pressure', 0.0)
    s.received('rod_pressure', 0.0)
    d = s.decide(0.01)
    assert not d.active and d.stale == ('joint_states',)
    s.received('joint_states', 0.01)
    d = s.decide(0.02)
    assert d.active and d.reset
    assert s.decide(0.05).active and not s.decide(0.06).reset


def test_data_older_than_the_timeout_fails_closed_and_resumes_with_a_reset():
    s = Supervisor(0.1)
    for name in s.streams:
        s.received(name, 0.0)
    assert s.decide(0.1).active             # exactly at the limit: still fresh
    d = s.decide(0.1001)
    assert not d.active and set(d.stale) == set(s.streams)
    for name in s.streams:
        s.received(name, 0.2)
    assert s.decide(0.2).reset


def test_disarm_and_start_time_hold_the_valve_closed():
    s = Supervisor(0.1, armed=False, start_time=1.0)
    for name in s.streams:
        s.received(name, 0.5)
    assert s.decide(0.5).reason == 'disarmed'
    s.arm(True)
    assert 'start_time' in s.decide(0.55).reason
    for name in s.streams:
        s.received(name, 1.0)
    assert s.decide(1.0).reset


def test_a_hold_of_the_caller_keeps_the_valve_closed_and_resets_on_release():
    # The control loop holds while it has no target (issue 20): release resets the proxy.
    s = Supervisor(0.1)
    for name in s.streams:
        s.received(name, 0.0)
    d = s.decide(0.0, hold='waiting for target_force')
    assert not d.active and d.reason == 'waiting for target_force' and not d.reset
    d = s.decide(0.01)
    assert d.active and d.reset


def test_time_running_backwards_forgets_the_streams():
    s = Supervisor(0.1)
    for name in s.streams:
        s.received(name, 5.0)
    assert s.decide(5.0).active
    assert not s.decide(1.0).active


def test_clamp_and_throttle():
    assert clamp(2000.0, (-1100.0, 1608.0)) == (1608.0, True)
    assert clamp(-2000.0, (-1100.0, 1608.0)) == (-1100.0, True)
    assert clamp(10.0, (-1100.0, 1608.0)) == (10.0, False)
    t = Throttle(1.0)
    assert t.ready('a', 0.0) and not t.ready('a', 0.5) and t.ready('a', 1.0)
    assert t.ready('b', 0.5) and t.suppressed == 1


def test_sensing_round_trip_and_force():
    a = ActuatorParams()
    p = 1234567.891
    assert abs(through_fluid_pressure(p) - p) < 1e-9
    assert through_fluid_pressure(p) == (p + ATMOSPHERIC_PRESSURE) - 101325.0
    assert force_from_pressures(1e6, 1e6, a) == pytest.approx((a.A_h - a.A_r) * 1e6)
    v = VelocityEstimator(0.01)
    assert v.update(0.10, 0.0) == 0.0
    assert v.update(0.101, 0.01) == pytest.approx(0.1)
    assert v.update(0.101, 0.01) == pytest.approx(0.1)    # time stood still: keep the estimate
    v.reset()
    assert v.update(0.2, 0.02) == 0.0


def test_tables_come_from_the_dataclass_metadata():
    rows = {s.name: s for s in controller_specs()}
    for f in fields(ControllerParams):
        assert rows[f.name].default == getattr(ControllerParams(), f.name)
        assert rows[f.name].description == f.metadata['description']
    for f in fields(ActuatorParams):
        assert rows['actuator.' + f.name].min == f.metadata['min']
    assert rows['estimated_deadtime'].max == 10.0 and not rows['estimated_deadtime'].min_open
    assert {s.name for s in relay_specs()} >= {'deadtime', 'max_queue_length'}
    plant_rows = {s.name: s for s in plant_specs('paper_lab', 'steel')}
    assert plant_rows['environment'].default == 'steel' and plant_rows['environment'].read_only
    assert plant_rows['actuator.A_h'].default == ActuatorParams().A_h
    assert plant_rows['sensor_rate'].default == 100.0


def test_values_rebuild_the_dataclasses_with_their_validation():
    p = dataclass_from_values(ControllerParams(), {'proxy_mass': 4.0})
    assert p.proxy_mass == 4.0 and p.period == ControllerParams().period
    with pytest.raises(ValueError, match='v_N < v_n < 0 < v_p < v_P'):
        dataclass_from_values(ControllerParams(), {'velocity_creep_max': -1e-3})
    assert [s.name for s in dataclass_specs(ActuatorParams())][:2] == ['Q', 'A_h']
    assert math.isinf(dataclass_specs(ActuatorParams())[0].max)
