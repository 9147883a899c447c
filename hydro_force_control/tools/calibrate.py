"""
``experiments calibrate``: run or continue the plant calibration search, or sweep one parameter.

``python -m hydro_force_control.tools.experiments calibrate --minutes 30 --out DIR`` searches
(``study.calibrate_search``) and writes ``DIR/search.jsonl`` (the log it resumes from),
``DIR/calibration.md`` and ``DIR/results.json`` (the named results, ``study.calibrate``);
``--sweep NAME=V1,V2,...`` scores the base preset along one plant field instead and writes
``DIR/sweep-NAME.md``, ``DIR/sweep-NAME.jsonl`` and ``DIR/sweep-NAME-results.json``.
"""

import argparse
from dataclasses import replace
from pathlib import Path
import sys
import time

from hydro_force_control.sim.plant import PRESETS
from hydro_force_control.study import calibrate, results
from hydro_force_control.study.calibrate_report import (best_records, fmt_value, write_report,
                                                        write_sweep, write_sweep_log)
from hydro_force_control.study.calibrate_search import (parse_assignment, QUICK, read_log,
                                                        search, Settings, sweep)


def _write_results(path, summarize):
    """Write ``summarize()`` to ``path``; on a ``ValueError`` say why in one line, False."""
    try:
        results.write(path, 'calibration', summarize())
    except ValueError as exc:
        print(f'experiments calibrate: error: {path}: {exc} (the logs and reports are written)',
              file=sys.stderr)
        return False
    return True


def main(argv=None):
    """``experiments calibrate``: run or continue a search; return 0, or 2 on bad input."""
    parser = argparse.ArgumentParser(
        prog='experiments calibrate',
        description="Search the plant's uncertain parameters against the paper's claims.")
    parser.add_argument('--out', default='out/calibration', help='output directory')
    parser.add_argument('--log', default=None,
                        help='JSON-lines log to write and resume from (default OUT/search.jsonl)')
    parser.add_argument('--minutes', type=float, default=30.0,
                        help='wall-time budget of this run (default 30)')
    parser.add_argument('--candidates', type=int, default=None,
                        help='stop when the log holds this many candidates')
    parser.add_argument('--jobs', type=int, default=2, help='worker processes (default 2)')
    parser.add_argument('--seed', type=int, default=1, help='seed of the search (default 1)')
    parser.add_argument('--base', default='paper_lab',
                        help=f"preset the candidates start from ({', '.join(PRESETS)})")
    parser.add_argument('--quick', action='store_true',
                        help='two dimensions, E0 and E1 only, four candidates (seconds)')
    parser.add_argument('--sweep', default=None, metavar='NAME=V1,V2,...',
                        help='instead of searching, score the base at each value of one plant '
                             'field (or environment.field); writes OUT/sweep-NAME.md')
    parser.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                        help='with --sweep: hold another field at VALUE (repeatable)')
    args = parser.parse_args(argv)
    try:
        if args.jobs < 1:
            raise ValueError(f'--jobs must be >= 1, got {args.jobs}')
        if not args.minutes > 0.0:
            raise ValueError(f'--minutes must be > 0, got {args.minutes}')
        if args.base not in PRESETS:
            raise ValueError(f'--base must be one of {tuple(PRESETS)}, got {args.base!r}')
        settings = replace(QUICK if args.quick else Settings(), base=args.base, seed=args.seed)
        if args.sweep is not None:
            name, values = parse_assignment(args.sweep, settings)
            fixed = {}
            for text in args.set:
                key, numbers = parse_assignment(text, settings)
                if len(numbers) != 1:
                    raise ValueError(f'--set takes one value, got {text!r}')
                fixed[key] = numbers[0]
        elif args.set:
            raise ValueError('--set needs --sweep')
        max_candidates = args.candidates if args.candidates is not None else (
            4 if args.quick else None)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        log = Path(args.log) if args.log else out / 'search.jsonl'
        if args.sweep is None:
            read_log(log, settings)
    except (ValueError, OSError) as exc:
        print(f'experiments calibrate: error: {exc}', file=sys.stderr)
        return 2
    if args.sweep is not None:
        def sweep_progress(record):
            fails = ', '.join(i for i, v in record['claims'].items() if not v[0]) or '-'
            print(f"[{name} = {fmt_value(record['value'])}] {record['held']}/{record['total']} "
                  f"held in {record['wall_time']:.1f} s; fails {fails}", file=sys.stderr,
                  flush=True)
        records = sweep(settings, name, values, fixed, jobs=args.jobs, progress=sweep_progress)
        path = out / f"sweep-{name.replace('.', '-')}.md"
        write_sweep(path, settings, name, records, fixed)
        write_sweep_log(path.with_suffix('.jsonl'), records)
        # The sweep's named results beside its report (the docs quote the committed ones).
        named = path.with_name(f'{path.stem}-results.json')
        if not _write_results(named, lambda: calibrate.sweep_summary(records)):
            return 1
        print(f'wrote {path} and {named}')
        return 0

    def progress(record, best, elapsed):
        fails = ', '.join(i for i, v in record['claims'].items() if not v[0]) or '-'
        print(f"[gen {record['generation']} #{record['index']}] {record['held']}/"
              f"{record['total']} held{'' if record['complete'] else ' (stopped early)'} in "
              f"{record['wall_time']:.1f} s; fails {fails}; best {best['held']}/"
              f"{best['total']}; {elapsed / 60.0:.1f}/{args.minutes:g} min",
              file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    records = search(settings, log, minutes=args.minutes, max_candidates=max_candidates,
                     jobs=args.jobs, progress=progress)
    wall = time.perf_counter() - t0
    report = out / 'calibration.md'
    write_report(report, settings, records, wall)
    wrote = f'{report}'
    if any(r['complete'] for r in records):
        # The search's named results beside its report (this run's wall time).
        if not _write_results(out / 'results.json',
                              lambda: calibrate.search_summary(settings, records, wall)):
            return 1
        wrote += f" and {out / 'results.json'}"
    best = best_records(records, 1)
    summary = (f"best {best[0]['held']}/{best[0]['total']} claims" if best
               else 'no complete candidate yet')
    print(f'{len(records)} candidates in {log}; {summary}; wrote {wrote}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
