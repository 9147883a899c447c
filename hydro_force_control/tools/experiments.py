"""
``experiments``: the paper's experiments E0-E5 in simulation, and the other studies' commands.

``python -m hydro_force_control.tools.experiments all --out DIR`` (console script
``experiments``) writes one plot per experiment, the metrics tables, ``report.md``, the study's
named results ``results.json`` and (when every experiment ran) ``scorecard.md``, the paper's
claims with what was measured. ``experiments NAME ...`` runs the study command of
:data:`SUBCOMMANDS` (each its own module in ``tools/``, with its own ``--help``).
"""

import argparse
import os
from pathlib import Path
import sys
import time

from hydro_force_control.sim.plant import PRESETS
from hydro_force_control.study.experiments import (EXPERIMENT_IDS, experiment_path,
                                                   load_experiment, metrics_table, plot_experiment,
                                                   run_experiment, with_plant_preset, write_report)
from hydro_force_control.study.scorecard import score, summary, write_scorecard
from hydro_force_control.text import one_of

#: ``experiments NAME ...`` -> the tools module whose ``main(argv)`` runs that study's command.
SUBCOMMANDS = {
    'compare': 'hydro_force_control.tools.compare',
    'first-contact': 'hydro_force_control.tools.first_contact',
    'calibrate': 'hydro_force_control.tools.calibrate',
    'identify-goals': 'hydro_force_control.tools.identify_goals',
}


def main(argv=None):
    """Run the selected experiments; return 0, or 2 with a one-line error on bad input."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] and argv[0] in SUBCOMMANDS:
        import importlib
        return importlib.import_module(SUBCOMMANDS[argv[0]]).main(argv[1:])
    parser = argparse.ArgumentParser(
        prog='experiments', description='Run the paper experiments E0-E5 in simulation (or '
        + ', '.join(f'"experiments {name} -h"' for name in SUBCOMMANDS) + ').')
    parser.add_argument('ids', nargs='*', default=['all'],
                        help='experiment ids (E0 .. E5) or "all" (default)')
    parser.add_argument('--out', default='out/experiments', help='output directory')
    parser.add_argument('--jobs', type=int, default=min(2, os.cpu_count() or 1),
                        help='worker processes (default: up to 2)')
    parser.add_argument('--csv', action='store_true', help='also write one CSV trace per run')
    parser.add_argument('--preset', default=None,
                        help='run every experiment on this plant preset instead of the one in '
                             f'the files ({one_of(PRESETS)}); the environment of each run is '
                             'kept')
    args = parser.parse_args(argv)
    ids = list(EXPERIMENT_IDS) if 'all' in args.ids else args.ids
    try:
        unknown = [i for i in ids if i not in EXPERIMENT_IDS]
        if unknown:
            raise ValueError(f'unknown experiment {unknown[0]!r}; choose from '
                             f"{', '.join(EXPERIMENT_IDS)} or all")
        if args.jobs < 1:
            raise ValueError(f'--jobs must be >= 1, got {args.jobs}')
        experiments = [load_experiment(experiment_path(i)) for i in ids]
        if args.preset is not None:
            experiments = [with_plant_preset(e, args.preset) for e in experiments]
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
    except (ValueError, OSError) as exc:
        print(f'experiments: error: {exc}', file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    done = []
    for experiment in experiments:
        def progress(i, n, result, exp=experiment):
            print(f'[{exp.id} {i}/{n}] {result.label}: {result.scenario.duration:.0f} s '
                  f'simulated in {result.wall_time:.1f} s', file=sys.stderr, flush=True)
        results = run_experiment(experiment, jobs=args.jobs, progress=progress)
        plot_experiment(experiment, results, out / f'{experiment.id}.png')
        if args.csv:
            for r in results:
                safe = ''.join(ch if ch.isalnum() else '_' for ch in r.label)
                r.trace.to_csv(out / f'{experiment.id}_{safe}.csv')
        print(f'\n## {experiment.id}: {experiment.title}\n')
        print(metrics_table(experiment, results))
        done.append((experiment, results))
    wall = time.perf_counter() - t0
    preset = args.preset or 'paper_lab'
    # The claims compare experiments with each other: a scorecard needs every one of them.
    ran = {e.id: results for e, results in done}
    claims = score(ran) if set(ran) == set(EXPERIMENT_IDS) else []
    write_report(out, done, wall, preset=preset, scorecard=bool(claims))
    wrote = f'{out / "report.md"} and {len(done)} plots'
    if claims:
        path = write_scorecard(out, claims, preset=preset)
        held, total, _ = summary(claims)
        print(f'\nscorecard: {held} of {total} claims hold')
        wrote += f' and {path}'
    print(f'\nwrote {wrote} in {wall:.1f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
