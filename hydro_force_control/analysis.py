"""
Linear stability analysis of the proxy force controller (paper Sec. 3.2, eqs. 14-25).

Around a contact equilibrium with the elastic environment (14) and an unsaturated actuator, the
quasi-static model gives ``Lambda(Theta_s(v_x, f), f) = v_x`` (eq. 16 with ``v~_x = 0``), so the
actuator term ``W Lambda(Theta_s(v_x, f), f)`` of (15a) linearises to ``W (v_x - v)``. The loop is
then the LTI system (17) with the state (15b)

    x = [f - f_d, v_x, v, p - p_0 - f_d / K_r]  (N, m/s, m/s, m)

and everything here is plain numpy/scipy on that linear loop:

- :func:`stability_condition`: the left side of condition (24) (Routh-Hurwitz, delay-free loop);
  :func:`jacobian` (``A(p)`` of eq. 17b) and :func:`eigenvalues`.
- :func:`loop_transfer`: ``G(s)`` of eq. (25), the loop gain from the delayed proxy velocity
  ``v_x(t - T_d)`` to ``-v_x`` without the delay factor ``exp(-T_d s)``.
- :func:`margins` / :func:`delay_margin`: the continuous-time phase and delay margin at the *low*
  gain crossover (``omega_c ~ K_eff / B_x`` with ``K_eff = K_r W_0 / (K_r + W_0)``). For a lightly
  damped plant ``|G|`` exceeds 1 again near the oil/mass resonance ``sqrt((K_r + W_0) / M)``;
  those crossovers are listed in :attr:`Margins.all_crossovers` and give delay margins of a few
  ms, but they belong to the ideal valve (no spool lag) in continuous time. The sampled loop
  (``T = 0.01 s``, zero-order hold) sees the ~1100 rad/s resonance aliased and attenuated, and its
  delay limits follow the low crossover (docs/paper-notes.md, finding 3: the resonance trap).
- :func:`max_stable_delay_samples`: the discrete-time loop (exact zero-order hold of the plant,
  implicit-Euler proxy 13a, command delayed by ``d`` samples), largest stable ``d``.
- :func:`recommend_proxy_viscosity`: smallest ``B_x`` giving a phase margin at a deadtime.

Parameters are keyword arguments in SI units: plant mass ``M`` (kg), plant viscosity ``B`` (N s/m,
plant plus environment damping, Remark 5), proxy mass ``M_x`` (kg), proxy viscosity ``B_x``
(N s/m), environment stiffness ``K_r`` (N/m), hydraulic stiffness ``W_0 = W(p_0 + f_d / K_r)``
(N/m, eq. 9), deadtime (s), sampling period ``T`` (s). Bad values raise ``ValueError`` naming the
argument.
"""

from dataclasses import dataclass
import math

from hydro_force_control.spec import check_finite
import numpy as np
import scipy.linalg
import scipy.optimize

#: The paper's rig (Sec. 5.1) with an assumed plant damping and hydraulic stiffness
#: (``docs/paper-notes.md``, findings 2 and 4): a convenient ``**PAPER_RIG``.
PAPER_RIG = {'M': 6.0, 'B': 550.0, 'M_x': 8.0, 'B_x': 1.0e4, 'K_r': 5.0e5, 'W_0': 6.64e6}

#: Head-side and rod-side piston areas of the paper's cylinder (Table 1), m^2.
PAPER_A_H = 8.04e-4
PAPER_A_R = 5.50e-4


def _positive(name, value):
    value = check_finite(name, value)
    if value <= 0.0:
        raise ValueError(f'{name} must be positive, got {value!r}')
    return value


def _nonnegative(name, value):
    value = check_finite(name, value)
    if value < 0.0:
        raise ValueError(f'{name} must be non-negative, got {value!r}')
    return value


def _loop(M, B, M_x, B_x, K_r, W_0):
    """Validate the loop parameters and return them as floats in the order of the signature."""
    return (_positive('M', M), _nonnegative('B', B), _positive('M_x', M_x),
            _positive('B_x', B_x), _nonnegative('K_r', K_r), _positive('W_0', W_0))


