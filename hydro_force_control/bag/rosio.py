"""
The rclpy side of ``bag record`` and ``bag play``: a recorder node and a player (no rosbag2).

:class:`BagRecorder` subscribes to the package's topics (``ros/interfaces.py``) with the QoS
their publishers offer and writes raw CDR to a rosbag2 mcap bag with ``bag.storage``, together
with the controller's parameters; :func:`play` republishes a bag with its timing, optionally
driving ``/clock``. rclpy is imported inside the functions, so the module imports without ROS.
"""

import math
import os
from pathlib import Path
import sys
import threading
import time

from hydro_force_control.bag import BagError, CommandError, storage
from hydro_force_control.ros import interfaces

RECORDER_NAME = 'bag_recorder'
PLAYER_NAME = 'bag_player'
# Subscription depth of the recorder: a burst of this many messages per topic is absorbed
# while the executor writes (the package's topics run at 100 Hz, lockstep at ~400 Hz).
RECORD_DEPTH = 1000
FLUSH_PERIOD = 1.0      # s of wall time between mcap chunk flushes (loss bound when killed)
DISCOVERY_PERIOD = 0.1  # s between topic discovery passes
PROGRESS_PERIOD = 5.0   # s of wall time between progress lines of record and play


def _stderr(line):
    print(line, file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- rclpy glue
def _qos_from_profile(q):
    """Return the rosbags Qos of an rclpy QoSProfile (as Jazzy stores offered profiles)."""
    return storage.make_qos(int(q.history), q.depth, int(q.reliability), int(q.durability),
                            q.deadline.nanoseconds, q.lifespan.nanoseconds, int(q.liveliness),
                            q.liveliness_lease_duration.nanoseconds,
                            q.avoid_ros_namespace_conventions)


def _subscription_qos(offered):
    """Return a QoSProfile that matches every offered profile (rosbag2's adaptive choice)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    reliable = all(q.reliability.name == 'RELIABLE' for q in offered)
    transient = bool(offered) and all(q.durability.name == 'TRANSIENT_LOCAL' for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=RECORD_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE)


def _publisher_qos(offered, topic=''):
    """
    Return the QoSProfile to replay ``topic`` with, from its recorded offered profiles.

    A package topic the interface table declares transient local (``target_force``) is
    replayed so even from a bag recorded with a volatile publisher: the controller's
    subscription asks for it, and a transient-local writer also reaches volatile readers.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    best_effort = any(q.reliability.name == 'BEST_EFFORT' for q in offered)
    transient = bool(offered) and all(q.durability.name == 'TRANSIENT_LOCAL' for q in offered)
    declared = next((t for t in interfaces.TOPICS if t.path == topic), None)
    if declared is not None and \
            interfaces.QOS[declared.qos].get('durability') == 'transient_local':
        transient = True
    # Endpoint info reports history "unknown" and depth 0; keep a queue for bursts.
    depth = max([q.depth for q in offered] + [10])
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE)


def _message_class(msgtype):
    try:
        return interfaces.message_class(msgtype)
    except (LookupError, ValueError) as e:
        raise BagError(str(e) if isinstance(e, LookupError) else
                       f'unknown message type {msgtype}') from None


def _hidden(topic):
    return any(part.startswith('_') for part in topic.split('/') if part)


def make_executor(context):
    """
    Return the recorder's executor: the EventsExecutor, or the SingleThreadedExecutor.

    The EventsExecutor runs callbacks in arrival order (what sim-time stamps rely on, see
    :class:`BagRecorder`) at about a quarter of the CPU per message. The environment variable
    ``HFC_EXECUTOR=single_threaded`` (the nodes' switch, ``ros.nodes.executors``) picks the
    other; the recorder has no subscription callback that takes the message info and no timer
    that is reset, which rclpy 7.1.6's EventsExecutor gets wrong.
    """
    from rclpy.executors import SingleThreadedExecutor
    if os.environ.get('HFC_EXECUTOR', '').strip().lower() == 'single_threaded':
        return SingleThreadedExecutor(context=context)
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=context)


