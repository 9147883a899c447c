"""
Bag benchmarks: record throughput without loss, play memory, offline replay speed.

Run with ``python -m bench.bench_bag`` (``make bench`` sets the ROS environment).

* record throughput: ``bag record`` (a separate process, raw subscriptions, reliable) records
  the package's eight 100 Hz topics published by this process at 1x, 10x, 20x and 40x their
  rates for a few seconds; printed: messages/s offered and recorded, and the loss (goal: none
  at 20x);
* play memory: a one-hour bag of the package's topics (eight at 100 Hz and three nodes'
  ``/diagnostics`` at 1 Hz, 2.9 million messages, written with the package's writer) played
  by ``bag play`` (a separate process, as fast as it can publish) for ``PLAY_SECONDS``; printed:
  its resident memory (VmRSS) over time and at its peak (goal: < 150 MB), and how far it got;
* offline replay speed: a simulated 22 s E3 run written as a bag (sensors, target, state),
  decoded (:class:`recording.Recording`) and replayed from the state topic (exact) and from the
  sensor topics; printed: recorded seconds per wall second;
* record in simulated time: a lockstep ``bringup --single-process --record`` run of E3 beside
  the same run unrecorded (the floor); printed: the real-time factors and the messages missing.

The record and play figures have floors where a bare version exists (the play memory: a bare
rclpy process); a count of lost messages has 0 as its floor.
"""

from dataclasses import replace
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

from bench.report import figure, LoadWatch
from bench.timing import bare_rclpy_rss, rss_mib
from hydro_force_control.bag import recording, replay, storage
from hydro_force_control.control_loop import STATE_FIELDS
from hydro_force_control.ros import interfaces
from hydro_force_control.ros.interfaces import TRUTH_FIELDS
from hydro_force_control.sensing import gauge_to_absolute
from hydro_force_control.sim.scenario import Scenario
from hydro_force_control.sim.simulation import simulate
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PLAY_SECONDS = 30.0
HOUR = 3600
RECORD_SECONDS = 3.0
TOPIC_RATE = 100.0
SPEEDUPS = (1, 10, 20, 40)


def _publishers(node):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import FluidPressure, JointState
    from std_msgs.msg import Float64, Float64MultiArray
    q = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    p = FluidPressure(fluid_pressure=101325.0)
    j = JointState(name=['cylinder'], position=[0.1])
    st = Float64MultiArray(data=[0.5] * len(STATE_FIELDS))
    tr = Float64MultiArray(data=[0.5] * len(TRUTH_FIELDS))
    f = Float64(data=0.1)
    return [(node.create_publisher(FluidPressure, 'head_pressure', q), p),
            (node.create_publisher(FluidPressure, 'rod_pressure', q), p),
            (node.create_publisher(JointState, 'joint_states', q), j),
            (node.create_publisher(Float64MultiArray, 'controller/state', q), st),
            (node.create_publisher(Float64MultiArray, 'plant/truth', q), tr),
            (node.create_publisher(Float64, 'valve_command', q), f),
            (node.create_publisher(Float64, 'valve_command_delayed', q), f),
            (node.create_publisher(Float64, 'target_force', q), f)]


