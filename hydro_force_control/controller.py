"""
Proxy-based force controller (paper eq. 13) with the energy-based stabilizer (eq. 36).

The controller drives a virtual "proxy" of mass ``M_x`` and viscosity ``B_x`` with the force error
``f_d - f`` and asks the valve, through the inverse quasi-static model ``Theta_s``, for the opening
that would move the actuator at the proxy's velocity ``v_x`` under the present force ``f``.
The stabilizer (Sec. 4) bounds ``v_x`` so that the energy stored in the contact plus the energy
still travelling through the deadtime moves towards the target energy ``f_d^2 / (2 K^_r)``.

Eq. (35)/(36c) are implemented as corrected in ``docs/paper-notes.md``: the first branch is
``[v_n, v_P]`` and the energy window has ``floor(T^_d / T)`` samples of the *estimated* deadtime.

Extensions beyond the paper (all off by default; with them off the law is eq. 36 exactly):

- ``first_contact_guard``: the commands in flight must not carry the force past the target.
  With ``D = T sum_{i=1}^{n} v_x,k-i`` the displacement commanded but not yet executed (the
  same window as 36a) the force after the deadtime is at most ``f + K^_r D`` (rod in contact),
  so the proxy velocity is bounded above by::

      g = max(0, min(((f_d - f) / K^_r - D) / T, max(f_d - f, 0) / (K^_r (T^_d + T))))

  The first term keeps the predicted force ``f + K^_r (D + T v_x)`` at or below ``f_d``; the
  second spreads that budget evenly over the commands in flight (before contact it is the
  approach speed ``f_d / (K^_r (T^_d + T))``, the fastest at which an impact anywhere ends at
  ``f_d``). The sign of
  ``f`` in the branch test (36c) gets a hysteresis of ``force_deadband``, so sensor noise at
  ``f ~ 0`` cannot throw the approach into the retreat branch. Derivation:
  ``docs/first-contact.md``.
- ``estimate_stiffness`` / ``estimate_deadtime``: ``K^_r`` and ``T^_d`` come from the online
  estimators of :mod:`hydro_force_control.estimation`, which the control loop runs and passes in
  through :meth:`ForceController.set_estimates` every cycle. While ``T^_d`` is estimated the
  windows of (36a) and of the guard count a fractional last sample, so that a gradual change of
  the estimate changes ``V*_RE`` and ``D`` gradually (no jump in the command). The deadtime
  estimator also measures the share rho of the commanded velocity the valve delivers; the
  energy in flight (36a) and the guard's displacement in flight then count that share.
"""

from collections import deque
from dataclasses import dataclass
from itertools import islice
import math
from typing import NamedTuple

from hydro_force_control.hydraulics import QuasiStaticModel
from hydro_force_control.spec import check_field_ranges, param

# Longest estimated deadtime the energy history keeps without being resized (s); it lets
# ``estimated_deadtime`` grow at runtime up to this value with no jump in V*_RE (the older
# samples are already stored). Larger values are accepted; the history then grows on demand.
ENERGY_HISTORY_SECONDS = 2.0

# Largest deadtime estimate (s): the range of ``estimated_deadtime``.
DEADTIME_ESTIMATE_MAX = 10.0

# Branches of the stabilizer's velocity set X (eq. 36c).
BRANCH_OFF = 'off'          # stabilizer disabled: plain eq. (13)
BRANCH_PUSH = 'push'        # (V_D - V*_RE) f >= 0: X = [v_n, v_P], may add energy
BRANCH_RETREAT = 'retreat'  # otherwise: X = [v_N, v_p], may only remove energy (and creep)
#: The branches as numbers on the state topic and in bags.
BRANCH_CODES = {BRANCH_OFF: 0.0, BRANCH_PUSH: 1.0, BRANCH_RETREAT: -1.0}


