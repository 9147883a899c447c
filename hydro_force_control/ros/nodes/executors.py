"""
The executor a node runs on, and how a node is put on it.

rclpy workarounds, each reproduced on the installed rclpy by
``test/ros/test_rclpy_workarounds.py`` (which fails once rclpy no longer shows the behaviour):

- :func:`executor_kind`: the EventsExecutor mis-schedules a ROS-time timer while another
  timer is reset, so only lockstep (where no timer is reset) runs on it.
- :func:`add_to_executor`: the EventsExecutor fails on a subscription whose callback takes
  the message info.
- :func:`spin_once`: ``EventsExecutor.spin()`` can ignore a shutdown; nodes spin once at a
  time with a bounded wait.
"""

import os

from hydro_force_control.ros.nodes.errors import ConfigError
from rclpy.executors import SingleThreadedExecutor
from rclpy.subscription import Subscription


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
    :func:`.clock.use_system_clock`).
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
