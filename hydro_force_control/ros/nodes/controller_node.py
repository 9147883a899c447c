"""
Force controller node: a thin rclpy adapter over the control loop (``control_loop.ControlLoop``).

Subscribes ``target_force``, ``head_pressure``, ``rod_pressure`` and ``joint_states``; publishes
``valve_command`` every ``period`` on the node clock and ``~/state`` every cycle; ``~/enable``
arms and disarms (topics, types and QoS: :mod:`hydro_force_control.ros.interfaces`). Everything
a cycle does (plausibility, velocity, target range, fail-closed supervision, the algorithm's
step) is the control loop's, shared with ``simulate()`` and bag replay; this node converts
messages, owns the timer and reports on ``/diagnostics``. In ``lockstep`` the cycle runs once
per complete sensor set stamped by the plant instead of on the timer, so a run reproduces
``simulate()``, and the node's time is the sensor stamps (``clock.StampClock``: no ``/clock``
subscription). It fails closed (u = 0, ERROR) when sensor data is stale, absent or
implausible, when a cycle fails, and while another node publishes on ``valve_command``; it
keeps the valve closed (WARN "waiting for target_force") until its first valid target, and
refuses a target outside ``[target_force_min, target_force_max]`` (ERROR, the last valid one
kept). ``target_force`` is transient local, so a (re)started controller gets the last target.
"""

from array import array
import math

from hydro_force_control.control_loop import STATE_FIELDS, WAITING_FOR_TARGET
from hydro_force_control.ros.interfaces import COMMAND_TOPIC, service, STATE_TOPIC, TARGET_TOPIC
from hydro_force_control.ros.nodes.clock import StampClock
from hydro_force_control.ros.nodes.errors import ConfigError
from hydro_force_control.ros.nodes.messages import (diagnostic_array, ERROR, OK, seconds,
                                                    stamp_nanoseconds, WARN)
from hydro_force_control.ros.nodes.params import ParameterGlue
from hydro_force_control.ros.nodes.process import run
from hydro_force_control.ros.nodes.qos_watch import drop_event_handlers, QosWatch
from hydro_force_control.ros.nodes.topics import publisher, subscription
from hydro_force_control.ros.parameters import (build_controller_config as build_config,
                                                controller_specs, make_loop)
from hydro_force_control.supervisor import Throttle
from rclpy.node import Node
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension
from std_srvs.srv import SetBool

DIAGNOSTIC_NAME = 'hydro_force_control: controller'


