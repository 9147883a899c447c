"""
Plant node: the simulated hydraulic actuator (:class:`HydraulicPlant`) behind ROS topics.

Subscribes ``valve_command_delayed`` (std_msgs/Float64, applied as a zero-order hold until the
next one). Publishes ``head_pressure`` and ``rod_pressure`` (sensor_msgs/FluidPressure, ABSOLUTE
Pa: the plant's gauge pressure + 101325 Pa, as the message defines), ``joint_states``
(sensor_msgs/JointState, joint ``cylinder``: encoder position only, so the controller
differences it as ``simulate()`` does) at ``sensor_rate``, and ``~/truth``
(std_msgs/Float64MultiArray, ``parameters.TRUTH_FIELDS``: forces, motion, spool, relief).

Lockstep (``lockstep: true``): the plant owns ``/clock``. Step k publishes ``/clock`` = t_k = k T,
then the sensors stamped t_k; it advances T only when the k-th command has arrived on
``valve_command_delayed`` (the relay forwards exactly one command per controller cycle, so
counting messages identifies the step: Float64 has no stamp), or after ``lockstep_timeout``
with the held command (counted and reported). This is the order of ``simulate()``.

Command watchdog (real time), what a rig's valve amplifier does (docs/safety.md): when no valid
command has arrived on ``valve_command_delayed`` for ``command_timeout`` (node clock), the
applied command becomes 0 (spool closes) from that instant (the tick integrating past it splits
its interval there), ``/diagnostics`` is ERROR naming the topic, one log line; the next command
is applied again (one log line). Before the first command u = 0. In lockstep the watchdog is
off: sim time only advances per step, and ``lockstep_timeout`` governs a missing command.
"""

from array import array
import time

from hydro_force_control.ros.interfaces import (DELAYED_COMMAND_TOPIC, service, TRUTH_FIELDS,
                                                TRUTH_TOPIC)
from hydro_force_control.ros.nodes.errors import ConfigError
from hydro_force_control.ros.nodes.messages import (diagnostic_array, ERROR, finite, OK, seconds,
                                                    WARN)
from hydro_force_control.ros.nodes.params import ParameterGlue
from hydro_force_control.ros.nodes.process import run
from hydro_force_control.ros.nodes.qos_watch import drop_event_handlers, QosWatch
from hydro_force_control.ros.nodes.topics import publisher, subscription
from hydro_force_control.ros.parameters import (dataclass_from_values, plant_physical_specs,
                                                plant_selected_specs, plant_selector_specs,
                                                PlantNodeSettings)
from hydro_force_control.sensing import gauge_to_absolute
from hydro_force_control.sim.plant import HydraulicPlant, PlantParams
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from std_srvs.srv import Trigger

DIAGNOSTIC_NAME = 'hydro_force_control: plant'
JOINT_NAME = 'cylinder'
# Longest interval integrated in one real-time tick: after a stall the plant does not jump.
MAX_REAL_TIME_STEP = 0.1


def _select(values):
    try:
        return PlantParams.preset(values['preset'], environment=values['environment'])
    except (ValueError, TypeError) as e:
        raise ValueError(str(e)) from None


