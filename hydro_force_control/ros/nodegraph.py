"""
The node table shared by ``launch/sim.launch.py`` and the ``bringup`` tool (no ROS imports).

One row per node: executable, module (for ``python -m``), default params file and the launch
arguments that override its parameters. Both worlds build their command lines from here, so a
launch on a Jazzy machine and a bringup on this one start the same nodes with the same
parameters.
"""

import os
from typing import NamedTuple

from hydro_force_control.resources import config_dir, PACKAGE  # noqa: F401 (launch uses it)
from hydro_force_control.sim.plant import ENVIRONMENTS, PRESETS
from hydro_force_control.text import one_of


class NodeEntry(NamedTuple):
    """
    One node of the simulation graph.

    ``overrides`` maps a launch argument to the parameter it sets on this node; ``sim_time``
    says whether ``use_sim_time`` applies to it (the lockstep plant is the clock source).
    """

    name: str
    executable: str
    module: str
    config: str
    overrides: tuple
    sim_time: bool = True


NODES = (
    NodeEntry('controller', 'controller', 'hydro_force_control.ros.nodes.controller_node',
              'controller.yaml', (('lockstep', 'lockstep'),)),
    NodeEntry('deadtime_relay', 'deadtime_relay',
              'hydro_force_control.ros.nodes.deadtime_relay_node', 'deadtime_relay.yaml',
              (('deadtime', 'deadtime'), ('lockstep', 'lockstep'))),
    NodeEntry('plant', 'plant', 'hydro_force_control.ros.nodes.plant_node', 'plant.yaml',
              (('preset', 'preset'), ('environment', 'environment'), ('lockstep', 'lockstep')),
              sim_time=False),
)


def launch_arguments():
    """
    Return the launch arguments: name -> (default, description).

    Empty defaults leave the params file's value. The preset and environment choices are the
    keys of ``sim.plant.PRESETS`` and ``ENVIRONMENTS`` as they are when this is called.
    """
    return {
        'deadtime': ('', 'Software deadtime of the relay, s (e.g. 0.3)'),
        'preset': ('', f'Plant preset: {one_of(PRESETS)}'),
        'environment': ('', f'Plant environment: {one_of(ENVIRONMENTS)}'),
        'lockstep': ('false',
                     'Deterministic lockstep (the plant publishes /clock); implies sim time'),
        'use_sim_time': ('false', 'Controller and relay follow /clock'),
        'controller_params': ('', 'Params file of the controller (default: the installed one)'),
        'plant_params': ('', 'Params file of the plant (default: the installed one)'),
        'deadtime_relay_params': ('', 'Params file of the relay (default: the installed one)'),
    }


# The launch file and bringup declare these (built once, at import).
LAUNCH_ARGUMENTS = launch_arguments()


def parse_bool(text):
    """Return the bool of a launch-argument string ('true'/'false', any case)."""
    value = str(text).strip().lower()
    if value not in ('true', 'false'):
        raise ValueError(f'expected true or false, got {text!r}')
    return value == 'true'


def parameter_overrides(entry, arguments):
    """
    Return ``{parameter: value}`` for ``entry`` from launch ``arguments`` (name -> string).

    Typed as the parameters expect (deadtime a float, lockstep a bool); empty strings are
    skipped so the params file's value stays. ``use_sim_time`` is true for the nodes that
    follow /clock when ``use_sim_time`` or ``lockstep`` is set.
    """
    out = {}
    for argument, parameter in entry.overrides:
        text = arguments.get(argument, LAUNCH_ARGUMENTS[argument][0])
        if text == '' or text is None:
            continue
        if argument == 'deadtime':
            out[parameter] = float(text)
        elif argument == 'lockstep':
            out[parameter] = parse_bool(text)
        else:
            out[parameter] = str(text)
    lockstep = parse_bool(arguments.get('lockstep', 'false') or 'false')
    sim = parse_bool(arguments.get('use_sim_time', 'false') or 'false') or lockstep
    if entry.sim_time:
        out['use_sim_time'] = sim
    return out


# rmw_fastrtps' publication mode, read by rmw when a process initialises.
PUBLICATION_MODE = 'RMW_FASTRTPS_PUBLICATION_MODE'


def node_environment(arguments, environ=None):
    """
    Return the environment variables the nodes get beyond the launching process's own.

    Lockstep: ``RMW_FASTRTPS_PUBLICATION_MODE=SYNCHRONOUS`` (Fast DDS sends in the publishing
    thread: a lockstep step is a chain of publishes, and the hand-over to the asynchronous
    writer thread costs a thread switch each, as ``bringup`` measured and sets too); a value
    set in ``environ`` (default ``os.environ``) is kept. Real time: nothing (synchronous
    publication there made a subscriber under load lose state messages).
    """
    environ = os.environ if environ is None else environ
    if not parse_bool(arguments.get('lockstep', 'false') or 'false'):
        return {}
    return {PUBLICATION_MODE: environ.get(PUBLICATION_MODE, 'SYNCHRONOUS')}


def params_file(entry, arguments):
    """Return the params file of ``entry``: the ``<name>_params`` argument or the default."""
    given = arguments.get(f'{entry.name}_params', '')
    return given if given else str(config_dir() / entry.config)


def ros_arguments(entry, arguments, extra_params_files=()):
    """
    Return the ``--ros-args`` list of ``entry`` (params files, then node-scoped overrides).

    Overrides are written ``-p <node>:<name>:=<value>`` because a node-scoped entry of a params
    file beats an unscoped ``-p name:=value``.
    """
    args = ['--ros-args', '--params-file', params_file(entry, arguments)]
    for extra in extra_params_files:
        args += ['--params-file', str(extra)]
    for name, value in parameter_overrides(entry, arguments).items():
        args += ['-p', f'{entry.name}:{name}:={format_value(value)}']
    return args


def format_value(value):
    """Return ``value`` as a ROS parameter literal (floats always with a decimal point)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        text = repr(value)
        mantissa, e, exponent = text.partition('e')
        if '.' not in mantissa and 'inf' not in mantissa and 'nan' not in mantissa:
            mantissa += '.0'
        return mantissa + e + exponent
    return str(value)


def render_params_yaml(node_name, values):
    """Return a ``<node>: ros__parameters:`` YAML text of ``values`` (name -> value)."""
    lines = [f'{node_name}:', '  ros__parameters:']
    for name, value in values.items():
        text = format_value(value)
        if isinstance(value, str):
            text = "''" if value == '' else f"'{value}'"
        lines.append(f'    {name}: {text}')
    return '\n'.join(lines) + '\n'
