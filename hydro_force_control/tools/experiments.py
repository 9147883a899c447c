"""
``experiments``: the paper's experiments E0-E5 in simulation, and the other studies' commands.

``python -m hydro_force_control.tools.experiments all --out DIR`` (console script
``experiments``) writes one plot per experiment, the metrics tables, ``report.md``, the study's
named results ``results.json`` (``study.experiments.summary``) and (when every experiment
ran) ``scorecard.md``, the paper's claims with what was measured. ``experiments NAME ...``
runs the study command of :data:`SUBCOMMANDS` (each its own module in ``tools/``, with its
own ``--help``).
"""

import argparse
import os
from pathlib import Path
import sys
import time

from hydro_force_control.sim.plant import PRESETS
from hydro_force_control.study import results
from hydro_force_control.study.experiment_plots import plot_experiment
from hydro_force_control.study.experiments import (collect, EXPERIMENT_IDS, load_experiments,
                                                   metrics_table, run_experiment,
                                                   STUDY_OF_PRESET, summary, write_report)
from hydro_force_control.study.scorecard import write_scorecard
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
        experiments = load_experiments(ids, args.preset)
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
        runs = run_experiment(experiment, jobs=args.jobs, progress=progress)
        plot_experiment(experiment, runs, out / f'{experiment.id}.png')
        if args.csv:
            for r in runs:
                safe = ''.join(ch if ch.isalnum() else '_' for ch in r.label)
                r.trace.to_csv(out / f'{experiment.id}_{safe}.csv')
        print(f'\n## {experiment.id}: {experiment.title}\n')
        print(metrics_table(experiment, runs))
        done.append((experiment, runs))
    wall = time.perf_counter() - t0
    result = collect(done, args.preset, wall)
    write_report(out, done, wall, preset=result.preset, scorecard=result.complete)
    wrote = f'{out / "report.md"} and {len(done)} plots'
    # The claims compare experiments with each other, and the study is all of them: the
    # scorecard and the named results need every experiment.
    if result.complete:
        path = write_scorecard(out, result.claims, preset=result.preset)
        held = sum(c.holds for c in result.claims)
        print(f'\nscorecard: {held} of {len(result.claims)} claims hold')
        wrote += f', {path}'
        study = STUDY_OF_PRESET.get(result.preset)
        if study is not None:
            results.write(out / 'results.json', study, summary(result))
            wrote += f' and {out / "results.json"}'
    print(f'\nwrote {wrote} in {wall:.1f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