class BagRecorder:
    """
    An rclpy node that records topics into a :class:`storage.BagWriter` as raw CDR bytes.

    Topics are subscribed once a publisher is discovered, with the type and RIHS01 hash the
    publishers announce and a QoS that matches all of them (reliable only if every publisher
    is); the publishers' QoS are stored as ``offered_qos_profiles``. Timestamps are the node
    clock at reception, or with ``use_sim_time`` the ``/clock`` time at reception: the
    recorder keeps its own ``/clock`` subscription (best effort, ``RECORD_DEPTH`` deep, made
    before any other), so that on an executor that runs callbacks in arrival order (the
    EventsExecutor, :func:`make_executor`) a message gets the time of the last ``/clock`` that
    arrived before it, however far the recorder lags (rclpy's own ``/clock`` subscription is 1
    deep: a lagging recorder would stamp queued messages with a later time). In lockstep that
    is the step that published the message. The controller's parameters are read once with
    the ``get_parameters`` service of ``params_node``.
    """

    def __init__(self, context, writer, topics=None, all_topics=False, use_sim_time=False,
                 params_node='/controller', name=RECORDER_NAME, log=None):
        from rclpy.clock import Clock, ClockType
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock as ClockMsg
        self.node = Node(name, context=context)
        self.use_sim_time = bool(use_sim_time)
        self._sim_ns = 0      # the /clock time (ns); 0 before the first, as rclpy's sim time
        if self.use_sim_time:
            self.node.create_subscription(
                ClockMsg, '/clock', self._on_clock,
                QoSProfile(depth=RECORD_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT))
        self.writer = writer
        self.log = log or _stderr
        self.topics = None if all_topics else list(topics or interfaces.PACKAGE_TOPICS)
        self.counts = {}
        self.subscriptions = {}
        self.skipped = set()
        self.params_node = params_node
        self.parameters = None
        self._params_future = None
        self._clock = self.node.get_clock()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        # Wall-clock timers: under sim time a standing /clock must not stop discovery or flushes.
        self.node.create_timer(DISCOVERY_PERIOD, self.discover, clock=steady)
        self.node.create_timer(FLUSH_PERIOD, self._flush, clock=steady)
        #: The write error that ended the recording (a full disk), raised by :func:`record`.
        self.write_error = None
        self.discover()

    def discover(self):
        """Subscribe to the wanted topics that have publishers now."""
        types = dict(self.node.get_topic_names_and_types())
        wanted = self.topics if self.topics is not None else [
            t for t in types if not _hidden(t)]
        for topic in wanted:
            if topic in self.subscriptions or topic in self.skipped or topic not in types:
                continue
            infos = self.node.get_publishers_info_by_topic(topic)
            infos = [i for i in infos if i.node_name != self.node.get_name()]
            if not infos:
                continue
            msgtype = types[topic][0]
            if not storage.known_type(msgtype):
                if self.topics is not None:
                    raise BagError(f'topic {topic} has unknown message type {msgtype}')
                self.log(f'bag record: skipping {topic}: unknown message type {msgtype}')
                self.skipped.add(topic)
                continue
            cls = _message_class(msgtype)
            hashes = {str(i.topic_type_hash) for i in infos} - {'INVALID'}
            rihs01 = sorted(hashes)[0] if hashes else None
            offered = [i.qos_profile for i in infos]
            self.writer.add_topic(topic, msgtype, [_qos_from_profile(q) for q in offered],
                                  rihs01)
            self.counts[topic] = 0
            profile = _subscription_qos(offered)
            self.subscriptions[topic] = self.node.create_subscription(
                cls, topic, lambda data, t=topic: self._on_message(t, data), profile, raw=True)
            self.log(f'bag record: subscribed to {topic} ({msgtype}, '
                     f'{profile.reliability.name.lower().replace("_", " ")}, '
                     f'{len(infos)} publisher{"s" if len(infos) != 1 else ""})')
        self._fetch_parameters()

    def missing(self):
        """Return the wanted topics not subscribed (no publisher seen), in order."""
        if self.topics is None:
            return []
        return [t for t in self.topics if t not in self.subscriptions and t not in self.skipped]

    def _on_clock(self, msg):
        self._sim_ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec

    def _flush(self):
        self._guarded(self.writer.flush)

    def _guarded(self, write, *args):
        # A write error (a full disk) must end the recording with one line, not be logged as
        # an executor callback exception: keep it for record() to raise after the loop.
        if self.write_error is not None:
            return
        try:
            write(*args)
        except OSError as e:
            self.write_error = e

    def _on_message(self, topic, data):
        stamp = self._sim_ns if self.use_sim_time else self._clock.now().nanoseconds
        self._guarded(self.writer.write, topic, stamp, data)
        self.counts[topic] += 1

    def _fetch_parameters(self):
        if self.parameters is not None or not self.params_node:
            return
        if self._params_future is None:
            names = {(ns.rstrip('/') + '/' + n) for n, ns in
                     self.node.get_node_names_and_namespaces()}
            if self.params_node not in names:
                return
            from rcl_interfaces.srv import GetParameters, ListParameters
            self._list = self.node.create_client(ListParameters,
                                                 self.params_node + '/list_parameters')
            self._get = self.node.create_client(GetParameters,
                                                self.params_node + '/get_parameters')
            if not (self._list.service_is_ready() and self._get.service_is_ready()):
                self._params_future = None
                return
            self._params_future = self._list.call_async(ListParameters.Request())
            self._params_stage = 'list'
            return
        if not self._params_future.done():
            return
        result = self._params_future.result()
        from rcl_interfaces.srv import GetParameters
        if self._params_stage == 'list':
            self._names = list(result.result.names)
            self._params_future = self._get.call_async(GetParameters.Request(names=self._names))
            self._params_stage = 'get'
            return
        from rclpy.parameter import parameter_value_to_python
        values = {n: parameter_value_to_python(v) for n, v in zip(self._names, result.values)}
        values = self._carry_target_scenario(values)
        self.parameters = values
        text = storage.params_file_text(values)
        self.writer.set_custom_data(storage.PARAMS_KEY, text)
        # Written now so that a killed recorder's bag keeps them (reindex restores them).
        (Path(self.writer.path) / storage.PARAMS_SIDECAR).write_text(text + '\n')

    def _carry_target_scenario(self, values):
        # The controller's target_scenario is often a temporary file (bringup writes one per
        # lockstep run and deletes it when the run ends): the bag carries a copy and its
        # parameters name the copy, so they start a controller (--params-file) and replay after
        # the original is gone. A relative path is the controller's, relative to a working
        # directory this process need not share: it is not guessed at.
        source = values.get('target_scenario')
        if not isinstance(source, str) or not source:
            return values
        copy = Path(self.writer.path) / storage.TARGET_SCENARIO_FILE
        why = '' if Path(source).is_absolute() else 'a relative path'
        if not why:
            try:
                copy.write_bytes(Path(source).read_bytes())
            except OSError as e:
                why = e.strerror or str(e)
        if why:
            self.log(f'bag record: warning: target_scenario {source!r} not copied into the bag '
                     f'({why}): the recorded parameters name it as it is')
            return values
        return {**values, 'target_scenario': str(copy.resolve())}

    def destroy(self):
        """Destroy the node (the writer is closed by the caller)."""
        self.node.destroy_node()


