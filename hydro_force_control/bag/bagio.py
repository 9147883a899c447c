"""
Bags of the package's topics (rosbag2, storage mcap, metadata version 9) without ROS imports.

Everything the ``bag`` command does that needs no DDS lives here: writing bags with
``rosbags`` the way Jazzy's ``ros2 bag record -s mcap`` writes them (message definitions, RIHS01
type hashes from the installed type description files, the publishers' offered QoS), reading
and validating bags (one-line :class:`BagError` for every bad input), rebuilding a killed
recorder's bag (:func:`reindex`), decoding the package's messages into arrays
(:class:`Recording`, :func:`recording_trace`) and the offline replay of the recorded inputs
through :class:`~hydro_force_control.controller.ForceController` (:func:`replay_state`, exact;
:func:`replay_sensors`, approximate).

rosbags traps (``docs/bags.md``): ``Writer`` needs ``version=9`` and ``StoragePlugin.MCAP``
(the default is sqlite3), the typestore must be ``Stores.ROS2_JAZZY`` (``LATEST`` is Kilted),
and only raw subscription bytes are guaranteed byte-identical to rosbags' CDR.
"""

from dataclasses import dataclass
import functools
import json
import math
import os
from pathlib import Path
import shutil
import struct
import sys
import tempfile

from hydro_force_control.controller import ControllerParams, ForceController
from hydro_force_control.hydraulics import ActuatorParams, QuasiStaticModel
from hydro_force_control.ros.parameters import dataclass_from_values, STATE_FIELDS, TRUTH_FIELDS
from hydro_force_control.sensing import (absolute_to_gauge, force_from_pressures,
                                         VelocityEstimator)
from hydro_force_control.supervisor import clamp, Supervisor
import numpy as np
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import get_typestore, Stores
import yaml

# The package's topics in the default namespace (docs/ros.md) and their types.
PACKAGE_TOPICS = {
    '/target_force': 'std_msgs/msg/Float64',
    '/head_pressure': 'sensor_msgs/msg/FluidPressure',
    '/rod_pressure': 'sensor_msgs/msg/FluidPressure',
    '/joint_states': 'sensor_msgs/msg/JointState',
    '/valve_command': 'std_msgs/msg/Float64',
    '/valve_command_delayed': 'std_msgs/msg/Float64',
    '/controller/state': 'std_msgs/msg/Float64MultiArray',
    '/plant/truth': 'std_msgs/msg/Float64MultiArray',
    '/deadtime_relay/measured_delay': 'std_msgs/msg/Float64',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
}
STATE_TOPIC = '/controller/state'
TRUTH_TOPIC = '/plant/truth'
COMMAND_TOPIC = '/valve_command'
TARGET_TOPIC = '/target_force'
SENSOR_TOPICS = {'/head_pressure': 'head_pressure', '/rod_pressure': 'rod_pressure',
                 '/joint_states': 'joint_states'}
# Topics the replay adds to its output bag, next to the recorded ones.
REPLAY_COMMAND_TOPIC = '/replay/valve_command'
REPLAY_STATE_TOPIC = '/replay/controller/state'

# custom_data key of the controller's parameters (YAML of {name: value}) and the sidecar file
# the recorder writes as soon as it has them, so that a killed recorder's bag keeps them.
PARAMS_KEY = 'hydro_force_control.controller_parameters'
PARAMS_SIDECAR = 'controller_parameters.yaml'
ROS_DISTRO = 'jazzy'
# A duration of "infinity" as rmw reports it (and Jazzy writes it): 2^63 - 1 ns.
INFINITE_NS = 2 ** 63 - 1


class BagError(Exception):
    """A bag (or an output path) cannot be used; the message is one line naming the problem."""


@functools.lru_cache(maxsize=1)
def typestore():
    """Return the rosbags typestore of ROS 2 Jazzy (``Stores.LATEST`` would be Kilted)."""
    return get_typestore(Stores.ROS2_JAZZY)


def known_type(msgtype):
    """Return True when ``msgtype`` (``pkg/msg/Name``) is in the Jazzy typestore."""
    return msgtype in typestore().fielddefs


def _share_dirs():
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes += [sys.prefix]
    seen = []
    for prefix in prefixes:
        share = Path(prefix) / 'share'
        if share.is_dir() and share not in seen:
            seen.append(share)
    return seen


@functools.lru_cache(maxsize=None)
def installed_type_hash(msgtype):
    """
    Return the RIHS01 hash of ``msgtype`` from the installed type description file, or None.

    ROS 2 packages install ``share/<pkg>/msg/<Name>.json`` (the type description and its
    ``type_hashes``); these are the hashes rmw announces and ``ros2 bag record`` stores.
    """
    pkg, _, name = msgtype.partition('/msg/')
    for share in _share_dirs():
        path = share / pkg / 'msg' / f'{name}.json'
        if path.is_file():
            try:
                hashes = json.loads(path.read_text())['type_hashes']
            except (OSError, ValueError, KeyError):
                continue
            for entry in hashes:
                if entry.get('type_name') == msgtype:
                    return entry['hash_string']
    return None


