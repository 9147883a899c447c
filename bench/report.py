"""
The one way the benchmarks report a figure: measured, floor, ratio, goal, load average.

A floor is the same measurement of a bare process (or a bare call) doing the same messaging
(or taking the same arguments) with no work; the ratio says how far the package is above it,
which moves less with the machine's load than the figure itself. Where no such measurement
exists the figure says why (``floor_reason``). Every figure carries the 1-minute load average
over its measurement (the machine is shared).

:func:`figure` prints one line (:func:`figure_line`) and keeps the figure as a record;
``python -m bench`` writes the records of the sections it ran to ``bench/results.json``
(:mod:`bench.results`), from which the docs' benchmark tables are generated.
"""

import math
import os

# Between the fields of one figure's line (a line of text, not a markdown table row).
FIELD_SEPARATOR = '; '

# The records of the figures reported since the last take_figures() (in order).
_FIGURES = []


class LoadWatch:
    """The mean of the 1-minute load average at the start and the end of a measurement."""

    def __init__(self):
        self.start = os.getloadavg()[0]

    def mean(self):
        """Return (start + now) / 2."""
        return (self.start + os.getloadavg()[0]) / 2.0


def percentiles(x):
    """Return ``{'p50', 'p99', 'n'}`` of the samples ``x`` (NaN and 0 when empty)."""
    import numpy as np
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return {'p50': math.nan, 'p99': math.nan, 'n': 0}
    return {'p50': float(np.percentile(x, 50)), 'p99': float(np.percentile(x, 99)),
            'n': int(x.size)}


def value_text(value, unit):
    """Return a figure's value as text (a ``percentiles()`` dict as p50 / p99 with n)."""
    if isinstance(value, dict):
        extra = f', lost {value["lost"]}' if value.get('lost') else ''
        return (f'p50 {_number(value["p50"])} / p99 {_number(value["p99"])}{unit} '
                f'(n = {value["n"]}{extra})')
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return 'n/a'
    return f'{_number(value)}{unit}'


def _number(x):
    # Three significant figures (integers as they are): the tables quote what the machine
    # can repeat, not the timer's resolution.
    if isinstance(x, bool) or x is None:
        return str(x)
    if isinstance(x, int):
        return str(x)
    if math.isnan(x):
        return 'n/a'
    if x == 0.0:
        return '0'
    digits = max(0, 2 - int(math.floor(math.log10(abs(x)))))
    return f'{x:.{digits}f}'


def key_of(value, key='p99'):
    """Return the number a goal and a ratio are about: ``key`` of a distribution, else it."""
    if isinstance(value, dict):
        return value[key]
    return value


def _finite(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def ratio(value, floor, key='p99'):
    """Return figure / floor on ``key`` (None when either is missing or the floor is 0)."""
    if floor is None:
        return None
    v, f = key_of(value, key), key_of(floor, key)
    if not (_finite(v) and _finite(f)) or f == 0:
        return None
    return v / f


def verdict(value, goal, key='p99'):
    """Return True / False (goal met / missed), or None without a goal or a value."""
    if goal is None:
        return None
    v = key_of(value, key)
    if not _finite(v):
        return None
    return bool(goal[1](v))


def figure_line(name, value, unit='', floor=None, goal=None, load=None, note='', key='p99',
                floor_reason=None):
    """
    Return one benchmark line: the figure, its floor, the ratio, the goal and the load.

    ``value`` and ``floor`` are numbers or ``percentiles()`` dicts (the ratio and the goal
    then use ``key``, p99 unless told); ``goal`` is ``(text, met: callable(number) -> bool)``
    or None; ``floor_reason`` says why there is no floor.
    """
    parts = [f'{name}: {value_text(value, unit)}']
    if floor is not None:
        parts.append(f'floor {value_text(floor, unit)}')
        r = ratio(value, floor, key)
        if r is not None:
            parts.append(f'ratio {r:.2f}')
    elif floor_reason:
        parts.append(f'floor: none ({floor_reason})')
    if goal is not None:
        met = verdict(value, goal, key)
        parts.append(f'goal {goal[0]}: ' + {None: 'n/a', True: 'met', False: 'MISSED'}[met])
    if load is not None:
        parts.append(f'load {load:.2f}')
    if note:
        parts.append(note)
    return '  ' + FIELD_SEPARATOR.join(parts)


def figure(fid, name, value, unit='', floor=None, goal=None, load=None, note='', key='p99',
           floor_reason=None, floor_label=''):
    """
    Print a figure's line (:func:`figure_line`) and keep its record for the results file.

    ``fid``: the figure's id in the results file (``section.name``, stable across runs: the
    docs' tables name figures by it). A figure has a floor or a ``floor_reason``; ``load``
    defaults to the 1-minute load average now. ``floor_label`` names what the floor is.
    Returns the record.
    """
    if floor is None and not floor_reason:
        raise ValueError(f'figure {fid}: give a floor or the reason there is none')
    load = os.getloadavg()[0] if load is None else float(load)
    print(figure_line(name, value, unit, floor, goal, load, note, key, floor_reason), flush=True)
    record = {'id': fid, 'name': name, 'value': _plain(value), 'unit': unit, 'key': key,
              'floor': _plain(floor), 'floor_label': floor_label,
              'floor_reason': floor_reason if floor is None else None,
              'ratio': _plain(ratio(value, floor, key)), 'goal': goal[0] if goal else None,
              'met': verdict(value, goal, key), 'load': round(load, 2), 'note': note}
    _FIGURES.append(record)
    return record


def _plain(value):
    # JSON has no NaN: a missing number is null.
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if hasattr(value, 'item'):          # numpy scalars
        return _plain(value.item())
    if isinstance(value, float):
        # Six significant digits: more than any of these measurements repeats to.
        return float(f'{value:.6g}') if math.isfinite(value) else None
    return value


def take_figures():
    """Return the records reported since the last call, and forget them."""
    out = list(_FIGURES)
    _FIGURES.clear()
    return out
