"""
Deadtime relay node in one process: time-driven release, initial 0.0, changes, lockstep.

And the fail-closed paths: silence zero, clamping, late drops, losses counted.
"""

import time

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from hydro_force_control.ros.nodes.deadtime_relay_node import DeadtimeRelayNode
import pytest
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64

pytestmark = pytest.mark.ros
# Deep enough for the flood test's outputs (a test-side overflow is not the relay's loss).
RELIABLE = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)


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
        self.diagnostics = []
        self.io.create_subscription(
            DiagnosticArray, '/diagnostics', lambda m: self.diagnostics.extend(
                s for s in m.status if s.name.endswith('deadtime_relay')), 100)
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
    assert ros.spin_until(lambda: len(rig.out) >= 10, 2.0)
    # Valve closed until the first delayed command: 0.0 answers each command received before
    # it (all five here: they were sent within the first deadtime).
    assert [v for _, v in rig.out[:5]] == [0.0] * 5
    for t_out, value in rig.out[5:]:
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
    assert [v for _, v in rig.out] == [0.0, 0.0, 0.2]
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
    released = lambda: [(t, v) for t, v in rig.out if v != 0.0]  # noqa: E731
    assert ros.spin_until(lambda: len(released()) == 10, 2.0)
    for t_out, value in released():
        assert t_out - sent[value] == pytest.approx(0.1, abs=0.015)
    # The same timer then serves the silence deadline; after the silence zero it is idle.
    assert ros.spin_until(lambda: rig.relay._silent and rig.out and rig.out[-1][1] == 0.0,
                          2.0)
    assert len(list(rig.relay.timers)) == timers
    assert rig.relay.release_timer.is_canceled()            # idle when nothing is queued


OK, WARN, ERROR = (ord(level) for level in (
    DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR))


def _level(status):
    return status.level if isinstance(status.level, int) else ord(status.level)


def _values(status):
    return {kv.key: kv.value for kv in status.values}


def test_silent_input_publishes_zero_once_and_resumes(ros, capfd):
    rig = Rig(ros, deadtime=0.05, input_timeout=0.1)
    for _ in range(20):
        rig.send(0.5)
        ros.spin_for(0.01)
    # The controller falls silent: after its last command is released, one explicit 0.0.
    assert ros.spin_until(lambda: rig.out and rig.out[-1][1] == 0.0 and rig.relay._silent, 3.0)
    ros.spin_for(0.5)
    values = [v for _, v in rig.out]
    assert 0.5 in values, f'not observed: the relay released no 0.5 command: {values}'
    last_command = max(i for i, v in enumerate(values) if v == 0.5)
    assert values[last_command + 1:] == [0.0]            # once, not per cycle
    assert ros.spin_until(lambda: any(
        _level(d) == ERROR and '/valve_command ' in d.message
        and 'published 0.0' in d.message for d in rig.diagnostics), 3.0)
    # Commands resume: relayed again, diagnostics OK.
    mark = len(rig.diagnostics)
    for _ in range(10):
        rig.send(0.25)
        ros.spin_for(0.01)
    assert ros.spin_until(lambda: rig.out and rig.out[-1][1] == 0.25, 2.0)
    assert not rig.relay._silent
    assert ros.spin_until(lambda: any(_level(d) == OK
                                      for d in rig.diagnostics[mark:]), 3.0)
    log = capfd.readouterr().err          # one line per transition, not one per cycle
    assert log.count('published 0.0 (valve closed)') == 1, log
    assert log.count('resumed: relaying') == 1, log


def test_out_of_range_commands_are_clamped_and_counted(ros):
    rig = Rig(ros, deadtime=0.0, diagnostics_period=0.2)
    for value in (5.0, -7.0, 1e308, float('nan'), 0.5):
        rig.send(value)
    assert ros.spin_until(lambda: len(rig.out) == 4, 2.0)
    assert [v for _, v in rig.out] == [1.0, -1.0, 1.0, 0.5]
    counts = rig.relay.counts()
    assert counts['clamped_commands'] == 3 and counts['dropped_non_finite'] == 1
    assert counts['received'] == 5 and counts['released'] == 4
    assert ros.spin_until(lambda: any(
        _level(d) == WARN and '3 clamped to [-1, 1]' in d.message
        and _values(d)['clamped_commands'] == '3' for d in rig.diagnostics), 3.0)