class ControllerNode(Node):
    """The proxy force controller (eqs. 13/36, or a baseline) with fail-closed supervision."""

    def __init__(self, **kwargs):
        super().__init__('controller', **kwargs)
        self.glue = ParameterGlue(self, controller_specs(), build_config)
        cfg = self.glue.config
        self.lockstep = cfg.loop.lockstep
        # Lockstep: the node's time is the plant's sensor stamps, not a /clock subscription.
        self.stamp_clock = StampClock(self) if self.lockstep else None
        profile, start_time = None, -math.inf
        if cfg.node.target_scenario:
            profile, start_time = _load_profile(cfg.node.target_scenario,
                                                cfg.controller.period)
        try:
            self.loop = make_loop(cfg, start_time, profile)
        except ValueError as e:
            raise ConfigError(f'invalid parameters: {e}') from None
        self.throttle = Throttle(cfg.node.warn_throttle)
        self._applied_values = dict(self.glue.values)
        self._last_diag = None
        self._window_start = None
        self._window_ticks = 0
        self.loop_rate = 0.0
        self.last_cycle = None
        self._commander = ''     # another publisher on valve_command ('' when alone)
        self._no_subscriber = False
        self._subscribers = 0
        self._target_refusal = ''

        # Endpoints from the interface table (ros/interfaces.py); sensors reliable in lockstep.
        sensor_qos = 'sensor_lockstep' if self.lockstep else None
        self.pub_u = publisher(self, COMMAND_TOPIC)
        self.pub_state = publisher(self, STATE_TOPIC)
        self.pub_diag = publisher(self, '/diagnostics')
        subscription(self, TARGET_TOPIC, self._on_target)
        subscription(self, '/head_pressure', lambda m: self._on_pressure('head_pressure', m),
                     sensor_qos)
        subscription(self, '/rod_pressure', lambda m: self._on_pressure('rod_pressure', m),
                     sensor_qos)
        subscription(self, '/joint_states', self._on_joint, sensor_qos)
        self.create_service(SetBool, service('/controller/enable').name, self._on_enable)
        # Built once and mutated each cycle (publish serializes at once, so reuse is safe).
        self._u_msg = Float64()
        self._state_msg = Float64MultiArray()
        self._state_msg.layout.dim = [MultiArrayDimension(
            label=','.join(STATE_FIELDS), size=len(STATE_FIELDS), stride=len(STATE_FIELDS))]
        self._state_data = array('d', bytes(8 * len(STATE_FIELDS)))
        self.timer = None
        if not self.lockstep:
            self.timer = self.create_timer(cfg.controller.period, self._tick)
        self.create_timer(cfg.node.diagnostics_period, self._on_diagnostics_timer)
        drop_event_handlers(self)
        self.qos_watch = QosWatch(self)
        p = cfg.controller
        self.get_logger().info(
            f'started: algorithm {cfg.loop.algorithm}, stabilizer '
            f'{"on" if p.stabilizer_enabled else "off"}, B_x = {p.proxy_viscosity:g} N s/m, '
            f'T^_d = {p.estimated_deadtime:g} s, K^_r = {p.estimated_stiffness:g} N/m, '
            f'T = {p.period:g} s, {"lockstep" if self.lockstep else "real time"}, '
            f'sensor_timeout {cfg.loop.sensor_timeout:g} s, '
            f'{"armed" if cfg.loop.start_armed else "disarmed (call ~/enable)"}')

    # ------------------------------------------------------------------ inputs
    def _now(self):
        return seconds(self.get_clock().now())

    def _warn(self, key, text):
        if text and self.throttle.ready(key, self._now()):
            self.get_logger().warning(text)

    def _on_target(self, msg):
        refused = self.loop.target(msg.data)
        if refused and self.throttle.ready('target', self._now()):
            self.get_logger().error(refused)
        if refused != self._target_refusal:
            self._target_refusal = refused
            self._publish_diagnostics()

    def _on_pressure(self, stream, msg):
        if self.stamp_clock is not None:
            self.stamp_clock.advance(msg.header.stamp)
        stamp = stamp_nanoseconds(msg.header.stamp)
        self._warn(stream, self.loop.pressure(stream, msg.fluid_pressure, self._now(), stamp))
        self._after_input()

    def _on_joint(self, msg):
        if self.stamp_clock is not None:
            self.stamp_clock.advance(msg.header.stamp)
        stamp = stamp_nanoseconds(msg.header.stamp)
        self._warn('joint_states', self.loop.joint(msg.name, msg.position, msg.velocity,
                                                   self._now(), stamp))
        self._after_input()

    def _after_input(self):
        if self.lockstep:
            t = self.loop.lockstep_due()
            if t is not None:
                self._cycle(t)

    def _on_enable(self, request, response):
        was = self.loop.supervisor.armed
        self.loop.arm(request.data)
        response.success = True
        response.message = ('armed' if request.data else 'disarmed') + (
            ' (unchanged)' if was == request.data else '')
        self.get_logger().info(f'~/enable: {response.message}')
        self._publish_diagnostics()
        return response

    # ------------------------------------------------------------------ the cycle
    def _tick(self):
        self._cycle(self._now())

    def _apply_pending(self):
        cfg = self.glue.take_pending()
        if cfg is None:
            return
        old_period = self.loop.period
        self.loop.reconfigure(cfg.controller, cfg.actuator, cfg.loop.sensor_timeout,
                              cfg.loop.target_range)
        self.throttle.interval = cfg.node.warn_throttle
        if cfg.controller.period != old_period and self.timer is not None:
            self.destroy_timer(self.timer)
            self.timer = self.create_timer(cfg.controller.period, self._tick)
        changed = {k: v for k, v in self.glue.values.items()
                   if not _same(self._applied_values.get(k), v)}
        self._applied_values = dict(self.glue.values)
        listed = ', '.join(f'{k} = {v!r}' for k, v in sorted(changed.items()))
        self.get_logger().info(f'parameters applied at a cycle boundary: {listed}')

    def _cycle(self, now):
        self._apply_pending()
        c = self.loop.cycle(now)
        self._u_msg.data = float(c.u)
        self.pub_u.publish(self._u_msg)
        previous = self.last_cycle
        self.last_cycle = c
        if self._window_start is None:
            self._window_start = now
        self._window_ticks += 1
        d = self._state_data
        for i, x in enumerate(c.row()):
            d[i] = x
        self._state_msg.data = d
        self.pub_state.publish(self._state_msg)
        waiting = c.reason == WAITING_FOR_TARGET
        if waiting and self.throttle.ready('waiting', now):
            # Repeated (throttled): whoever looks at the log later still learns why u = 0.
            self.get_logger().warning(f'valve closed (u = 0): {c.reason}; publish a target '
                                      f'on {TARGET_TOPIC} (transient local)')
        if previous is None or c.reason != previous.reason:
            if c.fault:
                self.get_logger().error(c.fault)
            elif c.reason:
                if not waiting:     # (logged above)
                    self.get_logger().warning(f'valve closed (u = 0): {c.reason}')
            elif previous is not None:
                self.get_logger().info('control resumed (the valve closed until now: '
                                       f'{previous.reason})')
            self._publish_diagnostics()

    def stop_command(self):
        """
        On a stop signal (real time): publish u = 0 once and return the command publisher.

        A controller that ends leaves the valve closed, not at its last opening: the relay
        passes the 0 on after ``T_d`` and the plant's watchdog would close it only after its
        ``command_timeout``. Lockstep: nothing (a command there is a simulation step).
        """
        if self.lockstep:
            return None
        self._u_msg.data = 0.0
        self.pub_u.publish(self._u_msg)
        self.get_logger().info(f'stopping: published u = 0 on {COMMAND_TOPIC} (valve closed)')
        return self.pub_u

    # ------------------------------------------------------------------ health
    def _on_diagnostics_timer(self):
        self.qos_watch.check()
        self._check_peers()
        self._publish_diagnostics()

    def _check_peers(self):
        # Graph queries cost a few hundred microseconds: at the diagnostics rate, not per cycle.
        try:
            pubs = self.get_publishers_info_by_topic(self.pub_u.topic_name)
            subs = self.count_subscribers(self.pub_u.topic_name)
        except Exception:   # noqa: B902 (the graph can be unavailable during shutdown)
            return
        me = self.get_fully_qualified_name()
        others = sorted({f'{i.node_namespace.rstrip("/")}/{i.node_name}' for i in pubs}
                        - {me})
        commander = (f'another publisher on valve_command: {", ".join(others)}'
                     if others else '')
        if commander != self._commander:
            # Two commanders interleave at the relay: neither may drive the valve.
            self.loop.supervisor.interlock = commander
            if commander:
                self.get_logger().error(f'{commander}; valve closed (u = 0)')
            else:
                self.get_logger().info('alone on valve_command again; control resumes')
            self._commander = commander
        self._subscribers = subs
        no_subscriber = subs == 0
        if no_subscriber != self._no_subscriber:
            if no_subscriber:
                self.get_logger().warning('valve_command has no subscriber: the commands '
                                          'reach no valve')
            else:
                self.get_logger().info('valve_command has a subscriber again')
            self._no_subscriber = no_subscriber

    def _publish_diagnostics(self):
        now = self._now()
        if self._window_start is not None and now > self._window_start:
            self.loop_rate = (self._window_ticks - 1) / (now - self._window_start) \
                if self._window_ticks > 1 else 0.0
            self._window_start, self._window_ticks = now, 0
        loop = self.loop
        sup = loop.supervisor
        c = self.last_cycle
        stale = sup.stale(now) if not self.lockstep else (() if c is None else c.stale)
        if self._commander:
            level, message = ERROR, self._commander
        elif c is not None and c.fault:
            level, message = ERROR, c.fault
        elif stale:
            level, message = ERROR, 'stale or absent sensor data: ' + ', '.join(stale)
            notes = [f'{s} (last sample rejected: {loop.rejected[s]})'
                     for s in stale if s in loop.rejected]
            if notes:
                message += '; ' + '; '.join(notes)
        elif loop.target_refusal:
            level, message = ERROR, loop.target_refusal
        elif not sup.armed:
            level, message = WARN, 'disarmed (u = 0)'
        elif c is not None and not c.active:
            level, message = WARN, c.reason
        elif self._no_subscriber:
            level, message = WARN, 'controlling, but valve_command has no subscriber'
        else:
            level, message = OK, 'controlling'
        counts = loop.counts
        ticks = max(counts['cycles'], 1)
        values = {'armed': sup.armed, 'active': c is not None and c.active,
                  'algorithm': loop.settings.algorithm,
                  'loop_rate_hz': self.loop_rate, 'u': 0.0 if c is None else c.u,
                  'saturation_fraction': counts['saturated'] / ticks,
                  'stabilizer_limited_fraction': counts['limited'] / ticks,
                  'stabilizer_branch': loop.algorithm.state.branch,
                  'dropped_messages': counts['dropped_messages'],
                  'refused_targets': counts['refused_targets'],
                  'target_force': math.nan if loop.f_d is None else loop.f_d,
                  'implausible_samples': counts['implausible_samples'],
                  'wrong_joint_messages': counts['wrong_joint_messages'],
                  'cycle_faults': counts['faults'], 'cycles': counts['cycles'],
                  'valve_command_subscribers': self._subscribers}
        for stream, age in sup.ages(now).items():
            values[f'{stream}_age_s'] = age
        self.pub_diag.publish(diagnostic_array(self, DIAGNOSTIC_NAME, level, message, values))


def _same(a, b):
    # Parameter values compare equal, NaN ("not set") included.
    return a == b or (isinstance(a, float) and isinstance(b, float) and a != a and b != b)


def _load_profile(path, period):
    try:
        from hydro_force_control.sim.scenario import Scenario
        scenario = Scenario.from_yaml(path)
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ConfigError(f'target_scenario {path!r}: {e}') from None
    # The offline loop starts at the first sample k T >= start_time; so does the node.
    start_k = math.ceil(scenario.start_time / period - 1e-9)
    return scenario.target, start_k * period


def main(args=None):
    """Run the controller node (``ros2 run hydro_force_control controller``)."""
    return run(ControllerNode, args, 'controller')


if __name__ == '__main__':
    raise SystemExit(main())