@dataclass(frozen=True)
class ControllerParams:
    """
    Parameters of the force controller, SI units; defaults from the paper's Sec. 5.1.

    The velocity bounds are ``velocity_bound_min`` = v_N, ``velocity_creep_min`` = v_n,
    ``velocity_creep_max`` = v_p and ``velocity_bound_max`` = v_P (written v_r in Sec. 5.1),
    with ``v_N < v_n < 0 < v_p < v_P``.
    """

    period: float = param(0.01, 'Control period T (eq. 13)', 's', hi=1.0)
    proxy_mass: float = param(8.0, 'Proxy mass M_x (eq. 11a)', 'kg')
    proxy_viscosity: float = param(1.0e4, 'Proxy viscosity B_x (eq. 11a)', 'N s/m')
    stabilizer_enabled: bool = param(True, 'Energy-based stabilizer on (eq. 36) or off (eq. 13)',
                                     '')
    estimated_stiffness: float = param(5.0e5, 'Estimated environment stiffness K^_r (eq. 36a/b)',
                                       'N/m')
    estimated_mass: float = param(6.0, 'Estimated moving mass M^ (eq. 36a)', 'kg',
                                  lo_open=False)
    estimated_deadtime: float = param(0.3, 'Estimated deadtime T^_d: energy window (eq. 36a)',
                                      's', hi=10.0, lo_open=False)
    velocity_bound_min: float = param(-2.5e-2, 'v_N: most negative proxy velocity (eq. 36c)',
                                      'm/s', lo=-10.0)
    velocity_creep_min: float = param(-1.0e-4, 'v_n: retreat always allowed (eq. 36c)', 'm/s',
                                      lo=-10.0)
    velocity_creep_max: float = param(5.0e-4, 'v_p: advance always allowed (eq. 36c)', 'm/s',
                                      lo=-10.0, hi=10.0)
    velocity_bound_max: float = param(2.0e-2, 'v_P: most positive proxy velocity (eq. 36c)',
                                      'm/s', lo=-10.0, hi=10.0)
    # Extensions beyond the paper (docs/first-contact.md); all off by default.
    first_contact_guard: bool = param(False, 'First-contact guard: the commands in flight may '
                                      'not carry the force past f_d (bounds v_x by K^_r and '
                                      'T^_d), hysteresis on sign(f) in (36c)', '')
    force_deadband: float = param(10.0, 'Hysteresis half-width on sign(f) in the branch test '
                                  '(36c) with the guard (~5 std of the force noise)', 'N',
                                  hi=1.0e4, lo_open=False)
    estimate_stiffness: bool = param(False, 'Estimate K^_r online (force against rod position '
                                     'in contact), starting from estimated_stiffness', '')
    estimate_deadtime: bool = param(False, 'Estimate T^_d online (delay from the commanded to '
                                    'the measured velocity), starting from estimated_deadtime',
                                    '')
    contact_force_threshold: float = param(60.0, 'Force above which the stiffness estimator '
                                           'takes a sample as contact (above the force free '
                                           'motion needs)', 'N', hi=1.0e6)
    estimate_range: float = param(5.0, 'Estimates stay within [configured / r, configured * r]',
                                  '1', lo=1.0, hi=100.0, lo_open=False)
    estimate_time_constant: float = param(0.2, 'Time constant with which an estimate follows '
                                          'its estimator (smooth changes, no jump in u)', 's',
                                          hi=100.0)

    def __post_init__(self):
        check_field_ranges(self)
        v_N, v_n = self.velocity_bound_min, self.velocity_creep_min
        v_p, v_P = self.velocity_creep_max, self.velocity_bound_max
        if not v_N < v_n < 0.0 < v_p < v_P:
            raise ValueError(
                'velocity bounds must satisfy v_N < v_n < 0 < v_p < v_P, got '
                f'velocity_bound_min={v_N!r}, velocity_creep_min={v_n!r}, '
                f'velocity_creep_max={v_p!r}, velocity_bound_max={v_P!r}')
        if self.estimate_deadtime and not self.estimated_deadtime >= self.period:
            raise ValueError('estimate_deadtime needs estimated_deadtime >= period as its '
                             f'starting value, got estimated_deadtime='
                             f'{self.estimated_deadtime!r} s, period={self.period!r} s')

    @property
    def window_length(self):
        """Return the energy window ``floor(T^_d / T)`` (docs/paper-notes.md, correction 2)."""
        return energy_window_length(self.estimated_deadtime, self.period)

    @property
    def estimates(self):
        """Return True when either online estimate is switched on."""
        return self.estimate_stiffness or self.estimate_deadtime

    def estimate_bounds(self, name):
        """Return ``(lo, hi)`` of the estimate of ``'stiffness'`` or ``'deadtime'`` (N/m, s)."""
        prior = self.estimated_stiffness if name == 'stiffness' else self.estimated_deadtime
        r = self.estimate_range
        hi = prior * r if name == 'stiffness' else min(prior * r, DEADTIME_ESTIMATE_MAX)
        return prior / r, hi


