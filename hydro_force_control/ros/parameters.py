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

from dataclasses import fields, is_dataclass, replace
import math
from typing import NamedTuple

from hydro_force_control.controller import ControllerParams
from hydro_force_control.hydraulics import ActuatorParams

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
        lo, hi = md.get('min'), md.get('max')
        specs.append(ParamSpec(
            name=prefix + f.name, type=kind, default=kind(value) if kind is float else value,
            description=md['description'], unit=md.get('unit', ''),
            min=-INF if lo is None else lo, max=INF if hi is None else hi,
            min_open=md.get('min_open', False), source=type(instance).__name__))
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


# --------------------------------------------------------------------------- QoS and topics
# Quality of service per topic class (see docs/ros.md). The plant *publishes* sensors reliably:
# a reliable writer also reaches best-effort readers, and lockstep needs no sample lost. The
# controller reads sensors best effort (like any sensor driver) except in lockstep.
QOS = {
    'sensor': {'reliability': 'best_effort', 'depth': 5},
    'sensor_publisher': {'reliability': 'reliable', 'depth': 5},
    'sensor_lockstep': {'reliability': 'reliable', 'depth': 10},
    # Commands: reliable; depth 10 so a relay never loses a sample when two arrive in one wake.
    'command': {'reliability': 'reliable', 'depth': 10},
    # Volatile: matches both volatile and transient-local publishers (ros2 topic pub).
    'target': {'reliability': 'reliable', 'depth': 1},
    'state': {'reliability': 'reliable', 'depth': 10},
    'clock': {'reliability': 'reliable', 'depth': 10},
}

# Layout of the controller's ``~/state`` topic (std_msgs/Float64MultiArray, this order; the
# labels are also in ``layout.dim[0].label``). ``branch``: 0 off, +1 push, -1 retreat.
STATE_FIELDS = ('t', 'f_d', 'f', 'u', 'v', 'v_x_raw', 'v_x', 'V_RE', 'V_D', 'branch',
                'bound_min', 'bound_max', 'limited', 'active', 'armed')
BRANCH_CODES = {'off': 0.0, 'push': 1.0, 'retreat': -1.0}

# Layout of the plant's ``~/truth`` topic (std_msgs/Float64MultiArray).
TRUTH_FIELDS = ('t', 'hydraulic_force', 'contact_force', 'position', 'velocity', 'in_contact',
                'spool', 'pump_pressure', 'head_pressure', 'rod_pressure', 'at_relief',
                'u_applied')

# --------------------------------------------------------------------------- node tables
_CONTROLLER_DEFAULTS = ControllerParams()

CONTROLLER_WIRING = [
    wiring('sensor_timeout', 0.1, 'Pressure/encoder data older than this (or absent) -> u = 0 '
           'and ERROR on /diagnostics', 's', 0.0, 10.0, lo_open=True),
    wiring('start_armed', True, 'Armed at startup (else wait for ~/enable true)',
           read_only=True),
    wiring('lockstep', False, 'Lockstep: step once per complete sensor set stamped by the '
           'plant (deterministic replay with use_sim_time) instead of on the timer',
           read_only=True),
    wiring('target_scenario', '', 'Scenario YAML whose target profile and start_time replace '
           'the target_force topic (evaluated at node time; for lockstep replays)',
           read_only=True),
    wiring('diagnostics_period', 1.0, 'Period of the /diagnostics report', 's', 0.0, 60.0,
           lo_open=True, read_only=True),
    wiring('warn_throttle', 1.0, 'Minimum interval between repeated warnings', 's', 0.0,
           3600.0),
]

RELAY_WIRING = [
    # The paper's experiments add a 0.3 s software deadtime (Sec. 5.2), the value the
    # controller's estimate defaults to.
    wiring('deadtime', _CONTROLLER_DEFAULTS.estimated_deadtime,
           'Delay from valve_command to valve_command_delayed (applies to messages received '
           'after a change; 0 forwards at once)', 's', 0.0, 10.0),
    wiring('max_queue_length', 10000, 'Most commands waiting; overflow drops the oldest', '',
           1, 10 ** 7, read_only=True),
    # Silence: 10 controller periods, clear of the controller's longest output gaps measured
    # here (33 ms on the loaded 2-core machine); it only acts once the queue is spent, so with
    # deadtime >= input_timeout the zero follows the last command at once (docs/safety.md).
    wiring('input_timeout', 0.1, 'Real time: no command queued for this long and none waiting '
           '-> publish 0.0 once (valve closed) and ERROR on /diagnostics', 's', 0.0, 10.0,
           lo_open=True),
    wiring('late_tolerance', 0.002, 'Real time, system clock: a command that cannot be released '
           'within this of its deadtime is dropped (counted), never released late', 's', 0.0,
           1.0, lo_open=True),
    # Depth = flood rate x executor stall it absorbs (docs/safety.md: capacity).
    wiring('subscription_depth', 1000, 'KEEP_LAST depth of the valve_command subscription '
           '(commands waiting for the executor; overwritten ones are counted)', '', 1, 10 ** 6,
           read_only=True),
    wiring('lockstep', False, 'Lockstep: delay by exactly deadtime / period samples and '
           'forward one command per command received', read_only=True),
    wiring('period', _CONTROLLER_DEFAULTS.period, 'Sample period of the commands in lockstep '
           '(deadtime must be a whole number of periods)', 's', 0.0, 1.0, lo_open=True,
           read_only=True),
    wiring('diagnostics_period', 1.0, 'Period of the /diagnostics report', 's', 0.0, 60.0,
           lo_open=True, read_only=True),
]

