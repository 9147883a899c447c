"""ament_python build script for hydro_force_control."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'hydro_force_control'

# One console script per executable; `ros2 run hydro_force_control <name>` finds them in
# lib/hydro_force_control (see setup.cfg). The nodes start through ros.nodes.entry, which
# installs the stop-signal handlers before the node module's (slow) imports.
CONSOLE_SCRIPTS = [
    'controller = hydro_force_control.ros.nodes.entry:controller',
    'plant = hydro_force_control.ros.nodes.entry:plant',
    'deadtime_relay = hydro_force_control.ros.nodes.entry:deadtime_relay',
    'bringup = hydro_force_control.tools.bringup:main',
    'bag = hydro_force_control.tools.bag:main',
    'tune = hydro_force_control.tools.tune:main',
    'identify = hydro_force_control.tools.identify:main',
    'experiments = hydro_force_control.tools.experiments:main',
    'version = hydro_force_control.tools.version:main',
]

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'bench']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml')),
        ('share/' + PACKAGE + '/config/scenarios', glob('config/scenarios/*.yaml')),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='hydro_force_control maintainers',
    maintainer_email='maintainers@hydro-force-control.invalid',
    description='Proxy-based force control of valve-manipulated hydraulic actuators (ROS 2).',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={'console_scripts': CONSOLE_SCRIPTS},
)
