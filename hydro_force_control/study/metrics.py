"""
Metrics of a closed-loop run (the paper's experiments as simulations, ``docs/plant.md``).

Per plateau of a step target (after the controller starts): settling time into a band of
``max(5 % of |step|, 10 N)``, overshoot, and in the steady window (the plateau's last 2 s) the RMS
error, bias, oscillation half-amplitude and dominant frequency. Over the run: contact-loss count,
fraction of time at a relief limit, fraction of cycles where the stabilizer's projection was
active, max |v|. For a chirp target: per-cycle gain and phase from a least-squares sine fit.
Forces are the measured hydraulic force ``f`` (what the controller regulates) unless stated.

:func:`step_responses` reads each step the way one reads a plot of it (the scorecard's claims
use it): the error after the software deadtime has passed (before it nothing can react), when the
force first reaches the target, how far it swings about the target afterwards, and how often it
crosses from one side of the settling band to the other (an oscillation about the target crosses
it; a creep towards it never does).
"""

from dataclasses import asdict, dataclass, fields
import math

from hydro_force_control.algorithms import ALGORITHMS
import numpy as np

STEADY_WINDOW = 2.0          # s, the last part of each plateau
BAND_FRACTION = 0.05         # settling band: 5 % of the step ...
BAND_MIN = 10.0              # ... but at least 10 N
# s: a target step delivered later than this is still measured (from the profile's edge, the
# delay included), but ``evaluate`` reports the delay (``target_lag_max``) and bringup warns.
TARGET_LAG_MAX = 0.1


@dataclass(frozen=True)
class Plateau:
    """Metrics of one constant-target segment (forces in N, times in s, frequency in Hz)."""

    start: float
    end: float
    target: float
    step: float
    target_lag: float        # from the profile's edge to the first sample of f_d at the level
    settling_time: float     # nan when the force never stays inside the band
    overshoot_pct: float
    steady_rms: float
    steady_bias: float
    oscillation: float       # half of peak-to-peak in the steady window
    frequency: float         # dominant oscillation frequency in the steady window (nan if flat)


@dataclass(frozen=True)
class StepResponse:
    """
    How one plateau's force responds to the step that starts it (N, s, Hz).

    ``error_rms``: RMS of ``f - f_d`` from ``start + deadtime`` to the plateau's end (the error
    once a response is possible). ``reach_time``: time after ``start`` at which the force first
    reaches the target (nan if it never does). ``swing_rms``: RMS of ``f - f_d`` from then on
    (0 if never reached): the size of an oscillation about the target. ``flips``: how often the
    error moves from one side of the settling band ``max(5 % of |step|, 10 N)`` to the other
    (an overshoot beyond the band is one flip, each later half-cycle one more).
    ``flip_frequency``: ``(flips - 1) / 2`` cycles over the time from the first to the last
    flip (nan with fewer than 3 flips, too few to call it an oscillation).
    """

    start: float
    end: float
    target: float
    step: float
    error_rms: float
    reach_time: float
    swing_rms: float
    flips: int
    flip_frequency: float


def _plateaus(trace, scenario):
    target = scenario.target
    start = scenario.start_time
    t_end = trace.t[-1] + scenario.controller.period
    # Target changes after the run's end (a shortened scenario) do not make plateaus.
    edges = ([t for t in target.times if start < t < t_end] if target.kind == 'steps'
             else [])
    bounds = [start] + edges + [t_end]
    return [(a, b) for a, b in zip(bounds, bounds[1:]) if b - a > 1e-9]


def ordered(trace):
    """
    Return ``trace`` with its samples in time order, one per stamp (the trace itself if so).

    A trace recorded over DDS may hold a sample twice under one stamp or out of order; every
    metric here assumes strictly increasing times. Of samples with equal stamps the first is
    kept; samples with a non-finite time are dropped.
    """
    t = np.asarray(trace.t, dtype=float)
    if len(t) < 2 or (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0.0)):
        return trace
    index = np.flatnonzero(np.isfinite(t))
    index = index[np.argsort(t[index], kind='stable')]
    keep = np.ones(len(index), dtype=bool)
    keep[1:] = np.diff(t[index]) > 0.0
    index = index[keep]
    return type(trace)(**{f.name: np.asarray(getattr(trace, f.name))[index]
                          for f in fields(trace)})


