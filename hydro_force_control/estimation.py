"""
Online estimates of the environment stiffness ``K^_r`` and the deadtime ``T^_d`` (no ROS).

The paper's stabilizer (eq. 36) and the first-contact guard rest on two numbers the paper sets
by hand: ``K^_r`` ("simple measurements") and ``T^_d`` (large first, then reduced by trial).
:class:`Estimation` learns both from what the control loop sees every cycle, starting from the
configured values; ``ControlLoop`` runs it and hands the results to the algorithm
(``ForceController.set_estimates``). Derivation and figures: ``docs/first-contact.md``.

Stiffness (:class:`StiffnessEstimator`)
    In contact the measured force follows the rod position, ``f = a + K_r p + c v`` (``a``: the
    contact point, ``c v``: friction and environment damping, which bias a plain force/position
    slope by ~10 % on this plant; ``v`` is the centred position difference over
    ``FRICTION_SMOOTHING``, paired with the sample in its middle: the regression is aligned in
    time, 80 ms late). Only sliding samples count (the rod moved ``SLIDING_COUNTS`` encoder
    counts over ``SLIDING_SPAN``; the count is the smallest position step seen): a rod held by
    friction shows force changes without position changes. Exponentially weighted least
    squares over the contact samples (``f > contact_force_threshold``, above the force free
    motion needs) with a memory of ``STIFFNESS_MEMORY`` is recursive least squares with
    forgetting, computed from centred moments so that it cannot wind up. A new slope is
    accepted only while the window holds a force spread (standard deviation) of at least half
    the ``force_deadband`` and the fit explains ``MIN_FIT`` of it: at rest in contact noise and
    encoder quantisation dominate the data, carry no slope (they would bias it low) and the
    estimate holds.

Deadtime (:class:`DeadtimeEstimator`)
    The rod velocity answers the commanded proxy velocity one deadtime later:
    ``v_k ~ rho v_x,k-d``. For every lag ``d`` in the estimate's range the estimator keeps the
    exponentially weighted sums of ``v v_x(-d)`` and ``v_x(-d)^2`` (memory
    ``DEADTIME_MEMORY``), both signals smoothed by the same moving average so that encoder
    quantisation averages out without shifting the delay. The lag that explains most of the
    velocity (largest ``S_xy^2 / (S_xx S_yy)``, refined by a parabola between samples) is the
    deadtime: the total one, software plus valve transport delay and spool lag. It is accepted
    only when it explains at least ``MIN_EXPLAINED`` of the velocity and clearly more than the
    average lag (``MIN_CONTRAST``), over a memory in which the rod travelled
    ``MIN_MOTION_COUNTS`` encoder counts (the count: the smallest speed seen, one count per
    period): a constant command, a rod at rest or one crawling a count at a time carries no
    delay information and the estimate holds. The fitted gain ``rho`` at the lag of the
    deadtime in use, the share of the commanded velocity the valve delivers, needs less
    (``MIN_RATIO_COUNTS`` of motion: a steady approach looks the same at every lag); it scales
    the guard's displacement in flight and the energy in flight of (36a).

Both estimates move towards their estimators' values through a first-order filter in the log
domain with ``estimate_time_constant`` and stay within
``ControllerParams.estimate_bounds`` (``[configured / r, configured * r]``), so an update never
makes the command jump.
"""

from collections import deque
import math

import numpy as np

#: Memory (time constant, s) of the stiffness regression's exponential forgetting.
STIFFNESS_MEMORY = 1.0
#: A stiffness is accepted when the fit explains at least this share of the force variance.
MIN_FIT = 0.9
#: Memory (time constant, s) of the delay correlation's exponential forgetting.
DEADTIME_MEMORY = 4.0
#: A contact sample enters the stiffness fit when the rod slid this many encoder counts over
#: the last SLIDING_SPAN (s).
SLIDING_COUNTS = 2
SLIDING_SPAN = 0.5
#: Span (s) of the centred position difference that is the stiffness fit's friction regressor.
FRICTION_SMOOTHING = 0.16
#: Moving-average length (s) applied to both commanded and measured velocity for the delay fit.
VELOCITY_SMOOTHING = 0.08
#: A delay is accepted when its lag explains at least this share of the velocity variance ...
MIN_EXPLAINED = 0.5
#: ... and this much more than the average lag of the range does.
MIN_CONTRAST = 0.15
#: ... and when the rod travelled this many encoder counts within the memory: a rod crawling a
#: count per half second carries its delay only to the nearest half second.
MIN_MOTION_COUNTS = 20
#: rho (the share of the commanded velocity that arrives) needs only this many counts.
MIN_RATIO_COUNTS = 5
#: Bounds of the velocity ratio rho (commanded to delivered) the guard may use.
VELOCITY_RATIO_BOUNDS = (0.1, 1.0)


