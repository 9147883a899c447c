"""
Run every benchmark module ``bench/bench_*.py`` (``make bench``); each prints its figures.

Benchmarks measure and print; they do not assert, so a noisy machine cannot make them flake.
``python -m bench core plant`` runs only the named modules. Each module's heading carries the
load average when it starts (the machine may be shared), and the ROS and bag figures print it
per line with their floors (:mod:`bench.report`).
"""

import importlib
import os
from pathlib import Path
import sys


def main(argv=None):
    """Run each selected benchmark module (its main function)."""
    argv = sys.argv[1:] if argv is None else argv
    names = sorted(p.stem[len('bench_'):] for p in Path(__file__).parent.glob('bench_*.py'))
    selected = argv or names
    for name in selected:
        if name not in names:
            print(f'bench: unknown benchmark {name!r}; choose from {", ".join(names)}',
                  file=sys.stderr)
            return 2
    for name in selected:
        load = ' / '.join(f'{x:.2f}' for x in os.getloadavg())
        print(f'\n=== bench_{name} === (load average 1/5/15 min: {load}; '
              f'{os.cpu_count()} cores)', flush=True)
        importlib.import_module(f'bench.bench_{name}').main()
    return 0


if __name__ == '__main__':
    sys.exit(main())
