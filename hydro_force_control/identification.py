"""
Identification of the actuator from a recorded identification run (algorithm ``'identify'``).

From one run of :mod:`hydro_force_control.excitation` as arrays (:class:`RunData`, one sample
per controller cycle; the ``identify`` tool reads them from a bag) it fits:

- the **total deadtime** ``T_d``: for each free-space pulse, the time by which the rod's steady
  motion lags the command step (the intercept of the line fitted to the steady part of the
  displacement with the rest position). For a delay followed by lags this is the delay plus
  the lags' time constants, the centroid of the command-to-velocity response: the time after
  which a command's energy has arrived on average, what the stabilizer's window ``T^_d``
  counts (eq. 36a). It is a little later than the first encoder motion (also reported);
- the **valve's effective flow**: the steady speeds ``v_i`` of the pulses at their openings
  ``u_i`` and forces ``f_i`` fitted by the quasi-static model ``Lambda(u, f)`` with the four
  main openings scaled (``s_e`` for extension: ``a_ph``, ``a_tr``; ``s_r`` for retraction:
  ``a_pr``, ``a_th``), and with the flow-gain shape of ``ActuatorParams`` (``flow_gain = g``,
  ``flow_gain_knee = 1``) only when the data need it (``g`` below 1 by more than two standard
  errors). Least squares on ``log(v_model / v_i)``: relative errors, as the goal is stated;
- the **moving mass** ``M`` (with viscosity and Coulomb friction) by linear regression of the
  force on the encoder's acceleration and speed in free space (Savitzky-Golay derivatives);
- the **contact stiffness** ``K_r`` (and the contact position) as the slope of the static
  points ``(p, f)`` at rest in contact (the press steps), where the hydraulic force equals the
  contact force;

and tunes the controller for them (:mod:`hydro_force_control.identified_controller`: the
``tune`` recommendation of ``B_x``, ``T^_d = T_d``, the ROS parameters and the params file).
:func:`sequence_lag` finds the relay's software deadtime in a recording's two command
sequences. Bad or insufficient data raise :class:`IdentificationError` with one line that says
what is missing and how to record it. No ROS, no bags, no plots (the ``identify`` tool,
``tools/identify.py``, reads the bag and writes the report).
"""

from dataclasses import dataclass, field, replace
import math
from typing import NamedTuple, Tuple

from hydro_force_control.controller import ControllerParams
from hydro_force_control.hydraulics import ActuatorParams, QuasiStaticModel
from hydro_force_control.identified_controller import tuned_controller
import numpy as np

#: Time from a pulse's first motion to its steady speed that the speed fit skips (s): the
#: ~20 Hz spool and the pressure build-up settle within it.
RISE_TIME = 0.05
#: Fewest samples of a pulse's steady window.
MIN_STEADY_SAMPLES = 5
#: A flow-gain shape is used when g + this many standard errors stays below 1.
SHAPE_SIGNIFICANCE = 2.0
#: Velocity scale of the smoothed Coulomb friction in the mass regression (m/s).
FRICTION_VELOCITY = 2.0e-3
#: The mass counts as identified when its relative standard error is below this.
MASS_MAX_RELATIVE_ERROR = 0.3


class IdentificationError(ValueError):
    """The run cannot be identified; the message says what is missing (one line)."""


@dataclass(frozen=True)
class RunData:
    """
    One identification run, one sample per controller cycle (SI units).

    ``t`` (s), the commanded ``u``, the force ``f`` from the pressures (N, by ``actuator``'s
    areas), the encoder ``position`` (m) and ``active`` (the controller ran). ``actuator`` and
    ``controller`` are the run's (the data-sheet model the identification starts from);
    ``options`` the identification algorithm's options that were set; ``software_deadtime``
    the relay's delay (s) when the recording shows it (NaN otherwise).
    """

    t: np.ndarray
    u: np.ndarray
    f: np.ndarray
    position: np.ndarray
    active: np.ndarray
    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    controller: ControllerParams = field(default_factory=ControllerParams)
    options: dict = field(default_factory=dict)
    software_deadtime: float = math.nan
    source: str = ''

    @property
    def period(self):
        """Return the control period of the run (s)."""
        return self.controller.period

    @classmethod
    def from_trace(cls, trace, scenario):
        """Return the run of a ``simulate()`` trace of an identification ``scenario``."""
        return cls(t=trace.t, u=trace.u_cmd, f=trace.f, position=trace.position,
                   active=trace.active, actuator=scenario.actuator,
                   controller=scenario.controller, options=dict(scenario.algorithm_options),
                   software_deadtime=float(scenario.deadtime), source=scenario.name)


