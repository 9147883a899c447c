"""
Force control of valve-manipulated hydraulic actuators (Yamamoto and Kikuuwe).

The offline API is importable from here, lazily and without ROS::

    from hydro_force_control import Scenario, simulate, evaluate
    trace = simulate(Scenario())

The control core sits at the top of the package (``spec``, ``hydraulics``, ``controller``,
``baselines``, ``algorithms``, ``analysis``, ``control_loop``, ``deadtime``, ``sensing``,
``supervisor``, ``target``); ``sim`` holds the simulated machine, ``study`` the experiments and
comparisons, ``bag`` the rosbag2 tools, ``ros`` the interface table, parameters and rclpy nodes,
``tools`` the command-line entry points. Only ``ros.nodes`` and the tools import rclpy.
"""

import importlib

__version__ = '0.1.0'

#: Public name -> the module that defines it (imported on first use: ``import
#: hydro_force_control`` stays cheap and pulls in neither numpy-heavy modules nor ROS).
_API = {
    'ActuatorParams': 'hydraulics', 'QuasiStaticModel': 'hydraulics',
    'ControllerParams': 'controller', 'ForceController': 'controller',
    'ControlLoop': 'control_loop', 'LoopSettings': 'control_loop',
    'ALGORITHMS': 'algorithms', 'make_controller': 'algorithms',
    'TargetProfile': 'target', 'DelayLine': 'deadtime',
    'PlantParams': 'sim.plant', 'HydraulicPlant': 'sim.plant',
    'Scenario': 'sim.scenario', 'Trace': 'sim.simulation', 'simulate': 'sim.simulation',
    'evaluate': 'study.metrics',
}

__all__ = sorted(_API) + ['__version__']


def __getattr__(name):
    """Import a public name of the offline API on first access (PEP 562)."""
    try:
        module = _API[name]
    except KeyError:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}') from None
    value = getattr(importlib.import_module(f'{__name__}.{module}'), name)
    globals()[name] = value
    return value


def __dir__():
    """List the public names (for tab completion)."""
    return __all__