def type_hash(msgtype):
    """Return the RIHS01 hash of ``msgtype``: the installed one, else rosbags' computation."""
    installed = installed_type_hash(msgtype)
    if installed is not None:
        return installed
    if not known_type(msgtype):
        raise BagError(f'unknown message type {msgtype}')
    return typestore().hash_rihs01(msgtype)


def _time(ns):
    ns = min(int(ns), INFINITE_NS)
    return QosTime(*divmod(ns, 1_000_000_000))


def make_qos(history=1, depth=10, reliability=1, durability=2, deadline_ns=INFINITE_NS,
             lifespan_ns=INFINITE_NS, liveliness=1, liveliness_lease_ns=INFINITE_NS,
             avoid_ros_namespace_conventions=False):
    """
    Return a rosbags ``Qos`` from rmw enum values (the integers rclpy's QoSProfile carries).

    Defaults: keep last 10, reliable, volatile, automatic liveliness, infinite durations.
    """
    return Qos(QosHistory(int(history)), int(depth), QosReliability(int(reliability)),
               QosDurability(int(durability)), _time(deadline_ns), _time(lifespan_ns),
               QosLiveliness(int(liveliness)), _time(liveliness_lease_ns),
               bool(avoid_ros_namespace_conventions))


def check_output_dir(path):
    """Raise :class:`BagError` unless ``path`` does not exist or is an empty directory."""
    path = Path(path)
    if path.is_dir():
        if any(path.iterdir()):
            raise BagError(f'output directory {str(path)!r} is not empty')
    elif path.exists():
        raise BagError(f'output path {str(path)!r} exists and is not a directory')


class BagWriter:
    """
    Write a rosbag2 bag (mcap, metadata version 9) topic by topic, as Jazzy's recorder does.

    ``path`` must not exist or be an empty directory. :meth:`flush` closes the pending mcap chunk
    so that at most the data since the last flush is lost if the process is killed (rosbags
    otherwise keeps up to 1 MiB in memory); :meth:`close` writes the summary and
    ``metadata.yaml``.
    """

    def __init__(self, path, custom_data=None):
        path = Path(path)
        check_output_dir(path)
        if path.is_dir():
            path.rmdir()    # rosbags' Writer creates the directory itself
        self.path = path
        self.writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        for key, value in (custom_data or {}).items():
            self.writer.set_custom_data(key, value)
        self.writer.open()
        self.connections = {}
        self.closed = False

    def add_topic(self, topic, msgtype, qos=(), rihs01=None):
        """Add ``topic`` of ``msgtype`` with the publishers' offered ``qos``; return it."""
        if topic in self.connections:
            return self.connections[topic]
        if not known_type(msgtype):
            raise BagError(f'unknown message type {msgtype} of topic {topic}')
        msgdef, _ = typestore().generate_msgdef(msgtype, ros_version=2)
        conn = self.writer.add_connection(
            topic, msgtype, msgdef=msgdef, rihs01=rihs01 or type_hash(msgtype),
            offered_qos_profiles=list(qos))
        self.connections[topic] = conn
        return conn

    def set_custom_data(self, key, value):
        """Store ``key: value`` (strings) in ``metadata.yaml``'s ``custom_data``."""
        self.writer.set_custom_data(key, value)

    def write(self, topic, timestamp_ns, data):
        """Write one serialized (CDR) message received at ``timestamp_ns``."""
        self.writer.write(self.connections[topic], int(timestamp_ns), data)

    def flush(self):
        """Close the pending chunk (if it holds messages) and flush it to the file."""
        storage = self.writer.storage
        # rosbags 0.11.9 McapWriter internals: a chunk with only schema/channel records and no
        # messages would carry a bogus time range, so only chunks with messages are closed.
        if storage is not None and storage.chunk.msgs:
            storage.close_chunk()
            storage.bio.flush()

    def close(self):
        """Write the mcap summary and ``metadata.yaml`` (idempotent)."""
        if self.closed:
            return
        self.closed = True
        self.writer.close()
        _set_ros_distro(self.path)


def _set_ros_distro(path):
    # rosbags writes ros_distro: rosbags; the recording comes from Jazzy's rclpy, and Jazzy's
    # recorder writes the distro name there.
    meta = Path(path) / 'metadata.yaml'
    data = yaml.safe_load(meta.read_text())
    data['rosbag2_bagfile_information']['ros_distro'] = os.environ.get('ROS_DISTRO', ROS_DISTRO)
    tmp = meta.with_suffix('.yaml.tmp')
    tmp.write_text(yaml.safe_dump(data, sort_keys=False))
    tmp.replace(meta)


# --------------------------------------------------------------------------- reading
def _reader_error(path, e):
    text = ' '.join(str(e).split()) or type(e).__name__
    return BagError(f'cannot read bag {str(path)!r}: {text}')


