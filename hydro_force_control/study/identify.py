"""
Identification of the actuator from a recorded identification run (algorithm ``'identify'``).

From one run of :mod:`hydro_force_control.excitation` as arrays (:class:`RunData`, one sample
per controller cycle; ``tools/identify.py`` reads them from a bag) it fits:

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

and recommends, with :func:`hydro_force_control.analysis.recommend` (what ``tune`` prints),
the proxy viscosity ``B_x`` for the identified ``T_d``, ``K_r`` and ``M``, with ``T^_d = T_d``.
:func:`controller_values` turns the result into the controller's ROS parameters. Bad or
insufficient data raise :class:`IdentificationError` with one line that says what is missing
and how to record it. No ROS, no bags; matplotlib only for the plots (lazily).
"""

from dataclasses import dataclass, field, replace
import math
from typing import NamedTuple, Tuple

from hydro_force_control import analysis
from hydro_force_control.controller import ControllerParams
from hydro_force_control.hydraulics import ActuatorParams, QuasiStaticModel
from hydro_force_control.text import markdown_table
import numpy as np

#: Time from a pulse's first motion to its steady speed that the speed fit skips (s): the
#: ~20 Hz spool and the pressure build-up settle within it.
RISE_TIME = 0.05
#: Fewest samples of a pulse's steady window.
MIN_STEADY_SAMPLES = 5
#: Phase margin of the B_x recommendation (deg; docs/tuning.md: 45-60).
PHASE_MARGIN_DEG = 45.0
#: A flow-gain shape is used when g + this many standard errors stays below 1.
SHAPE_SIGNIFICANCE = 2.0
#: Velocity scale of the smoothed Coulomb friction in the mass regression (m/s).
FRICTION_VELOCITY = 2.0e-3
#: The mass counts as identified when its relative standard error is below this.
MASS_MAX_RELATIVE_ERROR = 0.3
#: Parameters the identified controller file leaves out: the run's wiring, and options of
#: the identification algorithm (they are not parameters of the paper's controller).
WIRING = ('algorithm', 'lockstep', 'target_scenario', 'use_sim_time',
          'start_type_description_service')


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
def tuned_controller(base, deadtime, stiffness, mass, hydraulic_stiffness=None):
    """
    Return ``(ControllerParams, recommendation)``: ``base`` tuned for the identified values.

    ``T^_d`` = ``deadtime``, ``K^_r`` = ``stiffness``, ``M^`` = ``mass``, the stabilizer on,
    and ``B_x`` the smallest proxy viscosity with ``PHASE_MARGIN_DEG`` at the deadtime plus
    half a control period (the zero-order hold of the sampled controller delays by ``T / 2``
    on average, which matters at short deadtimes): ``analysis.recommend``, what ``tune``
    prints, with ``W_0`` (default ``tune``'s) and the plant viscosity of ``tune``.
    """
    rig = analysis.PAPER_RIG
    w0 = rig['W_0'] if hydraulic_stiffness is None else hydraulic_stiffness
    rec = analysis.recommend(deadtime + 0.5 * base.period, PHASE_MARGIN_DEG,
                             M=max(mass, 1e-3), B=rig['B'], M_x=base.proxy_mass,
                             K_r=stiffness, W_0=w0)
    params = replace(base, estimated_deadtime=float(min(deadtime, 10.0)),
                     estimated_stiffness=float(stiffness), estimated_mass=float(max(mass, 0.0)),
                     proxy_viscosity=float(rec.B_x), stabilizer_enabled=True)
    return params, rec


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


