"""
The installed params files ``config/*.yaml`` against the nodes' declared parameters.

Each file is checked for what a node would refuse (an undeclared name, a wrong type such as a
YAML integer for a double parameter, a value out of the declared range) and for what its header
comment promises:

* ``controller.yaml``: generated from the ControllerParams / ActuatorParams defaults, so it lists
  every one of those rows with its declared default;
* ``plant.yaml``: preset and environment select every physical default, a physical field is
  listed only to override it;
* ``deadtime_relay.yaml``: the paper's 0.3 s software deadtime (Sec. 5.2).
"""

from pathlib import Path

from hydro_force_control.ros.parameters import (controller_specs, dataclass_from_values,
                                                plant_specs, relay_specs)
from hydro_force_control.sim.plant import PlantParams
from hydro_force_control.sim.scenario import Scenario
from hydro_force_control.tools import bringup_engine
import pytest
import yaml

CONFIG = Path(__file__).resolve().parents[2] / 'config'
_TYPE_NAMES = {float: 'double', int: 'integer', bool: 'bool', str: 'string'}


def node_specs(node, values):
    """Return ``{name: ParamSpec}`` of ``node`` (the plant's depend on its preset selectors)."""
    if node == 'controller':
        return {s.name: s for s in controller_specs()}
    if node == 'deadtime_relay':
        return {s.name: s for s in relay_specs()}
    rows = plant_specs(values.get('preset', 'paper_lab'), values.get('environment', 'rubber'))
    return {s.name: s for s in rows}


def file_problems(node, text):
    """Return ``(values, problems)``: the file's parameters and one line per refused entry."""
    data = yaml.safe_load(text)
    if not isinstance(data, dict) or set(data) != {node}:
        return {}, [f'top level must be exactly {node!r}, got {data!r}']
    values = (data[node] or {}).get('ros__parameters')
    if not isinstance(values, dict):
        return {}, [f'{node}: no ros__parameters mapping']
    try:
        specs = node_specs(node, values)
    except ValueError as e:            # an unknown preset or environment
        return values, [str(e)]
    problems = []
    for name, value in values.items():
        s = specs.get(name)
        if s is None:
            problems.append(f'{name}: not a declared parameter of {node}')
        elif type(value) is not s.type:
            problems.append(f'{name}: {_TYPE_NAMES[s.type]} parameter, got {value!r}')
        elif s.type in (int, float) and not (
                (value > s.min if s.min_open else value >= s.min) and value <= s.max):
            problems.append(f'{name}: {value!r} outside the declared range')
    return values, problems


def load(node, filename):
    values, problems = file_problems(node, (CONFIG / filename).read_text())
    assert problems == [], f'{filename}: ' + '; '.join(problems)
    return values


def test_controller_file_is_the_declared_defaults():
    values = load('controller', 'controller.yaml')
    specs = controller_specs()
    physical = [s for s in specs if s.source in ('ControllerParams', 'ActuatorParams')]
    assert physical and {s.name for s in physical} <= set(values), 'rows missing from the file'
    for s in specs:
        if s.name in values:
            assert values[s.name] == s.default, s.name


def test_plant_file_selects_a_preset_and_lists_physical_fields_only_to_override_them():
    values = load('plant', 'plant.yaml')
    assert {'preset', 'environment'} <= set(values)
    preset = PlantParams.preset(values['preset'], environment=values['environment'])
    rows = plant_specs(values['preset'], values['environment'])
    physical = {s.name: s for s in rows if s.source == 'PlantParams' and s.name != 'environment'}
    overrides = {k: v for k, v in values.items() if k in physical}
    for name, value in overrides.items():
        assert value != physical[name].default, f'{name} repeats the preset default'
    # The node builds its PlantParams this way; an override must pass the validation.
    assert isinstance(dataclass_from_values(preset, overrides), PlantParams)


def test_relay_file_sets_the_papers_software_deadtime():
    values = load('deadtime_relay', 'deadtime_relay.yaml')
    assert values['deadtime'] == 0.3


@pytest.mark.parametrize('node, entry, problem', [
    ('controller', 'period: 1', 'period: double parameter, got 1'),
    ('controller', 'start_armed: 1', 'start_armed: bool parameter, got 1'),
    ('controller', 'proxy_mas: 8.0', 'proxy_mas: not a declared parameter of controller'),
    ('controller', 'period: 2.0', 'period: 2.0 outside the declared range'),
    ('controller', 'proxy_mass: 0.0', 'proxy_mass: 0.0 outside the declared range'),
    ('deadtime_relay', 'max_queue_length: 10000.0',
     'max_queue_length: integer parameter, got 10000.0'),
    ('plant', 'preset: garage', "name must be one of ('paper_lab', 'ideal'), got 'garage'"),
    ('plant', "environment: 'wood'", 'environment must be one of'),
    ('plant', 'mass: -1.0', 'mass: -1.0 outside the declared range'),
])
def test_the_check_names_each_entry_a_node_would_refuse(node, entry, problem):
    _, problems = file_problems(node, f'{node}:\n  ros__parameters:\n    {entry}\n')
    assert len(problems) == 1 and problems[0].startswith(problem), problems


def test_the_check_refuses_a_file_for_another_node():
    _, problems = file_problems('plant', (CONFIG / 'controller.yaml').read_text())
    assert problems and 'top level' in problems[0]


@pytest.mark.parametrize('lockstep', [False, True])
def test_bringup_scenario_files_hold_only_declared_rows_of_the_right_type(tmp_path, lockstep):
    scenario = Scenario.from_yaml(CONFIG / 'scenarios' / 'E3.yaml')
    files = bringup_engine.scenario_params_files(scenario, tmp_path, lockstep)
    for node, path in files.items():
        values, problems = file_problems(node, path.read_text())
        assert problems == [], f'{node}: ' + '; '.join(problems)
    controller, _ = file_problems('controller', files['controller'].read_text())
    assert controller['proxy_mass'] == scenario.controller.proxy_mass
    assert controller['actuator.A_h'] == scenario.actuator.A_h
    plant, _ = file_problems('plant', files['plant'].read_text())
    assert plant['environment'] == scenario.plant.environment
    assert plant['mass'] == scenario.plant.mass