def open_reader(path):
    """
    Return an open rosbags ``Reader`` of the bag at ``path`` (directory or ``.mcap`` file).

    Missing paths, directories without ``metadata.yaml`` and corrupt files raise
    :class:`BagError` with one line naming the problem.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f'bag {str(path)!r} does not exist')
    if path.is_dir() and not (path / 'metadata.yaml').is_file():
        if list(path.glob('*.mcap')):
            raise BagError(f'bag {str(path)!r} has no metadata.yaml (a killed recorder?); '
                           'run: bag reindex ' + str(path))
        raise BagError(f'{str(path)!r} is not a bag (no metadata.yaml)')
    try:
        reader = Reader(path)
        reader.open()
    except Exception as e:     # rosbags raises ReaderError, KeyError, struct/YAML errors
        raise _reader_error(path, e) from None
    return reader


def bag_info(path):
    """Return ``{topic: (type, count)}``, start and end (ns) and the custom data of a bag."""
    reader = open_reader(path)
    try:
        topics = {c.topic: (c.msgtype, 0) for c in reader.connections}
        for c in reader.connections:
            msgtype, count = topics[c.topic]
            topics[c.topic] = (msgtype, count + c.msgcount)
        return {'topics': topics, 'start_ns': reader.start_time, 'end_ns': reader.end_time,
                'message_count': reader.message_count,
                'custom_data': custom_data(path) if Path(path).is_dir() else {}}
    finally:
        reader.close()


def raw_messages(path, topics=None):
    """
    Yield ``(topic, msgtype, timestamp_ns, rawdata, qos list)`` in timestamp order.

    ``topics`` (names) restricts the output; a read error midway raises :class:`BagError`.
    """
    reader = open_reader(path)
    try:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        qos = {c.id: list(getattr(c.ext, 'offered_qos_profiles', []) or []) for c in conns}
        if not conns:   # rosbags reads every connection when given none
            return
        try:
            for conn, t, data in reader.messages(connections=conns):
                yield conn.topic, conn.msgtype, t, bytes(data), qos[conn.id]
        except BagError:
            raise
        except Exception as e:
            raise _reader_error(path, e) from None
    finally:
        reader.close()


def topic_qos(path):
    """Return ``{topic: (msgtype, [rosbags Qos, ...])}`` of a bag."""
    reader = open_reader(path)
    try:
        out = {}
        for c in reader.connections:
            out[c.topic] = (c.msgtype, list(getattr(c.ext, 'offered_qos_profiles', []) or []))
        return out
    finally:
        reader.close()


def custom_data(path):
    """Return the bag's ``custom_data`` (from ``metadata.yaml``), ``{}`` if none."""
    meta = Path(path) / 'metadata.yaml'
    if not meta.is_file():
        return {}
    try:
        info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
    except (OSError, yaml.YAMLError, KeyError, TypeError) as e:
        raise _reader_error(path, e) from None
    return dict(info.get('custom_data') or {})


def recorded_parameters(path):
    """Return the controller parameters recorded with the bag (``{}`` if none)."""
    text = custom_data(path).get(PARAMS_KEY)
    sidecar = Path(path) / PARAMS_SIDECAR
    if text is None and sidecar.is_file():
        text = sidecar.read_text()
    if not text:
        return {}
    try:
        values = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise BagError(f'recorded controller parameters of {str(path)!r} are not YAML: '
                       f'{" ".join(str(e).split())}') from None
    return dict(values or {})


# --------------------------------------------------------------------------- reindex
def reindex(path):
    """
    Rebuild a bag whose recorder was killed: a complete mcap file and ``metadata.yaml``.

    The mcap file(s) are read record by record up to the first incomplete record (a killed
    recorder loses only its last unflushed chunk); the readable messages are written again,
    with the channels' QoS and the installed type hashes, and the controller parameters of the
    sidecar file. Returns ``{topic: count}``.
    """
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader
    path = Path(path)
    if not path.is_dir():
        raise BagError(f'bag directory {str(path)!r} does not exist')
    files = sorted(path.glob('*.mcap'))
    if not files:
        raise BagError(f'no .mcap file in {str(path)!r}')
    schemas, channels, messages = {}, {}, []
    for file in files:
        with open(file, 'rb') as f:
            try:
                for record in StreamReader(f).records:
                    if isinstance(record, Schema):
                        schemas[record.id] = record
                    elif isinstance(record, Channel):
                        channels[record.id] = record
                    elif isinstance(record, Message):
                        messages.append((record.log_time, record.channel_id, record.data))
            except (McapError, struct.error, ValueError, EOFError):
                pass    # the end of what a killed writer left: keep everything before it
    if not channels:
        raise BagError(f'{str(path)!r}: no readable channel in the mcap file(s)')
    messages.sort(key=lambda m: m[0])
    tmp = Path(tempfile.mkdtemp(prefix='.reindex_', dir=path.parent)) / path.name
    params = recorded_parameters(path) if (path / PARAMS_SIDECAR).is_file() else {}
    custom = {PARAMS_KEY: yaml.safe_dump(params)} if params else None
    counts = {}
    try:
        out = BagWriter(tmp, custom_data=custom)
        topic_of = {}
        for cid, ch in sorted(channels.items()):
            msgtype = schemas[ch.schema_id].name if ch.schema_id in schemas else None
            if msgtype is None:
                continue
            qos = parse_qos(ch.metadata.get('offered_qos_profiles', ''))
            out.add_topic(ch.topic, msgtype, qos)
            topic_of[cid] = ch.topic
            counts[ch.topic] = 0
        for t, cid, data in messages:
            if cid in topic_of:
                out.write(topic_of[cid], t, data)
                counts[topic_of[cid]] += 1
        out.close()
        for file in files:
            file.unlink()
        (path / 'metadata.yaml').unlink(missing_ok=True)
        for item in tmp.iterdir():
            shutil.move(str(item), str(path / item.name))
    finally:
        shutil.rmtree(tmp.parent, ignore_errors=True)
    return counts