class LogFilter:
    """
    First-order filter in the log domain within fixed bounds: a smooth, positive estimate.

    ``value`` starts at ``initial``; :meth:`update` moves it towards ``target`` by
    ``1 - exp(-T / tau)`` of the log distance per call, clipped to ``[lo, hi]``.
    """

    def __init__(self, initial, lo, hi, period, tau):
        self.lo, self.hi = float(lo), float(hi)
        self.value = min(max(float(initial), self.lo), self.hi)
        self._log = math.log(self.value)
        self._alpha = 1.0 - math.exp(-period / tau) if tau > 0.0 else 1.0
        self._target = self._log_target = None

    def update(self, target):
        """Move towards ``target`` (finite, > 0) and return the new value."""
        if target != self._target:
            self._target = target
            self._log_target = math.log(min(max(target, self.lo), self.hi))
        step = self._alpha * (self._log_target - self._log)
        if step != 0.0:
            self._log += step
            self.value = min(max(math.exp(self._log), self.lo), self.hi)
        return self.value


class MovingAverage:
    """Mean of the last ``n`` values (zeros before), by a running sum."""

    def __init__(self, n):
        self._values = [0.0] * max(int(n), 1)
        self._i = 0
        self._sum = 0.0

    def update(self, x):
        """Take ``x`` and return the mean of the last ``n`` values."""
        i = self._i
        self._sum += x - self._values[i]
        self._values[i] = x
        self._i = (i + 1) % len(self._values)
        if self._i == 0:
            self._sum = math.fsum(self._values)     # no drift of the running sum
        return self._sum / len(self._values)


class StiffnessEstimator:
    """
    ``K_r`` from force against rod position in contact (module docstring); SI units.

    ``raw`` is the last accepted least-squares slope (N/m, NaN before the first), ``samples``
    the number of contact samples used, ``count`` the encoder resolution seen so far (m).
    """

    def __init__(self, period, threshold, min_force_std, memory=STIFFNESS_MEMORY,
                 smoothing=FRICTION_SMOOTHING):
        self.period = period
        self.threshold = float(threshold)
        self.min_force_std = float(min_force_std)
        self._lam = math.exp(-period / memory)
        # The last 2 h + 1 samples: the middle one is regressed on the velocity across them.
        self._h = max(int(round(0.5 * smoothing / period)), 1)
        self._window = deque(maxlen=2 * self._h + 1)
        self._positions = deque(maxlen=max(int(round(SLIDING_SPAN / period)), 1) + 1)
        self.raw = math.nan
        self.samples = 0
        self.count = math.inf
        self._ref = math.nan
        # Exponentially weighted sums of 1, p, v, f and their products (p relative to _ref).
        self._s = [0.0] * 10

    def update(self, f, p):
        """Take one sample (force N, position m); return the accepted slope or NaN."""
        if not (math.isfinite(f) and math.isfinite(p)):
            self._window.clear()        # no velocity across a gap
            self._positions.clear()
            return math.nan
        window = self._window
        if window:
            step = abs(p - window[-1][1])
            if step > 0.0 and not step >= self.count:
                self.count = step       # the encoder's count: the smallest step seen
        window.append((f, p))
        if len(window) < window.maxlen:
            return math.nan
        # The encoder velocity is quantised (one count per period is 0.5 mm/s at 5 um and
        # 10 ms) and a backward average lags: the centred difference across the window, paired
        # with the window's middle sample, is the friction regressor without either.
        f, x = window[self._h]
        v = (window[-1][1] - window[0][1]) / ((len(window) - 1) * self.period)
        # A rod held by friction (less than two counts over SLIDING_SPAN) shows force without
        # position change: not the spring. A creeping rod slides.
        self._positions.append(p)
        moved = abs(p - self._positions[0])
        if not (f > self.threshold and moved >= SLIDING_COUNTS * self.count):
            return math.nan
        if math.isnan(self._ref):
            self._ref = x
        x -= self._ref
        lam = self._lam
        s = self._s
        for i, term in enumerate((1.0, x, v, f, x * x, x * v, v * v, x * f, v * f, f * f)):
            s[i] = lam * s[i] + term
        self.samples += 1
        w = s[0]
        mp, mv, mf = s[1] / w, s[2] / w, s[3] / w
        cpp = s[4] / w - mp * mp
        cpv = s[5] / w - mp * mv
        cvv = s[6] / w - mv * mv
        cpf = s[7] / w - mp * mf
        cvf = s[8] / w - mv * mf
        cff = s[9] / w - mf * mf
        if not cff >= self.min_force_std ** 2 or not cpp > 0.0:
            return math.nan
        det = cpp * cvv - cpv * cpv
        if cvv > 0.0 and det > 1e-6 * cpp * cvv:
            k = (cpf * cvv - cvf * cpv) / det
            c = (cvf * cpp - cpf * cpv) / det
        else:
            k, c = cpf / cpp, 0.0
        # The fit must explain the force's variation: at rest in contact noise and encoder
        # quantisation dominate and bias the slope low.
        explained = (k * cpf + c * cvf) / cff
        if not (math.isfinite(k) and k > 0.0 and explained >= MIN_FIT):
            return math.nan
        self.raw = k
        return k


