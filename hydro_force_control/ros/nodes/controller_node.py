"""
Force controller node: a thin rclpy adapter over :class:`ForceController` and the supervisor.

Subscribes ``target_force`` (std_msgs/Float64, N), ``head_pressure`` and ``rod_pressure``
(sensor_msgs/FluidPressure, absolute Pa) and ``joint_states`` (sensor_msgs/JointState, first
joint: position m, velocity m/s; differenced from the position when no velocity is given).
Publishes ``valve_command`` (std_msgs/Float64, u in [-1, 1]) every ``period`` on the node clock
and ``~/state`` (std_msgs/Float64MultiArray, ``parameters.STATE_FIELDS``) every cycle. Fails
closed (u = 0.0, ERROR on ``/diagnostics``) when sensor data is stale or absent; ``~/enable``
(std_srvs/SetBool) arms and disarms. In ``lockstep`` the cycle runs once per complete sensor set
stamped by the plant instead of on the timer, so that a run reproduces ``simulate()``.
"""

from array import array
import math
from typing import NamedTuple

from diagnostic_msgs.msg import DiagnosticArray
from hydro_force_control.controller import ControllerParams, ForceController
from hydro_force_control.hydraulics import ActuatorParams, QuasiStaticModel
from hydro_force_control.ros.nodes.common import (ConfigError, diagnostic_array,
                                              drop_event_handlers, ERROR, finite, OK,
                                              ParameterGlue, qos, QosWatch, run, seconds,
                                              stamp_nanoseconds, WARN)
from hydro_force_control.ros.parameters import (BRANCH_CODES, controller_specs, CONTROLLER_WIRING,
                                            dataclass_from_values, STATE_FIELDS)
from hydro_force_control.sensing import (absolute_to_gauge, force_from_pressures,
                                         VelocityEstimator)
from hydro_force_control.supervisor import clamp, Supervisor, Throttle
from rclpy.node import Node
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension
from std_srvs.srv import SetBool

DIAGNOSTIC_NAME = 'hydro_force_control: controller'
_WIRING = tuple(s.name for s in CONTROLLER_WIRING)


class ControllerConfig(NamedTuple):
    """Everything the controller node's parameters configure."""

    controller: ControllerParams
    actuator: ActuatorParams
    wiring: dict


def build_config(values):
    """Return the :class:`ControllerConfig` of ``{parameter: value}``; ValueError if invalid."""
    return ControllerConfig(
        controller=dataclass_from_values(ControllerParams(), values),
        actuator=dataclass_from_values(ActuatorParams(), values, 'actuator.'),
        wiring={k: values[k] for k in _WIRING})


