"""
Fault benchmarks: the relay under a command flood, and the plant's command watchdog.

Run with ``python -m bench faults`` (``make bench`` sets the ROS environment). Real node
processes over Fast DDS on this machine:

* relay flood (:func:`bench_relay_flood`): for each rate, a fresh ``deadtime_relay`` process
  (deadtime 0.3 s) is sent ``valve_command`` at that rate for ``FLOOD_SECONDS`` by this process
  (the controller's QoS, unique values in [-1, 1]); a separate sink process
  (``python -m bench.bench_faults sink FILE``, reliable, deep history so it never loses a sample)
  records every ``valve_command_delayed`` with its DDS source timestamp. Printed per rate:
  sent, what the relay says it received / released / dropped (its ``/diagnostics``), what the
  sink got, the delay error of what was released (the relay's own ``max_delay_error_s``, and
  the true one: release (source) time at the relay minus send time here minus the deadtime)
  and the relay's CPU time per command received (utime + stime over the flood);
* watchdog (:func:`bench_watchdog`): plant + relay + controller in real time, a 200 -> 1500 N
  step, then ``kill -9`` of the controller (or of the relay) 45 ms (or 350 ms) after it. Printed:
  the time from the kill to the plant's applied u = 0 (``~/truth`` u_applied), and the contact
  force change from the moment the commands in flight are spent (the kill plus the deadtime for
  the controller, the kill for the relay) to 1 s later, and from the closing plus the valve's
  own lag (``VALVE_LAG``); then the relay kill again with shorter ``command_timeout`` values.

Floors: the relay's CPU per command in a flood beside a bare rclpy forwarder flooded the same
way (``python -m bench.bench_ros ring relay``: same topics and QoS, no delay line); the delay
errors, the time to u = 0 (the watchdog waits ``command_timeout`` by design) and the force
changes (the plant's valve lag) have no bare version, and their figures say so.

Benchmarks measure and print; they do not assert.
"""

import os
import signal
import subprocess
import sys
import tempfile
import time

from bench.report import figure, percentiles
from bench.timing import cpu_seconds, stop
from hydro_force_control.ros.nodegraph import NODES, ros_arguments
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FLOOD_SECONDS = 2.0
FLOOD_RATES = (100, 500, 1000, 2000, 4000, 8000, 16000)
DEADTIME = 0.3
LEVELS = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}
PERIOD = 0.01       # the controller's period (its params file)


def _start(name, **parameters):
    entry = next(e for e in NODES if e.name == name)
    args = ros_arguments(entry, {})
    for k, v in parameters.items():
        args += ['-p', f'{name}:{k}:={v}']
    return subprocess.Popen([sys.executable, '-m', entry.module] + args, env=os.environ.copy(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)


def sink_main(path):
    """
    Record every ``valve_command_delayed`` (value, DDS source timestamp ns) until SIGINT.

    The history is deep (KEEP_LAST 10**6), so a sink that falls behind reads late but loses
    nothing; the source timestamp is the relay's publish time, independent of when we read it.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64
    rclpy.init(args=[])
    node = Node('bench_sink')
    values, stamps = [], []

    def on(msg, info):
        values.append(msg.data)
        stamps.append(info['source_timestamp'])
    node.create_subscription(Float64, 'valve_command_delayed', on,
                             QoSProfile(depth=10 ** 6, reliability=ReliabilityPolicy.RELIABLE))
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        np.save(path, np.array([values, stamps], dtype=float))
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


class _Bench:
    """The bench's own node: command publisher, /diagnostics and ~/truth listeners."""

    def __init__(self):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        self.context = Context()
        rclpy.init(context=self.context, args=[])
        self.executor = SingleThreadedExecutor(context=self.context)
        self.node = Node('bench_faults', context=self.context)
        self.executor.add_node(self.node)
        self.status = {}

    def close(self):
        import rclpy
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self.executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=self.context)

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.01, max(0.0, end - time.monotonic())))

    def spin_until(self, predicate, timeout):
        end = time.monotonic() + timeout
        while not predicate() and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)
        return predicate()

    def watch_diagnostics(self):
        from diagnostic_msgs.msg import DiagnosticArray

        def on(msg):
            for s in msg.status:
                level = s.level if isinstance(s.level, int) else ord(s.level)
                self.status[s.name.rsplit(' ', 1)[-1]] = (
                    LEVELS.get(level, str(level)), s.message,
                    {kv.key: kv.value for kv in s.values})
        return self.node.create_subscription(DiagnosticArray, '/diagnostics', on, 100)


