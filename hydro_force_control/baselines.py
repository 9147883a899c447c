"""
Baseline force controllers to compare the paper's controller (13)/(36) against.

Each class offers the interface of ``controller.ForceController``: ``step(f, f_d, v) -> u`` in
[-1, 1] once per ``params.period``, ``reset()`` at activation and ``state`` (a
``ControllerState``; fields that do not apply are 0.0 / 'off', the velocity bounds are infinite
as for eq. (13) without the stabilizer). ``v_x`` of the state is the velocity reference the
algorithm asked ``Theta_s`` for. Non-finite inputs raise ``ValueError`` and leave the controller
unchanged. Plain Python, no rclpy.

Every baseline is tuned from the same information the paper's controller gets: the scenario's
``ControllerParams`` (``T``, ``M_x``, ``B_x``, ``K^_r``, ``M^``, ``T^_d``) plus the rig's own
deadtime (``rig_deadtime``, 0.03 s, paper Sec. 5.2), which the paper does not put into ``T^_d``.
So a sweep of ``T^_d`` or ``K^_r`` re-tunes every baseline by its rule, as a user would.

- :class:`ProxyLargeBx` (``'proxy_large_bx'``): eq. (13) with ``B_x`` from the phase margin of
  eq. (25) at ``T^_d + rig_deadtime`` (``analysis.recommend_proxy_viscosity``).
- :class:`SmithPredictorProxy` (``'smith'``): eq. (13) driven by the force predicted one deadtime
  ahead, ``f_pred = f + K_s T sum_{i=1}^{n} v_x,k-i``.
- :class:`AdmittanceController` (``'admittance'``): the proxy (11a) integrated to a reference
  position tracked by an inner position loop (needs the encoder position).
- :class:`PIForceController` (``'pi'``): PI on the force error straight to the valve command,
  SIMC rule for an integrating process with deadtime, clamping anti-windup.
"""

from collections import deque
from dataclasses import replace
import functools
import math

from hydro_force_control.analysis import PAPER_RIG, recommend_proxy_viscosity
from hydro_force_control.controller import (BRANCH_OFF, ControllerState, energy_window_length,
                                            ForceController, INITIAL_STATE)
from hydro_force_control.hydraulics import QuasiStaticModel
from hydro_force_control.spec import check_finite

#: The rig's own deadtime from command to motion (s), paper Sec. 5.2 (Fig. 8).
RIG_DEADTIME = 0.03

#: Phase margin (deg) the tuning rules aim at (docs/tuning.md: 45-60 deg).
DEFAULT_PHASE_MARGIN_DEG = 45.0


def _check_inputs(**values):
    """Raise ``ValueError`` naming every non-finite controller input."""
    bad = {k: v for k, v in values.items() if not math.isfinite(v)}
    if bad:
        listed = ', '.join(f'{k}={v!r}' for k, v in values.items())
        raise ValueError(f'non-finite controller input: {listed}')


def _option(name, value, positive=True, upper=math.inf):
    """Return ``value`` as a float, or raise ``ValueError`` naming the option."""
    value = check_finite(f'option {name}', value)
    if positive and not value > 0.0:
        raise ValueError(f'option {name} must be > 0, got {value!r}')
    if not positive and value < 0.0:
        raise ValueError(f'option {name} must be >= 0, got {value!r}')
    if value > upper:
        raise ValueError(f'option {name} must be <= {upper:g}, got {value!r}')
    return value


def _plain_state(f, f_d, v, v_x_raw, v_x, u):
    """Return a ``ControllerState`` of a baseline (no stabilizer: energies 0, branch 'off')."""
    return ControllerState(f, f_d, v, v_x_raw, v_x, 0.0, 0.0, BRANCH_OFF, -math.inf, math.inf,
                           0, u)


@functools.lru_cache(maxsize=256)
def _recommended_bx(deadtime, phase_margin_deg, M, B, M_x, K_r, W_0):
    # The scan in analysis.recommend takes ~0.2 s; a scenario builds its controller twice
    # (validation and run) and sweeps repeat the same tuning, so cache it per process.
    return recommend_proxy_viscosity(deadtime, phase_margin_deg, M=M, B=B, M_x=M_x, K_r=K_r,
                                     W_0=W_0)


