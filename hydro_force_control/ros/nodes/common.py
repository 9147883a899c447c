"""
Glue shared by the three nodes: main(), parameter declaration and validation, QoS, diagnostics.

Every node declares its rows of :mod:`hydro_force_control.ros.parameters` through
:class:`ParameterGlue`, which validates a whole candidate set (current values plus the change)
with the node's own builder, the same dataclass constructors the offline code uses, and hands
accepted changes to the node to apply at its next cycle boundary.
"""

import difflib
import gc
import math
import os
import sys
import threading

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from hydro_force_control.ros import interfaces
from hydro_force_control.ros.interfaces import QOS
from hydro_force_control.ros.nodes import signals
from hydro_force_control.ros.paramcheck import check_arguments, ParamsError
from hydro_force_control.ros.parameters import NODE_SPECS
from hydro_force_control.spec import is_finite_number
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription

_PARAM_TYPES = {float: ParameterType.PARAMETER_DOUBLE, int: ParameterType.PARAMETER_INTEGER,
                bool: ParameterType.PARAMETER_BOOL, str: ParameterType.PARAMETER_STRING}

_RCLError = _rclpy.RCLError
OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR


class ConfigError(Exception):
    """A node's configuration is invalid; main() prints it on one line and exits non-zero."""


def qos(kind):
    """Return the QoSProfile of a topic class of ``parameters.QOS``."""
    q = QOS[kind]
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=q['depth'],
        reliability=(ReliabilityPolicy.RELIABLE if q['reliability'] == 'reliable'
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if q.get('durability') == 'transient_local'
                    else DurabilityPolicy.VOLATILE))


def publisher(node, path, qos_kind=None):
    """Create ``node``'s publisher of the interface-table topic at ``path``."""
    t = interfaces.topic(path)
    return node.create_publisher(interfaces.message_class(t.msgtype), t.name,
                                 qos(qos_kind or t.qos))


def subscription(node, path, callback, qos_kind=None, depth=None):
    """Create ``node``'s subscription to the interface-table topic at ``path``."""
    t = interfaces.topic(path)
    profile = qos(qos_kind or t.sub_qos or t.qos)
    if depth is not None:
        profile.depth = depth
    return node.create_subscription(interfaces.message_class(t.msgtype), t.name, callback,
                                    profile)


def descriptor(spec):
    """Return the ParameterDescriptor of a ``ros.parameters.ParamSpec`` row."""
    unit = '' if spec.unit in ('', '1') else f' [{spec.unit}]'
    d = ParameterDescriptor(description=spec.description + unit, type=_PARAM_TYPES[spec.type],
                            read_only=spec.read_only)
    if spec.type is float and math.isnan(spec.default):
        pass    # "not set" (an algorithm option): no range can hold NaN; the builder checks it
    elif spec.type is float:
        # Open lower bounds cannot be expressed in a FloatingPointRange; the builder checks them.
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.min),
                                                     to_value=float(spec.max), step=0.0)]
        if spec.min_open:
            d.additional_constraints = f'> {spec.min:g}'
    elif spec.type is int:
        d.integer_range = [IntegerRange(from_value=int(max(spec.min, -2 ** 63)),
                                        to_value=int(min(spec.max, 2 ** 63 - 1)), step=1)]
    return d