def controller_values(ident, recorded=None):
    """
    Return the identified controller's ROS parameters (``{name: value}``).

    The recorded parameters of the run (``recorded``, ROS names) are kept except the run's
    wiring (:data:`WIRING`); the algorithm options the run had set (``identify.*``) become
    NaN, "not set", so that the file also applies over the run's recorded parameters
    (``bag replay --params``); the identified values replace theirs and ``algorithm`` is
    ``'paper'``, so the file runs the paper's controller (eq. 36).
    """
    from dataclasses import fields
    out = {}
    for name, value in (recorded or {}).items():
        if name in WIRING:
            continue
        if '.' in name and not name.startswith('actuator.'):
            out[name] = math.nan        # an algorithm option of the run: not set
            continue
        out[name] = value
    for f in fields(ident.controller):
        out[f.name] = getattr(ident.controller, f.name)
    for f in fields(ident.actuator):
        out[f'actuator.{f.name}'] = getattr(ident.actuator, f.name)
    out['algorithm'] = 'paper'
    return out


def params_file_text(values, node='controller'):
    """
    Return ``values`` as a ROS params file; NaN (an unset option) is written ``.nan``.

    Floats keep their exact value; ``rcl`` and the package's YAML readers read ``.nan`` as
    the NaN that means "not set" for an algorithm option.
    """
    import yaml
    return yaml.safe_dump({node: {'ros__parameters': dict(sorted(values.items()))}},
                          sort_keys=False)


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


# --------------------------------------------------------------------------- report
def _fmt(value, sigma, scale=1.0, digits=4):
    if not math.isfinite(value):
        return 'n/a', ''
    s = f'{value * scale:.{digits}g}'
    return s, (f'{sigma * scale:.2g}' if math.isfinite(sigma) else '')


