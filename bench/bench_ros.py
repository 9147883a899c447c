"""
ROS benchmarks: latency, loop jitter (quiet, loaded), relay delay error, CPU, lockstep speed.

Run with ``python -m bench ros`` (``make bench`` sets the ROS environment). Each figure comes
from real node processes over Fast DDS on this machine and is printed next to its floor: the
same measurement of a bare rclpy process (``python -m bench.bench_ros echo`` / ``ring``: same
topics, QoS, messages and executor, no work), with the ratio, the goal and the load average
(:mod:`bench.report`):

* sensor-to-command latency: the controller in ``lockstep`` (sensor-triggered) mode, from the
  publication of a complete sensor set (after its third publish) to the arrival of its
  ``valve_command`` in the bench process. One set per 10 ms and one command per set, so each
  command is paired with the set it answers; a set not answered before the next one is sent
  counts as lost (reported), never paired with a later command;
* loop period error: the controller's own tick times (``~/state`` t, taken first thing in the
  timer callback) at 100 Hz, minus 10 ms, while it is fed sensors and a target at 100 Hz;
* both again under a background load of ``LOAD_CORES`` (``BackgroundLoad``: busy loops in
  child processes that end by themselves after the measurement, so the bench's own load is
  bounded in time; the machine's other load comes on top and is printed), and once more with
  the node (and its floor, and the bench process itself) at SCHED_FIFO priority
  ``RT_PRIORITY`` (what ``chrt -f 50`` or a launch prefix gives a node on a rig; only where
  this process may raise a priority);
* relay delay error: ``~/measured_delay`` minus ``deadtime`` (inside the relay) and the
  end-to-end error seen by the bench (two DDS hops and the bench's own executor included);
* controller CPU share: utime + stime of the controller process over the jitter run;
* lockstep real-time factor (simulated seconds per wall second, and the CPU time of all its
  processes per step) of ``bringup`` on each runtime candidate: three node processes on the
  SingleThreadedExecutor, on the EventsExecutor with rmw's asynchronous publication and with
  synchronous publication (the default), the nodes in one process (``--single-process``);
  each beside the bare ring on the same runtime. The ring as lockstep ran before (``/clock``
  in the controller and relay, SingleThreadedExecutor, asynchronous publication) shows what
  the changes together are worth on bare messaging.

Every percentile is printed with its sample count. The bench process is one of the processes
sharing the machine's cores: its publishing, receiving and timestamping are part of each
end-to-end figure, which is why the echo floor is measured the same way.
"""

from dataclasses import replace
import glob
import os
import resource
import signal
import subprocess
import sys
import time

from bench.report import figure, LoadWatch, percentiles
from bench.timing import cpu_seconds, stop
from hydro_force_control.control_loop import STATE_FIELDS
from hydro_force_control.ros.nodegraph import NODES, ros_arguments
from hydro_force_control.sensing import ATMOSPHERIC_PRESSURE
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RUN_SECONDS = 10.0
WARM_UP_SECONDS = 2.0
PERIOD = 0.01
# Background load of the "under load" figures: this many cores' worth of busy loops.
LOAD_CORES = 1.5
LOCKSTEP_STEPS = 1000
GOAL_LATENCY = ('p99 < 2 ms', lambda v: v < 2.0)
GOAL_JITTER = ('p99 < 1 ms', lambda v: v < 1.0)
GOAL_RELAY = ('p99 < 1 ms', lambda v: v < 1.0)
GOAL_LOCKSTEP = ('>= 10x (goal 20x)', lambda v: v >= 10.0)
# No bare process holds a command for a deadtime: the error is against the deadtime itself.
RELAY_FLOOR_REASON = 'the error is measured against the deadtime itself (0 is the floor)'


def _env(**extra):
    env = os.environ.copy()
    env.update({k: v for k, v in extra.items() if v is not None})
    return env


# SCHED_FIFO priority of the "real-time priority" figures (what `chrt -f 50` gives a node).
RT_PRIORITY = 50


def real_time_priority_allowed():
    """Return True when this process may give a child SCHED_FIFO (root or CAP_SYS_NICE)."""
    try:
        pid = os.fork()
    except OSError:
        return False
    if pid == 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(RT_PRIORITY))
            os._exit(0)
        except OSError:
            os._exit(1)
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status) == 0