class ParameterGlue:
    """
    Declare a node's parameter rows, validate changes atomically and queue accepted ones.

    ``build(values)`` takes ``{name: value}`` for every row and returns the node's configuration
    object, raising ``ValueError`` for invalid values; it runs at startup (raising
    :class:`ConfigError`) and for every runtime change (refusing it with the message). Accepted
    changes are kept in ``pending`` until the node calls :meth:`take_pending` at a cycle
    boundary.
    """

    def __init__(self, node, specs, build):
        self.node = node
        self.specs = {s.name: s for s in specs}
        self.values = {}
        for s in specs:
            try:
                p = node.declare_parameter(s.name, s.default, descriptor(s))
            except ParameterException as e:
                raise ConfigError(f'parameter {s.name}: {e}') from None
            self.values[s.name] = p.value
        for name, value in self.values.items():
            self._check_open(name, value)
        build = build if build is not None else dict
        self._build = build
        try:
            self.config = build(dict(self.values))
        except ValueError as e:
            raise ConfigError(f'invalid parameters: {e}') from None
        self.pending = None
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)
        refuse_unknown_names(node)

    def _check_open(self, name, value):
        s = self.specs[name]
        if s.type in (float, int) and s.min_open and not math.isnan(value) \
                and not value > s.min:
            raise ConfigError(f'parameter {name} must be > {s.min:g}, got {value!r}')

    def _on_set(self, params):
        # Validation only: the node's other declared parameters (use_sim_time, another glue's
        # rows) pass through; undeclared names never get here (refuse_unknown_names).
        candidate = dict(self.values)
        for p in params:
            if p.name not in self.specs:
                continue
            s = self.specs[p.name]
            value = p.value
            if s.type in (float, int) and isinstance(value, (int, float)) \
                    and not isinstance(value, bool):
                if not math.isfinite(value):
                    return SetParametersResult(successful=False,
                                               reason=f'{p.name} must be finite, got {value!r}')
                if s.min_open and not value > s.min:
                    return SetParametersResult(
                        successful=False, reason=f'{p.name} must be > {s.min:g}, got {value!r}')
            candidate[p.name] = value
        try:
            self._candidate_config = self._build(candidate)
        except (ValueError, TypeError) as e:
            return SetParametersResult(successful=False, reason=str(e))
        self._candidate_values = candidate
        return SetParametersResult(successful=True)

    def _post_set(self, params):
        if not any(p.name in self.specs for p in params):
            return
        self.values = self._candidate_values
        self.config = self._candidate_config
        self.pending = self.config

    def take_pending(self):
        """Return the configuration accepted since the last call, or None."""
        pending, self.pending = self.pending, None
        return pending


def refuse_unknown_names(node):
    """
    Make the node's set_parameters services refuse undeclared names with a reason naming them.

    rclpy answers a ``ros2 param set`` of an undeclared name with ``Invalid access to undeclared
    parameter(s): []`` (it formats an exhausted generator). The services' callbacks are wrapped
    once per node: a request naming undeclared parameters is refused with their names and the
    closest declared ones; declared names (also ROS's own, such as ``use_sim_time``) go to
    rclpy's callbacks unchanged.
    """
    if getattr(node, '_hfc_refuses_unknown_names', False):
        return
    node._hfc_refuses_unknown_names = True
    base = node.get_name() + '/'
    for srv in node.services:
        if srv.srv_name == base + 'set_parameters' and srv.srv_type is SetParameters:
            srv.callback = _guard_set_parameters(node, srv.callback)
        elif (srv.srv_name == base + 'set_parameters_atomically'
              and srv.srv_type is SetParametersAtomically):
            srv.callback = _guard_set_parameters_atomically(node, srv.callback)


def unknown_parameter_reason(node, name):
    """Return why ``name`` cannot be set on ``node``: not declared, and the closest names."""
    declared = node.list_parameters([], 0).names
    match = difflib.get_close_matches(name, declared, n=1)
    hint = f"; did you mean '{match[0]}'?" if match else ''
    return f"unknown parameter '{name}' of {node.get_fully_qualified_name()}{hint}"


def _guard_set_parameters(node, callback):
    def set_parameters(request, response):
        # One result per parameter, in order, as rclpy's own callback answers.
        for p in request.parameters:
            if node.has_parameter(p.name):
                one = SetParameters.Request(parameters=[p])
                response.results.extend(callback(one, SetParameters.Response()).results)
            else:
                response.results.append(SetParametersResult(
                    successful=False, reason=unknown_parameter_reason(node, p.name)))
        return response
    return set_parameters


def _guard_set_parameters_atomically(node, callback):
    def set_parameters_atomically(request, response):
        unknown = [p.name for p in request.parameters if not node.has_parameter(p.name)]
        if not unknown:
            return callback(request, response)
        response.result = SetParametersResult(
            successful=False, reason='; '.join(unknown_parameter_reason(node, n) for n in unknown))
        return response
    return set_parameters_atomically


