"""
Bags over real DDS: a recorded three-node run, play into a sim-time controller, a killed recorder.

The bags are read back with ``rosbags`` (a reader nobody here wrote) and the hashes compared
with the type description files the Jazzy wheels install.
"""

import json
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time

from hydro_force_control.bag import recording, replay, storage
from hydro_force_control.control_loop import STATE_FIELDS
from hydro_force_control.ros import interfaces
from hydro_force_control.ros.nodegraph import NODES, ros_arguments
from hydro_force_control.tools import bag
import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import Reader
from std_msgs.msg import Float64, Float64MultiArray
from test_bag import installed_json_hash, short_scenario, write_bag
import yaml

pytestmark = pytest.mark.ros
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
STEPS = 200


def _bag_cmd(*args, **kwargs):
    return subprocess.Popen([sys.executable, '-m', 'hydro_force_control.tools.bag', *args],
                            env=os.environ.copy(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, **kwargs)


def _finish(proc, timeout=30.0):
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate(timeout=5.0)
    return proc.returncode, out, err


@pytest.fixture(scope='module')
def lockstep_bag(tmp_path_factory):
    """Record a 2 s lockstep run of the three nodes with ``bringup --record``."""
    tmp = tmp_path_factory.mktemp('ros_bags')
    scenario = tmp / 'short.yaml'
    scenario.write_text(
        'scenario:\n  deadtime: 0.05\n  start_time: 0.2\n  duration: 2.0\n'
        '  target: {steps: {levels: [0.0, 600.0], times: [0.0, 0.2]}}\n')
    path = tmp / 'run'
    result = subprocess.run(
        [sys.executable, '-m', 'hydro_force_control.tools.bringup', '--scenario', str(scenario),
         '--lockstep', '--record', str(path)], capture_output=True, text=True, timeout=120,
        env=os.environ.copy())
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary['exit_codes'] == {'controller': 0, 'deadtime_relay': 0, 'plant': 0,
                                     'bag_record': 0}
    return path


def test_recorded_run_reads_back_with_rosbags_as_jazzy_writes_it(lockstep_bag):
    expected = {'/head_pressure': STEPS, '/rod_pressure': STEPS, '/joint_states': STEPS,
                '/valve_command': STEPS, '/valve_command_delayed': STEPS,
                '/controller/state': STEPS, '/plant/truth': STEPS + 1}
    with Reader(lockstep_bag) as r:
        conns = {c.topic: c for c in r.connections}
        for topic, count in expected.items():
            assert conns[topic].msgtype == interfaces.PACKAGE_TOPICS[topic]
            assert conns[topic].msgcount == count, topic
            assert conns[topic].digest == installed_json_hash(conns[topic].msgtype)
        stamps = {}
        for c, t, data in r.messages():
            stamps.setdefault(c.topic, []).append(t)
        for topic, ts in stamps.items():
            assert np.all(np.diff(ts) >= 0), topic
    info = yaml.safe_load((lockstep_bag / 'metadata.yaml').read_text())
    info = info['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == 'jazzy'
    assert info['relative_file_paths'] == [f'{lockstep_bag.name}.mcap']
    assert info['files'][0]['message_count'] == info['message_count']
    by_name = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    head = by_name['/head_pressure']['topic_metadata']
    assert head['serialization_format'] == 'cdr'
    assert head['type_description_hash'] == installed_json_hash('sensor_msgs/msg/FluidPressure')
    # The plant publishes sensors reliably (docs/ros.md); endpoint info reports depth 0.
    assert [q['reliability'] for q in head['offered_qos_profiles']] == ['reliable']
    # The recorded parameters are a ROS params file of the controller (loadable as it is).
    recorded = yaml.safe_load(info['custom_data'][storage.PARAMS_KEY])
    params = recorded['controller']['ros__parameters']
    assert params['proxy_viscosity'] == 10000.0 and params['lockstep'] is True
    assert storage.load_params_files([lockstep_bag / storage.PARAMS_SIDECAR]) == params


def test_the_bag_carries_its_target_scenario_after_bringups_temp_dir_is_gone(
        lockstep_bag, ros, tmp_path):
    # Issue 11 item 4: the recorded target_scenario was bringup's temporary file, deleted when
    # the run ended, so the recorded parameters started no controller.
    from hydro_force_control.ros.nodes.controller_node import ControllerNode
    from hydro_force_control.sim.scenario import Scenario
    scenario = Scenario.from_yaml(lockstep_bag.parent / 'short.yaml')
    sidecar = lockstep_bag / storage.PARAMS_SIDECAR
    recorded = storage.load_params_files([sidecar])['target_scenario']
    carried = lockstep_bag / storage.TARGET_SCENARIO_FILE
    assert Path(recorded).is_file() and Path(recorded) == carried.resolve()
    assert storage.recorded_parameters(lockstep_bag)['target_scenario'] == recorded
    # The recorded parameters start a controller that runs the scenario's profile from its
    # start time.
    node = ros.add(ControllerNode(context=ros.context, cli_args=[
        '--ros-args', '--params-file', str(sidecar)]))
    assert node.loop.profile == scenario.target
    assert node.loop.supervisor.start_time == pytest.approx(scenario.start_time)
    # A bag moved elsewhere names its own copy, and replays with it to the recorded commands.
    moved = tmp_path / 'moved'
    shutil.copytree(lockstep_bag, moved)
    params = storage.recorded_parameters(moved)
    assert params['target_scenario'] == str((moved / storage.TARGET_SCENARIO_FILE).resolve())
    out = tmp_path / 'replayed'
    assert bag.main(['replay', str(moved), '--out', str(out)]) == 0
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['parameters'] == 'recorded' and metrics['max_abs_du'] == 0.0
    result = replay.replay(recording.Recording(moved), replay.replay_config(params))
    t, f_d = result.columns['t'], result.columns['f_d']
    active = result.columns['active'] == 1.0
    assert active.any()
    np.testing.assert_array_equal(f_d[active], [scenario.target(x) for x in t[active]])


def test_lockstep_recording_is_stamped_in_simulated_time(lockstep_bag):
    """A 2 s lockstep run is a 2 s bag: each message at the /clock time it arrived at."""
    rec = recording.Recording(lockstep_bag)
    for topic in ('/head_pressure', '/rod_pressure', '/joint_states'):
        s = rec.series[topic]
        # The sensors of step k arrive after the step's /clock: stamped t_k, their header.
        assert len(s.t_ns), f'not observed: no {topic} message in the lockstep bag'
        np.testing.assert_array_equal(s.t_ns, s.stamp_ns)
        assert s.t_ns[0] == 0 and s.t_ns[-1] == (STEPS - 1) * 10_000_000
    state = rec.series[interfaces.STATE_TOPIC]
    t_state = np.round(state.values[:, STATE_FIELDS.index('t')] * 1e9).astype(np.int64)
    # The controller's outputs race the next step's /clock (the plant may already have it):
    # the step that published them, or the next one.
    assert set(np.unique(state.t_ns - t_state)) <= {0, 10_000_000}
    with Reader(lockstep_bag) as r:
        assert r.start_time == 0
        assert r.end_time - r.start_time <= STEPS * 10_000_000 + 1


def test_replay_with_recorded_parameters_reproduces_the_commands_exactly(lockstep_bag, tmp_path):
    out = tmp_path / 'same'
    assert bag.main(['replay', str(lockstep_bag), '--out', str(out)]) == 0
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['parameters'] == 'recorded' and metrics['compared'] == STEPS
    assert metrics['max_abs_du'] == 0.0 and metrics['active_cycles'] > 0
    # From the raw sensor topics: lockstep matches the sensor sets by stamp, also exact.
    out = tmp_path / 'sensors'
    assert bag.main(['replay', str(lockstep_bag), '--mode', 'sensors', '--out', str(out)]) == 0
    assert json.loads((out / 'metrics.json').read_text())['max_abs_du'] == 0.0
    out = tmp_path / 'viscous'
    assert bag.main(['replay', str(lockstep_bag), '-p', 'proxy_viscosity:=30000.0', '--out',
                     str(out)]) == 0
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['max_abs_du'] > 1e-3 and (out / 'replay.png').stat().st_size > 10000


def test_rosbags_bag_played_into_a_sim_time_controller_matches_offline_replay(
        ros, processes, tmp_path):
    scenario = short_scenario()
    from hydro_force_control.sim.simulation import simulate
    path = write_bag(tmp_path / 'inputs', simulate(scenario), with_state=False)
    entry = next(e for e in NODES if e.name == 'controller')
    ctl = processes.start('controller', *ros_arguments(entry, {'use_sim_time': 'true'})[1:])
    io = ros.node('bag_test_io')
    rows = []
    io.create_subscription(Float64MultiArray, 'controller/state',
                           lambda m: rows.append(list(m.data)), RELIABLE)
    assert ros.spin_until(lambda: io.count_publishers('controller/state') > 0, 15.0), \
        processes.output(ctl)
    # At a quarter of the recorded rate each sensor message is due 20 ms of wall time before
    # the tick it feeds (5 ms at rate 1): the comparison below is about the controller's
    # arithmetic on played inputs, not about how fast a loaded machine delivers them.
    player = _bag_cmd('play', str(path), '--clock', '1000', '--rate', '0.25',
                      '--wait-for-subscribers', '15', '--delay', '0.5')
    try:
        end = time.monotonic() + 40.0
        while player.poll() is None and time.monotonic() < end:
            ros.spin_for(0.05)
        ros.spin_for(0.3)
        code, out, err = _finish(player)
        assert code == 0, err
    finally:
        if player.poll() is None:
            player.kill()
        _finish(player, 5.0)
    assert json.loads(out)['published']['/joint_states'] == len(simulate(scenario))
    si = {n: i for i, n in enumerate(STATE_FIELDS)}
    live = np.array([r for r in rows if r[si['t']] > 0.0])
    assert live.ndim == 2, f'no cycle on the played clock ({len(rows)} state messages)'
    ticks = np.round(live[:, si['t']] * 1e9).astype(np.int64)
    # The controller ticks on its 100 Hz timer on the /clock time: one cycle per 10 ms once
    # the clock runs (the first ticks follow the jump from 0 to the bag's start).
    assert len(live) > 150
    config = replay.replay_config({})
    offline = replay.replay_sensors(recording.Recording(path), config, ticks_ns=ticks)
    active = live[:, si['active']] == 1.0
    assert active.sum() > 100
    # Every sensor message is due 5 ms before a tick. A cycle whose inputs the node had
    # received runs on the same doubles as offline; when the node lags (the burst after the
    # clock jumps to the bag's start, or a DDS delivery later than 5 ms) a tick runs on older
    # inputs, and the difference lives on in the proxy velocity (decaying by
    # M_x / (M_x + B_x T) = 0.074 per cycle) and in the energy window (30 cycles). So: u is
    # identical to 1e-12 on every cycle after 35 cycles of identical inputs, and most are.
    same = active == (offline.active == 1.0)
    for name in ('f', 'f_d', 'v'):
        same &= (live[:, si[name]] == offline.columns[name]) | ~active
    settled = np.array([same[max(0, k - 35):k + 1].all() for k in range(len(live))])
    assert same.mean() > 0.9 and settled.sum() > 100
    np.testing.assert_allclose(live[settled, si['u']], offline.u[settled], rtol=0, atol=1e-12)
    assert np.max(np.abs(live[:, si['u']] - offline.u)) < 0.01
    assert ctl.poll() is None


def test_recorder_stops_cleanly_and_a_killed_recorders_bag_is_reindexed(ros, tmp_path):
    io = ros.node('bag_test_talker')
    pub = io.create_publisher(Float64, 'bag_test_chatter', RELIABLE)
    killed = tmp_path / 'killed'
    rec = _bag_cmd('record', '-o', str(killed), '--topics', '/bag_test_chatter',
                   '--params-node', '')
    timed = tmp_path / 'timed'
    rec2 = _bag_cmd('record', '-o', str(timed), '--topics', '/bag_test_chatter',
                    '--duration', '8.0', '--params-node', '')
    try:
        assert ros.spin_until(lambda: pub.get_subscription_count() >= 2, 15.0)
        sent = 0
        end = time.monotonic() + 2.6
        while time.monotonic() < end:
            pub.publish(Float64(data=float(sent)))
            sent += 1
            ros.spin_for(0.01)
        rec.send_signal(signal.SIGKILL)
        _finish(rec, 5.0)
        # --duration (8 s from its start) covers the publishing, which begins once both
        # recorders have subscribed.
        assert rec2.poll() is None, 'the timed recorder ended before the publishing did'
        code, out, err = _finish(rec2)
    finally:
        for p in (rec, rec2):
            if p.poll() is None:
                p.kill()
            _finish(p, 5.0)
    assert code == 0, err
    assert (timed / 'metadata.yaml').is_file()
    with Reader(timed) as r:
        assert r.connections[0].msgcount == sent
    assert not (killed / 'metadata.yaml').exists()
    assert bag.main(['reindex', str(killed)]) == 0
    with Reader(killed) as r:
        (c,) = r.connections
        # Flushed once per second: the last (< 1 s) chunk of a kill -9 is lost.
        assert 100 <= c.msgcount <= sent
        assert c.digest == installed_json_hash('std_msgs/msg/Float64')


def _wait_recording(path, proc, timeout=30.0):
    # The recorder has begun once its mcap file exists (its imports can take seconds on a
    # loaded machine; a signal before that ends it with nothing to write).
    end = time.monotonic() + timeout
    while time.monotonic() < end and proc.poll() is None and not list(path.glob('*.mcap')):
        time.sleep(0.05)
    time.sleep(0.2)


def test_sigint_ends_a_recording_with_metadata(tmp_path):
    path = tmp_path / 'sigint'
    rec = _bag_cmd('record', '-o', str(path), '--params-node', '')
    _wait_recording(path, rec)
    rec.send_signal(signal.SIGINT)
    code, out, err = _finish(rec)
    assert code == 0 and 'Traceback' not in err, err
    assert (Path(path) / 'metadata.yaml').is_file()
    rec = _bag_cmd('record', '-o', str(tmp_path / 'sigterm'), '--params-node', '')
    _wait_recording(tmp_path / 'sigterm', rec)
    rec.send_signal(signal.SIGTERM)
    code, out, err = _finish(rec)
    assert code == 0 and 'Traceback' not in err, err
    assert (tmp_path / 'sigterm' / 'metadata.yaml').is_file()


def _limit_file_size(limit):
    # A full disk for the child: writes beyond ``limit`` bytes fail with EFBIG (SIGXFSZ
    # ignored so the write returns the error instead of killing the process).
    def preexec():
        import resource
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return preexec


def test_a_full_disk_ends_the_recording_with_one_line_and_a_recoverable_bag(ros, tmp_path):
    io = ros.node('bag_test_filler')
    pub = io.create_publisher(Float64MultiArray, 'bag_test_bulk', RELIABLE)
    out = tmp_path / 'full'
    rec = _bag_cmd('record', '-o', str(out), '--topics', '/bag_test_bulk', '--params-node',
                   '', preexec_fn=_limit_file_size(120_000))
    try:
        assert ros.spin_until(lambda: pub.get_subscription_count() >= 1, 15.0)
        # 4 kB per message, 40 kB/s: the recorder flushes (every second) before the disk fills.
        msg = Float64MultiArray(data=[float(i) for i in range(500)])
        end = time.monotonic() + 30.0
        while rec.poll() is None and time.monotonic() < end:
            pub.publish(msg)
            ros.spin_for(0.1)
        code, _, err = _finish(rec, 10.0)
    finally:
        if rec.poll() is None:
            rec.kill()
            _finish(rec, 5.0)
    assert code == 2, err
    # One error line (after the recorder's progress lines), no traceback.
    errors = [line for line in err.splitlines() if 'error:' in line]
    assert 'Traceback' not in err and len(errors) == 1, err
    assert 'cannot write the bag' in errors[0] and 'bag reindex' in errors[0]
    # What was flushed before the disk filled is readable after a reindex.
    assert bag.main(['reindex', str(out)]) == 0
    with Reader(out) as r:
        assert r.connections[0].msgcount > 10
