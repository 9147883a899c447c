"""
rclpy nodes: thin adapters over the core.

When the process is ``python -m`` one of the node modules, the stop-signal handlers are
installed here, before the node module's imports (rclpy, numpy: the first ~0.2 s of a node),
so that SIGINT or SIGTERM during them ends the node with exit 0 (see :mod:`.signals`).
"""

from hydro_force_control.ros.nodes import signals as _signals

if _signals.launched_as_node():
    _signals.install()
