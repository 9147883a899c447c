"""
Bags without DDS: type hashes, offline replay, reindex of a killed writer, bad input.

The bags here are written with ``rosbags`` directly (not with the package's writer), from a
``simulate()`` run, so the replay is checked against commands the package's recorder never saw.
"""

from dataclasses import replace
import json
import os
from pathlib import Path
import shutil
import sys

from hydro_force_control.bag import BagError, recording, replay, storage
from hydro_force_control.control_loop import STATE_FIELDS
from hydro_force_control.controller import BRANCH_CODES
from hydro_force_control.ros import interfaces
from hydro_force_control.sensing import gauge_to_absolute
from hydro_force_control.sim.scenario import Scenario
from hydro_force_control.sim.simulation import simulate
from hydro_force_control.target import TargetProfile
from hydro_force_control.tools import bag
import numpy as np
import pytest
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

ROOT = Path(__file__).resolve().parents[2]
TS = get_typestore(Stores.ROS2_JAZZY)
INF = QosTime(9223372036, 854775807)
RELIABLE = Qos(QosHistory.KEEP_LAST, 10, QosReliability.RELIABLE, QosDurability.VOLATILE, INF,
               INF, QosLiveliness.AUTOMATIC, INF, False)
PACKAGE_TYPES = sorted(set(interfaces.PACKAGE_TOPICS.values()) | {'rosgraph_msgs/msg/Clock'})


def installed_json_hash(msgtype):
    """Read the hash straight from the installed type description file (wheel or Jazzy)."""
    pkg, _, name = msgtype.partition('/msg/')
    from ament_index_python.packages import get_package_share_directory, PackageNotFoundError
    try:
        share = Path(get_package_share_directory(pkg))
    except (PackageNotFoundError, OSError):   # wheels: share/ under the environment prefix
        share = Path(sys.prefix) / 'share' / pkg
    path = share / 'msg' / f'{name}.json'
    data = json.loads(path.read_text())
    return next(h['hash_string'] for h in data['type_hashes'] if h['type_name'] == msgtype)


def short_scenario(**changes):
    base = Scenario.from_yaml(str(ROOT / 'config' / 'scenarios' / 'E3.yaml'))
    scenario = replace(base, deadtime=0.1, duration=2.0, start_time=0.3,
                       target=TargetProfile.steps([0.0, 600.0], [0.0, 0.3]))
    return replace(scenario, **changes)


def serialize(msgtype, **fields):
    return TS.serialize_cdr(TS.types[msgtype](**fields), msgtype)


def header(ns):
    T = TS.types
    return T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](
        sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id='')


def state_bytes(values):
    T = TS.types
    layout = T['std_msgs/msg/MultiArrayLayout'](dim=[T['std_msgs/msg/MultiArrayDimension'](
        label=','.join(STATE_FIELDS), size=len(STATE_FIELDS), stride=len(STATE_FIELDS))],
        data_offset=0)
    return serialize('std_msgs/msg/Float64MultiArray', layout=layout,
                     data=np.asarray(values, dtype=np.float64))