# --------------------------------------------------------------------------- decoding
@dataclass
class Series:
    """One topic decoded: receive (log) times ``t_ns``, header stamps (0 if none) and values."""

    t_ns: np.ndarray
    stamp_ns: np.ndarray
    values: np.ndarray

    def __len__(self):
        """Return the number of messages."""
        return len(self.t_ns)


def _decode(msgtype, data):
    return typestore().deserialize_cdr(data, msgtype)


def _stamp(msg):
    h = getattr(msg, 'header', None)
    return 0 if h is None else h.stamp.sec * 1_000_000_000 + h.stamp.nanosec


def _value(topic, msgtype, msg):
    if msgtype == 'std_msgs/msg/Float64':
        return [msg.data]
    if msgtype == 'sensor_msgs/msg/FluidPressure':
        return [msg.fluid_pressure]
    if msgtype == 'sensor_msgs/msg/JointState':
        pos = msg.position[0] if len(msg.position) else math.nan
        vel = msg.velocity[0] if len(msg.velocity) else math.nan
        return [pos, vel]
    if msgtype == 'std_msgs/msg/Float64MultiArray':
        return list(msg.data)
    return None


# Which of the package's topics decode into arrays, with their expected types.
ARRAY_TOPICS = {t: m for t, m in PACKAGE_TOPICS.items()
                if m != 'diagnostic_msgs/msg/DiagnosticArray'}


class Recording:
    """
    The package's topics of a bag as arrays (``series[topic]``), plus its recorded parameters.

    Topics missing from the bag are absent from ``series``. A topic of the package's name with
    another type is refused (:class:`BagError`): its content would be misread.
    """

    def __init__(self, path, topics=None):
        self.path = Path(path)
        wanted = {t: m for t, m in ARRAY_TOPICS.items() if topics is None or t in topics}
        found = topic_qos(path)
        for topic, (msgtype, _) in found.items():
            if topic in wanted and msgtype != wanted[topic]:
                raise BagError(f'topic {topic} has type {msgtype}, expected {wanted[topic]}')
        rows = {t: ([], [], []) for t in wanted if t in found}
        for topic, msgtype, t, data, _ in raw_messages(path, set(rows)):
            try:
                msg = _decode(msgtype, data)
            except Exception as e:
                raise BagError(f'{str(path)!r}: cannot decode a {msgtype} message on {topic}: '
                               f'{" ".join(str(e).split())}') from None
            value = _value(topic, msgtype, msg)
            tt, ss, vv = rows[topic]
            tt.append(t)
            ss.append(_stamp(msg))
            vv.append(value)
        self.series = {}
        for topic, (tt, ss, vv) in rows.items():
            width = max((len(v) for v in vv), default=0)
            values = np.full((len(vv), width), np.nan)
            for i, v in enumerate(vv):
                values[i, :len(v)] = v
            self.series[topic] = Series(np.array(tt, dtype=np.int64),
                                        np.array(ss, dtype=np.int64), values)
        self.parameters = recorded_parameters(path) if self.path.is_dir() else {}

    def has(self, topic):
        """Return True when the bag holds at least one message on ``topic``."""
        return topic in self.series and len(self.series[topic]) > 0

    def require(self, *topics, why=''):
        """Raise :class:`BagError` naming the topics the bag lacks."""
        missing = [t for t in topics if not self.has(t)]
        if missing:
            raise BagError(f'bag {str(self.path)!r} has no messages on {", ".join(missing)}'
                           + (f' (needed {why})' if why else ''))

    def state(self):
        """Return the ``~/state`` rows as ``{field: array}`` (``parameters.STATE_FIELDS``)."""
        self.require(STATE_TOPIC)
        values = self.series[STATE_TOPIC].values
        if values.shape[1] < len(STATE_FIELDS):
            raise BagError(f'{STATE_TOPIC} rows have {values.shape[1]} values, expected '
                           f'{len(STATE_FIELDS)} ({",".join(STATE_FIELDS)})')
        return {n: values[:, i] for i, n in enumerate(STATE_FIELDS)}


