"""Controller node in one process over real DDS: parameters, fail-closed safety, arming."""

from dataclasses import fields
import math
import subprocess
import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from hydro_force_control.control_loop import STATE_FIELDS
from hydro_force_control.controller import ControllerParams
from hydro_force_control.hydraulics import ActuatorParams
from hydro_force_control.ros.nodes.controller_node import ControllerNode
from hydro_force_control.ros.nodes.topics import qos
from hydro_force_control.sensing import ATMOSPHERIC_PRESSURE
import pytest
from rcl_interfaces.msg import Log
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import SetBool

pytestmark = pytest.mark.ros
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


class Rig:
    """A controller node plus a test node that feeds sensors and records outputs."""

    def __init__(self, ros, overrides=()):
        self.ros = ros
        self.node = ros.add(ControllerNode(context=ros.context, parameter_overrides=[
            Parameter(k, value=v) for k, v in dict(overrides).items()]))
        self.io = ros.node('controller_test_io')
        io = self.io
        self.pub_h = io.create_publisher(FluidPressure, 'head_pressure', RELIABLE)
        self.pub_r = io.create_publisher(FluidPressure, 'rod_pressure', RELIABLE)
        self.pub_j = io.create_publisher(JointState, 'joint_states', RELIABLE)
        # The interface table's QoS (transient local): the controller asks for it.
        self.pub_target = io.create_publisher(Float64, 'target_force', qos('target'))
        self.commands = []
        self.states = []
        self.diagnostics = []
        io.create_subscription(Float64, 'valve_command', lambda m: self.commands.append(m.data),
                               RELIABLE)
        io.create_subscription(Float64MultiArray, 'controller/state',
                               lambda m: self.states.append(dict(zip(STATE_FIELDS, m.data))),
                               RELIABLE)
        io.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)
        self.enable = io.create_client(SetBool, 'controller/enable')
        self.feeding = True
        self.p_head, self.p_rod, self.position = 3e5, 3e5 * 8.04e-4 / 5.5e-4, 0.1
        io.create_timer(0.01, self._feed)

    def _on_diag(self, msg):
        for s in msg.status:
            if s.name == 'hydro_force_control: controller':
                self.diagnostics.append(s)

    def _feed(self):
        if not self.feeding:
            return
        stamp = self.io.get_clock().now().to_msg()
        for pub, p in ((self.pub_h, self.p_head), (self.pub_r, self.p_rod)):
            msg = FluidPressure(fluid_pressure=p + ATMOSPHERIC_PRESSURE)
            msg.header.stamp = stamp
            pub.publish(msg)
        j = JointState(name=['cylinder'], position=[self.position])
        j.header.stamp = stamp
        self.pub_j.publish(j)

    def wait_matched(self):
        assert self.ros.spin_until(lambda: self.pub_target.get_subscription_count() > 0
                                   and self.enable.service_is_ready(), 5.0)

    def target(self, value):
        self.pub_target.publish(Float64(data=value))

    def latest_level(self):
        return self.diagnostics[-1].level if self.diagnostics else None


def test_every_controller_and_actuator_field_is_a_declared_parameter_with_range(ros):
    node = ros.add(ControllerNode(context=ros.context))
    names = [f.name for f in fields(ControllerParams)] + [
        'actuator.' + f.name for f in fields(ActuatorParams)]
    for name in names + ['sensor_timeout', 'start_armed']:
        assert node.has_parameter(name), name
        d = node.describe_parameter(name)
        assert d.description, name
    d = node.describe_parameter('actuator.A_h')
    assert d.floating_point_range[0].from_value == 0.0 and '[m^2]' in d.description
    assert node.describe_parameter('proxy_mass').additional_constraints == '> 0'
    assert node.get_parameter('period').value == ControllerParams().period
    assert node.get_parameter('sensor_timeout').value == 0.1