class ControllerNode(Node):
    """The proxy-based force controller (eqs. 13/36) with fail-closed supervision."""

    def __init__(self, **kwargs):
        super().__init__('controller', **kwargs)
        self.glue = ParameterGlue(self, controller_specs(), build_config)
        cfg = self.glue.config
        w = cfg.wiring
        self.lockstep = w['lockstep']
        self.actuator = cfg.actuator
        self.model = QuasiStaticModel(cfg.actuator)
        self.controller = ForceController(cfg.controller, self.model)
        self.velocity = VelocityEstimator(cfg.controller.period)
        self.profile = None
        start_time = -math.inf
        if w['target_scenario']:
            self.profile, start_time = _load_profile(w['target_scenario'])
        self.supervisor = Supervisor(w['sensor_timeout'], armed=w['start_armed'],
                                     start_time=start_time)
        self.throttle = Throttle(w['warn_throttle'])

        self._p_head = self._p_rod = math.nan
        self._position = math.nan
        self._v = 0.0
        self._f_d = 0.0
        self._stamps = {}
        self._last_step_ns = -1
        self._ticks = 0
        self._saturated = 0
        self._limited = 0
        self._dropped = 0
        self._clamped = 0
        self._last_diag = None
        self._window_start = None
        self._window_ticks = 0
        self.loop_rate = 0.0
        self.last_u = 0.0
        self.last_decision = None

        sensor_qos = qos('sensor_lockstep' if self.lockstep else 'sensor')
        self.pub_u = self.create_publisher(Float64, 'valve_command', qos('command'))
        self.pub_state = self.create_publisher(Float64MultiArray, '~/state', qos('state'))
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(Float64, 'target_force', self._on_target, qos('target'))
        self.create_subscription(FluidPressure, 'head_pressure',
                                 lambda m: self._on_pressure('head_pressure', m), sensor_qos)
        self.create_subscription(FluidPressure, 'rod_pressure',
                                 lambda m: self._on_pressure('rod_pressure', m), sensor_qos)
        self.create_subscription(JointState, 'joint_states', self._on_joint, sensor_qos)
        self.create_service(SetBool, '~/enable', self._on_enable)
        # Built once and mutated each cycle (publish serializes at once, so reuse is safe).
        self._u_msg = Float64()
        self._state_msg = Float64MultiArray()
        self._state_msg.layout.dim = [MultiArrayDimension(
            label=','.join(STATE_FIELDS), size=len(STATE_FIELDS), stride=len(STATE_FIELDS))]
        self._state_data = array('d', bytes(8 * len(STATE_FIELDS)))
        self.timer = None
        if not self.lockstep:
            self.timer = self.create_timer(cfg.controller.period, self._tick)
        self.create_timer(w['diagnostics_period'], self._on_diagnostics_timer)
        drop_event_handlers(self)
        self.qos_watch = QosWatch(self)

    # ------------------------------------------------------------------ inputs
    def _now(self):
        return seconds(self.get_clock().now())

    def _warn(self, key, text):
        if self.throttle.ready(key, self._now()):
            self.get_logger().warning(text)

    def _on_target(self, msg):
        f_d = msg.data
        if not finite(f_d):
            self._dropped += 1
            self._warn('target', f'dropped non-finite target_force {f_d!r}')
            return
        f_d, clamped = clamp(f_d, self.model.force_limits())
        if clamped:
            self._clamped += 1
            self._warn('clamp', f'target_force {msg.data!r} N outside force_limits() '
                       f'{self.model.force_limits()}; clamped to {f_d!r} N')
        self._f_d = f_d

    def _on_pressure(self, stream, msg):
        p = msg.fluid_pressure
        if not finite(p):
            self._dropped += 1
            self._warn(stream, f'dropped non-finite {stream} {p!r}')
            return
        gauge = absolute_to_gauge(p)
        if stream == 'head_pressure':
            self._p_head = gauge
        else:
            self._p_rod = gauge
        self._received(stream, msg.header.stamp)

    def _on_joint(self, msg):
        if not msg.position or not finite(msg.position[0]):
            self._dropped += 1
            self._warn('joint_states', 'dropped joint_states without a finite position')
            return
        given = len(msg.velocity) > 0
        if given and not finite(msg.velocity[0]):
            self._dropped += 1
            self._warn('joint_states', f'dropped non-finite joint_states velocity '
                       f'{msg.velocity[0]!r}')
            return
        position = msg.position[0]
        if not self.lockstep and self.supervisor.is_stale('joint_states', self._now()):
            # Differencing across a gap would invent a velocity: start over.
            self.velocity.reset()
        if self.lockstep:
            # One sample per period in lockstep: the same backward difference as simulate().
            v_est = self.velocity.update(position, None)
        else:
            stamp_ns = stamp_nanoseconds(msg.header.stamp)
            t = stamp_ns * 1e-9 if stamp_ns > 0 else self._now()
            v_est = self.velocity.update(position, t)
        self._position = position
        self._v = msg.velocity[0] if given else v_est
        self._received('joint_states', msg.header.stamp)

    def _received(self, stream, stamp):
        if self.lockstep:
            ns = stamp_nanoseconds(stamp)
            self._stamps[stream] = ns
            self.supervisor.received(stream, ns * 1e-9)
            self._try_lockstep_step()
        else:
            self.supervisor.received(stream, self._now())

    def _try_lockstep_step(self):
        # Runs once per complete set: all streams carry the same, new stamp.
        stamps = self._stamps
        ns = None
        for s in self.supervisor.streams:
            got = stamps.get(s)
            if got is None or (ns is not None and got != ns):
                return
            ns = got
        if ns is None or ns <= self._last_step_ns:
            return
        self._last_step_ns = ns
        # t_k = k T exactly as simulate() computes it (the stamp carries it to the nanosecond).
        period = self.controller.params.period
        t = round(ns * 1e-9 / period) * period
        self._cycle(t)

    def _on_enable(self, request, response):
        was = self.supervisor.armed
        self.supervisor.arm(request.data)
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
        if cfg.actuator != self.actuator:
            self.actuator = cfg.actuator
            self.model = QuasiStaticModel(cfg.actuator)
            self.controller.model = self.model
        old_period = self.controller.params.period
        if cfg.controller != self.controller.params:
            self.controller.set_params(cfg.controller)
        self.supervisor.set_timeout(cfg.wiring['sensor_timeout'])
        self.throttle.interval = cfg.wiring['warn_throttle']
        if cfg.controller.period != old_period:
            self.velocity.period = cfg.controller.period
            if self.timer is not None:
                self.destroy_timer(self.timer)
                self.timer = self.create_timer(cfg.controller.period, self._tick)
        self.get_logger().info('parameters applied at a cycle boundary')

    def _cycle(self, now):
        self._apply_pending()
        decision = self.supervisor.decide(now)
        f = force_from_pressures(self._p_head, self._p_rod, self.actuator)
        f_d = self._f_d
        if self.profile is not None:
            f_d = clamp(self.profile(now), self.model.force_limits())[0]
        u = 0.0
        if decision.active:
            if decision.reset:
                self.controller.reset()
            try:
                u = self.controller.step(f, f_d, self._v)
            except ValueError as e:
                self._warn('step', f'control step skipped: {e}')
                u = 0.0
        elif decision.reason != getattr(self.last_decision, 'reason', None):
            self.get_logger().warning(f'valve closed (u = 0): {decision.reason}')
        self._u_msg.data = float(u)
        self.pub_u.publish(self._u_msg)
        self.last_u = u
        self._count(now, decision, u)
        self._publish_state(now, f, f_d, u, decision)
        changed = self.last_decision is None or decision.reason != self.last_decision.reason
        self.last_decision = decision
        if changed:
            self._publish_diagnostics()

    def _count(self, now, decision, u):
        self._ticks += 1
        if decision.active:
            self._saturated += abs(u) >= 1.0
            self._limited += self.controller.state.limited != 0
        if self._window_start is None:
            self._window_start = now
        self._window_ticks += 1

    def _publish_state(self, now, f, f_d, u, decision):
        s = self.controller.state
        active = decision.active
        d = self._state_data
        for i, x in enumerate((now, f_d, f, u, self._v,
                               s.v_x_raw if active else 0.0, s.v_x if active else 0.0, s.V_RE,
                               s.V_D, BRANCH_CODES.get(s.branch, 0.0), s.bound_min, s.bound_max,
                               s.limited, 1.0 if active else 0.0,
                               1.0 if self.supervisor.armed else 0.0)):
            d[i] = x
        self._state_msg.data = d
        self.pub_state.publish(self._state_msg)

    # ------------------------------------------------------------------ health
    def _on_diagnostics_timer(self):
        self.qos_watch.check()
        self._publish_diagnostics()

    def _publish_diagnostics(self):
        now = self._now()
        if self._window_start is not None and now > self._window_start:
            self.loop_rate = (self._window_ticks - 1) / (now - self._window_start) \
                if self._window_ticks > 1 else 0.0
            self._window_start, self._window_ticks = now, 0
        decision = self.last_decision
        stale = self.supervisor.stale(now) if not self.lockstep else (
            decision.stale if decision else ())
        if stale:
            level, message = ERROR, 'stale or absent sensor data: ' + ', '.join(stale)
        elif not self.supervisor.armed:
            level, message = WARN, 'disarmed (u = 0)'
        elif decision is not None and not decision.active:
            level, message = WARN, decision.reason
        else:
            level, message = OK, 'controlling'
        ages = self.supervisor.ages(now)
        ticks = max(self._ticks, 1)
        values = {'armed': self.supervisor.armed, 'active': self.supervisor.active,
                  'loop_rate_hz': self.loop_rate, 'u': self.last_u,
                  'saturation_fraction': self._saturated / ticks,
                  'stabilizer_limited_fraction': self._limited / ticks,
                  'stabilizer_branch': self.controller.state.branch,
                  'dropped_messages': self._dropped, 'clamped_targets': self._clamped,
                  'cycles': self._ticks}
        for stream, age in ages.items():
            values[f'{stream}_age_s'] = age
        self.pub_diag.publish(diagnostic_array(self, DIAGNOSTIC_NAME, level, message, values))


def _load_profile(path):
    try:
        from hydro_force_control.sim.simulation import Scenario
        scenario = Scenario.from_yaml(path)
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ConfigError(f'target_scenario {path!r}: {e}') from None
    return scenario.target, scenario.start_time


def main(args=None):
    """Run the controller node (``ros2 run hydro_force_control controller``)."""
    return run(ControllerNode, args, 'controller')


if __name__ == '__main__':
    raise SystemExit(main())