# ------------------------------------------------------------------------------------------
class ProxyLargeBx(ForceController):
    """
    Eq. (13) with a proxy viscosity ``B_x`` large enough for the deadtime (paper Sec. 5.4).

    Equations (no stabilizer)::

        v_x,k = (M_x v_x,k-1 + (f_d,k - f_k) T) / (M_x + B_x T)        (13a)
        u_k   = Theta_s(v_x,k, f_k)                                     (13b)

    Tuning rule: ``B_x`` is the smallest viscosity giving ``phase_margin_deg`` (default 45 deg)
    to ``exp(-T_tot s) G(s)`` of eq. (25) at its low gain crossover, with
    ``T_tot = T^_d + rig_deadtime`` and the nominal rig of ``analysis.PAPER_RIG`` except
    ``K_r = K^_r`` and ``M = M^`` (``analysis.recommend_proxy_viscosity``). It is close to
    ``B_x ~ T_tot K_eff / (pi/2 - PM)``, ``K_eff = K_r W_0 / (K_r + W_0)``: about 1.9e5 N s/m at
    ``T^_d = 0.3 s`` on rubber. Options: ``proxy_viscosity`` (N s/m, skips the rule),
    ``phase_margin_deg``, ``rig_deadtime`` (s), ``hydraulic_stiffness`` (``W_0``, N/m).
    """

    def __init__(self, params, model=None, proxy_viscosity=None,
                 phase_margin_deg=DEFAULT_PHASE_MARGIN_DEG, rig_deadtime=RIG_DEADTIME,
                 hydraulic_stiffness=PAPER_RIG['W_0']):
        pm = _option('phase_margin_deg', phase_margin_deg, upper=179.0)
        rig = _option('rig_deadtime', rig_deadtime, positive=False, upper=10.0)
        w0 = _option('hydraulic_stiffness', hydraulic_stiffness)
        if proxy_viscosity is None:
            b_x = _recommended_bx(params.estimated_deadtime + rig, pm, params.estimated_mass,
                                  PAPER_RIG['B'], params.proxy_mass, params.estimated_stiffness,
                                  w0)
        else:
            b_x = _option('proxy_viscosity', proxy_viscosity)
        #: The tuning that was applied (for reports).
        self.tuning = {'proxy_viscosity': b_x, 'deadtime_for_tuning': params.estimated_deadtime
                       + rig, 'phase_margin_deg': pm}
        super().__init__(replace(params, stabilizer_enabled=False, proxy_viscosity=b_x), model)