def test_runtime_changes_are_validated_with_a_reason_and_applied_at_a_cycle(ros):
    node = ros.add(ControllerNode(context=ros.context))
    bad = node.set_parameters([Parameter('velocity_creep_min', value=1e-3)])[0]
    assert not bad.successful and 'v_N < v_n < 0 < v_p < v_P' in bad.reason
    assert not node.set_parameters([Parameter('proxy_mass', value=-1.0)])[0].successful
    assert not node.set_parameters([Parameter('proxy_mass', value=0.0)])[0].successful
    assert not node.set_parameters([Parameter('proxy_mass', value=5)])[0].successful   # int
    assert not node.set_parameters([Parameter('actuator.u_b', value=1.5)])[0].successful
    assert not node.set_parameters([Parameter('proxy_mass', value=math.nan)])[0].successful
    assert not node.set_parameters([Parameter('lockstep', value=True)])[0].successful  # read-only
    assert node.loop.algorithm.params == ControllerParams()
    controller = node.loop.algorithm
    ok = node.set_parameters([Parameter('estimated_deadtime', value=0.5),
                              Parameter('actuator.A_h', value=9e-4)])[0]
    assert ok.successful, ok.reason
    assert node.loop.algorithm.params.estimated_deadtime == 0.3     # not before the cycle
    ros.spin_for(0.05)
    assert node.loop.algorithm is controller     # same object: proxy and energy history kept
    assert node.loop.algorithm.params.estimated_deadtime == 0.5
    assert node.loop.algorithm.params.window_length == 50
    assert node.loop.actuator.A_h == 9e-4 and node.loop.algorithm.model.params.A_h == 9e-4
    # use_sim_time belongs to rclpy: the callback must not refuse it.
    assert node.set_parameters([Parameter('use_sim_time', value=False)])[0].successful


def test_fails_closed_with_error_diagnostics_when_sensor_data_is_absent(ros):
    rig = Rig(ros)
    rig.feeding = False
    rig.wait_matched()
    rig.target(500.0)
    assert ros.spin_until(lambda: len(rig.commands) >= 10 and rig.diagnostics, 3.0)
    assert all(u == 0.0 for u in rig.commands)
    assert ros.spin_until(lambda: rig.latest_level() == DiagnosticStatus.ERROR, 1.0)
    assert 'head_pressure' in rig.diagnostics[-1].message


def test_controls_on_fresh_data_and_outputs_zero_within_timeout_when_data_stops(ros):
    rig = Rig(ros)
    rig.wait_matched()
    rig.target(700.0)
    assert ros.spin_until(lambda: len(rig.commands) > 20 and rig.commands[-1] > 0.0, 3.0)
    assert rig.latest_level() == DiagnosticStatus.OK
    rig.feeding = False
    n = len(rig.commands)
    ros.spin_for(0.1 + 0.01 + 0.05)     # sensor_timeout + one period + DDS margin
    assert rig.commands[-1] == 0.0
    assert ros.spin_until(lambda: rig.latest_level() == DiagnosticStatus.ERROR, 0.5)
    assert len(rig.commands) > n    # still publishing (u = 0) while failed closed
    rig.feeding = True
    assert ros.spin_until(lambda: rig.commands[-1] > 0.0, 2.0)
    assert ros.spin_until(lambda: rig.latest_level() == DiagnosticStatus.OK, 1.0)


def test_resumed_control_starts_from_a_reset_proxy(ros):
    rig = Rig(ros)
    rig.wait_matched()
    rig.target(700.0)
    assert ros.spin_until(lambda: len(rig.states) > 30, 3.0)
    rig.feeding = False
    ros.spin_until(lambda: rig.states and rig.states[-1]['active'] == 0.0, 2.0)
    mark = len(rig.states)
    rig.feeding = True
    assert ros.spin_until(lambda: any(s['active'] for s in rig.states[mark:]), 2.0)
    first = next(s for s in rig.states[mark:] if s['active'])
    # Eq. (13a) from v_x = 0: v_x = (f_d - f) T / (M_x + B_x T).
    p = ControllerParams()
    expected = (first['f_d'] - first['f']) * p.period / (p.proxy_mass + p.proxy_viscosity
                                                         * p.period)
    assert first['v_x_raw'] == pytest.approx(expected, rel=1e-12)


