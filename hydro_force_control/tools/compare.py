"""
``experiments compare``: the paper's controller against the baselines (``study.compare``).

``experiments compare --out DIR [--quick] [--jobs N] [--controllers LABEL ...] [--config FILE]``
runs the comparison and writes ``DIR/report.md`` (tables, verdict, plots), the PNG plots,
``DIR/metrics.csv`` (one row per run) and ``DIR/results.json``, the named results
(``study.compare.summary``) that ``docs/results/compare.json`` holds for the defaults. The docs
are rewritten by ``make docs`` (``tools.docs``) only.
"""

import argparse
import os
from pathlib import Path
import sys
import time

from hydro_force_control.study import compare as study, results as study_results
from hydro_force_control.study.compare_report import write_plots, write_report


def compare(out_dir, quick=False, jobs=2, controllers=None, config_path=study.CONFIG_PATH,
            progress=None):
    """
    Run the comparison; write the report, plots, CSV and ``results.json`` into ``out_dir``.

    Return ``(results, note)``: the runs and, when ``results.json`` could not be written (the
    summary names every controller; ``controllers`` left some out), why.
    """
    config = study.load_config(config_path, quick=quick)
    cases = study.build_cases(config, controllers)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = study.run_cases(cases, jobs=jobs, progress=progress)
    plots = write_plots(out, results)
    write_report(out, config, results, time.perf_counter() - t0, plots)
    try:
        values = study.summary(results)
    except ValueError as exc:
        return results, str(exc)
    study_results.write(out / 'results.json', 'compare', values)
    return results, None


def main(argv=None):
    """Run ``experiments compare``; return 0, or 2 with a one-line error on bad input."""
    parser = argparse.ArgumentParser(
        prog='experiments compare',
        description='Compare the paper controller with the baselines (E3-E5, estimate sweeps).')
    parser.add_argument('--out', default='out/compare', help='output directory')
    parser.add_argument('--quick', action='store_true',
                        help="reduced set (the config's quick section), for tests")
    parser.add_argument('--jobs', type=int, default=min(2, os.cpu_count() or 1),
                        help='worker processes (default: up to 2)')
    parser.add_argument('--controllers', nargs='+', default=None,
                        help='controller labels to run (default: all of the config)')
    parser.add_argument('--config', default=str(study.CONFIG_PATH),
                        help='comparison file (YAML)')
    args = parser.parse_args(argv)
    if args.jobs < 1:
        print(f'compare: error: --jobs must be >= 1, got {args.jobs}', file=sys.stderr)
        return 2

    def progress(done, total, case, result):
        print(f'[compare {done}/{total}] {case.key}: {result.scenario.duration:.0f} s simulated '
              f'in {result.wall_time:.1f} s', file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    try:
        results, note = compare(args.out, quick=args.quick, jobs=args.jobs,
                                controllers=args.controllers, config_path=args.config,
                                progress=progress)
    except (ValueError, OSError) as exc:
        print(f'compare: error: {exc}', file=sys.stderr)
        return 2
    print('\n'.join(study.verdict(results)[1]))
    if note:
        print(f'compare: no results.json: {note}', file=sys.stderr)
    print(f'\nwrote {Path(args.out) / "report.md"} ({len(results)} runs) in '
          f'{time.perf_counter() - t0:.1f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