def write_bag(path, trace, t0_ns=1_000_000_000, with_state=True, params=None):
    """Write a trace's sensors, target and controller state as a Jazzy-style bag (rosbags)."""
    period_ns = 10_000_000
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        if params is not None:
            w.set_custom_data(storage.PARAMS_KEY, json.dumps(params))
        conns = {}
        for topic in ('/head_pressure', '/rod_pressure', '/joint_states', '/target_force',
                      '/controller/state', '/valve_command'):
            if not with_state and topic in ('/controller/state', '/valve_command'):
                continue
            conns[topic] = w.add_connection(topic, interfaces.PACKAGE_TOPICS[topic], typestore=TS,
                                            offered_qos_profiles=[RELIABLE])
        for k in range(len(trace)):
            # Sensors half a period before cycle k (the order a node sees them in).
            ns = t0_ns + k * period_ns + period_ns // 2
            for topic, p in (('/head_pressure', trace.p_h[k]), ('/rod_pressure', trace.p_r[k])):
                w.write(conns[topic], ns, serialize(
                    'sensor_msgs/msg/FluidPressure', header=header(ns),
                    fluid_pressure=gauge_to_absolute(p), variance=0.0))
            w.write(conns['/joint_states'], ns, serialize(
                'sensor_msgs/msg/JointState', header=header(ns), name=['cylinder'],
                position=np.array([trace.position[k]]), velocity=np.array([], dtype=float),
                effort=np.array([], dtype=float)))
            w.write(conns['/target_force'], ns, serialize('std_msgs/msg/Float64',
                                                          data=float(trace.f_d[k])))
            if with_state:
                tick = t0_ns + (k + 1) * period_ns
                row = dict.fromkeys(STATE_FIELDS, 0.0)
                row.update(t=tick * 1e-9, f_d=trace.f_d[k], f=trace.f[k], u=trace.u_cmd[k],
                           v=trace.v_est[k], v_x_raw=trace.v_x_raw[k], v_x=trace.v_x[k],
                           V_RE=trace.V_RE[k], V_D=trace.V_D[k], limited=trace.limited[k],
                           branch=BRANCH_CODES['push'], active=float(trace.active[k]),
                           armed=1.0, position=trace.position[k],
                           stiffness_estimate=trace.stiffness_estimate[k],
                           deadtime_estimate=trace.deadtime_estimate[k])
                w.write(conns['/controller/state'], tick + 500_000,
                        state_bytes([row[n] for n in STATE_FIELDS]))
                w.write(conns['/valve_command'], tick + 400_000,
                        serialize('std_msgs/msg/Float64', data=float(trace.u_cmd[k])))
    return path


@pytest.fixture(scope='module')
def sim_bag(tmp_path_factory):
    scenario = short_scenario()
    trace = simulate(scenario)
    path = tmp_path_factory.mktemp('bags') / 'sim'
    return write_bag(path, trace), trace, scenario


@pytest.mark.parametrize('msgtype', PACKAGE_TYPES)
def test_installed_type_hashes_equal_the_rosbags_rihs01_computation(msgtype):
    assert storage.installed_type_hash(msgtype) == installed_json_hash(msgtype)
    assert TS.hash_rihs01(msgtype) == installed_json_hash(msgtype)


def test_state_replay_of_a_simulated_run_reproduces_its_commands_bit_for_bit(sim_bag):
    path, trace, scenario = sim_bag
    rec = recording.Recording(path)
    config = replay.ReplayConfig(scenario.controller, scenario.actuator)
    result = replay.replay_state(rec, config)
    # Same inputs (CDR carries the doubles exactly), same arithmetic: identical doubles.
    np.testing.assert_array_equal(result.u, trace.u_cmd)
    np.testing.assert_array_equal(result.v_x, trace.v_x)
    assert np.any(trace.u_cmd != 0.0)


def test_state_replay_reproduces_the_guard_and_the_online_estimates_bit_for_bit(tmp_path):
    # The estimators run in the control loop on the recorded inputs (f, v, position): the
    # replay recomputes the commands and the estimates exactly, from the recorded parameters.
    scenario = short_scenario(duration=3.0, controller=replace(
        short_scenario().controller, first_contact_guard=True, estimate_stiffness=True,
        estimate_deadtime=True, estimated_stiffness=2.0e5, estimated_deadtime=0.2))
    trace = simulate(scenario)
    rec = recording.Recording(write_bag(tmp_path / 'estimating', trace))
    np.testing.assert_array_equal(rec.state()['stiffness_estimate'], trace.stiffness_estimate)
    result = replay.replay_state(rec, replay.ReplayConfig(scenario.controller, scenario.actuator))
    np.testing.assert_array_equal(result.u, trace.u_cmd)
    np.testing.assert_array_equal(result.stiffness_estimate, trace.stiffness_estimate)
    np.testing.assert_array_equal(result.deadtime_estimate, trace.deadtime_estimate)
    assert result.comparison()['max_abs_du'] == 0.0
    assert trace.stiffness_estimate[-1] != 2.0e5 and trace.deadtime_estimate[-1] != 0.2
    # The same recording replayed with the paper's law: other commands, configured values.
    plain = replay.replay_state(rec, replay.ReplayConfig(
        replace(scenario.controller, first_contact_guard=False, estimate_stiffness=False,
                estimate_deadtime=False), scenario.actuator))
    assert plain.comparison()['max_abs_du'] > 1e-3
    assert set(plain.stiffness_estimate[plain.active == 1.0]) == {2.0e5}


