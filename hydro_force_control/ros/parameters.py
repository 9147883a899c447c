"""
Declarative node parameter tables, built from the core dataclasses' field metadata.

Defaults, ranges, units and descriptions of the physical parameters live in one place: the
``param()`` metadata of :class:`~hydro_force_control.controller.ControllerParams`,
:class:`~hydro_force_control.hydraulics.ActuatorParams` and ``PlantParams``. This module turns
those fields into :class:`ParamSpec` rows (nested dataclasses become dotted names such as
``actuator.A_h``) and adds the wiring parameters of each node (timeouts, rates, lockstep),
which are declared here and nowhere else. The nodes declare exactly these rows, the nodes
validate by constructing the dataclasses (so a ROS parameter and the offline simulation refuse
the same values with the same message), and :func:`render_parameter_tables` renders the README.

No ROS imports: the tables are plain data, the nodes translate them into descriptors.
"""

from dataclasses import dataclass, fields, is_dataclass, replace
import math
from typing import NamedTuple

from hydro_force_control.algorithms import ALGORITHMS
from hydro_force_control.control_loop import check_extensions, ControlLoop, LoopSettings
from hydro_force_control.controller import ControllerParams
from hydro_force_control.hydraulics import ActuatorParams, MODEL_ONLY_FIELDS
from hydro_force_control.spec import check_field_ranges, param
from hydro_force_control.text import markdown_table

INF = math.inf


class ParamSpec(NamedTuple):
    """
    One node parameter: ROS name, Python type, default, documentation and range.

    ``min``/``max`` bound numbers (``min`` exclusive when ``min_open``); ``read_only`` marks
    wiring fixed at startup; ``source`` names the dataclass a physical parameter comes from
    (``''`` for wiring).
    """

    name: str
    type: type  # noqa: A003 (the NamedTuple mirrors a descriptor's fields)
    default: object
    description: str
    unit: str = ''
    min: float = -INF  # noqa: A003
    max: float = INF  # noqa: A003
    min_open: bool = False
    read_only: bool = False
    source: str = ''


def dataclass_specs(instance, prefix=''):
    """
    Return the :class:`ParamSpec` rows of every ``param()`` field of a dataclass instance.

    Defaults are the instance's values (so a plant preset supplies its own defaults); nested
    dataclass fields recurse with ``prefix + name + '.'``.
    """
    specs = []
    for f in fields(instance):
        value = getattr(instance, f.name)
        if is_dataclass(value):
            specs.extend(dataclass_specs(value, prefix + f.name + '.'))
            continue
        if 'description' not in f.metadata:
            continue
        kind = bool if isinstance(value, bool) else type(value)
        if kind is int and isinstance(f.default, float):
            kind = float
        md = f.metadata
        numeric = kind in (int, float)     # a range means nothing for a bool or a string
        lo, hi = (md.get('min'), md.get('max')) if numeric else (None, None)
        specs.append(ParamSpec(
            name=prefix + f.name, type=kind, default=kind(value) if kind is float else value,
            description=md['description'], unit=md.get('unit', ''),
            min=-INF if lo is None else lo, max=INF if hi is None else hi,
            min_open=numeric and md.get('min_open', False),
            read_only=md.get('read_only', False), source=type(instance).__name__))
    return specs


def dataclass_from_values(base, values, prefix=''):
    """
    Return ``base`` with the fields named in ``values`` (ROS name -> value) replaced.

    The dataclass constructors validate, so an invalid value raises their ``ValueError``
    (naming the field and the value).
    """
    changes = {}
    for f in fields(base):
        current = getattr(base, f.name)
        name = prefix + f.name
        if is_dataclass(current):
            nested = dataclass_from_values(current, values, name + '.')
            if nested is not current:
                changes[f.name] = nested
        elif name in values and values[name] != current:
            value = values[name]
            if isinstance(current, float) and isinstance(value, int) \
                    and not isinstance(value, bool):
                value = float(value)
            changes[f.name] = value
    return replace(base, **changes) if changes else base


def wiring(name, default, description, unit='', lo=-INF, hi=INF, lo_open=False,
           read_only=False):
    """Return a wiring :class:`ParamSpec` (a parameter that is not part of a core dataclass)."""
    return ParamSpec(name, type(default), default, description, unit, lo, hi, lo_open,
                     read_only, '')


# --------------------------------------------------------------------------- node tables
_CONTROLLER_DEFAULTS = ControllerParams()

