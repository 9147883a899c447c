"""
``experiments identify-goals``: the identification goals over random simulated plants.

``experiments identify-goals --plants 20 --seed 0 --jobs 2 --out DIR`` runs the study
:mod:`hydro_force_control.study.identify` (each plant: the identification run, ``identify``,
the truths and three closed loops), prints the summary line and the per-plant table, and
writes them to ``DIR/report.md`` with the named results as ``DIR/results.json``
(``study.results``). docs/identify.md quotes the committed
``docs/results/identify.json`` of the same command (``make docs`` writes it).
"""

import argparse
from pathlib import Path
import sys

from hydro_force_control.study import identify, results


def main(argv=None):
    """Run the goals over random plants; return 0, or 2 with a one-line error on bad input."""
    parser = argparse.ArgumentParser(
        prog='experiments identify-goals',
        description='The identification goals over random simulated plants (identify).')
    parser.add_argument('--plants', type=int, default=20, help='number of plants (default 20)')
    parser.add_argument('--seed', type=int, default=0, help='seed of the plants (default 0)')
    parser.add_argument('--jobs', type=int, default=1, help='worker processes (default 1)')
    parser.add_argument('--out', default='out/identify_goals',
                        help='output directory of report.md and results.json')
    args = parser.parse_args(argv)
    for name in ('plants', 'jobs'):
        if getattr(args, name) < 1:
            print(f'identify-goals: error: --{name} must be >= 1, got {getattr(args, name)}',
                  file=sys.stderr)
            return 2
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f'identify-goals: error: {exc}', file=sys.stderr)
        return 2
    run = identify.doc_run(args.jobs, plants=args.plants, seed=args.seed)
    data = results.write(out / 'results.json', 'identify', identify.summary(run))
    # The text is rendered from the written JSON, as make docs renders docs/identify.md.
    text = identify.goal_block({k: e['value'] for k, e in data['values'].items()})
    (out / 'report.md').write_text(f'# Identification goals over random plants\n\n{text}\n')
    print(text)
    print(f'\nwrote {out / "report.md"} and {out / "results.json"}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