def test_state_rows_of_older_bags_read_the_estimates_as_nan(tmp_path):
    trace = simulate(short_scenario(duration=0.5))
    path = write_bag(tmp_path / 'old', trace)
    rec = recording.Recording(path)
    values = rec.series[interfaces.STATE_TOPIC].values
    rec.series[interfaces.STATE_TOPIC].values = values[:, :STATE_FIELDS.index('position') + 1]
    state = rec.state()
    assert np.all(np.isnan(state['stiffness_estimate'])) and np.all(
        np.isnan(state['deadtime_estimate']))
    assert np.array_equal(state['position'], trace.position)
    tr = recording.recording_trace(rec)
    assert np.all(np.isnan(tr.stiffness_estimate))


def test_sensor_replay_of_a_simulated_run_reproduces_its_commands(sim_bag):
    path, trace, scenario = sim_bag
    rec = recording.Recording(path)
    config = replay.ReplayConfig(scenario.controller, scenario.actuator)
    result = replay.replay_sensors(rec, config)
    active = trace.active
    # The force goes through absolute FluidPressure ((p + 101325) - 101325: ~1e-13 N) and the
    # velocity is differenced over integer-nanosecond stamps (~1e-16 relative).
    np.testing.assert_allclose(result.f[active], trace.f[active], rtol=0, atol=1e-9)
    np.testing.assert_allclose(result.u, trace.u_cmd, rtol=0, atol=1e-9)


def test_replay_command_writes_csv_bag_metrics_plot_and_other_viscosity_differs(sim_bag,
                                                                                tmp_path):
    path, trace, scenario = sim_bag
    out = tmp_path / 'same'
    assert bag.main(['replay', str(path), '--out', str(out)]) == 0
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['mode'] == 'state' and metrics['max_abs_du'] == 0.0
    assert {p.name for p in out.iterdir()} == {'replay.csv', 'bag', 'metrics.json',
                                               'replay.png'}
    with Reader(out / 'bag') as r:
        topics = {c.topic: c.msgcount for c in r.connections}
    assert topics[replay.REPLAY_COMMAND_TOPIC] == len(trace) == topics['/valve_command']
    params = tmp_path / 'viscous.yaml'
    params.write_text('controller:\n  ros__parameters:\n    proxy_viscosity: 40000.0\n')
    out2 = tmp_path / 'viscous'
    assert bag.main(['replay', str(path), '--params', str(params), '--out', str(out2)]) == 0
    metrics2 = json.loads((out2 / 'metrics.json').read_text())
    assert metrics2['proxy_viscosity'] == 40000.0 and metrics2['max_abs_du'] > 1e-3
    assert (out2 / 'replay.png').stat().st_size > 10000
    csv = np.genfromtxt(out2 / 'replay.csv', delimiter=',', names=True)
    np.testing.assert_array_equal(csv['u_recorded'], trace.u_cmd)


