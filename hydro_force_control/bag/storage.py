"""
rosbag2 files (storage mcap, metadata version 9) as Jazzy writes them, without ROS imports.

Writing bags with ``rosbags`` the way ``ros2 bag record -s mcap`` does (message definitions,
RIHS01 type hashes from the installed type description files, the publishers' offered QoS),
reading and validating bags (one-line :class:`BagError` for every bad input), the recorded
controller parameters (a ROS params file in ``custom_data`` and a sidecar file), params files,
and rebuilding a killed recorder's bag (:func:`reindex`).

rosbags traps (``docs/bags.md``): ``Writer`` needs ``version=9`` and ``StoragePlugin.MCAP``
(the default is sqlite3), the typestore must be ``Stores.ROS2_JAZZY`` (``LATEST`` is Kilted),
and only raw subscription bytes are guaranteed byte-identical to rosbags' CDR.
"""

import functools
import json
import math
import os
from pathlib import Path
import shutil
import struct
import sys
import tempfile

from hydro_force_control.bag import BagError
from hydro_force_control.yamlio import parse_yaml
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import get_typestore, Stores
import yaml


# custom_data key of the controller's parameters (YAML of {name: value}) and the sidecar file
# the recorder writes as soon as it has them, so that a killed recorder's bag keeps them.
PARAMS_KEY = 'hydro_force_control.controller_parameters'
PARAMS_SIDECAR = 'controller_parameters.yaml'
# The copy of the controller's ``target_scenario`` file a bag carries (the recorded parameters
# name it): the original is often a temporary file (bringup's) gone when the run ends.
TARGET_SCENARIO_FILE = 'target_scenario.yaml'
ROS_DISTRO = 'jazzy'
# A duration of "infinity" as rmw reports it (and Jazzy writes it): 2^63 - 1 ns.
INFINITE_NS = 2 ** 63 - 1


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


def current_umask():
    """Return the process's umask (read by setting it and putting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def honour_umask(path, directory=False):
    """
    Give ``path`` the mode a plain ``open``/``mkdir`` would: 0666 or 0777 less the umask.

    ``tempfile`` creates 0600 files and 0700 directories (private on purpose), and rosbags
    creates the bag directory 0755 whatever the umask; an output renamed into place from
    them would keep that mode.
    """
    os.chmod(path, (0o777 if directory else 0o666) & ~current_umask())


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
        honour_umask(path, directory=True)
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


def params_file_text(values, node='controller'):
    """
    Return ``values`` as a ROS params file (``<node>: ros__parameters: {...}``).

    Unset values (NaN: an algorithm option left to its default) are left out, so the file
    loads as it is with ``--params-file`` and ``bag replay --params``. Floats keep their
    exact value (``repr``).
    """
    kept = {k: v for k, v in sorted(values.items())
            if not (isinstance(v, float) and math.isnan(v))}
    return yaml.safe_dump({node: {'ros__parameters': kept}}, sort_keys=False)


def recorded_parameters(path):
    """
    Return the controller parameters recorded with the bag (``{}`` if none).

    Reads the ROS params-file layout and, for bags of earlier versions, a flat mapping. A
    ``target_scenario`` that names the bag's own copy (:data:`TARGET_SCENARIO_FILE`) names it
    where the bag is now (a bag moved or copied since it was recorded).
    """
    text = custom_data(path).get(PARAMS_KEY)
    sidecar = Path(path) / PARAMS_SIDECAR
    if text is None and sidecar.is_file():
        text = sidecar.read_text()
    if not text:
        return {}
    try:
        values = parse_yaml(text)
    except yaml.YAMLError as e:
        raise BagError(f'recorded controller parameters of {str(path)!r} are not YAML: '
                       f'{" ".join(str(e).split())}') from None
    if not isinstance(values, dict):
        raise BagError(f'recorded controller parameters of {str(path)!r} are not a mapping')
    if len(values) == 1:
        (block,) = values.values()
        if isinstance(block, dict) and isinstance(block.get('ros__parameters'), dict):
            values = block['ros__parameters']
    values = dict(values)
    carried = Path(path) / TARGET_SCENARIO_FILE
    scenario = values.get('target_scenario')
    if isinstance(scenario, str) and Path(scenario).name == TARGET_SCENARIO_FILE \
            and carried.is_file():
        values['target_scenario'] = str(carried.resolve())
    return values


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
    custom = {PARAMS_KEY: params_file_text(params)} if params else None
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
            data = parse_yaml(Path(p).read_text())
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