def dominant_frequency(t, x, min_cycles=1.5):
    """
    Return the frequency (Hz) of the largest spectral peak of ``x(t)`` (mean removed).

    The signal is zero-padded eight-fold for a finer peak location; nan when ``x`` is flat or
    the window holds fewer than ``min_cycles`` cycles of the peak. Samples that are not evenly
    spaced (a real-time trace: cycle jitter, lost messages) are first interpolated onto an even
    grid at their median spacing.
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if len(x) < 8:
        return math.nan
    steps = np.diff(t)
    dt = float(np.median(steps))
    if not dt > 0.0:
        return math.nan
    if np.max(np.abs(steps - dt)) > 1e-6 * dt:
        grid = t[0] + dt * np.arange(int(math.floor((t[-1] - t[0]) / dt + 1e-9)) + 1)
        x = np.interp(grid, t, x)
    x = x - np.mean(x)
    if len(x) < 8 or np.ptp(x) <= 1e-9:
        return math.nan
    n = 8 * len(x)
    spectrum = np.abs(np.fft.rfft(x * np.hanning(len(x)), n))
    freqs = np.fft.rfftfreq(n, dt)
    peak = freqs[1 + int(np.argmax(spectrum[1:]))]
    if peak * (len(x) * dt) < min_cycles:
        return math.nan
    return float(peak)


def latest_arrival(length):
    """
    Return how late (s) a plateau of ``length`` s may receive its level and still count.

    Within the first half of the plateau, and for one longer than twice the steady window
    before that window begins (its steady metrics then measure the new level only).
    """
    return length / 2.0 if length <= 2.0 * STEADY_WINDOW else length - STEADY_WINDOW


def plateau_metrics(trace, scenario):
    """
    Return a list of :class:`Plateau` for the constant-target segments after the start.

    A segment between two profile edges is a plateau when the trace's ``f_d`` holds the
    profile's level from some sample to the segment's end, from no later than
    :func:`latest_arrival` after the edge (a target delivered late, as over DDS, is still
    measured from the edge; ``target_lag`` says how late it came).
    """
    trace = ordered(trace)
    result = []
    previous_target = None
    for a, b in _plateaus(trace, scenario):
        mask = (trace.t >= a - 1e-9) & (trace.t < b - 1e-9)
        t, f = trace.t[mask], trace.f[mask]
        if len(t) == 0:
            continue
        if scenario.target.kind != 'steps':
            continue  # not a constant segment (chirp)
        # The plateau's target is the profile's level. Over DDS the controller receives the
        # step some tens of ms after the edge (on a loaded machine more): the segment counts
        # once the trace holds the level to its end, and settling is still measured from the
        # edge (latency included). Only a level that never holds, or arrives so late that the
        # plateau would mostly measure the old target's response, makes no plateau.
        target = float(scenario.target(a))
        differs = np.flatnonzero(trace.f_d[mask] != target)
        first = differs[-1] + 1 if len(differs) else 0
        if first >= len(t) or t[first] - a > latest_arrival(b - a) + 1e-9:
            continue
        lag = float(t[first] - a)
        lag = lag if lag > 1e-9 else 0.0    # a sample on the edge (k T vs. the edge's time)
        # The first plateau's step starts from the force at activation, later ones from the
        # previous target.
        step = target - (float(f[0]) if previous_target is None else previous_target)
        previous_target = target
        band = max(BAND_FRACTION * abs(step), BAND_MIN)
        err = f - target
        steady = t >= (b - STEADY_WINDOW - 1e-9)
        # Settled means inside the band from the settling time to the plateau's end, and at
        # least over the whole steady window (a pass through the band is not settling).
        outside = np.nonzero(np.abs(err) > band)[0]
        if len(outside) == 0:
            settling = 0.0
        elif outside[-1] >= np.argmax(steady):
            settling = math.nan
        else:
            settling = float(t[outside[-1] + 1] - a)
        if abs(step) > 1e-9:
            beyond = (f - target) * math.copysign(1.0, step)
            overshoot = max(0.0, float(np.max(beyond))) / abs(step) * 100.0
        else:
            overshoot = 0.0
        e_s = err[steady]
        result.append(Plateau(
            start=a, end=b, target=target, step=step, target_lag=lag, settling_time=settling,
            overshoot_pct=overshoot, steady_rms=float(np.sqrt(np.mean(e_s ** 2))),
            steady_bias=float(np.mean(e_s)), oscillation=float(np.ptp(f[steady]) / 2.0),
            frequency=dominant_frequency(t[steady], f[steady])))
    return result


def step_responses(trace, scenario):
    """
    Return a :class:`StepResponse` per constant-target plateau after the start (steps only).

    The deadtime skipped before ``error_rms`` is the scenario's software deadtime.
    """
    out = []
    deadtime = scenario.deadtime
    trace = ordered(trace)
    for p in plateau_metrics(trace, scenario):
        mask = (trace.t >= p.start - 1e-9) & (trace.t < p.end - 1e-9)
        t, err = trace.t[mask], trace.f[mask] - p.target
        late = t >= p.start + deadtime - 1e-9
        error_rms = float(np.sqrt(np.mean(err[late] ** 2))) if late.any() else math.nan
        side0 = -math.copysign(1.0, p.step) if abs(p.step) > 1e-9 else math.copysign(1.0, err[0])
        reached = np.nonzero(err * side0 <= 0.0)[0]
        if len(reached):
            reach_time = float(t[reached[0]] - p.start)
            swing = float(np.sqrt(np.mean(err[reached[0]:] ** 2)))
        else:
            reach_time, swing = math.nan, 0.0
        band = max(BAND_FRACTION * abs(p.step), BAND_MIN)
        side, flip_times = side0, []
        for ti, e in zip(t, err):
            if e * side < -band:          # beyond the band on the other side
                side = -side
                flip_times.append(float(ti))
        flips = len(flip_times)
        frequency = ((flips - 1) / 2.0 / (flip_times[-1] - flip_times[0])
                     if flips >= 3 and flip_times[-1] > flip_times[0] else math.nan)
        out.append(StepResponse(p.start, p.end, p.target, p.step, error_rms, reach_time, swing,
                                flips, frequency))
    return out


def contact_losses(trace, scenario):
    """Count how often the rod leaves the environment after its first contact (controller on)."""
    on = trace.in_contact[trace.active]
    first = np.argmax(on) if on.any() else len(on)
    on = on[first:]
    return int(np.count_nonzero(on[:-1] & ~on[1:]))


def chirp_cycles(trace, scenario):
    """
    Per chirp cycle: frequency (Hz), gain |F|/|F_d| and phase (deg, negative = lag) of ``f``.

    Each cycle is fitted by least squares with ``c + a sin(w t') + b cos(w t')``.
    """
    target = scenario.target
    if target.kind != 'chirp':
        return []
    rows = []
    for start, period in zip(target.cycle_starts, target.cycle_periods):
        mask = (trace.t >= start - 1e-9) & (trace.t < start + period - 1e-9)
        if np.count_nonzero(mask) < 8:
            continue
        tt = trace.t[mask] - start
        w = 2.0 * math.pi / period
        basis = np.column_stack([np.ones_like(tt), np.sin(w * tt), np.cos(w * tt)])
        coef_f, *_ = np.linalg.lstsq(basis, trace.f[mask], rcond=None)
        coef_d, *_ = np.linalg.lstsq(basis, trace.f_d[mask], rcond=None)
        amp_f = math.hypot(coef_f[1], coef_f[2])
        amp_d = math.hypot(coef_d[1], coef_d[2])
        phase = math.degrees(math.atan2(coef_f[2], coef_f[1]) - math.atan2(coef_d[2], coef_d[1]))
        phase = (phase + 180.0) % 360.0 - 180.0
        rows.append({'frequency': 1.0 / period, 'gain': amp_f / amp_d if amp_d else math.nan,
                     'phase_deg': phase})
    return rows


def onset_delays(trace, scenario, counts=2):
    """
    Return the delays (s) from each open-loop command step to the start of motion (E0).

    Motion starts at the first sample where the encoder has moved more than ``counts`` encoder
    steps in the commanded direction since the step, as read off a plot like the paper's Fig. 8.
    """
    if scenario.command is None:
        return []
    threshold = counts * scenario.plant.encoder_resolution
    u = trace.u_cmd
    steps = np.nonzero((u[1:] != u[:-1]) & (u[1:] != 0.0))[0] + 1
    delays = []
    for k in steps:
        direction = math.copysign(1.0, u[k])
        moved = (trace.position[k:] - trace.position[k]) * direction > threshold
        delays.append(float(trace.t[k + np.argmax(moved)] - trace.t[k]) if moved.any()
                      else math.nan)
    return delays


def _is_excitation(name):
    entry = ALGORITHMS.get(name)
    return entry is not None and entry.kind == 'excitation'


def evaluate(trace, scenario):
    """
    Return the run's metrics as a flat dict (plus ``'plateaus'`` and ``'chirp'`` detail lists).

    Summary keys: ``settling_time_max`` (s, nan if some plateau never settles),
    ``overshoot_max_pct``, ``steady_rms_max`` / ``steady_bias_max_abs`` / ``oscillation_max`` (N),
    ``frequency`` (Hz, of the worst-oscillating plateau), ``contact_losses``,
    ``relief_fraction``, ``stabilizer_active_fraction``, ``max_abs_velocity`` (m/s),
    ``max_force`` (N), ``first_overshoot_pct``, ``target_lag_max`` (s: the longest delay from
    a profile edge to the trace's ``f_d`` at the level; 0 offline and in lockstep). An
    excitation run (the identification) has ``excitation: True`` and the run-wide keys only.
    """
    trace = ordered(trace)
    out = {'name': scenario.name}
    if scenario.command is not None:
        delays = onset_delays(trace, scenario)
        out['onset_delays'] = delays
        out['onset_delay_max'] = max(delays) if delays else math.nan
        out['max_abs_velocity'] = float(np.max(np.abs(trace.velocity)))
        return out
    active = trace.active
    # An excitation run (the identification, algorithms kind 'excitation') sets its own
    # commands and force levels and does not track the target: tracking metrics against it
    # would be numbers without a meaning (a first "overshoot" of 1e5 % over a 0 N target).
    excitation = _is_excitation(scenario.algorithm)
    if excitation:
        out['excitation'] = True
    plateaus = [] if excitation else plateau_metrics(trace, scenario)
    if plateaus:
        settle = [p.settling_time for p in plateaus]
        worst = max(plateaus, key=lambda p: p.oscillation)
        out.update(
            settling_time_max=(math.nan if any(math.isnan(s) for s in settle) else max(settle)),
            overshoot_max_pct=max(p.overshoot_pct for p in plateaus),
            first_overshoot_pct=plateaus[0].overshoot_pct,
            steady_rms_max=max(p.steady_rms for p in plateaus),
            steady_bias_max_abs=max(abs(p.steady_bias) for p in plateaus),
            oscillation_max=worst.oscillation,
            frequency=worst.frequency,
            target_lag_max=max(p.target_lag for p in plateaus))
    out.update(
        contact_losses=contact_losses(trace, scenario),
        relief_fraction=float(np.mean(trace.at_relief[active])) if active.any() else 0.0,
        stabilizer_active_fraction=(float(np.mean(trace.limited[active] != 0))
                                    if active.any() else 0.0),
        max_abs_velocity=float(np.max(np.abs(trace.velocity[active]))) if active.any() else 0.0,
        max_force=float(np.max(trace.f[active])) if active.any() else 0.0)
    chirp = [] if excitation else chirp_cycles(trace, scenario)
    if chirp:
        out['chirp_gain_min'] = min(c['gain'] for c in chirp)
        out['chirp_phase_min_deg'] = min(c['phase_deg'] for c in chirp)
    out['plateaus'] = [asdict(p) for p in plateaus]
    out['chirp'] = chirp
    return out
