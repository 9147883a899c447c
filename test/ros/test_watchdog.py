"""
The plant's command watchdog (a valve amplifier's) and the closed loop losing a peer to SIGKILL.

In one process: no command for ``command_timeout`` closes the valve (u = 0 exactly, ERROR naming
the topic, one log line), commands resuming reopen it. With the three node processes in real
time: ``kill -9`` of the controller, and separately of the relay, after a 200 -> 1500 N step
leaves the plant with u = 0 for good and ERROR on /diagnostics; the measured times and forces
are printed (the timing goals are benchmarks, ``python -m bench faults``).
"""

import math
import os
import signal
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from hydro_force_control.ros.interfaces import STATE_FIELDS, TRUTH_FIELDS
from hydro_force_control.ros.nodegraph import NODES, ros_arguments
from hydro_force_control.ros.nodes.plant_node import PlantNode
from hydro_force_control.ros.nodes.topics import qos
import pytest
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64, Float64MultiArray

pytestmark = pytest.mark.ros
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
OK, WARN, ERROR = (ord(level) for level in (
    DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR))
U = TRUTH_FIELDS.index('u_applied')
FORCE = TRUTH_FIELDS.index('contact_force')


def _level(status):
    return status.level if isinstance(status.level, int) else ord(status.level)


class Listener:
    """The plant's ``~/truth`` (with its publish time) and the nodes' /diagnostics."""

    def __init__(self, node):
        self.truth = []             # (source time s, u_applied, contact_force)
        self.diagnostics = []       # (receive time s, node, level, message)
        node.create_subscription(Float64MultiArray, 'plant/truth', self._on_truth, RELIABLE)
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 100)

    def _on_truth(self, msg, info):
        self.truth.append((info['source_timestamp'] * 1e-9, msg.data[U], msg.data[FORCE]))

    def _on_diagnostics(self, msg):
        for s in msg.status:
            self.diagnostics.append((time.time(), s.name.rsplit(' ', 1)[-1], _level(s),
                                     s.message))

    def errors(self, node, since=0.0):
        """Return the ERROR messages of ``node`` received after ``since`` (time.time())."""
        return [m for t, n, level, m in self.diagnostics
                if n == node and level == ERROR and t > since]


def test_watchdog_closes_the_valve_and_reopens_when_commands_resume(ros, capfd):
    plant = ros.add(PlantNode(context=ros.context, parameter_overrides=[
        Parameter('command_timeout', value=0.1), Parameter('diagnostics_period', value=0.2)]))
    io = ros.node('watchdog_io')
    pub = io.create_publisher(Float64, 'valve_command_delayed', RELIABLE)
    listen = Listener(io)
    assert ros.spin_until(lambda: pub.get_subscription_count() > 0 and listen.truth, 5.0)
    assert listen.truth[-1][1] == 0.0                  # before the first command: u = 0
    for _ in range(30):
        pub.publish(Float64(data=0.2))
        ros.spin_for(0.01)
    assert ros.spin_until(lambda: listen.truth[-1][1] == 0.2, 2.0)
    # Silence. The applied command becomes exactly 0 and stays 0.
    silent_at = time.time()
    assert ros.spin_until(lambda: listen.truth[-1][1] == 0.0, 3.0), listen.truth[-5:]
    closed = next((t for t, u, _ in listen.truth if t > silent_at and u == 0.0), None)
    assert closed is not None, ('the valve closed, but no ~/truth published after the last '
                                f'command says so: {listen.truth[-5:]}')
    # 1 s of the plant's ticks after the closing (> 50 of them), however late they come.
    assert _spin_for_rows(ros, listen, closed, 1.0, 51), _missing(listen, closed, 1.0, 51)
    after = [u for t, u, _ in listen.truth if t >= closed]
    assert all(u == 0.0 for u in after), after
    figure = (f'watchdog: valve closed {closed - silent_at:.3f} s after the last command '
              '(command_timeout 0.1 s, 100 Hz ticks)')
    assert plant.watchdog_trips == 1                   # one transition, not one per cycle
    assert ros.spin_until(lambda: any(
        'no valve command on /valve_command_delayed' in m and 'valve closed (u = 0)' in m
        for m in listen.errors('plant', silent_at)), 3.0)
    # Commands resume: applied at once, diagnostics OK again.
    mark = time.time()
    for _ in range(20):
        pub.publish(Float64(data=0.3))
        ros.spin_for(0.01)
    assert ros.spin_until(lambda: listen.truth[-1][1] == 0.3, 2.0)
    assert ros.spin_until(lambda: any(n == 'plant' and level == OK and t > mark
                                      for t, n, level, _ in listen.diagnostics), 3.0)
    log = capfd.readouterr().err
    with capfd.disabled():
        print(f'\n{figure}')
    assert log.count('no valve command on /valve_command_delayed') == 1, log
    assert log.count('watchdog cleared') == 1, log


