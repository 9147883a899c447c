"""
SIGINT or SIGTERM at any moment of a node process's life ends it with exit 0 and no traceback.

Each case starts a node executable (``python -m <node module>``, or the console-script entry of
setup.py) and signals it ``delay`` s later, spread over the imports (the first ~0.2 s), the
arguments check, ``rclpy.init``, the node's construction and its spinning. The child is started
in one of three ways:

- ``blocked``: SIGINT and SIGTERM blocked in the inherited mask, so a signal sent before the
  node's first statement waits for it (without this, a signal in the ~40 ms the interpreter
  needs to start gets the kernel's default action, which no code in the process can change);
- ``ignored+blocked``: the same with SIGINT inherited as ignored (a shell's background job);
- ``ignored``: SIGINT ignored, nothing blocked, and the delay counted from the moment the node
  has a handler for SIGINT (``SigCgt`` of /proc/<pid>/status), so that every signal is
  delivered the ordinary way;
- ``plain``: nothing ignored or blocked, and the signal sent as soon as rclpy's extension module
  is mapped (/proc/<pid>/maps): in the middle of the node module's imports, where the signal
  used to raise KeyboardInterrupt (SIGINT) or kill the process (SIGTERM).

The cases run a few at a time per node (the three nodes are separate tests).
"""

import ast
from pathlib import Path
import signal
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.ros
ROOT = Path(__file__).resolve().parents[2]
NODE_MODULES = {
    'controller': 'hydro_force_control.ros.nodes.controller_node',
    'plant': 'hydro_force_control.ros.nodes.plant_node',
    'deadtime_relay': 'hydro_force_control.ros.nodes.deadtime_relay_node',
}
SPAWNS = ('blocked', 'ignored+blocked', 'ignored')
DELAYS = (0.0, 0.01, 0.03, 0.06, 0.1, 0.15, 0.2, 0.3, 0.45, 0.6, 0.9, 1.3)
# How many children of one test run at once: enough to keep the test short, few enough that
# the delays still land in the phases they aim at on a 2-core machine.
CONCURRENCY = 3
STOP_TIMEOUT = 30.0


# Mapped by the process once it imports rclpy (its extension module).
RCLPY_LIBRARY = '_rclpy_pybind11'


def _cases():
    """Return the (signal, spawn, delay) cases of one node: every delay, rotating the rest."""
    cases = []
    for i, delay in enumerate(DELAYS):
        sig = signal.SIGINT if i % 2 == 0 else signal.SIGTERM
        cases.append((sig, SPAWNS[i % 3], delay))
    return cases + [(signal.SIGINT, 'plain', 0.0), (signal.SIGTERM, 'plain', 0.0)]


def _preexec(spawn):
    def setup():
        if 'ignored' in spawn:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        if 'blocked' in spawn:
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    return setup


def _maps(pid, library):
    """Return True when process ``pid`` has mapped a file whose path contains ``library``."""
    try:
        return library in Path(f'/proc/{pid}/maps').read_text()
    except OSError:
        return False


def _catches(pid, sig):
    """Return True when process ``pid`` has a handler for ``sig`` (its SigCgt mask)."""
    try:
        status = Path(f'/proc/{pid}/status').read_text()
    except OSError:
        return False
    for line in status.splitlines():
        if line.startswith('SigCgt:'):
            return bool(int(line.split()[1], 16) >> (sig - 1) & 1)
    return False


class Child:
    """One node process of a case and what happened to it."""

    def __init__(self, command, spawn, sig, delay, log_path):
        self.command, self.spawn, self.sig, self.delay = command, spawn, sig, delay
        self.log = open(log_path, 'w+')
        self.proc = subprocess.Popen(command, stdout=self.log, stderr=subprocess.STDOUT,
                                     preexec_fn=_preexec(spawn), start_new_session=True)
        self.started = time.monotonic()
        self.armed_at = self.started if 'blocked' in spawn else None
        self.sent_at = None

    def armed(self):
        """Return True once the moment the delay counts from has come."""
        if self.spawn == 'ignored':
            return _catches(self.proc.pid, signal.SIGINT)
        return _maps(self.proc.pid, RCLPY_LIBRARY)

    def due(self, now):
        """Return True when the signal should be sent now."""
        if self.sent_at is not None:
            return False
        if self.armed_at is None:
            if not self.armed():
                if now - self.started > STOP_TIMEOUT:
                    self.armed_at = now   # never got there: signal anyway, and fail
                return False
            self.armed_at = now
        return now - self.armed_at >= self.delay

    def send(self, *signals):
        """Send the signal(s) of the case."""
        self.sent_at = time.monotonic()
        for sig in signals or (self.sig,):
            self.proc.send_signal(sig)

    def finish(self):
        """Wait for the exit (kill after STOP_TIMEOUT); return (exit code, output)."""
        left = STOP_TIMEOUT - (time.monotonic() - self.sent_at)
        try:
            code = self.proc.wait(timeout=max(0.1, left))
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=5.0)
            code = 'still running'
        self.log.seek(0)
        output = self.log.read()
        self.log.close()
        return code, output

    def describe(self):
        """Return the case as text for a failure message."""
        since = {'ignored': 'its SIGINT handler', 'plain': 'rclpy was mapped'}.get(
            self.spawn, 'spawn')
        return f'{self.sig.name} {self.delay} s after {since} ({self.spawn})'