class Estimate(NamedTuple):
    """An identified value, its standard error (same unit; NaN if unknown) and a note."""

    value: float
    sigma: float
    unit: str
    note: str = ''


class Pulse(NamedTuple):
    """
    One open-loop pulse from rest in free space and what its response gave.

    ``index`` of its first sample, opening ``u``, ``samples`` held; ``delay`` (s) of the steady
    motion's line, ``onset`` (s) to the first motion of two encoder steps, steady ``speed``
    (m/s, signed) with ``speed_sigma``, mean ``force`` (N) over the steady window; ``used``
    False when the steady window was too short (``why``). ``kind`` is ``'pulse'``, or
    ``'approach'`` for the slow approach to contact (a speed at a tiny opening, no delay).
    """

    index: int
    u: float
    samples: int
    delay: float
    onset: float
    speed: float
    speed_sigma: float
    force: float
    window: Tuple[int, int]
    used: bool
    why: str = ''
    kind: str = 'pulse'


class FlowFit(NamedTuple):
    """
    The valve's identified effective flow.

    ``scale_extend`` (``s_e``) multiplies ``a_ph`` and ``a_tr``, ``scale_retract`` (``s_r``)
    ``a_pr`` and ``a_th``; ``flow_gain`` is ``g`` (1 when the data do not need a shape);
    ``sigma`` the standard errors in that order; ``shape_fit`` the ``(s_e, s_r, g)`` of the fit
    with the shape and its sigmas (kept for the report even when not used); ``residuals`` the
    relative speed errors of the points (model / measured - 1).
    """

    scale_extend: float
    scale_retract: float
    flow_gain: float
    sigma: Tuple[float, float, float]
    shape_fit: Tuple[Tuple[float, float, float], Tuple[float, float, float]]
    residuals: Tuple[float, ...]
    shaped: bool


class ContactPoint(NamedTuple):
    """A static point in contact: mean position (m) and force (N), the previous move's sign."""

    index: int
    position: float
    force: float
    direction: int


@dataclass(frozen=True)
class Identification:
    """Everything :func:`identify` found; ``actuator`` and ``controller`` are the tuned ones."""

    deadtime: Estimate
    onset_delay: Estimate
    software_deadtime: float
    flow: FlowFit
    mass: Estimate
    viscosity: Estimate
    friction: Estimate
    mass_identified: bool
    stiffness: Estimate
    contact_position: Estimate
    proxy_viscosity: float
    crossover_frequency: float
    actuator: ActuatorParams
    controller: ControllerParams
    pulses: Tuple[Pulse, ...]
    points: Tuple[ContactPoint, ...]
    contact_index: int
    resolution: float
    notes: Tuple[str, ...] = ()
    run_actuator: ActuatorParams = field(default_factory=ActuatorParams)


# --------------------------------------------------------------------------- segmentation
def _option(data, name, default):
    value = data.options.get(name, default)
    return float(value) if isinstance(value, (int, float)) and math.isfinite(value) else default


def encoder_resolution(position):
    """Return the encoder step (m): the smallest non-zero change of ``position`` (1 nm floor)."""
    steps = np.abs(np.diff(np.asarray(position, dtype=float)))
    steps = steps[steps > 1e-9]
    return float(np.min(steps)) if len(steps) else 1e-9