# ------------------------------------------------------------------------------------------
class SmithPredictorProxy:
    """
    Smith predictor in the proxy: eq. (13) driven by the force one deadtime ahead.

    In contact ``df/dt ~ K_r v_x(t - T_d)``, so the commands still in flight will add
    ``K_r int_{t-T_d}^{t} v_x`` to the force. The proxy reacts to that predicted force instead
    of the measured one, which takes the deadtime out of the loop when the model is right::

        f_pred,k = f_k + K_s T sum_{i=1}^{n} v_x,k-i,   n = floor(window / T)
        v_x,k    = (M_x v_x,k-1 + (f_d,k - f_pred,k) T) / (M_x + B_x T)     (13a)
        u_k      = Theta_s(v_x,k, f_k)                                       (13b)

    Tuning rule: ``K_s = K^_r`` (``estimated_stiffness``), ``window = T^_d``
    (``estimated_deadtime``, the same window as eq. 36a). The rig's own ~0.03 s stays
    unpredicted, as for eq. (36), so ``B_x`` is the proxy-large-``B_x`` rule for that remainder:
    the smallest ``B_x`` with ``phase_margin_deg`` (45) at ``rig_deadtime`` on eq. (25) with
    ``K_r = K^_r`` (1.7e4 N s/m on rubber, 3.3e4 on steel), never below the scenario's
    ``proxy_viscosity``. With the paper's 1e4 the predicted loop crosses over at
    ``K_s / B_x`` = 50-100 rad/s, where the unpredicted 0.03 s alone costs 90-170 deg. The
    prediction ignores the oil compliance (``K_eff < K_r``) and the valve's flow-gain error, so
    it over-predicts; a wrong ``window`` leaves part of the delay in the loop (underestimate)
    or a phantom one (overestimate). Options: ``prediction_stiffness`` (``K_s``, N/m),
    ``window`` (s), ``proxy_viscosity`` (N s/m, skips the rule), ``phase_margin_deg``,
    ``rig_deadtime`` (s), ``hydraulic_stiffness`` (``W_0``, N/m).
    """

    uses_position = False

    def __init__(self, params, model=None, prediction_stiffness=None, window=None,
                 proxy_viscosity=None, phase_margin_deg=DEFAULT_PHASE_MARGIN_DEG,
                 rig_deadtime=RIG_DEADTIME, hydraulic_stiffness=PAPER_RIG['W_0']):
        self.params = params
        self.model = model if model is not None else QuasiStaticModel()
        self._k_s = (params.estimated_stiffness if prediction_stiffness is None
                     else _option('prediction_stiffness', prediction_stiffness))
        self._window = (params.estimated_deadtime if window is None
                        else _option('window', window, positive=False, upper=10.0))
        pm = _option('phase_margin_deg', phase_margin_deg, upper=179.0)
        rig = _option('rig_deadtime', rig_deadtime, positive=False, upper=10.0)
        w0 = _option('hydraulic_stiffness', hydraulic_stiffness)
        if proxy_viscosity is None:
            self._b_x = max(params.proxy_viscosity, _recommended_bx(
                rig, pm, params.estimated_mass, PAPER_RIG['B'], params.proxy_mass, self._k_s,
                w0))
        else:
            self._b_x = _option('proxy_viscosity', proxy_viscosity)
        self._n = energy_window_length(self._window, params.period)
        self._den = params.proxy_mass + self._b_x * params.period
        self._in_flight = deque(maxlen=max(self._n, 1))
        self.tuning = {'prediction_stiffness': self._k_s, 'window': self._window,
                       'window_samples': self._n, 'proxy_viscosity': self._b_x}
        self.reset()

    def reset(self):
        """Clear the proxy and the commands in flight (bumpless start)."""
        self._v_x = 0.0
        self._in_flight.clear()
        self._f_pred = 0.0
        self._state = INITIAL_STATE

    @property
    def state(self):
        """Return the last cycle's ``ControllerState``."""
        return self._state

    @property
    def predicted_force(self):
        """Return ``f_pred`` of the last cycle (N)."""
        return self._f_pred

    def step(self, f, f_d, v):
        """Run one cycle and return ``u`` in [-1, 1] (``f``, ``f_d`` in N, ``v`` in m/s)."""
        _check_inputs(f=f, f_d=f_d, v=v)
        p = self.params
        T = p.period
        pending = math.fsum(self._in_flight) if self._n > 0 else 0.0
        f_pred = f + self._k_s * T * pending
        v_x = (p.proxy_mass * self._v_x + (f_d - f_pred) * T) / self._den       # (13a)
        u = self.model.theta_s(v_x, f)                                          # (13b)
        if self._n > 0:
            self._in_flight.append(v_x)
        self._v_x = v_x
        self._f_pred = f_pred
        self._state = _plain_state(f, f_d, v, v_x, v_x, u)
        return u