def energy_window_length(estimated_deadtime, period):
    """
    Return ``floor(estimated_deadtime / period)`` robust to binary rounding.

    ``0.3 / 0.01`` is 29.999999999999996 in floating point; an exact multiple must count as
    such, so ratios within 1e-9 of an integer are rounded to it.
    """
    ratio = estimated_deadtime / period
    nearest = round(ratio)
    if abs(ratio - nearest) <= 1e-9 * max(1.0, abs(ratio)):
        return int(nearest)
    return int(math.floor(ratio))


class ControllerState(NamedTuple):
    """
    What one control cycle computed (for plots and the state topic); SI units.

    ``v_x_raw`` is eq. (13a) before the stabilizer, ``v_x`` after the projection (36d);
    ``bound_min``/``bound_max`` is the set X of eq. (36c) (infinite when the stabilizer is off);
    ``limited`` is -1/+1 when ``v_x`` was clipped to the lower/upper bound, else 0.
    """

    f: float
    f_d: float
    v: float
    v_x_raw: float
    v_x: float
    V_RE: float
    V_D: float
    branch: str
    bound_min: float
    bound_max: float
    limited: int
    u: float


INITIAL_STATE = ControllerState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, BRANCH_OFF, -math.inf,
                                math.inf, 0, 0.0)


