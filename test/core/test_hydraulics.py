"""Quasi-static actuator model: docs/model.md test vectors, eq. (6), inversion, monotonicity."""

import dataclasses
import math

from hydro_force_control.hydraulics import ActuatorParams, QuasiStaticModel
import numpy as np
import pytest

TABLE1 = QuasiStaticModel(ActuatorParams())
# The vectors have 6 significant digits (docs/model.md, section 7): half a unit of the last one.
SIX_DIGITS = 5e-6
# Three regimes so that every branch of the closed forms is exercised (issue 2, section 2):
# Table 1; a large bleed (pump pressure below the reliefs: CV0 holding bands, pump relief
# closed); relief pressures below the pump relief (meter-in relief pieces).
LARGE_BLEED = QuasiStaticModel(ActuatorParams(a_b=8.2e-5, u_b=1.0))
LOW_RELIEFS = QuasiStaticModel(ActuatorParams(P_hM=1.2e6, P_rM=1.5e6, P_M=2.0e6))
REGIMES = {'table1': TABLE1, 'large_bleed': LARGE_BLEED, 'low_reliefs': LOW_RELIEFS}


def c_main(p):
    """Flow coefficient of eq. (4), computed independently of the model."""
    return p.C * p.a_ph * math.sqrt(2.0 / p.rho)


# ---------------------------------------------------------------- parameters
def test_table1_defaults_and_derived_constants():
    p = ActuatorParams()
    assert (p.Q, p.A_h, p.A_r, p.P_M, p.u_b) == (4.17e-4, 8.04e-4, 5.50e-4, 2.0e6, 0.1)
    assert c_main(p) == pytest.approx(5.434737e-07, rel=1e-6)
    assert TABLE1.force_limits() == pytest.approx((-1100.0, 1608.0))
    assert TABLE1.P_s0 == pytest.approx(2.0e6)


@pytest.mark.parametrize('field, value', [
    ('Q', 0.0), ('A_h', -1e-4), ('P_M', float('nan')), ('u_b', 0.0), ('u_b', 1.2),
    ('rho', float('inf')), ('C', 'big')])
def test_invalid_actuator_params_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        ActuatorParams(**{field: value})


def test_actuator_params_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        ActuatorParams().Q = 1.0


def test_wall_choice_must_be_known():
    with pytest.raises(ValueError, match='at_wall'):
        QuasiStaticModel(at_wall='smooth')


# ---------------------------------------------------------------- docs/model.md, section 7
@pytest.mark.parametrize('u, v_expected', [
    (1.0, 0.494153), (0.5, 0.416006), (0.1, 0.0832013), (0.02, 0.0166403),
    (-0.02, -0.013763), (-0.1, -0.068815), (-0.5, -0.344075), (-1.0, -0.68815)])
def test_lambda_free_speeds(u, v_expected):
    lo, hi = TABLE1.lam(u, 0.0)
    assert lo == hi == pytest.approx(v_expected, rel=SIX_DIGITS)


def test_lambda_test_vectors():
    assert TABLE1.lam(1.0, 1000.0)[0] == pytest.approx(0.478392, rel=SIX_DIGITS)
    assert TABLE1.lam(-1.0, 1000.0)[0] == pytest.approx(-0.753866, rel=SIX_DIGITS)
    assert TABLE1.lam(0.02, 1608.0) == (-math.inf, 0.0)
    lo, hi = TABLE1.lam(0.02, -1100.0)
    assert lo == pytest.approx(0.0279486, rel=SIX_DIGITS) and hi == math.inf
    assert TABLE1.lam(0.0, 500.0) == (0.0, 0.0)
    assert TABLE1.lam(0.1, 1700.0) is None
    assert TABLE1.lam(-0.1, -1100.1) is None


def test_gamma_test_vectors():
    assert TABLE1.gamma(0.0, 0.0) == pytest.approx((-1100.0, 1608.0))
    assert TABLE1.gamma(0.0, 0.3) == pytest.approx((1608.0, 1608.0))
    assert TABLE1.gamma(0.0, -0.3) == pytest.approx((-1100.0, -1100.0))
    assert TABLE1.gamma(0.01, 0.019546)[0] == pytest.approx(999.99, abs=0.5)
    assert TABLE1.gamma(-0.01, -0.010517)[0] == pytest.approx(1000.11, abs=0.5)
    assert TABLE1.gamma(-0.01, -0.004)[0] == pytest.approx(1608.0)
    assert TABLE1.gamma(0.01, 0.005)[0] == pytest.approx(-1100.0)
    assert TABLE1.gamma_range(0.01) == pytest.approx((-1100.0, 1607.77), abs=0.01)
    assert TABLE1.gamma_range(-0.01) == pytest.approx((-1099.77, 1608.0), abs=0.01)
    assert TABLE1.gamma_range(0.6) == pytest.approx((-1100.0, -202.784), abs=1e-3)
    assert TABLE1.gamma_range(-0.7) == pytest.approx((114.481, 1608.0), abs=1e-3)


