"""
The comparison's score and verdict: every case's runs ranked, and what the ranking says.

:func:`ranking` turns the runs of ``study.compare`` into data (one row per case, the runs best
first); :func:`verdict_lines` writes the verdict from those rows alone, so the report of
``experiments compare`` and the block of ``docs/comparison.md`` (rendered from
``docs/results/compare.json``) are the same text.
"""

import math

#: The paper's controller, the reference of the verdict; eq. (13) alone (the same proxy, no
#: stabilizer); (36) with the first-contact guard and online estimates (docs/first-contact.md).
PAPER_LABEL = 'paper (36)'
EQ13_LABEL = 'paper (13)'
GUARD_LABEL = 'paper (36) + guard + estimation'


def score(metrics, chirp=False):
    """
    Return the sort key of a run (smaller is better).

    A run that loses contact after first touching ranks below every run that does not; then
    the worst steady RMS error over the plateaus (steps) or the tracking RMS error (chirp).
    """
    value = metrics['tracking_rms'] if chirp else metrics.get('steady_rms_max', math.inf)
    if value is None or not math.isfinite(value):
        value = math.inf
    return (metrics['contact_losses'] > 0, value)


def case_ids(results):
    """Return the ids ``(group, case, ratio)`` of the cases of ``results``, in run order."""
    return list(dict.fromkeys((c.group, c.case, c.ratio) for c, _ in results.values()))


def controllers_of(results):
    """Return the controller labels of ``results``, in the order of the comparison file."""
    return list(dict.fromkeys(c.controller for c, _ in results.values()))


def case_name(cid):
    """Return the name of case ``(group, case, ratio)`` in the verdict and the docs."""
    group, case, ratio = cid
    if group == 'deadtime_sweep':
        return f'{case} T^_d/T_d={ratio:g}'
    if group == 'stiffness_sweep':
        return f'{case} K^_r/K_r={ratio:g}'
    return case if group == 'E3' else 'E5(b) chirp'


def runs_of(results, cid):
    """Return the ``(case, result)`` pairs of case ``cid``, in run order."""
    return [(case, r) for case, r in results.values()
            if (case.group, case.case, case.ratio) == cid]


#: "Within 5 % of the best": a run's score value at most this much above the best's (and no
#: more contact losses than the best: the score's first key).
NEAR_BEST = 0.05
#: What the score's value is, steps and chirp.
SCORE_NAMES = {False: 'steady RMS', True: 'tracking RMS'}


def _ranked(results):
    """Return ``[(case id, [(case, result), ...] best first)]``, one entry per case."""
    out = []
    for cid in case_ids(results):
        chirp = cid[0] == 'E5b'
        out.append((cid, sorted(runs_of(results, cid),
                                key=lambda cr: score(cr[1].metrics, chirp))))
    return out


def _score_value(metrics, chirp):
    value = metrics['tracking_rms'] if chirp else metrics.get('steady_rms_max')
    return value if value is not None and math.isfinite(value) else None


def _rows(winners):
    return [{'case': case_name(cid), 'group': cid[0], 'score': SCORE_NAMES[cid[0] == 'E5b'],
             'runs': [{'controller': c.controller,
                       'value': _score_value(r.metrics, cid[0] == 'E5b'),
                       'contact_losses': r.metrics['contact_losses']} for c, r in ranked]}
            for cid, ranked in winners]


def ranking(results):
    """
    Return every case's runs ranked by :func:`score`, as data: the verdict's one input.

    One row per case, in run order: ``{'case': name, 'group': ..., 'score': 'steady RMS' or
    'tracking RMS', 'runs': [{'controller', 'value' (N; None when undefined),
    'contact_losses'}, ...]}``, the runs best first.
    """
    return _rows(_ranked(results))


def _row_score(run):
    value = run['value']
    return (run['contact_losses'] > 0, math.inf if value is None else value)


def _n(value):
    return '-' if value is None or not math.isfinite(value) else f'{value:.1f}'