#: Parameters every rclpy node has (not the package's): allowed in params files and bags.
IGNORED_ROS_PARAMETERS = frozenset({'use_sim_time', 'start_type_description_service'})


# The controller node's own rows; the control loop's settings (sensor_timeout, lockstep,
# plausibility bounds, ...) come from LoopSettings like the physical parameters.
@dataclass(frozen=True)
class ControllerNodeSettings:
    """The controller node's own settings (the control loop's are ``LoopSettings``)."""

    target_scenario: str = param(
        '',
        'Scenario YAML whose target profile and start_time replace the target_force topic '
        '(evaluated at node time; for lockstep replays)', read_only=True)
    diagnostics_period: float = param(
        1.0, 'Period of the /diagnostics report', 's', lo=0.0, hi=60.0, lo_open=True,
        read_only=True)
    warn_throttle: float = param(
        1.0, 'Minimum interval between repeated warnings', 's', lo=0.0, hi=3600.0, lo_open=False)

    def __post_init__(self):
        check_field_ranges(self)


def algorithm_option_specs():
    """
    Return one row per option of every registered algorithm: ``<algorithm>.<option>``.

    The default NaN means "not set": the algorithm's own default or tuning rule applies. Only
    the options of the selected ``algorithm`` may be set (the node refuses others).
    """
    rows = []
    for name, entry in ALGORITHMS.items():
        for option, (unit, text) in entry.options.items():
            rows.append(ParamSpec(f'{name}.{option}', float, math.nan,
                                  f'{text} (algorithm {name!r}; NaN: not set)', unit,
                                  read_only=True, source=f'algorithm:{name}'))
    return rows


@dataclass(frozen=True)
class RelaySettings:
    """The deadtime relay node's parameters (SI units)."""

    # The paper's experiments add a 0.3 s software deadtime (Sec. 5.2), the value the
    # controller's estimate defaults to.
    deadtime: float = param(
        _CONTROLLER_DEFAULTS.estimated_deadtime,
        'Delay from valve_command to valve_command_delayed (applies to messages received '
        'after a change; 0 forwards at once)', 's', lo=0.0, hi=10.0, lo_open=False)
    max_queue_length: int = param(
        10000, 'Most commands waiting; overflow drops the oldest', '', lo=1, hi=10000000,
        lo_open=False, read_only=True)
    # Silence: 10 controller periods, clear of the controller's longest output gaps measured
    # here (33 ms on the loaded 2-core machine); it only acts once the queue is spent, so with
    # deadtime >= input_timeout the zero follows the last command at once (docs/safety.md).
    input_timeout: float = param(
        0.1,
        'Real time: no command queued for this long and none waiting -> publish 0.0 once '
        '(valve closed) and ERROR on /diagnostics', 's', lo=0.0, hi=10.0, lo_open=True)
    late_tolerance: float = param(
        0.002,
        'Real time, system clock: a command that cannot be released within this of its '
        'deadtime is dropped (counted), never released late', 's', lo=0.0, hi=1.0, lo_open=True)
    # Depth = flood rate x executor stall it absorbs (docs/safety.md: capacity).
    subscription_depth: int = param(
        1000,
        'KEEP_LAST depth of the valve_command subscription (commands waiting for the '
        'executor; overwritten ones are counted)', '', lo=1, hi=1000000, lo_open=False,
        read_only=True)
    lockstep: bool = param(
        False,
        'Lockstep: delay by exactly deadtime / period samples and forward one command per '
        'command received', read_only=True)
    period: float = param(
        _CONTROLLER_DEFAULTS.period,
        'Sample period of the commands in lockstep (deadtime must be a whole number of '
        'periods)', 's', lo=0.0, hi=1.0, lo_open=True, read_only=True)
    diagnostics_period: float = param(
        1.0, 'Period of the /diagnostics report', 's', lo=0.0, hi=60.0, lo_open=True,
        read_only=True)

    def __post_init__(self):
        check_field_ranges(self)