@pytest.mark.parametrize('v, f, u_expected', [
    (0.01, 1000.0, 0.019546), (0.01, 0.0, 0.012019), (0.01, 1500.0, 0.046377),
    (0.02, 1000.0, 0.039092), (0.02, 1600.0, 0.340799), (0.01, -500.0, 0.010497),
    (0.01, -800.0, 0.008391), (-0.01, 1000.0, -0.010517), (-0.01, 1300.0, -0.008433),
    (-0.025, 1000.0, -0.026293), (-0.025, 0.0, -0.036329), (0.0005, 1000.0, 0.000977),
    (-0.0001, 1000.0, -0.000105),
    # Fig. 3(d)-type behaviour with the paper's 'zero' wall choice.
    (0.01, -1100.0, 0.0), (0.01, -1200.0, 0.0), (0.01, -1099.9, 0.007156),
    (0.01, 1608.0, 1.0), (0.01, 1700.0, 1.0), (-0.01, 1608.0, 0.0), (-0.01, 1607.9, -0.007156),
    (-0.01, -1200.0, -1.0), (0.6, 0.0, 1.0), (-0.7, 0.0, -1.0), (0.0, 800.0, 0.0),
    (1e-6, 1607.0, 0.000048), (1e-6, 1000.0, 0.000002)])
def test_theta_s_test_vectors(v, f, u_expected):
    assert TABLE1.theta_s(v, f) == pytest.approx(u_expected, abs=5e-7)


def test_theta_s_main_piece_closed_form_for_table1():
    # docs/model.md 5.3: u = (v/c) sqrt(K / (A_h P_M - f)) with K = A_h^3 + A_r^3 (equal c).
    p = ActuatorParams()
    c = c_main(p)
    K = p.A_h ** 3 + p.A_r ** 3
    for v in (1e-4, 3e-3, 0.01, 0.02):
        for f in (-500.0, 0.0, 400.0, 900.0, 1400.0):
            u = (v / c) * math.sqrt(K / (p.A_h * p.P_M - f))
            assert TABLE1.theta_s(v, f) == pytest.approx(min(u, 1.0), rel=1e-9)
            u_neg = -(v / c) * math.sqrt(K / (min(f, 1000.0) + p.A_r * p.P_M))
            assert TABLE1.theta_s(-v, min(f, 1000.0)) == pytest.approx(max(u_neg, -1.0),
                                                                       rel=1e-9)


def test_wall_openings_and_continuous_choice():
    continuous = QuasiStaticModel(at_wall='continuous')
    assert continuous.theta_s(0.01, -1100.0) == pytest.approx(0.00715598, rel=1e-6)
    assert continuous.theta_s(0.01, -2000.0) == pytest.approx(0.00715598, rel=1e-6)
    assert continuous.theta_s(-0.01, 1608.0) == pytest.approx(-0.00715598, rel=1e-6)
    assert TABLE1.theta_s(0.01, -1100.0, at_wall='continuous') == pytest.approx(0.00715598,
                                                                                rel=1e-6)
    # The continuous choice is continuous in f across the wall.
    assert continuous.theta_s(0.01, -1100.0 + 1e-6) == pytest.approx(
        continuous.theta_s(0.01, -1100.0), abs=1e-6)


# ---------------------------------------------------------------- grids
V_GRID = np.concatenate([-np.geomspace(1.0, 1e-6, 40), [0.0], np.geomspace(1e-6, 1.0, 40)])


def f_grid(model):
    lo, hi = model.force_limits()
    return np.concatenate([np.linspace(lo - 200.0, hi + 200.0, 61), [lo, hi]])


@pytest.mark.parametrize('regime', REGIMES)
def test_theta_s_satisfies_eq6(regime):
    """Theta_s(v, f) is in Theta(v, proj(Gamma(v, B), f)), i.e. proj(...) is in Gamma(v, u)."""
    model = REGIMES[regime]
    for v in V_GRID:
        g_lo, g_hi = model.gamma_range(v)
        for f in f_grid(model):
            u = model.theta_s(v, f)
            assert -1.0 <= u <= 1.0
            f_proj = min(max(f, g_lo), g_hi)
            lo, hi = model.gamma(v, u)
            tol = 1e-7 * (abs(f_proj) + 1.0)
            assert lo - tol <= f_proj <= hi + tol, (v, f, u, f_proj, lo, hi)