def report_markdown(ident, data, images=(), notes=()):
    """Return ``report.md``: the estimates with their errors, residuals, tune and plots."""
    c = ident.controller
    fl = ident.flow
    rows = []

    def add(name, est, scale=1.0, unit=None, note=None):
        v, s = _fmt(est.value, est.sigma, scale)
        rows.append((name, v, s, unit if unit is not None else est.unit,
                     note if note is not None else est.note))

    add('total deadtime T_d (mean delay of the motion)', ident.deadtime)
    add('first motion after a command (two encoder steps)', ident.onset_delay)
    if math.isfinite(ident.software_deadtime):
        rows.append(('of T_d: software (relay)', f'{ident.software_deadtime:.4g}', '', 's',
                     'from the delayed command'))
        machine = ident.deadtime.value - ident.software_deadtime
        rows.append(('of T_d: the machine', f'{machine:.4g}', '', 's', 'T_d minus the relay'))
    (s_e, s_r, g), (ss_e, ss_r, ss_g) = (fl.scale_extend, fl.scale_retract, fl.flow_gain), \
        fl.sigma
    rows.append(('valve openings, extending (x a_ph, a_tr)', f'{s_e:.4g}', f'{ss_e:.2g}', '',
                 'effective / data sheet'))
    rows.append(('valve openings, retracting (x a_pr, a_th)', f'{s_r:.4g}', f'{ss_r:.2g}', '',
                 'effective / data sheet'))
    (x_e, x_r, x_g), (sx_e, sx_r, sx_g) = fl.shape_fit
    rows.append(('flow gain g at small openings (flow_gain)', f'{g:.4g}',
                 f'{ss_g:.2g}' if fl.shaped else '', '',
                 'used: the data need it' if fl.shaped else
                 f'not used: the fit with a shape gives g = {x_g:.3g} +- {sx_g:.2g}'))
    add('contact stiffness K_r', ident.stiffness)
    add('contact position p_0', ident.contact_position, 1e3, 'mm')
    add('moving mass M', ident.mass, note=('used' if ident.mass_identified else
                                           'not identifiable: the recorded value is kept')
        + f'; {ident.mass.note}')
    add('viscosity B (free space)', ident.viscosity)
    add('Coulomb friction F_c (free space)', ident.friction)
    lines = [f'# Identification of {data.source or "a recording"}', '',
             "Estimates with their standard errors (1 sigma, from the fits' residuals; the "
             "deadtime's from the spread over the pulses). How each is measured: "
             '`hydro_force_control/study/identify.py` and docs/identify.md.', '',
             markdown_table(('quantity', 'estimate', '+-', 'unit', 'note'), rows), '']
    lines += ['## The tuned controller (`controller.yaml`)', '',
              f'`tune --deadtime {ident.deadtime.value:.3g} --stiffness '
              f'{ident.stiffness.value:.4g} --mass {c.estimated_mass:.3g}` recommends '
              f'`proxy_viscosity` B_x = {ident.proxy_viscosity:.4g} N s/m for '
              f'{PHASE_MARGIN_DEG:g} deg of phase margin (crossover '
              f'{ident.crossover_frequency:.3g} rad/s), with `estimated_deadtime` T^_d = '
              f'{c.estimated_deadtime:.4g} s, `estimated_stiffness` K^_r = '
              f'{c.estimated_stiffness:.4g} N/m, `estimated_mass` M^ = '
              f'{c.estimated_mass:.4g} kg and the stabilizer on (eq. 36). The valve model '
              '(`actuator.*`) has the identified openings and flow gain: Theta_s then asks '
              "for the opening that really gives the proxy's velocity.", '']
    pts = list(ident.pulses)
    prow = []
    model = QuasiStaticModel(ident.actuator)
    sheet = QuasiStaticModel(ident.run_actuator)
    used = [p for p in pts if p.used]
    res = dict(zip([p.index for p in used], fl.residuals))
    for p in pts:
        if not p.used:
            prow.append((f'{p.u:+.4g}', f'{1e3 * p.onset:.1f}' if math.isfinite(p.onset)
                         else '', '', '', '', '', '', p.why))
            continue
        vm, vs = model_speed(model, p.u, p.force), model_speed(sheet, p.u, p.force)
        prow.append((f'{p.u:+.4g}', f'{1e3 * p.onset:.1f}',
                     f'{1e3 * p.delay:.1f}' if p.kind == 'pulse' else 'approach',
                     f'{p.force:.1f}', f'{1e3 * p.speed:.2f}', f'{1e3 * vm:.2f}',
                     f'{100.0 * res[p.index]:+.1f}', f'data sheet {1e3 * vs:.2f} mm/s'))
    lines += ['## Free-space pulses and the flow fit', '',
              'Each pulse from rest: first motion and delay of the steady motion after the '
              'command, mean force and steady speed over the steady window, the identified '
              "model's speed at that opening and force, and its error (the fit's residual).",
              '', markdown_table(('u', 'first motion (ms)', 'delay (ms)', 'force (N)',
                                  'speed (mm/s)', 'model (mm/s)', 'error (%)', 'note'), prow),
              '']
    rms = math.sqrt(sum(r * r for r in fl.residuals) / len(fl.residuals))
    lines += [f'Flow fit: relative speed residual RMS {100 * rms:.1f} %, largest '
              f'{100 * max(abs(r) for r in fl.residuals):.1f} %.', '']
    k, p0 = ident.stiffness.value, ident.contact_position.value
    crow = [(f'{1e3 * p.position:.4f}', f'{p.force:.1f}',
             f'{p.force - k * (p.position - p0):+.1f}',
             {1: 'press', -1: 'release', 0: ''}[p.direction]) for p in ident.points]
    lines += ['## Static contact points and the stiffness fit', '',
              markdown_table(('position (mm)', 'force (N)', 'residual (N)', 'after'), crow), '']
    if notes or ident.notes:
        lines += ['## Notes', ''] + [f'- {n}' for n in list(notes) + list(ident.notes)] + ['']
    if images:
        lines += ['## Measured and model', '']
        titles = {'run.png': 'The run: command, position and force',
                  'flow.png': 'Steady speed against opening: measured, identified model, '
                  'data sheet',
                  'pulses.png': 'Pulse responses: measured displacement and the model '
                  '(identified delay and speed)',
                  'contact.png': 'Static contact points and the fitted line'}
        for name in images:
            lines += [f'![{titles.get(name, name)}]({name})', '']
    lines += ['## Use it', '',
              '```bash',
              'ros2 run hydro_force_control controller --ros-args --params-file controller.yaml',
              'bag replay <a bag> --params controller.yaml --out replayed   # what it would do',
              '```', '']
    return '\n'.join(lines)


