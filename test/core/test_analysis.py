"""
Linear stability analysis (paper Sec. 3.2, eqs. 14-25) and the ``tune`` command.

Expected numbers come from the rig figures of ``docs/paper-notes.md`` (findings 2-4), from the
characteristic polynomial of its reading note 1, from python-control, from hand calculations,
and from closed-loop simulations written here independently of ``analysis``.
"""

from collections import deque
import math

import control
from hydro_force_control import analysis
from hydro_force_control.tools import tune
import numpy as np
import pytest
import scipy.signal

RIG = dict(analysis.PAPER_RIG)  # M=6, B=550, M_x=8, B_x=1e4, K_r=5e5, W_0=6.64e6 (note Sec. 6)


def rig(**changes):
    return dict(RIG, **changes)


def errata_polynomial(M, B, M_x, B_x, K_r, W_0):
    # Written out from ERRATA "Reading notes", independently of analysis.characteristic_polynomial.
    return [M * M_x, B * M_x + B_x * M, B * B_x + K_r * M_x + (M + M_x) * W_0,
            B * W_0 + B_x * K_r + B_x * W_0, K_r * W_0]


def python_control_loop(**p):
    # G(s) of eq. (25) built from its factors with python-control's own algebra.
    s = control.tf('s')
    resonance = p['M'] * s ** 2 + p['B'] * s + p['K_r'] + p['W_0']
    return (p['W_0'] * (p['M'] * s ** 2 + p['B'] * s + p['K_r'])
            / (s * (p['M_x'] * s + p['B_x']) * resonance))


# --- condition (24) and the Jacobian (17b) -------------------------------------------------

def test_condition_24_matches_design_note_delta3():
    # Note Sec. 6: Delta_3 ~ 2.1e23 (two significant digits, so +-2.5 %).
    assert analysis.stability_condition(**RIG) == pytest.approx(2.1e23, rel=0.025)


@pytest.mark.parametrize('changes', [{}, {'B_x': 5e4}, {'M_x': 1.0, 'B': 3000.0},
                                     {'K_r': 1e7, 'W_0': 1e6, 'B_x': 300.0}, {'B': 0.0}])
def test_condition_24_is_routh_hurwitz_determinant_of_errata_polynomial(changes):
    a4, a3, a2, a1, a0 = errata_polynomial(**rig(**changes))
    delta3 = a3 * a2 * a1 - a4 * a1 ** 2 - a3 ** 2 * a0
    assert analysis.stability_condition(**rig(**changes)) == pytest.approx(delta3, rel=1e-12)


def test_characteristic_polynomial_of_jacobian_is_errata_polynomial():
    p = rig(B_x=3e4, M_x=2.0)
    scaled = np.poly(analysis.jacobian(**p)) * p['M'] * p['M_x']
    assert scaled == pytest.approx(errata_polynomial(**p), rel=1e-9)
    assert analysis.characteristic_polynomial(**p) == pytest.approx(errata_polynomial(**p))


def test_jacobian_is_eq_17b_and_eigenvalues_match_design_note():
    a = analysis.jacobian(**RIG)
    assert a[0].tolist() == [0.0, 6.64e6, -6.64e6, 0.0]
    assert a[2, 3] == pytest.approx(-5e5 / 6)
    lam = analysis.eigenvalues(**RIG)
    # Note Sec. 6 quotes -216 +/- 1286j, -862, -47.2: within half a unit of the last digit.
    complex_pair = lam[np.abs(lam.imag) > 1.0]
    real = np.sort(lam[np.abs(lam.imag) <= 1.0].real)
    assert complex_pair.real == pytest.approx([-216.0, -216.0], abs=0.5)
    assert np.sort(complex_pair.imag) == pytest.approx([-1286.0, 1286.0], abs=0.5)
    assert real[0] == pytest.approx(-862.0, abs=0.5)
    assert real[1] == pytest.approx(-47.2, abs=0.05)