def command_runs(u, active, tail=False):
    """
    Return ``(start, samples)`` of every run of one constant non-zero command from rest.

    A run starts after a zero command and ends before one, all inside the active part
    (with ``tail``, a last run may also end at another command: the approach that follows
    the pulses); saturated commands (|u| >= 1) are not open-loop pulses and are left out.
    """
    u = np.asarray(u, dtype=float)
    active = np.asarray(active, dtype=bool)
    runs = []
    n = len(u)
    k = 1
    while k < n:
        if u[k] != 0.0 and u[k - 1] == 0.0 and active[k] and abs(u[k]) < 1.0:
            j = k
            while j < n and u[j] == u[k] and active[j]:
                j += 1
            if j < n and (u[j] == 0.0 or tail):
                runs.append((k, j - k))
            k = j
        else:
            k += 1
    return runs


def contact_start(data):
    """
    Return the index where contact begins (len(t) if never), and the force at rest (N).

    Contact: the force stays above the rest force plus the mean of the run's ``contact_force``
    and ``force_low`` for half a second, which a free-space pulse (shorter, and with only
    friction to push against) does not do.
    """
    active = np.nonzero(data.active)[0]
    if len(active) == 0:
        raise IdentificationError('the controller never ran (no active cycle): the recording '
                                  'holds no identification run')
    first = active[0]
    settle = max(1, int(round(0.3 / data.period)))
    f_rest = float(np.median(data.f[first:first + settle]))
    threshold = f_rest + 0.5 * (_option(data, 'contact_force', 60.0)
                                + _option(data, 'force_low', 200.0))
    above = (data.f > threshold) & data.active
    need = max(1, int(round(0.5 / data.period)))
    run = 0
    for k in range(first, len(above)):
        run = run + 1 if above[k] else 0
        if run >= need:
            return k - need + 1, f_rest
    return len(data.t), f_rest


def measure_pulse(data, start, samples, end, resolution):
    """
    Return the :class:`Pulse` of the run ``(start, samples)``; its response ends at ``end``.

    The displacement from the rest position at ``start`` is fitted by a line over the steady
    window (from ``RISE_TIME`` after the first motion of two encoder steps, for as many
    samples as the command lasted); the line's intercept with zero is the delay.
    """
    t, pos, u = data.t, data.position, float(data.u[start])
    sign = math.copysign(1.0, u)
    d = (pos[start:end] - pos[start]) * sign
    tt = t[start:end] - t[start]
    moved = np.nonzero(d > 2.0 * resolution)[0]
    nan = math.nan
    if len(moved) == 0:
        return Pulse(start, u, samples, nan, nan, nan, nan, nan, (start, start), False,
                     'no motion')
    j1 = int(moved[0])
    onset = float(tt[j1])
    a = j1 + int(math.ceil(RISE_TIME / data.period - 1e-9))
    b = min(j1 + samples, len(d))
    if b - a < MIN_STEADY_SAMPLES:
        return Pulse(start, u, samples, nan, onset, nan, nan, nan, (start + a, start + b),
                     False, 'steady window too short')
    x, y = tt[a:b], d[a:b]
    (slope, icpt), cov = np.polyfit(x, y, 1, cov=True) if b - a > 3 else (
        np.polyfit(x, y, 1), np.full((2, 2), np.nan))
    if not slope > 0.0:
        return Pulse(start, u, samples, nan, onset, nan, nan, nan, (start + a, start + b),
                     False, 'no steady motion')
    force = float(np.mean(data.f[start + a:start + b]))
    return Pulse(start, u, samples, float(-icpt / slope), onset, float(sign * slope),
                 float(math.sqrt(max(cov[0, 0], 0.0))), force, (start + a, start + b), True)


