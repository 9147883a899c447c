"""
The lockstep runtime: no /clock in the controller and relay, the EventsExecutor, one process.

In lockstep the controller's time is the plant's sensor stamps and the relay runs on the
system clock, so neither receives /clock; the nodes run on rclpy's EventsExecutor (spun once
at a time, with a stop flag), and ``bringup --single-process`` runs the three nodes in one
process. Each must keep what the package promises: the run equals ``simulate()``, SIGINT and
SIGTERM end every node with exit 0, invalid input gets one line.
"""

from dataclasses import replace
import os
import signal
import subprocess
import sys
import time

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from hydro_force_control.ros.nodegraph import NODES, ros_arguments
from hydro_force_control.ros.nodes import clock, executors, process
from hydro_force_control.sim.scenario import Scenario
from hydro_force_control.sim.simulation import simulate
from hydro_force_control.target import TargetProfile
from hydro_force_control.tools import bringup_engine
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64, Float64MultiArray
from test_node_signals import _cases, _run_cases, NODE_MODULES

pytestmark = pytest.mark.ros
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def _ros_args(name, **arguments):
    entry = next(e for e in NODES if e.name == name)
    return ros_arguments(entry, {k: str(v) for k, v in arguments.items()})[1:]


def _scenario(duration=3.0):
    base = Scenario.from_yaml(os.path.join(ROOT, 'config', 'scenarios', 'E3.yaml'))
    return replace(base, deadtime=0.3, duration=duration, start_time=0.5,
                   controller=replace(base.controller, stabilizer_enabled=True),
                   target=TargetProfile.steps([0.0, 500.0, 800.0], [0.0, 0.5, 1.5]))


def test_single_process_lockstep_run_reproduces_the_offline_trace():
    scenario = _scenario()
    result = bringup_engine.run({}, scenario, lockstep=True, single_process=True)
    trace, metrics, codes = result.trace, result.metrics, result.exit_codes
    offline = simulate(scenario)
    assert codes == {'controller': 0, 'deadtime_relay': 0, 'plant': 0}
    assert len(trace) == len(offline) == scenario.steps
    np.testing.assert_array_equal(trace.t, offline.t)
    np.testing.assert_array_equal(trace.f_d, offline.f_d)
    # As over three processes: only the absolute-pressure round trip differs (~1e-13 N).
    np.testing.assert_allclose(trace.f, offline.f, rtol=0, atol=1e-9)
    np.testing.assert_allclose(trace.u_cmd, offline.u_cmd, rtol=0, atol=1e-9)
    np.testing.assert_allclose(trace.u_applied[:-1], offline.u_applied[:-1], rtol=0, atol=1e-9)
    np.testing.assert_allclose(trace.velocity, offline.velocity, rtol=0, atol=1e-9)
    assert np.any(trace.u_cmd != 0.0) and metrics is not None


def test_single_process_refuses_a_misspelled_parameter_in_one_line(tmp_path):
    params = tmp_path / 'controller.yaml'
    params.write_text('controller:\n  ros__parameters:\n    proxy_viscosty: 30000.0\n')
    with pytest.raises(bringup_engine.BringupError) as e:
        bringup_engine.run({'controller_params': str(params)}, _scenario(1.0), lockstep=True,
                           single_process=True)
    text = str(e.value)
    assert text.startswith('controller: ') and 'proxy_viscosty' in text and '\n' not in text


def _subscribers(io, topic):
    return sorted(i.node_name for i in io.get_subscriptions_info_by_topic(topic))