@pytest.mark.parametrize('regime', REGIMES)
def test_lambda_inverts_theta_s(regime):
    """Lambda(Theta_s(v, f), f) = v wherever f is feasible, unsaturated and inside the walls."""
    model = REGIMES[regime]
    lo_lim, hi_lim = model.force_limits()
    checked = 0
    for v in V_GRID[V_GRID != 0.0]:
        g_lo, g_hi = model.gamma_range(v)
        for f in np.linspace(lo_lim + 1.0, hi_lim - 1.0, 41):
            if not g_lo < f < g_hi:
                continue
            u = model.theta_s(v, f)
            if abs(u) >= 1.0:
                continue
            v_lo, v_hi = model.lam(u, f)
            assert v_lo == pytest.approx(v, rel=1e-8, abs=1e-12)
            assert v_hi == pytest.approx(v, rel=1e-8, abs=1e-12)
            checked += 1
    assert checked > 1000


@pytest.mark.parametrize('regime', REGIMES)
def test_gamma_is_nonincreasing_in_v_and_nondecreasing_in_u(regime):
    model = REGIMES[regime]
    lo_lim, hi_lim = model.force_limits()
    us = np.linspace(-1.0, 1.0, 41)
    for u in us:
        prev = None
        for v in V_GRID:
            lo, hi = model.gamma(v, u)
            assert lo_lim - 1e-9 <= lo <= hi <= hi_lim + 1e-9
            if prev is not None:
                assert hi <= prev + 1e-9, (u, v)   # maximal monotone non-increasing in v
            prev = lo
    for v in V_GRID[V_GRID != 0.0]:
        forces = [model.gamma(v, u)[0] for u in us]
        assert np.all(np.diff(forces) >= -1e-9), v


@pytest.mark.parametrize('regime', REGIMES)
def test_theta_s_is_nondecreasing_in_f_and_v(regime):
    model = REGIMES[regime]
    fs = np.linspace(*model.force_limits(), 201)[1:-1]
    for v in V_GRID:
        us = [model.theta_s(v, f) for f in fs]
        assert np.all(np.diff(us) >= -1e-12), v
    for f in fs[::10]:
        us = [model.theta_s(v, f) for v in V_GRID]
        assert np.all(np.diff(us) >= -1e-12), f


@pytest.mark.parametrize('regime', REGIMES)
def test_lambda_is_nondecreasing_in_u_and_nonincreasing_in_f(regime):
    model = REGIMES[regime]
    lo_lim, hi_lim = model.force_limits()
    fs = np.linspace(lo_lim + 5.0, hi_lim - 5.0, 31)
    us = np.concatenate([-np.geomspace(1.0, 1e-3, 15), [0.0], np.geomspace(1e-3, 1.0, 15)])
    for f in fs:
        vs = [model.lam(u, f)[0] for u in us]
        assert np.all(np.diff(vs) >= -1e-12), f
    for u in us:
        vs = [model.lam(u, f)[0] for f in fs]
        assert np.all(np.diff(vs) <= 1e-12), u


def test_large_bleed_has_load_holding_bands():
    # With the big bleed the no-flow pump pressure is below the reliefs, so at v = 0 the load
    # check holds a band of forces: Lambda = {0} there, and Gamma(0, u) is an interval.
    model = LARGE_BLEED
    assert model.P_s0 < model.params.P_hM
    p = model.params
    hold_hi = p.A_h * model.P_s0
    assert model.gamma(0.0, 0.5) == pytest.approx((hold_hi, model.F_hM))
    assert model.lam(0.5, 0.5 * (hold_hi + model.F_hM)) == (0.0, 0.0)
    assert model.lam(-0.5, -0.5 * (p.A_r * model.P_s0 + model.F_rM)) == (0.0, 0.0)
    assert model.lam(0.5, hold_hi - 10.0)[0] > 0.0


def test_pump_pressure_closed_form():
    p = ActuatorParams(a_b=8.2e-5, u_b=1.0)
    cbub = p.C * p.a_b * math.sqrt(2.0 / p.rho)
    q = 1e-4
    assert LARGE_BLEED.pump_pressure(q) == pytest.approx(min(((p.Q - q) / cbub) ** 2, p.P_M))
    assert LARGE_BLEED.pump_pressure(p.Q) == 0.0
    assert TABLE1.pump_pressure(0.0) == 2.0e6


def test_low_reliefs_meter_in_relief_piece():
    # With P_M > P_hM the head relief opens while extending slowly: f is capped below F_hM
    # only by the meter-out pressure, and Theta_s must still invert it exactly.
    model = LOW_RELIEFS
    v = 0.002
    u = model.theta_s(v, model.F_hM - 50.0)
    assert 0.0 < u < 1.0
    assert model.gamma(v, u)[0] == pytest.approx(model.F_hM - 50.0, abs=1e-6)


def test_non_finite_inputs_are_rejected():
    with pytest.raises(ValueError, match='v'):
        TABLE1.gamma(float('nan'), 0.1)
    with pytest.raises(ValueError, match='u'):
        TABLE1.gamma(0.1, 1.5)
    with pytest.raises(ValueError, match='f'):
        TABLE1.lam(0.1, float('inf'))