def test_condition_24_holds_for_every_positive_parameter_set():
    # Found while building this module: the only negative term of (24),
    # -2 W_0 B B_x K_r M_x M, is covered by W_0^2 B B_x M^2 + B B_x K_r^2 M_x^2 (AM-GM): the left
    # side equals B B_x (W_0 M - K_r M_x)^2 plus non-negative terms, so A (17b) is Hurwitz for
    # every M, M_x, B_x, K_r, W_0 > 0 and B >= 0; Theorem 2's (a)-(c) are never needed.
    rng = np.random.default_rng(24)
    for _ in range(300):
        p = {'M': 10 ** rng.uniform(-1, 3), 'B': 10 ** rng.uniform(0, 5),
             'M_x': 10 ** rng.uniform(-2, 3), 'B_x': 10 ** rng.uniform(0, 6),
             'K_r': 10 ** rng.uniform(3, 9), 'W_0': 10 ** rng.uniform(4, 9)}
        M, B, M_x, B_x, K_r, W_0 = (p[k] for k in ('M', 'B', 'M_x', 'B_x', 'K_r', 'W_0'))
        rest = (W_0 ** 2 * (B ** 2 * M_x ** 2 + B * B_x * M_x ** 2 + B_x ** 2 * M ** 2)
                + W_0 * B * B_x * (B ** 2 * M_x + B * B_x * (M + M_x) + B_x ** 2 * M
                                   + 2 * K_r * M_x ** 2)
                + B * B_x * K_r * (B * B_x * M_x + B_x ** 2 * M))
        square = B * B_x * (W_0 * M - K_r * M_x) ** 2
        assert analysis.stability_condition(**p) == pytest.approx(rest + square, rel=1e-9)
        assert analysis.stability_condition(**p) > 0.0
        assert np.max(analysis.eigenvalues(**p).real) < 0.0


# --- G(s), eq. (25), and continuous-time margins --------------------------------------------

def test_loop_transfer_is_eq_25_and_one_plus_g_has_the_errata_numerator():
    g = analysis.loop_transfer(**RIG)
    s = 3.0 + 40.0j
    M, B, M_x, B_x, K_r, W_0 = 6.0, 550.0, 8.0, 1e4, 5e5, 6.64e6
    expected = W_0 * (M * s ** 2 + B * s + K_r) / (s * (M_x * s + B_x)
                                                   * (M * s ** 2 + B * s + K_r + W_0))
    assert complex(g(s)) == pytest.approx(expected, rel=1e-12)
    assert np.polyadd(g.den, g.num) == pytest.approx(errata_polynomial(**RIG), rel=1e-12)


@pytest.mark.parametrize('b_x, note_delay_margin', [(1e4, 0.035), (5e4, 0.170)])
def test_low_crossover_delay_margin_matches_design_note(b_x, note_delay_margin):
    # Note Sec. 6 gives three decimals: +-0.0005 s plus 1 % for the rounding of W_0 = 6.64e6.
    assert analysis.delay_margin(**rig(B_x=b_x)) == pytest.approx(
        note_delay_margin, abs=0.0005 + 0.01 * note_delay_margin)


@pytest.mark.parametrize('b_x, note_delay_margin', [(1e4, 0.035), (5e4, 0.17), (1e5, 0.34),
                                                    (2e5, 0.68)])
def test_delay_margin_matches_design_note_sec4_and_its_rule_of_thumb(b_x, note_delay_margin):
    # Note Sec. 4 quotes two or three digits (+-0.005 s covers the rounding) and the rule
    # T_max ~ (pi/2) B_x (1/K_r + 1/W_0). The rule drops the small extra phase lead of G at the
    # crossover (0.65 deg at B_x = 1e4) and its shift from K_eff / B_x: 3 % at 1e4, < 1 % above.
    dm = analysis.delay_margin(**rig(B_x=b_x))
    assert dm == pytest.approx(note_delay_margin, abs=0.005)
    rule = 0.5 * math.pi * b_x * (1.0 / 5e5 + 1.0 / 6.64e6)
    assert dm == pytest.approx(rule, rel=0.04 if b_x < 5e4 else 0.01)