def drop_event_handlers(node):
    """
    Take the node's QoS event handlers out of its executor's wait set; return how many.

    rclpy attaches two event handlers (incompatible QoS, incompatible type) to every publisher
    and subscription, and the executor rebuilds its wait set with all of them on every wake-up:
    on a 100 Hz node with a dozen endpoints that is about a third of the executor's time per
    message. :class:`QosWatch` replaces the one warning they give, once per second.
    """
    count = 0
    for entity in list(node.publishers) + list(node.subscriptions):
        handlers, entity.event_handlers = list(entity.event_handlers), []
        for h in handlers:
            node.remove_waitable(h)
            h.destroy()
            count += 1
    return count


class QosWatch:
    """
    Warn once per peer endpoint whose QoS cannot match one of the node's topics.

    A cheap periodic replacement for rclpy's per-endpoint incompatible-QoS event handlers
    (see :func:`drop_event_handlers`): :meth:`check` asks the ROS graph, so call it at the
    diagnostics rate, not per message. ``incompatible`` counts the endpoints found.
    """

    def __init__(self, node):
        self.node = node
        self._warned = set()
        self.incompatible = 0

    def check(self):
        """Compare every peer of the node's publishers and subscriptions; warn about new ones."""
        node = self.node
        pairs = [(s.topic_name, s.qos_profile, node.get_publishers_info_by_topic, 'publisher',
                  False) for s in node.subscriptions]
        pairs += [(p.topic_name, p.qos_profile, node.get_subscriptions_info_by_topic,
                   'subscription', True) for p in node.publishers]
        for topic, ours, peers, kind, we_publish in pairs:
            try:
                infos = peers(topic)
            except Exception:   # the graph can be unavailable during shutdown
                continue
            for info in infos:
                pub, sub = (ours, info.qos_profile) if we_publish else (info.qos_profile, ours)
                reason = _incompatibility(pub, sub)
                if not reason:
                    continue
                key = (topic, kind, info.node_namespace, info.node_name, tuple(info.endpoint_gid))
                if key in self._warned:
                    continue
                self._warned.add(key)
                self.incompatible += 1
                node.get_logger().warning(
                    f'{kind} of {info.node_namespace.rstrip("/")}/{info.node_name} on '
                    f"'{topic}' has incompatible QoS; no messages will pass: {reason}")


def _incompatibility(pub, sub):
    # The two request/offer mismatches that silently drop every message here (the graph reports
    # unset deadline/liveliness as durations, so rclpy's full check gives false alarms).
    if (pub.reliability == ReliabilityPolicy.BEST_EFFORT
            and sub.reliability == ReliabilityPolicy.RELIABLE):
        return 'best-effort publisher, reliable subscription'
    if (pub.durability == DurabilityPolicy.VOLATILE
            and sub.durability == DurabilityPolicy.TRANSIENT_LOCAL):
        return 'volatile publisher, transient-local subscription'
    return ''


def seconds(time):
    """Return an rclpy Time as float seconds."""
    return time.nanoseconds * 1e-9


