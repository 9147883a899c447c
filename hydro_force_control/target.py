"""
Target force profiles ``f_d(t)`` (N): steps and the chirp of the paper's Sec. 5.7 (no ROS).

A profile is data (a frozen dataclass) and a function of time; scenarios, the controller node's
``target_scenario`` and the offline loop evaluate the same object.
"""

from dataclasses import dataclass, field
import math
from typing import Tuple


@dataclass(frozen=True)
class TargetProfile:
    """
    Target force ``f_d(t)`` (N) as a function of time (s); build with ``steps`` or ``chirp``.

    ``profile(t)`` returns the target at time ``t``.
    """

    kind: str
    levels: Tuple[float, ...] = ()
    times: Tuple[float, ...] = ()
    offset: float = 0.0
    amplitude: float = 0.0
    first_period: float = 0.0
    last_period: float = 0.0
    period_step: float = 0.0
    start: float = 0.0
    cycle_starts: Tuple[float, ...] = field(default=(), repr=False)
    cycle_periods: Tuple[float, ...] = field(default=(), repr=False)

    @classmethod
    def steps(cls, levels, times):
        """
        Piecewise-constant target: ``levels[i]`` (N) from ``times[i]`` (s) on.

        Before ``times[0]`` the target is 0 N. ``times`` must be strictly increasing.
        """
        levels = tuple(float(x) for x in levels)
        times = tuple(float(x) for x in times)
        if not levels or len(levels) != len(times):
            raise ValueError(
                f'steps need as many levels as times (>= 1), got {len(levels)} and {len(times)}')
        for name, seq in (('levels', levels), ('times', times)):
            if not all(math.isfinite(x) for x in seq):
                raise ValueError(f'steps {name} must be finite, got {seq!r}')
        if any(b <= a for a, b in zip(times, times[1:])):
            raise ValueError(f'steps times must be strictly increasing, got {times!r}')
        return cls(kind='steps', levels=levels, times=times)

    @classmethod
    def chirp(cls, offset, amplitude, first_period, last_period, period_step, start):
        """
        Chirp of paper Sec. 5.7: ``offset + amplitude sin(.)``, one period per cycle.

        Cycle i lasts ``first_period - i period_step`` seconds, down to ``last_period``
        (8.0 s to 2.5 s by 0.1 s in the paper: 56 cycles, 294 s). The phase is continuous;
        before ``start`` and after the last cycle the target is ``offset`` (N).
        """
        values = {'offset': offset, 'amplitude': amplitude, 'first_period': first_period,
                  'last_period': last_period, 'period_step': period_step, 'start': start}
        for name, value in values.items():
            if not math.isfinite(value):
                raise ValueError(f'chirp {name} must be finite, got {value!r}')
        if not (first_period > 0.0 and last_period > 0.0 and period_step > 0.0):
            raise ValueError('chirp periods and period_step must be > 0 s, got '
                             f'{first_period!r}, {last_period!r}, {period_step!r}')
        n = int(round((first_period - last_period) / period_step)) + 1
        if n < 1 or abs(first_period - (n - 1) * period_step - last_period) > 1e-9:
            raise ValueError('chirp (first_period - last_period) must be a non-negative whole '
                             f'multiple of period_step, got {first_period!r}, {last_period!r}, '
                             f'{period_step!r}')
        periods = tuple(first_period - i * period_step for i in range(n))
        starts = tuple(start + sum(periods[:i]) for i in range(n))
        return cls(kind='chirp', offset=float(offset), amplitude=float(amplitude),
                   first_period=float(first_period), last_period=float(last_period),
                   period_step=float(period_step), start=float(start), cycle_starts=starts,
                   cycle_periods=periods)

    @classmethod
    def from_dict(cls, spec):
        """Build from a YAML mapping ``{steps: {levels, times}}`` or ``{chirp: {...}}``."""
        if not isinstance(spec, dict) or len(spec) != 1:
            raise ValueError(f"target must be a mapping with one key 'steps' or 'chirp', "
                             f'got {spec!r}')
        (kind, args), = spec.items()
        if kind not in ('steps', 'chirp') or not isinstance(args, dict):
            raise ValueError(f"target must be 'steps' or 'chirp' with a mapping, got {spec!r}")
        try:
            return getattr(cls, kind)(**args)
        except TypeError as exc:
            raise ValueError(f'target {kind}: {exc}') from None

    @property
    def end(self):
        """Return the time (s) after which the profile stays constant."""
        if self.kind == 'steps':
            return self.times[-1]
        return self.cycle_starts[-1] + self.cycle_periods[-1]

    def __call__(self, t):
        """Return ``f_d(t)`` in N."""
        if self.kind == 'steps':
            level = 0.0
            for t_i, level_i in zip(self.times, self.levels):
                if t >= t_i:
                    level = level_i
                else:
                    break
            return level
        if t < self.start or t >= self.end:
            return self.offset
        i = self.cycle_index(t)
        phase = (t - self.cycle_starts[i]) / self.cycle_periods[i]
        return self.offset + self.amplitude * math.sin(2.0 * math.pi * phase)

    def cycle_index(self, t):
        """Return the chirp cycle that contains ``t`` (bisection over the cycle starts)."""
        starts = self.cycle_starts
        lo, hi = 0, len(starts) - 1
        while lo < hi:
            mid = (lo + hi + 1) // 2
            if starts[mid] <= t:
                lo = mid
            else:
                hi = mid - 1
        return lo