def test_lockstep_controller_and_relay_do_not_subscribe_to_clock(ros, processes):
    # Lockstep implies use_sim_time (the launch arguments set both), yet neither node needs
    # /clock: the controller's time is the sensor stamps, the relay forwards per command.
    ctl = processes.start('controller', *_ros_args('controller', lockstep='true'))
    relay = processes.start('deadtime_relay', *_ros_args('deadtime_relay', lockstep='true',
                                                         deadtime=0.3))
    # A real-time controller under use_sim_time follows /clock as before (bag play --clock).
    sim = processes.start('controller', '-p', 'use_sim_time:=true', '-r',
                          '__node:=controller_sim_time')
    io = ros.node('clock_probe')
    assert ros.spin_until(lambda: len(io.get_publishers_info_by_topic('/valve_command')) >= 2
                          and io.get_publishers_info_by_topic('/valve_command_delayed')
                          and 'controller_sim_time' in _subscribers(io, '/clock'), 20.0), \
        [processes.output(p) for p in (ctl, relay, sim)]
    # Each node is built with rclpy's /clock subscription and the lockstep ones drop it: the
    # graph can show it a while after (discovery is slower under load), never for good.
    ros.spin_until(lambda: _subscribers(io, '/clock') == ['controller_sim_time'], 10.0)
    assert _subscribers(io, '/clock') == ['controller_sim_time']
    assert all(p.poll() is None for p in (ctl, relay, sim))


def test_lockstep_controller_runs_on_the_sensor_stamps(ros, processes):
    """Cycles, periodic diagnostics and their stamps are on the sensor time; no /clock."""
    ctl = processes.start('controller', *_ros_args('controller', lockstep='true'))
    io = ros.node('stamp_feeder')
    pubs = [io.create_publisher(FluidPressure, t, RELIABLE)
            for t in ('head_pressure', 'rod_pressure')]
    pub_joint = io.create_publisher(JointState, 'joint_states', RELIABLE)
    states, diagnostics = [], []
    io.create_subscription(Float64MultiArray, 'controller/state',
                           lambda m: states.append(m.data[0]), RELIABLE)
    io.create_subscription(DiagnosticArray, '/diagnostics', lambda m: diagnostics.append(
        (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.status[0].name)), 100)
    assert ros.spin_until(lambda: pub_joint.get_subscription_count() > 0
                          and io.count_publishers('controller/state') > 0, 20.0), \
        processes.output(ctl)
    ros.spin_for(0.5)
    head, rod = FluidPressure(fluid_pressure=401325.0), FluidPressure(fluid_pressure=538000.0)
    joint = JointState(name=['cylinder'], position=[0.1])
    t0 = 100.0      # far from 0 and from the wall clock: only the stamps can give it
    for k in range(250):
        ns = int(round((t0 + k * 0.01) * 1e9))
        stamp = Time(sec=ns // 10 ** 9, nanosec=ns % 10 ** 9)
        for pub, msg in ((pubs[0], head), (pubs[1], rod), (pub_joint, joint)):
            msg.header.stamp = stamp
            pub.publish(msg)
        ros.spin_until(lambda: len(states) > k, 2.0)
    # Every set is queued (reliable); a loaded controller answers late, not never: wait.
    ros.spin_until(lambda: len(states) >= 250, 20.0)
    ros.spin_for(0.3)           # and no cycle more than the sets sent
    assert len(states) == 250, (f'{len(states)} states for 250 sensor sets',
                                processes.output(ctl))
    np.testing.assert_allclose(states, t0 + np.arange(250) * 0.01, rtol=0, atol=1e-9)
    mine = [t for t, name in diagnostics if name.endswith('controller')]
    # diagnostics_period 1 s of node time: the reports at 101 and 102 s of stamp time.
    assert any(101.0 <= t <= t0 + 2.5 for t in mine), mine
    assert ctl.poll() is None


def test_a_callback_that_takes_the_message_info_runs_on_the_events_executor(ros):
    from rclpy.experimental import EventsExecutor
    node = ros.node('info_callback')
    got = []
    node.create_subscription(Float64, 'info_chatter', lambda m, info: got.append((m.data, info)),
                             RELIABLE)
    pub = node.create_publisher(Float64, 'info_chatter', RELIABLE)
    ros.executor.remove_node(node)
    executor = EventsExecutor(context=ros.context)
    try:
        assert executors.add_to_executor(executor, 'events', node) == 1
        end = time.monotonic() + 10.0
        while not got and time.monotonic() < end:
            pub.publish(Float64(data=1.5))
            executor.spin_once(timeout_sec=0.05)
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=1.0)
        ros.executor.add_node(node)
    assert got and got[0] == (1.5, {})


