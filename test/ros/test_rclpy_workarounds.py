"""
The rclpy behaviours the nodes work around, reproduced on the installed rclpy.

Each test shows, with plain rclpy (none of the package's nodes), the upstream behaviour one
workaround in ``hydro_force_control/ros/nodes/`` exists for. These tests pass while rclpy
behaves so; when an rclpy upgrade fixes one, its test fails, and its message names the
workaround that can then go (remove it, and this test with it). Found on rclpy 7.1.6 (Jazzy).
"""

import signal
import subprocess
import sys
import textwrap
import time

import pytest
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64

pytestmark = pytest.mark.ros
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def _fixed(what, workaround):
    return f'rclpy no longer {what}: {workaround} can go (and this test with it)'


def test_rclpy_names_no_undeclared_parameter_when_refusing_one(ros):
    # node.py ``_check_undeclared_parameters`` tests ``any(generator)`` and then lists the
    # same, already consumed, generator (related upstream report: ros2/rclpy#521). This is
    # the message ``ros2 param set`` prints for a misspelled name.
    node = ros.node('wa_undeclared')
    with pytest.raises(ParameterNotDeclaredException) as e:
        node.set_parameters_atomically([Parameter('proxy_viscosty', value=1.0)])
    assert str(e.value) == 'Invalid access to undeclared parameter(s): []', _fixed(
        f'answers an undeclared name with an empty list (now: {e.value})',
        'params.refuse_unknown_names')


def test_rclpy_puts_qos_event_handlers_of_its_own_endpoints_in_the_wait_set(ros):
    # Every publisher and subscription gets two event handlers (incompatible QoS and type),
    # each a waitable the executor adds to its wait set at every wake-up. An endpoint the node
    # creates could opt out (``event_callbacks=...(use_default_callbacks=False)``), but the
    # ones rclpy creates for itself (``/parameter_events``) cannot.
    node = ros.node('wa_event_handlers')
    own = [p for p in node.publishers if p.topic_name == '/parameter_events']
    assert own, 'rclpy no longer creates a /parameter_events publisher per node'
    handlers = own[0].event_handlers
    waitables = list(node.waitables)
    assert len(handlers) == 2 and all(h in waitables for h in handlers), _fixed(
        'attaches QoS event handlers to its own endpoints',
        'qos_watch.drop_event_handlers (and QosWatch, which replaces their warning)')


def test_events_executor_fails_on_a_callback_that_takes_the_message_info(ros):
    from rclpy.experimental import EventsExecutor
    node = ros.node('wa_message_info')
    got = []
    node.create_subscription(Float64, 'hfc_wa_message_info',
                             lambda msg, info: got.append(info), RELIABLE)
    pub = node.create_publisher(Float64, 'hfc_wa_message_info', RELIABLE)
    ros.executor.remove_node(node)
    executor = EventsExecutor(context=ros.context)
    executor.add_node(node)
    error = None
    try:
        end = time.monotonic() + 10.0
        while not got and error is None and time.monotonic() < end:
            pub.publish(Float64(data=1.0))
            try:
                executor.spin_once(timeout_sec=0.05)
            except SystemError as e:
                error = e
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=1.0)
        ros.executor.add_node(node)
    assert error is not None or got, 'no message reached the subscription within 10 s'
    assert error is not None and 'null argument to internal routine' in str(error), _fixed(
        f'fails on a message-info callback (it delivered {got[:1]})',
        'executors.add_to_executor adapting such callbacks (_without_info)')


def _timer_fire_times(executor_class, reset_other):
    # A 0.1 s timer on ROS time, the time advanced 10 ms per step; another timer of the node
    # is reset at every step when ``reset_other`` (as the real-time relay re-arms its release
    # timer per command). Returns the ROS times (s) at which the 0.1 s timer fired.
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    context = Context()
    rclpy.init(context=context)
    try:
        node = Node('wa_timer_reset', context=context,
                    parameter_overrides=[Parameter('use_sim_time', value=True)])
        fired, clock = [], node.get_clock()
        node.create_timer(0.1, lambda: fired.append(clock.now().nanoseconds * 1e-9))
        other = node.create_timer(0.05, lambda: None)
        executor = executor_class(context=context)
        executor.add_node(node)
        msg = Clock()
        for k in range(1, 51):
            msg.clock.sec, msg.clock.nanosec = divmod(k * 10_000_000, 10 ** 9)
            node._time_source.clock_callback(msg)
            if reset_other:
                other.reset()
            # At a period's step, wait for its firing (a loaded machine runs it late, not
            # never; a misfiring executor skips it: 1 s lost); then look for a second one.
            before, end = len(fired), time.monotonic() + 1.0
            while k % 10 == 0 and len(fired) == before and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.01)
            for _ in range(3):
                executor.spin_once(timeout_sec=0.002)
        executor.remove_node(node)
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    return [round(t, 3) for t in fired]