class DeadtimeEstimator:
    """
    The total deadtime from commanded against measured velocity (module docstring); SI units.

    Lags cover ``[lo, hi]`` (s). ``raw`` is the last accepted delay (s, NaN before the first),
    ``ratio`` its velocity ratio rho, ``explained`` the share of the velocity it explains;
    ``ratio_in_use`` is rho at the lag passed to :meth:`update` (the deadtime in use), fitted
    once the rod travelled ``MIN_RATIO_COUNTS``.
    The sums are updated every cycle; the best lag is searched every ``EVALUATE_EVERY`` cycles.
    """

    EVALUATE_EVERY = 5

    def __init__(self, period, lo, hi, memory=DEADTIME_MEMORY, smoothing=VELOCITY_SMOOTHING):
        self.period = period
        self._d0 = d0 = max(int(math.floor(lo / period)), 0)
        self._d1 = d1 = max(int(math.ceil(hi / period)), d0 + 2)
        lam = math.exp(-period / memory)
        self._lam = lam
        m = max(int(round(smoothing / period)), 1)
        self._x_avg = MovingAverage(m)
        self._y_avg = MovingAverage(m)
        # Ring buffers written twice (at j and j + n) so that x_(k-d), d = 0 .. d1, is the
        # contiguous view buf[j : j + n], newest first.
        n = d1 + 1
        self._n = n
        self._j = 0
        self._x = np.zeros(2 * n)
        # S_xx(d) = sum_i lam^(k-i) x_(i-d)^2 = P_(k-d) with P_k = sum_j lam^(k-j) x_j^2: one
        # scalar per cycle instead of one array (all sums decay every cycle; a cycle without
        # a measurement adds to none but P, a small excess that only follows a stale period).
        self._p = np.zeros(2 * n)
        self._p_now = 0.0
        self._sxy = np.zeros(n - d0)
        self._tmp = np.zeros(n - d0)
        self._syy = 0.0
        self._quantum = math.inf
        self._moved = 0.0           # encoder counts travelled, exponentially weighted
        self._count = 0
        self.raw = math.nan
        self.ratio = math.nan
        self.ratio_in_use = math.nan
        self.explained = 0.0

    def update(self, v_x, v, measured=True, lag=None):
        """
        Take the cycle's commanded ``v_x`` and measured ``v`` (m/s); return the delay or NaN.

        ``measured`` False (inactive cycle: valve closed) shifts a zero command in and learns
        nothing. ``lag`` (s): the deadtime in use, at which :attr:`ratio_in_use` is fitted.
        """
        x = self._x_avg.update(v_x if measured else 0.0)
        y = self._y_avg.update(v if measured else 0.0)
        speed = abs(v) if measured else 0.0
        if 0.0 < speed < self._quantum:
            self._quantum = speed       # one encoder count per period: the smallest speed seen
        n, j = self._n, (self._j - 1) % self._n
        self._j = j
        self._x[j] = self._x[j + n] = x
        lam = self._lam
        self._p_now = lam * self._p_now + x * x
        self._p[j] = self._p[j + n] = self._p_now
        self._sxy *= lam
        self._syy *= lam
        self._moved = lam * self._moved + speed / self._quantum
        if not measured:
            return math.nan
        np.multiply(self._x[j + self._d0:j + n], y, out=self._tmp)
        self._sxy += self._tmp
        self._syy += y * y
        self._count += 1
        if self._count % self.EVALUATE_EVERY or not self._syy > 0.0:
            return math.nan
        if self._moved >= MIN_RATIO_COUNTS:
            self.ratio_in_use = self._ratio_at(j, lag)
        if self._moved < MIN_MOTION_COUNTS:
            return math.nan
        return self._evaluate(j)

    def _ratio_at(self, j, lag):
        # rho at the lag of the deadtime in use: for the share of the commanded velocity that
        # arrives, the lag need not be exact (a steady approach looks the same at every lag).
        if lag is None or not math.isfinite(lag):
            return math.nan
        d = min(max(int(round(lag / self.period)), self._d0), self._d1) - self._d0
        sxx = self._p[j + self._d0 + d]
        ratio = self._sxy[d] / sxx if sxx > 0.0 else math.nan
        return float(ratio) if ratio > 0.0 else math.nan

    def _evaluate(self, j):
        sxx = np.maximum(self._p[j + self._d0:j + self._n], 1e-300)
        sxy = self._sxy
        explained = np.minimum(sxy * sxy / (sxx * self._syy), 1.0)
        k = int(np.argmax(explained))
        best = float(explained[k])
        self.explained = best
        if best < MIN_EXPLAINED or best - float(np.mean(explained)) < MIN_CONTRAST \
                or sxy[k] <= 0.0:
            return math.nan
        offset = 0.0
        if 0 < k < len(explained) - 1:
            a, c = float(explained[k - 1]), float(explained[k + 1])
            curvature = a - 2.0 * best + c
            if curvature < 0.0:
                offset = min(max(0.5 * (a - c) / curvature, -0.5), 0.5)
        self.raw = (self._d0 + k + offset) * self.period
        self.ratio = float(sxy[k] / sxx[k])
        return self.raw


