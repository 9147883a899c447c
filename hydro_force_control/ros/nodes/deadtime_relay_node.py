"""
Deadtime relay node: ``valve_command`` -> ``valve_command_delayed`` delayed by ``deadtime``.

Real time: every received command is queued in a :class:`TimedDelayQueue` with its node-clock
receive time, and a one-shot timer on the node clock (so sim time is honoured) releases it
``deadtime`` later: release is time-driven, never triggered by the next arrival. Until the first
delayed command is due the output is 0.0 (valve closed), published once when the first command
arrives. The queue is bounded; time running backwards clears it; a ``deadtime`` change applies
to commands received after it; ``deadtime = 0`` forwards in the subscription callback.
Lockstep: exactly ``deadtime / period`` samples of delay (:class:`DelayLine`), one command out
per command in, which is what keeps a lockstep run identical to ``simulate()``.
Reports the measured delay (``~/measured_delay``, std_msgs/Float64 per release) and the queue on
``/diagnostics``.
"""

import heapq
import math

from diagnostic_msgs.msg import DiagnosticArray
from hydro_force_control.deadtime import delay_samples, DelayLine, TimedDelayQueue
from hydro_force_control.ros.nodes.common import (diagnostic_array, drop_event_handlers, finite,
                                                  OK, ParameterGlue, qos, QosWatch, run, seconds,
                                                  WARN)
from hydro_force_control.ros.parameters import relay_specs
from rclpy.node import Node
from std_msgs.msg import Float64

DIAGNOSTIC_NAME = 'hydro_force_control: deadtime_relay'


def build_config(values):
    """Validate the relay's parameters; return them as a dict."""
    if values['lockstep']:
        delay_samples(values['deadtime'], values['period'])
    return dict(values)


class DeadtimeRelayNode(Node):
    """Delay the valve command by the deadtime on the node clock."""

    def __init__(self, **kwargs):
        super().__init__('deadtime_relay', **kwargs)
        self.glue = ParameterGlue(self, relay_specs(), build_config)
        cfg = self.glue.config
        self.lockstep = cfg['lockstep']
        self.queue = TimedDelayQueue(cfg['deadtime'], max_length=cfg['max_queue_length'])
        self.line = None
        if self.lockstep:
            self.line = DelayLine(delay_samples(cfg['deadtime'], cfg['period']))
        # Release times still to come (a heap; superseded or dropped entries only cause a
        # wake-up that releases nothing). One timer, re-armed for the earliest of them.
        self._due = []
        self._armed_for = None
        self._last_now = -math.inf
        self._started = False
        self.received = 0
        self.released = 0
        self.dropped_invalid = 0
        self.delays = []
        self.pub = self.create_publisher(Float64, 'valve_command_delayed', qos('command'))
        self.pub_delay = self.create_publisher(Float64, '~/measured_delay', qos('state'))
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(Float64, 'valve_command', self._on_command, qos('command'))
        self._out_msg = Float64()
        self._delay_msg = Float64()
        self.release_timer = self.create_timer(1.0, self._on_timer, autostart=False)
        self.create_timer(cfg['diagnostics_period'], self._on_diagnostics_timer)
        drop_event_handlers(self)
        self.qos_watch = QosWatch(self)

    def _now(self):
        now = seconds(self.get_clock().now())
        if now < self._last_now:
            # Sim time restarted: queued release times belong to the old timeline.
            self._disarm()
            self.queue.clear()
            self.get_logger().warning('time jumped backwards: delay queue cleared')
        self._last_now = now
        return now

    def _apply_pending(self):
        cfg = self.glue.take_pending()
        if cfg is not None:
            self.queue.set_deadtime(cfg['deadtime'])
            if self.lockstep:
                self.line = DelayLine(delay_samples(cfg['deadtime'], cfg['period']))

    def _on_command(self, msg):
        if not finite(msg.data):
            self.dropped_invalid += 1
            return
        self._apply_pending()
        self.received += 1
        if self.lockstep:
            self._publish(self.line.push(msg.data))
            return
        now = self._now()
        if not self._started and self.queue.deadtime > 0.0:
            self._publish(self.queue.initial)
        self._started = True
        if self.queue.push(now, msg.data):
            self._release()
            return
        heapq.heappush(self._due, now + self.queue.deadtime)
        self._arm()

    def _arm(self):
        # The release timer fires at exactly the earliest release time on the node clock (sim
        # time honoured), not up to a polling period late; creating no timer per command keeps
        # the executor's wait set small and never wakes it for bookkeeping.
        if not self._due:
            self._disarm()
            return
        due = self._due[0]
        if due == self._armed_for:
            return
        self._armed_for = due
        period_ns = max(1, math.ceil((due - seconds(self.get_clock().now())) * 1e9))
        self.release_timer.timer_period_ns = period_ns
        self.release_timer.reset()

    def _disarm(self):
        self._due.clear()
        self._armed_for = None
        self.release_timer.cancel()

    def _on_timer(self):
        self._armed_for = None
        self._release()
        now = self._last_now
        due = self._due
        while due and due[0] <= now:
            heapq.heappop(due)
        if due:
            self._arm()
        else:
            self.release_timer.cancel()

    def _release(self):
        now = self._now()
        for value in self.queue.release(now):
            self._publish(value)
            delay = self.queue.last_delay
            self.delays.append(delay)
            self._delay_msg.data = float(delay)
            self.pub_delay.publish(self._delay_msg)

    def _publish(self, value):
        self.released += 1
        self._out_msg.data = float(value)
        self.pub.publish(self._out_msg)

    def _on_diagnostics_timer(self):
        self.qos_watch.check()
        self._publish_diagnostics()

    def _publish_diagnostics(self):
        self._apply_pending()
        delays, self.delays = self.delays, []
        deadtime = self.queue.deadtime
        values = {'deadtime_s': deadtime, 'queue_length': len(self.queue),
                  'received': self.received, 'released': self.released,
                  'dropped_overflow': self.queue.dropped, 'superseded': self.queue.superseded,
                  'dropped_non_finite': self.dropped_invalid,
                  'last_delay_s': self.queue.last_delay, 'mode':
                  'lockstep' if self.lockstep else 'real time'}
        level, message = OK, 'relaying'
        if delays:
            values['mean_delay_s'] = sum(delays) / len(delays)
            values['max_delay_error_s'] = max(abs(d - deadtime) for d in delays)
        if self.queue.dropped:
            level, message = WARN, 'queue overflowed: oldest commands dropped'
        self.pub_diag.publish(diagnostic_array(self, DIAGNOSTIC_NAME, level, message, values))


def main(args=None):
    """Run the relay node (``ros2 run hydro_force_control deadtime_relay``)."""
    return run(DeadtimeRelayNode, args, 'deadtime_relay')


if __name__ == '__main__':
    raise SystemExit(main())
