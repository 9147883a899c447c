"""
Execute ``launch/sim.launch.py`` against minimal stand-ins of ``launch`` and ``launch_ros``.

``launch`` and ``launch_ros`` are not installable here (no wheels), so a real ``ros2 launch`` is
out of reach. The stand-ins record what the launch file constructs, which checks the file's own
logic: it declares every argument of the shared node table, and starts one ``Node`` per table
row with an existing params file and the typed overrides.
"""

import importlib.util
from pathlib import Path
import sys
import types

from hydro_force_control.ros.nodegraph import LAUNCH_ARGUMENTS, NODES, PACKAGE
import pytest

LAUNCH_FILE = Path(__file__).resolve().parents[2] / 'launch' / 'sim.launch.py'


class Recorded:
    """Stand-in action: remembers its constructor arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class LaunchConfiguration:
    """Stand-in substitution: performs to the value the fake context holds."""

    def __init__(self, name):
        self.name = name

    def perform(self, context):
        return context.arguments[self.name]


@pytest.fixture
def launch_module(monkeypatch):
    fakes = {
        'launch': types.ModuleType('launch'),
        'launch.actions': types.ModuleType('launch.actions'),
        'launch.substitutions': types.ModuleType('launch.substitutions'),
        'launch_ros': types.ModuleType('launch_ros'),
        'launch_ros.actions': types.ModuleType('launch_ros.actions'),
    }
    fakes['launch'].LaunchDescription = lambda actions: list(actions)
    fakes['launch.actions'].DeclareLaunchArgument = type('DeclareLaunchArgument', (Recorded,), {})
    fakes['launch.actions'].OpaqueFunction = type('OpaqueFunction', (Recorded,), {})
    fakes['launch.substitutions'].LaunchConfiguration = LaunchConfiguration
    fakes['launch_ros.actions'].Node = type('Node', (Recorded,), {})
    for name, module in fakes.items():
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location('sim_launch', LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def nodes_for(module, arguments):
    actions = module.generate_launch_description()
    opaque = [a for a in actions if type(a).__name__ == 'OpaqueFunction']
    assert len(opaque) == 1
    context = types.SimpleNamespace(arguments=arguments)
    return {n.kwargs['name']: n for n in opaque[0].kwargs['function'](context)}


def test_launch_file_declares_every_argument_of_the_node_table(launch_module):
    actions = launch_module.generate_launch_description()
    declared = {a.args[0]: a.kwargs['default_value'] for a in actions
                if type(a).__name__ == 'DeclareLaunchArgument'}
    assert declared == {name: default for name, (default, _) in LAUNCH_ARGUMENTS.items()}


def test_launch_file_starts_the_three_nodes_with_params_files_and_overrides(launch_module):
    arguments = {name: default for name, (default, _) in LAUNCH_ARGUMENTS.items()}
    arguments.update(deadtime='0.6', environment='steel', lockstep='true')
    nodes = nodes_for(launch_module, arguments)
    assert set(nodes) == {e.name for e in NODES} == {'controller', 'deadtime_relay', 'plant'}
    for entry in NODES:
        node = nodes[entry.name]
        assert node.kwargs['package'] == PACKAGE
        assert node.kwargs['executable'] == entry.executable
        params_file, overrides = node.kwargs['parameters']
        assert Path(params_file).is_file() and Path(params_file).name == entry.config
        assert overrides.get('lockstep') is True
    assert nodes['deadtime_relay'].kwargs['parameters'][1]['deadtime'] == 0.6
    assert nodes['plant'].kwargs['parameters'][1]['environment'] == 'steel'
    # Lockstep implies sim time for the nodes that follow /clock; the plant is the clock.
    assert nodes['controller'].kwargs['parameters'][1]['use_sim_time'] is True
    assert 'use_sim_time' not in nodes['plant'].kwargs['parameters'][1]


def test_launch_file_defaults_leave_the_params_files_in_charge(launch_module):
    arguments = {name: default for name, (default, _) in LAUNCH_ARGUMENTS.items()}
    nodes = nodes_for(launch_module, arguments)
    assert 'deadtime' not in nodes['deadtime_relay'].kwargs['parameters'][1]
    assert nodes['controller'].kwargs['parameters'][1] == {'lockstep': False,
                                                           'use_sim_time': False}


def test_lockstep_launch_sets_synchronous_publication_for_every_node(launch_module,
                                                                     monkeypatch):
    # bringup runs lockstep with RMW_FASTRTPS_PUBLICATION_MODE=SYNCHRONOUS; the launch file
    # must give the nodes the same runtime.
    monkeypatch.delenv('RMW_FASTRTPS_PUBLICATION_MODE', raising=False)
    arguments = {name: default for name, (default, _) in LAUNCH_ARGUMENTS.items()}
    arguments.update(lockstep='true')
    nodes = nodes_for(launch_module, arguments)
    assert set(nodes) == {e.name for e in NODES}
    for node in nodes.values():
        assert node.kwargs['additional_env'] == {'RMW_FASTRTPS_PUBLICATION_MODE': 'SYNCHRONOUS'}


def test_lockstep_launch_keeps_a_publication_mode_the_user_set(launch_module, monkeypatch):
    monkeypatch.setenv('RMW_FASTRTPS_PUBLICATION_MODE', 'ASYNCHRONOUS')
    arguments = {name: default for name, (default, _) in LAUNCH_ARGUMENTS.items()}
    arguments.update(lockstep='true')
    for node in nodes_for(launch_module, arguments).values():
        assert node.kwargs['additional_env'] == {'RMW_FASTRTPS_PUBLICATION_MODE': 'ASYNCHRONOUS'}


def test_real_time_launch_leaves_the_publication_mode_alone(launch_module, monkeypatch):
    monkeypatch.delenv('RMW_FASTRTPS_PUBLICATION_MODE', raising=False)
    arguments = {name: default for name, (default, _) in LAUNCH_ARGUMENTS.items()}
    for node in nodes_for(launch_module, arguments).values():
        assert node.kwargs['additional_env'] == {}