# --------------------------------------------------------------------------------------------
# Hydraulic stiffness (eq. 9)


def hydraulic_stiffness(*, beta, V_h, V_r, A_h=PAPER_A_H, A_r=PAPER_A_R):
    """
    Return the hydraulic stiffness ``W = beta (A_h^2 / V_h + A_r^2 / V_r)`` in N/m (eq. 9).

    ``beta`` is the effective bulk modulus (Pa), ``V_h`` and ``V_r`` the head-side and rod-side
    chamber volumes at the operating position (m^3, dead volume plus swept volume), ``A_h`` and
    ``A_r`` the piston areas (m^2, default Table 1).
    """
    beta = _positive('beta', beta)
    V_h = _positive('V_h', V_h)
    V_r = _positive('V_r', V_r)
    A_h = _positive('A_h', A_h)
    A_r = _positive('A_r', A_r)
    return beta * (A_h ** 2 / V_h + A_r ** 2 / V_r)


# --------------------------------------------------------------------------------------------
# Delay-free loop: eq. (17b) and condition (24)


def jacobian(*, M, B, M_x, B_x, K_r, W_0):
    """
    Return ``A(p)`` of eq. (17b) (1/s), the Jacobian of the loop at the contact equilibrium.

    The state is (15b) ``[f - f_d, v_x, v, p - p_0 - f_d / K_r]``; by eq. (19) ``A(p_0 + f_d/K_r)``
    is itself the Jacobian. Its characteristic polynomial times ``M M_x`` is
    :func:`characteristic_polynomial`.
    """
    M, B, M_x, B_x, K_r, W_0 = _loop(M, B, M_x, B_x, K_r, W_0)
    return np.array([
        [0.0, W_0, -W_0, 0.0],
        [-1.0 / M_x, -B_x / M_x, 0.0, 0.0],
        [1.0 / M, 0.0, -B / M, -K_r / M],
        [0.0, 0.0, 1.0, 0.0],
    ])


def eigenvalues(*, M, B, M_x, B_x, K_r, W_0):
    """Return the closed-loop poles: eigenvalues of eq. (17b) in 1/s, by decreasing real part."""
    lam = np.linalg.eigvals(jacobian(M=M, B=B, M_x=M_x, B_x=B_x, K_r=K_r, W_0=W_0))
    return lam[np.lexsort((lam.imag, -lam.real))]


def characteristic_polynomial(*, M, B, M_x, B_x, K_r, W_0):
    """
    Return ``M M_x det(sI - A)`` as coefficients ``[a4, a3, a2, a1, a0]``, highest first.

    ``M M_x s^4 + (B M_x + B_x M) s^3 + (B B_x + K_r M_x + (M + M_x) W_0) s^2
    + (B W_0 + B_x K_r + B_x W_0) s + K_r W_0`` (docs/paper-notes.md, reading note 1); it is
    also the numerator of ``1 + G(s)`` of eq. (25).
    """
    M, B, M_x, B_x, K_r, W_0 = _loop(M, B, M_x, B_x, K_r, W_0)
    return np.array([
        M * M_x,
        B * M_x + B_x * M,
        B * B_x + K_r * M_x + (M + M_x) * W_0,
        B * W_0 + B_x * K_r + B_x * W_0,
        K_r * W_0,
    ])


