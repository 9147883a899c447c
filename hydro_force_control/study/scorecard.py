"""
The paper's claims about its experiments E0-E5 as named, quantitative checks on simulated runs.

Each :class:`Claim` is one statement the paper's text makes about an experiment (Secs. 5.2-5.7),
the reading of it that this project tests (a number and a threshold a reviewer can argue with),
and a check that computes the reading from the runs of ``config/scenarios/E*.yaml``. A check
returns a :class:`Reading`: what was measured (text), whether the claim holds, and a signed
``margin`` (> 0 holds, < 0 fails; about 1 means "clearly") that the calibration search uses to
rank candidates that hold the same number of claims.

``score(results)`` runs every claim whose experiments are present; ``scorecard_table`` and
``write_scorecard`` print them. The readings use :mod:`hydro_force_control.study.metrics`:
settling into ``max(5 % of the step, 10 N)``, steady values over each plateau's last 2 s,
:func:`~hydro_force_control.study.metrics.step_responses` for errors after the deadtime,
swings about the target and how often the force crosses the settling band. Those readings
(:func:`settling_times`, :func:`tracking_error`, :func:`swing`, :func:`band_crossings`,
:func:`position_swing`, :func:`low_plateau_bias`) are public: the study's summary
(``study.experiments.summary``) documents the same numbers the claims are read from.
"""

from dataclasses import dataclass
import math
from pathlib import Path
from typing import Callable, Tuple

from hydro_force_control.study.metrics import step_responses
from hydro_force_control.text import markdown_table
import numpy as np

MARGIN_CLIP = 1.0  # a claim that holds (or fails) by far counts no more than this in a ranking


@dataclass(frozen=True)
class Reading:
    """A claim's measured value (text), whether it holds, and the signed margin (> 0 holds)."""

    measured: str
    holds: bool
    margin: float


@dataclass(frozen=True)
class Claim:
    """One claim: id (e.g. 'E4(b)'), the experiments it needs, the paper's words, the check."""

    id: str  # noqa: A003 (the claim's id)
    experiments: Tuple[str, ...]
    paper: str
    reading: str
    check: Callable


@dataclass(frozen=True)
class ClaimResult:
    """A claim and its reading on one set of runs."""

    claim: Claim
    reading: Reading

    @property
    def holds(self):
        """Return True when the claim holds."""
        return self.reading.holds


class Runs:
    """
    The runs of some experiments by id and label, with the step responses computed once.

    ``results`` maps an experiment id to its :class:`~hydro_force_control.study.experiments.
    RunResult` list (or to a dict of them by label).
    """

    def __init__(self, results):
        self._runs = {}
        for exp_id, runs in results.items():
            items = runs.values() if isinstance(runs, dict) else runs
            self._runs[exp_id] = {r.label: r for r in items}
        self._steps = {}

    def has(self, exp_id):
        """Return True when experiment ``exp_id`` was run."""
        return exp_id in self._runs

    def run(self, exp_id, label):
        """Return the run ``label`` of experiment ``exp_id``."""
        return self._runs[exp_id][label]

    def metrics(self, exp_id, label):
        """Return the metrics dict of a run (``metrics.evaluate``)."""
        return self.run(exp_id, label).metrics

    def steps(self, exp_id, label):
        """Return the run's :class:`~hydro_force_control.study.metrics.StepResponse` list."""
        key = (exp_id, label)
        if key not in self._steps:
            r = self.run(exp_id, label)
            self._steps[key] = step_responses(r.trace, r.scenario)
        return self._steps[key]

    def big_steps(self, exp_id, label):
        """Return the step responses of the 500 N steps (every plateau after the first)."""
        return self.steps(exp_id, label)[1:]

    def plateaus(self, exp_id, label):
        """Return the run's plateau metrics (dicts, ``metrics.plateau_metrics``)."""
        return self.metrics(exp_id, label)['plateaus']