# The plant's wiring rows; plant_specs() puts the ``preset`` selector (built from the preset
# mapping when called) and ``environment`` first.
@dataclass(frozen=True)
class PlantNodeSettings:
    """The plant node's settings besides the PlantParams fields (SI units)."""

    sensor_rate: float = param(
        100.0,
        'Rate of the pressure and joint_states messages in real time', 'Hz', lo=0.0, hi=10000.0,
        lo_open=True, read_only=True)
    # The valve amplifier's command watchdog (docs/safety.md): 0.1 s = 10 controller periods,
    # above the relay's longest output gaps measured here (76-82 ms in 60 s at load ~2 on the
    # shared 2-core machine; p99.9 33 ms); fixed for a run, like an amplifier's setting.
    command_timeout: float = param(
        0.1,
        'Real time: no valve_command_delayed for this long -> the applied command becomes '
        '0 (valve closed) and ERROR on /diagnostics until commands resume (lockstep: '
        'lockstep_timeout governs)', 's', lo=0.0, hi=10.0, lo_open=True, read_only=True)
    lockstep: bool = param(
        False,
        'Lockstep: publish /clock and advance one period only when the command for the '
        'step has arrived (or lockstep_timeout)', read_only=True)
    lockstep_period: float = param(
        _CONTROLLER_DEFAULTS.period, 'Step of the plant in lockstep (the controller period)', 's',
        lo=0.0, hi=1.0, lo_open=True, read_only=True)
    lockstep_timeout: float = param(
        1.0,
        "Wall time to wait for a step's command before advancing with the held one "
        '(reported)', 's', lo=0.0, hi=60.0, lo_open=True)
    lockstep_duration: float = param(
        0.0, 'Sim time after which lockstep stops stepping (0: never)', 's', lo=0.0,
        lo_open=False, read_only=True)
    lockstep_autostart: bool = param(
        True,
        'Start stepping once the peers match (false: wait for the ~/start service, so a '
        'recorder can subscribe first)', read_only=True)
    lockstep_start_delay: float = param(
        1.0,
        'Wall time to wait after all peers are matched before the first step (DDS '
        'discovery settling)', 's', lo=0.0, hi=60.0, lo_open=False, read_only=True)
    diagnostics_period: float = param(
        1.0, 'Period of the /diagnostics report', 's', lo=0.0, hi=60.0, lo_open=True,
        read_only=True)

    def __post_init__(self):
        check_field_ranges(self)


@dataclass(frozen=True)
class ProcessSettings:
    """What every node process takes from its parameters besides its own settings."""

    # A rig's nodes share the CPU with everything else on the machine: under load their tail
    # latency is the scheduler's (docs/ros.md, benchmarks), and a real-time priority bounds it.
    realtime_priority: int = param(
        0,
        'SCHED_FIFO priority of every thread of the node process, set at start-up (0: the '
        'default scheduler); needs CAP_SYS_NICE or an rtprio limit, else the node refuses to '
        'start', '', lo=0, hi=99, lo_open=False, read_only=True)

    def __post_init__(self):
        check_field_ranges(self)


def controller_specs():
    """
    Return the controller node's rows.

    ControllerParams, ``actuator.*`` (ActuatorParams), the control loop's LoopSettings, the
    node's own wiring, then the algorithms' options.
    """
    return (dataclass_specs(_CONTROLLER_DEFAULTS) + dataclass_specs(ActuatorParams(),
                                                                    'actuator.')
            + dataclass_specs(LoopSettings()) + dataclass_specs(ControllerNodeSettings())
            + algorithm_option_specs() + dataclass_specs(ProcessSettings()))


class ControllerConfig(NamedTuple):
    """Everything the controller node's parameters configure."""

    controller: ControllerParams
    actuator: ActuatorParams
    loop: LoopSettings
    options: dict
    node: ControllerNodeSettings


def build_controller_config(values):
    """Return the :class:`ControllerConfig` of ``{parameter: value}``; ValueError if invalid."""
    loop = dataclass_from_values(LoopSettings(), values)
    options = {}
    for name in _OPTION_NAMES:
        value = values[name]
        if isinstance(value, float) and math.isnan(value):
            continue
        algorithm, option = name.split('.', 1)
        if algorithm != loop.algorithm:
            raise ValueError(f'{name} is set but algorithm is {loop.algorithm!r}')
        options[option] = value
    cfg = ControllerConfig(
        controller=dataclass_from_values(ControllerParams(), values),
        actuator=dataclass_from_values(ActuatorParams(), values, 'actuator.'),
        loop=loop, options=options,
        node=dataclass_from_values(ControllerNodeSettings(), values))
    loop.check_against(cfg.actuator)
    check_extensions(loop.algorithm, cfg.controller)
    return cfg