def test_delay_margin_puts_a_closed_loop_pole_on_the_imaginary_axis():
    m = analysis.margins(**RIG)
    g = analysis.loop_transfer(**RIG)
    point = complex(g(1j * m.crossover_frequency, m.delay_margin))
    assert abs(1.0 + point) < 1e-9
    # With a little less delay the crossover point lies below -1 (phase above -180 deg), with
    # a little more above it: the delay margin is where the Nyquist curve passes through -1.
    assert np.angle(complex(g(1j * m.crossover_frequency, 0.9 * m.delay_margin))) < 0.0
    assert np.angle(complex(g(1j * m.crossover_frequency, 1.1 * m.delay_margin))) > 0.0


@pytest.mark.parametrize('b_x', [1e5, 2e5])
def test_margins_equal_python_control_when_the_low_crossover_is_the_only_one(b_x):
    gm, pm, sm, wpc, wgc, wms = control.stability_margins(python_control_loop(**rig(B_x=b_x)),
                                                          returnall=True)
    assert len(wgc) == 1
    m = analysis.margins(**rig(B_x=b_x))
    assert len(m.all_crossovers) == 1
    assert m.crossover_frequency == pytest.approx(wgc[0], rel=1e-6)
    assert m.phase_margin_deg == pytest.approx(pm[0], rel=1e-6)
    assert m.delay_margin == pytest.approx(math.radians(pm[0]) / wgc[0], rel=1e-6)


@pytest.mark.parametrize('b_x', [1e4, 5e4])
def test_resonance_crossover_trap_low_crossover_is_the_first_of_python_controls(b_x):
    loop = python_control_loop(**rig(B_x=b_x))
    gm, pm, sm, wpc, wgc, wms = control.stability_margins(loop, returnall=True)
    m = analysis.margins(**rig(B_x=b_x))
    assert [c.frequency for c in m.all_crossovers] == pytest.approx(sorted(wgc), rel=1e-6)
    ours = [c.phase_margin_deg % 360.0 for c in m.all_crossovers]
    theirs = [p % 360.0 for _, p in sorted(zip(wgc, pm))]
    assert ours == pytest.approx(theirs, abs=1e-3)
    assert m.crossover_frequency == pytest.approx(min(wgc), rel=1e-6)
    # The trap: the extra crossovers near sqrt((K_r + W_0)/M) ~ 1091 rad/s give few-ms delay
    # margins; they are reported but are not the controller's margin.
    assert all(500.0 < c.frequency < 2000.0 for c in m.all_crossovers[1:])
    assert m.min_delay_margin < 0.005 < m.delay_margin


def test_phase_margin_at_deadtime_is_the_delayed_loops_phase_at_the_crossover():
    m0 = analysis.margins(**RIG)
    m = analysis.margins(deadtime=0.02, **RIG)
    assert m.crossover_frequency == m0.crossover_frequency
    g = analysis.loop_transfer(**RIG)
    phase = np.degrees(np.angle(complex(g(1j * m.crossover_frequency, 0.02))))
    assert m.phase_margin_deg == pytest.approx(180.0 + phase, abs=1e-9)
    assert m.phase_margin_deg == pytest.approx(
        m0.phase_margin_deg - math.degrees(0.02 * m0.crossover_frequency))
    assert analysis.phase_margin(deadtime=0.02, **RIG) == m.phase_margin_deg


# --- discrete time: ZOH plant, proxy (13a), d-sample command delay --------------------------

@pytest.mark.parametrize('b_x, note_samples', [(1e4, 2), (5e4, 16), (1e5, 33), (2e5, 67)])
def test_discrete_largest_stable_delay_matches_design_note(b_x, note_samples):
    # Note Sec. 6, T = 0.01 s. The note's integers come from the same loop definition, so they
    # are matched exactly.
    assert analysis.max_stable_delay_samples(T=0.01, **rig(B_x=b_x)) == note_samples