def plot_identification(ident, data, out_dir):
    """Write the report's plots into ``out_dir``; return their file names."""
    from pathlib import Path
    from hydro_force_control.plotting import pyplot
    plt = pyplot()
    out = Path(out_dir)
    names = []
    active = np.nonzero(data.active)[0]
    t0 = data.t[active[0]] if len(active) else 0.0
    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    ax[0].plot(data.t - t0, data.u)
    ax[0].set_ylabel('u')
    ax[1].plot(data.t - t0, 1e3 * data.position)
    ax[1].set_ylabel('position (mm)')
    ax[2].plot(data.t - t0, data.f)
    ax[2].set_ylabel('force (N)')
    ax[2].set_xlabel('time since activation (s)')
    for a in ax:
        a.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / 'run.png', dpi=90)
    plt.close(fig)
    names.append('run.png')

    used = [p for p in ident.pulses if p.used]
    model = QuasiStaticModel(ident.actuator)
    sheet = QuasiStaticModel(ident.run_actuator)
    fig, ax = plt.subplots(figsize=(7, 5))
    top = max(abs(p.u) for p in used)
    for sign in (-1.0, 1.0):
        us = sign * np.linspace(0.002, 1.2 * top, 60)
        forces = [p.force for p in used if p.u * sign > 0]
        f_mean = float(np.mean(forces)) if forces else 0.0
        label = ' (f = {:.0f} N)'.format(f_mean)
        ax.plot(us, [1e3 * model_speed(model, u, f_mean) for u in us], 'C0',
                label='identified model' + label if sign > 0 else None)
        ax.plot(us, [1e3 * model_speed(sheet, u, f_mean) for u in us], 'C1--',
                label='data-sheet model' + label if sign > 0 else None)
    ax.plot([p.u for p in used], [1e3 * p.speed for p in used], 'ko', label='measured')
    ax.set_xlabel('u')
    ax.set_ylabel('steady speed (mm/s)')
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize='small')
    fig.tight_layout()
    fig.savefig(out / 'flow.png', dpi=90)
    plt.close(fig)
    names.append('flow.png')

    fig, ax = plt.subplots(figsize=(8, 5))
    T = data.period
    for i, p in enumerate(u for u in used if u.kind == 'pulse'):
        lo, hi = p.index, min(p.window[1] + int(round(0.1 / T)), len(data.t))
        tt = data.t[lo:hi] - data.t[lo]
        d = 1e3 * (data.position[lo:hi] - data.position[lo])
        line, = ax.plot(tt, d, '.', ms=3)
        vm = model_speed(model, p.u, p.force)
        m = 1e3 * vm * np.clip(tt - ident.deadtime.value, 0.0, p.samples * T)
        ax.plot(tt, m, '-', color=line.get_color(), lw=0.8)
    ax.set_xlabel('time since the command step (s)')
    ax.set_ylabel('displacement (mm)')
    ax.set_title('dots: measured; lines: identified model (speed after T_d)')
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / 'pulses.png', dpi=90)
    plt.close(fig)
    names.append('pulses.png')

    fig, ax = plt.subplots(figsize=(7, 5))
    ps = np.array([p.position for p in ident.points])
    fs = np.array([p.force for p in ident.points])
    k, p0 = ident.stiffness.value, ident.contact_position.value
    ax.plot(1e3 * ps, fs, 'ko', label='static points')
    xs = np.linspace(min(ps.min(), p0), ps.max(), 20)
    ax.plot(1e3 * xs, k * (xs - p0), 'C0', label=f'K_r = {k:.4g} N/m')
    ax.set_xlabel('position (mm)')
    ax.set_ylabel('force (N)')
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / 'contact.png', dpi=90)
    plt.close(fig)
    names.append('contact.png')
    return names