def stamp_nanoseconds(stamp):
    """Return a builtin_interfaces/Time as integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def diagnostic_array(node, name, level, message, values):
    """Return a DiagnosticArray with one status; ``values`` is ``{key: value}``."""
    msg = DiagnosticArray()
    msg.header.stamp = node.get_clock().now().to_msg()
    status = DiagnosticStatus(level=level, name=name, message=message,
                              hardware_id=node.get_fully_qualified_name())
    status.values = [KeyValue(key=k, value=_text(v)) for k, v in values.items()]
    msg.status = [status]
    return msg


def _text(value):
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)


def finite(*values):
    """Return True when every value is a finite number (``spec.is_finite_number``)."""
    return is_finite_number(*values)


# Longest wait of the spin loop between two looks at the stop flag (s, steady clock): the
# latency of a stop when the node has no other work.
STOP_POLL_PERIOD = 0.05
#: Environment variable that picks the executor of a node process: ``events``
#: (``rclpy.experimental.EventsExecutor``), ``single_threaded`` or ``auto`` (the default, see
#: :func:`executor_kind`). For benchmarks and as a fallback; the nodes behave the same on both.
EXECUTOR_ENV = 'HFC_EXECUTOR'
EXECUTOR_KINDS = ('auto', 'events', 'single_threaded')


def executor_kind(lockstep):
    """
    Return the executor a node runs on: ``'events'`` or ``'single_threaded'``.

    ``auto`` (the default of :data:`EXECUTOR_ENV`): the EventsExecutor in lockstep, the
    SingleThreadedExecutor otherwise. The EventsExecutor costs about a quarter of the CPU per
    received message (it dispatches from C++ instead of rebuilding a wait set in Python each
    wake-up), which is what a lockstep run is bound by; but rclpy 7.1.6's implementation
    mis-schedules a ROS-time timer that is due while another timer is reset (it fires twice
    and skips its next period), and the real-time relay re-arms its release timer per
    command. In lockstep no node resets a timer (the relay's release timer is unused, see
    :func:`use_system_clock`).
    """
    kind = os.environ.get(EXECUTOR_ENV, 'auto').strip().lower() or 'auto'
    if kind not in EXECUTOR_KINDS:
        raise ConfigError(f'{EXECUTOR_ENV}={kind!r}: expected one of {", ".join(EXECUTOR_KINDS)}')
    if kind == 'auto':
        return 'events' if lockstep else 'single_threaded'
    return kind


def make_executor(kind, context=None):
    """Return a new executor of ``kind`` (:func:`executor_kind`) on ``context``."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def add_to_executor(executor, kind, node):
    """
    Add ``node`` to ``executor`` of ``kind``; return the number of callbacks adapted.

    rclpy 7.1.6's EventsExecutor fails (``SystemError: null argument to internal routine``) on
    the first message of a subscription whose callback takes the message info: on that
    executor such callbacks get an empty info mapping instead (``info.get(key)`` is None).
    The nodes use the info in real time only (reception timestamps, publication sequence
    numbers), where they run on the SingleThreadedExecutor.
    """
    adapted = 0
    if kind == 'events':
        for sub in node.subscriptions:
            if sub._callback_type is Subscription.CallbackType.WithMessageInfo:
                sub.callback = _without_info(sub.callback)
                adapted += 1
    executor.add_node(node)
    return adapted


def _without_info(callback):
    def message_only(msg):
        return callback(msg, {})
    return message_only


def spin_once(executor, timeout_sec):
    """
    Spin ``executor`` once, waiting at most ``timeout_sec`` (s) for work.

    Always with a timeout: ``EventsExecutor.spin()`` of rclpy 7.1.6 can hang at 100 % CPU and
    ignore SIGINT; a ``spin_once`` loop with a bounded wait returns to Python, where the stop
    flag is looked at.
    """
    executor.spin_once(timeout_sec=timeout_sec)


class StampClock:
    """
    Lockstep: the node's ROS time follows the plant's sensor stamps instead of ``/clock``.

    In lockstep the plant publishes ``/clock`` = t_k and then the sensors stamped t_k, and
    nothing happens in the graph between two steps but the step's own messages; so the stamp
    of the sensor set in hand is the simulated time, exactly (``/clock`` would only say the
    same thing once more). The node's ``/clock`` subscription is dropped (one reception less
    per step, and no race between the ``/clock`` and the sensor readers), and :meth:`advance`
    sets the time override of every clock of the node (timers on the node clock then run on
    simulated time as before). Before the first sensor message the time is 0, as under
    ``use_sim_time`` before the first ``/clock``.
    """

    def __init__(self, node):
        from rosgraph_msgs.msg import Clock as ClockMsg
        source = node._time_source    # rclpy keeps the node's TimeSource private
        source.ros_time_is_active = True    # lockstep implies simulated time
        _drop_clock_subscription(node)
        self._source = source
        self._msg = ClockMsg()
        self._last = None

    def advance(self, stamp):
        """Set the node's time to ``stamp`` (builtin_interfaces/Time) when it is a new one."""
        key = (stamp.sec, stamp.nanosec)
        if key != self._last:
            self._last = key
            self._msg.clock = stamp
            self._source.clock_callback(self._msg)