class ForceController:
    """
    One control cycle per :meth:`step`: eq. (13), or eq. (36) with the stabilizer.

    Plain values in, plain values out; the caller owns timing (call every ``period``).
    With ``first_contact_guard`` the velocity set is further bounded (module docstring);
    :meth:`set_estimates` replaces ``K^_r`` and ``T^_d`` by online estimates.
    """

    #: The control loop passes no encoder position to :meth:`step` (``algorithms.Algorithm``).
    uses_position = False

    def __init__(self, params=None, model=None):
        self.model = model if model is not None else QuasiStaticModel()
        self._history = deque()
        self._moves = deque()
        self._params = None
        self._rho = 1.0
        self._apply(params if params is not None else ControllerParams())
        self.reset()

    # ------------------------------------------------------------------ configuration
    @property
    def params(self):
        """Return the :class:`ControllerParams` in force (the configured values)."""
        return self._params

    @property
    def stiffness(self):
        """Return the ``K^_r`` in use (N/m): the configured value or the online estimate."""
        return self._stiffness

    @property
    def deadtime(self):
        """Return the ``T^_d`` in use (s): the configured value or the online estimate."""
        return self._deadtime

    def set_params(self, params):
        """
        Apply new parameters at a cycle boundary without a jump.

        The proxy velocity is kept. The energy history is kept too, so a change of
        ``estimated_deadtime`` only changes how many stored samples the window sums (up to
        ``ENERGY_HISTORY_SECONDS``; beyond that, samples not yet stored count as zero).
        An estimate in use is kept unless its configured value changed.
        """
        self._apply(params)

    @property
    def velocity_ratio(self):
        """Return the share rho of the commanded velocity the valve delivers (guard; 1: all)."""
        return self._rho

    def set_estimates(self, stiffness=None, deadtime=None, velocity_ratio=None):
        """
        Use estimates of ``K^_r``, ``T^_d`` and the guard's rho from the next cycle on.

        ``stiffness`` in N/m, ``deadtime`` in s, ``velocity_ratio`` (1); ``None`` keeps a value.
        The caller (the control loop's estimators) keeps them within
        :meth:`ControllerParams.estimate_bounds` and changes them gradually; non-finite or
        non-positive values raise ``ValueError`` and change nothing.
        """
        k = self._stiffness if stiffness is None else stiffness
        td = self._deadtime if deadtime is None else deadtime
        rho = self._rho if velocity_ratio is None else velocity_ratio
        if not (math.isfinite(k) and k > 0.0 and math.isfinite(td) and td >= 0.0
                and math.isfinite(rho) and rho > 0.0):
            raise ValueError(f'invalid estimates: stiffness={stiffness!r}, deadtime={deadtime!r}'
                             f', velocity_ratio={velocity_ratio!r}')
        self._rho = float(rho)
        self._set_model(float(k), float(td))

    def _apply(self, params):
        if not isinstance(params, ControllerParams):
            raise TypeError(f'params must be ControllerParams, got {type(params).__name__}')
        old = self._params
        self._params = p = params
        # Constants of eq. (13a)/(36d): v_x = (M_x v_x_prev + (f_d - f) T) / (M_x + B_x T).
        self._den = p.proxy_mass + p.proxy_viscosity * p.period
        self._half_m = 0.5 * p.estimated_mass
        k, td = p.estimated_stiffness, p.estimated_deadtime
        if not p.estimate_deadtime:
            self._rho = 1.0
        if old is not None:
            if p.estimate_stiffness and old.estimated_stiffness == k:
                k = self._stiffness
            if p.estimate_deadtime and old.estimated_deadtime == td:
                td = self._deadtime
        self._set_model(k, td)

    def _set_model(self, stiffness, deadtime):
        p = self._params
        self._stiffness = stiffness
        self._deadtime = deadtime
        self._half_inv_k = 0.5 / stiffness
        # The window: floor(T^_d / T) samples (paper); while T^_d is estimated the next older
        # sample counts with the fraction of T^_d / T, so V*_RE is continuous in T^_d.
        if p.estimate_deadtime:
            ratio = deadtime / p.period
            self._n = int(math.floor(ratio))
            self._frac = ratio - self._n
        else:
            self._n = energy_window_length(deadtime, p.period)
            self._frac = 0.0
        longest = deadtime
        if p.estimate_deadtime:
            longest = max(longest, p.estimate_bounds('deadtime')[1])
        keep = max(self._n + 1, energy_window_length(max(longest, ENERGY_HISTORY_SECONDS),
                                                     p.period) + 1)
        if self._history.maxlen is None or self._history.maxlen < keep:
            self._history = deque(self._history, maxlen=keep)
            self._moves = deque(self._moves, maxlen=keep)

    def reset(self, v_x=0.0):
        """Clear the proxy (to ``v_x``, m/s) and the energy window: a bumpless (re)start."""
        if not math.isfinite(v_x):
            raise ValueError(f'v_x must be finite, got {v_x!r}')
        self._v_x = float(v_x)
        self._history.clear()
        self._moves.clear()
        self._sign = 1.0
        self._state = INITIAL_STATE._replace(v_x_raw=self._v_x, v_x=self._v_x)

    @property
    def state(self):
        """Return the last cycle's :class:`ControllerState`."""
        return self._state

    @property
    def proxy_velocity(self):
        """Return the proxy velocity ``v_x`` of the last cycle (m/s)."""
        return self._v_x

    def _window_sum(self, history):
        n = self._n
        if self._frac == 0.0:
            return math.fsum(islice(reversed(history), n)) if n > 0 else 0.0
        newest = list(islice(reversed(history), n + 1))
        if len(newest) > n:
            newest[n] *= self._frac
        return math.fsum(newest)

    def stored_energy(self):
        """
        Return ``sum_{i=1}^{floor(T^_d/T)} T f_{k-i} v_{x,k-i}`` (J), the V_E term of (36a).

        Times the velocity ratio rho once the deadtime estimator measured it (the energy the
        valve will deliver of what was commanded); rho = 1 otherwise (the paper).
        """
        energy = self._window_sum(self._history)
        return energy if self._rho == 1.0 else self._rho * energy

    def displacement_in_flight(self):
        """Return ``D = T sum_{i=1}^{n} v_x,k-i`` (m): commanded, not yet executed (guard)."""
        return self._window_sum(self._moves)

    def guard_bound(self, f, f_d):
        """
        Return the first-contact guard's upper bound ``g`` on ``v_x`` (m/s), ``>= 0``.

        ``g = max(0, min(((f_d - f)/K - D)/T, max(f_d - f, 0)/(K (T^_d + T))))``,
        ``K = K^_r rho``
        (module doc; rho = 1 unless the deadtime estimator measured it).
        """
        T = self._params.period
        k = self._stiffness * self._rho
        budget = ((f_d - f) / k - self.displacement_in_flight()) / T
        # The n = T^_d / T commands in flight and this one share the budget evenly.
        rate = max(f_d - f, 0.0) / (k * (self._deadtime + T))
        return max(min(budget, rate), 0.0)

    # ------------------------------------------------------------------ the control law
    def step(self, f, f_d, v):
        """
        Run one cycle and return the valve command ``u`` in [-1, 1].

        ``f``: measured actuator force (N, from the chamber pressures), ``f_d``: target force (N),
        ``v``: measured rod velocity (m/s, only used by the stabilizer's kinetic-energy term).
        Non-finite inputs raise ``ValueError`` and leave the controller unchanged.
        """
        if not (math.isfinite(f) and math.isfinite(f_d) and math.isfinite(v)):
            raise ValueError(f'non-finite controller input: f={f!r}, f_d={f_d!r}, v={v!r}')
        p = self._params
        T = p.period
        v_x_raw = (p.proxy_mass * self._v_x + (f_d - f) * T) / self._den     # (13a), (36d)
        # V*_RE and V_D are computed with the stabilizer off too: they are worth plotting.
        V_RE = f * f * self._half_inv_k + self._half_m * v * v + self.stored_energy()    # (36a)
        V_D = f_d * f_d * self._half_inv_k                                             # (36b)
        guard = p.first_contact_guard
        if guard:
            # sign(f) with hysteresis: noise around f ~ 0 keeps the last clear sign.
            if f > p.force_deadband:
                self._sign = 1.0
            elif f < -p.force_deadband:
                self._sign = -1.0
        if p.stabilizer_enabled:
            if (V_D - V_RE) * (self._sign if guard else f) >= 0.0:                     # (36c)
                branch, lo, hi = BRANCH_PUSH, p.velocity_creep_min, p.velocity_bound_max
            else:
                branch, lo, hi = BRANCH_RETREAT, p.velocity_bound_min, p.velocity_creep_max
        else:
            branch, lo, hi = BRANCH_OFF, -math.inf, math.inf
        if guard:
            hi = min(hi, self.guard_bound(f, f_d))
        if v_x_raw < lo:                                                               # (36d)
            v_x, limited = lo, -1
        elif v_x_raw > hi:
            v_x, limited = hi, 1
        else:
            v_x, limited = v_x_raw, 0
        u = self.model.theta_s(v_x, f)                                                # (13b)
        # The window stores T f_k v_x,k, the energy this command will deliver after T_d.
        self._history.append(T * f * v_x)
        self._moves.append(T * v_x)
        self._v_x = v_x
        self._state = ControllerState(f, f_d, v, v_x_raw, v_x, V_RE, V_D, branch, lo, hi,
                                      limited, u)
        return u
