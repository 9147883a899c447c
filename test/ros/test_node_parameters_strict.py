"""
A node refuses, at start-up and at runtime, every parameter that is not its own or of another type.

Start-up cases run real node processes (``python -m <node module> --ros-args ...``): each must
exit 2 with exactly one line that names the key, where it came from (the params file or the
``-p`` override) and the closest valid name, and no traceback. rcl and rclpy accepted all of them
and ran on defaults (a wrong-type ``-p`` was dropped for the params file's value). The shipped
params files, and the arguments launch and bringup give the nodes, must still start. At runtime
a SetParameters request (what ``ros2 param set`` sends) naming an unknown parameter is refused
with a reason that names it.
"""

from pathlib import Path
import signal
import time

from hydro_force_control.ros.nodegraph import NODES, ros_arguments
from hydro_force_control.ros.nodes.deadtime_relay_node import DeadtimeRelayNode
from hydro_force_control.ros.nodes.plant_node import PlantNode
import pytest
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
from rclpy.parameter import Parameter

pytestmark = pytest.mark.ros
ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / 'config'
EXIT_TIMEOUT = 60.0


def block(node, body):
    """Return a params-file text: ``body`` lines under ``<node>: ros__parameters:``."""
    return f'{node}:\n  ros__parameters:\n' + ''.join(f'    {line}\n' for line in body)


# (id, node, ros args, {file name: text}, substrings of the one error line). '{name}' in an
# argument is the path of the file written from the table; '{config}' the node's shipped file.
CASES = [
    ('misspelled-in-file', 'controller', ['--params-file', '{f}'],
     {'f': block('controller', ['proxy_mas: 8.0'])}, ["'proxy_mas'", '{f}', "'proxy_mass'"]),
    ('misspelled-in-shipped-plus-file', 'controller',
     ['--params-file', '{config}', '--params-file', '{f}'],
     {'f': block('/controller', ['proxy_viscocity: 1.0e4'])},
     ["'proxy_viscocity'", '{f}', "'proxy_viscosity'"]),
    ('misspelled-global-p', 'controller', ['-p', 'proxy_viscocity:=1.0e4'], {},
     ["'proxy_viscocity'", '-p override', "'proxy_viscosity'"]),
    ('misspelled-node-p', 'controller', ['--params-file', '{config}', '-p',
                                         'controller:proxy_mas:=8.0'], {},
     ["'proxy_mas'", '-p override', "'proxy_mass'"]),
    ('misspelled-nested-file', 'controller', ['--params-file', '{f}'],
     {'f': block('controller', ['actuator:', '  A_hh: 1.0e-3'])},
     ["'actuator.A_hh'", '{f}', "'actuator.A_h'"]),
    ('misspelled-wildcard-block', 'controller', ['--params-file', '{f}'],
     {'f': block('/**', ['use_sim_time: false', 'proxy_mas: 8.0'])},
     ["'proxy_mas'", '{f}', "'/**'", "'proxy_mass'"]),
    ('string-p-before-file', 'controller',
     ['-p', 'controller:proxy_mass:=abc', '--params-file', '{config}'], {},
     ["'proxy_mass'", '-p override', 'a string', 'a double']),
    ('string-p-after-file', 'controller',
     ['--params-file', '{config}', '-p', 'controller:proxy_mass:=abc'], {},
     ["'proxy_mass'", '-p override', 'a string', 'a double']),
    ('double-for-bool-p-with-file', 'controller',
     ['--params-file', '{config}', '-p', 'stabilizer_enabled:=1.5'], {},
     ["'stabilizer_enabled'", '-p override', 'a double', 'a bool']),
    ('double-for-bool-p-before-file', 'controller',
     ['-p', 'controller:stabilizer_enabled:=1.5', '--params-file', '{config}'], {},
     ["'stabilizer_enabled'", '-p override', 'a bool']),
    ('string-in-file-under-p', 'controller',
     ['--params-file', '{f}', '-p', 'controller:proxy_mass:=8.0'],
     {'f': block('controller', ["proxy_mass: '8.0'"])},
     ["'proxy_mass'", '{f}', 'a string', 'a double']),
    ('integer-for-double', 'controller', ['-p', 'controller:proxy_mass:=8',
                                          '--params-file', '{config}'], {},
     ["'proxy_mass'", '-p override', 'an integer', 'write 8.0']),
    ('other-node-only-block', 'controller', ['--params-file', '{f}'],
     {'f': block('controller_node', ['proxy_mass: 8.0'])},
     ['{f}', "'/controller_node'", "'/controller'"]),
    ('other-node-p', 'controller', ['-p', 'controler:proxy_mass:=8.0'], {},
     ['-p override', 'controler', "'controller'"]),
    ('empty-file', 'controller', ['--params-file', '{f}'], {'f': ''}, ['{f}', 'empty']),
    ('comment-only-file', 'deadtime_relay', ['--params-file', '{f}'], {'f': '# nothing\n'},
     ['{f}', 'empty']),
    ('scalar-file', 'controller', ['--params-file', '{f}'], {'f': '5\n'}, ['{f}', 'scalar']),
    ('list-at-top-level', 'plant', ['--params-file', '{f}'], {'f': '- preset: ideal\n'},
     ['{f}', 'a list']),
    ('plant-misspelled', 'plant', ['--params-file', '{config}', '-p', 'enviroment:=steel'], {},
     ["'enviroment'", '-p override', "'environment'"]),
    ('plant-double-for-string', 'plant', ['-p', 'plant:preset:=1.5'], {},
     ["'preset'", '-p override', 'a string']),
    ('relay-misspelled-file', 'deadtime_relay', ['--params-file', '{f}'],
     {'f': block('deadtime_relay', ['dead_time: 0.3'])}, ["'dead_time'", '{f}', "'deadtime'"]),
    ('relay-string-with-file', 'deadtime_relay',
     ['-p', 'deadtime_relay:deadtime:=0.3s', '--params-file', '{config}'], {},
     ["'deadtime'", '-p override', 'a string']),
    ('namespaced-block', 'controller', ['--params-file', '{f}', '-r', '__ns:=/rig1'],
     {'f': 'rig1:\n' + ''.join('  ' + line + '\n' for line in block(
         'controller', ['proxy_mas: 8.0']).splitlines())},
     ["'proxy_mas'", "'/rig1/controller'", "'proxy_mass'"]),
]