def stability_condition(*, M, B, M_x, B_x, K_r, W_0):
    """
    Return the left side of condition (24) in kg^2 N^4 s^2/m^4 (positive = Hurwitz).

    Implements (24) term by term as printed (``B`` is the plant viscosity, docs/paper-notes.md)::

        W_0^2 (B + B_x)(B M_x^2 + B_x M^2)
        + W_0 B B_x (B^2 M_x + B B_x (M + M_x) + B_x^2 M + 2 K_r M_x (M_x - M))
        + B B_x K_r (B B_x M_x + B_x^2 M + K_r M_x^2)

    It equals the Routh-Hurwitz determinant ``a3 a2 a1 - a4 a1^2 - a3^2 a0`` of
    :func:`characteristic_polynomial`, whose coefficients are all positive for ``K_r > 0``, so a
    positive value is necessary and sufficient for ``A`` (17b) to be Hurwitz (delay-free loop).
    """
    M, B, M_x, B_x, K_r, W_0 = _loop(M, B, M_x, B_x, K_r, W_0)
    return (W_0 ** 2 * (B + B_x) * (B * M_x ** 2 + B_x * M ** 2)
            + W_0 * B * B_x * (B ** 2 * M_x + B * B_x * (M + M_x) + B_x ** 2 * M
                               + 2.0 * K_r * M_x * (M_x - M))
            + B * B_x * K_r * (B * B_x * M_x + B_x ** 2 * M + K_r * M_x ** 2))


# --------------------------------------------------------------------------------------------
# Loop transfer function (25) and continuous-time margins


@dataclass(frozen=True)
class LoopTransfer:
    """
    ``G(s)`` of eq. (25) as polynomial coefficients in ``s`` (highest power first).

    ``G(s) = W_0 (M s^2 + B s + K_r) / (s (M_x s + B_x) (M s^2 + B s + K_r + W_0))``, the
    dimensionless loop gain from ``v_x(t - T_d)`` to ``-v_x`` (Remark 6); the deadtime enters as
    the factor ``exp(-T_d s)``. Call it with complex ``s`` (rad/s) to evaluate.
    """

    num: tuple
    den: tuple

    def __call__(self, s, deadtime=0.0):
        """Evaluate ``exp(-deadtime s) G(s)`` at complex ``s`` (1/s); ``deadtime`` in s."""
        s = np.asarray(s, dtype=complex)
        value = np.polyval(self.num, s) / np.polyval(self.den, s)
        return value * np.exp(-deadtime * s) if deadtime else value

    @property
    def zeros(self):
        """Zeros of ``G`` (1/s)."""
        return np.roots(self.num)

    @property
    def poles(self):
        """Poles of ``G`` (1/s)."""
        return np.roots(self.den)


def loop_transfer(*, M, B, M_x, B_x, K_r, W_0):
    """Return ``G(s)`` of eq. (25) as a :class:`LoopTransfer`."""
    M, B, M_x, B_x, K_r, W_0 = _loop(M, B, M_x, B_x, K_r, W_0)
    num = W_0 * np.array([M, B, K_r])
    den = np.polymul([M_x, B_x, 0.0], [M, B, K_r + W_0])
    return LoopTransfer(num=tuple(num), den=tuple(den))


def _loop_phase(omega, M, B, M_x, B_x, K_r, W_0):
    """
    Continuous (unwrapped) phase of ``G(j omega)`` in rad, ``omega > 0``, as a factor sum.

    Every factor of (25) has its root in the closed left half plane, so each factor's angle is an
    ``atan2`` with a non-negative imaginary part and the sum needs no unwrapping.
    """
    return (math.atan2(B * omega, K_r - M * omega ** 2) - 0.5 * math.pi
            - math.atan2(M_x * omega, B_x) - math.atan2(B * omega, K_r + W_0 - M * omega ** 2))


def _gain_crossovers(M, B, M_x, B_x, K_r, W_0):
    """
    Return the sorted frequencies (rad/s) where ``|G(j omega)| = 1``.

    With ``y = omega^2``, ``|N(j omega)|^2 - |D(j omega)|^2`` is a quartic in ``y``:
    ``W_0^2 ((K_r - M y)^2 + B^2 y) - y (M_x^2 y + B_x^2) ((K_r + W_0 - M y)^2 + B^2 y)``.
    Its positive real roots are the crossovers; each is polished on ``log |G|``.
    """
    y0 = (K_r + W_0) / M  # scale y so that the quartic's coefficients are well balanced
    num2 = W_0 ** 2 * np.polyadd(np.polymul([-M * y0, K_r], [-M * y0, K_r]), [B ** 2 * y0, 0.0])
    res = np.polyadd(np.polymul([-M * y0, K_r + W_0], [-M * y0, K_r + W_0]), [B ** 2 * y0, 0.0])
    den2 = np.polymul(np.polymul([y0, 0.0], [M_x ** 2 * y0, B_x ** 2]), res)
    quartic = np.polysub(num2, den2)
    gain = loop_transfer(M=M, B=B, M_x=M_x, B_x=B_x, K_r=K_r, W_0=W_0)

    def log_gain(omega):
        return math.log(abs(complex(gain(1j * omega))))

    found = []
    for eta in np.roots(quartic):
        if eta.real <= 0.0 or abs(eta.imag) > 1e-6 * abs(eta):
            continue
        omega = math.sqrt(eta.real * y0)
        lo, hi = omega * (1.0 - 1e-6), omega * (1.0 + 1e-6)
        if log_gain(lo) * log_gain(hi) < 0.0:
            omega = scipy.optimize.brentq(log_gain, lo, hi, xtol=1e-12 * omega)
        found.append(omega)
    return sorted(found)