def make_loop(cfg, start_time=-math.inf, profile=None):
    """Return the :class:`ControlLoop` a :class:`ControllerConfig` describes."""
    return ControlLoop(cfg.controller, cfg.actuator, cfg.loop, cfg.options,
                       start_time=start_time, profile=profile)


_OPTION_NAMES = tuple(s.name for s in algorithm_option_specs())


def relay_specs():
    """Return the deadtime relay node's rows."""
    return dataclass_specs(RelaySettings()) + dataclass_specs(ProcessSettings())


def plant_selector_specs(preset='paper_lab', environment='rubber'):
    """
    Return the plant node's two selector rows, ``preset`` and ``environment``.

    They select the defaults of every other row, so they are read-only and declared first. The
    ``preset`` description lists the keys of ``sim.plant.PRESETS`` as they are when called.
    """
    from hydro_force_control.sim.plant import PRESETS
    selector = wiring('preset', 'paper_lab', 'PlantParams preset supplying the defaults '
                      f"({', '.join(PRESETS)})", read_only=True)
    environment_row = next(s for s in plant_physical_specs(preset, environment)
                           if s.name == 'environment')
    return [selector, environment_row._replace(
        read_only=True, description=environment_row.description
        + '; selects the preset defaults')]


def plant_physical_specs(preset='paper_lab', environment='rubber'):
    """Return the rows of the PlantParams fields with the preset's values as defaults."""
    from hydro_force_control.sim.plant import PlantParams
    return [s for s in dataclass_specs(PlantParams.preset(preset, environment=environment))
            if s.name not in PLANT_EXCLUDED]


#: Rows of the plant's ``actuator`` it does not have: the valve model's flow-gain shape (the
#: plant's valve has ``flow_gain`` and ``flow_gain_knee`` of its own).
PLANT_EXCLUDED = tuple('actuator.' + name for name in MODEL_ONLY_FIELDS)


def plant_selected_specs(preset='paper_lab', environment='rubber'):
    """
    Return the plant node's rows after the selectors, for a selected preset and environment.

    The preset's fields (without ``environment``, a selector), then PlantNodeSettings and
    ProcessSettings: what the node declares once it has read the selectors.
    """
    return ([s for s in plant_physical_specs(preset, environment) if s.name != 'environment']
            + dataclass_specs(PlantNodeSettings()) + dataclass_specs(ProcessSettings()))


def plant_specs(preset='paper_lab', environment='rubber'):
    """Return the plant node's rows: the selectors, then :func:`plant_selected_specs`."""
    return (plant_selector_specs(preset, environment)
            + plant_selected_specs(preset, environment))


NODE_SPECS = {
    'controller': controller_specs,
    'plant': plant_specs,
    'deadtime_relay': relay_specs,
}


# --------------------------------------------------------------------------- documentation
def _fmt(value):
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return f'{value:g}' if value not in (INF, -INF) else ('inf' if value > 0 else '-inf')
    if isinstance(value, str):
        return f"'{value}'"
    return str(value)


def _range(spec):
    if spec.type in (bool, str):
        return ''
    lo = '(' if spec.min_open else '['
    hi = ')' if spec.max == INF else ']'
    return f'{lo}{_fmt(spec.min)}, {_fmt(spec.max)}{hi}'


_TYPE_NAMES = {float: 'double', int: 'integer', bool: 'bool', str: 'string'}


def render_parameter_table(specs):
    """Return one markdown table of ``specs``."""
    rows = [(f'`{s.name}`', _TYPE_NAMES[s.type], _fmt(s.default), _range(s),
             '' if s.unit in ('', '1') else s.unit,
             s.description + (' (read-only)' if s.read_only else '')) for s in specs]
    return markdown_table(('Parameter', 'Type', 'Default', 'Range', 'Unit', 'Description'), rows)


def render_parameter_tables():
    """
    Return the README's parameter section: one markdown table per node.

    The README holds this text between ``<!-- params:start -->`` and ``<!-- params:end -->``;
    ``test/test_parameters.py`` checks that they are equal.
    """
    parts = []
    titles = {'controller': 'controller (`controller_node`)',
              'plant': 'plant (`plant_node`, defaults of the `paper_lab` preset, `rubber`)',
              'deadtime_relay': 'deadtime_relay (`deadtime_relay_node`)'}
    for node, make in NODE_SPECS.items():
        parts.append(f'#### {titles[node]}\n\n{render_parameter_table(make())}\n')
    return '\n'.join(parts)