# ---------------------------------------------------------------- reading helpers
def _clip(x):
    if math.isnan(x):
        return -MARGIN_CLIP
    return max(-MARGIN_CLIP, min(MARGIN_CLIP, x))


def at_most(value, limit, scale):
    """Return the margin of ``value <= limit`` in units of ``scale`` (nan counts as failing)."""
    if math.isnan(value):
        return -MARGIN_CLIP
    return _clip((limit - value) / scale)


def at_least(value, limit, scale):
    """Return the margin of ``value >= limit`` in units of ``scale`` (nan counts as failing)."""
    if math.isnan(value):
        return -MARGIN_CLIP
    return _clip((value - limit) / scale)


def zero_count(count):
    """Return the margin of ``count == 0`` (0.5 for none, -0.5 for one, -1 for two or more)."""
    return _clip(0.5 - count)


def no_relief(fraction):
    """Return the margin of "never at a relief limit" for a fraction of the run's time."""
    return 0.5 if fraction <= 0.0 else _clip(-0.5 - fraction / 0.01)


def reading(measured, *margins):
    """Return a :class:`Reading` that holds when every margin is > 0 (the smallest one)."""
    margin = min(margins)
    return Reading(measured, margin > 0.0, margin)


def _fmt_s(x):
    return 'never' if math.isnan(x) else f'{x:.2f} s'


def _max_nan(values):
    values = list(values)
    return math.nan if any(math.isnan(v) for v in values) else max(values)


# ---------------------------------------------------------------- readings of the runs
# The quantities the claims are read from; public because the study's summary
# (``study.experiments.summary``) documents the same numbers.
def mean(values):
    """Return the mean of ``values`` (nan when there are none)."""
    values = list(values)
    return float(np.mean(values)) if values else math.nan


def mean_nan(values):
    """Return the mean of ``values``, nan when any is nan (a step that never settles)."""
    values = list(values)
    return math.nan if any(math.isnan(v) for v in values) else mean(values)


def settling_times(runs, exp_id, label):
    """Return the settling times (s, nan: never) of the run's 500 N steps (plateaus 2 on)."""
    return [p['settling_time'] for p in runs.plateaus(exp_id, label)[1:]]


def tracking_error(runs, exp_id, label):
    """Return the RMS force error (N) from the deadtime after each 500 N step to its end."""
    return float(np.sqrt(np.mean([s.error_rms ** 2 for s in runs.big_steps(exp_id, label)])))


def swing(runs, exp_id, label):
    """Return the RMS force error (N) about the target once the force first reached it."""
    return float(np.sqrt(np.mean([s.swing_rms ** 2 for s in runs.big_steps(exp_id, label)])))


def band_crossings(runs, exp_id, label):
    """Return how often the force crosses the settling band per 500 N step (mean)."""
    return mean(s.flips for s in runs.big_steps(exp_id, label))


def _oscillation_frequency(runs, exp_id, label):
    # Mean crossing frequency over the 500 N steps that oscillate (nan if none does).
    freqs = [s.flip_frequency for s in runs.big_steps(exp_id, label)
             if not math.isnan(s.flip_frequency)]
    return mean(freqs) if freqs else math.nan


def position_swing(runs, env):
    """
    Return E1's position change (mm) on ``env`` between the 700 N and 200 N plateaus.

    The mean rod position over 10-12 s (700 N) less that over 15-17 s (200 N).
    """
    tr = runs.run('E1', env).trace

    def average(t0, t1):
        return float(np.mean(tr.position[(tr.t >= t0) & (tr.t < t1)]))
    return 1e3 * (average(10.0, 12.0) - average(15.0, 17.0))


# ---------------------------------------------------------------- E0
def _e0(label):
    def check(runs):
        delays = runs.metrics('E0', label)['onset_delays']
        d = delays[0] if delays else math.nan
        return reading(f'{1e3 * d:.0f} ms', at_least(d, 0.02, 0.01), at_most(d, 0.04, 0.01))
    return check