# ---------------------------------------------------------------- flow-gain shape (extension)
# A valve passing 0.3 of its nominal flow at tiny openings, nominal from |u| = 0.5 on, with the
# three regimes' circuits: every property above must hold with the shape too.
SHAPED = {name: QuasiStaticModel(dataclasses.replace(m.params, flow_gain=0.3,
                                                     flow_gain_knee=0.5))
          for name, m in REGIMES.items()}


def test_the_default_shape_is_the_papers_model_bit_for_bit():
    shaped_off = QuasiStaticModel(ActuatorParams(flow_gain=1.0, flow_gain_knee=0.2))
    for v in V_GRID:
        for f in f_grid(TABLE1)[::5]:
            assert shaped_off.theta_s(v, f) == TABLE1.theta_s(v, f)
    for u in np.linspace(-1.0, 1.0, 21):
        assert shaped_off.opening(u) == u == shaped_off.command(u)
        assert shaped_off.lam(u, 300.0) == TABLE1.lam(u, 300.0)


def test_opening_is_the_documented_law_and_command_its_inverse():
    m = SHAPED['table1']
    for u in np.concatenate([-np.geomspace(1.0, 1e-6, 30), [0.0], np.geomspace(1e-6, 1.0, 30)]):
        a = abs(u)
        expected = a * (0.3 + 0.7 * min(1.0, a / 0.5))       # independent of the code
        assert m.opening(u) == pytest.approx(math.copysign(expected, u), rel=1e-12, abs=0)
        assert m.command(m.opening(u)) == pytest.approx(u, rel=1e-12, abs=1e-18)
    assert m.opening(1.0) == 1.0 and m.opening(-1.0) == -1.0 and m.opening(0.0) == 0.0
    us = np.linspace(-1.0, 1.0, 2001)
    assert np.all(np.diff([m.opening(u) for u in us]) > 0.0)   # strictly increasing


@pytest.mark.parametrize('regime', SHAPED)
def test_shaped_theta_s_is_an_exact_inverse_of_shaped_lambda(regime):
    model = SHAPED[regime]
    lo_lim, hi_lim = model.force_limits()
    checked = 0
    for v in V_GRID[V_GRID != 0.0]:
        g_lo, g_hi = model.gamma_range(v)
        for f in np.linspace(lo_lim + 1.0, hi_lim - 1.0, 41):
            if not g_lo < f < g_hi:
                continue
            u = model.theta_s(v, f)
            if abs(u) >= 1.0:
                continue
            v_lo, v_hi = model.lam(u, f)
            assert v_lo == pytest.approx(v, rel=1e-8, abs=1e-12)
            assert v_hi == pytest.approx(v, rel=1e-8, abs=1e-12)
            checked += 1
    assert checked > 1000


@pytest.mark.parametrize('regime', SHAPED)
def test_shaped_theta_s_satisfies_eq6_and_stays_monotone(regime):
    model = SHAPED[regime]
    for v in V_GRID:
        g_lo, g_hi = model.gamma_range(v)
        for f in f_grid(model)[::3]:
            u = model.theta_s(v, f)
            assert -1.0 <= u <= 1.0
            f_proj = min(max(f, g_lo), g_hi)
            lo, hi = model.gamma(v, u)
            tol = 1e-7 * (abs(f_proj) + 1.0)
            assert lo - tol <= f_proj <= hi + tol, (v, f, u)
    fs = np.linspace(*model.force_limits(), 101)[1:-1]
    for v in V_GRID[::4]:
        us = [model.theta_s(v, f) for f in fs]
        assert np.all(np.diff(us) >= -1e-12), v


def test_the_shape_asks_for_more_opening_where_the_valve_passes_less():
    # At a tiny velocity the shaped valve needs 1/g of the paper's opening (w = g u there).
    paper, shaped = TABLE1, QuasiStaticModel(ActuatorParams(flow_gain=0.25))
    for v in (1e-4, -1e-4):
        u_paper = paper.theta_s(v, 300.0)
        u_shaped = shaped.theta_s(v, 300.0)
        assert u_shaped == pytest.approx(u_paper / 0.25, rel=2e-3)
    # ... and the same speed where it is nominal (knee 1: only at the full opening).
    assert shaped.lam(1.0, 300.0) == paper.lam(1.0, 300.0)


@pytest.mark.parametrize('field, value', [('flow_gain', 0.0), ('flow_gain', 1.5),
                                          ('flow_gain_knee', 0.0), ('flow_gain_knee', 2.0),
                                          ('flow_gain', math.nan)])
def test_invalid_flow_gain_shapes_name_the_field(field, value):
    with pytest.raises(ValueError, match=f'^{field} must'):
        ActuatorParams(**{field: value})
