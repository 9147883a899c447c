"""
The package's ROS interface, declared once: every topic and service, its type, QoS and peers.

The nodes create their publishers, subscriptions and services from :data:`TOPICS` and
:data:`SERVICES`; the bag recorder's default topic set, bringup's required recording topics,
the bag decoders and the benchmarks are derived from them; docs/ros.md's topic table is
:func:`render_topic_table` (checked by a test). Plain data, no ROS import: the bag tools and
the docs use it without rclpy.
"""

import importlib
from typing import NamedTuple

from hydro_force_control.control_loop import STATE_FIELDS
from hydro_force_control.controller import BRANCH_CODES
from hydro_force_control.text import markdown_table

# Quality of service per topic class. The plant *publishes* sensors reliably: a reliable
# writer also reaches best-effort readers, and lockstep needs no sample lost. The controller
# reads sensors best effort (like any sensor driver) except in lockstep.
QOS = {
    'sensor': {'reliability': 'best_effort', 'depth': 5},
    'sensor_publisher': {'reliability': 'reliable', 'depth': 5},
    'sensor_lockstep': {'reliability': 'reliable', 'depth': 10},
    # Commands: reliable; depth 10 so a relay never loses a sample when two arrive in one wake.
    'command': {'reliability': 'reliable', 'depth': 10},
    # Transient local on both ends: the publisher keeps its last target for a controller that
    # joins late or restarts (it would otherwise wait, valve closed). A subscriber that asks
    # for transient local matches only transient-local publishers: a publisher must offer it
    # (ros2 topic pub --qos-durability transient_local).
    'target': {'reliability': 'reliable', 'depth': 1, 'durability': 'transient_local'},
    'state': {'reliability': 'reliable', 'depth': 10},
    'clock': {'reliability': 'reliable', 'depth': 10},
    'diagnostics': {'reliability': 'reliable', 'depth': 10},
}

#: Layout of the plant's ``~/truth`` topic (std_msgs/Float64MultiArray, this order).
TRUTH_FIELDS = ('t', 'hydraulic_force', 'contact_force', 'position', 'velocity', 'in_contact',
                'spool', 'pump_pressure', 'head_pressure', 'rod_pressure', 'at_relief',
                'u_applied')

_BRANCHES = ', '.join(f'{code:+g} {name}' for name, code in BRANCH_CODES.items())


class Topic(NamedTuple):
    """
    One topic: how the nodes name it, its default-namespace path, type, QoS, peers, meaning.

    ``name`` is what the publishing node passes to rclpy (relative or ``~/`` private);
    ``path`` the resolved name in the default namespace (bags, tools); ``qos`` a key of
    :data:`QOS` for the publisher (subscribers may use ``sub_qos``); ``record``: part of the
    recorder's default set; ``sensor``: one of the controller's sensor streams.
    """

    name: str
    path: str
    msgtype: str
    qos: str
    publisher: str
    subscribers: tuple
    meaning: str
    sub_qos: str = ''
    record: bool = True
    sensor: bool = False


class Service(NamedTuple):
    """One service: name as the node passes it, resolved path, type, server node, meaning."""

    name: str
    path: str
    srvtype: str
    server: str
    meaning: str


TOPICS = (
    Topic('target_force', '/target_force', 'std_msgs/msg/Float64', 'target', 'user',
          ('controller',), 'f_d, N, in [`target_force_min`, `target_force_max`]; one outside is '
          'refused (ERROR, the last valid target kept); until the first, the valve stays '
          'closed ("waiting for target_force"). Publish it transient local: a controller that '
          'starts later gets the last value'),
    Topic('head_pressure', '/head_pressure', 'sensor_msgs/msg/FluidPressure',
          'sensor_publisher', 'plant', ('controller',),
          '**absolute** Pa (gauge = value - 101325 Pa), head chamber', sub_qos='sensor',
          sensor=True),
    Topic('rod_pressure', '/rod_pressure', 'sensor_msgs/msg/FluidPressure', 'sensor_publisher',
          'plant', ('controller',), '**absolute** Pa, rod chamber', sub_qos='sensor',
          sensor=True),
    Topic('joint_states', '/joint_states', 'sensor_msgs/msg/JointState', 'sensor_publisher',
          'plant', ('controller',), 'joint `joint_name` (default `cylinder`): position m; '
          'velocity m/s if given, else the backward difference of the position',
          sub_qos='sensor', sensor=True),
    Topic('valve_command', '/valve_command', 'std_msgs/msg/Float64', 'command', 'controller',
          ('deadtime_relay',), 'u in [-1, 1], every `period` on the node clock (the relay '
          'subscribes `subscription_depth` deep and clamps to [-1, 1])'),
    Topic('valve_command_delayed', '/valve_command_delayed', 'std_msgs/msg/Float64', 'command',
          'deadtime_relay', ('plant',), 'the command `deadtime` s later, never later than '
          '`late_tolerance` past it (0.0 until the first is due, and once after `input_timeout` '
          'of silence); the plant applies it as a zero-order hold, u = 0 after '
          '`command_timeout` without one'),
    Topic('~/state', '/controller/state', 'std_msgs/msg/Float64MultiArray', 'state',
          'controller', (), 'every cycle: `' + ', '.join(STATE_FIELDS) + '` (labels in '
          f'`layout.dim[0].label`; branch {_BRANCHES})'),
    Topic('~/truth', '/plant/truth', 'std_msgs/msg/Float64MultiArray', 'state', 'plant', (),
          'every step: `' + ', '.join(TRUTH_FIELDS) + '`'),
    Topic('~/measured_delay', '/deadtime_relay/measured_delay', 'std_msgs/msg/Float64', 'state',
          'deadtime_relay', (), 'release time - reception time of the newest command of each '
          'release, s'),
    Topic('/clock', '/clock', 'rosgraph_msgs/msg/Clock', 'clock', 'plant', (),
          'lockstep only: simulated time, for recorders and tools (`bag record --use-sim-time`);'
          ' the lockstep controller takes its time from the sensor stamps and the relay needs '
          'none, so neither subscribes', record=False),
    Topic('/diagnostics', '/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', 'diagnostics',
          'all', (), 'at `diagnostics_period` and on every state change'),
)