def free_pulses(data, contact_index, resolution):
    """
    Return the :class:`Pulse` of every open-loop pulse in free space, then the approach's.

    The approach is the last run from rest that starts before the contact; the pulses (and
    the return moves, the same openings) are the runs before it with at least
    ``amplitude_min``. The approach (:func:`approach_speed`) adds the speed at its tiny
    opening, which pins the flow gain where the controller works (the press steps' openings
    are in contact: not used).
    """
    smallest = 0.999 * _option(data, 'amplitude_min', 0.02)
    runs = [r for r in command_runs(data.u, data.active, tail=True) if r[0] < contact_index]
    if not runs:
        return []
    approach = runs.pop()
    runs = [r for r in runs if abs(data.u[r[0]]) >= smallest]
    pulses = []
    for i, (start, samples) in enumerate(runs):
        end = runs[i + 1][0] if i + 1 < len(runs) else approach[0]
        pulses.append(measure_pulse(data, start, samples, end, resolution))
    slow = approach_speed(data, approach, resolution)
    return pulses + ([slow] if slow is not None else [])


#: Time from the approach's first motion to the start of its speed window (s): its tiny
#: opening builds the pressures slowly.
APPROACH_SETTLE = 0.3


def approach_speed(data, run, resolution):
    """
    Return the approach ``run = (start, samples)`` as a :class:`Pulse` (kind ``'approach'``).

    Its speed is fitted from ``APPROACH_SETTLE`` after its first motion until the force rises
    by half the run's ``contact_force`` (the contact), over at least 20 samples; None when
    the run is no extension or too short for that.
    """
    k, samples = run
    j = k + samples
    u = float(data.u[k])
    if u <= 0.0:
        return None
    d = data.position[k:j] - data.position[k]
    moved = np.nonzero(d > 2.0 * resolution)[0]
    if len(moved) == 0:
        return None
    a = int(moved[0]) + int(round(APPROACH_SETTLE / data.period))
    if a + 20 >= samples:
        return None
    f = data.f[k:j]
    rise = np.nonzero(f[a:] > np.median(f[a:a + 20])
                      + 0.5 * _option(data, 'contact_force', 60.0))[0]
    b = a + int(rise[0]) if len(rise) else samples
    if b - a < 20:
        return None
    tt = data.t[k:j] - data.t[k]
    (slope, _), cov = np.polyfit(tt[a:b], d[a:b], 1, cov=True)
    if not slope > 0.0:
        return None
    return Pulse(k, u, samples, math.nan, float(tt[int(moved[0])]), float(slope),
                 float(math.sqrt(max(cov[0, 0], 0.0))), float(np.mean(f[a:b])),
                 (k + a, k + b), True, kind='approach')


# --------------------------------------------------------------------------- flow
def scaled_actuator(base, scale_extend, scale_retract, flow_gain, knee=1.0):
    """Return ``base`` with the main openings scaled per direction and the flow-gain shape."""
    return replace(base, a_ph=base.a_ph * scale_extend, a_tr=base.a_tr * scale_extend,
                   a_pr=base.a_pr * scale_retract, a_th=base.a_th * scale_retract,
                   flow_gain=float(flow_gain), flow_gain_knee=float(knee))


def model_speed(model, u, f):
    """Return the quasi-static speed ``Lambda(u, f)`` (m/s), NaN where it is not one speed."""
    span = model.lam(u, f)
    if span is None or span[0] != span[1] or not math.isfinite(span[0]):
        return math.nan
    return span[0]


def _flow_residuals(x, base, points, shaped):
    s_e, s_r = x[0], x[1]
    g = x[2] if shaped else 1.0
    model = QuasiStaticModel(scaled_actuator(base, s_e, s_r, g))
    out = []
    for u, f, v in points:
        vm = model_speed(model, u, f)
        # A model that cannot move at all there is as wrong as a 100x too slow one.
        out.append(math.log(max(abs(vm), 1e-2 * abs(v)) / abs(v)) if vm * v > 0.0 else
                   math.log(1e-2))
    return np.array(out)


def _sigmas(result, n_params):
    n = len(result.fun)
    dof = max(n - n_params, 1)
    s2 = float(np.sum(result.fun ** 2)) / dof
    try:
        cov = np.linalg.inv(result.jac.T @ result.jac) * s2
        return tuple(float(math.sqrt(max(c, 0.0))) for c in np.diag(cov))
    except np.linalg.LinAlgError:
        return (math.inf,) * n_params