# --------------------------------------------------------------------------- parameters
def load_params_files(paths, node='controller'):
    """
    Return the merged ``{parameter: value}`` of ROS params files for ``node`` (in order).

    Entries under ``/**``, ``node`` and ``/node`` apply; later files win, as with repeated
    ``--params-file``.
    """
    values = {}
    for p in paths:
        try:
            data = yaml.safe_load(Path(p).read_text())
        except OSError as e:
            raise BagError(f'params file {str(p)!r}: {e.strerror}') from None
        except yaml.YAMLError as e:
            raise BagError(f'params file {str(p)!r} is not YAML: '
                           f'{" ".join(str(e).split())}') from None
        if not isinstance(data, dict):
            raise BagError(f'params file {str(p)!r} has no <node>: ros__parameters: block')
        used = False
        for key in ('/**', node, '/' + node):
            block = data.get(key)
            if isinstance(block, dict) and isinstance(block.get('ros__parameters'), dict):
                values.update(block['ros__parameters'])
                used = True
        if not used:
            raise BagError(f'params file {str(p)!r} has no {node}: ros__parameters: block')
    return values


@dataclass(frozen=True)
class ReplayConfig:
    """The controller configuration a replay runs: dataclasses plus the supervisor timeout."""

    controller: ControllerParams
    actuator: ActuatorParams
    sensor_timeout: float = 0.1
    start_armed: bool = True
    lockstep: bool = False


def replay_config(values):
    """Return the :class:`ReplayConfig` of controller parameter ``values`` (ROS names)."""
    try:
        return ReplayConfig(dataclass_from_values(ControllerParams(), values),
                            dataclass_from_values(ActuatorParams(), values, 'actuator.'),
                            float(values.get('sensor_timeout', 0.1)),
                            bool(values.get('start_armed', True)),
                            bool(values.get('lockstep', False)))
    except (ValueError, TypeError) as e:
        raise BagError(f'invalid controller parameters: {" ".join(str(e).split())}') from None


# --------------------------------------------------------------------------- replay
REPLAY_FIELDS = ('t', 'f_d', 'f', 'v', 'active', 'u_recorded', 'u', 'v_x_raw', 'v_x', 'V_RE',
                 'V_D', 'branch', 'bound_min', 'bound_max', 'limited')


@dataclass
class ReplayResult:
    """
    Per cycle: inputs, recorded and recomputed commands and the controller state (SI units).

    ``mode`` is ``'state'`` (inputs from the recorded ``~/state``: exact) or ``'sensors'`` (from
    the raw sensor topics: approximate). ``u_recorded`` is NaN where nothing was recorded.
    """

    mode: str
    columns: dict

    def __len__(self):
        """Return the number of cycles."""
        return len(self.columns['t'])

    def __getattr__(self, name):
        """Return the column ``name``."""
        columns = self.__dict__.get('columns', {})
        if name in columns:
            return columns[name]
        raise AttributeError(name)

    def to_csv(self, path):
        """Write the columns as CSV with a header row."""
        data = np.column_stack([np.asarray(self.columns[n], dtype=float)
                                for n in REPLAY_FIELDS])
        np.savetxt(path, data, delimiter=',', header=','.join(REPLAY_FIELDS), comments='',
                   fmt='%.17g')

    def comparison(self):
        """Return the statistics of ``u - u_recorded`` over the cycles with a recorded u."""
        d = self.columns['u'] - self.columns['u_recorded']
        d = d[np.isfinite(d)]
        if not d.size:
            return {'cycles': len(self), 'compared': 0}
        return {'cycles': len(self), 'compared': int(d.size),
                'max_abs_du': float(np.max(np.abs(d))),
                'rms_du': float(np.sqrt(np.mean(d * d))),
                'identical_fraction': float(np.mean(d == 0.0))}


_BRANCH = {'off': 0.0, 'push': 1.0, 'retreat': -1.0}


def _row(t, f_d, f, v, active, u_rec, u, s):
    if s is None:
        return (t, f_d, f, v, active, u_rec, u, 0.0, 0.0, 0.0, 0.0, 0.0, -math.inf, math.inf,
                0.0)
    return (t, f_d, f, v, active, u_rec, u, s.v_x_raw, s.v_x, s.V_RE, s.V_D,
            _BRANCH.get(s.branch, 0.0), s.bound_min, s.bound_max, float(s.limited))


def _result(mode, rows):
    data = np.array(rows, dtype=float).reshape(-1, len(REPLAY_FIELDS))
    return ReplayResult(mode, {n: data[:, i] for i, n in enumerate(REPLAY_FIELDS)})


def replay_state(recording, config):
    """
    Recompute u from the recorded ``~/state`` inputs (f, f_d, v, active) cycle by cycle.

    The state topic carries exactly the doubles the node fed into ``ForceController.step``,
    and the node resets the proxy when it becomes active, so with the recorded parameters the
    recomputed u equals the recorded u bit for bit (the same code on the same doubles). It does
    not if a state message was lost or parameters were changed during the recording.
    """
    st = recording.state()
    model = QuasiStaticModel(config.actuator)
    controller = ForceController(config.controller, model)
    rows = []
    was_active = False
    for i in range(len(st['t'])):
        f, f_d, v = st['f'][i], st['f_d'][i], st['v'][i]
        active = st['active'][i] == 1.0
        u, s = 0.0, None
        if active:
            if not was_active:
                controller.reset()
            try:
                u = controller.step(f, f_d, v)
                s = controller.state
            except ValueError:
                u = 0.0
        was_active = active
        rows.append(_row(st['t'][i], f_d, f, v, float(active), st['u'][i], u, s))
    return _result('state', rows)