# ---------------------------------------------------------------- E1
def _e1_converges(env):
    def check(runs):
        m = runs.metrics('E1', env)
        settle = _max_nan(settling_times(runs, 'E1', env))
        rms = max(p['steady_rms'] for p in runs.plateaus('E1', env)[1:])
        return reading(f'{m["contact_losses"]} contact losses, 500 N steps settle in '
                       f'{_fmt_s(settle)} (max), steady RMS {rms:.1f} N',
                       zero_count(m['contact_losses']), at_most(rms, 10.0, 10.0),
                       at_most(settle, 2.5, 1.0))
    return check


def _e1_settling(runs):
    times = {env: settling_times(runs, 'E1', env) for env in ('rubber', 'steel')}
    flat = [x for v in times.values() for x in v]
    text = '; '.join(f'{env} ' + ', '.join(_fmt_s(x).replace(' s', '') for x in v) + ' s'
                     for env, v in times.items())
    return reading(text, *[at_least(x, 0.5, 0.25) for x in flat],
                   *[at_most(x, 1.0, 0.25) for x in flat])


def _e1_swing(env, nominal):
    def check(runs):
        swing = position_swing(runs, env)
        return reading(f'{swing:.2f} mm', at_least(swing, 0.8 * nominal, 0.2 * nominal),
                       at_most(swing, 1.2 * nominal, 0.2 * nominal))
    return check


# ---------------------------------------------------------------- E2
def _good(runs, exp_id, label):
    """Margin of a 'desirable response': no contact loss, every step settles in 2.5 s."""
    m = runs.metrics(exp_id, label)
    settle = _max_nan(settling_times(runs, exp_id, label))
    over = max(p['overshoot_pct'] for p in runs.plateaus(exp_id, label)[1:])
    return settle, over, min(zero_count(m['contact_losses']), at_most(settle, 2.5, 1.0),
                             at_most(over, 50.0, 25.0))


def _e2_small_bx_oscillates(runs):
    m = runs.metrics('E2', 'Td=0.3 Bx=1e4')
    osc = m['oscillation_max']
    return reading(f'{m["contact_losses"]} contact losses, oscillation {osc:.0f} N',
                   max(at_least(m['contact_losses'], 3, 3.0), at_least(osc, 100.0, 100.0)))


def _e2_large_bx_converges(runs):
    parts, margins = [], []
    for bx in ('5e4', '1e5'):
        label = f'Td=0.3 Bx={bx}'
        m = runs.metrics('E2', label)
        settle = _max_nan(p['settling_time'] for p in runs.plateaus('E2', label))
        osc = max(p['oscillation'] for p in runs.plateaus('E2', label))
        parts.append(f'{bx}: {m["contact_losses"]} losses, settles {_fmt_s(settle)}, '
                     f'steady oscillation {osc:.0f} N')
        margins += [zero_count(m['contact_losses']), at_most(settle, 5.0, 1.0),
                    at_most(osc, 25.0, 25.0)]
    return reading('; '.join(parts), *margins)


def _e2_5e4_good(runs):
    settle, over, margin = _good(runs, 'E2', 'Td=0.3 Bx=5e4')
    return reading(f'settles in {_fmt_s(settle)}, overshoot {over:.0f} %', margin)


def _e2_viscosity_slows(runs):
    fast = mean_nan(settling_times(runs, 'E2', 'Td=0.3 Bx=5e4'))
    slow = mean_nan(settling_times(runs, 'E2', 'Td=0.3 Bx=1e5'))
    return reading(f'mean settling 5e4: {_fmt_s(fast)}, 1e5: {_fmt_s(slow)}',
                   at_least(slow - fast, 0.05, 0.5) if not math.isnan(fast) else -MARGIN_CLIP)


def _e2_0p6_no_good(runs):
    parts, margins = [], []
    for bx in ('1e4', '5e4', '1e5'):
        settle, over, margin = _good(runs, 'E2', f'Td=0.6 Bx={bx}')
        parts.append(f'{bx}: settles {_fmt_s(settle)}, overshoot {over:.0f} %')
        margins.append(-margin)
    return reading('; '.join(parts), *margins)