def use_system_clock(node):
    """
    Lockstep: run ``node`` on the system clock, without a ``/clock`` subscription.

    For a node whose lockstep behaviour does not depend on time (the relay forwards one command
    per command): its timers (diagnostics) then run on wall time and it receives one message
    less per step. Its ``use_sim_time`` parameter keeps the value it was given.
    """
    node._time_source.ros_time_is_active = False


def freeze_startup_objects():
    """
    Move every object alive now out of the garbage collector's sight; return how many.

    Called once a node is built: the modules, the node and its messages live as long as the
    process, and a full collection that scans them (60000 objects in a controller process)
    pauses the loop for 20-90 ms measured here, which the control period and the latency
    budget cannot absorb. Afterwards a full collection scans only what the run allocated
    (``gc.freeze``; collections of the young generations are unaffected).
    """
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def _drop_clock_subscription(node):
    source = node._time_source
    if source._clock_sub is not None:
        node.destroy_subscription(source._clock_sub)
        source._clock_sub = None


def run(node_class, args=None, name=None):
    """
    Run ``node_class()`` until SIGINT/SIGTERM; return an exit code.

    The executor is :func:`executor_kind`'s (the EventsExecutor in lockstep, where a node has
    a ``lockstep`` attribute set, else the SingleThreadedExecutor), spun once at a time with a
    bounded wait (:func:`spin_once`). 0 on a stop signal (at any moment, see :mod:`.signals`)
    or an external shutdown; 2 with a
    one-line message (no traceback) when the arguments, the params file or the parameters are
    invalid: every key of the node's params-file blocks and every ``-p`` override must be one of
    the node's parameters (``parameters.NODE_SPECS[name]``) with the declared type
    (:mod:`hydro_force_control.ros.paramcheck`), checked before ``rclpy.init``.

    This is a node process's main loop: called from the main thread it owns SIGINT and SIGTERM
    and leaves them ignored when it returns (the process is exiting, see
    :func:`.signals.ignore`).
    """
    main_thread = threading.current_thread() is threading.main_thread()
    if main_thread:
        signals.install()   # again: main() may be called without the entry points
        signals.hold()
    try:
        return _run(node_class, list(args) if args is not None else list(sys.argv),
                    name or node_class.__name__, name)
    finally:
        if main_thread:
            signals.ignore()


def _node_arguments(argv):
    # The arguments before --ros-args (the program name excluded): the node's own options.
    rest = list(argv[1:])
    return rest[:rest.index('--ros-args')] if '--ros-args' in rest else rest


def help_text(node_class, name):
    """Return the ``--help`` text of a node: what it does, how to run it, its parameters."""
    import inspect
    module = inspect.getmodule(node_class)
    about = (module.__doc__ or '').strip().split('\n\n')[0]
    lines = [f'usage: ros2 run hydro_force_control {name} [--ros-args --params-file FILE '
             '-p NAME:=VALUE -r FROM:=TO ...]', '', about, '',
             'publishes: ' + ', '.join(t.name for t in interfaces.topics_of(name, 'pub')),
             'subscribes: ' + ', '.join(t.name for t in interfaces.topics_of(name, 'sub')) or '-',
             '', 'parameters (name, type, default: description):']
    for spec in NODE_SPECS.get(name, lambda: [])():
        ro = ', read-only' if spec.read_only else ''
        unit = f' [{spec.unit}]' if spec.unit not in ('', '1') else ''
        lines.append(f'  {spec.name} ({spec.type.__name__}{ro}) = {spec.default!r}: '
                     f'{spec.description}{unit}')
    lines += ['', 'Topics, QoS and the fail-closed behaviour: docs/ros.md and docs/safety.md.']
    return '\n'.join(lines)


