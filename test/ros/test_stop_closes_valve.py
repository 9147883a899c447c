"""
A node that commands the valve closes it as it stops (real time): its last message is u = 0.

A SIGINT/SIGTERM to the controller or the relay used to end the process with the last opening
still on its output topic: the relay then applied it for ``T_d`` and the plant's watchdog
closed the valve only after its ``command_timeout``. Now the node publishes 0.0 before it
destroys its publisher and waits for the reliable subscribers to acknowledge it.
"""

import signal

from hydro_force_control.ros.nodes.topics import qos
from hydro_force_control.sensing import ATMOSPHERIC_PRESSURE
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64

pytestmark = pytest.mark.ros
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def _feed_sensors(io):
    """Publish pressures (f = 0 at rest) and the rod position at 100 Hz from ``io``."""
    pub_h = io.create_publisher(FluidPressure, 'head_pressure', RELIABLE)
    pub_r = io.create_publisher(FluidPressure, 'rod_pressure', RELIABLE)
    pub_j = io.create_publisher(JointState, 'joint_states', RELIABLE)
    p_head = 3e5
    p_rod = p_head * 8.04e-4 / 5.5e-4

    def feed():
        stamp = io.get_clock().now().to_msg()
        for pub, p in ((pub_h, p_head), (pub_r, p_rod)):
            msg = FluidPressure(fluid_pressure=p + ATMOSPHERIC_PRESSURE)
            msg.header.stamp = stamp
            pub.publish(msg)
        j = JointState(name=['cylinder'], position=[0.1])
        j.header.stamp = stamp
        pub_j.publish(j)
    io.create_timer(0.01, feed)


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_controller_publishes_u_zero_when_it_stops(ros, processes, sig):
    """An armed controller pushing against a 500 N target ends on u = 0.0 exactly."""
    proc = processes.start('controller', '-p', 'controller:start_armed:=true')
    io = ros.node('stop_controller_io')
    commands = []
    io.create_subscription(Float64, 'valve_command', lambda m: commands.append(m.data), RELIABLE)
    target = io.create_publisher(Float64, 'target_force', qos('target'))
    _feed_sensors(io)
    io.create_timer(0.05, lambda: target.publish(Float64(data=500.0)))
    assert ros.spin_until(lambda: sum(u != 0.0 for u in commands) > 20, 20.0), \
        (commands[-5:], processes.output(proc))
    proc.send_signal(sig)
    assert ros.spin_until(lambda: proc.poll() is not None, 15.0), processes.output(proc)
    # The stop waits until its u = 0 is acknowledged: it is in this reader; take what is in
    # flight, however long a loaded machine takes (nothing else can come: the node exited).
    ros.spin_until(lambda: commands[-1] == 0.0, 5.0)
    assert proc.returncode == 0, processes.output(proc)
    assert commands[-1] == 0.0, commands[-5:]
    assert any(u != 0.0 for u in commands[-5:-1]), commands[-5:]   # it was open until the stop
    assert 'stopping: published u = 0 on /valve_command' in processes.output(proc)


def test_relay_drops_its_queue_and_publishes_u_zero_when_it_stops(ros, processes):
    """A relay with 0.3 s of commands queued ends on 0.0 at once, not after T_d."""
    proc = processes.start('deadtime_relay', '-p', 'deadtime_relay:deadtime:=0.3')
    io = ros.node('stop_relay_io')
    delayed = []
    io.create_subscription(Float64, 'valve_command_delayed', lambda m: delayed.append(m.data),
                           RELIABLE)
    command = io.create_publisher(Float64, 'valve_command', RELIABLE)
    io.create_timer(0.01, lambda: command.publish(Float64(data=0.5)))
    assert ros.spin_until(lambda: delayed.count(0.5) > 20, 20.0), processes.output(proc)
    proc.send_signal(signal.SIGINT)
    assert ros.spin_until(lambda: proc.poll() is not None, 15.0), processes.output(proc)
    ros.spin_until(lambda: delayed[-1] == 0.0, 5.0)     # what is in flight (see above)
    assert proc.returncode == 0, processes.output(proc)
    assert delayed[-1] == 0.0, delayed[-5:]
    out = processes.output(proc)
    assert 'stopping: published u = 0 on /valve_command_delayed' in out, out
    assert '(valve closed; ' in out, f'no count of the dropped queue in the output: {out}'
    queued = int(out.split('(valve closed; ')[1].split()[0])
    assert 20 <= queued <= 40, out          # ~T_d / 10 ms of commands were still queued


def test_a_restarted_controller_process_gets_the_target_sent_once_and_never_unloads(
        ros, processes):
    """
    Issue 20, 4: kill -9 and a restart with the target sent once (the README's recipe).

    The old controller armed with f_d = 0 and drove a held 705 N contact towards 0 N. Now the
    target publisher (transient local, still alive) hands the restarted one the last target;
    until it arrives the valve stays closed.
    """
    from hydro_force_control.control_loop import STATE_FIELDS
    from std_msgs.msg import Float64MultiArray
    io = ros.node('restart_io')
    states = []
    io.create_subscription(Float64MultiArray, 'controller/state', lambda m: states.append(
        dict(zip(STATE_FIELDS, m.data))), RELIABLE)
    _feed_sensors(io)
    target = io.create_publisher(Float64, 'target_force', qos('target'))
    target.publish(Float64(data=700.0))      # once, before any controller runs
    first = processes.start('controller', '-p', 'controller:start_armed:=true')
    assert ros.spin_until(lambda: sum(s['active'] == 1.0 and s['f_d'] == 700.0
                                      for s in states) > 20, 30.0), processes.output(first)
    first.kill()                              # kill -9
    first.wait(timeout=10.0)
    ros.spin_for(0.3)                         # its last states in flight
    states.clear()
    second = processes.start('controller', '-p', 'controller:start_armed:=true')
    assert ros.spin_until(lambda: sum(s['active'] == 1.0 for s in states) > 20, 30.0), \
        processes.output(second)
    # Every cycle of the restarted controller either waited (valve closed, no target) or
    # pushed towards the 700 N it got from the topic: never towards 0 N.
    for s in states:
        if s['active'] == 1.0:
            assert s['f_d'] == 700.0, s
        else:
            assert s['u'] == 0.0 and (s['f_d'] != s['f_d'] or s['f_d'] == 700.0), s