# ---------------------------------------------------------------- E3
def _e3_bounces(runs):
    n = runs.metrics('E3', 'Td=0.3 no stabilizer')['contact_losses']
    return reading(f'{n} contact losses', at_least(n, 3, 3.0))


def _e3_stable(label, rms_limit):
    def check(runs):
        m = runs.metrics('E3', label)
        rms = max(p['steady_rms'] for p in runs.plateaus('E3', label))
        return reading(f'{m["contact_losses"]} contact losses, steady RMS max {rms:.0f} N',
                       zero_count(m['contact_losses']),
                       at_most(rms, rms_limit, rms_limit))
    return check


def _steady_rms_mean(runs, label):
    return mean(p['steady_rms'] for p in runs.plateaus('E3', label))


def _e3_0p6_less_accurate(runs):
    a, b = _steady_rms_mean(runs, 'Td=0.3'), _steady_rms_mean(runs, 'Td=0.6')
    return reading(f'mean steady RMS 0.3 s: {a:.1f} N, 0.6 s: {b:.1f} N',
                   at_least(b - a, 0.0, max(a, 5.0)))


def _e3_1p2_no_divergence(runs):
    m = runs.metrics('E3', 'Td=1.2')
    tr = runs.run('E3', 'Td=1.2').trace
    last = float(np.max(np.abs(tr.f - tr.f_d)[tr.t >= tr.t[-1] - 2.0]))
    return reading(f'{m["contact_losses"]} contact losses, max error in the last 2 s {last:.0f} N',
                   zero_count(m['contact_losses']), at_most(last, 500.0, 250.0),
                   no_relief(m['relief_fraction']))


def _e3_1p2_larger_slower(runs):
    swings = {lab: swing(runs, 'E3', lab) for lab in ('Td=0.3', 'Td=0.6', 'Td=1.2')}
    freq = {lab: _oscillation_frequency(runs, 'E3', lab) for lab in swings}
    crossings = {lab: band_crossings(runs, 'E3', lab) for lab in swings}
    flips = crossings['Td=1.2']
    text = ('swing about the target ' + ', '.join(f'{lab[3:]}: {v:.0f} N'
                                                  for lab, v in swings.items())
            + '; band crossings per step ' + ', '.join(f'{lab[3:]}: {v:.1f}'
                                                       for lab, v in crossings.items())
            + '; oscillation ' + ', '.join(
                f'{lab[3:]}: ' + ('none' if math.isnan(v) else f'{v:.2f} Hz')
                for lab, v in freq.items()))
    margins = [at_least(swings['Td=1.2'], 1.2 * max(swings['Td=0.3'], swings['Td=0.6']),
                        max(swings['Td=0.6'], 10.0)),
               at_least(flips, 3.0, 2.0)]       # it oscillates: >= one cycle per step
    for lab in ('Td=0.3', 'Td=0.6'):
        if not math.isnan(freq[lab]):
            margins.append(at_most(freq['Td=1.2'], 0.8 * freq[lab], 0.2 * freq[lab]))
    return reading(text, *margins)


def _e3_velocity_bounds(runs):
    worst, margins = 0.0, []
    for label in ('Td=0.3', 'Td=0.6', 'Td=1.2', 'Td=0.6 steel'):
        r = runs.run('E3', label)
        c = r.scenario.controller
        v = r.metrics['max_abs_velocity']
        worst = max(worst, v)
        margins.append(at_most(v, max(-c.velocity_bound_min, c.velocity_bound_max),
                               c.velocity_bound_max))
    return reading(f'max |v| {1e3 * worst:.1f} mm/s', *margins)


