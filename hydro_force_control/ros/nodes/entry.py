"""
Console-script entry points of the nodes (``ros2 run hydro_force_control <node>``).

Each installs the stop-signal handlers (:mod:`.signals`) before it imports its node module, so
that a SIGINT or SIGTERM during the imports ends the node with exit 0, then runs its ``main()``.
"""

from importlib import import_module

from hydro_force_control.ros.nodes import signals


def _main(module):
    signals.install()
    return import_module(f'hydro_force_control.ros.nodes.{module}').main()


def controller():
    """Run the controller node; return its exit code."""
    return _main('controller_node')


def plant():
    """Run the plant node; return its exit code."""
    return _main('plant_node')


def deadtime_relay():
    """Run the deadtime relay node; return its exit code."""
    return _main('deadtime_relay_node')
