"""
``identify BAG --out DIR`` on bags written offline: outputs, the sensor-topic path, refusals.

The bags are written with the package's writer from ``simulate()`` runs, topic by topic as
the nodes publish them (``/controller/state`` rows, absolute pressures, joint states, the
command and the relay's delayed command), with the run's controller parameters.
"""

from dataclasses import fields, replace
import math
from pathlib import Path

from hydro_force_control.bag import replay, storage
from hydro_force_control.control_loop import STATE_FIELDS
from hydro_force_control.identification import identify, RunData
from hydro_force_control.ros.parameters import controller_specs, dataclass_specs
from hydro_force_control.sensing import gauge_to_absolute
from hydro_force_control.sim.scenario import Scenario
from hydro_force_control.sim.simulation import simulate
from hydro_force_control.tools import identify as tool
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = Scenario.from_yaml(ROOT / 'config' / 'scenarios' / 'identify.yaml')
PERIOD_NS = 10_000_000


def run_parameters(scenario, lockstep=True):
    """Return the controller node's parameters for ``scenario`` (``bag record`` stores them)."""
    values = {s.name: s.default for s in controller_specs()}
    values.update({s.name: s.default for s in dataclass_specs(scenario.controller)
                   + dataclass_specs(scenario.actuator, 'actuator.')})
    values['algorithm'] = scenario.algorithm
    values.update({f'{scenario.algorithm}.{k}': float(v) for k, v in scenario.algorithm_options})
    values['lockstep'] = lockstep
    return values


def write_bag(path, scenario, trace, state=True, sensors=True, params=True):
    ts = storage.typestore()
    T = ts.types

    def ser(msgtype, **kw):
        return ts.serialize_cdr(T[msgtype](**kw), msgtype)

    def header(ns):
        return T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](
            sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id='')

    custom = ({storage.PARAMS_KEY: storage.params_file_text(run_parameters(scenario))}
              if params else None)
    w = storage.BagWriter(path, custom_data=custom)
    reliable = [storage.make_qos()]
    topics = {'/head_pressure': 'sensor_msgs/msg/FluidPressure',
              '/rod_pressure': 'sensor_msgs/msg/FluidPressure',
              '/joint_states': 'sensor_msgs/msg/JointState',
              '/valve_command': 'std_msgs/msg/Float64',
              '/valve_command_delayed': 'std_msgs/msg/Float64',
              '/controller/state': 'std_msgs/msg/Float64MultiArray'}
    if not state:
        del topics['/controller/state']
    if not sensors:
        for t in ('/head_pressure', '/rod_pressure', '/joint_states'):
            del topics[t]
    for topic, msgtype in topics.items():
        w.add_topic(topic, msgtype, reliable)
    d = int(round(scenario.deadtime / scenario.controller.period))
    layout = T['std_msgs/msg/MultiArrayLayout'](dim=[T['std_msgs/msg/MultiArrayDimension'](
        label=','.join(STATE_FIELDS), size=len(STATE_FIELDS), stride=len(STATE_FIELDS))],
        data_offset=0)
    for k in range(len(trace)):
        ns = 1_000_000_000 + k * PERIOD_NS
        if sensors:
            for topic, p in (('/head_pressure', trace.p_h[k]), ('/rod_pressure', trace.p_r[k])):
                w.write(topic, ns, ser('sensor_msgs/msg/FluidPressure', header=header(ns),
                                       fluid_pressure=gauge_to_absolute(p), variance=0.0))
            w.write('/joint_states', ns, ser(
                'sensor_msgs/msg/JointState', header=header(ns), name=['cylinder'],
                position=np.array([trace.position[k]]), velocity=np.array([], dtype=float),
                effort=np.array([], dtype=float)))
        command = float(trace.u_cmd[k])
        delayed = float(trace.u_cmd[k - d]) if k >= d else 0.0
        w.write('/valve_command', ns + 300_000, ser('std_msgs/msg/Float64', data=command))
        w.write('/valve_command_delayed', ns + 400_000,
                ser('std_msgs/msg/Float64', data=delayed))
        if state:
            row = dict.fromkeys(STATE_FIELDS, 0.0)
            row.update(t=trace.t[k], f_d=trace.f_d[k], f=trace.f[k], u=trace.u_cmd[k],
                       v=trace.v_est[k], active=float(trace.active[k]), armed=1.0,
                       position=trace.position[k], bound_min=-math.inf, bound_max=math.inf)
            w.write('/controller/state', ns + 500_000, ts.serialize_cdr(
                T['std_msgs/msg/Float64MultiArray'](
                    layout=layout, data=np.array([row[n] for n in STATE_FIELDS])),
                'std_msgs/msg/Float64MultiArray'))
    w.close()
    return path


@pytest.fixture(scope='module')
def run():
    return SCENARIO, simulate(SCENARIO)


@pytest.fixture(scope='module')
def bag(run, tmp_path_factory):
    return write_bag(tmp_path_factory.mktemp('id') / 'bag', *run)


def one_line_error(capsys, argv):
    code = tool.main(argv)
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and 'Traceback' not in err, err
    return err