def fit_flow(pulses, base):
    """
    Return the :class:`FlowFit` of the used pulses' ``(u, f, v)`` on the model of ``base``.

    Needs two pulses per direction (one for the scale, one more to see the error).
    """
    from scipy.optimize import least_squares
    points = [(p.u, p.force, p.speed) for p in pulses if p.used]
    ext = sum(1 for u, _, _ in points if u > 0.0)
    ret = len(points) - ext
    if ext < 2 or ret < 2:
        raise IdentificationError(
            f'{ext} extending and {ret} retracting free-space pulses with a steady speed; '
            'need at least 2 of each: record the whole identification run '
            "(algorithm 'identify', config/scenarios/identify.yaml) with enough free stroke "
            'behind the start (option travel)')
    plain = least_squares(_flow_residuals, [1.0, 1.0], args=(base, points, False),
                          bounds=([0.01, 0.01], [100.0, 100.0]))
    plain_sigma = _sigmas(plain, 2)
    shaped = least_squares(_flow_residuals, [1.0, 1.0, 0.5], args=(base, points, True),
                           bounds=([0.01, 0.01, 0.01], [100.0, 100.0, 1.0]))
    shaped_sigma = _sigmas(shaped, 3)
    use_shape = shaped.x[2] + SHAPE_SIGNIFICANCE * shaped_sigma[2] < 1.0
    if use_shape:
        x, sigma = tuple(float(v) for v in shaped.x), shaped_sigma
        residuals = shaped.fun
    else:
        x, sigma = (float(plain.x[0]), float(plain.x[1]), 1.0), plain_sigma + (0.0,)
        residuals = plain.fun
    return FlowFit(x[0], x[1], x[2], tuple(sigma),
                   (tuple(float(v) for v in shaped.x), tuple(shaped_sigma)),
                   tuple(float(math.expm1(r)) for r in residuals), bool(use_shape))


# --------------------------------------------------------------------------- mass
def fit_mass(data, pulses):
    """
    Return ``(M, B, F_c)`` as :class:`Estimate` from the free-space pulses' responses.

    ``f = M a + B v + F_c tanh(v / FRICTION_VELOCITY) + c`` by least squares over the samples
    from each pulse's start to its steady window's end; ``v`` and ``a`` are Savitzky-Golay
    derivatives (7 samples, cubic) of the encoder position.
    """
    from scipy.signal import savgol_filter
    T = data.period
    rows, ys = [], []
    for p in pulses:
        if not p.used or p.kind != 'pulse':
            continue
        lo, hi = p.index, min(p.window[1] + int(round(0.1 / T)), len(data.t))
        if hi - lo < 9:
            continue
        x = data.position[lo:hi]
        v = savgol_filter(x, 7, 3, deriv=1, delta=T)
        a = savgol_filter(x, 7, 3, deriv=2, delta=T)
        keep = slice(3, hi - lo - 3)   # the filter's edges extrapolate
        for ai, vi, fi in zip(a[keep], v[keep], data.f[lo:hi][keep]):
            rows.append((ai, vi, math.tanh(vi / FRICTION_VELOCITY), 1.0))
            ys.append(fi)
    if len(rows) < 8:
        nan = math.nan
        return (Estimate(nan, nan, 'kg', 'too few samples'), Estimate(nan, nan, 'N s/m'),
                Estimate(nan, nan, 'N'))
    A, y = np.array(rows), np.array(ys)
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    resid = y - A @ coef
    dof = max(len(y) - 4, 1)
    try:
        cov = np.linalg.inv(A.T @ A) * float(resid @ resid) / dof
        sig = np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        sig = np.full(4, math.inf)
    rms = float(np.sqrt(np.mean(resid ** 2)))
    return (Estimate(float(coef[0]), float(sig[0]), 'kg', f'force residual RMS {rms:.1f} N'),
            Estimate(float(coef[1]), float(sig[1]), 'N s/m'),
            Estimate(float(coef[2]), float(sig[2]), 'N'))