def _expand(text, files, node):
    out = text.replace('{config}', str(CONFIG / f'{node}.yaml'))
    for name, path in files.items():
        out = out.replace('{' + name + '}', str(path))
    return out


@pytest.fixture(scope='module')
def outcomes(tmp_path_factory):
    """Start every case's node at once; return ``{id: (exit code, output, files)}``."""
    from conftest import NodeProcesses
    tmp = tmp_path_factory.mktemp('strict')
    procs = NodeProcesses(tmp)
    started = {}
    try:
        for case_id, node, args, texts, _ in CASES:
            files = {}
            for name, text in texts.items():
                files[name] = tmp / f'{case_id}-{name}.yaml'
                files[name].write_text(text)
            argv = [_expand(a, files, node) for a in args]
            started[case_id] = (procs.start(node, *argv), files, node)
        results = {}
        deadline = time.monotonic() + EXIT_TIMEOUT
        for case_id, (proc, files, node) in started.items():
            try:
                code = proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except Exception:
                code = 'still running'
            results[case_id] = (code, procs.output(proc), files, node)
        return results
    finally:
        procs.stop_all()


@pytest.mark.parametrize('case_id, expected', [(c[0], c[4]) for c in CASES],
                         ids=[c[0] for c in CASES])
def test_invalid_parameter_exits_2_with_one_line(outcomes, case_id, expected):
    code, output, files, node = outcomes[case_id]
    lines = [line for line in output.splitlines() if line.strip()]
    assert code == 2, output
    assert 'Traceback' not in output
    assert len(lines) == 1 and lines[0].startswith(f'{node}: error: '), output
    for needle in expected:
        assert _expand(needle, files, node) in lines[0], lines[0]


def _graph_has(ros, names, timeout):
    probe = ros.node('strict_probe')
    return ros.spin_until(lambda: set(names) <= set(probe.get_node_names()), timeout)


@pytest.mark.parametrize('arguments', [{}, {'lockstep': 'true', 'deadtime': '0.3',
                                            'environment': 'steel', 'preset': 'ideal'}],
                         ids=['defaults', 'lockstep-overrides'])