def test_plot_and_export_of_a_bag(sim_bag, tmp_path):
    path, trace, _ = sim_bag
    assert bag.main(['plot', str(path), '--out', str(tmp_path / 'p.png')]) == 0
    assert (tmp_path / 'p.png').stat().st_size > 10000
    assert bag.main(['export', str(path), '--csv', str(tmp_path / 'x.csv')]) == 0
    data = np.genfromtxt(tmp_path / 'x.csv', delimiter=',', names=True)
    np.testing.assert_array_equal(data['u_cmd'], trace.u_cmd)
    np.testing.assert_allclose(data['p_h'], trace.p_h, rtol=0, atol=1e-6)


def test_reindex_recovers_the_flushed_part_of_a_killed_writers_bag(tmp_path):
    path = tmp_path / 'killed'
    w = storage.BagWriter(path)
    w.add_topic('/target_force', 'std_msgs/msg/Float64', [RELIABLE])
    for k in range(150):
        data = serialize('std_msgs/msg/Float64', data=float(k))
        w.write('/target_force', 1_000_000 * (k + 1), data)
        if k == 99:
            w.flush()
    # "kill -9": copy what is on disk now, without close().
    w.writer.storage.bio.flush()
    dead = tmp_path / 'dead'
    shutil.copytree(path, dead)
    assert not (dead / 'metadata.yaml').exists()
    with pytest.raises(BagError, match='reindex'):
        storage.open_reader(dead)
    assert storage.reindex(dead) == {'/target_force': 100}
    with Reader(dead) as r:
        values = [TS.deserialize_cdr(d, c.msgtype).data for c, _, d in r.messages()]
        assert r.connections[0].ext.offered_qos_profiles == [RELIABLE]
    assert values == [float(k) for k in range(100)]
    w.close()


def _error(capsys, argv):
    code = bag.main(argv)
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and 'Traceback' not in err, err
    return err


def test_bad_input_gives_one_line_errors_and_no_partial_output(sim_bag, tmp_path, capsys):
    path = sim_bag[0]
    assert 'does not exist' in _error(capsys, ['replay', str(tmp_path / 'nope'), '--out',
                                               str(tmp_path / 'o1')])
    corrupt = tmp_path / 'corrupt'
    shutil.copytree(path, corrupt)
    mcap = next(corrupt.glob('*.mcap'))
    mcap.write_bytes(mcap.read_bytes()[:5000])
    assert 'cannot read bag' in _error(capsys, ['plot', str(corrupt), '--out',
                                                str(tmp_path / 'c.png')])
    assert not (tmp_path / 'c.png').exists()
    garbage = tmp_path / 'garbage'
    garbage.mkdir()
    (garbage / 'metadata.yaml').write_text(': : not yaml [')
    assert 'cannot read bag' in _error(capsys, ['info', str(garbage)])
    assert 'not a bag' in _error(capsys, ['export', str(tmp_path), '--csv',
                                          str(tmp_path / 'e.csv')])
    nonempty = tmp_path / 'full'
    nonempty.mkdir()
    (nonempty / 'x').write_text('x')
    assert 'not empty' in _error(capsys, ['replay', str(path), '--out', str(nonempty)])
    assert 'not empty' in _error(capsys, ['record', '-o', str(nonempty)])


