"""
QoS incompatibility warnings without rclpy's per-endpoint event handlers.

rclpy workaround (:func:`drop_event_handlers`): rclpy attaches QoS event handlers to every
publisher and subscription, and its executors wait on all of them at every wake-up;
:class:`QosWatch` gives their one warning from a periodic look at the graph instead. An
endpoint a node creates could opt out (``event_callbacks`` with
``use_default_callbacks=False``), but the ones rclpy creates for the node itself
(``/parameter_events``, ``/clock``) cannot. ``test/ros/test_rclpy_workarounds.py`` shows the
handlers on rclpy's own endpoints and fails once it no longer attaches them.
"""

from rclpy.qos import DurabilityPolicy, ReliabilityPolicy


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
