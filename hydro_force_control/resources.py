"""
Where the package's data files are: the source tree's ``config/``, else the installed share.

Running from a checkout (or a ``colcon build --symlink-install``) the files sit next to the
code; after a plain ``colcon build`` the Python package is in ``lib/python3.x/site-packages``
and the files in ``share/hydro_force_control``, found through the ament index. No ROS import.
"""

from pathlib import Path

PACKAGE = 'hydro_force_control'


def source_config_dir():
    """Return ``config/`` of the source tree (it may not exist in an installed package)."""
    return Path(__file__).resolve().parents[1] / 'config'


def config_dir():
    """Return the source tree's ``config/`` if it exists, else the installed share's."""
    source = source_config_dir()
    if source.is_dir():
        return source
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory(PACKAGE)) / 'config'
    except (ImportError, LookupError, KeyError, ValueError):
        return source


def scenario_dir():
    """Return the directory of the experiment and scenario files (``config/scenarios``)."""
    return config_dir() / 'scenarios'