# --------------------------------------------------------------------------- stiffness
def contact_points(data, contact_index, resolution, f_rest):
    """
    Return the static :class:`ContactPoint` of the rests in contact after ``contact_index``.

    A rest is a run of ``u = 0`` of at least ``still_time``; its point is the mean over its
    last ``still_time`` if the rod stood still there as the run judged it (moved at most
    ``still_speed`` times ``still_time``, plus two encoder steps): quasi-static, so the
    hydraulic force is the contact force on the environment's line. Rests at the rest force
    (after the release) are not in contact.
    """
    T = data.period
    still_time = _option(data, 'still_time', 0.2)
    n_still = max(3, int(round(still_time / T)))
    still = _option(data, 'still_speed', 2.5e-4) * still_time + 2.0 * resolution
    threshold = f_rest + _option(data, 'contact_force', 60.0)
    u = data.u
    points = []
    k = contact_index
    n = len(u)
    while k < n:
        if u[k] == 0.0 and data.active[k]:
            j = k
            while j < n and u[j] == 0.0 and data.active[j]:
                j += 1
            if j - k >= n_still:
                lo = j - n_still
                pos, frc = data.position[lo:j], data.f[lo:j]
                if np.ptp(pos) <= still + 1e-12 and np.mean(frc) > threshold:
                    before = u[k - 1] if k > 0 else 0.0
                    points.append(ContactPoint(lo, float(np.mean(pos)), float(np.mean(frc)),
                                               int(math.copysign(1, before)) if before else 0))
            k = j
        else:
            k += 1
    return points


def fit_stiffness(points):
    """
    Return ``(K_r, p_0)`` as :class:`Estimate`: the line ``f = K_r (p - p_0)`` through points.

    With points after moves of both signs and at least four points, a term ``F d`` (``d`` the
    move's sign) absorbs static friction, which holds the rod on either side of equilibrium.
    """
    if len(points) < 3:
        raise IdentificationError(
            f'{len(points)} static contact points (need 3): the recording has no complete '
            "press steps; record the whole identification run (algorithm 'identify') up to "
            "its phase 'done', in contact with the environment")
    p = np.array([c.position for c in points])
    f = np.array([c.force for c in points])
    d = np.array([c.direction for c in points], dtype=float)
    if np.ptp(f) < 50.0:
        raise IdentificationError(
            f'the static contact points span only {np.ptp(f):.0f} N (need 50 N): the press '
            'steps did not reach their levels; raise force_high or the run duration')
    both = len(points) >= 4 and np.any(d > 0) and np.any(d < 0)
    cols = [p - p.mean(), np.ones_like(p)] + ([d] if both else [])
    A = np.column_stack(cols)
    coef, *_ = np.linalg.lstsq(A, f, rcond=None)
    resid = f - A @ coef
    dof = max(len(f) - A.shape[1], 1)
    s2 = float(resid @ resid) / dof
    cov = np.linalg.pinv(A.T @ A) * s2
    k, c = float(coef[0]), float(coef[1])
    if not k > 0.0:
        raise IdentificationError(f'the contact points give a stiffness of {k:.3g} N/m: no '
                                  'elastic contact was pressed')
    sig_k = float(math.sqrt(max(cov[0, 0], 0.0)))
    p0 = float(p.mean() - c / k)
    sig_p0 = float(math.sqrt(max(cov[1, 1], 0.0))) / k
    note = f'{len(points)} points, residual RMS {math.sqrt(s2):.1f} N' + (
        f', static friction {coef[2]:.1f} N' if both else '')
    return Estimate(k, sig_k, 'N/m', note), Estimate(p0, sig_p0, 'm')