def test_identify_writes_a_loadable_controller_file_and_a_report(bag, run, tmp_path, capsys):
    scenario, trace = run
    out = tmp_path / 'id'
    assert tool.main([str(bag), '--out', str(out)]) == 0
    assert 'controller.yaml' in capsys.readouterr().out
    values = storage.load_params_files([out / 'controller.yaml'])
    config = replay.replay_config(values)   # as the node and bag replay load it
    expected = identify(RunData.from_trace(trace, scenario))
    assert config.controller == expected.controller and config.actuator == expected.actuator
    assert values['algorithm'] == 'paper' and 'lockstep' not in values
    assert all(math.isnan(v) for k, v in values.items() if k.startswith('identify.'))
    report = (out / 'report.md').read_text()
    # The relay's 0.3 s came from the delayed command's lag in the lockstep bag.
    assert '| of T_d: software (relay) | 0.3 |' in report
    for image in ('run.png', 'flow.png', 'pulses.png', 'contact.png'):
        assert (out / image).stat().st_size > 1000 and f'({image})' in report
    # bag replay takes the file as it is.
    from hydro_force_control.bag.commands import replay_command
    metrics = replay_command(str(bag), str(tmp_path / 'replayed'), [str(out / 'controller.yaml')])
    assert 'controller.yaml' in metrics['parameters']


def test_the_sensor_topics_alone_give_the_same_identification(run, tmp_path, capsys):
    scenario, trace = run
    path = write_bag(tmp_path / 'sensors', scenario, trace, state=False)
    data, _, _ = tool.run_data(path)
    ident = identify(data)
    reference = identify(RunData.from_trace(trace, scenario))
    # The command of cycle k is seen with the sensors of cycle k: the same numbers.
    assert ident.deadtime.value == pytest.approx(reference.deadtime.value, abs=0.011)
    assert ident.stiffness.value == pytest.approx(reference.stiffness.value, rel=0.01)
    assert ident.actuator.flow_gain == pytest.approx(reference.actuator.flow_gain, rel=0.05)


def test_a_bag_without_parameters_is_identified_with_the_given_params_file(
        run, tmp_path, capsys):
    scenario, trace = run
    path = write_bag(tmp_path / 'bare', scenario, trace, params=False)
    params = tmp_path / 'run.yaml'
    params.write_text(storage.params_file_text(run_parameters(scenario)))
    assert tool.main([str(path), '--out', str(tmp_path / 'a')]) == 0
    assert 'carries no controller parameters' in (tmp_path / 'a' / 'report.md').read_text()
    assert tool.main([str(path), '--out', str(tmp_path / 'b'), '--params', str(params),
                      '--no-plots']) == 0
    report = (tmp_path / 'b' / 'report.md').read_text()
    assert 'carries no controller parameters' not in report and '.png' not in report


def test_bags_that_cannot_be_identified_get_one_line_saying_what_to_record(
        run, tmp_path, capsys):
    scenario, trace = run
    err = one_line_error(capsys, [str(tmp_path / 'nope'), '--out', str(tmp_path / 'o')])
    assert 'does not exist' in err
    lacking = write_bag(tmp_path / 'lacking', scenario, trace, state=False, sensors=False)
    err = one_line_error(capsys, [str(lacking), '--out', str(tmp_path / 'o')])
    assert '/head_pressure, /rod_pressure, /joint_states' in err and 'record' in err
    closed = replace(scenario, algorithm='paper', algorithm_options=(), duration=3.0)
    other = write_bag(tmp_path / 'other', closed, simulate(closed))
    err = one_line_error(capsys, [str(other), '--out', str(tmp_path / 'o')])
    assert "algorithm 'paper', not an identification run" in err
    short = replace(scenario, duration=10.0)
    cut = write_bag(tmp_path / 'cut', short, simulate(short))
    err = one_line_error(capsys, [str(cut), '--out', str(tmp_path / 'o')])
    assert 'never reaches contact' in err
    full = tmp_path / 'full'
    full.mkdir()
    (full / 'x').write_text('x')
    assert 'not empty' in one_line_error(capsys, [str(cut), '--out', str(full)])
    assert not (tmp_path / 'o').exists()      # nothing half-written


def test_the_report_lists_the_estimates_and_the_plots_exist(run, tmp_path):
    scenario, trace = run
    data = RunData.from_trace(trace, scenario)
    ident = identify(data)
    images = tool.plot_identification(ident, data, tmp_path)
    assert all((tmp_path / name).stat().st_size > 1000 for name in images)
    text = tool.report_markdown(ident, data, images)
    assert f'{ident.deadtime.value:.4g}' in text and f'{ident.proxy_viscosity:.4g}' in text
    assert f'{ident.stiffness.value:.4g}' in text and 'not identifiable' in text
    assert all(f'({name})' in text for name in images)


def test_the_cli_refuses_missing_arguments_in_one_line(capsys):
    assert tool.main([]) == 2
    assert 'the following arguments are required' in capsys.readouterr().err


def test_the_run_parameters_of_the_bag_carry_every_identify_option(run):
    scenario, _ = run
    values = run_parameters(scenario)
    assert {f'identify.{k}' for k, _ in scenario.algorithm_options} <= set(values)
    assert [f.name for f in fields(scenario.controller)][0] in values