def test_stamp_clock_replaces_the_clock_subscription(ros):
    from rclpy.node import Node
    node = ros.add(Node('stamped', context=ros.context,
                        parameter_overrides=[Parameter('use_sim_time', value=True)]))
    assert any(s.topic_name == '/clock' for s in node.subscriptions)
    stamps = clock.StampClock(node)
    assert not any(s.topic_name == '/clock' for s in node.subscriptions)
    assert node.get_clock().now().nanoseconds == 0
    stamps.advance(Time(sec=12, nanosec=340_000_000))
    assert node.get_clock().now().nanoseconds == 12_340_000_000
    relay = ros.add(Node('system_clocked', context=ros.context,
                         parameter_overrides=[Parameter('use_sim_time', value=True)]))
    clock.use_system_clock(relay)
    assert not any(s.topic_name == '/clock' for s in relay.subscriptions)
    assert abs(relay.get_clock().now().nanoseconds * 1e-9 - time.time()) < 60.0


def test_an_unknown_executor_name_is_refused_in_one_line(processes):
    proc = processes.start('deadtime_relay', *_ros_args('deadtime_relay'),
                           extra_env={executors.EXECUTOR_ENV: 'evnts'})
    assert proc.wait(timeout=30.0) == 2
    out = processes.output(proc)
    assert "HFC_EXECUTOR='evnts'" in out and 'Traceback' not in out


LOCKSTEP_ARGS = {
    'controller': ['-p', 'lockstep:=true', '-p', 'use_sim_time:=true'],
    'deadtime_relay': ['-p', 'lockstep:=true', '-p', 'use_sim_time:=true', '-p',
                       'deadtime:=0.3'],
    'plant': ['-p', 'lockstep:=true'],
}


@pytest.mark.parametrize('node', sorted(NODE_MODULES))
def test_a_lockstep_node_exits_zero_on_a_stop_signal_at_any_moment(node, tmp_path):
    # The EventsExecutor's spin() can hang ignoring SIGINT; the run loop spins it once at a
    # time, with the stop flag looked at in between, from start-up to teardown.
    command = [sys.executable, '-m', NODE_MODULES[node], '--ros-args', *LOCKSTEP_ARGS[node]]
    failures = _run_cases([(command, *case) for case in _cases()], tmp_path)
    assert not failures, '\n\n'.join(failures)


def test_a_stepping_lockstep_graph_stops_on_sigint_and_sigterm(ros, processes):
    """The three lockstep nodes while they step as fast as they can: every one exits 0."""
    procs = {n: processes.start(n, *args) for n, args in LOCKSTEP_ARGS.items()}
    io = ros.node('step_probe')
    truths = []
    io.create_subscription(Float64MultiArray, 'plant/truth', lambda m: truths.append(m.data[0]),
                           RELIABLE)
    assert ros.spin_until(lambda: len(truths) > 200, 30.0), \
        [processes.output(p) for p in procs.values()]
    codes = {}
    for (name, proc), sig in zip(procs.items(), (signal.SIGINT, signal.SIGTERM, signal.SIGINT)):
        codes[name] = processes.stop(proc, sig, timeout=20.0)
    outputs = {n: processes.output(p) for n, p in procs.items()}
    assert codes == {'controller': 0, 'deadtime_relay': 0, 'plant': 0}, outputs
    assert not any('Traceback' in o or 'FATAL' in o for o in outputs.values()), outputs


def test_bringup_single_process_command_prints_the_run(tmp_path):
    scenario = tmp_path / 'short.yaml'
    scenario.write_text(
        'scenario:\n  deadtime: 0.05\n  start_time: 0.2\n  duration: 2.0\n'
        '  target: {steps: {levels: [0.0, 600.0], times: [0.0, 0.2]}}\n')
    result = subprocess.run(
        [sys.executable, '-m', 'hydro_force_control.tools.bringup', '--scenario', str(scenario),
         '--lockstep', '--single-process'], capture_output=True, text=True, timeout=120,
        env=os.environ.copy())
    assert result.returncode == 0, result.stderr
    import json
    summary = json.loads(result.stdout)
    assert summary['samples'] == 200 and summary['exit_codes'] == {
        'controller': 0, 'deadtime_relay': 0, 'plant': 0}