def test_events_executor_misfires_a_ros_time_timer_while_another_timer_is_reset():
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor
    every_period = [round(0.1 * k, 3) for k in range(1, 6)]
    # The reference: the same steps on the SingleThreadedExecutor, and without the reset.
    assert _timer_fire_times(SingleThreadedExecutor, True) == every_period
    assert _timer_fire_times(EventsExecutor, False) == every_period
    got = _timer_fire_times(EventsExecutor, True)
    # It fires twice at one period and skips the next: 0.1, 0.1, 0.3, 0.3, 0.5.
    assert got != every_period, _fixed(
        f'misfires a ROS-time timer while another is reset (fired at {got})',
        'executors.executor_kind keeping real time on the SingleThreadedExecutor')


_SPIN = textwrap.dedent("""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    rclpy.init()                     # rclpy's own SIGINT handling, as any rclpy program
    node = Node('wa_events_spin')
    node.create_timer(0.01, lambda: None)
    executor = EventsExecutor()
    executor.add_node(node)
    print('spinning', flush=True)
    executor.spin()
""")


def test_events_executor_spin_does_not_end_on_sigint():
    proc = subprocess.Popen([sys.executable, '-c', _SPIN], stdout=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        assert proc.stdout.readline().strip() == 'spinning', 'the spinning process did not start'
        time.sleep(0.5)             # into spin()
        proc.send_signal(signal.SIGINT)
        try:
            # A process that handles SIGINT exits well within this; a hang never does.
            code = proc.wait(timeout=4.0)
        except subprocess.TimeoutExpired:
            code = None
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10.0)
        proc.stdout.close()
    assert code is None, _fixed(
        f'ignores SIGINT in EventsExecutor.spin() (the process exited {code})',
        'executors.spin_once (the bounded spin_once loop of process.run)')


def test_publishing_after_an_external_shutdown_raises_rcl_error_not_external_shutdown():
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    context = Context()
    rclpy.init(context=context)
    node = Node('wa_external_shutdown', context=context)
    pub = node.create_publisher(Float64, 'hfc_wa_external_shutdown', RELIABLE)
    rclpy.shutdown(context=context)     # what a launch or a signal does under a callback
    with pytest.raises(Exception) as e:
        pub.publish(Float64(data=0.0))
    node.destroy_node()
    assert not isinstance(e.value, ExternalShutdownException)
    assert type(e.value).__name__ == 'RCLError' and 'context is invalid' in str(e.value), \
        _fixed(f'raises RCLError here (now: {type(e.value).__name__}: {e.value})',
               "process._run's except _RCLError")


def test_rclpy_keeps_a_nodes_time_source_private(ros):
    # StampClock drives the node's ROS time from the sensor stamps and drops the /clock
    # subscription; rclpy's Node gives no public handle on its TimeSource for either.
    from rclpy.node import Node
    from rclpy.time_source import TimeSource
    public = [name for name in dir(Node) if 'time_source' in name and not name.startswith('_')]
    assert public == [], _fixed(
        f'keeps the TimeSource private (public: {public})',
        'clock.StampClock / clock.use_system_clock reaching node._time_source')
    node = ros.add(Node('wa_time_source', context=ros.context,
                        parameter_overrides=[Parameter('use_sim_time', value=True)]))
    # What the workaround relies on, so a renamed private attribute fails here, by name.
    source = node._time_source
    assert isinstance(source, TimeSource)
    assert source._clock_sub is not None and source._clock_sub.topic_name == '/clock'