# ------------------------------------------------------------------------------------------
class AdmittanceController:
    """
    Admittance control: the proxy (11a) sets a reference position, an inner loop tracks it.

    The structure the paper avoids (Sec. 1): the force error moves a virtual mass-damper whose
    position ``x_r`` the actuator follows with a position loop with velocity feedforward::

        v_r,k = (M_x v_r,k-1 + (f_d,k - f_k) T) / (M_x + B_x T)      (11a), implicit Euler
        x_r,k = x_r,k-1 + T v_r,k                                     (x_r starts at p)
        v_x,k = v_r,k + K_p (x_r,k - p_k)
        u_k   = Theta_s(v_x,k, f_k)

    ``p_k`` is the encoder position, so the inner loop corrects the valve model's flow errors
    that eq. (13) leaves uncorrected. At steady state ``p = x_r`` and ``f = f_d``.

    Tuning rule (``T_tot = T^_d + rig_deadtime``):

    - inner loop ``K_p = crossover_fraction / T_tot`` (default 0.25): the position loop
      ``K_p exp(-T_tot s) / s`` crosses over at ``K_p``, a quarter of ``1/T_tot``, for a phase
      margin of ``90 - 14 = 76`` deg;
    - outer loop: with the position loop closed the force loop is ``K^_r exp(-T_tot s)/(B_x s)``
      (the feedforward passes ``v_r`` with the deadtime), so ``B_x = K^_r T_tot / (pi/2 - PM)``
      with ``PM = phase_margin_deg`` (45): 2.1e5 N s/m at ``T^_d = 0.3 s`` on rubber. It is never
      below the scenario's ``proxy_viscosity``.

    Options: ``position_gain`` (``K_p``, 1/s), ``crossover_fraction``, ``proxy_viscosity``
    (N s/m, skips the rule), ``phase_margin_deg``, ``rig_deadtime`` (s).
    """

    #: ``simulation.simulate`` passes the encoder position as the 4th argument of ``step``.
    uses_position = True

    def __init__(self, params, model=None, position_gain=None, crossover_fraction=0.25,
                 proxy_viscosity=None, phase_margin_deg=DEFAULT_PHASE_MARGIN_DEG,
                 rig_deadtime=RIG_DEADTIME):
        self.params = params
        self.model = model if model is not None else QuasiStaticModel()
        frac = _option('crossover_fraction', crossover_fraction, upper=1.0)
        pm = _option('phase_margin_deg', phase_margin_deg, upper=89.0)
        rig = _option('rig_deadtime', rig_deadtime, positive=False, upper=10.0)
        t_tot = params.estimated_deadtime + rig
        if position_gain is not None:
            self._k_p = _option('position_gain', position_gain)
        elif t_tot > 0.0:
            self._k_p = frac / t_tot
        else:
            # No deadtime at all: the crossover is then bounded by the sampling (pi/T).
            self._k_p = frac / params.period
        if proxy_viscosity is not None:
            self._b_x = _option('proxy_viscosity', proxy_viscosity)
        else:
            self._b_x = max(params.proxy_viscosity,
                            params.estimated_stiffness * t_tot / (0.5 * math.pi
                                                                  - math.radians(pm)))
        self._den = params.proxy_mass + self._b_x * params.period
        self.tuning = {'position_gain': self._k_p, 'proxy_viscosity': self._b_x,
                       'deadtime_for_tuning': t_tot}
        self.reset()

    def reset(self):
        """Clear the proxy; the reference position restarts at the next measured position."""
        self._v_r = 0.0
        self._x_r = None
        self._state = INITIAL_STATE

    @property
    def state(self):
        """Return the last cycle's ``ControllerState`` (``v_x_raw`` is the proxy's ``v_r``)."""
        return self._state

    @property
    def reference_position(self):
        """Return ``x_r`` (m), or None before the first step."""
        return self._x_r

    def step(self, f, f_d, v, position=None):
        """
        Run one cycle and return ``u`` in [-1, 1].

        ``f``, ``f_d`` in N, ``v`` in m/s, ``position``: the encoder position ``p`` (m), which
        this algorithm needs (``ValueError`` without it).
        """
        if position is None:
            raise ValueError("algorithm 'admittance' needs the measured position: "
                             'call step(f, f_d, v, position)')
        _check_inputs(f=f, f_d=f_d, v=v, position=position)
        p = self.params
        T = p.period
        x_prev = position if self._x_r is None else self._x_r
        v_r = (p.proxy_mass * self._v_r + (f_d - f) * T) / self._den      # (11a)
        x_r = x_prev + T * v_r
        v_x = v_r + self._k_p * (x_r - position)
        u = self.model.theta_s(v_x, f)
        self._v_r, self._x_r = v_r, x_r
        self._state = _plain_state(f, f_d, v, v_r, v_x, u)
        return u


