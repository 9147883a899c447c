"""
Publishers and subscriptions of the interface table (:mod:`hydro_force_control.ros.interfaces`).

Each topic's message type, name and QoS class come from the table, so a node creates its
endpoints by path and the QoS of a topic is written in one place.
"""

from hydro_force_control.ros import interfaces
from hydro_force_control.ros.interfaces import QOS
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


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