def simulate_sampled_loop(delay, steps, T=0.01, **p):
    """Peak |f| in the first and last tenth of a run of the linear sampled loop (f_d = 0)."""
    # Plant of (17) without the proxy, in deviation variables [f - f_d, v, q], input = delayed
    # proxy velocity held over each period (linearised W Lambda(Theta_s(v_x, f), f) = W v_x).
    a = np.array([[0.0, -p['W_0'], 0.0], [1.0 / p['M'], -p['B'] / p['M'], -p['K_r'] / p['M']],
                  [0.0, 1.0, 0.0]])
    b = np.array([[p['W_0']], [0.0], [0.0]])
    ad, bd, *_ = scipy.signal.cont2discrete((a, b, np.eye(3), np.zeros((3, 1))), T, 'zoh')
    z = np.array([100.0, 0.0, 0.0])  # 100 N force error
    v_x = 0.0
    line = deque([0.0] * delay)  # commands issued but not yet applied
    peaks = []
    for _ in range(steps):
        v_x = (p['M_x'] * v_x - z[0] * T) / (p['M_x'] + p['B_x'] * T)  # eq. (13a)
        line.append(v_x)
        u = line.popleft()
        z = ad @ z + bd[:, 0] * u
        peaks.append(abs(z[0]))
    tenth = steps // 10
    return max(peaks[:tenth]), max(peaks[-tenth:])


@pytest.mark.parametrize('b_x, steps', [(1e4, 800), (5e4, 6000)])
def test_discrete_limit_is_confirmed_by_closed_loop_simulation(b_x, steps):
    p = rig(B_x=b_x)
    d = analysis.max_stable_delay_samples(T=0.01, **p)
    first, last = simulate_sampled_loop(d, steps, **p)
    assert last < 0.5 * first  # decays with d samples of delay
    first, last = simulate_sampled_loop(d + 1, steps, **p)
    assert last > 10.0 * first  # grows with d + 1


@pytest.mark.parametrize('changes', [{}, {'B_x': 3e4}, {'B': 3000.0, 'M_x': 2.0},
                                     {'K_r': 2e6, 'W_0': 1e6, 'B_x': 2e4}])
def test_discrete_limit_equals_an_upward_spectral_radius_search(changes):
    p = rig(**changes)
    d = 0
    while max(abs(np.linalg.eigvals(analysis.discrete_loop_matrix(
            T=0.01, delay_samples=d + 1, **p)))) < 1.0:
        d += 1
    assert analysis.max_stable_delay_samples(T=0.01, **p) == d


def test_discrete_limit_is_about_the_continuous_margin_less_the_hold():
    # A zero-order hold adds about T/2 of delay: d_max ~ delay_margin / T - 1/2, within a sample.
    for b_x in (5e4, 1e5, 2e5):
        p = rig(B_x=b_x)
        continuous = analysis.delay_margin(**p) / 0.01 - 0.5
        assert abs(analysis.max_stable_delay_samples(T=0.01, **p) - continuous) < 1.0


# --- hydraulic stiffness (eq. 9) -----------------------------------------------------------

def test_hydraulic_stiffness_matches_hand_calculation():
    # beta (A_h^2/V_h + A_r^2/V_r) = 1.2e9 (6.4642e-7 + 3.025e-7) / 1e-4 = 1.1387e7 N/m.
    w = analysis.hydraulic_stiffness(beta=1.2e9, V_h=1e-4, V_r=1e-4, A_h=8.04e-4, A_r=5.50e-4)
    assert w == pytest.approx(1.2e9 * (8.04e-4 ** 2 + 5.50e-4 ** 2) / 1e-4, rel=1e-12)
    assert w == pytest.approx(1.1387e7, rel=1e-4)


def test_hydraulic_stiffness_at_mid_stroke_is_the_design_notes_w0():
    # Note Sec. 3: 1e-4 m^3 dead volumes; contact at 0.10 m of a 0.20 m stroke adds the swept
    # volumes A_h 0.1 and A_r 0.1. This, not 1e-4 m^3 per chamber, gives W_0 = 6.64e6 N/m.
    w = analysis.hydraulic_stiffness(beta=1.2e9, V_h=1e-4 + 8.04e-4 * 0.1,
                                     V_r=1e-4 + 5.50e-4 * 0.1)
    assert w == pytest.approx(6.64e6, rel=0.005)


# --- recommendation -------------------------------------------------------------------------

@pytest.mark.parametrize('deadtime, target', [(0.03, 45.0), (0.3, 45.0), (0.3, 60.0),
                                              (0.6, 30.0)])