def _preexec(rt):
    if not rt:
        return None

    def setup():
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(RT_PRIORITY))
    return setup


class OwnPriority:
    """
    Give every thread of this process SCHED_FIFO ``RT_PRIORITY`` for a while (a context).

    The bench is the other end of every measurement (it publishes the sensors and takes the
    command's arrival time), so under load it needs the priority as much as the node does.
    """

    def __enter__(self):
        self.threads = [int(t) for t in os.listdir('/proc/self/task')]
        for tid in self.threads:
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(RT_PRIORITY))
            except OSError:
                pass
        return self

    def __exit__(self, *exc):
        for tid in self.threads:
            try:
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
            except OSError:
                pass
        return False


def _start(name, env=None, rt=False, **arguments):
    entry = next(e for e in NODES if e.name == name)
    args = ros_arguments(entry, {k: str(v) for k, v in arguments.items() if k != 'extra'})
    for k, v in arguments.get('extra', {}).items():
        args += ['-p', f'{name}:{k}:={v}']
    return subprocess.Popen([sys.executable, '-m', entry.module] + args,
                            env=env or os.environ.copy(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, preexec_fn=_preexec(rt))


def _start_echo(*flags, rt=False):
    return subprocess.Popen([sys.executable, '-m', 'bench.bench_ros', 'echo', *flags],
                            env=os.environ.copy(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, cwd=ROOT, preexec_fn=_preexec(rt))


def _children_cpu_seconds():
    # utime + stime of this process and of its running children (not of exited ones).
    pids = []
    for path in glob.glob(f'/proc/{os.getpid()}/task/*/children'):
        try:
            with open(path) as f:
                pids += [int(x) for x in f.read().split()]
        except OSError:
            pass
    me = resource.getrusage(resource.RUSAGE_SELF)
    return me.ru_utime + me.ru_stime + sum(cpu_seconds(p) for p in pids)


class BackgroundLoad:
    """
    ``cores`` worth of busy loops in child processes for at most ``seconds`` (a context).

    Each child alternates 7.5 ms of spinning and 2.5 ms of sleep (75 % of a core) and exits by
    itself at its deadline, so the load ends even if the bench is killed.
    """

    CODE = ('import sys, time\n'
            'end = time.monotonic() + float(sys.argv[1]); duty = float(sys.argv[2])\n'
            'while time.monotonic() < end:\n'
            '    t = time.monotonic()\n'
            '    while time.monotonic() - t < 0.01 * duty:\n'
            '        pass\n'
            '    time.sleep(0.01 * (1.0 - duty))\n')

    def __init__(self, cores=LOAD_CORES, seconds=60.0):
        self.cores = cores
        self.seconds = seconds
        self.procs = []

    def __enter__(self):
        n = max(1, int(np.ceil(self.cores / 0.75)))
        duty = self.cores / n
        self.procs = [subprocess.Popen([sys.executable, '-c', self.CODE, str(self.seconds),
                                        str(duty)]) for _ in range(n)]
        time.sleep(1.0)     # let the load average start to see it
        return self

    def __exit__(self, *exc):
        for p in self.procs:
            p.kill()
            p.wait()
        return False


class _Io:
    def __init__(self, context):
        from hydro_force_control.ros.nodes.qos_watch import drop_event_handlers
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
        from hydro_force_control.ros.nodes.topics import qos    # target: transient local
        self.pub_target = self.node.create_publisher(Float64, 'target_force', qos('target'))
        self.commands, self.states, self.delays, self.delayed, self.ticks = [], [], [], [], []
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
        self.node.create_subscription(Float64, 'echo_tick', lambda m: self.ticks.append(m.data),
                                      q)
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
        stop(proc)
    return dict(percentiles(np.array(io.commands) * 1e3), lost=io.lost)


def _jitter(executor, io, proc, times):
    try:
        _spin(executor, WARM_UP_SECONDS, PERIOD, io.feed)
        times.clear()
        cpu0, wall0 = cpu_seconds(proc.pid), time.perf_counter()
        _spin(executor, RUN_SECONDS, PERIOD, io.feed)
        cpu = (cpu_seconds(proc.pid) - cpu0) / (time.perf_counter() - wall0)
    finally:
        stop(proc)
    t = np.array(times)
    return percentiles(np.abs(np.diff(t) - PERIOD) * 1e3), cpu


def bench_controller(executor, io, label='', rt=False, suffix=''):
    """
    Report latency, jitter and CPU figures of the controller node beside the bare echo.

    ``rt``: the node and the echo run with SCHED_FIFO priority ``RT_PRIORITY``; ``suffix``
    ends the figure ids (``ros.latency{suffix}``).
    """
    out = {}
    load = LoadWatch()
    out['latency_ms'] = _latency(executor, io, _start('controller', rt=rt,
                                                      extra={'lockstep': 'true'}))
    out['latency_floor_echo_ms'] = _latency(executor, io, _start_echo('--events', rt=rt))
    figure(f'ros.latency{suffix}', f'sensor-to-command latency{label}', out['latency_ms'],
           ' ms', out['latency_floor_echo_ms'], GOAL_LATENCY, load.mean(),
           floor_label='bare echo')
    load = LoadWatch()
    out['jitter_ms'], out['controller_cpu_share'] = _jitter(
        executor, io, _start('controller', rt=rt), io.states)
    out['jitter_floor_echo_ms'], out['echo_cpu_share'] = _jitter(
        executor, io, _start_echo('--timer', rt=rt), io.ticks)
    load = load.mean()
    figure(f'ros.jitter{suffix}', f'loop period error at 100 Hz{label}', out['jitter_ms'],
           ' ms', out['jitter_floor_echo_ms'], GOAL_JITTER, load, floor_label='bare timer')
    figure(f'ros.controller_cpu{suffix}', f'controller CPU share{label}',
           100 * out['controller_cpu_share'], ' % of one core', 100 * out['echo_cpu_share'],
           None, load, floor_label='bare timer')
    return out


def bench_relay(executor, io, deadtime=0.3):
    """Print the relay's delay error, inside the relay and end to end."""
    load = LoadWatch()
    proc = _start('deadtime_relay', deadtime=deadtime)
    try:
        _matched(executor, lambda: io.pub_u.get_subscription_count() > 0)
        _spin(executor, WARM_UP_SECONDS)
        sent = {}
        io.delays.clear()
        io.delayed.clear()
        counter = [0]

        def send():
            # Unique values inside [-1, 1]: the relay clamps anything outside to +-1.
            counter[0] += 1
            value = counter[0] * 1e-5
            sent[value] = io.command(value)
        _spin(executor, RUN_SECONDS, PERIOD, send)
        _spin(executor, deadtime + 0.3)
    finally:
        stop(proc)
    internal = percentiles(np.abs(np.array(io.delays) - deadtime) * 1e3)
    e2e = percentiles([abs(t - sent[v] - deadtime) * 1e3 for t, v in io.delayed if v in sent])
    load = load.mean()
    figure('ros.relay_error', 'relay delay error, inside the relay', internal, ' ms',
           goal=GOAL_RELAY, load=load, floor_reason=RELAY_FLOOR_REASON)
    figure('ros.relay_error_end_to_end', 'relay delay error, end to end (2 DDS hops and the '
           "bench's executor)", e2e, ' ms', load=load, floor_reason=RELAY_FLOOR_REASON)
    return {'relay_error_ms': internal, 'relay_end_to_end_error_ms': e2e}


class _Environment:
    """Set environment variables (None: unset) for a while; put them back after (a context)."""

    def __init__(self, **values):
        self.values = values

    def __enter__(self):
        self.saved = {k: os.environ.get(k) for k in self.values}
        for k, v in self.values.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        return self

    def __exit__(self, *exc):
        for k, v in self.saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        return False


def lockstep_factor(executor_kind=None, single_process=False, steps=LOCKSTEP_STEPS,
                    deadtime=0.3, publication=None):
    """
    Return (real-time factor, CPU ms per step) of a lockstep ``bringup`` run (E3-like).

    Measured from the first ``~/state`` to the last, with the CPU time of bringup and its node
    processes over the same span. ``executor_kind`` sets ``HFC_EXECUTOR`` for the run,
    ``publication`` ``RMW_FASTRTPS_PUBLICATION_MODE`` (default: bringup's, synchronous).
    """
    from hydro_force_control.sim.scenario import Scenario
    from hydro_force_control.target import TargetProfile
    from hydro_force_control.tools import bringup_engine
    duration = steps * PERIOD
    scenario = replace(Scenario(), deadtime=deadtime, duration=duration, start_time=0.5,
                       target=TargetProfile.steps([0.0, 500.0, 800.0], [0.0, 0.5, 5.0]))
    marks = {}

    def progress(recorder):
        n = recorder.states.count
        if n >= 1 and 'first' not in marks:
            marks['first'] = (time.monotonic(), n, _children_cpu_seconds())
        if n >= steps - 10 and 'last' not in marks:
            marks['last'] = (time.monotonic(), n, _children_cpu_seconds())
    with _Environment(HFC_EXECUTOR=executor_kind, RMW_FASTRTPS_PUBLICATION_MODE=publication):
        bringup_engine.run({}, scenario, lockstep=True, progress=progress,
                           single_process=single_process)
    (t0, n0, c0), (t1, n1, c1) = marks['first'], marks['last']
    return (n1 - n0) * PERIOD / (t1 - t0), (c1 - c0) / (n1 - n0) * 1e3


def echo_main(argv):
    """
    Run the bare echo: the floor of the latency and jitter measurements.

    Subscribes the three sensor topics with the controller's lockstep QoS and publishes one
    ``valve_command`` per complete set (same stamp on all three), on the controller's lockstep
    executor (``--events``) or the SingleThreadedExecutor; with ``--timer`` it instead runs a
    100 Hz timer that publishes its node-clock time on ``echo_tick``, while still taking the
    sensors and the target (as the real-time controller does, on the SingleThreadedExecutor).
    """
    import rclpy
    from hydro_force_control.ros.nodes.topics import qos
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
    return _spin_bare([node], 'events' if '--events' in argv else 'single_threaded')


def _spin_bare(nodes, kind):
    """Spin bare floor nodes as the package's nodes spin (no QoS event handlers); return 0."""
    import rclpy
    from hydro_force_control.ros.nodes.executors import add_to_executor, make_executor, spin_once
    from hydro_force_control.ros.nodes.qos_watch import drop_event_handlers
    from rclpy.executors import ExternalShutdownException
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *a: stop.append(1))
    executor = make_executor(kind)
    for node in nodes:
        drop_event_handlers(node)
        add_to_executor(executor, kind, node)
    try:
        while not stop and rclpy.ok():
            spin_once(executor, 0.05)
    except ExternalShutdownException:
        pass
    finally:
        for node in nodes:
            executor.remove_node(node)
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def ring_nodes(roles, steps, clock):
    """
    Return the bare nodes of the lockstep floor ring for ``roles`` (plant, controller, relay).

    The same topics, types, QoS and messages per step as the lockstep graph, with none of the
    work: ``plant`` publishes /clock, three sensors and a 12-value truth per step and steps on
    the k-th ``valve_command_delayed`` (or after 1 s without it); ``controller`` answers each
    complete sensor set with ``valve_command`` and a 15-value state; ``relay`` forwards each
    command. With ``clock`` the controller and relay run on sim time (a /clock subscription
    each, as lockstep was before). Default nodes (parameter services on).
    """
    from hydro_force_control.ros.nodes.topics import qos
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import FluidPressure, JointState
    from std_msgs.msg import Float64, Float64MultiArray
    nodes = []
    for role in roles:
        sim = [Parameter('use_sim_time', value=clock and role != 'plant')]
        node = Node(f'ring_{role}', parameter_overrides=sim)
        nodes.append(node)
        if role == 'plant':
            _ring_plant(node, steps, qos, Clock, FluidPressure, JointState, Float64,
                        Float64MultiArray)
        elif role == 'controller':
            pub_u = node.create_publisher(Float64, 'valve_command', qos('command'))
            pub_state = node.create_publisher(Float64MultiArray, 'controller/state',
                                              qos('state'))
            u, out = Float64(), Float64MultiArray(data=[0.0] * 15)
            stamps = {}

            def on(stream, msg, stamps=stamps, pub_u=pub_u, pub_state=pub_state, u=u,
                   out=out):
                stamps[stream] = (msg.header.stamp.sec, msg.header.stamp.nanosec)
                if len(stamps) == 3 and len(set(stamps.values())) == 1:
                    sec, nanosec = stamps.popitem()[1]
                    stamps.clear()
                    pub_u.publish(u)
                    out.data[0] = sec + nanosec * 1e-9
                    pub_state.publish(out)
            for stream, msg_type in (('head_pressure', FluidPressure),
                                     ('rod_pressure', FluidPressure),
                                     ('joint_states', JointState)):
                node.create_subscription(msg_type, stream, lambda m, s=stream: on(s, m),
                                         qos('sensor_lockstep'))
        else:
            pub = node.create_publisher(Float64, 'valve_command_delayed', qos('command'))
            node.create_subscription(Float64, 'valve_command', pub.publish, qos('command'))
    return nodes


def _ring_plant(node, steps, qos, Clock, FluidPressure, JointState, Float64, Float64MultiArray):
    state = {'k': 0, 'commands': 0, 'started': False, 'last': (0, time.monotonic())}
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

    def advance():
        state['k'] += 1
        if state['k'] <= steps:
            step()

    def on_command(msg):
        state['commands'] += 1
        if state['started'] and state['commands'] >= state['k'] + 1:
            advance()

    sub = node.create_subscription(Float64, 'valve_command_delayed', on_command, qos('command'))
    matched = [None]

    def watchdog():
        now = time.monotonic()
        if state['started']:
            # A command lost to discovery (published before a match): step on, as the plant's
            # lockstep_timeout does, so that the ring cannot stall.
            if state['k'] == state['last'][0] and now - state['last'][1] > 1.0 \
                    and state['k'] <= steps:
                state['commands'] = state['k'] + 1
                advance()
            if state['k'] != state['last'][0]:
                state['last'] = (state['k'], now)
            return
        if all(p.get_subscription_count() > 0 for p in pubs[1:]) \
                and sub.get_publisher_count() > 0:
            matched[0] = matched[0] or now
            if now - matched[0] >= 1.0:
                state['started'] = True
                state['last'] = (0, now)
                step()
    node.create_timer(0.05, watchdog)


def ring_main(argv):
    """
    Run processes of the bare lockstep ring (``python -m bench.bench_ros ring ROLES STEPS``).

    ``ROLES``: ``plant``, ``controller``, ``relay`` or several joined by ``+`` (one process,
    one executor); then ``--events`` (EventsExecutor) and ``--clock`` (see :func:`ring_nodes`).
    """
    import rclpy
    roles, steps = argv[0].split('+'), int(argv[1])
    rclpy.init(args=[])
    nodes = ring_nodes(roles, steps, '--clock' in argv)
    return _spin_bare(nodes, 'events' if '--events' in argv else 'single_threaded')


def ring_factor(events, clock, single_process, steps=LOCKSTEP_STEPS, publication='SYNCHRONOUS'):
    """
    Return (real-time factor, CPU ms per step) of the bare ring with this process's recorder.

    ``publication``: ``RMW_FASTRTPS_PUBLICATION_MODE`` of the ring and its recorder.
    """
    with _Environment(RMW_FASTRTPS_PUBLICATION_MODE=publication):
        return _ring_factor(events, clock, single_process, steps)


def _ring_factor(events, clock, single_process, steps):
    import rclpy
    from hydro_force_control.ros.nodes.executors import add_to_executor, make_executor
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray
    kind = 'events' if events else 'single_threaded'
    context = Context()
    rclpy.init(context=context, args=[])
    executor = make_executor(kind, context)
    node = Node('ring_recorder', context=context)
    reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    marks = {}

    def on_state(msg):
        # By step index (the state's t), not by count: the first states can be published
        # before this subscription has matched the controller's publisher.
        k = round(msg.data[0] / PERIOD)
        if 'first' not in marks:
            marks['first'] = (time.monotonic(), k, _children_cpu_seconds())
        elif k >= steps - 10 and 'last' not in marks:
            marks['last'] = (time.monotonic(), k, _children_cpu_seconds())
    node.create_subscription(Float64MultiArray, 'controller/state', on_state, reliable)
    node.create_subscription(Float64MultiArray, 'plant/truth', lambda m: None, reliable)
    add_to_executor(executor, kind, node)
    flags = (['--events'] if events else []) + (['--clock'] if clock else [])
    groups = ['controller+relay+plant'] if single_process else ['controller', 'relay', 'plant']
    procs = [subprocess.Popen([sys.executable, '-m', 'bench.bench_ros', 'ring', g, str(steps),
                               *flags], env=os.environ.copy(), cwd=ROOT,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for g in groups]
    try:
        end = time.monotonic() + 120.0
        while 'last' not in marks and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    finally:
        for p in procs:
            stop(p)
        executor.remove_node(node)
        node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=context)
    if 'last' not in marks:
        return float('nan'), float('nan')
    (t0, k0, c0), (t1, k1, c1) = marks['first'], marks['last']
    return (k1 - k0) * PERIOD / (t1 - t0), (c1 - c0) / (k1 - k0) * 1e3


LOCKSTEP_CANDIDATES = (
    # figure id, label, bringup (executor, single process, publication mode),
    # floor ring (events, /clock, single process, publication mode)
    ('single_threaded', '3 node processes, SingleThreadedExecutor',
     ('single_threaded', False, None), (False, False, False, 'SYNCHRONOUS')),
    ('events_async', '3 node processes, EventsExecutor, asynchronous publication (rmw default)',
     (None, False, 'ASYNCHRONOUS'), (True, False, False, 'ASYNCHRONOUS')),
    ('events', '3 node processes, EventsExecutor, synchronous publication (the default)',
     (None, False, None), (True, False, False, 'SYNCHRONOUS')),
    ('single_process', '`bringup --single-process`, EventsExecutor, synchronous',
     (None, True, None), (True, False, True, 'SYNCHRONOUS')),
)


def bench_lockstep():
    """Report the lockstep real-time factor of each runtime candidate beside its bare ring."""
    out = {}
    load = LoadWatch()
    before = ring_factor(events=False, clock=True, single_process=False,
                         publication='ASYNCHRONOUS')
    figure('ros.lockstep_ring_before', 'lockstep bare ring as the runtime was before (3 '
           'processes, SingleThreadedExecutor, /clock in controller and relay, asynchronous '
           'publication)', before[0], 'x', load=load.mean(),
           floor_reason='it is a bare ring: the floor of the old runtime',
           note=f'CPU per step {before[1]:.2f} ms')
    out['ring_before'] = before
    for fid, label, (kind, single, mode), (events, clock, ring_single, ring_mode) \
            in LOCKSTEP_CANDIDATES:
        load = LoadWatch()
        factor, cpu = lockstep_factor(kind, single, publication=mode)
        floor, floor_cpu = ring_factor(events, clock, ring_single, publication=ring_mode)
        figure(f'ros.lockstep_{fid}', f'lockstep, {label}', factor, 'x', floor, GOAL_LOCKSTEP,
               load.mean(), f'CPU per step {cpu:.2f} ms (floor {floor_cpu:.2f} ms)',
               floor_label='bare ring, same runtime')
        out[label] = {'factor': factor, 'cpu_ms': cpu, 'floor': floor, 'floor_cpu_ms': floor_cpu}
    return out


def main():
    """Run every ROS benchmark and print the figures; return them as a dict."""
    import rclpy
    from hydro_force_control.ros.nodes.executors import add_to_executor, make_executor
    from rclpy.context import Context
    print(f'ROS benchmarks ({os.cpu_count()} cores; each line: figure | floor: a bare rclpy '
          'process doing the same messaging | ratio to the floor | goal | 1-min load average)',
          flush=True)
    context = Context()
    rclpy.init(context=context, args=[])
    executor = make_executor('events', context)
    io = _Io(context)
    add_to_executor(executor, 'events', io.node)
    results = {}
    try:
        results['quiet'] = bench_controller(executor, io)
        seconds = 4 * (RUN_SECONDS + WARM_UP_SECONDS) + 20.0
        with BackgroundLoad(LOAD_CORES, seconds=seconds):
            results['loaded'] = bench_controller(executor, io, f' (+{LOAD_CORES:g} cores load)',
                                                 suffix='_loaded')
        if real_time_priority_allowed():
            with BackgroundLoad(LOAD_CORES, seconds=seconds), OwnPriority():
                results['loaded_rt'] = bench_controller(
                    executor, io, f' (+{LOAD_CORES:g} cores load, SCHED_FIFO {RT_PRIORITY})',
                    rt=True, suffix='_loaded_rt')
        else:
            print('  (no SCHED_FIFO figures: this process may not raise a priority)')
        results.update(bench_relay(executor, io))
    finally:
        executor.remove_node(io.node)
        io.node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=context)
    results['lockstep'] = bench_lockstep()
    return results


if __name__ == '__main__':
    if sys.argv[1:2] == ['echo']:
        sys.exit(echo_main(sys.argv[2:]))
    if sys.argv[1:2] == ['ring']:
        sys.exit(ring_main(sys.argv[2:]))
    main()