def test_commands_too_late_to_release_in_time_are_dropped_and_counted(ros):
    # A tolerance of 0.1 s: on a loaded machine the first command still leaves in time, and the
    # stalled ones (0.3 s old) are far beyond it. How late releases are on a quiet machine is
    # a benchmark figure (bench faults), not an assertion.
    tolerance = 0.1
    rig = Rig(ros, deadtime=0.05, late_tolerance=tolerance, input_timeout=0.2,
              diagnostics_period=0.2)
    rig.send(0.1)
    assert ros.spin_until(lambda: len(rig.out) == 2, 2.0)     # initial 0.0, then 0.1
    # The relay's executor stalls for 0.3 s while five commands arrive: their reception times
    # are 0.3 s old when it takes them, past deadtime + tolerance. They are dropped, never
    # released 0.25 s late.
    for value in (0.2, 0.3, 0.4, 0.5, 0.6):
        rig.send(value)
    time.sleep(0.3)
    assert ros.spin_until(lambda: rig.relay.received == 6, 2.0)
    ros.spin_for(0.1)
    counts = rig.relay.counts()
    assert counts['dropped_late'] == 5 and counts['released'] == 1
    assert [v for _, v in rig.out][:2] == [0.0, 0.1]
    assert all(v not in (0.2, 0.3, 0.4, 0.5, 0.6) for _, v in rig.out)
    # The released one left within the tolerance, or its publish was held up and counted.
    assert rig.relay.queue.max_delay_error <= tolerance or counts['released_late'] > 0
    assert ros.spin_until(lambda: any(
        _level(d) >= WARN and 'dropped late' in d.message
        for d in rig.diagnostics), 3.0)
    # Nothing usable arrived: the silence zero follows and says the commands were dropped.
    assert ros.spin_until(lambda: rig.relay._silent and rig.out and rig.out[-1][1] == 0.0,
                          2.0)


def test_commands_overwritten_before_the_relay_took_them_are_counted(ros):
    rig = Rig(ros, deadtime=0.05, subscription_depth=10, diagnostics_period=0.2)
    rig.send(0.1)
    assert ros.spin_until(lambda: rig.relay.received == 1, 2.0)
    # 100 commands while the relay's executor is not running: its queue keeps the newest 10.
    for k in range(100):
        rig.send(k / 1000)
    time.sleep(0.1)
    assert ros.spin_until(lambda: rig.relay.received == 11, 2.0)
    ros.spin_for(0.2)
    counts = rig.relay.counts()
    assert counts['received'] == 11 and counts['lost_before_receipt'] == 90
    assert counts['received'] + counts['lost_before_receipt'] == 101
    assert ros.spin_until(lambda: any(
        _level(d) == WARN and '90 lost before receipt' in d.message
        for d in rig.diagnostics), 3.0)


def test_flood_at_a_moderate_rate_loses_nothing_silently(ros):
    """2000 commands/s for 1 s: every command sent is accounted for, outputs in order."""
    rig = Rig(ros, deadtime=0.1, late_tolerance=0.002, input_timeout=1.0)
    sent = 0
    t0 = time.monotonic()
    while sent < 2000:
        due = min(2000, int((time.monotonic() - t0) * 2000) + 1)
        while sent < due:
            sent += 1
            rig.send(sent * 1e-4)
        rig.ros.executor.spin_once(timeout_sec=0.0)
    assert ros.spin_until(lambda: rig.relay.received + rig.relay.gaps.lost == sent, 5.0)
    assert ros.spin_until(lambda: len(rig.relay.queue) == 0, 3.0)
    ros.spin_for(0.2)
    c = rig.relay.counts()
    print(f'flood 2000/s in one process: {c}')
    assert c['received'] + c['lost_before_receipt'] == sent
    assert c['received'] == (c['released'] + c['dropped_late'] + c['dropped_overflow']
                             + c['dropped_non_finite'] + c['superseded'] + c['queue_length'])
    out = [v for _, v in rig.out if v != 0.0]     # not the initial (or a silence) 0.0
    assert len(out) == c['released'] and out == sorted(out)     # never reordered