def _run(node_class, argv, exe, name):
    own = _node_arguments(argv)
    if any(a in ('-h', '--help') for a in own):
        print(help_text(node_class, name or exe))
        return 0
    if own:
        print(f'{exe}: error: unknown argument {own[0]!r} (node options go after --ros-args; '
              'see --help)', file=sys.stderr)
        return 2
    if name in NODE_SPECS:
        try:
            check_arguments(argv, name, NODE_SPECS[name]())
        except ParamsError as e:
            print(f'{exe}: error: {_one_line(e)}', file=sys.stderr)
            return 2
    if signals.requested():
        return 0
    try:
        # rclpy's signal handlers would raise KeyboardInterrupt anywhere (also in destroy_node)
        # or shut the context down under a running callback: signals.py handles both signals.
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as e:    # rcl parse errors (malformed/missing params file) are RCLError
        print(f'{exe}: error: invalid arguments or params file: {_one_line(e)}', file=sys.stderr)
        return 2
    node = None
    executor = None
    code = 0
    try:
        if not signals.requested():
            node = node_class()
            kind = executor_kind(getattr(node, 'lockstep', False))
            executor = make_executor(kind)
            add_to_executor(executor, kind, node)
            set_realtime_priority(_declared(node, 'realtime_priority', 0))
            freeze_startup_objects()
            # Wakes the executor so that the loop sees a stop request (the handler cannot
            # interrupt the wait); steady, so a stalled /clock does not stop it.
            node.create_timer(STOP_POLL_PERIOD, _no_op,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
            while signals.requested() is None and rclpy.ok():
                spin_once(executor, STOP_POLL_PERIOD)
    except ExternalShutdownException:
        pass
    except _RCLError:
        # An external shutdown of the context under a callback in flight that publishes.
        if rclpy.ok():
            raise
    except (ConfigError, ParameterException) as e:
        print(f'{exe}: error: {_one_line(e)}', file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            close_valve_on_stop(node)
        if executor is not None:
            # Out of the executor before it is destroyed: the EventsExecutor holds the node's
            # rcl handles in C++.
            executor.remove_node(node)
            executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def _no_op():
    pass


def _declared(node, name, default):
    return node.get_parameter(name).value if node.has_parameter(name) else default


def set_realtime_priority(priority):
    """
    Put every thread of this process under SCHED_FIFO at ``priority`` (0: leave them alone).

    Every thread, not only the calling one: the DDS receive and event threads already exist
    when the node's parameters are known, and threads made later inherit the policy of the one
    that makes them. What ``chrt -f PRIORITY`` does from outside. Raises :class:`ConfigError`
    (one line: the node refuses to start) when the system does not allow it, since a rig that
    asked for a real-time priority and runs without one would meet its timing only when the
    machine is idle.
    """
    if not priority:
        return
    param = os.sched_param(priority)
    try:
        for tid in sorted(int(t) for t in os.listdir('/proc/self/task')):
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, param)
            except ProcessLookupError:      # a thread that ended meanwhile
                pass
    except PermissionError:
        raise ConfigError(
            f'realtime_priority {priority}: SCHED_FIFO not permitted (needs CAP_SYS_NICE or an '
            "rtprio limit >= the priority, e.g. '@realtime - rtprio 99' in "
            '/etc/security/limits.conf; 0 runs without it)') from None


#: How long a stopping node waits for its last valve command (u = 0) to be acknowledged by
#: every reliable subscriber before it destroys the publisher [s].
STOP_ACK_TIMEOUT = 0.5


def close_valve_on_stop(node):
    """
    Let a node that commands the valve close it as it stops: call its ``stop_command()``.

    ``stop_command()`` publishes u = 0 and returns the publisher (or None when the node has
    nothing to close, e.g. in lockstep, where an extra command would be a step of its own);
    this then waits up to :data:`STOP_ACK_TIMEOUT` for the reliable subscribers to acknowledge
    it, so that the command is not lost with the destroyed writer. Only while the context is
    valid: after an external shutdown nothing can be published.
    """
    stop = getattr(node, 'stop_command', None)
    if stop is None or not node.context.ok():
        return
    try:
        pub = stop()
        if pub is not None:
            from rclpy.duration import Duration
            pub.wait_for_all_acked(Duration(nanoseconds=int(STOP_ACK_TIMEOUT * 1e9)))
    except Exception as e:      # the process is exiting: one line, never a traceback
        print(f'{node.get_name()}: could not publish u = 0 on stop: {_one_line(e)}',
              file=sys.stderr)


def _one_line(e):
    text = ' '.join(str(e).split())
    return text if text else type(e).__name__