def record(output, topics=None, all_topics=False, duration=None, use_sim_time=False,
           params_node='/controller', args=None, log=None, progress_period=PROGRESS_PERIOD):
    """
    Record until SIGINT/SIGTERM or ``duration`` (s, wall); return ``{topic: count}``.

    ``log`` (a callable taking one line, default: stderr) is told what is recorded where, each
    topic as it is subscribed, the progress every ``progress_period`` s of wall time, and, at
    the end, the wanted topics that never had a publisher, with a warning when the bag is
    empty.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions
    log = log or _stderr
    storage.check_output_dir(output)
    stop = _StopSignals()
    context = Context()
    # The stop signals only set a flag that the loop reads: a KeyboardInterrupt raised inside
    # a callback would be logged by the EventsExecutor as a fatal callback error.
    rclpy.init(context=context, args=args, signal_handler_options=SignalHandlerOptions.NO)
    writer = None
    recorder = None
    try:
        writer = storage.BagWriter(output)
        executor = make_executor(context)
        wanted = ('every visible topic' if all_topics else
                  ', '.join(topics or interfaces.PACKAGE_TOPICS))
        log(f'bag record: recording into {output}: {wanted}'
            + (' (stamped with /clock)' if use_sim_time else '')
            + (f' for {duration:g} s' if duration is not None else ' until SIGINT/SIGTERM'))
        recorder = BagRecorder(context, writer, topics, all_topics, use_sim_time, params_node,
                               log=log)
        executor.add_node(recorder.node)
        start = time.monotonic()
        end = math.inf if duration is None else start + duration
        next_progress = start + progress_period
        try:
            while (time.monotonic() < end and context.ok() and not stop.requested
                   and recorder.write_error is None):
                executor.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))
                now = time.monotonic()
                if now >= next_progress:
                    next_progress = now + progress_period
                    log(_record_progress(recorder.counts, now - start))
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        if recorder.write_error is not None:
            raise recorder.write_error
        return dict(recorder.counts)
    finally:
        # Whatever ended the recording, the bag gets its summary and metadata.yaml.
        finish_recording(writer, recorder, output, log)
        rclpy.try_shutdown(context=context)
        stop.restore()


def finish_recording(writer, recorder, output, log=None):
    """
    Close ``writer`` (summary and ``metadata.yaml``) and destroy ``recorder``'s node.

    Then tells ``log`` (default: stderr) the wanted topics that never had a publisher or never
    sent a message, with a warning when the bag is empty. Either argument may be None.
    """
    if writer is not None:
        writer.close()
    if recorder is not None:
        _report_end(recorder, output, log or _stderr)
        recorder.destroy()


class _StopSignals:
    """SIGINT and SIGTERM set ``requested`` (main thread only) until :meth:`restore`."""

    def __init__(self):
        import signal
        self.requested = None
        self._saved = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._saved[sig] = signal.signal(sig, self._on_signal)

    def _on_signal(self, signum, frame):
        self.requested = signum

    def restore(self):
        """Put the previous handlers back."""
        import signal
        for sig, handler in self._saved.items():
            signal.signal(sig, handler)
        self._saved = {}


def _record_progress(counts, elapsed):
    total = sum(counts.values())
    return (f'bag record: {elapsed:.0f} s, {total} messages on {len(counts)} topics '
            f'({total / elapsed:.0f} msg/s)' if elapsed > 0 else 'bag record: starting')


def _report_end(recorder, output, log):
    total = sum(recorder.counts.values())
    missing = recorder.missing()
    if not total:
        log(f'bag record: warning: {output} is an empty bag: no message was received'
            + ('' if recorder.subscriptions else ' (no publisher of the topics was seen: is '
               'the graph running, on this ROS_DOMAIN_ID?)'))
    elif missing:
        log(f'bag record: no publisher seen on {", ".join(missing)}')
    silent = [t for t, n in recorder.counts.items() if n == 0]
    if total and silent:
        log(f'bag record: subscribed but no message received on {", ".join(silent)}')
    log(f'bag record: wrote {total} messages into {output}')


# --------------------------------------------------------------------------- play
def _parse_remaps(remaps):
    out = {}
    for r in remaps or ():
        src, sep, dst = r.partition(':=')
        if not sep or not src or not dst:
            raise CommandError(f'--remap {r!r}: expected from:=to')
        out[src] = dst
    return out


def play(path, rate=1.0, clock_hz=None, loop=False, topics=None, remaps=None, delay=0.0,
         args=None, wait_for_subscribers=0.0, log=None, progress_period=PROGRESS_PERIOD):
    """
    Publish a bag's messages with their recorded timing scaled by ``rate``; return counts.

    ``clock_hz`` also publishes ``/clock`` at that rate (wall) with the bag time (a recorded
    ``/clock`` is then not replayed). The messages are streamed from the file as they become
    due (one mcap chunk in memory at a time), so memory does not grow with the bag.
    ``wait_for_subscribers`` (s): first wait up to this long until every publisher (and
    ``/clock``) has a matched subscriber (Fast DDS may take seconds to discover a participant).
    ``log`` (a callable taking one line, default: stderr) gets a line when playing starts and
    one every ``progress_period`` s of wall time.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    if not (rate > 0 and math.isfinite(rate)):
        raise CommandError(f'--rate must be > 0, got {rate!r}')
    if clock_hz is not None and not (clock_hz > 0 and math.isfinite(clock_hz)):
        raise CommandError(f'--clock must be > 0 Hz, got {clock_hz!r}')
    log = log or _stderr
    remap = _parse_remaps(remaps)
    info = storage.bag_info(path)
    recorded = storage.topic_qos(path)
    if topics:
        missing = [t for t in topics if t not in recorded]
        if missing:
            raise BagError(f'bag {str(path)!r} has no topic {", ".join(missing)}')
    selected = {t: v for t, v in recorded.items() if not topics or t in topics}
    if clock_hz is not None:
        selected.pop('/clock', None)
    classes = {t: _message_class(m) for t, (m, _) in selected.items()}
    total = sum(info['topics'][t][1] for t in selected)
    context = Context()
    rclpy.init(context=context, args=args)
    node = Node(PLAYER_NAME, context=context)
    counts = dict.fromkeys(selected, 0)
    try:
        pubs = {t: node.create_publisher(classes[t], remap.get(t, t),
                                         _publisher_qos(selected[t][1], t)) for t in selected}
        clock_pub = None
        if clock_hz is not None:
            from rosgraph_msgs.msg import Clock
            clock_pub = node.create_publisher(Clock, '/clock', QoSProfile(depth=10))
        end = time.monotonic() + wait_for_subscribers
        waiting = list(pubs.values()) + ([clock_pub] if clock_pub is not None else [])
        while time.monotonic() < end and context.ok() and not all(
                p.get_subscription_count() > 0 for p in waiting):
            time.sleep(0.01)
        # Give late joiners the time to discover the publishers (ros2 bag play --delay).
        end = time.monotonic() + delay
        while time.monotonic() < end and context.ok():
            time.sleep(min(0.01, max(0.0, end - time.monotonic())))
        if not total:
            log(f'bag play: {path}: no messages on the selected topics')
            return counts
        duration = max(0, info['end_ns'] - info['start_ns']) * 1e-9
        clock = f', /clock at {clock_hz:g} Hz' if clock_hz else ''
        log(f'bag play: {path}: {total} messages on {len(selected)} topics, {duration:.1f} s '
            f'of bag time at rate {rate:g}{clock}')
        progress = _PlayProgress(log, total, progress_period)
        while True:
            messages = ((t, topic, data) for topic, _, t, data, _ in
                        storage.raw_messages(path, set(selected)))
            _play_once(messages, pubs, clock_pub, rate, clock_hz, counts, context, progress)
            if not loop or not context.ok():
                break
        return counts
    except (KeyboardInterrupt, ExternalShutdownException):
        return counts
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


