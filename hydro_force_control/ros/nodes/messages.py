"""Small message helpers of the nodes: diagnostics, time stamps, finite checks."""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from hydro_force_control.spec import is_finite_number


OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR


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
