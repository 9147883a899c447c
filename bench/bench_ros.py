"""
ROS benchmarks: controller latency, loop jitter, relay delay error, CPU share, lockstep speed.

Run with ``python -m bench ros`` (``make bench`` sets the ROS environment). Each figure comes
from real node processes over Fast DDS on this machine, next to the same measurement of a bare
rclpy echo process (``python -m bench.bench_ros echo``: same QoS, same executor, no control law,
no diagnostics), which is the floor of the measurement here:

* sensor-to-command latency: the controller in ``lockstep`` (sensor-triggered) mode, from the
  publication of a complete sensor set (after its third publish) to the arrival of its
  ``valve_command`` in the bench process. One set per 10 ms and one command per set, so each
  command is paired with the set it answers; a set not answered before the next one is sent
  counts as lost (reported), never paired with a later command;
* loop period jitter: the controller's own tick times (``~/state`` t, taken first thing in the
  timer callback) at 100 Hz, minus 10 ms, while it is fed sensors and a target at 100 Hz;
* relay delay error: ``~/measured_delay`` minus ``deadtime`` (inside the relay) and the
  end-to-end error seen by the bench (two DDS hops and the bench's own executor included);
* controller CPU share: utime + stime of the controller process over the jitter run;
* lockstep real-time factor: simulated seconds per wall second of a lockstep ``bringup`` run
  (three node processes plus bringup's recorder).

Every percentile is printed with its sample count. The bench process is one of the processes
sharing the machine's cores: its publishing, receiving and timestamping are part of each
end-to-end figure, which is why the echo floor is measured the same way.
"""

from dataclasses import replace
import os
import signal
import subprocess
import sys
import time

from hydro_force_control.control_loop import STATE_FIELDS
from hydro_force_control.ros.nodegraph import NODES, ros_arguments
from hydro_force_control.sensing import ATMOSPHERIC_PRESSURE
import numpy as np

RUN_SECONDS = 10.0
WARM_UP_SECONDS = 2.0
PERIOD = 0.01


