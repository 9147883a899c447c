"""
Deadtime relay node: ``valve_command`` -> ``valve_command_delayed`` delayed by ``deadtime``.

Real time: every received command is queued in a :class:`TimedDelayQueue` with its reception
time (the DDS reception timestamp when the node clock is the system clock, so time spent waiting
in the subscription queue counts; the node-clock time of the callback under sim time), and a
one-shot timer on the node clock (so sim time is honoured) releases it ``deadtime`` later:
release is time-driven, never triggered by the next arrival. Until the first delayed command is
due the output is 0.0 (valve closed), published once per command received (as a delay line
outputs its initial value, so the plant's command watchdog sees a live stream). The queue is
bounded; time running backwards clears it; a ``deadtime`` change applies to commands received
after it; ``deadtime = 0`` forwards in the subscription callback.

Fail closed and truthful (real time):

* never late: a command that cannot be released within ``late_tolerance`` of its due time is
  dropped and counted (``dropped_late``), the oldest first (system clock only; under sim time
  the clock advances in steps and the timer fires at the first step past the due time);
* silent input: when no command has been queued for ``input_timeout`` and none is waiting, 0.0
  is published once (valve closed, ERROR on ``/diagnostics``, one log line); the next command
  clears it (one log line) and 0.0 is output per command again until the first one is due;
* commands outside [-1, 1] are clamped (``clamped_commands``), non-finite ones dropped;
* every loss is counted: ``received`` (taken from the subscription), ``lost_before_receipt``
  (gaps in the publishers' DDS sequence numbers: overwritten in a full subscription queue),
  ``dropped_late``, ``dropped_overflow``, ``dropped_non_finite``, ``superseded``; ``received =
  released + dropped_* + superseded + queue_length``. Any loss in a diagnostics period makes
  the report a WARN naming the counts.

Lockstep: exactly ``deadtime / period`` samples of delay (:class:`DelayLine`), one command out
per command in, which is what keeps a lockstep run identical to ``simulate()`` (no silence zero:
the plant's ``lockstep_timeout`` governs), and no ``/clock`` subscription: the node runs on the
system clock, which only its diagnostics use. Reports the measured delay (``~/measured_delay``,
std_msgs/Float64, the delay of the newest command of each release) and the counts on
``/diagnostics``.
"""

import math
import time

from hydro_force_control.deadtime import (clamp_command, delay_samples, DelayLine, SequenceGaps,
                                          TimedDelayQueue)
from hydro_force_control.ros.interfaces import COMMAND_TOPIC, DELAYED_COMMAND_TOPIC
from hydro_force_control.ros.nodes.clock import use_system_clock
from hydro_force_control.ros.nodes.messages import (diagnostic_array, ERROR, finite, OK, seconds,
                                                    WARN)
from hydro_force_control.ros.nodes.params import ParameterGlue
from hydro_force_control.ros.nodes.process import run
from hydro_force_control.ros.nodes.qos_watch import drop_event_handlers, QosWatch
from hydro_force_control.ros.nodes.topics import publisher, subscription
from hydro_force_control.ros.parameters import dataclass_from_values, relay_specs, RelaySettings
from rclpy.node import Node
from std_msgs.msg import Float64

DIAGNOSTIC_NAME = 'hydro_force_control: deadtime_relay'
# Counters whose increase within a diagnostics period makes the report a WARN.
_LOSSES = {'lost_before_receipt': 'lost before receipt', 'dropped_late': 'dropped late',
           'dropped_overflow': 'dropped (queue overflow)',
           'dropped_non_finite': 'dropped non-finite', 'clamped_commands': 'clamped to [-1, 1]',
           'released_late': 'released late (publish preempted)'}


def build_config(values):
    """Return the :class:`RelaySettings` of ``{parameter: value}``; ValueError if invalid."""
    cfg = dataclass_from_values(RelaySettings(), values)
    if cfg.lockstep:
        delay_samples(cfg.deadtime, cfg.period)
    return cfg


