"""Node executables answer --help instead of starting a live node; stray arguments are errors."""

import subprocess
import sys

from conftest import NODE_MODULES
from hydro_force_control.ros.parameters import NODE_SPECS
import pytest


@pytest.mark.parametrize('node', sorted(NODE_MODULES))
def test_help_prints_usage_and_every_parameter_and_exits(node):
    result = subprocess.run([sys.executable, '-m', NODE_MODULES[node], '--help'],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith(f'usage: ros2 run hydro_force_control {node} ')
    for spec in NODE_SPECS[node]():
        assert f'  {spec.name} (' in result.stdout


@pytest.mark.parametrize('node', sorted(NODE_MODULES))
def test_an_unknown_argument_is_one_line_and_exit_2(node):
    result = subprocess.run([sys.executable, '-m', NODE_MODULES[node], '--pramas-file', 'x'],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert "unknown argument '--pramas-file'" in result.stderr
    assert result.stderr.count('\n') == 1


def test_version_help_describes_the_command():
    result = subprocess.run([sys.executable, '-m', 'hydro_force_control.tools.version',
                             '--help'], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and result.stdout.startswith('usage: version')
    assert 'hydro_force_control 0.' not in result.stdout


def test_every_node_says_at_start_up_what_it_runs_with(processes):
    import signal
    import time
    procs = {n: processes.start(n) for n in ('controller', 'plant', 'deadtime_relay')}
    expected = {'controller': 'started: algorithm paper, stabilizer on',
                'plant': 'started: preset paper_lab, environment rubber, real time at 100 Hz',
                'deadtime_relay': 'started: deadtime 0.3 s, real time'}
    end = time.monotonic() + 30.0
    while time.monotonic() < end and not all(
            expected[n] in processes.output(p) for n, p in procs.items()):
        time.sleep(0.2)
    for n, p in procs.items():
        assert expected[n] in processes.output(p), processes.output(p)
        assert processes.stop(p, signal.SIGINT) == 0