def _run_cases(commands_and_cases, tmp_path):
    """Run (command, sig, spawn, delay) cases CONCURRENCY at a time; return the failures."""
    pending = list(commands_and_cases)
    running, failures = [], []
    while pending or running:
        while pending and len(running) < CONCURRENCY:
            command, sig, spawn, delay = pending.pop(0)
            running.append(Child(command, spawn, sig, delay,
                                 tmp_path / f'child-{len(pending)}.log'))
        now = time.monotonic()
        for child in running:
            if child.due(now):
                child.send()
        for child in [c for c in running if c.sent_at is not None]:
            if child.proc.poll() is not None or time.monotonic() - child.sent_at > STOP_TIMEOUT:
                running.remove(child)
                code, output = child.finish()
                if code != 0 or 'Traceback' in output:
                    failures.append(f'{child.describe()}: exit {code}\n{output[-1500:]}')
        time.sleep(0.002)
    return failures


@pytest.mark.parametrize('node', sorted(NODE_MODULES))
def test_stop_signal_at_any_moment_exits_zero_without_traceback(node, tmp_path):
    command = [sys.executable, '-m', NODE_MODULES[node], '--ros-args']
    failures = _run_cases([(command, *case) for case in _cases()], tmp_path)
    assert not failures, '\n\n'.join(failures)


def _console_script(node):
    """Return a command equivalent to setup.py's console script of ``node``."""
    tree = ast.parse((ROOT / 'setup.py').read_text())
    scripts = next(ast.literal_eval(n.value) for n in tree.body if isinstance(n, ast.Assign)
                   and n.targets[0].id == 'CONSOLE_SCRIPTS')
    target = next(s.split('=')[1].strip() for s in scripts if s.split('=')[0].strip() == node)
    module, func = target.split(':')
    # What setuptools writes into lib/<package>/<node>.
    code = f'import sys; from {module} import {func}; sys.exit({func}())'
    return [sys.executable, '-c', code, '--ros-args']


@pytest.mark.parametrize('node', sorted(NODE_MODULES))
def test_console_script_handles_a_stop_signal_during_its_imports(node, tmp_path):
    command = _console_script(node)
    cases = [(command, signal.SIGINT, 'blocked', 0.0), (command, signal.SIGTERM, 'blocked', 0.05),
             (command, signal.SIGINT, 'ignored', 0.0), (command, signal.SIGINT, 'plain', 0.0)]
    failures = _run_cases(cases, tmp_path)
    assert not failures, '\n\n'.join(failures)


def test_signals_during_teardown_print_no_traceback(tmp_path):
    """SIGINT, SIGTERM, SIGINT, SIGTERM in a burst while running: one clean stop per node."""
    children = [Child([sys.executable, '-m', NODE_MODULES[n], '--ros-args'], 'plain',
                      signal.SIGINT, 0.0, tmp_path / f'{n}.log') for n in sorted(NODE_MODULES)]
    time.sleep(2.0)
    for child in children:
        child.send()
        for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGTERM):
            time.sleep(0.003)
            child.proc.send_signal(sig)
    for child in children:
        code, output = child.finish()
        assert code == 0 and 'Traceback' not in output, (child.command, code, output)


def test_signal_module_names_the_node_modules_of_the_node_table():
    from hydro_force_control.ros.nodegraph import NODES
    from hydro_force_control.ros.nodes import signals
    assert set(signals.NODE_MODULES) == {e.module for e in NODES} == set(NODE_MODULES.values())