def _events(recording):
    # (time ns, order, kind, payload) in the bag's receive order; sensors before a tick with
    # the same timestamp (the node can only use data it has received).
    events = []
    for topic, stream in SENSOR_TOPICS.items():
        s = recording.series[topic]
        for i in range(len(s)):
            events.append((int(s.t_ns[i]), 0, stream, i))
    if recording.has(TARGET_TOPIC):
        s = recording.series[TARGET_TOPIC]
        for i in range(len(s)):
            events.append((int(s.t_ns[i]), 0, 'target', i))
    return events


def replay_sensors(recording, config, ticks_ns=None):
    """
    Recompute u from the raw sensor and target topics as the controller node would.

    Real time: each cycle at ``ticks_ns`` (default: the receive times of the recorded
    ``~/state`` messages, else a grid of ``period`` from the first sensor message) uses the
    latest pressures, joint state and target received before it, the node's velocity estimate
    (backward difference over the header stamps) and its supervisor (``sensor_timeout`` on the
    receive times). Approximate for a live recording: the recorder's receive order is not the
    controller's (DDS latency); exact for a bag played into the node with ``--clock`` when no
    message is due within the DDS latency of a tick. Lockstep (recorded ``lockstep: true``):
    cycle k uses the sensor set stamped k T, as the node does, which is exact. The target
    comes from ``target_force`` or, without it, from the recorded ``~/state`` f_d.
    """
    recording.require(*SENSOR_TOPICS, why='for a replay from the sensor topics')
    period = config.controller.period
    state = recording.state() if recording.has(STATE_TOPIC) else None
    if config.lockstep and state is not None:
        return _replay_lockstep_sensors(recording, config, state)
    if ticks_ns is None:
        if state is not None:
            ticks_ns = recording.series[STATE_TOPIC].t_ns
        else:
            t0 = min(int(recording.series[t].t_ns[0]) for t in SENSOR_TOPICS)
            t1 = max(int(recording.series[t].t_ns[-1]) for t in SENSOR_TOPICS)
            ticks_ns = t0 + np.arange(int((t1 - t0) / (period * 1e9)) + 1, dtype=np.int64) \
                * int(round(period * 1e9))
    ticks_ns = np.asarray(ticks_ns, dtype=np.int64)
    u_rec = np.full(len(ticks_ns), np.nan)
    f_d_state = None
    start_time = -math.inf
    if state is not None and len(state['t']) == len(ticks_ns):
        u_rec = state['u']
        f_d_state = state['f_d']
        # The node's start gate (target_scenario start_time) and arming are not in the sensor
        # topics: the first recorded active cycle stands for them.
        active = np.flatnonzero(state['active'] == 1.0)
        if active.size:
            start_time = int(ticks_ns[active[0]]) * 1e-9
    cycle = _Cycle(config, start_time)
    events = sorted(_events(recording))
    head = recording.series['/head_pressure'].values[:, 0]
    rod = recording.series['/rod_pressure'].values[:, 0]
    js = recording.series['/joint_states']
    target = recording.series[TARGET_TOPIC].values[:, 0] if recording.has(TARGET_TOPIC) \
        else None
    rows = []
    j = 0
    for k, tick in enumerate(ticks_ns):
        while j < len(events) and events[j][0] <= tick:
            t_ns, _, kind, i = events[j]
            j += 1
            now = t_ns * 1e-9
            if kind == 'head_pressure':
                cycle.pressure(kind, head[i], now)
            elif kind == 'rod_pressure':
                cycle.pressure(kind, rod[i], now)
            elif kind == 'joint_states':
                stamp = int(js.stamp_ns[i])
                cycle.joint(js.values[i], stamp * 1e-9 if stamp > 0 else now, now)
            elif kind == 'target':
                cycle.target(target[i])
        if target is None and f_d_state is not None:
            cycle.f_d = f_d_state[k]
        now = int(tick) * 1e-9
        t = state['t'][k] if f_d_state is not None else now
        rows.append(cycle.run(t, now, u_rec[k]))
    return _result('sensors', rows)


