"""
Orifice-level dynamic model of the circuit of paper Sec. 2.2 (the simulated "truth").

The controller inverts the quasi-static model of ``hydraulics.py``; this plant is a more detailed
dynamic model of the same circuit (described in ``docs/plant.md``) so that the
modelling error between the two is what a simulation tests.

Gauge frame
    All pressures are gauge pressures in Pa with the tank at 0. The make-up check valves keep both
    chambers (and the pump line) at or above the tank, so every pressure state is ``>= 0``. Only
    the entrained-air model uses absolute pressure (``P + 101325 Pa``). ``measure()`` reports gauge
    pressures (the ROS node adds the atmosphere for ``sensor_msgs/FluidPressure``).

States
    pump-line pressure ``P_s``, head and rod chamber pressures ``P_h``, ``P_r`` (Pa), rod position
    ``p`` (m, 0 = fully retracted, positive extends) and velocity ``v`` (m/s), spool position ``x``
    (opening ratio in [-1, 1]) and its rate, plus a queue of past commands (transport delay).

Model (SI units)
    * Chambers, eq. (7) with position-dependent volumes ``V_h = V_h0 + A_h p``,
      ``V_r = V_r0 + A_r (stroke - p)`` (guarded to a minimum) and a pressure-dependent effective
      bulk modulus with entrained air: ``1/E(P) = 1/E_oil + 1/E_hose + a0 p_atm / (P + p_atm)^2``.
      The last term is Boyle's law (isothermal) for an air volume fraction ``a0`` measured at
      atmospheric pressure, to first order in ``a0`` (the standard isothermal entrained-air model,
      e.g. Simscape Fluids' isothermal liquid with ``n = 1``, for ``a0 << 1``). ``E_hose`` lumps
      the compliance of hoses and cylinder walls into the whole chamber volume.
    * Orifices, eq. (4), regularised near zero pressure drop (Simscape / Modelica):
      ``q = c a dP / (dP^2 + p_cr^2)^(1/4)``, ``c = C a_max sqrt(2/rho)``, ``a`` the opening.
    * Main valves mapped from the spool by eq. (3). The effective opening of each open valve is
      ``w_d * gain(w_d)`` where ``w_d`` is the spool stroke beyond the dead zone (rescaled to
      [0, 1]) and ``gain`` is piecewise linear through ``(0, flow_gain)``,
      ``(flow_gain_knee, flow_gain_at_knee)`` and ``(1, 1)``: the delivered flow is
      ``flow_gain`` times nominal at tiny openings (metering notches, compensated overlap) and
      reaches the data-sheet law at full stroke. With ``flow_gain_at_knee = 1`` this is a ramp
      from ``g`` to nominal at the knee.
    * Constant pump flow ``Q``; bleed orifice ``c_b u_b``; pump, head and rod reliefs open
      linearly between the set pressure and set + ``relief_override`` (where each passes ``Q``);
      the load-holding check valve sits in series with the P-port of the spool and opens above
      ``load_check_cracking_pressure``; make-up checks from tank are ideal (a stiff conductance
      plus an exact projection to the tank pressure, i.e. zero cracking in the gauge frame).
    * Mechanics, eq. (10b): ``M dv/dt = A_h P_h - A_r P_r + f_r + g - B v - friction(v)``, with
      optional Coulomb + Stribeck friction (smoothed sign), stiff penalty end stops at ``p = 0``
      and ``p = stroke``, and a unilateral environment at ``contact_position``:
      ``f_r = -max(0, K_r d + B_r dd/dt + K_m (d - z))`` for ``d = p - p_0 > 0``, else 0 (it
      never pulls). The optional relaxing branch (``K_m``, a spring in series with a damper of
      time constant ``tau_m``: ``dz/dt = (max(d, 0) - z) / tau_m``) makes a rubber stiffer in
      fast motion than statically, its force relaxing away at rest (standard linear solid).
    * Pressure sensors: an optional first-order lag ``pressure_sensor_time_constant`` (sensor,
      amplifier, anti-alias filter) between the chamber pressures and ``measure()``.
    * Spool: second-order lag ``x'' = w_n^2 (u(t - transport_delay) - x) - 2 zeta w_n x'``,
      limited to [-1, 1].

Numerics
    The plant is stiff (oil/mass mode ~1e3 rad/s, reliefs and orifices with time constants of
    ~1e-5 s). Each internal step is one backward-Euler step: first the (one-way coupled, linear)
    spool, then the pressures and the velocity ``(P_s, P_h, P_r, v)`` together by Newton's method
    with the 4x4 Jacobian eliminated by hand (an arrowhead structure: two scalar eliminations and a
    2x2 solve), in plain Python floats. The position follows ``p_{k+1} = p_k + h v_{k+1}``. The
    chamber equations are written in the conservative form ``V (psi(P_{k+1}) - psi(P_k)) / h =
    sum(q) - dV/dt`` with ``psi' = 1/E``, so the air nonlinearity is integrated exactly.
    ``HydraulicPlant.derivatives`` exposes the same continuous-time right-hand side for reference
    solvers.
"""