def _e3_quicker_than_viscosity(runs):
    stab = mean_nan(settling_times(runs, 'E3', 'Td=0.3'))
    visc = mean_nan(settling_times(runs, 'E2', 'Td=0.3 Bx=5e4'))
    margin = (at_least(visc - stab, 0.05, 0.5) if not (math.isnan(stab) or math.isnan(visc))
              else -MARGIN_CLIP)
    return reading(f'mean settling of the 500 N steps: stabilizer {_fmt_s(stab)}, '
                   f'B_x = 5e4 {_fmt_s(visc)}', margin)


def _e3_steel_stable(runs):
    m = runs.metrics('E3', 'Td=0.6 steel')
    return reading(f'{m["contact_losses"]} contact losses, at relief '
                   f'{100.0 * m["relief_fraction"]:.1f} %',
                   zero_count(m['contact_losses']),
                   no_relief(m['relief_fraction']))


def _e3_steel_rougher(runs):
    over = {lab: max(p['overshoot_pct'] for p in runs.plateaus('E3', lab)[1:])
            for lab in ('Td=0.6', 'Td=0.6 steel')}
    swings = {lab: swing(runs, 'E3', lab) for lab in over}
    return reading(f'overshoot rubber {over["Td=0.6"]:.0f} %, steel {over["Td=0.6 steel"]:.0f} %;'
                   f' swing rubber {swings["Td=0.6"]:.0f} N, steel {swings["Td=0.6 steel"]:.0f} N',
                   at_least(over['Td=0.6 steel'] - over['Td=0.6'], 0.0, 10.0),
                   at_least(swings['Td=0.6 steel'] - swings['Td=0.6'], 0.0, 10.0))


# ---------------------------------------------------------------- E4
E4_ESTIMATES = {0.3: (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6), 0.6: (0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)}


def e4_label(td, est):
    """Return the label of E4's run at deadtime ``td`` with estimate ``est`` (s)."""
    return f'Td={td:g} est={est:.1f}'


def _e4_best(td):
    def check(runs):
        errors = {e: tracking_error(runs, 'E4', e4_label(td, e)) for e in E4_ESTIMATES[td]}
        best = min(errors, key=errors.get)
        near = min(v for e, v in errors.items() if abs(e - td) <= 0.1 + 1e-9)
        far = min(v for e, v in errors.items() if abs(e - td) > 0.1 + 1e-9)
        text = (f'best T^_d = {best:g} s; error ' + ', '.join(f'{e:g}: {v:.0f}'
                                                              for e, v in errors.items()) + ' N')
        # Margin: how much larger the best error away from T_d is than the best one near it.
        return reading(text, _clip((far - near) / max(near, 1.0) / 0.2))
    return check


def _e4_under_oscillates(td, under):
    def check(runs):
        ref = swing(runs, 'E4', e4_label(td, td))
        swings = {e: swing(runs, 'E4', e4_label(td, e)) for e in under}
        text = (f'swing about the target at T^_d = {td:g}: {ref:.0f} N; '
                + ', '.join(f'{e:g}: {v:.0f} N' for e, v in swings.items()))
        return reading(text, *[at_least(v, 1.5 * ref, max(0.5 * ref, 5.0))
                               for v in swings.values()])
    return check


def low_plateau_bias(runs, td, est):
    """Return E4's steady ``|bias|`` (N) on the 200 N plateau of 12-17 s (``td``, ``est``)."""
    plateau = next(p for p in runs.plateaus('E4', e4_label(td, est))
                   if abs(p['start'] - 12.0) < 1e-6)
    return abs(plateau['steady_bias'])


def _e4_over_steady_error(td):
    def check(runs):
        over = [round(td + 0.1 * i, 1) for i in range(4)]
        bias = [low_plateau_bias(runs, td, e) for e in over]
        text = '|bias| at 15-17 s ' + ', '.join(f'{e:g}: {b:.0f} N' for e, b in zip(over, bias))
        margins = [at_least(b - a, 0.0, 5.0) for a, b in zip(bias, bias[1:])]
        margins += [at_least(bias[-1], 2.0 * bias[0], max(bias[0], 5.0)),
                    at_least(bias[-1], 20.0, 10.0)]
        return reading(text, *margins)
    return check