SERVICES = (
    Service('~/enable', '/controller/enable', 'std_srvs/srv/SetBool', 'controller',
            'arm/disarm (disarmed: u = 0; proxy reset on arming)'),
    Service('~/start', '/plant/start', 'std_srvs/srv/Trigger', 'plant',
            'lockstep with `lockstep_autostart: false`: start stepping'),
)

_BY_PATH = {t.path: t for t in TOPICS}
_SERVICES = {s.path: s for s in SERVICES}


def topic(path):
    """Return the :class:`Topic` at ``path`` (e.g. ``'/valve_command'``)."""
    return _BY_PATH[path]


def message_class(msgtype):
    """
    Return the Python class of a ROS type name such as ``'std_msgs/msg/Float64'``.

    The message package is imported on this call, not when this module is imported;
    ``LookupError`` names a type whose package is not installed.
    """
    package, kind, name = msgtype.split('/')
    try:
        return getattr(importlib.import_module(f'{package}.{kind}'), name)
    except (ImportError, AttributeError):
        raise LookupError(f'unknown message type {msgtype}: the Python package {package} is '
                          'not installed') from None


def service(path):
    """Return the :class:`Service` at ``path`` (e.g. ``'/controller/enable'``)."""
    return _SERVICES[path]


def topics_of(node, direction):
    """Return the topics ``node`` publishes (``'pub'``) or subscribes (``'sub'``)."""
    if direction == 'pub':
        return tuple(t for t in TOPICS if t.publisher in (node, 'all'))
    return tuple(t for t in TOPICS if node in t.subscribers)


#: The package's topics in the default namespace and their types (the recorder's default set).
PACKAGE_TOPICS = {t.path: t.msgtype for t in TOPICS if t.record}
#: The controller's sensor topics -> stream names of the supervisor.
SENSOR_TOPICS = {t.path: t.name for t in TOPICS if t.sensor}
STATE_TOPIC = '/controller/state'
TRUTH_TOPIC = '/plant/truth'
COMMAND_TOPIC = '/valve_command'
DELAYED_COMMAND_TOPIC = '/valve_command_delayed'
TARGET_TOPIC = '/target_force'
#: What a recording needs for replay and plots (bringup --record waits for these).
RECORD_REQUIRED = tuple(p for p in PACKAGE_TOPICS if p not in (TARGET_TOPIC, '/diagnostics',
                                                               '/deadtime_relay/measured_delay'))


def _qos_text(key):
    q = QOS[key]
    text = f"{q['reliability'].replace('_', ' ')}, depth {q['depth']}"
    return text + (', transient local' if q.get('durability') == 'transient_local' else '')


def render_topic_table():
    """Return docs/ros.md's topic and service table (markdown)."""
    rows = []
    for t in TOPICS:
        qos = _qos_text(t.qos)
        if t.sub_qos:
            lockstep = _qos_text('sensor_lockstep')
            qos += f' (subscribers: {_qos_text(t.sub_qos)}; lockstep: {lockstep})'
        subs = ', '.join(t.subscribers) or '(tools, bags)'
        rows.append((f'`{t.name}`', t.msgtype.replace('/msg/', '/'), t.publisher, subs, qos,
                     t.meaning))
    for s in SERVICES:
        rows.append((f'`{s.name}` (service)', s.srvtype.replace('/srv/', '/'), s.server, '', '',
                     s.meaning))
    return markdown_table(('Topic', 'Type', 'Publisher', 'Subscribers', 'QoS', 'Meaning'), rows)
