"""Deadtime relay node in one process: time-driven release, initial 0.0, changes, lockstep."""

import time

from builtin_interfaces.msg import Time
from hydro_force_control.ros.nodes.deadtime_relay_node import DeadtimeRelayNode
import pytest
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64

pytestmark = pytest.mark.ros
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


class Rig:
    """A relay plus a test node that sends commands and timestamps what comes out."""

    def __init__(self, ros, **overrides):
        self.ros = ros
        # The silence zero and the late drop are tested on their own; elsewhere the zero would
        # append a 0.0 to every run and a loaded machine could drop a late command.
        overrides.setdefault('input_timeout', 10.0)
        overrides.setdefault('late_tolerance', 1.0)
        self.relay = ros.add(DeadtimeRelayNode(context=ros.context, parameter_overrides=[
            Parameter(k, value=v) for k, v in overrides.items()]))
        self.io = ros.node('relay_test_io')
        self.pub = self.io.create_publisher(Float64, 'valve_command', RELIABLE)
        self.clock = self.io.create_publisher(Clock, '/clock', 10)
        self.out = []
        self.io.create_subscription(
            Float64, 'valve_command_delayed',
            lambda m: self.out.append((time.monotonic(), m.data)), RELIABLE)
        assert ros.spin_until(lambda: self.pub.get_subscription_count() > 0
                              and self.relay.pub.get_subscription_count() > 0, 5.0)

    def send(self, value):
        t = time.monotonic()
        self.pub.publish(Float64(data=value))
        return t

    def set_clock(self, seconds):
        self.clock.publish(Clock(clock=Time(sec=int(seconds),
                                            nanosec=int(round((seconds % 1) * 1e9)))))


def test_release_is_time_driven_and_matches_the_deadtime(ros):
    rig = Rig(ros, deadtime=0.2)
    sent = {}
    for i in range(1, 6):
        sent[i / 10] = rig.send(i / 10)
        ros.spin_for(0.02)
    # No further arrivals: every value must still come out, driven by the relay's timers.
    assert ros.spin_until(lambda: len(rig.out) >= 6, 2.0)
    assert rig.out[0][1] == 0.0             # valve closed until the first delayed command
    for t_out, value in rig.out[1:]:
        assert t_out - sent[value] == pytest.approx(0.2, abs=0.015)
    assert all(abs(d - 0.2) < 0.005 for d in [rig.relay.queue.last_delay])
    assert len(rig.relay.queue) == 0


def test_zero_deadtime_forwards_immediately(ros):
    rig = Rig(ros, deadtime=0.0)
    t0 = rig.send(0.3)
    assert ros.spin_until(lambda: rig.out, 2.0)
    assert rig.out == [(rig.out[0][0], 0.3)] and rig.out[0][0] - t0 < 0.05


def test_deadtime_change_applies_to_commands_received_after_it(ros):
    rig = Rig(ros, deadtime=0.3)
    t_old = rig.send(0.1)
    ros.spin_for(0.03)
    assert rig.relay.set_parameters([Parameter('deadtime', value=0.1)])[0].successful
    ros.spin_for(0.02)
    t_new = rig.send(0.2)
    assert ros.spin_until(lambda: len(rig.out) >= 2 and rig.out[-1][1] == 0.2, 2.0)
    t2 = next(t for t, v in rig.out if v == 0.2)
    assert t2 - t_new == pytest.approx(0.1, abs=0.015)
    # The older command (0.3 s) is due after the newer one: it is superseded, never applied
    # after a newer command.
    ros.spin_for(0.3 - (time.monotonic() - t_old) + 0.05)
    assert [v for _, v in rig.out] == [0.0, 0.2]
    assert rig.relay.queue.superseded == 1


def test_invalid_deadtime_is_refused(ros):
    rig = Rig(ros, deadtime=0.1)
    assert not rig.relay.set_parameters([Parameter('deadtime', value=-0.1)])[0].successful
    assert not rig.relay.set_parameters([Parameter('deadtime', value=11.0)])[0].successful
    assert rig.relay.queue.deadtime == 0.1


def test_time_jumping_backwards_clears_the_queue(ros):
    rig = Rig(ros, deadtime=1.0, use_sim_time=True)
    rig.set_clock(10.0)
    assert ros.spin_until(lambda: rig.relay.get_clock().now().nanoseconds == 10 ** 10, 2.0)
    rig.send(0.5)
    assert ros.spin_until(lambda: len(rig.relay.queue) == 1, 2.0)
    rig.set_clock(4.0)      # a bag restarted
    assert ros.spin_until(lambda: rig.relay.get_clock().now().nanoseconds == 4 * 10 ** 9, 2.0)
    rig.send(0.6)
    assert ros.spin_until(lambda: rig.relay.received == 2, 2.0)
    assert len(rig.relay.queue) == 1                      # only the command after the jump
    rig.set_clock(5.5)
    assert ros.spin_until(lambda: rig.out and rig.out[-1][1] == 0.6, 2.0)
    assert 0.5 not in [v for _, v in rig.out]


def test_sim_time_release_follows_the_clock_not_the_wall(ros):
    rig = Rig(ros, deadtime=0.5, use_sim_time=True)
    rig.set_clock(1.0)
    assert ros.spin_until(lambda: rig.relay.get_clock().now().nanoseconds == 10 ** 9, 2.0)
    rig.send(0.7)
    assert ros.spin_until(lambda: rig.relay.received == 1, 2.0)
    ros.spin_for(0.7)       # wall time passes, sim time stands still
    assert [v for _, v in rig.out] == [0.0]
    rig.set_clock(1.5)
    assert ros.spin_until(lambda: len(rig.out) == 2, 2.0)
    assert rig.out[-1][1] == 0.7 and rig.relay.queue.last_delay == pytest.approx(0.5, abs=1e-9)


def test_lockstep_delays_by_exactly_deadtime_over_period_samples(ros):
    rig = Rig(ros, deadtime=0.03, period=0.01, lockstep=True)
    for i in range(1, 8):
        rig.send(i / 10)
        assert ros.spin_until(lambda: len(rig.out) == i, 2.0)
    assert [v for _, v in rig.out] == [0.0, 0.0, 0.0, 0.1, 0.2, 0.3, 0.4]


def test_lockstep_refuses_a_deadtime_that_is_not_whole_periods(ros):
    rig = Rig(ros, deadtime=0.03, period=0.01, lockstep=True)
    result = rig.relay.set_parameters([Parameter('deadtime', value=0.035)])[0]
    assert not result.successful and 'whole number of periods' in result.reason


def test_one_release_timer_serves_every_queued_command(ros):
    rig = Rig(ros, deadtime=0.1, input_timeout=0.3)
    timers = len(list(rig.relay.timers))
    sent = {}
    for i in range(1, 11):
        sent[i / 10] = rig.send(i / 10)
        ros.spin_for(0.01)
        assert len(list(rig.relay.timers)) == timers      # no timer created per command
    assert ros.spin_until(lambda: len(rig.out) >= 11, 2.0)
    for t_out, value in rig.out[1:11]:
        assert t_out - sent[value] == pytest.approx(0.1, abs=0.015)
    # The same timer then serves the silence deadline; after the silence zero it is idle.
    assert ros.spin_until(lambda: len(rig.out) == 12, 2.0)
    assert rig.out[-1][1] == 0.0 and len(list(rig.relay.timers)) == timers
    assert rig.relay.release_timer.is_canceled()            # idle when nothing is queued