# --------------------------------------------------------------------------- the whole fit
def identify(data):
    """Return the :class:`Identification` of ``data``; :class:`IdentificationError` if unfit."""
    notes = []
    if len(data.t) < 10:
        raise IdentificationError(f'the recording has {len(data.t)} controller cycles: too '
                                  'short for an identification run')
    resolution = encoder_resolution(data.position)
    contact_index, f_rest = contact_start(data)
    pulses = free_pulses(data, contact_index, resolution)
    if not pulses:
        raise IdentificationError(
            'no open-loop pulses from rest in the recording: it is not an identification run; '
            "record one with algorithm 'identify' (config/scenarios/identify.yaml)")
    used = [p for p in pulses if p.used]
    if not used:
        raise IdentificationError(
            f'{len(pulses)} pulses, none with a steady speed ({pulses[0].why}): lengthen '
            'the pulses (options pulse_time, pulse_travel)')
    flow = fit_flow(used, data.actuator)
    timed = [p for p in used if p.kind == 'pulse']
    delays = np.array([p.delay for p in timed])
    onsets = np.array([p.onset for p in timed])
    n = len(delays)
    deadtime = Estimate(float(np.mean(delays)), float(np.std(delays, ddof=1) / math.sqrt(n))
                        if n > 1 else math.nan, 's',
                        f'{n} pulses, spread (std) {1e3 * np.std(delays):.1f} ms')
    onset = Estimate(float(np.mean(onsets)), float(np.std(onsets, ddof=1) / math.sqrt(n))
                     if n > 1 else math.nan, 's', 'first motion of two encoder steps')
    if contact_index >= len(data.t):
        raise IdentificationError(
            'the recording never reaches contact (no sustained force rise): record the run '
            'up to its press steps, with the environment within approach_travel of the '
            'start position')
    points = contact_points(data, contact_index, resolution, f_rest)
    stiffness, p0 = fit_stiffness(points)
    mass, visc, fric = fit_mass(data, used)
    mass_ok = (math.isfinite(mass.value) and mass.value > 0.0
               and mass.sigma < MASS_MAX_RELATIVE_ERROR * mass.value)
    mass_value = mass.value if mass_ok else data.controller.estimated_mass
    if not mass_ok:
        notes.append(f'the moving mass is not identifiable from this run ({mass.value:.3g} '
                     f'+- {mass.sigma:.2g} kg); estimated_mass keeps the recorded '
                     f'{data.controller.estimated_mass:g} kg')
    actuator = scaled_actuator(data.actuator, flow.scale_extend, flow.scale_retract,
                               flow.flow_gain)
    controller, rec = tuned_controller(data.controller, deadtime.value, stiffness.value,
                                       mass_value)
    return Identification(
        deadtime=deadtime, onset_delay=onset, software_deadtime=float(data.software_deadtime),
        flow=flow, mass=mass, viscosity=visc, friction=fric, mass_identified=mass_ok,
        stiffness=stiffness, contact_position=p0, proxy_viscosity=rec.B_x,
        crossover_frequency=rec.crossover_frequency, actuator=actuator,
        controller=controller, pulses=tuple(pulses), points=tuple(points),
        contact_index=int(contact_index), resolution=resolution, notes=tuple(notes),
        run_actuator=data.actuator)


# --------------------------------------------------------------------------- the recording
def sequence_lag(commands, delayed, max_lag=1000):
    """
    Return the whole number of messages by which ``delayed`` repeats ``commands`` (or None).

    A lockstep relay forwards one command per command received, ``deadtime / period``
    messages late: the lag that makes the two sequences agree the most (over the commands
    that are not zero) is that delay in samples.
    """
    a = np.asarray(commands, dtype=float)
    b = np.asarray(delayed, dtype=float)
    best, best_score = None, 0
    for lag in range(0, min(max_lag, len(b) - 1) + 1):
        n = min(len(a), len(b) - lag)
        if n <= 0:
            break
        x, y = a[:n], b[lag:lag + n]
        nonzero = x != 0.0
        if not np.any(nonzero):
            continue
        score = int(np.count_nonzero(x[nonzero] == y[nonzero]))
        if score > best_score:
            best, best_score = lag, score
    if best is None or best_score < 0.9 * np.count_nonzero(a[:len(b) - best] != 0.0):
        return None
    return best