@dataclass(frozen=True)
class Crossover:
    """
    One gain crossover of ``G(j omega)`` (eq. 25), without deadtime.

    ``frequency`` in rad/s; ``phase_margin_deg = 180 + arg G`` (unwrapped, deg); ``delay_margin``
    (s) is the deadtime that brings this crossover onto -1: the phase margin taken in
    ``[0, 360)`` deg divided by the frequency.
    """

    frequency: float
    phase_margin_deg: float
    delay_margin: float


@dataclass(frozen=True)
class Margins:
    """
    Margins of ``exp(-T_d s) G(s)`` (eq. 25) at its *low* gain crossover.

    ``delay_margin`` (s): the largest deadtime of the delay-free loop's low crossover.
    ``phase_margin_deg`` (deg): phase margin at ``crossover_frequency`` with the given
    ``deadtime`` included (``180 + arg G - T_d omega_c``, may be negative = unstable).
    ``crossover_frequency`` (rad/s): the low gain crossover ``omega_c ~ K_eff / B_x``, the loop
    bandwidth. ``all_crossovers``: every :class:`Crossover`, lowest first; those near the
    oil/mass resonance are the resonance trap (see module docstring).
    """

    delay_margin: float
    phase_margin_deg: float
    crossover_frequency: float
    all_crossovers: tuple
    deadtime: float = 0.0

    @property
    def min_delay_margin(self):
        """Smallest delay margin over all crossovers (s): the ideal-valve continuous-time limit."""
        return min((c.delay_margin for c in self.all_crossovers), default=math.inf)


def margins(*, M, B, M_x, B_x, K_r, W_0, deadtime=0.0):
    """
    Return the :class:`Margins` of ``exp(-deadtime s) G(s)`` (eq. 25) at the low crossover.

    ``deadtime`` (s) only shifts the reported phase margin; the crossover frequency and the delay
    margin are those of ``G`` itself. With ``K_r = 0`` (no contact) ``G`` may have no crossover;
    then the margins are infinite and the crossover frequency is 0.
    """
    M, B, M_x, B_x, K_r, W_0 = _loop(M, B, M_x, B_x, K_r, W_0)
    deadtime = _nonnegative('deadtime', deadtime)
    crossings = []
    for omega in _gain_crossovers(M, B, M_x, B_x, K_r, W_0):
        pm = math.pi + _loop_phase(omega, M, B, M_x, B_x, K_r, W_0)
        crossings.append(Crossover(frequency=omega, phase_margin_deg=math.degrees(pm),
                                   delay_margin=(pm % (2.0 * math.pi)) / omega))
    if not crossings:
        return Margins(math.inf, math.inf, 0.0, (), deadtime)
    low = crossings[0]
    pm_at_deadtime = low.phase_margin_deg - math.degrees(deadtime * low.frequency)
    return Margins(delay_margin=low.delay_margin, phase_margin_deg=pm_at_deadtime,
                   crossover_frequency=low.frequency, all_crossovers=tuple(crossings),
                   deadtime=deadtime)


