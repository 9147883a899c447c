"""
End to end over real DDS with the three node processes.

Real-time control and fail-closed recovery, the relay's measured delay, and a lockstep run equal
to the offline ``simulate()``.
"""

from dataclasses import replace
import json
import os
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from hydro_force_control.control_loop import STATE_FIELDS
from hydro_force_control.ros.nodegraph import NODES, parameter_overrides, ros_arguments
from hydro_force_control.ros.nodes.topics import qos
from hydro_force_control.sim.scenario import Scenario
from hydro_force_control.sim.simulation import simulate
from hydro_force_control.target import TargetProfile
from hydro_force_control.tools import bringup_engine
import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64, Float64MultiArray

pytestmark = pytest.mark.ros
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
DEADTIME = 0.05


def _ros_args(name, **arguments):
    entry = next(e for e in NODES if e.name == name)
    return ros_arguments(entry, {k: str(v) for k, v in arguments.items()})[1:]


def test_real_time_control_plant_kill_and_restart(ros, processes):
    """Settle at 500 N then 800 N; a killed plant gives u = 0 in time; a new plant resumes."""
    ctl = processes.start('controller', *_ros_args('controller'))
    processes.start('deadtime_relay', *_ros_args('deadtime_relay', deadtime=DEADTIME))
    plant = processes.start('plant', *_ros_args('plant'))
    io = ros.node('e2e_io')
    states, commands, delays = [], [], []
    io.create_subscription(Float64MultiArray, 'controller/state',
                           lambda m: states.append(dict(zip(STATE_FIELDS, m.data))), RELIABLE)
    # Each command with the time the controller published it (the DDS source timestamp, the
    # system clock): on a loaded machine this process can take a command from its queue long
    # after it was sent, and the fail-closed time is the controller's, not this reader's.
    io.create_subscription(Float64, 'valve_command', lambda m, info: commands.append(
        (info['source_timestamp'] * 1e-9, m.data)), RELIABLE)
    io.create_subscription(Float64, 'deadtime_relay/measured_delay',
                           lambda m: delays.append(m.data), RELIABLE)
    relay_diag = []
    io.create_subscription(DiagnosticArray, '/diagnostics', lambda m: relay_diag.extend(
        s for s in m.status if s.name.endswith('deadtime_relay')), 10)
    target = io.create_publisher(Float64, 'target_force', qos('target'))
    # The controller waits for a target before it controls; transient local: it gets this one
    # whenever it subscribes.
    target.publish(Float64(data=500.0))
    assert ros.spin_until(lambda: len(states) > 10 and states[-1]['active'] == 1.0, 20.0), \
        processes.output(ctl)

    def settle(level, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            target.publish(Float64(data=level))
            ros.spin_for(0.1)
            recent = [s['f'] for s in states[-50:]]
            if len(recent) == 50 and max(abs(f - level) for f in recent) < 0.05 * level:
                return True
        return False

    assert settle(500.0, 15.0), states[-1]
    assert settle(800.0, 15.0), states[-1]
    # The relay never releases a command early (how late it is on a loaded machine is a
    # benchmark figure: `python -m bench ros` reports the relay's delay error p99).
    assert len(delays) > 100
    assert min(delays) >= DEADTIME - 1e-6
    assert ros.spin_until(lambda: relay_diag, 3.0)

    # Kill the plant: u = 0 within sensor_timeout + one period of the last sensor data.
    plant.kill()
    plant.wait(timeout=5.0)
    killed = time.time()
    bound = 0.1 + 0.01 + 0.03
    # Wait for the first u = 0 and for the commands published 0.1 s beyond the bound, however
    # late a loaded machine delivers them (a fixed wait can end before they arrive).
    assert ros.spin_until(lambda: any(t > killed and u == 0.0 for t, u in commands)
                          and commands[-1][0] > killed + bound + 0.1, 20.0), \
        (f'not observed: u = 0 and the commands up to {bound + 0.1:.2f} s after the plant was '
         f'killed (received: {[(round(t - killed, 3), u) for t, u in commands[-5:]]} (s after '
         f'the kill, u); load {os.getloadavg()[0]:.2f})')
    zero = [t for t, u in commands if t > killed and u == 0.0]
    assert zero[0] - killed <= bound, \
        (f'controller did not fail closed in time: u = 0 published {zero[0] - killed:.3f} s '
         f'after the plant was killed (bound {bound} s: sensor_timeout + a period + 30 ms; '
         f'load {os.getloadavg()[0]:.2f})')
    assert all(u == 0.0 for t, u in commands if t > killed + bound)

    # A new plant: control resumes (from a reset proxy) and reaches the target again.
    processes.start('plant', *_ros_args('plant'))
    mark = len(states)
    assert ros.spin_until(lambda: any(s['active'] for s in states[mark:]), 20.0)
    assert settle(800.0, 15.0)
    assert ctl.poll() is None


def test_all_nodes_exit_zero_on_sigint_and_sigterm(processes):
    import signal
    procs = [processes.start(n, *_ros_args(n)) for n in ('controller', 'deadtime_relay',
                                                         'plant')]
    time.sleep(2.0)
    codes = [processes.stop(p, sig) for p, sig in zip(
        procs, (signal.SIGINT, signal.SIGTERM, signal.SIGTERM))]
    assert codes == [0, 0, 0], [processes.output(p) for p in procs]
    assert all('Traceback' not in processes.output(p) for p in procs)


# The first-contact guard with both online estimates (docs/first-contact.md).
EXTENSIONS = {'first_contact_guard': True, 'estimate_stiffness': True, 'estimate_deadtime': True}


@pytest.mark.parametrize('name, stabilizer, deadtime, algorithm, extensions', [
    ('E1', False, 0.0, ('paper', ()), {}),
    ('E3', True, 0.3, ('paper', ()), {}),
    # The extensions run in the node's control loop exactly as in simulate().
    ('E3', True, 0.3, ('paper', ()), EXTENSIONS),
    # A baseline with an option runs on the node exactly as in simulate(): one control loop.
    ('E3', False, 0.3, ('smith', (('window', 0.25),)), {}),
    ('E3', False, 0.3, ('admittance', ()), {}),
])
def test_lockstep_run_reproduces_the_offline_trace(name, stabilizer, deadtime, algorithm,
                                                   extensions):
    base = Scenario.from_yaml(os.path.join(ROOT, 'config', 'scenarios', f'{name}.yaml'))
    scenario = replace(base, deadtime=deadtime, duration=3.0, start_time=0.5,
                       controller=replace(base.controller, stabilizer_enabled=stabilizer,
                                          **extensions),
                       target=TargetProfile.steps([0.0, 500.0, 800.0], [0.0, 0.5, 1.5]),
                       algorithm=algorithm[0], algorithm_options=algorithm[1])
    result = bringup_engine.run({}, scenario, lockstep=True)
    trace, metrics, codes = result.trace, result.metrics, result.exit_codes
    offline = simulate(scenario)
    assert codes == {'controller': 0, 'deadtime_relay': 0, 'plant': 0}, \
        f'{codes} (-9: killed, it had not exited 10 s after its SIGINT)'
    assert len(trace) == len(offline) == scenario.steps
    np.testing.assert_array_equal(trace.t, offline.t)
    np.testing.assert_array_equal(trace.f_d, offline.f_d)
    # The only difference: the force goes through absolute FluidPressure (p + 101325 - 101325),
    # which changes the last bits of the pressures (~1e-10 Pa, ~1e-13 N).
    np.testing.assert_allclose(trace.f, offline.f, rtol=0, atol=1e-9)
    np.testing.assert_allclose(trace.u_cmd, offline.u_cmd, rtol=0, atol=1e-9)
    np.testing.assert_allclose(trace.u_applied[:-1], offline.u_applied[:-1], rtol=0, atol=1e-9)
    # Ground truth of the plant (the ROS trace records truth, not the quantised encoder).
    np.testing.assert_allclose(trace.velocity, offline.velocity, rtol=0, atol=1e-9)
    np.testing.assert_allclose(trace.contact_force, offline.contact_force, rtol=0, atol=1e-6)
    assert np.any(trace.u_cmd != 0.0) and metrics is not None
    # The K^_r and T^_d each cycle used, published on ~/state: online estimates that moved
    # from the configured values, or the configured values themselves.
    active = offline.active
    np.testing.assert_allclose(trace.stiffness_estimate[active],
                               offline.stiffness_estimate[active], rtol=1e-9)
    np.testing.assert_allclose(trace.deadtime_estimate[active],
                               offline.deadtime_estimate[active], rtol=1e-9)
    if algorithm[0] == 'paper':
        c = scenario.controller
        moved = (np.any(offline.stiffness_estimate != c.estimated_stiffness)
                 and np.any(offline.deadtime_estimate != c.estimated_deadtime))
        assert moved == bool(extensions)


def _strict(text):
    def refuse(name):
        raise ValueError(f'not JSON: {name}')
    return json.loads(text, parse_constant=refuse)


def _bringup(scenario, *args):
    result = subprocess.run(
        [sys.executable, '-m', 'hydro_force_control.tools.bringup', '--scenario', str(scenario),
         *args], capture_output=True, text=True, timeout=180, env=os.environ.copy())
    assert result.returncode == 0, result.stderr
    return _strict(result.stdout)


# E3-like at a short deadtime whose plateaus settle in lockstep (T^_d = T_d = 0.05 s): every
# plateau metric exists. Issue 11 item 1: the real-time run lacked them in 4 of 6 runs.
SHORT = ('scenario:\n  deadtime: 0.05\n  start_time: 0.2\n  duration: 6.0\n'
         '  controller: {estimated_deadtime: 0.05}\n'
         '  target: {steps: {levels: [0.0, 300.0, 600.0], times: [0.0, 0.2, 3.0]}}\n')
# Real time against lockstep, 11 runs on the shared 2-core machine (5 as it was, 6 beside 1.5
# cores of busy loops; docs/ros.md "bringup"): max_force differed by at most 17.5 N and the
# target steps arrived at most 0.032 s late. The plateau values did not agree: the overshoot
# was 5.0-35.3 % against lockstep's 3.8 % (the DDS chain adds up to a cycle per hop to the
# relay's T_d, and offline 10 ms more deadtime alone gives 17.5 %), settling 0.33-0.79 s
# against 0.41 s, steady RMS 2.2-3.8 N against 2.1 N (77 N in a run the load starved).
MAX_FORCE_TOLERANCE = 30.0      # N, 5 % of the 600 N step


@pytest.fixture(scope='module')
def bringup_runs(tmp_path_factory):
    """Return the summaries of the SHORT scenario run in lockstep and in real time."""
    scenario = tmp_path_factory.mktemp('bringup') / 'short.yaml'
    scenario.write_text(SHORT)
    return _bringup(scenario, '--lockstep'), _bringup(scenario)


def test_bringup_prints_strict_json_with_the_same_metrics_in_real_time_and_lockstep(
        bringup_runs):
    from hydro_force_control.study.metrics import TARGET_LAG_MAX
    lockstep, real_time = bringup_runs      # both parsed strictly (_strict: no NaN)
    assert lockstep['samples'] == 600 and lockstep['exit_codes'] == {
        'controller': 0, 'deadtime_relay': 0, 'plant': 0}
    assert real_time['exit_codes'] == lockstep['exit_codes']
    ls, rt = lockstep['metrics'], real_time['metrics']
    assert set(rt) == set(ls)
    # Every plateau was measured in both (null: a plateau that never settled, as a run the
    # load starved of cycles did once in real time).
    plateau_keys = ('first_overshoot_pct', 'overshoot_max_pct', 'steady_rms_max',
                    'steady_bias_max_abs', 'oscillation_max')
    assert all(ls[k] is not None and rt[k] is not None for k in plateau_keys)
    assert ls['settling_time_max'] is not None
    # The values that agree however loaded the machine (see above).
    assert ls['target_lag_max'] == 0.0 and rt['target_lag_max'] <= TARGET_LAG_MAX
    assert rt['contact_losses'] == ls['contact_losses'] == 0
    assert rt['max_force'] == pytest.approx(ls['max_force'], abs=MAX_FORCE_TOLERANCE)


# Not strict: the real-time values spread from run to run (the ranges below), and one run can
# land within the tolerances by chance (seen once in a quiet run); that is luck, not a fix of
# the DDS hops, so an XPASS must not fail the suite. What must agree is tested above.
@pytest.mark.xfail(strict=False, reason=(
    'real time adds up to a cycle per DDS hop to the deadtime: overshoot 5.0-35.3 % vs 3.8 % '
    'in lockstep, settling 0.33-0.79 s vs 0.41 s, steady RMS 2.2-77 N vs 2.1 N (11 runs)'))
def test_bringup_plateau_values_agree_in_real_time_and_lockstep(bringup_runs):
    ls, rt = (run['metrics'] for run in bringup_runs)
    assert rt['first_overshoot_pct'] == pytest.approx(ls['first_overshoot_pct'], abs=1.0)
    assert rt['settling_time_max'] == pytest.approx(ls['settling_time_max'], abs=0.05)
    assert rt['steady_rms_max'] == pytest.approx(ls['steady_rms_max'], abs=0.5)


def test_launch_and_bringup_share_the_node_table():
    with open(os.path.join(ROOT, 'launch', 'sim.launch.py')) as f:
        text = f.read()
    assert 'from hydro_force_control.ros.nodegraph import' in text and 'NODES' in text
    plant = next(e for e in NODES if e.name == 'plant')
    assert parameter_overrides(plant, {'lockstep': 'true', 'environment': 'steel'}) == {
        'environment': 'steel', 'lockstep': True}
    ctl = next(e for e in NODES if e.name == 'controller')
    assert parameter_overrides(ctl, {'lockstep': 'true'}) == {'lockstep': True,
                                                              'use_sim_time': True}
    relay = next(e for e in NODES if e.name == 'deadtime_relay')
    assert '-p' in ros_arguments(relay, {'deadtime': '0.3'})
    assert 'deadtime_relay:deadtime:=0.3' in ros_arguments(relay, {'deadtime': '0.3'})


def test_bringup_runs_the_named_run_of_an_experiment_file_and_says_which():
    from hydro_force_control.tools.bringup import load_scenario
    path = os.path.join(ROOT, 'config', 'scenarios', 'E3.yaml')
    with pytest.raises(ValueError, match=r"experiment file with runs \['Td=0.3 no stabilizer'"):
        load_scenario(path)
    with pytest.raises(ValueError, match="has no run 'Td=0.4'"):
        load_scenario(path, 'Td=0.4')
    e3 = load_scenario(path, 'Td=0.6')
    assert e3.deadtime == 0.6 and e3.controller.estimated_deadtime == 0.6
    result = subprocess.run(
        [sys.executable, '-m', 'hydro_force_control.tools.bringup', '--scenario', path,
         '--run', 'Td=0.3', '--deadtime', '0.6', '--lockstep', '--duration', '0.5'],
        capture_output=True, text=True, timeout=180, env=os.environ.copy())
    assert result.returncode == 0, result.stderr
    # --deadtime moves T^_d with the relay's deadtime (E3, not E4's mismatch), and says so.
    assert 'E3 Td=0.3: deadtime 0.6 s, T^_d 0.6 s, paper (stabilizer on)' in result.stderr