def test_watchdog_counts_non_finite_commands_as_silence(ros):
    ros.add(PlantNode(context=ros.context, parameter_overrides=[
        Parameter('command_timeout', value=0.1)]))
    io = ros.node('watchdog_io')
    pub = io.create_publisher(Float64, 'valve_command_delayed', RELIABLE)
    listen = Listener(io)
    assert ros.spin_until(lambda: pub.get_subscription_count() > 0 and listen.truth, 5.0)
    pub.publish(Float64(data=0.4))
    assert ros.spin_until(lambda: listen.truth[-1][1] == 0.4, 2.0)
    end = time.monotonic() + 0.6
    while time.monotonic() < end:       # a stream of NaN is no valid command
        pub.publish(Float64(data=math.nan))
        ros.spin_for(0.01)
    assert listen.truth[-1][1] == 0.0


def _rows_after(listen, t0):
    return [row for row in listen.truth if row[0] >= t0]


def _spin_for_rows(ros, listen, t0, span, count, timeout=20.0):
    # A loaded machine delays the plant's ticks: wait for the samples, not for a fixed time
    # (``count`` samples published over at least ``span`` s after ``t0``).
    def covered():
        rows = _rows_after(listen, t0)
        return len(rows) >= count and rows[-1][0] >= t0 + span
    return ros.spin_until(covered, timeout)


def _missing(listen, t0, span, count):
    rows = _rows_after(listen, t0)
    last = f'{rows[-1][0] - t0:.3f} s' if rows else 'none'
    return (f'not observed: {count} ~/truth samples over {span} s after t = {t0:.3f} s '
            f'(received {len(rows)}, the last {last} after it, within the deadline; '
            f'load {os.getloadavg()[0]:.2f})')


# The plant's own lag from command to flow (transport delay 0.02 s, 20 Hz spool settling).
VALVE_LAG = 0.05


def force_changes(rows, spent, closed):
    """
    Return the largest contact force changes within 1 s after ``spent`` / the closing.

    A printed figure, not an assertion: each is None when ``rows`` hold no sample in its
    window (a loaded machine can starve the plant's ticks), and ``unobserved`` names the
    windows that had none.
    """
    def at(t):      # the force of the sample nearest to t
        return min((abs(row[0] - t), row[2]) for row in rows)[1]
    out, unobserved = {}, []
    for key, start in (('spent', spent), ('closed', closed + VALVE_LAG)):
        window = [f for t, _, f in rows if start <= t <= start + 1.0]
        if not window:
            unobserved.append(f'no ~/truth in [{start:.3f}, {start + 1.0:.3f}] s')
            out[f'force_when_{key}_n'] = out[f'force_change_after_{key}_n'] = None
            continue
        ref = at(start)
        out[f'force_when_{key}_n'] = ref
        out[f'force_change_after_{key}_n'] = max(abs(f - ref) for f in window)
    out['unobserved'] = unobserved
    return out


def _newtons(value):
    return 'not observed' if value is None else f'{value:.1f} N'


def _args(name, **parameters):
    entry = next(e for e in NODES if e.name == name)
    args = ros_arguments(entry, {})[1:]
    for k, v in parameters.items():
        args += ['-p', f'{name}:{k}:={v}']
    return args