def test_bags_without_the_needed_topics_or_with_unknown_types_are_refused(tmp_path, capsys):
    path = tmp_path / 'other'
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection('/chatter', 'std_msgs/msg/String', typestore=TS)
        w.write(c, 1, serialize('std_msgs/msg/String', data='hi'))
        msgdef = 'float64 x\n'
        u = w.add_connection('/custom', 'foo_msgs/msg/Bar', msgdef=msgdef,
                             rihs01='RIHS01_' + '0' * 64)
        w.write(u, 2, b'\x00\x01\x00\x00' + bytes(8))
    err = _error(capsys, ['replay', str(path), '--out', str(tmp_path / 'r')])
    assert '/head_pressure' in err and 'no messages' in err
    assert not (tmp_path / 'r').exists()
    assert '/controller/state' in _error(capsys, ['plot', str(path), '--out',
                                                  str(tmp_path / 'p.png')])
    assert 'foo_msgs/msg/Bar' in _error(capsys, ['play', str(path)])
    wrong = tmp_path / 'wrong'
    with Writer(wrong, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection('/controller/state', 'std_msgs/msg/String', typestore=TS)
        w.write(c, 1, serialize('std_msgs/msg/String', data='hi'))
    assert 'expected std_msgs/msg/Float64MultiArray' in _error(
        capsys, ['export', str(wrong), '--csv', str(tmp_path / 'w.csv')])


def test_writer_metadata_is_version_9_mcap_with_installed_hashes(tmp_path):
    path = tmp_path / 'meta'
    w = storage.BagWriter(path, custom_data={'k': 'v'})
    w.add_topic('/head_pressure', 'sensor_msgs/msg/FluidPressure', [RELIABLE])
    w.write('/head_pressure', 5, serialize('sensor_msgs/msg/FluidPressure', header=header(5),
                                           fluid_pressure=1.0, variance=0.0))
    w.close()
    import yaml
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == os.environ.get('ROS_DISTRO', 'jazzy')
    assert info['custom_data'] == {'k': 'v'}
    meta = info['topics_with_message_count'][0]['topic_metadata']
    assert meta['type_description_hash'] == installed_json_hash('sensor_msgs/msg/FluidPressure')
    assert meta['offered_qos_profiles'][0]['reliability'] == 'reliable'


def test_replay_reads_values_as_ros_does_and_lists_the_overrides(sim_bag, tmp_path):
    path, _, _ = sim_bag
    runs = {}
    for label, args in (('plain', ['-p', 'proxy_viscosity:=30000.0']),
                        ('exponent', ['-p', 'proxy_viscosity:=3.0e4'])):
        out = tmp_path / label
        assert bag.main(['replay', str(path), *args, '--out', str(out)]) == 0
        runs[label] = json.loads((out / 'metrics.json').read_text())
    assert runs['exponent']['proxy_viscosity'] == 30000.0
    assert runs['exponent']['max_abs_du'] == runs['plain']['max_abs_du'] > 1e-3
    assert runs['exponent']['overrides'] == {'proxy_viscosity': 30000.0}
    assert '-p proxy_viscosity:=30000.0' in runs['exponent']['parameters']
    params = tmp_path / 'exp.yaml'
    params.write_text('controller:\n  ros__parameters:\n    proxy_viscosity: 3.0e4\n')
    out = tmp_path / 'file'
    assert bag.main(['replay', str(path), '--params', str(params), '--out', str(out)]) == 0
    assert json.loads((out / 'metrics.json').read_text())['max_abs_du'] == \
        runs['plain']['max_abs_du']


def test_replay_refuses_an_unknown_parameter_naming_the_closest(sim_bag, tmp_path, capsys):
    path, _, _ = sim_bag
    assert bag.main(['replay', str(path), '-p', 'proxy_viscocity:=3.0e4', '--out',
                     str(tmp_path / 'x')]) == 2
    err = capsys.readouterr().err
    assert 'unknown controller parameter proxy_viscocity (did you mean proxy_viscosity?)' \
        in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize('blocked', ['rosbags', 'mcap'])
def test_bag_without_its_dependencies_says_what_to_install(tmp_path, blocked):
    code = ('import importlib.abc, sys\n'
            'class B(importlib.abc.MetaPathFinder):\n'
            '    def find_spec(self, name, path=None, target=None):\n'
            f'        if name.split(".")[0] == {blocked!r}:\n'
            '            raise ImportError(name=name)\n'
            'sys.meta_path.insert(0, B())\n'
            'from hydro_force_control.tools import bag\n'
            f'sys.exit(bag.main(["reindex", {str(tmp_path)!r}]))\n')
    import subprocess
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 2, result.stderr
    assert result.stderr.count('\n') == 1 and 'Traceback' not in result.stderr
    assert f'{blocked} is not installed' in result.stderr and 'pip install rosbags' in \
        result.stderr