def _number(values, key):
    try:
        return float(values.get(key, 'nan'))
    except ValueError:
        return float('nan')


def _flood_once(bench, rate, seconds, deadtime, tmp, bare=False, **relay_parameters):
    from hydro_force_control.ros.nodes.topics import qos
    from std_msgs.msg import Float64
    load = os.getloadavg()[0]
    if bare:
        # The floor: a bare rclpy process forwarding each command at once (the lockstep
        # ring's relay: same topics, QoS and executor, no delay line, no diagnostics).
        deadtime = 0.0
        relay = subprocess.Popen([sys.executable, '-m', 'bench.bench_ros', 'ring', 'relay', '0'],
                                 env=os.environ.copy(), cwd=ROOT, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL, start_new_session=True)
    else:
        relay = _start('deadtime_relay', deadtime=deadtime, diagnostics_period=0.25,
                       **relay_parameters)
    path = os.path.join(tmp, f'sink_{rate}.npy')
    sink = subprocess.Popen([sys.executable, '-m', 'bench.bench_faults', 'sink', path],
                            env=os.environ.copy(), cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    pub = bench.node.create_publisher(Float64, 'valve_command', qos('command'))
    bench.status.pop('deadtime_relay', None)
    try:
        def sink_matched():
            return any(i.node_name == 'bench_sink' for i in
                       bench.node.get_subscriptions_info_by_topic('valve_command_delayed'))
        bench.spin_until(lambda: pub.get_subscription_count() > 0 and sink_matched()
                         and (bare or 'deadtime_relay' in bench.status), 20.0)
        bench.spin(0.5)
        n = int(rate * seconds)
        sent_ns = np.zeros(n + 1, dtype=np.int64)
        msg = Float64()
        cpu0 = cpu_seconds(relay.pid)
        t0 = time.perf_counter()
        k = 0
        next_spin = t0
        while k < n:
            now = time.perf_counter()
            due = min(n, int((now - t0) * rate) + 1)
            while k < due:
                k += 1
                msg.data = k * 1e-6     # unique, in (0, 1]: never clamped, never the initial 0
                sent_ns[k] = time.time_ns()
                pub.publish(msg)
            if now >= next_spin:
                bench.executor.spin_once(timeout_sec=0.0)
                next_spin = now + 0.01
            else:
                time.sleep(min(0.0005, max(0.0, t0 + k / rate - time.perf_counter())))
        elapsed = time.perf_counter() - t0
        # Drain: the relay releases the last commands a deadtime later; then wait for its
        # counters to stop moving (two reports in a row with the same counts, queue empty).
        bench.spin(deadtime)
        cpu = cpu_seconds(relay.pid) - cpu0      # the flood and its release, no idle tail
        during = bench.status.get('deadtime_relay', ('', '', {}))[:2]
        last, end = None, time.monotonic() + (0.0 if bare else 30.0)
        values = {}
        while time.monotonic() < end:           # one report period (0.25 s) and more apart
            bench.spin(0.3)
            values = bench.status.get('deadtime_relay', ('', '', {}))[2]
            key = (values.get('received'), values.get('released'), values.get('queue_length'))
            if key == last and key[2] == '0':
                break
            last = key
        bench.spin(3.0)                          # the sink reads what it still holds
    finally:
        bench.node.destroy_publisher(pub)
        stop(sink)
        stop(relay)
    got = np.load(path) if os.path.exists(path) else np.zeros((2, 0))
    index = np.rint(got[0] * 1e6).astype(np.int64)
    ok = (index >= 1) & (index <= n)
    errors = (got[1][ok] - sent_ns[index[ok]]) * 1e-9 - deadtime
    return {
        'rate': rate, 'achieved_rate': n / elapsed, 'sent': n, 'load': load,
        'received': _number(values, 'received'), 'released': _number(values, 'released'),
        'lost_before_receipt': _number(values, 'lost_before_receipt'),
        'dropped_late': _number(values, 'dropped_late'),
        'dropped_overflow': _number(values, 'dropped_overflow'),
        'sink': int(ok.sum()),
        'relay_max_delay_error_ms': _number(values, 'max_delay_error_s') * 1e3,
        'relay_max_transport_ms': _number(values, 'max_transport_delay_s') * 1e3,
        'true_max_delay_error_ms': float(np.max(np.abs(errors))) * 1e3 if errors.size else
        float('nan'),
        'true_p99_delay_error_ms': float(np.percentile(np.abs(errors), 99)) * 1e3
        if errors.size else float('nan'),
        'relay_cpu_s': cpu,
        # Per command received (the bare forwarder has no counters: what the sink got).
        'cpu_per_command_us': cpu / max(1.0, ok.sum() if bare else
                                        _number(values, 'received')) * 1e6,
        'level': during[0], 'message': during[1]}


def bench_relay_flood(rates=FLOOD_RATES, seconds=FLOOD_SECONDS, deadtime=DEADTIME, bare=False,
                      **relay_parameters):
    """
    Flood a fresh relay at each rate; return one dict of counts and delay errors per rate.

    ``bare``: flood the bare forwarder instead (the floor of the relay's CPU per command).
    """
    bench = _Bench()
    sub = bench.watch_diagnostics()
    rows = []
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for rate in rates:
                rows.append(_flood_once(bench, rate, seconds, deadtime, tmp, bare,
                                        **relay_parameters))
    finally:
        bench.node.destroy_subscription(sub)
        bench.close()
    return rows


def print_flood(rows):
    """Print the flood table."""
    print(f'relay flood, deadtime {DEADTIME} s, {FLOOD_SECONDS} s per rate (counts from the '
          "relay's /diagnostics; sink = what a subscriber got; delay error = release - send - "
          "deadtime; transport = the relay's max reception - source time)")
    print(f'  {"rate/s":>7} {"sent":>6} {"recv":>6} {"lost":>6} {"late":>6} {"ovfl":>5} '
          f'{"released":>8} {"sink":>6} {"relay max":>9} {"true max":>9} {"true p99":>9} '
          f'{"transport":>9} {"cpu/cmd":>8} {"load":>5}  diagnostics during the flood')
    for r in rows:
        print(f'  {r["achieved_rate"]:7.0f} {r["sent"]:6d} {r["received"]:6.0f} '
              f'{r["lost_before_receipt"]:6.0f} {r["dropped_late"]:6.0f} '
              f'{r["dropped_overflow"]:5.0f} {r["released"]:8.0f} {r["sink"]:6d} '
              f'{r["relay_max_delay_error_ms"]:7.2f}ms {r["true_max_delay_error_ms"]:7.2f}ms '
              f'{r["true_p99_delay_error_ms"]:7.2f}ms {r["relay_max_transport_ms"]:7.2f}ms '
              f'{r["cpu_per_command_us"]:6.0f}us {r["load"]:5.2f}  '
              f'{r["level"]}: {r["message"][:90]}')


def _settle(bench, target, forces, level, timeout):
    from std_msgs.msg import Float64
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        target.publish(Float64(data=level))
        bench.spin(0.1)
        recent = forces[-50:]
        if len(recent) == 50 and max(abs(f - level) for f in recent) < 0.05 * level:
            return True
    return False


# The plant's own lag from command to flow: transport delay 0.02 s plus the 20 Hz spool
# settling; a command applied before an instant still moves the force for this long after it.
VALVE_LAG = 0.05


def force_changes(rows, spent, closed):
    """
    Return the contact force figures of a kill from ``~/truth`` rows ``(time, u, force)``.

    ``spent``: when the commands in flight were spent (the last one applied); ``closed``: when
    the applied u became 0 for good. The force change is the largest deviation over the next
    second from the force at ``spent``, and from the force at ``closed + VALVE_LAG`` (what is
    left once the valve has answered its last command).
    """
    def at(t):
        return min((abs(row[0] - t), row[2]) for row in rows)[1]
    f_spent, f_shut = at(spent), at(closed + VALVE_LAG)
    after_spent = [f for t, _, f in rows if spent <= t <= spent + 1.0]
    after_shut = [f for t, _, f in rows if closed + VALVE_LAG <= t <= closed + VALVE_LAG + 1.0]
    return {'force_when_spent_n': f_spent,
            'force_change_after_spent_n': max(abs(f - f_spent) for f in after_spent),
            'force_change_after_closed_n': max(abs(f - f_shut) for f in after_shut)}


def watchdog_once(victim, after_step, deadtime=DEADTIME, command_timeout=None,
                  input_timeout=None, trace=False):
    """
    Kill -9 ``victim`` ``after_step`` s after a 200 -> 1500 N step; return the figures.

    Real time, the three node processes with their params files (deadtime 0.3 s). Returns the
    time from the kill to the plant's applied u = 0 for good, the contact force when the
    commands in flight are spent and its largest change in the second after, and (``trace``)
    the plant's ``~/truth`` rows (publish time - kill, u_applied, contact_force).
    """
    from hydro_force_control.ros.interfaces import STATE_FIELDS, TRUTH_FIELDS
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64, Float64MultiArray
    u_index, f_index = TRUTH_FIELDS.index('u_applied'), TRUTH_FIELDS.index('contact_force')
    plant_parameters = {} if command_timeout is None else {'command_timeout': command_timeout}
    relay_parameters = {} if input_timeout is None else {'input_timeout': input_timeout}
    procs = {'controller': _start('controller'),
             'deadtime_relay': _start('deadtime_relay', deadtime=deadtime,
                                      **relay_parameters),
             'plant': _start('plant', **plant_parameters)}
    bench = _Bench()
    truth, forces = [], []
    reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    bench.node.create_subscription(Float64MultiArray, 'plant/truth', lambda m, info: truth.append(
        (info['source_timestamp'] * 1e-9, m.data[u_index], m.data[f_index])), reliable)
    f_state = STATE_FIELDS.index('f')
    bench.node.create_subscription(Float64MultiArray, 'controller/state',
                                   lambda m: forces.append(m.data[f_state]), reliable)
    from hydro_force_control.ros.nodes.topics import qos    # target: transient local
    target = bench.node.create_publisher(Float64, 'target_force', qos('target'))
    try:
        if not bench.spin_until(lambda: len(forces) > 10 and truth, 30.0) \
                or not _settle(bench, target, forces, 200.0, 30.0):
            return None
        target.publish(Float64(data=1500.0))
        bench.spin(after_step)
        procs[victim].send_signal(signal.SIGKILL)
        killed = time.time()
        procs[victim].wait(timeout=5.0)
        bench.spin(deadtime + 2.0)
    finally:
        for p in procs.values():
            stop(p)
        bench.close()
    rows = [r for r in truth if r[0] > killed]
    last_open = max([t for t, u, _ in rows if u != 0.0], default=killed)
    closed = next((t for t, u, _ in rows if t > last_open), float('nan'))
    spent = killed + (deadtime if victim == 'controller' else 0.0)
    out = {'victim': victim, 'after_step_s': after_step, 'u_zero_after_kill_s': closed - killed,
           'u_held': next((u for t, u, _ in reversed(rows) if u != 0.0), 0.0)}
    out.update(force_changes(rows, spent, closed))
    if trace:
        out['trace'] = [(t - killed, u, f) for t, u, f in truth if t > killed - 0.5]
    return out


def bench_watchdog(repeat=3, timeouts=(0.03, 0.05)):
    """
    Return the watchdog figures: controller and relay killed, ``repeat`` runs each.

    Then the relay killed during the push with shorter ``command_timeout`` values (one run
    each): the force change grows with the time the held command stays applied.
    """
    rows = []
    for victim, after_step in (('controller', 0.045), ('deadtime_relay', 0.045),
                               ('deadtime_relay', 0.35)):
        for _ in range(repeat):
            r = watchdog_once(victim, after_step)
            if r is not None:
                rows.append(dict(r, command_timeout=0.1))
    for timeout in timeouts:
        r = watchdog_once('deadtime_relay', 0.35, command_timeout=timeout)
        if r is not None:
            rows.append(dict(r, command_timeout=timeout))
    return rows


def print_watchdog(rows):
    """Print the watchdog table."""
    print('kill -9 after a 200 -> 1500 N step, real time, deadtime 0.3 s. u = 0: the applied '
          'command (plant ~/truth); force change: largest in the 1 s after the commands in '
          f'flight were spent, and after the valve closed + {VALVE_LAG} s (its own lag)')
    for r in rows:
        print(f'  {r["victim"]:15s} {r["after_step_s"] * 1e3:4.0f} ms after the step, '
              f'command_timeout {r.get("command_timeout", 0.1):.2f} s: u = 0 '
              f'{r["u_zero_after_kill_s"] * 1e3:6.1f} ms after the kill (held u '
              f'{r["u_held"]:+.4f}); force {r["force_when_spent_n"]:5.0f} N when spent, '
              f'change {r["force_change_after_spent_n"]:6.1f} N after it, '
              f'{r["force_change_after_closed_n"]:5.1f} N after closing')


FLOOD_FLOOR_REASON = ('no bare process holds a command for a deadtime: the error is against '
                      'the deadtime itself')
FORCE_FLOOR_REASON = "set by the plant's own valve lag, not by a process"


def report_flood(rows, floors):
    """Report the flood figures: the relay's CPU per command (floor: the bare forwarder)."""
    for r, f in zip(rows, floors):
        rate = r['rate']
        counts = (f'sent {r["sent"]}, received {r["received"]:.0f}, released '
                  f'{r["released"]:.0f}, sink {r["sink"]}, late {r["dropped_late"]:.0f}, '
                  f'overflow {r["dropped_overflow"]:.0f}')
        figure(f'faults.flood_{rate}_cpu', f'relay flood at {rate}/s: CPU per command',
               r['cpu_per_command_us'], ' us', f['cpu_per_command_us'], load=r['load'],
               floor_label='bare forwarder', note=counts)
        figure(f'faults.flood_{rate}_delay_error', f'relay flood at {rate}/s: delay error of '
               'what was released', r['true_p99_delay_error_ms'], ' ms p99', load=r['load'],
               floor_reason=FLOOD_FLOOR_REASON,
               note=f'max {r["true_max_delay_error_ms"]:.2f} ms (the relay\'s own: '
               f'{r["relay_max_delay_error_ms"]:.2f} ms)')


def report_watchdog(rows):
    """Report the watchdog figures: per kill case, the time to u = 0 and the force change."""
    cases = {}
    for r in rows:
        key = (r['victim'], r['after_step_s'], r.get('command_timeout', 0.1))
        cases.setdefault(key, []).append(r)
    for (victim, after_step, timeout), group in cases.items():
        ms = round(after_step * 1e3)
        tail = '' if timeout == 0.1 else f'_timeout_{round(timeout * 1e3)}ms'
        fid = f'faults.u_zero_{victim}_{ms}ms{tail}'
        # The commands in flight still reach the plant after a controller's death (for the
        # deadtime); the watchdog's time starts when they are spent.
        spent = DEADTIME if victim == 'controller' else 0.0
        limit = (spent + timeout + PERIOD) * 1e3
        goal_text = ('deadtime + ' if spent else '') + 'command_timeout + one period'
        figure(fid, f'kill -9 of the {victim} {ms} ms after a 200 -> 1500 N step, '
               f'command_timeout {timeout * 1e3:.0f} ms: applied u = 0 after the kill',
               percentiles([r['u_zero_after_kill_s'] * 1e3 for r in group]), ' ms',
               goal=(f'<= {goal_text} ({limit:.0f} ms)', lambda v, limit=limit: v <= limit),
               floor_reason='the watchdog waits command_timeout of silence by design')
        figure(fid.replace('u_zero', 'force_change'), f'kill -9 of the {victim} {ms} ms after '
               f'the step, command_timeout {timeout * 1e3:.0f} ms: force change in the 1 s '
               'after the commands in flight are spent',
               percentiles([r['force_change_after_spent_n'] for r in group]), ' N',
               floor_reason=FORCE_FLOOR_REASON,
               note='after closing + the valve lag: max '
               f'{max(r["force_change_after_closed_n"] for r in group):.1f} N (the < 50 N goal '
               'is for a death while holding force; these kills are mid-push)')


def main(argv=None):
    """Run the fault benchmarks and print their figures."""
    argv = sys.argv[1:] if argv is None else argv
    load0 = os.getloadavg()[0]
    rows = bench_relay_flood()
    print_flood(rows)
    floors = bench_relay_flood(bare=True)
    report_flood(rows, floors)
    watchdog = bench_watchdog()
    print_watchdog(watchdog)
    report_watchdog(watchdog)
    print(f'  ({os.cpu_count()} cores, load average {load0:.2f} -> {os.getloadavg()[0]:.2f};'
          ' it includes whatever else runs here)')


if __name__ == '__main__':
    if sys.argv[1:2] == ['sink']:
        sys.exit(sink_main(sys.argv[2]))
    main()