@pytest.mark.parametrize('victim, after_step', [('controller', 0.045), ('deadtime_relay', 0.35)])
def test_sigkill_of_a_peer_leaves_the_plant_closed(ros, processes, victim, after_step):
    """Real time, deadtime 0.3 s: kill -9 after a 200 -> 1500 N step; u = 0 for good, ERROR."""
    deadtime = 0.3
    procs = {'controller': processes.start('controller', *_args('controller')),
             'deadtime_relay': processes.start('deadtime_relay', *_args(
                 'deadtime_relay', deadtime=deadtime, diagnostics_period=0.25)),
             'plant': processes.start('plant', *_args('plant', diagnostics_period=0.25))}
    io = ros.node('sigkill_io')
    listen = Listener(io)
    forces = []
    io.create_subscription(Float64MultiArray, 'controller/state', lambda m: forces.append(
        m.data[STATE_FIELDS.index('f')]), RELIABLE)
    target = io.create_publisher(Float64, 'target_force', qos('target'))
    assert ros.spin_until(lambda: len(forces) > 10 and listen.truth, 20.0), \
        [processes.output(p) for p in procs.values()]

    def settle(level, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            target.publish(Float64(data=level))
            ros.spin_for(0.1)
            recent = forces[-50:]
            if len(recent) == 50 and max(abs(f - level) for f in recent) < 0.05 * level:
                return True
        return False
    assert settle(200.0, 30.0), forces[-1]
    target.publish(Float64(data=1500.0))
    ros.spin_for(after_step)
    procs[victim].send_signal(signal.SIGKILL)
    killed = time.time()
    procs[victim].wait(timeout=5.0)
    # Generous behavioural wait: the commands in flight (deadtime) plus the timeouts.
    assert ros.spin_until(lambda: listen.truth and listen.truth[-1][0] > killed + deadtime
                          and listen.truth[-1][1] == 0.0, 20.0), \
        f'the plant did not report u = 0 after the kill: {listen.truth[-5:]}'
    zero_seen = listen.truth[-1][0]
    # Samples over the next 1.5 s of the plant's time, however late a loaded machine delivers
    # them (a fixed wait can end before the plant has published a single one).
    assert ros.spin_until(lambda: listen.truth[-1][0] >= zero_seen + 1.5, 20.0), \
        (f'not observed: ~/truth for 1.5 s after the valve closed at t = {zero_seen:.3f} s '
         f'(last received t = {listen.truth[-1][0]:.3f} s; load {os.getloadavg()[0]:.2f})')
    truth = [row for row in listen.truth if row[0] > killed]
    last_open = max([t for t, u, _ in truth if u != 0.0], default=killed)
    assert truth[-1][0] - last_open > 1.0, truth[-5:]   # u = 0 exactly, and it stayed 0 > 1 s
    closed = next(t for t, u, _ in truth if t > last_open)
    # Diagnostics: the plant's watchdog names its silent topic; after a controller kill the
    # relay names its own (it published the explicit 0.0 first).
    assert ros.spin_until(lambda: any('/valve_command_delayed' in m and 'u = 0' in m
                                      for m in listen.errors('plant', killed)), 10.0), \
        f'no ERROR of the plant naming /valve_command_delayed: {listen.diagnostics[-5:]}'
    if victim == 'controller':
        assert ros.spin_until(lambda: any('/valve_command ' in m and 'published 0.0' in m
                                          for m in listen.errors('deadtime_relay', killed)),
                              10.0), \
            f'no ERROR of the relay naming /valve_command: {listen.diagnostics[-5:]}'
    f = force_changes(truth, killed + (deadtime if victim == 'controller' else 0.0), closed)
    print(f'\nkill -9 {victim} {after_step * 1e3:.0f} ms after the step: applied u = 0 '
          f'{closed - killed:.3f} s after the kill; contact force '
          f'{_newtons(f["force_when_spent_n"])} when the commands in flight were spent, then '
          f'changed by up to {_newtons(f["force_change_after_spent_n"])} '
          f'({_newtons(f["force_change_after_closed_n"])} after the valve closed + '
          f'{VALVE_LAG} s) (load {os.getloadavg()[0]:.2f})'
          + (f'; not observed: {", ".join(f["unobserved"])}' if f['unobserved'] else ''))