def test_non_finite_messages_are_dropped(ros):
    rig = Rig(ros)
    rig.p_head = math.nan
    rig.wait_matched()
    rig.target(math.inf)
    counts = rig.node.loop.counts
    assert ros.spin_until(lambda: counts['dropped_messages'] > 5 and len(rig.commands) > 5, 3.0)
    assert all(u == 0.0 for u in rig.commands)      # head pressure never valid: stale
    assert rig.node.loop.f_d is None                # no valid target: none held
    assert 'head_pressure' in rig.node.loop.supervisor.stale(rig.node._now())


class Rosout:
    """The log lines of the node ``name`` as they arrive on /rosout: (level, text)."""

    def __init__(self, io, name='controller'):
        self.lines = []
        io.create_subscription(Log, '/rosout', lambda m: self.lines.append((m.level, m.msg))
                               if m.name == name else None, 1000)

    def has(self, level, *needles):
        return any(lv == level and all(n in text for n in needles) for lv, text in self.lines)


def _destroy(ros, node):
    # A node process ending (kill -9 or a stop), in this process.
    ros.executor.remove_node(node)
    ros.nodes.remove(node)
    node.destroy_node()


def test_out_of_range_and_negative_targets_are_refused_and_the_last_valid_one_kept(ros):
    # Issue 20, 5: 1e9 N was clamped to 1608 N and followed; -1e9 N to -1100 N, silently.
    rig = Rig(ros, {'diagnostics_period': 0.2})
    log = Rosout(rig.io)
    rig.wait_matched()
    rig.target(700.0)
    assert ros.spin_until(lambda: rig.states and rig.states[-1]['active'] == 1.0
                          and rig.states[-1]['f_d'] == 700.0, 10.0)
    counts = rig.node.loop.counts
    for value, needles in ((1e9, ('1e+09 N outside the target range [0, 1500] N',)),
                           (-1e9, ('-1e+09 N outside', 'negative'))):
        before = counts['refused_targets']
        mark = len(rig.states)
        rig.target(value)
        assert ros.spin_until(lambda: counts['refused_targets'] > before, 10.0)
        assert ros.spin_until(lambda: any(
            d.level == DiagnosticStatus.ERROR and all(n in d.message for n in needles)
            and 'holding the last valid target 700 N' in d.message
            for d in rig.diagnostics), 10.0)
        assert ros.spin_until(lambda: log.has(40, *needles), 10.0), log.lines[-5:]   # ERROR
        assert ros.spin_until(lambda: len(rig.states) > mark + 20, 10.0)
        assert all(s['f_d'] == 700.0 and s['active'] == 1.0 for s in rig.states[mark:])
        rig.node.throttle.interval = 0.0     # the second refusal gets its own log line
    rig.target(800.0)      # a valid target clears the error
    assert ros.spin_until(lambda: rig.states[-1]['f_d'] == 800.0, 10.0)
    assert ros.spin_until(lambda: rig.latest_level() == DiagnosticStatus.OK, 10.0)
    values = {kv.key: kv.value for kv in rig.diagnostics[-1].values}
    assert values['refused_targets'] == '2' and values['target_force'] == '800'


def test_a_late_joining_controller_gets_a_target_published_once_before_it_started(ros):
    # The README recipe publishes the target once; the topic keeps it (transient local).
    io = ros.node('target_once')
    pub = io.create_publisher(Float64, 'target_force', qos('target'))
    pub.publish(Float64(data=650.0))
    ros.spin_for(0.2)
    rig = Rig(ros)
    assert ros.spin_until(lambda: rig.node.loop.f_d == 650.0, 20.0)
    assert ros.spin_until(lambda: rig.commands and rig.commands[-1] > 0.0
                          and rig.states and rig.states[-1]['f_d'] == 650.0, 20.0)