# ---------------------------------------------------------------- E5
E5A = '(a) controller 13, no deadtime'
E5B = '(b) stabilizer, Td=0.6'


def _cycles(runs, label):
    return runs.metrics('E5', label)['chirp']


def _e5a(runs):
    cycles = _cycles(runs, E5A)
    gains = [c['gain'] for c in cycles]
    phase = min(c['phase_deg'] for c in cycles)
    return reading(f'gain {min(gains):.2f}-{max(gains):.2f}, phase >= {phase:.0f} deg',
                   at_least(min(gains), 0.9, 0.1), at_most(max(gains), 1.1, 0.1),
                   at_least(phase, -30.0, 15.0))


def _band_gain(cycles, lo, hi):
    return mean(c['gain'] for c in cycles if lo < c['frequency'] <= hi)


def _e5b_lag(runs):
    cycles = _cycles(runs, E5B)
    low = min(c['gain'] for c in cycles if c['frequency'] <= 0.2)
    phase = max(c['phase_deg'] for c in cycles)
    return reading(f'gain >= {low:.2f} up to 0.2 Hz, phase <= {phase:.0f} deg',
                   at_least(low, 0.8, 0.2), at_most(phase, -10.0, 10.0))


def _e5b_knee(runs):
    cycles = _cycles(runs, E5B)
    low = _band_gain(cycles, 0.0, 0.2)
    high = _band_gain(cycles, 0.25, 1.0)
    return reading(f'mean gain up to 0.2 Hz {low:.2f}, above 0.25 Hz {high:.2f}',
                   at_most(high, 0.85 * low, 0.15 * low))


def _e5b_stable(runs):
    m = runs.metrics('E5', E5B)
    return reading(f'{m["contact_losses"]} contact losses, at relief '
                   f'{100.0 * m["relief_fraction"]:.1f} %',
                   zero_count(m['contact_losses']),
                   no_relief(m['relief_fraction']))


