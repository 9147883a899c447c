"""
rosbag2 files of the package's topics, in parts that import only what they need.

``storage`` (writing, reading, validating, reindexing; rosbags), ``recording`` (decoding into
arrays and traces), ``replay`` (the recorded inputs through the control loop), ``plot``
(matplotlib) and ``rosio`` (the rclpy recorder and player behind ``bag record``/``bag play``).
Importing this package imports none of them: :class:`BagError` is here so that tools can catch
it without rosbags installed.
"""


class BagError(Exception):
    """A bag (or an output path) cannot be used; the message is one line naming the problem."""


class CommandError(Exception):
    """A ``bag`` command cannot run as asked (bad arguments, nothing to do); one line."""