def test_a_restarted_controller_without_a_target_keeps_the_valve_closed_and_warns(ros):
    # Issue 20, 4: after kill -9 and a restart the old controller armed with f_d = 0 and drove
    # a 705 N contact to 10 N, reporting "controlling".
    rig = Rig(ros, {'diagnostics_period': 0.2})
    rig.wait_matched()
    rig.target(700.0)
    assert ros.spin_until(lambda: rig.commands and rig.commands[-1] > 0.0, 10.0)
    # The one who sent the target is gone, and so is the controller.
    rig.io.destroy_publisher(rig.pub_target)
    _destroy(ros, rig.node)
    ros.spin_for(0.3)                 # commands of the old controller still in flight
    rig.commands.clear()
    rig.states.clear()
    rig.diagnostics.clear()
    log = Rosout(rig.io)
    rig.node = ros.add(ControllerNode(context=ros.context, parameter_overrides=[
        Parameter('diagnostics_period', value=0.2)]))
    assert ros.spin_until(lambda: len(rig.states) > 150, 30.0)     # sensors fresh, armed
    assert all(u == 0.0 for u in rig.commands)
    assert rig.commands and all(s['active'] == 0.0 and math.isnan(s['f_d'])
                                for s in rig.states)
    assert ros.spin_until(lambda: any(d.level == DiagnosticStatus.WARN
                                      and 'waiting for target_force' in d.message
                                      for d in rig.diagnostics), 10.0)
    # Repeated (throttled, warn_throttle 1 s), not once per cycle.
    assert ros.spin_until(lambda: sum(lv == 30 and 'waiting for target_force' in t
                                      for lv, t in log.lines) >= 2, 20.0), log.lines[-5:]
    warns = sum(lv == 30 and 'waiting for target_force' in t for lv, t in log.lines)
    assert warns < rig.node.loop.counts['cycles'] / 10


def test_enable_service_disarms_to_zero_and_rearms(ros):
    rig = Rig(ros)
    rig.wait_matched()
    rig.target(700.0)
    assert ros.spin_until(lambda: rig.commands and rig.commands[-1] > 0.0, 3.0)
    future = rig.enable.call_async(SetBool.Request(data=False))
    assert ros.spin_until(future.done, 3.0) and future.result().success
    ros.spin_for(0.05)
    assert rig.commands[-1] == 0.0 and not rig.node.loop.supervisor.armed
    assert ros.spin_until(lambda: rig.latest_level() == DiagnosticStatus.WARN, 1.0)
    future = rig.enable.call_async(SetBool.Request(data=True))
    assert ros.spin_until(future.done, 3.0)
    assert ros.spin_until(lambda: rig.commands[-1] > 0.0, 2.0)


def test_start_armed_false_waits_for_enable(ros):
    rig = Rig(ros, {'start_armed': False})
    rig.wait_matched()
    rig.target(700.0)
    assert ros.spin_until(lambda: len(rig.commands) > 10, 3.0)
    assert all(u == 0.0 for u in rig.commands)


def _run_controller(*ros_args):
    return subprocess.run(
        [sys.executable, '-m', 'hydro_force_control.ros.nodes.controller_node', '--ros-args',
         *ros_args], capture_output=True, text=True, timeout=30)


@pytest.mark.parametrize('ros_args, needle', [
    (['-p', 'velocity_creep_min:=0.001'], 'v_N < v_n < 0 < v_p < v_P'),
    (['-p', 'proxy_mass:=5'], 'proxy_mass'),
    (['-p', 'proxy_mass:=0.0'], 'proxy_mass'),
    (['--params-file', '/nonexistent/controller.yaml'], 'params file'),
])
def test_invalid_startup_configuration_exits_nonzero_with_one_line(ros_args, needle):
    result = _run_controller(*ros_args)
    assert result.returncode != 0
    assert 'Traceback' not in result.stderr
    ours = [line for line in result.stderr.splitlines() if line.startswith('controller: error')]
    assert len(ours) == 1 and needle in ours[0], result.stderr