# ---------------------------------------------------------------- the claims
CLAIMS = (
    Claim('E0(a)', ('E0',), 'the deadtime was about 0.03 s (u = -1)',
          'motion onset 20-40 ms after the u = -1 step', _e0('u=-1')),
    Claim('E0(b)', ('E0',), 'as in this case, the deadtime was also about 0.03 s (u = +1)',
          'motion onset 20-40 ms after the u = +1 step', _e0('u=+1')),
    Claim('E1(a)', ('E1',), 'the actuator force converged to the target force (rubber)',
          'rubber: no contact loss; each 500 N step settles within 2.5 s; steady RMS < 10 N',
          _e1_converges('rubber')),
    Claim('E1(b)', ('E1',), '... for both environments; the parameter values were the same',
          'steel, same parameters: as E1(a)', _e1_converges('steel')),
    Claim('E1(c)', ('E1',), 'the settling time appears to be between 0.5 s and 1.0 s in both '
          'environments', 'every 500 N step, rubber and steel, settles in 0.5-1.0 s',
          _e1_settling),
    Claim('E1(d)', ('E1',), 'it varied in the range of approximately 1.0 mm with the rubber '
          'block', 'rubber: position change between the 700 N and 200 N plateaus 0.8-1.2 mm',
          _e1_swing('rubber', 1.0)),
    Claim('E1(e)', ('E1',), '... while 0.5 mm with the steel plate',
          'steel: position change 0.4-0.6 mm', _e1_swing('steel', 0.5)),
    Claim('E2(a)', ('E2',), 'a large B_x converges without large oscillations (so 1e4, the '
          'smallest, does not), T_d = 0.3 s', 'B_x = 1e4: >= 3 contact losses or a steady '
          'oscillation > 100 N', _e2_small_bx_oscillates),
    Claim('E2(b)', ('E2',), 'setting a large value to B_x results in the force converging '
          'without large oscillations', 'B_x = 5e4 and 1e5 at 0.3 s: no contact loss, every '
          'plateau settles, steady oscillation < 25 N', _e2_large_bx_converges),
    Claim('E2(c)', ('E2',), 'B_x = 5e4 results in a desirable response with small oscillations '
          'and quick responses', '5e4 at 0.3 s: no contact loss, every 500 N step settles '
          'within 2.5 s with < 50 % overshoot', _e2_5e4_good),
    Claim('E2(d)', ('E2',), 'increasing B_x enhances the stability but sacrifices the '
          'responsiveness', 'mean settling time of the 500 N steps longer with 1e5 than 5e4',
          _e2_viscosity_slows),
    Claim('E2(e)', ('E2',), 'with T_d = 0.6 s it became more difficult to achieve desirable '
          'responses only by the tuning of B_x', 'no B_x at 0.6 s meets the E2(c) reading',
          _e2_0p6_no_good),
    Claim('E3(a)', ('E3',), 'without the stabilizer the rod repeatedly bounced on the '
          'environment', '(13) at 0.3 s: >= 3 contact losses', _e3_bounces),
    Claim('E3(b)', ('E3',), 'the force was significantly stabilized by the stabilizer (0.3 s)',
          'no contact loss; steady RMS < 25 N on every plateau', _e3_stable('Td=0.3', 25.0)),
    Claim('E3(c)', ('E3',), 'the force smoothly followed the target (0.6 s) ... fairly '
          'accurate force control', 'no contact loss; steady RMS < 50 N on every plateau',
          _e3_stable('Td=0.6', 50.0)),
    Claim('E3(d)', ('E3',), 'a longer T_d resulted in lower accuracy (0.6 s against 0.3 s)',
          'mean steady RMS larger at 0.6 s than at 0.3 s', _e3_0p6_less_accurate),
    Claim('E3(e)', ('E3',), 'with T_d = 1.2 s the force did not diverge',
          'no contact loss, no relief, error in the last 2 s < 500 N', _e3_1p2_no_divergence),
    Claim('E3(f)', ('E3',), 'the magnitude of oscillations became larger and the frequency '
          'lower than with 0.3/0.6 s', '1.2 s: swing about the target > 1.2x that at 0.3 and '
          '0.6 s; it crosses the band >= 3 times per step, at <= 0.8x the frequency of the runs '
          'that oscillate',
          _e3_1p2_larger_slower),
    Claim('E3(g)', ('E3',), 'the velocity does not become larger because of the bound '
          '[v_N, v_P]', 'max |v| <= 25 mm/s in every stabilizer run', _e3_velocity_bounds),
    Claim('E3(h)', ('E2', 'E3'), 'the stabilizer realizes quicker responses while maintaining '
          'the stability (against a larger B_x)', 'mean settling of the 500 N steps: '
          'stabilizer at 0.3 s faster than (13) with B_x = 5e4', _e3_quicker_than_viscosity),
    Claim('E3(i)', ('E3',), 'steel: step responses were stable with T_d = 0.6 s',
          'steel at 0.6 s: no contact loss, no relief', _e3_steel_stable),
    Claim('E3(j)', ('E3',), 'steel: larger oscillations and overshoots than with the rubber '
          'block', 'steel at 0.6 s: larger overshoot and swing than rubber', _e3_steel_rougher),
    Claim('E4(a)', ('E4',), 'the smaller the error between T_d and T^_d, the better (T_d = '
          '0.3 s)', 'the T^_d with the smallest tracking error is within 0.1 s of 0.3 s',
          _e4_best(0.3)),
    Claim('E4(b)', ('E4',), 'it also shows that the smaller the error ..., the better '
          '(T_d = 0.6 s)', 'the T^_d with the smallest tracking error is within 0.1 s of '
          '0.6 s', _e4_best(0.6)),
    Claim('E4(c)', ('E4',), 'prone to oscillations with underestimated deadtime (T_d = 0.3 s)',
          'swing about the target at T^_d = 0 and 0.1 s >= 1.5x that at 0.3 s',
          _e4_under_oscillates(0.3, (0.0, 0.1))),
    Claim('E4(d)', ('E4',), 'the smaller values of T^_d tend to result in large oscillations '
          '(T_d = 0.6 s)', 'swing at T^_d = 0.3 and 0.4 s >= 1.5x that at 0.6 s',
          _e4_under_oscillates(0.6, (0.3, 0.4))),
    Claim('E4(e)', ('E4',), 'steady-state error with overestimated deadtime, seen in 13-18 s '
          '(T_d = 0.3 s)', 'steady |bias| of the 200 N plateau grows over T^_d = 0.3 .. 0.6 s '
          'to >= 2x and >= 20 N', _e4_over_steady_error(0.3)),
    Claim('E4(f)', ('E4',), 'the same with overestimated deadtime (T_d = 0.6 s)',
          'steady |bias| of the 200 N plateau grows over T^_d = 0.6 .. 0.9 s to >= 2x and '
          '>= 20 N', _e4_over_steady_error(0.6)),
    Claim('E5(a)', ('E5',), 'the force with the controller (13) closely tracks the target '
          'across the entire frequency range', 'every cycle: gain 0.9-1.1, phase > -30 deg',
          _e5a),
    Claim('E5(b)', ('E5',), 'the force tracks the target with a lag (stabilizer, 0.6 s)',
          'gain >= 0.8 in every cycle up to 0.2 Hz; phase < -10 deg in every cycle', _e5b_lag),
    Claim('E5(c)', ('E5',), 'its magnitude becomes smaller at frequencies higher than 0.25 Hz',
          'mean gain above 0.25 Hz <= 0.85x the mean gain up to 0.2 Hz', _e5b_knee),
    Claim('E5(d)', ('E5',), 'the stability is maintained even under this deadtime',
          'no contact loss, no relief', _e5b_stable),
)