# --------------------------------------------------------------------------- simulated plants
#: The ranges of the issue's goals: flow gain, transport delay (s), software deadtime (s),
#: contact stiffness (N/m, log-uniform), Coulomb friction (N), entrained air.
RANDOM_RANGES = {'flow_gain': (0.2, 1.0), 'transport_delay': (0.01, 0.1),
                 'software_deadtime': (0.0, 0.6), 'environment_stiffness': (1e5, 2e6),
                 'coulomb_friction': (0.0, 100.0), 'air_fraction': (0.0, 0.02)}


def random_plant(rng, base=None, period=0.01):
    """
    Return ``(PlantParams, software deadtime s)`` drawn from :data:`RANDOM_RANGES`.

    ``base`` (default the ``paper_lab`` preset on rubber) supplies every other field; the
    Stribeck peak equals the Coulomb level (no hump), the software deadtime is a whole number
    of ``period`` (the offline loop delays by samples), the sensor noise gets its own seed.
    """
    from hydro_force_control.sim.plant import PlantParams
    r = RANDOM_RANGES
    base = base if base is not None else PlantParams.preset('paper_lab', environment='rubber')
    friction = float(rng.uniform(*r['coulomb_friction']))
    lo, hi = np.log(r['environment_stiffness'])
    plant = replace(base, flow_gain=float(rng.uniform(*r['flow_gain'])),
                    transport_delay=float(rng.uniform(*r['transport_delay'])),
                    environment_stiffness=float(np.exp(rng.uniform(lo, hi))),
                    coulomb_friction=friction, stribeck_friction=friction,
                    air_fraction=float(rng.uniform(*r['air_fraction'])),
                    noise_seed=int(rng.integers(0, 2 ** 31)))
    software = round(float(rng.uniform(*r['software_deadtime'])) / period) * period
    return plant, software


def valve_deadtime(plant, amplitude, step=2e-5, duration=0.5):
    """
    Return the true delay (s) of the plant's valve flow after a command step to ``amplitude``.

    The transport delay plus the mean delay of the effective opening ``w(x(t))`` while the
    spool ``x`` follows its second-order lag to the step (``PlantParams``' documented laws:
    dead zone, then the flow-gain shape): ``int (1 - w(t) / w_end) dt``. The oil, the mass and
    the friction make the rod's motion lag a little more or less than the flow (the fitted
    ``T_d`` measures the motion).
    """
    wn = 2.0 * math.pi * plant.spool_natural_frequency
    zeta, dz = plant.spool_damping, plant.spool_dead_zone
    g, knee = plant.flow_gain, plant.flow_gain_knee
    target = min(abs(amplitude), 1.0)

    def opening(x):
        w = abs(x)
        if w <= dz:
            return 0.0
        wd = (w - dz) / (1.0 - dz)
        return wd * (g + (1.0 - g) * min(1.0, wd / knee))

    final = opening(target)
    if final <= 0.0:
        return math.inf
    x = xd = 0.0
    lag = 0.0
    for _ in range(int(duration / step)):
        # Semi-implicit Euler of x'' = wn^2 (u - x) - 2 zeta wn x' (the plant's spool).
        xd += step * (wn * wn * (target - x) - 2.0 * zeta * wn * xd)
        x = min(max(x + step * xd, -1.0), 1.0)
        lag += step * (1.0 - opening(x) / final)
    return plant.transport_delay + lag


def true_deadtime(plant, software, amplitudes):
    """Return the true ``T_d`` (s): software + the valve's mean delay over ``amplitudes``."""
    return software + float(np.mean([valve_deadtime(plant, a) for a in amplitudes]))


def true_actuator(plant):
    """Return the plant's valve as the model's ``ActuatorParams`` (the true flow-gain shape)."""
    return replace(plant.actuator, flow_gain=plant.flow_gain,
                   flow_gain_knee=plant.flow_gain_knee)