def test_malformed_params_file_exits_nonzero_without_traceback(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('controller: {ros__parameters: [1, 2\n')
    result = _run_controller('--params-file', str(bad))
    assert result.returncode != 0 and 'Traceback' not in result.stderr
    assert 'controller: error' in result.stderr


def test_qos_event_handlers_are_replaced_by_a_periodic_incompatibility_check(ros):
    from hydro_force_control.ros.nodes.qos_watch import QosWatch
    from rclpy.event_handler import EventHandler
    node = ros.add(ControllerNode(context=ros.context))
    assert not [w for w in node.waitables if isinstance(w, EventHandler)]
    io = ros.node('qos_test_io')
    best_effort = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
    io.create_publisher(Float64, 'target_force', best_effort)     # target_force is reliable
    io.create_publisher(FluidPressure, 'head_pressure', best_effort)   # sensors: best effort
    watch = QosWatch(node)
    assert ros.spin_until(lambda: (watch.check(), watch.incompatible)[1] == 1, 5.0)
    ros.spin_for(0.2)
    watch.check()
    assert watch.incompatible == 1      # reported once, and only the incompatible pair


# ---------------------------------------------------------------- fail-safe (fault campaign)
def test_joint_states_of_another_joint_are_dropped_and_the_valve_stays_closed(ros):
    rig = Rig(ros)
    rig.wait_matched()
    rig.target(700.0)
    assert ros.spin_until(lambda: rig.commands and rig.commands[-1] > 0.0, 3.0)
    feed = rig._feed

    def wrong_joint():
        # The fault campaign's ['boom_swing', 'cylinder']-order mistake, minus the cylinder.
        feed()
        j = JointState(name=['boom_swing', 'stick'], position=[0.5, 0.2])
        j.header.stamp = rig.io.get_clock().now().to_msg()
        rig.pub_j.publish(j)
    rig.position = math.nan          # the right joint disappears (dropped as non-finite)
    rig.io.create_timer(0.01, wrong_joint)
    counts = rig.node.loop.counts
    assert ros.spin_until(lambda: counts['wrong_joint_messages'] > 5, 3.0)
    assert ros.spin_until(lambda: rig.commands[-1] == 0.0, 2.0)
    assert ros.spin_until(lambda: any(d.level == DiagnosticStatus.ERROR and 'joint_states'
                                      in d.message for d in rig.diagnostics), 3.0)


def test_an_implausible_pressure_closes_the_valve_with_an_error_naming_it(ros):
    rig = Rig(ros, {'diagnostics_period': 0.2})
    rig.wait_matched()
    rig.target(700.0)
    assert ros.spin_until(lambda: rig.commands and rig.commands[-1] > 0.0, 3.0)
    rig.p_head = -ATMOSPHERIC_PRESSURE       # a broken wire: 0 Pa absolute
    assert ros.spin_until(lambda: rig.commands[-1] == 0.0, 2.0)
    assert ros.spin_until(lambda: any(
        d.level == DiagnosticStatus.ERROR and 'head_pressure' in d.message
        and '0 Pa below the plausible minimum' in d.message for d in rig.diagnostics), 3.0)
    assert rig.node.loop.counts['implausible_samples'] > 5
    values = {kv.key: kv.value for kv in rig.diagnostics[-1].values}
    assert int(values['implausible_samples']) > 5


def test_a_second_commander_on_valve_command_closes_the_valve_until_it_leaves(ros):
    rig = Rig(ros, {'diagnostics_period': 0.1})
    rig.wait_matched()
    rig.target(700.0)
    assert ros.spin_until(lambda: rig.commands and rig.commands[-1] > 0.0, 3.0)
    intruder = ros.node('second_controller')
    pub = intruder.create_publisher(Float64, 'valve_command', RELIABLE)
    assert ros.spin_until(lambda: rig.node.loop.supervisor.interlock, 5.0)
    assert 'another publisher on valve_command: /second_controller' in \
        rig.node.loop.supervisor.interlock
    ros.spin_for(0.05)               # a command published before the check is still in flight
    mark = len(rig.commands)
    ros.spin_for(0.2)
    assert rig.commands[mark:] and all(u == 0.0 for u in rig.commands[mark:])
    assert any(d.level == DiagnosticStatus.ERROR and 'second_controller' in d.message
               for d in rig.diagnostics)
    intruder.destroy_publisher(pub)
    assert ros.spin_until(lambda: not rig.node.loop.supervisor.interlock, 5.0)
    assert ros.spin_until(lambda: rig.commands[-1] > 0.0, 3.0)


def test_a_command_with_no_subscriber_is_reported(ros):
    rig = Rig(ros, {'diagnostics_period': 0.1})
    rig.wait_matched()
    rig.target(700.0)       # controlling (without a target it reports waiting for one)
    assert ros.spin_until(lambda: rig.diagnostics and not rig.node._no_subscriber, 3.0)
    # The test node is the only subscriber of valve_command: remove it.
    for sub in list(rig.io.subscriptions):
        if sub.topic_name == '/valve_command':
            rig.io.destroy_subscription(sub)
    assert ros.spin_until(lambda: rig.node._no_subscriber, 5.0)
    assert ros.spin_until(lambda: any('no subscriber' in d.message
                                      for d in rig.diagnostics), 3.0)


@pytest.mark.parametrize('overrides, match', [
    ({'algorithm': 'lqr'}, 'algorithm must be one of'),
    ({'smith.window': 0.2}, "smith.window is set but algorithm is 'paper'"),
    ({'algorithm': 'pi', 'pi.integral_gain': -1.0}, 'integral_gain must be >= 0'),
])
def test_algorithm_and_options_are_validated_at_start(ros, overrides, match):
    from hydro_force_control.ros.nodes.errors import ConfigError
    with pytest.raises(ConfigError, match=match):
        Rig(ros, overrides)


def test_a_baseline_runs_on_the_node_by_name(ros):
    rig = Rig(ros, {'algorithm': 'pi', 'pi.operating_force': 300.0})
    rig.wait_matched()
    rig.target(700.0)
    assert ros.spin_until(lambda: rig.commands and rig.commands[-1] > 0.0, 3.0)
    assert type(rig.node.loop.algorithm).__name__ == 'PIForceController'


def test_the_end_of_a_closed_valve_and_applied_parameters_are_logged(ros, capfd):
    rig = Rig(ros)
    rig.wait_matched()
    rig.target(700.0)
    assert ros.spin_until(lambda: rig.commands and rig.commands[-1] > 0.0, 3.0)
    rig.feeding = False
    assert ros.spin_until(lambda: rig.commands[-1] == 0.0, 2.0)
    rig.feeding = True
    assert ros.spin_until(lambda: rig.commands[-1] > 0.0, 2.0)
    rig.node.set_parameters([Parameter('estimated_deadtime', value=0.5)])
    ros.spin_for(0.1)
    err = capfd.readouterr().err
    assert 'valve closed (u = 0): stale or absent sensor data' in err
    assert 'control resumed (the valve closed until now: stale or absent sensor data' in err
    assert 'parameters applied at a cycle boundary: estimated_deadtime = 0.5' in err


def test_the_target_range_is_a_parameter_validated_on_change_and_applied(ros):
    rig = Rig(ros, {'diagnostics_period': 0.2})
    node = rig.node
    assert node.get_parameter('target_force_min').value == 0.0
    assert node.get_parameter('target_force_max').value == 1500.0
    too_high = node.set_parameters([Parameter('target_force_max', value=2000.0)])[0]
    assert not too_high.successful and 'inside the force limits [-1100, 1608] N' in \
        too_high.reason
    assert not node.set_parameters([Parameter('target_force_min', value=-1.0)])[0].successful
    assert not node.set_parameters([Parameter('target_force_min', value=1600.0)])[0].successful
    # A smaller actuator whose relief lies below the range is refused too.
    small = node.set_parameters([Parameter('actuator.P_hM', value=1.0e6)])[0]
    assert not small.successful and 'inside the force limits' in small.reason
    rig.wait_matched()
    rig.target(700.0)
    assert ros.spin_until(lambda: rig.states and rig.states[-1]['f_d'] == 700.0
                          and rig.states[-1]['active'] == 1.0, 10.0)
    # Narrowed below the held target: it is dropped and the valve closes.
    assert node.set_parameters([Parameter('target_force_max', value=500.0)])[0].successful
    assert ros.spin_until(lambda: node.loop.settings.target_range == (0.0, 500.0), 10.0)
    assert ros.spin_until(lambda: rig.states[-1]['active'] == 0.0 and rig.commands
                          and rig.commands[-1] == 0.0, 10.0)
    assert ros.spin_until(lambda: any(d.level == DiagnosticStatus.ERROR and
                                      'held target 700 N outside the new target range'
                                      in d.message for d in rig.diagnostics), 10.0)
    rig.target(700.0)                                  # still outside: refused
    assert ros.spin_until(lambda: node.loop.counts['refused_targets'] == 1, 10.0)
    rig.target(450.0)
    assert ros.spin_until(lambda: rig.states[-1]['f_d'] == 450.0
                          and rig.states[-1]['active'] == 1.0, 10.0)