def test_recommended_proxy_viscosity_is_the_smallest_achieving_the_margin(deadtime, target):
    b_x = analysis.recommend_proxy_viscosity(deadtime, target, **RIG)
    assert analysis.phase_margin(deadtime=deadtime, **rig(B_x=b_x)) >= target
    assert analysis.phase_margin(deadtime=deadtime, **rig(B_x=b_x * 0.999)) < target
    rec = analysis.recommend(deadtime, target, **RIG)
    assert rec.B_x == b_x
    assert rec.phase_margin_deg == pytest.approx(target, abs=1e-3)
    assert 0.0 < rec.crossover_frequency < rec.bandwidth < math.inf


def test_recommendation_for_the_rig_deadtime_is_near_the_rule_of_thumb():
    # PM ~ 90 deg - T_d K_eff / B_x: B_x ~ T_d K_eff / (pi/4) for 45 deg.
    k_eff = 1.0 / (1.0 / 5e5 + 1.0 / 6.64e6)
    rule = 0.3 * k_eff / (0.25 * math.pi)
    assert analysis.recommend_proxy_viscosity(0.3, 45.0, **RIG) == pytest.approx(rule, rel=0.02)


def test_unreachable_phase_margin_is_a_value_error():
    with pytest.raises(ValueError, match='phase_margin_deg'):
        analysis.recommend_proxy_viscosity(0.3, 95.0, **RIG)
    with pytest.raises(ValueError, match='phase_margin_deg'):
        analysis.recommend_proxy_viscosity(0.3, 180.0, **RIG)


# --- argument checking ----------------------------------------------------------------------

@pytest.mark.parametrize('name, value', [('B_x', -1.0), ('M_x', 0.0), ('W_0', math.nan),
                                         ('B', -5.0), ('K_r', -1.0), ('M', 'six')])
def test_bad_loop_parameters_raise_value_error_naming_them(name, value):
    for function in (analysis.stability_condition, analysis.jacobian, analysis.margins,
                     analysis.loop_transfer):
        with pytest.raises(ValueError, match=rf'^{name} .*{value!r}'.replace('(', r'\(')):
            function(**rig(**{name: value}))


def test_bad_period_delay_and_deadtime_raise_value_error():
    with pytest.raises(ValueError, match='^T '):
        analysis.max_stable_delay_samples(T=0.0, **RIG)
    with pytest.raises(ValueError, match='^delay_samples '):
        analysis.discrete_loop_matrix(T=0.01, delay_samples=1.5, **RIG)
    with pytest.raises(ValueError, match='^deadtime '):
        analysis.margins(deadtime=-0.1, **RIG)
    with pytest.raises(ValueError, match='^beta '):
        analysis.hydraulic_stiffness(beta=0.0, V_h=1e-4, V_r=1e-4)


# --- the tune command -----------------------------------------------------------------------

def test_tune_prints_table_recommendation_and_writes_plot(tmp_path, capsys):
    png = tmp_path / 'tune.png'
    rc = tune.main(['--deadtime', '0.3', '--phase-margin', '45', '--proxy-viscosity', '1e4',
                    '5e4', '--plot', str(png)])
    out = capsys.readouterr().out
    assert rc == 0
    rows = [line.split() for line in out.splitlines()
            if line.strip().startswith(('1e+04', '5e+04'))]
    assert len(rows) == 2
    # columns: B_x, cond (24), DM low, PM@Td, w_c, d_max samples, d_max s, DM all
    assert float(rows[0][2]) == pytest.approx(0.035, abs=0.001)
    assert int(rows[1][5]) == 16
    assert float(rows[1][6]) == pytest.approx(0.16)
    assert 'recommended proxy_viscosity' in out
    assert png.exists() and png.stat().st_size > 1000
    # B_x = 1e4 at T_d = 0.3 s is beyond its delay margin (0.035 s): unstable, not -690 deg.
    assert rows[0][3] == rows[1][3] == 'unstable'
    assert 'for eq. (13), the proxy without the stabilizer' in out


def test_tune_rejects_negative_stiffness_with_exit_code_2(capsys):
    assert tune.main(['--stiffness', '-5e5']) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and '--stiffness' in err and 'Traceback' not in err


def test_tune_rejects_malformed_option_with_exit_code_2(capsys):
    assert tune.main(['--period', 'fast']) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'Traceback' not in err