def test_freezing_the_start_up_objects_leaves_a_full_collection_little_to_scan():
    import gc
    keep = [[i] for i in range(20000)]
    try:
        frozen = process.freeze_startup_objects()
        assert frozen >= len(keep)
        # What a full collection scans now: only what was made after the freeze.
        assert len(gc.get_objects(generation=2)) < len(keep)
    finally:
        gc.unfreeze()


def test_single_process_records_every_step_in_simulated_time(tmp_path):
    from hydro_force_control.bag import recording
    from hydro_force_control.control_loop import STATE_FIELDS
    from hydro_force_control.ros.interfaces import RECORD_REQUIRED
    scenario = _scenario(2.0)
    path = tmp_path / 'bag'
    result = bringup_engine.run({}, scenario, lockstep=True, single_process=True,
                                record=str(path))
    trace = result.trace
    assert result.exit_codes == {'controller': 0, 'deadtime_relay': 0, 'plant': 0,
                                 'bag_record': 0}
    assert result.bag_missing == {} and result.interrupted is None and result.malformed == 0
    assert not vars(bringup_engine.run)     # the result is the return value, not global state
    rec = recording.Recording(path)
    steps = scenario.steps
    for topic in RECORD_REQUIRED:
        assert len(rec.series[topic]) == (steps + 1 if topic == '/plant/truth' else steps), topic
    # The recorder takes each step's messages before the next step starts (one executor,
    # arrival order): every message at the simulated time of its step.
    state = rec.series['/controller/state']
    t = np.round(state.values[:, STATE_FIELDS.index('t')] * 1e9).astype(np.int64)
    np.testing.assert_array_equal(state.t_ns, t)
    np.testing.assert_array_equal(rec.series['/valve_command'].t_ns, t)
    np.testing.assert_array_equal(rec.series['/joint_states'].t_ns,
                                  rec.series['/joint_states'].stamp_ns)
    np.testing.assert_array_equal(state.values[:, STATE_FIELDS.index('u')], trace.u_cmd)


def test_a_lockstep_bag_that_lacks_messages_is_reported(tmp_path):
    from hydro_force_control.bag import storage
    from hydro_force_control.ros.interfaces import PACKAGE_TOPICS, RECORD_REQUIRED
    path = tmp_path / 'short'
    w = storage.BagWriter(path)
    for topic in RECORD_REQUIRED:
        w.add_topic(topic, PACKAGE_TOPICS[topic], [storage.make_qos()])
    ts = storage.typestore()
    data = ts.serialize_cdr(ts.types['std_msgs/msg/Float64'](data=0.0), 'std_msgs/msg/Float64')
    for k in range(10):
        w.write('/valve_command', k, data)
    w.close()
    missing = bringup_engine._bag_missing(path, 10)
    assert '/valve_command' not in missing
    assert missing['/plant/truth'] == 11 and missing['/head_pressure'] == 10


def test_single_process_applies_a_refused_realtime_priority_as_an_error(tmp_path):
    # One process runs all three nodes: a node's realtime_priority is the process's, and a
    # system that refuses it stops the run with one line (as a node process does).
    import ctypes
    import resource

    def without_realtime():
        resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
        ctypes.CDLL(None, use_errno=True).prctl(24, 23, 0, 0, 0)    # drop CAP_SYS_NICE
    params = tmp_path / 'plant.yaml'
    params.write_text('plant:\n  ros__parameters:\n    realtime_priority: 30\n')
    scenario = tmp_path / 'short.yaml'
    scenario.write_text('scenario:\n  deadtime: 0.05\n  duration: 1.0\n')
    result = subprocess.run(
        [sys.executable, '-m', 'hydro_force_control.tools.bringup', '--scenario', str(scenario),
         '--lockstep', '--single-process', '--plant-params', str(params)],
        capture_output=True, text=True, timeout=120, env=os.environ.copy(),
        preexec_fn=without_realtime)
    assert result.returncode == 2, (result.stdout, result.stderr)
    errors = [line for line in result.stderr.splitlines() if 'error' in line]
    assert len(errors) == 1 and 'Traceback' not in result.stderr, result.stderr
    assert errors[0].startswith('bringup: error: plant: realtime_priority 30: SCHED_FIFO not '
                                'permitted'), errors