def steady_speed(plant, u, duration=0.4):
    """
    Return ``(v, f)``: the plant's steady speed (m/s) and force (N) at a constant opening ``u``.

    In free space from rest at mid-stroke, noise-free, the mean over the last 0.1 s.
    """
    from hydro_force_control.sim.plant import HydraulicPlant
    start = 0.5 * plant.stroke
    p = HydraulicPlant(replace(plant, environment='free', pressure_noise_std=0.0,
                               initial_position=start, contact_position=plant.stroke))
    p.advance(0.0, 0.1)
    p.advance(u, plant.transport_delay + duration - 0.1)
    x0, forces = p.truth().position, []
    for _ in range(10):
        p.advance(u, 0.01)
        forces.append(p.truth().hydraulic_force)
    return (p.truth().position - x0) / 0.1, float(np.mean(forces))


#: The openings at which the goal compares the identified flow with the plant's (|u| <= 0.1).
FLOW_CHECK = (-0.1, -0.05, -0.02, 0.02, 0.05, 0.1)


def flow_errors(actuator, plant, openings=FLOW_CHECK):
    """Return ``{u: Lambda(u, f) / v_true - 1}`` of the model ``actuator`` on ``plant``."""
    model = QuasiStaticModel(actuator)
    out = {}
    for u in openings:
        v, f = steady_speed(plant, u)
        out[u] = model_speed(model, u, f) / v - 1.0
    return out


#: The closed loop of the goal: E3's levels (200 and 700 N) with 10 s plateaus, long enough
#: for every tuned loop to settle, so that the last 2 s of each measure the steady error.
CLOSED_LOOP_LEVELS = (0.0, 200.0, 700.0, 200.0, 700.0)
CLOSED_LOOP_TIMES = (0.0, 2.0, 12.0, 22.0, 32.0)
CLOSED_LOOP_DURATION = 42.0


def closed_loop_scenario(plant, software, controller, actuator, name='closed loop'):
    """Return the goal's step profile (:data:`CLOSED_LOOP_LEVELS`) on ``plant``."""
    from hydro_force_control.sim.scenario import Scenario
    from hydro_force_control.target import TargetProfile
    return Scenario(controller=controller, plant=plant, deadtime=software, actuator=actuator,
                    target=TargetProfile.steps(list(CLOSED_LOOP_LEVELS),
                                               list(CLOSED_LOOP_TIMES)),
                    start_time=2.0, duration=CLOSED_LOOP_DURATION, name=name)


def identification_scenario(plant, software, base=None):
    """Return the identification run (``config/scenarios/identify.yaml``) on ``plant``."""
    from hydro_force_control.resources import config_dir
    from hydro_force_control.sim.scenario import Scenario
    base = base if base is not None else Scenario.from_yaml(
        config_dir() / 'scenarios' / 'identify.yaml')
    return replace(base, plant=plant, deadtime=software)