class Estimation:
    """
    The control loop's estimators of ``K^_r`` and ``T^_d`` for one :class:`ControllerParams`.

    ``start``: ``(K^_r, T^_d, rho)`` to continue from instead of the configured values.
    ``stiffness`` and ``deadtime`` are the values in use (the configured ones until learned),
    ``velocity_ratio`` the guard's rho (1 until learned, only with ``estimate_deadtime``).
    """

    def __init__(self, params, start=None):
        T = params.period
        self.params = params
        # ``start``: (K^_r, T^_d, rho) to continue from (a parameter change at runtime that
        # kept the priors), clipped to the new bounds; else the configured values.
        k0, td0, rho0 = start if start is not None else (
            params.estimated_stiffness, params.estimated_deadtime, 1.0)
        tau = params.estimate_time_constant
        self._k = self._td = self._rho = None
        # The last accepted estimator outputs; the filters keep moving towards them.
        self._k_target = self._td_target = None
        if params.estimate_stiffness:
            lo, hi = params.estimate_bounds('stiffness')
            self._k_est = StiffnessEstimator(T, params.contact_force_threshold,
                                             0.5 * params.force_deadband)
            self._k = LogFilter(k0, lo, hi, T, tau)
        if params.estimate_deadtime:
            lo, hi = params.estimate_bounds('deadtime')
            self._td_est = DeadtimeEstimator(T, lo, hi)
            self._td = LogFilter(td0, lo, hi, T, tau)
            self._rho = LogFilter(rho0, *VELOCITY_RATIO_BOUNDS, T, tau)

    @property
    def stiffness(self):
        """Return the ``K^_r`` in use (N/m)."""
        return self._k.value if self._k is not None else self.params.estimated_stiffness

    @property
    def deadtime(self):
        """Return the ``T^_d`` in use (s)."""
        return self._td.value if self._td is not None else self.params.estimated_deadtime

    @property
    def velocity_ratio(self):
        """Return the velocity ratio rho the guard uses (1 until learned)."""
        return self._rho.value if self._rho is not None else 1.0

    def update(self, f, position, v, v_x, active):
        """
        Take one cycle (force N, position m, velocity m/s, commanded ``v_x`` m/s, active).

        Inactive cycles (valve closed) and non-finite inputs teach nothing.
        """
        ok = active and math.isfinite(f) and math.isfinite(position) and math.isfinite(v)
        if self._k is not None and ok:
            k = self._k_est.update(f, position)
            if math.isfinite(k):
                self._k_target = k
            if self._k_target is not None:
                self._k.update(self._k_target)
        if self._td is not None:
            est = self._td_est
            td = est.update(v_x if ok else 0.0, v if ok else 0.0, ok, self._td.value)
            if math.isfinite(td):
                self._td_target = td
            if self._td_target is not None:
                self._td.update(self._td_target)
            if math.isfinite(est.ratio_in_use):
                self._rho.update(est.ratio_in_use)