class _Cycle:
    # The controller node's input handling and cycle (controller_node.py), without ROS.

    def __init__(self, config, start_time=-math.inf):
        self.config = config
        self.model = QuasiStaticModel(config.actuator)
        self.limits = self.model.force_limits()
        self.controller = ForceController(config.controller, self.model)
        self.velocity = VelocityEstimator(config.controller.period)
        self.supervisor = Supervisor(config.sensor_timeout, armed=config.start_armed,
                                     start_time=start_time)
        self.p = {'head_pressure': math.nan, 'rod_pressure': math.nan}
        self.v = 0.0
        self.f_d = 0.0

    def pressure(self, stream, value, now):
        if math.isfinite(value):
            self.p[stream] = absolute_to_gauge(value)
            self.supervisor.received(stream, now)

    def joint(self, values, t, now):
        if not math.isfinite(values[0]):
            return
        given = len(values) > 1 and math.isfinite(values[1])
        if self.config.lockstep:    # one sample per period: the node differences by T
            v_est = self.velocity.update(values[0], None)
        else:
            if 'joint_states' in self.supervisor.stale(now):
                self.velocity.reset()
            v_est = self.velocity.update(values[0], t)
        self.v = values[1] if given else v_est
        self.supervisor.received('joint_states', now)

    def target(self, value):
        if math.isfinite(value):
            self.f_d = clamp(value, self.limits)[0]

    def run(self, t, now, u_recorded):
        decision = self.supervisor.decide(now)
        f = force_from_pressures(self.p['head_pressure'], self.p['rod_pressure'],
                                 self.config.actuator)
        u, s = 0.0, None
        if decision.active:
            if decision.reset:
                self.controller.reset()
            try:
                u = self.controller.step(f, self.f_d, self.v)
                s = self.controller.state
            except ValueError:
                u = 0.0
        return _row(t, self.f_d, f, self.v, float(decision.active), u_recorded, u, s)


def _replay_lockstep_sensors(recording, config, state):
    # Lockstep: cycle k runs on the sensor set stamped t_k (the node's _try_lockstep_step).
    ticks = recording.series[STATE_TOPIC].t_ns
    active = np.flatnonzero(state['active'] == 1.0)
    start_time = state['t'][active[0]] if active.size else -math.inf
    cycle = _Cycle(config, start_time)
    by_stamp = {}
    for topic, stream in SENSOR_TOPICS.items():
        s = recording.series[topic]
        for i in range(len(s)):
            by_stamp.setdefault(int(s.stamp_ns[i]), {})[stream] = (s.values[i], s.t_ns[i])
    target = recording.series[TARGET_TOPIC] if recording.has(TARGET_TOPIC) else None
    rows = []
    j = 0
    for k in range(len(state['t'])):
        t = state['t'][k]
        found = by_stamp.get(int(round(t * 1e9)), {})
        if len(found) < len(SENSOR_TOPICS):
            rows.append(_row(t, state['f_d'][k], math.nan, math.nan, 0.0, state['u'][k],
                             math.nan, None))
            continue
        for stream in ('head_pressure', 'rod_pressure'):
            cycle.pressure(stream, found[stream][0][0], t)
        cycle.joint(found['joint_states'][0], t, t)
        if target is not None:
            while j < len(target) and target.t_ns[j] <= ticks[k]:
                cycle.target(target.values[j, 0])
                j += 1
        else:
            cycle.f_d = state['f_d'][k]
        rows.append(cycle.run(t, t, state['u'][k]))
    return _result('sensors', rows)


def replay(recording, config, mode='auto'):
    """Return :func:`replay_state` (``mode`` 'state', or 'auto' with a state topic) or sensors."""
    if mode not in ('auto', 'state', 'sensors'):
        raise ValueError(f"mode must be 'auto', 'state' or 'sensors', got {mode!r}")
    if mode == 'state' or (mode == 'auto' and recording.has(STATE_TOPIC)):
        return replay_state(recording, config)
    return replay_sensors(recording, config)


def replay_metrics(result, config):
    """Return summary figures of a replay: the comparison plus saturation and stabilizer use."""
    c = result.columns
    active = c['active'] == 1.0
    out = {'mode': result.mode, **result.comparison()}
    n = max(int(active.sum()), 1)
    out['active_cycles'] = int(active.sum())
    out['saturation_fraction'] = float(np.sum(np.abs(c['u'][active]) >= 1.0) / n)
    out['stabilizer_limited_fraction'] = float(np.sum(c['limited'][active] != 0.0) / n)
    out['u_rms'] = float(np.sqrt(np.mean(c['u'][active] ** 2))) if active.any() else 0.0
    rec = c['u_recorded'][active]
    rec = rec[np.isfinite(rec)]
    out['u_recorded_rms'] = float(np.sqrt(np.mean(rec ** 2))) if rec.size else math.nan
    out['proxy_viscosity'] = config.controller.proxy_viscosity
    out['proxy_mass'] = config.controller.proxy_mass
    return out


# --------------------------------------------------------------------------- traces, plots
def _latest_before(t_src, t_query):
    # Index of the last source sample with time <= each query time (-1 if none).
    return np.searchsorted(t_src, t_query, side='right') - 1