def evaluate_plant(plant, software, base=None):
    """
    Identify ``plant`` from a simulated run and compare with the truth; return the figures.

    Keys: the true and identified ``T_d``, ``K_r`` and their relative errors, the flow errors
    at :data:`FLOW_CHECK`, the mass, the identification run's duration (to its last command)
    and whether it reached a relief; and the closed loop (E3 steps) with the identified
    ``controller.yaml`` against the same rule given the true values: steady RMS errors, their
    ratio, contact losses, settling times and overshoots of each; and for reference the
    shipped controller (data-sheet valve, the paper's ``B_x``) with the true ``T^_d``.
    """
    from hydro_force_control.sim.simulation import simulate
    from hydro_force_control.study.metrics import evaluate
    scenario = identification_scenario(plant, software, base)
    trace = simulate(scenario)
    moving = np.nonzero(trace.u_cmd != 0.0)[0]
    ident = identify(RunData.from_trace(trace, scenario))
    amplitudes = sorted({abs(p.u) for p in ident.pulses if p.used})
    td_true = true_deadtime(plant, software, amplitudes)
    k_true = plant.environment_stiffness
    flow = flow_errors(ident.actuator, plant)
    truth_ctrl, _ = tuned_controller(scenario.controller, td_true, k_true, plant.mass)
    # For reference: the shipped controller.yaml (the paper's values and data-sheet valve)
    # with the true deadtime as its estimate, what a user without identify would run.
    sheet_ctrl = replace(ControllerParams(), estimated_deadtime=td_true)
    runs = {}
    for name, ctrl, act in (('identified', ident.controller, ident.actuator),
                            ('true', truth_ctrl, true_actuator(plant)),
                            ('data sheet', sheet_ctrl, ActuatorParams())):
        s = closed_loop_scenario(plant, software, ctrl, act, name)
        runs[name] = evaluate(simulate(s), s)
    ident_m, true_m, sheet_m = runs['identified'], runs['true'], runs['data sheet']
    return {
        'flow_gain': plant.flow_gain, 'transport_delay': plant.transport_delay,
        'software_deadtime': software, 'stiffness': k_true,
        'friction': plant.coulomb_friction, 'air_fraction': plant.air_fraction,
        'deadtime_true': td_true, 'deadtime': ident.deadtime.value,
        'deadtime_error': ident.deadtime.value / td_true - 1.0,
        'stiffness_identified': ident.stiffness.value,
        'stiffness_error': ident.stiffness.value / k_true - 1.0,
        'flow_errors': flow, 'flow_error_max': max(abs(e) for e in flow.values()),
        'flow_gain_identified': ident.actuator.flow_gain,
        'mass': ident.mass.value, 'mass_sigma': ident.mass.sigma,
        'run_duration': float(trace.t[moving[-1]] - scenario.start_time) if len(moving)
        else 0.0,
        'run_relief': bool(np.any(trace.at_relief)),
        'run_max_contact_force': float(np.max(trace.contact_force)),
        'steady_rms': ident_m['steady_rms_max'], 'steady_rms_true': true_m['steady_rms_max'],
        'steady_ratio': ident_m['steady_rms_max'] / true_m['steady_rms_max'],
        'contact_losses': ident_m['contact_losses'],
        'contact_losses_true': true_m['contact_losses'],
        'settling_time': ident_m['settling_time_max'],
        'settling_time_true': true_m['settling_time_max'],
        'overshoot': ident_m['overshoot_max_pct'], 'overshoot_true': true_m['overshoot_max_pct'],
        'steady_rms_sheet': sheet_m['steady_rms_max'],
        'contact_losses_sheet': sheet_m['contact_losses'],
        'overshoot_sheet': sheet_m['overshoot_max_pct'],
        'proxy_viscosity': ident.controller.proxy_viscosity,
        'proxy_viscosity_true': truth_ctrl.proxy_viscosity,
    }


# --------------------------------------------------------------------------- the goals
#: The issue's goals: relative errors of T_d, K_r and the steady flow at |u| <= 0.1, and the
#: closed loop's steady-error ratio (identified / true values).
GOALS = {'deadtime_error': 0.10, 'stiffness_error': 0.15, 'flow_error_max': 0.15,
         'steady_ratio': 1.2}
DOC_BEGIN = '<!-- BEGIN GENERATED: python -m hydro_force_control.study.identify -->'
DOC_END = '<!-- END GENERATED -->'


def _evaluate_seeded(job):
    seed, index = job
    rng = np.random.default_rng(seed)
    for _ in range(index + 1):
        plant, software = random_plant(rng)
    return evaluate_plant(plant, software)


def evaluate_random_plants(count=20, seed=0, jobs=1):
    """Return :func:`evaluate_plant` of ``count`` plants from :func:`random_plant` (``seed``)."""
    work = [(seed, i) for i in range(count)]
    if jobs > 1:
        import multiprocessing
        with multiprocessing.get_context('spawn').Pool(jobs) as pool:
            return pool.map(_evaluate_seeded, work)
    return [_evaluate_seeded(w) for w in work]