def claim_ids():
    """Return the ids of every claim, in order."""
    return tuple(c.id for c in CLAIMS)


def score(results):
    """Return a :class:`ClaimResult` for every claim whose experiments are all in ``results``."""
    runs = results if isinstance(results, Runs) else Runs(results)
    return [ClaimResult(c, c.check(runs)) for c in CLAIMS
            if all(runs.has(e) for e in c.experiments)]


def summary(claim_results):
    """Return ``(held, total, sum of margins)``: the ranking key of the calibration search."""
    held = sum(1 for r in claim_results if r.holds)
    return held, len(claim_results), float(sum(r.reading.margin for r in claim_results))


def scorecard_table(claim_results):
    """Return the markdown table: claim, the paper's words, reading, measured value, holds."""
    rows = [(r.claim.id, r.claim.paper, r.claim.reading, r.reading.measured,
             'yes' if r.holds else '**no**') for r in claim_results]
    return markdown_table(('claim', 'the paper', 'reading (tested)', 'measured', 'holds'), rows)


def write_scorecard(out_dir, claim_results, preset='paper_lab'):
    """Write ``scorecard.md`` (the table and the count of claims that hold) into ``out_dir``."""
    held, total, _ = summary(claim_results)
    failing = [r.claim.id for r in claim_results if not r.holds]
    lines = ["# Scorecard: the paper's claims about E0-E5", '',
             f'Plant preset `{preset}` for every run. {held} of {total} claims hold'
             + (f'; not: {", ".join(failing)}.' if failing else '.'), '',
             'Each row is one statement of the paper about an experiment, the reading of it that '
             'is tested (a threshold on a metric of `hydro_force_control/study/metrics.py`) and '
             'what the simulation measured. "Swing" is the RMS of the force error once the force '
             'has first reached the target; "tracking error" the RMS error from the deadtime '
             'after each step to the plateau end; a "cycle" needs the force to cross the '
             'settling band (max(5 % of the step, 10 N)) twice.', '',
             scorecard_table(claim_results), '']
    path = Path(out_dir) / 'scorecard.md'
    path.write_text('\n'.join(lines))
    return path
