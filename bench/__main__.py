"""
Run every benchmark module ``bench/bench_*.py`` (``make bench``); each prints its figures.

Benchmarks measure and print; they do not assert, so a noisy machine cannot make them flake.
``python -m bench core plant`` runs only the named modules (``suite``, the test lanes'
wall time, runs only when named). Each module's heading carries the
load average when it starts (the machine may be shared), and every figure line its floor,
ratio, goal and load (:mod:`bench.report`). The figures of each module that ran replace its
section of ``bench/results.json`` (:mod:`bench.results`; the others are kept), from which
``make bench`` then regenerates the docs' benchmark tables (``hydro_force_control.tools.docs``).
"""

import importlib
import os
from pathlib import Path
import sys

from bench import report, results


#: Benchmarks a bare ``python -m bench`` skips (name them to run them): ``suite`` runs the
#: whole test suite several times.
ON_REQUEST = ('suite',)


def main(argv=None):
    """Run each selected benchmark module (its main function); record its figures."""
    argv = sys.argv[1:] if argv is None else argv
    names = sorted(p.stem[len('bench_'):] for p in Path(__file__).parent.glob('bench_*.py'))
    selected = argv or [n for n in names if n not in ON_REQUEST]
    for name in selected:
        if name not in names:
            print(f'bench: unknown benchmark {name!r}; choose from {", ".join(names)}',
                  file=sys.stderr)
            return 2
    for name in selected:
        load_start = os.getloadavg()
        load = ' / '.join(f'{x:.2f}' for x in load_start)
        print(f'\n=== bench_{name} === (load average 1/5/15 min: {load}; '
              f'{os.cpu_count()} cores)', flush=True)
        report.take_figures()
        importlib.import_module(f'bench.bench_{name}').main()
        figures = report.take_figures()
        results.update(name, results.section_record(figures, load_start, os.getloadavg()))
        print(f'(bench_{name}: {len(figures)} figures written to {results.PATH.name})',
              flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