def goal_table(results):
    """Return the markdown table of :func:`evaluate_random_plants` and a summary line."""
    rows = []
    for i, r in enumerate(results):
        rows.append((
            i, f'{r["flow_gain"]:.2f}', f'{1e3 * r["transport_delay"]:.0f}',
            f'{r["software_deadtime"]:.2f}', f'{r["stiffness"]:.3g}', f'{r["friction"]:.0f}',
            f'{100 * r["air_fraction"]:.1f}',
            f'{r["deadtime_true"]:.3f}', f'{100 * r["deadtime_error"]:+.1f}',
            f'{100 * r["stiffness_error"]:+.1f}', f'{100 * r["flow_error_max"]:.1f}',
            f'{r["steady_rms"]:.1f} / {r["steady_rms_true"]:.1f}', f'{r["steady_ratio"]:.2f}',
            f'{r["contact_losses"]} / {r["contact_losses_true"]}',
            f'{r["settling_time"]:.1f} / {r["settling_time_true"]:.1f}',
            f'{r["steady_rms_sheet"]:.0f}, {r["contact_losses_sheet"]}, '
            f'{r["overshoot_sheet"]:.0f}', f'{r["run_duration"]:.1f}'))
    table = markdown_table(
        ('plant', 'g', 'transport (ms)', 'software (s)', 'K_r (N/m)', 'F_c (N)', 'air (%)',
         'true T_d (s)', 'T_d error (%)', 'K_r error (%)', 'flow error max (%)',
         'steady RMS identified / true (N)', 'ratio', 'contact losses', 'settling (s)',
         'data sheet: RMS (N), losses, overshoot (%)', 'run (s)'), rows)
    n = len(results)

    def worst(key):
        return max(abs(r[key]) for r in results)

    met = {k: sum(abs(r[k]) <= g for r in results) for k, g in GOALS.items()}
    summary = (
        f'{n} plants: T_d error max {100 * worst("deadtime_error"):.1f} % '
        f'({met["deadtime_error"]}/{n} within 10 %), K_r error max '
        f'{100 * worst("stiffness_error"):.1f} % ({met["stiffness_error"]}/{n} within 15 %), '
        f'flow error max {100 * worst("flow_error_max"):.1f} % '
        f'({met["flow_error_max"]}/{n} within 15 %); closed loop: steady-error ratio max '
        f'{worst("steady_ratio"):.2f} ({met["steady_ratio"]}/{n} at most 1.2), contact '
        f'losses {sum(r["contact_losses"] for r in results)} (true values: '
        f'{sum(r["contact_losses_true"] for r in results)}); identification run '
        f'{min(r["run_duration"] for r in results):.1f}-'
        f'{max(r["run_duration"] for r in results):.1f} s, largest contact force '
        f'{max(r["run_max_contact_force"] for r in results):.0f} N, relief reached in '
        f'{sum(r["run_relief"] for r in results)}.')
    return table, summary


#: The figure (``study.figures``) the generated block of docs/identify.md holds, so that this
#: command and ``make docs`` write the same text.
DOC_FIGURE = 'identify_block'


def goal_block(results, plants, seed):
    """Return the generated block's text: the command's options, the summary and the table."""
    table, summary = goal_table(results)
    return f'`--plants {plants} --seed {seed}`: {summary}\n\n{table}'


def main(argv=None):
    """Print (or write into docs/identify.md with ``--doc``) the goals over random plants."""
    import argparse
    from pathlib import Path
    p = argparse.ArgumentParser(prog='python -m hydro_force_control.study.identify',
                                description=main.__doc__)
    p.add_argument('--plants', type=int, default=20)
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--jobs', type=int, default=1)
    p.add_argument('--doc', help='rewrite the generated block of this markdown file')
    args = p.parse_args(argv)
    block = goal_block(evaluate_random_plants(args.plants, args.seed, args.jobs), args.plants,
                       args.seed)
    text = f'{DOC_BEGIN}\n<!-- fig:{DOC_FIGURE} -->{block}<!-- /fig -->\n{DOC_END}'
    if args.doc:
        path = Path(args.doc)
        old = path.read_text()
        if DOC_BEGIN not in old or DOC_END not in old:
            p.error(f'{path} has no generated block ({DOC_BEGIN} ... {DOC_END})')
        head, rest = old.split(DOC_BEGIN, 1)
        path.write_text(head + text + rest.split(DOC_END, 1)[1])
    print(text)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
