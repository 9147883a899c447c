"""
``realtime_priority``: every thread of a node process under SCHED_FIFO, or a refusal to start.

The positive case needs a machine that allows SCHED_FIFO (root, CAP_SYS_NICE or an rtprio
limit) and is skipped elsewhere; the refusal is produced for real by starting the node without
CAP_SYS_NICE and with an rtprio limit of 0.
"""

import ctypes
import os
import resource
import subprocess
import sys
import time

from hydro_force_control.ros.parameters import NODE_SPECS
import pytest

pytestmark = pytest.mark.ros
NODE_MODULES = {
    'controller': 'hydro_force_control.ros.nodes.controller_node',
    'plant': 'hydro_force_control.ros.nodes.plant_node',
    'deadtime_relay': 'hydro_force_control.ros.nodes.deadtime_relay_node',
}
PR_CAPBSET_DROP, CAP_SYS_NICE = 24, 23


def _fifo_allowed():
    probe = 'import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))'
    return subprocess.run([sys.executable, '-c', probe], capture_output=True).returncode == 0


def _without_realtime():
    # In the child before exec: no rtprio allowance, and CAP_SYS_NICE out of the bounding set
    # (so a root test run loses it too at exec).
    resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
    ctypes.CDLL(None, use_errno=True).prctl(PR_CAPBSET_DROP, CAP_SYS_NICE, 0, 0, 0)


def test_every_node_declares_realtime_priority_read_only_off_by_default():
    """One row per node, default 0 (the default scheduler), range 0-99, read-only."""
    for name, specs in NODE_SPECS.items():
        row = next(s for s in specs() if s.name == 'realtime_priority')
        assert (row.type, row.default, row.min, row.max, row.read_only) == (int, 0, 0, 99, True)


def _policies(pid):
    # {thread id: (scheduling policy, priority)} of every thread of process ``pid``.
    out = {}
    for tid in sorted(int(t) for t in os.listdir(f'/proc/{pid}/task')):
        try:
            out[tid] = (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority)
        except ProcessLookupError:      # a thread that ended meanwhile
            pass
    return out


@pytest.mark.skipif(not _fifo_allowed(), reason='this machine does not allow SCHED_FIFO')
@pytest.mark.parametrize('node', ['controller', 'deadtime_relay', 'plant'])
def test_realtime_priority_puts_every_thread_of_the_node_under_sched_fifo(processes, node):
    """-p realtime_priority:=20: each thread (DDS ones included) is SCHED_FIFO 20."""
    proc = processes.start(node, '-p', f'{node}:realtime_priority:=20')
    end = time.monotonic() + 30.0
    while time.monotonic() < end and 'started' not in processes.output(proc):
        assert proc.poll() is None, processes.output(proc)
        time.sleep(0.1)
    assert 'started' in processes.output(proc), processes.output(proc)
    # The node logs 'started' as it is built, and raises the priority just after (process.run):
    # a loaded machine can show the threads in between, so wait for the policy.
    end = time.monotonic() + 30.0
    while time.monotonic() < end and set(_policies(proc.pid).values()) != {(os.SCHED_FIFO, 20)}:
        assert proc.poll() is None, processes.output(proc)
        time.sleep(0.1)
    policies = _policies(proc.pid)
    assert len(policies) > 1                # the DDS threads are there too
    assert set(policies.values()) == {(os.SCHED_FIFO, 20)}, policies
    assert processes.stop(proc) == 0, processes.output(proc)


@pytest.mark.parametrize('node', ['controller', 'deadtime_relay', 'plant'])
def test_a_priority_the_system_refuses_stops_the_node_with_one_line(node):
    """Without CAP_SYS_NICE and rtprio: exit 2, one error line saying what to grant."""
    proc = subprocess.run(
        [sys.executable, '-m', NODE_MODULES[node], '--ros-args', '-p',
         f'{node}:realtime_priority:=50'],
        capture_output=True, text=True, timeout=60, preexec_fn=_without_realtime)
    errors = [line for line in proc.stderr.splitlines() if 'error' in line]
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert 'Traceback' not in proc.stderr + proc.stdout
    assert len(errors) == 1, proc.stderr
    assert 'realtime_priority 50: SCHED_FIFO not permitted' in errors[0]
    assert 'CAP_SYS_NICE' in errors[0] and 'limits.conf' in errors[0]
