"""Print the package version (proves the ``ros2 run`` executable layout)."""

from hydro_force_control import __version__


def main():
    """Print ``hydro_force_control <version>``."""
    print(f'hydro_force_control {__version__}')


if __name__ == '__main__':
    main()
