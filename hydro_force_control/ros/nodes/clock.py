"""
Lockstep time of the nodes: the sensor stamps as the node's ROS time, or the system clock.

rclpy workaround: rclpy has no public way to drive a node's ROS time from anything but its
``/clock`` subscription, nor to drop that subscription; :class:`StampClock` and
:func:`use_system_clock` use the node's private ``TimeSource``. ``test/ros/
test_rclpy_workarounds.py`` checks the private attributes they rely on.
"""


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


def _drop_clock_subscription(node):
    source = node._time_source
    if source._clock_sub is not None:
        node.destroy_subscription(source._clock_sub)
        source._clock_sub = None
