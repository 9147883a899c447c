"""
The one way the benchmarks print a figure: measured, floor, ratio, goal, load average.

A floor is the same measurement of a bare process doing the same messaging with no work (or
the best the machine can do otherwise); the ratio says how far the package is above it, which
moves less with the machine's load than the figure itself. Every line carries the 1-minute
load average over its measurement (the machine is shared).
"""

import math
import os

# Between the fields of one figure's line (a line of text, not a markdown table row).
FIELD_SEPARATOR = '; '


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


def _value_text(value, unit):
    if isinstance(value, dict):
        extra = f', lost {value["lost"]}' if value.get('lost') else ''
        return (f'p50 {value["p50"]:.3f} / p99 {value["p99"]:.3f} {unit} '
                f'(n = {value["n"]}{extra})')
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return 'n/a'
    if isinstance(value, int):
        return f'{value}{unit}'
    return f'{value:.2f}{unit}'


def _key(value):
    # The number a goal and a ratio are about: p99 of a distribution, else the value.
    if isinstance(value, dict):
        return value['p99']
    return value


def figure_line(name, value, unit='', floor=None, goal=None, load=None, note=''):
    """
    Return one benchmark line: the figure, its floor, the ratio, the goal and the load.

    ``value`` and ``floor`` are numbers or ``percentiles()`` dicts (the ratio and the goal
    then use p99); ``goal`` is ``(text, met: callable(number) -> bool)`` or None.
    """
    parts = [f'{name}: {_value_text(value, unit)}']
    if floor is not None:
        parts.append(f'floor {_value_text(floor, unit)}')
        v, f = _key(value), _key(floor)
        if f and not math.isnan(f) and v is not None and not math.isnan(v):
            parts.append(f'ratio {v / f:.2f}')
    if goal is not None:
        text, met = goal
        v = _key(value)
        verdict = 'n/a' if v is None or math.isnan(v) else ('met' if met(v) else 'MISSED')
        parts.append(f'goal {text}: {verdict}')
    if load is not None:
        parts.append(f'load {load:.2f}')
    if note:
        parts.append(note)
    return '  ' + FIELD_SEPARATOR.join(parts)