def record_throughput():
    """Print messages/s recorded without loss at multiples of the package's topic rates."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    context = Context()
    rclpy.init(context=context, args=[])
    node = Node('bench_bag_talker', context=context)
    pubs = _publishers(node)
    tmp = tempfile.mkdtemp(prefix='hfc_bench_bag_')
    try:
        for speed in SPEEDUPS:
            out = Path(tmp) / f'x{speed}'
            load = LoadWatch()
            proc = subprocess.Popen(
                [sys.executable, '-m', 'hydro_force_control.tools.bag', 'record', '-o',
                 str(out), '--params-node', ''], env=os.environ.copy(),
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            end = time.monotonic() + 15.0
            while time.monotonic() < end and not all(
                    p.get_subscription_count() > 0 for p, _ in pubs):
                time.sleep(0.05)
            time.sleep(0.5)
            period = 1.0 / (TOPIC_RATE * speed)
            sent = 0
            t0 = time.monotonic()
            next_t = t0
            while time.monotonic() - t0 < RECORD_SECONDS:
                for p, m in pubs:
                    p.publish(m)
                sent += len(pubs)
                next_t += period
                delay = next_t - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            wall = time.monotonic() - t0
            time.sleep(1.0)
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=30)
            info = storage.bag_info(out)
            got = sum(c for t, (_, c) in info['topics'].items()
                      if t in interfaces.PACKAGE_TOPICS and t != '/diagnostics')
            note = (f'offered {sent / wall:.0f} msg/s, recorded {got / wall:.0f} msg/s, '
                    f'lost {sent - got} of {sent}')
            goal = ('no loss at 20x', lambda v: v == 0) if speed == 20 else None
            figure(f'bag.record_{speed}x', f'`bag record`, the 8 topics at {speed}x their '
                   'rates', sent - got, ' messages lost', goal=goal, load=load.mean(),
                   note=note, floor_reason='a loss is counted: 0 is the floor')
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        import shutil
        shutil.rmtree(tmp, ignore_errors=True)


def write_hour_bag(path, seconds=HOUR):
    """Write ``seconds`` of the package's topics at their rates; return the message count."""
    ts = storage.typestore()
    T = ts.types
    w = storage.BagWriter(path)
    layout = T['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0)

    def header(ns):
        return T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](
            sec=ns // 10 ** 9, nanosec=ns % 10 ** 9), frame_id='')
    # One message per topic, serialized once (playing does not look inside).
    samples = {
        '/head_pressure': ('sensor_msgs/msg/FluidPressure', T['sensor_msgs/msg/FluidPressure'](
            header=header(0), fluid_pressure=401325.0, variance=0.0)),
        '/rod_pressure': ('sensor_msgs/msg/FluidPressure', T['sensor_msgs/msg/FluidPressure'](
            header=header(0), fluid_pressure=540000.0, variance=0.0)),
        '/joint_states': ('sensor_msgs/msg/JointState', T['sensor_msgs/msg/JointState'](
            header=header(0), name=['cylinder'], position=np.array([0.1]),
            velocity=np.array([]), effort=np.array([]))),
        '/target_force': ('std_msgs/msg/Float64', T['std_msgs/msg/Float64'](data=500.0)),
        '/valve_command': ('std_msgs/msg/Float64', T['std_msgs/msg/Float64'](data=0.01)),
        '/valve_command_delayed': ('std_msgs/msg/Float64', T['std_msgs/msg/Float64'](data=0.0)),
        '/controller/state': ('std_msgs/msg/Float64MultiArray',
                              T['std_msgs/msg/Float64MultiArray'](
                                  layout=layout, data=np.full(len(STATE_FIELDS), 0.5))),
        '/plant/truth': ('std_msgs/msg/Float64MultiArray', T['std_msgs/msg/Float64MultiArray'](
            layout=layout, data=np.full(len(TRUTH_FIELDS), 0.5))),
    }
    diagnostic = ts.serialize_cdr(T['diagnostic_msgs/msg/DiagnosticArray'](
        header=header(0), status=[T['diagnostic_msgs/msg/DiagnosticStatus'](
            level=0, name='hydro_force_control: controller', message='controlling',
            hardware_id='/controller', values=[T['diagnostic_msgs/msg/KeyValue'](
                key=f'key_{i}', value='0.5') for i in range(20)])]),
        'diagnostic_msgs/msg/DiagnosticArray')
    data = {}
    for topic, (msgtype, msg) in samples.items():
        w.add_topic(topic, msgtype, [storage.make_qos()])
        data[topic] = ts.serialize_cdr(msg, msgtype)
    w.add_topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', [storage.make_qos()])
    n = 0
    t0 = 10 ** 9
    for k in range(int(seconds * TOPIC_RATE)):
        ns = t0 + k * 10_000_000
        for topic, raw in data.items():
            w.write(topic, ns, raw)
        n += len(data)
        if k % int(TOPIC_RATE) == 0:
            for _ in range(3):
                w.write('/diagnostics', ns, diagnostic)
            n += 3
        if k % int(TOPIC_RATE) == 0:
            w.flush()     # one chunk per second, as the recorder writes them
    w.close()
    return n


def play_memory(seconds=PLAY_SECONDS):
    """
    Report the resident memory of ``bag play`` playing a one-hour bag for ``seconds``.

    Floor: the peak RSS of a bare rclpy process (:func:`bench.timing.bare_rclpy_rss`).
    """
    with tempfile.TemporaryDirectory(prefix='hfc_bench_play_') as tmp:
        path = Path(tmp) / 'hour'
        t0 = time.monotonic()
        n = write_hour_bag(path)
        size = sum(p.stat().st_size for p in path.iterdir()) / 2 ** 20
        print(f'one-hour bag: {n} messages, {size:.0f} MiB, written in '
              f'{time.monotonic() - t0:.0f} s', flush=True)
        load = LoadWatch()
        proc = subprocess.Popen([sys.executable, '-m', 'hydro_force_control.tools.bag', 'play',
                                 str(path), '--rate', '1000'], env=os.environ.copy(),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        start = time.monotonic()
        samples = []
        while proc.poll() is None and time.monotonic() - start < seconds:
            rss = rss_mib(proc.pid)
            if rss is not None:
                samples.append((time.monotonic() - start, rss))
            time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    played = None
    progress = [line for line in err.splitlines() if 'messages published' in line]
    if progress:
        played = progress[-1].split('bag play: ')[1]
    marks = ', '.join(f'{next(r for t, r in samples if t >= m):.0f} MiB at {m:.0f} s'
                      for m in (2, 5, 10, 20) if samples and samples[-1][0] >= m)
    peak = max((r for _, r in samples), default=float('nan'))
    floor = bare_rclpy_rss()
    figure('bag.play_memory', f"`bag play`, a one-hour bag of the package's topics ({n} "
           f'messages, {size:.0f} MiB), {seconds:g} s as fast as it publishes', peak,
           ' MiB peak RSS', floor, ('< 150 MB', lambda v: v * 1.048576 < 150.0), load.mean(),
           f'{marks}; {played or "no progress line"}', floor_label='bare rclpy process')


def _write_sim_bag(path, trace):
    ts = storage.typestore()
    T = ts.types
    w = storage.BagWriter(path)
    for topic in ('/head_pressure', '/rod_pressure', '/joint_states', '/target_force',
                  '/controller/state'):
        w.add_topic(topic, interfaces.PACKAGE_TOPICS[topic], [storage.make_qos()])

    def header(ns):
        return T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](
            sec=ns // 10 ** 9, nanosec=ns % 10 ** 9), frame_id='')
    layout = T['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0)
    for k in range(len(trace)):
        ns = 10 ** 9 + k * 10 ** 7 + 5 * 10 ** 6
        for topic, p in (('/head_pressure', trace.p_h[k]), ('/rod_pressure', trace.p_r[k])):
            w.write(topic, ns, ts.serialize_cdr(T['sensor_msgs/msg/FluidPressure'](
                header=header(ns), fluid_pressure=gauge_to_absolute(p), variance=0.0),
                'sensor_msgs/msg/FluidPressure'))
        w.write('/joint_states', ns, ts.serialize_cdr(T['sensor_msgs/msg/JointState'](
            header=header(ns), name=['cylinder'], position=np.array([trace.position[k]]),
            velocity=np.array([]), effort=np.array([])), 'sensor_msgs/msg/JointState'))
        w.write('/target_force', ns, ts.serialize_cdr(
            T['std_msgs/msg/Float64'](data=float(trace.f_d[k])), 'std_msgs/msg/Float64'))
        row = dict.fromkeys(STATE_FIELDS, 0.0)
        row.update(t=(ns + 5 * 10 ** 6) * 1e-9, f_d=trace.f_d[k], f=trace.f[k],
                   u=trace.u_cmd[k], v=trace.v_est[k], active=float(trace.active[k]))
        w.write('/controller/state', ns + 5 * 10 ** 6 + 10 ** 5, ts.serialize_cdr(
            T['std_msgs/msg/Float64MultiArray'](
                layout=layout, data=np.array([row[n] for n in STATE_FIELDS])),
            'std_msgs/msg/Float64MultiArray'))
    w.close()


def replay_speed():
    """Print the offline replay speed (recorded seconds per wall second)."""
    base = Scenario.from_yaml(str(ROOT / 'config' / 'scenarios' / 'E3.yaml'))
    scenario = replace(base, deadtime=0.3)
    trace = simulate(scenario)
    seconds = len(trace) * scenario.controller.period
    with tempfile.TemporaryDirectory(prefix='hfc_bench_replay_') as tmp:
        path = Path(tmp) / 'e3'
        _write_sim_bag(path, trace)
        t0 = time.perf_counter()
        rec = recording.Recording(path)
        decode = time.perf_counter() - t0
        config = replay.ReplayConfig(scenario.controller, scenario.actuator)
        t0 = time.perf_counter()
        exact = replay.replay_state(rec, config)
        state = time.perf_counter() - t0
        t0 = time.perf_counter()
        replay.replay_sensors(rec, config)
        sensors = time.perf_counter() - t0
    n = sum(len(s) for s in rec.series.values())
    du = float(np.max(np.abs(exact.u - trace.u_cmd)))
    reason = 'offline, no bare version: the work is the decoding and the controller cycles'
    figure('bag.decode', f'decode (rosbags CDR -> arrays), {n} messages', n / decode,
           ' msg/s', floor_reason=reason, note=f'{seconds:.0f} s recorded in {decode:.2f} s')
    figure('bag.replay_state', '`bag replay` from `~/state`', seconds / state,
           ' recorded s per wall s', floor_reason=reason,
           note=f'{seconds / (decode + state):.0f} with decoding; max |u - u_recorded| = {du:g}')
    figure('bag.replay_sensors', '`bag replay` from the sensor topics', seconds / sensors,
           ' recorded s per wall s', floor_reason=reason,
           note=f'{seconds / (decode + sensors):.0f} with decoding')


def _lockstep_run(seconds, record):
    """Return (real-time factor, bag messages missing) of a single-process lockstep E3 run."""
    from hydro_force_control.tools import bringup_engine
    scenario = replace(Scenario.from_yaml(str(ROOT / 'config' / 'scenarios' / 'E3.yaml')),
                       deadtime=0.3, duration=seconds)
    steps = int(round(seconds / scenario.controller.period))
    marks = {}

    def progress(recorder):
        n = recorder.states.count
        if n >= 1 and 'first' not in marks:
            marks['first'] = (time.monotonic(), n)
        if n >= steps - 10 and 'last' not in marks:
            marks['last'] = (time.monotonic(), n)
    result = bringup_engine.run({}, scenario, lockstep=True, progress=progress,
                                single_process=True, record=record)
    (t0, n0), (t1, n1) = marks['first'], marks['last']
    factor = (n1 - n0) * scenario.controller.period / (t1 - t0)
    missing = sum(result.bag_missing.values()) if record is not None else 0
    return factor, missing


def record_sim_time(seconds=10.0):
    """
    Report a lockstep ``bringup --single-process --record`` run against the same run unrecorded.

    The floor is the same run recording nothing: the ratio is what recording costs a step.
    """
    load = LoadWatch()
    with tempfile.TemporaryDirectory(prefix='hfc_bench_simrec_') as tmp:
        factor, missing = _lockstep_run(seconds, Path(tmp) / 'run')
        info = storage.bag_info(Path(tmp) / 'run')
    floor, _ = _lockstep_run(seconds, None)
    figure('bag.record_sim_time', 'record in simulated time, `bringup --lockstep '
           f'--single-process --record`, E3 {seconds:g} s', factor, 'x real time', floor,
           load=load.mean(), floor_label='the same run, not recorded',
           note=f'{missing} messages missing, {info["message_count"]} recorded')


def main():
    """Print the bag benchmarks."""
    replay_speed()
    record_throughput()
    record_sim_time()
    play_memory()


if __name__ == '__main__':
    main()