class PlantNode(Node):
    """Run the plant in real time on the node clock, or in lockstep as the clock source."""

    def __init__(self, **kwargs):
        super().__init__('plant', **kwargs)
        sel = ParameterGlue(self, plant_selector_specs(), _select)
        preset = sel.config
        # Physical parameters are fixed for a run (a running integration cannot change its
        # model consistently); the node settings keep their own read-only flags.
        physical = {s.name for s in plant_physical_specs()}
        rows = [s._replace(read_only=True) if s.name in physical else s
                for s in plant_selected_specs(sel.values['preset'], sel.values['environment'])]
        self.glue = ParameterGlue(self, rows,
                                  lambda v: (dataclass_from_values(preset, v),
                                             dataclass_from_values(PlantNodeSettings(), v)))
        self.params, self.settings = self.glue.config
        w = self.settings
        self.plant = HydraulicPlant(self.params)
        self.lockstep = w.lockstep
        self.period = w.lockstep_period
        self.u = 0.0
        self.commands = 0
        self.invalid_commands = 0
        self.k = 0
        self.timeouts = 0
        self.finished = False
        self._started = False
        self._matched_at = None
        self._deadline = None
        self._wall_start = None
        self._last_tick = None
        self.command_timeout = w.command_timeout
        self._last_command = None      # node time of the last valid command (real time)
        self._tripped = False          # the command watchdog has closed the valve
        self.watchdog_trips = 0
        self.max_command_gap = 0.0

        # Endpoints from the interface table (ros/interfaces.py).
        self.pub_head = publisher(self, '/head_pressure')
        self.pub_rod = publisher(self, '/rod_pressure')
        self.pub_joint = publisher(self, '/joint_states')
        self.pub_truth = publisher(self, TRUTH_TOPIC)
        self.pub_diag = publisher(self, '/diagnostics')
        self.sub_cmd = subscription(self, DELAYED_COMMAND_TOPIC, self._on_command)
        self.command_topic = self.sub_cmd.topic_name
        # Messages built once and mutated per step (publish serializes at once).
        self._truth_msg = Float64MultiArray()
        self._truth_msg.layout.dim = [MultiArrayDimension(
            label=','.join(TRUTH_FIELDS), size=len(TRUTH_FIELDS), stride=len(TRUTH_FIELDS))]
        self._truth_data = array('d', bytes(8 * len(TRUTH_FIELDS)))
        self._head_msg = FluidPressure()
        self._rod_msg = FluidPressure()
        self._joint_msg = JointState(name=[JOINT_NAME], position=[0.0])
        self._clock_msg = Clock()
        if self.lockstep:
            if self.get_parameter('use_sim_time').value:
                raise ConfigError('the lockstep plant is the /clock source: use_sim_time must '
                                  'be false for it')
            self.pub_clock = publisher(self, '/clock')
            self._start_requested = w.lockstep_autostart
            self.create_service(Trigger, service('/plant/start').name, self._on_start)
            # Polls for the peers and the step timeout only: coarse enough not to wake the
            # stepping process often, fine enough for the timeout (>= 10 polls per timeout).
            self.create_timer(min(0.05, w.lockstep_timeout / 10.0), self._lockstep_watchdog)
        else:
            self.create_timer(1.0 / w.sensor_rate, self._tick)
        self.create_timer(w.diagnostics_period, self._on_diagnostics_timer)
        drop_event_handlers(self)
        self.qos_watch = QosWatch(self)
        self.get_logger().info(
            f'started: preset {sel.values["preset"]}, environment {self.params.environment}, '
            + (f'lockstep (step {w.lockstep_period:g} s, lockstep_timeout '
               f'{w.lockstep_timeout:g} s)' if self.lockstep else
               f'real time at {w.sensor_rate:g} Hz, command_timeout {w.command_timeout:g} s'))

    # ------------------------------------------------------------------ command input
    def _on_command(self, msg, info):
        if not finite(msg.data):
            self.invalid_commands += 1
            self.get_logger().warning(f'dropped non-finite valve command {msg.data!r}',
                                      throttle_duration_sec=1.0)
            return
        self.u = msg.data
        self.commands += 1
        if not self.lockstep:
            now = seconds(self.get_clock().now())
            if not self.get_clock().ros_time_is_active:
                # Arrival, not processing, restarts the watch (the DDS reception time is on
                # the system clock, as the node clock is here): like an amplifier's watchdog,
                # it does not count the time the command waited for this executor.
                stamp = (info.get('received_timestamp') or 0) * 1e-9
                if 0.0 < stamp <= now:
                    now = stamp
            if self._last_command is not None:
                # The longest silence seen: what command_timeout has to stay clear of.
                self.max_command_gap = max(self.max_command_gap, now - self._last_command)
            if self._tripped:
                self._tripped = False
                self.get_logger().info(
                    f'valve commands on {self.command_topic} resumed after '
                    f'{now - self._last_command:.2f} s: applying them (watchdog cleared)')
                self._last_command = now
                self._publish_diagnostics()
                return
            self._last_command = now
            return
        if self._started and not self.finished and self.commands >= self.k + 1:
            self._advance_lockstep()

    # ------------------------------------------------------------------ real time
    def _tick(self):
        now = seconds(self.get_clock().now())
        if self._last_tick is None:
            self._last_tick = now
            self._publish_sensors(self.get_clock().now().to_msg())
            return
        dt = now - self._last_tick
        if dt <= 0.0:   # sim time standing still (or restarted): nothing to integrate
            if dt < 0.0:
                self._last_tick = now
            return
        self._last_tick = now
        step = min(dt, MAX_REAL_TIME_STEP)
        hold = step        # how much of the step the held command still applies for
        if self._last_command is not None and not self._tripped:
            if now < self._last_command:        # time went backwards: restart the watch
                self._last_command = now
            deadline = self._last_command + self.command_timeout
            if now > deadline:
                hold = min(step, max(0.0, deadline - (now - step)))
        self.plant.advance(self.u, hold)
        if hold < step:
            self._trip(now)
            self.plant.advance(self.u, step - hold)
        self._publish_sensors(self.get_clock().now().to_msg())

    def _watchdog_message(self, now):
        return (f'no valve command on {self.command_topic} for {now - self._last_command:.2f} s:'
                ' valve closed (u = 0)')

    def _trip(self, now):
        self._tripped = True
        self.watchdog_trips += 1
        self.u = 0.0
        self.get_logger().error(self._watchdog_message(now))
        self._publish_diagnostics()

    # ------------------------------------------------------------------ lockstep
    def _peers_ready(self):
        return (self.pub_head.get_subscription_count() > 0
                and self.pub_rod.get_subscription_count() > 0
                and self.pub_joint.get_subscription_count() > 0
                and self.sub_cmd.get_publisher_count() > 0)

    def _on_start(self, request, response):
        self._start_requested = True
        response.success = True
        response.message = 'started' if self._started else 'starting when the peers match'
        return response

    def _lockstep_watchdog(self):
        wall = time.monotonic()
        if not self._started:
            if not self._start_requested or not self._peers_ready():
                self._matched_at = None
                return
            if self._matched_at is None:
                self._matched_at = wall
            if wall - self._matched_at >= self.settings.lockstep_start_delay:
                self._started = True
                self._wall_start = wall
                self.get_logger().info('lockstep: peers matched, stepping')
                self._publish_step()
            return
        if self.finished or self._deadline is None or wall < self._deadline:
            return
        self.timeouts += 1
        self.get_logger().warning(
            f'lockstep: no command for step {self.k} within {self.settings.lockstep_timeout} '
            's; advancing with the held command', throttle_duration_sec=1.0)
        # Count the missing command as received so that later ones map to later steps.
        self.commands = max(self.commands, self.k + 1)
        self._advance_lockstep()

    def _advance_lockstep(self):
        self.plant.advance(self.u, self.period)
        self.k += 1
        duration = self.settings.lockstep_duration
        if duration > 0.0 and self.k >= round(duration / self.period):
            self.finished = True
            self._deadline = None
            self._publish_clock(self.k * self.period)
            self._publish_truth()     # the state after the last step (its command's effect)
            self.get_logger().info(f'lockstep: finished {self.k} steps')
            self._publish_diagnostics()
            return
        self._publish_step()

    def _publish_clock(self, t):
        ns = round(t * 1e9)
        msg = self._clock_msg
        msg.clock.sec, msg.clock.nanosec = divmod(ns, 1_000_000_000)
        self.pub_clock.publish(msg)
        return msg.clock

    def _apply_pending(self):
        # lockstep_timeout is the one writable row (the rest is fixed for a run): a change
        # applies from the next step's deadline on.
        cfg = self.glue.take_pending()
        if cfg is None:
            return
        old, self.settings = self.settings, cfg[1]
        if self.settings.lockstep_timeout != old.lockstep_timeout:
            self.get_logger().info(
                f'parameters applied at step {self.k}: lockstep_timeout = '
                f'{self.settings.lockstep_timeout:g} s (was {old.lockstep_timeout:g} s)')

    def _publish_step(self):
        self._apply_pending()
        stamp = self._publish_clock(self.k * self.period)
        self._publish_sensors(stamp)
        self._deadline = time.monotonic() + self.settings.lockstep_timeout

    # ------------------------------------------------------------------ outputs
    def _publish_sensors(self, stamp):
        m = self.plant.measure()
        sec, nanosec = stamp.sec, stamp.nanosec
        for pub, msg, p in ((self.pub_head, self._head_msg, m.head_pressure),
                            (self.pub_rod, self._rod_msg, m.rod_pressure)):
            msg.fluid_pressure = gauge_to_absolute(p)
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
            pub.publish(msg)
        j = self._joint_msg
        j.position[0] = m.position
        j.header.stamp.sec, j.header.stamp.nanosec = sec, nanosec
        self.pub_joint.publish(j)
        self._publish_truth()

    def _publish_truth(self):
        tr = self.plant.truth()
        values = (tr.t, tr.hydraulic_force, tr.contact_force, tr.position, tr.velocity,
                  float(tr.in_contact), tr.spool, tr.pump_pressure, tr.head_pressure,
                  tr.rod_pressure, float(tr.at_relief), self.u)
        d = self._truth_data
        for i, x in enumerate(values):
            d[i] = x
        self._truth_msg.data = d
        self.pub_truth.publish(self._truth_msg)

    def real_time_factor(self):
        """Return sim time / wall time of the lockstep run so far (0 before it starts)."""
        if not self._wall_start:
            return 0.0
        wall = time.monotonic() - self._wall_start
        return self.k * self.period / wall if wall > 0 else 0.0

    def _on_diagnostics_timer(self):
        self.qos_watch.check()
        self._publish_diagnostics()

    def _publish_diagnostics(self):
        level, message = OK, 'simulating'
        if self.timeouts:
            level, message = WARN, f'lockstep: {self.timeouts} step(s) advanced on timeout'
        now = seconds(self.get_clock().now())
        if self.lockstep:
            watchdog = 'off (lockstep: lockstep_timeout governs)'
        elif self._last_command is None:
            watchdog = 'waiting for the first command (u = 0)'
        else:
            watchdog = 'tripped: valve closed' if self._tripped else 'ok'
        if self._tripped:
            level, message = ERROR, self._watchdog_message(now)
        tr = self.plant.truth()
        values = {'mode': 'lockstep' if self.lockstep else 'real time',
                  'sim_time_s': self.plant.time, 'u_applied': self.u,
                  'commands_received': self.commands, 'lockstep_steps': self.k,
                  'lockstep_timeouts': self.timeouts, 'lockstep_finished': self.finished,
                  'real_time_factor': self.real_time_factor(),
                  'command_watchdog': watchdog, 'command_timeout_s': self.command_timeout,
                  'command_age_s': (now - self._last_command if self._last_command is not None
                                    else float('nan')),
                  'watchdog_trips': self.watchdog_trips,
                  'max_command_gap_s': self.max_command_gap,
                  'contact_force_n': tr.contact_force, 'at_relief': tr.at_relief,
                  'preset': self.get_parameter('preset').value,
                  'environment': self.params.environment}
        self.pub_diag.publish(diagnostic_array(self, DIAGNOSTIC_NAME, level, message, values))


def main(args=None):
    """Run the plant node (``ros2 run hydro_force_control plant``)."""
    return run(PlantNode, args, 'plant')


if __name__ == '__main__':
    raise SystemExit(main())