def delay_margin(*, M, B, M_x, B_x, K_r, W_0):
    """Return the continuous-time delay margin (s) of ``G(s)`` (eq. 25) at the low crossover."""
    return margins(M=M, B=B, M_x=M_x, B_x=B_x, K_r=K_r, W_0=W_0).delay_margin


def phase_margin(*, M, B, M_x, B_x, K_r, W_0, deadtime=0.0):
    """Return the phase margin (deg) of ``exp(-deadtime s) G(s)`` at the low crossover."""
    return margins(M=M, B=B, M_x=M_x, B_x=B_x, K_r=K_r, W_0=W_0,
                   deadtime=deadtime).phase_margin_deg


def closed_loop_bandwidth(*, M, B, M_x, B_x, K_r, W_0, deadtime=0.0):
    """
    Return the -3 dB bandwidth (rad/s) of the force response ``f / f_d``.

    ``f / f_d = L / (1 + L)`` with ``L = exp(-deadtime s) G(s)``: the proxy (11a) turns
    ``f_d - f`` into ``v_x`` and ``f / v_x(t - T_d) = (M_x s + B_x) G(s)``. The first frequency
    where ``|f / f_d|`` falls below ``1/sqrt(2)`` is returned.
    """
    M, B, M_x, B_x, K_r, W_0 = _loop(M, B, M_x, B_x, K_r, W_0)
    deadtime = _nonnegative('deadtime', deadtime)
    gain = loop_transfer(M=M, B=B, M_x=M_x, B_x=B_x, K_r=K_r, W_0=W_0)

    def excess(omega):
        loop = complex(gain(1j * omega, deadtime))
        return abs(loop / (1.0 + loop)) - 1.0 / math.sqrt(2.0)

    grid = np.geomspace(1e-3, 1e5, 4001)
    for lo, hi in zip(grid[:-1], grid[1:]):
        if excess(hi) < 0.0:
            return scipy.optimize.brentq(excess, lo, hi, xtol=1e-9 * lo) if excess(lo) > 0 else lo
    return math.inf


# --------------------------------------------------------------------------------------------
# Discrete-time loop: zero-order hold plant, proxy (13a), command delayed by d samples


def _plant_zoh(T, M, B, K_r, W_0):
    """
    Exact zero-order-hold discretisation of the plant part of (17) at period ``T``.

    Plant state ``z = [f - f_d, v, p - p_0 - f_d / K_r]`` with input the delayed proxy velocity
    ``u`` (held over each period): ``df/dt = W_0 (u - v)``, ``M dv/dt = f - K_r q - B v``,
    ``dq/dt = v``. Returns ``(Ad, Bd)`` from ``expm([[A, b], [0, 0]] T)``.
    """
    a = np.array([[0.0, -W_0, 0.0], [1.0 / M, -B / M, -K_r / M], [0.0, 1.0, 0.0]])
    aug = np.zeros((4, 4))
    aug[:3, :3] = a
    aug[0, 3] = W_0
    phi = scipy.linalg.expm(aug * T)
    return phi[:3, :3], phi[:3, 3]


def discrete_loop_matrix(*, T, delay_samples, M, B, M_x, B_x, K_r, W_0):
    """
    Return the transition matrix of the sampled linear loop with a ``d``-sample command delay.

    State at step ``k``: ``[z_k (3 plant states, see _plant_zoh), v_x,k-1, ..., v_x,k-D]`` with
    ``D = max(d, 1)``. Each period: the proxy (13a) with ``f_d = 0`` in deviation variables,
    ``v_x,k = (M_x v_x,k-1 - f_k T) / (M_x + B_x T)``; the command applied over
    ``[kT, (k+1)T)`` is ``v_x,k-d`` (``d = 0``: the proxy output of the same step, as in 13b).
    """
    M, B, M_x, B_x, K_r, W_0 = _loop(M, B, M_x, B_x, K_r, W_0)
    T = _positive('T', T)
    if isinstance(delay_samples, bool) or not isinstance(delay_samples, (int, np.integer)) \
            or delay_samples < 0:
        raise ValueError(f'delay_samples must be a non-negative integer, got {delay_samples!r}')
    d = int(delay_samples)
    ad, bd = _plant_zoh(T, M, B, K_r, W_0)
    n_buf = max(d, 1)
    n = 3 + n_buf
    vx_row = np.zeros(n)  # v_x,k as a function of the state at step k (13a)
    vx_row[0] = -T / (M_x + B_x * T)
    vx_row[3] = M_x / (M_x + B_x * T)
    if d == 0:
        u_row = vx_row
    else:
        u_row = np.zeros(n)
        u_row[3 + d - 1] = 1.0
    phi = np.zeros((n, n))
    phi[:3, :3] = ad
    phi[:3, :] += np.outer(bd, u_row)
    phi[3, :] = vx_row
    for i in range(1, n_buf):
        phi[3 + i, 3 + i - 1] = 1.0
    return phi