PLANT_WIRING = [
    wiring('preset', 'paper_lab', 'PlantParams preset supplying the defaults '
           '(paper_lab, ideal)', read_only=True),
    wiring('sensor_rate', 100.0, 'Rate of the pressure and joint_states messages in real time',
           'Hz', 0.0, 10000.0, lo_open=True, read_only=True),
    # The valve amplifier's command watchdog (docs/safety.md): 0.1 s = 10 controller periods,
    # above the relay's longest output gaps measured here (76-82 ms in 60 s at load ~2 on the
    # shared 2-core machine; p99.9 33 ms); fixed for a run, like an amplifier's setting.
    wiring('command_timeout', 0.1, 'Real time: no valve_command_delayed for this long -> the '
           'applied command becomes 0 (valve closed) and ERROR on /diagnostics until commands '
           'resume (lockstep: lockstep_timeout governs)', 's', 0.0, 10.0, lo_open=True,
           read_only=True),
    wiring('lockstep', False, 'Lockstep: publish /clock and advance one period only when the '
           'command for the step has arrived (or lockstep_timeout)', read_only=True),
    wiring('lockstep_period', _CONTROLLER_DEFAULTS.period, 'Step of the plant in lockstep '
           '(the controller period)', 's', 0.0, 1.0, lo_open=True, read_only=True),
    wiring('lockstep_timeout', 1.0, "Wall time to wait for a step's command before advancing "
           'with the held one (reported)', 's', 0.0, 60.0, lo_open=True),
    wiring('lockstep_duration', 0.0, 'Sim time after which lockstep stops stepping '
           '(0: never)', 's', 0.0, INF, read_only=True),
    wiring('lockstep_autostart', True, 'Start stepping once the peers match (false: wait for '
           'the ~/start service, so a recorder can subscribe first)', read_only=True),
    wiring('lockstep_start_delay', 1.0, 'Wall time to wait after all peers are matched before '
           'the first step (DDS discovery settling)', 's', 0.0, 60.0, read_only=True),
    wiring('diagnostics_period', 1.0, 'Period of the /diagnostics report', 's', 0.0, 60.0,
           lo_open=True, read_only=True),
]


def controller_specs():
    """Return the controller node's rows: ControllerParams, ``actuator.*``, then wiring."""
    return (dataclass_specs(_CONTROLLER_DEFAULTS) + dataclass_specs(ActuatorParams(),
                                                                    'actuator.')
            + CONTROLLER_WIRING)


def relay_specs():
    """Return the deadtime relay node's rows."""
    return list(RELAY_WIRING)


PLANT_SELECTORS = ('preset', 'environment')


def plant_specs(preset='paper_lab', environment='rubber'):
    """
    Return the plant node's rows: ``preset``, ``environment``, the preset's fields, wiring.

    ``preset`` and ``environment`` (the PlantParams field) select the defaults of every other
    row, so they are read-only and declared first.
    """
    from hydro_force_control.sim.plant import PlantParams
    rows = dataclass_specs(PlantParams.preset(preset, environment=environment))
    selectors = [PLANT_WIRING[0]] + [
        s._replace(read_only=True, description=s.description + '; selects the preset defaults')
        for s in rows if s.name == 'environment']
    return selectors + [s for s in rows if s.name != 'environment'] + PLANT_WIRING[1:]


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
    lines = ['| Parameter | Type | Default | Range | Unit | Description |',
             '|---|---|---|---|---|---|']
    for s in specs:
        notes = ' (read-only)' if s.read_only else ''
        unit = '' if s.unit in ('', '1') else s.unit
        lines.append(f'| `{s.name}` | {_TYPE_NAMES[s.type]} | {_fmt(s.default)} | {_range(s)} '
                     f'| {unit} | {s.description}{notes} |')
    return '\n'.join(lines)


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