class _PlayProgress:
    """One line every ``period`` s of wall time: messages played and the bag time reached."""

    def __init__(self, log, total, period):
        self.log = log
        self.total = total
        self.period = period
        self.played = 0
        self._next = time.monotonic() + period

    def tick(self, bag_seconds):
        """Count one published message at ``bag_seconds`` from the start; log when due."""
        self.played += 1
        now = time.monotonic()
        if now >= self._next:
            self._next = now + self.period
            self.log(f'bag play: {self.played} messages published, {bag_seconds:.1f} s into '
                     f'the bag ({100.0 * min(self.played, self.total) / self.total:.0f} %)')


def _play_once(messages, pubs, clock_pub, rate, clock_hz, counts, context, progress):
    from rosgraph_msgs.msg import Clock
    pending = next(messages, None)
    if pending is None:
        return
    t0 = pending[0]
    last_ns = t0
    wall0 = time.monotonic()
    clock_step_wall = 1.0 / clock_hz if clock_hz else math.inf
    clock_step_ns = clock_step_wall * rate * 1e9
    n_clock = 0
    clock_msg = Clock()
    while context.ok():
        msg_due = wall0 + (pending[0] - t0) / rate * 1e-9 if pending is not None else math.inf
        clock_due = wall0 + n_clock * clock_step_wall if clock_pub is not None else math.inf
        if pending is None and (clock_pub is None or t0 + n_clock * clock_step_ns > last_ns):
            return
        due = min(msg_due, clock_due)
        wait = due - time.monotonic()
        if wait > 0:
            time.sleep(min(wait, 0.05))
            continue
        if msg_due <= clock_due and (n_clock > 0 or clock_pub is None):
            # Messages first (after the first /clock, so that nothing is received at time 0):
            # at equal times the node sees the data before the clock tick.
            t, topic, data = pending
            pubs[topic].publish(data)
            counts[topic] += 1
            progress.tick((t - t0) * 1e-9)
            last_ns = t
            pending = next(messages, None)
        else:
            ns = int(t0 + round(n_clock * clock_step_ns))
            clock_msg.clock.sec, clock_msg.clock.nanosec = divmod(ns, 1_000_000_000)
            clock_pub.publish(clock_msg)
            n_clock += 1