def _spectral_radius(phi):
    return float(np.max(np.abs(np.linalg.eigvals(phi))))


def _discrete_critical_delay(T, M, B, M_x, B_x, K_r, W_0):
    """
    Smallest real delay (samples) putting a closed-loop pole on the unit circle.

    With ``L0(z)`` the loop gain of the sampled loop for ``d = 0``, a pole sits at ``e^{j theta}``
    for delay ``d`` when ``|L0| = 1`` and ``d theta = 180 deg + arg L0 (mod 360 deg)``.
    """
    ad, bd = _plant_zoh(T, M, B, K_r, W_0)
    a = M_x / (M_x + B_x * T)
    b = T / (M_x + B_x * T)
    eye = np.eye(3)

    def loop(theta):
        z = np.exp(1j * theta)
        plant = np.linalg.solve(z * eye - ad, bd)[0]  # f / u of the ZOH plant
        return b * z * plant / (z - a)

    theta = np.geomspace(1e-6, math.pi, 6001)
    values = np.array([loop(t) for t in theta])
    log_gain = np.log(np.abs(values))
    phase = np.unwrap(np.angle(values))
    critical = math.inf
    for i in np.nonzero(np.sign(log_gain[:-1]) != np.sign(log_gain[1:]))[0]:
        theta_c = scipy.optimize.brentq(lambda t: math.log(abs(loop(t))), theta[i], theta[i + 1])
        phi_c = np.angle(loop(theta_c))
        phi_c += 2.0 * math.pi * round((phase[i] - phi_c) / (2.0 * math.pi))
        critical = min(critical, ((math.pi + phi_c) % (2.0 * math.pi)) / theta_c)
    return critical


def max_stable_delay_samples(*, T, M, B, M_x, B_x, K_r, W_0, cap=2000):
    """
    Return the largest command delay ``d`` (samples) keeping the sampled loop stable.

    The loop of :func:`discrete_loop_matrix` (exact ZOH plant at period ``T`` in s, proxy 13a,
    ``d``-sample delay) is stable when its spectral radius is below 1; the result is the largest
    ``d`` such that every delay ``0..d`` is stable, at most ``cap``; -1 if even ``d = 0`` is not.
    The candidate comes from the sampled loop's crossovers (:func:`_discrete_critical_delay`) and
    is confirmed by the spectral radius at ``d`` and ``d + 1``; if that check fails the delays
    are searched upward one by one. Without any gain crossover (e.g. ``K_r = 0`` and
    ``B < B_x``) every delay is stable and ``cap`` is returned.
    """
    args = {'M': M, 'B': B, 'M_x': M_x, 'B_x': B_x, 'K_r': K_r, 'W_0': W_0}
    _loop(**args)
    T = _positive('T', T)
    if isinstance(cap, bool) or not isinstance(cap, (int, np.integer)) or cap < 0:
        raise ValueError(f'cap must be a non-negative integer, got {cap!r}')

    def stable(d):
        return _spectral_radius(discrete_loop_matrix(T=T, delay_samples=d, **args)) < 1.0

    if not stable(0):
        return -1
    critical = _discrete_critical_delay(T, **args)
    if not math.isfinite(critical):
        return cap  # no gain crossover: no delay can put a pole on the unit circle
    candidate = min(max(math.ceil(critical) - 1, 0), cap)
    if stable(candidate) and (candidate == cap or not stable(candidate + 1)):
        return candidate
    d = 0
    while d < cap and stable(d + 1):
        d += 1
    return d


