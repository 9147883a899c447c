"""
Quasi-static model of the valve-manipulated actuator of paper Sec. 2.2 (Gamma, Lambda, Theta_s).

Derived in ``docs/model.md``: the relations (5) among the rod velocity ``v``
(m/s, positive extends), the command ``u`` in [-1, 1] (mapped to the four main valves by eq. 3)
and the actuator force ``f = A_h P_h - A_r P_r`` (N) for the circuit with a constant-flow pump,
a fixed bleed, a pump relief, head and rod port reliefs with make-up checks and a load check.
Relief and check valves are ideal; orifices follow eq. (4). Tank pressure is 0 (gauge).

Everything here is plain Python floats (no numpy, no ROS) because ``theta_s`` runs once per
control cycle and must be cheap.
"""

from dataclasses import dataclass
import math

from hydro_force_control.spec import check_field_ranges, check_finite as _check_finite, param

INF = math.inf

#: The fields of :class:`ActuatorParams` that only the controller's model has: the simulated
#: plant's valve has its own flow-gain fields (``PlantParams.flow_gain``, ``flow_gain_knee``),
#: so the plant node does not declare these (a value there would change nothing).
MODEL_ONLY_FIELDS = ('flow_gain', 'flow_gain_knee')


@dataclass(frozen=True)
class ActuatorParams:
    """
    Circuit parameters of the actuator, SI units; defaults are the paper's Table 1.

    Attributes
    ----------
    Q : pump flow rate, m^3/s (constant-flow pump).
    A_h, A_r : head-side and rod-side piston areas, m^2.
    P_hM, P_rM, P_M : head-port, rod-port and pump relief pressures, Pa (gauge).
    u_b : fixed opening ratio of the bleed valve, in (0, 1].
    a_ph, a_pr, a_th, a_tr : maximum opening areas of the four main valves, m^2
        (pump-to-head, pump-to-rod, head-to-tank, rod-to-tank).
    a_b : maximum opening area of the bleed valve, m^2.
    C : discharge coefficient of all five valves (dimensionless).
    rho : oil density, kg/m^3.
    flow_gain, flow_gain_knee : optional flow-gain shape of the four main valves (an extension
        of the paper's model, see :meth:`QuasiStaticModel.opening`): the effective opening of
        a command ``u`` is ``|u| (g + (1 - g) min(1, |u| / knee))``, so the valve passes ``g``
        times the nominal flow at tiny openings and the nominal flow from ``knee`` on. The
        defaults ``g = 1`` (any knee) give the paper's model exactly: opening = ``|u|``. The
        controller's model only (:data:`MODEL_ONLY_FIELDS`): the simulated plant has its own.

    """

    Q: float = param(4.17e-4, 'Pump flow rate (constant-flow pump)', 'm^3/s')
    A_h: float = param(8.04e-4, 'Head-side piston area', 'm^2')
    A_r: float = param(5.50e-4, 'Rod-side piston area', 'm^2')
    P_hM: float = param(2.0e6, 'Head-port relief pressure (gauge)', 'Pa')
    P_rM: float = param(2.0e6, 'Rod-port relief pressure (gauge)', 'Pa')
    P_M: float = param(2.0e6, 'Pump relief pressure (gauge)', 'Pa')
    u_b: float = param(0.1, 'Fixed opening ratio of the bleed valve', '1', hi=1.0)
    a_ph: float = param(1.9e-5, 'Maximum opening area, pump-to-head valve', 'm^2')
    a_pr: float = param(1.9e-5, 'Maximum opening area, pump-to-rod valve', 'm^2')
    a_th: float = param(1.9e-5, 'Maximum opening area, head-to-tank valve', 'm^2')
    a_tr: float = param(1.9e-5, 'Maximum opening area, rod-to-tank valve', 'm^2')
    a_b: float = param(8.2e-6, 'Maximum opening area of the bleed valve', 'm^2')
    C: float = param(0.6, 'Discharge coefficient of all five valves', '1')
    rho: float = param(880.0, 'Oil density', 'kg/m^3')
    # The extension: 1 and 1 are the paper's model (identify fits them from a recording).
    flow_gain: float = param(1.0, 'Flow-gain ratio g of the main valves at small openings '
                             "(1: the paper's model)", '1', hi=1.0)
    flow_gain_knee: float = param(1.0, 'Command |u| from which the main valves pass their '
                                  'nominal flow (with flow_gain < 1)', '1', hi=1.0)

    def __post_init__(self):
        check_field_ranges(self)

    def flow_coefficient(self, area):
        """Return ``c = C a sqrt(2 / rho)`` of eq. (4) for an opening area ``a`` (m^2)."""
        return self.C * area * math.sqrt(2.0 / self.rho)


