"""
ROS benchmarks: controller latency, loop jitter, relay delay error, CPU share, lockstep speed.

Run with ``python -m bench.bench_ros`` (``make bench`` sets the ROS environment). Each figure
comes from real node processes over Fast DDS on this machine:

* sensor-to-command latency: the controller in ``lockstep`` (sensor-triggered) mode, from the
  publication of a complete sensor set to the arrival of its ``valve_command``;
* loop period jitter: the controller's own tick times (``~/state`` t) at 100 Hz, minus 10 ms;
* relay delay error: ``~/measured_delay`` minus ``deadtime`` (inside the relay) and the
  end-to-end error seen by a subscriber (two DDS hops included);
* controller CPU share: utime + stime of the controller process over the jitter run;
* lockstep real-time factor: simulated seconds per wall second of a lockstep bringup.
"""

from dataclasses import replace
import os
import signal
import subprocess
import sys
import time

from hydro_force_control.nodegraph import NODES, ros_arguments
from hydro_force_control.parameters import STATE_FIELDS
from hydro_force_control.sensing import ATMOSPHERIC_PRESSURE
import numpy as np

RUN_SECONDS = 5.0


def _start(name, **arguments):
    entry = next(e for e in NODES if e.name == name)
    args = ros_arguments(entry, {k: str(v) for k, v in arguments.items() if k != 'extra'})
    for k, v in arguments.get('extra', {}).items():
        args += ['-p', f'{name}:{k}:={v}']
    return subprocess.Popen([sys.executable, '-m', entry.module] + args, env=os.environ.copy(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _stop(proc):
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _cpu_seconds(pid):
    with open(f'/proc/{pid}/stat') as f:
        parts = f.read().rsplit(')', 1)[1].split()
    return (int(parts[11]) + int(parts[12])) / os.sysconf('SC_CLK_TCK')


def _percentiles(x):
    x = np.asarray(x, dtype=float)
    return {'p50': float(np.percentile(x, 50)), 'p99': float(np.percentile(x, 99)),
            'n': int(x.size)}


class _Io:
    def __init__(self, context):
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import FluidPressure, JointState
        from std_msgs.msg import Float64, Float64MultiArray
        self.node = Node('bench_io', context=context)
        q = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.FluidPressure, self.JointState, self.Float64 = FluidPressure, JointState, Float64
        self.pub_h = self.node.create_publisher(FluidPressure, 'head_pressure', q)
        self.pub_r = self.node.create_publisher(FluidPressure, 'rod_pressure', q)
        self.pub_j = self.node.create_publisher(JointState, 'joint_states', q)
        self.pub_u = self.node.create_publisher(Float64, 'valve_command', q)
        self.pub_target = self.node.create_publisher(Float64, 'target_force', QoSProfile(depth=1))
        self.commands, self.states, self.delays, self.delayed = [], [], [], []
        self.node.create_subscription(Float64, 'valve_command',
                                      lambda m: self.commands.append(time.perf_counter()), q)
        self.node.create_subscription(Float64MultiArray, 'controller/state',
                                      lambda m: self.states.append(list(m.data)), q)
        self.node.create_subscription(Float64, 'deadtime_relay/measured_delay',
                                      lambda m: self.delays.append(m.data), q)
        self.node.create_subscription(
            Float64, 'valve_command_delayed',
            lambda m: self.delayed.append((time.perf_counter(), m.data)), q)

    def sensors(self, position=0.1):
        stamp = self.node.get_clock().now().to_msg()
        for pub in (self.pub_h, self.pub_r):
            msg = self.FluidPressure(fluid_pressure=3e5 + ATMOSPHERIC_PRESSURE)
            msg.header.stamp = stamp
            pub.publish(msg)
        j = self.JointState(name=['cylinder'], position=[position])
        j.header.stamp = stamp
        self.pub_j.publish(j)
        return time.perf_counter()


def _spin(executor, seconds, every=None, action=None):
    end = time.perf_counter() + seconds
    next_t = time.perf_counter()
    while time.perf_counter() < end:
        if action is not None and time.perf_counter() >= next_t:
            action()
            next_t += every
        executor.spin_once(timeout_sec=max(0.0, min(0.002, next_t - time.perf_counter()))
                           if action is not None else 0.01)


def bench_controller(executor, io):
    """Return latency, jitter and CPU figures of the controller node."""
    # Latency: sensor-triggered (lockstep) controller without sim time.
    proc = _start('controller', extra={'lockstep': 'true'})
    try:
        _spin(executor, 2.0)
        sent = []
        io.commands.clear()

        def send():
            sent.append(io.sensors())
        _spin(executor, RUN_SECONDS, 0.01, send)
        _spin(executor, 0.2)
    finally:
        _stop(proc)
    n = min(len(sent), len(io.commands))
    latency = (np.array(io.commands[:n]) - np.array(sent[:n])) * 1e3
    # Jitter and CPU: real-time controller at 100 Hz, fed at 100 Hz.
    proc = _start('controller')
    try:
        _spin(executor, 2.0, 0.01, io.sensors)
        io.states.clear()
        cpu0, wall0 = _cpu_seconds(proc.pid), time.perf_counter()

        def feed():
            io.sensors()
            io.pub_target.publish(io.Float64(data=500.0))
        _spin(executor, RUN_SECONDS, 0.01, feed)
        cpu = (_cpu_seconds(proc.pid) - cpu0) / (time.perf_counter() - wall0)
    finally:
        _stop(proc)
    t = np.array([s[STATE_FIELDS.index('t')] for s in io.states])
    period_error = np.abs(np.diff(t) - 0.01) * 1e3
    return {'latency_ms': _percentiles(latency), 'jitter_ms': _percentiles(period_error),
            'controller_cpu_share': cpu}


def bench_relay(executor, io, deadtime=0.3):
    """Return the relay's delay error, inside the relay and end to end."""
    proc = _start('deadtime_relay', deadtime=deadtime)
    try:
        _spin(executor, 2.0)
        sent = {}
        io.delays.clear()
        io.delayed.clear()
        counter = [0]

        def send():
            counter[0] += 1
            sent[float(counter[0])] = time.perf_counter()
            io.pub_u.publish(io.Float64(data=float(counter[0])))
        _spin(executor, RUN_SECONDS, 0.01, send)
        _spin(executor, deadtime + 0.3)
    finally:
        _stop(proc)
    internal = np.abs(np.array(io.delays) - deadtime) * 1e3
    e2e = [abs(t - sent[v] - deadtime) * 1e3 for t, v in io.delayed if v in sent]
    return {'relay_error_ms': _percentiles(internal), 'relay_end_to_end_error_ms':
            _percentiles(e2e)}


def bench_lockstep(duration=10.0):
    """Return the lockstep real-time factor of an E3-like run (stabilizer, 0.3 s deadtime)."""
    from hydro_force_control.simulation import Scenario, TargetProfile
    from hydro_force_control.tools import bringup
    scenario = replace(Scenario(), deadtime=0.3, duration=duration, start_time=0.5,
                       target=TargetProfile.steps([0.0, 500.0, 800.0], [0.0, 0.5, 5.0]))
    stamps = []

    def progress(recorder):
        stamps[:] = [recorder.states[0][1], recorder.states[-1][1], len(recorder.states)]
    bringup.run({}, scenario, lockstep=True, progress=progress)
    wall = stamps[1] - stamps[0]
    return {'lockstep_real_time_factor': (stamps[2] - 1) * scenario.controller.period / wall}


def main():
    """Run every ROS benchmark and print the figures; return them as a dict."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    context = Context()
    rclpy.init(context=context, args=[])
    executor = SingleThreadedExecutor(context=context)
    io = _Io(context)
    executor.add_node(io.node)
    try:
        results = bench_controller(executor, io)
        results.update(bench_relay(executor, io))
    finally:
        executor.remove_node(io.node)
        io.node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=context)
    results.update(bench_lockstep())
    print('ROS benchmarks (goals: latency p99 < 2 ms, jitter p99 < 1 ms, relay p99 < 1 ms, '
          'lockstep >= 10x)')
    for key, value in results.items():
        if isinstance(value, dict):
            print(f'  {key:28s} p50 {value["p50"]:.3f}  p99 {value["p99"]:.3f}  (n={value["n"]})')
        else:
            print(f'  {key:28s} {value:.3f}')
    return results


if __name__ == '__main__':
    main()