def near_best_rows(rows, label):
    """
    Return ``(count, misses)``: in how many cases of ``rows`` ``label`` is near the best.

    ``rows`` is :func:`ranking`'s. Near: the same first score key as the best (contact losses
    or not) and a value at most :data:`NEAR_BEST` above the best's. ``misses`` names the other
    cases with both values.
    """
    count, misses = 0, []
    for row in rows:
        best = _row_score(row['runs'][0])
        mine = next((_row_score(r) for r in row['runs'] if r['controller'] == label), None)
        if mine is None:
            continue
        if mine[0] == best[0] and mine[1] <= best[1] * (1.0 + NEAR_BEST):
            count += 1
        else:
            misses.append(f"{row['case']}: {_n(mine[1])} N against "
                          f"`{row['runs'][0]['controller']}` {_n(best[1])} N")
    return count, misses


def near_best(winners, label):
    """:func:`near_best_rows` of :func:`verdict`'s ``winners`` (``(case id, ranked runs)``)."""
    return near_best_rows(_rows(winners), label)


def verdict(results):
    """Return the per-case winners ``[(case id, ranked runs)]`` and :func:`verdict_lines`."""
    winners = _ranked(results)
    return winners, verdict_lines(_rows(winners), controllers_of(results))


def verdict_lines(rows, controllers):
    """
    Return the markdown lines of the verdict of ``rows`` (:func:`ranking`).

    Where the paper's controller (36) is best, how often each of its variants (labels of
    ``controllers`` that start with ``paper (36)``) is best or near it, where a baseline beats
    it, with the numbers, and the cases each controller wins.
    """
    def first(row, skip=()):
        return next(r for r in row['runs'] if r['controller'] not in skip)

    def fmt(row, run):
        return f"{row['score']} {_n(run['value'])} N, {run['contact_losses']} contact losses"

    lines = []
    paper_best = [row for row in rows if first(row)['controller'] == PAPER_LABEL]
    lines.append(f'- `{PAPER_LABEL}` is best in {len(paper_best)} of {len(rows)} cases.')
    # Its extensions (labels 'paper (36) + ...') aside: the paper's law against the baselines.
    extensions = [c for c in controllers if c.startswith(PAPER_LABEL + ' +')]
    plain = sum(1 for row in rows if first(row, extensions)['controller'] == PAPER_LABEL)
    if plain != len(paper_best):
        lines.append(f'- Without its extensions in the ranking, `{PAPER_LABEL}` is best in '
                     f'{plain} of {len(rows)} cases.')
    wins = [f"{row['case']} ({fmt(row, row['runs'][0])}; runner-up "
            f"`{row['runs'][1]['controller']}`: {fmt(row, row['runs'][1])})"
            for row in paper_best if len(row['runs']) > 1]
    if wins:
        lines.append('- Stabilizer wins: ' + '; '.join(wins) + '.')
    for label in [c for c in controllers if c.startswith(PAPER_LABEL)]:
        near, misses = near_best_rows(rows, label)
        # The cases it misses, named while they are few.
        listed = f" (not in: {'; '.join(misses)})" if 0 < len(misses) <= 6 else ''
        lines.append(f'- `{label}` is best or within {100 * NEAR_BEST:.0f} % of the best in '
                     f'{near} of {len(rows)} cases{listed}.')
    losses = []
    for row in rows:
        # Where a baseline beats (36); the paper's own variants are counted above.
        if first(row)['controller'].startswith('paper'):
            continue
        paper = [r for r in row['runs'] if r['controller'] == PAPER_LABEL]
        if paper:
            losses.append(f"{row['case']}: `{first(row)['controller']}` "
                          f'({fmt(row, first(row))}) vs `{PAPER_LABEL}` ({fmt(row, paper[0])})')
    if losses:
        lines.append('- A baseline wins: ' + '; '.join(losses) + '.')
    tally = {}
    for row in rows:
        tally[first(row)['controller']] = tally.get(first(row)['controller'], 0) + 1
    ordered = sorted(tally.items(), key=lambda kv: -kv[1])
    lines.append('- Cases won: ' + ', '.join(f'`{k}` {v}' for k, v in ordered) + '.')
    return lines