# --------------------------------------------------------------------------------------------
# Tuning


@dataclass(frozen=True)
class Recommendation:
    """
    Result of :func:`recommend`: proxy viscosity and what it gives at the deadtime.

    ``B_x`` (N s/m); ``phase_margin_deg`` (deg, at the deadtime, low crossover);
    ``crossover_frequency`` (rad/s, the loop bandwidth); ``bandwidth`` (rad/s, -3 dB of
    ``f / f_d`` with the deadtime, see :func:`closed_loop_bandwidth`).
    """

    B_x: float
    phase_margin_deg: float
    crossover_frequency: float
    bandwidth: float


def recommend(deadtime, phase_margin_deg, *, M, B, M_x, K_r, W_0, B_x=None, B_x_min=1.0,
              B_x_max=1e9):
    """
    Return the smallest ``B_x`` (N s/m) with ``phase_margin_deg`` (deg) at ``deadtime`` (s).

    The phase margin is that of ``exp(-deadtime s) G(s)`` (eq. 25) at the low gain crossover,
    roughly ``90 deg - deadtime K_eff / B_x`` (rad), so it rises with ``B_x``; the delay-free loop
    must also satisfy condition (24). ``B_x`` is scanned on a log grid over
    ``[B_x_min, B_x_max]`` and the first feasible interval is bisected to a relative 1e-9; the
    returned ``B_x`` is on the feasible side. A ``B_x`` argument is ignored (``**PAPER_RIG``).
    """
    deadtime = _nonnegative('deadtime', deadtime)
    target = check_finite('phase_margin_deg', phase_margin_deg)
    if not 0.0 < target < 180.0:
        raise ValueError(f'phase_margin_deg must be in (0, 180), got {phase_margin_deg!r}')
    B_x_min = _positive('B_x_min', B_x_min)
    B_x_max = _positive('B_x_max', B_x_max)
    if B_x_max <= B_x_min:
        raise ValueError(f'B_x_max must exceed B_x_min, got {B_x_max!r}')
    plant = {'M': M, 'B': B, 'M_x': M_x, 'K_r': K_r, 'W_0': W_0}
    _loop(B_x=1.0, **plant)

    def feasible(b_x):
        if stability_condition(B_x=b_x, **plant) <= 0.0:
            return False
        return margins(B_x=b_x, deadtime=deadtime, **plant).phase_margin_deg >= target

    grid = np.geomspace(B_x_min, B_x_max, 271)
    hits = [i for i, b_x in enumerate(grid) if feasible(b_x)]
    if not hits:
        raise ValueError(f'phase_margin_deg {phase_margin_deg!r} is not reachable at '
                         f'deadtime {deadtime!r} s with B_x <= {B_x_max!r} N s/m')
    hi = float(grid[hits[0]])
    if hits[0] > 0:
        lo = float(grid[hits[0] - 1])
        while hi - lo > 1e-9 * hi:
            mid = math.sqrt(lo * hi)
            lo, hi = (lo, mid) if feasible(mid) else (mid, hi)
    m = margins(B_x=hi, deadtime=deadtime, **plant)
    return Recommendation(B_x=hi, phase_margin_deg=m.phase_margin_deg,
                          crossover_frequency=m.crossover_frequency,
                          bandwidth=closed_loop_bandwidth(B_x=hi, deadtime=deadtime, **plant))


def recommend_proxy_viscosity(deadtime, phase_margin_deg, *, M, B, M_x, K_r, W_0, B_x=None):
    """
    Return the smallest proxy viscosity ``B_x`` (N s/m), see :func:`recommend`.

    A ``B_x`` argument is accepted and ignored (it is the unknown), so ``**PAPER_RIG`` works.
    """
    return recommend(deadtime, phase_margin_deg, M=M, B=B, M_x=M_x, K_r=K_r, W_0=W_0).B_x