# ------------------------------------------------------------------------------------------
def valve_velocity_gain(model, force, probe=1e-3):
    """
    Return ``k_v`` (m/s per unit ``u``): the slope of ``Lambda(u, f)`` near ``u = 0``.

    Mean of ``v / Theta_s(v, f)`` for ``v = +probe`` and ``-probe`` (m/s) at ``force`` (N): at
    small openings the flow is linear in ``u`` (eq. 4), extending and retracting differ.
    """
    gains = [v / model.theta_s(v, force) for v in (probe, -probe)]
    return 0.5 * (gains[0] + gains[1])


class PIForceController:
    """
    PI force control on the valve command, with clamping anti-windup.

    No proxy and no valve-model inversion: the force error goes straight to the opening::

        e_k = f_d,k - f_k
        I_k = I_k-1 + T e_k       (held when u would saturate further: clamping)
        u_k = proj(B, K_p e_k + K_i I_k)

    Tuning rule (SIMC, Skogestad 2003, for an integrating process with deadtime): in contact,
    ``df/dt ~ K^_r k_v u(t - theta)`` with ``k_v`` the valve's velocity gain near ``u = 0`` at
    ``operating_force`` (:func:`valve_velocity_gain` on ``Theta_s``, about 0.7 m/s at 450 N)
    and ``theta = T^_d + rig_deadtime + T/2`` (the zero-order hold). With ``k = K^_r k_v`` and
    the closed-loop time constant ``tau_c = theta`` (default)::

        K_p = 1 / (k (tau_c + theta)),   T_i = 4 (tau_c + theta),   K_i = K_p / T_i

    about 46 deg of phase margin on the nominal model. Options: ``proportional_gain`` (1/N),
    ``integral_gain`` (1/(N s)), ``operating_force`` (N), ``closed_loop_time_constant`` (s),
    ``rig_deadtime`` (s).
    """

    uses_position = False

    def __init__(self, params, model=None, proportional_gain=None, integral_gain=None,
                 operating_force=450.0, closed_loop_time_constant=None,
                 rig_deadtime=RIG_DEADTIME):
        self.params = params
        self.model = model if model is not None else QuasiStaticModel()
        f_op = _option('operating_force', operating_force, positive=False)
        rig = _option('rig_deadtime', rig_deadtime, positive=False, upper=10.0)
        theta = params.estimated_deadtime + rig + 0.5 * params.period
        tau_c = (theta if closed_loop_time_constant is None
                 else _option('closed_loop_time_constant', closed_loop_time_constant))
        k_v = valve_velocity_gain(self.model, f_op)
        k = params.estimated_stiffness * k_v
        self._k_p = (1.0 / (k * (tau_c + theta)) if proportional_gain is None
                     else _option('proportional_gain', proportional_gain))
        self._k_i = (self._k_p / (4.0 * (tau_c + theta)) if integral_gain is None
                     else _option('integral_gain', integral_gain, positive=False))
        self.tuning = {'proportional_gain': self._k_p, 'integral_gain': self._k_i,
                       'valve_velocity_gain': k_v, 'deadtime_for_tuning': theta}
        self.reset()

    def reset(self):
        """Clear the integral (bumpless start from a closed valve)."""
        self._integral = 0.0
        self._state = INITIAL_STATE

    @property
    def state(self):
        """Return the last cycle's ``ControllerState`` (no velocity reference: ``v_x`` = 0)."""
        return self._state

    @property
    def integral(self):
        """Return the integral of the force error ``I`` (N s)."""
        return self._integral

    def step(self, f, f_d, v):
        """Run one cycle and return ``u`` in [-1, 1] (``f``, ``f_d`` in N, ``v`` in m/s)."""
        _check_inputs(f=f, f_d=f_d, v=v)
        e = f_d - f
        integral = self._integral + self.params.period * e
        u_raw = self._k_p * e + self._k_i * integral
        # Clamping: integrate only while it does not drive a saturated command further.
        if (u_raw > 1.0 and e > 0.0) or (u_raw < -1.0 and e < 0.0):
            integral = self._integral
            u_raw = self._k_p * e + self._k_i * integral
        u = min(1.0, max(-1.0, u_raw))
        self._integral = integral
        self._state = _plain_state(f, f_d, v, 0.0, 0.0, u)
        return u