def _start(name, **arguments):
    entry = next(e for e in NODES if e.name == name)
    args = ros_arguments(entry, {k: str(v) for k, v in arguments.items() if k != 'extra'})
    for k, v in arguments.get('extra', {}).items():
        args += ['-p', f'{name}:{k}:={v}']
    return subprocess.Popen([sys.executable, '-m', entry.module] + args, env=os.environ.copy(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _start_echo(*flags):
    return subprocess.Popen([sys.executable, '-m', 'bench.bench_ros', 'echo', *flags],
                            env=os.environ.copy(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL,
                            cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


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
    if x.size == 0:
        return {'p50': float('nan'), 'p99': float('nan'), 'n': 0}
    return {'p50': float(np.percentile(x, 50)), 'p99': float(np.percentile(x, 99)),
            'n': int(x.size)}


class _Io:
    def __init__(self, context):
        from hydro_force_control.ros.nodes.common import drop_event_handlers
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import FluidPressure, JointState
        from std_msgs.msg import Float64, Float64MultiArray
        self.node = Node('bench_io', context=context)
        q = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.Float64 = Float64
        self.pub_h = self.node.create_publisher(FluidPressure, 'head_pressure', q)
        self.pub_r = self.node.create_publisher(FluidPressure, 'rod_pressure', q)
        self.pub_j = self.node.create_publisher(JointState, 'joint_states', q)
        self.pub_u = self.node.create_publisher(Float64, 'valve_command', q)
        self.pub_target = self.node.create_publisher(Float64, 'target_force', QoSProfile(depth=1))
        self.commands, self.states, self.delays, self.delayed = [], [], [], []
        self.pending = None         # send time of the sensor set not answered yet
        self.lost = 0
        self.sub_command = self.node.create_subscription(Float64, 'valve_command',
                                                         self._on_command, q)
        t_index = STATE_FIELDS.index('t')
        self.node.create_subscription(Float64MultiArray, 'controller/state',
                                      lambda m: self.states.append(m.data[t_index]), q)
        self.node.create_subscription(Float64, 'deadtime_relay/measured_delay',
                                      lambda m: self.delays.append(m.data), q)
        self.node.create_subscription(
            Float64, 'valve_command_delayed',
            lambda m: self.delayed.append((time.perf_counter(), m.data)), q)
        drop_event_handlers(self.node)     # the bench is one of the processes being timed
        self._h = FluidPressure(fluid_pressure=3e5 + ATMOSPHERIC_PRESSURE)
        self._r = FluidPressure(fluid_pressure=3e5 * 8.04e-4 / 5.5e-4 + ATMOSPHERIC_PRESSURE)
        self._j = JointState(name=['cylinder'], position=[0.1])
        self._target = Float64(data=500.0)
        self._value = Float64()

    def _on_command(self, msg):
        t = time.perf_counter()
        if self.pending is not None:
            self.commands.append(t - self.pending)
            self.pending = None

    def sensors(self):
        """Publish one complete sensor set (one stamp); return the time after the last one."""
        if self.pending is not None:
            self.lost += 1          # the previous set was never answered
        stamp = self.node.get_clock().now().to_msg()
        for pub, msg in ((self.pub_h, self._h), (self.pub_r, self._r), (self.pub_j, self._j)):
            msg.header.stamp = stamp
            pub.publish(msg)
        self.pending = time.perf_counter()
        return self.pending

    def feed(self):
        self.sensors()
        self.pending = None
        self.pub_target.publish(self._target)

    def command(self, value):
        self._value.data = float(value)
        self.pub_u.publish(self._value)
        return time.perf_counter()


def _spin(executor, seconds, every=None, action=None):
    end = time.perf_counter() + seconds
    next_t = time.perf_counter()
    while True:
        now = time.perf_counter()
        if now >= end:
            return
        if action is not None and now >= next_t:
            action()
            next_t += every
            if next_t < now:        # fell behind: do not burst to catch up
                next_t = now + every
        wait = (next_t if action is not None else end) - time.perf_counter()
        executor.spin_once(timeout_sec=max(0.0, min(wait, 0.05)))


def _matched(executor, predicate, timeout=10.0):
    end = time.perf_counter() + timeout
    while not predicate() and time.perf_counter() < end:
        executor.spin_once(timeout_sec=0.05)


def _latency(executor, io, proc):
    try:
        _matched(executor, lambda: io.pub_j.get_subscription_count() > 0
                 and io.sub_command.get_publisher_count() > 0)
        _spin(executor, WARM_UP_SECONDS, PERIOD, io.sensors)
        _spin(executor, 0.05)
        io.commands.clear()
        io.pending, io.lost = None, 0
        _spin(executor, RUN_SECONDS, PERIOD, io.sensors)
        _spin(executor, 0.05)
        if io.pending is not None:
            io.lost += 1
            io.pending = None
    finally:
        _stop(proc)
    return dict(_percentiles(np.array(io.commands) * 1e3), lost=io.lost)


def _jitter(executor, io, proc, times):
    try:
        _spin(executor, WARM_UP_SECONDS, PERIOD, io.feed)
        times.clear()
        cpu0, wall0 = _cpu_seconds(proc.pid), time.perf_counter()
        _spin(executor, RUN_SECONDS, PERIOD, io.feed)
        cpu = (_cpu_seconds(proc.pid) - cpu0) / (time.perf_counter() - wall0)
    finally:
        _stop(proc)
    t = np.array(times)
    return _percentiles(np.abs(np.diff(t) - PERIOD) * 1e3), cpu


def bench_controller(executor, io):
    """Return latency, jitter and CPU figures of the controller node and of the bare echo."""
    out = {}
    out['latency_ms'] = _latency(executor, io, _start('controller',
                                                      extra={'lockstep': 'true'}))
    out['latency_floor_echo_ms'] = _latency(executor, io, _start_echo())
    out['jitter_ms'], out['controller_cpu_share'] = _jitter(
        executor, io, _start('controller'), io.states)
    ticks = []
    sub = io.node.create_subscription(io.Float64, 'echo_tick',
                                      lambda m: ticks.append(m.data), 100)
    try:
        out['jitter_floor_echo_ms'], out['echo_cpu_share'] = _jitter(
            executor, io, _start_echo('--timer'), ticks)
    finally:
        io.node.destroy_subscription(sub)
    return out


def bench_relay(executor, io, deadtime=0.3):
    """Return the relay's delay error, inside the relay and end to end."""
    proc = _start('deadtime_relay', deadtime=deadtime)
    try:
        _matched(executor, lambda: io.pub_u.get_subscription_count() > 0)
        _spin(executor, WARM_UP_SECONDS)
        sent = {}
        io.delays.clear()
        io.delayed.clear()
        counter = [0]

        def send():
            counter[0] += 1
            sent[float(counter[0])] = io.command(counter[0])
        _spin(executor, RUN_SECONDS, PERIOD, send)
        _spin(executor, deadtime + 0.3)
    finally:
        _stop(proc)
    internal = np.abs(np.array(io.delays) - deadtime) * 1e3
    e2e = [abs(t - sent[v] - deadtime) * 1e3 for t, v in io.delayed if v in sent]
    return {'relay_error_ms': _percentiles(internal), 'relay_end_to_end_error_ms':
            _percentiles(e2e)}


def bench_lockstep(duration=10.0, deadtime=0.3):
    """Return the lockstep real-time factor of an E3-like run (stabilizer, 0.3 s deadtime)."""
    from hydro_force_control.sim.scenario import Scenario
    from hydro_force_control.target import TargetProfile
    from hydro_force_control.tools import bringup
    scenario = replace(Scenario(), deadtime=deadtime, duration=duration, start_time=0.5,
                       target=TargetProfile.steps([0.0, 500.0, 800.0], [0.0, 0.5, 5.0]))
    stamps = []

    def progress(recorder):
        stamps[:] = [recorder.states[0][1], recorder.states[-1][1], len(recorder.states)]
    bringup.run({}, scenario, lockstep=True, progress=progress)
    wall = stamps[1] - stamps[0]
    return {'lockstep_real_time_factor': (stamps[2] - 1) * scenario.controller.period / wall,
            'lockstep_steps': stamps[2]}


def echo_main(argv):
    """
    Run the bare echo: the floor of the latency and jitter measurements.

    Subscribes the three sensor topics with the controller's lockstep QoS and publishes one
    ``valve_command`` per complete set (same stamp on all three), on a SingleThreadedExecutor;
    with ``--timer`` it instead runs a 100 Hz timer that publishes its node-clock time on
    ``echo_tick``, while still taking the sensors and the target (as the controller does).
    """
    import rclpy
    from hydro_force_control.ros.nodes.common import qos
    from rclpy.node import Node
    from sensor_msgs.msg import FluidPressure, JointState
    from std_msgs.msg import Float64
    rclpy.init(args=[])
    node = Node('bench_echo')
    timer_mode = '--timer' in argv
    stamps = {}
    out = Float64()
    pub = node.create_publisher(Float64, 'valve_command', qos('command'))
    pub_tick = node.create_publisher(Float64, 'echo_tick', qos('state'))

    def on(stream, msg):
        stamps[stream] = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if not timer_mode and len(stamps) == 3 and len(set(stamps.values())) == 1:
            stamps.clear()
            pub.publish(out)

    sensor_qos = qos('sensor' if timer_mode else 'sensor_lockstep')
    for stream, msg_type in (('head_pressure', FluidPressure), ('rod_pressure', FluidPressure),
                             ('joint_states', JointState)):
        node.create_subscription(msg_type, stream, lambda m, s=stream: on(s, m), sensor_qos)
    node.create_subscription(Float64, 'target_force', lambda m: None, qos('target'))
    if timer_mode:
        tick = Float64()

        def on_timer():
            tick.data = node.get_clock().now().nanoseconds * 1e-9
            pub_tick.publish(tick)
        node.create_timer(PERIOD, on_timer)
    return _spin_bare(node)


def _spin_bare(node):
    """Spin a bare floor node as the package's nodes spin (no QoS event handlers); return 0."""
    import rclpy
    from hydro_force_control.ros.nodes.common import drop_event_handlers
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    drop_event_handlers(node)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def ring_main(role, steps):
    """
    Run one bare process of the lockstep floor ring (``python -m bench.bench_ros ring ROLE``).

    The same topics, types, QoS and messages per step as the lockstep graph, with none of the
    work: ``plant`` publishes /clock, three sensors and a 12-value truth per step and steps on
    the k-th ``valve_command_delayed``; ``controller`` (sim time) answers each complete sensor
    set with ``valve_command`` and a 15-value state; ``relay`` (sim time) forwards each command.
    Default nodes (parameter services on) without QoS event handlers, like the package's nodes.
    """
    import rclpy
    from hydro_force_control.ros.nodes.common import qos
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import FluidPressure, JointState
    from std_msgs.msg import Float64, Float64MultiArray
    rclpy.init(args=[])
    sim = [Parameter('use_sim_time', value=role != 'plant')]
    node = Node(f'ring_{role}', parameter_overrides=sim)
    state = {'k': 0, 'commands': 0, 'started': False}
    if role == 'plant':
        pubs = [node.create_publisher(Clock, '/clock', qos('clock')),
                node.create_publisher(FluidPressure, 'head_pressure', qos('sensor_publisher')),
                node.create_publisher(FluidPressure, 'rod_pressure', qos('sensor_publisher')),
                node.create_publisher(JointState, 'joint_states', qos('sensor_publisher')),
                node.create_publisher(Float64MultiArray, 'plant/truth', qos('state'))]
        clock, head, rod = Clock(), FluidPressure(), FluidPressure()
        joint = JointState(name=['cylinder'], position=[0.0])
        truth = Float64MultiArray(data=[0.0] * 12)

        def step():
            ns = state['k'] * 10_000_000
            clock.clock.sec, clock.clock.nanosec = divmod(ns, 1_000_000_000)
            pubs[0].publish(clock)
            for pub, msg in ((pubs[1], head), (pubs[2], rod), (pubs[3], joint)):
                msg.header.stamp = clock.clock
                pub.publish(msg)
            pubs[4].publish(truth)

        def on_command(msg):
            state['commands'] += 1
            if state['started'] and state['commands'] >= state['k'] + 1 and state['k'] < steps:
                state['k'] += 1
                step()

        sub = node.create_subscription(Float64, 'valve_command_delayed', on_command,
                                       qos('command'))
        matched = [None]

        def watchdog():
            if state['started']:
                return
            if all(p.get_subscription_count() > 0 for p in pubs[1:]) \
                    and sub.get_publisher_count() > 0:
                matched[0] = matched[0] or time.monotonic()
                if time.monotonic() - matched[0] >= 1.0:
                    state['started'] = True
                    step()
        node.create_timer(0.05, watchdog)
    elif role == 'controller':
        pub_u = node.create_publisher(Float64, 'valve_command', qos('command'))
        pub_state = node.create_publisher(Float64MultiArray, 'controller/state', qos('state'))
        u, out = Float64(), Float64MultiArray(data=[0.0] * 15)
        stamps = {}

        def on(stream, msg):
            stamps[stream] = (msg.header.stamp.sec, msg.header.stamp.nanosec)
            if len(stamps) == 3 and len(set(stamps.values())) == 1:
                sec, nanosec = stamps.popitem()[1]
                stamps.clear()
                pub_u.publish(u)
                out.data[0] = sec + nanosec * 1e-9
                pub_state.publish(out)
        for stream, msg_type in (('head_pressure', FluidPressure),
                                 ('rod_pressure', FluidPressure), ('joint_states', JointState)):
            node.create_subscription(msg_type, stream, lambda m, s=stream: on(s, m),
                                     qos('sensor_lockstep'))
    else:
        pub = node.create_publisher(Float64, 'valve_command_delayed', qos('command'))
        node.create_subscription(Float64, 'valve_command', pub.publish, qos('command'))
    return _spin_bare(node)


def bench_lockstep_floor(steps=1000):
    """Return the real-time factor of the bare lockstep ring (:func:`ring_main`) + recorder."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray
    context = Context()
    rclpy.init(context=context, args=[])
    executor = SingleThreadedExecutor(context=context)
    from rclpy.node import Node
    node = Node('ring_recorder', context=context)
    executor.add_node(node)
    reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    states, truths = [], []
    node.create_subscription(Float64MultiArray, 'controller/state',
                             lambda m: states.append(time.monotonic()), reliable)
    node.create_subscription(Float64MultiArray, 'plant/truth',
                             lambda m: truths.append(list(m.data)), reliable)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    procs = [subprocess.Popen([sys.executable, '-m', 'bench.bench_ros', 'ring', role,
                               str(steps)], env=os.environ.copy(), cwd=root,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for role in ('controller', 'relay', 'plant')]
    try:
        end = time.monotonic() + 60.0
        while len(states) < steps and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    finally:
        for p in procs:
            _stop(p)
        executor.remove_node(node)
        node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=context)
    wall = states[-1] - states[0] if len(states) > 1 else float('nan')
    return {'lockstep_floor_ring_real_time_factor': (len(states) - 1) * PERIOD / wall,
            'lockstep_floor_ring_steps': len(states)}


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
    load0 = os.getloadavg()[0]
    try:
        results = bench_controller(executor, io)
        results.update(bench_relay(executor, io))
    finally:
        executor.remove_node(io.node)
        io.node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=context)
    results.update(bench_lockstep())
    results.update(bench_lockstep_floor())
    results['load_average_1min'] = (load0 + os.getloadavg()[0]) / 2.0
    print('ROS benchmarks (goals: latency p99 < 2 ms, jitter p99 < 1 ms, relay p99 < 1 ms, '
          'lockstep >= 10x)')
    for key, value in results.items():
        if isinstance(value, dict):
            extra = f', lost {value["lost"]}' if 'lost' in value else ''
            print(f'  {key:28s} p50 {value["p50"]:.3f}  p99 {value["p99"]:.3f}  '
                  f'(n={value["n"]}{extra})')
        else:
            print(f'  {key:28s} {value:.3f}')
    print(f'  ({os.cpu_count()} cores; the load average includes whatever else runs here)')
    return results


if __name__ == '__main__':
    if sys.argv[1:2] == ['echo']:
        sys.exit(echo_main(sys.argv[2:]))
    if sys.argv[1:2] == ['ring']:
        sys.exit(ring_main(sys.argv[2], int(sys.argv[3])))
    main()
