"""
The calibration search's reports and readers.

``calibration.md`` from a search log, and ``sweep-NAME.md`` / ``sweep-NAME.jsonl`` from a
sweep's records (:mod:`.calibrate_search`).

:func:`best_records` and :func:`tradeoffs` rank a log's records; :func:`read_sweep` reads a
sweep's JSON lines back (``read_log`` of :mod:`.calibrate_search` reads a search's).
"""

import json
from pathlib import Path

from hydro_force_control.study.calibrate_search import base_values, json_lines, rank_key
from hydro_force_control.study.scorecard import CLAIMS
from hydro_force_control.text import markdown_table


# ---------------------------------------------------------------- the search
def fmt_value(v):
    """Return a parameter value as the reports show it (three significant digits)."""
    return f'{v:.3g}'


def best_records(records, n=5):
    """Return the ``n`` best complete records (claims held, then margins)."""
    return sorted((r for r in records if r['complete']), key=rank_key, reverse=True)[:n]


def tradeoffs(records):
    """
    Return, for each claim the best candidate fails, the best candidate that holds it.

    Rows ``(claim, share of complete candidates holding it, held by that candidate,
    claims it gives up that the best holds)``; the last column is the trade-off.
    """
    complete = [r for r in records if r['complete']]
    if not complete:
        return []
    best = max(complete, key=rank_key)
    rows = []
    for c in CLAIMS:
        if c.id not in best['claims'] or best['claims'][c.id][0]:
            continue
        holding = [r for r in complete if r['claims'].get(c.id, [False])[0]]
        share = len(holding) / len(complete)
        if not holding:
            rows.append((c.id, share, None, ()))
            continue
        other = max(holding, key=rank_key)
        lost = tuple(i for i, v in best['claims'].items()
                     if v[0] and not other['claims'].get(i, [False])[0])
        rows.append((c.id, share, other, lost))
    return rows


def write_report(path, settings, records, wall_time=None):
    """Write the calibration report (markdown) to ``path``."""
    complete = [r for r in records if r['complete']]
    cpu = sum(r['wall_time'] for r in records)
    lines = ['# Plant calibration search', '',
             f'Base preset `{settings.base}`; {len(records)} candidates evaluated '
             f'({len(complete)} on every experiment, {len(records) - len(complete)} stopped '
             f'early), {cpu / 60.0:.1f} min of worker time'
             + (f', {wall_time / 60.0:.1f} min of wall time in this run' if wall_time else '')
             + '.', '',
             "The controller keeps the paper's model in every candidate; only the plant "
             "changes. Ranking: claims held, then the sum of the claims' margins.", '',
             '## The space', '',
             markdown_table(('parameter', 'range', 'scale', 'why this range'),
                            [(d.name, f'{d.lo:g} .. {d.hi:g}', 'log' if d.log else 'linear',
                              d.reason) for d in settings.space]), '']
    best = best_records(records)
    if best:
        names = [d.name for d in settings.space]
        head = ['parameter', 'base'] + [f'#{i + 1}' for i in range(len(best))]
        base = base_values(settings)
        rows = [[n, fmt_value(base[n])] + [fmt_value(r['values'][n]) for r in best]
                for n in names]
        rows.append(['claims held', '-'] + [f"{r['held']}/{r['total']}" for r in best])
        rows.append(['fails', '-'] + [', '.join(i for i, v in r['claims'].items() if not v[0])
                                      or '-' for r in best])
        lines += ['## The best candidates', '', markdown_table(head, rows), '']
        reference = [r for r in records if r['generation'] == 0]
        if reference:
            ref = reference[0]
            lines += [f"The base preset itself holds {ref['held']}/{ref['total']}.", '']
    rows = tradeoffs(records)
    if rows:
        table = []
        for claim, share, other, lost in rows:
            if other is None:
                table.append((claim, f'{share:.0%}', 'no candidate holds it', '-'))
            else:
                table.append((claim, f'{share:.0%}', f"{other['held']}/{other['total']}",
                              ', '.join(lost) or '-'))
        lines += ['## The trade-off between claims', '',
                  'For each claim the best candidate fails: how many candidates hold it, and '
                  'what the best of those gives up.', '',
                  markdown_table(('claim', 'held by', 'best holding it', 'it gives up'), table),
                  '']
    Path(path).write_text('\n'.join(lines))


# ---------------------------------------------------------------- one-dimensional sweeps
def write_sweep(path, settings, name, records, fixed=None):
    """Write the sweep table: per value the claims held and the readings that change."""
    changing = [c.id for c in CLAIMS
                if len({r['claims'].get(c.id, [None])[0] for r in records}) > 1]
    head = [name, 'held', 'fails'] + changing
    rows = []
    for r in records:
        fails = ', '.join(i for i, v in r['claims'].items() if not v[0]) or '-'
        cells = [fmt_value(r['value']), f"{r['held']}/{r['total']}", fails]
        for c in changing:
            holds, _, measured = r['claims'][c]
            cells.append(f"{'yes' if holds else '**no**'}: {measured}")
        rows.append(cells)
    fixed_text = ', '.join(f'{k} = {fmt_value(v)}' for k, v in (fixed or {}).items())
    lines = [f'# Sweep of `{name}` on `{settings.base}`', '',
             f'Every other value as in the preset{"; " + fixed_text if fixed_text else ""}. '
             'Columns after "fails": the claims whose verdict changes along the sweep.', '',
             markdown_table(head, rows), '']
    Path(path).write_text('\n'.join(lines))


def read_sweep(path):
    """Return the records of a sweep's JSON-lines file (``sweep-NAME.jsonl``), in order."""
    path = Path(path)
    if not path.exists():
        raise ValueError(f'{path}: missing (written by `experiments calibrate --sweep`)')
    records = json_lines(path)
    if not records or any(not isinstance(r, dict) or r.get('kind') != 'sweep' for r in records):
        raise ValueError(f'{path}: not a sweep log (a record of another kind, or none)')
    return records


def write_sweep_log(path, records):
    """Write a sweep's records as JSON lines (one record a line), read back by read_sweep."""
    with open(path, 'w') as fh:
        for r in records:
            fh.write(json.dumps(r, sort_keys=True) + '\n')