from collections import deque
import math

# The parameters and output records live in sim.plant_params; they are re-exported here, where
# every user of the plant has always imported them from.
from hydro_force_control.sim.plant_params import (  # noqa: F401
    ENVIRONMENTS, Measurement, P_ATM, PlantParams, PRESETS, STATE_NAMES, Truth)
from hydro_force_control.spec import is_finite_number
import numpy as np

_MIN_VOLUME_FRACTION = 0.1  # V >= 0.1 V_0: guard against a chamber volume going to zero.
_NEWTON_MAX_ITER = 20
_NEWTON_TOL_P = 1.0  # Pa
_NEWTON_TOL_V = 1.0e-7  # m/s
_TIME_EPS = 1e-9  # s, switching instants closer than this are merged


class HydraulicPlant:
    """Orifice-level dynamic plant; ``advance(u, duration)`` integrates it by backward Euler."""

    def __init__(self, params=None):
        self.params = params if params is not None else PlantParams()
        if not isinstance(self.params, PlantParams):
            raise ValueError(f'params must be a PlantParams, got {self.params!r}')
        pp = self.params
        a = pp.actuator
        self._Q = a.Q
        self._Ah = a.A_h
        self._Ar = a.A_r
        self._PM = a.P_M
        self._PhM = a.P_hM
        self._PrM = a.P_rM
        self._c_ph = a.flow_coefficient(a.a_ph)
        self._c_pr = a.flow_coefficient(a.a_pr)
        self._c_th = a.flow_coefficient(a.a_th)
        self._c_tr = a.flow_coefficient(a.a_tr)
        self._cbub = a.flow_coefficient(a.a_b) * a.u_b
        self._k_rel = a.Q / pp.relief_override
        self._pcr2 = pp.transition_pressure ** 2
        self._crack = pp.load_check_cracking_pressure
        self._g_mu = pp.makeup_conductance
        self._comp = 1.0 / pp.oil_bulk_modulus + 1.0 / pp.hose_bulk_modulus
        self._air = pp.air_fraction * P_ATM
        self._wn = 2.0 * math.pi * pp.spool_natural_frequency
        self._zeta = pp.spool_damping
        self._dz = pp.spool_dead_zone
        self._g = pp.flow_gain
        self._knee = pp.flow_gain_knee
        self._gk = pp.flow_gain_at_knee
        self._M = pp.mass
        self._B = pp.viscosity
        self._stroke = pp.stroke
        self._Vh0 = pp.head_dead_volume
        self._Vr0 = pp.rod_dead_volume
        self._Vs = pp.pump_line_volume
        self._env = pp.environment != 'free'
        self._p0 = pp.contact_position
        self._Kr = pp.environment_stiffness
        self._Br = pp.environment_damping
        self._Km = pp.environment_relaxation_stiffness
        self._tau_m = pp.environment_relaxation_time
        self._tau_s = pp.pressure_sensor_time_constant
        self._Ks = pp.end_stop_stiffness
        self._Bs = pp.end_stop_damping
        self._gext = pp.external_force
        self._Fc = pp.coulomb_friction
        self._Fs = pp.stribeck_friction if pp.stribeck_friction > 0.0 else pp.coulomb_friction
        self._vs = pp.stribeck_velocity
        self._ve = pp.friction_smoothing_velocity
        self._friction = self._Fc > 0.0 or self._Fs > 0.0
        self._delay = pp.transport_delay
        self._h = pp.internal_step
        self.reset()

    # ------------------------------------------------------------------ public API
    def reset(self):
        """Return to the initial state (time 0, rod at rest, spool closed, noise reseeded)."""
        pp = self.params
        self._t = 0.0
        self._p = float(pp.initial_position)
        self._v = 0.0
        self._x = 0.0
        self._xd = 0.0
        self._ph = float(pp.initial_head_pressure)
        self._pr = self._ph * self._Ah / self._Ar
        self._ps = self._standby_pump_pressure()
        self._ph_s = self._ph           # what the (lagging) pressure sensors read
        self._pr_s = self._pr
        self._z = 0.0                   # displacement of the relaxing branch's damper
        self._hrel = False
        self._rrel = False
        self._history = deque([(-math.inf, 0.0)])
        self._rng = np.random.default_rng(pp.noise_seed)
        self._noise = (0.0, 0.0)
        self._draw_noise()

    @property
    def time(self):
        """Return the simulated time in s since the last reset."""
        return self._t

    def advance(self, u, duration):
        """
        Apply the command ``u`` (clipped to [-1, 1]) as a zero-order hold for ``duration`` s.

        The interval (split at the instants where earlier commands arrive through the transport
        delay) is integrated by ``ceil(length / internal_step)`` equal backward-Euler steps.
        """
        if not is_finite_number(u):
            raise ValueError(f'u must be a finite number, got {u!r}')
        if not is_finite_number(duration) or duration < 0.0:
            raise ValueError(f'duration must be a finite number >= 0, got {duration!r}')
        u = min(1.0, max(-1.0, float(u)))
        duration = float(duration)
        if duration == 0.0:
            return
        t0 = self._t
        t1 = t0 + duration
        if self._delay <= 0.0:
            self._integrate(duration, u)
        else:
            # Transport delay: the command issued at t_i acts from t_i + delay. The interval is
            # split exactly at those switching instants so the delay is not rounded to the step.
            delay = self._delay
            hist = self._history
            hist.append((t0, u))
            cur = t0
            while cur < t1 - _TIME_EPS:
                while len(hist) > 1 and hist[1][0] + delay <= cur + _TIME_EPS:
                    hist.popleft()
                end = t1
                if len(hist) > 1:
                    end = min(t1, hist[1][0] + delay)
                if end - cur > _TIME_EPS:
                    self._integrate(end - cur, hist[0][1])
                cur = end
        self._t = t0 + duration
        self._draw_noise()

    def _integrate(self, duration, cmd):
        # ceil(duration / internal_step) equal backward-Euler steps with a constant command.
        n = max(1, math.ceil(duration / self._h - 1e-9))
        h = duration / n
        step = self._step
        if self._tau_s > 0.0:
            # Sensor lag, exact for a pressure held over the step.
            a = -math.expm1(-h / self._tau_s)
            for _ in range(n):
                step(h, cmd)
                self._ph_s += a * (self._ph - self._ph_s)
                self._pr_s += a * (self._pr - self._pr_s)
        else:
            for _ in range(n):
                step(h, cmd)

    def measure(self):
        """Return the sensor values (gauge pressures with seeded noise, quantised encoder)."""
        res = self.params.encoder_resolution
        # Incremental encoder: the count of whole resolution steps passed (floor), 0 at p = 0.
        pos = math.floor(self._p / res + 1e-9) * res
        if self._tau_s > 0.0:
            ph, pr = self._ph_s, self._pr_s
        else:
            ph, pr = self._ph, self._pr
        return Measurement(self._t, ph + self._noise[0], pr + self._noise[1], pos)

    def truth(self):
        """Return the ground truth: forces, motion, spool, pressures and the relief flag."""
        f = self._Ah * self._ph - self._Ar * self._pr
        fc = self._contact_force(self._p, self._v, self._z)
        f_hm = self._Ah * self._PhM
        f_rm = self._Ar * self._PrM
        at_relief = self._hrel or self._rrel or f >= f_hm or f <= -f_rm
        return Truth(self._t, f, fc, self._p, self._v, self._env and self._p > self._p0,
                     self._x, self._ps, self._ph, self._pr, bool(at_relief))

    def state(self):
        """
        Return the continuous state as a tuple ordered as ``STATE_NAMES``.

        The pressure sensors' lag states are part of the sensors, not of the plant: not here.
        """
        return (self._ps, self._ph, self._pr, self._p, self._v, self._x, self._xd, self._z)

    def derivatives(self, state, u):
        """
        Continuous-time right-hand side ``d state / dt`` for the spool command ``u``.

        The same element laws as the stepper, for reference solvers (e.g. scipy Radau). It omits
        what is not an ODE: the transport delay (``u`` is the delayed command), the spool limits
        and the projection of the make-ups (a smooth scenario stays inside them).
        """
        ps, ph, pr, p, v, x, xd, z = (float(s) for s in state)
        fl = self._flows(ps, ph, pr, self._opening(x), x)
        qs, qh, qr = fl[0], fl[1], fl[2]
        vh, vr = self._volumes(p)
        dps = qs / (self._Vs * self._dpsi(ps))
        dph = (qh - self._Ah * v) / (vh * self._dpsi(ph))
        dpr = (qr + self._Ar * v) / (vr * self._dpsi(pr))
        force, _ = self._mech_force(ph, pr, p, v, 0.0, z)
        dv = force / self._M
        dxd = self._wn * self._wn * (u - x) - 2.0 * self._zeta * self._wn * xd
        dz = (max(p - self._p0, 0.0) - z) / self._tau_m
        return (dps, dph, dpr, v, dv, xd, dxd, dz)

    # ------------------------------------------------------------------ model pieces
    def _draw_noise(self):
        std = self.params.pressure_noise_std
        if std > 0.0:
            n = self._rng.normal(0.0, std, 2)
            self._noise = (float(n[0]), float(n[1]))

    def _standby_pump_pressure(self):
        # Q = c_b u_b sqrt(P) + k_rel (P - P_M) with the spool closed (Newton, monotone).
        ps = self._PM
        for _ in range(50):
            q, g = self._orifice(self._cbub, ps)
            r = q - self._Q
            dr = g
            if ps > self._PM:
                r += self._k_rel * (ps - self._PM)
                dr += self._k_rel
            step = r / dr
            ps -= step
            if abs(step) < 1e-6:
                break
        return max(ps, 0.0)

    def _orifice(self, cu, dp):
        # Regularised eq. (4): q = c u dP / (dP^2 + p_cr^2)^(1/4), and dq/ddP.
        s = dp * dp + self._pcr2
        r = s ** -0.25
        return cu * dp * r, cu * r * (s - 0.5 * dp * dp) / s

    def _psi(self, p):
        # psi(P) = int dP / E(P): linear oil + hose part, Boyle-law air part.
        return self._comp * p - self._air / (p + P_ATM)

    def _dpsi(self, p):
        a = p + P_ATM
        return self._comp + self._air / (a * a)

    def _volumes(self, p):
        vh = max(self._Vh0 + self._Ah * p, _MIN_VOLUME_FRACTION * self._Vh0)
        vr = max(self._Vr0 + self._Ar * (self._stroke - p), _MIN_VOLUME_FRACTION * self._Vr0)
        return vh, vr

    def _opening(self, x):
        # Effective main-valve opening of eq. (3) for spool position x: dead zone, then flow gain.
        w = abs(x)
        dz = self._dz
        if w <= dz:
            return 0.0
        wd = (w - dz) / (1.0 - dz)
        knee = self._knee
        if wd <= knee:
            return wd * (self._g + (self._gk - self._g) * wd / knee)
        if knee >= 1.0:
            return wd * self._gk
        return wd * (self._gk + (1.0 - self._gk) * (wd - knee) / (1.0 - knee))

    def _flows(self, ps, ph, pr, a, x):
        """
        Net inflows into the pump line, head, rod (m^3/s) and their conductances (m^3/(s Pa)).

        Returns ``(q_s, q_h, q_r, g_ss, g_hh, g_rr, g_ph, g_pr, head_relief, rod_relief)``
        where ``g_ph`` / ``g_pr`` couple the pump line with the head / rod (through the spool).
        The regularised orifice law (``_orifice``) is written out inline for each valve on
        purpose: this runs several times per Newton iteration, the innermost loop of the plant,
        where a Python call per valve is a noticeable share of the cost.
        """
        pcr2 = self._pcr2
        k_rel = self._k_rel
        # Bleed and pump relief.
        s = ps * ps + pcr2
        r = s ** -0.25
        q_s = self._Q - self._cbub * ps * r
        g_ss = self._cbub * r * (s - 0.5 * ps * ps) / s
        if ps > self._PM:
            q_s -= k_rel * (ps - self._PM)
            g_ss += k_rel
        q_h = 0.0
        q_r = 0.0
        g_hh = 0.0
        g_rr = 0.0
        g_ph = 0.0
        g_pr = 0.0
        if a > 0.0:
            if x > 0.0:
                # u_ph = u_tr = a: pump -> (load check) -> head; rod -> tank.
                dp = ps - ph - self._crack
                if dp > 0.0:
                    cu = self._c_ph * a
                    s = dp * dp + pcr2
                    r = s ** -0.25
                    q = cu * dp * r
                    g_ph = cu * r * (s - 0.5 * dp * dp) / s
                    q_s -= q
                    q_h += q
                cu = self._c_tr * a
                s = pr * pr + pcr2
                r = s ** -0.25
                q_r -= cu * pr * r
                g_rr += cu * r * (s - 0.5 * pr * pr) / s
            else:
                # u_pr = u_th = a: pump -> (load check) -> rod; head -> tank.
                dp = ps - pr - self._crack
                if dp > 0.0:
                    cu = self._c_pr * a
                    s = dp * dp + pcr2
                    r = s ** -0.25
                    q = cu * dp * r
                    g_pr = cu * r * (s - 0.5 * dp * dp) / s
                    q_s -= q
                    q_r += q
                cu = self._c_th * a
                s = ph * ph + pcr2
                r = s ** -0.25
                q_h -= cu * ph * r
                g_hh += cu * r * (s - 0.5 * ph * ph) / s
        h_open = ph > self._PhM
        if h_open:
            q_h -= k_rel * (ph - self._PhM)
            g_hh += k_rel
        elif ph < 0.0:
            q_h -= self._g_mu * ph
            g_hh += self._g_mu
        r_open = pr > self._PrM
        if r_open:
            q_r -= k_rel * (pr - self._PrM)
            g_rr += k_rel
        elif pr < 0.0:
            q_r -= self._g_mu * pr
            g_rr += self._g_mu
        if ps < 0.0:
            q_s -= self._g_mu * ps
            g_ss += self._g_mu
        return (q_s, q_h, q_r, g_ss + g_ph + g_pr, g_hh + g_ph, g_rr + g_pr, g_ph, g_pr,
                h_open, r_open)

    def _contact_force(self, p, v, z):
        # Unilateral environment of eq. (14)/Remark 5: pushes back, never pulls.
        if not self._env:
            return 0.0
        d = p - self._p0
        if d <= 0.0:
            return 0.0
        return max(0.0, self._Kr * d + self._Br * v + self._Km * (d - z))

    def _mech_force(self, ph, pr, p, v, h, z):
        """
        Net force of eq. (10b) on the mass and its derivative wrt v along p = p_k + h v.

        ``z`` is the relaxing branch's damper displacement at the start of the step; its
        backward-Euler update ``z' = (z + (h / tau) d) / (1 + h / tau)`` makes the branch a
        spring ``K_m / (1 + h / tau)`` about ``z`` within the step (``h = 0``: the ODE).
        """
        force = self._Ah * ph - self._Ar * pr + self._gext - self._B * v
        dfdv = -self._B
        if self._env:
            d = p - self._p0
            if d > 0.0:
                fc = self._Kr * d + self._Br * v
                km = 0.0
                if self._Km > 0.0:
                    km = self._Km / (1.0 + h / self._tau_m)
                    fc += km * (d - z)
                if fc > 0.0:
                    force -= fc
                    dfdv -= (self._Kr + km) * h + self._Br
        if p < 0.0:
            fs = -self._Ks * p - self._Bs * v
            if fs > 0.0:
                force += fs
                dfdv -= self._Ks * h + self._Bs
        elif p > self._stroke:
            fs = self._Ks * (p - self._stroke) + self._Bs * v
            if fs > 0.0:
                force -= fs
                dfdv -= self._Ks * h + self._Bs
        if self._friction:
            ve = self._ve
            vs = self._vs
            root = math.sqrt(v * v + ve * ve)
            sgn = v / root
            dsgn = ve * ve / (root * root * root)
            e = math.exp(-(v / vs) ** 2)
            level = self._Fc + (self._Fs - self._Fc) * e
            dlevel = (self._Fs - self._Fc) * e * (-2.0 * v / (vs * vs))
            force -= level * sgn
            dfdv -= level * dsgn + dlevel * sgn
        return force, dfdv

    def _step(self, h, cmd):
        """One backward-Euler step of length h with the (delayed) spool command cmd."""
        # Spool: linear second-order lag, backward Euler, then the stroke limits [-1, 1].
        wn = self._wn
        xd = (self._xd + h * wn * wn * (cmd - self._x)) / (
            1.0 + 2.0 * self._zeta * wn * h + wn * wn * h * h)
        x = self._x + h * xd
        if x > 1.0:
            x, xd = 1.0, 0.0
        elif x < -1.0:
            x, xd = -1.0, 0.0
        self._x = x
        self._xd = xd
        a = self._opening(x)

        # Pressures and velocity: Newton on the backward-Euler residuals.
        ps0, ph0, pr0, p0, v0, z0 = self._ps, self._ph, self._pr, self._p, self._v, self._z
        psi = self._psi
        dpsi = self._dpsi
        psi_s0, psi_h0, psi_r0 = psi(ps0), psi(ph0), psi(pr0)
        ah, ar, m = self._Ah, self._Ar, self._M
        vs_h = self._Vs / h
        ps, ph, pr, v = ps0, ph0, pr0, v0
        h_open = r_open = False
        for _ in range(_NEWTON_MAX_ITER):
            p = p0 + h * v
            vh, vr = self._volumes(p)
            (q_s, q_h, q_r, g_ss, g_hh, g_rr, g_ph, g_pr, h_open, r_open) = self._flows(
                ps, ph, pr, a, x)
            force, dfdv = self._mech_force(ph, pr, p, v, h, z0)
            r_s = vs_h * (psi(ps) - psi_s0) - q_s
            r_h = vh / h * (psi(ph) - psi_h0) - q_h + ah * v
            r_r = vr / h * (psi(pr) - psi_r0) - q_r - ar * v
            r_v = m * (v - v0) / h - force
            j_ss = vs_h * dpsi(ps) + g_ss
            j_hh = vh / h * dpsi(ph) + g_hh
            j_rr = vr / h * dpsi(pr) + g_rr
            j_vv = m / h - dfdv
            # Eliminate dPs (row s) and dv (row v), then solve the 2x2 system in dPh, dPr.
            i_s = 1.0 / j_ss
            i_v = 1.0 / j_vv
            a11 = j_hh - g_ph * g_ph * i_s + ah * ah * i_v
            a22 = j_rr - g_pr * g_pr * i_s + ar * ar * i_v
            a12 = -g_ph * g_pr * i_s - ah * ar * i_v
            b1 = -r_h - g_ph * r_s * i_s + ah * r_v * i_v
            b2 = -r_r - g_pr * r_s * i_s - ar * r_v * i_v
            det = a11 * a22 - a12 * a12
            d_ph = (b1 * a22 - a12 * b2) / det
            d_pr = (a11 * b2 - a12 * b1) / det
            d_ps = (-r_s + g_ph * d_ph + g_pr * d_pr) * i_s
            d_v = (-r_v + ah * d_ph - ar * d_pr) * i_v
            # Keep the iterate where psi is defined (absolute pressure > 0).
            ps = max(ps + d_ps, -0.5 * P_ATM)
            ph = max(ph + d_ph, -0.5 * P_ATM)
            pr = max(pr + d_pr, -0.5 * P_ATM)
            v += d_v
            if (abs(d_ph) < _NEWTON_TOL_P and abs(d_pr) < _NEWTON_TOL_P
                    and abs(d_ps) < _NEWTON_TOL_P and abs(d_v) < _NEWTON_TOL_V):
                break
        # Ideal make-up checks: project the (tiny) undershoot back to the tank pressure.
        self._ps = ps if ps > 0.0 else 0.0
        self._ph = ph if ph > 0.0 else 0.0
        self._pr = pr if pr > 0.0 else 0.0
        self._v = v
        self._p = p0 + h * v
        if self._Km > 0.0:
            a = h / self._tau_m
            self._z = (z0 + a * max(self._p - self._p0, 0.0)) / (1.0 + a)
        self._hrel = h_open
        self._rrel = r_open
