"""
A stop signal ends a ``bringup`` run the way its duration does: nodes stopped, summary printed.

bringup starts the nodes in sessions of their own, so Ctrl-C in a terminal reaches bringup only
and bringup stops them. So a SIGTERM (``kill``, a supervisor) or SIGHUP (the terminal closed)
must stop them too: killed outright, bringup would leave three node processes running the loop.
Ctrl-C (SIGINT to bringup's process group) is the way to end a run without ``--duration``:
bringup then prints the summary of what ran, says so on one line and exits 0, like the nodes.
"""

import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from hydro_force_control.ros.interfaces import TARGET_TOPIC
import pytest
from std_msgs.msg import Float64

pytestmark = pytest.mark.ros


def children(pid):
    """Return the pids of the processes whose parent is ``pid``."""
    out = []
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / 'stat').read_text()
        except OSError:
            continue
        # The command name (field 2) is in parentheses and may contain spaces.
        if int(stat.rsplit(')', 1)[1].split()[1]) == pid:
            out.append(int(entry.name))
    return out


def alive(pid):
    """Tell whether ``pid`` is a running (not zombie) process."""
    try:
        state = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
    except OSError:
        return False
    return state != 'Z'


def start_controlling(ros, tmp_path):
    """Start ``bringup --target 500`` (no duration); return it once the loop controls."""
    out, err = open(tmp_path / 'out', 'w+'), open(tmp_path / 'err', 'w+')
    proc = subprocess.Popen(
        [sys.executable, '-m', 'hydro_force_control.tools.bringup', '--target', '500'],
        stdout=out, stderr=err, env=os.environ.copy(), start_new_session=True)
    proc.out, proc.err = out, err
    targets = []
    node = ros.node('bringup_signal_probe')
    # bringup publishes the target from its run loop only (real time): the run is under way.
    node.create_subscription(Float64, TARGET_TOPIC, lambda m: targets.append(m.data), 100)
    if not ros.spin_until(lambda: len(targets) >= 50, timeout=90.0):
        text = read(err)
        stop(proc, children(proc.pid), proc.kill)
        pytest.fail(f'bringup did not run within 90 s: {text[-2000:]}')
    assert set(targets) == {500.0}
    return proc


def read(stream):
    """Return what a child wrote into ``stream`` so far."""
    stream.flush()
    stream.seek(0)
    return stream.read()


def stop(proc, nodes, send):
    """Send a stop signal with ``send``; return (exit code, stdout, stderr); reap the nodes."""
    try:
        send()
        code = proc.wait(timeout=60.0)
        deadline = time.monotonic() + 20.0
        while any(alive(p) for p in nodes) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = [p for p in nodes if alive(p)]
        return code, read(proc.out), read(proc.err), left
    finally:
        for pid in nodes:          # the old bringup left them: never leak them from the test
            if alive(pid):
                os.kill(pid, signal.SIGKILL)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.out.close()
        proc.err.close()


@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_or_sighup_to_bringup_stops_every_node(ros, tmp_path, sig):
    proc = start_controlling(ros, tmp_path)
    nodes = children(proc.pid)
    assert len(nodes) == 3, nodes
    code, out, err, left = stop(proc, nodes, lambda: proc.send_signal(sig))
    assert left == [], f'node processes {left} outlived bringup (exit {code}): {err[-2000:]}'
    assert code == 0, err[-2000:]
    assert out.strip(), f'no summary (exit {code}): {err[-2000:]}'
    summary = json.loads(out)
    assert summary['interrupted'] == sig.name
    assert summary['exit_codes'] == {'controller': 0, 'deadtime_relay': 0, 'plant': 0}
    assert 'Traceback' not in err


def test_ctrl_c_ends_a_run_without_duration_with_its_summary(ros, tmp_path):
    proc = start_controlling(ros, tmp_path)
    nodes = children(proc.pid)
    code, out, err, left = stop(proc, nodes, lambda: os.killpg(proc.pid, signal.SIGINT))
    assert code == 0 and left == [], err[-2000:]
    assert out.strip(), f'no summary (exit {code}): {err[-2000:]}'
    summary = json.loads(out)
    assert summary['interrupted'] == 'SIGINT'
    assert summary['samples'] > 0 and summary['final_target_n'] == 500.0, summary
    assert summary['exit_codes'] == {'controller': 0, 'deadtime_relay': 0, 'plant': 0}
    lines = [line for line in err.splitlines() if line.startswith('bringup:')]
    assert len(lines) == 1 and 'stopped by SIGINT' in lines[0], lines
    assert 'Traceback' not in err


def test_repeated_stop_signals_do_not_break_off_the_stop(ros, tmp_path):
    # An impatient user presses Ctrl-C again (and a supervisor sends SIGTERM) while bringup
    # stops the nodes and writes the summary: the later signals are ignored with a line each.
    proc = start_controlling(ros, tmp_path)
    nodes = children(proc.pid)

    def signals():
        os.killpg(proc.pid, signal.SIGINT)
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGINT):
            time.sleep(0.05)
            if proc.poll() is None:
                proc.send_signal(sig)
    code, out, err, left = stop(proc, nodes, signals)
    assert code == 0 and left == [], err[-2000:]
    assert 'Traceback' not in err, err[-3000:]
    summary = json.loads(out)
    assert summary['interrupted'] == 'SIGINT'
    assert summary['exit_codes'] == {'controller': 0, 'deadtime_relay': 0, 'plant': 0}
    assert 'ignored: already stopping' in err
