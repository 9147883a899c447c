"""Print the package version (proves the ``ros2 run`` executable layout)."""

from hydro_force_control import __version__


def main(argv=None):
    """Print ``hydro_force_control <version>`` (``--help``: what the command does)."""
    import argparse
    argparse.ArgumentParser(prog='version', description=__doc__).parse_args(argv)
    print(f'hydro_force_control {__version__}')


if __name__ == '__main__':
    main()