class DeadtimeRelayNode(Node):
    """Delay the valve command by the deadtime on the node clock."""

    def __init__(self, **kwargs):
        super().__init__('deadtime_relay', **kwargs)
        self.glue = ParameterGlue(self, relay_specs(), build_config)
        cfg = self.glue.config
        self.lockstep = cfg.lockstep
        self.input_timeout = cfg.input_timeout
        self.late_tolerance = cfg.late_tolerance
        self.queue = TimedDelayQueue(cfg.deadtime, max_length=cfg.max_queue_length)
        self.line = None
        if self.lockstep:
            self.line = DelayLine(delay_samples(cfg.deadtime, cfg.period))
            # One command out per command in needs no time: no /clock (clock.use_system_clock).
            use_system_clock(self)
        self.gaps = SequenceGaps()
        # The one release timer is armed for the earliest of: the due time of the oldest queued
        # command, the silence deadline. It may fire early (it is only ever moved earlier, so a
        # later deadline costs one extra wake-up, never a re-arm per command).
        self._armed_for = None
        self._last_now = -math.inf
        self._started = False
        self._last_input = None        # node time the last command was queued
        self._received_at_last_input = 0
        self._silent = False           # the silence zero has been published
        self._filling = True           # nothing released since the start or the silence zero
        self.received = 0
        self.released = 0
        self.zeros_published = 0
        self.dropped_invalid = 0
        self.clamped = 0
        self.max_transport_delay = 0.0
        self._reported = dict.fromkeys(tuple(_LOSSES) + ('received', 'released'), 0)
        # Endpoints from the interface table (ros/interfaces.py).
        self.pub = publisher(self, DELAYED_COMMAND_TOPIC)
        self.pub_delay = publisher(self, '/deadtime_relay/measured_delay')
        self.pub_diag = publisher(self, '/diagnostics')
        # Deep KEEP_LAST subscription queue: a flood waits here (the reception timestamp keeps
        # its true age) instead of overwriting samples while the executor is busy; reliable
        # KEEP_ALL would instead block the controller's publish. See docs/safety.md.
        self.sub = subscription(self, COMMAND_TOPIC, self._on_command,
                                depth=cfg.subscription_depth)
        self.input_topic = self.sub.topic_name
        self._out_msg = Float64()
        self._delay_msg = Float64()
        self.release_timer = self.create_timer(1.0, self._on_timer, autostart=False)
        self.create_timer(cfg.diagnostics_period, self._on_diagnostics_timer)
        drop_event_handlers(self)
        self.qos_watch = QosWatch(self)
        self.get_logger().info(
            f'started: deadtime {cfg.deadtime:g} s, '
            + (f'lockstep (period {cfg.period:g} s)' if cfg.lockstep else
               f'real time, input_timeout {cfg.input_timeout:g} s, late_tolerance '
               f'{cfg.late_tolerance * 1e3:g} ms'))

    def _now(self):
        now = seconds(self.get_clock().now())
        if now < self._last_now:
            # Sim time restarted: queued release times belong to the old timeline.
            self._disarm()
            self.queue.clear()
            self._filling = True
            if self._last_input is not None:
                self._last_input = now
            self.get_logger().warning('time jumped backwards: delay queue cleared')
        self._last_now = now
        return now

    def _system_clock(self):
        # Late drops need a clock that advances continuously: under sim time it advances in
        # /clock steps and the timer fires at the first step past a due time.
        system = not self.get_clock().ros_time_is_active
        self.queue.late_tolerance = self.late_tolerance if system else math.inf
        return system

    def _apply_pending(self):
        cfg = self.glue.take_pending()
        if cfg is not None:
            self.queue.set_deadtime(cfg.deadtime)
            self.late_tolerance = cfg.late_tolerance
            self.input_timeout = cfg.input_timeout
            if self.lockstep:
                self.line = DelayLine(delay_samples(cfg.deadtime, cfg.period))

    # ------------------------------------------------------------------ input
    def _on_command(self, msg, info):
        self.received += 1
        sequence = info.get('publication_sequence_number')
        if sequence:
            lost = self.gaps.observe(sequence)
            if lost:
                self.get_logger().warning(
                    f'{self.gaps.lost} command(s) on {self.input_topic} lost before the relay '
                    'took them (subscription queue overwritten: flood beyond capacity)',
                    throttle_duration_sec=1.0)
        value = msg.data
        if not finite(value):
            self.dropped_invalid += 1
            return
        value, clamped = clamp_command(value)
        if clamped:
            self.clamped += 1
            self.get_logger().warning(
                f'valve command {msg.data!r} outside [-1, 1] clamped to {value} '
                f'({self.clamped} so far)', throttle_duration_sec=1.0)
        self._apply_pending()
        if self.lockstep:
            self._publish(self.line.push(value))
            self.released += 1
            return
        now = self._now()
        received = now
        if self._system_clock():
            # The DDS reception time is on the system clock, as the node clock is here.
            stamp = info.get('received_timestamp') or 0
            if 0 < stamp * 1e-9 <= now:
                received = stamp * 1e-9
                # Publish -> reception, from the publisher's source timestamp: only meaningful
                # on a shared clock (same host, or synchronized hosts), so it is reported, not
                # used for the delay (a clock offset would then drop every command as late).
                source = info.get('source_timestamp') or 0
                if source:
                    self.max_transport_delay = max(self.max_transport_delay,
                                                   (stamp - source) * 1e-9)
        if not self._started:
            self._started = True
            self._last_input = now
        late = self.queue.dropped_late
        due_now = self.queue.push(now, value, received)
        if self.queue.dropped_late != late:
            self._warn_late()      # not queued: the silence deadline does not move
        else:
            self._last_input = now
            self._received_at_last_input = self.received
            if self._silent:
                self._silent = False
                self.get_logger().info(f'valve commands on {self.input_topic} resumed: relaying')
                self._publish_diagnostics()
            if due_now:
                self._release(now)
        if self._filling:
            # Until the first command is due, the output is 0.0 (valve closed), once per command
            # received, as a delay line outputs its initial value: a plant's command watchdog
            # sees a live stream, not a deadtime of silence.
            self._publish(self.queue.initial)
            self.zeros_published += 1
        self._arm()

    def _warn_late(self):
        q = self.queue
        self.get_logger().warning(
            f'{q.dropped_late} command(s) dropped: they could not be released within '
            f'{q.late_tolerance * 1e3:g} ms of their deadtime (relay beyond capacity)',
            throttle_duration_sec=1.0)

    # ------------------------------------------------------------------ release timer
    def _arm(self):
        # The timer fires at exactly the earliest release time on the node clock (sim time
        # honoured), not up to a polling period late; creating no timer per command keeps the
        # executor's wait set small and never wakes it for bookkeeping.
        target = self.queue.next_due()
        if target is None and self._started and not self._silent:
            target = self._last_input + self.input_timeout
        if target is None:
            self._disarm()
            return
        if self._armed_for is not None and self._armed_for <= target:
            return
        self._armed_for = target
        period_ns = max(1, math.ceil((target - seconds(self.get_clock().now())) * 1e9))
        self.release_timer.timer_period_ns = period_ns
        self.release_timer.reset()

    def _disarm(self):
        self._armed_for = None
        self.release_timer.cancel()

    def _on_timer(self):
        self._armed_for = None
        if self.lockstep:
            self.release_timer.cancel()
            return
        self._apply_pending()
        self._system_clock()
        now = self._now()
        self._release(now)
        self._check_silence(now)
        self._arm()

    def _release(self, now):
        late = self.queue.dropped_late
        # System clock: each command's lateness is checked against the time just before its
        # publish (ROS time without sim time is the system clock, time.time()).
        values = self.queue.release(now, emit=self._publish,
                                    clock=time.time if self._system_clock() else None)
        if self.queue.dropped_late != late:
            self._warn_late()
        if not values:
            return
        self._filling = False
        self.released += len(values)
        self._delay_msg.data = float(self.queue.last_delay)
        self.pub_delay.publish(self._delay_msg)

    def _check_silence(self, now):
        if (self._silent or not self._started or len(self.queue)
                or now - self._last_input < self.input_timeout):
            return
        self._silent = True
        self._filling = True
        self._publish(0.0)
        self.zeros_published += 1
        self.get_logger().error(self._silence_message(now))
        self._publish_diagnostics()

    def _silence_message(self, now):
        age = now - self._last_input
        dropped = self.received - self._received_at_last_input
        if dropped:
            return (f'no valve command from {self.input_topic} could be relayed for {age:.2f} s '
                    f'({dropped} received and dropped): published 0.0 (valve closed)')
        return f'no valve command on {self.input_topic} for {age:.2f} s: published 0.0 ' \
               '(valve closed)'

    def _publish(self, value):
        self._out_msg.data = float(value)
        self.pub.publish(self._out_msg)

    def stop_command(self):
        """
        On a stop signal (real time): drop the queue, publish u = 0, return the publisher.

        The commands still in the queue would open the valve for up to ``T_d`` after the relay
        is gone; the valve closes at once instead. Lockstep: nothing (the plant drives the run).
        """
        if self.lockstep:
            return None
        dropped = len(self.queue)
        self.queue.clear()
        self._publish(0.0)
        self.get_logger().info(f'stopping: published u = 0 on {self.pub.topic_name} (valve '
                               f'closed; {dropped} queued commands dropped)')
        return self.pub

    # ------------------------------------------------------------------ diagnostics
    def counts(self):
        """
        Return the relay's counters.

        ``received = released + queue_length + dropped_late + dropped_overflow +
        dropped_non_finite + superseded``; ``lost_before_receipt`` never reached the relay;
        ``clamped_commands`` and ``released_late`` are part of ``released``.
        """
        q = self.queue
        return {'received': self.received, 'released': self.released,
                'queue_length': len(q), 'lost_before_receipt': self.gaps.lost,
                'dropped_late': q.dropped_late, 'dropped_overflow': q.dropped,
                'dropped_non_finite': self.dropped_invalid, 'superseded': q.superseded,
                'clamped_commands': self.clamped, 'released_late': q.released_late}

    def _on_diagnostics_timer(self):
        self.qos_watch.check()
        self._publish_diagnostics()

    def _publish_diagnostics(self):
        self._apply_pending()
        q = self.queue
        counts = self.counts()
        window = {k: counts[k] - self._reported[k] for k in self._reported}
        self._reported = {k: counts[k] for k in self._reported}
        values = {'deadtime_s': q.deadtime, 'mode': 'lockstep' if self.lockstep else 'real time'}
        values.update(counts)
        values.update({'zeros_published': self.zeros_published,
                       'last_delay_s': q.last_delay,
                       'max_delay_error_s': q.max_delay_error,
                       'max_transport_delay_s': self.max_transport_delay,
                       'late_tolerance_s': self.late_tolerance if self._system_clock()
                       else 'none (sim time)',
                       'input_timeout_s': self.input_timeout,
                       'period_received': window['received'],
                       'period_released': window['released']})
        level, message = OK, 'relaying' if self._started or self.lockstep else \
            f'waiting for the first command on {self.input_topic}'
        losses = [f'{window[k]} {text}' for k, text in _LOSSES.items() if window[k]]
        if losses:
            level = WARN
            message = (f'{window["received"]} received, {window["released"]} released, '
                       + ', '.join(losses) + ' since the last report')
        if self._silent:
            silence = self._silence_message(seconds(self.get_clock().now()))
            level, message = ERROR, silence + ('; ' + message if losses else '')
        self.pub_diag.publish(diagnostic_array(self, DIAGNOSTIC_NAME, level, message, values))


def main(args=None):
    """Run the relay node (``ros2 run hydro_force_control deadtime_relay``)."""
    return run(DeadtimeRelayNode, args, 'deadtime_relay')


if __name__ == '__main__':
    raise SystemExit(main())
