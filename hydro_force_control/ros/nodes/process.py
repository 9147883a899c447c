"""
A node process's main loop (:func:`run`): arguments, executor, signals, priority and stop.

:func:`run` checks the arguments before ``rclpy.init``, builds the node, puts it on its
executor (:mod:`.executors`), raises the process's real-time priority when asked
(:func:`set_realtime_priority`), takes the start-up objects out of the garbage collector's
sight (:func:`freeze_startup_objects`), spins until a stop signal (:mod:`.signals`), and
closes the valve on the way out (:func:`close_valve_on_stop`).

rclpy workaround: a publish after an external shutdown of the context (a callback in flight
when a launch or a signal shuts rclpy down) raises ``RCLError``, not
``ExternalShutdownException``; :func:`run` treats it as the shutdown it is.
``test/ros/test_rclpy_workarounds.py`` reproduces it and fails once rclpy raises the latter.
"""

import gc
import os
import sys
import threading

from hydro_force_control.ros import interfaces
from hydro_force_control.ros.nodes import signals
from hydro_force_control.ros.nodes.errors import ConfigError
from hydro_force_control.ros.nodes.executors import (add_to_executor, executor_kind,
                                                     make_executor, spin_once)
from hydro_force_control.ros.paramcheck import check_arguments, ParamsError
from hydro_force_control.ros.parameters import NODE_SPECS
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.signals import SignalHandlerOptions


_RCLError = _rclpy.RCLError

# Longest wait of the spin loop between two looks at the stop flag (s, steady clock): the
# latency of a stop when the node has no other work.
STOP_POLL_PERIOD = 0.05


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