def recording_trace(recording):
    """
    Return a :class:`~hydro_force_control.sim.simulation.Trace` of a bag's package topics.

    One sample per ``~/state`` message. The truth fields come from ``~/truth``: in a lockstep
    recording (state t on the k T grid) the truth of the same step, otherwise the last truth
    received before the state message; ``u_applied`` from ``valve_command_delayed`` likewise.
    Fields the bag cannot give are NaN.
    """
    from hydro_force_control.sim.simulation import Trace, TRACE_FIELDS
    st = recording.state()
    n = len(st['t'])
    nan = np.full(n, np.nan)
    t_state = recording.series[STATE_TOPIC].t_ns
    cols = {'t': st['t'] - st['t'][0] if n else st['t'], 'f_d': st['f_d'], 'f': st['f'],
            'v_est': st['v'], 'u_cmd': st['u'], 'v_x_raw': st['v_x_raw'], 'v_x': st['v_x'],
            'V_RE': st['V_RE'], 'V_D': st['V_D'], 'limited': st['limited']}
    truth_cols = {'p_h': 'head_pressure', 'p_r': 'rod_pressure', 'position': 'position',
                  'velocity': 'velocity', 'hydraulic_force': 'hydraulic_force',
                  'contact_force': 'contact_force', 'in_contact': 'in_contact',
                  'at_relief': 'at_relief', 'u_applied': 'u_applied'}
    if recording.has(TRUTH_TOPIC):
        tr = recording.series[TRUTH_TOPIC]
        ti = {name: i for i, name in enumerate(TRUTH_FIELDS)}
        period = float(np.median(np.diff(st['t']))) if n > 1 else 0.01
        grid = n > 1 and period > 0 and np.allclose(st['t'] / period,
                                                    np.round(st['t'] / period), atol=1e-6)
        if grid:
            steps = {int(round(x / period)): i for i, x in enumerate(tr.values[:, ti['t']])}
            k = np.round(st['t'] / period).astype(int)
            idx = np.array([steps.get(int(x), -1) for x in k])
            nxt = np.array([steps.get(int(x) + 1, -1) for x in k])
        else:
            idx = _latest_before(tr.t_ns, t_state)
            nxt = idx
        for name, field in truth_cols.items():
            src = idx if name != 'u_applied' else nxt
            col = tr.values[np.maximum(src, 0), ti[field]].astype(float)
            col[src < 0] = np.nan
            cols[name] = col
    # The latest sample of each topic before every controller cycle (nan before the first).
    for topic, name, convert in (('/head_pressure', 'p_h', absolute_to_gauge),
                                 ('/rod_pressure', 'p_r', absolute_to_gauge),
                                 ('/joint_states', 'position', np.copy),
                                 ('/valve_command_delayed', 'u_applied', np.copy)):
        if name not in cols and recording.has(topic):
            s = recording.series[topic]
            i = _latest_before(s.t_ns, t_state)
            col = convert(s.values[np.maximum(i, 0), 0])
            col[i < 0] = np.nan
            cols[name] = col
    arrays = {}
    for name in TRACE_FIELDS:
        col = np.asarray(cols.get(name, nan), dtype=float)
        if name in ('in_contact', 'at_relief'):
            col = np.nan_to_num(col) != 0.0
        elif name == 'active':
            col = st['active'] == 1.0
        elif name == 'limited':
            col = np.nan_to_num(col).astype(np.int8)
        arrays[name] = col
    return Trace(**arrays)


def plot_trace(trace, path, title='', replayed=None):
    """
    Save the standard plots of a recorded run: force, command, position, stabilizer.

    ``replayed`` (a :class:`ReplayResult`) adds the recomputed command and proxy velocity.
    """
    from hydro_force_control.study.plotting import pyplot
    plt = pyplot()
    t = trace.t
    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    ax[0].plot(t, trace.f_d, 'k--', lw=1, label='target f_d')
    ax[0].plot(t, trace.f, lw=1, label='force f (pressures)')
    if np.isfinite(trace.contact_force).any():
        ax[0].plot(t, trace.contact_force, lw=0.8, alpha=0.7, label='contact force (truth)')
    ax[0].set_ylabel('force [N]')
    ax[1].plot(t, trace.u_cmd, lw=1, label='u recorded')
    if np.isfinite(trace.u_applied).any():
        ax[1].plot(t, trace.u_applied, lw=0.8, alpha=0.7, label='u applied (delayed)')
    if replayed is not None:
        ax[1].plot(t, replayed.u, lw=1, ls='--', label=f'u replayed ({replayed.mode})')
    ax[1].set_ylabel('valve command u')
    ax[2].plot(t, trace.position * 1e3, lw=1, label='position')
    ax[2].set_ylabel('position [mm]')
    ax[3].plot(t, trace.v_x * 1e3, lw=1, label='v_x recorded')
    if replayed is not None:
        ax[3].plot(t, replayed.v_x * 1e3, lw=1, ls='--', label='v_x replayed')
    limited = trace.limited != 0
    if limited.any():
        ax[3].plot(t[limited], trace.v_x[limited] * 1e3, 'r.', ms=2, label='stabilizer limited')
    ax[3].set_ylabel('proxy velocity [mm/s]')
    ax[3].set_xlabel('t [s]')
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(loc='best', fontsize=8)
    if title:
        ax[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