def test_shipped_params_files_and_graph_arguments_start(ros, processes, arguments):
    """config/*.yaml with the launch/bringup overrides start; SIGINT then exits 0."""
    procs = [processes.start(e.name, *ros_arguments(e, arguments)[1:]) for e in NODES]
    up = _graph_has(ros, [e.name for e in NODES], 30.0)
    assert up, [processes.output(p) for p in procs]
    codes = [processes.stop(p, signal.SIGINT) for p in procs]
    assert codes == [0, 0, 0], [processes.output(p) for p in procs]
    assert not any('error' in processes.output(p) for p in procs)


def _call(ros, client, request):
    assert client.wait_for_service(timeout_sec=5.0)
    future = client.call_async(request)
    assert ros.spin_until(future.done, 5.0)
    return future.result()


def test_runtime_set_of_an_unknown_name_is_refused_naming_it(ros):
    relay = ros.add(DeadtimeRelayNode(context=ros.context))
    io = ros.node('strict_io')
    client = io.create_client(SetParameters, '/deadtime_relay/set_parameters')
    request = SetParameters.Request(parameters=[
        Parameter('dead_time', value=0.1).to_parameter_msg(),
        Parameter('deadtime', value=0.1).to_parameter_msg(),
        Parameter('use_sim_time', value=False).to_parameter_msg()])
    results = _call(ros, client, request).results
    assert not results[0].successful
    assert "'dead_time'" in results[0].reason and "'deadtime'" in results[0].reason
    assert results[1].successful and results[2].successful, results
    assert relay.get_parameter('deadtime').value == 0.1

    atomic = io.create_client(SetParametersAtomically,
                              '/deadtime_relay/set_parameters_atomically')
    result = _call(ros, atomic, SetParametersAtomically.Request(parameters=[
        Parameter('deadtime', value=0.2).to_parameter_msg(),
        Parameter('lockstep_x', value=True).to_parameter_msg()])).result
    assert not result.successful and "'lockstep_x'" in result.reason
    assert relay.get_parameter('deadtime').value == 0.1    # nothing of the request applied


def test_runtime_set_reaches_both_parameter_groups_of_the_plant(ros):
    # The plant declares its rows with two ParameterGlue instances (selectors, then the rest).
    ros.add(PlantNode(context=ros.context))
    io = ros.node('strict_io')
    client = io.create_client(SetParameters, '/plant/set_parameters')
    results = _call(ros, client, SetParameters.Request(parameters=[
        Parameter('lockstep_timeout', value=2.0).to_parameter_msg(),
        Parameter('lockstep_timout', value=2.0).to_parameter_msg(),
        Parameter('environment', value='steel').to_parameter_msg()])).results
    assert results[0].successful, results[0].reason
    assert not results[1].successful and "'lockstep_timeout'" in results[1].reason
    assert not results[2].successful and 'read-only' in results[2].reason


def test_a_runtime_lockstep_timeout_applies_from_the_next_step(ros, capfd):
    # The plant accepted the write and kept waiting its start-up value for every step.
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import FluidPressure, JointState
    from std_msgs.msg import Float64
    plant = ros.add(PlantNode(context=ros.context, parameter_overrides=[
        Parameter('lockstep', value=True), Parameter('lockstep_timeout', value=1.0),
        Parameter('lockstep_start_delay', value=0.0)]))
    io = ros.node('lockstep_peer')
    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    steps = []
    for topic, kind in (('head_pressure', FluidPressure), ('rod_pressure', FluidPressure),
                        ('joint_states', JointState)):
        io.create_subscription(kind, topic, lambda m: steps.append(time.monotonic()), reliable)
    io.create_publisher(Float64, 'valve_command_delayed', reliable)   # never publishes
    assert ros.spin_until(lambda: steps, 10.0)
    assert plant.set_parameters([Parameter('lockstep_timeout', value=0.1)])[0].successful
    assert ros.spin_until(lambda: plant.timeouts >= 3, 10.0)
    assert plant.settings.lockstep_timeout == 0.1
    # The step after the change waits 0.1 s, not 1 s: its deadline is 0.1 s after its sensors.
    assert plant._deadline - time.monotonic() <= 0.1 + 1e-9
    assert 'parameters applied at step 1: lockstep_timeout = 0.1 s (was 1 s)' in \
        capfd.readouterr().err