class QuasiStaticModel:
    """
    Gamma, Lambda and Theta_s of the quasi-static actuator model (paper eqs. 5-6).

    ``at_wall`` selects Theta_s where ``f`` is at or beyond the relief limit opposite to ``v``:
    ``'zero'`` (the paper's choice, Sec. 2.2 / Fig. 3d: ``u = 0``) or ``'continuous'`` (the wall
    opening ``u_wall(v)``, which also satisfies eq. 6 and keeps Theta_s continuous in ``f``).
    """

    AT_WALL_CHOICES = ('zero', 'continuous')

    def __init__(self, params=None, at_wall='zero'):
        if at_wall not in self.AT_WALL_CHOICES:
            raise ValueError(f'at_wall must be one of {self.AT_WALL_CHOICES}, got {at_wall!r}')
        self.params = params if params is not None else ActuatorParams()
        self.at_wall = at_wall
        p = self.params
        self._c_ph = p.flow_coefficient(p.a_ph)
        self._c_pr = p.flow_coefficient(p.a_pr)
        self._c_th = p.flow_coefficient(p.a_th)
        self._c_tr = p.flow_coefficient(p.a_tr)
        self._cbub = p.flow_coefficient(p.a_b) * p.u_b
        self.F_hM = p.A_h * p.P_hM
        self.F_rM = p.A_r * p.P_rM
        self.P_s0 = self.pump_pressure(0.0)
        # Lower ends of the load-holding bands at v = 0 (docs/model.md, section 3).
        self._hold_hi = p.A_h * min(self.P_s0, p.P_hM)
        self._hold_lo = -p.A_r * min(self.P_s0, p.P_rM)
        # The flow-gain shape (an extension): with g = 1 the opening is the command itself and
        # every method below is the paper's model bit for bit.
        self._shaped = p.flow_gain != 1.0
        self._g = p.flow_gain
        self._c2 = (1.0 - p.flow_gain) / p.flow_gain_knee
        self._knee = p.flow_gain_knee

    # ------------------------------------------------------------------ flow-gain shape
    def opening(self, u):
        """
        Return the effective opening ``w(u)`` in [-1, 1] of the main valves for a command ``u``.

        ``w = sign(u) |u| (g + (1 - g) min(1, |u| / knee))`` with ``g = flow_gain`` and
        ``knee = flow_gain_knee``: a valve that passes ``g`` times its nominal flow at tiny
        openings and its nominal flow from ``knee`` on (continuous, strictly increasing,
        ``w(+-1) = +-1``). Eqs. (3)-(6) hold with ``w`` in place of ``u``; with ``g = 1`` (the
        default) ``w = u``, the paper's model.
        """
        if not self._shaped:
            return u
        a = abs(u)
        w = a * (self._g + (1.0 - self._g) * min(1.0, a / self._knee))
        return w if u >= 0.0 else -w

    def command(self, w):
        """
        Return the command ``u`` whose effective opening is ``w`` (the inverse of :meth:`opening`).

        Below the knee ``w = g |u| + c |u|^2`` with ``c = (1 - g) / knee``, solved in the
        cancellation-free form ``|u| = 2 |w| / (g + sqrt(g^2 + 4 c |w|))``; above it ``u = w``.
        """
        if not self._shaped:
            return w
        a = abs(w)
        if a >= self._knee:
            u = a
        else:
            u = 2.0 * a / (self._g + math.sqrt(self._g * self._g + 4.0 * self._c2 * a))
        return u if w >= 0.0 else -u

    # ------------------------------------------------------------------ circuit pieces
    def force_limits(self):
        """Return the force range ``(-F_rM, F_hM)`` (N) set by the port reliefs."""
        return (-self.F_rM, self.F_hM)

    def pump_pressure(self, q):
        """
        Pump-line pressure ``P_s^A(q)`` (Pa) when a flow ``q`` (m^3/s) leaves towards the valve.

        Bleed plus pump relief balance (docs/model.md, section 2):
        ``min(((Q - q) / (c_b u_b))^2, P_M)``, and 0 once the actuator takes the whole pump flow.
        """
        p = self.params
        if q >= p.Q:
            return 0.0
        return min(((p.Q - q) / self._cbub) ** 2, p.P_M)

    # ------------------------------------------------------------------ Gamma
    def gamma(self, v, u):
        """
        Return the closed force interval ``Gamma(v, u) = (f_lo, f_hi)`` in N (docs/model.md, 3).

        ``v`` in m/s, ``u`` in [-1, 1]. A singleton is returned as ``(f, f)``.
        """
        _check_finite('v', v)
        _check_finite('u', u)
        if abs(u) > 1.0:
            raise ValueError(f'u must be in [-1, 1], got {u!r}')
        u = self.opening(u)
        if u > 0.0:
            if v > 0.0:
                f = self._force_extending(v, u)
                return (f, f)
            if v == 0.0:
                return (self._hold_hi, self.F_hM)
            return (self.F_hM, self.F_hM)
        if u < 0.0:
            if v < 0.0:
                f = self._force_retracting(-v, -u)
                return (f, f)
            if v == 0.0:
                return (-self.F_rM, self._hold_lo)
            return (-self.F_rM, -self.F_rM)
        if v > 0.0:
            return (-self.F_rM, -self.F_rM)
        if v < 0.0:
            return (self.F_hM, self.F_hM)
        return (-self.F_rM, self.F_hM)

    def _force_extending(self, v, w):
        # u > 0, v > 0: the head is fed from the pump (meter-in), the rod drains (meter-out).
        p = self.params
        return self._metered_force(p.A_h, self._c_ph, p.P_hM, p.A_r, self._c_tr, p.P_rM, v, w)

    def _force_retracting(self, s, w):
        # u < 0, v < 0 with s = |v|, w = |u|: the mirror image, rod fed and head drained.
        p = self.params
        return -self._metered_force(p.A_r, self._c_pr, p.P_rM, p.A_h, self._c_th, p.P_hM, s, w)

    def _metered_force(self, A_in, c_in, P_in, A_out, c_out, P_out, s, w):
        # The meter-in pressure is the projection of H (docs/model.md, 3), the meter-out one an
        # orifice to tank capped by its relief; returns A_in P_in - A_out P_out at speed s.
        q = A_in * s
        p_in = min(max(self.pump_pressure(q) - (q / (c_in * w)) ** 2, 0.0), P_in)
        p_out = min((A_out * s / (c_out * w)) ** 2, P_out)
        return A_in * p_in - A_out * p_out

    def gamma_range(self, v):
        """Return ``Gamma(v, B)``, the forces reachable at velocity ``v`` with some ``u`` in B."""
        if v > 0.0:
            return (-self.F_rM, self.gamma(v, 1.0)[1])
        if v < 0.0:
            return (self.gamma(v, -1.0)[0], self.F_hM)
        return (-self.F_rM, self.F_hM)

    # ------------------------------------------------------------------ Lambda
    def wall_velocity(self, u):
        """
        Return ``v_wall(u)`` (m/s): where Gamma(., u) reaches the relief wall (docs/model.md, 4).

        For ``u > 0`` the smallest ``v`` with ``Gamma(v, u) = -F_rM``; for ``u < 0`` the largest
        ``v`` with ``Gamma(v, u) = F_hM``. Zero for ``u = 0``.
        """
        return self._wall_velocity(self.opening(u))

    def _wall_velocity(self, u):
        # u is the effective opening here (as in every private method).
        p = self.params
        if u > 0.0:
            cu = self._c_ph * u
            head_empty = min(p.Q * cu / (cu + self._cbub), cu * math.sqrt(p.P_M)) / p.A_h
            return max(head_empty, self._c_tr * u * math.sqrt(p.P_rM) / p.A_r)
        if u < 0.0:
            cw = -self._c_pr * u
            rod_empty = min(p.Q * cw / (cw + self._cbub), cw * math.sqrt(p.P_M)) / p.A_r
            return -max(rod_empty, -self._c_th * u * math.sqrt(p.P_hM) / p.A_h)
        return 0.0

    def lam(self, u, f):
        """
        Return ``Lambda(u, f) = (v_lo, v_hi)`` in m/s, or ``None`` when it is empty.

        Closed-form walls and holding bands, bisection on the strictly monotone Gamma(., u) in the
        interior (docs/model.md, section 4). Unbounded ends are ``-inf`` / ``inf``.
        """
        _check_finite('u', u)
        _check_finite('f', f)
        if abs(u) > 1.0:
            raise ValueError(f'u must be in [-1, 1], got {u!r}')
        if f > self.F_hM or f < -self.F_rM:
            return None
        u = self.opening(u)
        if u == 0.0:
            if f == self.F_hM:
                return (-INF, 0.0)
            if f == -self.F_rM:
                return (0.0, INF)
            return (0.0, 0.0)
        if u > 0.0:
            if f == self.F_hM:
                return (-INF, 0.0)
            if f == -self.F_rM:
                return (self._wall_velocity(u), INF)
            if f >= self._hold_hi:
                return (0.0, 0.0)
            v = self._bisect(lambda x: self._force_extending(x, u) - f, 0.0,
                             self._wall_velocity(u))
            return (v, v)
        if f == -self.F_rM:
            return (0.0, INF)
        if f == self.F_hM:
            return (-INF, self._wall_velocity(u))
        if f <= self._hold_lo:
            return (0.0, 0.0)
        v = -self._bisect(lambda s: f - self._force_retracting(s, -u), 0.0,
                          -self._wall_velocity(u))
        return (v, v)

    @staticmethod
    def _bisect(fun, lo, hi):
        # fun is continuous and strictly decreasing on (lo, hi), fun(lo+) > 0 > fun(hi).
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if mid <= lo or mid >= hi:
                break
            if fun(mid) > 0.0:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)

    # ------------------------------------------------------------------ Theta_s
    def theta_s(self, v, f, at_wall=None):
        """
        Return ``u = Theta_s(v, f)`` in [-1, 1], the single-valued inverse of eq. (6).

        Exact closed form (docs/model.md, 5.2): at fixed ``v`` the force is piecewise linear in
        ``y = 1/u^2``, so the segment where it passes ``f`` is interpolated exactly.
        ``v`` in m/s, ``f`` in N. ``at_wall`` overrides the model's wall choice. Every finite
        input gives a command in [-1, 1]; a non-finite one raises ``ValueError``. With a
        flow-gain shape the opening found is turned into its command (:meth:`command`), so
        ``lam(theta_s(v, f), f)`` is still ``v``.
        """
        if v == 0.0:
            return 0.0
        if not (math.isfinite(v) and math.isfinite(f)):
            raise ValueError(f'theta_s needs finite v and f, got v={v!r}, f={f!r}')
        try:
            return self.command(self._theta_s(v, f, at_wall))
        except ZeroDivisionError:
            # |v| so small that the orifice terms underflow to 0: the opening that passes it
            # is 0 in the limit (theta_s(0, f) = 0).
            return 0.0
        except OverflowError:
            # |v| so large that its square overflows: no opening short of the full one can
            # pass it, so the limit of Theta_s is the fully open valve (or the wall choice).
            u = 1.0 if v > 0.0 else -1.0
            at_far_wall = f <= -self.F_rM if v > 0.0 else f >= self.F_hM
            mode = self.at_wall if at_wall is None else at_wall
            return 0.0 if at_far_wall and mode != 'continuous' else u

    def _theta_s(self, v, f, at_wall):
        p = self.params
        if v > 0.0:
            if f <= -self.F_rM:
                return self._wall_choice(v, at_wall)
            # Extension: the head is metered in from the pump, the rod out to tank.
            q = p.A_h * v
            y = self._inverse_y(p.A_h, p.P_hM, self.pump_pressure(q), (q / self._c_ph) ** 2,
                                p.A_r, p.P_rM, (p.A_r * v / self._c_tr) ** 2, f)
            return 1.0 / math.sqrt(y)
        if f >= self.F_hM:
            return self._wall_choice(v, at_wall)
        # Retraction, the mirror image: the rod is metered in, the head out; force sign flips.
        q = -p.A_r * v
        y = self._inverse_y(p.A_r, p.P_rM, self.pump_pressure(q), (q / self._c_pr) ** 2,
                            p.A_h, p.P_hM, (p.A_h * v / self._c_th) ** 2, -f)
        return -1.0 / math.sqrt(y)

    def _wall_choice(self, v, at_wall):
        mode = self.at_wall if at_wall is None else at_wall
        return self._u_wall(v) if mode == 'continuous' else 0.0

    @staticmethod
    def _inverse_y(A_in, P_in, S, a, A_out, P_out, b, f):
        """
        Return the smallest ``y = 1/u^2 >= 1`` with ``g(y) = f`` (1 when ``f >= g(1)``).

        ``g(y) = A_in proj([0, P_in], S - a y) - A_out min(b y, P_out)`` (docs/model.md, 5.2) is
        continuous, non-increasing and affine between its kinks ``(S - P_in)/a``, ``S/a`` and
        ``P_out/b``, so the segment where it passes ``f`` is interpolated exactly. The caller
        guarantees ``f > g(inf) = -A_out P_out``, which ``g`` reaches at its last kink.
        """
        y0 = 1.0
        g0 = A_in * min(max(S - a, 0.0), P_in) - A_out * min(b, P_out)
        if f >= g0:
            return 1.0
        for y1 in sorted(((S - P_in) / a, S / a, P_out / b)):
            if y1 <= 1.0:
                continue
            g1 = A_in * min(max(S - a * y1, 0.0), P_in) - A_out * min(b * y1, P_out)
            if g1 <= f:
                if g1 == g0:
                    return y0
                return y0 + (y1 - y0) * (g0 - f) / (g0 - g1)
            y0, g0 = y1, g1
        return y0

    def _u_wall(self, v):
        # Largest |u| that still gives the far relief wall at velocity v (docs/model.md, 5.1).
        p = self.params
        if v > 0.0:
            S = self.pump_pressure(p.A_h * v)
            head = INF if S <= 0.0 else p.A_h * v / (self._c_ph * math.sqrt(S))
            return min(1.0, head, p.A_r * v / (self._c_tr * math.sqrt(p.P_rM)))
        s = -v
        S = self.pump_pressure(p.A_r * s)
        rod = INF if S <= 0.0 else p.A_r * s / (self._c_pr * math.sqrt(S))
        return -min(1.0, rod, p.A_h * s / (self._c_th * math.sqrt(p.P_hM)))
