"""
``experiments first-contact``: the command line of the first-contact study.

``python -m hydro_force_control.tools.experiments first-contact --out DIR [--quick]
[--jobs N] [--config FILE] [--preset NAME]`` runs ``study.first_contact`` and writes
``DIR/report.md``, ``DIR/metrics.csv``, the plots and ``DIR/results.json``; it prints the goals
(met / missed). The committed report is ``--out docs/first_contact``. The numbers
docs/first-contact.md quotes are those of docs/results/first_contact.json, which only
``make docs`` (``tools.docs --study first_contact``) writes.
"""

import argparse
import os
from pathlib import Path
import sys
import time

from hydro_force_control.sim.plant import PRESETS
from hydro_force_control.study.first_contact import study
from hydro_force_control.study.first_contact_goals import goal_lines
from hydro_force_control.study.first_contact_runs import CONFIG_PATH
from hydro_force_control.text import one_of


def main(argv=None):
    """Run the study; return 0, or 2 with a one-line error on bad input."""
    parser = argparse.ArgumentParser(
        prog='experiments first-contact',
        description='First-impact peak, approach cost and online estimates (first-contact '
                    'guard, estimate_stiffness, estimate_deadtime) against eq. (36) and the '
                    'baselines.')
    parser.add_argument('--out', default='out/first_contact', help='output directory')
    parser.add_argument('--quick', action='store_true',
                        help="reduced set (the config's quick section), for tests")
    parser.add_argument('--jobs', type=int, default=min(2, os.cpu_count() or 1),
                        help='worker processes (default: up to 2)')
    parser.add_argument('--config', default=str(CONFIG_PATH), help='study file (YAML)')
    parser.add_argument('--preset', default=None, help='plant preset instead of the study '
                        f"file's ({one_of(PRESETS)})")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        print(f'first-contact: error: --jobs must be >= 1, got {args.jobs}', file=sys.stderr)
        return 2

    def progress(done, total, case, result):
        print(f'[first-contact {done}/{total}] {case.key}: {case.scenario.duration:.0f} s '
              f'simulated in {result.wall_time:.1f} s', file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    try:
        runs, _, values = study(args.out, quick=args.quick, jobs=args.jobs,
                                config_path=args.config, progress=progress, preset=args.preset)
    except (ValueError, OSError, KeyError, TypeError) as exc:
        print(f'first-contact: error: {" ".join(str(exc).split())}', file=sys.stderr)
        return 2
    print('\n'.join(goal_lines(values)))
    print(f'\nwrote {Path(args.out) / "report.md"} and results.json ({len(runs)} runs) in '
          f'{time.perf_counter() - t0:.1f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
